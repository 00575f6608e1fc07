"""kill -9 of the controller's ROS process: its control process disables the drives and exits.

The board is played by this test over real UDP on 127.0.0.1 (STATE at 1 kHz, commands read back);
the controller runs the real amber_udp driver in its control process. After SIGKILL of the ROS
process (the parent), the control process must see its parent go, send the disabling zero-current
command, stop commanding and exit; nothing may keep an ENABLE going.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import threading
import time

from support import REPO, python_module, ros_environment

from amber_driver import protocol
from amber_driver.transmission import Transmission

GAIT = REPO / "docs" / "results" / "gaits" / "amber3m_w1_1_w2_1.yaml"


def board_states(board: socket.socket, driver_port: int, stop: threading.Event, answering: list) -> None:
    """STATE packets at about 1 kHz in the gait's standing pose (the robot does not move: no physics),
    answering the newest command read (``answering``: its [session, sequence]), as a board must."""
    transmission = Transmission.from_file()
    sequence = 0
    while not stop.is_set():
        sequence += 1
        packet = protocol.StatePacket(
            sequence=sequence, timestamp_us=sequence * 1000,
            encoder_counts=tuple(int(c) for c in transmission.joint_angle_to_counts((0.2, 0.3, -0.1, 0.4))),
            encoder_velocity=(0, 0, 0, 0), boom_x=0.0, boom_z=0.85, boom_pitch_counts=0, boom_dx=0.0,
            boom_dz=0.0, boom_dpitch=0.0, contact_bits=protocol.contact_bits(True, False), status=0,
            boot_nonce=1, session_echo=answering[0], command_echo=answering[1])
        board.sendto(protocol.encode_state(packet), ("127.0.0.1", driver_port))
        time.sleep(0.001)


def control_process_of(pid: int) -> int:
    """The spawned control process among the node's children (not multiprocessing's resource tracker)."""
    result = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True)
    children = [int(child) for child in result.stdout.split()]
    spawned = [child for child in children
               if "resource_tracker" not in open(f"/proc/{child}/cmdline").read().replace("\0", " ")]
    assert len(spawned) == 1, children
    return spawned[0]


def test_killing_the_ros_process_disables_the_drives_and_ends_the_control_process(tmp_path):
    board = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    board.bind(("127.0.0.1", 0))
    board.settimeout(0.5)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        driver_port = probe.getsockname()[1]
    controller = subprocess.Popen(
        python_module("hzd_controller.node", "--ros-args", "-p", f"gait_file:={GAIT}",
                      "-p", f"board_port:={board.getsockname()[1]}", "-p", f"local_port:={driver_port}",
                      "-p", "stale_timeout:=0.05"),
        env=ros_environment(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    stop, answering = threading.Event(), [0, 0]
    sender = threading.Thread(target=board_states, args=(board, driver_port, stop, answering), daemon=True)
    sender.start()
    try:
        enabled = 0
        deadline = time.monotonic() + 60
        while enabled < 200 and time.monotonic() < deadline:      # the controller drives the "board"
            try:
                data, _ = board.recvfrom(2048)
            except TimeoutError:
                continue
            command = protocol.decode_command(data)
            answering[:] = command.session, command.sequence
            enabled += command.enable
        assert enabled >= 200, "the controller never enabled the drives"
        control = control_process_of(controller.pid)
        os.kill(controller.pid, signal.SIGKILL)
        controller.wait(timeout=10)

        flags, silent = [], False
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline:
            try:
                data, _ = board.recvfrom(2048)
            except TimeoutError:
                silent = True                     # nothing more is commanded
                break
            flags.append(protocol.decode_command(data).enable)
        assert silent, "commands kept coming after the ROS process was killed"
        assert flags and not flags[-1], f"the last command was not the disabling one ({len(flags)} after the kill)"
        time.sleep(1.0)
        assert not os.path.exists(f"/proc/{control}") or open(f"/proc/{control}/stat").read().split()[2] == "Z", \
            "the control process outlived its parent"
    finally:
        stop.set()
        sender.join(2)
        if controller.poll() is None:
            controller.kill()
        try:
            os.killpg(controller.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        board.close()
