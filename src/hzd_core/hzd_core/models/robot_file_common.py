"""What every robot description file shares, whatever its family: reading it, one-line errors that name the file
and the key, the checks of plain values, the derived parameter file named by its content, and the refusal of a
gait planned on another version of the file or of its URDF (docs/robots.md).

:mod:`hzd_core.planar.robot_file` reads planar point-foot bipeds and :mod:`hzd_core.flat_foot.robot_file`
floating-base bipeds on flat feet; both build on this module.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import stat
from dataclasses import dataclass
from pathlib import Path

import yaml

from hzd_core import robots
from hzd_core.files import write_atomic

MAX_FILE_BYTES = 1024 * 1024
MAX_URDF_BYTES = 64 * 1024 * 1024       # TALOS's reduced URDF is 0.1 MB; with inline meshes a URDF may be more
DYNAMICS_TOLERANCE = 1e-9                   # relative to the largest entry of M and h
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]{0,63}")


class RobotFileError(ValueError):
    """A robot description file that cannot describe a robot; the one-line message names the file and the key."""


@dataclass(frozen=True)
class ReadRobotFile:
    """What every family's validated robot file carries: where it and its URDF are, by content, and the derived
    parameter file its model is built from (each family adds what it read from the URDF)."""

    path: Path
    sha256: str
    urdf_path: Path
    urdf_sha256: str
    name: str
    label: str
    parameters: dict                   # the derived parameter file

    def model_text(self) -> str:
        return yaml.safe_dump(self.parameters, sort_keys=False)


@dataclass(frozen=True)
class LoadedRobot:
    """A registered robot file's robot, what it was read from, and how its model matched Pinocchio's."""

    robot: robots.Robot
    source: ReadRobotFile              # the family's validated robot file
    dynamics: dict                     # {mass_matrix, bias, scale}: the model against Pinocchio on the URDF


class Keys:
    """One-line errors that name the robot file and the key, and the checks of plain values."""

    def __init__(self, path: Path):
        self.path = path

    def error(self, key: str, message: str) -> RobotFileError:
        return RobotFileError(f"{self.path}: {key}: {message}")

    def number(self, key: str, value, *, positive: bool = False, non_negative: bool = False) -> float:
        try:
            finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
        except OverflowError:            # an integer too large for a float
            finite = False
        if not finite:
            raise self.error(key, f"expected a finite number, got {str(value)[:40]!r}")
        if (positive and value <= 0) or (non_negative and value < 0):
            raise self.error(key, f"must be {'positive' if positive else '>= 0'}, got {value!r}")
        return float(value)

    def counts(self, key: str, value) -> int:
        """A positive whole number of encoder counts (a float or a bool is refused)."""
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise self.error(key, f"expected a positive whole number of counts, got {str(value)[:40]!r}")
        return value

    def node_count(self, key: str, value, most: int) -> int:
        """An odd number of collocation nodes (Hermite-Simpson knots and midpoints) in 5..``most``."""
        if isinstance(value, bool) or not isinstance(value, int) or not 5 <= value <= most or value % 2 == 0:
            raise self.error(key, f"expected an odd whole number of collocation nodes in 5..{most}, "
                                  f"got {str(value)[:40]!r}")
        return value

    def pair(self, key: str, value) -> list[float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            raise self.error(key, f"expected [low, high], got {value!r}")
        low, high = (self.number(key, v) for v in value)
        if not low < high:
            raise self.error(key, f"empty range [{low:g}, {high:g}]")
        return [low, high]

    def string(self, key: str, value) -> str:
        if not isinstance(value, str) or not value:
            raise self.error(key, f"expected a name, got {value!r}")
        return value

    def mapping(self, key: str, value, known) -> dict:
        if not isinstance(value, dict):
            raise self.error(key, f"expected a mapping, got {value!r}")
        unknown = sorted(set(value) - set(known), key=str)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", f"unknown key (known: {', '.join(known)})")
        return value


def robot_name(keys: Keys, value) -> str:
    if not isinstance(value, str) or not NAME_PATTERN.fullmatch(value):
        raise keys.error("name", f"{value!r} is not a robot name (a letter, then letters, digits, _ or -; 64 at most)")
    if robots.is_installed(value):
        raise keys.error("name", f"{value!r} is a packaged robot's name; give your robot another")
    return value


def urdf_path(keys: Keys, path: Path, value) -> Path:
    given = path.parent / keys.string("urdf", value)
    try:
        urdf = given.resolve()
    except RuntimeError as error:                   # pathlib's symlink loop
        raise keys.error("urdf", f"cannot read {given}: {error}") from None
    if not urdf.is_file():
        raise keys.error("urdf", f"{value!r}: no such file ({urdf})")
    return urdf


def urdf_bytes(keys: Keys, urdf: Path) -> bytes:
    try:
        return read_regular_file(urdf, MAX_URDF_BYTES)
    except (OSError, ValueError) as error:
        raise keys.error("urdf", f"cannot read {urdf}: {getattr(error, 'strerror', None) or error}") from None


def resolved_path(path) -> Path:
    """``path`` made absolute through its symlinks; RobotFileError for a symlink loop (pathlib's RuntimeError)."""
    try:
        return Path(path).resolve()
    except RuntimeError as error:
        raise RobotFileError(f"{path}: cannot read the robot file: {error}") from None


def read_regular_file(path: Path, limit: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``limit`` bytes; ValueError for anything else. Opened
    without blocking and read to ``limit`` + 1 bytes at most, so that a FIFO or /dev/zero named in a file (or
    by a client) is refused at once instead of holding the reader."""
    descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    with os.fdopen(descriptor, "rb") as file:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise ValueError("not a regular file")
        raw = file.read(limit + 1)
    if len(raw) > limit:
        raise ValueError(f"more than {limit} bytes")
    return raw


def merged(keys: Keys, section: str, given: dict, defaults: dict) -> dict:
    given = keys.mapping(section, given, tuple(defaults))
    result = dict(defaults)
    for key, value in given.items():
        default, where = defaults[key], f"{section}.{key}"
        if isinstance(default, str):
            result[key] = keys.string(where, value)
        elif isinstance(default, list) or default is None:
            result[key] = keys.pair(where, value)
        elif isinstance(default, dict):
            result[key] = {k: keys.number(f"{where}.{k}", v, non_negative=True)
                           for k, v in keys.mapping(where, value, tuple(default)).items()}
        elif isinstance(default, int):
            result[key] = int(keys.number(where, value, positive=True))
        else:
            result[key] = keys.number(where, value, non_negative=True)
    return result


CONTROLLER_GAINS = ("kp", "kd", "blend_fraction")     # a robot file's controller gains (a family may add keys)


def controller_gains(keys: Keys, value) -> dict:
    """The controller settings of simulated runs: joint gains, and the post-impact blend's span (a fraction of the
    step's phase)."""
    value = keys.mapping("controller", value, CONTROLLER_GAINS)
    settings = {key: keys.number(f"controller.{key}", value[key], non_negative=True)
                for key in ("kp", "kd") if key in value}
    if "blend_fraction" in value:
        blend = keys.number("controller.blend_fraction", value["blend_fraction"], positive=True)
        if blend >= 1.0:
            raise keys.error("controller.blend_fraction", f"must be below 1 (a fraction of the step), got {blend!r}")
        settings["blend_fraction"] = blend
    return settings


def check_planned_on(robot_file, gait) -> None:
    """Refuse, in one line naming the file and the key, a gait not planned on ``robot_file``'s robot as it reads
    now: a gait of another robot, or one planned before the robot file or its URDF was edited (the SHA-256 of
    both, which the planner copies into the gait's ``metrics.robot_file``)."""
    if gait.robot != robot_file.name:
        raise RobotFileError(f"{robot_file.path}: name: the gait is for robot {gait.robot!r}, this robot file "
                             f"describes {robot_file.name!r}")
    planned = gait.metrics.get("robot_file") or {}
    for key, where, path, now in (("sha256", "file", robot_file.path, robot_file.sha256),
                                  ("urdf_sha256", "urdf", robot_file.urdf_path, robot_file.urdf_sha256)):
        if planned.get(key) != now:
            was = f"{planned.get(where, 'not recorded')}, sha256 {str(planned.get(key) or 'not recorded')[:12]}..."
            raise RobotFileError(f"{robot_file.path}: {'urdf' if where == 'urdf' else 'the robot file'}: {path} "
                                 f"(sha256 {now[:12]}...) is not the one the gait was planned on ({was}): plan the "
                                 "gait again for the robot as it is")


def model_dir() -> Path:
    """Where derived parameter files live: ``$HZD_CACHE_DIR/robots``, else ``~/.cache/hzd/robots``."""
    root = os.environ.get("HZD_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "hzd")
    return Path(root) / "robots"


def write_model_file(robot_file, directory=None) -> Path:
    """The parameter file of ``robot_file``, named by its content (the same robot file and URDF: the same file)."""
    text = robot_file.model_text()
    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = Path(directory or model_dir()) / f"{robot_file.name}-{digest}.yaml"
    try:
        if not path.is_file() or path.read_text() != text:
            write_atomic(path, text)
    except OSError as error:
        raise RobotFileError(f"{robot_file.path}: cannot write its parameter file {path}: "
                             f"{error.strerror or error} (HZD_CACHE_DIR chooses the folder)") from None
    return path


def read_yaml(path: Path) -> tuple[dict, bytes]:
    """The robot file's mapping and its bytes (one-line errors: unreadable, too large, not YAML, not a mapping)."""
    try:
        raw = read_regular_file(path, MAX_FILE_BYTES)
        data = yaml.safe_load(raw)
    except OSError as error:
        raise RobotFileError(f"{path}: cannot read the robot file: {error.strerror or error}") from None
    except ValueError as error:
        raise RobotFileError(f"{path}: {error}; a robot file is a YAML file of a few kB") from None
    except yaml.YAMLError as error:
        raise RobotFileError(f"{path}: not YAML: {' '.join(str(error).split())}") from None
    except RecursionError:
        raise RobotFileError(f"{path}: YAML nested too deep for a robot file") from None
    if not isinstance(data, dict):
        raise RobotFileError(f"{path}: a robot file is a YAML mapping of keys, got {type(data).__name__}")
    return data, raw


def check_keys(path: Path, data: dict, required, optional) -> None:
    """Every required key present, no unknown key."""
    missing = [key for key in required if key not in data]
    if missing:
        raise RobotFileError(f"{path}: missing key {missing[0]!r} (a robot file needs {', '.join(required)})")
    unknown = sorted(set(data) - set(required) - set(optional), key=str)
    if unknown:
        raise RobotFileError(f"{path}: unknown key {unknown[0]!r} (known: {', '.join((*required, *optional))})")


def source_record(path: Path, raw: bytes, urdf: Path, urdf_raw: bytes) -> dict:
    """Where a model was derived from, by content: the robot file and its URDF, with their SHA-256."""
    return {"file": str(path), "sha256": hashlib.sha256(raw).hexdigest(), "urdf": str(urdf),
            "urdf_sha256": hashlib.sha256(urdf_raw).hexdigest()}


def checked_dynamics(robot_file, measured: dict, model: str) -> dict:
    """``measured`` (``{mass_matrix, bias, scale}``: the largest differences between the ``model`` built from the
    robot file and Pinocchio on its URDF); RobotFileError when they are not equal to rounding (a URDF feature the
    derivation missed)."""
    worst = max(measured["mass_matrix"], measured["bias"])
    if worst > DYNAMICS_TOLERANCE * max(1.0, measured["scale"]):
        raise RobotFileError(f"{robot_file.path}: the {model} derived from {robot_file.urdf_path} differs from "
                             f"Pinocchio's dynamics on it by {worst:.3g} (M {measured['mass_matrix']:.3g}, "
                             f"h {measured['bias']:.3g}): the URDF has a feature the {model} does not represent")
    return measured
