"""The SQP engine: condensing, closed forms, an independent NLP solver, backends."""

import os
import warnings

import numpy as np
import pytest
from scipy.optimize import minimize

from models.falcon import FalconVehicle
from sqpmpc import OCP, SQPSettings, SQPSolver, SQPStatus, solve
from sqpmpc.condensing import condense, cost
from sqpmpc.controllers import centralized_ocp
from sqpmpc.errors import DimensionError, InvalidParameterError, UnknownNameError
from sqpmpc.flops import a_priori_ip_iterations, qp_flops, sqp_flops
from sqpmpc.qp import (
    OSQPBackend,
    OSQPSettings,
    QPSolution,
    available_backends,
    make_backend,
)
from sqpmpc.sparse import sparse_terms
from tests.problems import FaultyBackend, LinearDynamics, falcon_instance

TIGHT = SQPSettings(max_iter=200, kkt_tol=1e-10, step_tol=1e-12, warn=False)


def accurate_osqp():
    """Native OSQP with polishing and tight tolerances, for the accuracy comparisons."""
    return OSQPBackend(OSQPSettings(eps_abs=1e-9, eps_rel=1e-9, polishing=True, max_iter=20000))


def _falcon_cost(ocp, x0, x_ref, U):
    X = ocp.dynamics.rollout(x0, U, np.zeros((ocp.horizon, 9)))
    return cost(X, U, x_ref, np.zeros_like(U), ocp.stage_weights, ocp.R)


def test_condensed_gradient_matches_finite_differences():
    ocp, x0, x_ref = falcon_instance("eight", horizon=4, t=2.0)
    rng = np.random.default_rng(1)
    U = rng.uniform(-300, 300, (4, 4))
    X, A, Bm = ocp.dynamics.linearize(x0, U, np.zeros((4, 9)))
    J, g, H = condense(X, A, Bm, U, x_ref, np.zeros_like(U), ocp.stage_weights, ocp.R)
    assert J == pytest.approx(_falcon_cost(ocp, x0, x_ref, U), rel=1e-14)
    h = 1e-3
    fd = np.empty(16)
    for i in range(16):
        E = np.zeros(16)
        E[i] = h
        fd[i] = (
            _falcon_cost(ocp, x0, x_ref, U + E.reshape(4, 4))
            - _falcon_cost(ocp, x0, x_ref, U - E.reshape(4, 4))
        ) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8 * np.abs(g).max())
    # Gauss-Newton Hessian = 2 (S^T W S + R) with S = dX/dU by differences of the rollout.
    S = np.empty((5 * 6, 16))
    for i in range(16):
        E = np.zeros(16)
        E[i] = h
        Xp = ocp.dynamics.rollout(x0, U + E.reshape(4, 4), np.zeros((4, 9)))
        Xm = ocp.dynamics.rollout(x0, U - E.reshape(4, 4), np.zeros((4, 9)))
        S[:, i] = ((Xp - Xm) / (2 * h)).ravel()
    W = np.zeros((30, 30))
    for k in range(5):
        W[6 * k : 6 * k + 6, 6 * k : 6 * k + 6] = ocp.stage_weights[k]
    H_fd = 2 * (S.T @ W @ S + np.kron(np.eye(4), ocp.R))
    np.testing.assert_allclose(H, H_fd, rtol=1e-5, atol=1e-9 * np.abs(H).max())


def test_condensed_hessian_is_the_exact_hessian_of_an_lq_problem():
    dyn = LinearDynamics([[1, 0.1], [0, 1]], [[0.005], [0.1]])
    ocp = OCP(dyn, 6, [10, 1], [0.1], [20, 2], -np.inf, np.inf)
    U = np.linspace(-1, 1, 6).reshape(6, 1)
    x0, x_ref = np.array([1.0, 0.0]), np.zeros((7, 2))
    X, A, Bm = dyn.linearize(x0, U, None)
    _, g, H = condense(X, A, Bm, U, x_ref, np.zeros_like(U), ocp.stage_weights, ocp.R)

    def J(u):
        Uu = u.reshape(6, 1)
        return cost(
            dyn.rollout(x0, Uu, None), Uu, x_ref, np.zeros_like(Uu), ocp.stage_weights, ocp.R
        )

    h = 1e-4
    H_fd = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            ei, ej = np.eye(6)[i] * h, np.eye(6)[j] * h
            u = U.ravel()
            H_fd[i, j] = (J(u + ei + ej) - J(u + ei - ej) - J(u - ei + ej) + J(u - ei - ej)) / (
                4 * h * h
            )
    np.testing.assert_allclose(H, H_fd, rtol=1e-5)


def test_lq_problem_is_solved_in_one_iteration_to_the_normal_equations():
    dyn = LinearDynamics([[1, 0.1], [0, 0.95]], [[0.0], [0.1]])
    N = 8
    ocp = OCP(dyn, N, np.diag([5.0, 1.0]), [[0.5]], np.diag([10.0, 2.0]), -1e3, 1e3)
    x0 = np.array([1.0, -0.5])
    x_ref = np.tile([0.2, 0.0], (N + 1, 1))
    result = solve(ocp, x0, x_ref, backend=accurate_osqp(), settings=TIGHT)
    # Closed form: min ||S U + c - r||_W^2 + ||U||_R^2  =>  (S^T W S + R) U = S^T W (r - c)
    S = np.zeros(((N + 1) * 2, N))
    c = np.zeros((N + 1) * 2)
    x = x0.copy()
    c[:2] = x
    for k in range(N):
        x = dyn.A @ x
        c[2 * (k + 1) : 2 * (k + 2)] = x
        for j in range(k + 1):
            S[2 * (k + 1) : 2 * (k + 2), j] = (np.linalg.matrix_power(dyn.A, k - j) @ dyn.B)[:, 0]
    W = np.zeros(((N + 1) * 2,) * 2)
    for k in range(N + 1):
        W[2 * k : 2 * k + 2, 2 * k : 2 * k + 2] = ocp.stage_weights[k]
    U_star = np.linalg.solve(S.T @ W @ S + 0.5 * np.eye(N), S.T @ W @ (x_ref.ravel() - c))
    np.testing.assert_allclose(result.U.ravel(), U_star, rtol=1e-6, atol=1e-7)
    # One QP gives the solution; the second only confirms stationarity.
    assert result.status.converged
    assert result.sqp_iterations <= 2
    first = solve(
        ocp, x0, x_ref, backend=accurate_osqp(), settings=SQPSettings(max_iter=1, warn=False)
    )
    np.testing.assert_allclose(first.U.ravel(), U_star, rtol=1e-6, atol=1e-7)


def _slsqp(ocp, x0, x_ref, U0):
    """The same discretized problem, solved by scipy's SLSQP in units of 500 N.

    Its cost and gradient are written here in plain numpy (a backward adjoint sweep over
    the model's Jacobians), independent of the engine's condensing and kernels.
    """
    N = ocp.horizon
    s = 500.0
    W, R = ocp.stage_weights, ocp.R

    def f(z):
        U = z.reshape(N, 4) * s
        X, A, Bm = ocp.dynamics.linearize(x0, U, np.zeros((N, 9)))
        E = X - x_ref
        J = sum(E[k] @ W[k] @ E[k] for k in range(N + 1)) + sum(u @ R @ u for u in U)
        lam = 2.0 * W[N] @ E[N]  # dJ/dx_N
        grad = np.empty((N, 4))
        for k in range(N - 1, -1, -1):
            grad[k] = 2.0 * R @ U[k] + Bm[k].T @ lam
            lam = 2.0 * W[k] @ E[k] + A[k].T @ lam
        return J, grad.ravel() * s

    res = minimize(
        f,
        U0.ravel() / s,
        jac=True,
        method="SLSQP",
        bounds=[(-1, 1)] * (4 * N),
        options={"ftol": 1e-14, "maxiter": 2000},
    )
    return res.fun


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
@pytest.mark.parametrize("horizon", [1, 2, 5, 10])
@pytest.mark.parametrize("case", ["near", "far"])
def test_cost_matches_an_independent_nlp_solver(horizon, case, formulation):
    rng = np.random.default_rng(horizon + (0 if case == "near" else 100))
    for trial in range(3):
        trajectory = ["sine", "eight"][trial % 2]
        t = rng.uniform(0, 20)
        ocp, _, _ = falcon_instance(trajectory, horizon, t)
        from models.falcon import FALCON, FalconReference
        from models.trajectories import trajectory_by_name

        ref = FalconReference(trajectory_by_name(trajectory), FALCON)
        x_d = ref.states(np.array([t]))[0]
        spread = (
            [0.05, 0.05, 0.05, 0.05, 0.02, 0.02]
            if case == "near"
            else [1.5, 1.5, 1.0, 0.5, 0.3, 0.3]
        )
        x0 = x_d + rng.uniform(-1, 1, 6) * spread
        x_ref = ref.states(t + np.arange(horizon + 1) * 0.1, x0)
        U0 = np.zeros((horizon, 4))
        ours = solve(
            ocp, x0, x_ref, U0=U0, backend=accurate_osqp(), settings=TIGHT, formulation=formulation
        )
        theirs = _slsqp(ocp, x0, x_ref, U0)
        assert ours.status.converged
        assert ours.cost <= theirs * (1 + 1e-6) + 1e-9
        if case == "far" and horizon >= 5:  # bounds active at the solution
            assert np.max(np.abs(ours.U)) == pytest.approx(500.0)


@pytest.mark.parametrize(
    "backend", ["clarabel", "proxqp", "daqp", "piqp", "quadprog", "highs", "qpsolvers:osqp"]
)
def test_backends_agree_with_native_osqp(backend):
    if backend not in available_backends():
        pytest.skip(f"{backend} not installed")
    ocp, x0, x_ref = falcon_instance("eight", 5, 3.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    ref = solve(ocp, x0, x_ref, backend=accurate_osqp(), settings=TIGHT)
    other = solve(ocp, x0, x_ref, backend=backend, settings=TIGHT)
    tol = {"qpsolvers:osqp": 1e-4, "highs": 1e-5}.get(backend, 1e-6)
    # Near the optimum a backend's rounding may stall the line search: usable, not failed.
    assert other.status.usable
    assert other.cost == pytest.approx(ref.cost, rel=tol)
    np.testing.assert_allclose(other.U, ref.U, atol=500 * tol * 10)


def test_iteration_cap_is_exact():
    ocp, x0, x_ref = falcon_instance("eight", 10, 0.0)
    for cap in (1, 2, 3):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = solve(
                ocp, x0, x_ref, settings=SQPSettings(max_iter=cap, kkt_tol=1e-14, step_tol=1e-14)
            )
        assert r.sqp_iterations == cap
        assert len(r.qp_iterations) == cap
        assert r.status is SQPStatus.MAX_ITERATIONS


@pytest.mark.skipif("MUTANT_UNDER_TEST" in os.environ,
                    reason="mutmut's trampolines add stack frames between caller and engine")
@pytest.mark.parametrize("compiled", [True, False])
def test_non_convergence_is_a_status_and_a_warning_at_the_callers_line(compiled):
    ocp, x0, x_ref = falcon_instance("eight", 10, 0.0)
    solver = SQPSolver(ocp, settings=SQPSettings(max_iter=1, kkt_tol=1e-14), compiled=compiled)
    with pytest.warns(UserWarning, match="did not converge") as caught:
        r = solver.solve(x0, x_ref)
    assert caught[0].filename == __file__  # attributed to the solve's caller, not the engine
    assert r.status is SQPStatus.MAX_ITERATIONS
    assert np.all(np.isfinite(r.U))


def test_osqp_workspace_is_set_up_once_and_updated():
    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    solver = SQPSolver(ocp, "osqp", TIGHT, compiled=False)
    for t in range(5):
        solver.solve(x0 + 0.01 * t, x_ref)
    assert isinstance(solver.backend, OSQPBackend)
    assert solver.backend.setups == 1


@pytest.mark.parametrize("horizon", [1, 3, 12])
def test_sparse_terms_match_the_condensed_cost_and_gradient(horizon):
    ocp, x0, x_ref = falcon_instance("eight", horizon, 2.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    U = np.random.default_rng(horizon).uniform(-400, 400, (horizon, 4))
    params = np.zeros((horizon, 9))
    X, A, Bm = ocp.dynamics.linearize(x0, U, params)
    J, g, _ = condense(X, A, Bm, U, x_ref, np.zeros_like(U), ocp.stage_weights, ocp.R)
    scale = np.full(4 * horizon, 500.0)
    J_s, g_s, q, _ = sparse_terms(
        X, A, Bm, U, x_ref, np.zeros_like(U), ocp.stage_weights, ocp.R, scale
    )
    assert J_s == pytest.approx(J, rel=1e-12)
    np.testing.assert_allclose(g_s, g, rtol=1e-10, atol=1e-8 * np.abs(g).max())
    assert q.size == horizon * (4 + 6)


@pytest.mark.parametrize("n_general, compiled", [(0, True), (1, True), (1, False)])
def test_sparse_and_condensed_formulations_give_the_same_solution(n_general, compiled):
    ocp, x0, x_ref = falcon_instance("sine", 15, 4.0, x0=[1.0, -0.5, 0.5, 0.2, 0.0, 0.0])
    if n_general:
        ocp = OCP(ocp.dynamics, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub, n_general=1)
    G = np.ones((1, 60)) if n_general else None
    g = np.array([-200.0]) if n_general else None
    dense = solve(ocp, x0, x_ref, G=G, g=g, backend=accurate_osqp(), settings=TIGHT,
                  formulation="condensed", compiled=compiled)
    banded = solve(ocp, x0, x_ref, G=G, g=g, backend=accurate_osqp(), settings=TIGHT,
                   formulation="sparse", compiled=compiled)
    assert dense.status.usable and banded.status.usable
    assert banded.cost == pytest.approx(dense.cost, rel=1e-9)
    np.testing.assert_allclose(banded.U, dense.U, atol=0.05)  # N; the cost is flat there
    if n_general:
        assert (G @ banded.U.ravel())[0] <= g[0] + 1e-6


def test_formulation_choice_and_its_errors():
    ocp, _, _ = falcon_instance("sine", 12, 0.0)
    assert SQPSolver(ocp, "osqp", formulation="auto").formulation == "sparse"
    assert (
        SQPSolver(falcon_instance("sine", 5, 0.0)[0], formulation="auto").formulation == "condensed"
    )
    with pytest.raises(UnknownNameError, match="'banded'"):
        SQPSolver(ocp, formulation="banded")
    if "daqp" in available_backends():
        with pytest.raises(InvalidParameterError, match="native OSQP"):
            SQPSolver(ocp, "daqp", formulation="sparse")
        assert SQPSolver(ocp, "daqp", formulation="auto").formulation == "condensed"


def test_flops_model_by_hand_for_twenty_decision_variables():
    # (9) with N m = 20: i_IP (2/3 * 8000 + 2 * 400) = i_IP * 6133.33...
    assert qp_flops(20, 7) == pytest.approx(7 * (16000 / 3 + 800))
    i_ip = np.sqrt(20) * np.log(1e6)
    assert a_priori_ip_iterations(20, 1e-6) == pytest.approx(i_ip)
    measured, a_priori = sqp_flops(20, [10, 5, 3], 1e-6)
    assert measured == pytest.approx(18 * (16000 / 3 + 800))
    assert a_priori == pytest.approx(3 * i_ip * (16000 / 3 + 800))


@pytest.mark.parametrize("compiled", [False, True])
def test_result_reports_flops_of_its_own_iterations(compiled):
    import time

    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    solver = SQPSolver(ocp, settings=TIGHT, compiled=compiled)
    start = time.perf_counter()
    r = solver.solve(x0, x_ref)
    assert r.timings["total"] <= time.perf_counter() - start  # s, within the call
    assert r.flops["measured"] == pytest.approx(sqp_flops(20, r.qp_iterations, 1e-6)[0])
    # OSQP's own timers (update, solve) inside the engine's wall clock
    assert r.timings["qp_update"] + r.timings["qp_solve"] <= r.timings["total"]
    assert min(r.timings.values()) >= 0.0
    t = r.timings  # one set of phases on both paths, OSQP's own inside the QP phase
    assert set(t) == {"total", "qp", "qp_update", "qp_solve", "engine"}
    assert t["qp_update"] + t["qp_solve"] <= t["qp"] <= t["total"]
    assert t.engine == t["total"] - t["qp"] and t.qp == t["qp"]


def test_unknown_backend_lists_the_installed_ones():
    with pytest.raises(UnknownNameError, match="installed: osqp"):
        make_backend("nosuchsolver")


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"horizon": 0}, "horizon"),
        ({"R": [[0.0]]}, "positive definite"),
        ({"Q": [[1.0, 2.0], [0.0, 1.0]]}, "symmetric"),
        ({"Q": [-1.0, 1.0]}, "semidefinite"),
        ({"lb": 1.0, "ub": -1.0}, "lb must not exceed ub"),
        ({"Q": [1.0, 2.0, 3.0]}, "shape"),
    ],
)
def test_ocp_rejects_bad_structure(kwargs, match):
    args = {
        "dynamics": LinearDynamics(np.eye(2), [[0.0], [1.0]]),
        "horizon": 3,
        "Q": [1.0, 1.0],
        "R": [[1.0]],
        "P": [1.0, 1.0],
        "lb": -1.0,
        "ub": 1.0,
        **kwargs,
    }
    with pytest.raises(
        InvalidParameterError if "shape" not in match else DimensionError, match=match
    ):
        OCP(**args)


def test_solve_rejects_bad_data():
    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    with pytest.raises(DimensionError, match=r"x_ref must have shape \(6, 6\)"):
        solve(ocp, x0, x_ref[:-1])
    bad = x0.copy()
    bad[0] = np.nan
    with pytest.raises(InvalidParameterError, match="finite"):
        solve(ocp, bad, x_ref)


class _AlteredJacobians:
    """A model whose Jacobians (not its states) ``alter(call, A, B)`` changes; calls counted."""

    def __init__(self, inner, alter):
        self.inner, self.alter, self.calls = inner, alter, 0
        self.nx, self.nu, self.n_params = inner.nx, inner.nu, inner.n_params

    def rollout(self, *args):
        return self.inner.rollout(*args)

    def linearize(self, *args):
        self.calls += 1
        X, A, B = self.inner.linearize(*args)
        return (X, *self.alter(self.calls, A, B))


@pytest.mark.parametrize("bad_from, message", [
    (1, "NaN or inf in the model at the initial guess"), (2, "NaN or inf in the model")])
def test_a_model_whose_jacobians_turn_nan_ends_the_python_loop_with_a_status(bad_from, message):
    ocp, x0, x_ref = falcon_instance("eight", 5, 1.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    model = _AlteredJacobians(ocp.dynamics, lambda call, A, B: (
        np.full_like(A, np.nan) if call >= bad_from else A, B))  # NaN from call bad_from on
    sick = OCP(model, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub)
    r = SQPSolver(sick, settings=TIGHT).solve(x0, x_ref)
    assert r.status is SQPStatus.NUMERICAL_ERROR and r.message == message
    assert np.isfinite(r.U).all() and np.isfinite(r.cost)  # the last finite iterate


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_an_rti_prepared_on_a_non_finite_model_feeds_back_its_guess_as_a_failed_qp(formulation):
    ocp, x0, x_ref = falcon_instance("eight", 5, 1.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    model = _AlteredJacobians(ocp.dynamics, lambda call, A, B: (np.full_like(A, np.nan), B))
    sick = OCP(model, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub)
    U0 = np.tile([20.0, -20.0, 10.0, 0.0], (5, 1))
    solver = SQPSolver(sick, settings=TIGHT, formulation=formulation)
    solver.prepare(x0, x_ref, U0=U0)
    r = solver.feedback(x0)
    assert r.status is SQPStatus.QP_FAILED and r.message == "RTI QP failed: model not finite"
    np.testing.assert_array_equal(r.U, U0)  # the prepared guess, untouched
    assert r.qp_iterations == [0]


def test_an_rti_whose_hessian_overflows_while_its_gradient_stays_finite_is_a_failed_qp():
    """Input Jacobians of 1e160: the condensed H = S' W S + R overflows, its gradient not."""
    ocp, x0, x_ref = falcon_instance("eight", 5, 1.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    model = _AlteredJacobians(ocp.dynamics, lambda call, A, B: (A, 1e160 * B))
    sick = OCP(model, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub)
    U0 = np.tile([20.0, -20.0, 10.0, 0.0], (5, 1))
    solver = SQPSolver(sick, settings=TIGHT, formulation="condensed")
    solver.prepare(x0, x_ref, U0=U0)
    r = solver.feedback(x0)
    assert r.status is SQPStatus.QP_FAILED and r.message == "RTI QP failed: model not finite"
    np.testing.assert_array_equal(r.U, U0)


@pytest.mark.parametrize("bound", [0.5, 100.0, 2000.0])  # N; |g| below and above 1
def test_a_guess_on_a_rows_boundary_meets_it_whatever_the_rows_size(bound):
    """sum(u_0) <= bound with the guess's first thrusts summing to it exactly.

    A QP failure from such a guess is the QP's, not the guess's.
    """
    base = centralized_ocp(FalconVehicle(), 2)
    ocp = OCP(base.dynamics, 2, base.Q, base.R, base.P, base.lb, base.ub, n_general=1)
    G = np.zeros((1, 8))
    G[0, :4] = 1.0
    U0 = np.full((2, 4), bound / 4)
    x0 = np.array([0.5, 0, 0, 0, 0, 0.0])
    solver = SQPSolver(ocp, FaultyBackend("fail", every=1), SQPSettings(warn=False))
    r = solver.solve(x0, np.zeros((3, 6)), G=G, g=np.array([bound]), U0=U0)
    assert r.status is SQPStatus.QP_FAILED
    assert r.message == "QP 1 failed: injected failure"
    r = solver.solve(x0, np.zeros((3, 6)), G=G, g=np.array([bound * (1 - 1e-3)]), U0=U0)
    assert r.message == "QP 1 failed: injected failure (the initial guess violates G U <= g)"


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_the_python_loop_returns_the_states_of_its_inputs(formulation):
    ocp, x0, x_ref = falcon_instance("eight", 12, 1.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    r = SQPSolver(ocp, settings=TIGHT, formulation=formulation, compiled=False).solve(x0, x_ref)
    assert r.status.converged
    np.testing.assert_allclose(r.X, ocp.dynamics.rollout(x0, r.U, np.zeros((12, 9))),
                               rtol=1e-12, atol=1e-12)
    assert r.cost == pytest.approx(_falcon_cost(ocp, x0, x_ref, r.U), rel=1e-12)


@pytest.mark.parametrize("settings", [TIGHT, SQPSettings(warn=False),
                                      SQPSettings(max_iter=2, warn=False)],
                         ids=["tight", "default", "two-iterations"])
@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_the_python_loop_linearizes_once_for_each_qp_and_never_after_it_stops(
        formulation, settings):
    ocp, x0, x_ref = falcon_instance("eight", 8, 3.0, x0=[0.4, -0.3, 1.0, 0.2, 0.0, 0.1])
    model = _AlteredJacobians(ocp.dynamics, lambda call, A, B: (A, B))  # counts, changes none
    counted = OCP(model, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub)
    r = SQPSolver(counted, settings=settings, formulation=formulation,
                  compiled=False).solve(x0, x_ref)
    # the first linearization feeds the first QP, each accepted step's the next one: a
    # loop that stops (converged, minimal step, iteration limit) linearizes no more
    assert r.sqp_iterations > 0 and model.calls == r.sqp_iterations, (r.status, model.calls)


@pytest.mark.parametrize("formulation, compiled", [("condensed", False), ("condensed", True),
                                                   ("sparse", False), ("sparse", True)])
def test_a_solve_prints_nothing(formulation, compiled, capfd):
    ocp, x0, x_ref = falcon_instance("sine", 6, 1.0)
    capfd.readouterr()
    r = SQPSolver(ocp, settings=TIGHT, formulation=formulation, compiled=compiled).solve(x0, x_ref)
    assert r.status.converged
    out, err = capfd.readouterr()  # OSQP's C library prints its banner unless told not to
    assert out == "" and err == ""


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("limit", [1, 3])
def test_an_iteration_limit_says_which_limit_stopped_the_loop(compiled, limit):
    ocp, x0, x_ref = falcon_instance("eight", 8, 3.0, x0=[0.4, -0.3, 1.0, 0.2, 0.0, 0.1])
    r = SQPSolver(ocp, settings=SQPSettings(max_iter=limit, warn=False),
                  compiled=compiled).solve(x0, x_ref)
    assert r.status is SQPStatus.MAX_ITERATIONS and r.sqp_iterations == limit
    assert r.message == f"stopped at i_SQP,max = {limit}"


def test_an_ocps_stage_weights_are_q_at_each_stage_then_p_at_the_end():
    Q, P = np.diag([1.0, 2, 3, 4, 5, 6]), 7 * np.eye(6)
    ocp = OCP(falcon_instance("sine", 3)[0].dynamics, 3, Q, np.eye(4), P, -500.0, 500.0)
    np.testing.assert_array_equal(ocp.stage_weights, np.stack([Q, Q, Q, P]))


def test_an_ocps_bounds_in_any_form_are_stored_per_stage_and_bind_the_solve():
    dyn = falcon_instance("sine", 4)[0].dynamics
    per_input, per_stage = np.array([-100.0, -200, -300, -400]), np.full((4, 4), 500.0)
    per_stage[2] = 50.0  # stage 2's thrusts at most 50 N
    Q = np.diag([1e4, 1e4, 1e4, 1, 1, 1])  # position errors dominate the thrusts' cost
    ocp = OCP(dyn, 4, Q, 1e-6 * np.eye(4), Q, per_input, per_stage)
    assert (ocp.nx, ocp.nu, ocp.n_decision) == (6, 4, 16)
    np.testing.assert_array_equal(ocp.lb, np.tile(per_input, (4, 1)))
    np.testing.assert_array_equal(ocp.ub, per_stage)
    np.testing.assert_array_equal(OCP(dyn, 4, np.eye(6), np.eye(4), np.eye(6), -7.0, 7.0).lb,
                                  np.full((4, 4), -7.0))
    x0, x_ref = np.zeros(6), np.tile([5.0, 0, 0, 0, 0, 0], (5, 1))  # 5 m ahead: full surge
    r = SQPSolver(ocp, settings=TIGHT).solve(x0, x_ref)
    assert np.all(r.U >= ocp.lb - 1e-6) and np.all(r.U <= ocp.ub + 1e-6)
    assert r.U[2].max() == pytest.approx(50.0, abs=1e-3)  # the stage bound binds


@pytest.mark.parametrize("compiled", [True, False])
def test_a_model_that_overflows_at_the_initial_guess_is_a_named_numerical_error(compiled):
    ocp, _, x_ref = falcon_instance("sine", 5, 0.0)
    x0 = np.array([0.0, 0.0, 0.0, 1e200, 1e200, 0.0])  # finite, but u|u| overflows (m/s)
    with np.errstate(all="ignore"):
        r = SQPSolver(ocp, settings=TIGHT, compiled=compiled).solve(x0, x_ref)
    assert r.status is SQPStatus.NUMERICAL_ERROR and r.sqp_iterations == 0
    assert r.message == "NaN or inf in the model at the initial guess"


def test_an_ocp_keeps_its_counts_as_integers_whatever_number_type_they_came_in():
    dyn = falcon_instance("sine", 4)[0].dynamics
    ocp = OCP(dyn, np.int64(4), np.eye(6), np.eye(4), np.eye(6), -500.0, 500.0,
              n_general=np.int64(1))
    assert (ocp.horizon, ocp.n_general) == (4, 1)
    assert type(ocp.horizon) is int and type(ocp.n_general) is int
    x0, x_ref = np.zeros(6), np.zeros((5, 6))
    r = SQPSolver(ocp, settings=TIGHT).solve(x0, x_ref, G=np.ones((1, 16)), g=np.array([1.0]))
    assert r.status.converged


@pytest.mark.parametrize("compiled", [True, False])
def test_a_cut_step_that_no_longer_lowers_the_cost_says_so(compiled):
    ocp, x0, x_ref = falcon_instance("eight", 8, 3.0, x0=[0.4, -0.3, 1.0, 0.2, 0.0, 0.1])
    r = SQPSolver(ocp, settings=TIGHT, compiled=compiled).solve(x0, x_ref)
    # this instance ends on a cut step (alpha < 1) within rounding of the last cost
    assert r.status is SQPStatus.MINIMAL_STEP
    assert r.message.endswith(f"after {r.sqp_iterations} QPs, no further decrease"), r.message


@pytest.mark.parametrize("compiled", [True, False])
def test_tracked_phases_are_the_sums_of_the_solves_timings_from_zero(compiled):
    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    solver = SQPSolver(ocp, settings=TIGHT, compiled=compiled)
    solver.solve(x0, x_ref)  # before tracking: not counted
    totals = solver.track_phases()
    results = [solver.solve(x0, x_ref), solver.solve(x0 + 0.01, x_ref)]
    assert set(totals) == set(results[0].timings)
    for key, seconds in totals.items():
        assert seconds == pytest.approx(sum(r.timings[key] for r in results), rel=1e-12)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_a_wrong_input_jacobian_fails_the_line_search_and_the_loop_stops_there(formulation):
    """dF/du of the wrong sign: the QP's direction raises the true cost.

    The search finds no sufficient decrease, and the loop ends without linearizing again.
    """
    ocp, x0, x_ref = falcon_instance("eight", 8, 3.0, x0=[0.4, -0.3, 1.0, 0.2, 0.0, 0.1])

    model = _AlteredJacobians(ocp.dynamics, lambda call, A, B: (A, -B))
    wrong = OCP(model, ocp.horizon, ocp.Q, ocp.R, ocp.P, ocp.lb, ocp.ub)
    r = SQPSolver(wrong, settings=TIGHT, formulation=formulation, compiled=False).solve(x0, x_ref)
    assert r.status is SQPStatus.LINE_SEARCH_FAILED
    assert r.message.startswith("no sufficient decrease along QP direction 1")
    assert model.calls == r.sqp_iterations == 1
    assert r.cost == pytest.approx(_falcon_cost(ocp, x0, x_ref, r.U), rel=1e-12)  # its start


@pytest.mark.parametrize("compiled", [True, False])
def test_a_fixed_input_and_a_bound_in_name_only_leave_the_inputs_unscaled(compiled):
    """An input is scaled by half its bound range, unless that is 0 or beyond SCALE_LIMIT.

    A fixed input (range 0) or a bound in name only changes nothing else.
    """
    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    lb, ub = np.full((5, 4), -500.0), np.full((5, 4), 500.0)
    lb[:, 0] = ub[:, 0] = 100.0  # N: thruster 0 held at 100 N
    loose = ub.copy()
    loose[:, 1] = 1e15  # N: thruster 1 bounded above in name only
    runs = {}
    for name, upper in (("fixed", ub), ("loose", loose)):
        bounded = OCP(ocp.dynamics, 5, ocp.Q, ocp.R, ocp.P, lb, upper)
        runs[name] = SQPSolver(bounded, accurate_osqp(), TIGHT, compiled=compiled).solve(x0, x_ref)
        assert np.isfinite(runs[name].U).all() and runs[name].status.converged
        np.testing.assert_allclose(runs[name].U[:, 0], 100.0, atol=1e-6)
    # thruster 1's upper bound of 500 N is inactive here, so 1e15 N finds the same plan
    assert np.all(runs["fixed"].U[:, 1] < 499.0)
    # to 0.05 N: the SQP's stopping test is in the scaled inputs, which thruster 1 left
    np.testing.assert_allclose(runs["loose"].U, runs["fixed"].U, atol=0.05)


@pytest.mark.parametrize("compiled", [True, False])
def test_unchecked_integer_and_fortran_order_arrays_solve_as_their_float_copies(compiled):
    # check=False skips validation, not the kernels' own conversion: raw memory read as
    # float64 in C order would turn these into other numbers
    ocp, _, x_ref = falcon_instance("sine", 5, 0.0)
    x0 = np.array([1, 0, 0, 0, 0, 0])  # int64
    U0 = np.asfortranarray(np.tile([10, -10, 5, 0], (5, 1)))  # int64, Fortran order
    plain = SQPSolver(ocp, settings=TIGHT, compiled=compiled).solve(
        x0.astype(float), x_ref, U0=U0.astype(float))
    odd = SQPSolver(ocp, settings=TIGHT, compiled=compiled).solve(
        x0, np.asfortranarray(x_ref), U0=U0, check=False)
    assert plain.status.converged and x_ref.flags.c_contiguous
    np.testing.assert_array_equal(odd.U, plain.U)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_the_python_loops_phases_sum_over_its_iterations(formulation, monkeypatch):
    """A clock that ticks 1 ms a reading: each QP phase lasts at least a tick each QP."""
    import itertools
    import time

    ocp, x0, x_ref = falcon_instance("eight", 8, 3.0, x0=[0.4, -0.3, 1.0, 0.2, 0.0, 0.1])
    solver = SQPSolver(ocp, settings=TIGHT, formulation=formulation, compiled=False)
    ticks = itertools.count()
    monkeypatch.setattr(time, "perf_counter", lambda: next(ticks) * 1e-3)  # s
    r = solver.solve(x0, x_ref)
    monkeypatch.undo()
    n = r.sqp_iterations  # QPs; a line search after each but perhaps the last
    assert n >= 3, r.message
    tick = 1e-3 - 1e-12
    assert r.timings["qp_update"] >= n * tick and r.timings["qp_solve"] >= n * tick
    assert r.timings["qp"] >= r.timings["qp_update"] + r.timings["qp_solve"] + n * tick
    assert r.timings["engine"] >= tick  # the start, before the first QP


def test_a_backend_that_gives_no_multipliers_still_converges_to_the_optimum():
    """Without duals the KKT test falls back on the QP's own stationarity, S H S dz."""

    class NoDuals:
        name, eps = "no-duals", 1e-9

        def __init__(self):
            self.inner = OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, polishing=True))
            self.phase_time = self.inner.phase_time

        def solve(self, *args, **kwargs):
            s = self.inner.solve(*args, **kwargs)
            return QPSolution(s.x, None, s.status, s.iterations, s.message)

    ocp, x0, x_ref = falcon_instance("eight", 6, 1.0, x0=[0.3, 0.5, 2.0, 0.1, 0.0, 0.0])
    blind = SQPSolver(ocp, backend=NoDuals(), settings=TIGHT).solve(x0, x_ref)
    seeing = SQPSolver(ocp, backend=NoDuals().inner, settings=TIGHT,
                       compiled=False).solve(x0, x_ref)
    assert blind.duals is None and blind.status.converged, blind.message
    np.testing.assert_allclose(blind.U, seeing.U, atol=1e-4)  # N, of up to 500
    assert blind.cost == pytest.approx(seeing.cost, rel=1e-9)


def test_the_one_call_solve_starts_from_its_initial_guess():
    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    U0 = np.tile([50.0, -50.0, 20.0, 0.0], (5, 1))  # N
    one_qp = SQPSettings(max_iter=1, warn=False)
    called = solve(ocp, x0, x_ref, U0=U0, settings=one_qp)
    np.testing.assert_array_equal(called.U, SQPSolver(ocp, settings=one_qp).solve(
        x0, x_ref, U0=U0).U)
    from_zero = SQPSolver(ocp, settings=one_qp).solve(x0, x_ref)
    assert np.abs(called.U - from_zero.U).max() > 1e-6  # the guess mattered


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_a_python_models_exception_is_raised_from_the_solve_that_met_it(formulation):
    """A model's callbacks run inside compiled code, which cannot raise.

    The exception is kept and raised once the compiled call returns, with its own message.
    """

    class Broken(LinearDynamics):
        def __init__(self, fail_after):
            super().__init__([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]])
            self.calls, self.fail_after = 0, fail_after

        def rollout(self, x0, U, params):
            self.calls += 1
            if self.calls > self.fail_after:
                raise ValueError(f"rollout {self.calls} broke")
            return super().rollout(x0, U, params)

    for fail_after in (0, 1):  # in the first linearization; in the first line search
        ocp = OCP(Broken(fail_after), 6, [10.0, 1.0], [0.1], [20.0, 2.0], -1.0, 1.0)
        solver = SQPSolver(ocp, settings=TIGHT, formulation=formulation)
        with pytest.raises(ValueError, match=f"rollout {fail_after + 1} broke"):
            solver.solve(np.array([1.0, 0.0]), np.zeros((7, 2)))
