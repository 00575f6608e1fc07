# The AMBER-3M simulation stack: planner, recorder, the controller driving the MuJoCo AMBER-3M behind
# its motor-board UDP protocol (sim_board) on loopback. The controller walks gait_file (plan one with
# hzd-plan or request_gait first).
# ROS 2 YAML launch format (ros2 launch runs it on a full Jazzy install; on the PyPI path, hzd-launch).
# This stack's files use only these tags and attributes of the format, checked by tests/test_launch_files.py:
#   arg (name, default, description); include (file, arg); node (pkg, exec, name, namespace, param
#   [name/value or from], remap [from/to], args, output); substitutions $(var), $(env), $(find-pkg-share),
#   $(dirname).
launch:
- arg: {name: gait_file, description: "gait YAML the controller walks and the simulator starts from"}
- arg: {name: board_port, default: "25000", description: "UDP port of the simulated motor board"}
- arg: {name: local_port, default: "25001", description: "UDP port the controller receives STATE packets on"}
- arg: {name: terrain, default: flat, description: "flat | slope:DEG[@X] | step:HEIGHT@X | rough:AMP:SEED[@X]"}
- arg: {name: bag, default: bags/amber_sim, description: "folder of the recorded bag"}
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
    - {name: hardware, value: amber_udp}
    - {name: board_port, value: $(var board_port)}
    - {name: local_port, value: $(var local_port)}
    output: screen
- node:
    pkg: amber_driver
    exec: sim_board
    args: "--board-port $(var board_port) --driver-port $(var local_port) --initial-gait $(var gait_file) --terrain $(var terrain)"
    output: screen
