"""Planar point-foot five-link bipeds (AMBER-3M point-foot, RABBIT): the immutable robot model, built once
from the robot's parameter file (``amber3m.yaml``, ``rabbit.yaml``).

Everything numeric comes from the parameter file (the single source of the robot's numbers; amber3m.yaml's
header states the coordinate conventions, which every planar biped's file shares). This module provides

* :class:`PlanarBipedModel`: names, actuation matrix ``B``,
  relabelling ``R``, phase coefficients, limits, and CasADi SX Functions of the planar 7-DOF dynamics
  (built once, never in a loop):
  ``mass_matrix(q)``, ``bias(q, dq)`` (Coriolis + gravity), stance / swing foot positions,
  Jacobians and acceleration drifts;
* :func:`planar_model`: the model of a registered planar biped by name (``amber_model`` for AMBER-3M);
* :func:`amber_urdf`: a URDF written from the same numbers (prismatic x, prismatic z and
  revolute pitch base, so nq = nv = 7), used for the Pinocchio cross-check;
* :func:`pinocchio_model`: the Pinocchio model of that URDF with the reflected rotor inertia
  as ``model.armature``, and the index map between Pinocchio's and our coordinate order.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import casadi as ca
import numpy as np
import yaml

from hzd_core.dynamics import PlanarBody, lagrangian_dynamics, point_jacobians
from hzd_core.models import MODEL_FILES, MODELS_DIR, urdf_visuals
from hzd_core.robots import DEFAULT_ROBOT

MODEL_FILE = MODEL_FILES[DEFAULT_ROBOT]          # the default robot's: what a call that names none builds
URDF_FILE = MODELS_DIR / f"{DEFAULT_ROBOT}.urdf"



def urdf_file_for(robot: str) -> Path:
    """The committed URDF beside a planar biped's parameter file (``<robot>.urdf``)."""
    return MODELS_DIR / f"{robot}.urdf"


def load_parameters(path=MODEL_FILE) -> dict:
    with open(path) as handle:
        return yaml.safe_load(handle)


def _down(angle, length):
    """Vector of ``length`` along a link pointing down at absolute pitch ``angle`` (x, z)."""
    return ca.vertcat(-length * ca.sin(angle), -length * ca.cos(angle))


def _leg_points(hip, pitch, hip_angle, knee_angle, thigh, shin):
    """COMs, knee and foot of one leg; absolute link angles add up along the chain."""
    thigh_angle = pitch + hip_angle
    shin_angle = thigh_angle + knee_angle
    knee = hip + _down(thigh_angle, thigh["length"])
    return {
        "thigh_com": hip + _down(thigh_angle, thigh["com_below_hip"]),
        "thigh_angle": thigh_angle,
        "knee": knee,
        "shin_com": knee + _down(shin_angle, shin["com_below_knee"]),
        "shin_angle": shin_angle,
        "foot": knee + _down(shin_angle, shin["length"]),
    }


class PlanarBipedModel:
    """Immutable planar point-foot biped model. Build it with :func:`planar_model` / :func:`amber_model`
    (cached, built once per parameter file)."""

    def __init__(self, model_file=MODEL_FILE):
        params = load_parameters(model_file)
        self.model_file = str(Path(model_file).resolve())
        self.params = params
        self.name = params["name"]
        self.coordinates = list(params["coordinates"])
        self.actuated = list(params["actuated"])
        self.n = len(self.coordinates)
        self.m = len(self.actuated)
        self.gravity = float(params["gravity"])
        index = {name: i for i, name in enumerate(self.coordinates)}
        self.actuated_index = np.array([index[name] for name in self.actuated])
        self.B = np.zeros((self.n, self.m))
        self.B[self.actuated_index, np.arange(self.m)] = 1.0
        self.armature_value = params["transmission"]["gear_ratio"] ** 2 * params["transmission"]["rotor_inertia"]
        self.armature = np.zeros(self.n)
        self.armature[self.actuated_index] = self.armature_value
        # Relabelling R of the reset map: swap the two legs' joint coordinates.
        swap = {"q_hipR": "q_hipL", "q_kneeR": "q_kneeL", "q_hipL": "q_hipR", "q_kneeL": "q_kneeR"}
        self.relabel = np.zeros((self.n, self.n))
        for i, name in enumerate(self.coordinates):
            self.relabel[i, index[swap.get(name, name)]] = 1.0
        # Phase: linearised forward hip position relative to the stance foot,
        # p_hip = L_thigh * (pitch + q_hip) + L_shin * (pitch + q_hip + q_knee) (small-angle sin).
        leg_length = params["thigh"]["length"] + params["shin"]["length"]
        self.phase_coefficients = np.zeros(self.n)
        self.phase_coefficients[[index["pitch"], index["q_hipR"]]] = leg_length
        self.phase_coefficients[index["q_kneeR"]] = params["shin"]["length"]
        self.limits = params["limits"]
        self.bounds = params["optimization_bounds"]
        self.reference_gait = params["reference_gait"]
        self.contact = dict(params["contact"])
        self._build_functions()
        self._frozen = True

    def __setattr__(self, key, value):
        if getattr(self, "_frozen", False):
            raise AttributeError(f"{type(self).__name__} is immutable; build a new one from a model file")
        super().__setattr__(key, value)

    # ------------------------------------------------------------------ kinematics
    def symbolic_points(self, q):
        """Named points/angles of the robot as SX (or MX/DM) expressions of q."""
        p = self.params
        hip = ca.vertcat(q[0], q[1])
        pitch = q[2]
        right = _leg_points(hip, pitch, q[3], q[4], p["thigh"], p["shin"])
        left = _leg_points(hip, pitch, q[5], q[6], p["thigh"], p["shin"])
        return {
            "hip": hip,
            "torso_com": hip + ca.vertcat(p["torso"]["com_above_hip"] * ca.sin(pitch),
                                          p["torso"]["com_above_hip"] * ca.cos(pitch)),
            "pitch": pitch,
            "right": right,
            "left": left,
        }

    def _bodies(self, q):
        p = self.params
        points = self.symbolic_points(q)
        bodies = [PlanarBody("torso", p["torso"]["mass"], p["torso"]["inertia_yy"], points["torso_com"], q[2])]
        for side in ("right", "left"):
            leg = points[side]
            bodies.append(PlanarBody(f"thigh_{side}", p["thigh"]["mass"], p["thigh"]["inertia_yy"],
                                     leg["thigh_com"], leg["thigh_angle"]))
            bodies.append(PlanarBody(f"shin_{side}", p["shin"]["mass"], p["shin"]["inertia_yy"],
                                     leg["shin_com"], leg["shin_angle"]))
        return bodies, points

    def _build_functions(self):
        q = ca.SX.sym("q", self.n)
        dq = ca.SX.sym("dq", self.n)
        bodies, points = self._bodies(q)
        mass_matrix, bias = lagrangian_dynamics(bodies, q, dq, armature=self.armature, gravity=self.gravity)
        stance, swing = points["right"]["foot"], points["left"]["foot"]
        stance_jacobian, stance_drift = point_jacobians(stance, q, dq)
        swing_jacobian, swing_drift = point_jacobians(swing, q, dq)
        com = sum(body.mass * body.com for body in bodies) / sum(body.mass for body in bodies)
        self.total_mass = float(sum(body.mass for body in bodies))
        self.mass_matrix = ca.Function("mass_matrix", [q], [mass_matrix], ["q"], ["D"])
        self.bias = ca.Function("bias", [q, dq], [bias], ["q", "dq"], ["H"])
        self.stance_foot = ca.Function("stance_foot", [q], [stance], ["q"], ["p"])
        self.swing_foot = ca.Function("swing_foot", [q], [swing], ["q"], ["p"])
        self.stance_jacobian = ca.Function("stance_jacobian", [q], [stance_jacobian], ["q"], ["J"])
        self.swing_jacobian = ca.Function("swing_jacobian", [q], [swing_jacobian], ["q"], ["J"])
        self.stance_drift = ca.Function("stance_drift", [q, dq], [stance_drift], ["q", "dq"], ["dJdq"])
        self.swing_drift = ca.Function("swing_drift", [q, dq], [swing_drift], ["q", "dq"], ["dJdq"])
        self.center_of_mass = ca.Function("center_of_mass", [q], [com], ["q"], ["com"])

    # ------------------------------------------------------------------ helpers
    def swing_height(self, q) -> float:
        """Guard function h(q) = swing-foot height."""
        return float(self.swing_foot(q)[1])

    def phase_value(self, q):
        return self.phase_coefficients @ np.asarray(q, dtype=float)



@lru_cache(maxsize=4)
def amber_model(model_file: str = str(MODEL_FILE)) -> PlanarBipedModel:
    """The planar-biped model for ``model_file`` (default: the default robot's), built once per process."""
    return PlanarBipedModel(model_file)


def planar_model(robot: str = DEFAULT_ROBOT) -> PlanarBipedModel:
    """The model of the registered planar biped ``robot`` (a name of :data:`hzd_core.models.MODEL_FILES`)."""
    from hzd_core.models import model_file_for

    return amber_model(str(model_file_for(robot)))


# ---------------------------------------------------------------------- URDF
def amber_urdf(params: dict | None = None) -> str:
    """URDF of a planar biped written from its parameter file (default amber3m.yaml; the committed amber3m.urdf
    and rabbit.urdf are this text).

    Planar base: prismatic x, prismatic z, revolute pitch (about +y), all massless carriers,
    then the torso; legs hang from the hip (the torso frame origin). Every revolute axis is +y,
    so a positive angle carries +z toward +x, matching the conventions in amber3m.yaml.
    """
    p = params or load_parameters()
    limits = p["limits"]
    torque = limits["torque"]
    velocity = limits["velocity"]
    # Inertias about the x and z axes do not enter planar motion; ASSUMPTION: set equal to I_yy.
    lines = [
        '<?xml version="1.0"?>',
        f"<!-- {p['name']}, planar, generated by hzd_core.planar.model.amber_urdf from {p['name']}.yaml.",
        f"     Do not edit: change {p['name']}.yaml and regenerate. ASSUMPTIONS: Ixx = Izz = Iyy for every link",
        f"     (they do not enter planar motion); torque limit {torque!r} N m (see the yaml); massless planar",
        "     carrier links.",
        "     Reflected rotor inertia ng^2 * Ir is NOT representable in URDF: it is added as",
        "     pinocchio model.armature (and in the CasADi model) on the four actuated joints. -->",
        f'<robot name="{p["name"]}">',
        *urdf_visuals.materials(),
        '  <link name="world"/>',
        '  <link name="carrier_x"/>',
        '  <link name="carrier_z"/>',
        _joint("x", "prismatic", "world", "carrier_x", axis="1 0 0", limit=(-100.0, 100.0, 1000.0, 100.0)),
        _joint("z", "prismatic", "carrier_x", "carrier_z", axis="0 0 1", limit=(-100.0, 100.0, 1000.0, 100.0)),
        _link("torso", p["torso"]["mass"], p["torso"]["com_above_hip"], p["torso"]["inertia_yy"],
              visuals=_torso_visuals(p)),
        _joint("pitch", "revolute", "carrier_z", "torso", axis="0 1 0", limit=(-3.14, 3.14, 1000.0, 100.0)),
    ]
    for side, hip_name, knee_name in (("right", "q_hipR", "q_kneeR"), ("left", "q_hipL", "q_kneeL")):
        thigh, shin = p["thigh"], p["shin"]
        lines += [
            _link(f"thigh_{side}", thigh["mass"], -thigh["com_below_hip"], thigh["inertia_yy"],
                  visuals=urdf_visuals.cylinder_between((0, 0, 0), (0, 0, -thigh["length"]), LEG_RADIUS)),
            _joint(hip_name, "revolute", "torso", f"thigh_{side}", axis="0 1 0",
                   limit=(*limits["position"][hip_name], torque, velocity)),
            _link(f"shin_{side}", shin["mass"], -shin["com_below_knee"], shin["inertia_yy"],
                  visuals=urdf_visuals.cylinder_between((0, 0, 0), (0, 0, -shin["length"]), LEG_RADIUS)),
            _joint(knee_name, "revolute", f"thigh_{side}", f"shin_{side}", axis="0 1 0",
                   limit=(*limits["position"][knee_name], torque, velocity), origin_z=-thigh["length"]),
            f'  <link name="{side}_foot">{urdf_visuals.sphere((0, 0, 0), FOOT_RADIUS)}</link>',
            f'  <joint name="{side}_foot_fixed" type="fixed"><parent link="shin_{side}"/>'
            f'<child link="{side}_foot"/><origin xyz="0 0 {-shin["length"]!r}" rpy="0 0 0"/></joint>',
        ]
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


def _link(name, mass, com_z, inertia_yy, *, visuals: str = ""):
    return (f'  <link name="{name}"><inertial><origin xyz="0 0 {com_z!r}" rpy="0 0 0"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{inertia_yy!r}" ixy="0" ixz="0" iyy="{inertia_yy!r}" iyz="0" izz="{inertia_yy!r}"/>'
            f"</inertial>{visuals}</link>")


# Visual sizes (RViz / Foxglove only; the dynamics never read them). ASSUMPTION: tube radii, torso depth
# and width, and the boom's visible length; lengths and the torso's height come from the parameter file.
LEG_RADIUS = 0.025
FOOT_RADIUS = 0.02
TORSO_DEPTH, TORSO_WIDTH = 0.10, 0.22
BOOM_RADIUS, BOOM_LENGTH = 0.015, 1.2


def _torso_visuals(p: dict) -> str:
    """The torso as a box from the hip up to its length (twice its COM height where the yaml gives none), and
    the boom leaving it sideways (-y)."""
    height = p["torso"].get("length", 2.0 * p["torso"]["com_above_hip"])
    return (urdf_visuals.box((0, 0, height / 2), (TORSO_DEPTH, TORSO_WIDTH, height))
            + urdf_visuals.cylinder_between((0, 0, 0), (0, -BOOM_LENGTH, 0), BOOM_RADIUS, "boom"))


def _joint(name, kind, parent, child, *, axis, limit, origin_z=0.0):
    lower, upper, effort, velocity = limit
    return (f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 {origin_z!r}" rpy="0 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="{lower!r}" upper="{upper!r}" effort="{effort!r}" velocity="{velocity!r}"/></joint>')


def pinocchio_model(model: PlanarBipedModel | None = None):
    """Pinocchio model of the URDF with armature, and ``index``: our coordinate i is Pinocchio's index[i]."""
    import pinocchio as pin

    model = model or amber_model()
    pin_model = pin.buildModelFromXML(amber_urdf(model.params))
    index = np.array([pin_model.joints[pin_model.getJointId(name)].idx_q for name in model.coordinates])
    armature = np.zeros(pin_model.nv)
    armature[index] = model.armature
    pin_model.armature = armature
    return pin_model, index


