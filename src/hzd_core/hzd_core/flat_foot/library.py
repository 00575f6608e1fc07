"""A flat-foot robot file's NLPs and its gait library: solved gaits a new request starts from.

    python -m hzd_core.flat_foot.library build --robot-file talos_legs.robot.yaml --weights 1,0 1,1e-2

Why: cold, a request for such a robot solves the torque-only gait from a stepping guess and then the requested
weighting (TALOS's legs: ~22 s, then 80-120 s for (1, 1e-2) on two cores); from the solved gait of a nearby
weighting -- primal point and multipliers, IPOPT's warm start -- the same NLP takes a handful of iterations.
The planner (:mod:`hzd_core.flat_foot.planning`) takes the nearest entry of the same NLP kind, layout
and node count, weighted as the exoskeleton's (:func:`hzd_core.trajopt.gait_library.weight_coordinate`), and
goes the cold way when none fits or the warm solve fails a check, as the exoskeleton's planner does.

File: :mod:`hzd_core.trajopt.gait_library`'s format, next to the robot's derived parameter file and named by the
robot's name and that file's content hash (``<robot>-<sha256[:16]>-gaits.npz``): an edited robot file or URDF
derives another parameter file, so it looks for another library. The header also records the parameter file's
SHA-256, and a library whose record is not the model's as it reads now (copied over, or given by
``$HZD_FLAT_FOOT_LIBRARY``) is refused, as is one of another robot or a damaged one; the log says why in one line.
``$HZD_FLAT_FOOT_LIBRARY``: another library file, or ``off``.
"""

from __future__ import annotations

import argparse
import hashlib
import logging
import sys
import time
from functools import lru_cache, partial
from pathlib import Path

from hzd_core import robots
from hzd_core.flat_foot import gait as nlp
from hzd_core.flat_foot.plan_steps import solve_from_library
from hzd_core.flat_foot.robot import flat_foot_model
from hzd_core.models.robot_files import load_robot_file
from hzd_core.trajopt import gait_library as shared
from hzd_core.trajopt.gait_library import GaitLibrary, LibraryError, LibraryMissing, LibraryOff, WarmStart

ENVIRONMENT_VARIABLE = "HZD_FLAT_FOOT_LIBRARY"
# A robot file's gaits at the exoskeleton's 11 nodes unless a request asks for more. Measured (TALOS,
# benchmarks/bench_flat_foot_gaits.py): at 11 nodes the torque-only gait plans cold in 19 s and walks, but the
# transcription's error lets a saltation-heavy gait drift from what it verifies ((1, 1e-2): the stance sole 11 mm
# off over the step, the outputs 5.1e-2 rad off the nodes; it fell at the 4th step); at 21 nodes 0.22 mm and
# 2.3e-3 rad, and it walks, but the cold torque-only stage takes 75 s for TALOS and 164-327 s for the tests' smaller
# bipeds (576 IPOPT iterations and more). Plan robust gaits with num_nodes 21 (hzd-plan --num-nodes 21).
DEFAULT_NUM_NODES = 2 * nlp.DEFAULT_INTERVALS + 1
DEFAULT_WEIGHTS = ((1.0, 0.0), (1.0, 1e-2))
BUILD_TIME_LIMIT = 1800.0

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------- the robot's NLPs
def gait_problem(robot: str, num_intervals: int, with_saltation: bool) -> nlp.FlatFootGaitProblem:
    """The robot's NLP, built once per parameter file content and size."""
    model_file = Path(robots.robot(robot).model_file)
    return _problem(str(model_file), model_file.read_text(), num_intervals, with_saltation)


@lru_cache(maxsize=4)
def _problem(model_file: str, text: str, num_intervals: int, with_saltation: bool) -> nlp.FlatFootGaitProblem:
    model = flat_foot_model(model_file)
    if not with_saltation:
        return nlp.FlatFootGaitProblem(model, num_intervals=num_intervals, with_saltation=False)
    return nlp.FlatFootGaitProblem(model, num_intervals=num_intervals,
                                   torque_factory=lambda: _problem(model_file, text, num_intervals, False))


# ---------------------------------------------------------------------- the library file
def model_sha256(robot: str) -> str:
    """The SHA-256 of the robot's derived parameter file as it reads now."""
    return hashlib.sha256(Path(robots.robot(robot).model_file).read_bytes()).hexdigest()


def library_file(robot: str) -> Path:
    """The robot's default library: next to its parameter file, named by the robot and that file's content."""
    model_file = Path(robots.robot(robot).model_file)
    return model_file.parent / f"{robot}-{model_sha256(robot)[:16]}-gaits.npz"


def library_path(robot: str) -> Path | None:
    """The library file in use: ``$HZD_FLAT_FOOT_LIBRARY`` when set (None when it says ``off``), else the default."""
    return shared.library_path(ENVIRONMENT_VARIABLE, library_file(robot))


def load_library(robot: str, path=None) -> GaitLibrary:
    """The robot's library (LibraryError when it is off, missing, damaged, another robot's, or built on another
    version of its model)."""
    default = library_file(robot)
    path = library_path(robot) if path is None else Path(path)
    if path == default and not default.exists():      # most robot files' case: nothing to warn about
        raise LibraryMissing(f"no gait library of {robot} yet (build one: {rebuild_command(robot)})")
    try:
        library = shared.load_robot_library(path, robot, ENVIRONMENT_VARIABLE)
    except LibraryMissing as error:                    # a file named by $HZD_FLAT_FOOT_LIBRARY: worth a warning
        raise LibraryError(str(error)) from None
    built, now = library.built.get("model_sha256"), model_sha256(robot)
    if built != now:
        raise LibraryError(f"{path} was built on another model of {robot} (parameter file sha256 "
                           f"{str(built or 'not recorded')[:12]}..., now {now[:12]}...: its robot file or URDF was "
                           f"edited); rebuild it: {rebuild_command(robot)}")
    return library


def rebuild_command(robot: str) -> str:
    robot_file = flat_foot_model(str(robots.robot(robot).model_file)).parameters["robot_file"]["file"]
    return f"python -m {__name__} build --robot-file {robot_file}"


def warm_start(problem, robot: str, w1: float, w2: float, targets: dict, path=None) -> tuple[WarmStart | None, str]:
    """The nearest library entry as a WarmStart of ``problem``, or ``(None, why not)``; a robot without a library
    (or with it off) is logged at INFO, a library that is refused at WARNING."""
    return shared.nearest_start(lambda: load_library(robot, path), problem, None, w1, w2, targets,
                                what=f"{robot}'s gait library", log=log, quiet=(LibraryOff, LibraryMissing))


# ---------------------------------------------------------------------- build
def build_library(robot: str, *, weights=DEFAULT_WEIGHTS, num_nodes: int = DEFAULT_NUM_NODES, out=None,
                  time_limit: float = BUILD_TIME_LIMIT, report=print) -> tuple[GaitLibrary, Path]:
    """Solve each weighting of the (loaded) robot in turn and write the gaits that pass every check.

    Each gait starts from the nearest one of its NLP kind already solved; a full NLP's first from the torque-only
    gait when the weighting is not saltation-heavy (the cold path's second stage; above ``BALANCED_RATIO`` the
    cold path goes through the balanced gait), else cold. A warm solve that fails a check is redone cold
    (:func:`hzd_core.flat_foot.plan_steps.solve_from_library`). ``report``: one line per weighting.
    """
    out = Path(out) if out is not None else library_file(robot)
    library = GaitLibrary({}, [], {"command": " ".join(sys.argv), "time": time.strftime("%Y-%m-%d %H:%M:%S"),
                                   "model_sha256": model_sha256(robot)}, robot=robot)
    start = time.perf_counter()
    for w1, w2 in weights:
        problem = gait_problem(robot, (num_nodes - 1) // 2, w2 > 0)
        solve = dict(w1=w1, w2=w2, step_duration=None, step_length=None, speed=None, progress=None)
        solution, source = solve_from_library(problem, time_limit, solve, partial(_built_start, library, problem),
                                              robot_label=robot)
        failures = nlp.solution_failures(problem, solution)
        if failures:
            report(f"({w1:g}, {w2:g}): SKIPPED, {'; '.join(failures)}")
            continue
        duration, length, speed = problem.default_targets()
        targets = {"step_duration": duration, "step_length": length, "speed": speed}
        library.signatures[shared.problem_kind(problem)] = shared.signature(problem)
        library.entries.append(shared.solved_entry(problem, None, w1, w2, targets, solution))
        library.save(out)             # a partial library survives an interrupted build
        saltation = nlp.flat_foot_gait_metrics(problem, solution)["saltation_norm"]
        report(f"({w1:g}, {w2:g}): {solution.iterations} it, {solution.wall_time:.1f} s, ||S_e||_2 {saltation:.4g}, "
               f"from the {source}")
    library.built["seconds"] = round(time.perf_counter() - start, 1)
    library.save(out)
    return library, out


def _built_start(library: GaitLibrary, problem, w1: float, w2: float, targets: dict):
    """The start of the next gait of a build: the nearest entry of the same kind, else (a full NLP's first gait,
    not saltation-heavy: the cold path goes through the balanced gait there) the torque-only gait."""
    kind = shared.problem_kind(problem)
    if kind in library.signatures:
        entry, distance = library.nearest(problem, None, w1, w2, targets)
        if entry is None:
            return None, f"no earlier gait fits: {distance}"
        return WarmStart(*shared.entry_guess(problem, entry), entry, distance), f"library entry {entry.label()}"
    torque = [entry for entry in library.entries if entry.kind == "torque"]
    if kind == "torque" or not torque:
        return None, f"the first {kind} gait"
    if not (w1 > 0 and w2 / w1 <= nlp.BALANCED_RATIO):
        return None, f"the first full gait, w2 / w1 above {nlp.BALANCED_RATIO:g}: through the balanced gait"
    return WarmStart(*shared.entry_guess(problem, torque[0]), torque[0], 0.0), f"library entry {torque[0].label()}"


def parse_weights(pairs) -> list[tuple[float, float]]:
    """``W1,W2`` strings as pairs (ValueError naming the one that is not two non-negative numbers, not both 0)."""
    weights = []
    for pair in pairs:
        try:
            w1, w2 = (float(value) for value in pair.split(","))
        except ValueError:
            raise ValueError(f"--weights: {pair!r} is not W1,W2") from None
        if not (w1 >= 0 and w2 >= 0 and w1 + w2 > 0) or w1 + w2 == float("inf"):
            raise ValueError(f"--weights: {pair!r} needs two finite weights >= 0, not both 0")
        weights.append((w1, w2))
    return weights


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog=f"python -m {__name__}", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="solve the weightings of a robot file's robot and write its library")
    build.add_argument("--robot-file", type=Path, required=True)
    build.add_argument("--weights", nargs="+", default=[f"{w1:g},{w2:g}" for w1, w2 in DEFAULT_WEIGHTS],
                       help="W1,W2 pairs, solved in this order (default: %(default)s)")
    build.add_argument("--nodes", type=int, default=DEFAULT_NUM_NODES, help="default: %(default)s")
    build.add_argument("--out", type=Path, help="default: next to the robot's derived parameter file")
    build.add_argument("--time-limit", type=float, default=BUILD_TIME_LIMIT, help="per weighting, s")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(message)s")
    try:
        weights = parse_weights(args.weights)
        if args.nodes < 5 or args.nodes % 2 == 0:
            raise ValueError(f"--nodes: {args.nodes} is not an odd number of nodes >= 5")
        robot = load_robot_file(args.robot_file).robot.name
    except ValueError as error:           # RobotFileError included: one line naming the file and the key
        print(f"error: {error}", file=sys.stderr)
        return 2
    library, out = build_library(robot, weights=weights, num_nodes=args.nodes, out=args.out,
                                 time_limit=args.time_limit)
    print(f"wrote {out}: {len(library.entries)} of {len(weights)} gaits, {out.stat().st_size} bytes, "
          f"{library.built['seconds']:.1f} s")
    return 0 if len(library.entries) == len(weights) else 1


if __name__ == "__main__":
    sys.exit(main())
