"""controller_node refuses a gait file that disagrees with itself, naming the figure, and starts with the
shipped gait: an edit the file alone shows (alpha scaled) fails at load, one that only the controller's
model shows (a torque moved, ||S_e||_2 forged) fails at configure, on that model."""

from __future__ import annotations

import os
import selectors
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[3]
REAL_GAIT = ROOT / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


def start_node(gait_file: Path) -> subprocess.Popen:
    paths = [str(ROOT / "src" / name) for name in ("hzd_core", "hzd_controller", "amber_driver")]
    environment = dict(os.environ, PYTHONPATH=os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")]))
    return subprocess.Popen([sys.executable, "-m", "hzd_controller.node", "--ros-args", "-p",
                             f"gait_file:={gait_file}", "-p", "hardware:=steady"],
                            env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def edited_copy(tmp_path: Path, change) -> Path:
    data = yaml.safe_load(REAL_GAIT.read_text())
    change(data)
    data["robot"]["model"] = str((REAL_GAIT.parent / data["robot"]["model"]).resolve())
    path = tmp_path / "gait.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _scale(data):
    data["bezier"]["alpha"] = (np.array(data["bezier"]["alpha"]) * 1.5).tolist()


def _torque(data):
    data["trajectory"]["u"][4][0] += 0.5


def _forge(data):
    data["metrics"]["saltation_norm"] = 1.0


@pytest.mark.parametrize("change, figure", [(_scale, "output_error"), (_torque, "dynamics_residual"),
                                            (_forge, "saltation_norm")],
                         ids=["alpha x1.5", "a torque moved", "saltation_norm forged"])
def test_an_edited_gait_file_is_refused_naming_the_figure(tmp_path, change, figure):
    process = start_node(edited_copy(tmp_path, change))
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 2 and f"{figure} = " in output and "Traceback" not in output, output


def test_the_shipped_gait_configures(tmp_path):
    process = start_node(edited_copy(tmp_path, lambda data: None))
    selector = selectors.DefaultSelector()
    selector.register(process.stdout, selectors.EVENT_READ)
    output, deadline = "", time.monotonic() + 60       # bounds a hang only
    try:
        while "configured:" not in output and process.poll() is None and time.monotonic() < deadline:
            if selector.select(timeout=1.0):
                output += process.stdout.readline()
    finally:
        process.send_signal(signal.SIGINT)
        rest, _ = process.communicate(timeout=30)
    assert "configured:" in output, output + rest
