"""controller_node as a real process over DDS: it publishes, reports, takes requests, and stops on SIGINT."""

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import String, UInt32
from std_srvs.srv import Trigger

from hzd_core.amber3m.synthetic import make_synthetic_amber_gait

ROOT = Path(__file__).resolve().parents[3]
DOMAIN_ID = "33"


def child_environment():
    environment = dict(os.environ, ROS_DOMAIN_ID=DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    paths = [str(ROOT / "src" / name) for name in ("hzd_core", "hzd_controller", "amber_driver")]
    environment["PYTHONPATH"] = os.pathsep.join(paths + [environment.get("PYTHONPATH", "")])
    return environment


def start_node(*parameters):
    arguments = [sys.executable, "-m", "hzd_controller.node", "--ros-args"]
    for parameter in parameters:
        arguments += ["-p", parameter]
    return subprocess.Popen(arguments, env=child_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)


def stop(process):
    """SIGINT, as Ctrl-C would; the node's output."""
    process.send_signal(signal.SIGINT)
    try:
        output, _ = process.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        process.kill()
        output, _ = process.communicate()
    return output


@pytest.fixture
def ros(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", DOMAIN_ID)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("controller_test_probe", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=context)


def spin_until(executor, condition, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.05)
    return condition()


def latest_values(diagnostics):
    return {item.key: item.value for item in diagnostics[-1].status[0].values}


def test_node_publishes_reports_switches_and_stops_on_sigint(ros, tmp_path):
    node, executor = ros
    gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    states, commands, diagnostics, steps = [], [], [], []
    best_effort = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
    node.create_subscription(JointState, "/controller/state", states.append, best_effort)
    node.create_subscription(JointState, "/controller/command", commands.append, best_effort)
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(UInt32, "/controller/step_count", steps.append, latched)
    gait_requests = node.create_publisher(String, "/controller/gait_file", 10)
    reset = node.create_client(Trigger, "/controller/reset")

    process = start_node(f"gait_file:={gait_file}", "hardware:=steady")
    try:
        assert spin_until(executor, lambda: len(states) >= 300 and len(diagnostics) >= 2, 30.0), process.poll()
        state, command = states[-1], commands[-1]
        assert list(state.name) == ["x", "z", "pitch", "q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]
        assert list(command.name) == ["q_hipR", "q_kneeR", "q_hipL", "q_kneeL"]
        assert len(command.effort) == 4 and all(abs(value) <= 60.0 for value in command.effort)
        stamps = [message.header.stamp.sec + 1e-9 * message.header.stamp.nanosec for message in states[-100:]]
        assert stamps == sorted(stamps) and stamps[-1] > stamps[0]
        # diagnostics come at 5 Hz: wait for one that was published after 300 ticks
        assert spin_until(executor, lambda: int(latest_values(diagnostics)["ticks"]) > 300, 5.0)
        status = diagnostics[-1].status[0]
        values = latest_values(diagnostics)
        assert values["mode"] == "walking" and status.level == DiagnosticStatus.OK
        assert int(values["ticks"]) > 300 and int(values["driver.received"]) > 0
        assert spin_until(executor, lambda: steps, 5.0) and steps[-1].data == 0

        # a bad gait file is refused and reported; a good one waits for the next footstrike
        gait_requests.publish(String(data=str(tmp_path / "missing.yaml")))
        assert spin_until(executor, lambda: "missing.yaml" in latest_values(diagnostics)["last_gait_error"], 5.0)
        gait_requests.publish(String(data=str(gait_file)))
        assert spin_until(executor, lambda: latest_values(diagnostics)["pending_gait_file"] == str(gait_file), 5.0)

        assert reset.wait_for_service(timeout_sec=5.0)
        future = reset.call_async(Trigger.Request())
        assert spin_until(executor, future.done, 5.0)
        assert future.result().success and "walking" in future.result().message
    finally:
        output = stop(process)
    assert process.returncode == 0, output
    assert "Traceback" not in output, output


def test_node_refuses_a_missing_gait_file_clearly(tmp_path):
    process = start_node(f"gait_file:={tmp_path / 'nope.yaml'}", "hardware:=steady")
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 2
    assert "nope.yaml" in output and "Traceback" not in output


def test_node_refuses_an_unknown_hardware(tmp_path):
    gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    process = start_node(f"gait_file:={gait_file}", "hardware:=teleporter")
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 2 and "hardware must be one of" in output and "'teleporter'" in output, output


def test_node_damps_and_says_so_when_the_board_goes_quiet(ros, tmp_path):
    """amber_udp hardware fed by a simulated board that stops sending: stale state -> damping on /diagnostics."""
    pytest.importorskip("mujoco")
    import socket

    from amber_driver.sim_board import SimBoard
    from hzd_core.amber3m.synthetic import synthetic_state
    from hzd_core.planar.mujoco import PlanarMujocoSim

    node, executor = ros
    gait = make_synthetic_amber_gait()
    gait_file = gait.save(tmp_path / "gait.yaml")
    diagnostics = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    reset = node.create_client(Trigger, "/controller/reset")

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        driver_port = probe.getsockname()[1]
    sim = PlanarMujocoSim()
    sim.reset(sim.place_on_ground(synthetic_state(gait, 0.3)[0]))
    board = SimBoard(sim, board_port=0, driver_port=driver_port).open()
    # 50 ms: a busy test machine may pause the sending thread for a few ms
    process = start_node(f"gait_file:={gait_file}", "hardware:=amber_udp", "stale_timeout:=0.05",
                         f"board_port:={board.endpoint.local_address[1]}", f"local_port:={driver_port}")
    quiet = threading.Event()

    def speak():   # the board sends its (still) robot's state at 1 kHz until told to stop
        while not quiet.wait(0.001):
            board.send_state()

    def mode():
        return latest_values(diagnostics)["mode"] if diagnostics else None

    speaker = threading.Thread(target=speak, daemon=True)
    try:
        assert spin_until(executor, lambda: mode() == "waiting", 30.0), process.poll()   # nothing received yet
        assert diagnostics[-1].status[0].level == DiagnosticStatus.WARN
        speaker.start()
        assert spin_until(executor, lambda: mode() == "walking", 10.0), latest_values(diagnostics)["reason"]
        # the board goes quiet: the state ages past the timeout
        quiet.set()
        speaker.join()
        assert spin_until(executor, lambda: mode() == "damping", 5.0)
        status = diagnostics[-1].status[0]
        assert status.level == DiagnosticStatus.ERROR and "stale" in status.message
        assert int(latest_values(diagnostics)["driver.received"]) > 0

        assert reset.wait_for_service(timeout_sec=5.0)
        future = reset.call_async(Trigger.Request())
        assert spin_until(executor, future.done, 5.0) and "damping" in future.result().message
        assert spin_until(executor, lambda: mode() == "waiting", 5.0)   # still no fresh state: waits
    finally:
        quiet.set()
        if speaker.is_alive():
            speaker.join()
        board.close()
        process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            output, _ = process.communicate()
    assert process.returncode == 0, output


def test_node_takes_a_gait_message_from_the_planner(ros, tmp_path):
    pytest.importorskip("hzd_interfaces.msg")
    conversions = pytest.importorskip("hzd_planner.conversions")
    from hzd_interfaces.msg import Gait as GaitMessage

    node, executor = ros
    gait = make_synthetic_amber_gait()
    gait_file = gait.save(tmp_path / "gait.yaml")
    diagnostics = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    gaits = node.create_publisher(GaitMessage, "/controller/gait", 10)
    process = start_node(f"gait_file:={gait_file}", "hardware:=steady")
    try:
        assert spin_until(executor, lambda: len(diagnostics) >= 1 and gaits.get_subscription_count() >= 1, 30.0)
        broken = conversions.gait_to_msg(gait)
        broken.alpha = broken.alpha[:-1]                     # one coefficient short
        gaits.publish(broken)
        assert spin_until(executor, lambda: "message" in latest_values(diagnostics)["last_gait_error"], 5.0)
        gaits.publish(conversions.gait_to_msg(gait))
        assert spin_until(executor, lambda: "hzd_interfaces/Gait message (amber3m"
                          in latest_values(diagnostics)["pending_gait_file"], 5.0)
        assert latest_values(diagnostics)["last_gait_error"] == ""
    finally:
        output = stop(process)
    assert process.returncode == 0, output


# ---------------------------------------------------------------- parameters and the robot model
def test_integer_literals_are_numbers_and_bad_values_refuse_to_start(tmp_path):
    gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    for bad, expected in (("kp:=-5", "kp must be in"), ("period:=0", "period must be in"),
                          ("stale_timeout:=-1.0", "stale_timeout must be in"), ("kd:=nan", "kd must be in"),
                          ("initial_stance:=sideways", "initial_stance must be one of")):
        process = start_node(f"gait_file:={gait_file}", "hardware:=steady", bad)
        output, _ = process.communicate(timeout=30)
        assert process.returncode == 2 and expected in output and "Traceback" not in output, (bad, output)


def test_gains_change_at_runtime_other_parameters_are_read_only(ros, tmp_path):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import DescribeParameters, SetParameters

    node, executor = ros
    gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    process = start_node(f"gait_file:={gait_file}", "hardware:=steady", "kp:=150", "kd:=12")   # integers
    try:
        setter = node.create_client(SetParameters, "/controller/set_parameters")
        describer = node.create_client(DescribeParameters, "/controller/describe_parameters")
        assert setter.wait_for_service(timeout_sec=30.0) and describer.wait_for_service(timeout_sec=5.0)

        def set_values(**values):
            request = SetParameters.Request(parameters=[
                Parameter(name=name, value=ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value))
                for name, value in values.items()])
            future = setter.call_async(request)
            assert spin_until(executor, future.done, 5.0)
            return future.result().results[0]

        assert set_values(kp=300.0).successful
        refused = set_values(kp=-5.0)
        assert not refused.successful and "kp" in refused.reason and "range" in refused.reason
        read_only = set_values(period=0.002)
        assert not read_only.successful and "read-only" in read_only.reason
        future = describer.call_async(DescribeParameters.Request(names=["kp", "hardware"]))
        assert spin_until(executor, future.done, 5.0)
        kp, hardware = future.result().descriptors
        assert kp.description and kp.floating_point_range[0].to_value > 0 and not kp.read_only
        assert hardware.read_only and "steady" in hardware.additional_constraints
        assert process.poll() is None
    finally:
        output = stop(process)
    assert process.returncode == 0, output


def test_a_gait_planned_on_another_model_is_refused(tmp_path):
    """A copy of the model without its safety section and a 1e6 N m limit, named by the gait: refused."""
    import yaml

    gait = make_synthetic_amber_gait()
    model = yaml.safe_load(Path(gait.model_file).read_text())
    model.pop("safety", None)
    model["limits"]["torque"] = 1e6
    unsafe_model = tmp_path / "amber3m_unsafe.yaml"
    unsafe_model.write_text(yaml.safe_dump(model))
    gait.model_file = str(unsafe_model)
    gait_file = gait.save(tmp_path / "gait.yaml")
    process = start_node(f"gait_file:={gait_file}", "hardware:=steady")
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 2 and "planned on another robot model" in output, output


def test_a_gait_file_copied_elsewhere_still_runs_with_the_controllers_model(ros, tmp_path):
    node, executor = ros
    gait = make_synthetic_amber_gait()
    saved = gait.save(tmp_path / "here" / "gait.yaml")
    moved = tmp_path / "elsewhere" / "deeper" / "gait.yaml"
    moved.parent.mkdir(parents=True)
    moved.write_text(saved.read_text())                 # its relative model path no longer resolves
    diagnostics = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    process = start_node(f"gait_file:={moved}", "hardware:=steady")
    try:
        assert spin_until(executor, lambda: diagnostics and latest_values(diagnostics)["mode"] == "walking", 30.0), \
            process.poll()
    finally:
        output = stop(process)
    assert process.returncode == 0, output


@pytest.mark.parametrize("config", ["amber3m.yaml", "atalante.yaml"])
def test_shipped_parameter_files_start_the_node(ros, tmp_path, config):
    """The installed config files are valid parameter files for controller_node (steady hardware here)."""
    installed = ROOT / "ros2_ws" / "install" / "hzd_controller" / "share" / "hzd_controller" / "config" / config
    assert installed.exists(), "run make setup: config files are installed under share/hzd_controller/config"
    node, executor = ros
    if config == "atalante.yaml":
        from hzd_core.atalante.gaits import standing_gait

        gait_file = standing_gait().save(tmp_path / "gait.yaml")
    else:
        gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    diagnostics = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    arguments = [sys.executable, "-m", "hzd_controller.node", "--ros-args", "--params-file", str(installed),
                 "-p", f"gait_file:={gait_file}", "-p", "hardware:=steady"]
    process = subprocess.Popen(arguments, env=child_environment(), stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
    try:
        assert spin_until(executor, lambda: diagnostics and "mode" in latest_values(diagnostics), 30.0), process.poll()
    finally:
        output = stop(process)
    assert process.returncode == 0, output


def test_the_controller_is_a_managed_node(ros, tmp_path):
    """autostart:=false: unconfigured until told; configure -> inactive (nothing commanded), activate ->
    walking, deactivate -> inactive, cleanup -> unconfigured; a bad gait makes configure fail, not crash."""
    from lifecycle_msgs.msg import Transition
    from lifecycle_msgs.srv import ChangeState

    node, executor = ros
    gait_file = make_synthetic_amber_gait().save(tmp_path / "gait.yaml")
    diagnostics = []
    node.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    process = start_node(f"gait_file:={gait_file}", "hardware:=steady", "autostart:=false")
    try:
        change = node.create_client(ChangeState, "/controller/change_state")
        assert change.wait_for_service(timeout_sec=30.0)

        def transition(transition_id) -> bool:
            future = change.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
            assert spin_until(executor, future.done, 60.0)
            return future.result().success

        def mode_becomes(mode) -> bool:
            diagnostics.clear()
            return spin_until(executor, lambda: diagnostics and latest_values(diagnostics)["mode"] == mode, 10.0)

        assert mode_becomes("unconfigured")
        assert transition(Transition.TRANSITION_CONFIGURE) and mode_becomes("inactive")
        assert transition(Transition.TRANSITION_ACTIVATE) and mode_becomes("walking")
        assert transition(Transition.TRANSITION_DEACTIVATE) and mode_becomes("inactive")
        assert transition(Transition.TRANSITION_CLEANUP) and mode_becomes("unconfigured")
        assert process.poll() is None
    finally:
        output = stop(process)
    assert process.returncode == 0, output
