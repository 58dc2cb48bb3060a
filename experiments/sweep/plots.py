"""Summary plots of a sweep: success, region of attraction, Theorem 3's condition (26).

Success is drawn against plant error, the empirical region of attraction in the
initial-offset plane, and (26) against both. The figures read the rows as the table's
columns (:func:`.table.columns`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..plotting import LABELS, RUN_COLOURS, save_figure  # noqa: E402
from .table import FIGURES, columns, remove_figure  # noqa: E402
from .theorem3 import theorem3_on  # noqa: E402

GRID = 41  #: points per axis of the (26) map


def plot_sweep(rows, design, out: Path, advance: Callable[[int], None] | None = None) -> None:
    """Write the :data:`~.table.FIGURES` as PNGs into ``out``; ``advance(1)`` after each.

    From runs that all raised there is nothing to draw: an earlier sweep's figure of that
    name is removed.
    """
    ok = [columns(r) for r in rows if not r.error]
    draws = (_success_against_plant_error, _region_of_attraction, _theorem3)
    for name, draw in zip(FIGURES, draws, strict=True):
        if ok:
            draw(ok, design, Path(out) / name)
        else:
            remove_figure(out, name)
        if advance is not None:
            advance(1)


def _rate(rows) -> float:
    return float(np.mean([bool(r["converged"]) for r in rows])) if rows else np.nan


def _success_against_plant_error(rows, design, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(6, 4))
    errors = sorted({r["plant_error"] for r in rows})
    for ctrl in design.controllers:
        rates = [
            _rate([r for r in rows if r["controller"] == ctrl and r["plant_error"] == e])
            for e in errors
        ]
        ax.plot(
            100 * np.array(errors), rates, "o-", color=RUN_COLOURS.get(ctrl), label=LABELS.get(ctrl)
        )
    ax.set_xlabel("plant hydrodynamic error (%)")
    ax.set_ylabel("converged runs (fraction)")
    ax.set_ylim(-0.05, 1.05)
    ax.grid(alpha=0.3)
    ax.legend()
    save_figure(fig, path)


def _condition_map(trajectory: str, half: float, steps: int):
    """LHS of (26) on a (dx, dy) grid about x_d(0), the other offsets zero."""
    from models.falcon import TAU_MAX

    x_d0, condition = theorem3_on(trajectory, steps)
    axis = np.linspace(-half, half, GRID)
    lhs = np.array([[condition(x_d0 + np.array([dx, dy, 0, 0, 0, 0])).lhs for dx in axis]
                    for dy in axis])
    return axis, lhs, TAU_MAX


def _region_of_attraction(rows, design, path: Path) -> None:
    # One plant: the most nominal of the design (smallest error and disturbance), so that
    # each marker is one run; the other plants are in success_vs_plant_error.
    error = min(r["plant_error"] for r in rows)
    scale = min(r["disturbance_scale"] for r in rows)
    rows = [r for r in rows if r["plant_error"] == error and r["disturbance_scale"] == scale]
    trajs, ctrls = design.trajectories, design.controllers
    fig, axes = plt.subplots(
        len(trajs),
        len(ctrls),
        figsize=(3.6 * len(ctrls), 3.4 * len(trajs)),
        squeeze=False,
        sharex=True,
        sharey=True,
    )
    half = max(design.position_offset, 1e-3)
    for i, traj in enumerate(trajs):
        axis, lhs, tau_max = _condition_map(traj, half, design.steps)
        for j, ctrl in enumerate(ctrls):
            ax = axes[i][j]
            sel = [r for r in rows if r["trajectory"] == traj and r["controller"] == ctrl]
            good = np.array([[r["offset_x"], r["offset_y"]] for r in sel if r["converged"]])
            bad = np.array([[r["offset_x"], r["offset_y"]] for r in sel if not r["converged"]])
            if good.size:
                ax.scatter(
                    good[:, 0], good[:, 1], s=18, marker="o", color="tab:green", label="converged"
                )
            if bad.size:
                ax.scatter(
                    bad[:, 0], bad[:, 1], s=22, marker="x", color="tab:red", label="not converged"
                )
            if lhs.min() < tau_max:
                ax.contour(axis, axis, lhs, levels=[tau_max], colors="black", linewidths=1)
                ax.contourf(axis, axis, lhs, levels=[lhs.min(), tau_max], colors=["0.85"])
            else:
                ax.text(
                    0.02,
                    0.02,
                    f"(26) holds nowhere here:\nmin LHS {lhs.min():.0f} N > {tau_max:.0f} N",
                    transform=ax.transAxes,
                    fontsize=7,
                    va="bottom",
                )
            ax.set_xlim(-1.05 * half, 1.05 * half)
            ax.set_ylim(-1.05 * half, 1.05 * half)
            ax.set_title(f"{LABELS.get(ctrl, ctrl)}, {traj}", fontsize=9)
            ax.set_xlabel("x offset (m)")
            ax.set_ylabel("y offset (m)")
            ax.set_aspect("equal")
    for ax in axes.flat:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, loc="upper right")
            break
    fig.suptitle(f"Empirical region of attraction (plant error {100 * error:.0f}%, disturbance "
                 f"x{scale:g}) and Theorem 3's condition (26) (grey)")
    save_figure(fig, path)


def _theorem3(rows, design, path: Path) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    for traj in design.trajectories:
        sel = sorted((r for r in rows if r["trajectory"] == traj), key=lambda r: r["chi0_norm"])
        left.plot([r["chi0_norm"] for r in sel], [r["theorem3_lhs"] for r in sel], ".-", label=traj)
    from models.falcon import TAU_MAX

    left.axhline(TAU_MAX, color="black", ls="--", label="tau_max")
    left.set_yscale("log")
    left.set_xlabel("||chi(0)||")
    left.set_ylabel("left-hand side of (26) (N)")
    left.legend(fontsize=8)
    left.grid(alpha=0.3)
    chi = np.array([r["chi0_norm"] for r in rows])
    edges = np.linspace(chi.min(), chi.max() + 1e-9, 6)
    centres = 0.5 * (edges[1:] + edges[:-1])
    for ctrl in design.controllers:
        rates = [
            _rate([r for r in rows if r["controller"] == ctrl and lo <= r["chi0_norm"] < hi])
            for lo, hi in zip(edges[:-1], edges[1:], strict=True)
        ]
        right.plot(centres, rates, "o-", color=RUN_COLOURS.get(ctrl), label=LABELS.get(ctrl))
    right.set_xlabel("||chi(0)||")
    right.set_ylabel("converged runs (fraction)")
    right.set_ylim(-0.05, 1.05)
    right.legend(fontsize=8)
    right.grid(alpha=0.3)
    save_figure(fig, path)
