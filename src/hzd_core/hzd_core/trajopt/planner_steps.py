"""The steps every robot's planner takes the same way, whatever its NLP: the request's solve (from its
``initial_guess``, else the planner's own start), timed, and the solved orbit written as a Gait.

The planners (:mod:`hzd_core.planar.planning`, :mod:`hzd_core.atalante.planning`) say what
differs: how a gait becomes a guess, where a solve without one starts, the contact, the phase.
"""

from __future__ import annotations

import time

import numpy as np

from hzd_core.gait import Gait
from hzd_core.gait_consistency import output_error


def solve_request(problem, request, progress, start: float, guess_from_gait, solve_without_guess):
    """The request solved on ``problem``, built since ``start`` (``time.perf_counter()``): from its
    ``initial_guess`` (``guess_from_gait(problem, gait)``), else ``solve_without_guess(solve arguments) ->
    (solution, where it started)``. Returns (solution, where it started, times): times in s, ``wall_time``
    since ``start``, ``build_time`` (of the problem) and ``solve_time`` (IPOPT's), in that order."""
    build_time = time.perf_counter() - start
    targets = dict(step_duration=request.step_duration, step_length=request.step_length, speed=request.speed)
    solve = dict(w1=request.w1, w2=request.w2, **targets, progress=progress)
    if request.initial_guess is not None:
        guess = guess_from_gait(problem, request.initial_guess)
        solution, source = problem.solve(guess=guess, time_limit=request.time_limit, **solve), "initial_guess"
    else:
        solution, source = solve_without_guess(solve)
    times = dict(wall_time=time.perf_counter() - start, build_time=build_time, solve_time=solution.wall_time)
    return solution, source, times


def orbit_gait(model, solution, *, contact: dict, weights: dict, phase: dict, metrics: dict, targets: dict) -> Gait:
    """The solved orbit of ``model`` as a Gait: its Bezier outputs (the actuated coordinates), step, post-impact
    state and trajectory nodes, with the output error of the gait itself measured into ``metrics``."""
    gait = Gait(
        robot=model.name, model_file=model.model_file, coordinates=list(model.coordinates),
        actuated=list(model.actuated), relabel=np.array(model.relabel), contact=contact,
        weights={"w1": float(weights["w1"]), "w2": float(weights["w2"])}, bezier_degree=solution.alpha.shape[1] - 1,
        outputs=list(model.actuated), alpha=solution.alpha, phase=phase,
        step_duration=solution.step_duration, post_impact_q=solution.q[:, 0], post_impact_dq=solution.dq[:, 0],
        trajectory={"t": solution.time, "q": solution.q.T, "dq": solution.dq.T, "ddq": solution.ddq.T,
                    "u": solution.u.T, "contact_force": solution.contact_force.T},
        metrics=metrics, targets=targets)
    gait.metrics["output_error"] = output_error(gait)
    return gait
