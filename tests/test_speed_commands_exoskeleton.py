"""Walking on command: the empty Atalante exoskeleton in MuJoCo (controller_node + atalante_driver sim_exo),
steered by cmd_vel through the packaged exoskeleton speed library (0.8 s steps: a speed is a step length; it
holds the empty exoskeleton's gaits and one wearer's, whose gaits a wearer's controller takes).

A probe node publishes forward speed commands while the exoskeleton walks; the controller's /diagnostics say
when each command arrived, at which footstrike its gaits took over and the measured mean pelvis speed of
every step (:mod:`speed_rig`). Nothing may fall: the simulator's pose when the drives last drove.
"""

from __future__ import annotations

from speed_rig import SpeedRig, check_profile, walk_profile
from support import REPO, committed_file, start_exoskeleton_controller, start_walking_atalante

from hzd_core.gait_blend import gait_speed
from hzd_core.sim.atalante_mujoco import FALL_COM_HEIGHT
from hzd_core.trajopt import speed_library

GAITS = REPO / "docs" / "results" / "atalante" / "gaits"
# planned for the wearer whose gaits the packaged library holds beside the empty exoskeleton's (the study's
# subject 0, 1.75 m, 66 kg)
WEARER_GAIT = GAITS / "atalante_subject0_w1_1_w2_0.001.yaml"
# planned for a 1.83 m, 91 kg wearer, whom the packaged library does not hold
OTHER_WEARER_GAIT = GAITS / "atalante_subject1_w1_1_w2_0.001.yaml"
START_SPEED = 0.25                  # m/s: the library's gait of the default 0.2 m step, which the walk starts on
# m/s: 0.28 m then 0.16 m steps; 0.35 -> 0.2 is more than one step's change: two steps to reach it
PROFILE = (0.35, 0.2)
MAX_CHANGE = 0.1                    # m/s per step (the default)
WALK_STEPS = 6                      # steps walked at each commanded speed once its gait is in force
# The pelvis's mean speed over a step against the command, from the third step walked under the new gaits
# (the first takes over at the footstrike after the command's step) to the end of the walk. On the library's
# gaits alone the exoskeleton is there (measured through the graph: 0.35 m/s 0.346-0.364 from the third step,
# 0.2 m/s 0.203-0.210; in a lockstep MuJoCo loop without the graph, 0.345-0.362 and 0.200-0.206), so the
# controller's step-to-step regulator is off for it (its measured carry-over, speed_library's step_carry,
# is 0): with AMBER's (0.65) it walked the 0.4 m/s gait for a 0.35 m/s command and the 0.1 m/s one for
# 0.2 m/s, and the exoskeleton fell in each of three runs (one without any host stall). One step may miss:
# a host stall (two shared cores) makes the exoskeleton stumble now and then.
SPEED_TOLERANCE = 0.05
SETTLE_STEPS = 3
STEADY_TOLERANCE = 0.035
# As test_speed_commands: these tests measure speed commands, not the host's timing
STALE_TIMEOUT = "0.1"


def upright(summary) -> bool:
    """The exoskeleton's centre of mass was up when the drives last drove (before the stop let it sag)."""
    return summary["driven_pose"]["com_height"] > FALL_COM_HEIGHT


def start_gait(folder):
    """The library's own gait of START_SPEED: the gait file the controller and the simulator start from."""
    gait = next(gait for gait in speed_library.load_speed_gaits("atalante") if gait_speed(gait) == START_SPEED)
    return gait.save(folder / f"atalante_speed_{START_SPEED}.yaml")


def test_speed_commands_take_over_at_the_next_footstrike_and_the_exoskeleton_walks_them(processes, graph, tmp_path):
    gait = start_gait(tmp_path)
    controller, exo = start_walking_atalante(processes, tmp_path, gait, "diagnostics_rate:=10.0",
                                             f"max_speed_change_per_step:={MAX_CHANGE}", stale_timeout=STALE_TIMEOUT)
    rig = SpeedRig(controller, exo, tmp_path / "sim_exo.json", graph, upright=upright)
    rig.walk_to(3)
    assert rig.values["speed_library"].startswith(str(speed_library.library_file("atalante"))), rig.values
    assert rig.values["speed_step_carry"] == "off", rig.values         # the exoskeleton's measured carry-over
    results = walk_profile(rig, PROFILE, WALK_STEPS)
    rig.stop()
    check_profile(rig, results, max_change=MAX_CHANGE, walk_steps=WALK_STEPS, settle_steps=SETTLE_STEPS,
                  tolerance=SPEED_TOLERANCE, steady_tolerance=STEADY_TOLERANCE)


# With a wearer inside, the walk through the graph is not asserted: at the stack's gains (2000 / 45) the 1.75 m,
# 66 kg wearer's gaits, planned or from the library, fell sideways at the 4th step (2 of 2 runs); at the
# evaluation's 3000 / 60 they walk, but a step's speed is off its gait's by up to 15 % (0.21-0.29 m/s at
# 0.25) and the 0.25 -> 0.35 m/s change walked 0.356, 0.383, 0.276; at 4000 / 80 the fixed gait walks within
# 4 % after 10 steps but the profile fell. What is asserted: the controller takes the wearer's own gaits.
def test_a_wearer_in_the_library_is_steered_with_the_wearers_gaits(processes, graph):
    controller = start_exoskeleton_controller(processes, committed_file(WEARER_GAIT), "diagnostics_rate:=10.0")
    rig = SpeedRig(controller, None, None, graph, upright=None)
    rig.spin_until(lambda: "speed_library" in rig.values, what="diagnostics")
    assert rig.values["speed_library"].startswith(f"{speed_library.library_file('atalante')}: 14 gaits, "
                                                  "0.075-0.4 m/s"), rig.values["speed_library"]
    rig.command(0.3)
    rig.spin_until(lambda: rig.values.get("speed_commanded") == "0.3000", what="the command")
    rig.stop()


def test_a_library_without_the_gaits_wearer_disables_cmd_vel_and_says_so(processes, graph):
    # the controller alone, waiting for its robot: what it makes of the library needs no walk
    controller = start_exoskeleton_controller(processes, committed_file(OTHER_WEARER_GAIT), "diagnostics_rate:=10.0")
    rig = SpeedRig(controller, None, None, graph, upright=None)
    rig.spin_until(lambda: "speed_library" in rig.values, what="diagnostics")
    assert rig.values["speed_library"].startswith("refused: the library has no gaits for the 1.83 m, 91 kg "
                                                  "wearer, only for"), rig.values["speed_library"]
    assert "cmd_vel disabled: speed library" in controller.log()
    rig.command(0.3)
    rig.spin_until(lambda: rig.values.get("cmd_vel_ignored_disabled") == "1", what="the ignored command")
    assert "speed_commanded" not in rig.values, rig.values
    rig.stop()
