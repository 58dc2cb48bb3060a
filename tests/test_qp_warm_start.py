"""The QP of an SQP iteration warm-starts from the last usable QP's duals, never a failed one's.

``CondensedQP`` and ``SparseQP`` keep the duals of their last usable solution for the
next QP; a failed QP leaves them as they were. And OSQP's answer is copied out of its
workspace, which the next solve overwrites.
"""

import numpy as np

from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import centralized_ocp
from sqpmpc.iteration_qp import CondensedQP
from sqpmpc.qp import OSQPBackend, QPSolution, QPStatus
from sqpmpc.qp.osqp_native import osqp_solution
from sqpmpc.sparse import SparseQP, SparseStructure


def _linearized(horizon=5):
    ocp = centralized_ocp(FalconVehicle(), horizon)
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    x0 = np.array([0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    x_ref = reference.states(np.arange(horizon + 1) * 0.1, x0)
    U = np.random.default_rng(1).uniform(-300, 300, (horizon, 4))
    params = np.zeros((horizon, ocp.dynamics.n_params))
    X, A, B = ocp.dynamics.linearize(x0, U, params)
    scale = np.full(horizon * 4, 500.0)
    lbs, ubs = (-500.0 - U.ravel()) / scale, (500.0 - U.ravel()) / scale
    return ocp, U, x_ref, params, (X, A, B), scale, lbs, ubs


class Spying(OSQPBackend):
    """Native OSQP that records the dual warm start of each call and fails on request."""

    def __init__(self):
        super().__init__()
        self.warm, self.fail_next = [], False

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None):
        self.warm.append(None if y0 is None else y0.copy())
        if self.fail_next:
            self.fail_next = False
            return QPSolution(None, None, QPStatus.FAILED, 3, "injected")
        return super().solve(H, q, lb, ub, G, h, x0, y0)


def test_the_condensed_qp_warm_starts_from_the_last_usable_qps_duals():
    ocp, U, x_ref, params, (X, A, B), scale, lbs, ubs = _linearized()
    backend = Spying()
    qp = CondensedQP(backend, ocp.stage_weights, ocp.R, scale, 0, 0.0, None)
    _, grad, data = qp.terms(X, A, B, U, x_ref, np.zeros_like(U), params)
    first = qp.solve(data, grad, lbs, ubs, None, None)
    assert backend.warm[0] is None and first.status.usable  # nothing to start from
    backend.fail_next = True
    failed = qp.solve(data, 2.0 * grad, lbs, ubs, None, None)
    assert failed.status is QPStatus.FAILED
    np.testing.assert_array_equal(backend.warm[1], first.y)
    third = qp.solve(data, 0.5 * grad, lbs, ubs, None, None)
    np.testing.assert_array_equal(backend.warm[2], first.y)  # not the failed one's
    qp.solve(data, grad, lbs, ubs, None, None)
    np.testing.assert_array_equal(backend.warm[3], third.y)  # the newest usable one's


def test_the_sparse_qp_warm_starts_from_the_last_usable_qps_duals():
    ocp, U, x_ref, params, (X, A, B), scale, lbs, ubs = _linearized()
    qp = SparseQP(SparseStructure(5, ocp.nx, 4, 0, ocp.stage_weights, ocp.R, scale))
    _, grad, data = qp.terms(X, A, B, U, x_ref, np.zeros_like(U), params)
    first = qp.solve(data, grad, lbs, ubs, None, None)
    assert first.status.usable
    warm = []
    start = qp._solver.warm_start
    qp._solver.warm_start = lambda x, y: (warm.append(y.copy()), start(x=x, y=y))[1]
    crossed = qp.solve(data, grad, ubs + 1.0, ubs, None, None)  # lower above upper: refused
    assert crossed.status is QPStatus.FAILED and crossed.x is None
    qp.solve(data, grad, lbs, ubs, None, None)
    assert len(warm) == 1  # the refused QP never reached the solve
    full_duals = warm[0]  # the first QP's duals, all of its rows (dynamics first)
    np.testing.assert_array_equal(full_duals[-first.y.size:], first.y)


def test_osqps_answer_is_a_copy_of_its_workspace():
    x, y = np.array([1.0, 2.0]), np.array([3.0, 4.0, 5.0])
    solution = osqp_solution("solved", 7, x, y)
    x[:], y[:] = -1.0, -1.0  # OSQP writes its next iterate there
    np.testing.assert_array_equal(solution.x, [1.0, 2.0])
    np.testing.assert_array_equal(solution.y, [3.0, 4.0, 5.0])
    inexact = osqp_solution("maximum iterations reached", 4000, np.ones(2), np.ones(3))
    assert inexact.status is QPStatus.INACCURATE and inexact.x is not None
