"""Item 4 (Fig. 5): the distributed controllers' time per update against NMPC's, N = 3-80.

Case I, every update after the first (whose centralized solve of (7) initializes the
assumed thrusts). DMPC runs its subproblems in turn and concurrently on a thread pool;
wall clock and the flops model (10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import BenchConfig, Size
from .loop import after_the_first, case_i, position_rmse_m
from .progress import Progress, Work, loop_work
from .stats import Spread, spread_if_reported

QUICK, FULL = Size(30, (3, 5, 10)), Size(150, (3, 5, 10, 20, 40, 80))
#: from this N on a run takes a third of the steps (at least MIN_LONG_STEPS): a
#: distributed update there takes a large part of the sampling period
LONG_N, MIN_LONG_STEPS = 80, 20


@dataclass(frozen=True)
class Controller:
    """A controller of item 4."""

    name: str  #: nmpc, dmpc, mdmpc or rdmpc
    concurrent: bool = False  #: DMPC's subproblems on a thread pool

    def kind(self, N: int) -> str:
        """Its kind for the ETA's weights: NMPC's QP is sparse from N = 12 (``auto``)."""
        if self.name == "nmpc":
            return "nmpc condensed" if N < 12 else "nmpc sparse"
        return f"{self.name}{' concurrent' if self.concurrent else ''}"


CONTROLLERS = (Controller("nmpc"), Controller("dmpc"), Controller("dmpc", True),
               Controller("mdmpc"), Controller("rdmpc"))


@dataclass(frozen=True)
class DistributedRow:
    """One controller at one N, per update after the first."""

    controller: Controller
    N: int
    wall_ms: Spread  #: the whole update
    #: the slowest subproblem of an update, the ideal parallel time; None: NMPC
    wall_slowest_subproblem_ms: Spread | None
    #: concurrent DMPC's update beyond its slowest subproblem; None: not concurrent
    wall_handoff_ms: Spread | None
    sqp_iter: Spread  #: per update, summed over its subproblems
    flops_a_priori: float  #: (10) with (9)'s i_IP: the median update's
    flops_measured: float  #: (10) with the measured QP iterations: the median update's
    position_rmse_m: float


def steps_at(N: int, steps: int) -> int:
    """The steps of a run at horizon N."""
    return steps if N < LONG_N else max(steps // 3, MIN_LONG_STEPS)


def plan(config: BenchConfig) -> list[Work]:
    """Every controller at every horizon."""
    size = config.size(QUICK, FULL)
    return [loop_work(f"{c.kind(N)} N={N}", (c, N), steps_at(N, size.steps), c.kind(N), N)
            for c in CONTROLLERS for N in size.horizons]


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> list[DistributedRow]:
    """Run the planned closed loops."""
    rows = []
    for work in works:
        c, N = work.spec
        with progress.doing(work) as tick:
            r = case_i(config, c.name, N, work.steps, tick, parallel=c.concurrent)
        rows.append(_row(c, N, after_the_first(r), position_rmse_m(r)))
    return rows


def _row(c: Controller, N: int, updates: list, rmse: float) -> DistributedRow:
    def extra(key: str) -> Spread | None:  # None where the controller does not record it
        return spread_if_reported(st.extra.get(key) for st in updates)

    return DistributedRow(
        c, N, Spread.of(st.solve_ms for st in updates), extra("parallel_wall_ms"),
        extra("handoff_wall_ms"),
        Spread.of(st.sqp_iter for st in updates),
        float(np.median([st.flops_a_priori for st in updates])),
        float(np.median([st.flops_measured for st in updates])), rmse)
