"""A flat-foot biped of a robot file (:mod:`hzd_core.flat_foot.robot_file`) as the 3D model every part reads.

Its derived parameter file holds the body tree :mod:`hzd_core.flat_foot.urdf` measured on the URDF, the
actuators, the sole, the NLP's bounds and the controller's gains; :func:`flat_foot_model` builds the same
:class:`~hzd_core.atalante.model.FlatFootModel` the packaged exoskeleton is (its CasADi dynamics, its MuJoCo
simulation, the gait NLP and the controller read nothing else). The other functions are what the registry's
descriptor of such a robot names.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from types import MappingProxyType

import numpy as np
import yaml

from hzd_core import robots
from hzd_core.control.point_foot_balance import BalanceSettings, PointFootBalance
from hzd_core.flat_foot.model import (
    AXES,
    Actuator,
    Body,
    FlatFootModel,
    base_chain,
    contact_frame_map,
    read_only,
    relabel_matrix,
    sole_bodies,
    sole_geometry,
)

FOOT_ORDER = ("right_sole", "left_sole")
KD_DAMPING = 20.0          # N m s/rad of the controller's damping mode


def flat_foot_model(model_file: str) -> FlatFootModel:
    """The model of a derived parameter file (built once per file and content)."""
    path = Path(model_file).resolve()
    return _model(str(path), path.read_text())


@lru_cache(maxsize=8)
def _model(model_file: str, text: str) -> FlatFootModel:
    parameters = yaml.safe_load(text)
    actuators = {joint: actuator(joint, spec) for joint, spec in parameters["actuators"].items()}
    sole = sole_geometry(parameters)
    bodies, parent = base_chain()
    bodies.append(_body(parameters["bodies"][0], parent, "yaw", AXES["z"], None))
    for leg in parameters["legs"]:
        leg_bodies = [spec for spec in parameters["bodies"][1:] if spec["name"].startswith(f"{leg}_")]
        for spec in leg_bodies:
            bodies.append(_body(spec, spec["parent"], spec["joint"], AXES[spec["axis"]],
                                actuators[spec["joint"]].position))
        bodies += sole_bodies(leg, leg_bodies[-1]["name"], sole)
    coordinates = tuple(parameters["coordinates"])
    return FlatFootModel(
        parameters=MappingProxyType(parameters), subject=None, coordinates=coordinates, actuated=coordinates[6:],
        bodies=tuple(bodies), actuators=tuple(actuators[joint] for joint in coordinates[6:]),
        relabel=read_only(relabel_matrix(coordinates)), contact_frames=contact_frame_map(parameters["legs"]),
        sole=MappingProxyType(sole), segment_lengths=MappingProxyType(dict(parameters["segment_lengths"])),
        model_file=model_file)


def _body(spec: dict, parent: str, joint: str, axis, limits) -> Body:
    return Body(spec["name"], parent, joint, "revolute", axis, tuple(spec["origin"]), float(spec["mass"]),
                tuple(spec["com"]), tuple(tuple(row) for row in spec["inertia"]),
                limits=None if limits is None else tuple(limits))


def actuator(joint: str, spec: dict) -> Actuator:
    """A joint's actuator: the URDF's limits; gear ratio, rotor inertia and the drive (its joint torque per ampere
    and current limit) from the robot file's transmission. The motor's torque constant is what makes the drive's
    torque per ampere through the gear."""
    gear = float(spec["gear_ratio"])
    return Actuator(joint=joint, position=tuple(spec["position"]), velocity=float(spec["velocity"]),
                    torque=float(spec["torque"]), gear_ratio=gear, torque_constant=float(spec["torque_per_amp"]) / gear,
                    max_current=float(spec["max_current"]), rotor_inertia=float(spec["rotor_inertia"]))


# ---------------------------------------------------------------------- what the descriptor names
def model(model_file: str) -> FlatFootModel:
    return flat_foot_model(model_file)


def gait_model(gait) -> FlatFootModel:
    """The model of the robot a gait was planned for (its registered parameter file)."""
    return flat_foot_model(str(robots.robot(gait.robot).model_file))


def description(gait, model_file=None) -> str:
    return (flat_foot_model(str(model_file)) if model_file else gait_model(gait)).urdf


def controller_settings(gait) -> dict:
    """The per-joint torque limits, the foot order and, on a point-foot robot file that asks for it, the balance."""
    robot_model = gait_model(gait)
    return {"torque_limit": robot_model.actuator_array("torque"), "foot_order": FOOT_ORDER,
            **_balance(gait, robot_model)}


def evaluation_defaults(gait) -> dict:
    """The robot file's controller gains (``controller``), its damping, its per-joint torque limits and balance."""
    robot_model = gait_model(gait)
    gains = dict(robot_model.parameters.get("controller") or {})
    return {**gains, "kd_damping": gains.get("kd_damping", KD_DAMPING),
            "torque_limit": robot_model.actuator_array("torque"), **_balance(gait, robot_model)}


def _balance(gait, robot_model: FlatFootModel) -> dict:
    settings = robot_model.parameters.get("balance")
    if settings is None:
        return {}
    contact = robot_model.parameters["contact"]
    coordinates = list(gait.coordinates)
    return {"balance": PointFootBalance(robot_model.pinocchio_model(), contact["stance_foot"], contact["swing_foot"],
                                        joint_index=np.array([coordinates.index(name) for name in gait.actuated]),
                                        settings=BalanceSettings(**settings))}
