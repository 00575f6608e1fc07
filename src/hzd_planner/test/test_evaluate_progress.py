"""hzd-evaluate's study commands report progress on stderr while they run (real runs, a real process).

The study runs on the committed gait files (copied to where it caches its gaits, so nothing is planned)
at the smallest size the command line allows: one step per terrain run and per first-passage run.
``--progress-every 0`` asks for a line per finished run, so what the test reads does not depend on how
fast this machine is.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from support import committed_file

pytest.importorskip("mujoco")

GAITS = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits"
STUDY_GAITS = ("amber3m_w1_1_w2_0.yaml", "amber3m_w1_1_w2_1.yaml", "amber3m_w1_0_w2_1.yaml")
LINE = re.compile(r"^hzd-evaluate (?P<command>[\w-]+): (?P<what>.+) (?P<done>\d+)/(?P<total>\d+) "
                  r"\((?P<percent>\d+)%\), (?P<elapsed>\S+) elapsed, "
                  r"(?P<rest>estimating the time left|about (?P<left>\S+) left|done)$")
TIMEOUT = 600          # s; bounds a hang only: the runs take well under a minute


def evaluate(*arguments: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hzd_planner.evaluate_cli", *arguments, "--progress-every", "0"],
                          capture_output=True, text=True, timeout=TIMEOUT)


def progress_lines(stderr: str, what: str) -> list[re.Match]:
    return [match for match in map(LINE.match, stderr.splitlines()) if match and match["what"] == what]


def assert_counts_every_run(lines: list[re.Match], command: str) -> None:
    total = int(lines[0]["total"])
    assert total > 0 and {line["command"] for line in lines} == {command}
    assert [int(line["done"]) for line in lines] == list(range(total + 1)), "a line per finished run, in order"
    assert lines[0]["rest"] == "estimating the time left" and lines[-1]["rest"] == "done"
    assert all(line["left"] for line in lines[1:-1]), "every line in between estimates the time left"


@pytest.mark.slow
def test_a_study_reports_done_total_elapsed_and_the_time_left(tmp_path):
    (tmp_path / "gaits").mkdir()
    for name in STUDY_GAITS:
        shutil.copy(committed_file(GAITS / name), tmp_path / "gaits" / name)
    result = evaluate("study", "--out", str(tmp_path), "--steps", "1", "--max-steps", "1", "--workers", "2")
    assert result.returncode == 0, result.stderr
    planned = progress_lines(result.stderr, "gaits planned or loaded")
    assert [line["done"] for line in planned] == ["0", "1", "2", "3"]
    runs = progress_lines(result.stderr, "runs")
    assert_counts_every_run(runs, "study")
    assert int(runs[0]["total"]) == 3 * (2 * 9 + 2)           # per gait: 2 engines x 9 runs, Poincare, first passage
    assert "hzd-evaluate study:" not in result.stdout, "progress stays off stdout (the results' channel)"
    assert (tmp_path / "results.md").is_file()


def test_a_gap_study_reports_progress_and_a_resumed_one_has_nothing_left(tmp_path):
    arguments = ("gap", str(committed_file(GAITS / STUDY_GAITS[0])), "--out", str(tmp_path), "--axes", "quantisation",
                 "--seeds", "1", "--steps", "1", "--no-poincare")
    result = evaluate(*arguments)
    assert result.returncode == 0, result.stderr
    assert_counts_every_run(progress_lines(result.stderr, "runs"), "gap")
    again = evaluate(*arguments)                               # every run cached
    assert again.returncode == 0, again.stderr
    assert [line["rest"] for line in progress_lines(again.stderr, "runs")] == ["done"]


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_a_bad_progress_interval_is_refused_in_one_line(value, tmp_path):
    result = subprocess.run([sys.executable, "-m", "hzd_planner.evaluate_cli", "study", "--out", str(tmp_path),
                             "--progress-every", value], capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines()[-1] == (
        f"hzd-evaluate study: error: argument --progress-every: must be a number of seconds >= 0, got {value}")
    assert not any(tmp_path.iterdir()), "nothing ran"
