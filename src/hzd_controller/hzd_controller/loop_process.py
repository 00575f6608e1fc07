"""The 1 kHz control loop in a process of its own, away from everything that takes the ROS process's GIL.

Why: in one process with rclpy, a ``publish`` (of ``/diagnostics``, or of a 1 kHz sample while a
subscriber is being matched) runs inside Fast DDS with the GIL held; measured on main, such a call
held it for 306-333 ms early in a walk, the loop thread could not run, the board's command watchdog
tripped and the robot fell. Here the ROS node only steers and watches:

* the *control process* (started with ``spawn``: no fork of a process that runs DDS threads) builds
  the hardware interface, the controller and the :class:`ControlLoop` and runs them; it never imports
  rclpy. Its main thread serves commands from a pipe; the loop thread writes every tick's sample
  into a shared-memory :class:`SampleRing` (no lock, no allocation, no system call);
* the *ROS process* (``controller_node``) sends commands (gait switch, reset, snapshot, stop) and
  publishes what it reads from the ring.

The tick itself is compiled (``tick="compiled"``, the default): ``hzd_core.native`` runs the driver's
read and write, the controller and the ring write in one C call (150-185 us of Python become ~10 us; the
Python tick stays the reference the compiled one is tested against, and runs with ``tick="python"`` or
when the compiled one cannot be built or does not fit the robot; the snapshot's ``tick`` says which and why).

If the ROS process dies, the control process sees the pipe close, stops its loop and deactivates the
hardware (a disabling zero-current command). If the control process dies, every request raises
:class:`ControlProcessGone` and the node reports it on ``/diagnostics``. SIGINT is ignored in the
control process: the ROS process decides when to stop (a Ctrl-C reaches the whole process group).
"""

from __future__ import annotations

import dataclasses
import gc
import itertools
import multiprocessing
import os
import signal
import sys
import threading
from dataclasses import asdict, dataclass, field

import numpy as np

from hzd_controller.hardware_factory import check_names, make_hardware
from hzd_controller.loop import ControlLoop
from hzd_controller.sample_ring import SampleRing
from hzd_core.control import ControllerConfig, GaitTracker, HzdController
from hzd_core.gait import Gait
from hzd_core.realtime import lock_memory, use_fifo
from hzd_core.timing import CollectorPauses

START_TIMEOUT = 60.0         # s: imports and hardware set-up in a new interpreter
REQUEST_TIMEOUT = 2.0        # s


class ControlProcessError(ValueError):
    """The control process refused a request or could not start (the message says why)."""


class ControlProcessGone(RuntimeError):
    """The control process is no longer running."""


@dataclass(frozen=True)
class LoopSpec:
    """Everything the control process needs, picklable."""

    gait: Gait
    config: ControllerConfig
    hardware: str
    hardware_options: dict = field(default_factory=dict)   # board_host, board_port, local_port
    period: float = 0.001
    busy_wait: float = 1e-4                                # s spun before each deadline (see ControlLoop)
    state_wait: float = 5e-4                               # s a tick waits for a late state (see ControlLoop)
    phase_lead: float = 1.5e-4                             # s from a packet's arrival to the tick (see ControlLoop)
    realtime_priority: int = 0
    gil_switch_interval: float = 0.0002
    cpu: int = -1                                          # pin the control process to this CPU; -1: not pinned
    ring_capacity: int = 4096
    tick: str = "compiled"                                 # "compiled" (hzd_core.native) or "python"


class ControlProcess:
    """Starts, steers and stops the control process (see the module docstring)."""

    def __init__(self, spec: LoopSpec):
        self.spec = spec
        self.ring = SampleRing.create(len(spec.gait.coordinates), len(spec.gait.actuated), spec.ring_capacity)
        self._context = multiprocessing.get_context("spawn")
        self._connection = None
        self._process = None
        self._lock = threading.Lock()
        self._ids = itertools.count(1)
        self._active = False

    # ------------------------------------------------------------------ lifecycle
    def start(self, timeout: float = START_TIMEOUT) -> None:
        """Start the process and wait until its hardware is configured (sockets open, nothing commanded,
        no loop yet: see :meth:`activate`); a set-up failure raises ControlProcessError."""
        if self._process is not None:
            raise RuntimeError("the control process was already started")
        parent_end, child_end = self._context.Pipe()
        self._connection = parent_end
        self._process = self._context.Process(target=run_control_process, name="hzd-control",
                                              args=(self.spec, child_end, self.ring.name), daemon=True)
        self._process.start()
        child_end.close()
        if not parent_end.poll(timeout):
            self._kill()
            raise ControlProcessError(f"the control process did not start within {timeout:.0f} s")
        try:
            status, value = parent_end.recv()[1:]
        except EOFError:
            self._process.join(1.0)
            raise ControlProcessError(f"the control process exited during set-up (code {self._process.exitcode})") \
                from None
        if status != "ok":
            self._process.join(2.0)
            raise ControlProcessError(value)

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.is_alive()

    @property
    def exitcode(self) -> int | None:
        return None if self._process is None else self._process.exitcode

    @property
    def pid(self) -> int | None:
        return None if self._process is None else self._process.pid

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop, deactivate the hardware, end the process; safe to call twice."""
        if self._process is not None and self._process.is_alive():
            try:
                self._request("stop", timeout=timeout)
            except (ControlProcessGone, TimeoutError, ControlProcessError):
                pass
            self._process.join(timeout)
            if self._process.is_alive():
                self._kill()
        if self._connection is not None:
            self._connection.close()
            self._connection = None
        if self.ring is not None:
            self.ring.close()
            self.ring = None

    def _kill(self) -> None:
        self._process.kill()
        self._process.join(2.0)

    # ------------------------------------------------------------------ requests
    def request_gait(self, gait: Gait) -> None:
        """Switch to ``gait`` at the next footstrike; raises ControlProcessError if it is refused."""
        self._request("gait", gait)

    def activate(self) -> None:
        """Enable the hardware and start the loop (the controller starts again from WAITING)."""
        self._request("activate")
        self._active = True

    def deactivate(self) -> None:
        """Stop the loop and disable the drives; the process and its sockets stay (configured)."""
        self._active = False
        self._request("deactivate")

    @property
    def active(self) -> bool:
        return self._active and self.alive

    def set_gains(self, **gains) -> None:
        """Change kp / kd / kd_damping (scalars or one per joint) of the running controller."""
        self._request("gains", gains)

    def reset(self) -> dict:
        """Leave the damping mode; the snapshot from before the reset."""
        return self._request("reset")

    def snapshot(self) -> dict:
        """Mode, reason, steps, loop statistics and the driver's counters, as plain values."""
        return self._request("snapshot")

    def _request(self, verb: str, payload=None, timeout: float = REQUEST_TIMEOUT):
        with self._lock:
            if self._connection is None or not self.alive:
                raise ControlProcessGone(f"the control process is not running (exit code {self.exitcode})")
            request_id = next(self._ids)
            try:
                self._connection.send((request_id, verb, payload))
                while True:                       # skip late answers to requests that timed out
                    if not self._connection.poll(timeout):
                        raise TimeoutError(f"the control process did not answer {verb!r} within {timeout} s")
                    answer_id, status, value = self._connection.recv()
                    if answer_id == request_id:
                        break
            except (EOFError, BrokenPipeError, ConnectionResetError) as error:
                raise ControlProcessGone(f"the control process went away ({type(error).__name__})") from None
        if status != "ok":
            raise ControlProcessError(value)
        return value


# ---------------------------------------------------------------------- the control process
def run_control_process(spec: LoopSpec, connection, ring_name: str) -> None:
    """Entry point of the control process: set up, run the loop, serve commands until told to stop."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        parts = _set_up(spec, ring_name)
    except Exception as error:  # noqa: BLE001 -- any set-up failure is reported to the node, verbatim
        connection.send((0, "error", f"{type(error).__name__}: {error}"))
        return
    controller, loop, hardware, ring = parts
    try:
        # The tick allocates; keep the collector's work small: everything alive now is never scanned again.
        gc.collect()
        gc.freeze()
        _collector_pauses.install()
        sys.setswitchinterval(spec.gil_switch_interval)
        global _service_scheduling
        _service_scheduling = use_fifo(service_priority(spec.realtime_priority))   # this (the main) thread
        if spec.realtime_priority:
            _service_scheduling += f"; memory {lock_memory()}"
        connection.send((0, "ok", None))
        _serve(connection, controller, loop, hardware)
    finally:
        try:
            loop.stop()
        finally:
            hardware.deactivate()
            hardware.close()
            ring.close()


_service_scheduling = "normal scheduling"    # of this process's main thread (set once at start)
_tick_note = "python"                        # which tick runs, and why (set once at start)
_collector_pauses = CollectorPauses()        # this process's garbage collections (installed at start)


def service_priority(loop_priority: int) -> int:
    """The SCHED_FIFO priority of the control process's main thread beside a loop at ``loop_priority``:
    below the loop and below the simulated board (``hzd_core.sim.served.board_priority``) so that it
    preempts neither, but above every normal-priority process. Why: the main thread holds the GIL while
    it answers a request (a /diagnostics snapshot takes ~0.5 ms of Python); at normal priority another
    process on the CPU can preempt it there for a whole time slice, and the loop thread, which needs the
    GIL for its next tick, waits as long (a priority inversion). 0 (normal scheduling) stays 0."""
    return max(1, loop_priority - 2) if loop_priority > 0 else 0


def _set_up(spec: LoopSpec, ring_name: str):
    if spec.tick not in TICKS:
        raise ValueError(f"tick must be one of {TICKS}, got {spec.tick!r}")
    if spec.cpu >= 0:
        os.sched_setaffinity(0, {spec.cpu})
    gait = spec.gait
    tracker = GaitTracker.from_gait(gait)
    hardware = make_hardware(spec.hardware, gait, state_timeout=spec.config.stale_timeout, **spec.hardware_options)
    check_names(hardware, gait)
    ring = SampleRing.attach(ring_name, len(gait.coordinates), len(gait.actuated), spec.ring_capacity)
    try:
        hardware.configure()
        controller, hardware, tick = _compiled_or_python(spec, tracker, hardware, ring)
    except Exception:
        hardware.close()
        ring.close()
        raise
    loop = ControlLoop(hardware, controller, period=spec.period, busy_wait=spec.busy_wait,
                       state_wait=spec.state_wait, phase_lead=spec.phase_lead,
                       realtime_priority=spec.realtime_priority or None, sink=ring.write, native_tick=tick)
    return controller, loop, hardware, ring


TICKS = ("compiled", "python")


def _compiled_or_python(spec: LoopSpec, tracker: GaitTracker, hardware, ring):
    """(controller, hardware, tick): the compiled ones when asked for and possible, else the Python ones
    (tick None); ``_tick_note`` says which, and why not compiled."""
    global _tick_note
    _tick_note = "python (asked for)"
    if spec.tick == "compiled":
        from hzd_core.native import NativeUnavailable

        try:
            return _compiled(spec, tracker, hardware, ring)
        except NativeUnavailable as error:
            _tick_note = f"python (compiled tick unavailable: {error})"
    return HzdController(tracker, spec.config), hardware, None


def _compiled(spec: LoopSpec, tracker: GaitTracker, hardware, ring):
    global _tick_note
    from hzd_core.native.controller import NativeController
    from hzd_core.native.driver import NativeDriver
    from hzd_core.native.tick import NativeTick

    controller = NativeController(tracker, spec.config)
    driver = NativeDriver(hardware)
    tick = NativeTick(driver, controller, period=spec.period, state_wait=spec.state_wait, ring=ring)
    _tick_note = "compiled"
    return controller, driver, tick


def _serve(connection, controller: HzdController, loop: ControlLoop, hardware) -> None:
    while True:
        try:
            request_id, verb, payload = connection.recv()
        except (EOFError, OSError):
            return                                  # the ROS process is gone: stop (the caller deactivates)
        try:
            if verb == "stop":
                loop.stop()
                hardware.deactivate()
                connection.send((request_id, "ok", _snapshot(controller, loop, hardware)))
                return
            connection.send((request_id, "ok", _handle(verb, payload, controller, loop, hardware)))
        except Exception as error:  # noqa: BLE001 -- a refused request is answered, the loop goes on
            connection.send((request_id, "error", f"{type(error).__name__}: {error}"))


def _handle(verb: str, payload, controller: HzdController, loop: ControlLoop, hardware):
    if verb == "snapshot":
        return _snapshot(controller, loop, hardware)
    if verb == "gait":
        controller.request_gait(GaitTracker.from_gait(payload))
        return None
    if verb == "activate":
        if not loop.running:
            controller.reset()           # from WAITING: the first fresh state starts the walk again
            hardware.activate()
            loop.start()
        return None
    if verb == "deactivate":
        loop.stop()
        hardware.deactivate()
        return None
    if verb == "gains":
        controller.config = _with_gains(controller.config, payload)
        return None
    if verb == "reset":
        before = _snapshot(controller, loop, hardware)
        controller.reset()
        return before
    raise ValueError(f"unknown request {verb!r}")


def _with_gains(config: ControllerConfig, gains: dict) -> ControllerConfig:
    """A new config with these gains (validated by the config itself); the tick reads ``config`` once."""
    joints = config.kp.shape[0]
    changes = {}
    for name, value in gains.items():
        if name not in ("kp", "kd", "kd_damping"):
            raise ValueError(f"{name} is not a gain")
        array = np.broadcast_to(np.asarray(value, dtype=float), (joints,)).copy()
        array.setflags(write=False)
        changes[name] = array
    return dataclasses.replace(config, **changes)


def _snapshot(controller: HzdController, loop: ControlLoop, hardware) -> dict:
    data = controller.data
    try:
        driver = _driver_counters(hardware)
    except Exception as error:  # noqa: BLE001 -- diagnostics must not take the loop down
        driver = {"error": f"{type(error).__name__}: {error}"}
    return {
        "mode": data.mode.value, "reason": data.reason, "stance_foot": controller.stance_foot,
        "steps": data.steps, "tau": data.tau, "last_impact_phase": data.last_impact_phase,
        "gait_switches": data.gait_switches, "gait_pending": controller.pending_gait is not None,
        "loop": asdict(loop.stats()), "driver": driver, "collector": _collector_pauses.as_dict(),
        "scheduling": f"{loop.priority_note}; requests: {_service_scheduling}", "tick": _tick_note,
    }


def _driver_counters(hardware) -> dict:
    if hasattr(hardware, "diagnostics"):
        values = dict(hardware.diagnostics())
    else:
        counters = hardware.counters()
        values = counters.as_dict() if hasattr(counters, "as_dict") else dict(vars(counters))
    return {key: (value.item() if hasattr(value, "item") else value) for key, value in values.items()}
