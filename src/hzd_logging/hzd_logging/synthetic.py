"""A synthetic walking run with known ground truth, to exercise recording and analysis.

Not a simulation: joint trajectories are smooth functions chosen so that the stance leg's
linearised hip position ramps from ``p_plus`` to ``p_minus`` over each step (legs alternate, in
the physical labelling), the swing foot clears the ground, configuration is continuous through
impact, and tracking errors and torques are known functions. The analysis must recover impact
times, step durations, tracking errors and torque costs from the recorded messages.

Two robots, those whose descriptor gives a synthetic run's leg lengths (:func:`synthetic_robots`):
AMBER-3M (planar, 7 coordinates) and an exoskeleton-like 3D robot with Atalante's 18 coordinate names,
whose sagittal joints walk the same way (flat stance foot, small frontal and transverse motions on top).
Which of the two a robot walks is its descriptor's family.
"""

from __future__ import annotations

import dataclasses
from array import array

import numpy as np

from hzd_core import robots

COORDINATES = ("x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL")
ACTUATED = ("q_hipR", "q_kneeR", "q_hipL", "q_kneeL")
EXO_JOINT_TYPES = ("hip_sagittal", "hip_frontal", "hip_transverse", "knee", "ankle_sagittal", "ankle_frontal")
EXO_ACTUATED = tuple(f"{leg}_{joint}" for leg in ("right", "left") for joint in EXO_JOINT_TYPES)
EXO_COORDINATES = ("x", "y", "z", "roll", "pitch", "yaw") + EXO_ACTUATED


def synthetic_robots() -> tuple[str, ...]:
    """The robots whose descriptor gives a synthetic run's leg lengths, sorted."""
    return tuple(name for name in robots.robot_names() if robots.robot(name).synthetic_run)


ROBOTS = synthetic_robots()     # the installed robots' (one registered later in the process has a run too)


@dataclasses.dataclass(frozen=True)
class SyntheticRun:
    t: np.ndarray                 # (N,) s, sample times from start
    q: np.ndarray                 # (N, n) in ``coordinates`` order
    dq: np.ndarray                # (N, n)
    q_desired: np.ndarray         # (N, m) in ``actuated`` order
    dq_desired: np.ndarray        # (N, m)
    torque: np.ndarray            # (N, m) N m
    stance_right: np.ndarray      # (N,) bool
    impact_times: np.ndarray      # s, the start of every step after the first
    step_durations: np.ndarray    # s, of each step between two impacts
    error_amplitude: np.ndarray   # (m,) amplitude of the sinusoidal tracking error per joint
    period: float                 # s, sample period
    robot: str = robots.DEFAULT_ROBOT
    coordinates: tuple = COORDINATES
    actuated: tuple = ACTUATED
    thigh: float = 0.4064
    shin: float = 0.4667
    first_step_duration: float = 0.0   # s, the first step (from t = 0 to the first impact)


def make_run(
    *,
    duration: float = 5.0,
    period: float = 0.001,
    step_duration: float = 0.6,
    step_jitter: float = 0.03,
    thigh: float | None = None,
    shin: float | None = None,
    p_plus: float = -0.19,
    p_minus: float = 0.19,
    seed: int = 0,
    robot: str = robots.DEFAULT_ROBOT,
) -> SyntheticRun:
    """A run of ``robot``, one of :func:`synthetic_robots`: AMBER-3M's coordinates, or the exoskeleton's for a
    flat-foot 3D robot; ``thigh`` and ``shin`` default to the robot's (its descriptor's ``synthetic_run``)."""
    if robot not in synthetic_robots():
        raise ValueError(f"unknown synthetic robot {robot!r}; choose one of {synthetic_robots()}")
    exo = flat_foot(robot)
    legs = robots.load_reference(robots.robot(robot).synthetic_run)
    thigh = legs["thigh"] if thigh is None else thigh
    shin = legs["shin"] if shin is None else shin
    rng = np.random.default_rng(seed)
    n = int(round(duration / period))
    t = np.arange(n) * period
    step_lengths = step_duration + step_jitter * rng.uniform(-1.0, 1.0, size=int(duration / step_duration) + 3)
    starts = np.concatenate([[0.0], np.cumsum(step_lengths)])
    step_index = np.searchsorted(starts, t, side="right") - 1
    tau = (t - starts[step_index]) / step_lengths[step_index]
    stance_right = step_index % 2 == 0

    knee_stance = 0.15 + 0.05 * np.sin(np.pi * tau)
    pitch = 0.05 + 0.01 * np.sin(2 * np.pi * tau)
    p_stance = p_plus + (p_minus - p_plus) * (tau + 0.1 * np.sin(2 * np.pi * tau))   # slowest at mid-stance

    def hip_for(p, knee, pitch_angle):
        return (p - shin * knee) / (thigh + shin) - pitch_angle

    hip_stance = hip_for(p_stance, knee_stance, pitch)
    hip_at_start = hip_for(p_plus, 0.15, 0.05)
    hip_at_end = hip_for(p_minus, 0.15, 0.05)
    # Swing: the hip swings forward past its landing angle while the knee flexes and re-extends,
    # then retracts onto the landing angle (swing-leg retraction), so the foot lands from above.
    swing_phase = np.minimum(tau / 0.85, 1.0)
    blend = (1 - np.cos(np.pi * swing_phase)) / 2
    retraction = np.sin(np.pi * np.clip((tau - 0.6) / 0.4, 0.0, 1.0))
    hip_swing = hip_at_end + (hip_at_start - hip_at_end) * blend - 0.08 * retraction
    knee_swing = 0.15 + 0.8 * np.sqrt(np.sin(np.pi * swing_phase))

    sagittal = {
        "x": 0.5 * t,                                    # hip moves forward
        "z": 0.85 + 0.005 * np.cos(2 * np.pi * tau),
        "pitch": pitch,
        "hipR": np.where(stance_right, hip_stance, hip_swing),
        "kneeR": np.where(stance_right, knee_stance, knee_swing),
        "hipL": np.where(stance_right, hip_swing, hip_stance),
        "kneeL": np.where(stance_right, knee_swing, knee_stance),
    }
    coordinates, actuated = (EXO_COORDINATES, EXO_ACTUATED) if exo else (COORDINATES, ACTUATED)
    q = _exo_configuration(sagittal, tau, stance_right) if exo else np.column_stack([
        sagittal[key] for key in ("x", "z", "pitch", "hipR", "kneeR", "hipL", "kneeL")])
    dq = _per_step_gradient(q, period, step_index)

    joints = [coordinates.index(name) for name in actuated]
    m = len(actuated)
    error_amplitude = np.resize([0.010, 0.020, 0.015, 0.005], m) * (1.0 + 0.1 * (np.arange(m) // 4))
    error = error_amplitude * np.sin(2 * np.pi * 3.0 * t[:, None] + np.arange(m))
    q_desired = q[:, joints] - error
    dq_desired = _per_step_gradient(q_desired, period, step_index)
    torque_shapes = [20.0 * np.sin(2 * np.pi * tau), 35.0 * np.cos(np.pi * tau), -15.0 * np.sin(np.pi * tau),
                     5.0 + 0 * tau]
    torque = np.column_stack([torque_shapes[j % 4] * (1.0 + 0.1 * (j // 4)) for j in range(m)])
    impact_times = starts[1:][starts[1:] < t[-1]]
    return SyntheticRun(
        t=t, q=q, dq=dq, q_desired=q_desired, dq_desired=dq_desired, torque=torque, stance_right=stance_right,
        impact_times=impact_times, step_durations=np.diff(impact_times),
        error_amplitude=error_amplitude, period=period, robot=robot, coordinates=coordinates, actuated=actuated,
        thigh=thigh, shin=shin, first_step_duration=float(step_lengths[0]),
    )


def flat_foot(robot: str) -> bool:
    """Whether ``robot``'s synthetic run is the exoskeleton's (3D, flat feet) rather than AMBER-3M's."""
    return robots.robot(robot).family == robots.FLAT_FOOT_3D


def _exo_configuration(sagittal: dict, tau: np.ndarray, stance_right: np.ndarray) -> np.ndarray:
    """The exoskeleton's 18 coordinates: the planar walk in the sagittal joints, both feet level
    (ankle = -(pitch + hip + knee)), small lateral sway and frontal/transverse joint motions."""
    sway = np.where(stance_right, -1.0, 1.0) * np.sin(np.pi * tau)     # towards the stance foot
    joints = {}
    for leg, key in (("right", "R"), ("left", "L")):
        hip, knee = sagittal["hip" + key], sagittal["knee" + key]
        joints[f"{leg}_hip_sagittal"], joints[f"{leg}_knee"] = hip, knee
        joints[f"{leg}_ankle_sagittal"] = -(sagittal["pitch"] + hip + knee)
        joints[f"{leg}_hip_frontal"] = 0.03 * sway
        joints[f"{leg}_hip_transverse"] = 0.01 * np.sin(2 * np.pi * tau)
        joints[f"{leg}_ankle_frontal"] = -0.03 * sway
    base = {"x": sagittal["x"], "y": 0.02 * sway, "z": sagittal["z"], "roll": 0.01 * sway, "pitch": sagittal["pitch"],
            "yaw": 0.005 * np.sin(2 * np.pi * tau)}
    return np.column_stack([(base | joints)[name] for name in EXO_COORDINATES])


def _per_step_gradient(values: np.ndarray, period: float, step_index: np.ndarray) -> np.ndarray:
    """Time derivative within each step: velocities jump at impact, a central difference across
    the impact would smear the jump into a spike."""
    derivative = np.empty_like(values)
    for step in np.unique(step_index):
        rows = np.flatnonzero(step_index == step)
        if len(rows) > 1:
            derivative[rows] = np.gradient(values[rows], period, axis=0)
        else:
            derivative[rows] = 0.0
    return derivative


# ------------------------------------------------------------------------ as ROS messages
def _stamp(message, stamp_ns: int):
    message.header.stamp.sec = stamp_ns // 1_000_000_000
    message.header.stamp.nanosec = stamp_ns % 1_000_000_000
    return message


def state_message(run: SyntheticRun, index: int, stamp_ns: int):
    """sensor_msgs/JointState of /controller/state (position + velocity of all coordinates)."""
    from sensor_msgs.msg import JointState

    message = JointState(name=list(run.coordinates), position=array("d", run.q[index]),
                         velocity=array("d", run.dq[index]))
    return _stamp(message, stamp_ns)


def command_message(run: SyntheticRun, index: int, stamp_ns: int):
    """sensor_msgs/JointState of /controller/command (desired position, velocity; effort = torque)."""
    from sensor_msgs.msg import JointState

    message = JointState(name=list(run.actuated), position=array("d", run.q_desired[index]),
                         velocity=array("d", run.dq_desired[index]), effort=array("d", run.torque[index]))
    return _stamp(message, stamp_ns)


def diagnostics_message(stamp_ns: int, values: dict, message: str = "walking"):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    status = DiagnosticStatus(name="controller", message=message, hardware_id="synthetic",
                              values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()])
    return _stamp(DiagnosticArray(status=[status]), stamp_ns)


def gait_message(*, step_duration: float = 0.6, thigh: float = 0.4064, shin: float = 0.4667):
    """An hzd_interfaces/Gait with every array filled (the state-linear phase of the synthetic run)."""
    from hzd_interfaces.msg import Gait

    n, m, degree, nodes = len(COORDINATES), len(ACTUATED), 5, 4
    relabel = np.eye(n)
    relabel[3:5, 3:5], relabel[5:7, 5:7] = 0.0, 0.0
    relabel[3:5, 5:7], relabel[5:7, 3:5] = np.eye(2), np.eye(2)
    phase = np.zeros(n)
    phase[2], phase[3], phase[4] = thigh + shin, thigh + shin, shin   # p = L_t (pitch+hip) + L_s (pitch+hip+knee)
    message = Gait(
        robot=robots.DEFAULT_ROBOT, model_file=f"{robots.DEFAULT_ROBOT}.yaml", coordinates=list(COORDINATES),
        actuated=list(ACTUATED), relabel=array("d", relabel.ravel()), stance_foot="right_foot",
        swing_foot="left_foot", contact_type="point",
        w1=1.0, w2=1.0, bezier_degree=degree, outputs=list(ACTUATED),
        alpha=array("d", np.linspace(-0.3, 0.9, m * (degree + 1))), phase_type=Gait.PHASE_STATE_LINEAR,
        phase_coefficients=array("d", phase), phase_theta_plus=-0.19, phase_theta_minus=0.19,
        step_duration=step_duration, post_impact_q=array("d", np.linspace(0, 1, n)),
        post_impact_dq=array("d", np.linspace(1, 2, n)), num_nodes=nodes,
        t=array("d", np.linspace(0, step_duration, nodes)), q=array("d", np.arange(nodes * n) * 0.01),
        dq=array("d", np.arange(nodes * n) * 0.02), ddq=array("d", np.arange(nodes * n) * 0.03),
        u=array("d", np.arange(nodes * m) * 0.5), saltation_norm=3.25, torque_cost=123.5,
        solver_status="Solve_Succeeded",
        iterations=42, wall_time=1.5,
    )
    return message


def relabel_matrix(run: SyntheticRun) -> np.ndarray:
    """R of the reset map: swap the legs (and, for the exoskeleton, negate the lateral coordinates
    and the frontal/transverse joints, as atalante.yaml's mirror symmetry does)."""
    names, exo = list(run.coordinates), flat_foot(run.robot)
    matrix = np.zeros((len(names), len(names)))
    for row, name in enumerate(names):
        negate = exo and (name in ("y", "roll", "yaw") or name.endswith(("frontal", "transverse")))
        matrix[row, names.index(_mirrored(name))] = -1.0 if negate else 1.0
    return matrix


def _mirrored(name: str) -> str:
    """The other leg's coordinate (right_knee <-> left_knee, q_hipR <-> q_hipL); base coordinates stay."""
    if name.startswith("right_"):
        return "left_" + name.removeprefix("right_")
    if name.startswith("left_"):
        return "right_" + name.removeprefix("left_")
    if name.startswith("q_") and name[-1] in "RL":
        return name[:-1] + ("L" if name[-1] == "R" else "R")
    return name


def planned_gait_message(run: SyntheticRun, *, nodes: int = 21):
    """An hzd_interfaces/Gait whose planned step is the run's first step (stance right, as recorded),
    sampled at ``nodes`` nodes: AMBER with its state-linear phase, the exoskeleton with a time phase."""
    from hzd_interfaces.msg import Gait

    first = run.t < run.first_step_duration
    rows = np.linspace(0, np.flatnonzero(first)[-1], nodes).round().astype(int)
    ddq = np.gradient(run.dq[first], run.period, axis=0)[rows]
    n, m = len(run.coordinates), len(run.actuated)
    exo = flat_foot(run.robot)
    phase = np.zeros(n)
    if not exo:
        phase[run.coordinates.index("pitch")] = phase[run.coordinates.index("q_hipR")] = run.thigh + run.shin
        phase[run.coordinates.index("q_kneeR")] = run.shin
    theta = run.q[first] @ phase
    return Gait(
        robot=run.robot, model_file=f"{run.robot}.yaml", coordinates=list(run.coordinates),
        actuated=list(run.actuated), relabel=array("d", relabel_matrix(run).ravel()),
        stance_foot="right_sole" if exo else "right_foot", swing_foot="left_sole" if exo else "left_foot",
        contact_type="flat_foot" if exo else "point", w1=1.0, w2=1.0, bezier_degree=3, outputs=list(run.actuated),
        alpha=array("d", np.zeros(m * 4)), phase_type=Gait.PHASE_TIME if exo else Gait.PHASE_STATE_LINEAR,
        phase_coefficients=array("d", [] if exo else phase), phase_theta_plus=0.0 if exo else float(theta[0]),
        phase_theta_minus=0.0 if exo else float(theta[-1]), step_duration=run.first_step_duration,
        post_impact_q=array("d", run.q[0]), post_impact_dq=array("d", run.dq[0]), num_nodes=nodes,
        t=array("d", run.t[rows]), q=array("d", run.q[rows].ravel()), dq=array("d", run.dq[rows].ravel()),
        ddq=array("d", ddq.ravel()), u=array("d", run.torque[rows].ravel()), solver_status="synthetic",
    )


class SyntheticPublisher:
    """Publishes a synthetic run like the controller would: /controller/state and /controller/command
    (best effort, 1 kHz, from a thread with absolute deadlines), /diagnostics (~5 Hz) and, if asked,
    /gait (transient local). Remembers the stamp of every sample it published."""

    def __init__(self, node, run: SyntheticRun, *, state_topic="/controller/state",
                 command_topic="/controller/command", diagnostics_topic="/diagnostics", gait=None,
                 extra_topics: int = 0):
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        fast = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node, self.run = node, run
        self.state = node.create_publisher(JointState, state_topic, fast)
        self.command = node.create_publisher(JointState, command_topic, fast)
        self.extra = [node.create_publisher(JointState, f"/synthetic/extra_{k}", fast) for k in range(extra_topics)]
        self.diagnostics = node.create_publisher(DiagnosticArray, diagnostics_topic, 10)
        self.gait_publisher = None
        if gait is not None:
            from hzd_interfaces.msg import Gait

            latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
            self.gait_publisher = node.create_publisher(Gait, "/gait", latched)
            self.gait_publisher.publish(gait)
        self.published_stamps: list[int] = []      # ns, one per published sample index
        self.diagnostics_published: list[tuple[int, dict]] = []
        self._stop = False
        self._thread = None

    def start(self, *, duration: float | None = None, base_stamp_ns: int | None = None):
        import threading

        self._thread = threading.Thread(target=self._loop, args=(duration, base_stamp_ns), daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop = True
        if self._thread is not None:
            self._thread.join()

    def wait(self) -> None:
        self._thread.join()

    def _loop(self, duration, base_stamp_ns) -> None:
        import time

        run = self.run
        count = len(run.t) if duration is None else min(len(run.t), int(round(duration / run.period)))
        base = time.time_ns() if base_stamp_ns is None else base_stamp_ns
        start = time.monotonic()
        for i in range(count):
            if self._stop:
                break
            deadline = start + i * run.period
            delay = deadline - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            stamp = base + int(round(run.t[i] * 1e9))
            self.state.publish(state_message(run, i, stamp))
            self.command.publish(command_message(run, i, stamp))
            for publisher in self.extra:
                publisher.publish(state_message(run, i, stamp))
            self.published_stamps.append(stamp)
            if i % 200 == 0:
                values = {"steps": int(np.sum(run.impact_times <= run.t[i])), "mode": "walking",
                          "period_p50_ms": f"{run.period * 1e3:.3f}"}
                self.diagnostics.publish(diagnostics_message(stamp, values))
                self.diagnostics_published.append((stamp, values))


def main(argv=None) -> int:
    """Publish a synthetic walking run (for trying recorder/replay/analysis without a controller)."""
    import argparse

    import rclpy

    parser = argparse.ArgumentParser(prog="python -m hzd_logging.synthetic", description=main.__doc__)
    parser.add_argument("--duration", type=float, default=10.0, help="s of walking (default 10)")
    parser.add_argument("--gait", action="store_true", help="also publish a latched /gait (needs hzd_interfaces)")
    args = parser.parse_args(argv)
    rclpy.init()
    node = rclpy.create_node("synthetic_walker")
    try:
        publisher = SyntheticPublisher(node, make_run(duration=args.duration),
                                       gait=gait_message() if args.gait else None)
        publisher.start()
        publisher.wait()
        print(f"published {len(publisher.published_stamps)} samples on /controller/state and /controller/command")
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
