"""The hardware a controller drives, by name, and the controller settings that depend on the robot.

Hardware is found through the ``hzd_hardware`` entry-point group (``hzd_core.hardware.create_hardware``):
each driver package registers its own, and what the controller must know of the robot (torque limits,
foot order, robot_description) comes from its descriptor (``hzd_core.robots``), so a new robot needs no
change here: a packaged one is installed, a robot file's is registered by :func:`load_robot`. Used by the
control process (``loop_process``), tests and benchmarks; ROS-free.
"""

from __future__ import annotations

from hzd_core import robots
from hzd_core.gait import Gait
from hzd_core.hardware import HardwareSettings, create_hardware
from hzd_core.models.robot_file_common import LoadedRobot, RobotFileError, check_planned_on
from hzd_core.models.robot_files import controller_defaults, load_robot_file


def hardware_for(kind: str, gait: Gait) -> str:
    """The hardware plugin to drive ``gait``'s robot with: ``kind``, or when it is empty the robot's own (its
    registry descriptor's), so that no driver package is the controller's default. ValueError when the robot
    has none (a simulation-only robot) and none was given."""
    if kind:
        return kind
    own = robots.robot(gait.robot).hardware
    if not own:
        raise ValueError(f"robot {gait.robot!r} has no hardware plugin of its own (a simulation-only robot); give "
                         "hardware:= one of the installed plugins, or walk its gaits with hzd-evaluate")
    return own


def make_hardware(kind: str, gait: Gait, *, board_host: str, board_port: int, local_port: int,
                  state_timeout: float | None = None, model_file: str | None = None):
    """The robot to drive: the hardware registered as ``kind`` (entry-point group ``hzd_hardware``; empty: the
    gait's robot's own, :func:`hardware_for`).
    ``state_timeout``: the driver's stale-state limit (give the controller's own, so that driver and
    controller agree on when a state is too old to drive from); ``model_file``: the controller's robot
    model (AMBER's transmission and limits), default the gait's. ValueError naming the hardware and the
    gait's robot when the plugin cannot read that robot's model (a gait for another robot)."""
    kind = hardware_for(kind, gait)
    settings = HardwareSettings(peer_host=board_host, peer_port=board_port, local_port=local_port,
                                state_timeout=state_timeout, model_file=model_file, gait=gait)
    try:
        return create_hardware(kind, settings)
    except (KeyError, TypeError, AttributeError, IndexError) as error:
        raise ValueError(f"hardware {kind!r} cannot drive the gait's robot {gait.robot!r} (model "
                         f"{model_file or gait.model_file}): {type(error).__name__} {error}; choose the "
                         f"hardware of {gait.robot!r} or a gait planned for the robot {kind!r} drives") from None


def robot_settings(gait: Gait) -> dict:
    """Controller settings that depend on the robot rather than on the user's parameters: what the gait's
    robot descriptor imposes (the exoskeleton's per-joint torque limits and sole order; nothing for a robot
    whose model file has one torque limit and its feet in the default order)."""
    return robots.robot(gait.robot).controller_settings(gait)


def check_names(hardware, gait: Gait) -> None:
    """The hardware must speak the gait's coordinates and joints, in the same order."""
    if list(hardware.coordinate_names) != list(gait.coordinates) or list(hardware.joint_names) != list(gait.actuated):
        raise ValueError(
            f"hardware coordinates {hardware.coordinate_names} / joints {hardware.joint_names} do not match the "
            f"gait's {gait.coordinates} / {gait.actuated}"
        )


def robot_description(gait: Gait, model_file: str | None = None) -> tuple[str, str]:
    """(URDF with visual geometry, floating-base link) of the robot a gait walks, with its wearer if any."""
    return robots.robot(gait.robot).robot_description(gait, model_file)


ROBOT_FILE_SETTINGS = ("kp", "kd", "blend_fraction")    # a robot file's ``controller`` keys: the node's defaults


def robot_file_defaults(robot_file: str) -> dict:
    """The controller parameters' defaults a robot file gives (its ``controller`` section); nothing for a packaged
    robot, or for a file that cannot be read (configure loads it, and says what is wrong)."""
    if not robot_file:
        return {}
    try:
        return {key: value for key, value in controller_defaults(robot_file).items() if key in ROBOT_FILE_SETTINGS}
    except (RobotFileError, OSError):
        return {}


def load_robot(robot_file: str, robot_model: str) -> LoadedRobot | None:
    """The robot that the ``robot_file`` parameter describes, loaded and registered for this process (before its
    gait is read, so that the gait's robot is known); None for a packaged robot (no robot file)."""
    if not robot_file:
        return None
    if robot_model:
        raise ValueError(f"robot_file {robot_file} and robot_model {robot_model}: give one (a robot file's model is "
                         "the parameter file derived from it)")
    return load_robot_file(robot_file)


def controller_model_file(loaded: LoadedRobot | None, gait: Gait, robot_model: str) -> str | None:
    """The model file the controller drives ``gait`` with: the robot file's derived parameter file (the gait
    must have been planned on that robot file and URDF as they read now), else ``robot_model``, else None (the
    packaged model of the gait's robot)."""
    if loaded is None:
        return robot_model or None
    check_planned_on(loaded.source, gait)
    return str(loaded.robot.model_file)
