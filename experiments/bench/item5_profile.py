"""Item 5: where the time of an NMPC and an mDMPC step goes (N = 5, Case I).

Each step's phases are the differences of the solvers' phase timers
(:meth:`sqpmpc.SQPSolver.track_phases`, :class:`sqpmpc.sqp.Timings`: the same keys on both
paths) across it; each phase's figure is its median over the steps, and the controller's
part is the step's wall time less its solves. OSQP's own timers split its update and solve
off the QP's time; the rest of a solve is the engine's: the model, condensing, the
decisions and the line search, and the Python around the solver's drivers.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum

import numpy as np

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import MDMPC, NMPC

from .config import BenchConfig, Size
from .loop import DT, X0
from .progress import Progress, Work, loop_work
from .stats import Spread

QUICK, FULL = Size(30, (5,)), Size(300, (5,))
#: the solver timers' keys that a step's phases are made of
TIMERS = ("total", "qp", "qp_update", "qp_solve", "engine")


class Phase(Enum):
    """A part of a controller step."""

    QP_UPDATE = "qp_update"  #: OSQP's timer: scaling, refactorization
    QP_SOLVE = "qp_solve"  #: OSQP's timer: ADMM
    QP_HANDOVER = "qp_handover"  #: the QPs' time but OSQP's: their data in, answers out
    #: model, condensing, decisions, line search, the drivers' Python; NMPC's reference
    #: lookup too where its reference has a compiled one (it runs in the solve's call)
    ENGINE = "engine"
    CONTROLLER = "controller"  #: Python lookups, warm start, assumed trajectories, contraction


@dataclass(frozen=True)
class Profile:
    """One controller's step by phase."""

    controller: str  #: nmpc or mdmpc
    compiled: bool  #: the compiled SQP path, or the Python loop
    N: int
    wall_step_ms: Spread
    wall_phase_median_ms: dict[Phase, float]  #: each phase's median over the steps


#: (controller, compiled) of each profile
PROFILES = (("nmpc", True), ("nmpc", False), ("mdmpc", True))


def plan(config: BenchConfig) -> list[Work]:
    """The three profiles."""
    size = config.size(QUICK, FULL)
    kinds = {("nmpc", True): "nmpc condensed", ("nmpc", False): "nmpc condensed python",
             ("mdmpc", True): "mdmpc"}
    return [loop_work(f"{c}{'' if compiled else ' Python loop'} N={N}", (c, compiled, N),
                      size.steps, kinds[c, compiled], N)
            for c, compiled in PROFILES for N in size.horizons]


def measure(config: BenchConfig, works: list[Work], progress: Progress) -> list[Profile]:
    """Run the planned steps."""
    out = []
    for work in works:
        with progress.doing(work) as tick:
            controller, compiled, N = work.spec
            out.append(_profile(controller, compiled, N, work.steps, tick))
    return out


def _profile(controller: str, compiled: bool, N: int, steps: int, tick) -> Profile:
    reference = FalconReference(trajectory_by_name("sine"), FALCON, steps * DT + 2)
    law = Backstepping(reference)
    ctrl: NMPC | MDMPC
    if controller == "nmpc":
        ctrl = NMPC(FalconVehicle(), reference, horizon=N, law=law, compiled=compiled)
        solvers = [ctrl.solver]
    else:
        ctrl = MDMPC(FalconVehicle(), reference, law=law, horizon=N)
        solvers = [p.solver for p in ctrl.problems(N)]
    ctrl.command(0.0, X0)  # untimed: the first update (and mDMPC's initialization)
    x = step(X0, ctrl.command(0.0, X0).tau)
    totals = [solver.track_phases() for solver in solvers]
    step_ms, phases = [], []
    for k in range(1, steps + 1):  # not simulate(): it would reset the warm controller
        before = _summed(totals)
        start = time.perf_counter()
        cmd = ctrl.command(k * DT, x)
        seconds = time.perf_counter() - start
        after = _summed(totals)
        step_ms.append(seconds * 1e3)
        phases.append(phases_ms({key: after[key] - before[key] for key in TIMERS}, seconds))
        x = step(x, cmd.tau)
        tick(1)
    return Profile(controller, compiled, N, Spread.of(step_ms),
                   {p: float(np.median([s[p] for s in phases])) for p in phases[0]})


def _summed(totals: list[dict[str, float]]) -> dict[str, float]:
    return {key: sum(total.get(key, 0.0) for total in totals) for key in TIMERS}


def phases_ms(timers: dict[str, float], step_s: float) -> dict[Phase, float]:
    """A step's phases (ms) from its solver timers (s) and its wall time (s), on either path."""
    ms = {key: seconds * 1e3 for key, seconds in timers.items()}
    return {Phase.QP_UPDATE: ms["qp_update"], Phase.QP_SOLVE: ms["qp_solve"],
            Phase.QP_HANDOVER: ms["qp"] - ms["qp_update"] - ms["qp_solve"],
            Phase.ENGINE: ms["engine"], Phase.CONTROLLER: step_s * 1e3 - ms["total"]}
