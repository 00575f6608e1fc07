"""A single-producer, single-consumer ring of control samples in shared memory.

The control process writes one record per tick (no allocation, no lock, no system call: a few numpy
slice stores); the ROS process reads the records it has not seen yet and publishes them. This is
how the 1 kHz loop stays out of the ROS process's GIL (realtime_tools' RealtimePublisher keeps
ros2_control's update loop apart from publishing the same way, with a lock-free hand-over).

Layout: a header of two 8-byte counters (records written, reserved) then ``capacity`` records of
``width`` float64 each: ``[stamp, steps, has_state, q (n), dq (n), position (m), velocity (m),
torque (m)]``. The producer fills slot ``written % capacity`` and only then increments ``written``
(x86 keeps the order of stores, and both counters are aligned 8-byte words). A reader that falls
more than ``capacity`` records behind loses the oldest ones and counts them; a record the producer
may have been rewriting while it was copied is discarded the same way, never returned torn.
"""

from __future__ import annotations

from dataclasses import dataclass
from multiprocessing import shared_memory

import numpy as np

HEADER_WORDS = 2
FIXED_FIELDS = 3          # stamp, steps, has_state


@dataclass(frozen=True)
class Sample:
    """One tick as the ROS side sees it (robot frame, actuated order)."""

    stamp: float
    steps: int
    q: np.ndarray | None          # None when the tick had no state
    dq: np.ndarray | None
    position: np.ndarray
    velocity: np.ndarray
    torque: np.ndarray


class SampleRing:
    """Create with :meth:`create` (owner, unlinks on close) or :meth:`attach` (by name)."""

    def __init__(self, memory: shared_memory.SharedMemory, coordinates: int, joints: int, capacity: int,
                 owner: bool):
        self._memory = memory
        self.coordinates, self.joints, self.capacity = int(coordinates), int(joints), int(capacity)
        self.width = FIXED_FIELDS + 2 * self.coordinates + 3 * self.joints
        self._header = np.ndarray((HEADER_WORDS,), dtype=np.uint64, buffer=memory.buf)
        self._records = np.ndarray((self.capacity, self.width), dtype=np.float64, buffer=memory.buf,
                                   offset=HEADER_WORDS * 8)
        self._owner = owner
        self._read = 0            # consumer's position (records)
        self.lost = 0             # records the consumer never saw (overwritten before it read them)
        n, m = self.coordinates, self.joints
        start = FIXED_FIELDS
        self._q = slice(start, start + n)
        self._dq = slice(start + n, start + 2 * n)
        self._position = slice(start + 2 * n, start + 2 * n + m)
        self._velocity = slice(start + 2 * n + m, start + 2 * n + 2 * m)
        self._torque = slice(start + 2 * n + 2 * m, start + 2 * n + 3 * m)

    @classmethod
    def size_for(cls, coordinates: int, joints: int, capacity: int) -> int:
        return 8 * (HEADER_WORDS + capacity * (FIXED_FIELDS + 2 * coordinates + 3 * joints))

    @classmethod
    def create(cls, coordinates: int, joints: int, capacity: int = 4096) -> SampleRing:
        if capacity < 2:
            raise ValueError(f"a ring needs at least 2 records, got {capacity}")
        memory = shared_memory.SharedMemory(create=True, size=cls.size_for(coordinates, joints, capacity))
        ring = cls(memory, coordinates, joints, capacity, owner=True)
        ring._header[:] = 0
        return ring

    @classmethod
    def attach(cls, name: str, coordinates: int, joints: int, capacity: int) -> SampleRing:
        # The owner (the ROS process) unlinks it. A process started by multiprocessing shares the
        # owner's resource tracker, so attaching registers nothing new that could unlink it early.
        memory = shared_memory.SharedMemory(name=name)
        return cls(memory, coordinates, joints, capacity, owner=False)

    @property
    def name(self) -> str:
        return self._memory.name

    @property
    def written(self) -> int:
        return int(self._header[0])

    def close(self) -> None:
        # numpy views must go before the buffer can be released
        self._header = self._records = None
        self._memory.close()
        if self._owner:
            try:
                self._memory.unlink()
            except FileNotFoundError:
                pass

    # ------------------------------------------------------------------ producer (the control loop)
    def producer_buffers(self) -> tuple[np.ndarray, np.ndarray]:
        """(header, records): the views a producer in another language writes through, in this layout
        (``hzd_core.native``'s compiled tick; the same order of stores as ``write``)."""
        return self._header, self._records

    def write(self, info) -> None:
        """Store one ``ControlInfo`` (the controller's tick result)."""
        written = int(self._header[0])
        record = self._records[written % self.capacity]
        record[0] = info.stamp
        record[1] = info.steps
        state = info.state
        if state is not None and len(state.q) == self.coordinates and len(state.dq) == self.coordinates:
            record[2] = 1.0
            record[self._q] = state.q
            record[self._dq] = state.dq
        else:
            record[2] = 0.0
        record[self._position] = info.position
        record[self._velocity] = info.velocity
        record[self._torque] = info.torque
        self._header[0] = written + 1

    # ------------------------------------------------------------------ consumer (the ROS side)
    def read_new(self, limit: int | None = None) -> list[Sample]:
        """The records written since the last call, oldest first (at most ``limit``)."""
        written = int(self._header[0])
        oldest_kept = written - self.capacity + 1     # the slot being rewritten next is not safe to read
        if self._read < oldest_kept:
            self.lost += oldest_kept - self._read
            self._read = oldest_kept
        end = written if limit is None else min(written, self._read + limit)
        if end <= self._read:
            return []
        indices = np.arange(self._read, end) % self.capacity
        block = self._records[indices]                 # a copy
        # The producer may have lapped us while we copied: drop what it may have overwritten.
        safe_from = int(self._header[0]) - self.capacity + 1
        skip = max(0, safe_from - self._read)
        self.lost += min(skip, len(block))
        self._read = end
        return [self._sample(row) for row in block[skip:]]

    def _sample(self, row: np.ndarray) -> Sample:
        has_state = row[2] != 0.0
        return Sample(
            stamp=float(row[0]), steps=int(row[1]),
            q=row[self._q] if has_state else None, dq=row[self._dq] if has_state else None,
            position=row[self._position], velocity=row[self._velocity], torque=row[self._torque],
        )
