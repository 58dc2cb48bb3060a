"""(10) when a backend reports no iteration count: that QP counts the a-priori i_IP.

(9): flops_IP = i_IP (2/3 (N m)^3 + 2 (N m)^2), i_IP = sqrt(N m) log(1/eps) a priori;
(10): the sum over the SQP iterations. The expectations are written out from the
equations here, not taken from :mod:`sqpmpc.flops`.
"""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpmpc import SQPSettings, SQPSolver
from sqpmpc.flops import sqp_flops
from sqpmpc.qp import OSQPBackend, make_backend
from tests.problems import falcon_instance


def _per_iteration(n: int) -> float:
    """(9) per interior-point iteration: 2/3 (N m)^3 + 2 (N m)^2."""
    return 2.0 / 3.0 * n**3 + 2.0 * n**2


def _i_ip(n: int, eps: float) -> float:
    return math.sqrt(n) * math.log(1.0 / eps)


@pytest.mark.parametrize("n, eps", [(20, 1e-6), (5, 1e-8), (400, 1e-3)])
def test_an_unknown_count_beside_a_known_one_is_the_a_priori_i_ip_plus_it(n, eps):
    measured, a_priori = sqp_flops(n, [None, 5], eps)
    assert measured == pytest.approx((_i_ip(n, eps) + 5) * _per_iteration(n), rel=1e-14)
    assert a_priori == pytest.approx(2 * _i_ip(n, eps) * _per_iteration(n), rel=1e-14)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 200), eps=st.floats(1e-12, 0.5),
       counts=st.lists(st.none() | st.integers(0, 500), max_size=12))
def test_every_unknown_count_is_the_a_priori_i_ip_and_every_known_one_its_own(n, eps, counts):
    measured, a_priori = sqp_flops(n, counts, eps)
    total = sum(_i_ip(n, eps) if c is None else c for c in counts)
    assert measured == pytest.approx(total * _per_iteration(n), rel=1e-12, abs=1e-9)
    assert a_priori == pytest.approx(len(counts) * _i_ip(n, eps) * _per_iteration(n),
                                     rel=1e-12, abs=1e-9)
    if all(c is None for c in counts):
        assert measured == pytest.approx(a_priori, rel=1e-14, abs=1e-9)


class Uncounted(OSQPBackend):
    """Native OSQP that keeps its iteration counts to itself (the Python loop runs)."""

    def solve(self, *args, **kwargs):
        return dataclasses.replace(super().solve(*args, **kwargs), iterations=None)


@pytest.mark.parametrize("backend", ["uncounted osqp", "highs", "qpsolvers:clarabel"])
def test_a_solve_on_a_backend_without_counts_measures_its_a_priori_flops(backend):
    ocp, x0, x_ref = falcon_instance()
    backend = Uncounted() if backend == "uncounted osqp" else backend
    solver = SQPSolver(ocp, backend, SQPSettings(warn=False, max_iter=4), compiled=False)
    result = solver.solve(x0, x_ref)
    assert result.sqp_iterations >= 2
    assert result.qp_iterations == [None] * result.sqp_iterations
    assert result.qp_iterations_total == 0
    n, eps = ocp.n_decision, solver.backend.eps
    expected = result.sqp_iterations * _i_ip(n, eps) * _per_iteration(n)
    assert result.flops["a_priori"] == pytest.approx(expected, rel=1e-14)
    assert result.flops["measured"] == result.flops["a_priori"]


def test_a_backend_with_counts_measures_them_not_the_a_priori_i_ip():
    """The contrast: native OSQP counts ADMM iterations, and (10) takes them."""
    ocp, x0, x_ref = falcon_instance()
    result = SQPSolver(ocp, make_backend("osqp"), SQPSettings(warn=False)).solve(x0, x_ref)
    assert all(isinstance(i, int) for i in result.qp_iterations)
    n = ocp.n_decision
    assert result.flops["measured"] == pytest.approx(
        sum(result.qp_iterations) * _per_iteration(n), rel=1e-14)
    assert result.flops["measured"] != pytest.approx(result.flops["a_priori"], rel=1e-3)


def test_an_nmpc_step_on_a_backend_without_counts_records_equal_flops():
    from models.falcon import FALCON, FalconReference, FalconVehicle
    from models.trajectories import trajectory_by_name
    from sqpmpc.controllers import NMPC

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = NMPC(FalconVehicle(), reference, horizon=5, backend="highs")
    stats = ctrl.command(0.0, np.array([0.5, 0, 0, 0, 0, 0.0])).stats
    assert stats.sqp_iter >= 1 and stats.qp_iter == 0
    assert stats.flops_measured == stats.flops_a_priori > 0
