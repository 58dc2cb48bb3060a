"""Item 10: the coordination schemes side by side, each step's gap to the centralized optimum.

DMPC on Case I with ``diagnose_gap`` (docs/coordination.md), each scheme of the
coordination study (:data:`experiments.coordination.SCHEMES`) at each pass count, under
the bench's network (``--latency``, ``--jitter``, ``--loss``): the study's row of each
closed loop (:func:`experiments.coordination.reduce`). The study runs the issue's whole
grid; this item is its cost on the machine at hand.
"""

from __future__ import annotations

from dataclasses import replace

from ..coordination import SCHEMES, Point, Row, reduce
from ..runs import run
from .config import BenchConfig, Size
from .progress import Progress, Work, loop_work

QUICK, FULL = Size(8, (5,)), Size(150, (10, 20, 40))
#: the pass counts of the quick and the full item
QUICK_PASSES, FULL_PASSES = (2,), (1, 3)
#: the quick item's schemes: Algorithm 1's and the sensitivity scheme in sequence
QUICK_SCHEMES = ("jacobi", "sensitivity-GS w=0.5")


def points(config: BenchConfig) -> list[Point]:
    """Every scheme at every N and pass count, under the bench's loss, latency and jitter."""
    size = config.size(QUICK, FULL)
    schemes = QUICK_SCHEMES if config.quick else tuple(label for label, _, _ in SCHEMES)
    passes = QUICK_PASSES if config.quick else FULL_PASSES
    return [Point("sine", N, scheme, P, config.loss, size.steps, config.latency,
                  config.jitter, config.loss_seed)
            for N in size.horizons for scheme in schemes for P in passes]


def plan(config: BenchConfig) -> list[Work]:
    """One closed loop a point, weighed as DMPC's step (the bar's ETA only)."""
    return [loop_work(f"{p.scheme} P={p.passes} N={p.horizon}", p, p.steps, "dmpc", p.horizon)
            for p in points(config)]


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> list[Row]:
    """Run the planned closed loops."""
    rows = []
    for work in works:
        point = replace(work.spec, steps=work.steps)  # the kernels' load runs two steps
        with progress.doing(work) as tick:
            rows.append(reduce(point, run(point.config(), progress=tick)))
    return rows
