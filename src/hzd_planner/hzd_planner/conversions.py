"""Conversions between hzd_core.gait.Gait and hzd_interfaces/msg/Gait. Nothing else lives here.

A message becomes a gait only if it agrees with itself on this machine's model of its robot
(:func:`hzd_core.gait_model_check.check_on_model`): a ValueError names the figure that failed."""

from __future__ import annotations

import array

import numpy as np
import yaml
from diagnostic_msgs.msg import KeyValue

from hzd_core.gait import Gait, GaitFileError, parse_gait_yaml, plain
from hzd_core.gait_model_check import check_on_model
from hzd_core.models import local_model_file
from hzd_interfaces.msg import Gait as GaitMsg

# metrics that have their own message fields; every other metric goes to extra_metrics
_METRIC_FIELDS = ("saltation_norm", "torque_cost", "solver_status", "iterations", "wall_time", "robot_file")

# metrics.robot_file (hzd_core.models.robot_file_common.source_record) key -> its Gait message field
_ROBOT_FILE_FIELDS = {"file": "robot_file", "sha256": "robot_file_sha256", "urdf": "urdf",
                      "urdf_sha256": "urdf_sha256"}


def _flat(values) -> array.array:
    return array.array("d", np.asarray(values, dtype=float).ravel())


def gait_to_msg(gait: Gait, *, stamp=None) -> GaitMsg:
    msg = GaitMsg()
    if stamp is not None:
        msg.header.stamp = stamp
    msg.robot = gait.robot
    msg.model_file = str(gait.model_file)
    msg.coordinates = list(gait.coordinates)
    msg.actuated = list(gait.actuated)
    msg.relabel = _flat(gait.relabel)
    msg.stance_foot = gait.contact.get("stance_foot", "")
    msg.swing_foot = gait.contact.get("swing_foot", "")
    msg.contact_type = gait.contact.get("type", "")
    msg.w1 = float(gait.weights.get("w1", 0.0))
    msg.w2 = float(gait.weights.get("w2", 0.0))
    msg.bezier_degree = int(gait.bezier_degree)
    msg.outputs = list(gait.outputs)
    msg.alpha = _flat(gait.alpha)
    msg.phase_type = gait.phase["type"]
    if gait.phase["type"] == "state_linear":
        msg.phase_coefficients = _flat(gait.phase["coefficients"])
        msg.phase_theta_plus, msg.phase_theta_minus = (float(v) for v in gait.phase["range"])
    msg.step_duration = float(gait.step_duration)
    msg.post_impact_q = _flat(gait.post_impact_q)
    msg.post_impact_dq = _flat(gait.post_impact_dq)
    trajectory = gait.trajectory
    msg.num_nodes = len(trajectory.get("t", []))
    for key in ("t", "q", "dq", "ddq", "u"):
        if key in trajectory:
            setattr(msg, key, _flat(trajectory[key]))
    metrics = gait.metrics
    msg.saltation_norm = float(metrics.get("saltation_norm", float("nan")))
    msg.torque_cost = float(metrics.get("torque_cost", float("nan")))
    msg.solver_status = str(metrics.get("solver_status", ""))
    msg.iterations = int(metrics.get("iterations", 0))
    msg.wall_time = float(metrics.get("wall_time", 0.0))
    msg.extra_metrics = [
        KeyValue(key=str(key), value=_metric_text(value)) for key, value in metrics.items() if key not in _METRIC_FIELDS
    ]
    msg.model_sha256 = gait.planned_model_digest()
    source = metrics.get("robot_file") or {}
    for key, name in _ROBOT_FILE_FIELDS.items():
        setattr(msg, name, str(source.get(key, "")) if isinstance(source, dict) else "")
    msg.targets_yaml = yaml.safe_dump(plain(gait.targets), sort_keys=True) if gait.targets else ""
    if "contact_force" in trajectory and np.size(trajectory["contact_force"]):
        forces = np.atleast_2d(np.asarray(trajectory["contact_force"], dtype=float))
        msg.contact_force_width = int(forces.shape[1]) if forces.shape[0] == msg.num_nodes else int(forces.shape[0])
        msg.contact_force = _flat(forces if forces.shape[0] == msg.num_nodes else forces.T)
    return msg


def msg_to_gait(msg: GaitMsg) -> Gait:
    n = len(msg.coordinates)
    m = len(msg.actuated)
    k = len(msg.outputs)
    nodes = msg.num_nodes
    phase = {"type": msg.phase_type}
    if msg.phase_type == "state_linear":
        phase["coefficients"] = list(msg.phase_coefficients)
        phase["range"] = [msg.phase_theta_plus, msg.phase_theta_minus]
    trajectory = {"t": np.asarray(msg.t)}
    for key, width in (("q", n), ("dq", n), ("ddq", n), ("u", m)):
        trajectory[key] = _table(getattr(msg, key), nodes, width, key)
    if msg.contact_force_width:
        trajectory["contact_force"] = _table(msg.contact_force, nodes, msg.contact_force_width, "contact_force")
    metrics = {
        "saltation_norm": msg.saltation_norm,
        "torque_cost": msg.torque_cost,
        "solver_status": msg.solver_status,
        "iterations": msg.iterations,
        "wall_time": msg.wall_time,
    }
    metrics.update({item.key: _parse_value(item.value) for item in msg.extra_metrics})
    if msg.robot_file_sha256:
        metrics["robot_file"] = {key: getattr(msg, name) for key, name in _ROBOT_FILE_FIELDS.items()}
    gait = Gait(
        robot=msg.robot,
        model_file=local_model_file(msg.robot, msg.model_file),   # another machine's path: ours
        coordinates=list(msg.coordinates),
        actuated=list(msg.actuated),
        relabel=np.asarray(msg.relabel).reshape(n, n),
        contact={"stance_foot": msg.stance_foot, "swing_foot": msg.swing_foot, "type": msg.contact_type},
        weights={"w1": msg.w1, "w2": msg.w2},
        bezier_degree=msg.bezier_degree,
        outputs=list(msg.outputs),
        alpha=np.asarray(msg.alpha).reshape(k, msg.bezier_degree + 1),
        phase=phase,
        step_duration=msg.step_duration,
        post_impact_q=np.asarray(msg.post_impact_q),
        post_impact_dq=np.asarray(msg.post_impact_dq),
        trajectory=trajectory,
        metrics=metrics,
        targets=_targets(msg.targets_yaml),
        model_sha256=msg.model_sha256,
    )
    check_on_model(gait)
    return gait


def _table(values, nodes: int, width: int, name: str) -> np.ndarray:
    values = np.asarray(values, dtype=float)
    if values.size != nodes * width:
        raise ValueError(f"invalid gait message: {name} has {values.size} values, expected {nodes} x {width}")
    return values.reshape(nodes, width)


def _targets(text: str) -> dict:
    if not text:
        return {}
    targets = yaml.safe_load(text)
    if not isinstance(targets, dict):
        raise ValueError("invalid gait message: targets_yaml is not a mapping")
    return targets


def _metric_text(value) -> str:
    """A metric as text; a mapping or list (the output gains, the stages) as one line of YAML, read back as such."""
    if isinstance(value, (dict, list, tuple)):
        return yaml.safe_dump(plain(value), default_flow_style=True, width=10**9).strip()
    return str(value)


def _parse_value(text: str):
    try:
        return float(text)
    except ValueError:
        pass
    if text[:1] in ("{", "["):
        try:
            return parse_gait_yaml(text, "extra metric")       # bounded, no aliases
        except GaitFileError:
            pass
    return text
