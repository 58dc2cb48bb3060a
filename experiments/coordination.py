"""The coordination study: each scheme's tracking, its gap to the centralized optimum, its cost.

``python -m experiments.coordination`` runs DMPC closed loops (:class:`~experiments.runs.
RunConfig`, 300 steps, ``--diagnose-gap``) over the points of :data:`GRID` and prints the
table of docs/distributed.md, "Coordination": per case, N, scheme, passes and loss, the
last-10 s mean position error (m), the relative cost gap to the centralized optimum and
|F(0) - F*(0)| (N) per step (median and maximum), the SQP iterations per subproblem solve,
the steps that fell back to the safe command, the communication rounds per step, and the
ideal-parallel time per update (ms, the only timing column). NMPC at the same N is the
reference of the tracking goal.

Without options it runs the whole grid of issue 30 (:func:`grid`: both cases, N = 5, 10, 20,
40, 1, 2, 3, 5 passes, each scheme, 0, 5 and 20% loss), the points of the issue's goals first
(:func:`priority`). ``--out FILE`` appends each row to a JSON-lines file as it finishes and
skips the points already in it, so an interrupted study resumes where it stopped; every
column but ``ideal_parallel_wall_ms`` repeats bit for bit. ``--quick`` runs two short loops
(Case I, N = 5, 20 steps), what ``tests/experiments/test_coordination_study.py`` checks.
``--table FILE`` prints the table of such a file, and ``--figure PNG`` with it draws the
median gap against N per scheme.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from sqpmpc.errors import SQPMPCError, unknown_name

from .arguments import comma_list
from .results import summarize
from .runs import RunConfig, build_controller, run

CASES = ("sine", "eight")
#: (label, coordination, damping): the schemes of the study
SCHEMES = (("jacobi", "jacobi", 1.0), ("gauss-seidel", "gauss-seidel", 1.0),
           ("sensitivity w=0.5", "sensitivity", 0.5),
           ("sensitivity-GS w=0.5", "sensitivity-gauss-seidel", 0.5))
#: Schemes outside the grid, for experiments on one setting (``--schemes``): the sensitivity
#: scheme in sequence without damping, and with the subproblems weighting their states as
#: the centralized problem does (:data:`CENTRALIZED_WEIGHTS`), damped and not
VARIANTS = (("sensitivity-GS w=1", "sensitivity-gauss-seidel", 1.0),
            ("sensitivity-GS w=0.5 J-weights", "sensitivity-gauss-seidel", 0.5),
            ("sensitivity-GS w=1 J-weights", "sensitivity-gauss-seidel", 1.0))
#: The variants whose subproblems take J's weights Q', P' on their states
#: (``Coordination(centralized_weights=True)``, docs/coordination.md)
CENTRALIZED_WEIGHTS = ("sensitivity-GS w=0.5 J-weights", "sensitivity-GS w=1 J-weights")
HORIZONS = (5, 10, 20, 40)
PASSES = (1, 2, 3, 5)
LOSSES = (0.0, 0.05, 0.2)
STEPS = 300


@dataclass(frozen=True)
class Point:
    """One closed loop of the study."""

    case: str
    horizon: int
    scheme: str  #: a label of :data:`SCHEMES` or :data:`VARIANTS`, or "nmpc"
    passes: int = 1
    loss: float = 0.0
    steps: int = STEPS
    latency: int = 0  #: the network's latency and jitter (sampling periods)
    jitter: int = 0
    loss_seed: int = 0  #: of the network's draws

    def config(self) -> RunConfig:
        """The run of this point."""
        if self.scheme == "nmpc":
            return RunConfig(controller="nmpc", trajectory=self.case, horizon=self.horizon,
                             steps=self.steps)
        known = {label: (c, w) for label, c, w in SCHEMES + VARIANTS}
        if self.scheme not in known:
            raise unknown_name("scheme", self.scheme, ["nmpc", *known])
        coordination, damping = known[self.scheme]
        return RunConfig(controller="dmpc", trajectory=self.case, horizon=self.horizon,
                         steps=self.steps, coordination=coordination, passes=self.passes,
                         damping=damping, loss=self.loss, latency=self.latency,
                         jitter=self.jitter, loss_seed=self.loss_seed, diagnose_gap=True)


@dataclass(frozen=True)
class Row:
    """What one point's closed loop gave."""

    point: Point
    error_m: float  #: mean position error over the last 10 s (or the whole run if shorter)
    gap_median: float  #: relative cost gap per step, median (NaN for NMPC)
    gap_max: float
    first_gap_median_N: float  #: max_i |F_i(0) - F_i*(0)| per step, median (N)
    first_gap_max_N: float
    sqp_per_solve: float  #: SQP iterations per subproblem solve
    fallback_steps: int  #: steps that applied the safe command
    rounds_per_step: float  #: communication rounds per step, median
    ideal_parallel_wall_ms: float  #: median ideal-parallel time per update (timing only)


def _median(values: np.ndarray) -> float:
    """The median of the finite values, NaN if none (NMPC records no gap)."""
    finite = values[np.isfinite(values)]
    return float(np.median(finite)) if finite.size else math.nan


def _max(values: np.ndarray) -> float:
    finite = values[np.isfinite(values)]
    return float(np.max(finite)) if finite.size else math.nan


def _extra(stats, key: str) -> np.ndarray:
    values = [s.extra[key] for s in stats[1:] if key in s.extra]
    return np.asarray(values, dtype=float) if values else np.full(1, math.nan)


def measure(point: Point, progress=None) -> Row:
    """Run ``point`` and reduce it to a :class:`Row` (``progress(n)`` after each step)."""
    make = _with_centralized_weights if point.scheme in CENTRALIZED_WEIGHTS else None
    return reduce(point, run(point.config(), progress=progress, make_controller=make))


def _with_centralized_weights(config: RunConfig, vehicle, reference, law):
    """The run's controller, its subproblems weighting their states as J does."""
    controller = build_controller(config, vehicle, reference, law)
    # before its first step, which builds the subproblems from the coordination
    controller.coordination = replace(controller.coordination, centralized_weights=True)
    return controller


def reduce(point: Point, result) -> Row:
    """The :class:`Row` of ``point``'s closed loop (updates 2..K; step 1 solves (7))."""
    summary = summarize(result)
    stats = result.stats
    gap, first = _extra(stats, "gap_cost_rel"), _extra(stats, "gap_first_input")
    solves = sum(len(s.subproblems) for s in stats[1:])
    sqp = sum(s.sqp_iter for s in stats[1:])
    fallbacks = sum(summary["fallbacks"].values())
    return Row(point, float(summary["mean_position_error_final_window"]),
               _median(gap), _max(gap), _median(first), _max(first), sqp / max(solves, 1),
               int(fallbacks), _median(_extra(stats, "communication_rounds")),
               _median(_extra(stats, "ideal_parallel_wall_ms")))


#: The horizons, pass counts and loss of issue 30's goals
GOAL_HORIZONS, GOAL_PASSES, GOAL_LOSS = (10, 20, 40), (1, 2, 3), 0.2
#: The order of the pass counts within a horizon: the goal's most passes first (the
#: sensitivity scheme's best chance), then Algorithm 1's single pass
PASS_ORDER = {3: 0, 1: 1, 2: 2}


def priority(point: Point) -> tuple:
    """The order the study runs points in: the goals' first, the short horizons first.

    First NMPC at the goals' horizons (the tracking goal's reference); then, horizon by
    horizon, every scheme with at most 3 passes without loss (the gap goals), then with
    20% loss (the loss goal), each in :data:`PASS_ORDER` and the sensitivity schemes
    first (the gap goal's); then everything else, by horizon.
    """
    at_goal = point.horizon in GOAL_HORIZONS and point.passes in GOAL_PASSES
    if point.scheme == "nmpc":
        tier = 0 if point.horizon in GOAL_HORIZONS else 3
    elif at_goal and point.loss == 0.0:
        tier = 1
    elif at_goal and point.loss == GOAL_LOSS:
        tier = 2
    else:
        tier = 3
    goal = tier in (1, 2)
    rank = [label for label, _, _ in SCHEMES][::-1]  # the sensitivity schemes first
    return (tier if not goal else 1, point.horizon, tier, PASS_ORDER.get(point.passes, 9),
            point.passes, point.loss,
            rank.index(point.scheme) if point.scheme in rank else len(rank), point.scheme,
            point.case)


def grid(cases=CASES, horizons=HORIZONS, passes=PASSES, losses=LOSSES,
         schemes=None) -> list[Point]:
    """NMPC at each (case, N) and every scheme, pass count and loss, in :func:`priority` order.

    ``schemes``: labels of :data:`SCHEMES` or :data:`VARIANTS` (default: every one of
    SCHEMES); "nmpc" among them for NMPC (always there by default).
    """
    labels = ["nmpc", *(s[0] for s in SCHEMES)] if schemes is None else list(schemes)
    points = [Point(c, N, "nmpc") for c in cases for N in horizons if "nmpc" in labels]
    points += [Point(c, N, label, P, p) for c in cases for N in horizons
               for label in labels if label != "nmpc" for P in passes for p in losses]
    return sorted(points, key=priority)


def quick() -> list[Row]:
    """Two short loops: the sensitivity scheme with and without loss, Case I, N = 5."""
    return [measure(Point("sine", 5, "sensitivity-GS w=0.5", 2, loss, steps=20))
            for loss in (0.0, 0.2)]


def _cell(value: float, form: str) -> str:
    return "-" if not np.isfinite(value) else format(value, form)


def table(rows: list[Row]) -> str:
    """The markdown table of ``rows``."""
    lines = ["| case | N | scheme | P | loss | err (m) | gap med | gap max | dF0 med (N) "
             "| dF0 max (N) | SQP/solve | fallbacks | rounds | ideal-par ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        p = r.point
        lines.append(
            f"| {p.case} | {p.horizon} | {p.scheme} | {p.passes} | {p.loss:g} "
            f"| {r.error_m:.3g} | {_cell(r.gap_median, '.2e')} | {_cell(r.gap_max, '.2e')} "
            f"| {_cell(r.first_gap_median_N, '.3g')} | {_cell(r.first_gap_max_N, '.3g')} "
            f"| {r.sqp_per_solve:.2f} | {r.fallback_steps} | {_cell(r.rounds_per_step, 'g')} "
            f"| {_cell(r.ideal_parallel_wall_ms, '.1f')} |")
    return "\n".join(lines)


def goals(rows: list[Row]) -> str:
    """The markdown table of issue 30's goals: per case, N and scheme, the P <= 3 cells.

    The median gap at 1, 2, 3 passes (loss 0), the error at 3 passes against NMPC's, and
    the largest error at 20% loss over 1-3 passes; "not run" for a cell without its row.
    """
    by = {(r.point.case, r.point.horizon, r.point.scheme, r.point.passes, r.point.loss): r
          for r in rows}
    present = {r.point.scheme for r in rows}
    labels = [label for label, _, _ in SCHEMES + VARIANTS if label in present]
    lines = ["| case | N | scheme | gap med P=1 | P=2 | P=3 | err P=3 (m) | / NMPC's "
             "| max err at 20% loss, P<=3 (m) |", "|---|---|---|---|---|---|---|---|---|"]
    for case in CASES:
        for N in GOAL_HORIZONS:
            nmpc = by.get((case, N, "nmpc", 1, 0.0))
            for label in labels:
                cells = [by.get((case, N, label, P, 0.0)) for P in GOAL_PASSES]
                lossy = [by.get((case, N, label, P, GOAL_LOSS)) for P in GOAL_PASSES]
                if not any(cells + lossy):
                    continue
                gaps = [_cell(c.gap_median, ".2e") if c else "not run" for c in cells]
                last = cells[-1]
                ratio = (_cell(last.error_m / nmpc.error_m, ".2f") if last and nmpc
                         else "not run")
                lines.append(f"| {case} | {N} | {label} | {' | '.join(gaps)} "
                             f"| {_cell(last.error_m, '.3g') if last else 'not run'} "
                             f"| {ratio} | {_worst(lossy)} |")
    return "\n".join(lines)


def _worst(lossy: list[Row | None]) -> str:
    """The largest error of the rows run, with their pass counts if some were not run."""
    run_ = [(P, r) for P, r in zip(GOAL_PASSES, lossy, strict=True) if r is not None]
    if not run_:
        return "not run"
    worst = _cell(max(r.error_m for _, r in run_), ".3g")
    if len(run_) == len(lossy):
        return worst
    return f"{worst} (P = {', '.join(str(P) for P, _ in run_)} only)"


def read_rows(path: Path) -> list[Row]:
    """The rows of a JSON-lines file written by ``--out`` (none if it does not exist).

    A last line without its newline is a row an interrupt cut short: it is left out, and
    :func:`append_row` writes over it.
    """
    path = Path(path)
    if not path.exists():
        return []
    text = path.read_text()
    complete = text[:text.rfind("\n") + 1]
    rows = []
    for line in complete.splitlines():
        data = json.loads(line)
        rows.append(Row(Point(**data.pop("point")), **data))
    return rows


def append_row(path: Path, row: Row) -> None:
    """Append ``row`` to the JSON-lines file ``path``, after its last complete line."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    if not text.endswith("\n") and text:  # a row cut short by an interrupt: cut it off
        with open(path, "r+b") as f:  # in place, so that an interrupt now loses no row
            f.truncate(len(text[:text.rfind("\n") + 1].encode()))
    with open(path, "a") as out:
        out.write(json.dumps(asdict(row)) + "\n")
        out.flush()


def run_grid(points: list[Point], out: Path | None) -> list[Row]:
    """Measure the ``points`` not yet in ``out``, appending each row as it finishes.

    Returns every row of ``out`` (or of this call, without ``out``), in the file's order.
    """
    for point in points:  # a bad case, horizon or loss fails here, before any run
        point.config()
    done = read_rows(out) if out else []
    have = {r.point for r in done}
    rows = list(done)
    for point in points:
        if point in have:
            continue
        row = measure(point)
        rows.append(row)
        if out:
            append_row(out, row)
    return rows


#: The figure's line style of each pass count
PASS_STYLES: dict[int, Any] = {1: ":", 2: "--", 3: "-", 5: "-."}


def figure(rows: list[Row], path: Path) -> None:
    """Median gap per step against N at loss 0, per case: colour a scheme, style a pass count."""
    from matplotlib.lines import Line2D

    from .plotting import plt, save_figure

    cases = [c for c in CASES if any(r.point.case == c for r in rows)]
    present = {r.point.scheme for r in rows}
    schemes = [label for label, _, _ in SCHEMES + VARIANTS if label in present]
    colours = {scheme: f"C{i}" for i, scheme in enumerate(schemes)}
    fig, axes = plt.subplots(1, len(cases), figsize=(6.0 * len(cases), 4.6), squeeze=False,
                             sharey=True)
    for ax, case in zip(axes[0], cases, strict=True):
        lines: dict[tuple[str, int], list[tuple[int, float]]] = {}
        for r in rows:
            p = r.point
            if p.case == case and p.scheme != "nmpc" and p.loss == 0.0:
                lines.setdefault((p.scheme, p.passes), []).append((p.horizon, r.gap_median))
        for (scheme, passes), points in sorted(lines.items()):
            points.sort()
            ax.plot([n for n, _ in points], [g for _, g in points], marker="o", markersize=4,
                    color=colours[scheme], linestyle=PASS_STYLES.get(passes, "-"))
        ax.axhline(1e-3, color="grey", linewidth=0.8)
        ax.text(5.2, 1.3e-3, "goal 1e-3", fontsize=8, color="grey")
        ax.set_xscale("log")
        ax.set_xticks(HORIZONS, [str(n) for n in HORIZONS])
        ax.minorticks_off()
        ax.set(yscale="log", xlabel="horizon N", title=f"{case}: gap to the centralized optimum")
    axes[0][0].set_ylabel("median relative cost gap per step (loss 0)")
    handles = [Line2D([], [], color=colours[s], marker="o", label=s) for s in schemes]
    handles += [Line2D([], [], color="black", linestyle=style, label=f"P = {passes}")
                for passes, style in PASS_STYLES.items()]
    fig.legend(handles=handles, loc="lower center", ncol=5, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    save_figure(fig, Path(path).with_suffix(""))


def main(argv: list[str] | None = None) -> None:
    """Run the study (or ``--quick``) and print its table."""
    parser = argparse.ArgumentParser(prog="python -m experiments.coordination",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="two short loops")
    parser.add_argument("--out", type=Path, help="append each row to this JSON-lines file")
    parser.add_argument("--table", type=comma_list(Path, "--table"),
                        help="print the table of JSON-lines files (comma-separated)")
    parser.add_argument("--goals", action="store_true",
                        help="with --table: print the table of issue 30's goals instead")
    parser.add_argument("--figure", type=Path,
                        help="with --table: also draw the gap figure into this PNG")
    parser.add_argument("--cases", type=comma_list(str, "--cases"), default=CASES)
    parser.add_argument("--horizons", type=comma_list(int, "--horizons"), default=HORIZONS)
    parser.add_argument("--passes", type=comma_list(int, "--passes"), default=PASSES)
    parser.add_argument("--losses", type=comma_list(float, "--losses"), default=LOSSES)
    parser.add_argument("--schemes", type=comma_list(str, "--schemes"), default=None,
                        help="labels of SCHEMES or VARIANTS, and nmpc (default: the grid's)")
    args = parser.parse_args(argv)
    if args.table:
        rows = [row for path in args.table for row in read_rows(path)]
        print(goals(rows) if args.goals else table(rows))
        if args.figure:
            figure(rows, args.figure)
        return
    if args.quick:
        print(table(quick()))
        return
    try:
        points = grid(list(args.cases), list(args.horizons), list(args.passes),
                      list(args.losses), args.schemes)
        rows = run_grid(points, args.out)
    except SQPMPCError as error:  # a bad case, horizon or loss: one line, exit 2
        parser.exit(2, f"python -m experiments.coordination: {error}\n")
    print(table(rows))


if __name__ == "__main__":
    main()
