"""Result files of a closed-loop run: trajectory.csv, summary.json and plots, written atomically.

Each file is written to a temporary name in the same folder and renamed into place
(:func:`experiments.files.atomic_write`), so an interrupted run never leaves a file that
looks complete. The columns take their names from the vehicle
(:class:`sqpmpc.vehicle.Channels`).
"""

from __future__ import annotations

import io
import json
import math
from collections import Counter
from pathlib import Path

import numpy as np

from sqpmpc import __version__
from sqpmpc.controllers.base import PRECLIP_TOL
from sqpmpc.controllers.status import RELAXED, Fallback
from sqpmpc.simulation import SimulationResult
from sqpmpc.sqp import SQPStatus
from sqpmpc.vehicle import Channels

from .files import atomic_write

#: A run converged if its mean position error over the last FINAL_WINDOW is below this (m).
CONVERGED_TOL = 0.05
#: A run diverged if that error exceeds this (m), or if the state became non-finite.
DIVERGED_TOL = 0.5
#: Window at the end of the run for the two criteria (s).
FINAL_WINDOW = 10.0
#: Chatter is measured after this time (s), once the start-up transient is over.
CHATTER_FROM = 5.0
#: The columns of trajectory.csv after the vehicle's signals.
STEP_COLUMNS = ("solve_wall_ms", "sqp_iter", "qp_iter", "status", "preclip_excess")


def is_timing(name: str) -> bool:
    """Whether a column or summary key measures the machine: its name holds ``wall_``.

    These are the only values that differ between two runs with the same inputs (on a
    cost clock; a wall-clock rDMPC run also moves its decisions and says so).
    """
    return "wall_" in name


def converged(result: SimulationResult, window: float = FINAL_WINDOW) -> bool:
    """Whether the run converged: whole, finite, and below CONVERGED_TOL at the end.

    The error is the mean position error over the last ``window`` seconds.
    """
    final = result.final_error(window)
    return bool(math.isfinite(final) and final < CONVERGED_TOL and not result.interrupted)


def trajectory_columns(channels: Channels) -> list[str]:
    """The header of trajectory.csv: time, states, pose references, forces, thrusts, step."""
    return ["t", *channels.states, *(f"{channels.states[i]}_d" for i in channels.pose),
            *channels.forces, *channels.thrusters, *STEP_COLUMNS]


def trajectory_csv(result: SimulationResult) -> str:
    """The rows of trajectory.csv: k = 0..K.

    Row K holds the final state, for which no command was computed: its command,
    timing, status and pre-clip columns are empty.
    """
    channels = result.channels
    pose = list(channels.pose)
    n_empty = len(channels.forces) + len(channels.thrusters) + len(STEP_COLUMNS)
    out = io.StringIO()
    out.write(",".join(trajectory_columns(channels)) + "\n")
    for k in range(result.t.size):
        row = [result.t[k], *result.x[k], *result.x_d[k, pose]]
        cells = [repr(float(v)) for v in row]
        if k < result.steps:
            cmd = [*result.tau[k], *result.thrusts[k]]
            cells += [repr(float(v)) for v in cmd]
            cells += [repr(float(result.solve_ms[k])), str(int(result.sqp_iter[k])),
                      str(int(result.qp_iter[k])), str(result.status[k]),
                      repr(float(result.stats[k].preclip_excess))]
        else:  # the final state: no command was computed for it
            cells += [""] * n_empty
        out.write(",".join(cells) + "\n")
    return out.getvalue()


def subproblems_csv(result: SimulationResult) -> str | None:
    """Per-step, per-subproblem statistics and controller extras (rDMPC's i_SQP,max, N)."""
    names = [s.name for s in result.stats[0].subproblems] if result.stats else []
    extras = sorted({key for s in result.stats for key in s.extra})
    if not names and not extras:
        return None
    header = ["k"]
    for n in names:
        header += [f"{n}_solve_wall_ms", f"{n}_sqp_iter", f"{n}_qp_iter", f"{n}_sqp_status",
                   f"{n}_relaxed"]
    header += extras + ["flops_measured", "flops_a_priori"]
    out = io.StringIO()
    out.write(",".join(header) + "\n")
    for k, s in enumerate(result.stats):
        cells = [str(k)]
        subs = {sub.name: sub for sub in s.subproblems}
        for n in names:
            sub = subs.get(n)
            cells += ([repr(sub.solve_ms), str(sub.sqp_iter), str(sub.qp_iter),
                       sub.sqp_status.value, str(int(sub.relaxed))] if sub else [""] * 5)
        cells += [repr(float(s.extra[e])) if e in s.extra else "" for e in extras]
        cells += [repr(float(s.flops_measured)), repr(float(s.flops_a_priori))]
        out.write(",".join(cells) + "\n")
    return out.getvalue()


#: The plots of a run's folder (experiments/plotting.py draws them).
PLOTS = ("path.png", "thrusts.png")


def write_result(result: SimulationResult, out_dir: Path, plots: bool = True) -> dict:
    """Write trajectory.csv, subproblems.csv, summary.json and PNG plots; returns the summary.

    Without ``plots`` an earlier run's plots in ``out_dir`` are removed, so that no plot
    there shows other data than the files.
    """
    out_dir = Path(out_dir)
    atomic_write(out_dir / "trajectory.csv", trajectory_csv(result))
    subs = subproblems_csv(result)
    if subs is not None:
        atomic_write(out_dir / "subproblems.csv", subs)
    summary = summarize(result)
    if plots:
        from .plotting import save_run_plots

        save_run_plots(result, out_dir)
    else:  # an earlier run's plots in this folder would no longer show its files
        for name in PLOTS:
            (out_dir / name).unlink(missing_ok=True)
    # summary.json last: its presence marks a finished run.
    atomic_write(out_dir / "summary.json", json.dumps(_jsonable(summary), indent=2) + "\n")
    return summary


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if np.isfinite(v) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def subproblem_iterations(result: SimulationResult) -> tuple[dict[str, list[int]], int]:
    """Each subproblem's SQP iterations per update, and the solves stopped at i_SQP,max.

    The first update is left out: it holds the distributed controllers' centralized step 1.
    """
    by_name: dict[str, list[int]] = {}
    capped = 0
    for stats in result.stats[1:]:
        for sub in stats.subproblems:
            by_name.setdefault(sub.name, []).append(sub.sqp_iter)
            capped += sub.sqp_status is SQPStatus.MAX_ITERATIONS
    return by_name, capped


def summarize(result: SimulationResult) -> dict:
    """The fields of summary.json."""
    err = result.position_error()
    finite = bool(np.all(np.isfinite(result.x)))
    dt = float(result.meta.get("dt", result.t[1] - result.t[0] if result.t.size > 1 else 0.0))
    duration = result.steps * dt
    window = min(FINAL_WINDOW, duration)
    last = result.final_error(window)
    ms = result.solve_ms if result.solve_ms.size else np.zeros(1)
    counts = Counter(result.status)
    fallbacks = {s.reason.value: n for s, n in counts.items() if s.reason is not None}
    preclip = result.preclip_excess
    summary = {
        **result.meta,
        "steps": int(result.steps),
        "dt": dt,
        "position_rmse": float(np.sqrt(np.mean(err**2))) if finite else math.inf,
        "final_position_error": float(err[-1]) if finite else math.inf,
        # the last FINAL_WINDOW s, or the whole run if it is shorter, which it says
        "final_window_s": window,
        "run_shorter_than_window": bool(duration < FINAL_WINDOW),
        "mean_position_error_final_window": last,
        "mean_position_error_last_10s": None if duration < FINAL_WINDOW else last,
        "max_abs_thrust": float(np.max(np.abs(result.thrusts))) if result.steps else 0.0,
        "max_abs_force": ([float(v) for v in np.max(np.abs(result.tau), axis=0)]
                          if result.steps else []),
        "chatter_per_step": [float(v) for v in result.chatter(CHATTER_FROM)],
        "clipped_steps": int(np.sum(preclip > PRECLIP_TOL)),
        "max_preclip_excess": float(np.max(preclip, initial=0.0)),
        "solve_wall_ms": {"mean": float(np.mean(ms)), "median": float(np.median(ms)),
                     "p95": float(np.percentile(ms, 95)), "max": float(np.max(ms))},
        "sqp_iter_total": int(np.sum(result.sqp_iter)),
        "qp_iter_total": int(np.sum(result.qp_iter)),
        "flops_measured_mean": float(np.mean([s.flops_measured for s in result.stats] or [0.0])),
        "flops_a_priori_mean": float(np.mean([s.flops_a_priori for s in result.stats] or [0.0])),
        "converged": converged(result),
        "diverged": bool((not finite) or last > DIVERGED_TOL),
        "status_counts": {str(s): n for s, n in counts.items()},
        "fallbacks": fallbacks,
        "unsolved_subproblems": unsolved_subproblems(result),
        "relaxed_steps": int(counts.get(RELAXED, 0)),
        "interrupted": result.interrupted,
        "stop_reason": result.stop_reason,
        "version": __version__,
    }
    subproblems = _subproblem_summary(result)
    if subproblems:
        summary["subproblems"] = subproblems
    for key in sorted({k for s in result.stats for k in s.extra}):
        values = np.array([s.extra.get(key, np.nan) for s in result.stats])
        summary[f"{key}_mean"] = float(np.nanmean(values))
        summary[f"{key}_median"] = float(np.nanmedian(values))
        summary[f"{key}_max"] = float(np.nanmax(values))
        summary[f"{key}_min"] = float(np.nanmin(values))
    return summary


def unsolved_subproblems(result: SimulationResult) -> dict[str, int]:
    """Subproblems that a step left unsolved (no SQP solve ran), counted by reason."""
    counts = Counter(sub.sqp_status.value for s in result.stats for sub in s.subproblems
                     if isinstance(sub.sqp_status, Fallback))
    return dict(sorted(counts.items()))


def _subproblem_summary(result: SimulationResult) -> dict:
    by_name: dict[str, list] = {}
    for s in result.stats:
        for sub in s.subproblems:
            by_name.setdefault(sub.name, []).append(sub)
    return {
        name: {"solve_wall_ms_mean": float(np.mean([s.solve_ms for s in subs])),
               "solve_wall_ms_median": float(np.median([s.solve_ms for s in subs])),
               "sqp_iter_mean": float(np.mean([s.sqp_iter for s in subs])),
               "qp_iter_mean": float(np.mean([s.qp_iter for s in subs])),
               "flops_measured_mean": float(np.mean([s.flops_measured for s in subs])),
               "relaxed": int(sum(s.relaxed for s in subs))}
        for name, subs in by_name.items()
    }


def summary_line(summary: dict, out) -> str:
    """The console's account of a run: its errors, its solve time, and what fell back."""
    window = summary["final_window_s"]
    if summary["run_shorter_than_window"]:
        final = f"mean error over the whole {window:g} s run (under the {FINAL_WINDOW:g} s window)"
    else:
        final = f"mean error over the last {window:g} s"
    line = (f"{summary['controller']} on {summary['trajectory']}: position RMSE "
            f"{summary['position_rmse']:.4f} m, {final} "
            f"{summary['mean_position_error_final_window']:.4f} m, median solve "
            f"{summary['solve_wall_ms']['median']:.3f} ms")
    fallbacks = summary["fallbacks"]
    if fallbacks:
        reasons = ", ".join(f"{n} {reason}" for reason, n in sorted(fallbacks.items()))
        line += (f"; {sum(fallbacks.values())} of {summary['steps']} steps fell back to the "
                 f"safe command ({reasons})")
    else:
        line += "; no step fell back"
    unsolved = summary.get("unsolved_subproblems") or {}
    if unsolved:
        reasons = ", ".join(f"{n} {reason}" for reason, n in sorted(unsolved.items()))
        line += f"; {sum(unsolved.values())} subproblems never solved ({reasons})"
    return f"{line} -> {out}"
