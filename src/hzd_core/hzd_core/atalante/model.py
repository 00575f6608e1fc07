"""The Atalante-like exoskeleton (optionally with a human inside) as a flat-foot model.

``build_model(subject)`` reads every number from ``atalante.yaml`` (conventions documented there), attaches the
human subject's segments (``hzd_core.human``) rigidly to the exoskeleton's, and returns the family's
:class:`~hzd_core.flat_foot.model.FlatFootModel` (18 coordinates: the floating base and 12 leg joints).
"""

from __future__ import annotations

import copy
from pathlib import Path
from types import MappingProxyType

import numpy as np
import yaml

from hzd_core import human
from hzd_core.flat_foot.model import (
    AXES,
    BASE_COORDINATES,
    JOINT_AXES,
    MIRRORED_JOINT_TYPES,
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
from hzd_core.models import MODEL_FILES, MODELS_DIR

MODEL_FILE = MODEL_FILES["atalante"]
URDF_FILE = MODELS_DIR / "atalante.urdf"      # the empty exoskeleton: build_model().urdf
JOINT_CHILD = {"hip_sagittal": "hip_sagittal_link", "hip_frontal": "hip_frontal_link", "hip_transverse": "thigh",
               "knee": "shank", "ankle_sagittal": "ankle_link", "ankle_frontal": "foot"}


# ====================================================================== building
def load_parameters(path: str | Path = MODEL_FILE) -> dict:
    with open(path) as handle:
        return yaml.safe_load(handle)


def build_model(subject: human.HumanSubject | None = None, *, parameters: dict | None = None) -> FlatFootModel:
    """The exoskeleton with ``subject`` strapped in (None: the empty exoskeleton)."""
    # A private copy: later changes to the caller's dict cannot reach the built model.
    parameters = load_parameters() if parameters is None else copy.deepcopy(parameters)
    lengths = _segment_lengths(parameters, subject)
    human_parts = human.segments(subject)
    bodies = _base_bodies(parameters, human_parts) + [
        body for leg in parameters["legs"] for body in _leg_bodies(parameters, leg, lengths, human_parts)
    ]
    coordinates = tuple(parameters["coordinates"])
    joint_names = tuple(body.joint for body in bodies if body.joint_type in ("prismatic", "revolute"))
    if joint_names != coordinates:
        raise ValueError(f"the tree's joints {joint_names} do not follow the yaml coordinates {coordinates}")
    sole = sole_geometry(parameters)
    return FlatFootModel(
        parameters=MappingProxyType(parameters),
        subject=subject,
        coordinates=coordinates,
        actuated=coordinates[len(BASE_COORDINATES):],
        bodies=tuple(bodies),
        actuators=tuple(_actuators(parameters)),
        relabel=read_only(relabel_matrix(coordinates)),
        contact_frames=contact_frame_map(parameters["legs"]),
        sole=MappingProxyType(sole),
        segment_lengths=MappingProxyType(lengths),
        human_segments=MappingProxyType(human_parts),
        model_file=str(MODEL_FILE),
    )


def _segment_lengths(parameters: dict, subject: human.HumanSubject | None) -> dict:
    """Exoskeleton thigh/shank tubes: the defaults, or adjusted to the subject's lengths."""
    geometry = parameters["geometry"]
    lengths = {"thigh": geometry["thigh_length"], "shank": geometry["shank_length"],
               "ankle_height": geometry["ankle_height"]}
    if subject is None:
        return lengths
    for segment in ("thigh", "shank"):
        value = getattr(subject, f"{segment}_length")
        low, high = geometry[f"{segment}_length_range"]
        if not low <= value <= high:
            raise ValueError(f"the subject's {segment} length {value:.3f} m is outside the exoskeleton's "
                             f"adjustment range {low}..{high} m")
        lengths[segment] = float(value)
    return lengths


def _actuators(parameters: dict):
    for leg in parameters["legs"]:
        for joint_type in parameters["joint_types"]:
            spec = parameters["joints"][joint_type]
            yield Actuator(
                joint=f"{leg}_{joint_type}",
                position=_mirrored_range(spec["range"], leg, joint_type),
                velocity=float(spec["velocity"]), torque=float(spec["torque"]),
                gear_ratio=float(spec["gear_ratio"]), torque_constant=float(spec["torque_constant"]),
                max_current=float(spec["max_current"]), rotor_inertia=float(spec["rotor_inertia"]),
            )


def _mirrored_range(right_range, leg: str, joint_type: str) -> tuple[float, float]:
    low, high = (float(value) for value in right_range)
    if leg == "left" and joint_type in MIRRORED_JOINT_TYPES:
        return (-high, -low)
    return (low, high)


def _base_bodies(parameters: dict, human_parts: dict) -> list[Body]:
    """world -> x -> y -> z -> roll -> pitch -> pelvis (yaw joint). Intermediate links are massless."""
    bodies, parent = base_chain()
    mass, com, inertia = _combine(_exo_segment(parameters, "pelvis", "left", None), _human_part(human_parts, "pelvis"))
    bodies.append(Body("pelvis", parent, "yaw", "revolute", AXES["z"], (0.0, 0.0, 0.0), mass, com, inertia))
    return bodies


def _leg_bodies(parameters: dict, leg: str, lengths: dict, human_parts: dict) -> list[Body]:
    side = -1.0 if leg == "right" else 1.0
    origins = {
        "hip_sagittal": (0.0, side * parameters["geometry"]["hip_half_width"], 0.0),
        "hip_frontal": (0.0, 0.0, 0.0),
        "hip_transverse": (0.0, 0.0, 0.0),
        "knee": (0.0, 0.0, -lengths["thigh"]),
        "ankle_sagittal": (0.0, 0.0, -lengths["shank"]),
        "ankle_frontal": (0.0, 0.0, 0.0),
    }
    bodies = []
    parent = "pelvis"
    for joint_type in parameters["joint_types"]:
        segment = JOINT_CHILD[joint_type]
        exo = _exo_segment(parameters, segment, leg, lengths.get(segment))
        mass, com, inertia = _combine(exo, _human_part(human_parts, segment))
        actuator_range = _mirrored_range(parameters["joints"][joint_type]["range"], leg, joint_type)
        name = f"{leg}_{segment}"
        bodies.append(Body(name, parent, f"{leg}_{joint_type}", "revolute", AXES[JOINT_AXES[joint_type]],
                           origins[joint_type], mass, com, inertia, limits=actuator_range))
        parent = name
    return bodies + sole_bodies(leg, parent, sole_geometry(parameters))


def _exo_segment(parameters: dict, segment: str, leg: str, length: float | None):
    """(mass, com, inertia) of an exoskeleton segment in its body frame, mirrored for the right leg."""
    spec = parameters["segments"][segment]
    outward = -1.0 if leg == "right" else 1.0
    com = np.array([spec["com"]["forward"], outward * spec["com"]["outward"], spec["com"]["up"]], dtype=float)
    if "com_fraction" in spec:
        com[2] -= spec["com_fraction"] * length
    return float(spec["mass"]), com, np.diag(np.asarray(spec["inertia"], dtype=float))


def _human_part(human_parts: dict, segment: str):
    for part in human_parts.values():
        if part.attached_to == segment:
            return part.mass, part.com, part.inertia
    return None


def _combine(first, second):
    """Two rigid bodies in one frame -> mass, COM, inertia about the combined COM (parallel axes)."""
    parts = [part for part in (first, second) if part is not None]
    mass = sum(part[0] for part in parts)
    com = sum(part[0] * np.asarray(part[1]) for part in parts) / mass
    inertia = np.zeros((3, 3))
    for part_mass, part_com, part_inertia in parts:
        offset = np.asarray(part_com) - com
        inertia += part_inertia + part_mass * (offset @ offset * np.eye(3) - np.outer(offset, offset))
    return float(mass), tuple(float(value) for value in com), tuple(tuple(float(v) for v in row) for row in inertia)
