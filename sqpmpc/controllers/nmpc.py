"""Centralized NMPC (7)/(8) in thrust space, warm-started from the shifted previous solution."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ..errors import BackendError, InvalidParameterError
from ..iteration_qp import DEFAULT_FORMULATION
from ..ocp import OCP
from ..qp import QPBackend
from ..sqp import SQPResult, SQPSettings, SQPSolver
from ..validation import measurement, positive_int
from ..vehicle import LyapunovDesign, Reference, Vehicle
from .base import Command, SafeCommand, StepStats, SubproblemStats, shift
from .status import OK, Fallback, StepStatus, fallback


def subproblem_stats(name: str, result: SQPResult, solve_ms: float, relaxed: bool = False):
    """Per-subproblem statistics of one SQP result."""
    return SubproblemStats(name, solve_ms, result.sqp_iterations, result.qp_iterations_total,
                           result.status, result.flops["measured"],
                           result.flops["a_priori"], relaxed)


def _stats(status: StepStatus, start: float, result: SQPResult | None, solve_ms: float,
           extra: dict[str, float] | None = None) -> StepStats:
    """StepStats of a centralized step (one subproblem, or none if the solve raised)."""
    elapsed = (time.perf_counter() - start) * 1e3
    if result is None:
        return StepStats(status=status, solve_ms=elapsed, extra=extra or {})
    sub = subproblem_stats("centralized", result, solve_ms)
    return StepStats(status=status, solve_ms=elapsed, sqp_iter=sub.sqp_iter, qp_iter=sub.qp_iter,
                     flops_measured=sub.flops_measured, flops_a_priori=sub.flops_a_priori,
                     subproblems=(sub,), extra=extra or {})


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
        self.reference = reference
        self.ocp = centralized_ocp(vehicle, self.horizon)
        if rti and hessian != "gauss-newton":
            raise InvalidParameterError("the real-time iteration uses the Gauss-Newton Hessian;"
                                        f" got hessian={hessian!r}: drop one of the two")
        self.solver = SQPSolver(self.ocp, backend, controller_settings(settings), formulation,
                                hessian, compiled, rti=rti)
        self.rti = bool(rti)
        self.safe = SafeCommand(vehicle, law)
        self._steps = np.arange(self.horizon + 1) * vehicle.dt
        self._U: np.ndarray | None = None
        self._prepared_for: float | None = None  #: time of the RTI preparation in hand

    def reset(self) -> None:
        """Back to the state of construction: no warm start, no RTI preparation, a fresh QP."""
        self._U = None
        self._prepared_for = None
        self.solver.reset()

    def initial_guess(self, t: float) -> np.ndarray:
        """B+ tau_d along the horizon, clipped: the thrusts that hold the reference."""
        tau_d = self.reference.forces(t + self._steps[:-1])
        return self.safe.clip(self.vehicle.allocate(tau_d))

    def warm_start(self, t: float) -> np.ndarray:
        """The shifted previous solution, or :meth:`initial_guess` at the first step."""
        return self.initial_guess(t) if self._U is None else shift(self._U)

    def plan(self, t: float, x: np.ndarray, U0: np.ndarray | None = None) -> SQPResult:
        """Solve (8) at time ``t`` from state ``x``; ``U0`` defaults to the warm start."""
        if U0 is None:
            U0 = self.warm_start(t)
        x_ref = self.reference.states(t + self._steps, x)
        return self.solver.solve(np.asarray(x, dtype=np.float64), x_ref, U0=U0, check=False)

    def command(self, t: float, x: np.ndarray) -> Command:
        """First thrusts of the optimal sequence, or the safe command on failure."""
        if self.rti:
            return self._rti_command(t, x)
        start = time.perf_counter()
        t, x = measurement(t, x, self.vehicle.nx)
        warm = self.warm_start(t)
        try:
            result = self.plan(t, x, warm)
        except BackendError:  # the backend's fault, not a bug: the safe command
            result = None
        elapsed = (time.perf_counter() - start) * 1e3
        computed = None if result is None else result.U[0]
        reason = self._refusal(result)
        if reason is None:
            assert result is not None
            self._U = result.U
            thrusts, status = result.U[0], OK
        else:
            thrusts, status = self._safe_thrusts(t, x, warm), fallback(reason)
        return self.safe.command(thrusts, _stats(status, start, result, elapsed),
                                 computed=computed)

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
        reason = self._refusal(result)
        if reason is None:
            assert result is not None
            self._U = result.U
            thrusts, status = result.U[0], OK
            # the next sampling instant, at the model's prediction under the applied thrusts
            prepare_s += self._prepare(t + self.vehicle.dt, result.X[1], shift(result.U))
            self._prepared_for = t + self.vehicle.dt
        else:
            thrusts, status = self._safe_thrusts(t, x, self.warm_start(t)), fallback(reason)
        extra = {"feedback_wall_ms": feedback_s * 1e3, "prepare_wall_ms": prepare_s * 1e3}
        return self.safe.command(thrusts, _stats(status, start, result, feedback_s * 1e3, extra),
                                 computed=None if result is None else result.U[0])

    def _refusal(self, result: SQPResult | None) -> Fallback | None:
        """Why the solve's first thrusts cannot be applied, or None if they can."""
        if result is None:
            return Fallback.BACKEND_ERROR
        if not result.status.usable:
            return Fallback.of(result.status)
        if not np.isfinite(result.U).all():  # the whole plan: it is the next warm start
            return Fallback.NUMERICAL_ERROR
        return None if self.safe.valid(result.U[0]) else Fallback.THRUST_LIMIT

    def _prepare(self, t: float, x: np.ndarray, U0: np.ndarray) -> float:
        x_ref = self.reference.states(t + self._steps, x)
        return self.solver.prepare(np.asarray(x, dtype=np.float64), x_ref, U0=U0, check=False)

    def _safe_thrusts(self, t, x, warm):
        """The shifted previous solution if there is one, else the clipped auxiliary law."""
        if self._U is not None and self.safe.valid(warm[0]):
            self._U = warm
            return warm[0]
        self._U = None
        return self.safe.auxiliary(t, x)
