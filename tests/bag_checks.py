"""Checks of a recorded bag with an independent reader (mcap + mcap_ros2, the schemas embedded in the file):
does it open as a 3D replay (issue 15)?

* ``robot_description`` parses as a URDF with visual geometry (Pinocchio);
* ``/tf`` and ``/tf_static`` together cover every link of that URDF, each moving link at 100 Hz or more;
* the transforms agree with forward kinematics of the recorded joint states (``controller/state``, the
  same stamps) to 1e-6;
* ``odom`` carries the floating base at 100 Hz or more.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pinocchio as pin
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

MIN_RATE_HZ = 100.0


def read_bag(bag_dir: Path) -> dict[str, list]:
    """Decoded messages by topic, in log order."""
    messages = defaultdict(list)
    for path in sorted(Path(bag_dir).glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages(
                    topics=["/robot_description", "/tf", "/tf_static", "/odom", "/controller/state"]):
                messages[channel.topic].append(decoded)
    return messages


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _rate(stamps: list[int]) -> float:
    if len(stamps) < 2:
        return 0.0
    return (len(stamps) - 1) / ((max(stamps) - min(stamps)) * 1e-9)


def check_robot_view(bag_dir: Path, *, base_link: str) -> dict:
    """Assert the bag shows the robot in 3D; returns what was measured."""
    messages = read_bag(bag_dir)
    assert len(messages["/robot_description"]) == 1, "no robot_description in the bag"
    urdf = messages["/robot_description"][0].data
    model = pin.buildModelFromXML(urdf)
    visuals = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL)
    assert visuals.ngeoms >= 5, f"the URDF draws only {visuals.ngeoms} shapes"
    links = {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    root = model.frames[1].name if model.frames[0].name == "universe" else model.frames[0].name

    moving_stamps = defaultdict(list)
    by_stamp = defaultdict(dict)
    for message in messages["/tf"]:
        for transform in message.transforms:
            moving_stamps[transform.child_frame_id].append(_stamp(transform.header))
            by_stamp[_stamp(transform.header)][transform.child_frame_id] = transform
    static = {t.child_frame_id for message in messages["/tf_static"] for t in message.transforms}
    covered = set(moving_stamps) | static | {root}
    assert links <= covered, f"tf never carries {sorted(links - covered)}"
    slowest = min(_rate(stamps) for stamps in moving_stamps.values())
    assert slowest >= MIN_RATE_HZ, f"tf at {slowest:.0f} Hz"

    # forward kinematics of the recorded joint states, at the stamps tf carries
    data = model.createData()
    compared, worst = 0, 0.0
    for state in messages["/controller/state"]:
        transforms = by_stamp.get(_stamp(state.header))
        if not transforms:
            continue
        q = np.zeros(model.nq)
        for name, value in zip(state.name, state.position, strict=True):
            q[model.joints[model.getJointId(name)].idx_q] = value
        pin.framesForwardKinematics(model, data, q)
        for child, transform in transforms.items():
            parent = data.oMf[model.getFrameId(transform.header.frame_id)]
            expected = parent.actInv(data.oMf[model.getFrameId(child)])
            t, r = transform.transform.translation, transform.transform.rotation
            measured = pin.XYZQUATToSE3(np.array([t.x, t.y, t.z, r.x, r.y, r.z, r.w]))
            worst = max(worst, float(np.linalg.norm(pin.log6(expected.actInv(measured)).vector)))
        compared += 1
    assert compared >= 50, f"only {compared} tf messages matched a recorded joint state"
    assert worst < 1e-6, f"tf differs from forward kinematics of the joint states by {worst:.2e}"

    odometry = messages["/odom"]
    assert odometry and {m.child_frame_id for m in odometry} == {base_link}
    odometry_rate = _rate([_stamp(m.header) for m in odometry])
    assert odometry_rate >= MIN_RATE_HZ, f"odometry at {odometry_rate:.0f} Hz"
    return {"links": len(links), "visuals": visuals.ngeoms, "tf_rate_hz": slowest, "compared": compared,
            "worst_error": worst, "odometry_rate_hz": odometry_rate}
