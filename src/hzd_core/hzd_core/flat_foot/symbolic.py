"""The exoskeleton's rigid-body dynamics and sole kinematics as CasADi functions (for the 3D gait NLP).

``pinocchio.casadi`` is not available in this environment, so the equations are built here from
the same body tree (:class:`hzd_core.atalante.model.FlatFootModel.bodies`) that Pinocchio and
MuJoCo are generated from, and checked against Pinocchio by ``test_atalante_symbolic.py``:

* ``rnea(q, dq, ddq)``: inverse dynamics ``M(q) ddq + h(q, dq)`` by the recursive Newton-Euler
  algorithm in body frames (gravity as a base acceleration), armature included;
* ``mass_matrix(q)``: ``M``, the exact Jacobian of the RNEA with respect to ``ddq`` (it is linear
  in ``ddq``); ``bias(q, dq)``: ``h = C(q, dq) dq + G(q)``, the RNEA at ``ddq = 0``;
* ``frame_position(q)`` / ``frame_rotation(q)`` of the sole frames, and ``sole_jacobian(q)``: the
  6 x 18 Jacobian of a sole frame, rows (linear velocity in the world, angular velocity in the
  world) = Pinocchio's LOCAL_WORLD_ALIGNED convention;
* ``impact(sole)``: the plastic impact of a flat sole (paper eq. 5 with the 6D sole constraint),
  ``[M, -J^T; J, 0] [dq+; Lambda] = [M dq-; 0]``, before any relabelling
  (:class:`hzd_core.impact.PlasticImpact`, the one impact every robot uses).

Every tree frame is parallel to its parent's when its joint is at zero, and joint axes are unit
x, y or z of the joint frame (``atalante.yaml``), so a joint's rotation is an elementary one.
Build once (``AtalanteSymbolic(model)``), call the ``casadi.Function`` objects many times.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from hzd_core.flat_foot.model import FlatFootModel
from hzd_core.impact import PlasticImpact

GRAVITY_DIRECTION = np.array([0.0, 0.0, -1.0])


def _elementary_rotation(axis: np.ndarray, angle):
    """Rotation matrix (SX) of ``angle`` about the unit x, y or z ``axis``."""
    c, s = ca.cos(angle), ca.sin(angle)
    k = int(np.argmax(np.abs(axis)))
    if k == 0:
        return ca.vertcat(ca.horzcat(1, 0, 0), ca.horzcat(0, c, -s), ca.horzcat(0, s, c))
    if k == 1:
        return ca.vertcat(ca.horzcat(c, 0, s), ca.horzcat(0, 1, 0), ca.horzcat(-s, 0, c))
    return ca.vertcat(ca.horzcat(c, -s, 0), ca.horzcat(s, c, 0), ca.horzcat(0, 0, 1))


@dataclass(frozen=True)
class _Joint:
    body: str
    parent: str
    index: int                 # in q
    revolute: bool
    axis: np.ndarray
    offset: np.ndarray         # joint origin in the parent body's frame
    mass: float
    com: np.ndarray
    inertia: np.ndarray
    armature: float


class AtalanteSymbolic:
    """CasADi functions of one built model (the model is immutable, so are these)."""

    def __init__(self, model: FlatFootModel):
        self.model = model
        self.nq = model.nq
        armature = {actuator.joint: actuator.armature for actuator in model.actuators}
        self._joints = [
            _Joint(body.name, body.parent, model.coordinates.index(body.joint), body.joint_type == "revolute",
                   np.array(body.axis), np.array(body.joint_origin), body.mass, np.array(body.com),
                   np.array(body.inertia), armature.get(body.joint, 0.0))
            for body in model.bodies if body.joint_type in ("prismatic", "revolute")
        ]
        self._frames = {body.name: body for body in model.bodies if body.joint_type == "fixed"}
        q, dq, ddq = (ca.SX.sym(name, self.nq) for name in ("q", "dq", "ddq"))
        tau = self._rnea(q, dq, ddq)
        self.rnea = ca.Function("rnea", [q, dq, ddq], [tau], ["q", "dq", "ddq"], ["tau"])
        self.mass_matrix = ca.Function("mass_matrix", [q], [ca.jacobian(self._rnea(q, ca.DM.zeros(self.nq), ddq,
                                                                                   gravity=False), ddq)],
                                       ["q"], ["M"])
        self.bias = ca.Function("bias", [q, dq], [self._rnea(q, dq, ca.DM.zeros(self.nq))], ["q", "dq"], ["h"])
        rotations, positions = self._kinematics(q)
        frame_names = list(self._frames)
        frame_positions, frame_rotations, jacobians = [], [], []
        for name in frame_names:
            frame = self._frames[name]
            rotation = rotations[frame.parent]
            position = positions[frame.parent] + rotation @ ca.DM(frame.joint_origin)
            frame_positions.append(position)
            frame_rotations.append(rotation)
            jacobians.append(ca.vertcat(ca.jacobian(position, q), self._angular_jacobian(rotation, q)))
        self.frame_names = tuple(frame_names)
        self._impact: dict[str, ca.Function] = {}
        self.frame_position = ca.Function("frame_position", [q], [ca.horzcat(*frame_positions)], ["q"], ["p"])
        self._frame_rotation = {name: ca.Function(f"rotation_{name}", [q], [rotation], ["q"], ["R"])
                                for name, rotation in zip(frame_names, frame_rotations, strict=True)}
        self._frame_jacobian = {name: ca.Function(f"jacobian_{name}", [q], [jacobian], ["q"], ["J"])
                                for name, jacobian in zip(frame_names, jacobians, strict=True)}
        com = sum((joint.mass * (positions[joint.body] + rotations[joint.body] @ ca.DM(joint.com))
                   for joint in self._joints), ca.DM.zeros(3)) / model.total_mass
        self.center_of_mass = ca.Function("center_of_mass", [q], [com], ["q"], ["com"])

    # ------------------------------------------------------------------ frames
    def frame_rotation(self, name: str) -> ca.Function:
        return self._frame_rotation[name]

    def sole_jacobian(self, name: str) -> ca.Function:
        """6 x nq Jacobian of a sole frame: [linear; angular] velocity in world axes."""
        return self._frame_jacobian[name]

    def impact(self, name: str) -> ca.Function:
        """(q, dq-) -> (dq+, impulse Lambda (6)) for sole ``name`` landing flat and sticking."""
        if name not in self._impact:
            self._impact[name] = PlasticImpact(self.mass_matrix, self._frame_jacobian[name],
                                               name=f"impact_{name}").function
        return self._impact[name]

    def frame_index(self, name: str) -> int:
        """Column of ``frame_position``'s output for frame ``name``."""
        return self.frame_names.index(name)

    # ------------------------------------------------------------------ algorithms
    def _joint_transform(self, joint: _Joint, q):
        """(rotation of the body frame in its parent's, body origin in the parent's frame)."""
        if joint.revolute:
            return _elementary_rotation(joint.axis, q[joint.index]), ca.DM(joint.offset)
        return ca.DM.eye(3), ca.DM(joint.offset) + ca.DM(joint.axis) * q[joint.index]

    def _kinematics(self, q):
        rotations = {"world": ca.DM.eye(3)}
        positions = {"world": ca.DM.zeros(3)}
        for joint in self._joints:
            rotation, offset = self._joint_transform(joint, q)
            rotations[joint.body] = rotations[joint.parent] @ rotation
            positions[joint.body] = positions[joint.parent] + rotations[joint.parent] @ offset
        return rotations, positions

    @staticmethod
    def _angular_jacobian(rotation, q):
        """Columns vee(dR/dq_i R^T): the world angular velocity per unit rate of each coordinate."""
        columns = []
        for i in range(q.shape[0]):
            skew = ca.jacobian(ca.vec(rotation), q[i])
            skew = ca.reshape(skew, 3, 3) @ rotation.T
            columns.append(ca.vertcat(skew[2, 1], skew[0, 2], skew[1, 0]))
        return ca.horzcat(*columns)

    def _rnea(self, q, dq, ddq, *, gravity: bool = True):
        """Joint forces for (q, dq, ddq); body-frame recursive Newton-Euler."""
        g = self.model.gravity if gravity else 0.0
        omega = {"world": ca.DM.zeros(3)}
        alpha = {"world": ca.DM.zeros(3)}
        accel = {"world": ca.DM(-g * GRAVITY_DIRECTION)}       # the base "accelerates upward" against gravity
        rotation_in_parent, offset_in_parent = {}, {}
        for joint in self._joints:
            rotation, offset = self._joint_transform(joint, q)
            rotation_in_parent[joint.body], offset_in_parent[joint.body] = rotation, offset
            axis = ca.DM(joint.axis)
            parent_omega, parent_alpha, parent_accel = omega[joint.parent], alpha[joint.parent], accel[joint.parent]
            # the body origin's acceleration, expressed in the parent frame, then rotated into the body frame
            origin_accel = (parent_accel + ca.cross(parent_alpha, offset)
                            + ca.cross(parent_omega, ca.cross(parent_omega, offset)))
            if joint.revolute:
                w = rotation.T @ parent_omega
                omega[joint.body] = w + axis * dq[joint.index]
                alpha[joint.body] = (rotation.T @ parent_alpha + axis * ddq[joint.index]
                                     + ca.cross(w, axis * dq[joint.index]))
                accel[joint.body] = rotation.T @ origin_accel
            else:
                w = parent_omega
                omega[joint.body], alpha[joint.body] = w, parent_alpha
                slide = axis * dq[joint.index]
                # offset already includes the slide; add the Coriolis term 2 w x v_slide and the slide acceleration
                accel[joint.body] = origin_accel + 2 * ca.cross(w, slide) + axis * ddq[joint.index]
        force = {joint.body: ca.DM.zeros(3) for joint in self._joints}
        moment = {joint.body: ca.DM.zeros(3) for joint in self._joints}   # about the body origin
        tau = [None] * self.nq
        for joint in reversed(self._joints):
            name = joint.body
            c, inertia = ca.DM(joint.com), ca.DM(joint.inertia)
            w, a_ang = omega[name], alpha[name]
            com_accel = accel[name] + ca.cross(a_ang, c) + ca.cross(w, ca.cross(w, c))
            f = joint.mass * com_accel
            n = inertia @ a_ang + ca.cross(w, inertia @ w)
            force[name] = force[name] + f
            moment[name] = moment[name] + n + ca.cross(c, f)
            axis = ca.DM(joint.axis)
            generalized = ca.dot(axis, moment[name] if joint.revolute else force[name])
            tau[joint.index] = generalized + joint.armature * ddq[joint.index]
            if joint.parent in force:      # transmit to the parent, in the parent's frame
                rotation, offset = rotation_in_parent[name], offset_in_parent[name]
                parent_force = rotation @ force[name]
                force[joint.parent] = force[joint.parent] + parent_force
                moment[joint.parent] = moment[joint.parent] + rotation @ moment[name] + ca.cross(offset, parent_force)
        return ca.vertcat(*tau)
