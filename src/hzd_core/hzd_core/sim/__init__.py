"""Simulation shared by the robots: ground profiles and simulated hardware served over UDP.

Each family's MuJoCo simulation is in its own folder (:mod:`hzd_core.planar.mujoco`,
:mod:`hzd_core.flat_foot.mujoco`). Modules are imported explicitly so that importing this package never pulls
in a physics engine a user does not need.

* ``terrain``: flat / sloped / stepped / rough ground profiles (pure numpy), also as MJCF geoms;
* ``served``: the 1 kHz UDP loop of a simulated board (AMBER-3M's) or drives (the exoskeleton's).
"""
