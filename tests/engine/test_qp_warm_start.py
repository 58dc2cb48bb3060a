"""The QP of an SQP iteration warm-starts from the last usable QP's duals, never a failed one's.

``CondensedQP`` and ``SparseQP`` (the plain driver's iteration QPs) keep the duals of
their last usable solution for the next QP; a failed QP leaves them as they were. And
OSQP's answer is copied out of its workspace, which the next solve overwrites.
"""

import numpy as np
import osqp

from sqpmpc import SQPSettings, SQPSolver
from sqpmpc.qp import OSQPBackend, QPSolution, QPStatus
from sqpmpc.qp.osqp_native import osqp_solution
from tests.problems import falcon_instance


def _workspace(formulation: str, backend):
    """The plain driver's iteration QP and the workspace holding its data at a guess."""
    ocp, x0, x_ref = falcon_instance()
    solver = SQPSolver(ocp, backend, SQPSettings(warn=False), formulation=formulation,
                       compiled=False)
    U = np.random.default_rng(1).uniform(-300, 300, (ocp.horizon, ocp.nu))
    solver.prepare(x0, x_ref, U0=U)  # the QP at U, written into the workspace
    return solver._driver.qp, solver._arrays


class Spying(OSQPBackend):
    """Native OSQP that records the dual warm start of each call and fails on request.

    A requested failure still returns duals, as OSQP's certificate of primal infeasibility
    does: a failed QP's duals, present or not, are no warm start.
    """

    def __init__(self):
        super().__init__()
        self.warm, self.fail_next = [], False

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None):
        self.warm.append(None if y0 is None else y0.copy())
        if self.fail_next:
            self.fail_next = False
            rows = lb.size + (0 if G is None else G.shape[0])
            return QPSolution(None, np.full(rows, 7.0), QPStatus.FAILED, 3, "injected")
        return super().solve(H, q, lb, ub, G, h, x0, y0)


def test_the_condensed_qp_warm_starts_from_the_last_usable_qps_duals():
    backend = Spying()
    qp, data = _workspace("condensed", backend)
    q = data.q.copy()
    first = qp.solve(data)
    assert backend.warm[0] is None and first.status.usable  # nothing to start from
    backend.fail_next = True
    data.q[:] = 2.0 * q
    failed = qp.solve(data)
    assert failed.status is QPStatus.FAILED
    np.testing.assert_array_equal(backend.warm[1], first.y)
    data.q[:] = 0.5 * q
    third = qp.solve(data)
    np.testing.assert_array_equal(backend.warm[2], first.y)  # not the failed one's
    assert not np.array_equal(third.y, first.y)
    data.q[:] = q
    qp.solve(data)
    np.testing.assert_array_equal(backend.warm[3], third.y)  # the newest usable one's


def test_the_sparse_qp_warm_starts_from_the_last_usable_qps_duals():
    qp, data = _workspace("sparse", "osqp")
    first = qp.solve(data)
    assert first.status.usable
    warm = []
    start = qp._solver.warm_start
    qp._solver.warm_start = lambda x, y: (warm.append(y.copy()), start(x=x, y=y))[1]
    lower = data.lower.copy()
    data.lower[:] = data.upper + 1.0  # lower above upper: refused before the solve
    crossed = qp.solve(data)
    assert crossed.status is QPStatus.FAILED and crossed.x is None
    data.lower[:] = lower
    qp.solve(data)
    assert len(warm) == 1  # the refused QP never reached the solve
    full_duals = warm[0]  # the first QP's duals, all of its rows (dynamics first)
    np.testing.assert_array_equal(full_duals[-first.y.size:], first.y)


def test_osqps_answer_is_a_copy_of_its_workspace():
    x, y = np.array([1.0, 2.0]), np.array([3.0, 4.0, 5.0])
    solution = osqp_solution(int(osqp.SolverStatus.OSQP_SOLVED), "solved", 7, x, y)
    x[:], y[:] = -1.0, -1.0  # OSQP writes its next iterate there
    np.testing.assert_array_equal(solution.x, [1.0, 2.0])
    np.testing.assert_array_equal(solution.y, [3.0, 4.0, 5.0])
    inexact = osqp_solution(int(osqp.SolverStatus.OSQP_MAX_ITER_REACHED),
                            "maximum iterations reached", 4000, np.ones(2), np.ones(3))
    assert inexact.status is QPStatus.INACCURATE and inexact.x is not None
