"""A gait must agree with the robot model of the side that receives it (planner cache, controller, client).

Besides the model-free figures of :mod:`hzd_core.gait_consistency`, on the receiving side's model (the
model file given, e.g. the controller's ``robot_model``; by default the one the gait names, which
:func:`hzd_core.models.local_model_file` resolves to this installation's):

``collocation``        max Hermite-Simpson defect of (q, dq) over the intervals (nodes 2i, 2i+1, 2i+2), the
                       transcription of both NLPs (:func:`hzd_core.trajopt.assembly.hermite_simpson_interval`),
                       checked on gaits that record their output gains (the planner's): no robot model
                       needed, but it ties every node to its neighbours, so a node moved alone fails it;
``dynamics_residual``  max |M(q) ddq + h(q, dq) - B u - J_st^T lambda| over the nodes (N m, N): the
                       planar model's own functions for point-foot bipeds, Pinocchio's RNEA for the
                       flat-foot exoskeleton (as its NLP test checks it);
``stance``             max over the nodes of the stance foot's displacement from the first node (m; and, for a
                       flat sole, its rotation, rad): on gaits whose joints are the outputs' polynomial
                       (``exact``), where no collocation ties a node to its neighbours but the NLP holds the
                       stance foot's pose at every node;
``periodicity``        max |Delta(x-) - x+|: the last node through the model's reset map (impact,
                       relabelling, shift) is the first node;
``saltation_norm``     |reported - recomputed| / max(1, recomputed) of ``||S_e||_2``, ``J_Delta`` by AD
                       of the reset map (:class:`hzd_core.impact.ImpactEvent`), ``F-``/``F+`` the
                       trajectory's own derivatives at its last and first node, as the planner reports it.

The figures are computed where the gait carries what it needs (contact forces, a reported norm);
``complete=True`` (the planner's own cache) insists on every figure. The model and its CasADi functions
are built once per model file content and wearer (0.2-0.5 s for the exoskeleton, 15-35 ms for a planar
biped); a check then costs 2-8 ms, so every entry runs every figure.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pinocchio as pin

from hzd_core import robots
from hzd_core.atalante.model import build_model, load_parameters
from hzd_core.flat_foot.gait import FlatFootKinematics, _impact_event
from hzd_core.gait_consistency import (
    Figure,
    GaitConsistencyError,
    node_rows,
    outputs_exact,
    outputs_imposed,
    planned,
    refuse_failures,
    self_consistency_figures,
)
from hzd_core.human import HumanSubject
from hzd_core.hybrid import impact_event
from hzd_core.models import local_model_file, model_digest
from hzd_core.plan_result import CHECK_TOLERANCE
from hzd_core.planar.model import PlanarBipedModel
from hzd_core.saltation import GrazingImpactError
from hzd_core.trajopt.assembly import hermite_simpson_interval

# Each an NLP constraint (or the planner's own recomputation) held to CHECK_TOLERANCE; on the shipped
# and planned RABBIT gaits: dynamics <= 2.3e-10 N m (Pinocchio for the exoskeleton), periodicity
# <= 1.9e-13, saltation norm <= 7e-16 relative.
DYNAMICS_TOLERANCE = CHECK_TOLERANCE
PERIODICITY_TOLERANCE = CHECK_TOLERANCE
SALTATION_TOLERANCE = CHECK_TOLERANCE
COLLOCATION_TOLERANCE = CHECK_TOLERANCE
STANCE_TOLERANCE = CHECK_TOLERANCE
ALL_FIGURES = ("post_impact", "step_duration", "output_error", "output_dynamics", "output_start", "output_rates",
               "collocation", "stance", "dynamics_residual", "periodicity", "saltation_norm")

__all__ = ["ALL_FIGURES", "GaitConsistencyError", "check_on_model", "model_figures"]


def check_on_model(gait, model_file=None, *, complete: bool = False) -> list[Figure]:
    """Every figure of ``gait`` on the receiving model (all passed), or :class:`GaitConsistencyError`
    naming the figures that failed (and, with ``complete``, those the gait cannot be checked on)."""
    figures = self_consistency_figures(gait)
    figures += model_figures(gait, model_file)
    refuse_failures(figures, required_figures(gait) if complete else ())
    return figures


def required_figures(gait) -> tuple[str, ...]:
    """Every figure a planner's gait carries: all of them, but the output dynamics when the outputs were imposed
    instead (``metrics.output_constraint``), and the collocation when the joints are the outputs' polynomial (whose
    rates at every node, and the stance foot's pose, are then figures of their own)."""
    skipped = {"output_dynamics"} if outputs_imposed(gait) else set()
    if outputs_exact(gait):
        skipped.add("collocation")          # no collocation: the joints are the polynomial, the stance fixes the base
    else:
        skipped.update({"output_rates", "stance"})
    return tuple(name for name in ALL_FIGURES if name not in skipped)


def model_figures(gait, model_file=None) -> list[Figure]:
    """The figures on the receiving model (see the module docstring); [] for a gait without a trajectory."""
    trajectory = gait.trajectory
    if not {"t", "q", "dq", "ddq"} <= set(trajectory):
        return []
    figures = collocation_figures(gait) if planned(gait) else []
    orbit = {"u", "contact_force"} <= set(trajectory)
    reported = _reported_norm(gait)
    if not orbit and reported is None:
        return figures                      # nothing to check on a model: no model is built
    model = receiving_model(gait, model_file)
    if orbit:
        figures.append(Figure("dynamics_residual", model.dynamics_residual(gait), DYNAMICS_TOLERANCE, "N m"))
        figures.append(Figure("periodicity", model.periodicity(gait), PERIODICITY_TOLERANCE))
        if outputs_exact(gait):
            figures.append(Figure("stance", model.stance_drift(gait), STANCE_TOLERANCE, "m, rad"))
    if reported is not None:
        recomputed = model.saltation_norm(gait)
        figures.append(Figure("saltation_norm", abs(reported - recomputed) / max(1.0, abs(recomputed)),
                              SALTATION_TOLERANCE, f"relative (reported {reported:.6g}, recomputed {recomputed:.6g})"))
    return figures


def collocation_figures(gait) -> list[Figure]:
    """The Hermite-Simpson defects of the trajectory ([] unless 2N + 1 evenly spaced nodes, as planned, and the NLP
    collocated them: not when the joints are the outputs' polynomial)."""
    t = np.asarray(gait.trajectory["t"], dtype=float)
    intervals = (t.size - 1) // 2
    duration = t[-1] - t[0]
    if outputs_exact(gait) or t.size % 2 == 0 or not np.allclose(np.diff(t), duration / (t.size - 1), rtol=1e-9,
                                                                atol=1e-12):
        return []
    q, dq, ddq = (node_rows(gait, key) for key in ("q", "dq", "ddq"))
    defects = _interval_function(q.shape[1], intervals)
    worst = 0.0
    for i in range(intervals):
        nodes = slice(2 * i, 2 * i + 3)
        w = np.concatenate([q[nodes].ravel(), dq[nodes].ravel(), ddq[nodes].ravel(), [duration]])
        worst = max(worst, float(np.abs(np.array(defects(w, np.zeros(3)))).max()))
    return [Figure("collocation", worst, COLLOCATION_TOLERANCE)]


@lru_cache(maxsize=16)
def _interval_function(n: int, intervals: int):
    return hermite_simpson_interval(n, intervals)


def _reported_norm(gait) -> float | None:
    value = gait.metrics.get("saltation_norm") if isinstance(gait.metrics, dict) else None
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if np.isfinite(value) else None


def receiving_model(gait, model_file=None):
    """The model of ``gait``'s robot family built from ``model_file`` (default: the gait's own, resolved here)."""
    path = Path(model_file) if model_file else Path(local_model_file(gait.robot, gait.model_file))
    family = str(gait.contact.get("type"))
    flat_foot = lambda: _flat_foot(gait.robot, str(path.resolve()), model_digest(path), _wearer(gait))  # noqa: E731
    builders = {"point": lambda: _planar(str(path.resolve()), model_digest(path)),
                "flat_foot": flat_foot, "point_foot_3d": flat_foot}
    if family not in builders:
        raise GaitConsistencyError(f"gait contact type {family!r} has no model to check it on ({', '.join(builders)})")
    try:
        return builders[family]()
    except (KeyError, TypeError, ValueError, OSError) as error:
        raise GaitConsistencyError(f"cannot check the gait on {path} ({family} contact): "
                                   f"{type(error).__name__}: {error}") from None


def _wearer(gait) -> tuple:
    """The gait's wearer as a hashable key (the exoskeleton model is the exoskeleton plus its wearer)."""
    subject = HumanSubject.from_mapping(gait.targets.get("subject") if isinstance(gait.targets, dict) else None)
    return () if subject is None else tuple(subject.as_mapping().items())


class _Model:
    """What the figures need of a robot family: dynamics at a node, the impact event."""

    def __init__(self, event, stance_jacobian):
        self.event = event
        self._stance_jacobian = stance_jacobian

    def dynamics_residual(self, gait) -> float:
        q, dq, ddq, u = (node_rows(gait, key) for key in ("q", "dq", "ddq", "u"))
        forces = node_rows(gait, "contact_force")
        actuated = [list(gait.coordinates).index(name) for name in gait.actuated]
        worst = 0.0
        for k in range(q.shape[0]):
            generalised = np.zeros(q.shape[1])
            generalised[actuated] = u[k]
            generalised += self._stance_jacobian(q[k]).T @ forces[k]
            worst = max(worst, float(np.abs(self.inverse_dynamics(q[k], dq[k], ddq[k]) - generalised).max()))
        return worst

    def periodicity(self, gait) -> float:
        q, dq = node_rows(gait, "q"), node_rows(gait, "dq")
        x_plus = self.event.reset.apply(np.concatenate([q[-1], dq[-1]]))
        return float(np.abs(x_plus - np.concatenate([q[0], dq[0]])).max())

    def saltation_norm(self, gait) -> float:
        q, dq, ddq = (node_rows(gait, key) for key in ("q", "dq", "ddq"))
        try:
            terms = self.event.saltation(np.concatenate([q[-1], dq[-1]]), np.concatenate([dq[-1], ddq[-1]]),
                                         np.concatenate([dq[0], ddq[0]]))
        except (GrazingImpactError, np.linalg.LinAlgError):
            return float("nan")
        return terms.norm


class _PlanarModel(_Model):
    def __init__(self, model):
        super().__init__(impact_event(model), lambda q: np.array(model.stance_jacobian(q)))
        self.model = model

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        model = self.model
        return np.array(model.mass_matrix(q)) @ ddq + np.array(model.bias(q, dq)).ravel()

    def stance_drift(self, gait) -> float:
        feet = np.array([np.array(self.model.stance_foot(q)).ravel() for q in node_rows(gait, "q")])
        return float(np.abs(feet - feet[0]).max())


class _FlatFootModel(_Model):
    """Pinocchio data per call: the planner checks cache entries from several executor threads."""

    def __init__(self, model, stance_frame: str = "right_sole"):
        self.pinocchio = model.pinocchio_model()
        self.stance = self.pinocchio.getFrameId(stance_frame)
        kinematics = FlatFootKinematics(model)
        self.contact_size = kinematics.contact_size          # a sole's pose (6), a point's position (3)
        super().__init__(_impact_event(kinematics), self._sole_jacobian)

    def _sole_jacobian(self, q) -> np.ndarray:
        data = self.pinocchio.createData()
        pin.computeJointJacobians(self.pinocchio, data, q)
        pin.framesForwardKinematics(self.pinocchio, data, q)
        return pin.getFrameJacobian(self.pinocchio, data, self.stance, pin.LOCAL_WORLD_ALIGNED)[:self.contact_size]

    def inverse_dynamics(self, q, dq, ddq) -> np.ndarray:
        return pin.rnea(self.pinocchio, self.pinocchio.createData(), q, dq, ddq)

    def stance_drift(self, gait) -> float:
        data = self.pinocchio.createData()
        poses = []
        for q in node_rows(gait, "q"):
            pin.framesForwardKinematics(self.pinocchio, data, q)
            poses.append(data.oMf[self.stance].copy())
        first = poses[0]
        held_rotation = self.contact_size == 6            # a point foot turns about its contact
        return float(max(max(np.abs(pose.translation - first.translation).max(),
                             np.abs(pin.log3(first.rotation.T @ pose.rotation)).max() if held_rotation else 0.0)
                         for pose in poses))


@lru_cache(maxsize=8)
def _planar(path: str, digest: str) -> _PlanarModel:
    return _PlanarModel(PlanarBipedModel(path))


@lru_cache(maxsize=16)
def _flat_foot(robot: str, path: str, digest: str, wearer: tuple) -> _FlatFootModel:
    """The gait's robot built from ``path`` by its descriptor (a robot file's has its own schema); with a wearer,
    the exoskeleton with that wearer strapped in."""
    if not wearer:
        return _FlatFootModel(robots.robot(robot).build_model(path))
    return _FlatFootModel(build_model(HumanSubject.from_mapping(dict(wearer)), parameters=load_parameters(path)))
