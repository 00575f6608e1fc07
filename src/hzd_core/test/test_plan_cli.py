"""hzd-plan: writes a reloadable gait with the metrics, refuses bad arguments with exit status 2."""

import sys
from pathlib import Path

import pytest

from hzd_core.gait import Gait
from hzd_core.trajopt.solve import CONVERGED_STATUSES

try:
    from hzd_planner import cli
except ImportError:   # the planner package is a sibling source folder
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "hzd_planner"))
    from hzd_planner import cli


def test_cli_writes_a_reloadable_gait_with_progress(tmp_path, capsys):
    output = tmp_path / "gait.yaml"
    assert cli.main(["--robot", "amber3m", "--w1", "1", "--w2", "0", "-o", str(output)]) == 0
    captured = capsys.readouterr()
    assert "iter" in captured.err and "objective" in captured.err      # per-iteration progress
    assert "wrote" in captured.out and "||S_e||_2" in captured.out
    gait = Gait.load(output)
    assert Path(gait.model_file).is_absolute() and Path(gait.model_file).name == "amber3m.yaml"
    assert gait.weights == {"w1": 1.0, "w2": 0.0}
    for key in ("saltation_norm", "torque_cost", "status", "iterations", "wall_time"):
        assert key in gait.metrics
    assert gait.metrics["status"] in CONVERGED_STATUSES


@pytest.mark.parametrize("argv", [["--w1", "0", "--w2", "0"], ["--robot", "nao"], ["--speed", "3"],
                                  ["--time-limit", "-1"], ["--initial-guess", "/nonexistent.yaml"]])
def test_cli_rejects_bad_requests(tmp_path, argv, capsys):
    output = tmp_path / "gait.yaml"
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*argv, "-o", str(output)])
    assert exit_info.value.code == 2
    assert "error" in capsys.readouterr().err
    assert not output.exists()
