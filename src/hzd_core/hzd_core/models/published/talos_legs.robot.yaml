# TALOS's legs (PAL Robotics), from the published talos_reduced.urdf of example-robot-data, unchanged.
# The upper body (torso, arms, head) is locked at the URDF's zero angles and becomes part of the base:
# 12 leg joints, flat feet. The sole is the TSID/Crocoddyl TALOS foot: 0.21 m x 0.138 m around the
# sole link, its centre 5 mm behind it. The transmission (rotor inertia 1e-5 kg m^2 through 100:1, so
# 0.1 kg m^2 of armature on every joint) and the standing posture (the legs' "half_sitting") are those
# of the package's talos.srdf. Every other number is the URDF's or a default (docs/robots.md).
name: talos_legs
label: TALOS legs
family: flat_foot_3d
urdf: talos_reduced.urdf
base_link: base_link
legs:
  right: {hip_transverse: leg_right_1_joint, hip_frontal: leg_right_2_joint, hip_sagittal: leg_right_3_joint,
          knee: leg_right_4_joint, ankle_sagittal: leg_right_5_joint, ankle_frontal: leg_right_6_joint,
          sole_frame: right_sole_link}
  left: {hip_transverse: leg_left_1_joint, hip_frontal: leg_left_2_joint, hip_sagittal: leg_left_3_joint,
         knee: leg_left_4_joint, ankle_sagittal: leg_left_5_joint, ankle_frontal: leg_left_6_joint,
         sole_frame: left_sole_link}
sole: {length: 0.21, width: 0.138, forward: -0.005}
transmission: {gear_ratio: 100.0, rotor_inertia: 1.0e-5}
standing: {hip_sagittal: -0.411354, knee: 0.859395, ankle_sagittal: -0.448041}
# Simulated runs (hzd-evaluate): the joint PD and a post-impact blend over 10 % of the step. At the stack's
# 25 % blend the torque-only gait fell within 3-9 steps; at 10 % it walked 20 at kp 3000-8000.
controller: {kp: 5000.0, kd: 150.0, blend_fraction: 0.1}
