"""A sweep's rows as table columns: ``results.parquet`` or ``results.csv``, and back.

The column names are made here, and only here: the rows journal (:mod:`.journal`) and
the results table use the same ones, those of the sweeps written before, so an old
sweep directory resumes and reads back unchanged.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import fields
from pathlib import Path
from typing import Any

from sqpmpc.errors import InvalidParameterError, unknown_name

from ..files import atomic_write
from .design import SweepRun
from .row import Outcome, SweepRow, Theorem3

#: Columns that measure the machine, not the closed loop: they differ between reruns.
TIMING_COLUMNS = ("solve_wall_ms_median", "solve_wall_ms_p95", "solve_wall_ms_max", "wall_s")
FORMATS = ("auto", "parquet", "csv")
#: The figures a sweep draws beside its table (experiments/sweep/plots.py), by file name.
FIGURES = ("success_vs_plant_error", "region_of_attraction", "theorem3")
#: The initial offset's columns, in the order of :attr:`SweepRun.offset`.
OFFSET_COLUMNS = tuple(f"offset_{n}" for n in ("x", "y", "psi", "u", "v", "r"))
_INPUTS = ("run_id", "controller", "trajectory", "horizon", "plant_error", "disturbance_scale",
           "backend", "seed", "steps")
_THEOREM3 = {"chi0_norm": "chi0_norm", "theorem3_lhs": "lhs", "theorem3_holds": "holds"}
_OUTCOME = tuple(f.name for f in fields(Outcome))
_JSON_COLUMNS = ("fallback_reasons",)
#: Every column, in the table's order.
COLUMNS = (*_INPUTS, *OFFSET_COLUMNS, *_THEOREM3, *_OUTCOME, "error", "traceback", "wall_s")
_KINDS = {**dict.fromkeys(("horizon", "seed", "steps", "clipped_steps", "fallbacks",
                           "unsolved_subproblems", "relaxed_steps"), int),
          **dict.fromkeys(("theorem3_holds", "converged", "interrupted"), bool),
          **dict.fromkeys(("run_id", "controller", "trajectory", "backend", "error",
                           "traceback", *_JSON_COLUMNS), str)}


def columns(row: SweepRow) -> dict:
    """The row under its column names; a run that raised has None for what it did not measure."""
    out: dict = {name: getattr(row.run, name) for name in _INPUTS}
    out.update(zip(OFFSET_COLUMNS, row.run.offset, strict=True))
    for column, attribute in _THEOREM3.items():
        out[column] = None if row.theorem3 is None else getattr(row.theorem3, attribute)
    for name in _OUTCOME:
        value = None if row.outcome is None else getattr(row.outcome, name)
        out[name] = json.dumps(value, sort_keys=True) if name in _JSON_COLUMNS else value
    out.update(error=row.error, traceback=row.traceback, wall_s=row.wall_s)
    return out


def row_of(values: dict, run: SweepRun) -> SweepRow:
    """The row of ``run`` from its columns (a journal line or a table row)."""
    theorem3 = (None if values.get("chi0_norm") is None else
                Theorem3(*(values[c] for c in _THEOREM3)))
    outcome = None
    if values.get("position_rmse") is not None:
        measured: dict[str, Any] = {name: values.get(name) for name in _OUTCOME}
        measured["fallback_reasons"] = json.loads(measured["fallback_reasons"] or "{}")
        outcome = Outcome(**measured)
    return SweepRow(run, theorem3, outcome, values.get("error") or "",
                    values.get("traceback") or "", float(values.get("wall_s") or 0.0))


def write_table(rows: list[SweepRow], out: Path, fmt: str = "auto") -> Path:
    """``out/results.parquet`` (pyarrow) or ``out/results.csv``, written atomically."""
    if fmt not in FORMATS:
        raise unknown_name("results format", fmt, FORMATS)
    table = [columns(r) for r in rows]
    if fmt in ("auto", "parquet"):
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            if fmt == "parquet":
                raise InvalidParameterError(
                    "parquet output needs pyarrow; install it with "
                    "python -m pip install -e '.[dask]', or pass --format csv") from None
        else:
            path = Path(out) / "results.parquet"
            tmp = path.with_suffix(".parquet.tmp")
            pq.write_table(pa.Table.from_pylist(table), tmp)
            os.replace(tmp, path)
            return path
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(table)
    path = Path(out) / "results.csv"
    atomic_write(path, buffer.getvalue())
    return path


def read_table(out: Path) -> list[dict]:
    """The rows of ``out/results.parquet`` or ``out/results.csv``, under their column names."""
    out = Path(out)
    if (out / "results.parquet").exists():
        import pyarrow.parquet as pq

        return pq.read_table(out / "results.parquet").to_pylist()
    with open(out / "results.csv", encoding="utf-8") as f:
        return [{k: _parsed(k, v) for k, v in row.items()} for row in csv.DictReader(f)]


def _parsed(column: str, text: str):
    """A CSV cell as the value it was written from; an empty number is None."""
    kind = _KINDS.get(column, float)
    if kind is str:
        return text
    if text == "":
        return None
    if kind is bool:
        return text == "True"
    return kind(float(text)) if kind is int else float(text)


def remove_figure(out: Path, name: str) -> None:
    """Remove the figure ``name`` of :data:`FIGURES` from ``out``, if a sweep drew it there."""
    (Path(out) / f"{name}.png").unlink(missing_ok=True)
