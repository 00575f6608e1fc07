"""A shipped library of solved Atalante gaits, the initial point of a new solve.

Why: from the torque-only gait, IPOPT needs ~400 iterations (0.3 s each) to reach the paper's
(1e-6, 1e6) optimum, and most of them walk the long way from a torque-optimal gait to a
saltation-optimal one. A solved gait of a *nearby* problem -- another wearer, another weighting --
is a far better start: :func:`warm_start` picks the nearest entry and the solve starts from its
primal point and its multipliers (IPOPT's warm start). The solve is the same NLP with the same
convergence tests, so what comes back is checked exactly as a cold solve's result is; when no entry
fits (another number of nodes, other step targets, another NLP layout, no file) or the warm solve
does not converge, :func:`hzd_core.atalante.planning.plan_atalante` goes the cold way.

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

The file format and its checks: :mod:`hzd_core.trajopt.gait_library` (shared with AMBER's library).

``$HZD_ATALANTE_LIBRARY``: another library file, or ``off``. Build (or rebuild after a change of the
NLP) with ``python -m hzd_core.atalante.library build`` (see :func:`build_library`).
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.gait_library import (
    GaitLibrary,
    WarmStart,
    problem_kind,
    same_targets,
    signature,
    weight_coordinate,
)

LIBRARY_FILE = Path(__file__).resolve().parent.parent / "models" / "atalante_gait_library.npz"
ENVIRONMENT_VARIABLE = "HZD_ATALANTE_LIBRARY"
ROBOT = "atalante"
EMPTY = "empty exoskeleton"         # how an entry without a wearer is labelled
# The library's default grid: the empty exoskeleton and a 5 x 5 grid of wearers over the fit range (every
# wearer within 0.18 of an entry in the distance below), the weightings and the torque-only gait;
# default step targets. (The paper-weight solve's iterations grow with that distance: 54 / 115-134 / 140 /
# 166-189 / 180-196 at 0.14 / 0.19 / 0.21 / 0.25 / 0.32 from a 3 x 3 grid's entries.)
DEFAULT_HEIGHTS = (1.50, 1.60, 1.70, 1.80, 1.90)
DEFAULT_MASSES = (40.0, 55.0, 70.0, 85.0, 100.0)
# (0, 1e6) needs no entries of its own: to the distance it is the same problem as (1e-6, 1e6) (8-45 it from
# the same wearer's entry); without them the 5 x 5 grid's file is 0.82 MB instead of 0.99
DEFAULT_WEIGHTS = ((1.0, 0.0), (1.0, 1e-3), (1e-6, 1e6))

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------- use
def library_path() -> Path | None:
    """The library file in use, or None when ``$HZD_ATALANTE_LIBRARY`` is ``off``."""
    return shared.library_path(ENVIRONMENT_VARIABLE, LIBRARY_FILE)


def load_library(path=None) -> GaitLibrary:
    """The library (LibraryError when it is off, missing or damaged); read once per process and file state."""
    return shared.load_robot_library(library_path() if path is None else Path(path), ROBOT, ENVIRONMENT_VARIABLE)


def warm_start(problem, subject, w1: float, w2: float, targets: dict, path=None) -> tuple[WarmStart | None, str]:
    """The nearest library entry as ``(guess, multipliers)`` for ``problem``, or ``(None, why not)``.

    ``subject``: a HumanSubject or None; ``targets``: ``problem.default_targets(...)`` as a dict.
    """
    return shared.nearest_start(lambda: load_library(path), problem, None if subject is None else subject.as_mapping(),
                                w1, w2, targets, what="Atalante gait library", log=log, without_wearer=EMPTY)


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
    from hzd_core.atalante.problem import atalante_gait_problem
    from hzd_core.flat_foot import gait as nlp
    from hzd_core.human import HumanSubject

    subjects = grid_subjects() if subjects is None else subjects
    library = GaitLibrary({}, [], {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S")},
                          robot=ROBOT)
    seeds = (GaitLibrary.load(seed_from).entries if seed_from else []) + list(seeds)
    start = time.perf_counter()
    for subject in subjects:
        human = HumanSubject.from_mapping(subject)
        for w1, w2 in weights:
            problem = atalante_gait_problem(human, num_intervals=num_intervals or nlp.DEFAULT_INTERVALS,
                                                with_saltation=w2 > 0)
            kind = problem_kind(problem)
            library.signatures[kind] = signature(problem)
            duration, length, speed = problem.default_targets()
            targets = {"step_duration": duration, "step_length": length, "speed": speed}
            mapping = None if human is None else human.as_mapping()
            candidates = GaitLibrary(library.signatures, library.entries + seeds, robot=ROBOT)
            entry, distance = candidates.nearest(problem, mapping, w1, w2, targets)
            if entry is None and subject is not None:      # a wearer's first gait: from the empty exoskeleton's
                entry, distance = _nearest_any_wearer(candidates, problem, w1, w2, targets)
            solution, source = None, "cold"
            if entry is not None:
                guess, multipliers = shared.entry_guess(problem, entry)
                solution = problem.solve(w1=w1, w2=w2, guess=guess, multipliers=multipliers, from_neighbour=True,
                                         time_limit=time_limit)
                source = f"from {entry.label(EMPTY)} (distance {distance:.2f})"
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
            library.entries.append(shared.solved_entry(problem, mapping, w1, w2, targets, solution))
            if verbose:
                print(f"{label}: {solution.iterations} it, {solution.wall_time:.1f} s, objective "
                      f"{solution.objective:.10g}, {source}; {time.perf_counter() - start:.0f} s so far", flush=True)
            library.save(out)             # a partial library survives an interrupted build
        atalante_gait_problem.cache_clear()          # one wearer's NLPs at a time in memory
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
            print(f"  {entry.kind:6s} {entry.label(EMPTY):40s} objective {entry.objective:.10g}, {entry.iterations} it")
        return 0
    if args.command == "merge":
        parts = [GaitLibrary.load(path) for path in args.parts]
        if any(part.signatures != parts[0].signatures for part in parts):
            raise SystemExit("the parts were built for different NLP layouts")
        merged = GaitLibrary(parts[0].signatures, [entry for part in parts for entry in part.entries],
                             {"parts": [part.built for part in parts]}, robot=ROBOT)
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
