"""`request_gait`: call the planner's plan_gait service from the command line.

There is no `ros2 service call` on a PyPI install of ROS 2; this is the equivalent for gaits:

    request_gait --robot amber3m --w1 1 --w2 1 -o gait.yaml

Prints the planner's answer and writes the gait file; the exit status is 0 only on success.
"""

from __future__ import annotations

import argparse
import sys

import rclpy
from rclpy.node import Node
from rclpy.utilities import remove_ros_args

from hzd_interfaces.srv import PlanGait
from hzd_planner.conversions import msg_to_gait


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0], formatter_class=argparse.RawTextHelpFormatter)
    parser.add_argument("--robot", default="amber3m")
    parser.add_argument("--w1", type=float, default=1.0, help="torque-cost weight (default 1)")
    parser.add_argument("--w2", type=float, default=1.0, help="saltation-cost weight (default 1)")
    parser.add_argument("--speed", type=float, default=0.0, help="m/s; 0 = free")
    parser.add_argument("--step-length", type=float, default=0.0, help="m; 0 = free")
    parser.add_argument("--step-duration", type=float, default=0.0, help="s; 0 = free")
    parser.add_argument("--num-nodes", type=int, default=0, help="collocation size; 0 = planner default")
    parser.add_argument("--time-limit", type=float, default=600.0, help="s given to the solver (default 600)")
    parser.add_argument("--subject", type=float, nargs=4, metavar=("HEIGHT", "MASS", "THIGH", "SHANK"),
                        default=(0.0, 0.0, 0.0, 0.0), help="Atalante human subject; omit for the empty exoskeleton")
    parser.add_argument("--service", default="plan_gait")
    parser.add_argument("--wait", type=float, default=30.0, help="s to wait for the service to appear")
    parser.add_argument("-o", "--output", help="write the gait file here")
    return parser.parse_args(argv)


def build_request(args) -> PlanGait.Request:
    request = PlanGait.Request()
    request.robot = args.robot
    request.w1, request.w2 = args.w1, args.w2
    request.speed, request.step_length, request.step_duration = args.speed, args.step_length, args.step_duration
    (request.subject_height, request.subject_mass,
     request.subject_thigh_length, request.subject_shank_length) = args.subject
    request.num_nodes = args.num_nodes
    request.time_limit = args.time_limit
    return request


def call(node: Node, service: str, request: PlanGait.Request, *, wait: float, timeout: float):
    client = node.create_client(PlanGait, service)
    if not client.wait_for_service(timeout_sec=wait):
        raise TimeoutError(f"no {service} service after {wait:.0f} s: is the planner node running "
                           f"(same ROS_DOMAIN_ID)?")
    future = client.call_async(request)
    rclpy.spin_until_future_complete(node, future, timeout_sec=timeout)
    if not future.done():
        raise TimeoutError(f"no answer from {service} within {timeout:.0f} s")
    return future.result()


def main(argv=None) -> int:
    argv = list(sys.argv if argv is None else ["request_gait", *argv])
    # --ros-args (remappings, a namespace) go to rclpy; the rest are this tool's options
    args = parse_args(remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = Node("request_gait")
    try:
        print(f"requesting a {args.robot} gait (w1={args.w1:g}, w2={args.w2:g}) from {args.service}; "
              f"this can take up to the solver's time limit ({args.time_limit:g} s)", flush=True)
        response = call(node, args.service, build_request(args), wait=args.wait,
                        timeout=max(args.time_limit, 1.0) * 3 + 30)
    except TimeoutError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("request_gait: interrupted (the planner finishes or times out that solve on its own)", file=sys.stderr)
        return 130
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    verdict = ("ok" if response.success else "failed") + (" (cached)" if response.from_cache else "")
    print(f"{verdict}: {response.message}")
    if response.success and args.output:
        path = msg_to_gait(response.gait).save(args.output)
        print(f"wrote {path}")
    return 0 if response.success else 1


if __name__ == "__main__":
    sys.exit(main())
