"""Walking on command: the Atalante exoskeleton in MuJoCo (controller_node + atalante_driver sim_exo), empty and
with a wearer inside, steered by cmd_vel through the packaged exoskeleton speed library (0.8 s steps: a speed
is a step length; it holds the empty exoskeleton's gaits and one wearer's, whose gaits a wearer's controller
takes).

A probe node publishes forward speed commands while the exoskeleton walks; the controller's /diagnostics say
when each command arrived, at which footstrike its gaits took over and the measured mean pelvis speed of
every step (:mod:`speed_rig`). Nothing may fall: the simulator's pose when the drives last drove.
"""

from __future__ import annotations

import pytest
from speed_rig import SpeedRig, check_profile, walk_profile
from support import REPO, committed_file, start_exoskeleton_controller, start_walking_atalante

from hzd_core.atalante import robot as atalante_robot
from hzd_core.flat_foot.mujoco import FALL_COM_HEIGHT
from hzd_core.gait import Gait
from hzd_core.gait_blend import gait_speed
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
# (the first takes over at the footstrike after the command's step) to the end of the walk. The library's exact
# outputs' gaits at the steering settings, three runs: empty 0.35 m/s 0.347-0.350, 0.2 m/s 0.200-0.206; the
# wearer 0.343-0.352 and 0.195-0.205. What follows was measured on its gaits of the output dynamics. On the
# library's gaits alone the empty exoskeleton is there (measured through the graph: 0.35 m/s 0.346-0.364 from the third
# step, 0.2 m/s 0.203-0.210; in a lockstep MuJoCo loop without the graph, 0.345-0.362 and 0.200-0.206), and so
# is the one with the wearer at the wearer's settings (below; its error after a change overshoots, -0.4 to
# -0.65 of it carried into the next step, rather than lags), so the controller's step-to-step regulator is off
# for it (its measured carry-over, speed_library's step_carry, is 0): with AMBER's (0.65) it walked the 0.4 m/s
# gait for a 0.35 m/s command and the 0.1 m/s one for 0.2 m/s, and the empty exoskeleton fell in each of three
# runs (one without any host stall). One step may miss: a host stall (two shared cores) makes the exoskeleton
# stumble now and then. The median of the settled steps' speeds is the speed walked: with the wearer the 0.2 m/s
# steps alternate about it (8 idle runs: 0.196-0.209, the median 0.8-1.2 % off the command; a CI run's 0.193-0.210
# put the median step error at 4.0 % and the median speed 1.0 % off); the empty exoskeleton's settle from above
# (0.209 to 0.203, the median 2.0-2.1 % off).
SPEED_TOLERANCE = 0.05
SETTLE_STEPS = 3
STEADY_TOLERANCE = 0.035
# As test_speed_commands: these tests measure speed commands, not the host's timing
STALE_TIMEOUT = "0.1"


def upright(summary) -> bool:
    """The exoskeleton's centre of mass was up when the drives last drove (before the stop let it sag)."""
    return summary["driven_pose"]["com_height"] > FALL_COM_HEIGHT


def start_gait(folder, wearer):
    """The library's own gait of START_SPEED for ``wearer``: the gait file the controller and the simulator
    start from (it names the wearer, whose gaits the controller then takes from the library)."""
    gait = next(gait for gait in speed_library.load_speed_gaits("atalante", wearer=wearer)
                if gait_speed(gait) == START_SPEED)
    return gait.save(folder / f"atalante_speed_{START_SPEED}.yaml")


STEERING = tuple(f"{name}:={value}" for name, value in atalante_robot.STEERING_CONTROL.items())


# The exoskeleton walks speed commands at atalante_robot.STEERING_CONTROL (5000 / 250, a 0.1 post-impact
# blend, where its exact outputs' gaits step most evenly; measured there), not at the stack's gains (2000 / 45)
# and blend (0.25), which walk one gait: with the 1.75 m, 66 kg wearer those let every gait's per-step speed swing
# by up to 15 % and fall sideways within 5 steps, and the empty exoskeleton fell 1 m to the side in 1 of 3 CI runs
# of this profile. At the steering settings the wearer's walk through the graph settled (three runs of the output
# dynamics' gaits at 5000 / 150: 0.35 m/s 0.341-0.356 from the third step, 0.2 m/s 0.198-0.203). Both changes are
# needed (one run each, the output dynamics' gaits): at 3000 / 60 with the 0.1 blend the 0.35 and 0.2 m/s gaits
# ring (0.319-0.384, 0.179-0.251); at 5000 / 150 with the 0.25 blend the 0.35 m/s gait walked 0.288-0.497 and fell.
@pytest.mark.parametrize("wearer_gait", [None, WEARER_GAIT], ids=["empty", "wearer"])
def test_speed_commands_take_over_at_the_next_footstrike_and_the_exoskeleton_walks_them(processes, graph, tmp_path,
                                                                                        wearer_gait):
    wearer = None if wearer_gait is None else Gait.load(committed_file(wearer_gait)).targets["subject"]
    gait = start_gait(tmp_path, wearer)
    controller, exo = start_walking_atalante(processes, tmp_path, gait, "diagnostics_rate:=10.0",
                                             f"max_speed_change_per_step:={MAX_CHANGE}",
                                             *STEERING, stale_timeout=STALE_TIMEOUT,
                                             wearer=wearer)
    rig = SpeedRig(controller, exo, tmp_path / "sim_exo.json", graph, upright=upright)
    rig.walk_to(3)
    assert rig.values["speed_library"].startswith(f"{speed_library.library_file('atalante')}: 14 gaits, "
                                                  "0.075-0.4 m/s"), rig.values["speed_library"]
    assert rig.values["speed_step_carry"] == "off", rig.values         # the exoskeleton's measured carry-over
    results = walk_profile(rig, PROFILE, WALK_STEPS)
    rig.stop()
    check_profile(rig, results, max_change=MAX_CHANGE, walk_steps=WALK_STEPS, settle_steps=SETTLE_STEPS,
                  tolerance=SPEED_TOLERANCE, steady_tolerance=STEADY_TOLERANCE)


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
