"""The suite means the same on every machine: no test races a wall-clock limit a faster or slower machine
wins, and no test skips for a reason the allow-list does not name."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import skip_policy
from support import REPO, committed_file

# A solve's (or a command's) limit on wall or CPU time, given as a number: keyword, dict key or CLI flag.
# Poll intervals (spin_once's timeout_sec, a socket's timeout inside a deadline loop) bound no outcome
# and are not limits; a limit of 0 or below is an invalid request, which tests check on purpose.
LIMIT = re.compile(r"""\b(time_limit|max_cpu_time|max_wall_time|time-limit)["']?\s*[=:,]\s*["']?"""
                   r"""(\d*\.?\d+(?:[eE][-+]?\d+)?)""")
SHORTEST_LIMIT = 1.0          # s: below it, a fast machine may finish (or a loaded one may not) in time
# s: below it no machine can finish (IPOPT evaluates the NLP before its first iteration's check): a limit
# that short is a deterministic "stop at once", which is how a test across processes reaches the time limit
UNREACHABLE_LIMIT = 1e-6


def scanned_sources() -> list[Path]:
    sources = [*REPO.glob("src/*/test/**/*.py"), *(REPO / "tests").glob("**/*.py")]
    return sorted(path for path in sources if path.resolve() != Path(__file__).resolve())


def short_limit_matches(text: str) -> list[re.Match]:
    return [match for match in LIMIT.finditer(text) if UNREACHABLE_LIMIT <= float(match.group(2)) < SHORTEST_LIMIT]


def short_limits(text: str) -> list[str]:
    """The limits in ``text`` that a machine's speed decides, as written."""
    return [match.group(0) for match in short_limit_matches(text)]


def test_the_limit_pattern_finds_short_limits_in_each_spelling():
    assert short_limits("plan(time_limit=0.05)") == ["time_limit=0.05"]
    assert short_limits('{"time_limit": 1e-3}') == ['time_limit": 1e-3']
    assert short_limits('["--time-limit", "0.5"]') == ['time-limit", "0.5']
    assert short_limits("options(max_cpu_time=.2, max_wall_time=0.9)") == ["max_cpu_time=.2", "max_wall_time=0.9"]
    assert short_limits('time_limit=10.0, {"time_limit": 0.0}, ["--time-limit", "-1"], time_limit=1') == []
    assert short_limits("time_limit=1e-9") == []          # spent before the first iteration on any machine
    assert short_limits("spin_once(node, timeout_sec=0.05)") == []


def test_no_test_races_a_wall_clock_limit_below_a_second():
    found = [f"{path.relative_to(REPO)}:{text.count(chr(10), 0, match.start()) + 1}: {match.group(0)}"
             for path in scanned_sources() for text in [path.read_text()] for match in short_limit_matches(text)]
    assert not found, ("limits a fast machine wins (or a slow one loses); step the clock (the hzd_core tests' "
                       "planner_clock) or bound the iterations instead:\n" + "\n".join(found))


def run_pytest(directory: Path, body: str) -> subprocess.CompletedProcess:
    """pytest with the skip policy over one test file ``body`` in ``directory`` (its own rootdir)."""
    (directory / "test_sample.py").write_text(textwrap.dedent(body))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(REPO / "tests"), os.environ.get("PYTHONPATH", "")]))
    return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "skip_policy", "-q",
                           "--rootdir", str(directory), str(directory)],
                          cwd=directory, env=env, capture_output=True, text=True, timeout=120)


def test_a_skip_for_an_unlisted_reason_fails_the_run(tmp_path):
    result = run_pytest(tmp_path, """
        import pytest

        def test_runs():
            assert True

        def test_needs_data():
            pytest.skip("the gait file is not in this checkout")

        @pytest.mark.skipif(True, reason="the interfaces are not usable")
        def test_needs_interfaces():
            pass
        """)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 failed, 1 passed, 1 error" in result.stdout         # the marker's skip is the setup's
    assert "does not name: 'the gait file is not in this checkout'" in result.stdout
    assert "does not name: 'the interfaces are not usable'" in result.stdout


def test_a_module_skipped_for_an_unlisted_reason_fails_the_run(tmp_path):
    (tmp_path / "test_other.py").write_text("def test_still_runs():\n    pass\n")
    result = run_pytest(tmp_path, """
        import pytest

        pytest.importorskip("a_package_nobody_installed")

        def test_never_runs():
            pass
        """)
    assert result.returncode == 1, result.stdout + result.stderr
    assert "1 passed, 1 skipped" in result.stdout                  # the other module still ran
    assert "modules skipped for an unlisted reason" in result.stdout
    assert "test_sample.py: skipped for a reason" in result.stdout and "a_package_nobody_installed" in result.stdout


def test_a_skip_for_a_listed_reason_passes(tmp_path):
    reason = next(pattern for pattern in skip_policy.allowed_reasons() if "*" not in pattern)
    result = run_pytest(tmp_path, f"""
        import pytest

        def test_optional():
            pytest.skip({reason!r})
        """)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 skipped" in result.stdout


def test_a_missing_committed_file_fails_the_test(tmp_path):
    with pytest.raises(pytest.fail.Exception, match="committed data and missing from this checkout"):
        committed_file(tmp_path / "gait.yaml")
    (tmp_path / "gait.yaml").write_text("{}")
    assert committed_file(tmp_path / "gait.yaml") == tmp_path / "gait.yaml"


def test_this_run_has_the_skip_policy(pytestconfig):
    assert pytestconfig.pluginmanager.has_plugin("skip_policy_checker")


@pytest.mark.parametrize("pattern", skip_policy.allowed_reasons())
def test_each_listed_reason_is_explained(pattern):
    """Every pattern sits under a comment that says why its skip is optional."""
    lines = skip_policy.ALLOWLIST.read_text().splitlines()
    index = lines.index(pattern)
    assert index > 0 and lines[index - 1].startswith("# "), f"{pattern!r} has no comment saying why it is optional"
