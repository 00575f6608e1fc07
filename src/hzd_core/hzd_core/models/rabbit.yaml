# RABBIT, the five-link planar point-foot biped of the French CNRS ROBEA project (LAG Grenoble), on a
# radial boom that keeps it in the sagittal plane.
#
# The single source of the robot's numbers, in the schema of amber3m.yaml (the same conventions, below);
# the CasADi dynamics, the Pinocchio/URDF model and the MuJoCo simulation are all generated from it by the
# planar-biped code (hzd_core.planar.model.PlanarBipedModel, hzd_core.planar.mujoco).
#
# Sources:
#   [W07] E. R. Westervelt, J. W. Grizzle, C. Chevallereau, J. H. Choi, B. Morris, "Feedback Control of
#         Dynamic Bipedal Robot Locomotion", CRC Press 2007, Table 6.3 (RABBIT's parameters). Read here
#         through a third-party transcription of that table (a public MATLAB parameter file, "RabbitParam":
#         MT 12, Mf 6.8, Mt 3.2, lT 0.63, lf 0.4, lt 0.4, IT 1.33, If 0.47, It 0.2, pMT 0.24, pMf 0.11,
#         pMt 0.24 "from joint origin", gear ratio 50, rotor inertia 3.32e-4); the book itself was not
#         at hand: UNVERIFIED against the printed table.
#   [C03] C. Chevallereau et al., "RABBIT: a testbed for advanced control theory", IEEE Control Systems
#         Magazine 23(5), 2003. Not at hand. A brief quoting "Table 6.3 as commonly quoted" gave other
#         COM positions (torso 0.2 m, femur 0.163 m, tibia 0.128 m); they disagree with the transcription
#         of [W07] above and could not be checked, so they are NOT used (change com_* here to use them).
# Values marked ASSUMPTION have no source at hand.
#
# Conventions (SI units, radians; as amber3m.yaml):
#   * planar motion in the x-z plane, every rotation about +y;
#   * the floating base is the torso, its frame placed AT THE HIP JOINT (both hips share one axis);
#     q = (x, z, pitch, q_hipR, q_kneeR, q_hipL, q_kneeL);
#   * pitch: torso pitch, positive = leaning forward; hip angle: femur relative to torso, positive swings
#     the femur backward; knee angle: tibia relative to femur, positive = flexion;
#   * with all angles zero the robot stands straight, feet 0.8 m below the hip;
#   * the right leg is the stance leg of the single domain; the reset relabels legs.
name: rabbit
coordinates: [x, z, pitch, q_hipR, q_kneeR, q_hipL, q_kneeL]
actuated: [q_hipR, q_kneeR, q_hipL, q_kneeL]
gravity: 9.81

torso:
  mass: 12.0             # [W07]
  length: 0.625          # [W07] (0.63 in the transcription); enters the drawing only, not the dynamics
  com_above_hip: 0.24    # [W07] pMT, measured from the hip
  inertia_yy: 1.33       # [W07] about the COM

thigh:                   # the femur, one per leg
  mass: 6.8              # [W07]
  length: 0.4            # [W07] hip to knee
  com_below_hip: 0.11    # [W07] pMf
  inertia_yy: 0.47       # [W07] about the COM

shin:                    # the tibia, one per leg
  mass: 3.2              # [W07]
  length: 0.4            # [W07] knee to point foot
  com_below_knee: 0.24   # [W07] pMt
  inertia_yy: 0.20       # [W07] about the COM

transmission:
  gear_ratio: 50.0       # [W07]
  rotor_inertia: 3.32e-4 # kg m^2, motor side [W07]; reflected ng^2 * Ir = 0.83 kg m^2 per actuated joint, as armature
  # No encoder / current data: RABBIT has no UDP board in this stack (those keys are AMBER's hardware only).

limits:
  # Joint ranges: ASSUMPTION (wide enough for walking; hips as AMBER's model file, knees flexing only).
  position:
    q_hipR: [-1.6, 1.6]
    q_kneeR: [0.0, 1.6]
    q_hipL: [-1.6, 1.6]
    q_kneeL: [0.0, 1.6]
  velocity: 8.0          # rad/s at the joint. ASSUMPTION
  # N m at the joint. ASSUMPTION: about 150 N m is quoted for RABBIT's geared motors in secondary sources;
  # [C03] (the primary source) was not at hand to check it.
  torque: 150.0

# No `safety` section: AMBER's hardware clamps are its controller's; the gait NLP and the controller skip
# a missing section.

# Collocation nodes of a request that names none (AMBER's 21 when left out). At 21 the Bezier outputs of
# the (1, 1) gait are 1.003e-3 rad off the node trajectory and the 0.4 m/s speed gait's 1.33e-3, over the
# 1e-3 the planner holds them to; at 25 they are 5.8e-4 and 7.7e-4 (the (1, 1) solve: 47 iterations, not 41).
num_nodes: 25

# Bounds of the gait optimisation. ASSUMPTION, all of them: chosen like AMBER's (amber3m.yaml), scaled to
# RABBIT's heavier, faster legs; none is published for RABBIT.
optimization_bounds:
  knee: [0.17453292519943295, 1.3962634015985130]   # 10..80 deg
  joint_velocity: [-5.0, 5.0]
  stance_grf: [-800.0, 800.0]
  friction_coefficient: 0.6
  step_time: [0.3, 1.2]
  hip_forward_velocity: [0.3, 1.2]
  pitch: [-0.05, 0.3]
  swing_clearance: 0.03
  swing_margin: 0.005
  min_normal_force_fraction: 0.2

contact:
  type: point
  stance_foot: right_foot
  swing_foot: left_foot

# The shape of the initial guess of the gait NLP (no published RABBIT gait is used). ASSUMPTION: a
# 0.4 m step in 0.6 s; pd_gains as AMBER's (the controller's joint-level defaults).
reference_gait:
  step_duration: 0.6
  p_hip_range: [-0.2, 0.2]
  bezier_degree: 5
  pd_gains: {kp: 400.0, kd: 4.0}
