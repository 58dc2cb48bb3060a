"""From the study's runs to the claims: the measures each claim builder takes."""

from __future__ import annotations

import numpy as np

from sqpmpc.controllers.status import RELAXED, Fallback
from sqpmpc.simulation import SimulationResult

from ..results import CONVERGED_TOL
from .claims_effort import Attraction, Excess, early_effort_claim, theorem3_claim, thrust_claim
from .claims_time import BudgetRun, PeerRatio, budget_claim, fig5_claims, peer_claims
from .claims_tracking import (
    bad_weights_claim,
    converge_claim,
    converged,
    faster_claim,
    lost_stability_claims,
    mismatched_claim,
    outperform_claim,
    robustness_claim,
    short_horizon_claim,
)
from .config import ALL, CASES, MPC, PAPER_BUDGET
from .fig5 import fig5_table
from .measures import convergence, early_error, early_thrust, rmse, settling_time
from .study import (
    ATTRACTION,
    BINDING_ADAPTED,
    BINDING_LONG,
    BUDGET,
    LOST,
    MISMATCH,
    PEER,
    ROBUST,
    TRACKING,
    WEIGHTS,
    Study,
)
from .verdicts import Claim, Clock

#: Fallbacks that apply the auxiliary law (or the shifted plan) instead of a solution.
SAFE_COMMAND = (Fallback.TIME_BUDGET, Fallback.BACKEND_ERROR, Fallback.QP_FAILED,
                Fallback.NUMERICAL_ERROR)


def excess(result: SimulationResult) -> Excess:
    """A run's largest pre-clip excess of its solutions, and of its fallbacks' law."""
    solution, law, fallbacks = 0.0, 0.0, 0
    for s in result.stats:
        if s.status.reason in SAFE_COMMAND:
            law, fallbacks = max(law, s.preclip_excess), fallbacks + 1
        else:
            solution = max(solution, s.preclip_excess)
    return Excess(solution, law, fallbacks)


def budget_run(result: SimulationResult, budget: float, settings: str) -> BudgetRun:
    """How an rDMPC run kept ``budget`` (s)."""
    extra = {k: np.array([s.extra[k] for s in result.stats])
             for k in ("t_proc_ms", "i_sqp_max", "horizon")}
    late = extra["t_proc_ms"][10:] > budget * 1e3
    return BudgetRun(budget, settings, float(np.mean(late)), float(extra["t_proc_ms"].max()),
                     (float(extra["i_sqp_max"].min()), float(extra["i_sqp_max"].max())),
                     (float(extra["horizon"].min()), float(extra["horizon"].max())),
                     convergence(result).last)


def budget_runs(study: Study) -> dict[str, BudgetRun]:
    """Fig. 6's runs by name: the paper's t_max, and the binding one with both settings."""
    rows = {}
    for case in CASES:
        rows[f"{CASES[case]} paper t_max"] = budget_run(
            study.runs[(TRACKING, case, "rdmpc")], PAPER_BUDGET, "paper")
        for label, settings in ((BINDING_ADAPTED, "binding"), ("rdmpc_binding", "paper")):
            name = f"{CASES[case]} {settings} settings, t_max = mDMPC's median"
            rows[name] = budget_run(study.runs[(BUDGET, case, label)], study.budgets[case],
                                    settings)
        long = study.runs[(BUDGET, case, BINDING_LONG)]
        name = (f"{CASES[case]} binding settings at N = {long.meta['horizon']}, t_max = "
                f"mDMPC's median at N = {study.base.horizon}")
        rows[name] = budget_run(long, study.budgets[case], "binding, N adapts")
    return rows


def peer_ratios(study: Study) -> list[PeerRatio]:
    """The fmincon-like peer's DMPC over NMPC at each N it ran (updates 2..K)."""
    out = []
    for N in study.config.plan.peer_horizons:
        nmpc = study.peer_logs[(PEER, f"sine_N{N}", "nmpc")]["centralized"].log[1:]
        subs = study.peer_logs[(PEER, f"sine_N{N}", "dmpc")]
        logs = [subs[name].log[1:] for name in ("surge", "sway", "yaw")]
        summed = [sum(p.seconds for p in step) for step in zip(*logs, strict=True)]
        slowest = [max(p.seconds for p in step) for step in zip(*logs, strict=True)]
        evals = [sum(p.stage_evaluations for p in step) for step in zip(*logs, strict=True)]
        iters = [sum(p.iterations for p in step) for step in zip(*logs, strict=True)]
        t_nmpc = float(np.median([p.seconds for p in nmpc]))
        out.append(PeerRatio(
            N, float(np.median(summed)) / t_nmpc, float(np.median(slowest)) / t_nmpc,
            float(np.median(evals)) / float(np.median([p.stage_evaluations for p in nmpc])),
            t_nmpc * 1e3, float(np.median(summed)) * 1e3,
            float(np.median([p.iterations for p in nmpc])), float(np.median(iters))))
    return out


def _attraction(study: Study) -> tuple[dict, dict, list[Attraction]]:
    """(26) at x(0) and at zero error per case, and each seeded mDMPC run."""
    from ..runs import PAPER_INITIAL_STATE
    from ..sweep.theorem3 import theorem3_on

    at_x0, at_zero, rows = {}, {}, []
    for case in CASES:
        x_d0, condition = theorem3_on(case, study.config.plan.steps)
        at_x0[case] = condition(np.array(PAPER_INITIAL_STATE)).lhs
        at_zero[case] = condition(x_d0).lhs
        for (folder, c, label), r in study.runs.items():
            if folder == ATTRACTION and c == case:
                bound, conv = condition(r.x[0]), convergence(r)
                rows.append(Attraction(case, bound.chi_norm, bound.lhs,
                                       converged(label, conv).holds, conv.last < CONVERGED_TOL,
                                       sum(s.status == RELAXED for s in r.stats)))
    return at_x0, at_zero, rows


def assess(study: Study, ipopt_error: float | None) -> list[Claim]:
    """Every claim, each from the runs it rests on."""
    from models.falcon import TAU_MAX

    plan, R = study.config.plan, study.runs
    tracking = {(c, case): R[(TRACKING, case, c)] for case in CASES for c in ALL}
    lost = {(c, case, N): convergence(R[(LOST, f"{case}_N{N}", c)])
            for case, N in plan.lost for c in MPC}
    mismatch = {(case, K): convergence(R[(MISMATCH, f"{case}_K{K}", "dmpc")])
                for case, K in plan.neighbour_delays}
    early = {(case, K): early_error(R[(MISMATCH, f"{case}_K{K}", "dmpc")])
             for case, K in plan.neighbour_delays}
    for case in {case for case, _ in plan.neighbour_delays}:
        mismatch[(case, 0)] = convergence(tracking[("dmpc", case)])
        early[(case, 0)] = early_error(tracking[("dmpc", case)])
    weights = {(c, case, s): convergence(R[(WEIGHTS, f"{case}_R{s:g}", c)])
               for case in plan.weight_cases for s in plan.weight_scales
               for c in plan.weight_controllers}
    weights.update({(c, case, 1.0): convergence(tracking[(c, case)])
                    for case in plan.weight_cases for c in plan.weight_controllers})
    table = fig5_table(study, plan)
    engine = {N: row["dmpc"].solves_wall.median / row["nmpc"].solves_wall.median
              for N, row in table["sine"].items()}
    limit = float(next(iter(R.values())).meta.get("thrust_limit", 500.0))
    clock = Clock.COST if study.config.clock == "cost" else Clock.WALL
    at_x0, at_zero, attraction = _attraction(study)
    return [
        converge_claim({k: convergence(r) for k, r in tracking.items()}),
        faster_claim({k: settling_time(r) for k, r in tracking.items()}),
        outperform_claim({k: rmse(r) for k, r in tracking.items()}),
        *lost_stability_claims(lost),
        short_horizon_claim(lost, ipopt_error),
        bad_weights_claim(weights),
        *fig5_claims(table),
        *peer_claims(peer_ratios(study), engine),
        budget_claim(budget_runs(study), clock),
        *early_effort_claim({k: early_thrust(r) for k, r in tracking.items()}, limit),
        thrust_claim({k: excess(r) for k, r in R.items()
                      if k[0] != PEER}),
        robustness_claim({(c, case): convergence(R[(ROBUST, case, c)])
                          for case in CASES for c in ALL}),
        mismatched_claim(mismatch, early),
        theorem3_claim(at_x0, at_zero, TAU_MAX, attraction),
    ]
