"""Distributed NMPC: DMPC (Algorithm 1), mDMPC (Algorithm 2) and rDMPC (Algorithm 3).

A distributed controller is a partition of the vehicle into subsystems, each owning some
states and one generalized thrust (the vehicle supplies it); the thrusts it does not own
enter its prediction through the assumed trajectories of (16).
"""

from __future__ import annotations

import itertools
import os
import time
from abc import ABC, abstractmethod
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from .. import closed_loop
from ..clock import Clock, WallClock, make_clock
from ..errors import BackendError, InvalidParameterError, unknown_name
from ..iteration_qp import DEFAULT_FORMULATION
from ..ocp import OCP
from ..qp import QPBackend
from ..sqp import SQPResult, SQPSettings, SQPSolver, SQPStatus
from ..validation import measurement, positive_float, positive_int
from ..vehicle import LyapunovDesign, Reference, Subsystem, Vehicle
from .base import Command, SafeCommand, StepStats, SubproblemStats, shift
from .communication import Communication, Network
from .coordination import (
    CentralizedCost,
    Coordination,
    reference_with_terms,
    sensitivity,
    subsystem_weights,
)
from .nmpc import NMPC, controller_settings, subproblem_stats
from .status import OK, RELAXED, Fallback, StepStatus, fallback

#: Below this |c_i| a contraction condition carries no information on the subsystem's input.
CONTRACTION_DEGENERATE = 1e-12
CONTRACTION_TOL = 1e-9  #: relative slack when a stored sequence is checked against (18d)-(20d)


class _Subproblem:
    """The OCP of one subsystem, set up once per horizon."""

    def __init__(self, vehicle: Vehicle, sub: Subsystem, horizon: int,
                 backend, settings, formulation: str, hessian: str,
                 clock: Clock | None, proximal: float = 0.0,
                 centralized_weights: bool = False) -> None:
        idx = np.asarray(sub.states)
        self.sub = sub
        self.idx = idx
        #: the cost's (Q_j, P_j): the subsystem's own rows of (8), or J's on its states
        self.weights = subsystem_weights(vehicle, sub, centralized_weights)
        Q, P = self.weights
        self.ocp = OCP(vehicle.subsystem_dynamics(sub), horizon, Q,
                       np.array([[vehicle.r_weight + proximal]]), P,
                       np.array([-vehicle.force_limit]), np.array([vehicle.force_limit]))
        self.solver = SQPSolver(self.ocp, backend, settings, formulation, hessian)
        self.solver.clock = clock


@dataclass(frozen=True)
class AssumedThrusts:
    """The assumed generalized thrusts of (16), carried from one step to the next.

    What each subsystem reads of the others' plans is the network's
    (:mod:`.communication`): the ideal network reads ``current``.
    """

    current: np.ndarray  #: tau_hat, (N, n_force): the shifted last solution

    def fit(self, horizon: int) -> AssumedThrusts:
        """Truncated or extended (repeating the last stage) to N stages."""
        return AssumedThrusts(fitted(self.current, horizon))


def fitted(tau: np.ndarray, horizon: int) -> np.ndarray:
    """``tau`` (N, ...) truncated or extended, repeating its last stage, to ``horizon``."""
    if tau.shape[0] >= horizon:
        return tau[:horizon].copy()
    return np.concatenate([tau, np.repeat(tau[-1:], horizon - tau.shape[0], axis=0)])


@dataclass(frozen=True)
class StepRecord:
    """What one distributed step computed, for inspection: nothing reads it to decide."""

    assumed_states: tuple[np.ndarray, ...] = ()  #: X_hat of each subsystem solved
    #: mDMPC: per subsystem, (c_i, bound, relaxed) of the paper's row or
    #: (lower, upper, relaxed) of the sampled interval
    contraction: tuple[tuple[float, float, bool], ...] = ()
    solution: np.ndarray | None = None  #: tau* (N, n_force), when it was applied


class _Job(NamedTuple):
    """One subproblem solve of a step."""

    prob: _Subproblem
    x: np.ndarray
    x_ref: np.ndarray
    tau_hat: np.ndarray  #: the assumed thrusts this subsystem sees
    X_hat: np.ndarray  #: the assumed states under them
    u_ref: np.ndarray | None  #: the cost's reference input (mDMPC: F_d)
    #: (lb, ub) (N, 1): the box with mDMPC's contraction interval on F(0); None: the box
    bounds: tuple[np.ndarray, np.ndarray] | None
    U0: np.ndarray  #: initial guess
    max_iter: int | None


class _Solved(NamedTuple):
    """A step's subproblem solutions and what they took."""

    tau_star: np.ndarray  #: (N, n_force)
    subproblems: list[SubproblemStats]
    failures: list[Fallback]  #: a reason per failed subproblem
    relaxed: bool  #: a contraction condition was relaxed
    section_ms: float  #: wall time of the solves
    assumed_states: tuple[np.ndarray, ...]  #: for the StepRecord
    contraction: tuple[tuple[float, float, bool], ...] = ()
    passes: int = 1  #: the coordination's passes done
    rounds: int = 1  #: communication rounds: one per pass, one per solve in sequence
    ideal_ms: float = 0.0  #: ideal-parallel time: each pass's slowest solve, or all in sequence
    gap: dict[str, float] | None = None  #: with ``diagnose_gap``: :meth:`_Distributed.gap`


class _Draft(NamedTuple):
    """A step's command before its statistics are built."""

    thrusts: np.ndarray
    forces: np.ndarray | None  #: the computed generalized thrust, None after a fallback
    computed: np.ndarray | None  #: thrusts computed but replaced, for the pre-clip record
    status: StepStatus
    solved: _Solved
    start: float  #: time.perf_counter() at the step's start


class StepDeadline:
    """When a step stops on a clock: between its subproblems, and between SQP iterations.

    ``at = inf`` (:data:`NO_DEADLINE`) never stops and never reads the clock. The stops
    of the step, subproblems left unsolved and solves ended at the deadline, are counted
    in :attr:`stops`.
    """

    def __init__(self, clock: Clock | None, at: float = np.inf) -> None:
        self.clock = clock
        self.at = at  #: the stop time on ``clock`` (s)
        self.stops = 0

    def passed(self) -> bool:
        """Whether the time is up before the next subproblem (a stop, counted)."""
        if self.at == np.inf:  # no stop: leave the clock alone
            return False
        assert self.clock is not None
        if self.clock.now() >= self.at:
            self.stops += 1
            return True
        return False

    def in_solve(self) -> float | None:
        """The deadline of an SQP solve: ``at`` on a clock the engine reads, else None."""
        clock = self.clock
        reads = clock is not None and (clock.model is not None or isinstance(clock, WallClock))
        return self.at if reads and np.isfinite(self.at) else None

    def count(self, result: SQPResult | None) -> None:
        """Count a solve that ended at the deadline."""
        if result is not None and result.status is SQPStatus.DEADLINE:
            self.stops += 1


#: The deadline of a step that has none.
NO_DEADLINE = StepDeadline(None)


class _Step(NamedTuple):
    """One step's data, as its subproblems see them."""

    t: float
    x: np.ndarray
    times: np.ndarray  #: t_k of the horizon's stages, N + 1
    x_ref: np.ndarray
    probs: list[_Subproblem]
    max_iter: int | None  #: i_SQP,max of this step; None: the settings'
    assumed: AssumedThrusts
    deadline: StepDeadline
    #: each subsystem's assumed thrusts (N, n_force), as the network delivered them
    views: list[np.ndarray] | None = None


@dataclass
class _PassLog:
    """What the passes of one step have computed so far."""

    plan: np.ndarray  #: each subsystem's latest plan in its own column (N, n_force)
    views: list[np.ndarray]  #: each subsystem's assumed thrusts, as the network delivered
    first: np.ndarray | None  #: mDMPC: the first inputs of the contraction's sequence
    subs: list[SubproblemStats] = field(default_factory=list)
    failures: list[Fallback] = field(default_factory=list)
    states: list[np.ndarray] = field(default_factory=list)  #: the first pass's X_hat
    contraction: list[tuple[float, float, bool]] = field(default_factory=list)
    relaxed: bool = False
    passes: int = 0
    rounds: int = 0
    ideal_ms: float = 0.0


class _Distributed(ABC):
    """What DMPC, mDMPC and rDMPC share: the subproblems, step 1, a step and its command.

    Each controller defines :meth:`_coordinate`, how a step's subproblems are solved:
    independently (DMPC) or in sequence (mDMPC, rDMPC). ``assumed`` holds the assumed
    thrusts between steps; ``last_step`` records what the last step computed.
    """

    name: str

    def __init__(self, vehicle: Vehicle, reference: Reference, *, horizon: int,
                 law: LyapunovDesign | None, backend: str | QPBackend,
                 settings: SQPSettings | None, formulation: str, hessian: str,
                 clock: str | Clock | None, coordination: str | Coordination,
                 passes: int = 1, tolerance: float | None = None, damping: float = 1.0,
                 communication: Communication | None = None,
                 diagnose_gap: bool = False, proximal: float = 0.0) -> None:
        self.vehicle = vehicle
        if isinstance(coordination, Coordination):
            self.coordination = coordination
        else:
            self.coordination = Coordination(coordination, passes, tolerance, damping, proximal)
        self.communication = communication or Communication()
        self.network = Network(self.communication, len(vehicle.subsystems),
                               tuple(sub.input for sub in vehicle.subsystems))
        #: each step also solves the centralized problem and records the gap (:meth:`gap`)
        self.diagnose_gap = bool(diagnose_gap)
        self._central: dict[int, CentralizedCost] = {}
        self._optimum: np.ndarray | None = None  #: the last step's F*, for a warm start
        self.clock: Clock | None = None if clock is None else make_clock(clock)
        self.hessian = hessian
        self.reference = reference
        self.horizon = positive_int(horizon, "horizon N")
        self.backend = backend
        self.settings = controller_settings(settings)
        self.law = law
        self.formulation = formulation
        self.safe = SafeCommand(vehicle, law)
        self._problems: dict[int, list[_Subproblem]] = {}
        self._init: dict[int, NMPC] = {}
        self._pool: ThreadPoolExecutor | None = None  #: DMPC's workers, with parallel=True
        self.workers = 0  #: worker threads beside the caller's
        self.assumed: AssumedThrusts | None = None  #: None until step 1 solves (7)
        self.last_step = StepRecord()

    def close(self) -> None:
        """Stop the worker threads of ``parallel=True`` (idempotent)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True)
            self._pool = None

    def __enter__(self) -> _Distributed:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- structure --------------------------------------------------------------------
    def problems(self, horizon: int) -> list[_Subproblem]:
        """The subproblems for horizon N, built on first use."""
        if horizon not in self._problems:
            self._problems[horizon] = [
                _Subproblem(self.vehicle, sub, horizon, self.backend, self.settings,
                            self.formulation, self.hessian, self.clock,
                            self.coordination.proximal, self.coordination.centralized_weights)
                for sub in self.vehicle.subsystems]
        return self._problems[horizon]

    def centralized(self, horizon: int) -> NMPC:
        """Step 1: the centralized problem (7) that initializes the assumed thrusts."""
        if horizon not in self._init:
            self._init[horizon] = NMPC(self.vehicle, self.reference, horizon=horizon,
                                       law=self.law, backend=self.backend,
                                       settings=self.settings, formulation=self.formulation)
            self._init[horizon].solver.clock = self.clock
        return self._init[horizon]

    def reset(self) -> None:
        """Back to the state of construction: the next step solves (7) again, fresh QPs."""
        self.assumed = None
        self.network.reset()
        self._optimum = None
        for central in self._central.values():
            central.reset()
        self.last_step = StepRecord()
        for problems in self._problems.values():
            for prob in problems:
                prob.solver.reset()
        for nmpc in self._init.values():
            nmpc.reset()

    # -- one step ---------------------------------------------------------------------
    def _initialize(self, t: float, x: np.ndarray, horizon: int) -> AssumedThrusts:
        nmpc = self.centralized(horizon)
        try:  # from B+ tau_d, the thrusts that hold the reference
            result = nmpc.plan(t, x, nmpc.initial_guess(t))
            thrusts = result.U if result.status.usable else nmpc.initial_guess(t)
        except BackendError:  # the assumed thrusts then start from B+ tau_d
            thrusts = nmpc.initial_guess(t)
        return AssumedThrusts(self.vehicle.generalize(thrusts))

    def solve_subproblem(self, prob: _Subproblem, x: np.ndarray, x_ref: np.ndarray,
                         tau_hat: np.ndarray) -> np.ndarray | None:
        """One subproblem of (13)-(15) against the assumed thrusts ``tau_hat`` (N, n_force).

        Its assumed states integrate ``tau_hat`` from ``x``, its guess is its own column.
        Returns the subsystem's thrust sequence, or None if the solve failed.
        """
        i = prob.sub.input
        job = _Job(prob, x, x_ref, tau_hat, self.vehicle.rollout(x, tau_hat), None, None,
                   tau_hat[:, i:i + 1], None)
        return self._solve(job)[0]

    def _solve(self, job: _Job, deadline: float | None = None):
        prob = job.prob
        params = np.hstack([job.X_hat[:-1], job.tau_hat])
        start = time.perf_counter()
        try:
            result = prob.solver.solve(job.x[prob.idx], job.x_ref[:, prob.idx], job.u_ref,
                                       params, None, None, job.U0, job.max_iter, check=False,
                                       deadline=deadline, bounds=job.bounds)
        except BackendError:  # the backend's fault, not a bug: the subsystem's safe input
            result = None
        elapsed = (time.perf_counter() - start) * 1e3
        if result is None or not result.status.usable or not np.isfinite(result.U).all():
            return None, elapsed, result
        return result.U[:, 0], elapsed, result

    def command(self, t: float, x: np.ndarray) -> Command:
        """Steps 2-6 of the controller's algorithm (after step 1 at the first call)."""
        t, x = measurement(t, x, self.vehicle.nx)
        return self._finish(self._plan(t, x, self.horizon, None, NO_DEADLINE))

    # -- coordination -----------------------------------------------------------------
    @abstractmethod
    def _guess(self, step: _Step, i: int, view: np.ndarray) -> np.ndarray:
        """Subsystem ``i``'s first-pass initial guess (N, 1) from its assumed thrusts."""

    def _reference_input(self, step: _Step, i: int) -> np.ndarray | None:
        """The cost's reference input of subsystem ``i`` (N, 1), None for 0 (DMPC)."""
        return None

    def _box(self, step: _Step, i: int, first: np.ndarray | None):
        """``(bounds, relaxed, record)`` of subsystem ``i``'s solve: DMPC's the plain box."""
        return None, False, None

    def _unsolved(self, U0: np.ndarray, own: np.ndarray) -> np.ndarray:
        """The force of a subproblem without a solution: its own latest plan (16)."""
        return own

    def _job(self, step: _Step, prob: _Subproblem, view, X_hat, U0, first) -> tuple:
        """``(job, relaxed, record)``: a solve of ``prob`` against the assumed ``view``."""
        i = prob.sub.input
        co = self.coordination
        g = None
        if co.sensitivity:
            g = sensitivity(self.central_cost(step.times.size - 1), prob.sub,
                            prob.solver.ocp.dynamics, step.x, step.x_ref, view, X_hat,
                            prob.weights)
        u_ref = reference_with_terms(self._reference_input(step, i), self.vehicle.r_weight, g,
                                     co.proximal, view[:, i])
        bounds, relaxed, record = self._box(step, i, first)
        job = _Job(prob, step.x, step.x_ref, view, X_hat, u_ref, bounds, U0, step.max_iter)
        return job, relaxed, record

    def _coordinate(self, step: _Step) -> _Solved:
        """Steps 3-4: the passes of this controller's coordination over the subproblems.

        Each pass solves every subproblem once, in Jacobi or Gauss-Seidel order; its plans
        go to the others over the network. Stops after ``passes``, at the tolerance, or at
        the step's deadline (the plan so far stands).
        """
        co = self.coordination
        assert step.views is not None
        log = _PassLog(step.assumed.current.copy(), [view.copy() for view in step.views],
                       self._first(step))
        start = time.perf_counter()
        for p in range(co.passes):
            before = log.plan.copy()
            stopped = (self._parallel_pass if co.parallel else self._sequential_pass)(step, log, p)
            log.passes += 1
            if stopped or (co.tolerance is not None
                           and np.abs(log.plan - before).max() <= co.tolerance):
                break
        return _Solved(log.plan, log.subs, log.failures, log.relaxed,
                       (time.perf_counter() - start) * 1e3, tuple(log.states),
                       tuple(log.contraction), log.passes, log.rounds, log.ideal_ms)

    def _first(self, step: _Step) -> np.ndarray | None:
        """mDMPC's first inputs of the contraction's sequence (h at the start); DMPC: None."""
        return None

    def _take(self, log: _PassLog, p: int, prob: _Subproblem, U0, outcome, relaxed: bool):
        """Record a solve's outcome and its force, damped, in the plan (not yet sent)."""
        F, elapsed, result = outcome
        i = prob.sub.input
        reason = self._reason(result)
        log.subs.append(self._stats(prob, result, elapsed, relaxed, reason))
        if F is None:
            if p == 0:
                log.failures.append(reason)
            F = self._unsolved(U0, log.plan[:, i]) if p == 0 else log.plan[:, i]
        w = self.coordination.damping
        if w != 1.0:  # from the guess: mDMPC's meets its contraction, so the blend does
            F = U0[:, 0] + w * (F - U0[:, 0])
        log.plan[:, i] = F
        if log.first is not None:
            log.first[i] = F[0]
        return elapsed

    def _guess_of(self, step: _Step, log: _PassLog, p: int, i: int) -> np.ndarray:
        """A pass's initial guess: the controller's on the first pass, then the plan so far."""
        if p == 0:
            return self._guess(step, i, log.views[i])
        return log.plan[:, i:i + 1].copy()

    def _parallel_pass(self, step: _Step, log: _PassLog, p: int) -> bool:
        """One Jacobi-order pass: every subproblem against the views of the pass before."""
        jobs, boxes = [], []
        shared = None
        if all(np.array_equal(view, log.views[0]) for view in log.views):
            shared = self.vehicle.rollout(step.x, log.views[0])
        for j, prob in enumerate(step.probs):
            view = log.views[j]
            X_hat = shared if shared is not None else self.vehicle.rollout(step.x, view)
            job, relaxed, record = self._job(step, prob, view, X_hat,
                                             self._guess_of(step, log, p, prob.sub.input),
                                             log.first)
            jobs.append(job)
            boxes.append((relaxed, record))
        if step.deadline.passed():
            if p == 0:
                for job, (relaxed, record) in zip(jobs, boxes, strict=True):
                    i = job.prob.sub.input
                    log.subs.append(self._stats(job.prob, None, 0.0, relaxed, Fallback.DEADLINE))
                    log.failures.append(Fallback.DEADLINE)
                    self._take_unsolved(log, i, self._unsolved(job.U0, log.plan[:, i]),
                                        relaxed, record)
            return True
        outcomes = self._concurrently(jobs) if self._pool is not None else [
            self._solve(job, step.deadline.in_solve()) for job in jobs]
        slowest = 0.0
        for job, outcome, (relaxed, record) in zip(jobs, outcomes, boxes, strict=True):
            step.deadline.count(outcome[2])
            slowest = max(slowest, self._take(log, p, job.prob, job.U0, outcome, relaxed))
            self._note(log, p, job.X_hat, relaxed, record)
        for j, prob in enumerate(step.probs):
            self.network.exchange(log.views, j, log.plan[:, prob.sub.input].copy())
        log.rounds += 1
        log.ideal_ms += slowest
        return False

    def _sequential_pass(self, step: _Step, log: _PassLog, p: int) -> bool:
        """One Gauss-Seidel pass: each subproblem against the plans solved before it."""
        for j, prob in enumerate(step.probs):
            i = prob.sub.input
            U0 = self._guess_of(step, log, p, i)
            if step.deadline.passed():
                if p > 0:
                    return True
                log.subs.append(self._stats(prob, None, 0.0, False, Fallback.DEADLINE))
                log.failures.append(Fallback.DEADLINE)
                _, relaxed, record = self._box(step, i, log.first)
                self._take_unsolved(log, i, self._unsolved(U0, log.plan[:, i]), relaxed, record)
                continue
            X_hat = self.vehicle.rollout(step.x, log.views[j])
            job, relaxed, record = self._job(step, prob, log.views[j], X_hat, U0, log.first)
            outcome = self._solve(job, step.deadline.in_solve())
            step.deadline.count(outcome[2])
            log.ideal_ms += self._take(log, p, prob, U0, outcome, relaxed)
            self._note(log, p, X_hat, relaxed, record)
            self.network.exchange(log.views, j, log.plan[:, i].copy())
            log.rounds += 1
        return False

    def _take_unsolved(self, log: _PassLog, i: int, F, relaxed: bool, record) -> None:
        log.plan[:, i] = F
        if log.first is not None:
            log.first[i] = F[0]
        log.relaxed |= relaxed
        if record is not None:
            log.contraction.append(record)
        for view in log.views:
            view[:, i] = F

    @staticmethod
    def _note(log: _PassLog, p: int, X_hat, relaxed: bool, record) -> None:
        """The first pass's assumed states and contraction records, any pass's relaxation."""
        log.relaxed |= relaxed
        if p == 0:
            log.states.append(X_hat)
            if record is not None:
                log.contraction.append(record)

    def _concurrently(self, jobs: list[_Job]) -> list:
        """Solve ``jobs`` on the calling thread and the workers, each job once, in any order."""
        assert self._pool is not None
        outcomes: list = [None] * len(jobs)
        claims = itertools.count()  # next() on a count is atomic under the GIL

        def drain() -> None:
            while (i := next(claims)) < len(jobs):
                outcomes[i] = self._solve(jobs[i])

        futures = [self._pool.submit(drain) for _ in range(self.workers)]
        drain()
        for future in futures:
            future.result()  # re-raises a worker's exception here
        return outcomes

    # -- the gap to the centralized optimum -----------------------------------------------
    def central_cost(self, horizon: int) -> CentralizedCost:
        """The centralized problem of the coordination and the gap, for horizon N."""
        if horizon not in self._central:
            self._central[horizon] = CentralizedCost(self.vehicle, horizon)
        return self._central[horizon]

    def gap(self, t: float, x, times, x_ref, plan: np.ndarray) -> dict[str, float]:
        """The distributed ``plan`` against the centralized optimum F* at the same state.

        ``gap_cost_rel``: (J(plan) - J(F*)) / J(F*) in the centralized cost of
        :class:`~.coordination.CentralizedCost` (with mDMPC's F_d as its reference input);
        ``gap_first_input``: max_i |F_i(0) - F_i*(0)| (N). F* is the better of the solves
        from the plan and from the last step's F*, shifted.
        """
        horizon = plan.shape[0]
        central = self.central_cost(horizon)
        u_ref = self.reference_forces(times)
        limit = self.vehicle.force_limit
        starts = [np.clip(plan, -limit, limit)]
        if self._optimum is not None and self._optimum.shape == plan.shape:
            starts.append(shift(self._optimum))
        best, best_cost = None, np.inf
        for U0 in starts:
            F, _ = central.optimum(x, x_ref, u_ref, U0, self.backend
                                   if isinstance(self.backend, str) else self.backend.name)
            cost = central.value(x, F, x_ref, u_ref)
            if np.isfinite(cost) and cost < best_cost:
                best, best_cost = F, cost
        if best is None:
            return {"gap_cost_rel": np.nan, "gap_first_input": np.nan}
        self._optimum = best
        cost = central.value(x, plan, x_ref, u_ref)
        return {"gap_cost_rel": (cost - best_cost) / best_cost,
                "gap_first_input": float(np.abs(plan[0] - best[0]).max())}

    def reference_forces(self, times) -> np.ndarray | None:
        """The subproblems' reference input over the horizon: None (0) for DMPC."""
        return None

    def _plan(self, t, x, horizon, max_iter, deadline: StepDeadline) -> _Draft:
        """Steps 2-5: the subproblems, the command, the next assumed thrusts."""
        start = time.perf_counter()
        # an assumed plan set from outside, before any step, is the network's initial plan
        fresh = self.assumed is None or not self.network.started
        if self.assumed is None:
            self.assumed = self._initialize(t, x, horizon)
        elif self.assumed.current.shape[0] != horizon:
            self.assumed = self.assumed.fit(horizon)
            self.network.fit(lambda tau: fitted(tau, horizon))
        views = self.network.next_step(self.assumed.current, fresh)
        probs = self.problems(horizon)
        times = t + np.arange(horizon + 1) * self.vehicle.dt
        x_ref = self.reference.states(times, x)
        # A failed subproblem keeps its safe input (its shifted assumed thrust in DMPC, the
        # auxiliary law's first input in mDMPC, feasible by Theorem 1) and marks the step.
        solved = self._coordinate(_Step(t, x, times, x_ref, probs, max_iter, self.assumed,
                                        deadline, views))
        tau_star, failures = solved.tau_star, solved.failures
        thrusts = self.vehicle.allocate(tau_star[0])
        status = fallback(failures[0]) if failures else (RELAXED if solved.relaxed else OK)
        forces: np.ndarray | None = tau_star[0]  # the computed generalized thrust
        computed = None
        if not np.isfinite(tau_star).all() or not self.safe.valid(thrusts):
            computed, forces = thrusts, None
            thrusts = self._safe_thrusts(t, x)
            status = fallback(failures[0] if failures else Fallback.THRUST_LIMIT)
            self.last_step = StepRecord(solved.assumed_states, solved.contraction)
        else:
            self.last_step = StepRecord(solved.assumed_states, solved.contraction, tau_star)
            self.assumed = AssumedThrusts(shift(tau_star))  # (16)
        if self.diagnose_gap:
            solved = solved._replace(gap=self.gap(t, x, times, x_ref, tau_star))
        return _Draft(thrusts, forces, computed, status, solved, start)

    def _finish(self, draft: _Draft, extra: dict[str, float] | None = None) -> Command:
        """The command of ``draft``, its statistics built once, with ``extra`` among them."""
        stats = self._stats_of_step(draft, extra)
        return self.safe.command(draft.thrusts, stats, draft.forces, self.vehicle.force_limit,
                                 draft.computed)

    def _stats_of_step(self, draft: _Draft, extra: dict[str, float] | None) -> StepStats:
        """The step's statistics: the subproblems' sums, the slowest one and the hand-off."""
        elapsed = (time.perf_counter() - draft.start) * 1e3
        solved = draft.solved
        subs = solved.subproblems
        slowest = max((s.solve_ms for s in subs), default=0.0)
        timing = {"parallel_wall_ms": slowest, "sequential_wall_ms": sum(s.solve_ms for s in subs),
                  "ideal_parallel_wall_ms": solved.ideal_ms,
                  "coordination_passes": float(solved.passes),
                  "communication_rounds": float(solved.rounds), **(solved.gap or {})}
        if self._pool is not None:
            timing["handoff_wall_ms"] = solved.section_ms - slowest
        return StepStats(status=draft.status, solve_ms=elapsed,
                         sqp_iter=sum(s.sqp_iter for s in subs),
                         qp_iter=sum(s.qp_iter for s in subs),
                         flops_measured=sum(s.flops_measured for s in subs),
                         flops_a_priori=sum(s.flops_a_priori for s in subs),
                         subproblems=tuple(subs), extra={**timing, **(extra or {})})

    # -- helpers ----------------------------------------------------------------------
    @staticmethod
    def _stats(prob, result: SQPResult | None, elapsed: float, relaxed: bool,
               unsolved: Fallback) -> SubproblemStats:
        """A subproblem's statistics; ``unsolved`` names why there is no result."""
        if result is None:
            return SubproblemStats(prob.sub.name, elapsed, 0, 0, unsolved, 0.0, 0.0, relaxed)
        return subproblem_stats(prob.sub.name, result, elapsed, relaxed)

    @staticmethod
    def _reason(result: SQPResult | None) -> Fallback:
        """Why a subproblem's solve gave no solution to apply (when it gave none)."""
        return Fallback.BACKEND_ERROR if result is None else Fallback.of(result.status)

    def _safe_thrusts(self, t, x) -> np.ndarray:
        """The shifted assumed thrusts if still valid, else the auxiliary law (and re-init)."""
        thrusts = self._keep(None if self.assumed is None else self.assumed.current)
        if thrusts is not None:
            return thrusts
        self.assumed = None
        return self.safe.auxiliary(t, x)

    def _keep(self, tau: np.ndarray | None) -> np.ndarray | None:
        """Apply the stored sequence ``tau`` if it is within the bounds.

        Returns its first thrusts and makes its shift the next assumed trajectory (16);
        None if it is not usable.
        """
        if tau is None or not closed_loop.valid_entry(np.ascontiguousarray(tau, np.float64),
                                                      self.vehicle.force_limit):
            return None
        thrusts = self.vehicle.allocate(tau[0])
        if not self.safe.valid(thrusts):
            return None
        self.assumed = AssumedThrusts(shift(tau))
        return thrusts


class DMPC(_Distributed):
    """Algorithm 1: the subproblems (13)-(15), independent within a step.

    Parameters
    ----------
    vehicle, reference
        Model and desired trajectory.
    horizon : int
        N.
    law : LyapunovDesign, optional
        Auxiliary law for the safe command.
    backend, settings
        QP backend and SQP settings for every subproblem.
    formulation : str
        QP formulation of every subproblem and of step 1 (see :class:`NMPC`).
    hessian : str
        Hessian of every subproblem's QPs (see :class:`NMPC`).
    coordination : {"jacobi", "gauss-seidel", "sensitivity"} or Coordination
        How the subproblems of a step are coordinated (:mod:`.coordination`); "jacobi",
        one pass, is Algorithm 1.
    passes, tolerance, damping
        The coordination's passes per sampling instant, the plan change (N) below which
        they stop early (None: never), and the damping w of each pass (1: none).
    communication : Communication, optional
        The links' latency K, jitter and loss (:mod:`.communication`); the default is
        the ideal network. ``Communication(latency=1)`` is Figs 11-12's "solution of its
        neighbors for the previous time".
    diagnose_gap : bool
        Each step also solves the centralized problem and records the gap (:meth:`gap`).
    parallel : bool
        Solve the subproblems concurrently: the calling thread and up to (cores - 1)
        worker threads draw them from one queue. The compiled SQP path releases the GIL,
        so the solves overlap; the result is the sequential one, bit for bit. Each step
        records ``handoff_wall_ms``, its wall time beyond the slowest subproblem.
    clock : {"cost", "wall"}, Clock or None
        The clock every solve is charged to (:mod:`sqpmpc.clock`); rDMPC decides by it,
        DMPC and mDMPC do not. None: the wall clock, nothing charged.

    ``assumed`` holds the assumed thrusts between steps; ``last_step`` records what the
    last step computed. Algorithm 1 has no deadline.
    """

    name = "dmpc"

    def __init__(self, vehicle: Vehicle, reference: Reference, *, horizon: int = 5,
                 law: LyapunovDesign | None = None, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = DEFAULT_FORMULATION,
                 hessian: str = "gauss-newton", coordination: str | Coordination = "jacobi",
                 passes: int = 1, tolerance: float | None = None, damping: float = 1.0,
                 communication: Communication | None = None, diagnose_gap: bool = False,
                 parallel: bool = False, clock: str | Clock | None = None) -> None:
        super().__init__(vehicle, reference, horizon=horizon, law=law, backend=backend,
                         settings=settings, formulation=formulation, hessian=hessian,
                         clock=clock, coordination=coordination, passes=passes,
                         tolerance=tolerance, damping=damping, communication=communication,
                         diagnose_gap=diagnose_gap)
        self.parallel = bool(parallel)
        if self.parallel and not isinstance(backend, str):
            raise InvalidParameterError(
                "parallel=True needs a backend name (e.g. 'osqp'), got the instance "
                f"{backend!r}: the concurrent subproblems would share one QP workspace")
        #: worker threads beside the caller's with ``parallel=True``: min(3, cores) - 1
        self.workers = (min(len(vehicle.subsystems), os.cpu_count() or 1) - 1
                        if self.parallel else 0)
        if self.workers > 0:
            self._pool = ThreadPoolExecutor(self.workers, thread_name_prefix="sqpmpc-subproblem")

    def _guess(self, step: _Step, i: int, view: np.ndarray) -> np.ndarray:
        """Its own assumed thrust (16)."""
        return view[:, i:i + 1]

#: Contraction constraints of mDMPC and rDMPC: the paper's (18d)-(20d), or the
#: sampled-data condition on V at the next instant (docs/engine.md, "Contraction").
CONTRACTIONS = ("sampled", "paper")


class MDMPC(_Distributed):
    """Algorithm 2: surge, sway, yaw in sequence, costs on F - F_d, a contraction bound each.

    ``contraction="paper"``, (18d)-(20d): subsystem j's constraint is
    ``Vdot(x(0), tau_j) <= Vdot(x(0), h(x(0)))`` where ``tau_j`` holds the solutions of
    the subsystems before j, subsystem j's own first input and the auxiliary law h for
    the ones after j. Vdot is affine in tau, so this is the one linear condition
    ``c_j F_j(0) <= c . h - sum_{i<j} c_i F_i*(0) - sum_{i>j} c_i h_i``, a bound on F_j(0).

    ``contraction="sampled"`` (the default): with the thrust held over delta, V at the
    next instant under the Euler model is ``V(x_1(h)) + g . d + 1/2 sum q_i d_i^2``,
    ``d = tau - h``; subsystem j keeps ``g_j d_j + 1/2 q_j d_j^2 <= 0``, an interval of
    ``F_j(0)`` between ``h_j`` and ``h_j - 2 g_j / q_j``. The terms of V separate, so the
    conditions telescope to ``V(x_1(tau*)) <= V(x_1(h))``: the applied command lowers V at
    the next sampling instant at least as much as the auxiliary law held over delta.

    Either form bounds F_j(0) alone, so it is imposed as that subproblem's bound on its
    first input, which every SQP iterate meets exactly.

    The initial guess of each first input is h_j, feasible by Theorem 1. Each solution is
    passed on: the later subsystems' assumed trajectories are rebuilt with it. When a
    condition cannot be met inside the bounds (|h_j| > tau_max), the bound that violates
    it least replaces it and the step is marked ``relaxed``.
    """

    name = "mdmpc"

    def __init__(self, vehicle: Vehicle, reference: Reference, *, horizon: int = 5,
                 law: LyapunovDesign, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = DEFAULT_FORMULATION,
                 hessian: str = "gauss-newton", contraction: str = "sampled",
                 coordination: str | Coordination = "gauss-seidel", passes: int = 1,
                 tolerance: float | None = None, damping: float = 1.0,
                 communication: Communication | None = None, diagnose_gap: bool = False,
                 clock: str | Clock | None = None) -> None:
        if contraction not in CONTRACTIONS:
            raise unknown_name("contraction form", contraction, CONTRACTIONS)
        self.contraction = contraction
        self.lyapunov: LyapunovDesign = law  #: the auxiliary law of the contraction conditions
        super().__init__(vehicle, reference, horizon=horizon, law=law, backend=backend,
                         settings=settings, formulation=formulation, hessian=hessian,
                         clock=clock, coordination=coordination, passes=passes,
                         tolerance=tolerance, damping=damping, communication=communication,
                         diagnose_gap=diagnose_gap)
        if contraction == "paper" and self.coordination.parallel:
            raise InvalidParameterError(
                f"the paper's contraction (18d)-(20d) chains the subsystems in sequence, "
                f"coordination {self.coordination.scheme!r} solves them at once; pass "
                "coordination='gauss-seidel' or contraction='sampled'")

    def _terms(self, t: float, x: np.ndarray):
        """``(h, c or g, q)`` of this step: the law and its form's terms (q None: paper)."""
        if self.contraction == "paper":
            h, c, _ = self.lyapunov.contraction_terms(t, x)
            return h, c, None
        h, g, q, _ = self.lyapunov.sampled_contraction_terms(t, x, self.vehicle.dt)
        return h, g, q

    def _first_input_box(self, i: int, h, c, q, first):
        """``(lower, upper, relaxed, record)``: subsystem ``i``'s contraction as a box on F(0).

        Both forms bound the first input alone, so they are bounds of the solve, met
        exactly by every SQP iterate, not general rows met to the QP's accuracy.
        """
        limit = self.vehicle.force_limit
        if q is None:
            bound = float(c @ h - c @ first + c[i] * first[i])  # (18d)-(20d)
            lower, upper, relaxed = self.contraction_interval(float(c[i]), bound, limit)
            return lower, upper, relaxed, (float(c[i]), bound, relaxed)
        lower, upper, relaxed = self.sampled_interval(float(h[i]), float(c[i]), float(q[i]),
                                                      limit)
        return lower, upper, relaxed, (lower, upper, relaxed)

    def _coordinate(self, step: _Step) -> _Solved:
        """Steps 3-5 of Algorithm 2: the passes, each solution passed on (Gauss-Seidel).

        At the step's deadline (rDMPC) the subproblems left keep their feasible start.
        """
        self._now = (*self._terms(step.t, step.x), self.reference.forces(step.times[:-1]))
        return super()._coordinate(step)

    def _first(self, step: _Step) -> np.ndarray:
        """h: solved first inputs replace it as the sequence advances."""
        return self._now[0].copy()

    def _guess(self, step: _Step, i: int, view: np.ndarray) -> np.ndarray:
        """The assumed thrust with h_i first, feasible by Theorem 1."""
        limit = self.vehicle.force_limit
        U0 = view[:, i:i + 1].copy()
        U0[0, 0] = min(max(float(self._now[0][i]), -limit), limit)
        return U0

    def _reference_input(self, step: _Step, i: int) -> np.ndarray:
        """F_d of (18a)-(20a)."""
        return self._now[3][:, i:i + 1]

    def reference_forces(self, times) -> np.ndarray:
        """F_d over the horizon, the reference input of (18a)-(20a)."""
        return self.reference.forces(times[:-1])

    def _box(self, step: _Step, i: int, first: np.ndarray | None):
        """The box with the contraction interval on F(0)."""
        assert first is not None  # mDMPC's sequence of first inputs
        h, c, q, _ = self._now
        horizon = step.times.size - 1
        limit = self.vehicle.force_limit
        lower, upper, relaxed, record = self._first_input_box(i, h, c, q, first)
        lb, ub = np.full((horizon, 1), -limit), np.full((horizon, 1), limit)
        lb[0, 0], ub[0, 0] = lower, upper
        return (lb, ub), relaxed, record

    def _unsolved(self, U0: np.ndarray, own: np.ndarray) -> np.ndarray:
        """The feasible start: h_i first, then the assumed thrust."""
        return np.clip(U0[:, 0], -self.vehicle.force_limit, self.vehicle.force_limit)

    def contracts(self, t: float, x: np.ndarray, tau0: np.ndarray) -> bool:
        """Whether the first generalized thrust ``tau0`` meets this form's condition at x."""
        h, c, q = self._terms(t, x)
        if q is None:
            bound = float(c @ h)
            return float(c @ tau0) <= bound + CONTRACTION_TOL * (1 + abs(bound))
        d = np.asarray(tau0) - h
        change = c * d + 0.5 * q * d * d
        return bool(np.all(change <= CONTRACTION_TOL * (1.0 + np.abs(c * d))))

    @staticmethod
    def contraction_interval(c_i: float, bound: float, limit: float):
        """``(lower, upper, relaxed)``: F(0) with ``c_i F(0) <= bound`` inside ``|F| <= limit``.

        Where no F(0) in the box meets the row, the bound that violates it least is imposed
        (``lower = upper``) and the step is relaxed. A row with ``|c_i|`` below
        :data:`CONTRACTION_DEGENERATE` says nothing on F(0): the box, relaxed if
        ``bound < 0``.
        """
        if abs(c_i) < CONTRACTION_DEGENERATE:
            return -limit, limit, bool(bound < 0.0)
        value = bound / c_i
        if c_i > 0:  # F <= value
            if value < -limit:
                return -limit, -limit, True
            return -limit, min(value, limit), False
        if value > limit:  # c_i < 0: F >= value
            return limit, limit, True
        return max(value, -limit), limit, False

    @staticmethod
    def sampled_interval(h_i: float, g_i: float, q_i: float, limit: float):
        """``(lower, upper, relaxed)``: F(0) with ``g_i d + 1/2 q_i d^2 <= 0``, ``d = F(0) - h_i``.

        The interval between the quadratic's roots, h_i and h_i - 2 g_i / q_i. Met inside
        ``|F| <= limit`` unless the whole interval lies beyond a bound; then that bound is
        imposed (the least violation) and the step is relaxed.
        """
        reach = -2.0 * g_i / q_i  # the other root of the quadratic
        lower, upper = h_i + min(0.0, reach), h_i + max(0.0, reach)
        relaxed = upper < -limit or lower > limit
        if upper < -limit:
            lower = upper = -limit
        elif lower > limit:
            lower = upper = limit
        return max(lower, -limit), min(upper, limit), bool(relaxed)


class RDMPC(MDMPC):
    """Algorithm 3: mDMPC whose i_SQP,max (and optionally N) follows the processing time.

    Step 8: if t_proc > t_max then i_SQP,max -= Delta i_1; else if t_proc < alpha t_max
    then i_SQP,max += Delta i_2 (never below 1). With ``adapt_horizon``, N shrinks by one
    (not below ``min_horizon``) while i_SQP,max is at 1 and the budget is exceeded, and
    grows back to the nominal N before i_SQP,max rises.

    Every time it reads is on ``clock`` (:mod:`sqpmpc.clock`). The default ``"cost"``
    charges each SQP solve and each step a time from a
    :class:`~sqpmpc.clock.CostModel`, so a run repeats bit for bit on any machine, under
    any load; ``"wall"`` reads ``time.perf_counter`` for real-time use, and is not
    repeatable.

    With ``stop_at_deadline`` (the default) a step stops when ``deadline_fraction``
    of t_max has passed: between SQP iterations (the iterate so far is feasible), and
    between subproblems (the rest keep their feasible start, h_j then the shifted
    assumed thrust, Theorem 1; the step reads ``fallback:deadline``). The stops of a
    step are counted in ``deadline_stops``. A clock object other than the two stops only
    between subproblems.

    A step whose processing time still exceeds t_max is late: its solution is not
    applied (unless ``apply_late``), the safe command is, and the step reads
    ``fallback:time_budget``.
    """

    name = "rdmpc"

    def __init__(self, vehicle: Vehicle, reference: Reference, *, horizon: int = 5,
                 law: LyapunovDesign, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = DEFAULT_FORMULATION,
                 hessian: str = "gauss-newton", contraction: str = "sampled",
                 t_max: float = 0.1, i_max: int = 500, alpha: float = 0.5,
                 delta_i1: int = 10, delta_i2: int = 10, adapt_horizon: bool = False,
                 min_horizon: int = 1, clock: str | Clock = "cost", apply_late: bool = False,
                 stop_at_deadline: bool = True, deadline_fraction: float = 0.5,
                 coordination: str | Coordination = "gauss-seidel", passes: int = 1,
                 tolerance: float | None = None, damping: float = 1.0,
                 communication: Communication | None = None,
                 diagnose_gap: bool = False) -> None:
        self.t_max = positive_float(t_max, "t_max (s)")
        self.i_max_initial = positive_int(i_max, "initial i_SQP,max")
        self.i_max = self.i_max_initial
        self.stop_at_deadline = bool(stop_at_deadline)
        if not 0.0 < deadline_fraction <= 1.0:
            raise InvalidParameterError(
                f"deadline_fraction must be in (0, 1], got {deadline_fraction!r}")
        self.deadline_fraction = float(deadline_fraction)
        super().__init__(vehicle, reference, law=law, horizon=horizon, backend=backend,
                         settings=settings, formulation=formulation, hessian=hessian,
                         contraction=contraction, clock=clock, coordination=coordination,
                         passes=passes, tolerance=tolerance, damping=damping,
                         communication=communication, diagnose_gap=diagnose_gap)
        if not 0.0 <= alpha < 1.0:
            raise InvalidParameterError(f"alpha must be in [0, 1), got {alpha!r}")
        self.alpha = float(alpha)
        self.delta_i1 = positive_int(delta_i1, "Delta i_1")
        self.delta_i2 = positive_int(delta_i2, "Delta i_2")
        self.adapt_horizon = bool(adapt_horizon)
        self.min_horizon = positive_int(min_horizon, "min_horizon")
        if self.min_horizon > self.horizon:
            raise InvalidParameterError(
                f"min_horizon ({min_horizon}) must not exceed the horizon N ({horizon})")
        self.apply_late = bool(apply_late)
        self.current_horizon = self.horizon  #: N in force (``adapt_horizon``)

    @property
    def timer(self) -> Clock:
        """The clock this controller decides by (never None)."""
        assert self.clock is not None  # make_clock gave one in __init__
        return self.clock

    def reset(self) -> None:
        """Restart the adaptation at the initial i_SQP,max and the nominal N, the clock at 0."""
        super().reset()
        self.i_max = self.i_max_initial
        self.current_horizon = self.horizon
        self.timer.reset()

    def warm_up(self, t: float, x: np.ndarray) -> None:
        """One command with its deadlines off, for a run's warm-up (``simulate``).

        A first command spends its time loading kernels, so a deadline would stop it
        before its subproblems, which would then load inside the run's first steps.
        """
        stop_at_deadline, self.stop_at_deadline = self.stop_at_deadline, False
        try:
            self.command(t, x)
        finally:
            self.stop_at_deadline = stop_at_deadline

    def adapt(self, t_proc: float) -> None:
        """Step 8 of Algorithm 3 for a measured processing time ``t_proc`` (s)."""
        if t_proc > self.t_max:
            if self.adapt_horizon and self.i_max == 1 and self.current_horizon > self.min_horizon:
                self.current_horizon -= 1
            self.i_max = max(1, self.i_max - self.delta_i1)
        elif t_proc < self.alpha * self.t_max:
            if self.adapt_horizon and self.current_horizon < self.horizon:
                self.current_horizon += 1
            else:
                self.i_max += self.delta_i2

    def command(self, t: float, x: np.ndarray) -> Command:
        """One mDMPC step under the i_SQP,max and N in force, then step 8.

        A step that overruns t_max came too late to be applied at t: unless
        ``apply_late`` is set, the safe command replaces it (``fallback:time_budget``).
        """
        i_max, horizon = self.i_max, self.current_horizon
        clock = self.timer
        start = clock.now()
        deadline = StepDeadline(clock, start + self.deadline_fraction * self.t_max
                                if self.stop_at_deadline else np.inf)
        t, x = measurement(t, x, self.vehicle.nx)
        on_time = self.assumed  # the step replaces it, never changes it in place
        draft = self._plan(t, x, horizon, i_max, deadline)
        if clock.model is not None:  # the step's own work around its solves
            clock.charge(clock.model.step_s)
        t_proc = clock.now() - start
        if t_proc > self.t_max and not self.apply_late:
            draft = self._on_time(t, x, on_time, draft)
        self.adapt(t_proc)
        return self._finish(draft, {"i_sqp_max": float(i_max), "horizon": float(horizon),
                                    "t_proc_ms": t_proc * 1e3, "t_max_ms": self.t_max * 1e3,
                                    "deadline_stops": float(deadline.stops)})

    def _on_time(self, t, x, on_time: AssumedThrusts | None, late: _Draft) -> _Draft:
        """The command that was ready at t, in place of the late one.

        The shifted previous solution if it still meets the bounds and this form's
        contraction condition, else the clipped auxiliary law.
        """
        ready = None if on_time is None else on_time.current
        contracts = ready is not None and self.contracts(t, x, ready[0])
        thrusts = self._keep(ready) if contracts else None
        if thrusts is None:  # the late solution, shifted, stays the next assumed trajectory
            thrusts = self.safe.auxiliary(t, x)
        self.last_step = replace(self.last_step, solution=None)  # tau* was not applied
        return late._replace(thrusts=thrusts, forces=None, computed=None,
                             status=fallback(Fallback.TIME_BUDGET))
