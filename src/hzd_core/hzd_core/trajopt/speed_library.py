"""A library of gaits over forward speed at one weighting: what a speed command walks.

Entries: one solved gait per speed, ``--spacing`` apart (multiples of it) over the forward speed range the
robot's NLP bounds allow, at one weighting. The first speed is solved from the planner's usual start, each
other one from its solved neighbour's gait (warm-started; the planner's cold path where that fails), so
that neighbours are one family of gaits; an entry is kept only when it converged and passed the planner's
checks (constraint groups, bounds, the independent periodicity and saltation checks), and the library ends
where the blend of an entry with its inner neighbour fails the interpolation's checks
(:mod:`hzd_core.gait_blend`). Each left-out speed is said. The robots differ only in the recipe their
descriptor's ``speed_library`` names (:class:`hzd_core.planar.speeds.PlanarSpeeds`,
:class:`hzd_core.atalante.speeds.ExoskeletonSpeeds`: the NLP, its speed range and targets, its first start, its
checks and its gait files):

* AMBER-3M / RABBIT (planar, point feet): free step duration, speeds within the parameter file's
  ``hip_forward_velocity`` bounds, 0.05 m/s apart, weighting (1, 1), the middle speed first by the
  continuation. AMBER-3M, bounds [0.3, 1.0] m/s: 0.35-0.95 m/s, 13 gaits (1.0 m/s does not converge in
  1000 iterations; 0.3 m/s converges to another kind of gait, 0.32 s steps instead of 0.43 s), 161 kB,
  built in about a minute.
* Atalante (per wearer, ``--subject H M [THIGH SHANK]``; default the empty exoskeleton): the default step
  duration (0.8 s) held, so the speed is the step length over 0.8 s and a step-length command is a speed
  command (0.02 m of step length per 0.025 m/s, the default spacing); speeds within the NLP's speed range
  and its step-length range over 0.8 s, weighting (1, 1e-3) (the exoskeleton demo's), the 0.25 m/s gait
  (the default 0.2 m step) first, from the wearer's nearest entry of the packaged exoskeleton library
  (:mod:`hzd_core.atalante.library`). The empty exoskeleton: 0.075-0.4 m/s (6-32 cm steps), 14
  gaits, each 6-14 IPOPT iterations from its neighbour, 195 kB, built in 9 s.

File: :mod:`hzd_core.trajopt.gait_library`'s format with the speed as the entries' ``speed`` target (and the
held step duration as theirs), ``models/<robot>_speed_library.npz``, written ``exact`` (the decision vectors
in float64): :func:`load_speed_gaits` turns each entry into a gait without a solve, by evaluating the stored
solution with the NLP's own functions (constraint groups, bounds, objective terms) and running the checks a
planned gait passes (AMBER's 13 in 0.12 s, against 0.6-0.8 s for the IPOPT polish of float32 entries; the
exoskeleton's 14 in 0.14 s after the 2.5-4.5 s build of the wearer's NLP). A float32 library (an older file)
is still polished by one warm-started IPOPT run an entry. Build with
``python -m hzd_core.trajopt.speed_library build --robot amber3m`` (or ``atalante``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hzd_core import robots
from hzd_core.gait import Gait
from hzd_core.gait_blend import SpeedGaitError, interpolate_gaits
from hzd_core.human import HumanSubject
from hzd_core.plan_result import check_failures
from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.gait_library import GaitLibrary, LibraryEntry, LibraryError
from hzd_core.trajopt.solve import GaitSolution, IpoptRun, gait_solution

MODULE = "hzd_core.trajopt.speed_library"       # how to run it (``__name__`` is __main__ then)
MODELS = Path(__file__).resolve().parent.parent / "models"
ENVIRONMENT_VARIABLE = "HZD_SPEED_LIBRARY"     # named in load_robot_library's messages only: the path is a parameter
STORED_STATUS = "stored solution (converged when the library was built)"
SAME_WEARER = 1e-9          # m, kg: a wearer's numbers as the file and a gait file record them
DEFAULT_SPACING = 0.05      # m/s between a planar biped's entries


@dataclass(frozen=True)
class Start:
    """Where one IPOPT run starts: a decision vector, its multipliers, its saltation scale (None: its own)."""

    guess: np.ndarray
    multipliers: tuple
    kappa: float | None = None

    @classmethod
    def of(cls, solution: GaitSolution) -> Start:
        return cls(solution.variables, solution.multipliers, solution.kappa)


def speed_robots() -> tuple[str, ...]:
    """The robots whose descriptor names a speed library's recipe (PlanarSpeeds, ExoskeletonSpeeds), sorted."""
    return tuple(name for name in robots.robot_names() if robots.robot(name).speed_library)


def robot_speeds(robot: str):
    """The speed library's recipe for ``robot``, as its descriptor names it."""
    if robot not in speed_robots():
        raise LibraryError(f"no speed library for {robot!r}: only {', '.join(speed_robots())} have speed targets")
    descriptor = robots.robot(robot)
    return robots.load_reference(descriptor.speed_library)(descriptor.name)


def step_carry(robot: str) -> float:
    """The speed regulator's carry-over measured for the robot (0: it needs no regulation)."""
    return float(robot_speeds(robot).step_carry)


def library_file(robot: str) -> Path:
    return MODELS / f"{robot}_speed_library.npz"


def speed_bounds(robot: str) -> tuple[float, float]:
    """The forward speed range of the robot's gait NLP (m/s) at the library's targets."""
    return robot_speeds(robot).speed_bounds()


def default_speeds(robot: str, spacing: float | None = None) -> list[float]:
    """The multiples of ``spacing`` (default: the robot's) within the robot's speed range."""
    spec = robot_speeds(robot)
    spacing = spec.default_spacing if spacing is None else spacing
    low, high = spec.speed_bounds()
    first, last = math.ceil(low / spacing - 1e-9), math.floor(high / spacing + 1e-9)
    return [round(k * spacing, 6) for k in range(first, last + 1)]


def wearer_mapping(subject) -> dict | None:
    """A wearer (a HumanSubject, a mapping as gait files record it, or None: none) as the library stores it."""
    if isinstance(subject, HumanSubject):
        return subject.as_mapping()
    human = HumanSubject.from_mapping(subject)
    return None if human is None else human.as_mapping()


def gait_wearer(gait: Gait) -> dict | None:
    """The wearer a gait was planned for (its ``targets.subject``), None for none."""
    return wearer_mapping(gait.targets.get("subject") if isinstance(gait.targets, dict) else None)


def _wearer_label(wearer: dict | None) -> str:
    return "no wearer (the empty exoskeleton)" if wearer is None else \
        f"the {wearer['height']:.2f} m, {wearer['mass']:.0f} kg wearer"


def _same_wearer(a: dict | None, b: dict | None) -> bool:
    if a is None or b is None:
        return a is b
    return all(abs(a[key] - b[key]) <= SAME_WEARER for key in HumanSubject.FIELDS)


def _checked(spec, problem, solution) -> tuple[dict, list[str]]:
    metrics = spec.metrics(problem, solution)
    failures = check_failures(solution, metrics, spec.independent_checks(metrics))
    if not solution.converged:
        failures.insert(0, f"solver status {solution.status}")
    return metrics, failures


# ---------------------------------------------------------------------- build
def build_library(out, *, robot: str = robots.DEFAULT_ROBOT, weights=None, speeds=None, subject=None,
                  verbose: bool = True, merge: bool = False) -> GaitLibrary:
    """Solve every speed at ``weights`` (default: the robot's) for ``subject`` (the exoskeleton's wearer: a
    HumanSubject or None) and write the library, ``exact``, to ``out``; with ``merge``, the other wearers'
    entries of the library already at ``out`` are kept (it must be this robot's exact library of this NLP)."""
    spec = robot_speeds(robot)
    if subject is not None and not spec.wearers:
        raise LibraryError(f"{robot} takes no wearer")
    w1, w2 = (float(w) for w in (weights or spec.default_weights))
    problem = spec.problem(subject, w2)
    speeds = default_speeds(robot) if speeds is None else sorted(float(v) for v in speeds)
    library = GaitLibrary({shared.problem_kind(problem): shared.signature(problem)}, [],
                          {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S"),
                           "coordinate": "speed"}, robot=robot, exact=True)
    start = time.perf_counter()
    solved = {}
    for speed in _outward(speeds, spec.first_speed(speeds)) if speeds else ():
        neighbour = min(solved, key=lambda done: abs(done - speed), default=None)
        first = spec.first_start(problem, subject, w1, w2) if neighbour is None else Start.of(solved[neighbour])
        solution, failures = _solve_speed(spec, problem, w1, w2, speed, first)
        if failures:
            print(f"SKIPPED {speed:g} m/s: {'; '.join(failures)}", flush=True)
            continue
        solved[speed] = solution
        if verbose:
            origin = "first" if neighbour is None else f"from {neighbour:g} m/s"
            print(f"{speed:g} m/s ({origin}): {solution.iterations} it, {solution.wall_time:.2f} s, step "
                  f"{solution.step_duration:.3f} s, objective {solution.objective:.6g}", flush=True)
    wearer = wearer_mapping(subject)
    for speed in _one_family(spec, problem, w1, w2, solved, spec.first_speed(list(solved)) if solved else None):
        solution = solved[speed]
        library.entries.append(LibraryEntry(
            kind=shared.problem_kind(problem), subject=wearer, w1=w1, w2=w2, targets=spec.targets(speed),
            objective=float(solution.objective), iterations=int(solution.iterations), x=solution.variables.copy(),
            lam_x=solution.multipliers[0].copy(), lam_g=solution.multipliers[1].copy(), kappa=float(solution.kappa)))
    library.built["seconds"] = round(time.perf_counter() - start, 1)
    if not library.entries:
        raise LibraryError(f"no speed of {robot} gave a gait that passes the checks")
    if merge and Path(out).exists():
        library.entries[:0] = _other_wearers(Path(out), library, wearer)
    library.save(out)
    return library


def _other_wearers(path: Path, library: GaitLibrary, wearer) -> list[LibraryEntry]:
    """The entries of the library at ``path`` for wearers other than ``wearer``, to keep beside the new ones."""
    old = shared.load_robot_library(path, library.robot, ENVIRONMENT_VARIABLE)
    if old.signatures != library.signatures or not old.exact:
        raise LibraryError(f"{path} is not an exact library of this NLP: cannot merge into it (build a new one)")
    return [entry for entry in old.entries if not _same_wearer(entry.subject, wearer)]


def _outward(speeds, first: float) -> list[float]:
    """The speeds from ``first`` outwards: each after a solved neighbour."""
    return sorted((float(v) for v in speeds), key=lambda v: (abs(v - first), v))


def _one_family(spec, problem, w1: float, w2: float, solved: dict, first: float | None) -> list[float]:
    """The solved speeds, by speed, from ``first`` outwards as long as the blend of each with its inner
    neighbour passes the interpolation's checks: beyond a speed where the optimum becomes another kind of
    gait (AMBER at 0.3 m/s: 0.32 s steps instead of 0.43 s, objective 58 instead of 27) no gait between the
    two would be a gait, so the library ends there (said)."""
    speeds = sorted(solved)
    if len(speeds) < 2:
        return speeds
    gaits = {speed: spec.gait(problem, solved[speed], w1, w2, spec.targets(speed),
                              _checked(spec, problem, solved[speed])[0]) for speed in speeds}
    middle = speeds.index(first)
    kept = [first]
    for side in (speeds[middle + 1:], speeds[middle - 1::-1] if middle else []):
        inner = first
        for speed in side:
            slow, fast = sorted((inner, speed))
            try:
                interpolate_gaits(gaits[slow], gaits[fast], 0.5, (slow + fast) / 2)
            except SpeedGaitError as error:
                print(f"LEFT OUT {', '.join(f'{v:g}' for v in side[side.index(speed):])} m/s: {error}", flush=True)
                break
            kept.append(speed)
            inner = speed
    return sorted(kept)


def _solve_speed(spec, problem, w1, w2, speed, start: Start | None):
    """The checked gait for ``speed``: from ``start`` (the neighbouring speed's gait: one family of gaits
    along the library, which interpolation needs -- AMBER's continuation alone reached another kind of gait
    at 0.3 m/s, 0.12 s shorter steps), else by the planner's cold path. ``(solution, failures)``."""
    targets = spec.targets(speed)
    if start is not None:
        solution = spec.solve(problem, w1, w2, targets, start)
        _, failures = _checked(spec, problem, solution)
        if not failures:
            return solution, []
    solution = spec.solve(problem, w1, w2, targets, None)
    return solution, _checked(spec, problem, solution)[1]


# ---------------------------------------------------------------------- use
def library_speeds(library: GaitLibrary, wearer=None) -> list[tuple[float, LibraryEntry]]:
    """``(speed, entry)`` of the library's entries with a speed target for ``wearer`` (a mapping or None), by
    speed; LibraryError if there is none, naming the wearers the library has."""
    with_speed = [entry for entry in library.entries if entry.targets.get("speed") is not None]
    if not with_speed:
        raise LibraryError("the library has no entry with a speed target (not a speed library)")
    wearer = wearer_mapping(wearer)
    pairs = sorted(((entry.targets["speed"], entry) for entry in with_speed if _same_wearer(entry.subject, wearer)),
                   key=lambda pair: pair[0])
    if not pairs:
        held = {_wearer_label(entry.subject) for entry in with_speed}
        raise LibraryError(f"the library has no gaits for {_wearer_label(wearer)}, only for {', '.join(sorted(held))}"
                           f" (build one: python -m {MODULE} build --robot {library.robot} --subject H M --out FILE)")
    return pairs


def load_speed_gaits(robot: str, path=None, *, wearer=None) -> list[Gait]:
    """The library's gaits for ``wearer`` (the exoskeleton's: a mapping as a gait file records it, a
    HumanSubject, or None), by speed, each checked as a planned gait is: evaluated from its stored solution
    (an ``exact`` library: no solve), else polished from it by one IPOPT run.

    ``path``: the library file (None: the packaged one of ``robot``). LibraryError when the file is missing,
    damaged, another robot's, has no gaits for the wearer or several weightings for it, is of another NLP
    layout, or an entry's gait fails its checks."""
    path = Path(path) if path else library_file(robot)
    library = shared.load_robot_library(path, robot, ENVIRONMENT_VARIABLE)
    spec = robot_speeds(robot)
    pairs = library_speeds(library, wearer)
    weightings = {(entry.w1, entry.w2) for _, entry in pairs}
    if len(weightings) > 1:
        raise LibraryError(f"{path} holds gaits of {len(weightings)} weightings for one wearer, a speed library "
                           "one")
    subject = HumanSubject.from_mapping(pairs[0][1].subject)
    problem = spec.problem(subject, pairs[0][1].w2)
    if library.signatures.get(shared.problem_kind(problem)) != shared.signature(problem):
        raise LibraryError(f"{path} is for another NLP layout (rebuild it: python -m {MODULE} build --robot {robot})")
    solution_of = _stored_solution if library.exact else _polished_solution
    gaits = []
    for speed, entry in pairs:
        solution = solution_of(spec, problem, entry)
        metrics, failures = _checked(spec, problem, solution)
        if failures:
            raise LibraryError(f"the {speed:g} m/s entry is not a checked gait: {'; '.join(failures)}")
        gaits.append(spec.gait(problem, solution, entry.w1, entry.w2, entry.targets, metrics))
    return gaits


def _stored_solution(spec, problem, entry: LibraryEntry) -> GaitSolution:
    """The entry's solution as it was solved, read through the NLP's own functions (no solve)."""
    x = entry.x
    parameters = np.array([entry.w1, entry.w2, 1.0 if entry.kappa is None else entry.kappa])
    bounds = problem.bounds_for(**entry.targets)
    with_saltation = getattr(problem, "with_saltation", True)
    run = IpoptRun(variables=x, objective=float(problem.nlp_function(x, parameters)[0]), converged=True,
                   status=STORED_STATUS, iterations=entry.iterations, wall_time=0.0,
                   multipliers=(entry.lam_x, entry.lam_g))
    return gait_solution(problem.layout, run, problem.num_nodes, torque_cost=float(problem.torque_cost_fn(x)),
                         saltation_surrogate=float(problem.surrogate_fn(x, parameters)) if with_saltation else math.nan,
                         residuals=problem.residuals(x, parameters, bounds), kappa=float(parameters[2]),
                         **spec.measures(problem, x))


def _polished_solution(spec, problem, entry: LibraryEntry) -> GaitSolution:
    """A float32 entry's gait: one warm-started IPOPT run from it (its rounding is above the checks' 1e-6)."""
    start = Start(np.clip(entry.x, problem.lbx, problem.ubx), (entry.lam_x, entry.lam_g), entry.kappa)
    return spec.solve(problem, entry.w1, entry.w2, entry.targets, start)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="solve the speeds and write the library (a minute or so)")
    build.add_argument("--robot", default=robots.DEFAULT_ROBOT, choices=speed_robots())
    build.add_argument("--w1", type=float, default=None, help="default: the robot's (1 for all)")
    build.add_argument("--w2", type=float, default=None, help="default: the robot's (1; 1e-3 for atalante)")
    build.add_argument("--spacing", type=float, default=None,
                       help="m/s between entries (default 0.05; 0.025 for atalante, 0.02 m of step length)")
    build.add_argument("--subject", nargs="+", type=float, metavar="H M [THIGH SHANK]",
                       help="exoskeleton wearer (atalante only): height m, mass kg[, thigh and shank lengths m]; "
                            "default: the empty exoskeleton")
    build.add_argument("--out", type=Path, default=None, help="default: models/<robot>_speed_library.npz")
    build.add_argument("--merge", action="store_true",
                       help="keep the other wearers' gaits of the library at --out (one file for several wearers)")
    show = commands.add_parser("show", help="list a speed library's entries")
    show.add_argument("path", type=Path, nargs="?", default=library_file(robots.DEFAULT_ROBOT))
    args = parser.parse_args(argv)
    try:
        if args.command == "show":
            return _show(args.path)
        spec = robot_speeds(args.robot)
        if args.spacing is not None and not args.spacing > 0:
            parser.error(f"--spacing must be positive, got {args.spacing}")
        subject = _subject(parser, args, spec)
        weights = (spec.default_weights[0] if args.w1 is None else args.w1,
                   spec.default_weights[1] if args.w2 is None else args.w2)
        out = args.out or library_file(args.robot)
        library = build_library(out, robot=args.robot, weights=weights, subject=subject,
                                speeds=default_speeds(args.robot, args.spacing), merge=args.merge)
    except LibraryError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {out}: {len(library.entries)} entries, {out.stat().st_size} bytes, {library.built['seconds']} s")
    return 0


def _subject(parser, args, spec) -> HumanSubject | None:
    if args.subject is None:
        return None
    if not spec.wearers:
        parser.error(f"--subject is for the exoskeleton; {args.robot} takes no wearer")
    if len(args.subject) not in (2, 4):
        parser.error(f"--subject takes H M or H M THIGH SHANK, got {len(args.subject)} numbers")
    try:
        return HumanSubject.from_mapping(dict(zip(HumanSubject.FIELDS, args.subject, strict=False)))
    except ValueError as error:
        parser.error(str(error))


def _show(path: Path) -> int:
    library = GaitLibrary.load(path)
    precision = "float64" if library.exact else "float32"
    print(f"{path}: {library.robot}, {len(library.entries)} entries ({precision}), {path.stat().st_size} bytes")
    for entry in library.entries:
        if entry.targets.get("speed") is not None:
            print(f"  {entry.targets['speed']:.3f} m/s {entry.label('no wearer'):32s} objective "
                  f"{entry.objective:.6g}, {entry.iterations} it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
