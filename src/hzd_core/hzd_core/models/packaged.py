"""The robots this package ships, as registry descriptors (``setup.py``: the ``hzd_robots`` entry points).

Only names and references here: the registry reads this module without importing any robot's model,
NLP or simulator (:mod:`hzd_core.robots`).
"""

from __future__ import annotations

from hzd_core.models import MODELS_DIR
from hzd_core.robots import FLAT_FOOT_3D, PLANAR_POINT_FOOT, Robot

PLANAR_ENGINES = {"mujoco": "hzd_core.evaluation.engines:MujocoEngine",
                  "hybrid": "hzd_core.evaluation.engines:HybridEngine"}


def planar_biped(name: str, label: str, model_file=None, **options) -> Robot:
    """A five-link planar point-foot biped built from ``model_file`` (default ``models/NAME.yaml``) by
    :mod:`hzd_core.planar.model`. Its hardware and driver protocol are AMBER-3M's motor boards (amber_driver)
    unless ``options`` (other :class:`Robot` fields) say otherwise."""
    model_file = MODELS_DIR / f"{name}.yaml" if model_file is None else model_file
    fields = dict(planner="hzd_core.planar.planning", model="hzd_core.planar.model:amber_model",
                  simulation="hzd_core.planar.mujoco:PlanarMujocoSim", engines=PLANAR_ENGINES,
                  description="hzd_core.planar.robot:description", base_link="torso",
                  hardware="amber_udp", protocol="amber3m")
    return Robot(name=name, family=PLANAR_POINT_FOOT, label=label, model_file=model_file, **{**fields, **options})


PLANAR_SPEEDS = "hzd_core.planar.speeds:PlanarSpeeds"

AMBER3M = planar_biped("amber3m", "AMBER-3M", library_build="python -m hzd_core.planar.library build",
                       speed_library=PLANAR_SPEEDS, gap_study="hzd_core.amber3m.robot:GAP_STUDY",
                       synthetic_run="hzd_core.amber3m.robot:SYNTHETIC_RUN", demo="hzd_core.amber3m.robot:DEMO")
RABBIT = planar_biped("rabbit", "RABBIT", speed_library=PLANAR_SPEEDS)
ATALANTE = Robot(
    name="atalante", family=FLAT_FOOT_3D, label="Atalante", model_file=MODELS_DIR / "atalante.yaml",
    planner="hzd_core.atalante.planning", model="hzd_core.atalante.robot:model",
    simulation="hzd_core.flat_foot.mujoco:FlatFootMujocoSim",
    engines={"mujoco": "hzd_core.evaluation.engines:AtalanteEngine"},
    description="hzd_core.atalante.robot:description", base_link="pelvis",
    hardware="atalante_udp", protocol="atalante",
    controller="hzd_core.atalante.robot:controller_settings",
    evaluation_controller="hzd_core.atalante.robot:evaluation_defaults",
    gap_study="hzd_core.atalante.robot:GAP_STUDY", wearers=True,
    library_build="python -m hzd_core.atalante.library build",
    library_formats=("hzd-atalante-gait-library 1",),
    speed_library="hzd_core.atalante.speeds:ExoskeletonSpeeds",
    synthetic_run="hzd_core.atalante.robot:SYNTHETIC_RUN", demo="hzd_core.atalante.robot:DEMO",
)
