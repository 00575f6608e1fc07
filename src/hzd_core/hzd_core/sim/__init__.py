"""Simulation of the robots.

Modules are imported explicitly (``from hzd_core.sim.planar_mujoco import PlanarMujocoSim``) so that
importing this package never pulls in a physics engine a user does not need.

* ``terrain``: flat / sloped / stepped / rough ground profiles (pure numpy), also as MJCF geoms;
* ``planar_mujoco``: AMBER-3M in MuJoCo, generated from ``models/amber3m.yaml``;
* ``flat_foot_mujoco``: the Atalante exoskeleton in MuJoCo.
"""
