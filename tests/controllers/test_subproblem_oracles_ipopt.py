"""The distributed subproblems as CasADi NLPs solved by IPOPT: a second oracle.

The statement is written again here, in CasADi, from the paper and docs/model.md: the model
(2), (4) with explicit Euler, the references (6) and (17) with their time derivatives
taken by CasADi's automatic differentiation (not by the hand-derived formulas of
tests/controllers/oracle_subproblems.py), the backstepping law (23), V (24), Vdot (25), the costs of
(13a)-(15a) and (18a)-(20a) and the contraction conditions ((18d)-(20d), and the
sampled-data form of docs/distributed.md) as nonlinear constraints on F(0).

At a few of the seeded points of tests/controllers/test_subproblem_oracles.py, the project's
solution on each path must cost at most 1e-6 relatively more than IPOPT's optimum, in this file's
cost, and meet this file's constraints; IPOPT's optimum must agree with the scipy
oracle's. An mDMPC subproblem is posed given the earlier solutions the project passed
on. Subproblems whose condition the project relaxed (no F(0) in the box meets it) are
skipped here and counted.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

ca = pytest.importorskip("casadi")

from tests.controllers import oracle_subproblems as o  # noqa: E402
from tests.controllers import test_subproblem_oracles as base  # noqa: E402

#: Points per case taken from the default suite's.
POINTS = 3
GAP = 1e-6
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
DELTA = 0.1
Q = np.array([1e5, 1e5, 1e3, 1e2, 1e2, 1e2])
P = np.array([1e3, 1e3, 1e2, 10.0, 10.0, 10.0])
R_WEIGHT = 1e-4
OWN = ((0, 1, 2, 3), (0, 1, 2, 4), (0, 1, 2, 5))
IPOPT = {"ipopt.tol": 1e-12, "ipopt.constr_viol_tol": 1e-12, "ipopt.max_iter": 500,
         "ipopt.bound_relax_factor": 0.0, "ipopt.print_level": 0, "ipopt.sb": "yes",
         "print_time": False}


def coefficients(name: str):
    """(M_udot, M_vdot, M_rdot), (X_u, Y_v, N_r), (D_u, D_v, D_r), tau_max."""
    c = base.CASES[name].craft()
    return np.array(c.M), np.array(c.lin), np.array(c.quad), c.tau_max


# ------------------------------------------------------------------- model and reference


def f(name: str, x, tau):
    """Kinematics (2) and dynamics (4), in CasADi."""
    (mu, mv, mr), (xu, yv, nr), (du, dv, dr), _ = coefficients(name)
    psi, u, v, r = x[2], x[3], x[4], x[5]
    return ca.vertcat(
        u * ca.cos(psi) - v * ca.sin(psi),
        u * ca.sin(psi) + v * ca.cos(psi),
        r,
        (mv * v * r - xu * u - du * u * ca.fabs(u) + tau[0]) / mu,
        (-mu * u * r - yv * v - dv * v * ca.fabs(v) + tau[1]) / mv,
        ((mu - mv) * u * v - nr * r - dr * r * ca.fabs(r) + tau[2]) / mr,
    )


def euler(name: str, x, tau):
    return x + DELTA * f(name, x, tau)


def rollout(name: str, x0: np.ndarray, tau: np.ndarray) -> np.ndarray:
    X = [ca.DM(x0)]
    for k in range(len(tau)):
        X.append(euler(name, X[-1], ca.DM(tau[k])))
    return np.array(ca.horzcat(*X).T)


@functools.cache
def path_function(name: str) -> ca.Function:
    """The path's reference quantities as a function of t, derivatives by CasADi's AD.

    t -> [x_d, y_d, psi_d (principal branch), u_d, r_d, xdot_d, ydot_d, xddot_d, yddot_d,
    udot_d, rdot_d].
    """
    t = ca.SX.sym("t")
    p = {"falcon-sine": (0.5 * t, ca.sin(0.5 * t)),
         "falcon-eight": (ca.sin(-0.5 * t), ca.sin(0.25 * t)),
         "bluerov2-pool-sine": (0.2 * t, 0.5 * ca.sin(0.4 * t))}[name]
    xd, yd = p
    x1, y1 = ca.jacobian(xd, t), ca.jacobian(yd, t)
    x2, y2 = ca.jacobian(x1, t), ca.jacobian(y1, t)
    psi = ca.atan2(y1, x1)
    u_d = ca.sqrt(x1**2 + y1**2)
    r_d = ca.jacobian(psi, t)  # (6) is d psi_d / dt
    return ca.Function("ref", [t], [ca.vertcat(xd, yd, psi, u_d, r_d, x1, y1, x2, y2,
                                               ca.jacobian(u_d, t), ca.jacobian(r_d, t))])


def reference(name: str, t: float, N: int, psi_measured: float):
    """x_ref (N+1, 6), tau_d (N+1, 3) of (17), and the backstepping inputs per stage."""
    M, lin, quad, _ = coefficients(name)
    rows = np.array([np.array(path_function(name)(t + k * DELTA)).ravel()
                     for k in range(N + 1)])
    xd, yd, psi, u_d, r_d, x1, y1, x2, y2, udot, rdot = rows.T
    psi = np.unwrap(psi)
    psi = psi + 2 * np.pi * np.round((psi_measured - psi[0]) / (2 * np.pi))
    x_ref = np.column_stack([xd, yd, psi, u_d, 0 * u_d, r_d])
    nu_d = np.column_stack([u_d, 0 * u_d, r_d])
    nudot_d = np.column_stack([udot, 0 * u_d, rdot])
    tau_d = np.array([M * a + coriolis(name, n) @ n + (lin + quad * np.abs(n)) * n
                      for a, n in zip(nudot_d, nu_d, strict=True)])
    stages = [(x_ref[k, :3], np.array([x1[k], y1[k], r_d[k]]),
               np.array([x2[k], y2[k], rdot[k]])) for k in range(N + 1)]
    return x_ref, tau_d, stages


def coriolis(name: str, nu):
    (mu, mv, _), _, _, _ = coefficients(name)
    u, v = nu[0], nu[1]
    return np.array([[0.0, 0.0, -mv * v], [0.0, 0.0, mu * u], [mv * v, -mu * u, 0.0]])


# ------------------------------------------------------- backstepping (23), V (24), (25)


def _terms(x, stage):
    eta_d, eta_d_dot, eta_d_ddot = (ca.DM(a) for a in stage)
    psi = x[2]
    R = ca.vertcat(ca.horzcat(ca.cos(psi), -ca.sin(psi), 0),
                   ca.horzcat(ca.sin(psi), ca.cos(psi), 0), ca.horzcat(0, 0, 1))
    S = ca.DM([[0, -1, 0], [1, 0, 0], [0, 0, 0]])
    nu = x[3:6]
    eta_t = x[0:3] - eta_d
    eta_dot = R @ nu
    eta_r_dot = eta_d_dot - eta_t
    v_r = R.T @ eta_r_dot
    s = eta_dot - eta_r_dot
    v_r_dot = -nu[2] * R.T @ S @ eta_r_dot + R.T @ (eta_d_ddot - (eta_dot - eta_d_dot))
    return R, nu, eta_t, s, v_r, v_r_dot


def _matrices(name, nu):
    M, lin, quad, _ = coefficients(name)
    (mu, mv, _) = M
    C = ca.vertcat(ca.horzcat(0, 0, -mv * nu[1]), ca.horzcat(0, 0, mu * nu[0]),
                   ca.horzcat(mv * nu[1], -mu * nu[0], 0))
    D = ca.diag(ca.vertcat(*[lin[i] + quad[i] * ca.fabs(nu[i]) for i in range(3)]))
    return ca.diag(ca.DM(M)), C, D


def law(name, x, stage):
    R, nu, eta_t, s, v_r, v_r_dot = _terms(x, stage)
    M, C, D = _matrices(name, nu)
    return M @ v_r_dot + C @ v_r + D @ v_r - R.T @ eta_t - R.T @ s


def lyapunov(name, x, stage):
    R, nu, eta_t, s, _, _ = _terms(x, stage)
    M, _, _ = _matrices(name, nu)
    return 0.5 * s.T @ R @ M @ R.T @ s + 0.5 * eta_t.T @ eta_t


def lyapunov_rate(name, x, tau, stage):
    R, nu, eta_t, s, v_r, v_r_dot = _terms(x, stage)
    M, C, D = _matrices(name, nu)
    return (s.T @ R @ (tau - M @ v_r_dot - C @ v_r - D @ v_r + R.T @ eta_t)
            - s.T @ R @ D @ R.T @ s - eta_t.T @ eta_t)


# ------------------------------------------------------------------------------ the NLP


def subproblem(name, j, x0, x_ref, X_hat, tau_hat, F_ref, condition=None):
    """(cost function, constraint function or None) of subproblem j, both of F (N,)."""
    N = len(tau_hat)
    F = ca.SX.sym("F", N)
    idx = list(OWN[j])
    xi = ca.DM(x0[idx])
    J = 0
    for k in range(N):
        e = xi - x_ref[k, idx]
        J += ca.sum1(ca.DM(Q[idx]) * e**2) + R_WEIGHT * (F[k] - F_ref[k]) ** 2
        z = ca.vertcat(*[xi[idx.index(n)] if n in idx else X_hat[k, n] for n in range(6)])
        tau = ca.vertcat(*[F[k] if n == j else tau_hat[k, n] for n in range(3)])
        xi = xi + DELTA * f(name, z, tau)[idx]
    e = xi - x_ref[N, idx]
    J += ca.sum1(ca.DM(P[idx]) * e**2)
    cost = ca.Function("J", [F], [J])
    g = None if condition is None else ca.Function("g", [F], [condition(F[0])])
    return cost, g


def solve(cost, g, guess, tau_max):
    F = ca.SX.sym("F", len(guess))
    scale = float(cost(guess))
    nlp = {"x": F, "f": cost(F) / scale}
    args = {"x0": guess, "lbx": -tau_max, "ubx": tau_max}
    if g is not None:
        nlp["g"] = g(F)
        args.update(lbg=-np.inf, ubg=0.0)
    solver = ca.nlpsol("s", "ipopt", nlp, IPOPT)
    res = solver(**args)
    return np.array(res["x"]).ravel(), solver.stats()["return_status"]


def paper(name, j, x0, stage0, earlier):
    h = np.array(law(name, ca.DM(x0), stage0)).ravel()

    def cond(F0):
        cand = ca.vertcat(*[earlier[n] if n < j else (F0 if n == j else h[n])
                            for n in range(3)])
        return (lyapunov_rate(name, ca.DM(x0), cand, stage0)
                - lyapunov_rate(name, ca.DM(x0), ca.DM(h), stage0))
    return h, cond


def sampled(name, j, x0, stage0, stage1):
    h = np.array(law(name, ca.DM(x0), stage0)).ravel()
    base_v = lyapunov(name, euler(name, ca.DM(x0), ca.DM(h)), stage1)

    def cond(F0):
        tau = ca.vertcat(*[F0 if n == j else h[n] for n in range(3)])
        return lyapunov(name, euler(name, ca.DM(x0), tau), stage1) - base_v
    return h, cond


def violation(g, F) -> float:
    """g(F) in newtons: the value over the slope of g in F(0), or the raw value if flat."""
    value = float(g(F))
    if value <= 0:
        return 0.0
    e0 = np.zeros_like(F)
    e0[0] = 1e-3
    slope = abs(float(g(F + e0)) - float(g(F - e0))) / 2e-3
    return value / slope if slope > 0 else value


# -------------------------------------------------------------------------------- tests


@pytest.mark.parametrize("name", base.CASES)
def test_casadi_statement_agrees_with_the_scipy_oracle(name):
    """Two statements, written separately, agree on references, rollouts and costs."""
    c = base.CASES[name].craft()
    rng = np.random.default_rng(5)
    for p in base.points(name)[:POINTS]:
        x_ref, tau_d, stages = reference(name, p.t, p.N, p.x[2])
        mine = o.reference(c, base.CASES[name].path, p.t + np.arange(p.N + 1) * DELTA, p.x[2])
        np.testing.assert_allclose(x_ref, mine.x_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(tau_d, mine.tau_d, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(rollout(name, p.x, p.tau_hat), o.rollout(c, p.x, p.tau_hat),
                                   rtol=0, atol=1e-10)
        for j in range(3):
            ref0 = mine.at(0)
            assert np.array(law(name, ca.DM(p.x), stages[0])).ravel() == pytest.approx(
                o.law(c, p.x, ref0), rel=1e-9, abs=1e-9)
            tau = rng.uniform(-c.tau_max, c.tau_max, 3)
            assert float(lyapunov_rate(name, ca.DM(p.x), ca.DM(tau), stages[0])) == \
                pytest.approx(o.lyapunov_rate(c, p.x, tau, ref0), rel=1e-9, abs=1e-9)
            X_hat = rollout(name, p.x, p.tau_hat)
            cost, _ = subproblem(name, j, p.x, x_ref, X_hat, p.tau_hat, tau_d[:, j])
            prob = o.dmpc_subproblem(c, j, p.x, mine.x_ref, p.tau_hat)
            prob.F_ref = mine.tau_d[:p.N, j]
            F = rng.uniform(-c.tau_max, c.tau_max, p.N)
            assert float(cost(F)) == pytest.approx(prob.cost(F), rel=1e-10)


@pytest.mark.parametrize("name", base.CASES)
def test_dmpc_subproblems_reach_ipopts_optimum(name):
    _, _, _, tau_max = coefficients(name)
    worst, agree = -np.inf, 0.0
    for i, p in enumerate(base.points(name)[:POINTS]):
        x_ref, _, _ = reference(name, p.t, p.N, p.x[2])
        X_hat = rollout(name, p.x, p.tau_hat)
        for j in range(3):
            cost, _ = subproblem(name, j, p.x, x_ref, X_hat, p.tau_hat, np.zeros(p.N))
            F_opt, status = solve(cost, None, p.tau_hat[:, j], tau_max)
            assert status in SOLVED
            J_opt = float(cost(F_opt))
            scipy_prob, scipy_sol = base.oracle_dmpc(name, i)[j]
            agree = max(agree, abs(scipy_sol.cost - J_opt) / J_opt)
            for path in base.PATHS:
                F = base.project_dmpc(name, i, path)[j]
                worst = max(worst, (float(cost(F)) - J_opt) / J_opt)
    print(f"\n{name} DMPC vs IPOPT: largest gap {worst:.1e}, scipy vs IPOPT {agree:.1e}")
    assert worst <= GAP
    assert agree <= GAP


@pytest.mark.parametrize("form", base.FORMS)
@pytest.mark.parametrize("name", base.CASES)
def test_mdmpc_subproblems_reach_ipopts_optimum(name, form):
    _, _, _, tau_max = coefficients(name)
    worst = contraction = -np.inf
    skipped = total = 0
    for i, p in enumerate(base.points(name)[:POINTS]):
        x_ref, tau_d, stages = reference(name, p.t, p.N, p.x[2])
        for path in base.PATHS:
            tau_star, stats = base.project_mdmpc(name, i, path, form)
            assert tau_star is not None
            work = p.tau_hat.copy()
            for j in range(3):
                total += 1
                if stats.subproblems[j].relaxed:
                    skipped += 1
                else:
                    if form == "paper":
                        h, cond = paper(name, j, p.x, stages[0], tau_star[0])
                    else:
                        h, cond = sampled(name, j, p.x, stages[0], stages[1])
                    cost, g = subproblem(name, j, p.x, x_ref, rollout(name, p.x, work), work,
                                         tau_d[:, j], cond)
                    guess = p.tau_hat[:, j].copy()
                    guess[0] = np.clip(h[j], -tau_max, tau_max)
                    F_opt, status = solve(cost, g, guess, tau_max)
                    assert status in SOLVED
                    J_opt = float(cost(F_opt))
                    F = tau_star[:, j]
                    worst = max(worst, (float(cost(F)) - J_opt) / J_opt)
                    contraction = max(contraction, violation(g, F))
                work[:, j] = tau_star[:, j]
    print(f"\n{name} {form} mDMPC vs IPOPT: largest gap {worst:.1e}, contraction excess "
          f"{contraction:.1e} N, skipped (relaxed) {skipped}/{total}")
    assert skipped <= 0.2 * total
    assert worst <= GAP
    assert contraction <= base.CONTRACTION_TOL
