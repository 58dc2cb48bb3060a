"""The distributed subproblems against an independent statement of them.

tests/controllers/oracle_subproblems.py restates DMPC's (13)-(15) and mDMPC's (18)-(20), in the
project's discrete form, from the paper and docs/model.md alone, and solves them with scipy.
Here, at seeded random points per vehicle and case (t on the sampling grid, x near the
reference, assumed thrusts near the reference thrust, N drawn from {5, 10, 20}), the
project's solution of each subproblem, on the compiled OSQP path and on the plain
Python path with DAQP, must

- cost, in the oracle's cost, at most 1e-6 relatively more than the oracle's optimum;
- meet the oracle's box and, for mDMPC, the oracle's contraction condition.

The mDMPC oracle runs Algorithm 2's sequence itself (its own surge solution is passed
to sway, and so on); the contraction condition that the project's first input must
meet is rebuilt from the project's own earlier solutions, which are what it received.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest

from models.bluerov2 import BlueROV2, PoolSine
from models.falcon import Backstepping, FalconReference, FalconVehicle
from models.trajectories import Lissajous, Sinusoid
from sqpmpc import SQPSettings
from sqpmpc.controllers import DMPC, MDMPC
from sqpmpc.controllers.distributed import AssumedThrusts
from sqpmpc.qp import OSQPBackend, OSQPSettings
from tests.controllers import oracle_subproblems as o

#: Largest relative cost gap (J(F_project) - J(F_oracle)) / J(F_oracle).
GAP = 1e-6
#: Largest excess over the box |F| <= tau_max (N).
BOX_TOL = 1e-9
#: Largest distance of the project's F(0) from the oracle's contraction interval (N).
CONTRACTION_TOL = 1e-7
#: Largest share of points where a step may fall back and be skipped.
FALLBACK_SHARE = 0.1
#: Offsets of the measured state from the reference: m, m, rad, m/s, m/s, rad/s.
OFFSET = np.array([0.1, 0.1, 0.15, 0.05, 0.05, 0.1])
#: Standard deviation of the assumed thrusts around the reference thrust, x tau_max.
NOISE = 0.1
HORIZONS = (5, 10, 20)
TIGHT = SQPSettings(max_iter=300, kkt_tol=1e-10, step_tol=1e-10)


@dataclass(frozen=True)
class Case:
    """A vehicle with a reference, and how many points to draw for it."""

    name: str
    vehicle: Callable
    trajectory: Callable
    craft: Callable[[], o.Craft]
    path: o.Path
    points: int
    seed: int


CASES = {c.name: c for c in (
    Case("falcon-sine", FalconVehicle, Sinusoid, o.falcon, o.CASE_I, 10, 101),
    Case("falcon-eight", FalconVehicle, Lissajous, o.falcon, o.CASE_II, 10, 202),
    Case("bluerov2-pool-sine", BlueROV2, PoolSine, o.bluerov2, o.POOL_SINE, 20, 303),
)}
PATHS = ("osqp", "daqp")
FORMS = ("paper", "sampled")


@dataclass(frozen=True)
class Point:
    """One sampling instant: time (s), measured state, assumed thrusts (N, 3)."""

    t: float
    x: np.ndarray
    tau_hat: np.ndarray

    @property
    def N(self) -> int:
        return len(self.tau_hat)


@functools.cache
def points(name: str) -> tuple[Point, ...]:
    case = CASES[name]
    c = case.craft()
    rng = np.random.default_rng(case.seed)
    out = []
    for _ in range(case.points):
        N = int(rng.choice(HORIZONS))
        t = int(rng.integers(0, 401)) / 10
        x = o.reference(c, case.path, [t], 0.0).x_ref[0] + rng.uniform(-1, 1, 6) * OFFSET
        ref = o.reference(c, case.path, t + np.arange(N) * o.DELTA, x[2])
        tau_hat = np.clip(ref.tau_d + rng.normal(0.0, NOISE * c.tau_max, (N, 3)),
                          -c.tau_max, c.tau_max)
        out.append(Point(t, x, tau_hat))
    return tuple(out)


def oracle_reference(name: str, p: Point) -> o.Reference:
    case = CASES[name]
    return o.reference(case.craft(), case.path, p.t + np.arange(p.N + 1) * o.DELTA, p.x[2])


@functools.cache
def project(name: str):
    case = CASES[name]
    vehicle = case.vehicle()
    reference = FalconReference(case.trajectory(), vehicle.parameters, duration=60.0)
    return vehicle, reference, Backstepping(reference, vehicle.parameters)


@functools.cache
def backend(path: str):
    if path == "daqp":
        return "daqp"
    # 1e-8 with polishing: the SQP then converges to the gap of 1e-6 and far beyond, in
    # half the time of 1e-10 (up to 178 000 ADMM iterations a QP at N = 20)
    return OSQPBackend(OSQPSettings(eps_abs=1e-8, eps_rel=1e-8, max_iter=100000,
                                    polishing=True))


def project_x_ref(name: str, p: Point) -> np.ndarray:
    vehicle, reference, _ = project(name)
    return reference.states(p.t + np.arange(p.N + 1) * vehicle.dt, p.x)


# ------------------------------------------------------------------------ cached solves


@functools.cache
def oracle_dmpc(name: str, i: int) -> tuple[tuple[o.Subproblem, o.Solution], ...]:
    p, c = points(name)[i], CASES[name].craft()
    x_ref = oracle_reference(name, p).x_ref
    out = []
    for j in range(3):
        prob = o.dmpc_subproblem(c, j, p.x, x_ref, p.tau_hat)
        out.append((prob, o.solve(prob, p.tau_hat[:, j])))
    return tuple(out)


@functools.cache
def project_dmpc(name: str, i: int, path: str) -> tuple:
    p = points(name)[i]
    vehicle, reference, law = project(name)
    ctrl = DMPC(vehicle, reference, horizon=p.N, law=law, backend=backend(path),
                settings=TIGHT)
    x_ref = project_x_ref(name, p)
    return tuple(ctrl.solve_subproblem(ctrl.problems(p.N)[j], p.x, x_ref, p.tau_hat)
                 for j in range(3))


@functools.cache
def oracle_mdmpc(name: str, i: int, form: str) -> list[o.MStage]:
    p = points(name)[i]
    return o.mdmpc_step(CASES[name].craft(), CASES[name].path, p.t, p.x, p.tau_hat, form)


@functools.cache
def project_mdmpc(name: str, i: int, path: str, form: str):
    p = points(name)[i]
    vehicle, reference, law = project(name)
    m = MDMPC(vehicle, reference, horizon=p.N, law=law, backend=backend(path),
              settings=TIGHT, contraction=form)
    m.assumed = AssumedThrusts(p.tau_hat.copy())
    cmd = m.command(p.t, p.x)
    return m.last_step.solution, cmd.stats


def gap(prob: o.Subproblem, sol: o.Solution, F: np.ndarray) -> float:
    return (prob.cost(F) - sol.cost) / sol.cost


# ------------------------------------------------------------------- the oracle itself


def test_oracle_numbers_are_the_spec_and_the_models_data():
    from models.falcon import FALCON
    from models.falcon.allocation import THRUST_LIMIT, B

    c = o.falcon()
    assert c.M == pytest.approx((FALCON.M_udot, FALCON.M_vdot, FALCON.M_rdot), abs=1e-12)
    assert c.M == pytest.approx((283.6, 593.2, 29.0), abs=1e-12)
    assert c.lin == (FALCON.X_u, FALCON.Y_v, FALCON.N_r)
    assert c.quad == (FALCON.D_u, FALCON.D_v, FALCON.D_r)
    assert o.tau_max_of(B, THRUST_LIMIT) == pytest.approx(500 / 1.57166, rel=1e-5)  # 318.1
    assert o.bluerov2().tau_max == pytest.approx(19.692, abs=1e-3)


@pytest.mark.parametrize("name", CASES)
def test_oracle_is_self_consistent(name):
    """Derivatives of the path, of V and of the cost, each against a second computation."""
    case, c = CASES[name], CASES[name].craft()
    rng = np.random.default_rng(7)
    eps = 1e-6
    for p in points(name)[:3]:
        ref = o.reference(c, case.path, [p.t - eps, p.t, p.t + eps], p.x[2])
        # (6): r_d = d psi_d/dt, rdot_d = d r_d/dt, and tau_d of (17) keeps x_d on the model
        assert ref.x_ref[1, 5] == pytest.approx(
            (ref.x_ref[2, 2] - ref.x_ref[0, 2]) / (2 * eps), rel=1e-6, abs=1e-8)
        assert ref.eta_d_ddot[1, 2] == pytest.approx(
            (ref.x_ref[2, 5] - ref.x_ref[0, 5]) / (2 * eps), rel=1e-5, abs=1e-8)
        rates = o.f(c, ref.x_ref[1], ref.tau_d[1])
        assert rates[:3] == pytest.approx(ref.eta_d_dot[1][:2].tolist() + [ref.x_ref[1, 5]],
                                          abs=1e-12)
        assert rates[3:] == pytest.approx(
            (ref.x_ref[2, 3:] - ref.x_ref[0, 3:]) / (2 * eps), rel=1e-5, abs=1e-8)
        # (25) is dV/dt of (24) along the model, the reference moving with t
        tau = rng.uniform(-c.tau_max, c.tau_max, 3)
        xdot = o.f(c, p.x, tau)
        v = [o.lyapunov(c, p.x + s * eps * xdot, ref.at(1 + s)) for s in (-1, 1)]
        assert o.lyapunov_rate(c, p.x, tau, ref.at(1)) == pytest.approx(
            (v[1] - v[0]) / (2 * eps), rel=1e-5, abs=1e-6)
        # docs/distributed.md: the sampled condition is g d + q/2 d^2, g = delta R(psi_1)^T
        # s_1(h), q = delta^2 / diag(M)
        x_ref = oracle_reference(name, p)
        for j in range(3):
            cond = o.sampled_condition(c, j, p.x, x_ref.at(0), x_ref.at(1))
            h = o.law(c, p.x, x_ref.at(0))
            fs = o.first_input_set(cond, h[j], c.tau_max, quadratic=True)
            x1 = o.euler_step(c, p.x, h)
            _, R1, s1, _, _ = o._backstepping_terms(x1, x_ref.at(1))
            g = o.DELTA * R1.T @ s1
            assert fs.a == pytest.approx(0.0, abs=1e-12)
            assert fs.b == pytest.approx(g[j], rel=1e-6, abs=1e-9)
            assert fs.q == pytest.approx(o.DELTA**2 / c.M[j], rel=1e-6)
        # the adjoint gradient is twice J_r^T r from the forward sensitivities
        for j in range(3):
            prob = o.dmpc_subproblem(c, j, p.x, x_ref.x_ref, p.tau_hat)
            F = rng.uniform(-c.tau_max, c.tau_max, p.N)
            r, Jr = prob.residuals(F)
            J, grad = prob.cost_and_grad(F)
            assert r @ r == pytest.approx(J, rel=1e-12)
            np.testing.assert_allclose(grad, 2 * Jr.T @ r, rtol=1e-9,
                                       atol=1e-9 * np.abs(grad).max())


@pytest.mark.parametrize("name", CASES)
def test_project_reference_and_rollout_are_the_oracles(name):
    c = CASES[name].craft()
    vehicle = project(name)[0]
    for p in points(name):
        np.testing.assert_allclose(project_x_ref(name, p), oracle_reference(name, p).x_ref,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(vehicle.rollout(p.x, p.tau_hat),
                                   o.rollout(c, p.x, p.tau_hat), rtol=0, atol=1e-9)


# ---------------------------------------------------------------- DMPC, eqs. (13)-(15)


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("name", CASES)
def test_dmpc_subproblems_reach_the_oracles_optimum(name, path):
    c = CASES[name].craft()
    worst = {s: -np.inf for s in o.NAMES}
    box = -np.inf
    failed = 0
    for i, _ in enumerate(points(name)):
        for j, F in enumerate(project_dmpc(name, i, path)):
            if F is None:
                failed += 1
                continue
            prob, sol = oracle_dmpc(name, i)[j]
            worst[o.NAMES[j]] = max(worst[o.NAMES[j]], gap(prob, sol, F))
            box = max(box, np.max(np.abs(F)) - c.tau_max)
    print(f"\n{name} {path} DMPC: largest gap {worst}, box excess {box:.1e} N, "
          f"failed {failed}/{3 * len(points(name))}")
    assert failed == 0
    assert max(worst.values()) <= GAP
    assert box <= BOX_TOL


# -------------------------------------------------------------- mDMPC, eqs. (18)-(20)


def contraction_set(name: str, p: Point, form: str, j: int,
                    earlier: np.ndarray) -> o.FirstInputSet:
    """The oracle's condition on F_j(0), given the first inputs the project passed on."""
    c = CASES[name].craft()
    ref = oracle_reference(name, p)
    h = o.law(c, p.x, ref.at(0))
    if form == "paper":
        cond = o.paper_condition(c, j, p.x, ref.at(0), earlier)
    else:
        cond = o.sampled_condition(c, j, p.x, ref.at(0), ref.at(1))
    return o.first_input_set(cond, h[j], c.tau_max, quadratic=form == "sampled")


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize("name", CASES)
def test_mdmpc_subproblems_reach_the_oracles_optimum(name, form, path):
    c = CASES[name].craft()
    worst = {s: -np.inf for s in o.NAMES}
    box = contraction = -np.inf
    fallback = relaxed = mismatched = active = 0
    for i, p in enumerate(points(name)):
        tau_star, stats = project_mdmpc(name, i, path, form)
        if tau_star is None:
            fallback += 1
            continue
        stages = oracle_mdmpc(name, i, form)
        for j, stage in enumerate(stages):
            F = tau_star[:, j]
            worst[o.NAMES[j]] = max(worst[o.NAMES[j]], gap(stage.problem, stage.solution, F))
            box = max(box, np.max(np.abs(F)) - c.tau_max)
            fs = contraction_set(name, p, form, j, tau_star[0])
            relaxed += fs.relaxed
            mismatched += fs.relaxed != stats.subproblems[j].relaxed
            contraction = max(contraction, fs.lo - F[0], F[0] - fs.hi)
            active += not fs.relaxed and any(abs(F[0] - b) < 1e-6 < c.tau_max - abs(b)
                                             for b in (fs.lo, fs.hi))
    n = len(points(name))
    print(f"\n{name} {form} {path} mDMPC: largest gap {worst}, box excess {box:.1e} N, "
          f"contraction excess {contraction:.1e} N, binding inside the box {active}/{3 * n}, "
          f"relaxed {relaxed}/{3 * n}, fallback {fallback}/{n}")
    assert fallback <= FALLBACK_SHARE * n
    assert mismatched == 0
    assert max(worst.values()) <= GAP
    assert box <= BOX_TOL
    assert contraction <= CONTRACTION_TOL


# ----------------------------------------------------- the own assumed force is ignored


@pytest.mark.parametrize("path", PATHS)
@pytest.mark.parametrize("name", CASES)
def test_own_assumed_column_changes_nothing(name, path):
    """docs/model.md: the subsystem's own assumed force enters only as the warm start."""
    c = CASES[name].craft()
    vehicle, reference, law = project(name)
    rng = np.random.default_rng(11)
    for p in points(name)[:3]:
        ctrl = DMPC(vehicle, reference, horizon=p.N, law=law, backend=backend(path),
                    settings=TIGHT)
        x_ref = project_x_ref(name, p)
        X_hat = vehicle.rollout(p.x, p.tau_hat)
        for j, prob in enumerate(ctrl.problems(p.N)):
            states = list(prob.sub.states)
            U0 = p.tau_hat[:, [j]].copy()
            other = p.tau_hat.copy()
            other[:, j] = rng.uniform(-c.tau_max, c.tau_max, p.N)
            a, b = (prob.solver.solve(p.x[states], x_ref[:, states], None,
                                      np.hstack([X_hat[:-1], tau]), U0=U0)
                    for tau in (p.tau_hat, other))
            # bit for bit on the Python path; OSQP warm-starts its QPs from the last solve
            np.testing.assert_allclose(a.U, b.U, rtol=0, atol=1e-9)
            assert a.cost == pytest.approx(b.cost, rel=1e-12)
            # not vacuous: the solver does read its parameters (the other velocities)
            moved = X_hat.copy()
            moved[:, [n for n in (3, 4, 5) if n != states[3]]] += 0.05
            d = prob.solver.solve(p.x[states], x_ref[:, states], None,
                                  np.hstack([moved[:-1], p.tau_hat]), U0=U0)
            assert abs(d.cost - a.cost) > 1e-6 * a.cost
            # and the oracle's statement ignores it too
            mine = o.dmpc_subproblem(c, j, p.x, x_ref, p.tau_hat)
            theirs = o.Subproblem(c, j, p.x, x_ref, mine.X_hat, other, mine.F_ref)
            assert mine.cost(a.U[:, 0]) == theirs.cost(a.U[:, 0])


@pytest.mark.slow
@pytest.mark.parametrize("name", CASES)
def test_slsqp_alone_from_the_guess_finds_no_better_point(name):
    """The oracle's Gauss-Newton start is only a shortcut.

    SLSQP alone from the guess itself (about 100 quasi-Newton iterations at N = 20)
    finds no better point than the oracle's.
    """
    for i, p in enumerate(points(name)):
        stages = [(prob, sol, p.tau_hat[:, j])
                  for j, (prob, sol) in enumerate(oracle_dmpc(name, i))]
        stages += [(s.problem, s.solution, s.guess) for form in FORMS
                   for s in oracle_mdmpc(name, i, form)]
        for prob, sol, guess in stages:
            direct = o.slsqp(prob, guess)
            assert (sol.cost - direct.cost) / sol.cost <= 1e-9
