"""Item 6: the engine's variants in NMPC (Case I), and mDMPC with either Hessian.

NMPC by formulation, Hessian, RTI and path, with the fixed overhead of an SQP iteration:
everything but OSQP's own update and solve (its timers), per SQP iteration; "all but
the solve" leaves OSQP's update in. mDMPC with the Gauss-Newton and the exact Hessian:
SQP iterations per subproblem, solves that reached the SQP cap, ADMM iterations per QP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqpmpc.sqp import SQPStatus

from .config import BenchConfig, Size
from .loop import SolverRun, after_the_first, case_i, closed_loop, position_rmse_m
from .progress import Progress, Work, loop_work
from .solvers import engine
from .stats import Spread

QUICK, FULL = Size(30, (5, 10)), Size(300, (5, 40))
HESSIANS_QUICK, HESSIANS_FULL = Size(30, (5, 10)), Size(100, (5, 40))


@dataclass(frozen=True)
class Variant:
    """One way the engine solves NMPC's OCP."""

    formulation: str  #: condensed or sparse
    hessian: str  #: gauss-newton or exact
    compiled: bool  #: the compiled SQP path, or the Python loop
    rti: bool  #: the real-time iteration (one QP a step)

    @property
    def kind(self) -> str:
        """Its kind for the ETA's weights."""
        if self.hessian == "exact":
            return "nmpc exact"
        path = "" if self.compiled else " python"
        return f"nmpc {self.formulation}{' rti' if self.rti else ''}{path}"


VARIANTS = (Variant("condensed", "gauss-newton", True, False),
            Variant("condensed", "gauss-newton", False, False),
            Variant("sparse", "gauss-newton", True, False),
            Variant("condensed", "exact", True, False),
            Variant("condensed", "gauss-newton", True, True),
            Variant("sparse", "gauss-newton", True, True),
            Variant("condensed", "gauss-newton", False, True))


@dataclass(frozen=True)
class VariantRow:
    """One variant at one N; the OSQP and overhead columns are medians over the steps."""

    N: int
    variant: Variant
    run: SolverRun
    wall_osqp_update_us: float  #: OSQP's update a step, by its timer
    wall_osqp_solve_us: float  #: OSQP's solve a step, by its timer
    wall_fixed_overhead_us_per_iteration: float  #: the step but OSQP, per SQP iteration
    wall_all_but_solve_us_per_iteration: float  #: the step but OSQP's solve, per iteration


@dataclass(frozen=True)
class HessianRow:
    """mDMPC with one Hessian at one N, over every subproblem solve after the first update."""

    N: int
    hessian: str  #: gauss-newton or exact
    wall_ms: Spread  #: per update
    sqp_iter_per_subproblem: Spread
    subproblem_solves: int
    cap_hits: int  #: subproblem solves stopped at the SQP iteration cap
    admm_iter_per_qp: Spread  #: a solve's OSQP iterations over its QPs
    position_rmse_m: float


def plan(config: BenchConfig) -> list[Work]:
    """Every variant at every horizon, then mDMPC with either Hessian."""
    size = config.size(QUICK, FULL)
    hessians = config.size(HESSIANS_QUICK, HESSIANS_FULL)
    variants = [loop_work(f"nmpc {_name(v)} N={N}", (v, N), size.steps, v.kind, N)
                for N in size.horizons for v in VARIANTS]
    return variants + [
        loop_work(f"mdmpc {hessian} N={N}", (hessian, N), hessians.steps,
                  "mdmpc exact" if hessian == "exact" else "mdmpc", N)
        for N in hessians.horizons for hessian in ("gauss-newton", "exact")]


def _name(v: Variant) -> str:
    return f"{v.formulation} {'rti' if v.rti else v.hessian}{'' if v.compiled else ' python'}"


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> dict[str, list]:
    """Run the planned closed loops: ``{"variants": [...], "mdmpc_hessians": [...]}``."""
    out: dict[str, list] = {"variants": [], "mdmpc_hessians": []}
    for work in works:
        with progress.doing(work) as tick:
            what, N = work.spec
            if isinstance(what, Variant):
                out["variants"].append(_variant(what, N, work.steps, tick))
            else:
                out["mdmpc_hessians"].append(_hessian(config, what, N, work.steps, tick))
    return out


def _variant(v: Variant, N: int, steps: int, tick) -> VariantRow:
    loop = closed_loop(engine(N, rti=v.rti, formulation=v.formulation, hessian=v.hessian,
                              compiled="auto" if v.compiled else False), "sine", steps, N,
                       tick)
    o = loop.outcomes
    sqp = np.array([x.sqp_iter for x in o], float)
    update, solve = np.array([x.qp_update_s for x in o]), np.array([x.qp_solve_s for x in o])
    step_s = loop.wall_ms / 1e3
    return VariantRow(N, v, loop.summary(), float(np.median(update)) * 1e6,
                      float(np.median(solve)) * 1e6,
                      float(np.median((step_s - update - solve) / sqp)) * 1e6,
                      float(np.median((step_s - solve) / sqp)) * 1e6)


def _hessian(config: BenchConfig, hessian: str, N: int, steps: int, tick) -> HessianRow:
    r = case_i(config, "mdmpc", N, steps, tick, hessian=hessian)
    updates = after_the_first(r)
    solves = [s for st in updates for s in st.subproblems if isinstance(s.sqp_status, SQPStatus)]
    return HessianRow(
        N, hessian, Spread.of(st.solve_ms for st in updates),
        Spread.of(s.sqp_iter for s in solves), len(solves),
        sum(s.sqp_status is SQPStatus.MAX_ITERATIONS for s in solves),
        Spread.of(s.qp_iter / s.sqp_iter for s in solves if s.sqp_iter),
        position_rmse_m(r))
