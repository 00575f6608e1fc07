"""hzd-plan: plan one HZD gait from the command line and write a self-describing gait file.

    hzd-plan --robot amber3m --w1 1 --w2 1 -o gait.yaml
    hzd-plan --robot-file mybot.robot.yaml -o gait.yaml       # your planar biped from its URDF (docs/robots.md)

Progress (one line per IPOPT iteration) goes to stderr, the summary to stdout. Exit status:
0 gait written, 1 the solve failed or did not pass its checks (nothing written), 2 bad arguments.
Thin over hzd_core.planning; no ROS.
"""

from __future__ import annotations

import argparse
import os
import sys

from hzd_core.gait import Gait
from hzd_core.models.robot_file_common import RobotFileError
from hzd_core.planning import SUPPORTED_ROBOTS, PlanRequest, plan_gait
from hzd_core.robots import DEFAULT_ROBOT
from hzd_planner.robot_files import load_regular_file


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hzd-plan", description="Plan a robust HZD walking gait "
                                     "(cost w1 ||U||^2 + w2 ||S_e||_2^2) and write it as a gait file.")
    robot = parser.add_mutually_exclusive_group()
    robot.add_argument("--robot", default=DEFAULT_ROBOT, help=f"a packaged robot: one of {', '.join(SUPPORTED_ROBOTS)}")
    robot.add_argument("--robot-file", metavar="FILE", help="a robot description file (YAML over a URDF, "
                       "docs/robots.md): plans for the robot it describes, registered under its name")
    parser.add_argument("--w1", type=float, default=1.0, help="weight of the torque cost (default 1)")
    parser.add_argument("--w2", type=float, default=1.0, help="weight of ||S_e||_2^2 (default 1)")
    parser.add_argument("--speed", type=float, help="mean forward speed target, m/s (default free)")
    parser.add_argument("--step-length", type=float, help="step length target, m (default free)")
    parser.add_argument("--step-duration", type=float, help="step duration target, s (default free)")
    parser.add_argument("--num-nodes", type=int,
                        help="collocation nodes, odd (default: the robot's; 21 for AMBER-3M and planar robot "
                             "files, 25 for RABBIT, 11 for the flat-foot ones)")
    # long enough for the paper's Atalante weights cold (121-203 s measured): a default must not fail them
    parser.add_argument("--time-limit", type=float, default=600.0, help="solver wall-time limit, s (default 600)")
    parser.add_argument("--initial-guess", help="warm start from this gait file")
    parser.add_argument("--subject", nargs="+", type=float, metavar="H M [THIGH SHANK]",
                        help="exoskeleton wearer (atalante only): height m, mass kg[, thigh and shank lengths m]; "
                             "default: the empty exoskeleton")
    parser.add_argument("-o", "--output", required=True, help="gait file to write (YAML)")
    parser.add_argument("-q", "--quiet", action="store_true", help="no per-iteration progress")
    return parser


def _progress(iteration: int, objective: float, inf_pr: float, elapsed: float) -> None:
    if iteration == 0:
        print(f"{'iter':>5} {'objective':>14} {'inf_pr':>10} {'time [s]':>9}", file=sys.stderr)
    print(f"{iteration:5d} {objective:14.6e} {inf_pr:10.2e} {elapsed:9.3f}", file=sys.stderr, flush=True)


def _robot_name(parser, args) -> str:
    """``--robot``, or the robot that ``--robot-file`` describes (read, checked and registered now)."""
    if args.robot_file is None:
        return args.robot
    try:
        loaded = load_regular_file(os.path.abspath(args.robot_file))
    except RobotFileError as error:
        parser.error(str(error))
    source, dynamics = loaded.source, loaded.dynamics
    print(f"hzd-plan: robot file {source.path} (sha256 {source.sha256[:12]}...): {loaded.robot.name} from "
          f"{source.urdf_path} (sha256 {source.urdf_sha256[:12]}...); its planar model against Pinocchio on that "
          f"URDF: max |dM| {dynamics['mass_matrix']:.1e}, max |dh| {dynamics['bias']:.1e}", file=sys.stderr)
    return loaded.robot.name


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        guess = Gait.load(args.initial_guess) if args.initial_guess else None
    except (OSError, ValueError, KeyError) as error:
        parser.error(f"cannot read --initial-guess {args.initial_guess}: {error}")
    subject = None
    if args.subject is not None:
        if len(args.subject) not in (2, 4):
            parser.error(f"--subject takes H M or H M THIGH SHANK, got {len(args.subject)} numbers")
        subject = dict(zip(("height", "mass", "thigh_length", "shank_length"), args.subject, strict=False))
    robot = _robot_name(parser, args)
    request = PlanRequest(robot=robot, w1=args.w1, w2=args.w2, speed=args.speed, step_length=args.step_length,
                          step_duration=args.step_duration, num_nodes=args.num_nodes, time_limit=args.time_limit,
                          initial_guess=guess, subject=subject)
    try:
        request.validate()
    except ValueError as error:
        parser.error(str(error))
    print(f"hzd-plan: {robot}, w1 = {args.w1:g}, w2 = {args.w2:g}: building the NLP and solving...",
          file=sys.stderr, flush=True)
    result = plan_gait(request, progress=None if args.quiet else _progress)
    if not result.success:
        print(f"hzd-plan: FAILED ({result.status}): {result.message}", file=sys.stderr)
        return 1
    path = result.gait.save(args.output)
    m = result.metrics
    print(f"wrote {path}")
    print(f"  status {m['status']}, {m['iterations']} iterations, {m['wall_time']:.2f} s wall "
          f"(build {m['build_time']:.2f} s, solve {m['solve_time']:.2f} s)")
    print(f"  ||S_e||_2 = {m['saltation_norm']:.4f} (surrogate {m['saltation_surrogate']:.4f}), "
          f"torque cost = {m['torque_cost']:.4f}, max |u| = {m['max_torque']:.1f} N m")
    print(f"  step length {m['step_length']:.3f} m, duration {m['step_duration']:.3f} s, "
          f"speed {m['mean_speed']:.3f} m/s")
    if m.get("initial_point"):
        print(f"  started from the {m['initial_point']}" if m["initial_point"].startswith(("library", "torque"))
              else f"  started from {m['initial_point']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
