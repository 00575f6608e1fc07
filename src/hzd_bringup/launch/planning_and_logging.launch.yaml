# The planner (plan_gait action and service) and the MCAP recorder of every topic.
# ROS 2 YAML launch format (ros2 launch runs it on a full Jazzy install; on the PyPI path, hzd-launch).
# This stack's files use only these tags and attributes of the format, checked by tests/test_launch_files.py:
#   arg (name, default, description); include (file, arg); node (pkg, exec, name, namespace, param
#   [name/value or from], remap [from/to], args, output); substitutions $(var), $(env), $(find-pkg-share),
#   $(dirname).
launch:
- arg: {name: bag, default: bags/run, description: "folder of the recorded bag (rosbag2 layout)"}
- node:
    pkg: hzd_planner
    exec: planner_node
    name: planner
    output: screen
- node:
    pkg: hzd_logging
    exec: recorder
    args: "-a -o $(var bag)"
    output: screen
