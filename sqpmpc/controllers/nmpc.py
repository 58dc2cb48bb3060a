"""Centralized NMPC (7)/(8) in thrust space, warm-started from the shifted previous solution."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from .. import closed_loop
from ..errors import BackendError, DimensionError, InvalidParameterError
from ..iteration_qp import DEFAULT_FORMULATION
from ..ocp import OCP
from ..qp import QPBackend
from ..sqp import SQPResult, SQPSettings, SQPSolver, SQPStatus
from ..validation import measurement, positive_int
from ..vehicle import CompiledReference, LyapunovDesign, Reference, Vehicle
from .base import Command, SafeCommand, StepStats, SubproblemStats, shift
from .status import OK, Fallback, StepStatus, fallback


def subproblem_stats(name: str, result: SQPResult, solve_ms: float, relaxed: bool = False):
    """Per-subproblem statistics of one SQP result."""
    return SubproblemStats(name, solve_ms, result.sqp_iterations, result.qp_iterations_total,
                           result.status, result.flops["measured"],
                           result.flops["a_priori"], relaxed)


def _summary(result: SQPResult) -> tuple[SQPStatus, int, int, float, float]:
    """An SQP result as :meth:`sqpmpc.sqp.SQPSolver.step_summary` gives a step's solve."""
    return (result.status, result.sqp_iterations, result.qp_iterations_total,
            result.flops["measured"], result.flops["a_priori"])


def _stats(status: StepStatus, elapsed_ms: float, summary: tuple | None,
           solve_ms: float | None = None, extra: dict[str, float] | None = None,
           excess: float = 0.0) -> StepStats:
    """StepStats of a centralized step (one subproblem, or none if the solve raised).

    ``summary`` is the solve's (status, SQP and QP iterations, flops measured and a
    priori); ``solve_ms`` the subproblem's time, by default the step's ``elapsed_ms``.
    """
    if summary is None:
        return StepStats(status=status, solve_ms=elapsed_ms, extra=extra or {},
                         preclip_excess=excess)
    sqp_status, sqp_iter, qp_iter, measured, a_priori = summary
    sub = SubproblemStats("centralized", elapsed_ms if solve_ms is None else solve_ms,
                          sqp_iter, qp_iter, sqp_status, measured, a_priori)
    return StepStats(status=status, solve_ms=elapsed_ms, sqp_iter=sqp_iter, qp_iter=qp_iter,
                     flops_measured=measured, flops_a_priori=a_priori, subproblems=(sub,),
                     extra=extra or {}, preclip_excess=excess)


def centralized_ocp(vehicle: Vehicle, horizon: int) -> OCP:
    """(7)/(8) in thrust space: each thrust within the limit, R = r_weight I, Q and P."""
    n = vehicle.n_thrusters
    return OCP(vehicle.thrust_dynamics(), horizon, vehicle.Q, vehicle.r_weight * np.eye(n),
               vehicle.P, np.full(n, -vehicle.thrust_limit), np.full(n, vehicle.thrust_limit))


#: Closed-loop minimal step (0.15 N of a 500 N limit): from the shifted warm start the
#: second QP's step is often this small, and stopping there saves a third QP that would
#: move the applied thrust by less than 0.15 N (`sqpmpc bench` reports the distance to
#: IPOPT).
CLOSED_LOOP_STEP_TOL = 3e-4


def controller_settings(settings: SQPSettings | None) -> SQPSettings:
    """SQP settings for closed-loop use: the status is recorded instead of warned.

    Without explicit settings the minimal step is :data:`CLOSED_LOOP_STEP_TOL`.
    """
    if settings is None:
        settings = SQPSettings(step_tol=CLOSED_LOOP_STEP_TOL)
    return replace(settings, warn=False)


class NMPC:
    """Centralized NMPC: four thrusts a stage, |u_i| <= thrust limit, tau = B u in (5).

    Every MPC controller takes the vehicle and the reference, then keywords in one order:
    horizon, law, backend, settings, formulation, hessian, then its own.

    Parameters
    ----------
    vehicle, reference
        The model and the desired trajectory.
    horizon : int
        N (the paper's 5).
    law : LyapunovDesign, optional
        Auxiliary law for the safe command when a solve fails.
    backend : str or QPBackend
        QP backend of the SQP engine.
    settings : SQPSettings
        SQP loop settings.
    formulation : str
        QP of each SQP iteration: ``condensed``, ``sparse`` (states kept, banded) or
        ``auto`` (sparse from :data:`sqpmpc.iteration_qp.SPARSE_FROM_HORIZON` on native OSQP).
    hessian : str
        ``gauss-newton`` or ``exact`` (:data:`sqpmpc.sqp.HESSIANS`).
    rti : bool
        Real-time iteration: one QP per sampling instant from the shifted warm start,
        prepared at the model's prediction of the next state right after each feedback
        (:meth:`sqpmpc.sqp.SQPSolver.prepare`, :meth:`~sqpmpc.sqp.SQPSolver.feedback`).
    compiled : {"auto", True, False}
        The SQP engine's compiled path (see :class:`sqpmpc.sqp.SQPSolver`).
    """

    name = "nmpc"

    def __init__(self, vehicle: Vehicle, reference: Reference, *, horizon: int = 5,
                 law: LyapunovDesign | None = None, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = DEFAULT_FORMULATION,
                 hessian: str = "gauss-newton", rti: bool = False,
                 compiled: bool | str = "auto") -> None:
        self.horizon = positive_int(horizon, "horizon N")
        self.vehicle = vehicle
        self.ocp = centralized_ocp(vehicle, self.horizon)
        if rti and hessian != "gauss-newton":
            raise InvalidParameterError("the real-time iteration uses the Gauss-Newton Hessian;"
                                        f" got hessian={hessian!r}: drop one of the two")
        self.solver = SQPSolver(self.ocp, backend, controller_settings(settings), formulation,
                                hessian, compiled, rti=rti)
        self.rti = bool(rti)
        self.safe = SafeCommand(vehicle, law)
        self.solver.attach_command(self.safe.limit, self.safe.command_map)
        #: the solver that holds the step's plan and command; ``solver`` may be replaced
        #: by any object with :meth:`SQPSolver.solve` (a peer), which this one then settles
        self._engine = self.solver
        self._steps = np.arange(self.horizon + 1) * vehicle.dt
        self._x_shape = (vehicle.nx,)
        self._n_thrusters = vehicle.n_thrusters
        self._n_out = vehicle.n_thrusters + self.safe.command_map.shape[0]
        self._prepared_for: float | None = None  #: time of the RTI preparation in hand
        self.reference = reference  # its compiled lookup, if it has one, attached

    @property
    def reference(self) -> Reference:
        """The reference x_d(t); assigning one attaches its compiled lookup, if it has one."""
        return self._reference

    @reference.setter
    def reference(self, reference: Reference) -> None:
        self._reference = reference
        #: the data of the reference's compiled lookup the engine holds; None: the
        #: reference is Python's only (no :class:`sqpmpc.vehicle.CompiledReference`, or
        #: its ``states_kernel()`` is None)
        self._lookup_data: np.ndarray | None = None
        self._attach_lookup()

    def _attach_lookup(self) -> None:
        """Hand the reference's compiled lookup, as it is now, to the engine's steps."""
        if isinstance(self._reference, CompiledReference):
            lookup = self._reference.states_kernel()
            if lookup is not None:
                self._engine.attach_reference(lookup, self.vehicle.dt)
                self._lookup_data = lookup.data

    def _reference_states(self, t: float, x: np.ndarray) -> np.ndarray:
        """x_ref by the reference's Python lookup; the compiled one follows its data."""
        x_ref = self.reference.states(t + self._steps, x)
        self._follow_lookup()
        return x_ref

    def _initial_thrusts(self, t: float) -> np.ndarray:
        """:meth:`_reference_thrusts`, the first step's guess; the lookup follows its data."""
        thrusts = self._reference_thrusts(t)
        self._follow_lookup()  # tau_d may have grown the reference's table
        return thrusts

    def _follow_lookup(self) -> None:
        """Attach the reference's compiled lookup again if the reference replaced its data."""
        if self._lookup_data is not None:
            lookup = self._reference.states_kernel()  # type: ignore[attr-defined]
            if lookup is None or lookup.data is not self._lookup_data:  # the old data miss
                self._lookup_data = None
                self._attach_lookup()

    def reset(self) -> None:
        """Back to the state of construction: no warm start, no RTI preparation, a fresh QP."""
        self._prepared_for = None
        self._engine.reset()  # the plan and the command live on the engine's solver
        if self.solver is not self._engine:
            self.solver.reset()  # a peer's own state

    def initial_guess(self, t: float) -> np.ndarray:
        """B+ tau_d along the horizon, clipped: the thrusts that hold the reference."""
        return self.safe.clip(self._reference_thrusts(t))

    def _reference_thrusts(self, t: float) -> np.ndarray:
        """B+ tau_d along the horizon (a step clips it in its compiled call)."""
        return self.vehicle.allocate(self.reference.forces(t + self._steps[:-1]))

    def warm_start(self, t: float) -> np.ndarray:
        """The shifted previous solution, or :meth:`initial_guess` at the first step."""
        if self._engine.has_previous:
            return shift(self._engine.previous_plan)
        return self.initial_guess(t)

    def plan(self, t: float, x: np.ndarray, U0: np.ndarray | None = None) -> SQPResult:
        """Solve (8) at time ``t`` from state ``x``; ``U0`` defaults to the warm start."""
        if U0 is None:
            U0 = self.warm_start(t)
        x_ref = self.reference.states(t + self._steps, x)
        return self.solver.solve(np.asarray(x, dtype=np.float64), x_ref, U0=U0, check=False)

    def step(self, t: float, x: np.ndarray, out: np.ndarray | None = None) -> StepStatus:
        """The command for ``x`` at ``t`` into ``out``, ``[thrusts (N), tau (N, N, N m)]``.

        The loop's form of :meth:`command`, the same command without its objects: ``out``
        (float64, ``n_thrusters + n_force`` entries; None: a new array) receives the
        clipped thrusts, then their generalized thrust B u. Returns the step's status.
        """
        if out is None:
            out = np.empty(self._n_out)
        elif (type(out) is not np.ndarray or out.shape != (self._n_out,)
              or out.dtype != np.float64):
            got = (f"{out.dtype} of shape {out.shape}" if isinstance(out, np.ndarray)
                   else type(out).__name__)
            raise DimensionError(f"out must be a float64 array of shape ({self._n_out},), got "
                                 f"{got}; pass np.empty(n_thrusters + n_force)")
        if self.rti:
            command = self._rti_command(t, x)
            out[:self._n_thrusters], out[self._n_thrusters:] = command.thrusts, command.tau
            return command.stats.status
        status = self._step(t, x)[0]
        out[:] = self._engine.command
        return status

    def command(self, t: float, x: np.ndarray) -> Command:
        """First thrusts of the optimal sequence, or the safe command on failure."""
        if self.rti:
            return self._rti_command(t, x)
        start = time.perf_counter()
        status, excess, solve = self._step(t, x)
        solve_ms = (time.perf_counter() - start) * 1e3
        engine = self._engine
        summary = (None if solve is None else engine.step_summary()
                   if isinstance(solve, SQPSolver) else _summary(solve))
        stats = _stats(status, (time.perf_counter() - start) * 1e3, summary, solve_ms,
                       excess=excess)
        return Command(engine.command_tau.copy(), engine.command_thrusts.copy(), stats)

    def _step(self, t, x) -> tuple[StepStatus, float, SQPSolver | SQPResult | None]:
        """One step: ``(status, excess, the solve)``: the solver, a peer's result, or None.

        None: the backend raised. A solver that is not the engine (a peer with
        :meth:`SQPSolver.solve` only) solves from the warm start in Python.
        """
        if (type(t) is not float or type(x) is not np.ndarray or x.dtype != np.float64
                or x.shape != self._x_shape or not math.isfinite(t)
                or not math.isfinite(sum(x.tolist()))):  # NaN and inf propagate to the sum
            t, x = measurement(t, x, self.vehicle.nx)  # checks all, raises the errors
        engine = self._engine
        if self.solver is not engine:
            return self._peer_step(t, x)
        try:  # the reference looked up in the step's call, else by Python
            if self._lookup_data is None:
                x_ref = self.reference.states(t + self._steps, x)
                engine.step(x, x_ref, None if engine.has_previous else self._reference_thrusts(t))
            else:
                guess = None if engine.has_previous else self._initial_thrusts(t)
                engine.step_at(x, t, guess)
                if engine.reference_missed:
                    engine.step(x, self._reference_states(t, x), guess)
        except BackendError:  # the backend's fault, not a bug: the safe command
            engine.settle(closed_loop.BACKEND_RAISED)
            return self._settled(t, x, engine.step_status) + (None,)
        return self._settled(t, x, engine.step_status) + (engine,)

    def _peer_step(self, t, x) -> tuple[StepStatus, float, SQPResult | None]:
        """A step whose solve is a peer's, settled on the engine as its own."""
        engine = self._engine
        engine.guess[...] = self.warm_start(t)
        try:
            result = self.plan(t, x, engine.guess.copy())
        except BackendError:
            engine.settle(closed_loop.BACKEND_RAISED)
            return self._settled(t, x, lambda: SQPStatus.QP_FAILED) + (None,)
        U = np.ascontiguousarray(result.U, dtype=np.float64)
        engine.settle(int(closed_loop.refusal_entry(result.status.usable, U, self.safe.limit)), U)
        return self._settled(t, x, lambda: result.status) + (result,)

    def _settled(self, t, x, sqp_status) -> tuple[StepStatus, float]:
        """The settled step's status and excess; the auxiliary law's command if it needs it.

        ``sqp_status()`` gives the solve's status, asked only for a refused solution.
        """
        engine = self._engine
        code, needs_law, excess = engine.step_outcome()
        reason = None if code == closed_loop.APPLIED else Fallback.refused(code, sqp_status())
        if needs_law:
            excess = engine.command_values(self.safe.auxiliary(t, x))
        status = OK if reason is None else fallback(reason)
        return self.safe.status(status, excess), excess

    def _rti_command(self, t: float, x: np.ndarray) -> Command:
        """One real-time iteration: feedback on the prepared QP, then prepare the next one."""
        start = time.perf_counter()
        t, x = measurement(t, x, self.vehicle.nx)
        prepare_s = 0.0
        if self._prepared_for is None or abs(self._prepared_for - t) > 1e-9:
            prepare_s = self._prepare(t, x, self.warm_start(t))  # first step, or out of step
        try:
            result = self.solver.feedback(x)
        except BackendError:  # the backend's fault, not a bug: the safe command
            result = None
        feedback_s = time.perf_counter() - start - prepare_s
        self._prepared_for = None
        engine = self._engine
        engine.guess[...] = self.warm_start(t)  # the fallback's shifted plan
        engine.settle(closed_loop.BACKEND_RAISED if result is None else -1,
                      None if result is None else result.U)
        status, excess = self._settled(t, x, engine.step_status)
        if engine.step_outcome()[0] == closed_loop.APPLIED:
            assert result is not None
            # the next sampling instant, at the model's prediction under the applied thrusts
            prepare_s += self._prepare(t + self.vehicle.dt, result.X[1], shift(result.U))
            self._prepared_for = t + self.vehicle.dt
        extra = {"feedback_wall_ms": feedback_s * 1e3, "prepare_wall_ms": prepare_s * 1e3}
        summary = None if result is None else _summary(result)
        stats = _stats(status, (time.perf_counter() - start) * 1e3, summary,
                       feedback_s * 1e3, extra, excess)
        return Command(engine.command_tau.copy(), engine.command_thrusts.copy(), stats)

    def _prepare(self, t: float, x: np.ndarray, U0: np.ndarray) -> float:
        x_ref = self.reference.states(t + self._steps, x)
        return self.solver.prepare(np.asarray(x, dtype=np.float64), x_ref, U0=U0, check=False)
