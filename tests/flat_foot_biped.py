"""A 3D biped on flat feet nobody here modelled, written into a folder as a user would bring it: its own URDF (a
37.6 kg robot on 0.32 m segments; hip joints frontal, sagittal, then transverse along the leg; a chest above the
pelvis on a waist joint the robot file leaves out, so it is locked; products of inertia on the pelvis, chest,
thighs and feet; the sole a fixed link under the ankle and 2 cm ahead of it) and the robot file over it
(docs/robots.md). The flat-foot robot-file tests build on it."""

from pathlib import Path

import yaml

NAME = "strider"
URDF_FILE = "strider.urdf"
ROBOT_FILE = "strider.robot.yaml"
SIDES = {"right": ("r", -1.0), "left": ("l", 1.0)}
# one leg's numbers (the right leg's; the left is its mirror image unless a test changes one side)
SHAPE = {"pelvis_mass": 9.0, "torso_mass": 12.0, "hip_link_mass": 0.7, "thigh_mass": 3.6, "shank_mass": 2.1,
         "ankle_link_mass": 0.3, "foot_mass": 0.9, "thigh_length": 0.32, "shank_length": 0.32,
         "hip_half_width": 0.09, "hip_drop": 0.07, "ankle_height": 0.06, "knee_rpy": "0 0 0", "knee_axis": "0 1 0"}
# (lower, upper) of the right leg; the left's frontal and transverse ranges are these mirrored
RANGES = {"hip_roll": (-0.6, 0.4), "hip_pitch": (-1.6, 0.6), "hip_yaw": (-0.5, 0.3), "knee_pitch": (0.0, 2.2),
          "ankle_pitch": (-1.0, 0.8), "ankle_roll": (-0.4, 0.4)}
MIRRORED = ("hip_roll", "hip_yaw", "ankle_roll")
PELVIS_COM = (0.0, 0.0, 0.02)
CHEST_COM = (0.02, 0.0, 0.16)          # in the chest's frame, which the waist joint puts WAIST_HEIGHT above the pelvis
WAIST_HEIGHT = 0.08
SOLE_AHEAD = 0.02                      # the sole frame ahead of the ankle (m)
EFFORTS = {"hip_roll": 120.0, "hip_pitch": 140.0, "hip_yaw": 80.0, "knee_pitch": 160.0, "ankle_pitch": 110.0,
           "ankle_roll": 70.0}
ROLES = {"hip_frontal": "hip_roll", "hip_sagittal": "hip_pitch", "hip_transverse": "hip_yaw", "knee": "knee_pitch",
         "ankle_sagittal": "ankle_pitch", "ankle_frontal": "ankle_roll"}


def inertial(mass, com, inertia, products=(0.0, 0.0, 0.0)) -> str:
    (x, y, z), (ixx, iyy, izz), (ixy, ixz, iyz) = com, inertia, products
    return (f'<inertial><origin xyz="{x} {y} {z}" rpy="0 0 0"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial>')


def _joint(name, parent, child, xyz, axis, *, rpy="0 0 0", limits=(-1.0, 1.0), effort=100.0) -> str:
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}" rpy="{rpy}"/><axis xyz="{axis}"/>'
            f'<limit lower="{limits[0]}" upper="{limits[1]}" effort="{effort}" velocity="8.0"/></joint>')


def _range(joint: str, side: float) -> tuple[float, float]:
    low, high = RANGES[joint]
    return (-high, -low) if side > 0 and joint in MIRRORED else (low, high)


def _leg(leg: str, shape: dict) -> str:
    """One leg: its links (y of COMs and the y-products of inertia mirrored on the left) and joints."""
    p, side = SIDES[leg]
    links = {
        "hip_roll_link": inertial(shape["hip_link_mass"], (-0.01, side * 0.02, 0.0), (0.001, 0.0012, 0.001)),
        "hip_pitch_link": inertial(shape["hip_link_mass"], (0.0, 0.0, -0.02), (0.0012, 0.001, 0.001)),
        "upper_leg": inertial(shape["thigh_mass"], (0.0, side * 0.01, -0.4 * shape["thigh_length"]),
                              (0.04, 0.042, 0.008), (side * 0.001, 0.002, side * 0.0015)),
        "lower_leg": inertial(shape["shank_mass"], (0.005, 0.0, -0.42 * shape["shank_length"]),
                              (0.02, 0.021, 0.004)),
        "ankle_cross": inertial(shape["ankle_link_mass"], (0.0, 0.0, 0.0), (0.0003, 0.0003, 0.0003)),
        "foot_plate": inertial(shape["foot_mass"], (0.03, 0.0, -0.7 * shape["ankle_height"]),
                               (0.002, 0.005, 0.006), (0.0, 0.0005, 0.0)),
        "sole": "",
    }
    hip = f"0.0 {side * shape['hip_half_width']} {-shape['hip_drop']}"
    chain = [("hip_roll", "hips", "hip_roll_link", hip, "1 0 0", "0 0 0"),
             ("hip_pitch", f"{p}_hip_roll_link", "hip_pitch_link", "0 0 0", "0 1 0", "0 0 0"),
             ("hip_yaw", f"{p}_hip_pitch_link", "upper_leg", "0 0 0", "0 0 1", "0 0 0"),
             ("knee_pitch", f"{p}_upper_leg", "lower_leg", f"0 0 {-shape['thigh_length']}", shape["knee_axis"],
              shape["knee_rpy"]),
             ("ankle_pitch", f"{p}_lower_leg", "ankle_cross", f"0 0 {-shape['shank_length']}", "0 1 0", "0 0 0"),
             ("ankle_roll", f"{p}_ankle_cross", "foot_plate", "0 0 0", "1 0 0", "0 0 0")]
    text = "".join(f'\n  <link name="{p}_{link}">{body}</link>' for link, body in links.items())
    for joint, parent, child, xyz, axis, rpy in chain:
        text += "\n  " + _joint(f"{p}_{joint}", parent, f"{p}_{child}", xyz, axis, rpy=rpy,
                                limits=_range(joint, side), effort=EFFORTS[joint])
    sole = f'{SOLE_AHEAD} 0 {-shape["ankle_height"]}'
    return text + (f'\n  <joint name="{p}_sole_weld" type="fixed"><parent link="{p}_foot_plate"/>'
                   f'<child link="{p}_sole"/><origin xyz="{sole}" rpy="0 0 0"/></joint>')


def biped_urdf(*, right=None, left=None, extra="", **shape) -> str:
    """The biped's URDF text: ``shape`` changes SHAPE's numbers on both legs, ``right``/``left`` on one leg only
    (the refusal tests' asymmetric or rotated legs), ``extra`` is appended inside <robot>."""
    unknown = sorted(set(shape) - set(SHAPE))
    if unknown:
        raise TypeError(f"biped_urdf: unknown shape keys {unknown} (known: {', '.join(SHAPE)})")
    both = {**SHAPE, **shape}
    pelvis = inertial(both["pelvis_mass"], PELVIS_COM, (0.06, 0.04, 0.07), (0.0, 0.004, 0.0))
    chest = inertial(both["torso_mass"], CHEST_COM, (0.2, 0.16, 0.09), (0.0, -0.01, 0.0))
    waist = _joint("waist_yaw", "hips", "chest", f"0 0 {WAIST_HEIGHT}", "0 0 1", limits=(-0.8, 0.8), effort=60.0)
    legs = _leg("right", {**both, **(right or {})}) + _leg("left", {**both, **(left or {})})
    return (f'<?xml version="1.0"?>\n<robot name="strider">\n  <link name="hips">{pelvis}</link>\n'
            f'  <link name="chest">{chest}</link>\n  {waist}{legs}{extra}\n</robot>\n')


def robot_file_data(name=NAME, *, waist=None) -> dict:
    """The robot file: every leg joint by role, the soles, the transmission and gains it walks with. ``waist``:
    the angle the chest is locked at (absent: the URDF's zero)."""
    legs = {leg: {**{role: f"{p}_{joint}" for role, joint in ROLES.items()}, "sole_frame": f"{p}_sole"}
            for leg, (p, _) in SIDES.items()}
    data = {"name": name, "label": "A flat-foot biped of this test", "family": "flat_foot_3d", "urdf": URDF_FILE,
            "base_link": "hips", "legs": legs, "sole": {"length": 0.2, "width": 0.1},
            "transmission": {"gear_ratio": 100.0, "rotor_inertia": 1.0e-5},
            "controller": {"kp": 1000.0, "kd": 50.0, "blend_fraction": 0.1}}
    if waist is not None:
        data["locked"] = {"waist_yaw": waist}
    return data


def write_biped(folder: Path, data=None, urdf_text=None, **shape) -> Path:
    """The URDF (``urdf_text``, else :func:`biped_urdf` of ``shape``) and the robot file (``data``, else
    :func:`robot_file_data`) in ``folder``; the robot file's path."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / URDF_FILE).write_text(biped_urdf(**shape) if urdf_text is None else urdf_text)
    path = folder / ROBOT_FILE
    path.write_text(yaml.safe_dump(robot_file_data() if data is None else data, sort_keys=False))
    return path

