"""Start the stack's nodes as separate processes and always stop them (a tiny `ros2 launch`).

Every child gets localhost-only DDS discovery and the caller's ROS domain. Stopping sends
SIGINT (what Ctrl-C does, so nodes finalise logs and sockets), then SIGKILL after a grace period.
On Linux every child is also told to get SIGTERM when the process that started it dies
(``PR_SET_PDEATHSIG``): a demo killed with SIGKILL cannot stop its children in order, and they run in
sessions of their own, so without it a planner or a recorder outlived it and answered the next
test's requests on the same ROS domain.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path


def ros_environment(**extra) -> dict:
    """Environment for a child node: localhost-only discovery and an explicit ROS domain."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 40))
    env["PYTHONUNBUFFERED"] = "1"
    env.update({key: str(value) for key, value in extra.items()})
    return env


PR_SET_PDEATHSIG = 1


def _terminate_with_parent() -> None:
    """In the child, before exec: SIGTERM when the parent dies (Linux; elsewhere nothing)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


def python_module(module: str, *args: str) -> list[str]:
    """argv that runs ``python -m module args`` with this interpreter."""
    return [sys.executable, "-m", module, *map(str, args)]


@dataclass
class ManagedProcess:
    name: str
    popen: subprocess.Popen
    log_path: Path

    @property
    def running(self) -> bool:
        return self.popen.poll() is None

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def stop(self, grace: float = 10.0) -> int:
        if self.running:
            self.popen.send_signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                _kill_group(self.popen.pid)
                self.popen.wait()
        # Whatever the process left behind in its session (a pool worker, a multiprocessing manager or
        # resource tracker of a process that was killed) goes with it: no orphans.
        _kill_group(self.popen.pid)
        return self.popen.returncode


def _kill_group(group: int) -> None:
    try:
        os.killpg(group, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


class ProcessGroup:
    """Processes started together and stopped together, last started first."""

    def __init__(self, log_dir: Path, **environment):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.environment = environment
        self.processes: list[ManagedProcess] = []

    def start(self, name: str, argv: list[str], **environment) -> ManagedProcess:
        log_path = self.log_dir / f"{name}.log"
        with open(log_path, "w") as handle:
            popen = subprocess.Popen(
                argv,
                stdout=handle,
                stderr=subprocess.STDOUT,
                env=ros_environment(**self.environment, **environment),
                start_new_session=True,  # a Ctrl-C on the terminal reaches us, we stop the children in order
                preexec_fn=_terminate_with_parent if sys.platform == "linux" else None,
            )
        process = ManagedProcess(name, popen, log_path)
        self.processes.append(process)
        return process

    def wait_for_log(self, process: ManagedProcess, text: str, timeout: float) -> bool:
        """Wait until ``text`` appears in the process's output (False on timeout or exit)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if text in process.log():
                return True
            if not process.running:
                return False
            time.sleep(0.05)
        return False

    def stop_all(self, grace: float = 10.0, first: tuple[str, ...] = ()) -> dict[str, int]:
        """Stop the processes named in ``first`` (in that order), then the others, last started first."""
        ordered = [p for name in first for p in self.processes if p.name == name]
        ordered += [p for p in reversed(self.processes) if p not in ordered]
        return {process.name: process.stop(grace) for process in ordered}

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
