"""Robot description files of any family, by the family each names (the format: docs/robots.md).

    from hzd_core.models.robot_files import load_robot_file
    loaded = load_robot_file("mybot.robot.yaml")    # checked, derived, measured, registered as its ``name``
    plan_gait(PlanRequest(robot=loaded.robot.name))

Each family reads its own files (:mod:`hzd_core.planar.robot_file`, :mod:`hzd_core.flat_foot.robot_file`): it
validates the file, derives the model's parameter file from the URDF, checks that model against Pinocchio on
the URDF and registers the robot for this process (:func:`hzd_core.robots.register`).
"""

from __future__ import annotations

from hzd_core.flat_foot import robot_file as flat_foot_file
from hzd_core.models.robot_file_common import (
    Keys,
    LoadedRobot,
    RobotFileError,
    controller_gains,
    read_yaml,
    resolved_path,
)
from hzd_core.planar import robot_file as planar_file

# family key of a robot file -> its family's loader(path, directory) -> LoadedRobot
LOADERS = {planar_file.FAMILY: planar_file.load, flat_foot_file.FAMILY: flat_foot_file.load,
           flat_foot_file.POINT_FAMILY: flat_foot_file.load}


def load_robot_file(path, directory=None) -> LoadedRobot:
    """Read the robot file at ``path`` with its family's reader, write its parameter file (``directory``, default
    :func:`~hzd_core.models.robot_file_common.model_dir`), check the model against Pinocchio on its URDF, and
    register the robot under its name for this process."""
    resolved = resolved_path(path)
    family = read_yaml(resolved)[0].get("family", planar_file.FAMILY)     # a missing key: the planar reader says so
    if not isinstance(family, str) or family not in LOADERS:
        raise RobotFileError(f"{resolved}: family: {family!r} is not a family robot files describe (one of "
                             f"{', '.join(LOADERS)})")
    return LOADERS[family](resolved, directory)


def controller_defaults(path) -> dict:
    """The robot file's ``controller`` settings (``kp``, ``kd``, ``blend_fraction``, each optional), checked, without
    loading its URDF: what a controller node takes as its defaults. RobotFileError names a bad one."""
    resolved = resolved_path(path)
    data = read_yaml(resolved)[0]
    return controller_gains(Keys(resolved), data.get("controller") or {})


def load_robot_files(paths, directory=None) -> list[LoadedRobot]:
    """:func:`load_robot_file` of each path (empty entries skipped: a ROS list parameter's default is [""])."""
    return [load_robot_file(path, directory) for path in paths if path]
