"""A shipped library of solved planar-biped gaits over the weighting, the start of a new solve.

Why: a new weighting solved from the torque-only gait (the continuation of
:meth:`hzd_core.planar.gait.PlanarGaitProblem.solve`) takes 14-57 IPOPT iterations (0.2-0.9 s) and
the longest ones are near w2 / w1 = 0.3, where the optimum moves from a low-torque gait (torque cost ~3)
to a low-saltation one (~5.5) and IPOPT wanders between the two. From the solved gait of a nearby
weighting the same optimum takes 4-11 iterations (0.06-0.15 s).

Entries: the torque-only gait (1, 0), w2 / w1 = 10^(k / 10) for k = -20 ... 20 (ten a decade, the larger
weight 1) and the saltation-only gait (0, 1), each solved by the continuation (the optimum a request
without the library reaches), default step targets and node count. A request is solved from the entries
on either side of its weighting in ``log10(w1 / w2)`` (:meth:`~hzd_core.trajopt.gait_library.GaitLibrary.either_side`;
one when it is an entry's) and the converged gait that passes the checks with the lower objective is
kept: near the switch between the two kinds of gait an entry of either kind leads to its own local
optimum, and the better of the two is the one the continuation reaches or a better one. The answer
depends only on the request and the library file, never on what was asked before. Requests with step
targets, another node count, a robot without a library, or a file that does not fit (it says why) go the
continuation's way. A torque-only request (w2 = 0) starts from the (1, 0) entry, the same gait the
continuation's first stage solves from the reference guess.

File: :mod:`hzd_core.trajopt.gait_library`'s format, ``models/<robot>_gait_library.npz``.
``$HZD_AMBER_LIBRARY``: another library file, or ``off``. Build (or rebuild after a change of the NLP) with
``python -m hzd_core.planar.library build`` or ``make amber-library`` (about 15 s).
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hzd_core.robots import DEFAULT_ROBOT
from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.gait_library import GaitLibrary, LibraryEntry, LibraryError

MODELS = Path(__file__).resolve().parent.parent / "models"
ENVIRONMENT_VARIABLE = "HZD_AMBER_LIBRARY"      # the default robot's file; other planar robots: the shipped one
STEPS_PER_DECADE = 10
DECADES = 2                   # w2 / w1 from 10^-2 to 10^2
DEFAULT_TARGETS = {"step_duration": None, "step_length": None, "speed": None}

log = logging.getLogger(__name__)


def default_weights() -> list[tuple[float, float]]:
    """(1, 0), the ratios w2 / w1 = 10^(k / STEPS_PER_DECADE) with the larger weight 1, and (0, 1)."""
    weights = [(1.0, 0.0)]
    for k in range(-DECADES * STEPS_PER_DECADE, DECADES * STEPS_PER_DECADE + 1):
        ratio = 10.0 ** (k / STEPS_PER_DECADE)
        weights.append((1.0, ratio) if ratio <= 1.0 else (1.0 / ratio, 1.0))
    return weights + [(0.0, 1.0)]


def library_file(robot: str) -> Path:
    return MODELS / f"{robot}_gait_library.npz"


@dataclass(frozen=True)
class Start:
    """One initial point of a solve: a library entry's gait and multipliers, ready for ``problem``."""

    guess: np.ndarray
    multipliers: tuple[np.ndarray, np.ndarray]
    kappa: float | None             # None: the guess's own saltation scale
    entry: LibraryEntry

    def label(self) -> str:
        return self.entry.label(without_wearer=None)


def library_path(robot: str) -> Path | None:
    """The robot's library file: ``$HZD_AMBER_LIBRARY`` for the default robot (AMBER-3M) when set (None: off), else
    the shipped one."""
    if robot == DEFAULT_ROBOT:
        return shared.library_path(ENVIRONMENT_VARIABLE, library_file(robot))
    return library_file(robot)


def load_library(robot: str, path=None) -> GaitLibrary:
    """The robot's library (LibraryError when it is off, missing, damaged or another robot's)."""
    return shared.load_robot_library(library_path(robot) if path is None else Path(path), robot, ENVIRONMENT_VARIABLE)


def starts(problem, w1: float, w2: float, targets: dict, path=None) -> tuple[list[Start], str]:
    """The initial points of a solve of ``problem`` for ``(w1, w2)`` and ``targets`` (a dict of step_duration,
    step_length, speed; None: free): the entries on either side of the weighting, or ``([], why not)``.

    An entry's multipliers are scaled to the request's objective: the entries' larger weight is 1, and
    the multipliers of ``c (w1, w2)`` are c times those of ``(w1, w2)`` (unscaled, (10, 10) took 9 iterations
    from the (1, 1) entry instead of 4)."""
    robot = problem.model.name
    try:
        library = load_library(robot, path)
    except LibraryError as error:
        # a missing or damaged file is worth a warning (the solve takes longer); off or no library is not
        shipped = path is None and library_path(robot) == library_file(robot)
        quiet = isinstance(error, shared.LibraryOff) or (shipped and not library_file(robot).exists())
        log.log(logging.INFO if quiet else logging.WARNING, "%s gait library not used: %s", robot, error)
        return [], str(error)
    entries, reason = library.either_side(problem, w1, w2, targets)
    if not entries:
        log.info("%s gait library not used: %s", robot, reason)
        return [], f"gait library: {reason}"
    chosen = [_start(problem, entry, max(w1, w2)) for entry in entries]
    if len(chosen) == 1:
        return chosen, f"library entry {chosen[0].label()}"
    return chosen, "library entries " + " and ".join(start.label() for start in chosen)


def _start(problem, entry: LibraryEntry, weight_scale: float) -> Start:
    """The entry as a start for weights whose larger one is ``weight_scale`` (the lifted saltation variables
    of the float32-rounded trajectory are refilled by the solve, with the entry's saltation scale)."""
    scale = weight_scale / max(entry.w1, entry.w2)
    multipliers = (entry.lam_x * scale, entry.lam_g * scale)
    return Start(np.clip(entry.x, problem.lbx, problem.ubx), multipliers, entry.kappa, entry)


# ---------------------------------------------------------------------- build
def build_library(out, *, robot: str = DEFAULT_ROBOT, weights=None, verbose: bool = True) -> GaitLibrary:
    """Solve every weighting by the continuation (default targets and nodes) and write the library to ``out``.

    Every entry converged and passed the planner's checks; a weighting that does not is left out (said)."""
    from hzd_core.plan_result import check_failures
    from hzd_core.planar.gait import gait_problem
    from hzd_core.planar.metrics import INDEPENDENT_CHECKS, gait_metrics, model_num_nodes
    from hzd_core.planar.model import planar_model

    model = planar_model(robot)
    problem = gait_problem(model, num_intervals=(model_num_nodes(model) - 1) // 2)
    library = GaitLibrary({"full": shared.signature(problem)}, [],
                          {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S")}, robot=robot)
    start = time.perf_counter()
    for w1, w2 in default_weights() if weights is None else weights:
        solution = problem.solve(w1=w1, w2=w2)
        failures = check_failures(solution, gait_metrics(problem, solution), INDEPENDENT_CHECKS)
        if not solution.converged or failures:
            print(f"SKIPPED ({w1:g}, {w2:g}): {solution.status}; {'; '.join(failures)}", flush=True)
            continue
        library.entries.append(LibraryEntry(
            kind="full", subject=None, w1=float(w1), w2=float(w2), targets=dict(DEFAULT_TARGETS),
            objective=float(solution.objective), iterations=int(solution.iterations), x=solution.variables.copy(),
            lam_x=solution.multipliers[0].copy(), lam_g=solution.multipliers[1].copy(), kappa=float(solution.kappa)))
        if verbose:
            print(f"({w1:g}, {w2:g}): {solution.iterations} it, objective {solution.objective:.10g}, torque cost "
                  f"{solution.torque_cost:.4f}", flush=True)
    library.built["seconds"] = round(time.perf_counter() - start, 1)
    library.save(out)
    return library


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__name__}", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="solve the weightings and write the library (about 15 s)")
    build.add_argument("--robot", default=DEFAULT_ROBOT)
    build.add_argument("--out", type=Path, default=None,
                       help="default: the shipped file, models/<robot>_gait_library.npz")
    show = commands.add_parser("show", help="list a library's entries")
    show.add_argument("path", type=Path, nargs="?", default=library_file(DEFAULT_ROBOT))
    args = parser.parse_args(argv)
    if args.command == "show":
        library = GaitLibrary.load(args.path)
        print(f"{args.path}: {library.robot}, {len(library.entries)} entries, {args.path.stat().st_size} bytes; "
              f"built {library.built}")
        for entry in library.entries:
            print(f"  {entry.label(without_wearer=None):28s} objective {entry.objective:.10g}, {entry.iterations} it")
        return 0
    out = args.out or library_file(args.robot)
    library = build_library(out, robot=args.robot)
    print(f"wrote {out}: {len(library.entries)} entries, {out.stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
