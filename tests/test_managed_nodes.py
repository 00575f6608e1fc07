"""The three managed nodes as a user meets them: separate processes, driven from this one over ROS.

controller_node, amber_driver_node and atalante_driver_node each walk the lifecycle through their
``get_state`` / ``change_state`` services (configure -> activate -> deactivate -> cleanup); every
declared parameter has a description; a read-only parameter and an out-of-range gain are refused with a
reason; the executables are unique on PATH.
"""

from __future__ import annotations

import os
import shutil
import time

import pytest
from support import REPO, python_module, ros_environment

rclpy = pytest.importorskip("rclpy")
from lifecycle_msgs.msg import State, Transition  # noqa: E402
from lifecycle_msgs.srv import ChangeState, GetState  # noqa: E402
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue  # noqa: E402
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters  # noqa: E402

from hzd_core.udp import free_udp_port  # noqa: E402

GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


@pytest.fixture
def client(graph):
    return graph


def call(client, service_type, name: str, request, timeout: float = 30.0):
    node, executor = client
    service = node.create_client(service_type, name)
    deadline = time.monotonic() + timeout
    while not service.service_is_ready() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    assert service.service_is_ready(), f"{name} never appeared"
    future = service.call_async(request)
    while not future.done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    assert future.done(), f"{name} did not answer"
    node.destroy_client(service)
    return future.result()


def double(value) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))


NODES = {
    "/controller": python_module("hzd_controller.node", "--ros-args", "-p", f"gait_file:={GAIT}",
                                 "-p", "hardware:=steady", "-p", "autostart:=false", "-p", "kp:=1000"),
    "/amber_driver": python_module("amber_driver.node", "--ros-args", "-p", f"local_port:={free_udp_port()}"),
    "/atalante_driver": python_module("atalante_driver.node", "--ros-args", "-p", f"local_port:={free_udp_port()}"),
}


def test_three_managed_nodes_walk_their_lifecycle_over_ros(processes, client):
    started = {name: processes.start(name.strip("/"), argv) for name, argv in NODES.items()}
    for name in NODES:
        def state(name=name) -> int:
            return call(client, GetState, f"{name}/get_state", GetState.Request()).current_state.id

        assert state() == State.PRIMARY_STATE_UNCONFIGURED, name
        for transition, expected in ((Transition.TRANSITION_CONFIGURE, State.PRIMARY_STATE_INACTIVE),
                                     (Transition.TRANSITION_ACTIVATE, State.PRIMARY_STATE_ACTIVE),
                                     (Transition.TRANSITION_DEACTIVATE, State.PRIMARY_STATE_INACTIVE),
                                     (Transition.TRANSITION_CLEANUP, State.PRIMARY_STATE_UNCONFIGURED)):
            request = ChangeState.Request(transition=Transition(id=transition))
            assert call(client, ChangeState, f"{name}/change_state", request, timeout=60).success, (name, transition)
            assert state() == expected, (name, transition)

        listed = call(client, ListParameters, f"{name}/list_parameters", ListParameters.Request()).result.names
        own = [parameter for parameter in listed if parameter not in ("use_sim_time",)
               and not parameter.startswith("qos_overrides")]
        described = call(client, DescribeParameters, f"{name}/describe_parameters",
                         DescribeParameters.Request(names=own)).descriptors
        undocumented = [d.name for d in described if not d.description]
        assert own and not undocumented, f"{name}: no description for {undocumented}"

        read_only = Parameter(name="local_port" if "driver" in name else "period",
                              value=ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=1)
                              if "driver" in name else double(0.002))
        result = call(client, SetParameters, f"{name}/set_parameters", SetParameters.Request(parameters=[read_only]))
        assert not result.results[0].successful and result.results[0].reason, name
    result = call(client, SetParameters, "/controller/set_parameters",
                  SetParameters.Request(parameters=[Parameter(name="kp", value=double(-5))]))
    assert not result.results[0].successful and "kp" in result.results[0].reason
    for name, process in started.items():
        assert process.running, f"{name} exited: {process.log()}"


def test_each_node_has_its_own_executable_on_path():
    environment = ros_environment()
    found = {name: shutil.which(name, path=environment["PATH"])
             for name in ("controller_node", "amber_driver_node", "atalante_driver_node")}
    assert all(found.values()), found
    assert len({os.path.dirname(path) for path in found.values()}) == 3       # one per package: nothing shadows


def test_an_integer_gain_is_stored_as_a_double_and_use_sim_time_changes_at_runtime(processes, client):
    process = processes.start("controller", NODES["/controller"])
    integer = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=300)
    result = call(client, SetParameters, "/controller/set_parameters",
                  SetParameters.Request(parameters=[Parameter(name="kp", value=integer)]))
    assert result.results[0].successful, result.results[0].reason
    stored = call(client, GetParameters, "/controller/get_parameters", GetParameters.Request(names=["kp"])).values[0]
    assert stored.type == ParameterType.PARAMETER_DOUBLE and stored.double_value == 300.0, stored
    sim_time = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=True)
    result = call(client, SetParameters, "/controller/set_parameters",
                  SetParameters.Request(parameters=[Parameter(name="use_sim_time", value=sim_time)]))
    assert result.results[0].successful, result.results[0].reason
    assert process.running, process.log()[-3000:]
