"""The gait sensitivity norm (``poincare.gait_sensitivity_norm``) and the predictor comparison
(``hzd_core.evaluation.sensitivity``)."""

import math
from pathlib import Path

import numpy as np
import pytest
from support import committed_file

from hzd_core.evaluation.sensitivity import (
    bootstrap_interval,
    compare,
    markdown,
    permutation_p,
    spearman,
    terrain_outcomes,
)

GAITS = Path(__file__).resolve().parents[3] / "docs" / "results" / "gaits"
BALANCED_GAIT = GAITS / "amber3m_w1_1_w2_0.3.yaml"


def test_the_linearised_response_matches_the_nonlinear_step_to_step_map():
    pytest.importorskip("casadi")
    committed_file(BALANCED_GAIT)
    from hzd_core.evaluation.poincare import ReturnMap, gait_sensitivity_norm, poincare_analysis
    from hzd_core.gait import Gait

    gait = Gait.load(BALANCED_GAIT)
    poincare = poincare_analysis(gait)
    gsn = gait_sensitivity_norm(gait, poincare=poincare)
    assert gsn.spectral_radius < 1 and gsn.steps_summed > 20
    assert math.isclose(gsn.norm, float(np.sqrt((gsn.responses ** 2).sum())), rel_tol=1e-12)
    # the same disturbance through the nonlinear map: a 0.1 mm step up at one footstrike, flat afterwards
    step_map, e = ReturnMap(gait), 1e-4
    z_star = poincare.fixed_point
    _, duration, length = step_map.step(z_star)
    z, d0, l0 = step_map.step(z_star, e)
    measured = [((d0 - duration) / e, (l0 - length) / e)]
    for _ in range(8):
        z, d, length_k = step_map.step(z)
        measured.append(((d - duration) / e, (length_k - length) / e))
    measured = np.array(measured)
    assert np.allclose(measured, gsn.responses[:9], rtol=0.03, atol=0.02 * np.abs(gsn.responses[:9]).max())
    assert np.array_equal(step_map(z_star), step_map.step(z_star)[0])     # flat floor: the old map exactly


def test_rank_statistics():
    assert spearman([1, 2, 3, 4], [10, 20, 30, 40]) == pytest.approx(1.0)
    assert spearman([1, 2, 3, 4], [4, 3, 2, 1]) == pytest.approx(-1.0)
    assert spearman([1, 2, 3], [5, 5, 5]) is None
    assert permutation_p([1, 2, 3, 4], [1, 2, 3, 4]) == pytest.approx(2 / 24)    # n = 4: at best 1/12
    assert permutation_p([1, 2, 3, 4, 5, 6], [2, 1, 4, 3, 6, 5]) > 0.01
    interval, valid = bootstrap_interval([1, 2, 3, 4], [20, 15, 10, 5], [20, 20, 20, 20])
    assert interval[1] <= -0.6 and valid > 0.9
    assert bootstrap_interval([1, 2, 3, 4], [20, 15, 10, 5], [20] * 4) == (interval, valid)   # seeded


def test_compare_and_report_on_synthetic_gaits():
    measures = {f"g{i}.yaml": {"w1": 1.0, "w2": float(i), "saltation_norm": 10.0 - i, "spectral_radius": 0.8 + 0.01 * i,
                               "gait_sensitivity_norm": 5.0 + i, "components": {}, "first_step": {}}
                for i in range(5)}
    tradeoff = {"points": [{"w1": 1.0, "w2": float(i), "robustness": 20.0 + i,
                            "survival_per_amplitude": [1.0, 0.2 * i, 0.0, 0.0]} for i in range(5)]}
    outcomes = {"terrain": terrain_outcomes(tradeoff)}
    assert outcomes["terrain"][(1.0, 4.0)] == {"walked": 9, "n": 20, "mean_steps": 24.0}
    table = compare(measures, outcomes)
    assert table["terrain"]["saltation_norm"]["spearman"] == pytest.approx(-1.0)
    assert table["terrain"]["gait_sensitivity_norm"]["spearman"] == pytest.approx(1.0)
    assert table["terrain"]["spectral_radius"]["permutation_p"] == pytest.approx(2 / 120, abs=1e-4)
    assert table["gap_mechanical"]["saltation_norm"] == {"gaits": 0}
    text = markdown({"command": "hzd-evaluate sensitivity ...", "wall_s": 1.0, "comparison": table}, measures,
                    outcomes)
    assert "| (1, 4) |" in text and "9/20" in text
