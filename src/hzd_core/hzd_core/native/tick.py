"""``NativeTick``: one ``hzd_tick`` call does what ``ControlLoop._tick`` does in Python (read with
``state_wait``, controller update, write, and the sample into the shared-memory ring).

The loop around it (deadlines, sleep-then-spin, statistics, phase alignment) stays Python: a tick is
one ctypes call that holds the GIL for its ~10 us, and nothing else in the control process runs then.
A tick that waits for a late state (``state_wait``, 0.5 ms at most by default) holds it while it waits,
too: the control process's request thread answers that much later, and a packet can only come from
another process (the board always is one; the tests send theirs from a child process).
"""

from __future__ import annotations

import ctypes

import numpy as np

from hzd_core.native import layout, library


class NativeTick:
    """Binds a compiled driver, a compiled controller and (optionally) a sample ring into one tick.

    ``driver`` needs ``.pointer`` (``hzd_driver *``), ``controller`` is a ``NativeController``; ``ring``
    anything with ``producer_buffers() -> (header uint64 array, records float64 array)`` in SampleRing's
    layout, or None."""

    def __init__(self, driver, controller, *, period: float, state_wait: float = 0.0, ring=None):
        self._lib = library()
        self.driver, self.controller, self.ring = driver, controller, ring
        context = layout.TickContext()
        context.driver = driver.pointer
        context.controller = controller.pointer
        context.period = float(period)
        context.state_wait = float(state_wait)
        if ring is not None:
            header, records = ring.producer_buffers()
            if header.dtype != np.uint64 or records.dtype != np.float64 or not records.flags.c_contiguous:
                raise ValueError("the ring's buffers are not in SampleRing's layout")
            self._buffers = (header, records)                      # keep them alive while C writes into them
            context.ring_header = header.ctypes.data_as(ctypes.POINTER(ctypes.c_uint64))
            context.ring_records = records.ctypes.data_as(ctypes.POINTER(ctypes.c_double))
            context.ring_capacity, context.ring_width = records.shape
        self._context = context
        self._reference = ctypes.byref(context)
        self._call = self._lib.hzd_tick

    def __call__(self) -> int:
        """One tick: 0, or a negative ``hzd_tick.h`` error (then see ``error_text``; the controller damps)."""
        return self._call(self._reference)

    @property
    def phase_seconds(self):
        """(read, update, write, sink) of the last tick, s."""
        return self._context.phase_seconds

    @property
    def error_text(self) -> str:
        return self._context.error_text.decode(errors="replace")

    @property
    def state_waits(self) -> int:
        return int(self._context.state_waits)

    @property
    def state_waits_answered(self) -> int:
        return int(self._context.state_waits_answered)

    @property
    def torque(self) -> np.ndarray:
        return np.array(self._context.torque[: self.controller.tracker.joint_count])
