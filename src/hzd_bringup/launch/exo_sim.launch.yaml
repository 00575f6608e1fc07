# The Atalante exoskeleton simulation stack: planner, recorder, the controller driving the MuJoCo
# exoskeleton behind its motor-driver bridge protocol (sim_exo) on loopback, with the exoskeleton's gains
# and the bridge's 50 ms state watchdog as the stale-state limit.
# ROS 2 YAML launch format (ros2 launch runs it on a full Jazzy install; on the PyPI path, hzd-launch).
# This stack's files use only these tags and attributes of the format, checked by tests/test_launch_files.py:
#   arg (name, default, description); include (file, arg); node (pkg, exec, name, namespace, param
#   [name/value or from], remap [from/to], args, output); substitutions $(var), $(env), $(find-pkg-share),
#   $(dirname).
launch:
- arg: {name: gait_file, description: "gait YAML the controller walks and the simulator starts from"}
- arg: {name: bridge_port, default: "26000", description: "UDP port of the simulated motor-driver bridge"}
- arg: {name: local_port, default: "26001", description: "UDP port the controller receives STATE packets on"}
- arg: {name: kp, default: "2000.0", description: "joint position gain, N m/rad"}
- arg: {name: kd, default: "45.0", description: "joint velocity gain, N m s/rad"}
- arg: {name: bag, default: bags/exo_sim, description: "folder of the recorded bag"}
- include:
    file: $(dirname)/planning_and_logging.launch.yaml
    arg:
    - {name: bag, value: $(var bag)}
- node:
    pkg: hzd_controller
    exec: controller_node
    name: controller
    param:
    - {name: gait_file, value: $(var gait_file)}
    - {name: hardware, value: atalante_udp}
    - {name: board_port, value: $(var bridge_port)}
    - {name: local_port, value: $(var local_port)}
    - {name: kp, value: $(var kp)}
    - {name: kd, value: $(var kd)}
    - {name: stale_timeout, value: "0.05"}
    output: screen
- node:
    pkg: atalante_driver
    exec: sim_exo
    args: "--bridge-port $(var bridge_port) --driver-port $(var local_port) --initial-gait $(var gait_file) --hold-until-command"
    output: screen
