"""The two console entry points as real processes: sim_exo (UDP, 1 kHz) and driver_node (ROS 2, domain 51)."""

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from atalante_driver import protocol
from atalante_driver.hardware import AtalanteHardware
from atalante_driver.sim_exo import SimExo
from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.mujoco import FlatFootMujocoSim
from hzd_core.udp import free_udp_port

ROOT = Path(__file__).resolve().parents[3]
SOURCE_PATH = os.pathsep.join(str(ROOT / "src" / package) for package in ("hzd_core", "atalante_driver"))
# the source folders first, then the workspace's path (the node needs hzd_ros and the hardware plugins)
ENVIRONMENT = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (SOURCE_PATH, os.environ.get("PYTHONPATH")))),
                   ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="51")


@pytest.mark.parametrize(("options", "says"), [
    (["--subject", "1.75"], "a subject is HEIGHT,MASS[,THIGH,SHANK], got 1 numbers in '1.75'"),
    (["--subject", "3.5,66"], "height = 3.5 is outside 1.5..1.9 m (the exoskeleton's fit range)"),
    (["--initial-gait", "/nonexistent/gait.yaml"], "No such file or directory: '/nonexistent/gait.yaml'"),
])
def test_an_exoskeleton_it_cannot_build_is_refused_in_one_line(options, says):
    result = subprocess.run([sys.executable, "-m", "atalante_driver.sim_exo", "--bridge-port", "0", *options],
                            capture_output=True, text=True, env=ENVIRONMENT, timeout=120)
    assert result.returncode == 2, result.stderr
    assert result.stdout == ""                               # refused before it listens
    (line,) = result.stderr.strip().splitlines()
    assert line.startswith("sim_exo: ") and line.endswith(says), line


def test_sim_exo_process_serves_states_and_reports_a_summary(tmp_path):
    driver_port = free_udp_port()
    summary_file = tmp_path / "summary.json"
    process = subprocess.Popen(
        [sys.executable, "-m", "atalante_driver.sim_exo", "--bridge-port", "0", "--driver-port", str(driver_port),
         "--random-subject", "51", "--duration", "0.5", "--summary", str(summary_file)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENVIRONMENT)
    try:
        banner = process.stdout.readline().strip()
        assert banner.startswith("sim_exo listening on 127.0.0.1:")
        hardware = AtalanteHardware(bridge_port=int(banner.rsplit(":", 1)[1]), local_port=driver_port)
        hardware.configure()
        sequences = set()
        while process.poll() is None:
            state = hardware.read()
            if state is not None:
                sequences.add(state.sequence)
            time.sleep(0.001)
        hardware.close()
        output, _ = process.communicate(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0
    summary = json.loads(summary_file.read_text())
    assert summary["ticks"] == 500
    assert "SUMMARY " in output
    assert len(sequences) > 50                        # states kept arriving (the reader polls at ~1 kHz)
    assert summary["counters"]["sent"] == 500


def test_driver_node_process_autostarts_publishes_and_stops_on_sigint():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState

    model = build_model()
    driver_port = free_udp_port()
    exo = SimExo(FlatFootMujocoSim(model), driver_port=driver_port, hold_until_command=True).open()
    stop = threading.Event()
    exo_thread = threading.Thread(target=exo.run, kwargs={"realtime": True, "should_stop": stop.is_set})
    exo_thread.start()
    process = subprocess.Popen(
        [sys.executable, "-m", "atalante_driver.node", "--ros-args", "-p", "autostart:=true",
         "-p", f"bridge_port:={exo.endpoint.local_address[1]}", "-p", f"local_port:={driver_port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=ENVIRONMENT)
    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=51)
    probe = rclpy.create_node("atalante_process_probe", context=context)
    received = []
    probe.create_subscription(JointState, "/joint_states", received.append, 10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(probe)
    try:
        give_up = time.monotonic() + 20.0
        while not received and time.monotonic() < give_up and process.poll() is None:
            executor.spin_once(timeout_sec=0.1)
        assert received, "no /joint_states from the driver node"
        assert len(received[-1].name) == 12
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=10)
        assert process.returncode == 0, output
        assert "listening on 127.0.0.1" in output
        assert exo.endpoint.counters.dropped_foreign == exo.endpoint.counters.dropped_malformed == 0
        assert exo._command is not None and not exo._command.enable       # it said goodbye with zero current
        assert protocol.Status.DISABLED & exo.status()
    finally:
        if process.poll() is None:
            process.kill()
        probe.destroy_node()
        rclpy.shutdown(context=context)
        stop.set()
        exo_thread.join(timeout=5)
        exo.close()
