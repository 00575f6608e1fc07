"""A shipped library of solved Atalante gaits, the initial point of a new solve (issue 16).

Why: from the torque-only gait, IPOPT needs ~400 iterations (0.3 s each) to reach the paper's
(1e-6, 1e6) optimum, and most of them walk the long way from a torque-optimal gait to a
saltation-optimal one. A solved gait of a *nearby* problem -- another wearer, another weighting --
is a far better start: :func:`warm_start` picks the nearest entry and the solve starts from its
primal point and its multipliers (IPOPT's warm start). The solve is the same NLP with the same
convergence tests, so what comes back is checked exactly as a cold solve's result is; when no entry
fits (another number of nodes, other step targets, another NLP layout, no file) or the warm solve
does not converge, :func:`hzd_core.trajopt.atalante_planning.plan_atalante` goes the cold way.

Distance to an entry (only entries of the same NLP kind -- torque-only or full -- of the same
layout, node count and step targets, and of the same wearer kind -- empty exoskeleton or wearer --
are candidates):

    d^2 = sum_i ((s_i - e_i) / range_i)^2 + ((log10 r - log10 r_e) / WEIGHT_DECADES)^2

over the wearer's height, mass, thigh and shank length (each over its fit range; thigh and shank as
their ratio to Winter's proportion of the height), and the weighting's ratio ``r = w1 / w2``
(clipped to MIN_RATIO = 1e-12; the optimum depends on the ratio only). WEIGHT_DECADES = 3 makes a
weighting three decades away as far as the whole range of wearers: the same weighting is preferred.
Below 1e-12 the torque term (O(1)) moves the objective (O(1) or more in w2's units) by less than 1e-12
relative, four decades under IPOPT's tolerance (1e-8), so those weightings are one problem: the paper's
(1e-6, 1e6) and (0, 1e6) are at distance 0 (a (0, 1e6) solve from the same wearer's (1e-6, 1e6) entry
took 3 iterations, from a grid neighbour's (0, 1e6) entry 92-207). On a tie the entry with the very
weights asked for is taken.

File: an uncompressed-member-size-checked ``.npz`` (a zip of ``.npy`` arrays, read without pickle):
``header`` (UTF-8 JSON as uint8: format, per NLP kind its layout signature, the entries' wearer,
weights, targets and figures) and per kind ``<kind>_x``, ``<kind>_lam_x`` (the decision vector and its
bound multipliers; the impulse is recomputed from the trajectory) and ``<kind>_lam_g``, float32.
Anything wrong with the file raises :class:`LibraryError` with the reason; the planner logs it and
solves cold.

``$HZD_ATALANTE_LIBRARY``: another library file, or ``off``. Build (or rebuild after a change of the
NLP) with ``python -m hzd_core.trajopt.atalante_library build`` (see :func:`build_library`).
"""

from __future__ import annotations

import argparse
import io
import json
import logging
import math
import os
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT = "hzd-atalante-gait-library 1"
LIBRARY_FILE = Path(__file__).resolve().parent.parent / "models" / "atalante_gait_library.npz"
ENVIRONMENT_VARIABLE = "HZD_ATALANTE_LIBRARY"
KINDS = ("full", "torque")
WEIGHT_DECADES = 3.0
MIN_RATIO = 1e-12           # w1 / w2 below this: the same problem (see the docstring)
MAX_FILE_BYTES = 8 << 20          # a library is a few hundred kB; refuse to read anything near this
MAX_MEMBER_BYTES = 8 << 20
TARGET_TOLERANCE = 1e-9
# The library's default grid: the empty exoskeleton and a 5 x 5 grid of wearers over the fit range (every
# wearer within 0.18 of an entry in the distance below), the weightings and the torque-only gait;
# default step targets. (The paper-weight solve's iterations grow with that distance: 54 / 115-134 / 140 /
# 166-189 / 180-196 at 0.14 / 0.19 / 0.21 / 0.25 / 0.32 from a 3 x 3 grid's entries, issue 16.)
DEFAULT_HEIGHTS = (1.50, 1.60, 1.70, 1.80, 1.90)
DEFAULT_MASSES = (40.0, 55.0, 70.0, 85.0, 100.0)
# (0, 1e6) needs no entries of its own: to the distance it is the same problem as (1e-6, 1e6) (8-45 it from
# the same wearer's entry); without them the 5 x 5 grid's file is 0.82 MB instead of 0.99
DEFAULT_WEIGHTS = ((1.0, 0.0), (1.0, 1e-3), (1e-6, 1e6))

log = logging.getLogger(__name__)


class LibraryError(ValueError):
    """The library file is missing, damaged or not for this code; the message says which."""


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

    def label(self) -> str:
        wearer = ("empty exoskeleton" if self.subject is None
                  else f"{self.subject['height']:.2f} m, {self.subject['mass']:.0f} kg")
        return f"({self.w1:g}, {self.w2:g}), {wearer}"


@dataclass(frozen=True)
class WarmStart:
    guess: np.ndarray
    multipliers: tuple[np.ndarray, np.ndarray]
    entry: LibraryEntry
    distance: float


# ---------------------------------------------------------------------- keys and distances
def problem_kind(problem) -> str:
    return "full" if problem.with_saltation else "torque"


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
    def __init__(self, signatures: dict, entries: list[LibraryEntry], built: dict | None = None):
        self.signatures = signatures
        self.entries = entries
        self.built = built or {}

    # ------------------------------------------------------------------ reading
    @classmethod
    def load(cls, path) -> GaitLibrary:
        """The library in ``path``; LibraryError (with the reason) for anything but a valid file."""
        path = Path(path)
        try:
            size = path.stat().st_size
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
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise LibraryError(f"not a {FORMAT!r} file")
        signatures, raw_entries = header.get("signatures"), header.get("entries")
        if not isinstance(signatures, dict) or not isinstance(raw_entries, list):
            raise LibraryError("header without signatures or entries")
        entries, counts = [], dict.fromkeys(KINDS, 0)
        for raw in raw_entries:
            entry = _entry(raw, signatures, arrays, counts)
            entries.append(entry)
        for kind, count in counts.items():
            if count and arrays[f"{kind}_x"].shape[0] != count:
                raise LibraryError(f"{kind}: {arrays[f'{kind}_x'].shape[0]} rows for {count} entries")
        built = header.get("built")
        return cls(signatures, entries, built if isinstance(built, dict) else {})

    # ------------------------------------------------------------------ writing
    def to_bytes(self) -> bytes:
        arrays, records = {}, []
        for kind in KINDS:
            chosen = [entry for entry in self.entries if entry.kind == kind]
            if not chosen:
                continue
            for name in ("x", "lam_x", "lam_g"):
                arrays[f"{kind}_{name}"] = np.array([getattr(entry, name) for entry in chosen], dtype=np.float32)
            for row, entry in enumerate(chosen):
                records.append({"kind": kind, "row": row, "subject": entry.subject, "w1": entry.w1, "w2": entry.w2,
                                "targets": entry.targets, "objective": entry.objective,
                                "iterations": entry.iterations})
        header = {"format": FORMAT, "signatures": self.signatures, "entries": records, "built": self.built}
        arrays["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return buffer.getvalue()

    def save(self, path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f".{path.name}.tmp")
        temporary.write_bytes(self.to_bytes())
        os.replace(temporary, path)
        return path

    # ------------------------------------------------------------------ lookup
    def nearest(self, problem, subject: dict | None, w1: float, w2: float, targets: dict):
        """``(entry, distance)`` of the nearest fitting entry, or ``(None, reason)``."""
        kind = problem_kind(problem)
        if self.signatures.get(kind) != signature(problem):
            return None, f"its {kind} entries are for another NLP layout (rebuild it: python -m {__name__} build)"
        wearer = wearer_coordinates(subject)
        weight = weight_coordinate(w1, w2)
        best, best_distance = None, math.inf
        for entry in self.entries:
            if entry.kind != kind or (entry.subject is None) != (subject is None):
                continue
            if not same_targets(entry.targets, targets):
                continue
            distance = ((weight - weight_coordinate(entry.w1, entry.w2)) / WEIGHT_DECADES) ** 2
            if wearer is not None:
                distance += float(np.sum((wearer - wearer_coordinates(entry.subject)) ** 2))
            exact = (entry.w1, entry.w2) == (w1, w2)
            if distance < best_distance or (distance == best_distance and exact):
                best, best_distance = entry, distance
        if best is None:
            return None, "no entry for this kind of wearer and these step targets"
        return best, math.sqrt(best_distance)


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


def _number(raw, key, *, positive=False, allow_none=False):
    value = raw.get(key)
    if value is None and allow_none:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise LibraryError(f"entry field {key!r} = {value!r} is not a finite number")
    if positive and value < 0:
        raise LibraryError(f"entry field {key!r} = {value!r} is negative")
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
    w1, w2 = _number(raw, "w1", positive=True), _number(raw, "w2", positive=True)
    if not (w1 > 0 or w2 > 0) or (kind == "full") != (w2 > 0):
        raise LibraryError(f"entry weights ({w1}, {w2}) do not fit a {kind} entry")
    targets = raw.get("targets")
    if not isinstance(targets, dict) or set(targets) - {"step_duration", "step_length", "speed"}:
        raise LibraryError("entry targets must be a mapping of step_duration, step_length, speed")
    targets = {key: _number(targets, key, positive=True, allow_none=True)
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
        if array is None or array.dtype != np.float32 or array.ndim != 2 or array.shape[1] != size:
            raise LibraryError(f"{kind}_{name} missing or not float32 (entries x {size})")
        if row >= array.shape[0]:
            raise LibraryError(f"{kind}_{name} has no row {row}")
        vector = array[row].astype(float)
        if not np.all(np.isfinite(vector)):
            raise LibraryError(f"{kind}_{name} row {row} is not finite")
        vectors[name] = vector
    return LibraryEntry(kind=kind, subject=subject, w1=w1, w2=w2, targets=targets,
                        objective=_number(raw, "objective"), iterations=iterations, **vectors)


# ---------------------------------------------------------------------- use
def library_path() -> Path | None:
    """The library file in use, or None when ``$HZD_ATALANTE_LIBRARY`` is ``off``."""
    explicit = os.environ.get(ENVIRONMENT_VARIABLE)
    if explicit is not None:
        return None if explicit.strip().lower() in ("", "off", "0", "no", "none") else Path(explicit)
    return LIBRARY_FILE


_loaded: dict = {}


def load_library(path=None) -> GaitLibrary:
    """The library (LibraryError when it is off, missing or damaged); read once per process and file state."""
    path = library_path() if path is None else Path(path)
    if path is None:
        raise LibraryError(f"the gait library is off (${ENVIRONMENT_VARIABLE})")
    try:
        stat = path.stat()
        key = (str(path), stat.st_mtime_ns, stat.st_size)
    except OSError:
        key = None
    if key is not None and key in _loaded:
        return _loaded[key]
    library = GaitLibrary.load(path)
    if key is not None:
        _loaded.clear()
        _loaded[key] = library
    return library


def warm_start(problem, subject, w1: float, w2: float, targets: dict, path=None) -> tuple[WarmStart | None, str]:
    """The nearest library entry as ``(guess, multipliers)`` for ``problem``, or ``(None, why not)``.

    ``subject``: a HumanSubject or None; ``targets``: ``problem.default_targets(...)`` as a dict.
    """
    try:
        library = load_library(path)
    except LibraryError as error:
        # a missing or damaged file is worth a warning (the solve takes minutes instead of seconds); off is not
        log.log(logging.INFO if "is off" in str(error) else logging.WARNING,
                "Atalante gait library not used, solving cold: %s", error)
        return None, str(error)
    mapping = None if subject is None else subject.as_mapping()
    entry, distance = library.nearest(problem, mapping, w1, w2, targets)
    if entry is None:
        log.info("Atalante gait library not used, solving cold: %s", distance)
        return None, f"gait library: {distance}"
    guess, multipliers = _entry_guess(problem, entry)
    return WarmStart(guess, multipliers, entry, distance), f"library entry {entry.label()}"


# ---------------------------------------------------------------------- build
def grid_subjects(heights=DEFAULT_HEIGHTS, masses=DEFAULT_MASSES) -> list[dict | None]:
    """The empty exoskeleton, then the centre of the grid, then the rest (each solved from its nearest)."""
    wearers = [{"height": float(h), "mass": float(m)} for h in heights for m in masses]
    centre = np.array([np.mean(heights), np.mean(masses)])
    wearers.sort(key=lambda s: float(np.hypot((s["height"] - centre[0]) / 0.4, (s["mass"] - centre[1]) / 60)))
    return [None, *wearers]


def build_library(out, *, subjects=None, weights=DEFAULT_WEIGHTS, time_limit: float = 1800.0, seed_from=None,
                  num_intervals=None, seeds=(), verbose=True) -> GaitLibrary:
    """Solve every (wearer, weighting) of the grid and write the library to ``out``.

    Each gait is solved from the nearest entry already in the library being built (the first one of
    each NLP kind cold, by today's continuation); a warm solve that fails is redone cold. ``seed_from``:
    an existing library file to start from (its entries for the same NLP seed the solves, none is kept);
    ``seeds``: more such entries.
    Every entry passed the planner's checks (IPOPT converged, every constraint and the independent
    periodicity and saltation checks within CHECK_TOLERANCE).
    """
    from hzd_core.human import HumanSubject
    from hzd_core.trajopt import atalante_gait as nlp

    subjects = grid_subjects() if subjects is None else subjects
    library = GaitLibrary({}, [], {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S")})
    seeds = (GaitLibrary.load(seed_from).entries if seed_from else []) + list(seeds)
    start = time.perf_counter()
    for subject in subjects:
        human = HumanSubject.from_mapping(subject)
        for w1, w2 in weights:
            problem = nlp.atalante_gait_problem(human, num_intervals=num_intervals or nlp.DEFAULT_INTERVALS,
                                                with_saltation=w2 > 0)
            kind = problem_kind(problem)
            library.signatures[kind] = signature(problem)
            duration, length, speed = problem.default_targets()
            targets = {"step_duration": duration, "step_length": length, "speed": speed}
            mapping = None if human is None else human.as_mapping()
            candidates = GaitLibrary(library.signatures, library.entries + seeds)
            entry, distance = candidates.nearest(problem, mapping, w1, w2, targets)
            if entry is None and subject is not None:      # a wearer's first gait: from the empty exoskeleton's
                entry, distance = _nearest_any_wearer(candidates, problem, w1, w2, targets)
            solution, source = None, "cold"
            if entry is not None:
                guess, multipliers = _entry_guess(problem, entry)
                solution = problem.solve(w1=w1, w2=w2, guess=guess, multipliers=multipliers, from_neighbour=True,
                                         time_limit=time_limit)
                source = f"from {entry.label()} (distance {distance:.2f})"
                if nlp.solution_failures(problem, solution):
                    if verbose:
                        print(f"   warm solve {source} failed ({solution.status}); cold", flush=True)
                    solution = None
            if solution is None:
                solution = problem.solve(w1=w1, w2=w2, time_limit=time_limit)
                source = "cold"
            failures = nlp.solution_failures(problem, solution)
            label = f"({w1:g}, {w2:g}) {'empty exoskeleton' if subject is None else subject}"
            if failures:
                print(f"SKIPPED {label}: {'; '.join(failures)}", flush=True)
                continue
            library.entries.append(LibraryEntry(
                kind=kind, subject=mapping, w1=float(w1), w2=float(w2), targets=targets,
                objective=float(solution.objective), iterations=int(solution.iterations),
                x=solution.variables.copy(), lam_x=solution.multipliers[0].copy(),
                lam_g=solution.multipliers[1].copy()))
            if verbose:
                print(f"{label}: {solution.iterations} it, {solution.wall_time:.1f} s, objective "
                      f"{solution.objective:.10g}, {source}; {time.perf_counter() - start:.0f} s so far", flush=True)
            library.save(out)             # a partial library survives an interrupted build
        nlp.atalante_gait_problem.cache_clear()          # one wearer's NLPs at a time in memory
    library.built["seconds"] = round(time.perf_counter() - start, 1)
    library.save(out)
    return library


def _nearest_any_wearer(library, problem, w1, w2, targets):
    """The nearest entry ignoring the wearer (an empty exoskeleton's gait seeds the first wearer's)."""
    best, best_distance = None, math.inf
    kind = problem_kind(problem)
    for entry in library.entries:
        if entry.kind == kind and same_targets(entry.targets, targets):
            distance = abs(weight_coordinate(w1, w2) - weight_coordinate(entry.w1, entry.w2))
            if distance < best_distance:
                best, best_distance = entry, distance
    return best, best_distance


def _entry_guess(problem, entry):
    guess = np.clip(entry.x, problem.lbx, problem.ubx)
    problem.fill_lifted(guess)          # the impulse of the (float32-rounded) trajectory
    return guess, (entry.lam_x.copy(), entry.lam_g.copy())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__name__}", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="solve the grid and write the library (tens of minutes)")
    build.add_argument("--out", type=Path, default=LIBRARY_FILE, help="default: the shipped file, %(default)s")
    build.add_argument("--heights", type=float, nargs="+", default=list(DEFAULT_HEIGHTS))
    build.add_argument("--masses", type=float, nargs="+", default=list(DEFAULT_MASSES))
    build.add_argument("--no-empty", action="store_true", help="no empty-exoskeleton entries")
    build.add_argument("--weights", nargs="+", default=[f"{w1:g},{w2:g}" for w1, w2 in DEFAULT_WEIGHTS],
                       help="W1,W2 pairs")
    build.add_argument("--seed-from", type=Path, help="an existing library whose entries seed the solves")
    build.add_argument("--time-limit", type=float, default=1800.0)
    build.add_argument("--num-nodes", type=int, default=None, help="default: the NLP's default (11)")
    merge = commands.add_parser("merge", help="one library from several built for the same NLP (e.g. in parallel)")
    merge.add_argument("out", type=Path)
    merge.add_argument("parts", type=Path, nargs="+")
    show = commands.add_parser("show", help="list a library's entries")
    show.add_argument("path", type=Path, nargs="?", default=LIBRARY_FILE)
    args = parser.parse_args(argv)
    if args.command == "show":
        library = GaitLibrary.load(args.path)
        print(f"{args.path}: {len(library.entries)} entries, {args.path.stat().st_size} bytes; built {library.built}")
        for entry in library.entries:
            print(f"  {entry.kind:6s} {entry.label():40s} objective {entry.objective:.10g}, {entry.iterations} it")
        return 0
    if args.command == "merge":
        parts = [GaitLibrary.load(path) for path in args.parts]
        if any(part.signatures != parts[0].signatures for part in parts):
            raise SystemExit("the parts were built for different NLP layouts")
        merged = GaitLibrary(parts[0].signatures, [entry for part in parts for entry in part.entries],
                             {"parts": [part.built for part in parts]})
        merged.save(args.out)
        print(f"wrote {args.out}: {len(merged.entries)} entries, {args.out.stat().st_size} bytes")
        return 0
    weights = [tuple(float(v) for v in pair.split(",")) for pair in args.weights]
    subjects = grid_subjects(args.heights, args.masses)
    if args.no_empty:
        subjects = subjects[1:]
    library = build_library(args.out, subjects=subjects, weights=weights, time_limit=args.time_limit,
                            seed_from=args.seed_from,
                            num_intervals=None if args.num_nodes is None else (args.num_nodes - 1) // 2)
    print(f"wrote {args.out}: {len(library.entries)} entries, {args.out.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
