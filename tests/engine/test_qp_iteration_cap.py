"""A QP solve stopped at its iteration cap: a usable step where its iterate is feasible.

An interior-point iterate stays inside the constraints, so Clarabel's MaxIterations is an
inexact solution the SQP goes on with, as with OSQP's "maximum iterations reached" (the
ADMM iterate; the line search clips into the bounds) on both SQP paths. DAQP's dual
active-set iterate meets the constraints only at the end, so its iteration limit (exit
flag -4) is a failed QP, never a step.
"""

import numpy as np
import pytest

from sqpmpc import SQPSettings, SQPSolver, SQPStatus
from sqpmpc.condensing import cost
from sqpmpc.qp import ClarabelBackend, DAQPBackend, OSQPBackend, OSQPSettings, QPStatus
from tests.problems import falcon_instance

CAP = 2


def _qp(seed=0, n=12, m=3):
    """A strictly convex QP with a box and general rows, several of them active."""
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(n, n))
    G = rng.normal(size=(m, n))
    return (M @ M.T + 0.1 * np.eye(n), 10.0 * rng.normal(size=n), -np.ones(n), np.ones(n), G,
            np.full(m, 0.5))


CAPPED = {"clarabel": lambda: ClarabelBackend(max_iter=CAP),
          "osqp": lambda: OSQPBackend(OSQPSettings(max_iter=CAP)),
          "daqp": lambda: DAQPBackend(iter_limit=CAP)}


@pytest.mark.parametrize("name", list(CAPPED))
def test_a_qp_stopped_at_its_cap_says_so_and_is_a_step_unless_active_set(name):
    H, q, lb, ub, G, h = _qp()
    uncapped = {"clarabel": ClarabelBackend, "osqp": OSQPBackend, "daqp": DAQPBackend}[name]()
    assert uncapped.solve(H, q, lb, ub, G, h).iterations > CAP  # the cap binds
    solution = CAPPED[name]().solve(H, q, lb, ub, G, h)
    assert solution.iterations == CAP
    if name == "daqp":
        assert solution.status is QPStatus.FAILED and solution.x is None
        assert solution.message == "daqp: exit flag -4 (iteration limit)"  # EXIT_ITERLIMIT
        return
    assert solution.status is QPStatus.INACCURATE and solution.status.usable
    assert solution.x is not None and np.isfinite(solution.x).all()
    assert solution.y is not None and solution.y.shape == (q.size + G.shape[0],)
    if name == "clarabel":  # the interior iterate: strictly inside every constraint
        assert solution.message == "clarabel: MaxIterations"
        assert np.all(np.abs(solution.x) < 1.0) and np.all(G @ solution.x < h)
    else:
        assert solution.message == "maximum iterations reached"


def _guess_cost(ocp, x0, x_ref):
    U0 = np.zeros((ocp.horizon, ocp.nu))
    params = np.zeros((ocp.horizon, ocp.dynamics.n_params))
    return cost(ocp.dynamics.rollout(x0, U0, params), U0, x_ref, np.zeros_like(U0),
                ocp.stage_weights, ocp.R)


SOLVERS = {"clarabel": (CAPPED["clarabel"], False), "osqp-compiled": (CAPPED["osqp"], True),
           "osqp-python": (CAPPED["osqp"], False)}


@pytest.mark.parametrize("kind", list(SOLVERS))
def test_the_sqp_goes_on_with_qps_stopped_at_their_cap(kind):
    ocp, x0, x_ref = falcon_instance()
    make, compiled = SOLVERS[kind]
    solver = SQPSolver(ocp, make(), SQPSettings(warn=False, max_iter=4), compiled=compiled)
    assert solver.compiled is compiled
    result = solver.solve(x0, x_ref)
    assert result.status is not SQPStatus.QP_FAILED and result.status.usable
    assert result.sqp_iterations >= 2  # it went on after the first capped QP
    assert result.qp_iterations == [CAP] * result.sqp_iterations  # every one hit the cap
    assert result.cost < 0.9 * _guess_cost(ocp, x0, x_ref)  # and the steps lowered the cost
    assert np.all(np.abs(result.U) <= 500.0)


def test_both_paths_take_the_same_steps_from_capped_osqp_qps():
    ocp, x0, x_ref = falcon_instance()
    results = [SQPSolver(ocp, CAPPED["osqp"](), SQPSettings(warn=False, max_iter=4),
                         compiled=compiled).solve(x0, x_ref) for compiled in (True, False)]
    np.testing.assert_array_equal(results[0].U, results[1].U)
    assert results[0].status is results[1].status and results[0].message == results[1].message


def test_an_sqp_on_capped_daqp_qps_is_a_failed_qp_at_its_initial_guess():
    ocp, x0, x_ref = falcon_instance()
    result = SQPSolver(ocp, CAPPED["daqp"](), SQPSettings(warn=False)).solve(x0, x_ref)
    assert result.status is SQPStatus.QP_FAILED
    assert result.message == "QP 1 failed: daqp: exit flag -4 (iteration limit)"
    np.testing.assert_array_equal(result.U, np.zeros((5, 4)))
