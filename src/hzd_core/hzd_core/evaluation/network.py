"""Packet loss and jitter on the real driver protocol, in lockstep: the reality gap's network axis.

:class:`ProtocolLink` puts the robot's own driver stack between the simulated robot and the 1 kHz
controller, as in the demo, but on the simulated clock:

* the **board side** is the driver package's simulated hardware (``amber_driver.sim_board.SimBoard``,
  ``atalante_driver.sim_exo.SimExo``): it encodes every tick's STATE with the protocol's
  ``encode_state`` (encoder counts, f32 boom/base values, contact and status bits, CRC-32), decodes
  COMMANDs with ``decode_command``, holds the newest one (the board's sample-and-hold), converts
  current to torque and applies zero current after its command watchdog;
* the **driver side** is the driver's ``PacketHardware`` (``AmberUdpHardware``,
  ``AtalanteHardware``): ``read()`` returns the newest valid STATE stamped when first read (an old one
  again, same stamp, when nothing new came), ``write()`` clamps, converts to current, encodes a
  COMMAND -- or sends the disabling command when the newest state is older than its
  ``state_timeout`` (the watchdog); the controller itself damps (latched) on a state older than its
  stale limit;
* between them, both endpoints are the real ``hzd_core.udp.UdpEndpoint`` (the same ``send``, ``poll``,
  decode, peer check, modulo-2**32 ordering, drop counters); only the operating-system socket is
  replaced by :class:`LoopbackSocket`, which hands each datagram to a :class:`LockstepChannel`.

Why an in-memory channel and not sockets on 127.0.0.1: each datagram must be *held* for a number of
ticks anyway (the delay), the run must not depend on the kernel's scheduling (deterministic per seed),
and it runs as fast as the CPU allows (no sleeping until a datagram is due). Everything above the
socket -- the bytes, the decoders, the endpoint's accept rules, the hardware's staleness and watchdog
rules, the board's hold and watchdog -- is the production code.

Each direction (STATE board -> driver, COMMAND driver -> board) is one channel. Every datagram draws
two uniforms from generators seeded by ``(seed, stream, direction)``: it is lost when the first is
below ``loss``; otherwise it is delivered ``d`` ticks after it was sent, ``d = floor(u2 (D + 1))``
with ``D = round(jitter / 1 ms)`` (uniform on 0..D). A datagram delayed past a later one arrives out
of order and the endpoint drops it (counted in ``dropped_out_of_order``): reordering follows from the
jitter. The draws happen whatever the level, so one seed at a larger loss loses a superset of the
datagrams (common random numbers) as long as the runs stay alike.

Staleness: the driver stamps a state when it reads it, ``READ_LEAD`` (1 us) before the controller takes
its clock, as the real loop does (read, then ``update(state, clock())``): a state last refreshed ``m``
ticks ago is ``m`` ms + 1 us old, so ``m = 5`` consecutive lost (or late) STATEs trip the controller's
5 ms stale-state limit (the hardware's comment: "five missed 1 kHz packets") and it latches damping;
``m = 4`` never do. With jitter ``D <= 4`` ms alone the newest state is never older than 4 ms.

Timing of one tick ``k`` (the lockstep of ``ServedSimulator.tick``): the board takes the commands due
by ``k`` and sends STATE ``k``; the driver reads (STATE ``k`` when it is not delayed); the controller
computes; the driver writes; the board takes the commands due by ``k`` (the answer to STATE ``k`` when
not delayed) and steps the physics one tick with its newest command. With no loss and no jitter every
STATE is read in its own tick and every COMMAND is applied in the tick it answers: the only change
from the direct loop is the protocol's resolution (encoder counts, f32 values).
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass, replace

import numpy as np

TICK = 0.001                                  # s: the boards' and the controller's 1 kHz cycle
READ_LEAD = 1e-6                              # s: the driver's read comes this much before the controller's clock
DRIVER_ADDRESS = ("127.0.0.1", 40000)         # where the driver's endpoint "is" (never bound)
LOSS_STREAM, JITTER_STREAM = 8, 9             # seed streams (gap.AXIS_IDS use 1-7 and 99)
STATE_DIRECTION, COMMAND_DIRECTION = 0, 1


@dataclass
class ChannelCounters:
    sent: int = 0
    lost: int = 0
    delivered: int = 0
    delayed: int = 0           # delivered at least one tick after the tick it was sent in
    delay_ticks: int = 0       # summed over the delivered datagrams


class LockstepChannel:
    """One direction of the network: seeded loss and a delay of whole ticks per datagram."""

    def __init__(self, *, loss: float = 0.0, max_delay_ticks: int = 0, seed: int = 0, direction: int = 0):
        if not 0.0 <= loss <= 1.0:
            raise ValueError(f"loss must be a probability in [0, 1], got {loss}")
        if int(max_delay_ticks) < 0:
            raise ValueError(f"max_delay_ticks must be >= 0, got {max_delay_ticks}")
        self.loss, self.max_delay_ticks = float(loss), int(max_delay_ticks)
        self._loss_draws = np.random.default_rng(np.random.SeedSequence([int(seed), LOSS_STREAM, direction]))
        self._delay_draws = np.random.default_rng(np.random.SeedSequence([int(seed), JITTER_STREAM, direction]))
        self._pending: list[tuple[int, int, int, bytes, tuple]] = []   # heap: (due, order, sent, data, sender)
        self._order = 0
        self.counters = ChannelCounters()

    def send(self, data: bytes, sender: tuple, tick: int) -> None:
        self.counters.sent += 1
        lost = self._loss_draws.random() < self.loss
        delay = min(int(self._delay_draws.random() * (self.max_delay_ticks + 1)), self.max_delay_ticks)
        if lost:
            self.counters.lost += 1
            return
        self._order += 1
        heapq.heappush(self._pending, (int(tick) + delay, self._order, int(tick), bytes(data), sender))

    def receive(self, tick: int) -> tuple[bytes, tuple] | None:
        """The next datagram due by ``tick`` (in the order they are due, then sent), or None."""
        if not self._pending or self._pending[0][0] > tick:
            return None
        due, _, sent, data, sender = heapq.heappop(self._pending)
        self.counters.delivered += 1
        self.counters.delayed += due > sent
        self.counters.delay_ticks += due - sent
        return data, sender

    def in_flight(self) -> int:
        return len(self._pending)


class LoopbackSocket:
    """The part of a UDP socket ``UdpEndpoint`` uses, over two lockstep channels (see the module)."""

    def __init__(self, address: tuple, outgoing: LockstepChannel, incoming: LockstepChannel, tick):
        self.address, self._outgoing, self._incoming, self._tick = tuple(address), outgoing, incoming, tick
        self.closed = False

    def sendto(self, data, peer) -> int:
        """Into the outgoing channel, whatever ``peer`` (an endpoint talks to its one peer)."""
        self._outgoing.send(bytes(data), self.address, self._tick())
        return len(data)

    def recvfrom(self, size: int):
        received = self._incoming.receive(self._tick())
        if received is None:
            raise BlockingIOError("no datagram due")
        data, sender = received
        return data[:size], sender

    def getsockname(self):
        return self.address

    def fileno(self) -> int:
        return -1

    def close(self) -> None:
        self.closed = True


class _BoardSim:
    """What the simulated board sees as its simulator: the gap engine's robot, stepped through the gap
    engine's actuators (delay line, lag) so that the network combines with the other axes."""

    def __init__(self, engine):
        self._engine = engine
        self._sim = engine.inner.sim

    def __getattr__(self, name):
        return getattr(self.__dict__["_sim"], name)

    def step(self, torque, n: int = 1, steps: int | None = None) -> None:
        count = steps if steps is not None else n
        if count != self._engine.inner.substeps:
            raise ValueError(f"the board steps {count} physics steps a tick, the engine {self._engine.inner.substeps}")
        self._engine.actuate(np.asarray(torque, dtype=float))


PROTOCOL_PAIR_GROUP = "hzd_protocol_pairs"
"""The entry-point group in which a driver package registers its robot's (driver, simulated board) pair:
``amber3m = amber_driver.lockstep:protocol_pair``. The function takes the board's simulator and
``engine``, ``clock``, ``state_timeout``, ``driver_address`` and returns (hardware, board, board address);
the core never imports a driver package."""


def protocol_pair(robot: str):
    """The registered (driver, board) factory of ``robot``; ValueError names the robots that have one."""
    from importlib.metadata import entry_points

    pairs = {entry.name: entry for entry in entry_points(group=PROTOCOL_PAIR_GROUP)}
    if robot not in pairs:
        raise ValueError(f"no driver protocol for robot {robot!r}; registered: {sorted(pairs)} "
                         f"(driver packages register one in the {PROTOCOL_PAIR_GROUP!r} entry-point group)")
    return pairs[robot].load()


class ProtocolLink:
    """The driver stack of ``engine``'s robot between the robot and the controller (see the module)."""

    def __init__(self, engine, *, robot: str, loss: float = 0.0, jitter: float = 0.0, seed: int = 0,
                 sensor=None, state_timeout: float | None = None):
        self.engine = engine
        self.tick = 0
        max_delay = int(round(jitter / TICK))
        self.to_driver = LockstepChannel(loss=loss, max_delay_ticks=max_delay, seed=seed, direction=STATE_DIRECTION)
        self.to_board = LockstepChannel(loss=loss, max_delay_ticks=max_delay, seed=seed, direction=COMMAND_DIRECTION)
        self._sensor = sensor              # callable(q, dq) -> (q, dq): the gap engine's sensor model
        self._last_sequence = None
        self._sensed = None
        board_sim = _BoardSim(engine)
        # The run's clock (simulated time), READ_LEAD early: the control loop reads the hardware *before* it
        # takes the clock for update(), so a state read m ticks ago is a little more than m periods old --
        # without this the float rounding of the simulated time would decide the tie at the 5 ms limit.
        # (Not below 0: the COMMAND header's timestamp is unsigned; only the state read at t = 0 is affected.)
        clock = lambda: max(engine.inner.time - READ_LEAD, 0.0)        # noqa: E731
        pair = protocol_pair(robot)
        self.hardware, self.board, board_address = pair(
            board_sim, engine=engine.inner, clock=clock, state_timeout=state_timeout, driver_address=DRIVER_ADDRESS)
        ticks = lambda: self.tick                # noqa: E731
        self.hardware.endpoint.use_transport(LoopbackSocket(DRIVER_ADDRESS, self.to_board, self.to_driver, ticks))
        self.board.endpoint.use_transport(LoopbackSocket(board_address, self.to_driver, self.to_board, ticks))
        self.hardware.activate()

    def read(self):
        """The tick's first half: the board sends STATE, the driver reads its newest (None before the first)."""
        self.board.receive_commands()
        self.board.send_state()
        state = self.hardware.read()
        if state is None or self._sensor is None:
            return state
        if state.sequence != self._last_sequence:      # a new packet: its sensor errors, held with it
            q, dq = self._sensor(state.q, state.dq)
            self._last_sequence, self._sensed = state.sequence, replace(state, q=q, dq=dq)
        return self._sensed

    def write(self, torque) -> None:
        """The tick's second half: the driver writes, the board takes what is due and steps one tick."""
        self.hardware.write(torque)
        self.board.receive_commands()
        self.board.step_physics()
        self.tick += 1

    def diagnostics(self) -> dict:
        """The driver's, the board's and the channels' counters (JSON-able)."""
        driver = self.hardware.diagnostics()
        board = self.board.endpoint.counters.as_dict()
        return {"driver": {k: v for k, v in driver.items() if isinstance(v, int | float | bool)
                           and not (isinstance(v, float) and not math.isfinite(v))},
                "board": board, "state_channel": self.to_driver.counters.__dict__.copy(),
                "command_channel": self.to_board.counters.__dict__.copy()}


def latch_survival(loss: float, ticks: int, run: int = 5) -> float:
    """Probability that ``ticks`` STATE datagrams, each lost independently with probability ``loss``, never
    lose ``run`` in a row: the survival the controller's stale-state latch alone allows (5 lost at 1 kHz trip
    the 5 ms limit, see the module), whatever the gait does. Exact (a Markov chain on the current run length).
    """
    if run < 1 or ticks < 0:
        raise ValueError("run must be >= 1 and ticks >= 0")
    alive = np.zeros(run)
    alive[0] = 1.0
    for _ in range(int(ticks)):
        lost = alive * loss
        alive = np.concatenate(([alive.sum() * (1.0 - loss)], lost[:-1]))
    return float(alive.sum())
