"""What sets the floor of the sensitivity fixed point's centralized KKT residual.

``python -m tests.controllers.kkt_floor`` (about a minute on one core): at the 10 states
of ``test_coordination``'s KKT test, the oracle's stationarity residual of the fixed point
of ``sensitivity-gauss-seidel`` with one suspected cause changed at a time: the
subproblems' SQP tolerances, the QP solver and its tolerances, the coordination's
tolerance, passes and damping, the SQP's rounding stop (``decrease_rtol``); and the residual
that the centralized optimum itself reaches under the same measure (scipy's L-BFGS-B, and
Newton's method on the free forces' gradient, from the fixed point). One row per setting:
the largest and the median residual over the states, then each state's. The numbers are
in docs/coordination.md, "The residual's floor".
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.optimize import minimize

from sqpmpc import SQPSettings
from sqpmpc.controllers import DMPC
from sqpmpc.controllers.coordination import Coordination
from sqpmpc.qp import DAQPBackend, OSQPBackend, OSQPSettings, QpsolversBackend
from tests.controllers import test_coordination as tc

N = tc.N
#: The tight settings at the default rounding stop (the KKT tests lower it to 1e-15).
DEFAULT_STOP = replace(tc.TIGHT, decrease_rtol=SQPSettings().decrease_rtol)
#: What ended an SQP solve, from the start of its message (sqpmpc.sqp._message).
STOPS = (("KKT residual", "converged"), ("predicted decrease", "rounding"),
         ("no further decrease", "stalled"), ("step", "small step"),
         ("stopped at", "max_iter"), ("no sufficient decrease", "line search failed"))


def stop(message: str) -> str:
    """The kind of stop an SQP message tells."""
    for text, kind in STOPS:
        if text in message and (kind != "small step" or "no further" not in message):
            return kind
    return message


def run(t, x, settings=DEFAULT_STOP, backend="daqp", passes=tc.PASSES, tolerance=1e-9,
        damping=0.5, proximal=0.0, centralized_weights=False):
    """The fixed point at (t, x): F, passes, the last pass's plan change (N) and stops.

    And the largest KKT residual (N-scaled) at which the last pass's subproblems stopped.
    """
    vehicle, reference, law = tc.setting()
    dmpc = DMPC(vehicle, reference, horizon=N, law=law, settings=settings, backend=backend,
                coordination=Coordination("sensitivity-gauss-seidel", passes, tolerance,
                                          damping, proximal, centralized_weights))
    plans, results = [], []
    sequential, solve = dmpc._sequential_pass, dmpc._solve

    def recorded_pass(step, log, p):
        out = sequential(step, log, p)
        plans.append(log.plan.copy())
        return out

    def recorded_solve(job, deadline=None):
        out = solve(job, deadline)
        results.append(out[2])
        return out

    dmpc._sequential_pass, dmpc._solve = recorded_pass, recorded_solve
    stats = dmpc.command(t, x).stats
    change = float(np.abs(plans[-1] - plans[-2]).max()) if len(plans) > 1 else np.nan
    last = [r for r in results[-3:] if r is not None]
    stops = {stop(r.message) for r in last} | ({"failed"} if len(last) < 3 else set())
    kkt = max(r.kkt for r in last) / vehicle.force_limit  # the scale: the half range
    return (dmpc.last_step.solution, int(stats.extra["coordination_passes"]), change, stops,
            kkt)


def residual(t, x, F) -> float:
    """The oracle's centralized stationarity residual of F (tc.stationarity)."""
    cost_grad, limit = tc.oracle_problem(t, x)
    return tc.stationarity(cost_grad(F.ravel())[1].reshape(N, 3), F, limit)


def newton(t, x, F, iterations=4, h=1e-2):
    """The centralized optimum to rounding: Newton's method on the free forces' gradient.

    The forces on a bound whose gradient pushes outward stay there; the Hessian of the
    rest is the central difference (h N) of the oracle's exact gradient.
    """
    cost_grad, limit = tc.oracle_problem(t, x)
    F = np.clip(F.ravel().copy(), -limit, limit)
    for _ in range(iterations):
        g = cost_grad(F)[1]
        held = (((F >= limit - tc.BOUND_TOL) & (g < 0))
                | ((F <= -limit + tc.BOUND_TOL) & (g > 0)))
        free = np.flatnonzero(~held)
        H = np.empty((free.size, free.size))
        for a, i in enumerate(free):
            d = np.zeros_like(F)
            d[i] = h
            H[:, a] = (cost_grad(F + d)[1] - cost_grad(F - d)[1])[free] / (2 * h)
        F[free] -= np.linalg.solve(0.5 * (H + H.T), g[free])
        F = np.clip(F, -limit, limit)
    return F.reshape(N, 3)


def lbfgsb(t, x, F):
    """scipy's L-BFGS-B optimum from F at its tightest (ftol 0, gtol 1e-14)."""
    cost_grad, limit = tc.oracle_problem(t, x)
    best = minimize(cost_grad, np.clip(F.ravel(), -limit, limit), jac=True, method="L-BFGS-B",
                    bounds=[(-limit, limit)] * (3 * N),
                    options={"ftol": 0.0, "gtol": 1e-14, "maxiter": 20000, "maxcor": 50})
    return best.x.reshape(N, 3)


def row(name: str, residuals, extra: str = "") -> None:
    res = np.asarray(residuals)
    print(f"{name:44s} | {res.max():.2e} | {np.median(res):.2e} | "
          + " ".join(f"{r:.1e}" for r in res) + (f" | {extra}" if extra else ""), flush=True)


def experiment(name: str, states, **settings) -> None:
    """A row: the fixed points' residuals, their passes, last plan changes and stops."""
    out = [run(t, x, **settings) for t, x in states]
    stops = sorted(set().union(*(o[3] for o in out)))
    row(name, [residual(t, x, o[0]) for (t, x), o in zip(states, out, strict=True)],
        f"passes {min(o[1] for o in out)}-{max(o[1] for o in out)}, last change <= "
        f"{max(o[2] for o in out):.0e} N, stops: {', '.join(stops)}; the subproblems' "
        f"KKT residual: " + " ".join(f"{o[4]:.1e}" for o in out))


def settings_rows(states) -> None:
    """Groups 1-3 and the rounding stop, each setting changed alone from DEFAULT_STOP."""
    experiment("the test before (TIGHT, decrease_rtol 1e-13)", states)
    for kkt, step, cap in ((1e-6, 1e-4, 50), (1e-10, 1e-9, 300), (1e-300, 1e-300, 1000)):
        experiment(f"SQP kkt_tol {kkt:g}, step_tol {step:g}, max_iter {cap}", states,
                   settings=replace(DEFAULT_STOP, kkt_tol=kkt, step_tol=step, max_iter=cap))
    for name, backend in (
            ("DAQP primal/dual tol 1e-6", DAQPBackend(1e-6, 1e-6)),
            ("DAQP primal/dual tol 1e-13", DAQPBackend(1e-13, 1e-13)),
            ("OSQP eps 1e-10", OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10,
                                                        max_iter=100000))),
            ("quadprog (dual active set)", QpsolversBackend("quadprog")),
            ("proxqp eps_abs 1e-12", QpsolversBackend("proxqp", eps_abs=1e-12, eps_rel=0.0)),
            ("piqp (interior point) eps 1e-12",
             QpsolversBackend("piqp", eps_abs=1e-12, eps_rel=1e-12))):
        experiment("QP " + name, states, backend=backend)
    for name, kw in (("coordination tolerance 1e-11", {"tolerance": 1e-11}),
                     ("coordination tolerance 0 (an exact repeat)", {"tolerance": 0.0}),
                     ("damping 0.3, tolerance 1e-11", {"damping": 0.3, "tolerance": 1e-11}),
                     ("damping 0.7, tolerance 1e-11", {"damping": 0.7, "tolerance": 1e-11}),
                     ("proximal 1e-3", {"proximal": 1e-3})):
        experiment(name + ", 1000 passes", states, passes=1000, **kw)
    for rtol in (1e-14, 1e-15, 1e-16):
        experiment(f"SQP decrease_rtol {rtol:g}", states,
                   settings=replace(DEFAULT_STOP, decrease_rtol=rtol))


def main() -> None:
    states = tc.states(10)
    print("setting | max | median | per state | passes, plan change, stops")
    settings_rows(states)
    fixed = [run(t, x)[0] for t, x in states]
    row("centralized optimum by L-BFGS-B from them",
        [residual(t, x, lbfgsb(t, x, F)) for (t, x), F in zip(states, fixed, strict=True)])
    row("centralized optimum by Newton from them",
        [residual(t, x, newton(t, x, F)) for (t, x), F in zip(states, fixed, strict=True)])
    one = tc.states(1, seed=5)
    experiment("centralized weights, its test's state", one, centralized_weights=True)
    experiment("centralized weights, decrease_rtol 1e-15", one, centralized_weights=True,
               settings=tc.TIGHT)
    experiment("centralized weights, 10 states", states, centralized_weights=True)
    experiment("centralized weights, 10 states, 1e-15", states, centralized_weights=True,
               settings=tc.TIGHT)


if __name__ == "__main__":
    main()
