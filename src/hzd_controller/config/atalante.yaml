# controller_node for the Atalante exoskeleton through its motor-driver bridge (UDP). Use:
#   controller_node --ros-args --params-file share/hzd_controller/config/atalante.yaml -p gait_file:=exo_gait.yaml
# The gains are the ones the simulated exoskeleton walked with (2000 / 45: 6 of 6 demo runs).
/**:
  ros__parameters:
    hardware: atalante_udp
    board_host: 127.0.0.1      # the motor-driver bridge (placeholder protocol: src/atalante_driver/PROTOCOL.md)
    board_port: 26000
    local_port: 26001
    period: 0.001
    kp: 2000.0
    kd: 45.0
    kd_damping: 10.0
    feedforward: true
    stale_timeout: 0.05        # s: the bridge's own state watchdog (atalante.yaml drivers.state_watchdog)
    realtime_priority: 50
    control_cpu: -1
