"""Plots of closed-loop runs (path.png, thrusts.png) in colours colour-blind eyes tell apart."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .files import atomic_write  # noqa: E402

#: Colours of Figs 1-12: BSC blue, NMPC green, DMPC magenta, mDMPC red, rDMPC cyan, REF black.
COLOURS = {"bsc": "blue", "nmpc": "green", "dmpc": "magenta", "mdmpc": "red",
           "rdmpc": "cyan", "ref": "black"}
LABELS = {"bsc": "BSC", "nmpc": "NMPC", "dmpc": "DMPC", "mdmpc": "mDMPC", "rdmpc": "rDMPC",
          "ref": "REF"}
#: Okabe and Ito's palette, distinct under every common colour-vision deficiency.
OKABE_ITO = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#F0E442",
             "#000000")
#: The run plots' and sweep plots' colours: the paper's hues where Okabe-Ito has them.
RUN_COLOURS = {"bsc": OKABE_ITO[0], "nmpc": OKABE_ITO[2], "dmpc": OKABE_ITO[3],
               "mdmpc": OKABE_ITO[1], "rdmpc": OKABE_ITO[4], "ref": "black"}


#: The raster formats' resolution (dots per inch); the layout is computed at it.
DPI = 120


def save_figure(fig, path_without_suffix: Path, formats=("png",)) -> None:
    """Save ``fig`` atomically in each format, cropped to its tight bounding box, then close it.

    The layout engine and the bounding box run once, on one draw at ``DPI``, and every
    format renders that one layout: one draw per format, where savefig's ``"tight"`` lays
    out and draws twice per format.
    """
    fig.set_dpi(DPI)
    fig.draw_without_rendering()
    box = fig.get_tightbbox().padded(matplotlib.rcParams["savefig.pad_inches"])
    # No engine from here on: the layout just computed stays. The rc settings hold through
    # the saves, since each savefig sets the engine again from them when it ends.
    with matplotlib.rc_context({"figure.autolayout": False,
                                "figure.constrained_layout.use": False}):
        fig.set_layout_engine(None)
        for fmt in formats:
            buf = io.BytesIO()
            fig.savefig(buf, format=fmt, dpi=DPI, bbox_inches=box)
            atomic_write(Path(f"{path_without_suffix}.{fmt}"), buf.getvalue())
    plt.close(fig)


def save_run_plots(result, out_dir: Path) -> None:
    """path.png (path against the reference) and thrusts.png (each thrust, with its limit)."""
    _path_plot(result, Path(out_dir) / "path")
    _thrust_plot(result, Path(out_dir) / "thrusts")


def _title(result) -> str:
    name = str(result.meta.get("controller", "run"))
    trajectory = result.meta.get("trajectory")
    return LABELS.get(name, name) + (f" on {trajectory}" if trajectory else "")


def _path_plot(result, path: Path) -> None:
    name = str(result.meta.get("controller", "run"))
    channels = result.channels
    colour, label = RUN_COLOURS.get(name, OKABE_ITO[0]), LABELS.get(name, name)
    fig, ax = plt.subplots(figsize=(6, 4.5))
    if len(channels.position) >= 2:  # the path in the plane of its first two coordinates
        east, north = channels.position[:2]
        ax.plot(result.x_d[:, east], result.x_d[:, north], color="black", lw=1.2, ls="--",
                label="reference")
        ax.plot(result.x[:, east], result.x[:, north], color=colour, lw=1.5, label=label)
        ax.set_xlabel(f"{channels.states[east]} (m)")
        ax.set_ylabel(f"{channels.states[north]} (m)")
        ax.axis("equal")
    else:  # one coordinate: against time
        along = channels.position[0]
        ax.plot(result.t, result.x_d[:, along], color="black", lw=1.2, ls="--",
                label="reference")
        ax.plot(result.t, result.x[:, along], color=colour, lw=1.5, label=label)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{channels.states[along]} (m)")
    ax.set_title(f"{_title(result)}: path")
    ax.legend()
    save_figure(fig, path)


def _thrust_plot(result, path: Path) -> None:
    thrusters = result.channels.thrusters
    fig, axes = plt.subplots(len(thrusters), 1, figsize=(7, 1.6 + 1.5 * len(thrusters)),
                             sharex=True, squeeze=False)
    limit = result.meta.get("thrust_limit")  # (N), when the run recorded it
    for i, ax in enumerate(axes[:, 0]):
        colour = OKABE_ITO[i % (len(OKABE_ITO) - 1)]  # black is the limits'
        ax.plot(result.t[:-1], result.thrusts[:, i], color=colour, lw=1.2, label=thrusters[i])
        if limit is not None:
            ax.axhline(limit, color="black", ls="--", lw=0.8, label=f"limit ±{limit:g} N")
            ax.axhline(-limit, color="black", ls="--", lw=0.8)
        ax.set_ylabel(f"{thrusters[i]} (N)")
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    axes[0, 0].set_title(f"{_title(result)}: commanded thrusts")
    axes[-1, 0].set_xlabel("t (s)")
    save_figure(fig, path)
