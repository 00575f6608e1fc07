"""What the registry's Atalante descriptor needs beyond its parameter file (:mod:`.packaged`): the
exoskeleton with the wearer a gait was planned for, its per-joint torque limits and sole order, and the
joint gains of simulated runs."""

from __future__ import annotations

from hzd_core.human import HumanSubject
from hzd_core.models.atalante import build_model, load_parameters

GAINS = (3000.0, 60.0)     # joint PD for the 75-150 kg exoskeleton + wearer (atalante_driver's tests)
KD_DAMPING = 20.0          # N m s/rad of the controller's damping mode
FOOT_ORDER = ("right_sole", "left_sole")


def model(model_file: str):
    """The empty exoskeleton built from ``model_file``."""
    return build_model(parameters=load_parameters(model_file))


def gait_model(gait):
    """The exoskeleton with the gait's wearer (the empty one when the gait names none)."""
    return build_model(HumanSubject.from_mapping((gait.targets or {}).get("subject")))


def description(gait, model_file=None) -> str:
    return gait_model(gait).urdf


def controller_settings(gait) -> dict:
    return {"torque_limit": gait_model(gait).actuator_array("torque"), "foot_order": FOOT_ORDER}


def evaluation_defaults(gait) -> dict:
    kp, kd = GAINS
    return {"kp": kp, "kd": kd, "kd_damping": KD_DAMPING, "torque_limit": build_model().actuator_array("torque")}
