"""The packaged robots' descriptions (YAML parameter files, URDFs, gait libraries) and what every robot file shares.

The model builders are in the families' folders (:mod:`hzd_core.planar`, :mod:`hzd_core.flat_foot`).

``MODEL_FILES`` is every known robot's parameter file, by the name gait files carry in ``robot.name``
(a view of the robot registry, :mod:`hzd_core.robots`); ``model_digest`` names a model by its content
(SHA-256 of the file), so that a gait planned on one model is never executed with the limits of another.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from hzd_core import robots

MODELS_DIR = Path(__file__).resolve().parent
MODEL_FILES = robots.RobotTable(lambda descriptor: descriptor.model_file)


def model_file_for(robot: str) -> Path:
    """The packaged parameter file of ``robot``; a clear error for a robot this stack does not know."""
    return robots.robot(robot).model_file


def local_model_file(robot: str, named: str) -> str:
    """The model file a gait names if it is here, else this installation's model of the robot (a gait
    copied to another folder or machine); model_sha256 tells whether it is the model it was planned on."""
    if named and Path(named).is_file():
        return str(named)
    return str(MODEL_FILES.get(robot, named))


def model_digest(path) -> str:
    """SHA-256 of a model file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def is_planar_biped(robot: str) -> bool:
    """Whether ``robot`` is a registered planar point-foot biped (its descriptor's family)."""
    return robots.is_known(robot) and robots.robot(robot).planar
