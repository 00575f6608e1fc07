"""A gait must agree with itself: the figures a gait can be checked on without any robot model.

The planner's transcription ties a gait's parts together, so an edit of one part (Bezier coefficients
scaled, one node moved) shows as a disagreement with the others, whatever hash sits beside the file:

``output_error``     max |q_a - b_alpha(tau(q))| over the nodes: the Bezier outputs reproduce the
                     actuated joints of the trajectory up to the transcription's own error (the NLP
                     imposes ``ddy + kd dy + kp y = 0`` at the nodes from ``y = dy = 0``, so y is zero
                     only up to the Hermite-Simpson error), whose size depends on the robot family
                     and the node spacing;
``output_dynamics``  max |ddy + kd dy + kp y| over the nodes, with the gait's recorded gains
                     (``metrics.output_gains``): a constraint of the NLP at every node, so it holds to
                     the solver's tolerance, and any edit of alpha, q, dq or ddq breaks it;
``output_start``     max(|y|, |dy|) at the first node: the orbit starts on the output surface;
                     a gait whose planner imposed the outputs (``metrics.output_constraint``: "position")
                     is checked on that instead: ``output_error`` to the solver's tolerance (y = 0 at every
                     node) and ``output_start`` max(|dy|, |ddy|) at the first node; one whose joints are
                     the polynomial ("exact") also on ``output_rates``, max(|dy|, |ddy|) over every node;
``post_impact``      max |(q+, dq+) - (q, dq) of the first node|: the state the controller starts from
                     is the trajectory's;
``step_duration``    |T - (t_last - t_first)|: the step the controller times is the trajectory's.

A figure is computed where the gait carries what it needs (synthetic test gaits carry no gains);
``required`` names figures an entry point insists on. The figures on the receiving side's robot model
(dynamics, periodicity through the reset map, ``||S_e||_2``) are in :mod:`hzd_core.gait_model_check`,
a module of its own because :mod:`hzd_core.gait` runs these figures at every load and the robot models
import :mod:`hzd_core.gait`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hzd_core.bezier import bezier_derivatives
from hzd_core.plan_result import CHECK_TOLERANCE, IMPOSED_OUTPUTS

# max |q_a - b(tau)| at the nodes, by contact type (the robot family: planar point-foot bipeds, the
# flat-foot exoskeleton). Measured on the shipped gaits (docs/results) and planned RABBIT gaits: point
# 8.8e-4 rad (AMBER, 21 nodes), 1.0e-3 rad (RABBIT, 21 nodes); flat_foot 5.8e-2 rad (Atalante, 11 nodes).
# About 3x and 2x margin at those node counts. The drift is the transcription's error, so it grows as the
# intervals get longer: 4.7e-3 rad for an 11-node AMBER gait, about (20 / 10)^2.4 times the 21-node figure;
# the tolerance is scaled by (reference intervals / the gait's)^3 for coarser gaits. The sharp figure is
# output_dynamics: with the model's figures, any one number of alpha or the trajectory moved by 1e-3
# fails (test_gait_consistency, hypothesis).
OUTPUT_ERROR_TOLERANCE = {"point": (3e-3, 21), "flat_foot": (0.12, 11)}   # (rad, at this many nodes)
OUTPUT_DYNAMICS_TOLERANCE = CHECK_TOLERANCE   # rad/s^2: a constraint of the NLP (shipped gaits: <= 5e-11)
OUTPUT_START_TOLERANCE = CHECK_TOLERANCE      # rad, rad/s: a boundary constraint of the NLP (<= 1e-12)
PHASE_LIMIT = 1e3                             # |tau| at a node beyond which the outputs count as infinitely off
POST_IMPACT_TOLERANCE = 1e-9                  # the planner writes the first node and T itself: equal but for rounding


class GaitConsistencyError(ValueError):
    """A gait whose parts disagree; the message names the figure, its value and its tolerance."""


@dataclass(frozen=True)
class Figure:
    name: str
    value: float
    tolerance: float
    unit: str = ""

    @property
    def passed(self) -> bool:
        return bool(self.value <= self.tolerance)          # NaN fails

    def __str__(self) -> str:
        return f"{self.name} = {self.value:.3g} {self.unit}".rstrip() + f" (tolerance {self.tolerance:.3g})"


def refuse_failures(figures, required=()) -> None:
    """Raise :class:`GaitConsistencyError` naming every failed figure and every required one missing."""
    names = {figure.name for figure in figures}
    problems = [str(figure) for figure in figures if not figure.passed]
    missing = [name for name in required if name not in names]
    if missing:
        problems.append(f"{', '.join(missing)} cannot be checked (the gait does not carry what they need)")
    if problems:
        raise GaitConsistencyError("gait disagrees with itself: " + "; ".join(problems))


def check_self_consistency(gait, required=()) -> list[Figure]:
    """The model-free figures of ``gait`` (all passed), or :class:`GaitConsistencyError`."""
    figures = self_consistency_figures(gait)
    refuse_failures(figures, required)
    return figures


def self_consistency_figures(gait) -> list[Figure]:
    trajectory = gait.trajectory
    if not {"t", "q", "dq"} <= set(trajectory):
        return []
    with np.errstate(over="ignore", invalid="ignore"):      # a wild file overflows: an infinite figure refuses it
        return _figures(gait, NodeOutputs(gait))


def output_error(gait) -> float:
    """max |q_a - b(tau)| over the nodes (rad): how far the Bezier outputs the controller tracks are from the
    node trajectory whose dynamics, periodicity and ``||S_e||_2`` were verified. The planners report it in
    the gait's ``metrics.output_error``."""
    return float(np.abs(NodeOutputs(gait).y).max())


def output_error_tolerance(family: str, nodes: int) -> float:
    """The bound on max |q_a - b(tau)| at the nodes for a gait of ``family`` with ``nodes`` nodes."""
    base, reference_nodes = OUTPUT_ERROR_TOLERANCE.get(family, max(OUTPUT_ERROR_TOLERANCE.values()))
    coarser = (reference_nodes - 1) / max(nodes - 1, 1)
    return base * max(1.0, coarser) ** 3


def _figures(gait, outputs: NodeOutputs) -> list[Figure]:
    trajectory = gait.trajectory
    t = np.asarray(trajectory["t"], dtype=float)
    figures = [Figure("post_impact", _post_impact_gap(gait), POST_IMPACT_TOLERANCE),
               Figure("step_duration", abs(float(gait.step_duration) - (t[-1] - t[0])), POST_IMPACT_TOLERANCE, "s")]
    # a family not in the table gets the loosest tolerance: an edit of the size that matters still fails
    family = str(gait.contact.get("type"))
    if outputs_imposed(gait):
        # the NLP's rows: y = 0 at every node, dy = ddy = 0 at the first
        figures.append(Figure("output_error", float(np.abs(outputs.y).max()), OUTPUT_START_TOLERANCE, "rad"))
        start = max(float(np.abs(outputs.dy[0]).max()), float(np.abs(outputs.ddy[0]).max()))
        figures.append(Figure("output_start", start, OUTPUT_START_TOLERANCE))
        if outputs_exact(gait):
            rates = max(float(np.abs(outputs.dy).max()), float(np.abs(outputs.ddy).max()))
            figures.append(Figure("output_rates", rates, OUTPUT_START_TOLERANCE))
        return figures
    tolerance = output_error_tolerance(family, len(t))
    figures.append(Figure("output_error", float(np.abs(outputs.y).max()), tolerance, "rad"))
    gains = output_gains(gait)
    if gains is not None and "ddq" in trajectory:
        kp, kd = gains
        residual = outputs.ddy + kd * outputs.dy + kp * outputs.y
        figures.append(Figure("output_dynamics", float(np.abs(residual).max()), OUTPUT_DYNAMICS_TOLERANCE, "rad/s^2"))
        start = max(float(np.abs(outputs.y[0]).max()), float(np.abs(outputs.dy[0]).max()))
        figures.append(Figure("output_start", start, OUTPUT_START_TOLERANCE))
    return figures


def outputs_imposed(gait) -> bool:
    """Whether the planner imposed the outputs at every node (``metrics.output_constraint``: "position" or
    "exact")."""
    return isinstance(gait.metrics, dict) and gait.metrics.get("output_constraint") in IMPOSED_OUTPUTS


def outputs_exact(gait) -> bool:
    """Whether the planner made the actuated joints the outputs' polynomial at every node (``"exact"``): their
    velocities and accelerations too, and only the other coordinates are collocated."""
    return isinstance(gait.metrics, dict) and gait.metrics.get("output_constraint") == "exact"


def planned(gait) -> bool:
    """Whether the gait records how the NLP held its outputs (a planner's gait, not a synthetic one)."""
    return outputs_imposed(gait) or output_gains(gait) is not None


def output_gains(gait) -> tuple[float, float] | None:
    """(kp, kd) of the output dynamics the gait was planned with, if it records them."""
    gains = gait.metrics.get("output_gains") if isinstance(gait.metrics, dict) else None
    if not isinstance(gains, dict):
        return None
    try:
        kp, kd = float(gains["kp"]), float(gains["kd"])
    except (KeyError, TypeError, ValueError):
        return None
    return (kp, kd) if np.isfinite(kp) and np.isfinite(kd) else None


class NodeOutputs:
    """y = q_a - b(tau), dy and ddy at every node (rows), in the gait's output order."""

    def __init__(self, gait):
        trajectory = gait.trajectory
        unknown = sorted(set(gait.outputs) - set(gait.coordinates))
        if unknown:
            raise GaitConsistencyError(f"invalid gait: outputs {unknown} are not coordinates")
        index = [list(gait.coordinates).index(name) for name in gait.outputs]
        q, dq = node_rows(gait, "q"), node_rows(gait, "dq")
        ddq = node_rows(gait, "ddq") if "ddq" in trajectory else np.zeros_like(q)
        tau, rate, acceleration = _phase(gait, trajectory["t"], q, dq, ddq)
        if not np.all(np.abs(tau) <= PHASE_LIMIT):     # not a step's phase (and tau**p would overflow)
            b = db = ddb = np.full((len(tau), len(index)), np.inf)
        else:
            derivatives = [bezier_derivatives(gait.alpha, value, 2) for value in tau]
            b, db, ddb = (np.array([node[order] for node in derivatives]) for order in range(3))
        self.y = q[:, index] - b
        self.dy = dq[:, index] - db * rate[:, None]
        self.ddy = ddq[:, index] - ddb * rate[:, None] ** 2 - db * acceleration[:, None]


def _phase(gait, t, q, dq, ddq):
    """tau and its first two time derivatives at the nodes."""
    if gait.phase["type"] == "time":
        duration = float(gait.step_duration)
        return t / duration, np.full(t.shape, 1.0 / duration), np.zeros(t.shape)
    c = np.asarray(gait.phase["coefficients"], dtype=float)
    theta_plus, theta_minus = (float(value) for value in gait.phase["range"])
    span = theta_minus - theta_plus
    return (q @ c - theta_plus) / span, dq @ c / span, ddq @ c / span


def node_rows(gait, key: str) -> np.ndarray:
    """A trajectory array with one row per node (a gait file may hold it either way round)."""
    values = np.asarray(gait.trajectory[key], dtype=float)
    nodes = np.size(gait.trajectory["t"])
    return values.T if values.shape[0] != nodes else values


def _post_impact_gap(gait) -> float:
    return float(max(np.abs(gait.post_impact_q - node_rows(gait, "q")[0]).max(),
                     np.abs(gait.post_impact_dq - node_rows(gait, "dq")[0]).max()))
