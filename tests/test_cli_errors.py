"""Every command line tool answers bad input with one line and exit status 2, never a traceback
; a gait file copied to an empty folder still runs."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest
from support import REPO, ros_environment

GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


def run(module: str, *arguments: str, timeout: float = 120):
    return subprocess.run([sys.executable, "-m", module, *map(str, arguments)], env=ros_environment(),
                          capture_output=True, text=True, timeout=timeout, cwd=REPO)


@pytest.fixture
def bad_yaml(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("robot: [unclosed\n")
    return path


@pytest.mark.parametrize("tool", ["evaluate_run", "evaluate_poincare", "analyze", "reindex", "controller"])
def test_bad_input_gets_one_line_and_status_2(tool, bad_yaml, tmp_path):
    commands = {
        "evaluate_run": ("hzd_planner.evaluate_cli", "run", bad_yaml),
        "evaluate_poincare": ("hzd_planner.evaluate_cli", "poincare", bad_yaml),
        "analyze": ("hzd_logging.analysis", tmp_path / "no_bag_here"),
        "reindex": ("hzd_logging.recorder", "--reindex", tmp_path / "no_bag_here"),
        "controller": ("hzd_controller.node", "--ros-args", "-p", f"gait_file:={bad_yaml}", "-p", "hardware:=steady"),
    }
    result = run(*commands[tool])
    output = result.stdout + result.stderr
    assert result.returncode == 2, output
    assert "Traceback" not in output, output
    # one line of its own (a node also logs the failure through ROS: "[ERROR] [...]" lines)
    own = [line for line in result.stderr.splitlines() if line.strip() and not line.startswith("[")]
    assert len(own) == 1, result.stderr


def test_a_gait_file_copied_to_an_empty_folder_runs_in_hzd_evaluate(tmp_path):
    copied = tmp_path / "elsewhere" / "gait.yaml"
    copied.parent.mkdir()
    shutil.copy(GAIT, copied)                 # its relative model path no longer resolves
    result = run("hzd_planner.evaluate_cli", "run", copied, "--steps", "4")
    assert result.returncode == 0 and "walked" in result.stdout, result.stdout + result.stderr
