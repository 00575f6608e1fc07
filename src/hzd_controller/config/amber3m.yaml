# controller_node for AMBER-3M on its motor boards (UDP). Use:
#   controller_node --ros-args --params-file share/hzd_controller/config/amber3m.yaml -p gait_file:=gait.yaml
# `ros2 param describe /controller <name>` tells each parameter's meaning and range. Only kp, kd and
# kd_damping change at runtime; everything else is read-only (restart the node).
/**:
  ros__parameters:
    hardware: amber_udp
    board_host: 127.0.0.1      # the motor board (placeholder protocol: src/amber_driver/PROTOCOL.md)
    board_port: 25000
    local_port: 25001
    period: 0.001              # s: 1 kHz
    kp: 200.0                  # N m/rad  (joint bandwidth 15-20 rad/s on AMBER's reflected inertia)
    kd: 20.0                   # N m s/rad
    kd_damping: 10.0           # N m s/rad in the safe damping mode
    feedforward: true
    stale_timeout: 0.005       # s: older state -> damping, and the driver disables the drives
    blend_fraction: 0.25
    filter_reference: actual
    initial_stance: right
    realtime_priority: 50      # SCHED_FIFO for the loop thread where allowed (CAP_SYS_NICE)
    control_cpu: -1            # pin the control process to a CPU (-1: not pinned)
