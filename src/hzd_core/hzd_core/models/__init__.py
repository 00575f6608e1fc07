"""Robot descriptions (YAML parameter files) and the model builders generated from them.

``MODEL_FILES`` is the registry of the robots this stack knows, by the name gait files carry in
``robot.name``; ``model_digest`` names a model by its content (SHA-256 of the file), so that a gait
planned on one model is never executed with the limits of another.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

MODELS_DIR = Path(__file__).resolve().parent
MODEL_FILES = {"amber3m": MODELS_DIR / "amber3m.yaml", "atalante": MODELS_DIR / "atalante.yaml",
               "rabbit": MODELS_DIR / "rabbit.yaml"}


def model_file_for(robot: str) -> Path:
    """The packaged parameter file of ``robot``; a clear error for a robot this stack does not know."""
    try:
        return MODEL_FILES[robot]
    except KeyError:
        raise ValueError(f"unknown robot {robot!r}; known robots: {sorted(MODEL_FILES)}") from None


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
    """Whether ``robot`` is a registered planar point-foot five-link biped (its parameter file has the planar
    coordinates and a thigh and a shin): the robots :mod:`hzd_core.models.amber` builds."""
    if robot not in MODEL_FILES:
        return False
    import yaml

    params = yaml.safe_load(MODEL_FILES[robot].read_text())
    return (params.get("coordinates", [])[:3] == ["x", "z", "pitch"] and "thigh" in params and "shin" in params)
