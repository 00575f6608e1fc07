"""A robot's board played by hand against its hardware interface, over a real UDP socket on 127.0.0.1: what
every robot's hardware tests do the same way. The played board's socket sends the STATE packets of the
robot's protocol; these read what the hardware made of them and what it sent back.

Waits are bounded by a count of reads or by a socket timeout that only bounds a hang: a slower machine
waits longer, it never loses a race against a deadline.
"""

from __future__ import annotations

import socket
import time

import pytest

DATAGRAM = 2048          # bytes to receive: more than any packet of any protocol


def read_state(hardware, accept=lambda state: True, *, reads: int = 1000, interval: float = 0.001):
    """The first state ``hardware.read()`` returns that ``accept`` takes, reading every ``interval`` s;
    AssertionError when none came in ``reads`` reads."""
    for _ in range(reads):
        state = hardware.read()
        if state is not None and accept(state):
            return state
        time.sleep(interval)
    raise AssertionError(f"no new state arrived in {reads} reads")


def receive_command(board: socket.socket, protocol):
    """The next COMMAND the hardware sent the played board, decoded by ``protocol`` (its module)."""
    data, _ = board.recvfrom(DATAGRAM)
    return protocol.decode_command(data)


def assert_nothing_received(board: socket.socket, wait: float = 0.1) -> None:
    """Nothing reaches the played board within ``wait`` s; its socket's timeout is kept."""
    timeout = board.gettimeout()
    board.settimeout(wait)
    try:
        with pytest.raises(socket.timeout):
            board.recvfrom(DATAGRAM)
    finally:
        board.settimeout(timeout)
