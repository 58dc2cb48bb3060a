"""Run every item in order, then write bench.json, bench.md and the plots, on one progress bar."""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from ..files import atomic_write
from . import (
    item1_peers,
    item2_scaling,
    item3_backends,
    item4_distributed,
    item5_profile,
    item6_variants,
    item7_interior_point,
    item8_cold_start,
    item9_acados,
    item10_coordination,
    plots,
    report,
)
from .config import BenchConfig
from .progress import Progress, Work, stderr_bar
from .records import as_json, from_json
from .summary import BenchReport, machine

#: the items in the order they run and are reported, with their names on the bar
ITEMS = (("peers", item1_peers), ("horizon scaling", item2_scaling),
         ("backends", item3_backends), ("distributed", item4_distributed),
         ("profile", item5_profile), ("variants", item6_variants),
         ("interior point", item7_interior_point), ("cold start", item8_cold_start),
         ("acados", item9_acados), ("coordination", item10_coordination))
#: what the bar says while :func:`load_kernels` runs
KERNELS = "loading the engine's kernels (a first compile takes minutes)"
#: the steps of each closed loop in :func:`load_kernels`
LOAD_STEPS = 2
#: the ETA's weights of writing the report and drawing the plots (ms)
REPORT_MS, PLOTS_MS = 50.0, 3_000.0


def run_benchmarks(out: Path, config: BenchConfig | None = None, *,
                   make_bar: Callable[[int], Any] = stderr_bar) -> BenchReport:
    """Run every item and write ``out``/bench.json, bench.md and the plots.

    ``make_bar(total)`` makes the progress bar (default: a tqdm bar on stderr); its total
    is the a-priori weight of every planned closed loop and phase, in :attr:`.Work.units`.
    Its clock
    starts after :func:`load_kernels`, so that a first compile is in no ETA.
    """
    config = config or BenchConfig()
    plans = [(title, module, module.plan(config)) for title, module in ITEMS]
    writing = [Work("bench.json, bench.md", "report", fixed_ms=REPORT_MS),
               Work("plots", "plots", fixed_ms=PLOTS_MS)]
    total = sum(w.units for *_, works in plans for w in works) + sum(w.units for w in writing)
    bar = make_bar(total)
    progress = Progress(bar)
    results: dict[str, Any] = {}
    count = len(ITEMS) + 1
    try:
        with progress.messages_above_the_bar():
            for module in (item1_peers, item9_acados):
                why = module.skipped()
                if why is not None:
                    print(f"bench: {why}", file=sys.stderr)
            progress.item = f"[0/{count}]"
            with progress.doing(Work(KERNELS, None)):
                load_kernels(config)
            progress.restart()
            for i, (title, module, works) in enumerate(plans, 1):
                progress.item = f"[{i}/{count}] {title}:"
                results[title] = module.measure(config, works, progress)
            result = _report(config, results)
            progress.item = f"[{count}/{count}] writing:"
            with progress.doing(writing[0]):
                write(result, out)
            with progress.doing(writing[1]):
                plots.save_all(result, out)
    finally:
        bar.close()
    print((out / "bench.md").read_text())
    return result


def load_kernels(config: BenchConfig) -> None:
    """Every item's quick closed loops for two steps, untimed, before anything is timed.

    The engine's kernels load from numba's cache here or, on a first run, compile (the
    engine says so on stderr). Not the cold start's child, nor acados' code generation:
    each item times those as its own.
    """
    quick = replace(config, quick=True)
    for _, module in ITEMS:
        if module in (item8_cold_start, item9_acados):
            continue
        works = [replace(w, steps=LOAD_STEPS) for w in module.plan(quick)]
        module.measure(quick, works, Progress(None))


def _report(config: BenchConfig, results: dict[str, Any]) -> BenchReport:
    return BenchReport(
        machine(), config, results["peers"], results["horizon scaling"], results["backends"],
        results["distributed"], results["profile"], results["variants"]["variants"],
        results["variants"]["mdmpc_hessians"], results["interior point"],
        results["cold start"], results["acados"], results["coordination"])


def write(result: BenchReport, out: Path) -> None:
    """bench.json (the rows, machine-readable) and bench.md (the report)."""
    out.mkdir(parents=True, exist_ok=True)
    text = json.dumps(as_json(result), indent=2, allow_nan=False)
    atomic_write(out / "bench.json", text + "\n")
    atomic_write(out / "bench.md", report.markdown(result))


def load(path: Path) -> BenchReport:
    """A bench.json read back as its rows."""
    return from_json(BenchReport, json.loads(Path(path).read_text()))
