"""The demo's process group: a child never outlives the process that started it, even a SIGKILLed one."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest
from support import REPO, ros_environment

PARENT = """
import sys, time
from pathlib import Path
from hzd_bringup.processes import ProcessGroup
group = ProcessGroup(Path(sys.argv[1]))
child = group.start("sleeper", [sys.executable, "-c", "import time; time.sleep(120)"])
print(child.popen.pid, flush=True)
time.sleep(120)
"""


def alive(pid: int) -> bool:
    """Running (a zombie has exited: in this container nobody may reap it)."""
    try:
        with open(f"/proc/{pid}/status") as status:
            return "\nState:\tZ" not in status.read()
    except FileNotFoundError:
        return False


@pytest.mark.skipif(sys.platform != "linux", reason="PR_SET_PDEATHSIG is Linux's")
def test_a_child_is_terminated_when_its_starter_is_killed(tmp_path):
    parent = subprocess.Popen([sys.executable, "-c", PARENT, str(tmp_path)], stdout=subprocess.PIPE, text=True,
                              cwd=REPO, env=ros_environment())
    child = int(parent.stdout.readline())
    try:
        assert alive(child)
        parent.kill()                                   # no chance to stop its children in order
        parent.wait()
        deadline = time.monotonic() + 10
        while alive(child) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not alive(child), "the child outlived the process that started it"
    finally:
        if alive(child):
            os.kill(child, 9)
