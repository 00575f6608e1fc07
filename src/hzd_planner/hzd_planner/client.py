"""`request_gait`: ask the planner for a gait from the command line (the plan_gait action).

There is no `ros2 action send_goal` on a PyPI install of ROS 2; this is the equivalent for gaits:

    request_gait --robot amber3m --w1 1 --w2 1 -o gait.yaml [--ros-args -r __ns:=/r1]
    request_gait --robot-file mybot.robot.yaml --w1 1 --w2 0.01 -o gait.yaml

``--robot-file`` sends the file's absolute path (the planner reads it: the same machine, or the same path on
the planner's) and loads it here too, to check and write the gait it answers.

Shows the solve's progress on one line (queue position, IPOPT iteration, objective), cancels the goal
on Ctrl-C, prints the planner's answer and writes the gait file. Exit status, the same by action and by
service: 0 solved, 1 failed, 2 refused (no planner, queue full, an invalid request, bad usage),
3 cancelled, 4 timed out. ``--use-service`` makes one plain service call instead.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import rclpy
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from hzd_core.models.robot_file_common import RobotFileError
from hzd_core.robots import DEFAULT_ROBOT
from hzd_interfaces.action import PlanGait as PlanGaitAction
from hzd_interfaces.srv import PlanGait
from hzd_planner.conversions import msg_to_gait
from hzd_planner.plan_requests import INVALID_REQUEST, PLANNER_BUSY
from hzd_planner.robot_files import load_requested


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--robot", help=f"a packaged robot, or one the planner loaded (default {DEFAULT_ROBOT}; "
                                         "with --robot-file, that file's robot)")
    parser.add_argument("--robot-file", help="a robot description file (docs/robots.md): plan for its robot")
    parser.add_argument("--w1", type=float, default=1.0, help="torque-cost weight (default 1)")
    parser.add_argument("--w2", type=float, default=1.0, help="saltation-cost weight (default 1)")
    parser.add_argument("--speed", type=float, default=0.0, help="m/s; 0 = free")
    parser.add_argument("--step-length", type=float, default=0.0, help="m; 0 = free")
    parser.add_argument("--step-duration", type=float, default=0.0, help="s; 0 = free")
    parser.add_argument("--num-nodes", type=int, default=0, help="collocation size; 0 = planner default")
    parser.add_argument("--time-limit", type=float, default=600.0, help="s given to the solver (default 600)")
    parser.add_argument("--subject", type=float, nargs=4, metavar=("HEIGHT", "MASS", "THIGH", "SHANK"),
                        default=(0.0, 0.0, 0.0, 0.0), help="Atalante human subject; omit for the empty exoskeleton")
    parser.add_argument("--service", default="plan_gait", help="action (or with --use-service, service) name")
    parser.add_argument("--use-service", action="store_true", help="one service call instead of the action")
    parser.add_argument("--wait", type=float, default=30.0, help="s to wait for the service to appear")
    parser.add_argument("-o", "--output", help="write the gait file here")
    args = parser.parse_args(argv)
    if args.robot_file:
        args.robot_file = str(Path(args.robot_file).resolve())
    elif args.robot is None:
        args.robot = DEFAULT_ROBOT
    return args


def build_request(args) -> PlanGait.Request:
    request = PlanGait.Request()
    request.robot = args.robot or ""
    request.robot_file = args.robot_file or ""
    request.w1, request.w2 = args.w1, args.w2
    request.speed, request.step_length, request.step_duration = args.speed, args.step_length, args.step_duration
    (request.subject_height, request.subject_mass,
     request.subject_thigh_length, request.subject_shank_length) = args.subject
    request.num_nodes = args.num_nodes
    request.time_limit = args.time_limit
    return request


class NoPlanner(TimeoutError):
    """Nobody serves the service (or action) within the wait."""


FIRST_RESEND_AFTER = 1.0
"""s without an answer before a service request is sent again (then 2, 4, 8 ... s after the last)."""


def call(node: Node, service: str, request: PlanGait.Request, *, wait: float, timeout: float,
         resend_after: float = FIRST_RESEND_AFTER):
    """One plan_gait service call: the first answer to arrive within ``timeout`` s, else TimeoutError.

    The request is sent again, with a doubling interval, while no answer came: just after a server
    appears, wait_for_service can succeed before the server's response writer has matched this client,
    and Fast DDS then drops the answer ("failed to send response (timeout): client will not receive
    response"; seen here once in a CI run, a planner answering from its cache 0.9 s after it started).
    A repeat costs the planner nothing: it answers from its cache, or joins the running solve of the same
    request (never a second solve, never counted against max_queued_solves)."""
    client = node.create_client(PlanGait, service)
    try:
        if not client.wait_for_service(timeout_sec=wait):
            raise NoPlanner(f"no {service} service after {wait:.0f} s: is the planner node running "
                            f"(same ROS_DOMAIN_ID)?")
        deadline = time.monotonic() + timeout
        pending, interval = [], resend_after
        while True:
            pending.append(client.call_async(request))
            resend_at = min(deadline, time.monotonic() + interval)
            answered = _spin_until(node, lambda: any(future.done() for future in pending), resend_at - time.monotonic())
            if answered:
                return next(future for future in pending if future.done()).result()
            if time.monotonic() >= deadline:
                raise TimeoutError(f"no answer from {service} within {timeout:.0f} s ({len(pending)} requests sent)")
            interval *= 2
    finally:
        node.destroy_client(client)


# exit codes: what happened, for scripts
EXIT_OK, EXIT_FAILED, EXIT_REFUSED, EXIT_CANCELLED, EXIT_TIMED_OUT = 0, 1, 2, 3, 4


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else ["request_gait", *argv])
    # --ros-args (remappings, a namespace) go to rclpy; the rest are this tool's options
    args = parse_args(remove_ros_args(argv)[1:])
    if args.robot_file:
        try:
            loaded = load_requested(args.robot_file)       # the gait answered is written with this robot's model
        except RobotFileError as error:
            print(f"error: {error}", file=sys.stderr)
            return EXIT_REFUSED
        args.robot = args.robot or loaded.robot.name
    # our own Ctrl-C handling: the goal is cancelled before the context goes
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    node = Node("request_gait")
    try:
        if args.use_service:
            code, result = _by_service(node, args)
        else:
            code, result = _by_action(node, args)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    if result is not None:
        verdict = ("ok" if result.success else "failed") + (" (cached)" if result.from_cache else "")
        print(f"{verdict}: {result.message}")
        if result.success and args.output:
            print(f"wrote {msg_to_gait(result.gait).save(args.output)}")
    return code


def _by_service(node, args):
    try:
        response = call(node, args.service, build_request(args), wait=args.wait,
                        timeout=max(args.time_limit, 1.0) * 3 + 30)
    except NoPlanner as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_REFUSED, None
    except TimeoutError as error:
        print(f"error: {error}", file=sys.stderr)
        return EXIT_TIMED_OUT, None
    return outcome_code(response, succeeded=response.success), response


def outcome_code(answer, *, succeeded: bool) -> int:
    """The exit status of an answer: solved, refused (an invalid request, a busy planner) or failed."""
    if succeeded:
        return EXIT_OK
    refused = answer.message.startswith((INVALID_REQUEST, PLANNER_BUSY))
    return EXIT_REFUSED if refused else EXIT_FAILED


def _by_action(node, args):
    """Send the goal, show its progress on one line, cancel it on Ctrl-C."""
    client = ActionClient(node, PlanGaitAction, args.service)
    if not client.wait_for_server(timeout_sec=args.wait):
        print(f"error: no {args.service} action server after {args.wait:.0f} s: is the planner node running "
              "(same ROS_DOMAIN_ID)?", file=sys.stderr)
        return EXIT_REFUSED, None
    request = build_request(args)
    fields = PlanGaitAction.Goal.get_fields_and_field_types()       # the same fields as the service request
    goal = PlanGaitAction.Goal(**{name: getattr(request, name) for name in fields})
    print(f"requesting a {args.robot} gait (w1={args.w1:g}, w2={args.w2:g}) from {args.service}; "
          f"this can take up to the solver's time limit ({args.time_limit:g} s); Ctrl-C cancels", flush=True)
    progress = _ProgressLine()
    sent = client.send_goal_async(goal, feedback_callback=lambda message: progress.show(message.feedback))
    handle = None
    try:
        if not _spin_until(node, sent.done, args.wait):
            print(f"error: the planner did not answer the goal within {args.wait:.0f} s", file=sys.stderr)
            return EXIT_TIMED_OUT, None
        if not sent.result().accepted:
            print("error: the planner refused the goal (queue full): try again later", file=sys.stderr)
            return EXIT_REFUSED, None
        handle = sent.result()
        outcome = handle.get_result_async()
        if not _spin_until(node, outcome.done, max(args.time_limit, 1.0) * 3 + 30):
            handle.cancel_goal_async()
            print("error: no result in time; the goal was cancelled", file=sys.stderr)
            return EXIT_TIMED_OUT, None
    except KeyboardInterrupt:
        progress.end()
        if handle is not None:
            cancelled = handle.cancel_goal_async()
            _spin_until(node, cancelled.done, 10.0)
        print("request_gait: cancelled (the planner stopped the solve)", file=sys.stderr)
        return EXIT_CANCELLED, None
    progress.end()
    wrapped = outcome.result()
    if wrapped.status == GoalStatus.STATUS_CANCELED:
        return EXIT_CANCELLED, wrapped.result
    return outcome_code(wrapped.result, succeeded=wrapped.status == GoalStatus.STATUS_SUCCEEDED), wrapped.result


def _spin_until(node, predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not predicate():
        rclpy.spin_once(node, timeout_sec=0.1)
    return predicate()


class _ProgressLine:
    """One line, rewritten in place on a terminal; a line a second otherwise (logs)."""

    def __init__(self):
        self._last = 0.0
        self._shown = False

    def show(self, feedback) -> None:
        text = f"  {feedback.state:<9} {feedback.elapsed:7.1f} s"
        if feedback.state == "queued":
            text += f"  {feedback.queue_position} goal(s) ahead"
        elif feedback.iteration:
            text += (f"  iteration {feedback.iteration:4d}  objective {feedback.objective:.6g}  "
                     f"violation {feedback.constraint_violation:.2e}")
        if sys.stdout.isatty():
            print("\r" + text.ljust(100), end="", flush=True)
            self._shown = True
        elif time.monotonic() - self._last >= 1.0:
            print(text, flush=True)
            self._last = time.monotonic()

    def end(self) -> None:
        if self._shown:
            print()
            self._shown = False


if __name__ == "__main__":
    sys.exit(main())
