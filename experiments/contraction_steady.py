"""Why mDMPC's sampled contraction form keeps its steady error: one suspect at a time.

``python -m experiments.contraction steady`` and ``wanted`` print these tables
(docs/distributed.md, "Why the sampled form keeps 7 mm at every N"). ``steady`` changes
one suspect at a time in the sampled form: the interval's far end, the side it closes,
the V it is compared against, the auxiliary law's gains, the sampling period; it reports
where F(0) sits in the interval, and prints the backstepping law alone first. ``wanted``
solves each subproblem a second time without its bound (never applied) and says where
that F(0) lay.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from models.falcon import Backstepping
from sqpmpc.controllers import MDMPC, BacksteppingController
from sqpmpc.controllers.distributed import _Subproblem
from sqpmpc.simulation import SimulationResult

from .runs import RunConfig, run

CASES = ("sine", "eight")


def _chatter(c: tuple[float, float, float]) -> str:
    return "(" + ", ".join(f"{v:.1f}" for v in c) + ")"


# -- the sampled form's steady error -----------------------------------------------------
class SampledVariant(MDMPC):
    """mDMPC, sampled form, with one thing about its interval changed.

    ``width``: the far root ``h - 2 g / q`` moved to ``h - 2 width g / q`` (1: the form;
    > 1 is not a guarantee, a probe). ``one_sided``: only the root at h closes the
    interval (``g d <= 0``, the sampled form's first-order term). ``against_now``: the
    interval of ``V(t+dt, x_1(tau)) <= V(t, x)`` instead of ``<= V(t+dt, x_1(h))``.
    ``free``: no contraction bound at all (everything else mDMPC). ``shadow``: each
    subproblem is solved a second time, by a solver of its own, without the bound; its
    F(0) is recorded in ``wanted`` and never applied.
    """

    name = "mdmpc"

    def __init__(self, *args, width: float = 1.0, one_sided: bool = False,
                 against_now: bool = False, free: bool = False, shadow: bool = False,
                 **kwargs) -> None:
        super().__init__(*args, contraction="sampled", **kwargs)
        self.width, self.one_sided = float(width), bool(one_sided)
        self.against_now, self.free = bool(against_now), bool(free)
        self.records: list[tuple] = []  #: per subproblem solved: (i, h, g, q, lower, upper)
        self.shadow = bool(shadow)
        self.wanted: list[tuple[int, float]] = []  #: per subproblem: (i, unbounded F(0))
        self._shadows: dict = {}

    def _solve(self, job, deadline=None):
        out = super()._solve(job, deadline)
        if self.shadow:
            prob = job.prob
            key = (prob.sub.name, prob.ocp.horizon)
            if key not in self._shadows:
                self._shadows[key] = _Subproblem(self.vehicle, prob.sub, prob.ocp.horizon,
                                                 self.backend, self.settings, self.formulation,
                                                 self.hessian, None)
            F, _, _ = super()._solve(job._replace(prob=self._shadows[key], bounds=None))
            self.wanted.append((prob.sub.input, math.nan if F is None else float(F[0])))
        return out

    def _terms(self, t, x):
        h, g, q, decrease = self.lyapunov.sampled_contraction_terms(t, x, self.vehicle.dt)
        self._decrease = decrease
        return h, g, q

    def _first_input_box(self, i, h, c, q, first):
        limit = self.vehicle.force_limit
        relaxed = False
        if self.free:
            lower, upper = -limit, limit
        else:
            h_i, g_i, q_i = float(h[i]), float(c[i]), float(q[i])
            if self.against_now:  # g d + 1/2 q d^2 <= decrease: roots around h
                root = math.sqrt(g_i**2 + 2.0 * q_i * max(self._decrease, 0.0))
                lo, hi = h_i + (-g_i - root) / q_i, h_i + (-g_i + root) / q_i
            else:
                reach = -2.0 * self.width * g_i / q_i
                lo, hi = h_i + min(0.0, reach), h_i + max(0.0, reach)
                if self.one_sided:
                    lo, hi = (h_i, math.inf) if reach > 0 else (-math.inf, h_i)
            lower, upper = max(lo, -limit), min(hi, limit)
            relaxed = lower > upper
            if relaxed:  # beyond a bound: the least violation
                lower = upper = limit if lo > limit else -limit
        self.records.append((i, float(h[i]), float(c[i]), float(q[i]), lower, upper))
        return lower, upper, relaxed, (lower, upper, relaxed)


#: F(0) within this of an end of its interval is at it (N): the SQP stops at a 3e-4 step,
#: and OSQP meets the bound to its tolerance
END_TOL = 1e-2


@dataclass(frozen=True)
class Placement:
    """Where each subsystem's F(0) sits in its interval over the last 10 s, per force."""

    at_h: tuple[float, float, float]  #: share of steps with F(0) at h (within END_TOL)
    at_other: tuple[float, float, float]  #: share at the interval's other end (not +-tau_max)
    width_N: tuple[float, float, float]  #: median |other end - h| (N)
    offset_N: tuple[float, float, float]  #: median |F(0) - h| (N)
    s_next: float  #: median |(s_1)_x,y| under h, sqrt(g_u^2 + g_v^2) / dt (m/s)


def placement(ctrl: SampledVariant, result: SimulationResult, dt: float) -> Placement:
    """Where F(0) sat in the recorded intervals over the run's last 10 s."""
    steps = round(10.0 / dt)
    tau = result.tau[-steps:]
    limit = ctrl.vehicle.force_limit
    at_h, at_other, width, offset, g = [], [], [], [], []
    for i in range(3):
        mine = np.array([r[1:] for r in ctrl.records if r[0] == i][-steps:])
        g.append(mine[:, 1])
        h, lower, upper = mine[:, 0], mine[:, 3], mine[:, 4]
        other = np.where(np.abs(lower - h) < np.abs(upper - h), upper, lower)
        inside = np.abs(other) < limit - 1e-9  # an end at +-tau_max is the box, not the form
        F = tau[:, i]
        at_h.append(float(np.mean(np.abs(F - h) < END_TOL)))
        at_other.append(float(np.mean(inside & (np.abs(F - other) < END_TOL))))
        width.append(float(np.median(np.abs(other - h))))
        offset.append(float(np.median(np.abs(F - h))))
    def three(v):
        return (v[0], v[1], v[2])

    return Placement(three(at_h), three(at_other), three(width), three(offset),
                     float(np.median(np.hypot(g[0], g[1]))) / dt)


@dataclass(frozen=True)
class Wanted:
    """Where the unbounded subproblem's F(0) lay against the interval, last 10 s, per force."""

    inside: tuple[float, float, float]  #: share of steps inside the interval
    beyond_h: tuple[float, float, float]  #: beyond the end at h (V would rise to first order)
    beyond_other: tuple[float, float, float]  #: beyond the other end (past the mirror of h)
    cut_N: tuple[float, float, float]  #: median |wanted - applied| over the steps cut (N)
    wanted_N: tuple[float, float, float]  #: median |wanted - h| (N)


def wanted(ctrl: SampledVariant, dt: float) -> Wanted:
    """The shadow solves of a ``shadow=True`` run against its intervals."""
    steps = round(10.0 / dt)
    inside, beyond_h, beyond_other, cut, want = [], [], [], [], []
    for i in range(3):
        rec = np.array([r[1:] for r in ctrl.records if r[0] == i][-steps:])
        w = np.array([f for j, f in ctrl.wanted if j == i][-steps:])
        h, lower, upper = rec[:, 0], rec[:, 3], rec[:, 4]
        inn = (w >= lower - END_TOL) & (w <= upper + END_TOL)
        h_is_lower = np.abs(lower - h) < np.abs(upper - h)
        past_h = np.where(h_is_lower, w < lower - END_TOL, w > upper + END_TOL)
        applied = np.clip(w, lower, upper)
        inside.append(float(inn.mean()))
        beyond_h.append(float(past_h.mean()))
        beyond_other.append(float((~inn & ~past_h).mean()))
        cut.append(float(np.median(np.abs(w - applied)[~inn])) if (~inn).any() else 0.0)
        want.append(float(np.median(np.abs(w - h))))
    return Wanted(*(tuple(v) for v in (inside, beyond_h, beyond_other, cut, want)))  # type: ignore[arg-type]


def variant_run(case: str, horizon: int, *, dt: float = 0.1, steps: int = 300,
                gains: tuple[float, float, float] = (1.0, 1.0, 1.0), **variant):
    """``(result, controller)``: a sampled-form variant's closed loop.

    ``gains`` = (K_p, K_d, Lambda) multiples of the identity in the auxiliary law.
    """
    made: list[SampledVariant] = []

    def make(cfg, vehicle, reference, law):
        kp, kd, lam = gains
        law = Backstepping(reference, vehicle.parameters, K_p=kp * np.eye(3),
                           K_d=kd * np.eye(3), Lambda=lam * np.eye(3))
        made.append(SampledVariant(vehicle, reference, law=law, horizon=cfg.horizon, **variant))
        return made[-1]

    config = RunConfig(controller="mdmpc", trajectory=case, horizon=horizon, dt=dt, steps=steps)
    result = run(config, make_controller=make)
    return result, made[-1]


STEADY_VARIANTS: tuple[tuple[str, dict], ...] = (
    ("the sampled form", {}),
    ("far root x 2", {"width": 2.0}),
    ("far root x 4", {"width": 4.0}),
    ("far root x 0.5", {"width": 0.5}),
    ("one-sided (root at h only)", {"one_sided": True}),
    ("V(t+dt) <= V(t) instead of <= V_h(t+dt)", {"against_now": True}),
    ("no contraction", {"free": True}),
    ("K_d = 2 I", {"gains": (1.0, 2.0, 1.0)}),
    ("K_d = 5 I", {"gains": (1.0, 5.0, 1.0)}),
    ("Lambda = 2 I", {"gains": (1.0, 1.0, 2.0)}),
    ("K_p = 5 I", {"gains": (5.0, 1.0, 1.0)}),
    ("dt = 0.05 s (2N, 600 steps)", {"dt": 0.05}),
)


def wanted_table(horizons=(10,)) -> None:
    """The sampled form against what its subproblems would choose without the bound."""
    print("\nmDMPC sampled form: each subproblem also solved without its bound (not "
          "applied); last 10 s, per force (Fu, Fv, Fr)\n")
    print("| case | N | dt | error (m) | wanted F(0) inside | beyond the end at h | "
          "beyond the other end | median cut (N) | median |wanted - h| (N) |")
    print("|---|---|---|---|---|---|---|---|---|")
    # delta = 0.05 s at twice the first N (the same horizon in seconds), up to N = 40
    halved = [(2 * horizons[0], 0.05)] if horizons[0] <= 20 else []
    for N, dt in [(n, 0.1) for n in horizons] + halved:
        for case in CASES:
            r, ctrl = variant_run(case, N, dt=dt, steps=round(30 / dt), shadow=True)
            w = wanted(ctrl, dt)

            def fmt(v, spec=".2f"):
                return "(" + ", ".join(format(a, spec) for a in v) + ")"

            print(f"| {case} | {N} | {dt:g} | {r.final_error(10.0):.2g} | {fmt(w.inside)} | "
                  f"{fmt(w.beyond_h)} | {fmt(w.beyond_other)} | {fmt(w.cut_N, '.1f')} | "
                  f"{fmt(w.wanted_N, '.1f')} |", flush=True)


def bsc_table() -> None:
    """The auxiliary law alone (BSC) with the gains and the period the study changes."""
    print("\nThe backstepping law alone (BSC), 30 s: last-10 s error (m), Case I / Case II\n")
    print("| change | error |")
    print("|---|---|")
    for label, (kp, kd, lam), dt in (("none", (1.0, 1.0, 1.0), 0.1),
                                     ("K_d = 5 I", (1.0, 5.0, 1.0), 0.1),
                                     ("K_p = 5 I", (5.0, 1.0, 1.0), 0.1),
                                     ("Lambda = 2 I", (1.0, 1.0, 2.0), 0.1),
                                     ("dt = 0.05 s (600 steps)", (1.0, 1.0, 1.0), 0.05)):
        def make(cfg, vehicle, reference, law, kp=kp, kd=kd, lam=lam):
            return BacksteppingController(vehicle, Backstepping(
                reference, vehicle.parameters, K_p=kp * np.eye(3), K_d=kd * np.eye(3),
                Lambda=lam * np.eye(3)))

        e = [run(RunConfig(controller="bsc", trajectory=case, dt=dt, steps=round(30 / dt)),
                 make_controller=make).final_error(10.0) for case in CASES]
        print(f"| {label} | {e[0]:.4f} / {e[1]:.4f} |", flush=True)


def steady_table(horizons=(10,)) -> None:
    """One suspect of the sampled form's steady error changed at a time."""
    bsc_table()
    for N in horizons:
        print(f"\nmDMPC sampled form, N = {N} (dt = 0.05: 2N, N <= 20), one change at a time; "
              "F(0) placement over the last 10 s, per force (Fu, Fv, Fr)\n")
        print("| change | Case I error (m) | Case II error (m) | Case I: F(0) at h | "
              "at the other end | median |other end - h| (N) | median |F(0) - h| (N) | "
              "median |s_1| under h (m/s) | chatter |")
        print("|---|---|---|---|---|---|---|---|---|")
        for label, change in STEADY_VARIANTS:
            change = dict(change)
            dt = change.pop("dt", 0.1)
            n, steps = (2 * N, 600) if dt != 0.1 else (N, 300)
            if n > 40:  # delta = 0.05 s only up to N = 40 (twice N = 20)
                continue
            out = {case: variant_run(case, n, dt=dt, steps=steps, **change) for case in CASES}
            r, ctrl = out["sine"]
            p = placement(ctrl, r, dt)

            def fmt(v, spec=".2f"):
                return "(" + ", ".join(format(a, spec) for a in v) + ")"

            print(f"| {label} | {r.final_error(10.0):.2g} | "
                  f"{out['eight'][0].final_error(10.0):.2g} | {fmt(p.at_h)} | {fmt(p.at_other)} | "
                  f"{fmt(p.width_N, '.1f')} | {fmt(p.offset_N, '.1f')} | {p.s_next:.2g} | "
                  f"{_chatter(r.chatter(5.0))} |", flush=True)
