"""Figs 5 and 6, and Algorithm 3 at a budget that binds: computation per update and per step."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from sqpmpc.simulation import SimulationResult

from ..plotting import COLOURS, save_figure
from .config import CASES, CONCURRENT, PAPER_BUDGET
from .fig5 import Fig5Table
from .figures import FIGURE_FORMATS
from .study import (
    BINDING_ADAPTED,
    BINDING_LONG,
    BINDING_PAPER,
    BUDGET,
    LONG_HORIZON_FACTOR,
    TRACKING,
    Study,
)

#: Fig. 5's panels: (title, y label, log axis, series (controller, UpdateWork field, label,
#: hatch)). Each panel compares one scope on every side. The wall-clock panels are on log
#: axes: a loaded machine's interquartile range spans a decade.
FIG5_PANELS = (
    ("whole step, wall clock", "ms per update (log)", True,
     (("nmpc", "step_wall", "NMPC", None), ("dmpc", "step_wall", "DMPC, in turn", None),
      (CONCURRENT, "step_wall", "DMPC, concurrent", "//"),
      ("mdmpc", "step_wall", "mDMPC", None), ("rdmpc", "step_wall", "rDMPC", None))),
    ("solves only, wall clock", "ms per update (log)", True,
     (("nmpc", "solves_wall", "NMPC's solve", None),
      ("dmpc", "solves_wall", "DMPC, solves summed", None),
      ("dmpc", "slowest_wall", "DMPC, slowest solve (ideal parallel)", ".."))),
    ("cost clock: whole steps, and solves (dotted)", "ms per update (cost clock)", False,
     (("nmpc", "step_cost", "NMPC", None), ("dmpc", "step_cost", "DMPC, in turn", None),
      ("mdmpc", "step_cost", "mDMPC", None), ("nmpc", "solves_cost", "NMPC's solve", ".."),
      ("dmpc", "slowest_cost", "DMPC, slowest solve", ".."))),
    ("flops model (10), a priori", "flops per update (log)", True,
     (("nmpc", "flops", "NMPC", None), ("dmpc", "flops", "DMPC", None),
      ("mdmpc", "flops", "mDMPC", None), ("rdmpc", "flops", "rDMPC", None))),
)


def _bars(ax, table_case: dict, horizons, series, log: bool) -> None:
    """One panel: a bar per series and N at the median, the interquartile range as a whisker."""
    width = 0.8 / len(series)
    x = np.arange(len(horizons))
    tallest, lowest = 0.0, np.inf  # the highest whisker, the lowest bar
    for k, (c, key, label, hatch) in enumerate(series):
        spreads = [getattr(table_case[N][c], key) for N in horizons]
        med = np.array([s.median for s in spreads])
        iqr = np.array([[s.median - s.q1 for s in spreads], [s.q3 - s.median for s in spreads]])
        tallest, lowest = max(tallest, *(s.q3 for s in spreads)), min(lowest, *med)
        colour = COLOURS["dmpc" if c == CONCURRENT else c]
        ax.bar(x + k * width, med, width, yerr=iqr, color=colour, label=label, hatch=hatch,
               alpha=0.55 if hatch else 1.0, edgecolor="black" if hatch else colour,
               linewidth=0.4, error_kw={"lw": 0.7, "capsize": 1.5})
    ax.set_xticks(x + 0.4 - width / 2, [f"N = {N}" for N in horizons])
    if log:
        ax.set_yscale("log")
        ax.set_ylim(lowest / 3, tallest * 60)  # room for the legend above the bars
    else:
        ax.set_ylim(0, 1.5 * tallest)
    ax.legend(fontsize=6.5, loc="upper left", ncol=2)


def fig5_figure(table: Fig5Table, path: Path) -> None:
    """Fig. 5: per update, each scope on its own panel, both cases."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(FIG5_PANELS), figsize=(17, 7.5), layout="constrained")
    for row, case in enumerate(CASES):
        horizons = sorted(table[case])
        for col, (title, ylabel, log, series) in enumerate(FIG5_PANELS):
            ax = axes[row, col]
            _bars(ax, table[case], horizons, series, log)
            ax.set_ylabel(ylabel)
            ax.set_title(f"{CASES[case]}: {title}", fontsize=10)
    fig.suptitle("Fig. 5: computation per update (median over updates 2..K, whiskers: "
                 "interquartile range)")
    save_figure(fig, path, FIGURE_FORMATS)


def _t_proc(r: SimulationResult) -> np.ndarray:
    return np.array([s.extra["t_proc_ms"] for s in r.stats])


def _budget_panel(ax, cap, r: SimulationResult, budget: float, title: str) -> None:
    """t_proc against t_max (log axis) above, i_SQP,max and N below."""
    import matplotlib.ticker as ticker

    t_proc = _t_proc(r)
    within = np.mean(t_proc[10:] <= budget * 1e3) * 100
    ax.plot(r.t[:-1], t_proc, color=COLOURS["rdmpc"], lw=0.8,
            label=f"t_proc ({within:.1f}% within t_max after step 10)")
    ax.axhline(budget * 1e3, color="black", ls="--", label="t_max")
    ax.set_yscale("log")
    ax.yaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
    ax.yaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(ticker.NullFormatter())
    ax.set_ylim(top=max(budget * 1e3, t_proc.max()) * 8)  # the legend sits above
    ax.set_ylabel("time per step (ms)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper right", ncol=2)
    cap.plot(r.t[:-1], [s.extra["i_sqp_max"] for s in r.stats], color="grey", lw=0.9,
             label="i_SQP,max")
    cap.set_ylabel("i_SQP,max")
    horizon = cap.twinx()
    horizon.plot(r.t[:-1], [s.extra["horizon"] for s in r.stats], color="tab:orange", lw=0.9,
                 ls="--", label="N")
    horizon.set_ylabel("N")
    horizon.set_ylim(0, r.meta.get("horizon", 5) + 1)
    lines = cap.get_legend_handles_labels()
    more = horizon.get_legend_handles_labels()
    cap.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="best", ncol=2)


def budget_figure(study: Study, labels: dict[str, str], title: str, path: Path) -> None:
    """rDMPC's processing time per step, one column per run label, one row pair per case."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, len(labels), figsize=(5.5 * len(labels), 9), sharex=True,
                             layout="constrained", squeeze=False,
                             gridspec_kw={"height_ratios": (2, 1, 2, 1)})
    for row, case in enumerate(CASES):
        for col, (label, kind) in enumerate(labels.items()):
            if label == "rdmpc":
                r, budget = study.runs[(TRACKING, case, "rdmpc")], PAPER_BUDGET
            else:
                r, budget = study.runs[(BUDGET, case, label)], study.budgets[case]
            _budget_panel(axes[2 * row, col], axes[2 * row + 1, col], r, budget,
                          f"{CASES[case]}, {kind}: t_max = {budget * 1e3:.3g} ms")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)")
    fig.suptitle(title)
    save_figure(fig, path, FIGURE_FORMATS)


def time_figures(study: Study, table: Fig5Table,
                 folder: Path) -> list[tuple[str, Callable[[], None]]]:
    """Figs 5 and 6, and Algorithm 3 binding, to draw one by one."""
    s = study.config
    paper, binding = s.paper_algorithm3, s.binding_algorithm3
    long_horizon = LONG_HORIZON_FACTOR * study.base.horizon
    return [
        ("fig05", lambda: fig5_figure(table, folder / "fig05_computation")),
        ("fig06", lambda: budget_figure(
            study, {"rdmpc": "the paper's t_max",
                    BINDING_PAPER: f"t_max binds, i_SQP,max from {paper.i_sqp_max} by "
                                   f"{paper.delta_i1}"},
            "Fig. 6: rDMPC processing time per step, the paper's Algorithm 3 settings",
            folder / "fig06_rdmpc_time")),
        ("fig06b", lambda: budget_figure(
            study, {BINDING_ADAPTED: f"t_max binds, i_SQP,max from {binding.i_sqp_max} by "
                                     f"{binding.delta_i1}, N adapted",
                    BINDING_LONG: f"the same at N = {long_horizon}: N falls"},
            "Algorithm 3 at a budget that binds: t_proc against t_max, i_SQP,max and N",
            folder / "fig06b_algorithm3_binding")),
    ]
