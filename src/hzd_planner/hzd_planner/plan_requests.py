"""What the planner's service and action share with their clients: a request's fields, its cache key, its
validation, the answer an invalid one gets, and the QoS of the request channels. No node here, so that the
node, the action server and the clients all import it (and not each other)."""

from __future__ import annotations

from rclpy.qos import QoSProfile, ReliabilityPolicy

from hzd_core import robots
from hzd_core.gait import Gait
from hzd_core.human import HumanSubject
from hzd_core.models import model_digest
from hzd_core.planning import PlanRequest, default_num_nodes
from hzd_planner.cache import request_key
from hzd_planner.robot_files import MODEL_DIGEST, load_requested, plan_request_arguments

# Reliable like the default service QoS, but a deep queue: a burst of requests (or goals, cancels and
# result requests) is taken and answered, not dropped by a keep-last-10 history on either side.
SERVICE_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

INVALID_REQUEST = "invalid request"
"""How the answer to a request that fails validation begins (request_gait exits 2 on it)."""

PLANNER_BUSY = "planner busy"
"""How the answer to a request beyond ``max_queued_solves`` begins (request_gait exits 2 on it)."""


def request_fields(request) -> dict:
    """PlanRequest keyword arguments from a service request or an action goal (0 means 'free' for targets)."""

    def optional(value: float):
        return None if value == 0.0 else float(value)

    subject_values = (
        request.subject_height,
        request.subject_mass,
        request.subject_thigh_length,
        request.subject_shank_length,
    )
    subject = None
    if any(value != 0.0 for value in subject_values):
        subject = {
            "height": request.subject_height,
            "mass": request.subject_mass,
            "thigh_length": optional(request.subject_thigh_length),
            "shank_length": optional(request.subject_shank_length),
        }
    return {
        "robot": request.robot.strip().lower(),
        "robot_file": request.robot_file.strip(),
        "w1": float(request.w1),
        "w2": float(request.w2),
        "speed": optional(request.speed),
        "step_length": optional(request.step_length),
        "step_duration": optional(request.step_duration),
        "num_nodes": int(request.num_nodes) or None,
        "time_limit": float(request.time_limit),
        "subject": subject,
    }


def checked_request(request) -> tuple[dict, str]:
    """(fields, why the request cannot be planned or "") of a service request or an action goal. A request that
    names a robot file loads it first (and registers its robot in this process), so that its robot's name
    is the request's robot."""
    fields = request_fields(request)
    try:
        refusal = robot_file_refusal(fields) or invalid_reason(fields)
        if not refusal:
            record_model_digest(fields)
    except OSError as error:          # a loaded robot's parameter file removed from $HZD_CACHE_DIR since
        refusal = (f"{INVALID_REQUEST}: robot {fields['robot']!r}: cannot read its parameter file: "
                   f"{error.strerror or error} (name its robot_file in the request: it is derived again)")
    return fields, refusal


# robot name -> the robot file a request registered it from (the first: another file of that name is refused),
# so that a later request naming the robot alone takes that file to a solver process that never read it
_request_robot_files: dict[str, str] = {}


def robot_file_refusal(fields: dict) -> str:
    """Load the request's robot file, if it names one, and name its robot in ``fields``; why not, or "". A
    request that names only a robot an earlier request's robot file registered is given that file."""
    path = fields.get("robot_file") or ""
    if not path:
        fields["robot_file"] = _request_robot_files.get(fields["robot"], "")
        return ""
    try:
        loaded = load_requested(path)
    except ValueError as error:                       # RobotFileError is a ValueError naming the file and key
        return f"{INVALID_REQUEST}: {error}"
    name = loaded.robot.name
    if fields["robot"] and fields["robot"] != name:
        return (f"{INVALID_REQUEST}: robot {fields['robot']!r} and robot_file {path} (robot {name!r}) disagree; "
                f"leave robot empty or name the file's robot")
    fields["robot"] = name
    _request_robot_files.setdefault(name, path)       # one step under the GIL: executor threads call this at once
    return ""


def record_model_digest(fields: dict) -> None:
    """For a robot from a robot file, record in a valid request's ``fields`` the hash of the model it is planned
    on, read once here: its cache key, and what the solver process checks it plans on
    (:func:`hzd_planner.worker.solve_request`). OSError when that model's parameter file cannot be read."""
    if not robots.is_installed(fields["robot"]):
        fields[MODEL_DIGEST] = model_digest(robots.robot(fields["robot"]).model_file)


def gait_request_fields(gait: Gait) -> dict:
    """The request a ready-made gait file answers (for preloading)."""
    targets = gait.targets or {}
    return {
        "robot": gait.robot,
        "w1": float(gait.weights.get("w1", 0.0)),
        "w2": float(gait.weights.get("w2", 0.0)),
        "speed": targets.get("speed"),
        "step_length": targets.get("step_length"),
        "step_duration": targets.get("step_duration"),
        "num_nodes": targets.get("num_nodes") or gait.metrics.get("num_nodes") or len(gait.trajectory.get("t", [])),
        "subject": targets.get("subject"),
        # a robot file's robot: the model the gait was planned on, which need not be the one its file derives now
        **({} if robots.is_installed(gait.robot) else {MODEL_DIGEST: gait.planned_model_digest()}),
    }


def cache_key_of(fields: dict) -> str:
    return request_key(normalised_request(fields))


def normalised_request(fields: dict) -> dict:
    """What determines the gait, in one form for service requests and preloaded gait files alike: no time
    limit (a gait solved with more time is the same gait), the default node count filled in, a
    wearer's segment lengths filled in from the height as the planner does (Winter's proportions)."""
    # a robot file's robot keeps its model's hash (checked_request, gait_request_fields): its parameter file
    # records the robot file's and URDF's hashes, so an edited robot file or URDF is another key
    normal = {key: value for key, value in fields.items() if key not in ("time_limit", "robot_file")}
    normal["num_nodes"] = int(normal.get("num_nodes") or default_num_nodes(normal.get("robot", "")))
    subject = normal.get("subject")
    if isinstance(subject, dict):
        try:
            human = HumanSubject.from_mapping(subject)
        except ValueError:
            return normal                       # invalid: validation refuses the request anyway
        normal["subject"] = human.as_mapping()
    return normal


def invalid_reason(fields: dict) -> str:
    """Why the request cannot be planned (the answer's message), or "" when it is valid."""
    try:
        PlanRequest(**plan_request_arguments(fields)).validate()
    except ValueError as error:
        return f"{INVALID_REQUEST}: {error}"
    return ""
