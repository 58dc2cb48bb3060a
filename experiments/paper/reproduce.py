"""The study end to end: runs, cross-checks, figures, claims and the report, phase by phase."""

from __future__ import annotations

import sys
import time

import numpy as np

from .assess import assess
from .config import StudyConfig
from .fig5 import fig5_table
from .figures import path_figures, thrust_figures
from .figures_time import time_figures
from .progress import Phases
from .report import write_report
from .study import PEER, Study, budget_runs, planned_runs
from .verdicts import Claim


def ipopt_error(steps: int) -> float | None:
    """NMPC at N = 2 on Case I with IPOPT on the identical OCP: its last-window error (m).

    None, with one line on stderr, without CasADi (the bench extra).
    """
    try:
        import casadi as _casadi  # noqa: F401
    except ImportError:
        print("sqpmpc paper: CasADi is not installed, so the IPOPT cross-check of NMPC at "
              "N = 2 is skipped; add it with: python -m pip install -e '.[bench]'",
              file=sys.stderr)
        return None
    from ..bench.loop import closed_loop
    from ..bench.solvers import casadi as casadi_solver

    loop = closed_loop(casadi_solver(2, "ipopt"), "sine", steps, 2)
    t = np.arange(1, steps + 1) * 0.1  # the errors' instants
    window = min(10.0, steps * 0.1 / 3.0)
    return float(np.mean(loop.position_error_m[t >= t[-1] - window]))


def _run_all(study: Study, phases: Phases) -> None:
    """Every closed loop: the independent ones, then Fig. 6's at the budgets they set."""
    plan, base = study.config.plan, study.base
    independent = planned_runs(plan, base)
    placeholder = budget_runs(base, dict.fromkeys(("sine", "eight"), 1.0),
                              study.budget_settings())
    loops = [p for p in independent if p.folder != PEER]
    with phases.phase("closed-loop runs",
                      sum(p.estimate_s for p in loops + placeholder)) as bar:
        study.on_run = lambda p: bar.update(p.estimate_s)
        for planned in loops:
            bar.set_description(f"runs: {planned.folder} {planned.case} {planned.label}")
            study.execute(planned)
        for planned in study.budget_plan():
            bar.set_description(f"runs: {planned.folder} {planned.case} {planned.label}")
            study.execute(planned)
    peers = [p for p in independent if p.folder == PEER]
    with phases.phase("fmincon-like peer", sum(p.estimate_s for p in peers)) as bar:
        study.on_run = lambda p: bar.update(p.estimate_s)
        for planned in peers:
            bar.set_description(f"fmincon-like peer: {planned.case} {planned.label}")
            study.execute(planned)


def reproduce(config: StudyConfig, started: float | None = None) -> list[Claim]:
    """Run the study, draw the figures, write report.md and claims.json; returns the claims.

    ``started``, a ``time.perf_counter()`` reading taken before the imports, makes the
    start-up (imports, loading or compiling the kernels) the report's first phase.
    """
    config.out.mkdir(parents=True, exist_ok=True)
    study = Study(config)
    phases = Phases(config.progress)
    if started is not None:
        phases.seconds["start-up"] = time.perf_counter() - started
    _run_all(study, phases)
    ipopt = None
    if config.plan.ipopt_steps:
        with phases.phase("IPOPT cross-check", 1) as bar:
            ipopt = ipopt_error(config.plan.ipopt_steps)
            bar.update(1)
    table = fig5_table(study, config.plan)
    folder = config.out / "figures"
    jobs = path_figures(study, folder) + thrust_figures(study, folder) + time_figures(
        study, table, folder)
    with phases.phase("figures", len(jobs)) as bar:
        for name, draw in jobs:
            bar.set_description(f"figures: {name}")
            draw()
            bar.update(1)
    with phases.phase("claims and report", 1) as bar:
        claims = assess(study, ipopt)
        write_report(config, claims, study, table, phases)
        bar.update(1)
    return claims
