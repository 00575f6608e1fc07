"""The gait: everything needed to execute and analyse one periodic HZD walking gait.

A gait file is self-describing YAML (format version ``FORMAT_VERSION``). Top-level keys:

``format``        file format version
``robot``         ``{name, model, model_sha256}``: ``model`` is the robot model file, as a path
                  relative to the gait file's folder when it is saved (absolute in memory);
                  ``model_sha256`` the SHA-256 of that file's content when the gait was planned
                  (a controller refuses a gait planned on a model other than its own)
``coordinates``   names of q, in order
``actuated``      names of the actuated coordinates (the outputs' order)
``relabel``       the n x n relabelling matrix R of the reset map
``contact``       ``{stance_foot, swing_foot, type}`` frame names in the model
``weights``       ``{w1, w2}`` of the cost ``w1 ||U||^2 + w2 ||S_e||_2^2``
``bezier``        ``{degree, outputs, alpha}``: alpha is k x (degree + 1)
``phase``         ``{type, ...}``: ``state_linear`` has ``coefficients`` c (tau_raw = c . q) and
                  ``range`` [theta_plus, theta_minus] (tau = (c.q - theta_plus) / (theta_minus -
                  theta_plus)); ``time`` uses t / step_duration
``step_duration`` seconds
``post_impact``   ``{q, dq}``: the state right after impact (start of the step)
``trajectory``    ``{t, q, dq, ddq, u}`` at the collocation nodes of one step; the last node is
                  the pre-impact state
``metrics``       ``saltation_norm`` (largest singular value of S_e), ``torque_cost``, solver
                  ``status``, ``iterations``, ``wall_time`` and whatever else the planner adds
``targets``       what was asked for (speed, step length, ...), optional

A loaded gait must agree with itself (:mod:`hzd_core.gait_consistency`: the Bezier outputs reproduce the
trajectory's joints at the nodes, the output dynamics hold with the recorded gains, the post-impact state
is the first node, the step lasts as long as its nodes), or loading fails with a ``ValueError`` naming the
figure.
"""

from __future__ import annotations

import numbers
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from hzd_core.files import write_atomic
from hzd_core.gait_consistency import check_self_consistency

FORMAT_VERSION = 1
MAX_FILE_BYTES = 4 * 1024 * 1024     # a gait file is 20-30 kB; refuse anything far larger before parsing
MAX_SCALARS = 1_000_000              # numbers in one gait, all arrays together
TOP_LEVEL_KEYS = frozenset({"format", "robot", "coordinates", "actuated", "relabel", "contact", "weights", "bezier",
                            "phase", "step_duration", "post_impact", "trajectory", "metrics", "targets"})
REQUIRED_KEYS = TOP_LEVEL_KEYS - {"metrics", "targets"}
NODE_ARRAYS = {"q": "coordinates", "dq": "coordinates", "ddq": "coordinates", "u": "actuated"}


class GaitFileError(ValueError):
    """A gait file (or dict) that cannot be a gait; the message says what to fix."""


@dataclass
class Gait:
    robot: str
    model_file: str
    coordinates: list[str]
    actuated: list[str]
    relabel: np.ndarray
    contact: dict
    weights: dict
    bezier_degree: int
    outputs: list[str]
    alpha: np.ndarray
    phase: dict
    step_duration: float
    post_impact_q: np.ndarray
    post_impact_dq: np.ndarray
    trajectory: dict
    metrics: dict = field(default_factory=dict)
    targets: dict = field(default_factory=dict)
    model_sha256: str = ""      # content hash of the model the gait was planned on ("" = not recorded)

    def __post_init__(self):
        self.relabel = np.asarray(self.relabel, dtype=float)
        self.alpha = np.asarray(self.alpha, dtype=float)
        self.post_impact_q = np.asarray(self.post_impact_q, dtype=float)
        self.post_impact_dq = np.asarray(self.post_impact_dq, dtype=float)
        self.trajectory = {key: np.asarray(value, dtype=float) for key, value in self.trajectory.items()}
        self.validate()

    def validate(self) -> None:
        """Refuse a half-defined gait with a message that says what is wrong.

        Every gait the stack executes or serves passes here: finite arrays of the declared shapes,
        a positive finite step duration, a phase that defines a phase, trajectory nodes in time order."""
        for name in ("coordinates", "actuated", "outputs"):
            names = getattr(self, name)
            if not (isinstance(names, (list, tuple)) and names and all(isinstance(item, str) for item in names)
                    and len(set(names)) == len(names)):
                raise ValueError(f"invalid gait: {name} must be a non-empty list of distinct names, got {names!r}")
        n = len(self.coordinates)
        k = len(self.outputs)
        problems = []
        if not isinstance(self.bezier_degree, numbers.Integral) or isinstance(self.bezier_degree, bool) or not \
                0 < self.bezier_degree <= 20:
            raise ValueError(f"invalid gait: bezier degree must be an integer in 1..20, got {self.bezier_degree!r}")
        if self.alpha.shape != (k, self.bezier_degree + 1):
            problems.append(f"bezier alpha is {self.alpha.shape}, expected ({k}, {self.bezier_degree + 1})")
        if self.relabel.shape != (n, n):
            problems.append(f"relabel is {self.relabel.shape}, expected ({n}, {n})")
        if not set(self.actuated) <= set(self.coordinates):
            problems.append("actuated names must be coordinates")
        if self.post_impact_q.shape != (n,) or self.post_impact_dq.shape != (n,):
            problems.append("post_impact q and dq must have one entry per coordinate")
        if not (_is_number(self.step_duration) and 0 < self.step_duration < float("inf")):
            problems.append(f"step_duration must be a positive finite number of seconds, got {self.step_duration!r}")
        problems += _phase_problems(self.phase, n)
        for name, values in (("bezier alpha", self.alpha), ("relabel", self.relabel),
                             ("post_impact q", self.post_impact_q), ("post_impact dq", self.post_impact_dq)):
            if not np.all(np.isfinite(values)):
                problems.append(f"{name} has non-finite values")
        problems += _trajectory_problems(self.trajectory, n, len(self.actuated))
        for key, value in dict(self.weights).items():
            if not (_is_number(value) and np.isfinite(value) and value >= 0):
                problems.append(f"weight {key} must be a finite non-negative number, got {value!r}")
        if problems:
            raise ValueError("invalid gait: " + "; ".join(problems))

    # ---------------------------------------------------------------- phase
    def phase_of(self, q, t: float | None = None) -> float:
        """Unclipped phase tau of configuration q (or time t for a time phase)."""
        if self.phase["type"] == "time":
            if t is None:
                raise ValueError("a time-phase gait needs the time since the step started")
            return t / self.step_duration
        theta_plus, theta_minus = self.phase["range"]
        theta = float(np.dot(self.phase["coefficients"], q))
        return (theta - theta_plus) / (theta_minus - theta_plus)

    def planned_model_digest(self) -> str:
        """The recorded content hash of the planning model, else the hash of the model file it names."""
        if self.model_sha256:
            return self.model_sha256
        try:
            from hzd_core.models import model_digest

            return model_digest(self.model_file)
        except OSError:
            return ""

    # ---------------------------------------------------------------- file I/O
    def to_dict(self, relative_to: Path | None = None) -> dict:
        model = self.model_file
        if relative_to is not None:
            model = os.path.relpath(Path(self.model_file).resolve(), Path(relative_to).resolve())
        return {
            "format": FORMAT_VERSION,
            "robot": {"name": self.robot, "model": model, "model_sha256": self.planned_model_digest()},
            "coordinates": list(self.coordinates),
            "actuated": list(self.actuated),
            "relabel": self.relabel.tolist(),
            "contact": dict(self.contact),
            "weights": {key: float(value) for key, value in self.weights.items()},
            "bezier": {"degree": int(self.bezier_degree), "outputs": list(self.outputs), "alpha": self.alpha.tolist()},
            "phase": plain(self.phase),
            "step_duration": float(self.step_duration),
            "post_impact": {"q": self.post_impact_q.tolist(), "dq": self.post_impact_dq.tolist()},
            "trajectory": {key: value.tolist() for key, value in self.trajectory.items()},
            "metrics": plain(self.metrics),
            "targets": plain(self.targets),
        }

    @classmethod
    def from_dict(cls, data: dict, relative_to: Path | None = None) -> Gait:
        if not isinstance(data, dict):
            raise GaitFileError(f"a gait is a mapping of keys, got {type(data).__name__}")
        if data.get("format") != FORMAT_VERSION:
            raise GaitFileError(f"gait format {data.get('format')!r} is not supported (expected {FORMAT_VERSION})")
        _check_keys(data)
        try:
            gait = cls._from_checked_dict(data, relative_to)
        except (TypeError, KeyError, AttributeError, IndexError) as error:
            # a value of the wrong kind somewhere (a string for a list, a list for a number, ...)
            raise GaitFileError(f"invalid gait: {type(error).__name__}: {error}") from None
        # a file can be edited and re-hashed: its parts must still agree (figures on a robot model:
        # hzd_core.gait_model_check, at the entries that know the receiving side's model)
        check_self_consistency(gait)
        return gait

    @classmethod
    def _from_checked_dict(cls, data: dict, relative_to: Path | None) -> Gait:
        model = data["robot"]["model"]
        if relative_to is not None and not os.path.isabs(model):
            model = str((Path(relative_to) / model).resolve())
        from hzd_core.models import local_model_file

        model = local_model_file(data["robot"]["name"], model)
        return cls(
            robot=data["robot"]["name"],
            model_file=model,
            coordinates=data["coordinates"],
            actuated=data["actuated"],
            relabel=data["relabel"],
            contact=data["contact"],
            weights=data["weights"],
            bezier_degree=data["bezier"]["degree"],
            outputs=data["bezier"]["outputs"],
            alpha=data["bezier"]["alpha"],
            phase=data["phase"],
            step_duration=data["step_duration"],
            post_impact_q=data["post_impact"]["q"],
            post_impact_dq=data["post_impact"]["dq"],
            trajectory=data["trajectory"],
            metrics=data.get("metrics", {}),
            targets=data.get("targets", {}),
            model_sha256=str(data["robot"].get("model_sha256") or ""),
        )

    def save(self, path) -> Path:
        """Write atomically: a reader never sees a half-written gait file."""
        path = Path(path)
        return write_atomic(path, yaml.safe_dump(self.to_dict(relative_to=path.parent), sort_keys=False, width=120))

    @classmethod
    def load(cls, path) -> Gait:
        """Read a gait file: bounded in size, no YAML aliases, every key known, every value checked."""
        path = Path(path)
        with open(path, "rb") as handle:
            text = handle.read(MAX_FILE_BYTES + 1)
        if len(text) > MAX_FILE_BYTES:
            raise GaitFileError(f"{path} is larger than {MAX_FILE_BYTES // 1024} KiB: not a gait file")
        return cls.from_dict(parse_gait_yaml(text, str(path)), relative_to=path.parent)


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, bool)


def parse_gait_yaml(text: bytes | str, source: str = "gait") -> dict:
    """YAML -> plain data, refusing aliases (a few kB of aliases can expand to gigabytes) and huge inputs."""
    if len(text) > MAX_FILE_BYTES:
        raise GaitFileError(f"{source} is larger than {MAX_FILE_BYTES // 1024} KiB: not a gait file")
    try:
        data = yaml.load(text, Loader=_SafeLoader)          # noqa: S506 -- a safe loader, C where available
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(error, "problem", None) or str(error).splitlines()[0]
        raise GaitFileError(f"{source} is not valid YAML: {problem}{where}") from None
    _check_no_sharing(data, source)
    return data


_SafeLoader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _check_no_sharing(data, source: str) -> None:
    """An alias makes one object appear twice in the loaded tree: refuse it, and count the scalars."""
    seen: set[int] = set()
    scalars = 0
    stack = [data]
    while stack:
        item = stack.pop()
        if isinstance(item, (dict, list)):
            if id(item) in seen:
                raise GaitFileError(f"{source} uses YAML aliases (anchors and *references), which gait files never do")
            seen.add(id(item))
            stack.extend(item.values() if isinstance(item, dict) else item)
            if isinstance(item, dict):
                stack.extend(item.keys())
        else:
            scalars += 1
            if scalars > MAX_SCALARS:
                raise GaitFileError(f"{source} holds more than {MAX_SCALARS} values: not a gait file")


def _check_keys(data: dict) -> None:
    unknown = sorted(str(key) for key in data if key not in TOP_LEVEL_KEYS)
    missing = sorted(REQUIRED_KEYS - set(data))
    if unknown or missing:
        raise GaitFileError("invalid gait: " + "; ".join(
            ([f"unknown keys {unknown}"] if unknown else []) + ([f"missing keys {missing}"] if missing else [])))
    for key, parts in (("robot", ("name", "model")), ("bezier", ("degree", "outputs", "alpha")),
                       ("post_impact", ("q", "dq"))):
        if not isinstance(data[key], dict) or any(part not in data[key] for part in parts):
            raise GaitFileError(f"invalid gait: {key} must be a mapping with keys {list(parts)}")
    for key in ("contact", "weights", "phase", "trajectory"):
        if not isinstance(data[key], dict):
            raise GaitFileError(f"invalid gait: {key} must be a mapping")


def _phase_problems(phase: dict, n: int) -> list[str]:
    kind = phase.get("type")
    if kind == "time":
        return []
    if kind != "state_linear":
        return [f"unknown phase type {kind!r} (expected 'state_linear' or 'time')"]
    try:
        coefficients = np.asarray(phase["coefficients"], dtype=float)
        theta_plus, theta_minus = (float(value) for value in phase["range"])
    except (KeyError, TypeError, ValueError):
        return ["a state_linear phase needs coefficients (one per coordinate) and a range [theta_plus, theta_minus]"]
    problems = []
    if coefficients.shape != (n,) or not np.all(np.isfinite(coefficients)) or not np.any(coefficients):
        problems.append(f"phase coefficients must be {n} finite numbers, not all zero")
    if not (np.isfinite(theta_plus) and np.isfinite(theta_minus) and theta_plus != theta_minus):
        problems.append(f"phase range [{theta_plus}, {theta_minus}] must be two different finite numbers")
    return problems


def _trajectory_problems(trajectory: dict, n: int, m: int) -> list[str]:
    """t strictly increasing; q, dq, ddq (N x n), u (N x m) and any other array (N rows) finite."""
    if not trajectory:
        return []
    t = trajectory.get("t")
    if t is None or t.ndim != 1 or t.size < 2:
        return ["trajectory t must list the time of at least two nodes"]
    problems = []
    if not (np.all(np.isfinite(t)) and np.all(np.diff(t) > 0)):
        problems.append("trajectory t must be finite and strictly increasing")
    widths = {"coordinates": n, "actuated": m}
    for key, values in trajectory.items():
        if key == "t":
            continue
        if values.ndim != 2 or t.size not in values.shape:
            problems.append(f"trajectory {key} has shape {values.shape}, expected one row per node ({t.size})")
            continue
        width = widths.get(NODE_ARRAYS.get(key, ""))
        if width is not None and sorted(values.shape) != sorted((t.size, width)):
            problems.append(f"trajectory {key} has shape {values.shape}, expected ({t.size}, {width})")
        if not np.all(np.isfinite(values)):
            problems.append(f"trajectory {key} has non-finite values")
    return problems


def plain(value):
    """Convert numpy values nested in dicts/lists to plain Python for YAML (keys as they are)."""
    if isinstance(value, dict):
        return {key: plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(item) for item in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value
