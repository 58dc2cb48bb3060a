"""Item 7: (9)'s interior-point iterations, measured with Clarabel, against N.

For NMPC and each mDMPC subproblem (condensed, N m decision variables): the measured
i_IP per QP against ``sqrt(N m) log(1/eps)``, a fit ``i_IP = c (sqrt(N m))^p`` per
problem, and the flops of (10) a priori and with the measured i_IP. The QP iteration
counts of OSQP (ADMM) and DAQP (active set) measure other methods and do not belong in
(9) (docs/engine.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqpmpc.sqp import SQPStatus

from .config import BenchConfig, Size
from .loop import after_the_first, case_i
from .progress import Progress, Work, loop_work
from .stats import Spread

QUICK, FULL = Size(30, (5, 10, 20)), Size(60, (5, 10, 20, 40, 80))
#: beyond this N a run takes a third of the steps (at least MIN_LONG_STEPS)
LONG_N, MIN_LONG_STEPS = 20, 20
#: Clarabel's gap tolerance, the eps of (9)'s a-priori i_IP = sqrt(N m) log(1/eps)
IP_EPS = 1e-8
#: inputs a stage of each controller's QPs
INPUTS = {"nmpc": 4, "mdmpc": 1}


@dataclass(frozen=True)
class InteriorPointRow:
    """One problem (NMPC's, or one mDMPC subproblem) at one N, over its solves."""

    problem: str  #: centralized, or the subsystem's name
    N: int
    decision_variables: int  #: N m
    i_ip_measured: Spread  #: a solve's interior-point iterations over its QPs
    flops_a_priori: float  #: (10) a priori: the median solve's
    flops_measured: float  #: (10) with the measured i_IP: the median solve's

    DERIVED = ("i_ip_a_priori",)

    @property
    def i_ip_a_priori(self) -> float:
        """(9) with its constant taken as 1: sqrt(N m) log(1/eps)."""
        return float(np.sqrt(self.decision_variables) * np.log(1.0 / IP_EPS))


@dataclass(frozen=True)
class Fit:
    """A problem's fit i_IP = c (sqrt(N m))^p through its median i_IP."""

    problem: str
    constant: float  #: c
    exponent_in_sqrt_Nm: float  #: p; (9) has p = 1

    DERIVED = ("a_priori_constant",)

    @property
    def a_priori_constant(self) -> float:
        """(9)'s constant with eps: log(1/eps)."""
        return float(np.log(1.0 / IP_EPS))


@dataclass(frozen=True)
class InteriorPoint:
    """Item 7's rows and their fits."""

    eps: float
    rows: tuple[InteriorPointRow, ...]

    DERIVED = ("fits",)

    @property
    def fits(self) -> tuple[Fit, ...]:
        """One fit per problem measured at two or more N."""
        out = []
        for name in dict.fromkeys(row.problem for row in self.rows):
            mine = [row for row in self.rows if row.problem == name]
            if len(mine) > 1:
                root = np.log(np.sqrt([row.decision_variables for row in mine]))
                iterations = np.log([row.i_ip_measured.median for row in mine])
                p, log_c = np.polyfit(root, iterations, 1)
                out.append(Fit(name, float(np.exp(log_c)), float(p)))
        return tuple(out)


def plan(config: BenchConfig) -> list[Work]:
    """NMPC and mDMPC on Clarabel at every horizon."""
    size = config.size(QUICK, FULL)
    return [loop_work(f"{c} clarabel N={N}", (c, N),
                      size.steps if N <= LONG_N else max(size.steps // 3, MIN_LONG_STEPS),
                      f"clarabel {c}", N)
            for N in size.horizons for c in INPUTS]


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> InteriorPoint:
    """Run the planned closed loops."""
    rows: list[InteriorPointRow] = []
    for work in works:
        controller, N = work.spec
        with progress.doing(work) as tick:
            r = case_i(config, controller, N, work.steps, tick, backend="clarabel",
                       formulation="condensed")
        problems: dict[str, list] = {}
        for st in after_the_first(r):
            for sub in st.subproblems:
                if isinstance(sub.sqp_status, SQPStatus) and sub.sqp_iter:
                    problems.setdefault(sub.name, []).append(sub)
        rows += [InteriorPointRow(
            name, N, INPUTS[controller] * N, Spread.of(s.qp_iter / s.sqp_iter for s in subs),
            float(np.median([s.flops_a_priori for s in subs])),
            float(np.median([s.flops_measured for s in subs])))
            for name, subs in problems.items()]
    return InteriorPoint(IP_EPS, tuple(rows))
