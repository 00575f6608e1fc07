"""Checks of a recorded bag with an independent reader (mcap + mcap_ros2, the schemas embedded in the file):
does it open as a 3D replay?

* ``robot_description`` parses as a URDF with visual geometry (Pinocchio);
* ``/tf`` and ``/tf_static`` together cover every link of that URDF below its floating base, and REP 105's
  ``odom`` -> ``base_link`` (the floating base), each moving frame at 100 Hz or more; every frame carries the
  robot's frame prefix;
* the transforms agree with forward kinematics of the recorded joint states (``controller/state``, the
  same stamps) to 1e-6 (``odom`` is the URDF's root, ``base_link`` its floating-base link);
* ``odom`` carries the floating base at 100 Hz or more, in frames ``odom`` -> ``base_link``.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np
import pinocchio as pin
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

MIN_RATE_HZ = 100.0
ODOM_FRAME, BASE_FRAME = "odom", "base_link"


def read_bag(bag_dir: Path, namespace: str = "") -> dict[str, list]:
    """Decoded messages by topic (without the robot's namespace), in log order."""
    messages = defaultdict(list)
    own = {f"{namespace}/robot_description": "/robot_description", f"{namespace}/odom": "/odom",
           f"{namespace}/controller/state": "/controller/state", "/tf": "/tf", "/tf_static": "/tf_static"}
    for path in sorted(Path(bag_dir).glob("*.mcap")):
        with open(path, "rb") as handle:
            reader = make_reader(handle, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages(topics=list(own)):
                messages[own[channel.topic]].append(decoded)
    return messages


def _floating_base_chain(model, base_link: str) -> set[str]:
    """The URDF's links from its root to the floating-base link: tf carries them as odom -> base_link."""
    chain, frame = set(), model.frames[model.getFrameId(base_link)]
    while True:
        chain.add(frame.name)
        if frame.parentFrame == 0 or frame.parentFrame == model.getFrameId(frame.name):
            return chain
        frame = model.frames[frame.parentFrame]


def _stamp(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _rate(stamps: list[int]) -> float:
    if len(stamps) < 2:
        return 0.0
    return (len(stamps) - 1) / ((max(stamps) - min(stamps)) * 1e-9)


def _urdf_frame(frame: str, prefix: str, root: str, base_link: str) -> str:
    assert frame.startswith(prefix), f"frame {frame!r} lacks the prefix {prefix!r}"
    name = frame[len(prefix):]
    return {ODOM_FRAME: root, BASE_FRAME: base_link}.get(name, name)


def check_robot_view(bag_dir: Path, *, base_link: str, frame_prefix: str = "", namespace: str = "") -> dict:
    """Assert the bag shows the robot in 3D; returns what was measured."""
    messages = read_bag(bag_dir, namespace)
    assert len(messages["/robot_description"]) == 1, "no robot_description in the bag"
    urdf = messages["/robot_description"][0].data
    model = pin.buildModelFromXML(urdf)
    visuals = pin.buildGeomFromUrdfString(model, urdf, pin.GeometryType.VISUAL)
    assert visuals.ngeoms >= 5, f"the URDF draws only {visuals.ngeoms} shapes"
    links = {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    root = model.frames[1].name if model.frames[0].name == "universe" else model.frames[0].name

    def frame(name: str) -> str:
        return _urdf_frame(name, frame_prefix, root, base_link)

    moving_stamps = defaultdict(list)
    by_stamp = defaultdict(dict)
    for message in messages["/tf"]:
        for transform in message.transforms:
            if not transform.child_frame_id.startswith(frame_prefix):
                continue                      # another robot's frames on the shared /tf
            moving_stamps[transform.child_frame_id].append(_stamp(transform.header))
            by_stamp[_stamp(transform.header)][transform.child_frame_id] = transform
    static = {t.child_frame_id for message in messages["/tf_static"] for t in message.transforms
              if t.child_frame_id.startswith(frame_prefix)}
    base_edge = f"{frame_prefix}{BASE_FRAME}"
    assert base_edge in moving_stamps, f"no {frame_prefix}{ODOM_FRAME} -> {base_edge} in tf"
    floating = _floating_base_chain(model, base_link)
    covered = {frame(name) for name in set(moving_stamps) | static} | floating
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
            parent = data.oMf[model.getFrameId(frame(transform.header.frame_id))]
            expected = parent.actInv(data.oMf[model.getFrameId(frame(child))])
            t, r = transform.transform.translation, transform.transform.rotation
            measured = pin.XYZQUATToSE3(np.array([t.x, t.y, t.z, r.x, r.y, r.z, r.w]))
            worst = max(worst, float(np.linalg.norm(pin.log6(expected.actInv(measured)).vector)))
        compared += 1
    assert compared >= 50, f"only {compared} tf messages matched a recorded joint state"
    assert worst < 1e-6, f"tf differs from forward kinematics of the joint states by {worst:.2e}"

    odometry = messages["/odom"]
    assert odometry and {(m.header.frame_id, m.child_frame_id) for m in odometry} == {
        (f"{frame_prefix}{ODOM_FRAME}", base_edge)}, {(m.header.frame_id, m.child_frame_id) for m in odometry[:1]}
    odometry_rate = _rate([_stamp(m.header) for m in odometry])
    assert odometry_rate >= MIN_RATE_HZ, f"odometry at {odometry_rate:.0f} Hz"
    return {"links": len(links), "visuals": visuals.ngeoms, "tf_rate_hz": slowest, "compared": compared,
            "worst_error": worst, "odometry_rate_hz": odometry_rate}


def check_tf_tree(parents: dict[str, set[str]], urdf: str, *, frame_prefix: str, base_link: str) -> None:
    """Assert that the tf edges seen (child -> parents) hold one complete tree for the robot with
    ``frame_prefix``: rooted at its ``odom``, every URDF link below the floating base in it under the
    prefix, one parent per frame, and nothing of it named without the prefix."""
    model = pin.buildModelFromXML(urdf)
    links = {frame.name for frame in model.frames if frame.type == pin.FrameType.BODY}
    expected = {f"{frame_prefix}{name}" for name in links - _floating_base_chain(model, base_link)}
    expected |= {f"{frame_prefix}{BASE_FRAME}"}
    own = {child: found for child, found in parents.items() if child.startswith(frame_prefix)}
    assert expected <= set(own), f"{frame_prefix}: tf never carries {sorted(expected - set(own))}"
    several = {child: found for child, found in own.items() if len(found) != 1}
    assert not several, f"{frame_prefix}: frames with more than one parent: {several}"
    odom = f"{frame_prefix}{ODOM_FRAME}"
    for child in expected:
        frame, seen = child, set()
        while frame != odom:
            assert frame in own and frame not in seen, f"{child} does not reach {odom} (stuck at {frame})"
            seen.add(frame)
            frame = next(iter(own[frame]))
            assert frame.startswith(frame_prefix), f"{child}'s chain leaves {frame_prefix!r} at {frame}"
