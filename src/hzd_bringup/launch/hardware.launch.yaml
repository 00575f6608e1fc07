# Bring-up on a robot: the planner, the recorder and the controller driving the real motor boards (or
# bridge) at board_host:board_port. The controller starts unconfigured (autostart false): configure and
# activate it through its lifecycle services once the robot is held and the e-stop is in reach.
# Read docs/hardware.md first.
# ROS 2 YAML launch format (ros2 launch runs it on a full Jazzy install; on the PyPI path, hzd-launch).
# This stack's files use only these tags and attributes of the format, checked by tests/test_launch_files.py:
#   arg (name, default, description); include (file, arg); node (pkg, exec, name, namespace, param
#   [name/value or from], remap [from/to], args, output); substitutions $(var), $(env), $(find-pkg-share),
#   $(dirname).
launch:
- arg: {name: gait_file, description: "gait YAML to walk"}
- arg: {name: hardware, default: amber_udp, description: "hardware plugin (amber_udp, atalante_udp, ...)"}
- arg: {name: board_host, default: 192.168.1.10, description: "address of the motor board or bridge"}
- arg: {name: board_port, default: "25000", description: "its UDP port"}
- arg: {name: local_port, default: "25001", description: "UDP port the STATE packets come to"}
- arg: {name: namespace, default: "", description: "the robot's namespace (its tf frames are prefixed with it)"}
- arg: {name: bag, default: bags/hardware, description: "folder of the recorded bag"}
- include:
    file: $(dirname)/planning_and_logging.launch.yaml
    arg:
    - {name: bag, value: $(var bag)}
- node:
    pkg: hzd_controller
    exec: controller_node
    name: controller
    namespace: $(var namespace)
    param:
    - {name: gait_file, value: $(var gait_file)}
    - {name: hardware, value: $(var hardware)}
    - {name: board_host, value: $(var board_host)}
    - {name: board_port, value: $(var board_port)}
    - {name: local_port, value: $(var local_port)}
    - {name: autostart, value: "false"}
    output: screen
