"""The planar point-foot family: sagittal-plane bipeds on point feet (x, z, pitch and the leg joints).

One home for everything the family's robots share, whichever robot it is (AMBER-3M and RABBIT are parameter
files, a robot file brings its own URDF): the model (:mod:`.model`), its URDF check (:mod:`.urdf`), robot
files (:mod:`.robot_file`), the gait NLP (:mod:`.gait`), the planner (:mod:`.planning`, :mod:`.metrics`), the
gait library (:mod:`.library`) and the MuJoCo simulation (:mod:`.mujoco`). The generic layers around it:
:mod:`hzd_core.trajopt` (collocation, IPOPT), :mod:`hzd_core.sim`, :mod:`hzd_core.evaluation`.
"""
