"""Every gait the stack plans today comes out the same: re-plan the reference gaits and compare.

The references (``data/reference_gait_*.json``, written by ``data/make_reference_gaits.py``) pin the
solver's result, not its path: converged (either converged IPOPT status), the objective within 1e-5
relative and every node state (q, dq) and the step duration within 1e-4, i.e. the same local optimum.
The status and the iteration count are reported on failure but not compared: another CPU's BLAS
kernels may take another path to the same optimum. The gait's Bezier outputs must pass through its node
trajectory within 1e-3 rad (``metrics.output_error``), except where a reference is listed with the
drift measured on it: those are bounded by it (10 % margin), so the drift can shrink but not grow.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from hzd_core.trajopt.solve import CONVERGED_STATUSES

DATA = Path(__file__).resolve().parent / "data"
OBJECTIVE_RTOL = 1e-5
STATE_ATOL = 1e-4
SLOW = {"atalante_1_1e-3_7_nodes"}       # ~25 s idle, up to 100 s on a loaded 2-core machine
OUTPUT_TOLERANCE = 1e-3                  # rad: Bezier outputs against the actuated joints at every node


def _generator():
    spec = importlib.util.spec_from_file_location("make_reference_gaits", DATA / "make_reference_gaits.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


GENERATOR = _generator()
CASES = [pytest.param(name, marks=[pytest.mark.slow] if name in SLOW else [], id=name)
         for name in GENERATOR.REFERENCE_REQUESTS]


def test_every_reference_request_has_a_small_file():
    for name in GENERATOR.REFERENCE_REQUESTS:
        path = GENERATOR.reference_path(name)
        assert path.is_file(), f"{path.name} missing: run {DATA / 'make_reference_gaits.py'} {name}"
        assert path.stat().st_size < 200_000


@pytest.mark.parametrize("name", CASES)
def test_replanned_gait_matches_its_reference(name):
    reference = json.loads(GENERATOR.reference_path(name).read_text())
    assert reference["request"] == GENERATOR.REFERENCE_REQUESTS[name], "request changed: regenerate the file"
    result = GENERATOR.plan(reference["request"])
    assert result.success, result.message
    replanned = GENERATOR.record(reference["request"], result)
    path = (f"{replanned['status']} after {result.iterations} iterations "
            f"(reference: {reference['status']} after {reference['iterations']})")
    assert replanned["status"] in CONVERGED_STATUSES, path
    assert replanned["objective"] == pytest.approx(reference["objective"], rel=OBJECTIVE_RTOL), path
    assert replanned["step_duration"] == pytest.approx(reference["step_duration"], abs=STATE_ATOL), path
    for field in ("q", "dq"):
        deviation = np.abs(np.array(replanned[field]) - np.array(reference[field])).max()
        assert deviation <= STATE_ATOL, f"{field} differs by {deviation:.2e} at the nodes; {path}"
    assert result.gait.metrics["output_error"] <= OUTPUT_TOLERANCE, (
        f"the outputs are {result.gait.metrics['output_error']:.3e} rad off the nodes (bound {OUTPUT_TOLERANCE:.0e})")
