"""mDMPC's two contraction forms measured, rDMPC's deadline, and the sampled form's steady error.

The tables of docs/distributed.md, "Contraction in sampled-data form" and "rDMPC that
meets a budget that binds". Every run is a :class:`~experiments.runs.RunConfig` closed
loop of 300 steps (the library's defaults but the ones named)::

    python -m experiments.contraction chatter    # N = 5: NMPC, DMPC, mDMPC both forms,
                                                 # nominal and 20% plant + disturbance
    python -m experiments.contraction horizons   # N = 10, 20, 40: mDMPC both forms
    python -m experiments.contraction goals      # the goals, judged on these runs
    python -m experiments.contraction deadline   # rDMPC at a binding budget
    python -m experiments.contraction steady     # why the sampled form keeps its error
    python -m experiments.contraction wanted     # its subproblems, also solved unbounded

``steady`` changes one suspect at a time in the sampled form: the interval's far end, the
side it closes, the V it is compared against, the auxiliary law's gains, the sampling
period; it reports where F(0) sits in the interval, and prints the backstepping law
alone first. ``wanted`` solves each subproblem a second time without its bound (never
applied) and says where that F(0) lay. ``--steady-horizons 10,40`` sets their N; the
rows at delta = 0.05 s take twice the first N (up to 20). With no part named, every
table but ``wanted`` is printed.
"""

from __future__ import annotations

import argparse
import functools
import math
from dataclasses import dataclass

import numpy as np

from sqpmpc.controllers import RDMPC
from sqpmpc.controllers.status import RELAXED
from sqpmpc.simulation import SimulationResult

from .contraction_steady import CASES, _chatter, steady_table, wanted_table
from .paper import step_times
from .results import subproblem_iterations
from .runs import RunConfig, run

#: (label, controller, contraction form)
N5_CONTROLLERS = (("NMPC", "nmpc", "sampled"), ("DMPC", "dmpc", "sampled"),
                  ("mDMPC, paper", "mdmpc", "paper"), ("mDMPC, sampled", "mdmpc", "sampled"))
CONDITIONS: tuple[tuple[str, dict], ...] = (("nominal", {}), ("20% plant + disturbance",
                                {"plant_error": 0.2, "disturbance": "paper"}))
LONG_HORIZONS = (10, 20, 40)
GOAL_SQP_HORIZONS = (5, 10, 20, 25, 30, 40)
DEADLINE_FRACTIONS = (0.8, 0.6, 0.5, 0.4, 0.25)
#: the goals: DMPC's and mDMPC/rDMPC's last-10 s error (m), SQP median, chatter margin
GOAL_DMPC_ERROR, GOAL_MDMPC_ERROR, GOAL_SQP = 0.0005, 0.002, 3.0


@dataclass(frozen=True)
class Figures:
    """One closed loop's figures."""

    chatter: tuple[float, float, float]  #: mean |dF| per step after 5 s (N, N, N m)
    error_m: float  #: mean position error over the last 10 s
    relaxed: int  #: steps whose contraction was relaxed
    fallbacks: int  #: steps that fell back
    sqp_median: float  #: median SQP iterations per subproblem per update (updates 2..K)
    sqp_worst_median: float  #: the largest of the subsystems' medians
    cap_hits: int  #: subproblem solves stopped at i_SQP,max


def figures(result: SimulationResult) -> Figures:
    """The figures of one run."""
    by_name, capped = subproblem_iterations(result)
    pooled = [i for v in by_name.values() for i in v]
    chatter = result.chatter(5.0)
    return Figures((float(chatter[0]), float(chatter[1]), float(chatter[2])),
                   result.final_error(10.0), sum(s == RELAXED for s in result.status),
                   sum(s.fell_back for s in result.status),
                   float(np.median(pooled)) if pooled else math.nan,
                   max((float(np.median(v)) for v in by_name.values()), default=math.nan),
                   capped)


@functools.cache
def measured(config: RunConfig) -> Figures:
    """The figures of ``config``'s run, each run once per process."""
    return figures(run(config))


# -- tables ------------------------------------------------------------------------------
def chatter_table(horizon: int = 5, controllers=N5_CONTROLLERS) -> None:
    """Chatter, last-10 s error and relaxed steps per controller, case and condition."""
    print(f"\nN = {horizon}, 300 steps: chatter (Fu, Fv, Fr) N a step after 5 s | last-10 s "
          "error (m) | relaxed steps\n")
    print("| | condition | Case I chatter | error | relaxed | Case II chatter | error | relaxed |")
    print("|---|---|---|---|---|---|---|---|")
    for cond, change in CONDITIONS:
        for label, controller, form in controllers:
            cells = []
            for case in CASES:
                f = measured(RunConfig(controller=controller, trajectory=case, horizon=horizon,
                                       contraction=form, **change))
                relaxed = str(f.relaxed) if controller == "mdmpc" else "-"
                cells += [_chatter(f.chatter), f"{f.error_m:.4f}", relaxed]
            print(f"| {label} | {cond} | " + " | ".join(cells) + " |", flush=True)


def horizons_table() -> None:
    """The two mDMPC forms (and DMPC) at N = 10, 20, 40: tracking against chatter."""
    for N in LONG_HORIZONS:
        chatter_table(N, (("DMPC", "dmpc", "sampled"), ("mDMPC, paper", "mdmpc", "paper"),
                          ("mDMPC, sampled", "mdmpc", "sampled")))


def goals_table() -> None:
    """The goals, met or not, with the figures."""
    print("\nGoal 1: last-10 s error at N = 10, 20, 40 (m), nominal; DMPC <= 0.0005, "
          "mDMPC and rDMPC <= 0.002\n")
    print("| controller | form | N | Case I | Case II | met |")
    print("|---|---|---|---|---|---|")
    rows = (("DMPC", "dmpc", "sampled", GOAL_DMPC_ERROR),
            ("mDMPC", "mdmpc", "paper", GOAL_MDMPC_ERROR),
            ("mDMPC", "mdmpc", "sampled", GOAL_MDMPC_ERROR),
            ("rDMPC", "rdmpc", "paper", GOAL_MDMPC_ERROR),
            ("rDMPC", "rdmpc", "sampled", GOAL_MDMPC_ERROR))
    for label, controller, form, goal in rows:
        for N in LONG_HORIZONS:
            e = [measured(RunConfig(controller=controller, trajectory=case, horizon=N,
                                    contraction=form)).error_m for case in CASES]
            shown = "-" if controller == "dmpc" else form
            print(f"| {label} | {shown} | {N} | {e[0]:.4f} | {e[1]:.4f} | "
                  f"{'yes' if max(e) <= goal else 'no'} |", flush=True)
    print("\nGoal 2: SQP iterations per subproblem per update, median (worst subsystem's "
          "median), nominal, <= 3\n")
    print("| controller | form | " + " | ".join(f"N = {N}" for N in GOAL_SQP_HORIZONS)
          + " | met |")
    print("|---|---|" + "---|" * len(GOAL_SQP_HORIZONS) + "---|")
    for label, controller, form, _ in rows:
        cells, worst = [], 0.0
        for N in GOAL_SQP_HORIZONS:
            fs = [measured(RunConfig(controller=controller, trajectory=case, horizon=N,
                                     contraction=form)) for case in CASES]
            cells.append(" / ".join(f"{f.sqp_median:g} ({f.sqp_worst_median:g})" for f in fs))
            worst = max(worst, *(f.sqp_median for f in fs))
        shown = "-" if controller == "dmpc" else form
        print(f"| {label} | {shown} | " + " | ".join(cells)
              + f" | {'yes' if worst <= GOAL_SQP else 'no'} |", flush=True)
    print("\nGoal 3: chatter per channel <= 2 x DMPC's + 1 N (N = 5, nominal), Case I / II\n")
    print("| form | Fu | Fv | Fr | met |")
    print("|---|---|---|---|---|")
    for form in ("paper", "sampled"):
        cells, ok = [], True
        for j in range(3):
            parts = []
            for case in CASES:
                dmpc = measured(RunConfig(controller="dmpc", trajectory=case)).chatter[j]
                mine = measured(RunConfig(controller="mdmpc", trajectory=case,
                                          contraction=form)).chatter[j]
                ok &= mine <= 2 * dmpc + 1
                parts.append(f"{mine:.1f} <= {2 * dmpc + 1:.1f}")
            cells.append(" / ".join(parts))
        print(f"| {form} | " + " | ".join(cells) + f" | {'yes' if ok else 'no'} |", flush=True)


def deadline_table(forms=("paper", "sampled"), horizon: int = 5) -> None:
    """rDMPC at t_max = mDMPC's median step on the cost clock, deadline_fraction swept."""
    print(f"\nrDMPC, N = {horizon}, cost clock, t_max = mDMPC's median step on it; 'within' "
          "= share of steps after the first 10 with t_proc <= t_max\n")
    print("| form | deadline at | Case I within | error (m) | stops | Case II within | "
          "error (m) | stops |")
    print("|---|---|---|---|---|---|---|---|")
    for form in forms:
        budgets = {}
        for case in CASES:
            mdmpc = run(RunConfig(controller="mdmpc", trajectory=case, horizon=horizon,
                                  contraction=form))
            budgets[case] = float(np.median(step_times(mdmpc, "cost", horizon)))
        for fraction in DEADLINE_FRACTIONS:
            cells = []
            for case in CASES:
                config = RunConfig(controller="rdmpc", trajectory=case, horizon=horizon,
                                   contraction=form, time_budget=budgets[case], clock="cost")

                def make(cfg, vehicle, reference, law, fraction=fraction):
                    return RDMPC(vehicle, reference, law=law, horizon=cfg.horizon,
                                 contraction=cfg.contraction, t_max=cfg.time_budget,
                                 clock=cfg.clock, deadline_fraction=fraction)

                r = run(config, make_controller=make)
                t_proc = np.array([s.extra["t_proc_ms"] for s in r.stats[10:]])
                within = float(np.mean(t_proc <= budgets[case] * 1e3))
                stops = int(sum(s.extra["deadline_stops"] for s in r.stats))
                cells += [f"{within:.1%}", f"{r.final_error(10.0):.4f}", str(stops)]
            print(f"| {form} | {fraction:g} t_max | " + " | ".join(cells) + " |", flush=True)
        print("| " + form + " | t_max (us) | " + " | ".join(
            f"{budgets[c] * 1e6:.0f}" for c in CASES) + " | | | | |")


def main(argv: list[str] | None = None) -> None:
    """Print the tables named (all by default)."""
    parser = argparse.ArgumentParser(prog="python -m experiments.contraction",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("parts", nargs="*",
                        default=["chatter", "horizons", "goals", "deadline", "steady"],
                        help="chatter, horizons, goals, deadline, steady, wanted")
    parser.add_argument("--steady-horizons", default="10",
                        help="comma-separated N of the steady-error study")
    args = parser.parse_args(argv)
    tables = {"chatter": chatter_table, "horizons": horizons_table, "goals": goals_table,
              "deadline": deadline_table,
              "wanted": lambda: wanted_table(tuple(int(n) for n in
                                                   args.steady_horizons.split(","))),
              "steady": lambda: steady_table(tuple(int(n) for n in
                                                   args.steady_horizons.split(",")))}
    for part in args.parts:
        tables[part]()


if __name__ == "__main__":
    main()

