# ODRI Bolt (Open Dynamic Robot Initiative), from the published bolt.urdf of example-robot-data, unchanged:
# a 1.25 kg biped on point feet, hip abduction, hip flexion and knee per leg. The URDF's limits are
# placeholders (+-10 rad, 1000 N m, 1000 rad/s), so they are given here. ASSUMPTIONS: the ODRI actuator's
# torque (12 A through 0.025 N m/A and 9:1, 2.7 N m) and a 30 rad/s joint speed; the ranges; the knees bent
# backward (hip flexion 0.3 rad, knee -0.6 rad standing) and never straighter than 0.2 rad (a gait planned to
# a straight knee lands on it, and the foot placement then has no reach: 9-41 steps of 60 at 11 nodes);
# steps of 0.2-0.5 s; no rotor inertia (the URDF has none, so the independent check on it sees the same
# mass matrix).
# Exact outputs: the joints are the Bezier polynomial at every node (the base's rotation about the stance
# point collocated), so the controller's reference is the verified orbit, velocities included.
name: bolt
label: ODRI Bolt
family: point_foot_3d
urdf: bolt.urdf
base_link: base_link
legs:
  right: {hip_frontal: FR_HAA, hip_sagittal: FR_HFE, knee: FR_KFE, sole_frame: FR_FOOT}
  left: {hip_frontal: FL_HAA, hip_sagittal: FL_HFE, knee: FL_KFE, sole_frame: FL_FOOT}
limits:
  FR_HAA: {position: [-0.5, 0.5], velocity: 30.0, torque: 2.7}
  FL_HAA: {position: [-0.5, 0.5], velocity: 30.0, torque: 2.7}
  FR_HFE: {position: [-1.5, 1.5], velocity: 30.0, torque: 2.7}
  FL_HFE: {position: [-1.5, 1.5], velocity: 30.0, torque: 2.7}
  FR_KFE: {position: [-2.8, -0.2], velocity: 30.0, torque: 2.7}
  FL_KFE: {position: [-2.8, -0.2], velocity: 30.0, torque: 2.7}
standing: {hip_sagittal: 0.3, knee: -0.6}
friction_coefficient: 0.8
optimization_bounds:
  step_time: [0.2, 0.5]
  speed: [0.05, 0.6]
  step_length: [0.03, 0.2]
  default_step_length: 0.1
  default_step_duration: 0.3
  swing_clearance: 0.02
  min_foot_separation: 0.12
  base_height: [0.2, 0.5]
  base_tilt: 0.15
  min_impact_speed: 0.02
  max_impact_speed: 0.3
  max_landing_slide: 0.2
  min_lift_off_speed: 0.05
  # the swing point 1 cm sin(pi tau) off the floor at least: with no such bound the optimum grazed the floor
  # just after lift-off, and the simulated foot struck it at 11-26 N (more than the robot's weight) every step
  swing_arc: 0.01
  torque_reference: 1.0
  output_constraint: exact
# A joint PD soft enough for 2.7 N m actuators on 0.2 m links (the feed-forward torques carry the gait); the
# joints then track a planned step to 1e-3 rad in MuJoCo. Point feet leave the orbit unstable however well the
# joints track it, so the controller balances (hzd_core.control.point_foot_balance): the stance leg holds the
# base's planned roll, pitch and height, the swing foot goes where the plan puts it over the stance point, moved
# by the pendulum's foot placement at 1.2 x the deadbeat gain (1.0 walks 9-60 steps of 60, 1.2 and 1.4 the
# gaits of w2 <= 1e-3 60, pushed 0.1 m/s either way too: benchmarks/bench_point_foot_balance.py).
# (The balance's lift-off fade is its post-impact filter: no blend_fraction.)
controller:
  kp: 30.0
  kd: 0.5
  balance: {placement_gain: 1.2}
