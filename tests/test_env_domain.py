"""Two shells that source ros2_ws/env.sh meet in one ROS domain; a caller's ROS_DOMAIN_ID wins.

Each shell is a real ``bash`` that sources the file with no ROS_DOMAIN_ID of its own; a node started in
the first is seen by the graph of the second.
"""

from __future__ import annotations

import os
import subprocess

from support import REPO

ENV_SH = REPO / "ros2_ws" / "env.sh"
LISTENER = """
import sys, time, rclpy
rclpy.init()
node = rclpy.create_node("env_domain_listener")
deadline = time.monotonic() + 60
while time.monotonic() < deadline:
    if "env_domain_talker" in node.get_node_names():
        print("seen"); sys.exit(0)
    rclpy.spin_once(node, timeout_sec=0.1)
sys.exit(1)
"""
TALKER = """
import time, rclpy
rclpy.init()
node = rclpy.create_node("env_domain_talker")
time.sleep(90)
"""


def shell(command: str, **environment) -> subprocess.Popen:
    env = {key: value for key, value in os.environ.items() if key != "ROS_DOMAIN_ID"}
    env.update(environment)
    return subprocess.Popen(["bash", "-c", f"source {ENV_SH} && {command}"], env=env, cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def domain_of_a_new_shell(**environment) -> tuple[str, str]:
    out, err = shell('echo "$ROS_DOMAIN_ID"', **environment).communicate(timeout=60)
    return out.strip(), err


def test_every_shell_gets_the_workspace_domain_and_says_so():
    first, said = domain_of_a_new_shell()
    second, _ = domain_of_a_new_shell()
    assert first == second and first.isdigit(), (first, second)
    assert f"ROS_DOMAIN_ID={first}" in said
    assert (REPO / "ros2_ws" / "domain_id").read_text().strip() == first


def test_the_caller_s_domain_wins():
    assert domain_of_a_new_shell(ROS_DOMAIN_ID="42")[0] == "42"


def test_a_node_in_one_shell_is_seen_from_another():
    talker = shell(f"exec python -c '{TALKER}'")
    try:
        listener = shell(f"exec python -c '{LISTENER}'")
        out, err = listener.communicate(timeout=90)
        assert listener.returncode == 0 and "seen" in out, err[-2000:]
    finally:
        talker.kill()
        talker.wait(10)
