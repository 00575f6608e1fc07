"""Both drivers' bring-up nodes, one code path (hzd_ros.driver_node), over real DDS against the real
simulated hardware (MuJoCo behind the UDP protocol, in a thread): lifecycle, topics, commands by name,
bad commands dropped and counted, deactivate disables, namespaces compose."""

from __future__ import annotations

import math
import threading
import time

import pytest

rclpy = pytest.importorskip("rclpy")
import yaml  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from lifecycle_msgs.msg import Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState  # noqa: E402
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray, UInt8  # noqa: E402

from hzd_core import robots  # noqa: E402
from hzd_core.udp import free_udp_port  # noqa: E402


def wait_until(condition, timeout=15.0, what="condition"):
    give_up = time.monotonic() + timeout
    while time.monotonic() < give_up:
        if condition():
            return
        time.sleep(0.01)
    raise AssertionError(f"timed out waiting for {what}")


def amber_robot(driver_port, robot_file=None):
    from amber_driver.node import AmberDriverNode
    from amber_driver.sim_board import SimBoard, model_file
    from hzd_core.planar.mujoco import PlanarMujocoSim

    sim = PlanarMujocoSim(model_file=model_file(robot_file))
    board = SimBoard(sim, driver_port=driver_port, hold_until_enabled=True).open()
    sim.reset(sim.standing_configuration(), [0.0] * sim.model.nv)
    return AmberDriverNode, board, "board", ["x", "z", "pitch"]


def atalante_robot(driver_port, robot_file=None):
    from atalante_driver.node import AtalanteDriverNode
    from atalante_driver.sim_exo import SimExo
    from hzd_core.atalante.model import build_model
    from hzd_core.flat_foot.mujoco import FlatFootMujocoSim
    from hzd_core.models.robot_files import load_robot_file

    model = build_model() if robot_file is None else load_robot_file(robot_file).robot.build_model()
    exo = SimExo(FlatFootMujocoSim(model), driver_port=driver_port, hold_until_command=True).open()
    return AtalanteDriverNode, exo, "bridge", ["x", "y", "z", "roll", "pitch", "yaw"]


def robot_file_of(kind: str, folder):
    """A robot file this test writes (no packaged robot) for the driver of its family; None for a packaged robot."""
    if kind == "walker":
        from walker_robot import write_robot

        return write_robot(folder)
    if kind == "strider":
        from flat_foot_biped import write_biped

        return write_biped(folder)
    return None


# amber, atalante: the packaged robots; walker, strider: robot files of each family (robot_file:=), whose
# simulated hardware is built from the same file
@pytest.fixture(params=["amber", "atalante", "walker", "strider"])
def running(request, tmp_path, monkeypatch):
    """(driver node, client node, simulator, peer name, base coordinates, namespace), spinning in threads."""
    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "hzd_cache"))       # the derived parameter files
    driver_port = free_udp_port()
    robot_file = robot_file_of(request.param, tmp_path / "robot")
    make_robot = amber_robot if request.param in ("amber", "walker") else atalante_robot
    node_class, simulator, peer, base = make_robot(driver_port, robot_file)
    stop = threading.Event()
    sim_thread = threading.Thread(target=simulator.run, kwargs={"realtime": True, "should_stop": stop.is_set})
    sim_thread.start()
    context = rclpy.context.Context()
    rclpy.init(context=context)
    namespace = f"/{request.param}_robot"
    node = node_class(context=context, namespace=namespace, parameter_overrides=[
        Parameter(f"{peer}_port", value=simulator.endpoint.local_address[1]),
        Parameter("local_port", value=driver_port), Parameter("publish_rate", value=200.0),
        Parameter("diagnostics_period", value=0.2), Parameter("robot_file", value=str(robot_file or ""))])
    client = rclpy.create_node("driver_test_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    executor.add_node(client)

    def spin():
        try:
            executor.spin()
        except ExternalShutdownException:
            pass

    spin_thread = threading.Thread(target=spin, daemon=True)
    spin_thread.start()
    yield node, client, simulator, peer, base, namespace
    rclpy.shutdown(context=context)
    spin_thread.join(timeout=5)
    node.release()
    node.destroy_node()
    client.destroy_node()
    stop.set()
    sim_thread.join(timeout=5)
    simulator.close()
    forget_robot(robot_file)


def forget_robot(robot_file) -> None:
    """Unregister a robot file's robot: the next test's file of the same name derives its model elsewhere
    (its own HZD_CACHE_DIR), which this process's registry would refuse as another robot of that name."""
    if robot_file is not None:
        robots.unregister(yaml.safe_load(robot_file.read_text())["name"])


def change_state(client, node_name: str, transition_id: int) -> bool:
    service = client.create_client(ChangeState, f"{node_name}/change_state")
    assert service.wait_for_service(timeout_sec=10.0)
    future = service.call_async(ChangeState.Request(transition=Transition(id=transition_id)))
    wait_until(future.done, what=f"transition {transition_id}")
    return future.result().success


def test_lifecycle_topics_commands_and_bad_input(running):
    node, client, simulator, peer, base, namespace = running
    name = node.get_fully_qualified_name()
    assert name == f"{namespace}/{node.node_name}"
    joint_states, diagnostics, bases, contacts = [], [], [], []
    client.create_subscription(JointState, f"{namespace}/joint_states", joint_states.append, 10)
    client.create_subscription(DiagnosticArray, "/diagnostics", diagnostics.append, 10)
    client.create_subscription(Float64MultiArray, f"{name}/floating_base", bases.append, 10)
    client.create_subscription(UInt8, f"{name}/contact", contacts.append, 10)
    commands = client.create_publisher(JointState, f"{name}/joint_commands", 10)

    assert change_state(client, name, Transition.TRANSITION_CONFIGURE)
    wait_until(lambda: diagnostics, what="diagnostics while inactive")
    status = diagnostics[-1].status[0]
    assert status.name == f"{name}: {peer}"                     # composes with the namespace
    assert status.hardware_id.startswith(node.hardware_name + "@127.0.0.1:")
    values = {pair.key: pair.value for pair in status.values}
    assert values["active"] == "False"
    assert {"received", "dropped_checksum", "dropped_foreign", "loop_overruns", "rejected_commands"} <= set(values)
    assert not joint_states                                      # lifecycle publishers stay quiet while inactive

    assert change_state(client, name, Transition.TRANSITION_ACTIVATE)
    wait_until(lambda: joint_states and bases and contacts, what="joint states, floating base and contact")
    joints = list(node.hardware.joint_names)
    assert list(joint_states[-1].name) == joints
    assert len(joint_states[-1].position) == len(joints) and all(map(math.isfinite, joint_states[-1].position))
    assert bases[-1].layout.dim[0].label.split()[: len(base)] == base
    assert len(bases[-1].data) == 2 * len(base)

    wait_until(lambda: commands.get_subscription_count() > 0, what="the command subscription")
    good = JointState(name=list(reversed(joints)), effort=[5.0] * len(joints))

    def enabled_command_arrived():
        commands.publish(good)
        return simulator._command is not None and simulator._command.enable
    wait_until(enabled_command_arrived, what="an enabled command at the simulated hardware")
    wait_until(lambda: joint_states[-1].effort[0] > 0, what="the commanded torque in joint_states")

    commands.publish(JointState(name=joints[:-1], effort=[1.0] * (len(joints) - 1)))        # a joint missing
    commands.publish(JointState(name=joints, effort=[math.nan] * len(joints)))
    commands.publish(JointState(name=joints[:1] * len(joints), effort=[1.0] * len(joints)))  # one joint repeated
    wait_until(lambda: node.rejected_commands == 3, what="the bad commands to be dropped and counted")

    assert change_state(client, name, Transition.TRANSITION_DEACTIVATE)
    wait_until(lambda: not simulator._command.enable, timeout=2.0, what="the disabling command")
    assert change_state(client, name, Transition.TRANSITION_CLEANUP)
    assert node.hardware is None and node.loop is None


def test_a_robot_file_of_another_drivers_hardware_is_refused_at_configure(tmp_path, monkeypatch):
    """A planar robot file given to the exoskeleton's driver: configure fails saying which hardware it runs on,
    and the node stays unconfigured (no socket, no drive)."""
    from rclpy.lifecycle import TransitionCallbackReturn

    from atalante_driver.node import AtalanteDriverNode

    monkeypatch.setenv("HZD_CACHE_DIR", str(tmp_path / "hzd_cache"))
    robot_file = robot_file_of("walker", tmp_path / "robot")
    context = rclpy.context.Context()
    rclpy.init(context=context)
    # a namespace of its own: a later test's client must not take this node's services for its node's
    node = AtalanteDriverNode(context=context, namespace="/refusing_driver",
                              parameter_overrides=[Parameter("robot_file", value=str(robot_file))])
    try:
        assert node.on_configure(None) == TransitionCallbackReturn.FAILURE
        assert "runs on amber_udp hardware, this node drives atalante_udp" in node.last_transition_error, (
            node.last_transition_error)
        assert node.hardware is None and node.loop is None
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
        forget_robot(robot_file)
