"""Walking analysis from a bag: plots (PNG), a self-contained HTML report and a text summary.

    hzd-analyze runs/walk1 -o runs/walk1_analysis

Reads the bag with only its embedded schemas (``mcap_ros2`` decoder), so it works on any machine,
for any robot whose gait (an ``hzd_interfaces/Gait`` topic in the bag, or ``--gait-file``) or model
file names its coordinates: AMBER-3M and the Atalante exoskeleton. It produces:

* ``phase_portrait.png``: zero-dynamics phase portrait, one line per step, the mean and a 1-sigma
  band over steps (steps resampled on normalised step time), and the planned orbit of the gait's
  trajectory. The phase variable is the recorded gait's ``phase_coefficients . q`` (a state-linear
  gait: AMBER-3M), else for a planar robot the linearised hip position over the stance foot
  p = L_thigh (pitch + hip_st) + L_shin (pitch + hip_st + knee_st), else (a 3D robot with a time
  phase: the exoskeleton) the hip's forward position over the stance ankle by the leg's forward
  kinematics;
* ``tracking_errors.png``: actual minus desired position of each commanded joint;
* ``torques.png``: joint torques, and the integral of their squared sum over each step;
* ``steps.png``: step durations against the planned one; impact times are marked on the time plots;
* ``loop_period.png``: histogram of the state topic's stamp period;
* ``speed_per_step.png``, where the bag has speed commands (``/cmd_vel``): the commanded forward speed
  against the measured mean forward speed of every step (the state's ``x`` at each footstrike, not the
  controller's own figure, which the summary compares it with) and the footstrikes at which a gait for
  another speed took over (the controller's ``/diagnostics``); the summary gets a row per commanded
  speed (steps to settle within 5 %, the speed of its last steps) and the report a table per step;
* ``report.html``: all of the above in one file (figures embedded as PNG) with the summary tables;
* ``summary.txt`` and ``summary.json`` with the numbers behind the plots.

The coordinate names come from the gait (or, without one, from the model file whose coordinates
are the state's): the pitch coordinate is ``pitch``, each leg's hip and knee are the coordinates
named after the side (``right_``/``left_`` prefix, or an ``R``/``L`` suffix) and ``hip`` (the
sagittal one where a hip has several joints) or ``knee``. ``--pitch`` and ``--legs`` override them.

Impacts come from an events topic when the bag has one, else from the controller's step counter
(``/controller/step_count``), otherwise from the data: the stance leg is the one whose foot is lower
(with hysteresis), and an impact is a stance-leg switch or a reset of the phase variable (when the
state is written in stance-relative labels).

``--walk-end`` (the demo passes the time its shutdown began) makes the summary report the last
diagnostics of the walk, not those of the shutdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from pathlib import Path

import numpy as np
import yaml
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from hzd_logging import bag as bagfmt
from hzd_logging import report, speed_steps
from hzd_logging.walk import DEFAULT_OPTIONS, IMPACTS_FROM_DATA, AnalysisOptions, phase_band

GAIT_TYPE = "hzd_interfaces/msg/Gait"
FORWARD = "x"       # the base's forward position, the coordinate a step's mean speed is measured on
RIGHT, LEFT = 0, 1


@dataclasses.dataclass
class Series:
    """A JointState topic as arrays (rows = messages)."""

    stamp: np.ndarray          # s since the run's time origin, header stamps (log time where unstamped)
    log_time: np.ndarray       # s since the run's time origin, receive times
    names: list[str]
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def column(self, field: str, name: str) -> np.ndarray:
        return getattr(self, field)[:, self.names.index(name)]


@dataclasses.dataclass(frozen=True)
class PlannedGait:
    """What the analysis uses of a gait: a recorded hzd_interfaces/Gait message or a gait YAML file."""

    source: str                     # the topic or file it came from
    robot: str
    model_file: str
    coordinates: list[str]
    relabel: np.ndarray | None      # n x n (None when missing or malformed)
    stance_foot: str
    phase_type: str
    phase_coefficients: np.ndarray | None   # n, for a state-linear phase
    step_duration: float
    t: np.ndarray                   # trajectory nodes of one step (may be empty)
    q: np.ndarray                   # nodes x n
    dq: np.ndarray
    ddq: np.ndarray
    targets: dict

    @property
    def stance_leg(self) -> int:
        """The leg (RIGHT, LEFT) that is the stance leg in the gait's own labelling."""
        return LEFT if "left" in self.stance_foot.lower() else RIGHT

    @classmethod
    def from_message(cls, message, source: str) -> PlannedGait:
        coordinates = list(message.coordinates)
        n, nodes = len(coordinates), int(message.num_nodes)

        def table(values, width):
            values = np.asarray(list(values), dtype=float)
            return values.reshape(nodes, width) if nodes and values.size == nodes * width else np.zeros((0, width))

        relabel = np.asarray(list(message.relabel), dtype=float)
        coefficients = np.asarray(list(message.phase_coefficients), dtype=float)
        try:
            targets = yaml.safe_load(message.targets_yaml or "") or {}
        except yaml.YAMLError:
            targets = {}
        return cls(
            source=source, robot=message.robot, model_file=message.model_file, coordinates=coordinates,
            relabel=relabel.reshape(n, n) if relabel.size == n * n else None, stance_foot=message.stance_foot,
            phase_type=message.phase_type, phase_coefficients=coefficients if coefficients.size == n else None,
            step_duration=float(message.step_duration),
            t=np.asarray(list(message.t), dtype=float) if len(message.t) == nodes else np.zeros(0),
            q=table(message.q, n), dq=table(message.dq, n), ddq=table(message.ddq, n),
            targets=targets if isinstance(targets, dict) else {},
        )

    @classmethod
    def from_file(cls, path) -> PlannedGait:
        """A gait YAML file (hzd_core.gait's format), read without hzd_core."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text())
            coordinates = list(data["coordinates"])
            trajectory, phase = data.get("trajectory", {}), data["phase"]
            model = data.get("robot", {}).get("model", "")
            if model and not Path(model).is_absolute():
                model = str((path.parent / model).resolve())
            return cls(
                source=str(path), robot=data.get("robot", {}).get("name", ""), model_file=model,
                coordinates=coordinates, relabel=np.asarray(data["relabel"], dtype=float),
                stance_foot=data.get("contact", {}).get("stance_foot", ""), phase_type=phase["type"],
                phase_coefficients=np.asarray(phase["coefficients"], dtype=float) if "coefficients" in phase
                else None,
                step_duration=float(data["step_duration"]),
                t=np.asarray(trajectory.get("t", []), dtype=float),
                **{key: np.asarray(trajectory.get(key, np.zeros((0, len(coordinates)))), dtype=float)
                   for key in ("q", "dq", "ddq")},
                targets=data.get("targets") or {},
            )
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as error:
            raise ValueError(f"cannot read the gait file {path}: {type(error).__name__}: {error} "
                             "(expected a gait YAML written by hzd_core.gait)") from error


@dataclasses.dataclass(frozen=True)
class RobotLayout:
    """The coordinates the analysis reads, and the leg lengths of the hip position over the foot.

    A planar robot has a pitch, hips and knees; a 3D one (the exoskeleton) also a roll and a yaw of the
    base and frontal and transverse hip joints, taken into account by the leg's forward kinematics
    (base roll-pitch-yaw, then hip sagittal-frontal-transverse, thigh, knee, shank: atalante.yaml's chain)."""

    robot: str
    pitch: str
    legs: tuple            # ((hip, knee) of the right leg, (hip, knee) of the left leg)
    thigh: float           # m
    shin: float            # m
    names_from: str        # where the names came from
    lengths_from: str      # where the lengths came from
    roll: str | None = None
    yaw: str | None = None
    hip_lateral: tuple = ((None, None), (None, None))   # ((frontal, transverse) of right, of left)

    @property
    def planar(self) -> bool:
        return self.roll is None and self.yaw is None and all(name is None for leg in self.hip_lateral for name in leg)

    def names(self) -> list[str]:
        """Every coordinate this layout reads."""
        names = [self.pitch, self.roll, self.yaw, *self.legs[0], *self.legs[1], *self.hip_lateral[0],
                 *self.hip_lateral[1]]
        return [name for name in names if name is not None]


@dataclasses.dataclass
class RecordedRun:
    """A run as arrays; every time is in seconds since ``origin_ns`` (the first state stamp)."""

    state: Series
    command: Series | None
    diagnostics: list[tuple[float, dict]]
    event_times: np.ndarray
    gait: PlannedGait | None
    origin_ns: int = 0
    bag: str = ""
    step_count_times: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))   # s, counter increments
    # (time, count) per message, in publishing order (:func:`_sent`)
    step_counter: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    # (time, cmd_vel linear.x) per message
    speed_commands: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 2)))
    recovery: list[str] = dataclasses.field(default_factory=list)   # what was read of files not finalised


# ------------------------------------------------------------------------------------- loading
def _stamp_ns(message, log_time_ns: int) -> int:
    """The message's header stamp (or its own stamp, for a bare Header), else the receive time."""
    header = getattr(message, "header", message)
    stamp = getattr(header, "stamp", None)
    if stamp is not None and (stamp.sec or stamp.nanosec):
        return stamp.sec * 1_000_000_000 + stamp.nanosec
    return log_time_ns


def _to_series(rows: list, origin_ns: int) -> Series | None:
    if not rows:
        return None
    names = list(rows[0][0].name)
    rows = [r for r in rows if list(r[0].name) == names]   # a message with other joints is not this series

    def matrix(field):
        width = len(names)
        return np.array([list(getattr(m, field)) if len(getattr(m, field)) == width else [np.nan] * width
                         for m, _, _ in rows], dtype=float).reshape(len(rows), width)

    order = np.argsort([stamp for _, stamp, _ in rows], kind="stable")
    series = Series(
        stamp=np.array([(stamp - origin_ns) * 1e-9 for _, stamp, _ in rows]),
        log_time=np.array([(log_time - origin_ns) * 1e-9 for _, _, log_time in rows]),
        names=names, position=matrix("position"), velocity=matrix("velocity"), effort=matrix("effort"),
    )
    for field in ("stamp", "log_time", "position", "velocity", "effort"):
        setattr(series, field, getattr(series, field)[order])
    return series


def load_run(bag_path, options: AnalysisOptions = DEFAULT_OPTIONS) -> RecordedRun:
    schemas = bagfmt.bag_schemas(bag_path)
    factory = DecoderFactory()
    decoders = {}

    def decode(message: bagfmt.BagMessage):
        if message.type not in decoders:
            decoders[message.type] = factory.decoder_for("cdr", Schema(   # the factory caches by id
                id=len(decoders) + 1, name=message.type, encoding="ros2msg", data=schemas[message.type].encode()))
        return decoders[message.type](message.data)

    def is_gait(message: bagfmt.BagMessage) -> bool:
        return message.topic == options.gait_topic if options.gait_topic else message.type == GAIT_TYPE

    topics = {options.state_topic, options.command_topic, options.diagnostics_topic, options.events_topic,
              options.steps_topic, options.cmd_vel_topic}
    state_rows, command_rows, diagnostics, events, counts, speeds, gait = [], [], [], [], [], [], None
    published = []      # (publish time, stamp) of every state message: when each sample left its publisher
    scans: list[bagfmt.FileScan] = []
    for message in bagfmt.read_messages(bag_path, scans=scans):
        if message.topic not in topics and not is_gait(message):
            continue
        decoded = decode(message)
        stamp = _stamp_ns(decoded, message.log_time)
        if message.topic == options.state_topic:
            state_rows.append((decoded, stamp, message.log_time))
            published.append((message.publish_time, stamp))
        elif message.topic == options.command_topic:
            command_rows.append((decoded, stamp, message.log_time))
        elif message.topic == options.diagnostics_topic:
            diagnostics.append((stamp, _diagnostic_values(decoded)))
        elif message.topic == options.events_topic:
            events.append(stamp)
        elif message.topic == options.steps_topic:
            counts.append((message.publish_time, getattr(decoded, "data", 0)))
        elif message.topic == options.cmd_vel_topic:         # a Twist, or a TwistStamped's twist
            linear = getattr(getattr(decoded, "twist", decoded), "linear", None)
            speeds.append((message.publish_time, float(getattr(linear, "x", np.nan))))
        else:
            gait = PlannedGait.from_message(decoded, f"{message.topic} topic")   # the last gait recorded
    recovery = bagfmt.recovery_notes(scans)
    if len(state_rows) < 3:
        raise ValueError(f"bag {bag_path} has no (or too few) messages on the state topic {options.state_topic}"
                         + "".join(f"; {note}" for note in recovery))
    if options.gait_file:
        gait = PlannedGait.from_file(options.gait_file)
    origin = min(stamp for _, stamp, _ in state_rows)   # float seconds since 1970 would lose ~0.2 us
    state = _to_series(state_rows, origin)
    if np.all(np.isnan(state.velocity)):                 # a state topic without velocities
        state.velocity = np.gradient(state.position, state.stamp, axis=0)
    return RecordedRun(
        state, _to_series(command_rows, origin),
        [((stamp - origin) * 1e-9, values) for stamp, values in diagnostics],
        np.array(sorted((stamp - origin) * 1e-9 for stamp in events)), gait, origin, str(bag_path),
        _step_count_times(counts, published, origin), recovery=recovery, step_counter=_sent(counts, published, origin),
        speed_commands=_sent(speeds, published, origin))


def _step_count_times(counts: list[tuple[int, int]], published: list[tuple[int, int]], origin_ns: int) -> np.ndarray:
    """When the controller's step counter went up, as state stamps (:func:`_sent`)."""
    counter = _sent(counts, published, origin_ns)
    increments = np.flatnonzero(np.diff(counter[:, 1]) > 0) + 1      # the first value (latched) is the baseline
    return counter[increments, 0]


def _sent(rows: list[tuple[int, float]], published: list[tuple[int, int]], origin_ns: int) -> np.ndarray:
    """(time, value) of unstamped messages (the step counter, cmd_vel), s since the origin, in publishing
    order; rows are (publish time, value). The time is the stamp of the newest state sample published by
    then: the counter is published right after the state sample of the tick that detected the impact, so
    that sample is its time, and a command published after it gets a time no earlier. Publish times (the
    middleware's source timestamps, one clock for the processes of one machine) order messages of
    different publishers as they were sent; receive times do not (the recorder takes its subscriptions in
    turn, and on a loaded machine in bursts)."""
    if not rows:
        return np.zeros((0, 2))
    rows, published = sorted(rows), sorted(published)
    publish = np.array([publish_time for publish_time, _ in published], dtype=np.int64)
    newest = np.maximum.accumulate(np.array([(stamp - origin_ns) * 1e-9 for _, stamp in published]))
    index = np.searchsorted(publish, np.array([publish_time for publish_time, _ in rows], dtype=np.int64),
                            side="right") - 1
    times = np.where(index >= 0, newest[np.maximum(index, 0)], newest.min())
    return np.column_stack([times, [value for _, value in rows]])


def _diagnostic_values(message) -> dict:
    statuses = getattr(message, "status", None)
    if statuses is None:
        return {}
    return {status.name: {kv.key: kv.value for kv in status.values} | {"message": status.message}
            for status in statuses}


# ------------------------------------------------------------------------------ robot layout
def models_dir() -> Path | None:
    """hzd_core's robot model folder (hzd_core.models, the registry of the robots' files), if hzd_core is here."""
    try:
        from hzd_core.models import MODELS_DIR
    except ImportError:
        return None
    return MODELS_DIR if MODELS_DIR.is_dir() else None


def find_model_file(gait: PlannedGait | None, state_names: list[str], options: AnalysisOptions) -> Path | None:
    """``--model``, else the gait's model file if it is on this machine, else this installation's model
    of the gait's robot, else the installed model whose coordinates are the state's names."""
    if options.model_file:
        path = Path(options.model_file)
        if not path.is_file():
            raise FileNotFoundError(f"model file {path} does not exist (--model)")
        return path
    folder = models_dir()
    if gait is not None:
        if gait.model_file and Path(gait.model_file).is_file():
            return Path(gait.model_file)
        if folder is not None and gait.robot and (folder / f"{gait.robot}.yaml").is_file():
            return folder / f"{gait.robot}.yaml"
    if folder is not None:
        for candidate in sorted(folder.glob("*.yaml")):
            try:
                coordinates = (yaml.safe_load(candidate.read_text()) or {}).get("coordinates")
            except yaml.YAMLError:
                continue
            if coordinates and set(coordinates) <= set(state_names):
                return candidate
    return None


def _side(name: str) -> int | None:
    """RIGHT or LEFT for a name with a side (right_knee, r_hip, q_hipR, kneeLeft), else None."""
    tokens = [token for token in re.split(r"[^a-z0-9]+", name.lower()) if token]
    if {"right", "r"} & set(tokens) or re.search(r"[a-z0-9_](R|Right)$", name):
        return RIGHT
    if {"left", "l"} & set(tokens) or re.search(r"[a-z0-9_](L|Left)$", name):
        return LEFT
    return None


SAGITTAL, FRONTAL, TRANSVERSE = "sagittal|pitch|flex", "frontal|roll|abduct|adduct", "transverse|yaw|rotat"


def leg_joints(names: list[str]) -> tuple:
    """((hip, knee) of the right leg, (hip, knee) of the left leg) among ``names``.

    A hip is a name with "hip" in it; where a leg has several hip joints, the sagittal one (a name
    with "sagittal", "pitch" or "flex"). A knee is a name with "knee" (not "ankle")."""
    legs = []
    for side in (RIGHT, LEFT):
        hips = _hip_joints(names, side)
        if len(hips) > 1:
            hips = [name for name in hips if re.search(SAGITTAL, name.lower())]
        knees = [name for name in names if _side(name) == side and "knee" in name.lower()]
        if len(hips) != 1 or len(knees) != 1:
            leg = "right" if side == RIGHT else "left"
            raise ValueError(f"cannot tell the {leg} leg's sagittal hip and knee among the coordinates {names} "
                             f"(hips {hips}, knees {knees}); pass --legs HIP_R,KNEE_R,HIP_L,KNEE_L")
        legs.append((hips[0], knees[0]))
    return tuple(legs)


def _hip_joints(names: list[str], side: int) -> list[str]:
    return [name for name in names if _side(name) == side and "hip" in name.lower()]


def hip_lateral_joints(names: list[str]) -> tuple:
    """((frontal, transverse) of the right hip, of the left hip); None where a hip has no such joint."""
    def one(side, pattern):
        found = [name for name in _hip_joints(names, side) if re.search(pattern, name.lower())]
        return found[0] if len(found) == 1 else None

    return tuple((one(side, FRONTAL), one(side, TRANSVERSE)) for side in (RIGHT, LEFT))


def leg_lengths(model: dict, model_file, gait: PlannedGait | None) -> tuple[float, float, str]:
    """(thigh, shin, where from): a wearer's segment lengths recorded with the gait (the exoskeleton
    adjusted to its user), else the model file's (AMBER: thigh.length / shin.length; Atalante:
    geometry.thigh_length / geometry.shank_length)."""
    subject = (gait.targets.get("subject") if gait is not None else None) or {}
    if isinstance(subject, dict) and subject.get("thigh_length") and subject.get("shank_length"):
        return float(subject["thigh_length"]), float(subject["shank_length"]), f"the wearer recorded in {gait.source}"
    geometry = model.get("geometry") or {}
    if isinstance(model.get("thigh"), dict) and isinstance(model.get("shin"), dict):
        return float(model["thigh"]["length"]), float(model["shin"]["length"]), str(model_file)
    if "thigh_length" in geometry and "shank_length" in geometry:
        return float(geometry["thigh_length"]), float(geometry["shank_length"]), str(model_file)
    raise ValueError(f"model file {model_file} has no leg lengths (thigh.length and shin.length, or "
                     "geometry.thigh_length and geometry.shank_length); pass the robot's model with --model")


def robot_layout(state: Series, gait: PlannedGait | None, options: AnalysisOptions = DEFAULT_OPTIONS) -> RobotLayout:
    """Names and lengths for this run: from the options, else the gait, else the robot's model file."""
    model_file = find_model_file(gait, state.names, options)
    if model_file is None:
        raise ValueError(f"no robot model for the state's coordinates {state.names} (the bag has no gait "
                         "and no installed model has these names); pass the robot's model YAML with --model")
    model = yaml.safe_load(Path(model_file).read_text()) or {}
    if gait is not None:
        names, names_from = gait.coordinates, gait.source
    elif model.get("coordinates"):
        names, names_from = list(model["coordinates"]), str(model_file)
    else:
        names, names_from = state.names, options.state_topic
    pitch = options.pitch or "pitch"
    legs = tuple(tuple(leg) for leg in options.legs) if options.legs else leg_joints(names)
    if options.pitch or options.legs:
        names_from = "the command line" + ("" if options.pitch and options.legs else f" and {names_from}")
    missing = [name for name in (pitch, *legs[0], *legs[1]) if name not in state.names]
    if missing:
        raise ValueError(f"the state topic {options.state_topic} has no {missing} (it has {state.names}); "
                         "pass the names with --pitch and --legs HIP_R,KNEE_R,HIP_L,KNEE_L")
    thigh, shin, lengths_from = leg_lengths(model, model_file, gait)
    robot = (gait.robot if gait is not None and gait.robot else "") or str(model.get("name", "")) or "robot"
    if options.legs:       # the given names, in the plane: a 3D robot's other joints are not guessed
        roll = yaw = None
        lateral = ((None, None), (None, None))
    else:
        roll, yaw = (name if name in names else None for name in ("roll", "yaw"))
        lateral = hip_lateral_joints(names)
    present = set(state.names)
    lateral = tuple(tuple(name if name in present else None for name in leg) for leg in lateral)
    return RobotLayout(robot, pitch, legs, thigh, shin, names_from, lengths_from,
                       roll if roll in present else None, yaw if yaw in present else None, lateral)


# ------------------------------------------------------------------------------------ analysis
def _rotation(axis: int, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about the x (0), y (1) or z (2) axis."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    matrix = np.zeros((len(angle), 3, 3))
    matrix[:, axis, axis] = 1.0
    matrix[:, i, i], matrix[:, i, j], matrix[:, j, i], matrix[:, j, j] = c, -s, s, c
    return matrix


def leg_vectors(q: np.ndarray, names: list[str], layout: RobotLayout, leg: int) -> np.ndarray:
    """(N, 3) ankle (or point foot) minus hip centre, in the world frame, by the leg's forward kinematics:
    R = Rx(roll) Ry(pitch) Rz(yaw) Ry(hip) Rx(hip frontal) Rz(hip transverse); ankle = R (thigh + Ry(knee)
    shank), with the segments along -z. Coordinates a planar robot lacks are zero."""
    def angle(name):
        return q[:, names.index(name)] if name is not None else np.zeros(len(q))

    hip, knee = layout.legs[leg]
    frontal, transverse = layout.hip_lateral[leg]
    chain = [(0, layout.roll), (1, layout.pitch), (2, layout.yaw), (1, hip), (0, frontal), (2, transverse)]
    rotation = np.broadcast_to(np.eye(3), (len(q), 3, 3))
    for axis, name in chain:
        if name is not None:
            rotation = rotation @ _rotation(axis, angle(name))
    thigh = np.array([0.0, 0.0, -layout.thigh])
    shank = _rotation(1, angle(knee)) @ np.array([0.0, 0.0, -layout.shin])
    return np.einsum("nij,nj->ni", rotation, thigh + shank)


def leg_extents(state: Series, layout: RobotLayout) -> np.ndarray:
    """Vertical hip-to-foot distance of each leg (columns right, left): the lower foot's is larger."""
    return np.column_stack([-leg_vectors(state.position, state.names, layout, leg)[:, 2] for leg in (RIGHT, LEFT)])


def stance_legs(extents: np.ndarray, margin: float) -> np.ndarray:
    """Index (0 right, 1 left) of the stance leg at each sample, switching with hysteresis.

    A switch is dated back to where the feet crossed (the impact), not where the margin was passed.
    """
    stance = np.empty(len(extents), dtype=int)
    current = int(np.argmax(extents[0]))
    last_crossing = 0
    for i, (right, left) in enumerate(extents):
        other_lower_by = (left - right) if current == 0 else (right - left)
        if other_lower_by <= 0:
            last_crossing = i + 1
        elif other_lower_by > margin:
            stance[last_crossing:i] = 1 - current
            current = 1 - current
        stance[i] = current
    return stance


@dataclasses.dataclass(frozen=True)
class PhaseVariable:
    """The stance leg's phase variable p(q) over ``names``, and its rate.

    * a state-linear gait: its c . q, for the gait's own stance leg, and c' = R^T c for the other one
      (R q is the configuration relabelled into the gait's labelling);
    * else a planar robot: the linearised hip position over the stance foot,
      L_thigh (pitch + hip) + L_shin (pitch + hip + knee) (AMBER's own phase variable);
    * else (a 3D robot): the hip centre's forward (x) position over the stance ankle, by the leg's
      forward kinematics (``leg_vectors``)."""

    description: str
    names: list[str]
    layout: RobotLayout
    vectors: tuple | None = None     # (c_right, c_left) of a linear phase

    def __call__(self, q: np.ndarray, dq: np.ndarray, stance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        right = np.asarray(stance) == RIGHT
        if self.vectors is not None:
            c_right, c_left = self.vectors
            return np.where(right, q @ c_right, q @ c_left), np.where(right, dq @ c_right, dq @ c_left)
        step = 1e-6      # dp = dp/dq . dq, by a central difference along dq
        p = [-leg_vectors(q, self.names, self.layout, leg)[:, 0] for leg in (RIGHT, LEFT)]
        dp = [(leg_vectors(q - step * dq, self.names, self.layout, leg)[:, 0]
               - leg_vectors(q + step * dq, self.names, self.layout, leg)[:, 0]) / (2 * step) for leg in (RIGHT, LEFT)]
        return np.where(right, p[RIGHT], p[LEFT]), np.where(right, dp[RIGHT], dp[LEFT])


LINEARISED = "linearised hip position"


def phase_variable_for(names: list[str], gait: PlannedGait | None, layout: RobotLayout) -> PhaseVariable:
    coefficients = _gait_phase_coefficients(gait, names)
    if coefficients is not None:
        relabel = _relabel_matrix(gait, names, layout)
        own, other = coefficients, relabel.T @ coefficients
        vectors = (own, other) if gait.stance_leg == RIGHT else (other, own)
        return PhaseVariable("gait phase_coefficients", names, layout, vectors)
    if not layout.planar:
        return PhaseVariable("hip position over the stance ankle (leg kinematics)", names, layout)
    vectors = []
    for hip, knee in layout.legs:
        vector = np.zeros(len(names))
        vector[names.index(layout.pitch)] += layout.thigh + layout.shin
        vector[names.index(hip)] += layout.thigh + layout.shin
        vector[names.index(knee)] += layout.shin
        vectors.append(vector)
    return PhaseVariable(LINEARISED, names, layout, tuple(vectors))


def _gait_phase_coefficients(gait: PlannedGait | None, names: list[str]):
    """The gait's state-linear phase coefficients over ``names`` (None: no such phase, or other names)."""
    if gait is None or gait.phase_type != "state_linear" or gait.phase_coefficients is None:
        return None
    if len(gait.phase_coefficients) != len(gait.coordinates) or not set(gait.coordinates) <= set(names):
        return None
    vector = np.zeros(len(names))
    for name, value in zip(gait.coordinates, gait.phase_coefficients, strict=True):
        vector[names.index(name)] = value
    return vector


def _relabel_matrix(gait: PlannedGait | None, names: list[str], layout: RobotLayout) -> np.ndarray:
    """The gait's relabelling R over ``names`` (identity on names it lacks); without one, swap the legs."""
    matrix = np.eye(len(names))
    if gait is not None and gait.relabel is not None and set(gait.coordinates) <= set(names):
        index = [names.index(name) for name in gait.coordinates]
        matrix[np.ix_(index, index)] = gait.relabel
        return matrix
    for right, left in zip(layout.legs[0], layout.legs[1], strict=True):
        i, j = names.index(right), names.index(left)
        matrix[[i, j]] = matrix[[j, i]]
    return matrix


def planned_orbit(gait: PlannedGait | None, phase: PhaseVariable, samples: int = 8):
    """The gait's planned step as (tau, p, dp), tau = normalised step time: its trajectory nodes,
    densified by cubic Hermite interpolation of q (with dq) and dq (with ddq), through the measured
    portrait's phase variable. None when the gait has no trajectory on the state's coordinates."""
    names = phase.names
    if gait is None or len(gait.t) < 2 or len(gait.q) != len(gait.t) or not set(gait.coordinates) <= set(names):
        return None
    t = gait.t - gait.t[0]
    fine = np.concatenate([np.linspace(a, b, samples, endpoint=False) for a, b in zip(t[:-1], t[1:], strict=True)]
                          + [t[-1:]])
    columns = [names.index(name) for name in gait.coordinates]
    q, dq = np.zeros((len(fine), len(names))), np.zeros((len(fine), len(names)))
    for k, column in enumerate(columns):
        q[:, column] = _hermite(t, gait.q[:, k], gait.dq[:, k], fine)
        dq[:, column] = (_hermite(t, gait.dq[:, k], gait.ddq[:, k], fine) if len(gait.ddq) == len(t)
                         else np.interp(fine, t, gait.dq[:, k]))
    p, dp = phase(q, dq, np.full(len(fine), gait.stance_leg))
    return fine / t[-1], p, dp


def _hermite(t: np.ndarray, y: np.ndarray, dy: np.ndarray, at: np.ndarray) -> np.ndarray:
    interval = np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 2)
    h = t[interval + 1] - t[interval]
    s = (at - t[interval]) / h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    return h00 * y[interval] + h10 * h * dy[interval] + h01 * y[interval + 1] + h11 * h * dy[interval + 1]


def detect_impacts(t: np.ndarray, stance: np.ndarray, p: np.ndarray, options: AnalysisOptions) -> np.ndarray:
    """Impact times from stance-leg switches and phase resets, debounced by ``min_step_duration``."""
    switches = np.flatnonzero(np.diff(stance) != 0) + 1
    spread = np.nanpercentile(p, 95) - np.nanpercentile(p, 5)
    resets = np.flatnonzero(np.diff(p) < -options.reset_fraction * spread) + 1
    return _debounce(np.concatenate([t[switches], t[resets]]), options.min_step_duration)


def _debounce(times: np.ndarray, min_gap: float) -> np.ndarray:
    kept: list[float] = []
    for time_ in np.sort(times):
        if not kept or time_ - kept[-1] >= min_gap:
            kept.append(float(time_))
    return np.array(kept)



def _stance_per_step(t: np.ndarray, stance: np.ndarray, impacts: np.ndarray) -> np.ndarray:
    """Between two recorded impacts, the stance leg the data shows most of the time (the lower foot
    is ambiguous by a few mm around a flat-footed impact)."""
    result = stance.copy()
    edges = np.concatenate([[-np.inf], impacts, [np.inf]])
    for start, end in zip(edges[:-1], edges[1:], strict=True):
        inside = (t >= start) & (t < end)
        if inside.any():
            result[inside] = int(np.round(stance[inside].mean()))
    return result


def analyse(run: RecordedRun, options: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
    """All numbers behind the plots, as plain Python (JSON-able) plus arrays under ``_arrays``."""
    state = run.state
    layout = robot_layout(state, run.gait, options)
    t = state.stamp
    stance = stance_legs(leg_extents(state, layout), options.stance_margin)
    phase = phase_variable_for(state.names, run.gait, layout)
    p, dp = phase(state.position, state.velocity, stance)
    if len(run.event_times):
        impacts, impact_source = _debounce(run.event_times, options.min_step_duration), options.events_topic
    elif len(run.step_count_times):
        impacts, impact_source = _debounce(run.step_count_times, options.min_step_duration), options.steps_topic
    else:
        impacts, impact_source = detect_impacts(t, stance, p, options), IMPACTS_FROM_DATA
    if impact_source != IMPACTS_FROM_DATA:       # the recorded impacts split the steps: one stance leg each
        stance = _stance_per_step(t, stance, impacts)
        p, dp = phase(state.position, state.velocity, stance)
    steps = [(a, b) for a, b in zip(impacts[:-1], impacts[1:], strict=True)]
    summary = {
        "bag": run.bag,
        "robot": layout.robot,
        "layout": {"pitch": layout.pitch, "legs": {"right": list(layout.legs[0]), "left": list(layout.legs[1])},
                   "roll": layout.roll, "yaw": layout.yaw,
                   "hip_lateral": {"right": list(layout.hip_lateral[0]), "left": list(layout.hip_lateral[1])},
                   "names_from": layout.names_from},
        "bag_state_messages": int(len(t)),
        "time_origin_ns": int(run.origin_ns),
        "time_span": [float(t[0]), float(t[-1])],
        "leg_lengths": {"thigh": layout.thigh, "shin": layout.shin, "from": layout.lengths_from},
        "phase_from": phase.description,
        "impact_source": impact_source,
        "impact_times": [float(run.origin_ns * 1e-9 + x) for x in impacts],      # s since 1970 (stamps)
        "impact_times_from_start": [float(x) for x in impacts],
        "step_durations": [float(b - a) for a, b in steps],
        "steps": len(steps),
        "loop_period": _period_stats(np.diff(t)),
        "receive_period": _period_stats(np.diff(np.sort(state.log_time))),
        "phase": {"p_min": float(np.nanmin(p)), "p_max": float(np.nanmax(p))},
    }
    if run.gait is not None:
        summary["gait"] = {"source": run.gait.source, "robot": run.gait.robot, "phase_type": run.gait.phase_type,
                           "step_duration": run.gait.step_duration}
        summary["planned_step_duration"] = run.gait.step_duration
    if summary["step_durations"]:
        durations = np.array(summary["step_durations"])
        summary["step_duration_mean"] = float(durations.mean())
        summary["step_duration_std"] = float(durations.std())
    arrays = {"t": t, "p": p, "dp": dp, "stance": stance, "impacts": impacts,
              "planned": planned_orbit(run.gait, phase)}
    if arrays["planned"] is not None:
        _, planned_p, planned_dp = arrays["planned"]
        summary["planned_orbit"] = {"p_min": float(planned_p.min()), "p_max": float(planned_p.max()),
                                    "dp_min": float(planned_dp.min()), "dp_max": float(planned_dp.max())}
    summary["phase_portrait"] = _phase_portrait_stats(t, p, dp, steps, arrays["planned"], options.phase_samples)
    if run.command is not None:
        summary["tracking"], arrays["errors"] = _tracking(state, run.command)
        summary["torque"], arrays["torque"] = _torques(run.command, steps)
    if len(run.speed_commands):
        summary["speed"] = speed_per_step(run, impacts)
    summary.update(_diagnostics_at_walk_end(run, options.walk_end))
    if options.notes:
        summary["notes"] = [[str(name), str(text)] for name, text in options.notes]
    summary["_arrays"] = arrays
    summary["_steps"] = steps
    return summary


def speed_per_step(run: RecordedRun, impacts: np.ndarray) -> dict:
    """The commanded speed (cmd_vel) against the measured mean forward speed of every step, and where the
    controller's speed gaits took over. The measured speed is the recorded state's forward position at each
    footstrike (the controller's step count, else the impacts found), not the controller's own figure,
    which it is compared with (``controller_agreement``)."""
    state = run.state
    if FORWARD not in state.names:
        return {"unavailable": f"the state has no {FORWARD!r} coordinate (the forward position)"}
    counts, times, baseline, footstrikes_from = _footstrikes(run, impacts)
    measured = speed_steps.step_speeds(state.stamp, state.column("position", FORWARD), counts, times)
    commands = run.speed_commands[np.isfinite(run.speed_commands[:, 1])]     # the controller refuses the others
    changes = speed_steps.command_changes([(_count_at(t, counts, times, baseline), v) for t, v in commands])
    positions = _positions(commands, counts, times, baseline)
    controller = _controller_values(run.diagnostics)
    overs = speed_steps.take_overs(controller)
    limits = speed_steps.speed_range(controller)
    return {
        "forward_coordinate": FORWARD, "footstrikes_from": footstrikes_from, "tolerance": speed_steps.SETTLE_TOLERANCE,
        "cmd_vel_messages": int(len(run.speed_commands)),
        "cmd_vel_non_finite": int(len(run.speed_commands) - len(commands)), "limits": list(limits) if limits else None,
        "commands": [{"step": count, "speed": speed, "position": position}
                     for (count, speed), position in zip(changes, positions, strict=True)],
        "steps": _step_rows(measured, changes, limits),
        "take_overs": [{"step": step, "speed": speed} for step, speed in overs],
        "segments": speed_steps.segments(changes, measured, overs, limits=limits),
        "last_footstrike": int(counts[-1]) if len(counts) else 0,
        "controller_agreement": speed_steps.agreement(measured, speed_steps.controller_history(controller)),
    }


def _footstrikes(run: RecordedRun, impacts: np.ndarray) -> tuple[np.ndarray, np.ndarray, int, str]:
    """(count, time) of every footstrike, the count before the first, and where they came from: the
    controller's step counter, else the impacts found, numbered from 1."""
    if not len(run.step_counter):
        return np.arange(1, len(impacts) + 1), np.asarray(impacts, dtype=float), 0, "impacts (numbered from 1)"
    counts, times = run.step_counter[:, 1].astype(int), run.step_counter[:, 0]
    strikes = np.flatnonzero(np.diff(counts) > 0) + 1     # the first value is the latched count, not a footstrike
    return counts[strikes], times[strikes], int(counts[0]), "the controller's step count"


def _step_rows(measured: dict[int, float], changes, limits) -> list[dict]:
    """Each step's measured speed, the speed commanded when it began, and its error against that speed
    as the controller clamps it."""
    rows = []
    for step in sorted(measured):
        commanded = speed_steps.commanded_for(step, changes)
        target = float(np.clip(commanded, *limits)) if commanded is not None and limits else commanded
        rows.append({"step": step, "measured": measured[step], "commanded": commanded,
                     "error": measured[step] / target - 1.0 if target else None})
    return rows


def _count_at(time_: float, counts: np.ndarray, times: np.ndarray, baseline: int) -> int:
    """The footstrike count in force at ``time_`` (``baseline`` before the first footstrike)."""
    index = int(np.searchsorted(times, time_, side="right")) - 1
    return int(counts[index]) if index >= 0 else baseline


def _positions(commands: np.ndarray, counts: np.ndarray, times: np.ndarray, baseline: int) -> list[float]:
    """Where each command that changed the speed arrived, in footstrikes: the count in force plus the part
    of the step walked by then."""
    positions = []
    for index in speed_steps.change_indices(commands[:, 1]):
        time_ = commands[index, 0]
        following = int(np.searchsorted(times, time_, side="right"))
        fraction = 0.0
        if 0 < following < len(times):
            fraction = (time_ - times[following - 1]) / (times[following] - times[following - 1])
        positions.append(_count_at(time_, counts, times, baseline) + float(fraction))
    return positions


def _controller_values(diagnostics: list[tuple[float, dict]]) -> list[dict]:
    """The values of the controller's status (the one reporting ``speed_library``) in every diagnostics message."""
    return [values for _, statuses in diagnostics for values in statuses.values() if "speed_library" in values]


def _diagnostics_at_walk_end(run: RecordedRun, walk_end: float | None) -> dict:
    """The last diagnostics of the walk: before ``walk_end`` (s since 1970) when given, so that the
    shutdown (a controller that sees its robot go silent) is not reported as the walk's state."""
    if not run.diagnostics:
        return {}
    if walk_end is None:
        return {"diagnostics_last": run.diagnostics[-1][1]}
    end = walk_end - run.origin_ns * 1e-9
    before = [values for stamp, values in run.diagnostics if stamp <= end]
    after = [values for stamp, values in run.diagnostics if stamp > end]
    result = {"walk_end_from_start": float(end), "diagnostics_after_walk_end": _status_changes(after)}
    if before:
        result["diagnostics_last"] = before[-1]
    return result


def _status_changes(diagnostics: list[dict]) -> list[dict]:
    """{status name: message} each time a message changed (what the shutdown looked like)."""
    changes, last = [], {}
    for values in diagnostics:
        messages = {name: status.get("message", "") for name, status in values.items()}
        if messages != last:
            changes.append(messages)
            last = messages
    return changes


def _period_stats(periods: np.ndarray) -> dict:
    periods = periods[np.isfinite(periods)]
    if not len(periods):
        return {}
    ms = periods * 1e3
    return {"count": int(len(ms)), "mean_ms": float(ms.mean()), "p50_ms": float(np.percentile(ms, 50)),
            "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()), "min_ms": float(ms.min())}


def _tracking(state: Series, command: Series):
    """Actual minus desired position of each commanded joint, desired interpolated at state stamps."""
    stats, errors = {}, {}
    inside = (state.stamp >= command.stamp[0]) & (state.stamp <= command.stamp[-1])
    for j, name in enumerate(command.names):
        if name not in state.names:
            continue
        desired = np.interp(state.stamp[inside], command.stamp, command.position[:, j])
        error = state.column("position", name)[inside] - desired
        errors[name] = (state.stamp[inside], error)
        stats[name] = {"rms": float(np.sqrt(np.nanmean(error ** 2))), "max_abs": float(np.nanmax(np.abs(error)))}
    return stats, errors


def _torques(command: Series, steps):
    """Torque statistics and the integral of the squared torque sum over each step (trapezoid)."""
    t, u = command.stamp, command.effort
    if u.size == 0 or np.all(np.isnan(u)):
        return {}, None
    squared = np.nansum(u ** 2, axis=1)
    per_step = []
    for start, end in steps:
        inside = (t >= start) & (t < end)
        per_step.append(float(np.trapezoid(squared[inside], t[inside])) if inside.sum() > 1 else float("nan"))
    stats = {
        "joints": list(command.names),
        "max_abs": {name: float(np.nanmax(np.abs(u[:, j]))) for j, name in enumerate(command.names)},
        "rms": {name: float(np.sqrt(np.nanmean(u[:, j] ** 2))) for j, name in enumerate(command.names)},
        "squared_sum_integral_per_step": per_step,
    }
    return stats, (t, u, squared)


def _phase_portrait_stats(t, p, dp, steps, planned, samples: int) -> dict:
    """Steps in the portrait, the band's width and, with a planned orbit, how far the measured mean is
    from it on normalised step time (RMS of p and dp differences)."""
    grid, curves_p, _, mean_p, band = phase_band(t, p, dp, steps, samples)
    if curves_p is None:
        return {"steps": 0}
    stats = {"steps": int(len(curves_p)), "mean_dp_max_std": float(band[1].max())}
    if planned is not None:
        tau, planned_p, planned_dp = planned
        stats["planned_rms_p"] = float(np.sqrt(np.mean((mean_p - np.interp(grid, tau, planned_p)) ** 2)))
        stats["planned_rms_dp"] = float(np.sqrt(np.mean((band[0] - np.interp(grid, tau, planned_dp)) ** 2)))
    return stats


# ------------------------------------------------------------------------------------- outputs
def write_outputs(summary: dict, output_dir, options: AnalysisOptions = DEFAULT_OPTIONS) -> dict[str, Path]:
    """The plots, report.html, summary.txt and summary.json of ``analyse``'s summary (hzd_logging.report)."""
    return report.write_outputs(summary, output_dir, options)


# ----------------------------------------------------------------------------------------- CLI
def _legs_argument(text: str) -> tuple:
    names = [name.strip() for name in text.split(",")]
    if len(names) != 4 or not all(names):
        raise argparse.ArgumentTypeError(f"--legs takes HIP_R,KNEE_R,HIP_L,KNEE_L (4 names), got {text!r}")
    return (names[0], names[1]), (names[2], names[3])


def _note_argument(text: str) -> tuple[str, str]:
    name, separator, value = text.partition("=")
    if not separator or not name.strip():
        raise argparse.ArgumentTypeError(f"--note takes NAME=TEXT, got {text!r}")
    return name.strip(), value.strip()


def build_parser() -> argparse.ArgumentParser:
    defaults = AnalysisOptions()
    parser = argparse.ArgumentParser(prog="hzd-analyze",
                                     description="Plots, an HTML report and a summary of a walking run from a bag")
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("-o", "--output", help="output directory (default <bag>_analysis)")
    parser.add_argument("--state-topic", default=defaults.state_topic)
    parser.add_argument("--command-topic", default=defaults.command_topic)
    parser.add_argument("--diagnostics-topic", default=defaults.diagnostics_topic)
    parser.add_argument("--events-topic", default=defaults.events_topic)
    parser.add_argument("--steps-topic", default=defaults.steps_topic,
                        help="the controller's step counter (std_msgs/UInt32): impacts when there is no events topic")
    parser.add_argument("--cmd-vel-topic", default=defaults.cmd_vel_topic,
                        help="speed commands (geometry_msgs/Twist): with any, the speed per step figure and table")
    parser.add_argument("--gait-topic", help="topic of the gait (default: any hzd_interfaces/msg/Gait topic)")
    parser.add_argument("--gait-file", help="gait YAML file to use instead of the gait recorded in the bag")
    parser.add_argument("--model", help="robot model YAML with the leg lengths (default: the gait's robot model, "
                                        "else the installed model with the state's coordinates)")
    parser.add_argument("--pitch", help="the torso/pelvis pitch coordinate (default: pitch)")
    parser.add_argument("--legs", type=_legs_argument, metavar="HIP_R,KNEE_R,HIP_L,KNEE_L",
                        help="the legs' sagittal hip and knee coordinates (default: found by name in the gait)")
    parser.add_argument("--stance-margin", type=float, default=defaults.stance_margin,
                        help="m the other foot must be lower to switch stance (default 0.002)")
    parser.add_argument("--min-step-duration", type=float, default=defaults.min_step_duration)
    parser.add_argument("--walk-end", type=float, metavar="SECONDS",
                        help="when the walk ended, s since 1970: the summary reports the diagnostics before it "
                             "(the demo passes the time its shutdown began)")
    parser.add_argument("--note", type=_note_argument, action="append", default=[], metavar="NAME=TEXT",
                        help="a line for the top of the report's summary table (repeatable)")
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    options = AnalysisOptions(
        state_topic=args.state_topic, command_topic=args.command_topic, diagnostics_topic=args.diagnostics_topic,
        events_topic=args.events_topic, steps_topic=args.steps_topic, cmd_vel_topic=args.cmd_vel_topic,
        gait_topic=args.gait_topic,
        gait_file=args.gait_file, model_file=args.model,
        pitch=args.pitch, legs=args.legs, stance_margin=args.stance_margin, min_step_duration=args.min_step_duration,
        walk_end=args.walk_end, notes=tuple(args.note),
    )
    output = Path(args.output) if args.output else Path(str(Path(args.bag).resolve()) + "_analysis")
    try:
        run = load_run(args.bag, options)
    except (OSError, ValueError) as error:        # no bag, not a bag, a broken metadata.yaml, no state
        print(f"hzd-analyze: {error}", file=sys.stderr)
        return 2
    for note in run.recovery:                      # files not finalised: what was read of them
        print(f"hzd-analyze: {note}", file=sys.stderr)
    try:
        summary = analyse(run, options)
    except ValueError as error:                    # too little of a walk to analyse
        print(f"hzd-analyze: {error}", file=sys.stderr)
        return 2
    files = write_outputs(summary, output, options)
    print((output / "summary.txt").read_text(), end="")
    print(f"wrote {', '.join(sorted(files))} to {output}")
    print(f"report: {files['report.html']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
