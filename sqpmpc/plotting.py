"""Plots of closed-loop runs, in the paper's colours."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .results import atomic_write  # noqa: E402

#: Colours of Figs 1-12: BSC blue, NMPC green, DMPC magenta, mDMPC red, rDMPC cyan, REF black.
COLOURS = {"bsc": "blue", "nmpc": "green", "dmpc": "magenta", "mdmpc": "red",
           "rdmpc": "cyan", "ref": "black"}
LABELS = {"bsc": "BSC", "nmpc": "NMPC", "dmpc": "DMPC", "mdmpc": "mDMPC", "rdmpc": "rDMPC",
          "ref": "REF"}


def save_figure(fig, path_without_suffix: Path, formats=("png",)) -> None:
    """Save ``fig`` atomically in each format, then close it."""
    for fmt in formats:
        buf = io.BytesIO()
        fig.savefig(buf, format=fmt, dpi=120, bbox_inches="tight")
        atomic_write(Path(f"{path_without_suffix}.{fmt}"), buf.getvalue())
    plt.close(fig)


def save_run_plots(result, out_dir: Path) -> None:
    """path.png (path against the reference) and thrusts.png (four thrusts with limits)."""
    name = str(result.meta.get("controller", "run"))
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(result.x_d[:, 0], result.x_d[:, 1], color="black", lw=1.2, label="REF")
    ax.plot(result.x[:, 0], result.x[:, 1], color=COLOURS.get(name, "tab:orange"), lw=1.2,
            label=LABELS.get(name, name))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.axis("equal")
    ax.legend()
    save_figure(fig, Path(out_dir) / "path")
    fig, axes = plt.subplots(result.thrusts.shape[1] or 1, 1, figsize=(6, 6), sharex=True)
    limit = result.meta.get("thrust_limit", 500.0)
    for i, ax in enumerate(axes):
        ax.plot(result.t[:-1], result.thrusts[:, i], color=COLOURS.get(name, "tab:orange"), lw=1)
        ax.axhline(limit, color="grey", ls="--", lw=0.8)
        ax.axhline(-limit, color="grey", ls="--", lw=0.8)
        ax.set_ylabel(f"T{i + 1} (N)")
    axes[-1].set_xlabel("t (s)")
    save_figure(fig, Path(out_dir) / "thrusts")
