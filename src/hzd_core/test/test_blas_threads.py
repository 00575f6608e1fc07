"""One-thread OpenBLAS blocks: numpy's and CasADi's pools set to one thread and restored."""

import casadi as ca
import numpy as np
import pytest

from hzd_core.trajopt import blas_threads


@pytest.mark.parametrize("owner", ["numpy", "casadi"])
def test_a_single_threaded_block_sets_one_thread_and_restores_the_count(owner):
    x = ca.MX.sym("x")
    solver = ca.nlpsol("s", "ipopt", {"x": x, "f": (x - 1) ** 2}, {"print_time": False,
                                                                     "ipopt": {"print_level": 0, "sb": "yes"}})
    functions = blas_threads.openblas(owner)          # CasADi's pool is loaded with its first solver
    if functions is None:
        pytest.skip(f"no OpenBLAS of {owner} in this process")
    get, set_threads = functions
    set_threads(2)
    with blas_threads.single_threaded(owner):
        assert get() == 1
        assert float(solver(x0=0)["x"]) == pytest.approx(1.0)
        np.linalg.solve(np.eye(50) * 2.0, np.ones(50))
    assert get() == 2


def test_an_owner_without_an_openblas_is_a_no_op():
    assert blas_threads.openblas("no-such-library") is None
    with blas_threads.single_threaded("no-such-library"):
        pass
