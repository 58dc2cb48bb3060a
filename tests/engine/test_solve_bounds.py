"""A solve's own input bounds: tighter than the OCP's, met exactly by every iterate.

mDMPC imposes its contraction condition as the bound of a subproblem's first input;
general rows would hold only to the QP's accuracy (OSQP's 1e-6).
"""

import numpy as np
import pytest

from sqpmpc import OCP, SQPSettings, SQPSolver
from sqpmpc.errors import DimensionError, InvalidParameterError
from tests.problems import falcon_instance

TIGHT = SQPSettings(max_iter=200, kkt_tol=1e-10, step_tol=1e-10, warn=False)


def _tightened(ocp):
    """The OCP's box with the first two thrusters of stage 0 pinned inside it."""
    lb, ub = ocp.lb.copy(), ocp.ub.copy()
    lb[0, 0], ub[0, 0] = 120.0, 130.0  # N
    lb[0, 1] = ub[0, 1] = -40.0  # a pinned input: lb = ub
    ub[2, 3] = 10.0
    return lb, ub


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_a_solves_bounds_hold_exactly_and_give_the_ocp_built_with_them(compiled, formulation):
    ocp, x0, x_ref = falcon_instance(horizon=5, t=1.0)
    lb, ub = _tightened(ocp)
    solver = SQPSolver(ocp, "osqp", TIGHT, formulation, compiled=compiled)
    result = solver.solve(x0, x_ref, bounds=(lb, ub))
    assert result.status.usable
    U = result.U
    assert np.all(U >= lb) and np.all(U <= ub)  # exactly: no QP tolerance
    assert U[0, 1] == -40.0 and 120.0 <= U[0, 0] <= 130.0
    # the same problem stated as an OCP: the same optimum (the scaling differs, so not bits)
    narrow = OCP(ocp.dynamics, ocp.horizon, ocp.Q, ocp.R, ocp.P, lb, ub)
    alone = SQPSolver(narrow, "osqp", TIGHT, formulation, compiled=compiled).solve(x0, x_ref)
    np.testing.assert_allclose(result.cost, alone.cost, rtol=1e-7)
    np.testing.assert_allclose(U, alone.U, atol=1e-2)  # N: the cost is flat to 1e-7 there
    # and the bounds bind: without them the optimum lies elsewhere
    free = solver.solve(x0, x_ref)
    assert free.cost < result.cost * (1 - 1e-6)


def test_a_solves_bounds_do_not_persist_into_the_next_solve():
    ocp, x0, x_ref = falcon_instance(horizon=5, t=1.0)
    solver = SQPSolver(ocp, "osqp", TIGHT)
    before = solver.solve(x0, x_ref)
    solver.solve(x0, x_ref, bounds=_tightened(ocp))
    after = solver.solve(x0, x_ref)
    np.testing.assert_allclose(after.U, before.U, atol=1e-6)


@pytest.mark.parametrize("change, match", [
    (lambda lb, ub: lb.__setitem__((1, 2), ub[1, 2] + 1.0), "stage 1, input 2: lb > ub"),
    (lambda lb, ub: lb.__setitem__((3, 0), -600.0), "stage 3, input 0: lb below the OCP's lb"),
    (lambda lb, ub: ub.__setitem__((0, 3), 501.0), "stage 0, input 3: ub above the OCP's ub"),
])
def test_a_solves_bounds_outside_the_ocps_are_refused_with_the_place(change, match):
    ocp, x0, x_ref = falcon_instance(horizon=5)
    lb, ub = ocp.lb.copy(), ocp.ub.copy()
    change(lb, ub)
    with pytest.raises(InvalidParameterError, match=match):
        SQPSolver(ocp).solve(x0, x_ref, bounds=(lb, ub))
    with pytest.raises(DimensionError, match=r"lb must have shape \(5, 4\), got \(2, 4\)"):
        SQPSolver(ocp).solve(x0, x_ref, bounds=(ocp.lb[:2], ocp.ub))
