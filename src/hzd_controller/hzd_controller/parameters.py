"""controller_node's parameters: one table with a description, a range or choices, and whether it can change.

The node declares each through ``hzd_ros.parameters`` (a ``ParameterDescriptor`` per row: ``ros2 param
describe`` shows it; an integer literal is accepted where a number is meant, ``-p kp:=1000``; a bad value is
refused with a message that names the parameter and the allowed range). Only the gains (``kp``, ``kd``,
``kd_damping``) change at runtime (validated, then applied to the running loop); every other parameter
is read-only: changing it means restarting the node.
"""

from __future__ import annotations

from hzd_ros.parameters import ParameterSpec

from hzd_core.control import DEFAULT_KD, DEFAULT_KD_DAMPING, DEFAULT_KP
from hzd_core.gait_blend import DEFAULT_MAX_CHANGE, DEFAULT_MAX_CORRECTION
from hzd_core.hardware import hardware_names

PARAMETERS = (
    ParameterSpec("gait_file", "", "gait YAML file to walk (required); hzd-plan or request_gait writes one"),
    ParameterSpec("robot_model", "", "robot model file this controller drives with (safety ranges, torque "
                  "limits); empty: the packaged model of the gait's robot. Gaits planned on another model "
                  "(content hash) are refused"),
    ParameterSpec("robot_file", "", "robot description file (YAML over a URDF, docs/robots.md) of the robot "
                  "the gait walks: loaded, checked against Pinocchio and registered before the gait is read; its "
                  "derived parameter file is the robot model, its controller section the defaults of kp, kd and "
                  "blend_fraction. Gaits planned before the robot file or its URDF changed are refused. Empty: a "
                  "packaged robot; not with robot_model"),
    ParameterSpec("hardware", "", "hardware interface (entry-point group hzd_hardware); empty: the gait's robot's "
                  "own (its registry descriptor's: amber_udp for the planar bipeds, atalante_udp for the exoskeleton)",
                  choices=("", *hardware_names())),
    ParameterSpec("board_host", "127.0.0.1", "address of the motor board (AMBER) or motor-driver bridge (Atalante)"),
    ParameterSpec("board_port", 25000, "UDP port of the board or bridge", low=1, high=65535),
    ParameterSpec("local_port", 25001, "UDP port the STATE packets come to (0: any free port)", low=0, high=65535),
    ParameterSpec("period", 0.001, "control period, s", low=0.0002, high=0.02),
    ParameterSpec("busy_wait", 1e-4, "s before each deadline that the loop spins instead of sleeping (a sleep "
                  "wakes 20-60 us late here, more on an idle virtual CPU; every microsecond spun at SCHED_FIFO "
                  "is CPU the simulator and the rest of the stack lose)", low=0.0, high=0.001),
    ParameterSpec("state_wait", 5e-4, "s a tick waits for the board's next packet when its newest state is "
                  "more than two periods old (0: never wait)", low=0.0, high=0.002),
    ParameterSpec("phase_lead", 1.5e-4, "s from the arrival of the board's packet to the tick that reads it: "
                  "the loop moves its deadlines to keep it (0: free-running, any phase)", low=0.0, high=0.0005),
    ParameterSpec("kp", DEFAULT_KP, "joint position gain, N m/rad", low=0.0, high=1e5, runtime=True),
    ParameterSpec("kd", DEFAULT_KD, "joint velocity gain, N m s/rad", low=0.0, high=1e4, runtime=True),
    ParameterSpec("kd_damping", DEFAULT_KD_DAMPING, "velocity gain of the safe damping mode, N m s/rad",
                  low=0.0, high=1e4, runtime=True),
    ParameterSpec("feedforward", True, "add the gait's feed-forward torque"),
    ParameterSpec("stale_timeout", 0.005, "a state older than this (s) puts the controller into damping and the "
                  "driver disables the drives", low=0.001, high=0.1),
    ParameterSpec("blend_fraction", 0.25, "fraction of the step over which the post-impact output filter "
                  "blends onto the gait", low=0.01, high=1.0),
    ParameterSpec("filter_reference", "actual", "where the post-impact blend starts in position",
                  choices=("actual", "command")),
    ParameterSpec("initial_stance", "right", "stance foot at start", choices=("right", "left", "auto")),
    ParameterSpec("contact_min_phase", 0.5, "a swing-foot touchdown after this phase is a footstrike",
                  low=0.0, high=1.0),
    ParameterSpec("phase_overshoot", 0.05, "footstrike assumed at tau >= 1 + this, contact or not",
                  low=0.0, high=0.5),
    ParameterSpec("diagnostics_rate", 5.0, "rate of /diagnostics, Hz", low=0.1, high=100.0),
    ParameterSpec("gil_switch_interval", 0.0002, "Python's thread switch interval in the control process, s",
                  low=1e-5, high=0.01),
    ParameterSpec("realtime_priority", 0, "0: normal scheduling; 1-99: SCHED_FIFO for the loop thread "
                  "(needs CAP_SYS_NICE)", low=0, high=99),
    ParameterSpec("autostart", True, "configure and activate at start: starting the controller is the "
                  "operator's request to walk the gait (false: wait for the lifecycle "
                  "transitions, e.g. from a lifecycle manager)"),
    ParameterSpec("tick", "compiled", "compiled: read, control law and write in one C call (hzd_core.native; "
                  "/diagnostics 'tick' says if it fell back to python and why); python: the reference tick",
                  choices=("compiled", "python")),
    ParameterSpec("control_cpu", -1, "CPU to pin the control process to (-1: not pinned)", low=-1, high=1023),
    ParameterSpec("speed_library", "", "gait library over forward speed that cmd_vel commands walk (a file "
                  "of python -m hzd_core.trajopt.speed_library build); empty: the packaged one of the gait's robot "
                  "if it has one, else cmd_vel is disabled (said in the log); off: disabled"),
    ParameterSpec("max_speed_change_per_step", DEFAULT_MAX_CHANGE, "largest change of the walked speed from one "
                  "step to the next, m/s: a larger cmd_vel change is spread over several steps. Speeds are "
                  "clamped to the library's range; zero (standing still is not a gait) walks the slowest gait",
                  low=0.01, high=1.0),
    ParameterSpec("speed_step_carry", -1.0, "fraction of a step's speed error that the next step keeps on a "
                  "fixed gait; the step-to-step speed regulator walks the gait that brings the next step to the "
                  "commanded speed under that model. Negative: the robot's measured figure (AMBER-3M 0.65, the "
                  "exoskeleton 0: it overshoots rather than lags); 0: no regulation (the gait of the commanded "
                  "speed, reached at the zero dynamics' own rate)", low=-1.0, high=0.95),
    ParameterSpec("max_speed_correction", DEFAULT_MAX_CORRECTION, "largest difference, m/s, between the speed "
                  "of the gait the regulator walks and the (rate-limited) commanded speed", low=0.0, high=1.0),
    ParameterSpec("planner_action", "plan_gait", "the planner node's PlanGait action (relative: in this node's "
                  "namespace): for a commanded speed between the speed library's entries the controller walks "
                  "the blend at once and asks this action for the exact gait, which replaces the blend when it "
                  "arrives and passes the checks; empty: blends only"),
    ParameterSpec("frame_prefix", "auto", "prefix of every tf frame and of odometry's frames (as "
                  "robot_state_publisher's); auto: the node's namespace ('r1/' under /r1, none at the root)"),
)

BY_NAME = {spec.name: spec for spec in PARAMETERS}
RUNTIME = frozenset(spec.name for spec in PARAMETERS if spec.runtime)
