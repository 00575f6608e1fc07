"""A library of gaits over forward speed at one weighting: what a speed command walks.

Entries: one solved gait per speed, evenly spaced (``--spacing``, default 0.05 m/s) over the forward speed
range the robot's NLP bounds allow (its parameter file's ``hip_forward_velocity`` bounds), at one weighting
(default (1, 1)). The middle speed is solved by the planner's continuation, each other one from its solved
neighbour's gait (warm-started; the continuation where that fails), so that neighbours are one family of
gaits; an entry is kept only when it converged and passed the planner's checks (constraint groups, bounds,
the independent periodicity and saltation checks), and the library ends where the blend of an entry with
its inner neighbour fails the interpolation's checks (:mod:`hzd_core.gait_blend`). Each left-out speed is
said. AMBER-3M, bounds [0.3, 1.0] m/s: 0.35-0.95 m/s, 13 gaits (1.0 m/s does not converge in 1000
iterations; 0.3 m/s converges to another kind of gait, 0.32 s steps instead of 0.43 s), 120 kB, built in
about a minute.

A controller turns the library into gaits (:func:`load_speed_gaits`) and interpolates between the two around a
commanded speed. File: :mod:`hzd_core.trajopt.gait_library`'s format with the speed as the entries' ``speed``
target, ``models/<robot>_speed_library.npz``. The format stores decision vectors in float32, so
:func:`load_speed_gaits` polishes each entry with one warm-started IPOPT run from it and checks the result as
any planned gait is checked: the gaits walked are converged solutions, not rounded ones (0.9 s for AMBER's
13). Build with ``python -m hzd_core.trajopt.speed_library build --robot amber3m``.

Planar point-foot bipeds (AMBER-3M, RABBIT) only: the exoskeleton's planner has no speed target yet.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from hzd_core.gait import Gait
from hzd_core.gait_blend import SpeedGaitError, interpolate_gaits
from hzd_core.models.amber import planar_model
from hzd_core.plan_result import check_failures
from hzd_core.planning import PlanRequest
from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.amber_gait import gait_problem
from hzd_core.trajopt.amber_metrics import DEFAULT_NUM_NODES, INDEPENDENT_CHECKS, gait_metrics
from hzd_core.trajopt.amber_planning import solution_to_gait
from hzd_core.trajopt.gait_library import GaitLibrary, LibraryEntry, LibraryError

MODULE = "hzd_core.trajopt.speed_library"       # how to run it (``__name__`` is __main__ then)
MODELS = Path(__file__).resolve().parent.parent / "models"
PLANAR_ROBOTS = ("amber3m", "rabbit")
DEFAULT_WEIGHTS = (1.0, 1.0)
DEFAULT_SPACING = 0.05        # m/s between entries
ENVIRONMENT_VARIABLE = "HZD_SPEED_LIBRARY"     # named in load_robot_library's messages only: the path is a parameter


def library_file(robot: str) -> Path:
    return MODELS / f"{robot}_speed_library.npz"


def speed_bounds(robot: str) -> tuple[float, float]:
    """The forward speed range of the robot's gait NLP (m/s): its parameter file's bounds."""
    low, high = planar_model(robot).bounds["hip_forward_velocity"]
    return float(low), float(high)


def default_speeds(robot: str, spacing: float = DEFAULT_SPACING) -> list[float]:
    low, high = speed_bounds(robot)
    count = int(round((high - low) / spacing)) + 1
    return [round(float(v), 6) for v in np.linspace(low, high, count)]


def _problem(robot: str):
    if robot not in PLANAR_ROBOTS:
        raise LibraryError(f"no speed library for {robot!r}: only {', '.join(PLANAR_ROBOTS)} have speed targets")
    return gait_problem(planar_model(robot), num_intervals=(DEFAULT_NUM_NODES - 1) // 2)


def _checked(problem, solution) -> tuple[dict, list[str]]:
    metrics = gait_metrics(problem, solution)
    failures = check_failures(solution, metrics, INDEPENDENT_CHECKS)
    if not solution.converged:
        failures.insert(0, f"solver status {solution.status}")
    return metrics, failures


# ---------------------------------------------------------------------- build
def build_library(out, *, robot: str = "amber3m", weights=DEFAULT_WEIGHTS, speeds=None,
                  verbose: bool = True) -> GaitLibrary:
    """Solve every speed at ``weights`` by the planner's continuation and write the library to ``out``."""
    problem = _problem(robot)
    w1, w2 = (float(w) for w in weights)
    library = GaitLibrary({"full": shared.signature(problem)}, [],
                          {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S"),
                           "coordinate": "speed"}, robot=robot)
    start = time.perf_counter()
    solved = {}
    for speed in _outward(default_speeds(robot) if speeds is None else speeds):
        neighbour = min(solved, key=lambda done: abs(done - speed), default=None)
        solution, failures = _solve_speed(problem, w1, w2, speed, solved.get(neighbour))
        if failures:
            print(f"SKIPPED {speed:g} m/s: {'; '.join(failures)}", flush=True)
            continue
        solved[speed] = solution
        if verbose:
            origin = "continuation" if neighbour is None else f"from {neighbour:g} m/s"
            print(f"{speed:g} m/s ({origin}): {solution.iterations} it, {solution.wall_time:.2f} s, step "
                  f"{solution.step_duration:.3f} s, objective {solution.objective:.6g}", flush=True)
    for speed in _one_family(problem, robot, w1, w2, solved):
        solution = solved[speed]
        library.entries.append(LibraryEntry(
            kind="full", subject=None, w1=w1, w2=w2,
            targets={"step_duration": None, "step_length": None, "speed": float(speed)},
            objective=float(solution.objective), iterations=int(solution.iterations), x=solution.variables.copy(),
            lam_x=solution.multipliers[0].copy(), lam_g=solution.multipliers[1].copy(), kappa=float(solution.kappa)))
    library.built["seconds"] = round(time.perf_counter() - start, 1)
    if not library.entries:
        raise LibraryError(f"no speed of {robot} gave a gait that passes the checks")
    library.save(out)
    return library


def _outward(speeds) -> list[float]:
    """The speeds from the middle one outwards: each after a solved neighbour."""
    ordered = sorted(float(v) for v in speeds)
    middle = ordered[len(ordered) // 2] if ordered else 0.0
    return sorted(ordered, key=lambda v: (abs(v - middle), v))


def _one_family(problem, robot: str, w1: float, w2: float, solved: dict) -> list[float]:
    """The solved speeds, by speed, from the middle one outwards as long as the blend of each with its inner
    neighbour passes the interpolation's checks: beyond a speed where the optimum becomes another kind of
    gait (AMBER at 0.3 m/s: 0.32 s steps instead of 0.43 s, objective 58 instead of 27) no gait between the
    two would be a gait, so the library ends there (said)."""
    speeds = sorted(solved)
    if len(speeds) < 2:
        return speeds
    gaits = {}
    for speed in speeds:
        request = PlanRequest(robot=robot, w1=w1, w2=w2, speed=speed)
        gaits[speed] = solution_to_gait(problem, solved[speed], request, _checked(problem, solved[speed])[0])
    middle = len(speeds) // 2
    kept = [speeds[middle]]
    for side in (speeds[middle + 1:], speeds[middle - 1::-1] if middle else []):
        inner = speeds[middle]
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


def _solve_speed(problem, w1, w2, speed, neighbour):
    """The checked gait for ``speed``: from the neighbouring speed's gait (one family of gaits along the
    library, which interpolation needs: the continuation alone reached another kind of gait at 0.3 m/s,
    0.12 s shorter steps), else by the planner's continuation. ``(solution, failures)``."""
    if neighbour is not None:
        solution = problem.solve(w1=w1, w2=w2, speed=speed, guess=neighbour.variables,
                                 multipliers=neighbour.multipliers, kappa=neighbour.kappa)
        _, failures = _checked(problem, solution)
        if not failures:
            return solution, []
    solution = problem.solve(w1=w1, w2=w2, speed=speed)
    return solution, _checked(problem, solution)[1]


# ---------------------------------------------------------------------- use
def library_speeds(library: GaitLibrary) -> list[tuple[float, LibraryEntry]]:
    """``(speed, entry)`` of the library's entries with a speed target, by speed; LibraryError if none."""
    pairs = sorted(((entry.targets["speed"], entry) for entry in library.entries
                    if entry.kind == "full" and entry.targets.get("speed") is not None), key=lambda pair: pair[0])
    if not pairs:
        raise LibraryError("the library has no entry with a speed target (not a speed library)")
    return pairs


def load_speed_gaits(robot: str, path=None) -> list[Gait]:
    """The library's gaits, by speed, each polished from its entry and checked as a planned gait is.

    ``path``: the library file (None: the packaged one of ``robot``). LibraryError when the file is missing,
    damaged, another robot's, of another NLP layout, or an entry's gait fails its checks."""
    path = Path(path) if path else library_file(robot)
    library = shared.load_robot_library(path, robot, ENVIRONMENT_VARIABLE)
    problem = _problem(robot)
    if library.signatures.get("full") != shared.signature(problem):
        raise LibraryError(f"{path} is for another NLP layout (rebuild it: python -m {MODULE} build --robot {robot})")
    return [_polished_gait(problem, robot, speed, entry) for speed, entry in library_speeds(library)]


def _polished_gait(problem, robot: str, speed: float, entry: LibraryEntry) -> Gait:
    guess = np.clip(entry.x, problem.lbx, problem.ubx)
    solution = problem.solve(w1=entry.w1, w2=entry.w2, speed=speed, guess=guess,
                             multipliers=(entry.lam_x, entry.lam_g), kappa=entry.kappa, time_limit=10.0)
    metrics, failures = _checked(problem, solution)
    if failures:
        raise LibraryError(f"the {speed:g} m/s entry does not solve to a checked gait: {'; '.join(failures)}")
    request = PlanRequest(robot=robot, w1=entry.w1, w2=entry.w2, speed=speed)
    return solution_to_gait(problem, solution, request, metrics)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {MODULE}", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="solve the speeds and write the library (about a minute)")
    build.add_argument("--robot", default="amber3m", choices=PLANAR_ROBOTS)
    build.add_argument("--w1", type=float, default=DEFAULT_WEIGHTS[0])
    build.add_argument("--w2", type=float, default=DEFAULT_WEIGHTS[1])
    build.add_argument("--spacing", type=float, default=DEFAULT_SPACING, help="m/s between entries")
    build.add_argument("--out", type=Path, default=None, help="default: models/<robot>_speed_library.npz")
    show = commands.add_parser("show", help="list a speed library's entries")
    show.add_argument("path", type=Path, nargs="?", default=library_file("amber3m"))
    args = parser.parse_args(argv)
    try:
        if args.command == "show":
            library = GaitLibrary.load(args.path)
            print(f"{args.path}: {library.robot}, {len(library.entries)} entries, {args.path.stat().st_size} bytes")
            for speed, entry in library_speeds(library):
                print(f"  {speed:.3f} m/s {entry.label():12s} objective {entry.objective:.6g}, {entry.iterations} it")
            return 0
        if not args.spacing > 0:
            parser.error(f"--spacing must be positive, got {args.spacing}")
        out = args.out or library_file(args.robot)
        library = build_library(out, robot=args.robot, weights=(args.w1, args.w2),
                                speeds=default_speeds(args.robot, args.spacing))
    except LibraryError as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(f"wrote {out}: {len(library.entries)} entries, {out.stat().st_size} bytes, {library.built['seconds']} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
