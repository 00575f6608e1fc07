"""The reality gap's network axis (``hzd_core.evaluation.network``): the real driver protocol in lockstep.

The channel and the loopback socket are tested on their own (and fuzzed with hypothesis through the
real ``UdpEndpoint`` and decoders); the link between the MuJoCo robot and the controller on a few
steps of the committed torque-only gait (docs/results/gaits).
"""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import committed_file

pytest.importorskip("mujoco")
pytest.importorskip("amber_driver")

from amber_driver import protocol  # noqa: E402
from hzd_core.evaluation import evaluate_gait  # noqa: E402
from hzd_core.evaluation.engines import MujocoEngine  # noqa: E402
from hzd_core.evaluation.gap import AXES, GapEngine, Mismatch, axis_mismatch, axis_protocol, evaluate_gap  # noqa: E402
from hzd_core.evaluation.network import DRIVER_ADDRESS, LockstepChannel, LoopbackSocket  # noqa: E402
from hzd_core.gait import Gait  # noqa: E402
from hzd_core.sim.terrain import Terrain  # noqa: E402
from hzd_core.udp import UdpEndpoint  # noqa: E402

GAITS = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits"
TORQUE_GAIT = GAITS / "amber3m_w1_1_w2_0.yaml"
ATALANTE_GAIT = (Path(__file__).resolve().parents[3] / "docs" / "results" / "atalante" / "gaits"
                 / "atalante_subject0_w1_1_w2_0.001.yaml")
BOARD = ("127.0.0.1", 25000)


@pytest.fixture(scope="module")
def gait():
    return Gait.load(committed_file(TORQUE_GAIT))


def _summary(result):
    summary = result.summary()
    summary.pop("wall_time")
    return summary


def _same_run(a, b):
    assert _summary(a) == _summary(b)
    assert len(a.records) == len(b.records)
    for x, y in zip(a.records, b.records, strict=True):
        assert x.duration == y.duration and x.torque_squared == y.torque_squared
        assert np.array_equal(x.samples, y.samples)


def _state_datagram(sequence: int, counts=(1, 2, 3, 4)) -> bytes:
    return protocol.encode_state(protocol.StatePacket(
        sequence=sequence, timestamp_us=1000 * sequence, encoder_counts=counts, encoder_velocity=(0, 0, 0, 0),
        boom_x=0.1, boom_z=0.8, boom_pitch_counts=5, boom_dx=0.0, boom_dz=0.0, boom_dpitch=0.0, contact_bits=1,
        status=0))


# ---------------------------------------------------------------------- the channel
def test_a_perfect_channel_delivers_every_datagram_in_its_own_tick():
    channel = LockstepChannel()
    for tick in range(5):
        channel.send(b"x%d" % tick, BOARD, tick)
        assert channel.receive(tick) == (b"x%d" % tick, BOARD)
        assert channel.receive(tick) is None
    assert channel.counters.delivered == 5 and channel.counters.lost == 0 and channel.counters.delayed == 0


def test_loss_and_delay_are_seeded_bounded_and_a_larger_loss_loses_a_superset():
    def run(loss, max_delay, seed):
        channel = LockstepChannel(loss=loss, max_delay_ticks=max_delay, seed=seed)
        arrivals = {}
        for tick in range(3000):
            channel.send(tick.to_bytes(4, "little"), BOARD, tick)
            while (got := channel.receive(tick)) is not None:
                arrivals[int.from_bytes(got[0], "little")] = tick
        return channel, arrivals

    channel, arrivals = run(0.1, 3, seed=4)
    assert abs(channel.counters.lost / 3000 - 0.1) < 0.02
    delays = np.array([arrived - sent for sent, arrived in arrivals.items()])
    assert delays.min() == 0 and delays.max() == 3 and set(np.bincount(delays)) != {0}
    assert np.all(np.abs(np.bincount(delays) / len(delays) - 0.25) < 0.04)      # uniform on 0..3 ticks
    assert run(0.1, 3, seed=4)[1] == arrivals                                 # deterministic per seed
    assert run(0.1, 3, seed=5)[1] != arrivals
    lost_small = set(range(3000)) - set(run(0.05, 0, seed=4)[1])
    lost_large = set(range(3000)) - set(run(0.2, 0, seed=4)[1])
    assert lost_small < lost_large                                            # common random numbers
    with pytest.raises(ValueError):
        LockstepChannel(loss=1.5)


def test_jitter_reorders_and_the_real_endpoint_drops_the_late_ones():
    tick = [0]
    to_driver, to_board = LockstepChannel(max_delay_ticks=3, seed=1), LockstepChannel()
    board = LoopbackSocket(BOARD, to_driver, to_board, lambda: tick[0])
    endpoint = UdpEndpoint(local_host=DRIVER_ADDRESS[0], local_port=DRIVER_ADDRESS[1], peer_host=BOARD[0],
                           peer_port=BOARD[1], decode=protocol.decode_state)
    endpoint.use_transport(LoopbackSocket(DRIVER_ADDRESS, to_board, to_driver, lambda: tick[0]))
    accepted = []
    for tick[0] in range(1, 400):
        board.sendto(_state_datagram(tick[0]), DRIVER_ADDRESS)
        packet = endpoint.poll()
        if packet is not None:
            accepted.append(packet.sequence)
    assert accepted == sorted(accepted) and len(set(accepted)) == len(accepted)
    counters = endpoint.counters
    assert counters.dropped_out_of_order > 0
    assert counters.received + counters.dropped_out_of_order == to_driver.counters.delivered
    assert counters.received == len(accepted) + counters.superseded


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(["valid", "flip", "cut", "junk", "foreign"]), st.integers(0, 2**32 - 1),
                          st.binary(max_size=120)), max_size=40),
       st.floats(0.0, 0.9), st.integers(0, 4), st.integers(0, 2**16))
def test_fuzz_any_datagrams_through_the_channel_and_the_real_endpoint(sends, loss, max_delay, seed):
    """Whatever arrives -- valid, corrupted, cut, junk, foreign, late -- the endpoint never raises, accepts only
    valid packets that were sent, in increasing order, and every delivered datagram is counted once."""
    tick = [0]
    to_driver, to_board = LockstepChannel(loss=loss, max_delay_ticks=max_delay, seed=seed), LockstepChannel()
    board = LoopbackSocket(BOARD, to_driver, to_board, lambda: tick[0])
    stranger = LoopbackSocket(("127.0.0.1", 1), to_driver, to_board, lambda: tick[0])
    endpoint = UdpEndpoint(local_host=DRIVER_ADDRESS[0], local_port=DRIVER_ADDRESS[1], peer_host=BOARD[0],
                           peer_port=BOARD[1], decode=protocol.decode_state)
    endpoint.use_transport(LoopbackSocket(DRIVER_ADDRESS, to_board, to_driver, lambda: tick[0]))
    sent_valid, accepted = {}, []
    for tick[0], (kind, sequence, junk) in enumerate(sends):
        datagram = _state_datagram(sequence)
        if kind == "valid":
            sent_valid[sequence] = datagram
        elif kind == "flip":
            datagram = bytes([datagram[0] ^ 0xFF]) + datagram[1:] if not junk else \
                datagram[:-1] + bytes([datagram[-1] ^ (junk[0] | 1)])
        elif kind == "cut":
            datagram = datagram[:len(junk) % len(datagram)]
        elif kind == "junk":
            datagram = junk
        (stranger if kind == "foreign" else board).sendto(datagram, DRIVER_ADDRESS)
        packet = endpoint.poll()
        if packet is not None:
            accepted.append(packet)
    for tick[0] in range(len(sends), len(sends) + max_delay + 1):     # let everything in flight arrive
        packet = endpoint.poll()
        if packet is not None:
            accepted.append(packet)
    assert to_driver.in_flight() == 0
    for packet in accepted:
        assert protocol.encode_state(packet) == sent_valid[packet.sequence]
    c = endpoint.counters
    assert c.received + c.dropped_malformed + c.dropped_checksum + c.dropped_out_of_order + c.dropped_foreign \
        == to_driver.counters.delivered
    assert to_driver.counters.delivered + to_driver.counters.lost == to_driver.counters.sent == len(sends)


def _answering_state(sequence: int, boot: int, session: int, command: int) -> bytes:
    return protocol.encode_state(protocol.StatePacket(
        sequence=sequence % 2**32, timestamp_us=1000 * sequence, encoder_counts=(1, 2, 3, 4),
        encoder_velocity=(0, 0, 0, 0), boom_x=0.1, boom_z=0.8, boom_pitch_counts=5, boom_dx=0.0, boom_dz=0.0,
        boom_dpitch=0.0, contact_bits=1, status=0, boot_nonce=boot, session_echo=session,
        command_echo=command % 2**32))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.tuples(st.sampled_from(["replay", "forged", "other_boot", "no_echo", "restart", "quiet"]),
                          st.integers(0, 2**32 - 1), st.booleans()), min_size=1, max_size=120),
       st.floats(0.0, 0.3), st.integers(0, 2**16))
def test_fuzz_nonces_and_echoes_never_let_a_replay_or_a_forgery_take_the_stream(attacks, loss, seed):
    """A board that answers every command (its STATEs lost at random) and, each tick, one attack from its
    own address: a captured STATE replayed, a forged one numbered far ahead, another boot's, one echoing
    nothing, any boot and echo numbers; now and then the board restarts (a new boot nonce). The endpoint
    never takes an attack, takes every real STATE that arrives, and counts every datagram once."""
    from hzd_core.udp import ANSWER_WINDOW

    tick = [0]
    to_driver, to_board = LockstepChannel(loss=loss, seed=seed), LockstepChannel()
    board = LoopbackSocket(BOARD, to_driver, to_board, lambda: tick[0])
    endpoint = UdpEndpoint(local_host=DRIVER_ADDRESS[0], local_port=DRIVER_ADDRESS[1], peer_host=BOARD[0],
                           peer_port=BOARD[1], decode=protocol.decode_state)
    endpoint.use_transport(LoopbackSocket(DRIVER_ADDRESS, to_board, to_driver, lambda: tick[0]))
    boot, sequence, captured, real_taken = 0x5EED, 1000, [], False
    real_delivered = 0
    for tick[0], (kind, number, attack_first) in enumerate(attacks, start=1):
        endpoint.send(b"command", tick[0])                  # the driver's command of this tick
        if kind == "restart" and real_taken:
            boot, sequence = boot + 1 + number % 1000, number % 100    # a new boot nonce, a low numbering
        sequence += 1
        real = _answering_state(sequence, boot, endpoint.nonce, tick[0])
        captured.append(real)
        attack = None
        if real_taken:
            if kind == "replay" and len(captured) > ANSWER_WINDOW + 1:
                attack = captured[number % (len(captured) - ANSWER_WINDOW - 1)]
            elif kind == "forged":                           # far ahead, echoing a command long gone
                attack = _answering_state(sequence + 1 + number % 2**31, boot, endpoint.nonce,
                                          tick[0] - ANSWER_WINDOW - 1 - number % 1000)
            elif kind == "other_boot":
                attack = _answering_state(number, boot ^ 0xFFFF, endpoint.nonce ^ (number | 1), number)
            elif kind == "no_echo":
                attack = _answering_state(sequence + number % 2**31, boot, 0, 0)
        for datagram in ([attack, real] if attack_first else [real, attack]):
            if datagram is not None:
                lost_before = to_driver.counters.lost
                board.sendto(datagram, DRIVER_ADDRESS)
                real_delivered += datagram is real and to_driver.counters.lost == lost_before
        received_before = endpoint.counters.received
        packet = endpoint.poll()
        if packet is not None:
            assert protocol.encode_state(packet) == real           # only the real STATE, never an attack
            real_taken = True
        assert endpoint.counters.received - received_before <= 1
    c = endpoint.counters
    assert c.received == real_delivered                             # every real STATE that arrived was taken
    assert c.received + c.dropped_out_of_order + c.dropped_stale == to_driver.counters.delivered


# ---------------------------------------------------------------------- the link in the closed loop
def test_zero_loss_and_jitter_reproduce_the_nominal_evaluation_exactly(gait):
    nominal = evaluate_gait(gait, terrain="flat", steps=3, engine="mujoco", safety=False)
    run = evaluate_gap(gait, Mismatch(loss=0.0, jitter=0.0), seed=5, steps=3)
    _same_run(nominal, run)
    assert run.network is None                        # no loss, no jitter: the direct loop, not the protocol
    assert axis_protocol("loss", 0.1) is None and axis_protocol("protocol", 1.0) is True
    assert axis_mismatch("protocol", 1.0).is_zero and AXES["protocol"] == ((1.0,), False)


def test_a_perfect_network_applies_each_command_in_the_tick_it_answers(gait):
    engine = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(), 0, protocol=True)
    link, board, hardware = engine.link, engine.link.board, engine.link.hardware
    rng = np.random.default_rng(0)
    for tick in range(20):
        state = engine.read_state()
        q, _, _ = engine.inner.state()
        assert state.sequence == tick + 1 and state.stamp == pytest.approx(engine.time, abs=2e-6)
        assert np.allclose(state.q[3:], q[3:], atol=hardware.transmission.counts_to_joint_angle(1))   # encoders
        torque = rng.uniform(-3.0, 3.0, 4)
        engine.advance(torque)
        assert np.allclose(board.applied_torque, torque, rtol=1e-6, atol=1e-6)     # f32 currents on the wire
        assert board._command.state_sequence == tick + 1                          # the answer to this STATE
    assert link.tick == 20 and hardware.watchdog_commands == 0
    assert link.to_driver.counters.delivered == 20 and link.to_board.counters.delayed == 0


def test_the_protocol_path_walks_like_the_direct_loop_and_is_deterministic(gait):
    nominal = evaluate_gait(gait, terrain="flat", steps=3, engine="mujoco", safety=False)
    lossless = evaluate_gap(gait, Mismatch(), steps=3, protocol=True)
    assert lossless.walked and lossless.steps == nominal.steps
    for a, b in zip(nominal.records, lossless.records, strict=True):
        assert abs(a.duration - b.duration) <= 0.0025            # encoder counts, f32: within a few ticks
    assert lossless.network["state_channel"]["lost"] == 0 and lossless.network["driver"]["watchdog_commands"] == 0
    first = evaluate_gap(gait, "loss=0.1,jitter=0.002", seed=3, steps=3)
    _same_run(first, evaluate_gap(gait, "loss=0.1,jitter=0.002", seed=3, steps=3))
    other = evaluate_gap(gait, "loss=0.1,jitter=0.002", seed=4, steps=3)
    assert _summary(first) != _summary(other)
    assert first.network["state_channel"]["lost"] > 0 and first.network["driver"]["dropped_out_of_order"] > 0


def test_five_lost_states_in_a_row_latch_the_controller_and_the_watchdog_disables(gait):
    engine = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(), 0, protocol=True)
    link = engine.link
    for _ in range(5):
        engine.read_state()
        engine.advance(np.ones(4))
    link.to_driver.loss = 1.0                # the board goes silent (every STATE lost)
    ages = []
    for _ in range(7):
        state = engine.read_state()
        ages.append(engine.time - state.stamp)
        engine.advance(np.ones(4))
    assert ages[3] < 0.005 < ages[4]                  # four lost: 4 ms old; five lost: just over the limit
    assert link.hardware.watchdog_commands >= 1       # the driver sends the disabling command ...
    assert not link.board._command.enable and np.all(link.board.applied_torque == 0.0)   # ... the board obeys
    # in the closed loop, the controller latches damping on a stale state: the run ends there
    run = evaluate_gap(gait, "loss=0.5", seed=0, steps=30)
    assert not run.walked and run.failure.startswith("controller damping: stale state")


def test_atalante_runs_through_its_own_protocol():
    exo = Gait.load(committed_file(ATALANTE_GAIT))
    run = evaluate_gap(exo, Mismatch(), steps=1, protocol=True)
    assert run.steps == 1 and run.network["state_channel"]["lost"] == 0
    assert run.network["driver"]["watchdog_commands"] == 0 and run.network["driver"]["received"] > 100


def test_the_latch_alone_survival_matches_the_channel():
    from hzd_core.evaluation.network import latch_survival

    assert latch_survival(0.0, 10000) == 1.0 and latch_survival(0.3, 4) == pytest.approx(1.0)
    assert latch_survival(0.5, 5) == pytest.approx(1 - 0.5 ** 5)
    trials, ticks, survived = 400, 2000, 0
    for seed in range(trials):
        channel = LockstepChannel(loss=0.2, seed=seed)
        run = 0
        for tick in range(ticks):
            channel.send(b"s", BOARD, tick)
            run = 0 if channel.receive(tick) is not None else run + 1
            if run == 5:
                break
        survived += run < 5
    expected = latch_survival(0.2, ticks)
    assert abs(survived / trials - expected) < 3 * np.sqrt(expected * (1 - expected) / trials) + 0.01


def test_the_driver_takes_the_controllers_stale_limit(gait):
    default = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(), 0, protocol=True)
    assert default.link.hardware.state_timeout == 0.005            # AMBER's driver default (five packets)
    relaxed = GapEngine(MujocoEngine(gait, Terrain.flat()), Mismatch(), 0, protocol=True, state_timeout=0.02)
    assert relaxed.link.hardware.state_timeout == 0.02
    run = evaluate_gap(gait, "loss=0.5", seed=0, steps=2, controller_options={"stale_timeout": 0.05})
    assert run.failure == "" or not run.failure.startswith("controller damping: stale state")


def test_the_study_runs_the_network_axes_and_reports_them(tmp_path):
    committed_file(TORQUE_GAIT)
    from hzd_core.evaluation.gap import GapConfig
    from hzd_core.evaluation.gap_study import run_gap_study

    config = GapConfig(gaits=(str(TORQUE_GAIT),), axes=("protocol", "loss"), seeds=1, steps=1, poincare=False)
    report = run_gap_study(tmp_path, config, log=lambda _: None)
    gait = report["gaits"][0]
    assert gait["protocol_lossless"]["walked"] and gait["protocol_lossless"]["network"]["states_lost"] == 0
    assert gait["network_all"]["n"] == len(AXES["loss"][0]) and gait["overall_random"] is None
    text = (tmp_path / "gap.md").read_text()
    assert "loss against the stale-state latch alone" in text and "Network (loss and jitter) pooled" in text
    assert "Pooled per gait: plausible" not in text            # no mechanical axes in this study



def test_use_transport_closes_the_os_socket_and_keeps_the_endpoints_checks():
    """The public hook the lockstep channel uses: the OS socket goes, decoding, order and counters stay."""
    to_driver, to_board = LockstepChannel(), LockstepChannel()
    board = LoopbackSocket(BOARD, to_driver, to_board, lambda: 1)
    endpoint = UdpEndpoint(local_host=DRIVER_ADDRESS[0], local_port=0, peer_host=BOARD[0], peer_port=BOARD[1],
                           decode=protocol.decode_state).open()
    os_socket = endpoint._socket
    endpoint.use_transport(LoopbackSocket(DRIVER_ADDRESS, to_board, to_driver, lambda: 1))
    assert os_socket.fileno() == -1                                     # closed
    board.sendto(b"junk", DRIVER_ADDRESS)
    board.sendto(_state_datagram(7), DRIVER_ADDRESS)
    packet = endpoint.poll()
    assert packet is not None and packet.sequence == 7
    assert endpoint.counters.dropped_malformed == 1 and endpoint.counters.received == 1
