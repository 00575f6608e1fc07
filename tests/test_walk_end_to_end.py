"""The end-to-end run: planner, recorder, simulated board and controller as real processes.

The (1, 1) gait is requested over the plan_gait service, the controller drives the MuJoCo robot
through the AMBER UDP protocol on loopback, and the robot must walk at least 10 steps without
falling; the recorded bag is then analysed.
"""

from __future__ import annotations

import json
import subprocess
import sys

from bag_checks import check_robot_view
from support import DEMO_STALE_TIMEOUT, REPO, ros_environment

from hzd_core import native

STEPS = 10


def run_demo(out, cache, *options, timeout: float) -> dict:
    """Run the demo as a user would; it must report a walk of STEPS steps. Returns its summary."""
    result = subprocess.run(
        [sys.executable, "-m", "hzd_bringup.demo", "--steps", str(STEPS), "--out", str(out),
         "--cache-dir", str(cache), "--max-walk-time", "40", *options],
        cwd=REPO, env=ros_environment(), capture_output=True, text=True, timeout=timeout,
    )
    summary_file = out / "demo_summary.json"
    assert summary_file.exists(), result.stdout + result.stderr
    summary = json.loads(summary_file.read_text())
    logs = "\n".join(f"--- {p.name}\n{p.read_text()[-3000:]}" for p in sorted((out / "logs").glob("*.log")))
    assert result.returncode == 0 and summary["outcome"] == "walked", result.stdout + logs
    assert summary["steps"] >= STEPS
    return summary


def test_walks_ten_steps_through_real_processes(tmp_path):
    out = tmp_path / "demo"
    # the planned gait alone: the speed profile is test_demo_speed_profile.py's
    summary = run_demo(out, tmp_path / "cache", "--stale-timeout", DEMO_STALE_TIMEOUT, "--speed-profile", "none",
                       timeout=600)
    # the robot was still up when the controller last drove it (hip near the gait's 0.85 m; after the
    # controller stops, the unpowered robot sags before the simulator stops) and had moved forward
    sim = summary["sim"]
    x, z = sim["driven_pose"]["q"][0], sim["driven_pose"]["q"][1]
    assert z > 0.75, f"hip height {z:.3f} m at the last driven tick: the robot fell"
    assert x > 0.5, f"walked only {x:.3f} m"
    # every process stopped on SIGINT, none had to be killed
    assert all(code in (0, -2, 130) for code in summary["exit_codes"].values()), summary["exit_codes"]
    # the loop ran the compiled tick (the default) wherever it can be built
    expected_tick = "compiled" if native.available()[0] else "python"
    assert summary["controller"]["tick"].startswith(expected_tick), summary["controller"]
    # the log was recorded and analysed
    analysis = summary["analysis"]
    assert analysis.get("steps", 0) >= STEPS - 2, analysis.keys()
    assert (out / "analysis" / "phase_portrait.png").exists()
    # the bag opens as a 3D replay: URDF with visuals, tf of every link at >= 100 Hz agreeing with FK, odometry
    check_robot_view(out / "bag", base_link="torso")


def test_exoskeleton_demo_walks_ten_steps_forward_and_stays_up(tmp_path):
    """The same stack on the exoskeleton: (1, 1e-3) gait over the service, atalante_udp driver, sim_exo."""
    out = tmp_path / "demo_exo"
    summary = run_demo(out, tmp_path / "cache", "--robot", "atalante", "--time-limit", "300", timeout=900)
    assert summary["controller"]["tick"].startswith("compiled" if native.available()[0] else "python")
    sim = summary["sim"]
    com = sim["driven_pose"]["com_height"]          # when the controller last drove it (see the AMBER test)
    assert com > 0.6, f"COM {com:.3f} m at the last driven tick: the exoskeleton fell"
    # about one 0.2 m step per footstrike, forward, not sideways
    assert summary["distance"] > 0.5 * STEPS * 0.2, summary["distance"]
    # sideways at the last driven tick: after the stop the unpowered exoskeleton may topple any way (0.55 and 0.60 m
    # to the side in two runs, from 0.03 m when last driven)
    assert abs(sim["driven_pose"]["q"][1]) < 0.5, sim["driven_pose"]
    assert all(code in (0, -2, 130) for code in summary["exit_codes"].values()), summary["exit_codes"]
    check_robot_view(out / "bag", base_link="pelvis")
