"""Long horizons: the distributed controllers against NMPC, and why DMPC fails beyond N ~ 25.

``python -m experiments.long_horizon`` prints the tables of docs/distributed.md,
"Long horizons: one Jacobi pass a step":

1. ``horizons``: closed loops (:class:`~experiments.runs.RunConfig`, 300 steps) of DMPC,
   mDMPC in both contraction forms and NMPC at N = 3, 5, 10, 20, 25, 30, 40 on Case I
   (``sine``) and Case II (``eight``): the last-10 s mean position error, the median
   SQP iterations per subproblem per update (updates 2..K) and the subproblem solves that
   stopped at i_SQP,max;
2. ``spectrum``: at a fixed state (NMPC's closed loop at t = 20 s), the spectral radius
   of the linearized Jacobi map (Algorithm 1's pass, every subproblem against the same
   assumed thrusts) and of the Gauss-Seidel map (each against the solutions before it),
   at their common fixed point, against N; and that fixed point against the centralized
   optimum of the same OCP in generalized forces;
3. ``schemes``: closed loops in which only the iteration scheme changes: Jacobi (DMPC),
   Gauss-Seidel, damped Jacobi (w = 0.5), and Jacobi with every subproblem solved by
   CasADi/IPOPT, an implementation that shares nothing with sqpmpc's SQP (skipped
   without casadi), at N = 30 and 40;
4. ``along``: the two maps' spectral radii at the states of NMPC's closed loop at
   t = 2, 3, ..., 29 s, for N = 10, 20, 25, 30, 40: how often each exceeds 1;
5. ``passes``: below the threshold (N = 10, 20), DMPC with 1, 3 and 10 Jacobi passes a
   step, each against the one before: what one pass leaves of the fixed point's tracking.

``--quick`` runs DMPC at N = 20 on Case I and the Jacobi spectral radius at N = 10 and 40,
what ``tests/experiments/test_long_horizon.py`` checks.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from models.falcon import Backstepping, FalconReference, FalconVehicle, step
from models.falcon.dynamics import FalconDynamics
from models.trajectories import trajectory_by_name
from sqpmpc import OCP, SQPSolver
from sqpmpc.condensing import cost
from sqpmpc.controllers import DMPC, NMPC
from sqpmpc.simulation import SimulationResult
from sqpmpc.sqp import SQPSettings

from .long_horizon_ipopt import IpoptDMPC
from .results import subproblem_iterations
from .runs import PAPER_INITIAL_STATE, RunConfig, run

CASES = ("sine", "eight")
HORIZONS = (3, 5, 10, 20, 25, 30, 40)
#: (label, controller, contraction form)
CONTROLLERS = (("DMPC", "dmpc", "sampled"), ("mDMPC paper", "mdmpc", "paper"),
               ("mDMPC sampled", "mdmpc", "sampled"), ("NMPC", "nmpc", "sampled"))
SPECTRUM_HORIZONS = (10, 20, 25, 30, 35, 40)
PASSES_HORIZONS = (10, 20)
#: the states along NMPC's closed loop where the iteration is linearized (s), and the N
ALONG_TIMES = tuple(float(t) for t in range(2, 30))
ALONG_HORIZONS = (10, 20, 25, 30, 40)
PASSES = (1, 3, 10)
SCHEME_HORIZONS = (30, 40)
QUICK_SPECTRUM_HORIZONS = (10, 40)
#: SQP settings that leave no doubt about termination (the fixed-state studies).
TIGHT = SQPSettings(step_tol=1e-8, kkt_tol=1e-10, max_iter=300, warn=False)
#: Finite-difference step of the linearized maps (N).
FD_STEP = 1e-2
STEPS = 300


# -- closed loops ------------------------------------------------------------------------
@dataclass(frozen=True)
class LoopRow:
    """One closed loop's figures."""

    case: str
    label: str
    horizon: int
    error_m: float  #: mean position error over the last 10 s
    sqp_median: float  #: median SQP iterations per subproblem per update (updates 2..K)
    sqp_worst_median: float  #: the largest of the subsystems' own medians
    cap_hits: int  #: subproblem solves stopped at i_SQP,max
    solves: int  #: subproblem solves counted


def loop_row(result: SimulationResult, case: str, label: str, horizon: int) -> LoopRow:
    """The figures of ``result``; the first update (Algorithm 1's step 1) is left out."""
    by_name, capped = subproblem_iterations(result)
    pooled = [i for its in by_name.values() for i in its]
    return LoopRow(case, label, horizon, result.final_error(10.0),
                   float(np.median(pooled)) if pooled else math.nan,
                   max((float(np.median(v)) for v in by_name.values()), default=math.nan),
                   capped, len(pooled))


def controller_loop(label: str, controller: str, contraction: str, case: str, horizon: int,
                    steps: int = STEPS) -> LoopRow:
    """A RunConfig closed loop (the library's defaults but the ones named)."""
    result = run(RunConfig(controller=controller, trajectory=case, horizon=horizon,
                           contraction=contraction, steps=steps))
    return loop_row(result, case, label, horizon)


def scheme_loop(make, case: str, horizon: int, label: str, steps: int = STEPS) -> LoopRow:
    """A RunConfig closed loop of DMPC with ``make(vehicle, reference, law, N)``'s controller."""
    config = RunConfig(controller="dmpc", trajectory=case, horizon=horizon, steps=steps)
    result = run(config, make_controller=lambda cfg, vehicle, reference, law: make(
        vehicle, reference, law, cfg.horizon))
    return loop_row(result, case, label, horizon)


SCHEMES = (
    ("Jacobi (DMPC)", lambda v, r, law, N: DMPC(v, r, horizon=N, law=law)),
    ("Gauss-Seidel", lambda v, r, law, N: DMPC(v, r, horizon=N, law=law,
                                               coordination="gauss-seidel")),
    ("damped Jacobi w = 0.5", lambda v, r, law, N: DMPC(v, r, horizon=N, law=law,
                                                        damping=0.5)),
    ("Jacobi, IPOPT subproblems", lambda v, r, law, N: IpoptDMPC(v, r, horizon=N, law=law)),
)


# -- the iteration at a fixed state ------------------------------------------------------
@dataclass(frozen=True)
class Spectrum:
    """The distributed iteration linearized at its fixed point, at one state."""

    case: str
    horizon: int
    t: float  #: the state's time (s)
    active_bounds: int  #: entries of the fixed point's plan at +-tau_max
    rho_jacobi: float  #: spectral radius of the linearized Jacobi map
    lead_jacobi: complex  #: its leading eigenvalue
    rho_gauss_seidel: float
    lead_gauss_seidel: complex
    residual_N: float  #: max |T(tau) - tau| at the fixed point found
    gap_N: float  #: max |tau_fixed - tau_centralized| over the horizon
    first_gap_N: tuple[float, float, float]  #: |F(0) fixed - centralized| per force
    cost_fixed: float  #: the centralized cost of the fixed point's plan
    cost_centralized: float


@dataclass(frozen=True)
class FixedState:
    """A state of NMPC's closed loop, where the distributed iteration is examined."""

    vehicle: FalconVehicle
    reference: FalconReference
    law: Backstepping
    t: float
    x: np.ndarray
    x_ref: np.ndarray  #: the reference over the horizon from t


def fixed_states(horizon: int, times, case: str) -> list[FixedState]:
    """NMPC's closed loop (horizon N, from the paper's x(0)) at each of ``times`` (s)."""
    vehicle = FalconVehicle()
    dt = vehicle.dt
    reference = FalconReference(trajectory_by_name(case), vehicle.parameters,
                                max(times) + (horizon + 12) * dt, sample_period=dt)
    law = Backstepping(reference, vehicle.parameters)
    nmpc, x = NMPC(vehicle, reference, horizon=horizon, law=law), np.array(PAPER_INITIAL_STATE)
    wanted = {round(t / dt): t for t in times}
    states = []
    for k in range(max(wanted) + 1):
        if k in wanted:
            t = wanted[k]
            states.append(FixedState(vehicle, reference, law, t, x.copy(), reference.states(
                t + np.arange(horizon + 1) * dt, x)))
        x = step(x, nmpc.command(k * dt, x).tau)
    return states


def _linearize(T, tau: np.ndarray, base: np.ndarray) -> np.ndarray:
    """dT/dtau at ``tau`` (``base`` = T(tau)) by forward differences, on ``tau.ravel()``."""
    n = tau.size
    M = np.empty((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = FD_STEP
        M[:, j] = (T(tau + d.reshape(tau.shape)) - base).ravel() / FD_STEP
    return M


def spectrum(horizon: int, t: float = 20.0, case: str = "sine",
             gauss_seidel: bool = True) -> Spectrum:
    """:func:`spectrum_at` NMPC's closed-loop state at ``t``."""
    return spectrum_at(fixed_states(horizon, (t,), case)[0], case, gauss_seidel)


def _fixed_point(jacobi, start: np.ndarray) -> tuple[np.ndarray, float]:
    """Chord Newton on T(tau) - tau = 0 from ``start``, T's derivative taken there.

    Returns the plan and its residual max |T(tau) - tau| (N).
    """
    tau, base = start.copy(), jacobi(start)
    A = _linearize(jacobi, tau, base) - np.eye(tau.size)
    for _ in range(20):
        residual = base - tau
        if np.abs(residual).max() < 1e-8:
            break
        tau = tau - np.linalg.solve(A, residual.ravel()).reshape(tau.shape)
        base = jacobi(tau)
    return tau, float(np.abs(base - tau).max())


def spectrum_at(state: FixedState, case: str, gauss_seidel: bool = True) -> Spectrum:
    """Jacobi's and Gauss-Seidel's spectral radii at the distributed fixed point.

    The fixed point (a plan that every subproblem reproduces against itself, common to
    both orders) is found by a chord Newton iteration from the centralized optimum, with
    the Jacobi map's derivative there; the maps are then linearized at it.
    """
    vehicle, reference, law, t = state.vehicle, state.reference, state.law, state.t
    x, x_ref, horizon = state.x, state.x_ref, state.x_ref.shape[0] - 1
    limit = vehicle.force_limit
    ocp = OCP(FalconDynamics(vehicle.parameters, vehicle.dt, np.eye(3)), horizon, vehicle.Q,
              np.eye(3) * vehicle.r_weight, vehicle.P, np.full(3, -limit), np.full(3, limit))
    guess = vehicle.generalize(NMPC(vehicle, reference, horizon=horizon,
                                    law=law).initial_guess(t))
    central = SQPSolver(ocp, "osqp", TIGHT, formulation="condensed").solve(
        x, x_ref, U0=np.clip(guess, -limit, limit)).U
    dmpc = DMPC(vehicle, reference, horizon=horizon, law=law, settings=TIGHT)
    probs = dmpc.problems(horizon)

    def solved(prob, tau_hat):
        F = dmpc.solve_subproblem(prob, x, x_ref, tau_hat)
        if F is None:
            raise RuntimeError(f"subproblem {prob.sub.name} failed at N = {horizon}")
        return F

    def jacobi(tau):
        new = tau.copy()
        for prob in probs:
            new[:, prob.sub.input] = solved(prob, tau)
        return new

    def gs(tau):
        new = tau.copy()
        for prob in probs:
            new[:, prob.sub.input] = solved(prob, new)
        return new

    tau, residual_N = _fixed_point(jacobi, central)
    leads = {}
    for name, T in (("jacobi", jacobi), ("gs", gs)) if gauss_seidel else (("jacobi", jacobi),):
        ev = np.linalg.eigvals(_linearize(T, tau, T(tau)))
        leads[name] = complex(ev[np.argmax(np.abs(ev))])
    W = np.empty((horizon + 1, 6, 6))
    W[:horizon], W[horizon] = vehicle.Q, vehicle.P
    R = np.eye(3) * vehicle.r_weight

    def J(plan):
        return float(cost(vehicle.rollout(x, plan), plan, x_ref, np.zeros_like(plan), W, R))

    gs_lead = leads.get("gs", complex(math.nan))
    return Spectrum(case, horizon, t, int((np.abs(tau) >= limit - 1e-6).sum()),
                    abs(leads["jacobi"]), leads["jacobi"], abs(gs_lead), gs_lead,
                    residual_N, float(np.abs(tau - central).max()),
                    tuple(float(v) for v in np.abs(tau[0] - central[0])),  # type: ignore[arg-type]
                    J(tau), J(central))


# -- printing ----------------------------------------------------------------------------
def _loop_table(rows: list[LoopRow], title: str) -> None:
    print(f"\n{title}\n")
    print("| case | controller | N | last-10 s error (m) | SQP iterations per subproblem per "
          "update, median (worst subsystem's) | cap hits / solves |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.case} | {r.label} | {r.horizon} | {r.error_m:.2g} | {r.sqp_median:g} "
              f"({r.sqp_worst_median:g}) | {r.cap_hits} / {r.solves} |", flush=True)


def _spectrum_table(rows: list[Spectrum]) -> None:
    print("\nThe distributed iteration at NMPC's closed-loop state at t = 20 s\n")
    print("| case | N | rho Jacobi (leading eigenvalue) | rho Gauss-Seidel | fixed point - "
          "centralized, max over plan (N) | first input, per force (N) | cost fixed point / "
          "centralized | residual (N) | plan entries at a bound |")
    print("|---|---|---|---|---|---|---|---|---|")
    for s in rows:
        first = ", ".join(f"{v:.3f}" for v in s.first_gap_N)
        # the SQP stops at its first iterate within step_tol: T(tau) = tau exactly below it
        residual = f"{s.residual_N:.0e}" if s.residual_N > 0 else f"< {TIGHT.step_tol:g}"
        print(f"| {s.case} | {s.horizon} | {s.rho_jacobi:.3f} ({s.lead_jacobi:.3f}) | "
              f"{s.rho_gauss_seidel:.3f} | {s.gap_N:.2f} | {first} | "
              f"{s.cost_fixed:.4g} / {s.cost_centralized:.4g} | {residual} | "
              f"{s.active_bounds} |", flush=True)


def along(horizon: int, case: str, times=ALONG_TIMES) -> list[Spectrum]:
    """:func:`spectrum_at` each of ``times`` along one NMPC closed loop."""
    return [spectrum_at(state, case) for state in fixed_states(horizon, times, case)]


def _along_table(case: str, horizons=ALONG_HORIZONS) -> None:
    print(f"\nThe linearized maps at NMPC's closed-loop states, {case}, t = "
          f"{ALONG_TIMES[0]:g}..{ALONG_TIMES[-1]:g} s every 1 s\n")
    print("| N | Jacobi rho: median | max | states above 1 | Gauss-Seidel rho: median | max | "
          "states above 1 | fixed point at a bound (states) |")
    print("|---|---|---|---|---|---|---|---|")
    for N in horizons:
        rows = along(N, case)
        J = np.array([r.rho_jacobi for r in rows])
        G = np.array([r.rho_gauss_seidel for r in rows])
        bound = sum(r.active_bounds > 0 for r in rows)
        print(f"| {N} | {np.median(J):.3f} | {J.max():.3f} | {int((J > 1).sum())} / {J.size} | "
              f"{np.median(G):.3f} | {G.max():.3f} | {int((G > 1).sum())} / {G.size} | "
              f"{bound} |", flush=True)


def _casadi() -> bool:
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def quick() -> tuple[LoopRow, list[Spectrum]]:
    """DMPC at N = 20 on Case I, and the Jacobi map's spectrum at N = 10 and 40 (t = 20 s)."""
    return (controller_loop("DMPC", "dmpc", "sampled", "sine", 20),
            [spectrum(N, gauss_seidel=False) for N in QUICK_SPECTRUM_HORIZONS])


def main(argv: list[str] | None = None) -> None:
    """Print the tables (all of them, or ``--only`` some; ``--quick``: the test's checks)."""
    parser = argparse.ArgumentParser(prog="python -m experiments.long_horizon",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true",
                        help="DMPC at N = 20 (Case I) and the Jacobi radius at N = 10, 40")
    parser.add_argument("--only", default="horizons,spectrum,along,schemes,passes",
                        help="comma-separated parts: horizons, spectrum, along, schemes, passes")
    args = parser.parse_args(argv)
    if args.quick:
        loop, spectra = quick()
        _loop_table([loop], "Closed loop, sine, 300 steps")
        _spectrum_table(spectra)
        return
    parts = set(args.only.split(","))
    if "horizons" in parts:
        for case in CASES:
            _loop_table([controller_loop(label, c, form, case, N)
                         for label, c, form in CONTROLLERS for N in HORIZONS],
                        f"Closed loops, {case}, 300 steps")
    if "spectrum" in parts:
        _spectrum_table([spectrum(N, case=case) for case in CASES for N in SPECTRUM_HORIZONS])
    if "along" in parts:
        for case in CASES:
            _along_table(case)
    if "schemes" in parts:
        schemes = SCHEMES if _casadi() else SCHEMES[:-1]
        if not _casadi():
            print("\n(casadi is not installed: the IPOPT rows are skipped)")
        for case in CASES:
            _loop_table([scheme_loop(make, case, N, label) for N in SCHEME_HORIZONS
                         for label, make in schemes],
                        f"Only the iteration scheme changed, {case}, 300 steps")
    if "passes" in parts:
        for case in CASES:
            _loop_table([scheme_loop(lambda v, r, law, N, p=p: DMPC(
                v, r, horizon=N, law=law, passes=p), case, N,
                f"Jacobi, {p} pass{'es' if p > 1 else ''} a step")
                for N in PASSES_HORIZONS for p in PASSES],
                f"Jacobi passes a step below the threshold, {case}, 300 steps "
                "(iterations per solve)")


if __name__ == "__main__":
    main()
