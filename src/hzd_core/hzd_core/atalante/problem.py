"""The exoskeleton's gait NLP per wearer, built once per process: the flat-foot family's NLP
(:class:`~hzd_core.flat_foot.gait.FlatFootGaitProblem`) on :func:`hzd_core.atalante.model.build_model`'s model."""

from __future__ import annotations

from functools import lru_cache

from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.gait import DEFAULT_INTERVALS, SCHATTEN_P, FlatFootGaitProblem

# The joints are the Bezier polynomial at every node and the stance sole holds the base (hzd_core.flat_foot.gait):
# the orbit verified at the nodes is the one the controller tracks. The output dynamics' gaits were 1.05e-2 to
# 2.47e-2 rad off their nodes at 11 nodes (the empty exoskeleton's references and speed library).
OUTPUT_CONSTRAINT = "exact"


@lru_cache(maxsize=8)
def atalante_gait_problem(subject=None, *, num_intervals: int = DEFAULT_INTERVALS, schatten_p: int = SCHATTEN_P,
                          with_saltation: bool = True) -> FlatFootGaitProblem:
    """The gait NLP for the exoskeleton with ``subject`` (a HumanSubject; None: empty), built once per process.

    ``with_saltation=False``: the torque-only NLP (seconds to build; enough for w2 = 0). The full NLP
    shares the cached torque-only one for its first continuation stage (built when first needed).
    """
    model = build_model(subject)
    if not with_saltation:
        return FlatFootGaitProblem(model, num_intervals=num_intervals, schatten_p=schatten_p, with_saltation=False,
                                   output_constraint=OUTPUT_CONSTRAINT)
    # the torque-only NLP is built on first use (the cold continuation's first stage), not for a warm start
    return FlatFootGaitProblem(model, num_intervals=num_intervals, schatten_p=schatten_p,
                               output_constraint=OUTPUT_CONSTRAINT,
                               torque_factory=lambda: atalante_gait_problem(subject, num_intervals=num_intervals,
                                                                            schatten_p=schatten_p,
                                                                            with_saltation=False))
