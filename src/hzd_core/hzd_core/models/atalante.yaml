# Atalante-like lower-body exoskeleton (after Wandercraft's Atalante), 3D, flat feet.
#
# The single source of the exoskeleton's numbers: the Pinocchio/URDF model
# (hzd_core.atalante.model), the MuJoCo model (hzd_core.flat_foot.mujoco) and the
# motor-driver bridge (atalante_driver) are all generated from this file.
# No public model of Atalante exists. The only public hints (shared/reference/robots.md):
# total mass around 75 kg, thigh ~6.4 kg, shank ~4.2 kg, segment lengths ~0.415 m,
# adjustable femur/tibia for users 1.50-1.90 m, 12 actuated joints, flat feet.
# EVERY other number below is an ASSUMPTION chosen to be plausible; this file is the one
# place to change them.
#
# Conventions (SI units, radians):
#   * world: x forward, y left, z up; gravity along -z.
#   * q = (x, y, z, roll, pitch, yaw, 12 joints), nq = nv = 18, no quaternion.
#     x, y, z: position of the pelvis frame (midpoint between the two hip joint centres).
#     roll, pitch, yaw: pelvis orientation as a chain of revolute joints about the body's
#     x, then the rotated y, then the twice-rotated z axis (intrinsic X-Y'-Z''):
#     R_world_pelvis = Rx(roll) @ Ry(pitch) @ Rz(yaw); dq holds the Euler-angle RATES.
#     (Singular at pitch = +-pi/2, far from walking.)
#   * joint order: right leg then left leg, each
#     hip_sagittal, hip_frontal, hip_transverse, knee, ankle_sagittal, ankle_frontal.
#     The serial chain follows that order: pelvis -> hip_sagittal (about y) -> hip_frontal
#     (about x) -> hip_transverse (about z) -> thigh -> knee (about y) -> shank ->
#     ankle_sagittal (about y) -> ankle_frontal (about x) -> foot. The three hip axes
#     intersect at the hip centre, the two ankle axes at the ankle centre.
#   * both legs use the same joint axes (+x, +y, +z of the parent frame), so the sign
#     conventions are: sagittal joints positive = the distal segment rotates about +y,
#     i.e. hip positive = thigh swings BACKWARD (extension), knee positive = FLEXION,
#     ankle positive = toes DOWN (plantarflexion); frontal/transverse joints positive =
#     rotation about +x / +z, which is adduction / internal rotation for the RIGHT leg
#     and abduction / external rotation for the LEFT leg.
#   * with all coordinates zero the exoskeleton stands straight, soles flat, the pelvis
#     frame at z = thigh + shank + ankle_height above the soles.
#   * mirror symmetry: the left leg is the mirror image (y -> -y) of the right leg. The
#     relabelling R swaps the legs and negates the frontal/transverse joints and the
#     lateral base coordinates y, roll, yaw.
#   * leg geometry/inertia below is given for a generic leg with the lateral coordinate
#     `outward` (positive away from the body's midline): y = -outward (right), +outward (left).
#   * inertias are about the segment's COM, in the segment frame (axes of the frame at
#     the segment's proximal joint when all joints are zero), principal (diagonal).
name: atalante
gravity: 9.81

coordinates: [x, y, z, roll, pitch, yaw,
  right_hip_sagittal, right_hip_frontal, right_hip_transverse, right_knee, right_ankle_sagittal, right_ankle_frontal,
  left_hip_sagittal, left_hip_frontal, left_hip_transverse, left_knee, left_ankle_sagittal, left_ankle_frontal]
joint_types: [hip_sagittal, hip_frontal, hip_transverse, knee, ankle_sagittal, ankle_frontal]
legs: [right, left]

geometry:
  hip_half_width: 0.11          # ASSUMPTION: hip centre at y = -+0.11 m from the pelvis frame
  thigh_length: 0.415           # hip centre to knee axis (robots.md ~0.415), empty exoskeleton
  shank_length: 0.415           # knee axis to ankle centre (robots.md ~0.415), empty exoskeleton
  # The femur and tibia tubes adjust to the user (robots.md: users 1.50-1.90 m). ASSUMPTION:
  # adjustable range of each segment, wide enough for every subject hzd_core.human.random_subjects
  # draws (Winter's 0.245/0.246 x height, +-8 %); a subject's lengths outside it are refused.
  thigh_length_range: [0.33, 0.51]
  shank_length_range: [0.33, 0.51]
  ankle_height: 0.10            # ASSUMPTION: ankle centre above the sole plane
  sole:                         # ASSUMPTION: flat rectangular sole, in the foot frame
    length: 0.30                # along x
    width: 0.16                 # along y
    centre_forward: 0.05        # sole centre 5 cm ahead of the ankle centre
    thickness: 0.03             # sole plate (collision box height); the human sole rests on it

# Segment masses (kg), COMs (m, segment frame; `outward` is the signed lateral offset) and
# principal inertias about the COM (kg m^2). Totals: pelvis 39.6 + 2 x 17.7 = 75.0 kg.
segments:
  pelvis:            # ASSUMPTION: pelvis frame, trunk brace, backpack with battery and electronics
    mass: 39.6
    com: {forward: -0.06, outward: 0.0, up: 0.16}
    inertia: [1.45, 1.10, 0.95]
  hip_sagittal_link: # ASSUMPTION: bracket carrying the hip frontal motor
    mass: 2.0
    com: {forward: -0.02, outward: 0.06, up: 0.02}
    inertia: [0.006, 0.008, 0.006]
  hip_frontal_link:  # ASSUMPTION: bracket carrying the hip transverse motor
    mass: 2.2
    com: {forward: 0.0, outward: 0.07, up: -0.05}
    inertia: [0.008, 0.008, 0.005]
  thigh:             # robots.md ~6.4 kg incl. knee motor; COM fraction of the thigh length: ASSUMPTION
    mass: 6.4
    com_fraction: 0.40          # COM at 0.40 * thigh_length below the hip, on the leg axis
    com: {forward: 0.0, outward: 0.05, up: 0.0}
    inertia: [0.11, 0.11, 0.02]
  shank:             # robots.md ~4.2 kg incl. ankle motors; COM fraction: ASSUMPTION
    mass: 4.2
    com_fraction: 0.35
    com: {forward: 0.0, outward: 0.04, up: 0.0}
    inertia: [0.065, 0.065, 0.012]
  ankle_link:        # ASSUMPTION: ankle cross piece between the two ankle axes
    mass: 0.5
    com: {forward: 0.0, outward: 0.0, up: 0.0}
    inertia: [0.0005, 0.0005, 0.0005]
  foot:              # ASSUMPTION: foot plate with force sensing, COM over the sole centre
    mass: 2.4
    com: {forward: 0.05, outward: 0.0, up: -0.075}
    inertia: [0.006, 0.019, 0.023]

# Per joint type: range given for the RIGHT leg (the left range is the mirror image:
# unchanged for sagittal joints and the knee, [-hi, -lo] for frontal/transverse joints).
# ASSUMPTION: all numbers. Joint torque = gear_ratio * torque_constant * motor current
# (transmission efficiency taken as 1: ASSUMPTION). Armature = rotor_inertia * gear_ratio^2.
joints:
  hip_sagittal:   {range: [-1.80, 0.50], velocity: 5.0, torque: 200.0, gear_ratio: 120.0, torque_constant: 0.11,
                   max_current: 18.0, rotor_inertia: 4.0e-5}
  hip_frontal:    {range: [-0.50, 0.30], velocity: 3.0, torque: 200.0, gear_ratio: 120.0, torque_constant: 0.11,
                   max_current: 18.0, rotor_inertia: 4.0e-5}
  hip_transverse: {range: [-0.50, 0.50], velocity: 3.0, torque: 100.0, gear_ratio: 100.0, torque_constant: 0.08,
                   max_current: 15.0, rotor_inertia: 2.5e-5}
  knee:           {range: [0.00, 2.10], velocity: 6.0, torque: 250.0, gear_ratio: 120.0, torque_constant: 0.13,
                   max_current: 18.0, rotor_inertia: 4.0e-5}
  ankle_sagittal: {range: [-0.60, 0.50], velocity: 5.0, torque: 200.0, gear_ratio: 120.0, torque_constant: 0.11,
                   max_current: 18.0, rotor_inertia: 4.0e-5}
  ankle_frontal:  {range: [-0.35, 0.35], velocity: 3.0, torque: 100.0, gear_ratio: 100.0, torque_constant: 0.08,
                   max_current: 15.0, rotor_inertia: 2.5e-5}

# Low-level motor drivers (the EtherCAT-bridge the driver talks to). ASSUMPTION: all.
drivers:
  encoder_counts_per_rev: 524288      # 19-bit absolute encoder on the joint side
  current_rate_limit: 2.0             # A per 1 ms tick (host side), i.e. 2000 A/s
  command_watchdog: 0.05              # s without a command -> the drivers hold zero current
  state_watchdog: 0.05                # s without a state -> the host stops commanding
  period: 0.001                       # 1 kHz

contact:
  type: flat_foot
  stance_foot: right_sole
  swing_foot: left_sole
  friction_coefficient: 0.8           # ASSUMPTION: rubber sole on floor

# Suggested standing posture (knees slightly bent), used by tests and the simulator.
standing:
  knee: 0.10
  hip_sagittal: -0.05
  ankle_sagittal: -0.05
