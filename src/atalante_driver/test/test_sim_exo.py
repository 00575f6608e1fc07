"""The simulated exoskeleton behind the bridge protocol, and the driver talking to it over loopback."""

import select
import threading
import time

import numpy as np
import pytest

from atalante_driver import protocol
from atalante_driver.hardware import AtalanteHardware
from atalante_driver.sim_exo import SimExo, main, parse_subject
from hzd_core.human import random_subjects
from hzd_core.models.atalante import build_model
from hzd_core.sim.flat_foot_mujoco import FlatFootMujocoSim
from hzd_core.udp import free_udp_port

MODEL = build_model()


@pytest.fixture
def bench(udp_socket):
    """(SimExo ticked by hand, the driver's socket, an intruder's socket)."""
    driver = udp_socket()
    intruder = udp_socket()
    exo = SimExo(FlatFootMujocoSim(MODEL), driver_port=driver.getsockname()[1]).open()
    yield exo, driver, intruder
    exo.close()


def send_command(exo, sender, sequence, currents, *, enable=True):
    packet = protocol.CommandPacket(sequence, 0, enable, 0, tuple(float(c) for c in currents))
    sender.sendto(protocol.encode_command(packet), exo.endpoint.local_address)


def wait_for_command(exo, sequence):
    for _ in range(400):
        exo.receive_commands()
        if exo._command is not None and exo._command.sequence == sequence:
            return
        time.sleep(0.002)
    raise AssertionError("the command never arrived")


def latest_state(driver) -> protocol.StatePacket:
    driver.setblocking(False)
    newest = None
    while True:
        try:
            data, _ = driver.recvfrom(2048)
        except BlockingIOError:
            break
        newest = protocol.decode_state(data)
    driver.settimeout(2.0)
    return newest


def test_state_packets_report_the_simulated_exoskeleton(bench):
    exo, driver, _ = bench
    exo.tick()
    packet = latest_state(driver)
    q = exo.sim.q
    assert packet.sequence == 1
    np.testing.assert_allclose(packet.base_pose, exo.sim.q[:6], atol=1e-3)     # one tick of motion since
    expected_counts = np.rint(MODEL.standing_configuration()[6:] * 524288 / (2 * np.pi))
    np.testing.assert_allclose(packet.encoder_counts, expected_counts, atol=1)
    assert packet.contact == (True, True)
    assert packet.status == protocol.Status.DISABLED                             # nothing commanded yet: info only
    assert q.shape == (18,)


def test_commanded_current_becomes_joint_torque_with_clamps(bench):
    exo, driver, _ = bench
    currents = np.full(12, 3.0)
    currents[3] = 100.0                                                          # far over the knee's 18 A
    send_command(exo, driver, 1, currents)
    wait_for_command(exo, 1)
    exo.tick()
    expected = np.minimum(currents, MODEL.actuator_array("max_current")) * MODEL.actuator_array("torque_per_amp")
    expected = np.minimum(expected, MODEL.actuator_array("torque"))
    np.testing.assert_allclose(exo.applied_torque, expected)
    exo.tick()
    packet = latest_state(driver)
    assert packet.status & protocol.Status.CURRENT_CLAMPED
    assert packet.drive_status[3] & protocol.DriveStatus.CURRENT_CLAMPED
    assert packet.drive_status[0] == protocol.DriveStatus.ENABLED
    assert packet.measured_current[3] == pytest.approx(18.0)


def test_watchdog_zeroes_the_current_when_commands_stop(bench):
    exo, driver, _ = bench
    send_command(exo, driver, 1, np.full(12, 2.0))
    wait_for_command(exo, 1)
    for _ in range(exo.watchdog_ticks):
        exo.tick()
    assert np.all(exo.applied_current == 2.0)          # still inside the watchdog window
    exo.tick()
    exo.tick()
    assert np.all(exo.applied_current == 0.0) and np.all(exo.applied_torque == 0.0)
    assert exo.watchdog_trips == 1
    assert latest_state(driver).status & protocol.Status.COMMAND_TIMEOUT
    send_command(exo, driver, 2, np.full(12, 2.0))     # commands resume: current resumes
    wait_for_command(exo, 2)
    exo.tick()
    assert np.all(exo.applied_current == 2.0)


def test_disabled_command_holds_zero_current(bench):
    exo, driver, _ = bench
    send_command(exo, driver, 1, np.full(12, 5.0), enable=False)
    wait_for_command(exo, 1)
    exo.tick()
    exo.tick()
    assert np.all(exo.applied_current == 0.0)
    assert latest_state(driver).status & protocol.Status.DISABLED


def test_bad_commands_are_dropped_and_counted(bench):
    exo, driver, intruder = bench
    send_command(exo, intruder, 1, np.full(12, 5.0))                       # foreign address
    good = protocol.encode_command(protocol.CommandPacket(5, 0, True, 0, (1.0,) * 12))
    for datagram in (good[:50], good[:-1] + bytes([good[-1] ^ 0xFF]), b"junk"):
        driver.sendto(datagram, exo.endpoint.local_address)
    driver.sendto(good, exo.endpoint.local_address)
    wait_for_command(exo, 5)
    send_command(exo, driver, 4, np.full(12, 9.0))                          # older than 5
    for _ in range(50):
        exo.receive_commands()
        if exo.endpoint.counters.dropped_out_of_order:
            break
        time.sleep(0.002)
    counters = exo.endpoint.counters
    assert (counters.dropped_foreign, counters.dropped_malformed, counters.dropped_checksum,
            counters.dropped_out_of_order, counters.received) == (1, 2, 1, 1, 1)
    exo.tick()
    np.testing.assert_allclose(exo.applied_current, 1.0)


def stand_through_the_driver(hardware, exo_thread, *, kp=3000.0, kd=60.0):
    """The controller side: joint PD to the standing posture, once per state, until the sim stops."""
    target = MODEL.standing_configuration()[6:]
    last_sequence = None
    while exo_thread.is_alive():
        readable, _, _ = select.select([hardware.fileno()], [], [], 0.05)
        if not readable:
            continue
        state = hardware.read()
        if state is None or state.sequence == last_sequence:
            continue
        last_sequence = state.sequence
        hardware.write(kp * (target - state.q[6:]) - kd * state.dq[6:])


@pytest.mark.parametrize("subject", [None, random_subjects(1, seed=52)[0]], ids=["empty", "subject"])
def test_driver_and_simulated_exoskeleton_stand_for_a_second_over_loopback(subject):
    """Real sockets both ways, lockstep: 1000 ticks of state -> PD -> current -> MuJoCo."""
    model = build_model(subject)
    driver_port = free_udp_port()
    exo = SimExo(FlatFootMujocoSim(model), driver_port=driver_port).open()
    hardware = AtalanteHardware(bridge_port=exo.endpoint.local_address[1], local_port=driver_port, model=model)
    hardware.configure()
    hardware.activate()
    thread = threading.Thread(target=exo.run, kwargs={"duration": 1.0, "realtime": False, "lockstep_timeout": 0.2})
    thread.start()
    try:
        stand_through_the_driver(hardware, thread)
    finally:
        thread.join()
        hardware.close()
        exo.close()
    summary = exo.summary()
    assert summary["ticks"] == 1000
    assert summary["commands_applied"] >= 950
    assert summary["com_height"] > 0.75
    assert exo.watchdog_trips == 0
    assert np.all(exo.sim.foot_contacts())
    for counters in (exo.endpoint.counters, hardware.counters()):
        assert counters.dropped_malformed == counters.dropped_checksum == counters.dropped_foreign == 0
    assert hardware.counters().received >= 950
    assert hardware.watchdog_commands <= 1          # at most the write before the first state
    # the joints hold the posture they were commanded to
    np.testing.assert_allclose(exo.sim.q[6:], model.standing_configuration()[6:], atol=0.03)


def test_subject_argument_parsing():
    assert parse_subject(None, None) is None
    assert parse_subject("1.8,80", None).mass == 80.0
    assert parse_subject("1.7,65,0.40,0.43", None).shank_length == 0.43
    assert parse_subject(None, 3) == random_subjects(1, seed=3)[0]
    for bad in ("1.8", "tall,80", "2.5,80"):
        with pytest.raises(ValueError):
            parse_subject(bad, None)


def test_command_line_refuses_a_bad_subject(capsys):
    assert main(["--subject", "2.5,80", "--duration", "0.01"]) == 2
    assert "height" in capsys.readouterr().err


def test_hold_until_command_keeps_the_exoskeleton_on_its_stand(udp_socket):
    driver = udp_socket()
    exo = SimExo(FlatFootMujocoSim(MODEL), driver_port=driver.getsockname()[1], hold_until_command=True).open()
    try:
        start = exo.sim.q
        send_command(exo, driver, 1, np.zeros(12), enable=False)       # a disabling command does not release it
        wait_for_command(exo, 1)
        for _ in range(200):
            exo.tick()
        np.testing.assert_array_equal(exo.sim.q, start)
        assert exo.held_ticks == 200 and exo.sim.time == 0.0
        send_command(exo, driver, 2, np.zeros(12))                     # the first enabled command does
        wait_for_command(exo, 2)
        for _ in range(200):
            exo.tick()
        assert exo.held_ticks == 200
        assert exo.sim.time == pytest.approx(0.2)
        assert exo.sim.q[2] < start[2] - 0.005                          # zero current: it starts to sag
    finally:
        exo.close()
