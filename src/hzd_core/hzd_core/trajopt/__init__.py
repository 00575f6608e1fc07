"""HZD gait optimisation (direct collocation on the zero-dynamics surface).

``planar_gait`` and ``flat_foot_gait`` are the robots' NLPs, ``solve`` what they share around IPOPT (the
solution type, the progress reporter, one run, targets and residuals), ``planar_planning`` and
``atalante_planning`` the robots' planners behind :func:`hzd_core.planning.plan_gait`. Nothing is
imported here, so that importing one robot's module never loads the other's.
"""
