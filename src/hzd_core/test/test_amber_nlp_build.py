"""The AMBER gait NLP as built and as cached: exact derivatives, the on-disk cache (hit, another model, a damaged
entry), and the continuation's first stage kept per problem with the same optimum."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import yaml

from hzd_core.planar.gait import PlanarGaitProblem
from hzd_core.planar.model import MODEL_FILE, PlanarBipedModel, amber_model
from hzd_core.trajopt.solve import CONVERGED_STATUSES


@pytest.fixture
def nlp_cache_dir(tmp_path, monkeypatch):
    directory = tmp_path / "nlp"
    monkeypatch.setenv("HZD_NLP_CACHE_DIR", str(directory))
    return directory


def evaluate(problem: PlanarGaitProblem, seed: int = 0):
    """The NLP's functions at a perturbed reference guess, as IPOPT calls them."""
    rng = np.random.default_rng(seed)
    z = problem.reference_guess() + 0.01 * rng.normal(size=problem.layout.size)
    p, lam_g = np.array([0.7, 1.3, 5.0]), rng.normal(size=problem.lbg.size)
    solver = problem.solver
    f, g = problem.nlp_function(z, p)
    jacobian = solver.get_function("nlp_jac_g")(z, p)[1]
    gradient = solver.get_function("nlp_grad_f")(z, p)[1]
    hessian = solver.get_function("nlp_hess_l")(z, p, 0.8, lam_g)
    return [np.array(ca.densify(value)) for value in (f, g, jacobian, gradient, hessian)]


def test_cached_nlp_is_the_built_nlp(nlp_cache_dir):
    model = amber_model()
    built = PlanarGaitProblem(model)
    assert built.cache_status == "miss" and list(nlp_cache_dir.glob("*.casadi"))
    loaded = PlanarGaitProblem(model)
    assert loaded.cache_status == "hit"
    for a, b in zip(evaluate(built), evaluate(loaded), strict=True):
        np.testing.assert_array_equal(a, b)
    for name in ("lbg", "ubg", "lbx", "ubx"):
        np.testing.assert_array_equal(getattr(built, name), getattr(loaded, name))
    assert built.constraints.groups == loaded.constraints.groups


def test_a_damaged_amber_entry_is_rebuilt(nlp_cache_dir):
    model = amber_model()
    reference = PlanarGaitProblem(model, cache=False)
    PlanarGaitProblem(model)
    (payload,) = nlp_cache_dir.glob("*.casadi")
    payload.write_bytes(payload.read_bytes()[:1000])              # a torn write, a full disk, ...
    rebuilt = PlanarGaitProblem(model)
    assert rebuilt.cache_status == "miss"
    for a, b in zip(evaluate(reference), evaluate(rebuilt), strict=True):
        np.testing.assert_array_equal(a, b)
    assert PlanarGaitProblem(model).cache_status == "hit"


def test_another_model_file_is_another_entry(nlp_cache_dir, tmp_path):
    PlanarGaitProblem(amber_model())
    parameters = yaml.safe_load(MODEL_FILE.read_text())
    parameters["optimization_bounds"]["step_time"] = [0.3, 1.0]      # another robot description
    other_file = tmp_path / "amber_variant.yaml"
    other_file.write_text(yaml.safe_dump(parameters))
    other = PlanarGaitProblem(PlanarBipedModel(other_file))
    assert other.cache_status == "miss", "an NLP built for another model must not be served"
    assert len(list(nlp_cache_dir.glob("*.casadi"))) == 2
    assert other.ubx[other.layout.slice("T")][0] == 1.0


def test_assembled_derivatives_are_those_of_automatic_differentiation(nlp_cache_dir):
    """The piecewise Jacobian and Hessian (assembly, closed-form surrogate Hessian) against CasADi's AD of
    the whole NLP's f and g."""
    problem = PlanarGaitProblem(amber_model())
    x, p = ca.MX.sym("x", problem.layout.size), ca.MX.sym("p", 3)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", problem.lbg.size)
    f, g = problem.nlp_function(x, p)
    automatic = ca.Function("ad", [x, p, lam_f, lam_g], [
        f, g, ca.jacobian(g, x), ca.gradient(f, x), ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0])])
    rng = np.random.default_rng(0)
    z = problem.reference_guess() + 0.01 * rng.normal(size=problem.layout.size)
    values = automatic(z, np.array([0.7, 1.3, 5.0]), 0.8, rng.normal(size=problem.lbg.size))
    for name, ours, theirs in zip(("f", "g", "jacobian", "gradient", "hessian"), evaluate(problem), values,
                                  strict=True):
        theirs = np.array(ca.densify(theirs))
        np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12 * max(1.0, np.abs(theirs).max()), err_msg=name)


def test_the_torque_stage_is_kept_and_gives_the_same_optimum(nlp_cache_dir):
    problem = PlanarGaitProblem(amber_model())
    first = problem.solve(w1=1.0, w2=1.0)
    again = problem.solve(w1=1.0, w2=1.0)
    assert first.converged and again.converged
    assert not first.stages[0]["reused"] and again.stages[0]["reused"]
    assert again.objective == first.objective and again.iterations == first.iterations
    np.testing.assert_array_equal(again.variables, first.variables)
    # other targets: another first stage, not the kept one
    other = problem.solve(w1=1.0, w2=1.0, step_duration=0.5, time_limit=30.0)
    assert not other.stages[0]["reused"] and other.step_duration == pytest.approx(0.5)


def test_warm_up_solves_the_first_stage_and_changes_no_result(nlp_cache_dir):
    warm = PlanarGaitProblem(amber_model())
    assert warm.warm_up() in CONVERGED_STATUSES
    solution = warm.solve(w1=0.0, w2=1.0)
    assert solution.converged and solution.stages[0]["reused"]
    cold = PlanarGaitProblem(amber_model()).solve(w1=0.0, w2=1.0)      # the same request in a fresh problem
    assert not cold.stages[0]["reused"]
    assert solution.objective == cold.objective and solution.iterations == cold.iterations
    np.testing.assert_array_equal(solution.variables, cold.variables)
