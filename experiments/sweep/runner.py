"""A sweep from design to table and figures, resuming whatever an earlier attempt finished."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

from sqpmpc.errors import unknown_name
from sqpmpc.validation import positive_int

from ..files import atomic_write
from .design import SweepDesign
from .execution import kinds, local, on_dask, warm_up
from .journal import Journal, load_rows
from .progress import Progress, Silent
from .row import SweepRow
from .table import FIGURES, FORMATS, remove_figure, row_of, write_table


def sweep(design: SweepDesign, out: Path, workers: int | None = None, dask: str | None = None,
          save_trajectories: bool = False, fmt: str = "auto", plots: bool = True,
          progress: Progress | None = None) -> list[SweepRow]:
    """Run every run of ``design`` not yet in ``out``; write results and plots; return the rows.

    Without ``plots`` an earlier sweep's figures in ``out`` are removed, so that no figure
    there shows other rows than the table.

    The phases, each reported to ``progress``: ``kernels`` (one warm-up a controller
    set-up: numba compiles or loads the kernels here, before any run), ``runs``,
    ``table`` and ``plots``. The runs go in the order of their ids, unrelated to their
    cost, so the mean time of the runs done predicts that of the rest.
    """
    progress = progress or Silent()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    workers = positive_int(workers or os.cpu_count() or 1, "workers")
    if fmt not in FORMATS:
        raise unknown_name("results format", fmt, FORMATS)
    specs = design.runs()
    by_id = {s.run_id: s for s in specs}
    done = {run_id: row_of(values, by_id[run_id])
            for run_id, values in load_rows(out).items() if run_id in by_id}
    todo = sorted((s for s in specs if s.run_id not in done), key=lambda s: s.run_id)
    atomic_write(out / "design.json", json.dumps(asdict(design), indent=2) + "\n")
    if todo and dask in (None, "local"):  # the kernels of a remote cluster are its own
        setups = kinds(todo)
        progress.phase("kernels", len(setups))
        for spec in setups:
            warm_up(spec)
            progress.advance()
    progress.phase("runs", len(specs), done=len(specs) - len(todo))
    trajectory_dir = str(out / "runs") if save_trajectories else None
    rows = (on_dask(todo, dask, workers, trajectory_dir) if dask
            else local(todo, workers, trajectory_dir))
    with Journal(out) as journal:
        for row in rows:
            journal.append(row)
            done[row.run_id] = row
            progress.advance()
    table = [done[s.run_id] for s in specs]
    progress.phase("table", 1)
    write_table(table, out, fmt)
    progress.advance()
    if plots:
        from .plots import plot_sweep

        progress.phase("plots", len(FIGURES))
        plot_sweep(table, design, out, progress.advance)
    else:  # an earlier sweep's figures here would no longer show the table
        for name in FIGURES:
            remove_figure(out, name)
    return table
