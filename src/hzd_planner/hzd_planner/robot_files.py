"""Robot description files that plan requests name. Such a path on the planner's machine is a client's choice, so
anything may be there; the node (validating the request), the solver process (registering the robot before its
solve) and request_gait (writing the gait answered) load it through :func:`load_requested` (hzd-plan, whose
user names the file, through :func:`load_regular_file`), which turns whatever is there into a one-line
RobotFileError: never a read that blocks (a FIFO) or never ends (/dev/zero), nor an exception a request's
callback does not expect (pathlib's RuntimeError for a symlink loop, YAML nested past Python's recursion limit).
No rclpy here: the solver processes import it."""

from __future__ import annotations

import os
import stat

from hzd_core import robots
from hzd_core.models import model_digest
from hzd_core.models.robot_file_common import LoadedRobot, RobotFileError
from hzd_core.models.robot_files import load_robot_file

MODEL_DIGEST = "model_sha256"
"""The field of a checked request that holds the SHA-256 of the model of a robot file's robot (its cache key's)."""
NOT_PLAN_REQUEST_ARGUMENTS = ("robot_file", MODEL_DIGEST)
"""Fields of a checked request that are not PlanRequest's: the solver process uses them before the solve."""


def load_requested(path: str) -> LoadedRobot:
    """:func:`load_robot_file` of a request's ``robot_file`` (an absolute path to a regular file), its robot
    named as a request can name it; RobotFileError, in one line naming the file, when it cannot be."""
    loaded = load_regular_file(path)
    check_request_name(loaded)
    return loaded


def load_regular_file(path: str) -> LoadedRobot:
    """:func:`load_robot_file` of ``path`` (absolute) once it is known to name a regular file; RobotFileError, in
    one line naming the file, for whatever else is there."""
    check_regular_file(path)
    try:
        return load_robot_file(path)
    except (OSError, RuntimeError) as error:          # replaced since the check; RecursionError: nested too deep
        raise RobotFileError(f"{path}: cannot read the robot file: {error}") from None


def check_regular_file(path: str) -> None:
    """RobotFileError unless ``path`` is absolute and names (through any symlinks) a regular file."""
    if not os.path.isabs(path):
        raise RobotFileError(f"robot_file {path!r} is not an absolute path (the planner reads it on its own "
                             "machine, whatever its working directory)")
    try:
        mode = os.stat(path).st_mode
    except OSError as error:                          # missing, a folder not to be read, a symlink loop (ELOOP)
        raise RobotFileError(f"{path}: cannot read the robot file: {error.strerror or error}") from None
    if not stat.S_ISREG(mode):
        raise RobotFileError(f"{path}: not a regular file (a robot file is a YAML file of a few kB)")


def check_request_name(loaded: LoadedRobot) -> None:
    """A request names its robot in lowercase (:func:`hzd_planner.plan_requests.request_fields`): RobotFileError
    for a robot file whose robot no request could name."""
    name = loaded.robot.name
    if name != name.lower():
        raise RobotFileError(f"{loaded.source.path}: name: {name!r}: plan requests name robots in lowercase; "
                             f"name it {name.lower()!r}")


def plan_request_arguments(fields: dict) -> dict:
    """PlanRequest keyword arguments of a checked request's ``fields`` (its robot file, if any, loaded)."""
    return {key: value for key, value in fields.items() if key not in NOT_PLAN_REQUEST_ARGUMENTS}


def check_model_unchanged(fields: dict) -> None:
    """RobotFileError unless this process plans the request's robot on the model the node checked (and keyed the
    cache by): the robot file, read again here, may have been edited since."""
    checked = fields.get(MODEL_DIGEST)
    if checked and model_digest(robots.robot(fields["robot"]).model_file) != checked:
        raise RobotFileError(f"{fields.get('robot_file') or fields['robot']}: robot {fields['robot']!r} changed "
                             "since the planner checked the request (robot file or URDF edited): send it again")
