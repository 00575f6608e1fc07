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
    :mod:`hzd_core.models.amber`. Its hardware and driver protocol are AMBER-3M's motor boards (amber_driver)
    unless ``options`` (other :class:`Robot` fields) say otherwise."""
    model_file = MODELS_DIR / f"{name}.yaml" if model_file is None else model_file
    fields = dict(planner="hzd_core.trajopt.planar_planning", model="hzd_core.models.amber:amber_model",
                  simulation="hzd_core.sim.planar_mujoco:PlanarMujocoSim", engines=PLANAR_ENGINES,
                  description="hzd_core.models.planar_robot:description", base_link="torso",
                  hardware="amber_udp", protocol="amber3m")
    return Robot(name=name, family=PLANAR_POINT_FOOT, label=label, model_file=model_file, **{**fields, **options})


PLANAR_SPEEDS = "hzd_core.trajopt.speed_library:PlanarSpeeds"

AMBER3M = planar_biped("amber3m", "AMBER-3M", library_build="python -m hzd_core.trajopt.amber_library build",
                       speed_library=PLANAR_SPEEDS, gap_study="hzd_core.models.amber:GAP_STUDY",
                       synthetic_run="hzd_core.models.amber:SYNTHETIC_RUN", demo="hzd_core.models.amber:DEMO")
RABBIT = planar_biped("rabbit", "RABBIT", speed_library=PLANAR_SPEEDS)
ATALANTE = Robot(
    name="atalante", family=FLAT_FOOT_3D, label="Atalante", model_file=MODELS_DIR / "atalante.yaml",
    planner="hzd_core.trajopt.atalante_planning", model="hzd_core.models.atalante_robot:model",
    simulation="hzd_core.sim.flat_foot_mujoco:FlatFootMujocoSim",
    engines={"mujoco": "hzd_core.evaluation.engines:AtalanteEngine"},
    description="hzd_core.models.atalante_robot:description", base_link="pelvis",
    hardware="atalante_udp", protocol="atalante",
    controller="hzd_core.models.atalante_robot:controller_settings",
    evaluation_controller="hzd_core.models.atalante_robot:evaluation_defaults",
    gap_study="hzd_core.evaluation.gap:ATALANTE_STUDY", wearers=True,
    library_build="python -m hzd_core.trajopt.atalante_library build",
    library_formats=("hzd-atalante-gait-library 1",),
    speed_library="hzd_core.trajopt.speed_library:ExoskeletonSpeeds",
    synthetic_run="hzd_core.models.atalante_robot:SYNTHETIC_RUN", demo="hzd_core.models.atalante_robot:DEMO",
)
