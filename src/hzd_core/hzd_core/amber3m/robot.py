"""What the registry's AMBER-3M descriptor names beyond its parameter file (:mod:`hzd_core.models.packaged`)."""

# The reality-gap study's defaults for AMBER-3M's gaits: none of its own, the study's axes and levels were
# drawn for AMBER-3M (the quantisation axis knows its encoders only).
GAP_STUDY: dict = {}
SYNTHETIC_RUN = {"thigh": 0.4064, "shin": 0.4667}      # amber3m.yaml's: hzd_logging's synthetic walking run
# The demo's (hzd_bringup.demo) AMBER-3M: the launch file of its simulation stack and its board's port argument,
# its simulated board takes a terrain. The default speed profile is inside its speed library's 0.35-0.95 m/s, its
# planned (1, 1) gait walking 0.377 m/s.
DEMO = {"weights": (1.0, 1.0), "name": "AMBER-3M", "launch": "amber_sim.launch.yaml", "port_argument": "board_port",
        "speed_profile": (0.35, 0.6, 0.45), "terrains": True, "fall_by_com_height": False}
