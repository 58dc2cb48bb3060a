"""The closed loops of the bench: one around any solver (the engine's or a peer's), Case I runs.

The peers (IPOPT, acados, ...) are solvers, not sqpmpc controllers, so :func:`closed_loop`
runs them all alike rather than :func:`sqpmpc.simulation.simulate`. Every solver has
solved once, untimed, before its first timed step (see :mod:`.solvers`): no statistic
includes a compile or a cache load.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from models.falcon import B_PINV, FALCON, B, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers.base import shift
from sqpmpc.simulation import SimulationResult

from ..results import summarize
from ..runs import COORDINATION_FIELDS, DISTRIBUTED, RunConfig, run
from .config import BenchConfig
from .stats import Spread, spread_if_reported

#: x(0) of Section 5.1
X0 = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
#: the sampling period delta (s)
DT = 0.1
#: the thrust limit (N)
THRUST_LIMIT = FalconVehicle().thrust_limit


@dataclass(frozen=True)
class Outcome:
    """One solve of a closed-loop step, as a solver reports it."""

    U: np.ndarray  #: the thrust sequence (N, 4) (N)
    usable: bool  #: whether the solver calls it usable
    sqp_iter: int | None = None  #: SQP iterations (IPOPT's: interior-point); None: not reported
    qp_iter: int | None = None  #: QP iterations, summed; None: not reported
    qp_update_s: float = 0.0  #: OSQP's own timer: its update (scaling, refactorization)
    qp_solve_s: float = 0.0  #: OSQP's own timer: its solve
    own_s: float | None = None  #: the solver's own time (acados' time_tot), if it has one


#: ``solve(t, x, U_warm)`` of one closed-loop step
Solve = Callable[[float, np.ndarray, np.ndarray], Outcome]
#: builds a solver for a reference, untimed, and returns its :data:`Solve`
MakeSolve = Callable[[FalconReference], Solve]


@dataclass(frozen=True)
class SolverRun:
    """One solver's closed loop: its time per step, tracking and iterations."""

    wall_ms: Spread  #: the whole step from Python (ms)
    position_rmse_m: float
    failures: int  #: steps whose solution was unusable or out of bounds
    max_abs_thrust_N: float
    #: the NLP solver's iterations per step (SQP, or IPOPT's); None: not reported
    sqp_iter: Spread | None
    qp_iter: Spread | None  #: per step, summed over its QPs; None: not reported
    wall_own_ms: Spread | None = None  #: the solver's own time per step, if it reports one


@dataclass(frozen=True)
class Loop:
    """A closed loop's record in the run: its steps' times, outcomes and first inputs."""

    wall_ms: np.ndarray
    outcomes: list[Outcome]
    first_inputs: np.ndarray  #: (steps, 4): the applied first thrusts (N)
    position_rmse_m: float
    failures: int
    max_abs_thrust_N: float
    #: ||p - p_d|| (m) after each step, at t = 0.1, ..., steps * 0.1 s
    position_error_m: np.ndarray

    def summary(self) -> SolverRun:
        """The run's row."""
        own = [o.own_s for o in self.outcomes]
        return SolverRun(
            Spread.of(self.wall_ms), self.position_rmse_m, self.failures, self.max_abs_thrust_N,
            spread_if_reported(o.sqp_iter for o in self.outcomes),
            spread_if_reported(o.qp_iter for o in self.outcomes),
            None if None in own else Spread.of(np.array(own, dtype=float) * 1e3))

    def max_gap_N(self, other: Loop, from_step: int = 0) -> float:
        """The largest distance of a first thrust from ``other``'s at the same step (N).

        Over the steps from ``from_step`` on.
        """
        return float(np.max(np.abs(self.first_inputs[from_step:]
                                   - other.first_inputs[from_step:])))


def closed_loop(make_solve: MakeSolve, trajectory: str, steps: int, horizon: int,
                tick: Callable[[int], None] | None = None) -> Loop:
    """``steps`` steps on the nominal Euler plant from x(0), timing each solve.

    The warm start is the shifted previous solution. A failed or out-of-bounds solution
    is counted and replaced by the shifted previous one.
    """
    reference = FalconReference(trajectory_by_name(trajectory), FALCON, steps * DT + 2)
    solve = make_solve(reference)
    x = X0.copy()
    U = np.clip(reference.forces(np.arange(horizon) * DT) @ B_PINV.T, -THRUST_LIMIT,
                THRUST_LIMIT)
    times, outcomes, errors, first = [], [], [], []
    failures, max_thrust = 0, 0.0
    for k in range(steps):
        start = time.perf_counter()
        outcome = solve(k * DT, x, U)
        times.append((time.perf_counter() - start) * 1e3)
        outcomes.append(outcome)
        U_new = outcome.U
        if not _acceptable(outcome):
            failures += 1
            max_thrust = max(max_thrust, float(np.max(np.abs(np.nan_to_num(U_new, nan=0.0)))))
            U_new = shift(U)
        max_thrust = max(max_thrust, float(np.max(np.abs(U_new[0]))))
        first.append(U_new[0].copy())
        x = step(x, B @ np.clip(U_new[0], -THRUST_LIMIT, THRUST_LIMIT))
        U = shift(U_new)
        p_d = reference.states(np.array([(k + 1) * DT]))[0]
        errors.append(np.hypot(x[0] - p_d[0], x[1] - p_d[1]))
        if tick is not None:
            tick(1)
    rmse = float(np.sqrt(np.mean(np.square(errors))))
    return Loop(np.array(times), outcomes, np.array(first), rmse, failures, max_thrust,
                np.array(errors))


def _acceptable(outcome: Outcome) -> bool:
    U = outcome.U
    return bool(outcome.usable and np.all(np.isfinite(U))
                and np.max(np.abs(U)) <= THRUST_LIMIT + 1e-6)


def case_i(config: BenchConfig, controller: str, N: int, steps: int,
           tick: Callable[[int], None] | None = None, **options) -> SimulationResult:
    """A Case I closed loop of an sqpmpc controller (:func:`experiments.runs.run`).

    ``run`` has the controller compute one command before step 0 and reset, so no step
    pays for a compile; mDMPC and rDMPC take the bench's contraction, rDMPC its clock,
    the distributed controllers its coordination and network (``options`` override them).
    """
    network = ({name: getattr(config, name) for name in COORDINATION_FIELDS}
               if controller in DISTRIBUTED else {})
    return run(RunConfig(controller=controller, trajectory="sine", horizon=N, steps=steps,
                         contraction=config.contraction, clock=config.clock,
                         **{**network, **options}),
               progress=tick)


def position_rmse_m(result: SimulationResult) -> float:
    """The run's position RMSE (m), as summary.json has it."""
    return float(summarize(result)["position_rmse"])


def after_the_first(result: SimulationResult) -> list:
    """The run's steps after the first: the distributed controllers' first also solves (7)."""
    return list(result.stats[1:])
