"""Item 1: the engine against CasADi + IPOPT and CasADi's sqpmethod + OSQP, on the same OCP.

Both cases (sine, eight) at N = 5: the engine's full SQP and its RTI, IPOPT, sqpmethod.
Without CasADi (the ``bench`` extra) the peers are skipped, and :func:`skipped` says why.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from .config import BenchConfig, Size
from .loop import Loop, SolverRun, closed_loop
from .progress import Progress, Work, loop_work
from .solvers import casadi, casadi_available, engine, silenced

QUICK, FULL = Size(30, (5,)), Size(300, (5,))
TRAJECTORIES = ("sine", "eight")
NLPSOL_MS = 300.0  #: the ETA's weight of building a CasADi solver


class Solver(Enum):
    """The solvers of item 1."""

    ENGINE = "engine"  #: the engine's NMPC, full SQP on native OSQP
    ENGINE_RTI = "engine_rti"  #: the engine's real-time iteration
    IPOPT = "casadi_ipopt"
    SQPMETHOD = "casadi_sqpmethod_osqp"


@dataclass(frozen=True)
class PeerCase:
    """One case and horizon: each solver's closed loop and the engine against IPOPT."""

    trajectory: str
    N: int
    runs: dict[Solver, SolverRun]
    #: the largest first-thrust distance of the engine's from IPOPT's (N); None: no IPOPT
    max_first_thrust_gap_to_ipopt_N: float | None

    DERIVED = ("wall_ratio_engine_to_ipopt", "wall_ratio_engine_rti_to_ipopt")

    @property
    def wall_ratio_engine_to_ipopt(self) -> float | None:
        """The engine's median step over IPOPT's."""
        return self._to_ipopt(Solver.ENGINE)

    @property
    def wall_ratio_engine_rti_to_ipopt(self) -> float | None:
        """The engine's median RTI step over IPOPT's."""
        return self._to_ipopt(Solver.ENGINE_RTI)

    def _to_ipopt(self, solver: Solver) -> float | None:
        if Solver.IPOPT not in self.runs:
            return None
        return self.runs[solver].wall_ms.median / self.runs[Solver.IPOPT].wall_ms.median


@dataclass(frozen=True)
class _Run:
    trajectory: str
    N: int
    solver: Solver


def plan(config: BenchConfig) -> list[Work]:
    """Every (case, solver) closed loop; the CasADi ones only where CasADi imports."""
    size = config.size(QUICK, FULL)
    solvers = list(Solver) if casadi_available() else [Solver.ENGINE, Solver.ENGINE_RTI]
    kinds = {Solver.ENGINE: "nmpc condensed", Solver.ENGINE_RTI: "nmpc condensed rti",
             Solver.IPOPT: "casadi ipopt", Solver.SQPMETHOD: "casadi sqpmethod"}
    return [loop_work(f"{trajectory} N={N} {solver.value}", _Run(trajectory, N, solver),
                      size.steps, kinds[solver], N,
                      NLPSOL_MS if solver in (Solver.IPOPT, Solver.SQPMETHOD) else 0.0)
            for N in size.horizons for trajectory in TRAJECTORIES for solver in solvers]


def skipped() -> str | None:
    """Why the CasADi peers are skipped, or None when they run."""
    if casadi_available():
        return None
    return ("CasADi is not installed, so the peers (IPOPT, sqpmethod) are skipped; add them "
            "with: python -m pip install -e '.[bench]'")


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> list[PeerCase]:
    """Run the planned closed loops; one :class:`PeerCase` per case and horizon."""
    loops: dict[tuple[str, int], dict[Solver, Loop]] = {}
    for work in works:
        run: _Run = work.spec
        with progress.doing(work) as tick:
            loops.setdefault((run.trajectory, run.N), {})[run.solver] = _loop(run, work.steps,
                                                                               tick)
    return [_case(trajectory, N, by_solver) for (trajectory, N), by_solver in loops.items()]


def _loop(run: _Run, steps: int, tick) -> Loop:
    if run.solver in (Solver.ENGINE, Solver.ENGINE_RTI):
        return closed_loop(engine(run.N, rti=run.solver is Solver.ENGINE_RTI), run.trajectory,
                           steps, run.N, tick)
    if run.solver is Solver.IPOPT:
        return closed_loop(casadi(run.N, "ipopt"), run.trajectory, steps, run.N, tick)
    with silenced():  # its OSQP prints every failed QP's matrices
        return closed_loop(casadi(run.N, "sqpmethod"), run.trajectory, steps, run.N, tick)


def _case(trajectory: str, N: int, loops: dict[Solver, Loop]) -> PeerCase:
    ipopt = loops.get(Solver.IPOPT)
    gap = None if ipopt is None else loops[Solver.ENGINE].max_gap_N(ipopt)
    return PeerCase(trajectory, N, {s: loop.summary() for s, loop in loops.items()}, gap)
