"""Wall time of the 3D Atalante gait NLP: build, torque-optimal gait, robust gaits (the paper's weights).

    PYTHONPATH=src/hzd_core .venv/bin/python benchmarks/bench_atalante_gait.py [--robust] [--time-limit S]

Prints, per gait: IPOPT status, iterations, wall time, and where the time went (IPOPT's own
linear algebra vs the Hessian / Jacobian / gradient evaluations, from CasADi's solver stats), the
true sigma_max(S_e) and the torque cost. The robust gaits are a two-stage continuation from the torque gait:
the balanced (1, 1e-3) (both normalised terms count) and the paper's (1e-6, 1e6); then (0, 1e6)
twice, cold (from the torque gait) and warm-started from the (1e-6, 1e6) gait (as the study and a
gait library plan it). ``--robust`` runs them (minutes on the 2-core machine), without it only the
builds and the torque gait run.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from hzd_core.atalante.model import build_model
from hzd_core.flat_foot.gait import FlatFootGaitProblem, flat_foot_gait_metrics, solution_to_gait

PAPER_WEIGHTS = [(1e-6, 0.0), (1e-6, 1e6), (0.0, 1e6)]


def timing(solver, total: float) -> dict:
    """CasADi's per-function wall times of the solver's last call; the rest is IPOPT (mostly MUMPS)."""
    stats = solver.stats()
    functions = {name: stats.get(f"t_wall_{name}", 0.0) for name in ("nlp_hess_l", "nlp_jac_g", "nlp_grad_f",
                                                                      "nlp_f", "nlp_g")}
    return {"total": total, **functions, "ipopt_linear_algebra_and_rest": total - sum(functions.values())}


def report(label, problem, solution, solver, save_dir=None, weights=None):
    metrics = flat_foot_gait_metrics(problem, solution)
    if save_dir is not None and solution.converged:
        gait = solution_to_gait(problem, solution, weights={"w1": weights[0], "w2": weights[1]}, metrics=metrics)
        print(f"   saved {gait.save(Path(save_dir) / f'atalante_w1_{weights[0]:g}_w2_{weights[1]:g}.yaml')}")
    split = timing(solver, solution.stages[-1]["wall_time"] if solution.stages else solution.wall_time)
    print(f"{label}: {solution.status}, {solution.iterations} iterations, {solution.wall_time:.1f} s wall; "
          f"sigma_max(S_e) = {metrics['saltation_norm']:.4g}, torque cost = {metrics['torque_cost']:.4g}, "
          f"max |u| = {metrics['max_torque']:.1f} N m, periodicity {metrics['periodicity_error']:.1e}")
    print("   last stage time split [s]: " + ", ".join(f"{key} {value:.2f}" for key, value in split.items()))
    for stage in solution.stages:
        print(f"   stage {stage['weights']}: {stage['status']}, {stage['iterations']} it, {stage['wall_time']:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robust", action="store_true", help="also solve the paper's robust weights (slow)")
    parser.add_argument("--time-limit", type=float, default=900.0, help="per gait, s")
    parser.add_argument("--save-dir", help="write the converged gaits (gait files) here")
    args = parser.parse_args()
    model = build_model()
    start = time.perf_counter()
    torque_problem = FlatFootGaitProblem(model, with_saltation=False)
    print(f"build torque-only NLP: {time.perf_counter() - start:.1f} s "
          f"({torque_problem.layout.size} variables, {torque_problem.lbg.size} constraints)")
    solution = torque_problem.solve(w1=PAPER_WEIGHTS[0][0], w2=0.0, time_limit=args.time_limit)
    report(f"gait w = {PAPER_WEIGHTS[0]}", torque_problem, solution, torque_problem.solver, args.save_dir,
           PAPER_WEIGHTS[0])
    if not args.robust:
        return
    start = time.perf_counter()
    problem = FlatFootGaitProblem(model)
    problem._torque_problem = torque_problem
    print(f"build full NLP (lifted impact Jacobian, S_e an expression of it): {time.perf_counter() - start:.1f} s "
          f"({problem.layout.size} variables, {problem.lbg.size} constraints)")
    solutions = {}
    for w1, w2 in [(1.0, 1e-3), *PAPER_WEIGHTS[1:]]:
        solutions[w1, w2] = solution = problem.solve(w1=w1, w2=w2, time_limit=args.time_limit)
        report(f"gait w = ({w1:g}, {w2:g}), cold", problem, solution, problem.warm_solver, args.save_dir, (w1, w2))
    paper = solutions[PAPER_WEIGHTS[1]]
    if paper.converged:
        solution = problem.solve(w1=0.0, w2=1e6, guess=paper.variables, time_limit=args.time_limit)
        report("gait w = (0, 1e6), warm-started from (1e-6, 1e6)", problem, solution, problem.solver, None, (0.0, 1e6))


if __name__ == "__main__":
    main()
