"""What every gait NLP shares around IPOPT: the progress reporter, the solution type, one IPOPT run,
the targets as bounds and the residual checks (robot-agnostic; the NLPs are ``planar.gait`` and
``flat_foot.gait``).

A problem (a :class:`GaitNlp`: targets as bounds, residuals) holds its built solvers (a cold one and a
warm-started one) and an :class:`IterationReporter`; :func:`run_ipopt` runs one of them from a guess and
:func:`gait_solution` reads the result through the problem's :class:`~hzd_core.trajopt.layout.VariableLayout`,
whose blocks ``q, dq, ddq, u, lambda, T, alpha, impulse`` every gait NLP has.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from hzd_core.trajopt.blas_threads import single_threaded

# The IPOPT statuses of a converged run (CasADi's ``success``). Which of them a run ends with depends on its
# iteration path, and the path on the BLAS kernels the host's CPU gets: a check of convergence takes either.
CONVERGED_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class GaitSolution:
    """What one solve of a gait NLP produced (numbers only; the robot's planner turns it into a Gait)."""

    converged: bool
    status: str
    iterations: int
    wall_time: float
    objective: float
    variables: np.ndarray
    time: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    contact_force: np.ndarray
    impulse: np.ndarray
    alpha: np.ndarray
    step_duration: float
    torque_cost: float
    saltation_surrogate: float            # nan where the NLP has no saltation term
    theta_range: tuple | None = None      # (theta+, theta-) of a state phase; None for a time phase
    step_length: float | None = None
    residuals: dict = field(default_factory=dict)
    stages: list = field(default_factory=list)
    multipliers: tuple | None = None
    kappa: float = 1.0


class IterationReporter(ca.Callback):
    """IPOPT iteration callback: ``progress(iteration, objective, inf_pr, elapsed)``; stops on time-out.

    One per problem (a CasADi callback lives as long as the solvers built with it); :meth:`reset` before
    each run sets its progress function, time limit and the constraint bounds it measures violations with.
    ``clock`` (seconds, monotonic) times the runs: a test replaces it to reach the time limit at a chosen
    iteration on any machine, however fast.
    """

    def __init__(self, nx, ng, np_, lbg, ubg, clock=time.perf_counter):
        ca.Callback.__init__(self)
        self.sizes = {"x": nx, "f": 1, "g": ng, "lam_x": nx, "lam_g": ng, "lam_p": np_}
        self.lbg, self.ubg, self.clock = lbg, ubg, clock
        self.reset(None, math.inf)
        self.construct("gait_iteration_callback", {})

    def reset(self, progress, time_limit, bounds=None):
        self.progress, self.time_limit = progress, time_limit
        if bounds is not None:
            self.lbg, self.ubg = bounds
        self.iteration, self.start, self.timed_out = -1, self.clock(), False

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "ret"

    def get_sparsity_in(self, i):
        return ca.Sparsity.dense(self.sizes[ca.nlpsol_out(i)], 1)

    def eval(self, arg):
        self.iteration += 1
        elapsed = self.clock() - self.start
        if self.progress is not None:
            g = np.array(arg[2]).ravel()
            violation = np.maximum(np.maximum(self.lbg - g, g - self.ubg), 0.0)
            self.progress(self.iteration, float(arg[1]), float(violation.max(initial=0.0)), elapsed)
        if elapsed > self.time_limit:
            self.timed_out = True
            return [1]
        return [0]


@dataclass(frozen=True)
class IpoptRun:
    """The raw outcome of one IPOPT run."""

    variables: np.ndarray
    objective: float
    converged: bool
    status: str
    iterations: int
    wall_time: float
    multipliers: tuple


def run_ipopt(solvers, reporter: IterationReporter, *, guess, parameters, bounds, time_limit, progress,
              multipliers=None) -> IpoptRun:
    """One run of ``solvers = (cold, warm)`` from ``guess``: the warm one (and the multipliers) when given
    multipliers. A run stopped by the reporter's time limit reports ``Maximum_WallTime_Exceeded``."""
    lbx, ubx, lbg, ubg = bounds
    reporter.reset(progress, time_limit, (lbg, ubg))
    solver = solvers[0] if multipliers is None else solvers[1]
    warm = {} if multipliers is None else {"lam_x0": multipliers[0], "lam_g0": multipliers[1]}
    start = reporter.clock()
    with single_threaded("casadi"):          # MUMPS's BLAS: see hzd_core.trajopt.blas_threads
        result = solver(x0=guess, p=parameters, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, **warm)
    wall = reporter.clock() - start
    stats = solver.stats()
    return IpoptRun(
        variables=np.array(result["x"]).ravel(), objective=float(result["f"]),
        converged=bool(stats["success"]) and not reporter.timed_out,
        status="Maximum_WallTime_Exceeded" if reporter.timed_out else stats["return_status"],
        iterations=int(stats["iter_count"]), wall_time=wall,
        multipliers=(np.array(result["lam_x"]).ravel(), np.array(result["lam_g"]).ravel()))


def gait_solution(layout, run: IpoptRun, num_nodes: int, **measures) -> GaitSolution:
    """The solution's blocks read through ``layout``; ``measures``: torque_cost, saltation_surrogate, ..."""
    z = run.variables
    duration = float(layout.get(z, "T")[0])
    return GaitSolution(
        converged=run.converged, status=run.status, iterations=run.iterations, wall_time=run.wall_time,
        objective=run.objective, variables=z, time=np.linspace(0.0, duration, num_nodes), q=layout.get(z, "q"),
        dq=layout.get(z, "dq"), ddq=layout.get(z, "ddq"), u=layout.get(z, "u"),
        contact_force=layout.get(z, "lambda"), impulse=layout.get(z, "impulse"), alpha=layout.get(z, "alpha"),
        step_duration=duration, multipliers=run.multipliers, **measures)


class GaitNlp:
    """What every gait NLP class answers the same way, from its ``layout``, ``constraints`` (named groups),
    ``constraint_fn(z, p)`` and box bounds ``lbx, ubx, lbg, ubg``."""

    def bounds_for(self, *, step_duration=None, step_length=None, speed=None):
        """Copies of the bounds with the optional targets applied (None: free within the bounds): the step
        duration fixes ``T``, the step length and the speed fix their constraint rows."""
        lbx, ubx, lbg, ubg = (np.array(b, dtype=float) for b in (self.lbx, self.ubx, self.lbg, self.ubg))
        if step_duration is not None:
            self.layout.set(lbx, "T", step_duration)
            self.layout.set(ubx, "T", step_duration)
        for group, target in (("step_length", step_length), ("mean_speed", speed)):
            if target is not None:
                index = self.constraints.indices(group)
                lbg[index], ubg[index] = target, target
        return lbx, ubx, lbg, ubg

    def residuals(self, z, parameters, bounds) -> dict:
        """Worst violation per constraint group and of the variable bounds."""
        lbx, ubx, lbg, ubg = bounds
        g = np.array(self.constraint_fn(z, parameters)).ravel()
        violation = np.maximum(np.maximum(lbg - g, g - ubg), 0.0)
        report = {group: float(violation[self.constraints.indices(group)].max()) for group in self.constraints.groups}
        report["variable_bounds"] = float(np.maximum(np.maximum(lbx - z, z - ubx), 0.0).max())
        return report
