"""The flat-foot 3D family: floating-base bipeds on flat soles (the Atalante exoskeleton, a humanoid's legs).

The body-tree model (:mod:`.model`), its CasADi dynamics (:mod:`.symbolic`), robot files over a URDF
(:mod:`.robot_file`, :mod:`.robot`, :mod:`.urdf`) with the independent check on the original URDF
(:mod:`.urdf_check`), the gait NLP (:mod:`.gait`), the planner and gait library of a robot file
(:mod:`.planning`, :mod:`.library`) and the MuJoCo simulation (:mod:`.mujoco`). The packaged exoskeleton's own
code is in :mod:`hzd_core.atalante`.
"""
