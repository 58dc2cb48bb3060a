"""The study's runs: the plan of every closed loop, and running them with their files.

Each run writes ``<out>/<folder>/<case>/<label>/{trajectory.csv,summary.json}``. Runs are
kept by ``(folder, case, label)``. Two runs depend on others: rDMPC's binding budgets
are mDMPC's median step on rDMPC's clock (Fig. 6), so they run last.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from sqpmpc.simulation import SimulationResult

from ..results import write_result
from ..runs import RunConfig, build_controller, run
from .config import ALL, CASES, CONCURRENT, MPC, Algorithm3, Plan, StudyConfig
from .measures import step_times

TRACKING = "fig01-02_tracking"
LOST = "fig03-04_lost_stability"
FIG5 = "fig05_computation"
BUDGET = "fig06_rdmpc_time"
ROBUST = "fig09-10_robustness"
MISMATCH = "fig11-12_mismatched"
WEIGHTS = "bad_weights"
ATTRACTION = "theorem3_attraction"
PEER = "fmincon_like"
#: Labels of the binding-budget runs of Fig. 6: the paper's Algorithm 3 settings, settings
#: under which the cap binds, and those settings at twice the paper's N, where even one SQP
#: iteration a subproblem overruns the budget, so that N itself must fall.
BINDING_PAPER = "rdmpc_binding"
BINDING_ADAPTED = "rdmpc_binding_adapted"
BINDING_LONG = "rdmpc_binding_long_horizon"
#: The horizon of the ``BINDING_LONG`` run, as a multiple of the study's N.
LONG_HORIZON_FACTOR = 2

#: Seconds per closed-loop step by controller, for the progress bar's estimate only.
_STEP_S = {"bsc": 1e-3, "nmpc": 2.5e-3, "dmpc": 3e-3, "mdmpc": 3.5e-3, "rdmpc": 3.5e-3}


@dataclass(frozen=True)
class PlannedRun:
    """One closed loop of the study and where its files go."""

    folder: str
    case: str  #: the case's folder (``sine``, ``sine_N2``, ``sine_R1e4``, ...)
    label: str
    config: RunConfig

    @property
    def key(self) -> tuple[str, str, str]:
        """How the study keeps it."""
        return (self.folder, self.case, self.label)

    @property
    def estimate_s(self) -> float:
        """A rough run time (s) for the progress bar: steps, controller and N."""
        c = self.config
        if self.folder == PEER:  # finite differences: NMPC's grows as N^2, DMPC's as N
            per_step = 2.5e-3 * c.horizon**2 if c.controller == "nmpc" else 12e-3 * c.horizon
        else:
            per_step = _STEP_S[c.controller] * (1.0 + c.horizon / 10.0)
        return c.steps * per_step


def _tracking_runs(plan: Plan, base: RunConfig) -> list[PlannedRun]:
    """Figs 1-2, 3-4, 5 and 9-10."""
    runs = [PlannedRun(TRACKING, case, c, replace(base, controller=c, trajectory=case))
            for case in CASES for c in ALL]
    runs += [PlannedRun(LOST, f"{case}_N{N}", c,
                        replace(base, controller=c, trajectory=case, horizon=N))
             for case, N in plan.lost for c in MPC]
    runs += [PlannedRun(FIG5, f"{case}_N{N}", c,
                        replace(base, controller=c, trajectory=case, horizon=N))
             for case in CASES for N in plan.horizons if N != 5 for c in MPC]
    # Fig. 5's concurrent DMPC (Algorithm 1's subproblems at the same time), every N.
    runs += [PlannedRun(FIG5, f"{case}_N{N}", CONCURRENT,
                        replace(base, controller="dmpc", trajectory=case, horizon=N,
                                parallel=True))
             for case in CASES for N in plan.horizons]
    runs += [PlannedRun(ROBUST, case, c, replace(base, controller=c, trajectory=case,
                                                 plant_error=0.2, disturbance="paper"))
             for case in CASES for c in ALL]
    return runs


def _scenario_runs(plan: Plan, base: RunConfig) -> list[PlannedRun]:
    """Figs 11-12 with K-step-late neighbours, and the bad weights of Section 5.2."""
    runs = [PlannedRun(MISMATCH, f"{case}_K{K}", "dmpc",
                       replace(base, controller="dmpc", trajectory=case, latency=K))
            for case, K in plan.neighbour_delays]
    runs += [PlannedRun(WEIGHTS, f"{case}_R{scale:g}", c,
                        replace(base, controller=c, trajectory=case, input_weight_scale=scale))
             for case in plan.weight_cases for scale in plan.weight_scales
             for c in plan.weight_controllers]
    return runs


def attraction_runs(plan: Plan, base: RunConfig) -> list[PlannedRun]:
    """mDMPC from seeded offsets about x_d(0): the empirical region of attraction."""
    from ..sweep import SweepDesign
    from ..sweep.theorem3 import theorem3_on

    # the offsets of docs/sweep-2026-12-14.md: x, y within +-2 m, psi within +-0.8 rad,
    # u, v (m/s) and r (rad/s) within +-0.3
    offsets = SweepDesign(seeds=plan.attraction_seeds, position_offset=2.0, heading_offset=0.8,
                          velocity_offset=0.3, seed=0).offsets()
    runs = []
    for case in plan.attraction_cases:
        x_d0, _ = theorem3_on(case, plan.steps)
        for k, offset in enumerate(offsets):
            x0 = tuple(float(v) for v in x_d0 + offset)
            runs.append(PlannedRun(ATTRACTION, case, f"mdmpc_seed{k}",
                                   replace(base, controller="mdmpc", trajectory=case,
                                           initial_state=x0)))
    return runs


def peer_runs(plan: Plan, base: RunConfig) -> list[PlannedRun]:
    """NMPC and DMPC with every NLP solved by the fmincon-like peer (Case I)."""
    return [PlannedRun(PEER, f"sine_N{N}", c, replace(base, controller=c, trajectory="sine",
                                                      horizon=N, steps=plan.peer_steps))
            for N in plan.peer_horizons for c in ("nmpc", "dmpc")]


def planned_runs(plan: Plan, base: RunConfig) -> list[PlannedRun]:
    """Every run that depends on no other, in the order they run."""
    return (_tracking_runs(plan, base) + _scenario_runs(plan, base)
            + attraction_runs(plan, base) + peer_runs(plan, base))


def budget_runs(base: RunConfig, budgets: dict[str, float],
                settings: dict[str, tuple[Algorithm3, int]]) -> list[PlannedRun]:
    """Fig. 6's rDMPC at each case's binding budget, under each named (Algorithm 3, N)."""
    return [PlannedRun(BUDGET, case, label,
                       replace(base, controller="rdmpc", trajectory=case, time_budget=budget,
                               horizon=horizon, i_sqp_max=s.i_sqp_max, delta_i1=s.delta_i1,
                               delta_i2=s.delta_i2, adapt_horizon=s.adapt_horizon))
            for case, budget in budgets.items() for label, (s, horizon) in settings.items()]


@dataclass
class Study:
    """The runs by key, each written under its folder as it finishes."""

    config: StudyConfig
    on_run: Callable[[PlannedRun], None] = lambda planned: None  #: after each run
    runs: dict[tuple[str, str, str], SimulationResult] = field(default_factory=dict)
    #: the fmincon-like peer's solves per run key, by solver name
    peer_logs: dict[tuple[str, str, str], dict] = field(default_factory=dict)
    budgets: dict[str, float] = field(default_factory=dict)  #: Fig. 6's binding t_max (s)

    @property
    def base(self) -> RunConfig:
        """Every run's settings before its own: the plan's steps, contraction and clock."""
        c = self.config
        return RunConfig(steps=c.plan.steps, contraction=c.contraction, clock=c.clock)

    def execute(self, planned: PlannedRun) -> SimulationResult:
        """Run one planned closed loop and write its files."""
        if planned.folder == PEER:
            from ..fmincon_like import one_blas_thread, with_peer

            def make(config, vehicle, reference, law, key=planned.key):
                controller = build_controller(config, vehicle, reference, law)
                self.peer_logs[key] = with_peer(controller, config.horizon)
                return controller
            with one_blas_thread():
                result = run(planned.config, make_controller=make)
        else:
            result = run(planned.config)
        write_result(result, self.config.out / planned.folder / planned.case / planned.label,
                     plots=False)
        self.runs[planned.key] = result
        self.on_run(planned)
        return result

    def binding_budgets(self) -> dict[str, float]:
        """Each case's median mDMPC step (Figs 1-2) on rDMPC's clock (s): a budget that binds."""
        return {case: float(np.median(step_times(self.runs[(TRACKING, case, "mdmpc")],
                                                 self.config.clock, self.base.horizon)))
                for case in CASES}

    def budget_settings(self) -> dict[str, tuple[Algorithm3, int]]:
        """Fig. 6's binding runs by label: their Algorithm 3 settings and N."""
        N = self.base.horizon
        return {BINDING_PAPER: (self.config.paper_algorithm3, N),
                BINDING_ADAPTED: (self.config.binding_algorithm3, N),
                BINDING_LONG: (self.config.binding_algorithm3, LONG_HORIZON_FACTOR * N)}

    def budget_plan(self) -> list[PlannedRun]:
        """Fig. 6's runs, once the budgets are known."""
        self.budgets = self.binding_budgets()
        return budget_runs(self.base, self.budgets, self.budget_settings())

    def result(self, folder: str, case: str, label: str) -> SimulationResult:
        """A run by key; Fig. 5's N = 5 is the Figs 1-2 run."""
        if folder == FIG5 and case.endswith("_N5") and label != CONCURRENT:
            return self.runs[(TRACKING, case[:-3], label)]
        return self.runs[(folder, case, label)]
