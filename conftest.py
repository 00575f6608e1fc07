"""Fixtures every test folder shares: real UDP sockets on 127.0.0.1 (no test sends anywhere else); and the
skip policy (tests/skip_policy.py: a skip whose reason tests/skip_allowlist.txt does not name fails)."""

import socket

import pytest

pytest_plugins = ("skip_policy",)


@pytest.fixture
def free_udp_port():
    """Returns a port the OS just handed out on 127.0.0.1 (closed again: the caller binds it next)."""

    def pick() -> int:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            return probe.getsockname()[1]

    return pick


@pytest.fixture
def udp_socket():
    """A plain UDP socket on 127.0.0.1 for playing the peer (or an intruder) by hand; closed after the test."""
    sockets = []

    def make(timeout: float = 2.0) -> socket.socket:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(timeout)
        sockets.append(sock)
        return sock

    yield make
    for sock in sockets:
        sock.close()
