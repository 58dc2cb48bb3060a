"""The coordination schemes: sensitivities, the sensitivity scheme's fixed point, the gap.

The fixed point and the centralized optimum are checked against an independent statement
of the centralized problem: its cost and exact gradient written here from the model of
tests/oracle_subproblems.py (which shares no code with the library), and scipy's optimum
of that cost.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from scipy.optimize import minimize

from models.falcon import Backstepping, FalconReference, FalconVehicle
from models.trajectories import Sinusoid
from sqpmpc import SQPSettings
from sqpmpc.controllers import DMPC, MDMPC
from sqpmpc.controllers.base import shift
from sqpmpc.controllers.communication import Communication
from sqpmpc.controllers.coordination import (
    CentralizedCost,
    Coordination,
    reference_with_terms,
    sensitivity,
    subsystem_gradient,
    subsystem_weights,
)
from sqpmpc.errors import InvalidParameterError, UnknownNameError
from tests.controllers import oracle_subproblems as o

#: Largest centralized KKT stationarity residual at the sensitivity scheme's fixed point
#: (cost units per N: the cost is ~1e3, its gradient at F = 0 ~1e2): issue 30's goal. The
#: fixed point is where the subproblems stop: the residual is at most their own KKT
#: residual there, and their SQP ends on the rounding stop (a predicted decrease below
#: decrease_rtol * |cost|), so the residual goes as sqrt(decrease_rtol): 0.75e-6 to 4.8e-6
#: at these 10 states at the default 1e-13, 1.3e-6 at most at 1e-14, 0.05e-6 to 0.51e-6 at
#: TIGHT's 1e-15. kkt_tol, step_tol, max_iter, five QP solvers at tolerances down to
#: 1e-13, and the coordination's tolerance and damping leave the 4.8e-6 as it is; the
#: centralized optimum reaches 1e-12 under this measure (docs/coordination.md, "The
#: residual's floor"; python -m tests.controllers.kkt_floor).
KKT_TOL = 1e-6
#: The same with the subproblems weighting their states as J does, at the state of its test:
#: 0.72e-6 at decrease_rtol 1e-15 (6.1e-6 at the default 1e-13).
KKT_TOL_CENTRALIZED_WEIGHTS = 1e-6
#: decrease_rtol 1e-15, a few unit roundoffs of the cost (1e-16 reaches 0.19e-6, a fraction
#: below the cost's own rounding)
TIGHT = SQPSettings(max_iter=300, kkt_tol=1e-14, step_tol=1e-15, decrease_rtol=1e-15,
                    warn=False)
PASSES = 300  #: enough for the damped iteration to stop at its tolerance
#: Offsets of the measured state from the reference: m, m, rad, m/s, m/s, rad/s.
OFFSET = np.array([0.1, 0.1, 0.15, 0.05, 0.05, 0.1])
N = 10
#: An input this close to its bound (N) is on it: the SQP meets bounds to ~1e-8 N.
BOUND_TOL = 1e-6


@functools.cache
def setting():
    vehicle = FalconVehicle()
    reference = FalconReference(Sinusoid(), vehicle.parameters, duration=60.0)
    return vehicle, reference, Backstepping(reference, vehicle.parameters)


def states(count: int, seed: int = 7):
    """``count`` seeded (t, x): t on the sampling grid, x near Case I's reference."""
    c, rng = o.falcon(), np.random.default_rng(seed)
    out = []
    for _ in range(count):
        t = int(rng.integers(0, 301)) / 10
        x = o.reference(c, o.CASE_I, [t], 0.0).x_ref[0] + rng.uniform(-1, 1, 6) * OFFSET
        out.append((t, x))
    return out


# -- the oracle: the centralized problem from the paper's model, written here ------------
def oracle_problem(t: float, x: np.ndarray):
    """(cost, gradient, tau_max) of the centralized problem at (t, x), from the oracle's model.

    J(F) = sum_{k=1}^{N} e_k' Q' e_k (P' at k = N) + r |F|^2, Q' = the three subsystems'
    own rows of Q summed (x, y, psi three times, each velocity once), explicit Euler.
    """
    c = o.falcon()
    ref = o.reference(c, o.CASE_I, t + np.arange(N + 1) * o.DELTA, x[2]).x_ref
    own = np.zeros(6)
    for idx in o.OWN_STATES:
        own[list(idx)] += 1.0
    Qp, Pp = np.diag(own * o.Q_DIAG), np.diag(own * o.P_DIAG)
    B = np.zeros((6, 3))
    B[3:, :] = np.diag(1.0 / np.asarray(c.M)) * o.DELTA

    def cost_grad(flat):
        F = flat.reshape(N, 3)
        X = o.rollout(c, x, F)
        e = X - ref
        W = [Qp] * N + [Pp]
        J = sum(e[k] @ W[k] @ e[k] for k in range(1, N + 1)) + o.R_WEIGHT * np.sum(F * F)
        lam = 2 * Pp @ e[N]
        grad = 2 * o.R_WEIGHT * F
        for k in range(N - 1, -1, -1):
            grad[k] += B.T @ lam
            A = np.eye(6) + o.DELTA * o.jac_x(c, X[k])
            lam = (2 * Qp @ e[k] if k else 0.0) + A.T @ lam
        return J, grad.ravel()

    return cost_grad, c.tau_max


def stationarity(grad: np.ndarray, F: np.ndarray, limit: float) -> float:
    """Largest violation of grad + mu = 0 with mu of the box's sign: 0 at a KKT point."""
    at_upper, at_lower = F >= limit - BOUND_TOL, F <= -limit + BOUND_TOL
    res = np.where(at_upper, np.maximum(grad, 0.0),
                   np.where(at_lower, np.maximum(-grad, 0.0), np.abs(grad)))
    return float(res.max())


def fixed_point(t, x, scheme="sensitivity-gauss-seidel", centralized_weights=False):
    vehicle, reference, law = setting()
    # DAQP: exact active sets, so each subproblem is solved to the SQP's tolerance; damped
    # by 0.5, the iteration converges at these states (undamped it need not, see
    # docs/coordination.md); the damped map has the same fixed points.
    dmpc = DMPC(vehicle, reference, horizon=N, law=law, settings=TIGHT, backend="daqp",
                coordination=Coordination(scheme, PASSES, 1e-9, 0.5,
                                          centralized_weights=centralized_weights))
    cmd = dmpc.command(t, x)
    return dmpc.last_step.solution, cmd.stats


# -- the sensitivities against finite differences ----------------------------------------
@pytest.mark.parametrize("centralized_weights", [False, True])
def test_the_sensitivities_are_the_finite_differences_of_the_costs(centralized_weights):
    vehicle, reference, _ = setting()
    t, x = states(1, seed=3)[0]
    x_ref = reference.states(t + np.arange(N + 1) * vehicle.dt, x)
    F = np.clip(reference.forces(t + np.arange(N) * vehicle.dt)
                + np.random.default_rng(0).normal(0, 30, (N, 3)), -318, 318)
    central = CentralizedCost(vehicle, N)
    h = 1e-3

    def fd(fun, at, k, i):
        d = np.zeros_like(at)
        d[k, i] = h
        return (fun(at + d) - fun(at - d)) / (2 * h)

    J = functools.partial(central.value, x, x_ref=x_ref)
    grad = central.gradient(x, F, x_ref)
    numeric = np.array([[fd(J, F, k, i) for i in range(3)] for k in range(N)])
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-6 * np.abs(grad).max())
    X_hat = vehicle.rollout(x, F)
    for sub in vehicle.subsystems:
        dyn, idx, i = vehicle.subsystem_dynamics(sub), list(sub.states), sub.input
        params = np.hstack([X_hat[:-1], F])

        # the subsystem's own rows of (8), or the centralized Q', P' on its states: the
        # kinematic weights x, y, psi three times (o.OWN_STATES: in each subsystem)
        times = 3.0 if centralized_weights else 1.0
        Q = np.diag([times * vehicle.Q[k, k] if k < 3 else vehicle.Q[k, k] for k in idx])
        P = np.diag([times * vehicle.P[k, k] if k < 3 else vehicle.P[k, k] for k in idx])
        weights = subsystem_weights(vehicle, sub, centralized_weights)
        np.testing.assert_array_equal(weights[0], Q)
        np.testing.assert_array_equal(weights[1], P)

        def phi(tau, dyn=dyn, idx=idx, params=params, i=i, Q=Q, P=P):  # X_hat(F) fixed
            X = dyn.rollout(x[idx], np.ascontiguousarray(tau[:, i:i + 1]), params)
            e = X[1:] - x_ref[1:, idx]
            return (sum(e[k] @ Q @ e[k] for k in range(N - 1)) + e[-1] @ P @ e[-1]
                    + vehicle.r_weight * np.sum(tau[:, i] ** 2))

        own = subsystem_gradient(vehicle, sub, dyn, x, x_ref, None, F, X_hat, weights)
        own_fd = np.array([fd(phi, F, k, i) for k in range(N)])
        np.testing.assert_allclose(own, own_fd, rtol=1e-6, atol=1e-6 * np.abs(own).max())
        g = sensitivity(central, sub, dyn, x, x_ref, F, X_hat, weights)
        np.testing.assert_allclose(g, numeric[:, i] - own_fd, atol=1e-5 * np.abs(grad).max())
        assert np.abs(g).max() > 1e-3 * np.abs(own).max()  # the scheme adds something


def test_the_centralized_cost_is_the_sum_of_the_subsystems_costs_with_consistent_trajectories():
    vehicle, reference, _ = setting()
    t, x = states(1, seed=5)[0]
    x_ref = reference.states(t + np.arange(N + 1) * vehicle.dt, x)
    F = reference.forces(t + np.arange(N) * vehicle.dt) + 20.0
    X_hat = vehicle.rollout(x, F)
    total = 0.0
    for sub in vehicle.subsystems:
        idx, i = list(sub.states), sub.input
        X = vehicle.subsystem_dynamics(sub).rollout(
            x[idx], np.ascontiguousarray(F[:, i:i + 1]), np.hstack([X_hat[:-1], F]))
        np.testing.assert_allclose(X, X_hat[:, idx], rtol=1e-13, atol=1e-13)
        e = X[1:] - x_ref[1:, idx]
        Q, P = vehicle.Q[np.ix_(idx, idx)], vehicle.P[np.ix_(idx, idx)]
        total += (sum(e[k] @ Q @ e[k] for k in range(N - 1)) + e[-1] @ P @ e[-1]
                  + vehicle.r_weight * np.sum(F[:, i] ** 2))
    assert CentralizedCost(vehicle, N).value(x, F, x_ref) == pytest.approx(total, rel=1e-12)


def test_a_linear_and_a_proximal_term_ride_on_the_reference_input():
    rng = np.random.default_rng(1)
    r, rho = 1e-4, 3e-3
    u, g, c = rng.normal(size=(5, 1)), rng.normal(size=5), rng.normal(size=5)
    u_tilde = reference_with_terms(u, r, g, rho, c)
    F1, F2 = rng.normal(size=(5, 1)), rng.normal(size=(5, 1))

    def wanted(F):
        return float(r * np.sum((F - u) ** 2) + g @ F[:, 0] + rho * np.sum((F[:, 0] - c) ** 2))

    def carried(F):
        return float((r + rho) * np.sum((F - u_tilde) ** 2))

    # equal up to a constant: the differences between two inputs agree
    assert carried(F1) - carried(F2) == pytest.approx(wanted(F1) - wanted(F2), rel=1e-9)
    assert reference_with_terms(u, r) is u


@pytest.mark.parametrize("dtype", [np.int64, np.float32])
def test_the_centralized_gradient_is_computed_in_float64_whatever_the_forces_type(dtype):
    """Forces (N) given as integers or float32 are their values, the gradient float64's."""
    vehicle, reference, _ = setting()
    t, x = states(1, seed=3)[0]
    x_ref = reference.states(t + np.arange(N + 1) * vehicle.dt, x)
    F = np.random.default_rng(1).integers(-200, 200, (N, 3))  # exact in either type
    central = CentralizedCost(vehicle, N)
    grad = central.gradient(x, F.astype(dtype), x_ref)
    assert grad.dtype == np.float64
    np.testing.assert_array_equal(grad, central.gradient(x, F.astype(np.float64), x_ref))


# -- the fixed point against the oracle's KKT conditions ---------------------------------
def test_the_sensitivity_fixed_point_meets_the_oracles_centralized_kkt_conditions():
    residuals = []
    for t, x in states(10):
        F, stats = fixed_point(t, x)
        assert stats.extra["coordination_passes"] < PASSES  # the tolerance stopped it
        cost_grad, limit = oracle_problem(t, x)
        _, grad = cost_grad(F.ravel())
        residuals.append(stationarity(grad.reshape(N, 3), F, limit))
    assert max(residuals) <= KKT_TOL, residuals


def test_with_centralized_weights_the_fixed_point_is_still_a_centralized_kkt_point():
    t, x = states(1, seed=5)[0]
    F, stats = fixed_point(t, x, centralized_weights=True)
    assert stats.extra["coordination_passes"] < PASSES
    cost_grad, limit = oracle_problem(t, x)
    assert stationarity(cost_grad(F.ravel())[1].reshape(N, 3), F, limit) <= (
        KKT_TOL_CENTRALIZED_WEIGHTS)


def test_the_jacobi_fixed_point_misses_the_centralized_kkt_conditions():
    t, x = states(1)[0]
    F, _ = fixed_point(t, x, scheme="gauss-seidel")
    cost_grad, limit = oracle_problem(t, x)
    assert stationarity(cost_grad(F.ravel())[1].reshape(N, 3), F, limit) > 1e-3


def test_the_gaps_centralized_optimum_is_scipys():
    vehicle, reference, law = setting()
    for t, x in states(2, seed=11):
        cost_grad, limit = oracle_problem(t, x)
        F0 = reference.forces(t + np.arange(N) * vehicle.dt)
        best = minimize(cost_grad, np.clip(F0, -limit, limit).ravel(), jac=True,
                        method="L-BFGS-B", bounds=[(-limit, limit)] * (3 * N),
                        options={"ftol": 1e-15, "gtol": 1e-10, "maxiter": 5000})
        dmpc = DMPC(vehicle, reference, horizon=N, law=law, diagnose_gap=True)
        stats = dmpc.command(t, x).stats
        F_star = dmpc._optimum
        assert cost_grad(F_star.ravel())[0] <= best.fun * (1 + 1e-8)
        J = cost_grad(dmpc.last_step.solution.ravel())[0]
        assert stats.extra["gap_cost_rel"] == pytest.approx((J - best.fun) / best.fun,
                                                            rel=1e-3, abs=1e-8)


def test_the_gaps_optimum_is_solved_from_the_plan_then_also_from_the_last_optimum_shifted(
        monkeypatch):
    """The documented starts: the plan clipped into the force box, and F* of the last step."""
    from sqpmpc.controllers import coordination

    vehicle, reference, law = setting()
    starts, solve = [], coordination.CentralizedCost.optimum
    monkeypatch.setattr(coordination.CentralizedCost, "optimum",
                        lambda self, x, x_ref, u_ref, U0, backend: (
                            starts.append(U0.copy()), solve(self, x, x_ref, u_ref, U0, backend))[1])
    dmpc = DMPC(vehicle, reference, horizon=N, law=law, diagnose_gap=True)
    limit = vehicle.force_limit
    [(t0, x0), (t1, x1)] = states(2, seed=11)
    dmpc.command(t0, x0)
    [first], F_star = starts, dmpc._optimum
    np.testing.assert_array_equal(first, np.clip(dmpc.last_step.solution, -limit, limit))
    dmpc.command(t1, x1)
    assert len(starts) == 3
    np.testing.assert_array_equal(starts[1], np.clip(dmpc.last_step.solution, -limit, limit))
    np.testing.assert_array_equal(starts[2], shift(F_star))
    beyond = 2.0 * limit * np.sign(dmpc.last_step.solution)  # a plan outside the force box
    times = t1 + np.arange(N + 1) * vehicle.dt
    dmpc.gap(t1, x1, times, reference.states(times, x1), beyond)
    np.testing.assert_array_equal(starts[3], np.clip(beyond, -limit, limit))


@pytest.mark.parametrize("scheme", ["jacobi", "sensitivity", "gauss-seidel"])
def test_mdmpcs_contraction_holds_on_every_unrelaxed_step_under_loss(scheme):
    vehicle, reference, law = setting()
    ctrl = MDMPC(vehicle, reference, law=law, horizon=5, coordination=scheme, passes=2,
                 damping=0.5 if scheme == "sensitivity" else 1.0,
                 communication=Communication(loss=0.2, seed=3))
    x, checked = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]), 0
    for k in range(15):
        t = k * vehicle.dt
        cmd = ctrl.command(t, x)
        if str(cmd.stats.status) == "ok":
            assert ctrl.contracts(t, x, cmd.tau), k
            checked += 1
        x = vehicle.step(x, cmd.tau)
    assert checked >= 10 and ctrl.network.lost > 0


def test_the_paper_contraction_needs_the_sequence_and_bad_coordination_is_refused():
    vehicle, reference, law = setting()
    with pytest.raises(InvalidParameterError, match="chains the subsystems in sequence"):
        MDMPC(vehicle, reference, law=law, contraction="paper", coordination="jacobi")
    with pytest.raises(UnknownNameError, match="unknown coordination"):
        Coordination("admm")
    with pytest.raises(InvalidParameterError, match="damping"):
        Coordination("jacobi", damping=0.0)
    with pytest.raises(InvalidParameterError, match="passes"):
        Coordination("jacobi", passes=0)
    with pytest.raises(InvalidParameterError, match="they need a sensitivity scheme"):
        Coordination("gauss-seidel", centralized_weights=True)


def test_latency_one_reproduces_the_delayed_neighbours_of_figs_11_12():
    """Against DMPC(neighbour_delay=1), the mechanism the network replaced, written apart.

    tests/data/dmpc_latency1_before_network.npz holds the first 60 steps of both cases,
    written by ``run(RunConfig(controller="dmpc", trajectory=case, neighbour_delay=1,
    steps=60))`` at commit 78fa7e7 (c1cb679 with the step-1 alignment fix: at the first
    step the neighbours read step 1's centralized plan unshifted).
    """
    from pathlib import Path

    from experiments.runs import RunConfig, run
    from tests.controllers.test_golden import RTOL

    stored = np.load(Path(__file__).parents[1] / "data" / "dmpc_latency1_before_network.npz")
    for case in ("sine", "eight"):
        result = run(RunConfig(controller="dmpc", trajectory=case, latency=1, steps=60))
        # stored on one machine: to rounding across CPUs, as the golden runs are compared
        for name, fresh in (("x", result.x), ("tau", result.tau)):
            old = stored[f"{case}_{name}"]
            assert fresh.shape == old.shape
            assert np.all(np.abs(fresh - old) <= RTOL * (1 + np.abs(old))), (case, name)
