"""The real-time settings answer with what they got: SCHED_FIFO or why not, memory locked or why not."""

from __future__ import annotations

import resource
import subprocess
import sys

from hzd_core import realtime


def run_isolated(code: str) -> str:
    """In a child process: these settings change the process they run in."""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    return result.stdout.strip()


def test_fifo_note_names_the_priority_or_the_refusal():
    note = run_isolated("from hzd_core.realtime import use_fifo; import os; print(use_fifo(3)); "
                        "print(os.sched_getscheduler(0) == os.SCHED_FIFO)")
    first, fifo = note.splitlines()
    assert (first == "SCHED_FIFO priority 3" and fifo == "True") or (first.startswith("normal scheduling (SCHED_FIFO "
                                                                                       "refused") and fifo == "False")
    assert realtime.use_fifo(0) == "normal scheduling"


def test_locked_memory_is_reported_by_the_kernel_or_the_reason_is_given():
    out = run_isolated("from hzd_core.realtime import lock_memory; note = lock_memory(); "
                       "locked = [l for l in open('/proc/self/status') if l.startswith('VmLck')][0].split()[1]; "
                       "print(note); print(locked)")
    note, locked_kb = out.splitlines()
    if note == "locked":
        assert int(locked_kb) > 1000          # the interpreter's pages at least
    else:
        assert note.startswith("not locked (") and int(locked_kb) == 0


def test_memory_is_not_locked_under_a_limit_without_the_capability(monkeypatch):
    monkeypatch.setattr(realtime, "_has_capability", lambda bit: False)
    monkeypatch.setattr(resource, "getrlimit", lambda which: (8 << 20, 8 << 20))
    assert realtime.lock_memory().startswith("not locked (RLIMIT_MEMLOCK is 8388608 bytes")

