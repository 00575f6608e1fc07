"""Real-time settings for the 1 kHz processes (the control process, the simulated boards, replay):
SCHED_FIFO for the calling thread and locked memory, each answering with a note that says what it got.

Memory locking (``mlockall(MCL_CURRENT | MCL_FUTURE)``, realtime_tools' ``lock_memory``): every page
the process has, and every page it maps later, stays in RAM, so a real-time thread never waits for a
page to come back from wherever the kernel (or, on a virtual machine, the host) put it. It is only
done where nothing can fail later because of it: with an unlimited ``RLIMIT_MEMLOCK`` or the
CAP_IPC_LOCK capability (root), since a limit reached under ``MCL_FUTURE`` makes later allocations fail.
"""

from __future__ import annotations

import ctypes
import os
import resource

MCL_CURRENT, MCL_FUTURE = 1, 2
CAP_IPC_LOCK = 14


def use_fifo(priority: int) -> str:
    """SCHED_FIFO at ``priority`` (1-99) for the calling thread; 0 keeps normal scheduling. The note
    names what the thread runs at (and why not SCHED_FIFO, if refused)."""
    if not priority:
        return "normal scheduling"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError, ValueError) as error:   # no CAP_SYS_NICE, or not Linux
        return f"normal scheduling (SCHED_FIFO refused: {error})"
    return f"SCHED_FIFO priority {priority}"


def lock_memory() -> str:
    """Lock this process's memory, now and to come, where that cannot make a later allocation fail;
    the note says whether it did and why not."""
    if os.environ.get("HZD_LOCK_MEMORY", "1") == "0":
        return "not locked (HZD_LOCK_MEMORY=0)"
    if not _may_lock_without_limit():
        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
        return f"not locked (RLIMIT_MEMLOCK is {soft} bytes and no CAP_IPC_LOCK)"
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            return f"not locked (mlockall: {os.strerror(ctypes.get_errno())})"
    except (OSError, AttributeError) as error:
        return f"not locked ({error})"
    return "locked"


def _may_lock_without_limit() -> bool:
    soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    return soft == resource.RLIM_INFINITY or _has_capability(CAP_IPC_LOCK)


def _has_capability(bit: int) -> bool:
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("CapEff:"):
                    return bool(int(line.split()[1], 16) >> bit & 1)
    except OSError:
        pass
    return False
