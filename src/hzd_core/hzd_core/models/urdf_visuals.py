"""Visual geometry for the robots' URDFs: simple primitives sized from each model's own numbers.

RViz and Foxglove draw a URDF's ``<visual>`` elements; the dynamics never read them. Each robot's URDF
writer calls these helpers, so a robot looks like its parameter file says it is (segment lengths, sole
size, hip width), without meshes. Colours are named materials declared once per file (``materials()``).
"""

from __future__ import annotations

import math

COLOURS = {
    "frame": "0.25 0.35 0.55 1",      # robot links
    "joint": "0.85 0.55 0.15 1",      # feet, hubs
    "boom": "0.6 0.6 0.6 1",
    "wearer": "0.93 0.76 0.62 1",     # the human inside an exoskeleton
}


def materials() -> list[str]:
    return [f'  <material name="{name}"><color rgba="{rgba}"/></material>' for name, rgba in COLOURS.items()]


def _xyz(values) -> str:
    return " ".join(repr(float(value)) for value in values)


def _visual(origin, rpy, geometry: str, material: str) -> str:
    return (f'<visual><origin xyz="{_xyz(origin)}" rpy="{_xyz(rpy)}"/><geometry>{geometry}</geometry>'
            f'<material name="{material}"/></visual>')


def cylinder_between(start, end, radius: float, material: str = "frame") -> str:
    """A cylinder from ``start`` to ``end`` (link frame); nothing for a zero length."""
    d = [float(b) - float(a) for a, b in zip(start, end, strict=True)]
    length = math.sqrt(sum(value * value for value in d))
    if length < 1e-9:
        return ""
    # URDF rotates a cylinder's +z by R = Ry(pitch) Rx(roll): R e_z = (sin p cos r, -sin r, cos p cos r)
    roll = math.atan2(-d[1], math.hypot(d[0], d[2]))
    pitch = math.atan2(d[0], d[2])
    centre = [(float(a) + float(b)) / 2 for a, b in zip(start, end, strict=True)]
    return _visual(centre, (roll, pitch, 0.0), f'<cylinder radius="{radius!r}" length="{length!r}"/>', material)


def box(centre, size, material: str = "frame") -> str:
    return _visual(centre, (0.0, 0.0, 0.0), f'<box size="{_xyz(size)}"/>', material)


def sphere(centre, radius: float, material: str = "joint") -> str:
    return _visual(centre, (0.0, 0.0, 0.0), f'<sphere radius="{radius!r}"/>', material)
