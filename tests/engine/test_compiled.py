"""The compiled SQP path against the Python one; RTI; the exact Hessian against differences."""

import dataclasses
import re
import warnings

import numpy as np
import pytest

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc import OCP, SQPSolver, kernel
from sqpmpc.condensing import condense
from sqpmpc.controllers import MDMPC, NMPC, centralized_ocp
from sqpmpc.errors import InvalidParameterError
from sqpmpc.qp import OSQPBackend, OSQPSettings, daqp_c, osqp_c
from sqpmpc.sqp import SQPSettings

X0 = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])


def _reference(steps=40):
    return FalconReference(trajectory_by_name("sine"), FALCON, steps * 0.1 + 2)


def _loop(controller, steps):
    x, out = X0.copy(), []
    for k in range(steps):
        cmd = controller.command(k * 0.1, x)
        out.append((cmd.thrusts.copy(), cmd.stats.sqp_iter, cmd.stats.qp_iter, cmd.stats.status))
        x = step(x, cmd.tau)
    return out


@pytest.mark.parametrize("horizon, formulation", [(5, "condensed"), (20, "sparse")])
def test_compiled_nmpc_closed_loop_equals_the_python_loop(horizon, formulation):
    reference = _reference()
    runs = [_loop(NMPC(FalconVehicle(), reference, horizon=horizon, formulation=formulation,
                       compiled=compiled), 30) for compiled in (True, False)]
    for (u_c, sqp_c, qp_c, st_c), (u_p, sqp_p, qp_p, st_p) in zip(*runs, strict=True):
        assert (sqp_c, qp_c, st_c) == (sqp_p, qp_p, st_p)
        np.testing.assert_allclose(u_c, u_p, rtol=0, atol=1e-9)


def test_compiled_mdmpc_with_its_contraction_rows_equals_the_python_loop():
    reference = _reference()
    law = Backstepping(reference)
    compiled = MDMPC(FalconVehicle(), reference, law=law, horizon=5)
    python = MDMPC(FalconVehicle(), reference, law=law, horizon=5)
    for prob in python.problems(5):
        prob.solver = SQPSolver(prob.ocp, "osqp", prob.solver.settings, "condensed",
                                compiled=False)
    assert all(p.solver.compiled for p in compiled.problems(5))
    for a, b in zip(_loop(compiled, 25), _loop(python, 25), strict=True):
        assert a[1:] == b[1:]
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)


def test_qpsolvers_backends_keep_the_python_path():
    solver = SQPSolver(centralized_ocp(FalconVehicle(), 5), backend="clarabel")
    assert not solver.compiled
    with pytest.raises(InvalidParameterError, match="not native OSQP, nor native DAQP"):
        SQPSolver(centralized_ocp(FalconVehicle(), 5), backend="clarabel", compiled=True)
    with pytest.raises(InvalidParameterError, match="not native OSQP, nor native DAQP"):
        SQPSolver(centralized_ocp(FalconVehicle(), 5), backend="qpsolvers:daqp", compiled=True)


# -- DAQP's C API ---------------------------------------------------------------------------
def test_daqp_c_api_passes_its_layout_checks():
    api, why = daqp_c.c_api()
    assert api is not None, why


def test_without_daqp_installed_its_c_api_is_refused_and_says_so(monkeypatch):
    def not_installed(name):
        raise daqp_c.importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(daqp_c.importlib.metadata, "version", not_installed)
    daqp_c.c_api.cache_clear()
    try:
        api, why = daqp_c.c_api()
    finally:
        daqp_c.c_api.cache_clear()
    assert api is None
    assert re.match(r"daqp not installed\b", why) and "pip install 'daqp" in why, why


def test_daqp_c_warm_started_from_its_multipliers_marks_exactly_those_constraints_active():
    """The working set ``solve(y0)`` starts from: the constraints of nonzero y0.

    ``CDAQP.sense`` holds a state per bound and per row (n + m).
    """
    import daqp

    api, why = daqp_c.c_api()
    assert api is not None, why
    H = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.0], [0.0, 0.0, 1.0]])
    f = np.array([-2.0, -3.0, 1.0])
    A = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0]])
    upper = np.array([0.5, 4.0, 4.0, 1.2, 10.0])  # the first row binds at its upper bound
    lower = np.array([-4.0, -4.0, -0.5, -daqp_c.DAQP_INFINITY, -10.0])  # x3 at its lower one
    x, _, flag, info = daqp.solve(H, f, A, upper, lower)
    solver = daqp_c.CDAQP(H, f, A, upper, lower, {}, api)
    assert solver.solve() == flag == 1
    cold = int(solver.iterations[0])
    active = info["lam"] != 0
    assert active.tolist() == [False, False, True, True, False]
    assert solver.solve(info["lam"]) == 1
    np.testing.assert_array_equal((solver.sense & 1).astype(bool), active)
    np.testing.assert_allclose(solver.x, x, rtol=0, atol=1e-12)
    assert solver.iterations[0] < cold  # it started from the optimal working set


@pytest.mark.parametrize("rti", [False, True])
def test_compiled_daqp_nmpc_closed_loop_equals_the_python_loop(rti):
    reference = _reference()
    controllers = [NMPC(FalconVehicle(), reference, horizon=5, backend="daqp", rti=rti,
                        compiled=compiled) for compiled in (True, False)]
    assert [c.solver.compiled for c in controllers] == [True, False]
    runs = [_loop(c, 30) for c in controllers]
    for (u_c, sqp_c, qp_c, st_c), (u_p, sqp_p, qp_p, st_p) in zip(*runs, strict=True):
        assert (sqp_c, qp_c, st_c) == (sqp_p, qp_p, st_p)
        np.testing.assert_allclose(u_c, u_p, rtol=0, atol=1e-9)


def test_compiled_daqp_mdmpc_with_its_contraction_rows_equals_the_python_loop():
    reference = _reference()
    law = Backstepping(reference)
    compiled = MDMPC(FalconVehicle(), reference, law=law, horizon=5, backend="daqp")
    python = MDMPC(FalconVehicle(), reference, law=law, horizon=5, backend="daqp")
    for prob in python.problems(5):
        prob.solver = SQPSolver(prob.ocp, "daqp", prob.solver.settings, "condensed",
                                compiled=False)
    assert all(p.solver.compiled for p in compiled.problems(5))
    for a, b in zip(_loop(compiled, 25), _loop(python, 25), strict=True):
        assert a[1:] == b[1:]
        np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)


def test_compiled_daqp_agrees_with_tight_osqp():
    """The QP's answer does not depend on the solver: DAQP's SQP solve is tight OSQP's."""
    ocp, x0, U, x_ref = _ocp_data(seed=3)
    daqp_run = SQPSolver(ocp, "daqp", compiled=True).solve(x0, x_ref, U0=U)
    osqp_run = SQPSolver(ocp, _tight()).solve(x0, x_ref, U0=U)
    assert daqp_run.status.usable and osqp_run.status.usable
    np.testing.assert_allclose(daqp_run.U, osqp_run.U, rtol=0, atol=1e-3)  # N


def test_an_untested_osqp_warns_once_and_keeps_to_python(monkeypatch):
    monkeypatch.setattr(osqp_c.osqp, "__version__", "9.9.9")
    osqp_c.c_api.cache_clear()
    monkeypatch.setattr("sqpmpc.compiled._warned", set())
    try:
        ocp = centralized_ocp(FalconVehicle(), 5)
        with pytest.warns(RuntimeWarning, match="osqp 9.9.9 is not a tested release"):
            assert not SQPSolver(ocp).compiled
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # the second solver does not warn again
            assert not SQPSolver(ocp).compiled
        with pytest.raises(InvalidParameterError, match="not a tested release"):
            SQPSolver(ocp, compiled=True)
    finally:
        osqp_c.c_api.cache_clear()


def test_nothing_non_finite_reaches_osqp():
    q = np.ones(3)
    bounds = -np.ones(3), np.ones(3)
    assert osqp_c.finite_problem(q, *bounds, np.ones(6), np.ones(3))
    assert not osqp_c.finite_problem(np.array([1.0, np.nan, 0.0]), *bounds, np.ones(6),
                                     np.ones(3))
    assert not osqp_c.finite_problem(q, *bounds, np.array([np.inf]), np.ones(3))
    assert not osqp_c.finite_problem(q, np.array([0.0, 2.0, 0.0]), np.ones(3), np.ones(6),
                                     np.ones(3))  # lower > upper


# -- RTI ------------------------------------------------------------------------------------
def _ocp_data(horizon=5, seed=0):
    rng = np.random.default_rng(seed)
    vehicle = FalconVehicle()
    ocp = centralized_ocp(vehicle, horizon)
    reference = _reference()
    x0 = X0 + rng.normal(scale=[0.1, 0.1, 0.05, 0.1, 0.05, 0.02])
    U = rng.uniform(-200, 200, size=(horizon, 4))
    return ocp, x0, U, reference.states(np.arange(horizon + 1) * 0.1, x0)


def _tight():
    return OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000))


def test_the_x0_sensitivity_of_the_gradient_is_the_linearized_models():
    """Gx = 2 sum_k S_k^T W_k Phi_k, with S = dX/dU and Phi = dX/dx0 by central differences.

    It is the Gauss-Newton (first-order) sensitivity that the multiple-shooting RTI QP
    implies, not the derivative of the exact gradient (which has second-order terms).
    """
    ocp, x0, U, x_ref = _ocp_data()
    dyn, params, W = ocp.dynamics, np.zeros((5, 9)), ocp.stage_weights

    def jacobian(f, z, h):
        return np.stack([(f(z + h * e) - f(z - h * e)) / (2 * h) for e in np.eye(z.size)], -1)

    Phi = jacobian(lambda z: dyn.rollout(z, U, params), x0, 1e-6)  # (N+1, nx, nx)
    S = jacobian(lambda u: dyn.rollout(x0, u.reshape(U.shape), params), U.ravel(), 1e-3)
    expected = sum(2.0 * S[k].T @ W[k] @ Phi[k] for k in range(1, 6))
    _, A, B = dyn.linearize(x0, U, params)
    np.testing.assert_allclose(kernel.x0_gradient(A, B, W), expected, rtol=1e-5,
                               atol=1e-7 * np.abs(expected).max())


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_rti_feedback_at_the_prepared_state_is_one_full_sqp_step(formulation):
    ocp, x0, U, x_ref = _ocp_data()
    rti = SQPSolver(ocp, _tight(), formulation=formulation)
    rti.prepare(x0, x_ref, U0=U)
    result = rti.feedback(x0)
    assert result.sqp_iterations == 1 and result.status.value == "max_iterations"
    assert result.message == "real-time iteration: one QP"
    # min_alpha = 1 forbids any cut of the step: one full Newton-type step
    full = SQPSolver(ocp, _tight(), SQPSettings(min_alpha=1.0, step_tol=1e-14, kkt_tol=1e-16,
                                                warn=False), formulation=formulation)
    one = full.solve(x0, x_ref, U0=U, max_iter=1)
    np.testing.assert_allclose(result.U, one.U, atol=1e-3)


def test_rti_enters_the_measured_state_alike_in_both_formulations():
    """Condensed: the gradient moves by Gx dx0; sparse: the first rows become A_0 dx0.

    Both are the same QP, so their feedbacks agree.
    """
    ocp, x0, U, x_ref = _ocp_data()
    dx = np.array([0.01, -0.01, 0.005, 0.01, 0.0, 0.002])
    feedbacks = []
    for formulation in ("condensed", "sparse"):
        solver = SQPSolver(ocp, _tight(), formulation=formulation)
        solver.prepare(x0, x_ref, U0=U)
        feedbacks.append(solver.feedback(x0 + dx).U)
    np.testing.assert_allclose(*feedbacks, atol=1e-3)
    unmoved = SQPSolver(ocp, _tight())
    unmoved.prepare(x0, x_ref, U0=U)
    assert np.abs(unmoved.feedback(x0).U - feedbacks[0]).max() > 1.0  # dx0 did move it


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_rti_compiled_and_python_agree(formulation):
    ocp, x0, U, x_ref = _ocp_data()
    results = []
    for compiled in (True, False):
        solver = SQPSolver(ocp, _tight(), formulation=formulation, compiled=compiled)
        assert solver.compiled is compiled
        solver.prepare(x0, x_ref, U0=U)
        results.append(solver.feedback(x0 + 0.01))
    np.testing.assert_allclose(results[0].U, results[1].U, atol=1e-3)
    # the feedback QP's multipliers, in the condensed QP's terms on both paths
    assert results[0].duals is not None and results[1].duals is not None
    np.testing.assert_allclose(results[0].duals, results[1].duals,
                               atol=1e-3 * np.abs(results[0].duals).max())


def test_rti_nmpc_tracks_like_full_sqp():
    reference = _reference(60)
    errors = []
    for rti in (False, True):
        x = X0.copy()
        ctrl = NMPC(FalconVehicle(), reference, horizon=5, rti=rti)
        err = []
        for k in range(60):
            cmd = ctrl.command(k * 0.1, x)
            assert not cmd.stats.status.fell_back
            if rti:
                assert {"feedback_wall_ms", "prepare_wall_ms"} <= set(cmd.stats.extra)
                assert cmd.stats.sqp_iter == 1
            x = step(x, cmd.tau)
            p = reference.states(np.array([(k + 1) * 0.1]))[0]
            err.append(np.hypot(x[0] - p[0], x[1] - p[1]))
        errors.append(np.sqrt(np.mean(np.square(err))))
    assert abs(errors[0] - errors[1]) < 1e-3


def test_feedback_without_prepare_is_an_error():
    with pytest.raises(InvalidParameterError, match="prepare"):
        SQPSolver(centralized_ocp(FalconVehicle(), 5)).feedback(X0)


# -- exact Hessian ------------------------------------------------------------------------
def _cost_gradient(dyn, x0, U, params, x_ref, W, R):
    X, A, B = dyn.linearize(x0, U, params)
    return condense(X, A, B, U, x_ref, np.zeros_like(U), W, R)[1]


def test_a_model_without_the_stage_hessian_kernel_gets_no_exact_hessian():
    """Kernels built without second order carry a 0 address: never called, H is NaN."""
    dyn = FalconVehicle().subsystem_dynamics(FalconVehicle().subsystems[0])
    k = dyn.kernels()  # not asked for second order
    assert k.stage_hessian == 0 and dyn.kernels(second_order=True).stage_hessian != 0
    no_hessian = dataclasses.replace(k, stage_hessian=0)
    N, rng = 3, np.random.default_rng(0)
    U, params = rng.uniform(-50, 50, size=(N, 1)), np.zeros((N, 9))
    X, A, B = dyn.linearize(rng.normal(size=dyn.nx), U, params)
    H = np.eye(N)
    kernel.exact_hessian(no_hessian.addresses, k.data, X, A, B, U, params,
                         np.zeros((N + 1, dyn.nx)), np.array([np.eye(dyn.nx)] * (N + 1)), H)
    assert np.isnan(H).all()


@pytest.mark.parametrize("subsystem", [None, 0, 1, 2])
def test_the_exact_hessian_matches_differences_of_the_gradient(subsystem):
    rng = np.random.default_rng(3)
    vehicle = FalconVehicle()
    N = 4
    if subsystem is None:
        dyn = vehicle.thrust_dynamics()
        U = rng.uniform(-300, 300, size=(N, 4))
        params = np.zeros((N, 9))
    else:
        dyn = vehicle.subsystem_dynamics(vehicle.subsystems[subsystem])
        U = rng.uniform(-200, 200, size=(N, 1))
        params = np.hstack([rng.normal(scale=0.5, size=(N, 6)), rng.normal(scale=50, size=(N, 3))])
    nz = dyn.nx
    x0 = rng.normal(scale=[0.5, 0.5, 0.5, 0.5][:nz] if nz == 4 else 0.5, size=nz)
    x_ref = rng.normal(scale=1.0, size=(N + 1, nz))
    W = np.array([np.diag(rng.uniform(1, 100, nz)) for _ in range(N + 1)])
    R = np.eye(dyn.nu) * 1e-4
    X, A, B = dyn.linearize(x0, U, params)
    H = condense(X, A, B, U, x_ref, np.zeros_like(U), W, R)[2]
    k = dyn.kernels(second_order=True)
    kernel.exact_hessian(k.addresses, k.data, X, A, B, U, params, x_ref, W, H)
    h = 1e-3
    n = U.size
    numeric = np.empty((n, n))
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        up = _cost_gradient(dyn, x0, U + e.reshape(U.shape), params, x_ref, W, R)
        down = _cost_gradient(dyn, x0, U - e.reshape(U.shape), params, x_ref, W, R)
        numeric[:, j] = (up - down) / (2 * h)
    np.testing.assert_allclose(H, numeric, rtol=1e-4, atol=1e-6 * np.abs(numeric).max())
    gauss_newton = condense(X, A, B, U, x_ref, np.zeros_like(U), W, R)[2]
    assert np.abs(H - gauss_newton).max() > 1e-6 * np.abs(H).max()  # the term is there


def test_stage_hessians_match_differences_of_the_jacobian():
    rng = np.random.default_rng(5)
    dyn = FalconVehicle().thrust_dynamics()
    x = rng.normal(scale=[1, 1, 1, 0.5, 0.3, 0.2])
    U = rng.uniform(-300, 300, size=(1, 4))
    params, lam = np.zeros((1, 9)), rng.normal(size=(1, 6))
    L = dyn.stage_hessians(np.vstack([x, x]), U, params, lam)[0]

    def grad_x(z):  # d(lam . F)/dx from the analytic Jacobian
        return dyn.linearize(z, U, params)[1][0].T @ lam[0]

    h = 1e-6
    numeric = np.column_stack([(grad_x(x + h * e) - grad_x(x - h * e)) / (2 * h)
                               for e in np.eye(6)])
    np.testing.assert_allclose(L[:6, :6], numeric, atol=1e-6)
    assert not L[6:].any() and not L[:, 6:].any()  # F is affine in the thrusts


@pytest.mark.parametrize("mode", [kernel.EXACT_MIRROR, kernel.EXACT_PROJECT])
def test_make_definite_lifts_every_eigenvalue_to_the_floor(mode):
    rng = np.random.default_rng(0)
    Q = np.linalg.qr(rng.normal(size=(5, 5)))[0]
    values = np.array([-3.0, -1e-9, 0.5, 2.0, 4.0])
    H = (Q * values) @ Q.T
    lifted = np.linalg.eigvalsh(kernel.make_definite(H, mode, 0.1))
    expected = np.sort(np.maximum(np.abs(values) if mode == kernel.EXACT_MIRROR else values, 0.1))
    np.testing.assert_allclose(lifted, expected, atol=1e-12)


def test_exact_hessian_options_are_checked():
    ocp = centralized_ocp(FalconVehicle(), 5)
    with pytest.raises(InvalidParameterError, match="condensed"):
        SQPSolver(ocp, hessian="exact", formulation="sparse")
    rk4 = centralized_ocp(FalconVehicle(method="rk4"), 5)
    with pytest.raises(InvalidParameterError, match="second-order"):
        SQPSolver(rk4, hessian="exact")
    assert SQPSolver(ocp, hessian="exact", formulation="auto").formulation == "condensed"


def test_exact_hessian_solves_reach_the_gauss_newton_optimum_in_fewer_iterations():
    ocp, x0, _, x_ref = _ocp_data(horizon=10)
    gauss_newton, exact = (SQPSolver(ocp, hessian=h, settings=SQPSettings(warn=False)).solve(
        x0, x_ref) for h in ("gauss-newton", "exact"))
    assert exact.status.converged
    assert exact.sqp_iterations < gauss_newton.sqp_iterations
    np.testing.assert_allclose(exact.cost, gauss_newton.cost, rtol=1e-7)


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_building_a_solver_compiles_its_kernel_so_no_solve_does(formulation):
    solver = SQPSolver(centralized_ocp(FalconVehicle(), 12), formulation=formulation,
                       settings=SQPSettings(max_iter=3, warn=False))
    from sqpmpc import compiled

    signatures = len(compiled.sqp_loop.signatures)
    ocp, x0, U, x_ref = _ocp_data(horizon=12)
    solver.solve(x0, x_ref, U0=U)
    solver.solve(x0, x_ref, U0=U, deadline=1e9)
    assert len(compiled.sqp_loop.signatures) == signatures  # the warm-up's types were right


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_rti_with_a_general_row_agrees_on_both_paths_and_meets_the_row(formulation):
    """A binding row G U <= g in the RTI QP: the scaled rows are the same on both paths."""
    base, x0, U, x_ref = _ocp_data()
    ocp = OCP(base.dynamics, base.horizon, base.Q, base.R, base.P, base.lb, base.ub,
              n_general=1)
    G = np.zeros((1, 20))
    G[0, :4] = 1.0  # the four first thrusts' sum
    g = np.array([float(U[0].sum()) - 50.0])  # binding: the guess violates it by 50 N
    results = []
    for compiled in (True, False):
        solver = SQPSolver(ocp, _tight(), formulation=formulation, compiled=compiled)
        solver.prepare(x0, x_ref, G=G, g=g, U0=U)
        results.append(solver.feedback(x0 + 0.01).U)
    np.testing.assert_allclose(*results, atol=1e-3)
    assert float(G[0] @ results[1].ravel()) <= g[0] + 1e-3  # one full step meets a linear row


def test_a_structure_compiles_once_a_process():
    """A solver compiles its structure's drivers once; a second solver of it compiles nothing."""
    import numba.core.event as event

    ocp = centralized_ocp(FalconVehicle(), 5)
    SQPSolver(ocp, compiled=True)
    with event.install_recorder("numba:compile") as compilations:
        solver = SQPSolver(ocp, compiled=True)
        x0, x_ref = np.array([0.5, 0, 0, 0, 0, 0.0]), np.zeros((6, 6))
        solver.solve(x0, x_ref)
        solver.prepare(x0, x_ref)
        solver.feedback(x0)
    assert compilations.buffer == []



_STALLED = r"step \S+ \(alpha \S+\) after \d+ QPs, no further decrease$"
_ROUNDING = r"predicted decrease \S+ below rounding after \d+ QPs$"


@pytest.mark.parametrize("settings, messages", [
    (SQPSettings(warn=False), r"KKT residual \S+ after \d+ QPs$"),  # converged
    (SQPSettings(max_iter=200, kkt_tol=1e-10, step_tol=1e-12, warn=False),  # no more progress
     {"condensed": _STALLED, "sparse": _ROUNDING}),
    (SQPSettings(max_iter=2, warn=False), r"stopped at i_SQP,max = 2$"),  # the iteration limit
    (SQPSettings(kkt_tol=1e-14, step_tol=1e-3, warn=False),  # a QP's step below step_tol
     r"step \S+ after \d+ QPs$"),
    # the rounding stop at a coarse fraction of the cost (at the default: "converged")
    (SQPSettings(decrease_rtol=1e-6, warn=False), _ROUNDING),
], ids=["converged", "stalled", "limit", "small-qp-step", "decrease-rtol"])
@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_both_paths_end_every_solve_with_the_same_status_and_message(settings, messages,
                                                                     formulation):
    reference = FalconReference(trajectory_by_name("eight"), FALCON, 20.0)
    ocp = centralized_ocp(FalconVehicle(), 8)
    x0 = np.array([0.4, -0.3, 1.0, 0.2, 0.0, 0.1])
    x_ref = reference.states(3.0 + 0.1 * np.arange(9), x0)
    a, b = (SQPSolver(ocp, settings=settings, formulation=formulation,
                      compiled=compiled).solve(x0, x_ref) for compiled in (True, False))
    assert (a.status, a.message, a.sqp_iterations) == (b.status, b.message, b.sqp_iterations)
    message = messages[formulation] if isinstance(messages, dict) else messages
    assert re.fullmatch(message, a.message), a.message
    if cut := re.match(r"step (\S+) \(alpha (\S+)\)", a.message):  # the step alpha |dz|:
        assert float(cut[1]) <= 2.0 * float(cut[2])  # |dz| <= 2 half ranges inside the box
    # and with the last QP's multipliers, in the condensed QP's terms
    assert a.duals is not None and b.duals is not None
    np.testing.assert_allclose(a.duals, b.duals, atol=1e-6 * max(1.0, np.abs(a.duals).max()))


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_a_step_that_meets_a_violated_row_and_is_below_step_tol_ends_both_paths_alike(
        formulation):
    """The guess solves the OCP with sum(u_0) >= -90 N; the row is now sum(u_0) >= -80 N.

    The first step, taken whole from the infeasible guess, meets the row; being below
    step_tol, it ends the solve.
    """
    base = centralized_ocp(FalconVehicle(), 3)
    ocp = OCP(base.dynamics, 3, base.Q, base.R, base.P, base.lb, base.ub, n_general=1)
    G = np.zeros((1, 12))
    G[0, :4] = -1.0  # the unconstrained optimum's first thrusts sum to -2000 N
    x_ref = _reference().states(0.1 * np.arange(4), X0)
    near = SQPSolver(ocp, settings=SQPSettings(warn=False)).solve(X0, x_ref, G=G,
                                                                 g=np.array([90.0]))
    assert (G @ near.U.ravel())[0] > 80.0  # the guess violates the new row
    settings = SQPSettings(step_tol=0.3, warn=False)
    a, b = (SQPSolver(ocp, settings=settings, formulation=formulation, compiled=compiled).solve(
        X0, x_ref, G=G, g=np.array([80.0]), U0=near.U) for compiled in (True, False))
    assert (a.status, a.message) == (b.status, b.message)
    assert re.fullmatch(r"step \S+ \(alpha 1\) after 1 QPs", a.message), a.message
    assert (G @ a.U.ravel())[0] <= 80.0 + 1e-4  # N, to OSQP's tolerance


def test_osqps_c_set_up_refuses_vectors_of_the_wrong_length():
    import scipy.sparse as sp

    from sqpmpc.errors import DimensionError

    P, A = sp.csc_matrix(np.eye(2)), sp.csc_matrix(np.vstack([np.eye(2), np.ones((1, 2))]))
    ok = osqp_c.CWorkspace(P, np.zeros(2), A, -np.ones(3), np.ones(3), OSQPSettings())
    assert (ok.n, ok.m) == (2, 3)
    for q, lower in ((np.zeros(2), -np.ones(1)), (np.zeros(3), -np.ones(3))):
        with pytest.raises(DimensionError, match="OSQP's set-up data must be"):
            osqp_c.CWorkspace(P, q, A, lower, np.ones(3), OSQPSettings())


def test_a_c_function_is_called_by_address_with_its_arguments_converted_to_its_signature():
    """Pointers, int64 and int32 (from int64 by truncation, from int16 by sign extension).

    The kernels that use these calls are cached, so their code is generated only when the
    cache is cold; these functions are compiled here, uncached, to check it every run.
    """
    from numba import carray, cfunc, njit, types
    from numba.core.errors import TypingError

    from sqpmpc.ccall import c_function

    @cfunc(types.int32(types.int32, types.int64, types.CPointer(types.int64)))
    def store(a, b, out):
        carray(out, 1)[0] = 1000 * a + b
        return a - 1

    @cfunc(types.void(types.CPointer(types.int64)))
    def mark(out):
        carray(out, 1)[0] = 42

    call_int, call_void = c_function("ilp", returns_int=True), c_function("p", returns_int=False)

    @njit
    def store_by_address(address, a, b, out):
        return call_int(address, (a, b, out.ctypes.data))

    @njit
    def mark_by_address(address, out):
        call_void(address, (out.ctypes.data,))

    @njit
    def store_without_its_pointer(address, a, b):
        return call_int(address, (a, b))

    out = np.zeros(1, dtype=np.int64)
    for a in (np.int32(-7), np.int64(-7), np.int16(-7), np.int64(2**32 - 7)):  # all -7 as int32
        assert store_by_address(store.address, a, np.int64(2**40), out) == -8
        assert out[0] == -7000 + 2**40
    mark_by_address(mark.address, out)
    assert out[0] == 42
    with pytest.raises(TypingError):
        store_without_its_pointer(store.address, np.int32(1), np.int64(2))


def test_osqps_c_matrices_point_at_arrays_the_caller_keeps_alive():
    """The struct holds raw addresses: the converted arrays must outlive it until set-up."""
    import scipy.sparse as sp

    keep: list = []
    matrix = sp.csc_matrix(np.array([[1.0, 0.0], [2.0, 3.0]]))  # int64 indices, converted
    c = osqp_c._csc(matrix, keep)
    assert [a.ctypes.data for a in keep] == [c.p, c.i, c.x]
    np.testing.assert_array_equal(keep[2], matrix.data)


@pytest.fixture(scope="module")
def warm_cache_child():
    """The cache worker's outcomes here, and what it printed in a child process.

    Solving here first fills numba's cache if it was cold; the child loads every kernel
    from it (tests/engine/cache_worker.py).
    """
    import json
    import subprocess
    import sys
    from pathlib import Path

    from . import cache_worker

    here = json.loads(json.dumps(cache_worker.outcomes()))
    child = subprocess.run([sys.executable, "-m", "tests.engine.cache_worker"],
                           cwd=Path(__file__).resolve().parents[2], capture_output=True,
                           text=True, timeout=900)
    assert child.returncode == 0, child.stderr[-2000:]
    return here, json.loads(child.stdout.strip().splitlines()[-1])


def test_a_process_with_a_warm_cache_loads_every_entry_and_solves_alike(warm_cache_child):
    """Every driver's solve and RTI, here and then in a child that loads them from the cache."""
    here, printed = warm_cache_child
    assert printed["outcomes"] == here


def test_a_process_that_solves_on_native_osqp_never_imports_qpsolvers_or_scipy_interpolate(
        warm_cache_child):
    """Both load slowly, and a solve on the default backend of Falcon's sine needs neither."""
    assert warm_cache_child[1]["deferred imports made"] == []


@pytest.mark.parametrize("formulation", ["condensed", "sparse"])
def test_an_rti_feedback_whose_qp_is_infeasible_fails_alike_on_both_paths(formulation):
    """sum(u_0) <= -5000 N, each thrust within 500 N: no step of the feedback QP meets it.

    Both paths end the feedback as a failed QP, in OSQP's words, with the prepared guess.
    """
    from sqpmpc import SQPStatus

    base, x0, U, x_ref = _ocp_data()
    ocp = OCP(base.dynamics, base.horizon, base.Q, base.R, base.P, base.lb, base.ub,
              n_general=1)
    G = np.zeros((1, 20))
    G[0, :4] = 1.0
    results = []
    for compiled in (True, False):
        solver = SQPSolver(ocp, formulation=formulation, compiled=compiled,
                           settings=SQPSettings(warn=False))
        solver.prepare(x0, x_ref, G=G, g=np.array([-5000.0]), U0=U)
        results.append(solver.feedback(x0 + 0.01))
    for r in results:
        assert r.status is SQPStatus.QP_FAILED and not r.status.usable
        np.testing.assert_array_equal(r.U, U)  # the prepared guess
        assert r.duals is None
    assert results[0].message == results[1].message
    assert results[0].message.startswith("RTI QP failed: primal infeasible"), results[0].message
