"""HZD gait optimisation shared by every family (direct collocation on the zero-dynamics surface).

``assembly`` builds a sparse NLP from small repeated pieces, ``layout`` names the decision vector's blocks,
``solve`` is what every NLP shares around IPOPT (the solution type, the progress reporter, one run, targets and
residuals), ``schatten`` the smooth surrogate of the saltation norm, ``planner_steps`` the steps every planner
takes, ``gait_library`` and ``speed_library`` the libraries of solved gaits, ``nlp_cache`` the on-disk cache of
built NLPs. The families' NLPs and planners are in their folders (:mod:`hzd_core.planar`,
:mod:`hzd_core.flat_foot`, :mod:`hzd_core.atalante`). Nothing is imported here, so that importing one robot's
module never loads the other's.
"""
