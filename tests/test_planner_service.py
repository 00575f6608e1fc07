"""The planner node and a client in separate processes, talking through /plan_gait over DDS."""

from __future__ import annotations

import math
import time

import pytest
import rclpy
from rclpy.node import Node
from support import python_module

from hzd_core.gait import Gait
from hzd_interfaces.srv import PlanGait
from hzd_planner.client import call


@pytest.fixture
def planner(processes, tmp_path):
    cache = tmp_path / "cache"
    process = processes.start(
        "planner", python_module("hzd_planner.node", "--ros-args", "-p", f"cache_dir:={cache}")
    )
    assert processes.wait_for_log(process, "serving /plan_gait", timeout=60), process.log()
    return process


@pytest.fixture
def client_node():
    rclpy.init()
    node = Node("test_planner_client")
    yield node
    node.destroy_node()
    rclpy.try_shutdown()


def amber_request(**fields) -> PlanGait.Request:
    request = PlanGait.Request(robot="amber3m", w1=1.0, w2=1.0, time_limit=60.0)
    for key, value in fields.items():
        setattr(request, key, value)
    return request


BAD_REQUESTS = {
    "unknown robot": (dict(robot="cassie"), "robot"),
    "NaN weight": (dict(w1=math.nan), "w1"),
    "negative weight": (dict(w2=-1.0), "w2"),
    "zero time limit": (dict(time_limit=0.0), "time_limit"),
    "impossible speed": (dict(speed=25.0), "speed"),
}


def test_bad_requests_get_clear_errors_and_the_node_keeps_serving(planner, client_node):
    for name, (fields, word) in BAD_REQUESTS.items():
        response = call(client_node, "plan_gait", amber_request(**fields), wait=30, timeout=30)
        assert not response.success, name
        assert "invalid request" in response.message and word in response.message, (name, response.message)
        assert response.gait.num_nodes == 0
    assert planner.running, planner.log()


def test_gait_served_then_cached_through_a_client_process(planner, processes, tmp_path, client_node):
    """A second process (the request_gait CLI) asks for the (1, 1) gait and writes the gait file."""
    gait_file = tmp_path / "gait.yaml"
    client = processes.start(
        "client", python_module("hzd_planner.client", "--w1", "1", "--w2", "1", "-o", str(gait_file),
                                "--ros-args", "-r", "__node:=gait_client")       # ROS arguments are accepted
    )
    assert client.popen.wait(timeout=300) == 0, client.log() + planner.log()
    assert "requesting a amber3m gait" in client.log()
    gait = Gait.load(gait_file)
    assert gait.robot == "amber3m"
    assert gait.alpha.shape == (4, 6)
    assert gait.metrics["saltation_norm"] > 1.0  # S_e has the row [0 ... 0 1]: its norm is at least 1
    assert gait.weights == {"w1": 1.0, "w2": 1.0}
    # the same request again: answered from the on-disk cache, with the same gait
    response = call(client_node, "plan_gait", amber_request(), wait=10, timeout=30)
    assert response.success and response.from_cache, response.message
    assert list(response.gait.alpha) == pytest.approx(gait.alpha.ravel().tolist())


def start_planner(processes, name: str, *parameters: str):
    arguments = ["--ros-args"] + [item for parameter in parameters for item in ("-p", parameter)]
    process = processes.start(name, python_module("hzd_planner.node", *arguments))
    assert processes.wait_for_log(process, "serving /plan_gait", timeout=60), process.log()
    return process


def test_unconverged_solve_is_reported_as_failure(planner, client_node):
    """A solve stopped before it converged: success=False and no gait, never a half-solved one. The time limit
    is 1 ns, spent before IPOPT's first iteration on any machine however fast (a library warm start
    converges in a few iterations: a limit of milliseconds is a race); the message says it stopped at 0."""
    response = call(client_node, "plan_gait", amber_request(w1=1.0, w2=0.5, time_limit=1e-9), wait=30, timeout=120)
    assert not response.success
    assert "solve failed (Maximum_WallTime_Exceeded)" in response.message, response.message
    assert "after 0 iterations" in response.message, response.message
    assert response.gait.num_nodes == 0


def test_node_answers_while_a_long_solve_runs(planner, client_node):
    """A bad request sent during a solve is answered at once, before the solve finishes."""
    slow = client_node.create_client(PlanGait, "plan_gait")
    assert slow.wait_for_service(timeout_sec=30)
    assert_answer_path_matched(client_node, slow)
    solve = slow.call_async(amber_request(w1=0.5, w2=1.0, num_nodes=41, time_limit=120.0))
    quick = call(client_node, "plan_gait", amber_request(w1=-1.0), wait=5, timeout=30)
    assert not quick.success and "w1" in quick.message
    assert not solve.done(), "the bad request waited for the solve"
    rclpy.spin_until_future_complete(client_node, solve, timeout_sec=300)
    assert solve.done() and solve.result().success, solve.result().message if solve.done() else "no answer"


def test_cache_survives_a_restart_and_preloaded_gaits_are_served(processes, tmp_path, client_node):
    cache = tmp_path / "cache"
    first = start_planner(processes, "planner_1", f"cache_dir:={cache}")
    solved = call(client_node, "plan_gait", amber_request(w1=1.0, w2=0.0), wait=30, timeout=300)
    assert solved.success and not solved.from_cache, solved.message
    assert first.stop() == 0, first.log()  # SIGINT: a clean exit

    gait_file = tmp_path / "ready_made.yaml"
    gait = Gait.load(next(cache.glob("*.yaml")))
    gait.weights = {"w1": 0.25, "w2": 0.75}  # pretend it was made for other weights: served for those
    gait.save(gait_file)
    start_planner(processes, "planner_2", f"cache_dir:={cache}", f"preload_gaits:=[{gait_file}]")
    again = call(client_node, "plan_gait", amber_request(w1=1.0, w2=0.0), wait=30, timeout=30)
    assert again.success and again.from_cache, again.message
    preloaded = call(client_node, "plan_gait", amber_request(w1=0.25, w2=0.75), wait=30, timeout=30)
    assert preloaded.success and preloaded.from_cache, preloaded.message


def assert_answer_path_matched(node, client, *, timeout=30.0):
    """Resend a cheap invalid request on ``client`` until one is answered. wait_for_service can succeed
    before the server's response writer has matched this client, and Fast DDS then drops the answer (see
    ``hzd_planner.client.call``); the flood's "never dropped" is about the planner, not about discovery."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        future = client.call_async(amber_request(robot="cassie"))
        rclpy.spin_until_future_complete(node, future, timeout_sec=1.0)
        if future.done():
            return
    raise AssertionError(f"no answer on the flood's client within {timeout:.0f} s")


def test_a_flood_of_requests_is_answered_busy_never_dropped(processes, tmp_path, client_node):
    """Twelve distinct solves at once against max_queued_solves 2: every request gets an answer (a gait,
    or "busy" at once), and a cheap request sent in the middle of the flood is answered at once."""
    planner = start_planner(processes, "planner_flood", f"cache_dir:={tmp_path / 'cache'}", "max_queued_solves:=2")
    from hzd_planner.plan_requests import SERVICE_QOS

    client = client_node.create_client(PlanGait, "plan_gait", qos_profile=SERVICE_QOS)   # room for 13 answers
    assert client.wait_for_service(timeout_sec=30)
    assert_answer_path_matched(client_node, client)
    futures = [client.call_async(amber_request(w1=1.0, w2=0.1 + 0.05 * i, time_limit=120.0)) for i in range(12)]
    sent = time.monotonic()
    quick = client.call_async(amber_request(robot="cassie"))
    rclpy.spin_until_future_complete(client_node, quick, timeout_sec=10)
    assert quick.done() and not quick.result().success and "robot" in quick.result().message
    assert time.monotonic() - sent < 10
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and not all(future.done() for future in futures):
        rclpy.spin_once(client_node, timeout_sec=0.1)
    assert all(future.done() for future in futures), (f"{sum(not f.done() for f in futures)} never answered",
                                                     planner.log())
    answers = [future.result() for future in futures]
    busy = [answer for answer in answers if "planner busy" in answer.message]
    solved = [answer for answer in answers if answer.success]
    assert len(busy) >= 8 and len(solved) + len(busy) == len(answers), [answer.message for answer in answers]


def test_a_lost_answer_is_recovered_by_sending_the_request_again(client_node):
    """A server whose first answer never comes (as when Fast DDS drops a response to a client it has not
    matched yet): ``call`` sends the request again and returns the first answer that arrives; a server that
    never answers ends in TimeoutError saying how often it was asked."""
    import threading

    from rclpy.callback_groups import ReentrantCallbackGroup
    from rclpy.executors import MultiThreadedExecutor

    server = Node("test_forgetful_planner")
    release, received, answered = threading.Event(), [], []

    def forgetful(request, response):
        received.append(time.monotonic())
        number = len(received)
        if number == 1 or request.w1 < 0:            # the first answer is lost; w1 < 0: every answer is
            release.wait(30)
        response.success, response.message = True, f"answer to request {number}"
        answered.append(number)
        return response

    server.create_service(PlanGait, "forgetful_plan_gait", forgetful, callback_group=ReentrantCallbackGroup())
    executor = MultiThreadedExecutor(num_threads=4)
    executor.add_node(server)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        started = time.monotonic()
        answer = call(client_node, "forgetful_plan_gait", amber_request(), wait=10, timeout=30, resend_after=0.3)
        assert answer.success and answer.message == "answer to request 2", answer.message
        assert len(received) == 2 and received[1] - started >= 0.3
        with pytest.raises(TimeoutError, match=r"within 2 s \(3 requests sent\)"):
            call(client_node, "forgetful_plan_gait", amber_request(w1=-1.0), wait=10, timeout=2, resend_after=0.4)
    finally:
        release.set()                                 # the held callbacks return before the server goes
        deadline = time.monotonic() + 5
        while len(answered) < len(received) and time.monotonic() < deadline:
            time.sleep(0.01)
        executor.shutdown()
        server.destroy_node()
