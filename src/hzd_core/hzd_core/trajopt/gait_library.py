"""Shipped libraries of solved gaits, the initial points of new solves (shared by the robots).

A library holds solved gaits of one robot's gait NLP -- per entry the decision vector and its multipliers, the
weighting, the step targets, the wearer (the exoskeleton's; None otherwise) and the objective -- so that a
new request starts IPOPT (warm-started, primal and dual) from the solved gait of a *nearby* problem instead
of walking the long way from the torque-only gait. The solve is the same NLP with the same convergence
tests, so what comes back is checked exactly as a cold solve's result is. What "nearby" means and how a
robot's library is built are the robot's modules: :mod:`hzd_core.atalante.library` (wearers and
weightings, the nearest entry) and :mod:`hzd_core.planar.library` (weightings, the entries on either
side of the request's).

Candidates are only the entries of the same NLP kind (torque-only or full), layout (:func:`signature`),
step targets and wearer kind. The weighting's coordinate is ``log10(w1 / w2)`` (:func:`weight_coordinate`,
clipped to MIN_RATIO = 1e-12: below it the torque term moves the objective by less than 1e-12 relative,
four decades under IPOPT's tolerance, so those weightings are one problem, e.g. the paper's (1e-6, 1e6) and
(0, 1e6); a torque-only weighting (w2 = 0) is at the other end, 1 / MIN_RATIO).

File: an uncompressed-member-size-checked ``.npz`` (a zip of ``.npy`` arrays, read without pickle):
``header`` (UTF-8 JSON as uint8: format, robot, per NLP kind its layout signature, the entries' wearer,
weights, targets, figures and saltation scale) and per kind ``<kind>_x``, ``<kind>_lam_x`` (the decision
vector and its bound multipliers) and ``<kind>_lam_g``, float32 (a robot's NLP recomputes its lifted
variables from the trajectory). ``<kind>_x`` may be float64 instead: a library written with ``exact=True``
(the speed libraries, whose entries are walked as they are stored, not re-solved) keeps its decision
vectors at full precision, and reads back as ``exact``; the multipliers stay float32 (a warm start's
hint). Anything wrong with the file raises :class:`LibraryError` with the reason; the planners log it and
solve cold.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hzd_core import robots
from hzd_core.files import write_atomic

FORMAT = "hzd-gait-library 1"
KINDS = ("full", "torque")
WEIGHT_DECADES = 3.0
MIN_RATIO = 1e-12           # w1 / w2 below this: the same problem (see the docstring)
MAX_FILE_BYTES = 8 << 20          # a library is a few hundred kB; refuse to read anything near this
MAX_MEMBER_BYTES = 8 << 20
TARGET_TOLERANCE = 1e-9
SAME_WEIGHTING = 1e-9       # decades of w1 / w2: round-off, e.g. log10(3 / 0.3) = 1.0000000000000002
OFF_WORDS = ("", "off", "0", "no", "none")


class LibraryError(ValueError):
    """The library file is missing, damaged or not for this code; the message says which."""


class LibraryOff(LibraryError):
    """The library is switched off (its environment variable says ``off``): nothing to warn about."""


class LibraryMissing(LibraryError):
    """There is no library file (for a robot whose library is optional: nothing to warn about)."""


@dataclass(frozen=True)
class LibraryEntry:
    kind: str
    subject: dict | None
    w1: float
    w2: float
    targets: dict
    objective: float
    iterations: int
    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    kappa: float | None = None      # the saltation scale the entry was solved with (NLPs that have one)

    def label(self, without_wearer: str | None = None) -> str:
        """``(w1, w2)`` and the wearer; ``without_wearer``: what to say when there is none (None: nothing)."""
        weights = f"({self.w1:g}, {self.w2:g})"
        if self.subject is not None:
            return f"{weights}, {self.subject['height']:.2f} m, {self.subject['mass']:.0f} kg"
        return weights if without_wearer is None else f"{weights}, {without_wearer}"


@dataclass(frozen=True)
class WarmStart:
    guess: np.ndarray
    multipliers: tuple[np.ndarray, np.ndarray]
    entry: LibraryEntry
    distance: float


def legacy_formats() -> dict[str, str]:
    """Older library formats (read as the library of the robot whose descriptor names them) -> that robot."""
    return {format_: name for name in robots.robot_names() for format_ in robots.robot(name).library_formats}


def rebuild_command(robot: str) -> str:
    """The command that rebuilds ``robot``'s library, as its descriptor names it."""
    command = robots.robot(robot).library_build if robots.is_known(robot) else None
    return command or "its robot's library build command"


# ---------------------------------------------------------------------- keys and distances
def problem_kind(problem) -> str:
    """"torque" for an NLP built without the saltation term (``with_saltation`` False), else "full"."""
    return "full" if getattr(problem, "with_saltation", True) else "torque"


def signature(problem) -> dict:
    """What an entry's vectors must agree with: the NLP's variable blocks, constraint groups and options."""
    layout, rows = problem.layout, problem.constraints
    return {"variables": int(layout.size), "constraints": int(problem.lbg.size), "num_nodes": int(problem.num_nodes),
            "schatten_p": int(problem.schatten_p), "gains": [float(problem.kp), float(problem.kd)],
            "blocks": [[name, int(layout.slice(name).start), int(layout.slice(name).stop)] for name in layout.names()],
            "groups": {name: int(sum(s.stop - s.start for s in spans)) for name, spans in rows.groups.items()}}


def weight_coordinate(w1: float, w2: float) -> float:
    if w2 <= 0:
        return math.log10(1.0 / MIN_RATIO)      # torque-only entries are only compared among themselves
    return math.log10(max(w1 / w2, MIN_RATIO))


def wearer_coordinates(subject: dict | None) -> np.ndarray | None:
    from hzd_core import human

    if subject is None:
        return None
    height, mass = float(subject["height"]), float(subject["mass"])
    thigh = float(subject.get("thigh_length") or human.THIGH_FRACTION * height)
    shank = float(subject.get("shank_length") or human.SHANK_FRACTION * height)
    (h_low, h_high), (m_low, m_high) = human.HEIGHT_RANGE, human.MASS_RANGE
    tolerance = 2 * human.LENGTH_TOLERANCE
    return np.array([(height - h_low) / (h_high - h_low), (mass - m_low) / (m_high - m_low),
                     (thigh / (human.THIGH_FRACTION * height) - 1) / tolerance,
                     (shank / (human.SHANK_FRACTION * height) - 1) / tolerance])


def same_targets(a: dict, b: dict) -> bool:
    for key in ("step_duration", "step_length", "speed"):
        x, y = a.get(key), b.get(key)
        if (x is None) != (y is None) or (x is not None and abs(x - y) > TARGET_TOLERANCE):
            return False
    return True


# ---------------------------------------------------------------------- the file
class GaitLibrary:
    """``exact``: the decision vectors are (to be) stored in float64, the solver's own numbers."""

    def __init__(self, signatures: dict, entries: list[LibraryEntry], built: dict | None = None, *, robot: str,
                 exact: bool = False):
        self.signatures = signatures
        self.entries = entries
        self.built = built or {}
        self.robot = robot
        self.exact = exact

    # ------------------------------------------------------------------ reading
    @classmethod
    def load(cls, path) -> GaitLibrary:
        """The library in ``path``; LibraryError (with the reason) for anything but a valid file."""
        path = Path(path)
        try:
            size = path.stat().st_size
        except FileNotFoundError as error:
            raise LibraryMissing(f"gait library {path} cannot be read: {error.strerror or error}") from None
        except OSError as error:
            raise LibraryError(f"gait library {path} cannot be read: {error.strerror or error}") from None
        if size > MAX_FILE_BYTES:
            raise LibraryError(f"gait library {path} is {size} bytes, more than a library can be ({MAX_FILE_BYTES})")
        try:
            data = path.read_bytes()
        except OSError as error:
            raise LibraryError(f"gait library {path} cannot be read: {error.strerror or error}") from None
        return cls.from_bytes(data, source=str(path))

    @classmethod
    def from_bytes(cls, data: bytes, source: str = "gait library") -> GaitLibrary:
        try:
            arrays = _read_arrays(data)
            return cls._from_arrays(arrays)
        except LibraryError as error:
            raise LibraryError(f"{source}: {error}") from None
        except Exception as error:  # noqa: BLE001 -- zip/npy parsing of arbitrary bytes: any failure is "damaged"
            raise LibraryError(f"{source} is damaged ({type(error).__name__}: {error})") from None

    @classmethod
    def _from_arrays(cls, arrays: dict) -> GaitLibrary:
        header_bytes = arrays.get("header")
        if header_bytes is None or header_bytes.dtype != np.uint8 or header_bytes.ndim != 1:
            raise LibraryError("no header")
        header = json.loads(header_bytes.tobytes().decode("utf-8"))
        legacy = legacy_formats()
        if not isinstance(header, dict) or header.get("format") not in (FORMAT, *legacy):
            raise LibraryError(f"not a {FORMAT!r} file")
        robot = legacy.get(header["format"], header.get("robot"))
        if not isinstance(robot, str) or not robot:
            raise LibraryError("header without the robot's name")
        signatures, raw_entries = header.get("signatures"), header.get("entries")
        if not isinstance(signatures, dict) or not isinstance(raw_entries, list):
            raise LibraryError("header without signatures or entries")
        entries, counts = [], dict.fromkeys(KINDS, 0)
        for raw in raw_entries:
            entry = _entry(raw, signatures, arrays, counts)
            entries.append(entry)
        for kind, count in counts.items():
            for name in ("x", "lam_x", "lam_g") if count else ():
                rows = arrays[f"{kind}_{name}"].shape[0]
                if rows != count:
                    raise LibraryError(f"{kind}_{name}: {rows} rows for {count} entries")
        built = header.get("built")
        stored = [arrays[f"{kind}_x"].dtype for kind, count in counts.items() if count]
        exact = bool(stored) and all(dtype == np.float64 for dtype in stored)
        return cls(signatures, entries, built if isinstance(built, dict) else {}, robot=robot, exact=exact)

    # ------------------------------------------------------------------ writing
    def to_bytes(self) -> bytes:
        arrays, records = {}, []
        for kind in KINDS:
            chosen = [entry for entry in self.entries if entry.kind == kind]
            if not chosen:
                continue
            for name in ("x", "lam_x", "lam_g"):
                dtype = np.float64 if self.exact and name == "x" else np.float32
                arrays[f"{kind}_{name}"] = np.array([getattr(entry, name) for entry in chosen], dtype=dtype)
            for row, entry in enumerate(chosen):
                records.append({"kind": kind, "row": row, "subject": entry.subject, "w1": entry.w1, "w2": entry.w2,
                                "targets": entry.targets, "objective": entry.objective,
                                "iterations": entry.iterations, "kappa": entry.kappa})
        header = {"format": FORMAT, "robot": self.robot, "signatures": self.signatures, "entries": records,
                  "built": self.built}
        arrays["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return buffer.getvalue()

    def save(self, path) -> Path:
        return write_atomic(path, self.to_bytes())

    # ------------------------------------------------------------------ lookup
    def candidates(self, problem, subject: dict | None, targets: dict):
        """``(entries, None)``: the entries that fit ``problem`` (kind, layout, wearer kind, step targets), or
        ``([], reason)``."""
        kind = problem_kind(problem)
        if self.signatures.get(kind) != signature(problem):
            command = rebuild_command(self.robot)
            return [], f"its {kind} entries are for another NLP layout (rebuild it: {command})"
        with_targets = [entry for entry in self.entries if entry.kind == kind and same_targets(entry.targets, targets)]
        if not with_targets:
            return [], "no entry for these step targets"
        fitting = [entry for entry in with_targets if (entry.subject is None) == (subject is None)]
        if not fitting:
            return [], "no entry " + ("for the empty exoskeleton" if subject is None else "with a wearer")
        return fitting, None

    def nearest(self, problem, subject: dict | None, w1: float, w2: float, targets: dict):
        """``(entry, distance)`` of the nearest fitting entry, or ``(None, reason)``."""
        fitting, reason = self.candidates(problem, subject, targets)
        if not fitting:
            return None, reason
        wearer = wearer_coordinates(subject)
        weight = weight_coordinate(w1, w2)
        best, best_distance = None, math.inf
        for entry in fitting:
            distance = ((weight - weight_coordinate(entry.w1, entry.w2)) / WEIGHT_DECADES) ** 2
            if wearer is not None:
                distance += float(np.sum((wearer - wearer_coordinates(entry.subject)) ** 2))
            exact = (entry.w1, entry.w2) == (w1, w2)
            if distance < best_distance or (distance == best_distance and exact):
                best, best_distance = entry, distance
        return best, math.sqrt(best_distance)

    def either_side(self, problem, w1: float, w2: float, targets: dict):
        """``(entries, None)``: the fitting entries without a wearer next to the weighting ``(w1, w2)`` on either
        side in :func:`weight_coordinate` -- one entry when it is at an entry's coordinate or beyond the last
        one -- or ``([], reason)``."""
        fitting, reason = self.candidates(problem, None, targets)
        if not fitting:
            return [], reason
        weight = weight_coordinate(w1, w2)
        offsets = [(weight_coordinate(entry.w1, entry.w2) - weight, entry) for entry in fitting]
        at = [entry for offset, entry in offsets if abs(offset) <= SAME_WEIGHTING]
        if at:
            return at[:1], None
        below = [pair for pair in offsets if pair[0] < 0]      # none is within SAME_WEIGHTING now
        above = [pair for pair in offsets if pair[0] > 0]
        sides = ([max(below, key=lambda pair: pair[0])] if below else []) + \
                ([min(above, key=lambda pair: pair[0])] if above else [])
        return [entry for _, entry in sides], None


def _read_arrays(data: bytes) -> dict:
    """The members of an npz held in ``data``: each one's declared size checked before it is read, no pickle."""
    arrays = {}
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        members = archive.infolist()
        if len(members) > 16:
            raise LibraryError(f"{len(members)} members, more than a library has")
        for member in members:
            if member.file_size > MAX_MEMBER_BYTES:
                raise LibraryError(f"member {member.filename!r} is {member.file_size} bytes uncompressed")
            name = member.filename.removesuffix(".npy")
            with archive.open(member) as handle:
                raw = handle.read(MAX_MEMBER_BYTES + 1)
            if len(raw) > MAX_MEMBER_BYTES:
                raise LibraryError(f"member {member.filename!r} is larger than it says")
            arrays[name] = np.load(io.BytesIO(raw), allow_pickle=False)
    return arrays


def _number(raw, key, *, non_negative=False, positive=False, allow_none=False):
    value = raw.get(key)
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LibraryError(f"entry field {key!r} = {value!r} is not a finite number")
    if (non_negative and value < 0) or (positive and not value > 0):
        raise LibraryError(f"entry field {key!r} = {value!r} is {'negative' if value < 0 else 'zero'}")
    return float(value)


def _entry(raw, signatures, arrays, counts) -> LibraryEntry:
    from hzd_core.human import HumanSubject

    if not isinstance(raw, dict):
        raise LibraryError("an entry is not a mapping")
    kind = raw.get("kind")
    if kind not in KINDS or not isinstance(signatures.get(kind), dict):
        raise LibraryError(f"entry of unknown kind {kind!r}")
    row = raw.get("row")
    if isinstance(row, bool) or not isinstance(row, int) or row != counts[kind]:
        raise LibraryError(f"entry row {row!r} out of order")
    counts[kind] += 1
    subject = raw.get("subject")
    if subject is not None:
        try:
            subject = HumanSubject.from_mapping(subject).as_mapping()
        except (ValueError, TypeError) as error:
            raise LibraryError(f"entry wearer: {error}") from None
    w1, w2 = _number(raw, "w1", non_negative=True), _number(raw, "w2", non_negative=True)
    # a full NLP also solves w2 = 0 (AMBER's library has its torque-only gait); a torque-only NLP has no w2
    if not (w1 > 0 or w2 > 0) or (kind == "torque" and w2 > 0) or not math.isfinite(weight_coordinate(w1, w2)):
        raise LibraryError(f"entry weights ({w1}, {w2}) do not fit a {kind} entry")
    targets = raw.get("targets")
    if not isinstance(targets, dict) or set(targets) - {"step_duration", "step_length", "speed"}:
        raise LibraryError("entry targets must be a mapping of step_duration, step_length, speed")
    targets = {key: _number(targets, key, positive=True, allow_none=True)      # None: free
               for key in ("step_duration", "step_length", "speed")}
    iterations = raw.get("iterations")
    if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 0:
        raise LibraryError(f"entry iterations {iterations!r}")
    sig = signatures[kind]
    sizes = {}
    for key in ("variables", "constraints"):
        value = sig.get(key)
        if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
            raise LibraryError(f"{kind} signature without {key}")
        sizes[key] = value
    vectors = {}
    for name, size in (("x", sizes["variables"]), ("lam_x", sizes["variables"]), ("lam_g", sizes["constraints"])):
        array = arrays.get(f"{kind}_{name}")
        dtypes = (np.float32, np.float64) if name == "x" else (np.float32,)
        if array is None or array.dtype not in dtypes or array.ndim != 2 or array.shape[1] != size:
            kinds = " or ".join(np.dtype(dtype).name for dtype in dtypes)
            raise LibraryError(f"{kind}_{name} missing or not {kinds} (entries x {size})")
        if row >= array.shape[0]:
            raise LibraryError(f"{kind}_{name} has no row {row}")
        vector = array[row].astype(float)
        if not np.all(np.isfinite(vector)):
            raise LibraryError(f"{kind}_{name} row {row} is not finite")
        vectors[name] = vector
    kappa = _number(raw, "kappa", positive=True, allow_none=True)
    return LibraryEntry(kind=kind, subject=subject, w1=w1, w2=w2, targets=targets,
                        objective=_number(raw, "objective"), iterations=iterations, kappa=kappa, **vectors)


# ---------------------------------------------------------------------- use
def library_path(environment_variable: str, default: Path) -> Path | None:
    """The library file in use: ``$environment_variable`` when set (None when it says ``off``), else ``default``."""
    explicit = os.environ.get(environment_variable)
    if explicit is not None:
        return None if explicit.strip().lower() in OFF_WORDS else Path(explicit)
    return default


_loaded: dict = {}


def load_robot_library(path: Path | None, robot: str, environment_variable: str) -> GaitLibrary:
    """``robot``'s library in ``path`` (None: switched off by ``environment_variable``): LibraryOff, or
    LibraryError when the file is missing, damaged or another robot's."""
    if path is None:
        raise LibraryOff(f"the gait library is off (${environment_variable})")
    library = load_library(path)
    if library.robot != robot:
        raise LibraryError(f"{path} is a library of {library.robot} gaits, not of {robot}'s")
    return library


def load_library(path) -> GaitLibrary:
    """The library in ``path`` (LibraryError when missing or damaged); read once per process and file state."""
    path = Path(path)
    try:
        stat = path.stat()
        key = (str(path), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = None
    if key is not None and key in _loaded:
        return _loaded[key]
    library = GaitLibrary.load(path)
    if key is not None:
        for stale in [k for k in _loaded if k[0] == key[0]]:      # an earlier state of the same file
            del _loaded[stale]
        _loaded[key] = library
    return library


# ---------------------------------------------------------------------- warm starts
def entry_guess(problem, entry: LibraryEntry) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """``(guess, multipliers)``: the entry inside ``problem``'s bounds, its lifted variables refilled from the
    (float32-rounded) trajectory."""
    guess = np.clip(entry.x, problem.lbx, problem.ubx)
    problem.fill_lifted(guess)
    return guess, (entry.lam_x.copy(), entry.lam_g.copy())


def nearest_start(load, problem, subject: dict | None, w1: float, w2: float, targets: dict, *, what: str,
                  log: logging.Logger, without_wearer: str | None = None,
                  quiet=(LibraryOff,)) -> tuple[WarmStart | None, str]:
    """The nearest entry of the library ``load()`` reads as a WarmStart of ``problem``, or ``(None, why not)``.

    ``what`` names the library in ``log`` (the robot module's logger); a LibraryError of a ``quiet`` class is
    logged at INFO (nothing to fix), any other at WARNING (the solve takes far longer than it would)."""
    try:
        library = load()
    except LibraryError as error:
        log.log(logging.INFO if isinstance(error, quiet) else logging.WARNING,
                "%s not used, solving cold: %s", what, error)
        return None, str(error)
    entry, distance = library.nearest(problem, subject, w1, w2, targets)
    if entry is None:
        log.info("%s not used, solving cold: %s", what, distance)
        return None, f"gait library: {distance}"
    guess, multipliers = entry_guess(problem, entry)
    return WarmStart(guess, multipliers, entry, distance), f"library entry {entry.label(without_wearer)}"


def solved_entry(problem, subject: dict | None, w1: float, w2: float, targets: dict, solution) -> LibraryEntry:
    """The library entry of a solved (and checked) gait of ``problem``."""
    return LibraryEntry(kind=problem_kind(problem), subject=subject, w1=float(w1), w2=float(w2), targets=targets,
                        objective=float(solution.objective), iterations=int(solution.iterations),
                        x=solution.variables.copy(), lam_x=solution.multipliers[0].copy(),
                        lam_g=solution.multipliers[1].copy())
