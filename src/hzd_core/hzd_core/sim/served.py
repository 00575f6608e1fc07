"""Simulated hardware served over UDP at 1 kHz: the loop shared by the AMBER board and the Atalante drives.

A subclass owns the physics and the protocol; this base owns the timing and the bookkeeping:

* ``tick(wait_for_answer)``: take the newest command, send a STATE, optionally wait for the command
  that answers it (lockstep), then ``step_physics()`` for one millisecond;
* ``run(...)``: tick in real time with absolute deadlines (waiting in ``select()`` so that commands
  are timestamped as they arrive; overruns are ``hzd_core.timing``'s: a loop up to ``MAX_LAG_TICKS``
  behind catches up, one further behind skips ahead, counted, instead of racing), or in lockstep
  with the driver;
* the round trip of each STATE to the COMMAND that names it (``state_sequence``), for benchmarks.

Every STATE carries the simulator's boot nonce (``endpoint.nonce``, random unless given) and echoes the
session and sequence of the newest COMMAND it applied (``echoes()``), as the protocols require.

Subclasses set ``self.endpoint`` (a ``hzd_core.udp.UdpEndpoint`` receiving commands, its nonce the boot
nonce) and implement
``state_datagram(sequence) -> bytes``, ``step_physics()``, ``driving()`` (a fresh enabled command
drives the robot now) and ``pose()`` (a JSON-able summary of where the robot is). The summary's
``driven_pose`` is the pose when the drives last stopped driving (or now, while they drive): where a
walk ended, before a stopped controller lets the unpowered robot sag for however long the stop takes.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import select
import signal
import sys
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from hzd_core.realtime import lock_memory, use_fifo
from hzd_core.timing import CollectorPauses, PeriodicDeadlines
from hzd_core.udp import SEQUENCE_MODULUS, check_link_key

TICK = 0.001                     # s: the hardware's 1 kHz cycle
MAX_LAG_TICKS = 20               # further behind than this, skip ahead instead of catching up
LATENCY_MEMORY = 4096            # STATE send times kept for matching commands to their state


class ServedSimulator:
    """Timing and bookkeeping of a simulator behind a UDP endpoint (see the module docstring)."""

    endpoint = None

    def __init__(self):
        self.ticks = 0
        # catches up on a few late ticks (simulated time stays on the wall clock), skips beyond that
        self._deadlines = PeriodicDeadlines(TICK, time.monotonic(), catch_up_ticks=MAX_LAG_TICKS)
        self.commands_applied = 0
        self.latencies: list[float] = []
        self._state_sequence = 0
        self._sent_at: OrderedDict[int, float] = OrderedDict()
        self._command = None
        self._command_tick = -(10**9)
        self._last_command_wall: float | None = None
        self._last_state_wall: float | None = None
        self._was_driving = False
        self.driven_pose: dict | None = None
        self.longest_silence = 0.0        # s: the longest gap between two STATE packets (what a stale limit sees)
        self.silences_over_5ms = 0
        self.collector_pauses = CollectorPauses()   # installed while serve() runs
        # where a silence comes from: a tick that took long, or a sleep that ended long after its deadline
        self.longest_tick = 0.0           # s
        self.longest_late_wake = 0.0      # s

    # ------------------------------------------------------------ for subclasses
    def state_datagram(self, sequence: int) -> bytes:
        raise NotImplementedError

    def step_physics(self) -> None:
        """Advance the physics by one tick with the current command (and count the tick)."""
        raise NotImplementedError

    def driving(self) -> bool:
        """True while a fresh enabled command drives the robot."""
        raise NotImplementedError

    def pose(self) -> dict:
        """Where the robot is, JSON-able (e.g. ``{"q": [...]}``)."""
        raise NotImplementedError

    # ------------------------------------------------------------ one tick
    def open(self):
        self.endpoint.open()
        return self

    def close(self) -> None:
        self.endpoint.close()

    def tick(self, *, wait_for_answer: float | None = None) -> None:
        """Take the newest command, send the state, step one tick.

        ``wait_for_answer`` (lockstep): first wait up to that many seconds for the command that
        answers the state just sent.
        """
        self.receive_commands()
        sequence = self.send_state()
        if wait_for_answer is not None:
            self._wait_for_command_on(sequence, time.monotonic() + wait_for_answer)
        self.step_physics()
        self._note_driving()

    def _note_driving(self) -> None:
        driving = self.driving()
        if self._was_driving and not driving:
            self.driven_pose = self.pose()          # only on the transition: nothing computed per tick
        self._was_driving = driving

    def send_state(self) -> int:
        self._state_sequence = (self._state_sequence + 1) % SEQUENCE_MODULUS
        datagram = self.state_datagram(self._state_sequence)
        now = time.monotonic()
        self._note_send_gap(now)
        self._sent_at[self._state_sequence] = now
        if len(self._sent_at) > LATENCY_MEMORY:
            self._sent_at.popitem(last=False)
        self.endpoint.send(datagram, self._state_sequence)
        return self._state_sequence

    def echoes(self) -> dict:
        """A STATE's answering fields (``hzd_core.framing.StateEchoes``): the boot nonce, and the session and
        sequence of the newest COMMAND taken (0 and 0 before any)."""
        command = self._command
        return {"boot_nonce": self.endpoint.nonce, "session_echo": 0 if command is None else command.session,
                "command_echo": 0 if command is None else command.sequence}

    def _note_send_gap(self, now: float) -> None:
        if self._last_state_wall is not None:
            gap = now - self._last_state_wall
            self.longest_silence = max(self.longest_silence, gap)
            self.silences_over_5ms += gap > 0.005
        self._last_state_wall = now

    def receive_commands(self):
        """Take the newest valid command waiting in the socket (if any)."""
        packet = self.endpoint.poll()
        if packet is None:
            return None
        now = time.monotonic()
        sent = self._sent_at.pop(packet.state_sequence, None)
        if sent is not None:
            self.latencies.append(now - sent)
        self._command = packet
        self._command_tick = self.ticks
        self._last_command_wall = now
        self.commands_applied += 1
        return packet

    # ------------------------------------------------------------ loops
    def run(self, *, duration: float | None = None, realtime: bool = True, stop_after_silence: float | None = None,
            lockstep_timeout: float = 0.05, should_stop=lambda: False) -> None:
        """Tick until ``duration`` (simulated seconds), driver silence, or ``should_stop()``."""
        max_ticks = None if duration is None else int(round(duration / TICK))
        start = time.monotonic()
        self._deadlines.restart(start)
        while max_ticks is None or self.ticks < max_ticks:
            if should_stop() or self._silent_for(stop_after_silence, start):
                break
            began = time.monotonic()
            self.tick(wait_for_answer=None if realtime else lockstep_timeout)
            finished = time.monotonic()
            self.longest_tick = max(self.longest_tick, finished - began)
            if realtime:
                deadline = self._deadlines.tick_finished(finished)
                self._wait_until(deadline)
                if deadline > finished:          # it slept (not catching up on late ticks): how late it woke
                    self.longest_late_wake = max(self.longest_late_wake, time.monotonic() - deadline)

    @property
    def overruns(self) -> int:
        """Ticks that finished after the next one was due (``hzd_core.timing``)."""
        return self._deadlines.overruns

    @property
    def skipped(self) -> int:
        return self._deadlines.skipped

    def _silent_for(self, seconds: float | None, start: float) -> bool:
        if seconds is None:
            return False
        last = self._last_command_wall if self._last_command_wall is not None else start
        return time.monotonic() - last > seconds

    def _wait_until(self, deadline: float) -> None:
        """Sleep until the deadline, taking commands (and their arrival time) as they come."""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            readable, _, _ = select.select([self.endpoint.fileno()], [], [], remaining)
            if readable:
                self.receive_commands()

    def _wait_for_command_on(self, sequence: int, give_up_at: float) -> None:
        while self._command is None or self._command.state_sequence != sequence:
            remaining = give_up_at - time.monotonic()
            if remaining <= 0:
                return
            readable, _, _ = select.select([self.endpoint.fileno()], [], [], remaining)
            if readable:
                self.receive_commands()

    def serve(self, *, name: str, duration: float | None, realtime: bool, stop_after_silence: float | None,
              lockstep_timeout: float, summary_path=None) -> dict:
        """What a simulator's command line does: open, say where it listens, run until the duration,
        driver silence, SIGINT or SIGTERM, close, then print (and optionally write) ``summary()``."""
        stop_requested = []
        # both end the loop at the next tick: no KeyboardInterrupt raised in the middle of a physics step
        for stop_signal in (signal.SIGINT, signal.SIGTERM):
            signal.signal(stop_signal, lambda *_: stop_requested.append(True))
        try:
            self.open()
            # The physics allocates every tick; a full collection of everything built at start-up would
            # stall the board for milliseconds (a stale state at the controller): never scan it again.
            gc.collect()
            gc.freeze()
            self.collector_pauses.install()
            host, port = self.endpoint.local_address
            print(f"{name} listening on {host}:{port}", flush=True)
            self.run(duration=duration, realtime=realtime, stop_after_silence=stop_after_silence,
                     lockstep_timeout=lockstep_timeout, should_stop=lambda: bool(stop_requested))
        except KeyboardInterrupt:
            pass
        finally:
            self.collector_pauses.uninstall()
            self.close()
        summary = self.summary()
        print("SUMMARY " + json.dumps(summary), flush=True)
        if summary_path is not None:
            summary_path.write_text(json.dumps(summary, indent=1))
        return summary

    def summary(self) -> dict:
        return {**self.timing_summary(), **self.pose(),
                "driven_pose": self.pose() if self._was_driving else self.driven_pose}

    def timing_summary(self) -> dict:
        """Ticks, overruns, commands, sequences and the STATE -> COMMAND round trip (us percentiles)."""
        latencies_us = np.asarray(self.latencies) * 1e6
        summary = {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "commands_applied": self.commands_applied,
            "last_state_sequence": self._state_sequence,
            "last_command_sequence": None if self._command is None else self._command.sequence,
            "counters": self.endpoint.counters.as_dict(),
            "round_trip_samples": int(latencies_us.size),
            "longest_state_silence_ms": 1e3 * self.longest_silence,
            "state_silences_over_5ms": int(self.silences_over_5ms),
            "longest_tick_ms": 1e3 * self.longest_tick,
            "longest_late_wake_ms": 1e3 * self.longest_late_wake,
            **self.collector_pauses.as_dict(),
        }
        if latencies_us.size:
            summary["round_trip_us"] = {
                "p50": float(np.percentile(latencies_us, 50)),
                "p99": float(np.percentile(latencies_us, 99)),
                "max": float(latencies_us.max()),
            }
        return summary


def served_argument_parser(prog: str, description: str, *, peer: str, port: int) -> argparse.ArgumentParser:
    """The options every simulator's command line has; ``peer`` names what it plays ("board", "bridge")."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    parser.add_argument(f"--{peer}-host", default="127.0.0.1", help=f"address the {peer} binds (default 127.0.0.1)")
    parser.add_argument(f"--{peer}-port", type=int, default=port, help=f"UDP port of the {peer}; 0 = any free port")
    parser.add_argument("--driver-host", default="127.0.0.1", help="where STATE packets go")
    parser.add_argument("--driver-port", type=int, default=port + 1, help="UDP port of the driver")
    parser.add_argument("--initial-gait", type=Path, help="gait file: start at its post-impact q, dq")
    parser.add_argument("--duration", type=float, help="simulated seconds to run (default: until stopped)")
    parser.add_argument("--realtime", action=argparse.BooleanOptionalAction, default=True,
                        help="pace at 1 kHz wall clock (default) or run in lockstep with the driver")
    parser.add_argument("--lockstep-timeout", type=float, default=0.05,
                        help="--no-realtime: seconds to wait for the command answering each state")
    parser.add_argument("--stop-after-silence", type=float,
                        help="exit when no valid command arrived for this many seconds")
    parser.add_argument("--summary", type=Path, help="also write the exit summary (JSON) here")
    parser.add_argument("--link-key-file", type=Path,
                        help="a keyed link: the file's bytes are the key of an HMAC on every datagram (default: none)")
    parser.add_argument("--realtime-priority", type=int, default=0,
                        help=f"SCHED_FIFO priority 1-99 for the {peer} loop (needs CAP_SYS_NICE); 0 = normal")
    parser.add_argument("--cpu", type=int, default=-1,
                        help=f"pin the {peer} to this CPU (-1: not pinned); the demo puts it beside the controller")
    return parser


def check_served_arguments(parser: argparse.ArgumentParser, arguments: argparse.Namespace) -> argparse.Namespace:
    """Refuse what no simulator can run (the parser exits with status 2 and says why)."""
    if arguments.duration is not None and arguments.duration <= 0:
        parser.error("--duration must be positive")
    if arguments.stop_after_silence is not None and arguments.stop_after_silence <= 0:
        parser.error("--stop-after-silence must be positive")
    if arguments.cpu != -1 and arguments.cpu not in os.sched_getaffinity(0):
        parser.error(f"--cpu {arguments.cpu} is not one of this machine's CPUs {sorted(os.sched_getaffinity(0))}")
    arguments.link_key = None
    if arguments.link_key_file is not None:
        try:
            arguments.link_key = check_link_key(arguments.link_key_file.read_bytes())
        except (OSError, ValueError) as error:
            parser.error(f"--link-key-file {arguments.link_key_file}: {error}")
    return arguments


def serve_main(name: str, peer: str, arguments: argparse.Namespace, build_sim, simulator) -> int:
    """A simulator's command line from its checked ``arguments``: the physics ``build_sim(arguments)`` in its
    initial state (a model, robot or gait file it cannot use: one line on stderr, exit status 2), then
    ``simulator(sim, **endpoint)``, the ServedSimulator around it on the addresses and link key of
    ``served_argument_parser``'s options (``peer`` as there), served as they ask; exit status 0."""
    try:
        sim = build_sim(arguments)
    except (ValueError, OSError) as error:
        print(f"{name}: {error}", file=sys.stderr)
        return 2
    endpoint = {f"{peer}_host": getattr(arguments, f"{peer}_host"), f"{peer}_port": getattr(arguments, f"{peer}_port"),
                "driver_host": arguments.driver_host, "driver_port": arguments.driver_port,
                "link_key": arguments.link_key}
    serve_from_arguments(simulator(sim, **endpoint), name, arguments)
    return 0


def serve_from_arguments(simulator: ServedSimulator, name: str, arguments: argparse.Namespace) -> dict:
    """Run a simulator as its command line asked: CPU, priority, then ``serve``."""
    if arguments.cpu >= 0:
        os.sched_setaffinity(0, {arguments.cpu})
        print(f"{name}: pinned to CPU {arguments.cpu}", flush=True)
    use_realtime_priority(name, arguments.realtime_priority)
    return simulator.serve(name=name, duration=arguments.duration, realtime=arguments.realtime,
                           stop_after_silence=arguments.stop_after_silence,
                           lockstep_timeout=arguments.lockstep_timeout, summary_path=arguments.summary)


def board_priority(controller_priority: int) -> int:
    """A simulated board's SCHED_FIFO priority beside a controller at ``controller_priority``: one below,
    so that on a shared CPU a STATE packet wakes the controller at once instead of after the board has
    caught up on its late ticks; 0 (normal scheduling) stays 0."""
    return max(1, controller_priority - 1) if controller_priority > 0 else 0


def use_realtime_priority(name: str, priority: int) -> None:
    """SCHED_FIFO at ``priority`` (1-99) for this process where the system allows it; 0 = normal. Says which."""
    if not priority:
        return
    print(f"{name}: {use_fifo(priority)}; memory {lock_memory()}", flush=True)
