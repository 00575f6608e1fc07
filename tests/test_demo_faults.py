"""The demo tells the truth when its processes die.

The demo walks; at step 3 the test kills -9 the planner and then the recorder. The demo must not call
that a walk (the bag is incomplete), must say that the planner exited, must exit non-zero, and must
leave no process behind: not the killed planner's multiprocessing manager, resource tracker or pool
workers (each child runs in its own session, which the demo empties when it stops).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time

from support import DEMO_STALE_TIMEOUT, REPO, ros_environment


def pids_matching(pattern: str) -> list[int]:
    """Processes whose command line matches, leaders of their own session only (not forked helpers)."""
    result = subprocess.run(["pgrep", "-f", pattern], capture_output=True, text=True)
    return [int(pid) for pid in result.stdout.split() if os.getsid(int(pid)) == int(pid)]


def reached_step(line: str, step: int) -> bool:
    """Whether a demo progress line ("  step 4/32  phase ...") reports ``step`` steps or more."""
    match = re.match(r"\s*step (\d+)/", line)
    return match is not None and int(match.group(1)) >= step


def group_alive(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    return True


def test_killed_recorder_and_planner_are_reported_and_leave_no_orphans(tmp_path):
    out, cache = tmp_path / "demo", tmp_path / "cache"
    demo = subprocess.Popen(
        # this tests killed processes, not the 5 ms timing (see support.DEMO_STALE_TIMEOUT)
        [sys.executable, "-m", "hzd_bringup.demo", "--steps", "12", "--out", str(out), "--cache-dir", str(cache),
         "--stale-timeout", DEMO_STALE_TIMEOUT,
         "--max-walk-time", "40"],
        cwd=REPO, env=ros_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, killed = [], {}
    targets = (("planner", f"planner_node.*{cache}"), ("recorder", f"hzd_logging.recorder.*{out}"))
    try:
        for line in demo.stdout:
            lines.append(line)
            # the demo reports the step count as it polls, so a loaded machine may print step 4 first
            if reached_step(line, 3) and not killed:
                for name, pattern in targets:
                    matches = pids_matching(pattern)
                    assert len(matches) == 1, [open(f"/proc/{p}/cmdline").read() for p in matches]
                    (pid,) = matches
                    os.kill(pid, signal.SIGKILL)
                    killed[name] = pid
                    time.sleep(0.5)
        demo.wait(timeout=120)
    finally:
        if demo.poll() is None:          # SIGINT: the demo stops its children (each in its own session)
            demo.send_signal(signal.SIGINT)
            try:
                demo.wait(timeout=30)
            except subprocess.TimeoutExpired:
                demo.kill()
    output = "".join(lines)
    assert set(killed) == {"planner", "recorder"}, output
    summary = json.loads((out / "demo_summary.json").read_text())
    assert demo.returncode == 1, output
    assert summary["outcome"].startswith("recorder exited early"), summary["outcome"]
    assert "the planner exited during the walk" in output, output
    time.sleep(1.0)
    leftovers = {name: group_alive(pid) for name, pid in killed.items()}
    assert not any(leftovers.values()), f"processes left in the sessions of {leftovers}"
    assert not pids_matching(str(out)) and not pids_matching(str(cache))
