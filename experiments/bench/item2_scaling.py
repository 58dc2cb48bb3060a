"""Item 2: per-step time, QP size, iterations and flops of NMPC and mDMPC against N (Case I).

Also the fitted exponent of time in N and the first horizon at which the sparse QP beats
condensing. ``--rti`` adds NMPC in the real-time iteration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import BenchConfig, Size
from .loop import after_the_first, case_i, position_rmse_m
from .progress import Progress, Work, loop_work
from .stats import Spread

QUICK, FULL = Size(30, (5, 10, 20)), Size(150, (5, 10, 20, 40, 80))


@dataclass(frozen=True)
class Series:
    """A controller and the QP it solves."""

    controller: str  #: nmpc or mdmpc
    formulation: str  #: condensed, sparse, or auto (mDMPC's subproblems)
    rti: bool  #: NMPC in the real-time iteration

    @property
    def kind(self) -> str:
        """Its kind for the ETA's weights."""
        if self.controller != "nmpc":
            return self.controller
        return f"nmpc {self.formulation}{' rti' if self.rti else ''}"

    def decision_variables(self, N: int) -> int:
        """The variables of one QP: N m inputs, and the N n states of the sparse form."""
        inputs = 4 if self.controller == "nmpc" else 1
        return inputs * N + (6 * N if self.formulation == "sparse" else 0)


SERIES = (Series("nmpc", "condensed", False), Series("nmpc", "sparse", False),
          Series("mdmpc", "auto", False))
#: added by ``sqpmpc bench --rti``
RTI_SERIES = (Series("nmpc", "condensed", True), Series("nmpc", "sparse", True))


@dataclass(frozen=True)
class ScalingRow:
    """One series at one N: per-step medians after the first step."""

    N: int
    decision_variables: int  #: of one QP
    wall_ms: Spread
    sqp_iter: Spread  #: per step
    qp_iter: Spread  #: per step, summed over its QPs
    flops_measured: float  #: (10) with the measured QP iterations: the median step's
    flops_a_priori: float  #: (10) with (9)'s i_IP: the median step's
    position_rmse_m: float


@dataclass(frozen=True)
class ScalingSeries:
    """A series over the horizons, with its fitted exponent."""

    series: Series
    rows: tuple[ScalingRow, ...]

    DERIVED = ("wall_time_exponent",)

    @property
    def wall_time_exponent(self) -> float:
        """p of the least-squares fit median ms = c N^p; NaN with fewer than two N."""
        if len(self.rows) < 2:
            return float("nan")
        n = np.log([row.N for row in self.rows])
        return float(np.polyfit(n, np.log([row.wall_ms.median for row in self.rows]), 1)[0])


@dataclass(frozen=True)
class Scaling:
    """Item 2's series."""

    series: tuple[ScalingSeries, ...]

    DERIVED = ("wall_sparse_faster_from_N",)

    @property
    def wall_sparse_faster_from_N(self) -> int | None:
        """The first N at which NMPC's sparse QP beats condensing (full SQP); None: none."""
        by = {s.series: s.rows for s in self.series}
        sparse, condensed = by[Series("nmpc", "sparse", False)], by[SERIES[0]]
        faster = [a.N for a, b in zip(sparse, condensed, strict=True)
                  if a.wall_ms.median < b.wall_ms.median]
        return min(faster) if faster else None


def plan(config: BenchConfig) -> list[Work]:
    """Every series at every horizon."""
    size = config.size(QUICK, FULL)
    return [loop_work(f"{s.kind} N={N}", (s, N), size.steps, s.kind, N)
            for s in SERIES + (RTI_SERIES if config.rti else ()) for N in size.horizons]


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> Scaling:
    """Run the planned closed loops."""
    rows: dict[Series, list[ScalingRow]] = {}
    for work in works:
        series, N = work.spec
        with progress.doing(work) as tick:
            r = case_i(config, series.controller, N, work.steps, tick,
                       formulation=series.formulation, rti=series.rti)
        steps = after_the_first(r)
        rows.setdefault(series, []).append(ScalingRow(
            N, series.decision_variables(N), Spread.of(st.solve_ms for st in steps),
            Spread.of(st.sqp_iter for st in steps), Spread.of(st.qp_iter for st in steps),
            float(np.median([st.flops_measured for st in steps])),
            float(np.median([st.flops_a_priori for st in steps])), position_rmse_m(r)))
    return Scaling(tuple(ScalingSeries(s, tuple(r)) for s, r in rows.items()))
