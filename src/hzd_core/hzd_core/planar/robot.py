"""What the registry's planar point-foot bipeds need beyond their parameter file (:mod:`.packaged`)."""

from __future__ import annotations

from hzd_core.planar.model import amber_urdf, load_parameters


def description(gait, model_file=None) -> str:
    """The URDF with visual geometry of the planar biped ``gait`` walks (the controller's model file, else the
    gait's)."""
    return amber_urdf(load_parameters(model_file or gait.model_file))
