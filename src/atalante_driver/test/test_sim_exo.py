"""The simulated exoskeleton behind the bridge protocol, and the driver talking to it over loopback."""

import dataclasses
import select
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from flat_foot_biped import NAME, write_biped
from walker_robot import NAME as WALKER
from walker_robot import write_robot

import hzd_core
from atalante_driver import protocol
from atalante_driver.hardware import AtalanteHardware, create
from atalante_driver.sim_exo import SimExo, build_sim, main, parse_arguments, parse_subject
from atalante_driver.transmission import Transmission
from hzd_core import robots
from hzd_core.atalante.gaits import standing_gait
from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim
from hzd_core.hardware import HardwareSettings
from hzd_core.human import random_subjects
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


def stand_through_the_driver(hardware, exo_thread, *, kp=3000.0, kd=60.0, model=MODEL):
    """The controller side: joint PD to ``model``'s standing posture, once per state, until the sim stops."""
    target = model.standing_configuration()[6:]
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


# ---------------------------------------------------------------------- a flat-foot robot file's robot
@pytest.fixture(scope="module")
def strider_file(tmp_path_factory):
    """tests/flat_foot_biped.py's robot file in a folder, its derived parameter files there too; the robot is
    registered by the first test that loads it (as sim_exo does) and unregistered at the end."""
    folder = tmp_path_factory.mktemp("strider")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("HZD_CACHE_DIR", str(folder / "cache"))
        yield write_biped(folder / "robot")
    robots.unregister(NAME)


def strider_gait(model_file=None):
    """What atalante_udp reads of a gait of the robot file's robot: its robot, model file and (no) wearer."""
    return SimpleNamespace(robot=NAME, model_file=model_file, targets={})


def test_sim_exo_simulates_a_robot_files_biped_and_the_driver_stands_it(strider_file):
    """The strider behind the bridge (sim_exo --robot-file) and atalante_udp driving it: real sockets both ways,
    lockstep, 1000 ticks of state -> PD -> current -> MuJoCo at the robot file's gains."""
    sim = build_sim(parse_arguments(["--robot-file", str(strider_file)]))
    robot = robots.robot(NAME)
    assert sim.model.name == NAME and sim.model.coordinates == robot.build_model().coordinates
    driver_port = free_udp_port()
    exo = SimExo(sim, driver_port=driver_port).open()
    hardware = create(HardwareSettings(peer_port=exo.endpoint.local_address[1], local_port=driver_port,
                                       model_file=str(robot.model_file), gait=strider_gait()))
    model = hardware.model
    assert model.name == NAME and tuple(hardware.coordinate_names) == model.coordinates
    # the default drives: the joint torque as the current setpoint, the current limit at the torque limit
    assert np.all(hardware.transmission.torque_per_amp == 1.0)
    np.testing.assert_array_equal(hardware.transmission.max_current, model.actuator_array("torque"))
    hardware.configure()
    hardware.activate()
    thread = threading.Thread(target=exo.run, kwargs={"duration": 1.0, "realtime": False, "lockstep_timeout": 0.2})
    thread.start()
    try:
        stand_through_the_driver(hardware, thread, kp=1000.0, kd=50.0, model=model)
    finally:
        thread.join()
        hardware.close()
        exo.close()
    summary = exo.summary()
    assert summary["robot"] == NAME and summary["ticks"] == 1000 and summary["commands_applied"] >= 950
    assert exo.watchdog_trips == 0 and np.all(exo.sim.foot_contacts())
    np.testing.assert_allclose(exo.sim.q[6:], model.standing_configuration()[6:], atol=0.03)
    assert exo.sim.q[2] > 0.95 * model.standing_configuration()[2]


def test_the_control_process_builds_the_robot_files_model_without_its_registration(strider_file):
    """The controller creates its hardware in a control process of its own, where nothing loaded the robot file:
    atalante_udp builds the robot from the model file the controller gives."""
    build_sim(parse_arguments(["--robot-file", str(strider_file)]))          # registered, as in the node's process
    robot = robots.robot(NAME)
    registered = create(HardwareSettings(model_file=str(robot.model_file), gait=strider_gait())).model
    robots.unregister(NAME)
    try:
        unregistered = create(HardwareSettings(model_file=str(robot.model_file), gait=strider_gait())).model
    finally:
        robots.register(robot)
    assert unregistered == registered and unregistered.name == NAME


def test_atalante_udp_refuses_a_robot_of_another_family():
    with pytest.raises(ValueError, match="atalante_udp drives flat-foot 3D robots; the gait's robot 'amber3m' is a "
                                         "planar point-foot one"):
        create(HardwareSettings(gait=SimpleNamespace(robot="amber3m", model_file=None, targets={})))


def test_the_protocol_refuses_a_robot_of_another_joint_count():
    ten = dataclasses.replace(MODEL, actuated=MODEL.actuated[:10], actuators=MODEL.actuators[:10])
    with pytest.raises(ValueError, match="^the Atalante protocol carries 12 joints; robot 'atalante' has 10 ") as error:
        Transmission.from_model(ten)
    assert "\n" not in str(error.value)


def refusal(capsys, *arguments) -> str:
    """sim_exo's command line that must refuse: exit status 2 and one line on stderr, nothing served."""
    assert main(["--bridge-port", "0", "--duration", "0.01", *arguments]) == 2
    output = capsys.readouterr()
    assert output.out == ""
    (line,) = output.err.strip().splitlines()
    assert line.startswith("sim_exo: ")
    return line


def test_sim_exo_refuses_what_a_robot_file_cannot_be_given(strider_file, tmp_path, capsys):
    line = refusal(capsys, "--robot-file", str(strider_file), "--subject", "1.75,70")
    assert "a robot file's robot carries no wearer" in line
    exoskeleton_gait = standing_gait().save(tmp_path / "standing.yaml")
    line = refusal(capsys, "--robot-file", str(strider_file), "--initial-gait", str(exoskeleton_gait))
    assert f"{exoskeleton_gait}: the gait is for robot 'atalante', this simulator's is {NAME!r}" in line
    planar = write_robot(tmp_path / "planar")
    try:
        line = refusal(capsys, "--robot-file", str(planar))
    finally:
        robots.unregister(WALKER)
    assert f"{planar}: family: sim_exo simulates flat-foot 3D robots" in line
    bolt = Path(hzd_core.__file__).parent / "models" / "published" / "bolt.robot.yaml"
    try:
        line = refusal(capsys, "--robot-file", str(bolt))
    finally:
        robots.unregister("bolt")
    assert "'bolt' is a point-foot 3D one (no simulated board has it)" in line      # six joints, not twelve
