"""A planar biped nobody here modelled, written into a folder as a user would bring it: a five-link URDF (its own
masses, lengths, COM offsets and joint names; hips below and ahead of the base frame; a left leg whose frame is
turned half a turn; knees about -y; a toe mass lumped into the shin) and the robot file over it
(docs/robots.md). Shared by the robot-file tests of hzd_core and the ROS graph."""

from pathlib import Path

import numpy as np
import yaml

NAME = "tmpwalker"
HIP = (0.02, -0.05)                  # hips in the base frame (forward, up): not at its origin
TORSO = {"mass": 8.0, "com": (0.02, 0.0, 0.18), "inertia": (0.3, 0.25, 0.1)}
THIGH = {"mass": 2.5, "length": 0.35, "com": (0.0, 0.01, -0.13), "inertia": (0.05, 0.04, 0.01)}
SHIN = {"mass": 1.2, "length": 0.38, "com": (0.0, 0.0, -0.16), "inertia": (0.02, 0.015, 0.005)}
TOE_MASS = 0.1
RIGHT_KNEE, LEFT_KNEE = 'lower="-1.5" upper="0.0"', 'lower="0.0" upper="1.5"'   # both flex the foot backward


def inertial(mass, com, inertia, ixy=0.0):
    (x, y, z), (ixx, iyy, izz) = com, inertia
    return (f'<inertial><origin xyz="{x} {y} {z}" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>')


def _leg(prefix, side, yaw, knee_range, thigh, knee_axis, forward=1.0):
    return f"""
  <link name="{prefix}_thigh">{inertial(thigh["mass"], thigh["com"], thigh["inertia"], ixy=0.002)}</link>
  <joint name="{prefix}_hip" type="revolute"><parent link="body"/><child link="{prefix}_thigh"/>
    <origin xyz="{forward * HIP[0]} {forward * side} {HIP[1]}" rpy="0 0 {yaw}"/><axis xyz="0 1 0"/>
    <limit lower="-1.5" upper="1.5" effort="120" velocity="9"/></joint>
  <link name="{prefix}_shin">{inertial(SHIN["mass"], SHIN["com"], SHIN["inertia"])}</link>
  <joint name="{prefix}_knee" type="revolute"><parent link="{prefix}_thigh"/><child link="{prefix}_shin"/>
    <origin xyz="0 0 {-thigh['length']}" rpy="0 0 0"/><axis xyz="{knee_axis}"/>
    <limit {knee_range} effort="100" velocity="9"/></joint>
  <link name="{prefix}_toe">{inertial(TOE_MASS, (0, 0, 0), (1e-5, 1e-5, 1e-5))}</link>
  <joint name="{prefix}_toe_fixed" type="fixed"><parent link="{prefix}_shin"/><child link="{prefix}_toe"/>
    <origin xyz="0 0 {-SHIN['length']}" rpy="0 0 0"/></joint>"""


def walker_urdf(*, left_thigh=None, left_knee_axis="0 -1 0", knees=(RIGHT_KNEE, LEFT_KNEE), extra="", turned=False):
    """A five-link planar biped's URDF text; the keywords change one thing for the refusal tests. ``turned``: the
    same robot facing -x of its base frame (everything on the base turned half a turn about z)."""
    forward, yaw = (-1.0, np.pi) if turned else (1.0, 0.0)
    right = _leg("r", -0.1, yaw, knees[0], THIGH, "0 -1 0", forward)
    left = _leg("l", 0.1, yaw + np.pi, knees[1], left_thigh or THIGH, left_knee_axis, forward)
    x, y, z = TORSO["com"]
    torso = inertial(TORSO["mass"], (forward * x, forward * y, z), TORSO["inertia"])
    return (f'<?xml version="1.0"?>\n<robot name="walker">\n  <link name="body">{torso}</link>{right}{left}{extra}'
            '\n</robot>\n')


def robot_file_data(name=NAME):
    return {"name": name, "label": "A walker of this test", "family": "planar_point_foot", "urdf": "walker.urdf",
            "base_link": "body", "stance_leg": "right",
            "legs": {"right": {"hip": "r_hip", "knee": "r_knee", "foot": "r_toe"},
                     "left": {"hip": "l_hip", "knee": "l_knee", "foot": "l_toe"}},
            "transmission": {"gear_ratio": 30.0, "rotor_inertia": 2.0e-4},
            "controller": {"kp": 200.0, "kd": 20.0}}


def write_robot(folder: Path, data=None, urdf_text=None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    data = robot_file_data() if data is None else data
    (folder / "walker.urdf").write_text(walker_urdf() if urdf_text is None else urdf_text)
    path = folder / "walker.robot.yaml"
    path.write_text(yaml.safe_dump(data))
    return path
