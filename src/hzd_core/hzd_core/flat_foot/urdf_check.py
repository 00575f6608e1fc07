"""An independent check of a planned flat-foot (or point-foot) 3D gait: Pinocchio on the robot's ORIGINAL URDF.

The planner's dynamics are CasADi code of this project (:mod:`hzd_core.flat_foot.symbolic`); a gait it
plans is re-measured here with Pinocchio's own URDF parser and algorithms only (no CasADi, no NLP, no body
tree of this project), so an error in the planner's model shows as a figure off its solver tolerance.

The model (:func:`floating_model`): the URDF's root link on six single-DoF base joints in a chain, prismatic
x, y, z then revolute roll, pitch, yaw (intrinsic X-Y'-Z'' Euler angles; velocities are the angle RATES),
the planner's base coordinates, so ``q`` and ``dq`` are the gait's vectors up to the order of the joints.

The hybrid model the figures measure (:func:`verify_flat_foot_gait`):

* stance: the stance sole centre is fixed (6D); ``rnea(q, dq, ddq) = [0_6; u] + J_st^T lambda`` with
  ``lambda`` the gait's ``contact_force`` (force then moment at the sole centre, world axes) and ``J_st`` the
  sole centre's LOCAL_WORLD_ALIGNED Jacobian (rows: linear, angular);
* guard: the swing sole centre's height, crossed at the last node, where the sole must also be flat;
* reset: the swing sole lands flat and sticks, ``[M, -J_sw^T; J_sw, 0] [dq+; Lambda] = [M dq-; 0]``, then
  the relabelling ``dq_next = R dq+``, ``q_next = R q- + shift``: the horizontal shift puts the new stance
  sole (found by Pinocchio's kinematics of ``R q-``) on the point where the stance sole stands during the
  step, the stance sole centre at the gait's first node, held as a constant of the map (the stance sole is
  fixed, so it is a point of the world, not a function of the state). This is the planner's reset, whose
  target point is a constant too; periodicity then holds "up to the forward/lateral position": ``x, y`` of
  ``q_next`` compare the base's position relative to the stance sole at both ends of the step.

``S_e`` takes ``J_Delta`` by central finite differences of that reset map (36 -> 36; the planner takes it by
AD of its own expression), the guard gradient from the swing sole's Jacobian (height row), ``F-``/``F+``
the gait's ``(dq, ddq)`` at its last/first node, and is assembled by :func:`hzd_core.saltation.
extended_saltation`, the one definition every planner uses.

A point-foot gait (contact type ``point_foot_3d``) is measured alike with the contact's three linear rows only:
its ``lambda`` is a force at the point, its impact holds the landing point (not a sole's pose), and its guard has
no flatness (``guard_flatness`` is None).

The URDF format has no rotor inertia: a planner whose mass matrix adds the reflected rotor inertia on the
joints' diagonal (the packaged exoskeleton's does) passes it as ``armature``.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from hzd_core.saltation import extended_saltation, largest_singular_value

BASE_COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw")
_BASE_JOINT_MODELS = (pin.JointModelPX, pin.JointModelPY, pin.JointModelPZ,
                      pin.JointModelRX, pin.JointModelRY, pin.JointModelRZ)
CONTACT_ROWS = {"flat_foot": 6, "point_foot_3d": 3}     # a sole's pose, a point's position
SOLE_CENTRE_PREFIX = "gait_check_"      # the frames added at the soles' centres: distinct from any URDF name
LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# Central differences of the reset map: truncation ~ h^2 |Delta'''| / 6, rounding ~ eps |Delta| / h; the state is
# in SI units of order 1 (m, rad, m/s, rad/s), so the best step is near eps^(1/3) ~ 6e-6. On the exoskeleton's
# torque-optimal gait, w = (1, 0), ||S_e|| = 191.3, the norm came within 2.9e-9 / 2.7e-11 / 2.4e-10 / 1.3e-9 /
# 4.2e-8 (relative) of the planner's AD value for h = 1e-4 / 1e-5 / 1e-6 / 1e-7 / 1e-8.
FD_STEP = 1e-5


# ====================================================================== the model
def floating_model(urdf_path, *, locked: dict[str, float] | None = None, gravity: float = 9.81,
                   armature: dict[str, float] | None = None) -> pin.Model:
    """The URDF (its root link = the floating base) on the six base joints ``BASE_COORDINATES``.

    Every URDF joint in ``locked`` is removed at that angle (``pinocchio.buildReducedModel``, which merges
    its child bodies' inertias into the parent's); every other non-fixed URDF joint is kept. ``armature``:
    reflected rotor inertia (kg m^2) per kept URDF joint, added on the mass matrix's diagonal.

    Built as ``pinocchio.buildModelFromUrdf`` (fixed base: the root link's inertia on the universe), reduced,
    then ``pinocchio.appendModel`` onto the base chain's yaw joint, which carries the root link's inertia.
    """
    urdf = _fixed_base_model(urdf_path)
    locked = dict(locked or {})
    _require_joints(urdf, locked, "locked", urdf_path)
    reduced = pin.buildReducedModel(urdf, [urdf.getJointId(name) for name in locked], _configuration(urdf, locked))
    clashes = sorted(set(BASE_COORDINATES) & set(reduced.names))
    if clashes:
        raise ValueError(f"{urdf_path}: URDF joints {clashes} have the names of base coordinates; rename them")
    base = pin.Model()
    parent = 0
    for name, joint_model in zip(BASE_COORDINATES, _BASE_JOINT_MODELS, strict=True):
        parent = base.addJoint(parent, joint_model(), pin.SE3.Identity(), name)
    model = pin.appendModel(base, reduced, base.addJointFrame(parent), pin.SE3.Identity())
    model.gravity.linear = np.array([0.0, 0.0, -float(gravity)])
    _set_armature(model, dict(armature or {}), urdf_path)
    return model


def _fixed_base_model(urdf_path) -> pin.Model:
    path = Path(urdf_path)
    if not path.is_file():
        raise ValueError(f"no URDF file at {path}: give the robot description's path")
    try:
        return pin.buildModelFromUrdf(str(path))
    except (RuntimeError, ValueError) as error:
        raise ValueError(f"{path} is not a URDF Pinocchio can read: {str(error).splitlines()[0]}") from None


def _require_joints(model: pin.Model, names, what: str, urdf_path) -> None:
    """Every name a non-fixed joint of ``model`` with one position and one velocity."""
    missing = sorted(name for name in names if not model.existJointName(name))
    if missing:
        raise ValueError(f"{what} names {missing} are not joints of {Path(urdf_path).name}; "
                         f"its joints: {list(model.names)[1:]}")
    multiple = sorted(name for name in names if model.joints[model.getJointId(name)].nq != 1
                      or model.joints[model.getJointId(name)].nv != 1)
    if multiple:
        raise ValueError(f"{what} joints {multiple} of {Path(urdf_path).name} are not single-DoF (nq = nv = 1)")


def _configuration(model: pin.Model, angles: dict[str, float]) -> np.ndarray:
    q = pin.neutral(model)
    for name, angle in angles.items():
        q[model.joints[model.getJointId(name)].idx_q] = float(angle)
    return q


def _set_armature(model: pin.Model, armature: dict[str, float], urdf_path) -> None:
    _require_joints(model, armature, "armature", urdf_path)
    values = np.array(model.armature, dtype=float)
    for name, value in armature.items():
        values[model.joints[model.getJointId(name)].idx_v] = float(value)
    model.armature = values


# ====================================================================== the gait on that model
class _GaitModel:
    """The floating model in the gait's coordinate order, with its sole centres as frames."""

    def __init__(self, model: pin.Model, pinocchio_names: list[str], soles: dict[str, tuple[str, tuple]],
                 urdf_path, contact_rows: int = 6):
        self.model = model
        self.contact_rows = contact_rows
        self.n = len(pinocchio_names)
        # gait coordinate i is Pinocchio's velocity (and position: every joint is single-DoF) index order[i]
        self.order = np.array([model.joints[model.getJointId(name)].idx_v for name in pinocchio_names])
        if model.nv != self.n or sorted(self.order) != list(range(self.n)):
            kept = sorted(set(model.names[1:]) - set(pinocchio_names))
            raise ValueError(f"the model keeps joints {kept} that the gait has no coordinate for: lock them")
        self.frames = {key: self._add_sole_centre(key, frame, offset, urdf_path)
                       for key, (frame, offset) in soles.items()}
        self.data = model.createData()          # after the frames: data sized for them

    def _add_sole_centre(self, key: str, frame_name: str, offset, urdf_path) -> int:
        if not self.model.existFrame(frame_name):
            raise ValueError(f"sole {key!r}: no frame {frame_name!r} in {Path(urdf_path).name}; give the URDF "
                             "link (or joint) of that foot's sole")
        parent = self.model.getFrameId(frame_name)
        frame = self.model.frames[parent]
        placement = frame.placement * pin.SE3(np.eye(3), np.asarray(offset, dtype=float).reshape(3))
        return self.model.addFrame(pin.Frame(SOLE_CENTRE_PREFIX + key, frame.parentJoint, parent, placement,
                                             pin.FrameType.OP_FRAME))

    # gait order <-> Pinocchio order (configuration and velocity alike)
    def to_pin(self, vector) -> np.ndarray:
        out = np.empty(self.n)
        out[self.order] = vector
        return out

    def from_pin(self, vector) -> np.ndarray:
        return np.asarray(vector)[..., self.order]

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        return self.from_pin(pin.rnea(self.model, self.data, self.to_pin(q), self.to_pin(dq), self.to_pin(ddq)))

    def mass_matrix(self, q) -> np.ndarray:
        upper = pin.crba(self.model, self.data, self.to_pin(q))
        full = np.triu(upper) + np.triu(upper, 1).T        # crba fills the upper triangle only
        return full[np.ix_(self.order, self.order)]

    def jacobian(self, q, sole: str) -> np.ndarray:
        """6 x n, rows (linear velocity, angular velocity) of the sole centre in world axes; a point's 3 x n."""
        full = pin.computeFrameJacobian(self.model, self.data, self.to_pin(q), self.frames[sole], LWA)
        return self.from_pin(full[:self.contact_rows])

    def placement(self, q, sole: str) -> pin.SE3:
        """The sole centre's pose in the world (a copy: the next kinematics call overwrites ``data``)."""
        pin.framesForwardKinematics(self.model, self.data, self.to_pin(q))
        return pin.SE3(self.data.oMf[self.frames[sole]])

    def acceleration(self, q, dq, ddq, sole: str) -> np.ndarray:
        """d/dt (J dq) = J ddq + dJ dq of the sole centre: the classical linear and the angular acceleration."""
        pin.forwardKinematics(self.model, self.data, self.to_pin(q), self.to_pin(dq), self.to_pin(ddq))
        pin.updateFramePlacements(self.model, self.data)
        acceleration = pin.getFrameClassicalAcceleration(self.model, self.data, self.frames[sole], LWA)
        return acceleration.vector[:self.contact_rows]


class _FlatFootReset:
    """x- -> x+: the plastic flat-foot impact of the swing sole, the relabelling and the horizontal shift."""

    def __init__(self, robot: _GaitModel, relabel: np.ndarray, stance: str, swing: str, target_xy: np.ndarray):
        self.robot, self.relabel, self.stance, self.swing = robot, relabel, stance, swing
        self.target_xy = np.asarray(target_xy, dtype=float)
        index = {name: i for i, name in enumerate(BASE_COORDINATES)}
        self.x_index, self.y_index = index["x"], index["y"]

    def post_impact_velocity(self, q, dq_minus) -> np.ndarray:
        """dq+ of ``[M, -J^T; J, 0] [dq+; Lambda] = [M dq-; 0]`` (before relabelling)."""
        n = self.robot.n
        mass, jacobian = self.robot.mass_matrix(q), self.robot.jacobian(q, self.swing)
        rows = jacobian.shape[0]
        kkt = np.block([[mass, -jacobian.T], [jacobian, np.zeros((rows, rows))]])
        return np.linalg.solve(kkt, np.concatenate([mass @ dq_minus, np.zeros(rows)]))[:n]

    def positions(self, q) -> np.ndarray:
        q_next = self.relabel @ q
        landed = self.robot.placement(q_next, self.stance).translation
        q_next[self.x_index] += self.target_xy[0] - landed[0]
        q_next[self.y_index] += self.target_xy[1] - landed[1]
        return q_next

    def __call__(self, x) -> np.ndarray:
        n = self.robot.n
        q, dq = x[:n], x[n:]
        return np.concatenate([self.positions(q), self.relabel @ self.post_impact_velocity(q, dq)])

    def jacobian(self, x, step: float = FD_STEP) -> np.ndarray:
        """J_Delta by central differences, one column per state coordinate."""
        columns = []
        for j in range(x.size):
            offset = np.zeros(x.size)
            offset[j] = step
            columns.append((self(x + offset) - self(x - offset)) / (2.0 * step))
        return np.column_stack(columns)


def verify_flat_foot_gait(gait, urdf_path, *, joints: dict[str, str], locked: dict[str, float],
                          soles: dict[str, tuple[str, tuple[float, float, float]]], gravity: float = 9.81,
                          armature: dict[str, float] | None = None, fd_step: float = FD_STEP) -> dict:
    """Figures of a flat-foot gait (:class:`hzd_core.gait.Gait`) measured by Pinocchio on the URDF.

    ``joints``: gait coordinate (``gait.coordinates[6:]``) -> URDF joint; ``locked``: URDF joint -> angle;
    URDF joints in neither are locked at 0 and listed under ``locked_at_zero`` (a posture the planner held
    elsewhere shows as a dynamics residual). ``soles``: ``gait.contact``'s foot name -> (URDF frame of that
    sole, offset xyz in that frame of the sole centre the planner used). ``armature``: URDF joint -> rotor
    inertia the planner added (the URDF format has none).

    Returns, maxima over the nodes where not said otherwise:

    ``dynamics_residual``    |rnea(q, dq, ddq) - [0_6; u] - J_st^T lambda| (N, N m);
    ``stance_acceleration``  |J_st ddq + dJ_st dq| of the stance sole centre (m/s^2, rad/s^2);
    ``stance_velocity``      |J_st dq| (m/s, rad/s), and ``stance_drift``, its position's distance from the
                             first node's (m): a transcription that holds the sole at the acceleration level
                             at the nodes only lets both grow between them;
    ``guard_height``         |swing sole centre height| and ``guard_flatness`` |log3(R_swing)| (rad) at the
                             last node;
    ``periodicity``          |reset(x_last) - x_first| over the 36 states (their units);
    ``saltation_norm``       ||S_e||_2 recomputed, ``saltation_reported`` the gait's ``metrics["saltation_norm"]``
                             and ``saltation_difference`` |reported - recomputed| / max(1, recomputed) (both
                             None without a reported norm);
    ``locked_at_zero``       the URDF joints locked at 0 because neither ``joints`` nor ``locked`` names them.
    """
    _check_gait(gait, joints, soles)
    urdf = _fixed_base_model(urdf_path)
    _require_joints(urdf, joints.values(), "joints", urdf_path)
    mapped = set(joints.values())
    overlap = sorted(mapped & set(locked))
    if overlap:
        raise ValueError(f"URDF joints {overlap} are both mapped to gait coordinates and locked: choose one")
    at_zero = sorted(name for name in list(urdf.names)[1:] if name not in mapped and name not in locked)
    model = floating_model(urdf_path, locked={**locked, **dict.fromkeys(at_zero, 0.0)}, gravity=gravity,
                           armature=armature)
    robot = _GaitModel(model, [joints.get(name, name) for name in gait.coordinates], soles, urdf_path,
                       CONTACT_ROWS[gait.contact["type"]])
    figures = _stance_figures(robot, gait)
    figures.update(_impact_figures(robot, gait, fd_step))
    figures["locked_at_zero"] = at_zero
    return figures


def _check_gait(gait, joints: dict[str, str], soles: dict) -> None:
    """The gait's shape against the mapping: one line saying what to fix."""
    if tuple(gait.coordinates[:6]) != BASE_COORDINATES:
        raise ValueError(f"the gait's first six coordinates are {list(gait.coordinates[:6])}, expected "
                         f"{list(BASE_COORDINATES)} (the floating base)")
    model_coordinates = list(gait.coordinates[6:])
    if sorted(joints) != sorted(model_coordinates):
        raise ValueError(f"joints must map exactly the gait's coordinates {model_coordinates} to URDF joints; "
                         f"unmapped {sorted(set(model_coordinates) - set(joints))}, "
                         f"unknown {sorted(set(joints) - set(model_coordinates))}")
    if sorted(gait.actuated) != sorted(model_coordinates):
        raise ValueError(f"a flat-foot gait actuates every joint coordinate; its actuated {list(gait.actuated)} "
                         f"differ from {model_coordinates}")
    contact = dict(gait.contact)
    if contact.get("type") not in CONTACT_ROWS:
        raise ValueError(f"the gait's contact type is {contact.get('type')!r}, not one of {', '.join(CONTACT_ROWS)}")
    feet = [contact.get("stance_foot"), contact.get("swing_foot")]
    if any(foot not in soles for foot in feet):
        raise ValueError(f"soles must name the URDF frames of the gait's feet {feet}; it has {sorted(soles)}")
    n, nodes = len(gait.coordinates), gait.trajectory["t"].size
    expected = {"q": n, "dq": n, "ddq": n, "u": len(gait.actuated), "contact_force": CONTACT_ROWS[contact["type"]]}
    for key, width in expected.items():
        if key not in gait.trajectory:
            raise ValueError(f"the gait's trajectory has no {key}; a planned flat-foot gait records it at every node")
        shape = np.shape(gait.trajectory[key])
        if shape != (nodes, width):
            raise ValueError(f"the gait's trajectory {key} is {shape}, expected ({nodes}, {width}): one row a node")


def _stance_figures(robot: _GaitModel, gait) -> dict:
    trajectory = gait.trajectory
    stance, swing = gait.contact["stance_foot"], gait.contact["swing_foot"]
    actuated = [gait.coordinates.index(name) for name in gait.actuated]
    residual = acceleration = velocity = 0.0
    positions = []
    for q, dq, ddq, u, wrench in zip(trajectory["q"], trajectory["dq"], trajectory["ddq"], trajectory["u"],
                                     trajectory["contact_force"], strict=True):
        jacobian = robot.jacobian(q, stance)
        generalized = jacobian.T @ wrench
        generalized[actuated] += u
        velocity = max(velocity, float(np.abs(jacobian @ dq).max()))
        residual = max(residual, float(np.abs(robot.inverse_dynamics(q, dq, ddq) - generalized).max()))
        acceleration = max(acceleration, float(np.abs(robot.acceleration(q, dq, ddq, stance)).max()))
        positions.append(robot.placement(q, stance).translation)
    positions = np.array(positions)
    landing = robot.placement(trajectory["q"][-1], swing)
    return {"dynamics_residual": residual, "stance_acceleration": acceleration, "stance_velocity": velocity,
            "stance_drift": float(np.linalg.norm(positions - positions[0], axis=1).max()),
            "guard_height": abs(float(landing.translation[2])),
            "guard_flatness": (float(np.linalg.norm(pin.log3(landing.rotation))) if robot.contact_rows == 6
                               else None)}


def _impact_figures(robot: _GaitModel, gait, fd_step: float) -> dict:
    trajectory = gait.trajectory
    stance, swing = gait.contact["stance_foot"], gait.contact["swing_foot"]
    q, dq, ddq = trajectory["q"], trajectory["dq"], trajectory["ddq"]
    target = robot.placement(q[0], stance).translation[:2]
    reset = _FlatFootReset(robot, np.asarray(gait.relabel, dtype=float), stance, swing, target)
    x_minus, x_first = np.concatenate([q[-1], dq[-1]]), np.concatenate([q[0], dq[0]])
    guard_gradient = np.concatenate([robot.jacobian(q[-1], swing)[2], np.zeros(robot.n)])
    _, _, S_e = extended_saltation(reset.jacobian(x_minus, fd_step), guard_gradient,
                                   np.concatenate([dq[-1], ddq[-1]]), np.concatenate([dq[0], ddq[0]]))
    sigma = largest_singular_value(S_e)
    reported = gait.metrics.get("saltation_norm")
    reported = None if reported is None else float(reported)
    return {"periodicity": float(np.abs(reset(x_minus) - x_first).max()), "saltation_norm": sigma,
            "saltation_reported": reported,
            "saltation_difference": None if reported is None else abs(reported - sigma) / max(1.0, sigma)}
