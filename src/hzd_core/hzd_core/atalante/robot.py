"""What the registry's Atalante descriptor needs beyond its parameter file (:mod:`.packaged`): the
exoskeleton with the wearer a gait was planned for, its per-joint torque limits and sole order, and the
joint gains of simulated runs."""

from __future__ import annotations

from hzd_core.atalante.model import build_model, load_parameters
from hzd_core.human import HumanSubject

GAINS = (3000.0, 60.0)     # joint PD for the 75-150 kg exoskeleton + wearer (atalante_driver's tests)
KD_DAMPING = 20.0          # N m s/rad of the controller's damping mode
# The controller node's parameters for the exoskeleton walking on speed commands, with or without a wearer
# (its launch file's 2000 / 45 and the node's 0.25 post-impact blend are the empty exoskeleton's walking one
# gait). Measured in a lockstep MuJoCo loop with the packaged speed library's 1.75 m, 66 kg wearer: at the 0.25
# blend a fixed gait's per-step speed swings by up to 15 % (2000 / 45 falls sideways at the 5th step, 6000 /
# 100 and 8000 / 150 within 7); the 0.1 blend brings a fixed gait within 7 % at 3000 / 60 and 2.4 % at 4000 /
# 80, but the profile 0.25 -> 0.35 -> 0.2 m/s rings (a period of 2-3 steps, up to 24 % off) at kp 4000 and
# below (kd 60-160); at 5000 / 130-170 and 5500 / 150 (blend 0.08-0.12) every step from the third of each new
# gait is within 4.2 %. The 1.83 m, 91 kg wearer's planned gait walks within 1.6 % at these settings too. The
# empty exoskeleton through the graph: its 0.25 m/s gait walks 0.2494 m/s a step (0.255 at 2000 / 45, blend
# 0.25), and the speed profile passed 6 of 6 runs (at 2000 / 45 it fell 1 m to the side in 1 of 3 CI runs).
# Those figures are of the gaits planned with the output dynamics. The exact outputs' gaits (atalante.problem),
# the same profile in the same loop, blend 0.1, from the 5th step of each speed: the wearer's 0.2 m/s steps
# alternate 0.195-0.206 at 5000 / 150, 0.192-0.210 at 5000 / 175 and 6000 / 150, 0.198-0.204 at 5000 / 250
# (0.35 m/s: 0.347-0.351); the empty exoskeleton's are within 0.3 % at 4500-5000 / 250. Through the graph
# (tests/test_speed_commands_exoskeleton.py, from the 3rd step): at 5000 / 150 the wearer's 0.2 m/s steps
# alternated 0.19 / 0.212 (out of 5 % in 2 of 3 runs); the wearer's 0.35 m/s steps start 0.328-0.338 at 4000-4500
# / 200-300 (one step out of 5 %, the most the test allows); at 5000 / 250, three runs: the wearer 0.343-0.352 and
# 0.195-0.205, the empty exoskeleton 0.347-0.350 and 0.200-0.206.
STEERING_CONTROL = {"kp": 5000.0, "kd": 250.0, "blend_fraction": 0.1}
FOOT_ORDER = ("right_sole", "left_sole")
# atalante.yaml's empty-exoskeleton segment lengths (hip to knee, knee to ankle): hzd_logging's synthetic run
SYNTHETIC_RUN = {"thigh": 0.415, "shin": 0.415}
# The demo's (hzd_bringup.demo) exoskeleton. (1, 1e-3) balances its two normalised cost terms (the paper's
# (1e-6, 1e6) saturates the actuators and falls in this model: docs/evaluation.md). Its gains in
# exo_sim.launch.yaml: 3000 / 60 walk in the evaluation's direct MuJoCo loop but fell in the real-time demo (UDP
# round trip p99 2.4 ms on two shared cores); 1000 / 30 walked 1 run in 3, 2000 / 45 walked 3 of 3. Its
# stale-state limit is the bridge's own watchdog, 50 ms. No speed profile by default: with its speed library
# (0.075-0.4 m/s) it fell at the 0.319 m/s command of "--speed-profile range" (its planned gait walks about
# 0.25 m/s). Flat ground only; its time phase keeps switching legs after a fall, so the simulator's COM height
# tells a fall.
DEMO = {"weights": (1.0, 1e-3), "name": "Atalante exoskeleton", "launch": "exo_sim.launch.yaml",
        "port_argument": "bridge_port", "speed_profile": None, "terrains": False, "fall_by_com_height": True}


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


# Defaults of a study of Atalante gaits (every gait file robot: atalante): the paper's 20 s cap, the
# exoskeleton bridge's 50 ms state watchdog as the stale limit (as the real-time demo runs it), and levels
# for a robot that falls earlier than AMBER-3M (quantisation: the axis knows AMBER-3M's encoders only).
GAP_STUDY = {
    "max_time": 20.0, "stale_timeout": 0.05,
    "levels": {"inertial": (0.1, 0.2, 0.3), "torque_scale": (0.1, 0.2, 0.3), "friction": (2.0, 5.0, 10.0),
               "velocity_noise": (0.1, 0.3, 0.5), "delay": (0.001, 0.002, 0.005), "lag": (0.002, 0.005, 0.01),
               "loss": (0.05, 0.1), "jitter": (0.001, 0.002), "combined": (1.0, 2.0, 3.0)},
    "axes": ("inertial", "torque_scale", "friction", "velocity_noise", "delay", "lag", "combined", "protocol",
             "loss", "jitter"),
}
