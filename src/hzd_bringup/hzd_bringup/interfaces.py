"""The ROS interfaces of every node of the stack, as data: topics, services, actions, parameter tables.

The nodes create their publishers, subscriptions, services and actions in their own code; this table
says what they are for, in one place, so that ``docs/ros-interfaces.md`` can be generated from it
(``python -m hzd_bringup.interfaces_doc``). ``tests/test_docs.py`` checks each row against the names the
node's source files create, so a topic added to a node without a row here (or a row without a topic)
fails the tests. Parameters are not copied here: each node's own table is read
(``NodeInterfaces.parameters``), so a range or default changed in the node is changed in the document.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from dataclasses import dataclass, field

from hzd_ros.driver_node import driver_parameters
from hzd_ros.parameters import ParameterSpec

from amber_driver.node import AmberDriverNode
from atalante_driver.node import AtalanteDriverNode
from hzd_controller.parameters import PARAMETERS as CONTROLLER_PARAMETERS

PLANNER_PARAMETER_MODULE = "hzd_planner.parameters"     # the planner's table, once it has one


@dataclass(frozen=True)
class Endpoint:
    kind: str              # "publishes", "subscribes", "service", "action"
    name: str              # as the node creates it (relative names compose with namespaces)
    type: str
    description: str


@dataclass(frozen=True)
class NodeInterfaces:
    executable: str        # ros2_ws/install/<package>/lib/<package>/<executable>
    package: str
    node_name: str
    lifecycle: bool
    summary: str
    sources: tuple[str, ...]          # the modules whose code creates the endpoints below
    endpoints: tuple[Endpoint, ...]
    parameters: Callable[[], tuple[ParameterSpec, ...] | None]   # the node's own table (None: it has none)
    # defaults that depend on the machine (a home folder, an environment variable), as the document states them
    machine_defaults: dict[str, str] = field(default_factory=dict)


def pub(name, type_, description):
    return Endpoint("publishes", name, type_, description)


def sub(name, type_, description):
    return Endpoint("subscribes", name, type_, description)


ROBOT_VIEW = (
    pub("robot_description", "std_msgs/msg/String", "the robot's URDF with visual geometry; transient local"),
    pub("/tf", "tf2_msgs/msg/TFMessage", "`odom` -> `base_link` (REP 105) and every link below it by forward "
        "kinematics of the measured state; frames named with `frame_prefix`"),
    pub("/tf_static", "tf2_msgs/msg/TFMessage", "fixed frames (feet, soles), `base_link` -> the URDF's base link; "
        "transient local"),
    pub("odom", "nav_msgs/msg/Odometry", "the floating base, frames `odom` -> `base_link`"),
)

DIAGNOSTICS = pub("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray",
                  "status named by the node, hardware id `<plugin>@<host>:<port>`")


def driver_endpoints(peer: str) -> tuple[Endpoint, ...]:
    return (
        pub("joint_states", "sensor_msgs/msg/JointState", "actuated joints; effort = the torque last commanded"),
        pub("~/floating_base", "std_msgs/msg/Float64MultiArray",
            "the unactuated coordinates and their rates, named in the layout label"),
        pub("~/contact", "std_msgs/msg/UInt8", "contact bits"),
        DIAGNOSTICS,
        sub("~/joint_commands", "sensor_msgs/msg/JointState",
            f"effort by joint name, sent to the {peer}; a command older than `command_timeout` becomes zero "
            "torque; a malformed one is dropped and counted"),
    )


def driver_table(node_class) -> tuple[ParameterSpec, ...]:
    """The table a driver node declares, built as its ``__init__`` builds it."""
    return driver_parameters(hardware=node_class.hardware_name, peer=node_class.peer,
                             port=node_class.default_port, state_timeout=node_class.default_state_timeout)


def planner_table() -> tuple[ParameterSpec, ...] | None:
    """The planner's table, or None while the planner declares its parameters without one."""
    if importlib.util.find_spec(PLANNER_PARAMETER_MODULE) is None:
        return None
    return tuple(importlib.import_module(PLANNER_PARAMETER_MODULE).PARAMETERS)


NODES = (
    NodeInterfaces(
        executable="planner_node", package="hzd_planner", node_name="hzd_planner", lifecycle=False,
        summary="plans robust HZD gaits on request; solves in worker processes, caches solved gaits on disk",
        sources=("hzd_planner.node", "hzd_planner.action_server"),
        endpoints=(
            Endpoint("action", "plan_gait", "hzd_interfaces/action/PlanGait",
                     "a gait as a goal: feedback (queued, starting, solving with IPOPT's progress), cancel stops "
                     "the solver process"),
            Endpoint("service", "plan_gait", "hzd_interfaces/srv/PlanGait",
                     "the same solve in one call (cache lookups, one-call clients)"),
            pub("~/progress", "hzd_interfaces/msg/PlanProgress", "IPOPT's progress per iteration"),
            pub("~/gait", "hzd_interfaces/msg/Gait", "the last gait served; transient local"),
        ),
        parameters=planner_table,
        machine_defaults={"cache_dir": "$HZD_CACHE_DIR/gaits, else ~/.cache/hzd/gaits"},
    ),
    NodeInterfaces(
        executable="controller_node", package="hzd_controller", node_name="controller", lifecycle=True,
        summary="the 1 kHz HZD controller; the loop runs in a control process of its own, the node steers it "
                "and publishes what it writes",
        sources=("hzd_controller.node", "hzd_ros.robot_view"),
        endpoints=(
            pub("controller/state", "sensor_msgs/msg/JointState",
                "every tick: measured q, dq of all coordinates; best effort, keep last 100"),
            pub("controller/command", "sensor_msgs/msg/JointState",
                "every tick: commanded position, velocity, effort = the torque written; best effort"),
            pub("controller/step_count", "std_msgs/msg/UInt32", "at every footstrike; transient local"),
            pub("joint_states", "sensor_msgs/msg/JointState",
                "actuated joints at the tf rate: measured position, velocity, effort = the torque written"),
            DIAGNOSTICS,
            *ROBOT_VIEW,
            sub("controller/gait_file", "std_msgs/msg/String", "a gait file to switch to at the next footstrike"),
            sub("controller/gait", "hzd_interfaces/msg/Gait", "a gait message to switch to, likewise"),
            sub("cmd_vel", "geometry_msgs/msg/Twist",
                "linear.x: forward speed (m/s) to walk from the next footstrike, the speed library's gait for it "
                "(interpolated, rate-limited per step, clamped to the library's range; other components ignored, "
                "non-finite refused, both counted)"),
            sub("cmd_step_length", "std_msgs/msg/Float64",
                "a step length (m) to walk: the speed of the speed library's gait with that step, then as cmd_vel"),
            Endpoint("service", "controller/reset", "std_srvs/srv/Trigger",
                     "leave the damping mode, restart from the measured pose"),
        ),
        parameters=lambda: CONTROLLER_PARAMETERS,
    ),
    NodeInterfaces(
        executable="amber_driver_node", package="amber_driver", node_name=AmberDriverNode.node_name,
        lifecycle=True, summary="AMBER-3M's motor boards without the controller: bring-up and monitoring",
        sources=("hzd_ros.driver_node",), endpoints=driver_endpoints(AmberDriverNode.peer),
        parameters=lambda: driver_table(AmberDriverNode),
    ),
    NodeInterfaces(
        executable="atalante_driver_node", package="atalante_driver", node_name=AtalanteDriverNode.node_name,
        lifecycle=True, summary="the exoskeleton's motor-driver bridge without the controller: bring-up and monitoring",
        sources=("hzd_ros.driver_node",), endpoints=driver_endpoints(AtalanteDriverNode.peer),
        parameters=lambda: driver_table(AtalanteDriverNode),
    ),
)
