"""What RViz and Foxglove need to draw a walking robot: robot_description, tf, tf_static and odometry.

``RobotView`` takes the robot's URDF (with visual geometry) and the order of the measured coordinates;
``publish(stamp, q, dq)`` computes forward kinematics with Pinocchio from the URDF itself and publishes

* ``robot_description`` (``std_msgs/String``, reliable, transient local: a late subscriber and every bag
  get it) once, at construction;
* ``/tf_static``: every fixed joint (feet, sole frames) and ``base_link`` -> the URDF's floating-base
  link (identity), once, transient local;
* ``/tf`` (``tf2_msgs/TFMessage``): ``odom`` -> ``base_link`` (REP 105: the floating base in the odometry
  frame, which is the URDF's root), then parent link -> child link for every movable joint below the
  floating base. The URDF's virtual base joints (x, z, pitch for a planar robot) are the odom ->
  base_link edge and are not published again, so that every frame has one parent;
* ``odom`` (``nav_msgs/Odometry``): ``odom`` -> ``base_link``, twist in ``base_link`` (nav_msgs).

Every frame name carries ``frame_prefix`` (robot_state_publisher's parameter): two robots under
``/r1`` and ``/r2`` publish ``r1/odom``, ``r1/base_link``, ``r1/torso``, ... on the global ``/tf``.
Joint names of the URDF are the ``JointState`` names of the stack, so a tool that runs its own
robot_state_publisher on ``joint_states`` draws the same robot.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Transform, TransformStamped, Vector3
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


@dataclass(frozen=True)
class UrdfJoint:
    name: str
    kind: str
    parent: str
    child: str


def urdf_joints(urdf: str) -> list[UrdfJoint]:
    root = ElementTree.fromstring(urdf)
    return [UrdfJoint(joint.get("name"), joint.get("type"), joint.find("parent").get("link"),
                      joint.find("child").get("link")) for joint in root.iter("joint")]


def floating_base_chain(joints, base_link: str) -> set[str]:
    """The links from the URDF's root down to ``base_link`` (both included)."""
    parent_of = {joint.child: joint.parent for joint in joints}
    chain = {base_link}
    link = base_link
    while link in parent_of:
        link = parent_of[link]
        chain.add(link)
    return chain


def prefixed(prefix: str, frame: str) -> str:
    return f"{prefix}{frame}"


def urdf_root(urdf: str) -> str:
    """The link that is nobody's child."""
    root = ElementTree.fromstring(urdf)
    children = {joint.find("child").get("link") for joint in root.iter("joint")}
    roots = [link.get("name") for link in root.iter("link") if link.get("name") not in children]
    if len(roots) != 1:
        raise ValueError(f"a URDF needs exactly one root link, found {roots}")
    return roots[0]


ODOM_FRAME = "odom"
BASE_FRAME = "base_link"


class RobotView:
    def __init__(self, node, urdf: str, coordinate_names, *, base_link: str, odom_topic: str = "odom",
                 frame_prefix: str = ""):
        self.urdf = urdf
        self.model = pin.buildModelFromXML(urdf)
        self.data = self.model.createData()
        self.root = urdf_root(urdf)
        self.base_link = base_link
        self.prefix = frame_prefix
        self.odom_frame, self.base_frame = prefixed(frame_prefix, ODOM_FRAME), prefixed(frame_prefix, BASE_FRAME)
        self._q_index = self._pinocchio_indices(coordinate_names)
        joints = urdf_joints(urdf)
        self._frame = {name: self.model.getFrameId(name) for name in self._links(joints)}
        if base_link not in self._frame:
            raise ValueError(f"base link {base_link!r} is not a link of the URDF")
        above_base = floating_base_chain(joints, base_link)
        self.moving = [joint for joint in joints if joint.kind != "fixed" and joint.child not in above_base]
        self.fixed = [joint for joint in joints if joint.kind == "fixed" and joint.child not in above_base]
        node.create_publisher(String, "robot_description", LATCHED).publish(String(data=urdf))
        self._static = node.create_publisher(TFMessage, "/tf_static", LATCHED)
        self._tf = node.create_publisher(TFMessage, "/tf", 10)
        self._odometry = node.create_publisher(Odometry, odom_topic, 10)
        self._tf_message: TFMessage | None = None
        self._publish_static()

    def _pinocchio_indices(self, coordinate_names) -> np.ndarray:
        """Pinocchio's q index of each measured coordinate (one joint per coordinate, same name)."""
        names = list(coordinate_names)
        if self.model.nq != len(names):
            raise ValueError(f"the URDF has {self.model.nq} coordinates, the state {len(names)}: {names}")
        missing = [name for name in names if not self.model.existJointName(name)]
        if missing:
            raise ValueError(f"the URDF has no joints named {missing}")
        return np.array([self.model.joints[self.model.getJointId(name)].idx_q for name in names])

    @staticmethod
    def _links(joints) -> list[str]:
        return sorted({joint.parent for joint in joints} | {joint.child for joint in joints})

    def _configuration(self, values) -> np.ndarray:
        out = np.zeros(self.model.nq)
        out[self._q_index] = values
        return out

    # ------------------------------------------------------------ publishing
    def _publish_static(self) -> None:
        pin.framesForwardKinematics(self.model, self.data, pin.neutral(self.model))
        stamp = Time()
        transforms = [self._transform(stamp, joint) for joint in self.fixed]
        if self.base_link != BASE_FRAME:
            transforms.append(self._stamped(stamp, self.base_frame, prefixed(self.prefix, self.base_link),
                                            _transform(pin.SE3.Identity())))
        self._static.publish(TFMessage(transforms=transforms))

    def publish(self, stamp: Time, q, dq) -> None:
        """tf of every movable joint and the base's odometry for the measured ``q``, ``dq``."""
        q_pin, v_pin = self._configuration(q), self._configuration(dq)
        pin.forwardKinematics(self.model, self.data, q_pin, v_pin)
        pin.updateFramePlacements(self.model, self.data)
        base = self.data.oMf[self._frame[self.base_link]]
        if self._tf_message is None:          # built once, then only its numbers change (it runs at 125 Hz)
            self._tf_message = TFMessage(transforms=[self._stamped(stamp, self.odom_frame, self.base_frame,
                                                                   _transform(base))]
                                         + [self._transform(stamp, joint) for joint in self.moving])
        else:
            odometry, *links = self._tf_message.transforms
            odometry.header.stamp = stamp
            _set_transform(odometry.transform, base)
            for joint, message in zip(self.moving, links, strict=True):
                message.header.stamp = stamp
                _set_transform(message.transform, self._relative(joint))
        self._tf.publish(self._tf_message)
        self._odometry.publish(self._odometry_message(stamp))

    def _relative(self, joint: UrdfJoint) -> pin.SE3:
        return self.data.oMf[self._frame[joint.parent]].actInv(self.data.oMf[self._frame[joint.child]])

    def _transform(self, stamp: Time, joint: UrdfJoint) -> TransformStamped:
        return self._stamped(stamp, prefixed(self.prefix, joint.parent), prefixed(self.prefix, joint.child),
                             _transform(self._relative(joint)))

    @staticmethod
    def _stamped(stamp: Time, parent: str, child: str, transform: Transform) -> TransformStamped:
        message = TransformStamped(transform=transform)
        message.header.stamp = stamp
        message.header.frame_id = parent
        message.child_frame_id = child
        return message

    def _odometry_message(self, stamp: Time) -> Odometry:
        frame = self._frame[self.base_link]
        placement = self.data.oMf[frame]
        velocity = pin.getFrameVelocity(self.model, self.data, frame, pin.ReferenceFrame.LOCAL)
        message = Odometry()
        message.header.stamp = stamp
        message.header.frame_id = self.odom_frame
        message.child_frame_id = self.base_frame
        pose = _transform(placement)
        message.pose.pose.position.x, message.pose.pose.position.y, message.pose.pose.position.z = (
            pose.translation.x, pose.translation.y, pose.translation.z)
        message.pose.pose.orientation = pose.rotation
        message.twist.twist.linear = _vector(velocity.linear)
        message.twist.twist.angular = _vector(velocity.angular)
        return message


def _vector(values) -> Vector3:
    x, y, z = (float(value) for value in values)
    return Vector3(x=x, y=y, z=z)


def _transform(placement: pin.SE3) -> Transform:
    x, y, z, w = (float(value) for value in pin.Quaternion(placement.rotation).coeffs())   # Eigen order: x y z w
    return Transform(translation=_vector(placement.translation), rotation=Quaternion(x=x, y=y, z=z, w=w))


def _set_transform(transform: Transform, placement: pin.SE3) -> None:
    """Write ``placement`` into an existing message (no new message objects)."""
    translation, rotation = transform.translation, transform.rotation
    translation.x, translation.y, translation.z = (float(value) for value in placement.translation)
    rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in pin.Quaternion(placement.rotation).coeffs())
