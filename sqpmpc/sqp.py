"""The SQP loop: linearize and condense, solve the Gauss-Newton QP, line search, terminate.

Single shooting: the decision variables are the N m inputs, so (9)-(10) apply as the
paper writes them. The Gauss-Newton Hessian ``2 (S^T W S + R)`` is positive
semidefinite (definite, since R is), so every QP is convex.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from . import condensing
from .errors import DimensionError, InvalidParameterError, unknown_name
from .flops import sqp_flops
from .ocp import OCP
from .qp import OSQPBackend, QPBackend, make_backend
from .sparse import SparseOSQP, SparseStructure, sparse_terms
from .validation import positive_float, positive_int

#: Feasibility tolerance of the general rows G U <= g at the initial guess.
FEASIBILITY_TOL = 1e-9
#: A predicted decrease grad . d below this fraction of the cost is rounding: stop.
DECREASE_RTOL = 1e-13


class SQPStatus(Enum):
    """Outcome of one SQP solve."""

    CONVERGED = "converged"  #: KKT residual below tolerance
    MINIMAL_STEP = "minimal_step"  #: the step fell below step_tol (a stationary point)
    MAX_ITERATIONS = "max_iterations"  #: stopped at i_SQP,max; the iterate is feasible
    LINE_SEARCH_FAILED = "line_search_failed"  #: no decrease along the QP direction
    QP_FAILED = "qp_failed"  #: a QP could not be solved; the last iterate is returned
    NUMERICAL_ERROR = "numerical_error"  #: NaN or inf in the model or the cost

    @property
    def converged(self) -> bool:
        """True for a first-order stationary point."""
        return self in (SQPStatus.CONVERGED, SQPStatus.MINIMAL_STEP)

    @property
    def usable(self) -> bool:
        """True if U is feasible and at least as good as the (feasible) initial guess."""
        return self in (SQPStatus.CONVERGED, SQPStatus.MINIMAL_STEP, SQPStatus.MAX_ITERATIONS,
                        SQPStatus.LINE_SEARCH_FAILED)


class SQPConvergenceWarning(UserWarning):
    """An SQP solve stopped without reaching a stationary point."""


@dataclass(frozen=True)
class SQPSettings:
    """Settings of the SQP loop."""

    max_iter: int = 50  #: i_SQP,max, the exact cap on SQP iterations (QP solves)
    kkt_tol: float = 1e-6  #: stationarity tolerance, relative to max(1, cost)
    #: minimal step, in units of each input's half bound range (0.05 N of 500)
    step_tol: float = 1e-4
    armijo: float = 1e-4  #: sufficient-decrease constant of the line search
    backtrack: float = 0.5  #: step-length reduction factor
    min_alpha: float = 1e-8  #: smallest step length tried
    warn: bool = True  #: warn on non-convergence (controllers record the status instead)

    def __post_init__(self) -> None:
        positive_int(self.max_iter, "max_iter")
        for name in ("kkt_tol", "step_tol", "armijo", "min_alpha"):
            positive_float(getattr(self, name), name)
        if not 0.0 < self.backtrack < 1.0:
            raise InvalidParameterError(f"backtrack must be in (0, 1), got {self.backtrack!r}")
        if not self.armijo < 0.5:
            raise InvalidParameterError(f"armijo must be below 0.5, got {self.armijo!r}")


@dataclass
class SQPResult:
    """Solution of one SQP solve."""

    status: SQPStatus
    message: str
    U: np.ndarray  #: inputs (N, nu)
    X: np.ndarray  #: predicted states (N + 1, nx)
    cost: float
    sqp_iterations: int
    qp_iterations: list[int | None]  #: the backend's count for each SQP iteration
    kkt: float  #: stationarity residual ||grad + A^T y||_inf (scaled inputs)
    #: seconds by phase: linearize (model Jacobians), condense (condensing or the sparse
    #: QP data), qp (the backend call), within it qp_update and qp_solve where the backend
    #: splits them (native OSQP), line_search, total
    timings: dict[str, float]
    #: (10) with the measured QP iterations, and a priori; always for the N nu inputs
    #: as the paper models the QP, whichever formulation solved it
    flops: dict[str, float]
    duals: np.ndarray | None = field(default=None, repr=False)

    @property
    def qp_iterations_total(self) -> int:
        """Sum of the reported QP iterations."""
        return int(sum(i for i in self.qp_iterations if i is not None))


#: Formulations of the QP of each SQP iteration.
FORMULATIONS = ("condensed", "sparse", "auto")
#: ``auto`` takes the sparse QP from this horizon on, for problems with at least
#: SPARSE_MIN_INPUTS inputs a stage. Measured by `sqpmpc bench` (horizon scaling): the
#: Falcon NMPC (4 inputs) crosses over between N = 10 and 20 (at N = 12, 0.41 ms sparse
#: against 0.49 ms condensed); the one-input subproblems of the distributed controllers
#: are faster condensed at every N up to 80.
SPARSE_FROM_HORIZON = 12
SPARSE_MIN_INPUTS = 2


def choose_formulation(formulation: str, horizon: int, n_inputs: int, backend: QPBackend) -> str:
    """``condensed`` or ``sparse``; ``auto`` picks by problem size on native OSQP."""
    if formulation not in FORMULATIONS:
        raise unknown_name("QP formulation", formulation, FORMULATIONS)
    native = isinstance(backend, OSQPBackend)
    if formulation == "auto":
        large = horizon >= SPARSE_FROM_HORIZON and n_inputs >= SPARSE_MIN_INPUTS
        return "sparse" if native and large else "condensed"
    if formulation == "sparse" and not native:
        raise InvalidParameterError(
            f"the sparse formulation runs on native OSQP, got backend {backend.name!r}; "
            "pass backend='osqp' or formulation='condensed'")
    return formulation


def _finite(model) -> bool:
    parts = model if isinstance(model, tuple) else (model,)
    return all(bool(np.isfinite(p).all()) for p in parts)


class SQPSolver:
    """Solve one OCP structure repeatedly; the QP workspace is kept between solves.

    Parameters
    ----------
    ocp : OCP
        Problem structure.
    backend : str or QPBackend
        ``osqp`` (native) or any name of :func:`sqpmpc.qp.available_backends`.
    settings : SQPSettings
        Loop settings.
    formulation : str
        QP of each iteration: ``condensed`` (dense, N nu variables), ``sparse`` (states
        kept as variables, banded; native OSQP only, see :mod:`sqpmpc.sparse`) or
        ``auto`` (sparse for large problems, see :data:`SPARSE_FROM_HORIZON`).
    """

    def __init__(self, ocp: OCP, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = "condensed") -> None:
        self.ocp = ocp
        self.backend = make_backend(backend)
        self.settings = settings or SQPSettings()
        lb, ub = ocp.lb.ravel(), ocp.ub.ravel()
        span = np.where(np.isfinite(lb) & np.isfinite(ub), 0.5 * (ub - lb), 1.0)
        self.scale = np.where(span > 0, span, 1.0)  # inputs in units of their bound range
        self._scale_outer = np.outer(self.scale, self.scale)
        self._W = np.ascontiguousarray(ocp.stage_weights)
        self._R = np.ascontiguousarray(ocp.R)
        self._duals: np.ndarray | None = None
        self.formulation = choose_formulation(formulation, ocp.horizon, ocp.nu, self.backend)
        self._sparse: SparseOSQP | None = None
        if self.formulation == "sparse":
            structure = SparseStructure(ocp.horizon, ocp.nx, ocp.nu, ocp.n_general, self._W,
                                        self._R, self.scale)
            assert isinstance(self.backend, OSQPBackend)  # choose_formulation checked it
            self._sparse = SparseOSQP(structure, self.backend.settings)
        #: what solves the QPs; its ``phase_time``, if any, splits the QP time
        self._qp_solver = self._sparse or self.backend

    def solve(self, x0, x_ref, u_ref=None, params=None, G=None, g=None, U0=None,
              max_iter: int | None = None, *, check: bool = True) -> SQPResult:
        """Solve from the initial guess ``U0`` (default zeros, clipped into the bounds).

        ``max_iter`` overrides ``settings.max_iter`` for this solve (rDMPC's lever).
        ``check=False`` skips the input validation for callers that built the data
        themselves (the controllers).
        """
        ocp, s = self.ocp, self.settings
        t_start = time.perf_counter()
        if check:
            x0, x_ref, u_ref, params, G, g = ocp.check_data(x0, x_ref, u_ref, params, G, g)
        else:
            if u_ref is None:
                u_ref = np.zeros((ocp.horizon, ocp.nu))
            if params is None:
                params = np.zeros((ocp.horizon, ocp.dynamics.n_params))
        max_iter = s.max_iter if max_iter is None else positive_int(max_iter, "max_iter")
        N, nu = ocp.horizon, ocp.nu
        lb, ub = ocp.lb, ocp.ub
        if check and U0 is not None and np.size(U0) != N * nu:
            raise DimensionError(f"U0 must hold N x nu = {N} x {nu} inputs, got shape "
                                 f"{np.shape(U0)}; pass an ({N}, {nu}) array or None")
        U = np.zeros((N, nu)) if U0 is None else np.array(U0, dtype=np.float64).reshape(N, nu)
        if not np.isfinite(U).all():
            U = np.nan_to_num(U)
        U = U.clip(lb, ub)
        scale = self.scale
        dyn, W, R = ocp.dynamics, self._W, self._R
        feasible = G is None or bool((G @ U.ravel() <= g + FEASIBILITY_TOL * (1 + np.abs(g))).all())
        t_qp = t_ls = 0.0
        self._phase = dict.fromkeys(("linearize", "condense"), 0.0)
        self._qp_phase0 = dict(getattr(self._qp_solver, "phase_time", {}))
        qp_iters: list[int | None] = []
        status, message, kkt = SQPStatus.MAX_ITERATIONS, "", np.inf
        y = self._duals if (self._duals is not None and
                            self._duals.size == N * nu + ocp.n_general) else None

        X, J, grad, model = self._model(x0, U, params, x_ref, u_ref)
        if not (np.isfinite(J) and np.isfinite(grad).all() and _finite(model)):
            return self._result(SQPStatus.NUMERICAL_ERROR, "NaN or inf in the model at the "
                                "initial guess", U, X, J, qp_iters, kkt, t_qp, t_ls, t_start, y)
        Gs = None if G is None else G * scale
        iteration = 0
        while iteration < max_iter:
            iteration += 1
            t0 = time.perf_counter()
            gs = grad * scale
            u_flat = U.ravel()
            h = None if G is None else g - G @ u_flat
            qp = self._qp(model, gs, (lb.ravel() - u_flat) / scale, (ub.ravel() - u_flat) / scale,
                          Gs, h, y)
            t_qp += time.perf_counter() - t0
            qp_iters.append(qp.iterations)
            if not qp.status.usable or qp.x is None or not np.isfinite(qp.x).all():
                status = SQPStatus.QP_FAILED
                message = f"QP {iteration} failed: {qp.message or qp.status.value}"
                break
            dz = qp.x
            y = qp.y
            residual = gs.copy()
            if y is not None:
                residual += y[:N * nu]
                if Gs is not None:
                    residual += Gs.T @ y[N * nu:]
            else:
                residual = self._hessian_product(model, dz)
            kkt = float(np.abs(residual).max())
            step = float(np.abs(dz).max())
            if feasible and kkt <= s.kkt_tol * max(1.0, abs(J)):
                status = SQPStatus.CONVERGED
                message = f"KKT residual {kkt:.2e} after {iteration} QPs"
                break
            if feasible and step <= s.step_tol:
                status, message = SQPStatus.MINIMAL_STEP, f"step {step:.2e} after {iteration} QPs"
                break
            # Backtracking Armijo line search on the cost; the first step from an
            # infeasible guess is taken whole, which satisfies the linear rows exactly.
            t0 = time.perf_counter()
            d = (dz * scale).reshape(N, nu)
            slope = float(grad @ d.ravel())
            if feasible and -slope <= DECREASE_RTOL * max(1.0, abs(J)):
                t_ls += time.perf_counter() - t0
                status = SQPStatus.MINIMAL_STEP
                message = f"predicted decrease {-slope:.2e} below rounding after {iteration} QPs"
                break
            alpha = 1.0
            accepted = False
            while alpha >= s.min_alpha:
                U_try = (U + alpha * d).clip(lb, ub)
                X_try = dyn.rollout(x0, U_try, params)
                J_try = condensing.cost(X_try, U_try, x_ref, u_ref, W, R)
                if np.isfinite(J_try) and (not feasible or J_try <= J + s.armijo * alpha * slope):
                    accepted = True
                    break
                alpha *= s.backtrack
            t_ls += time.perf_counter() - t0
            if not accepted:
                status = SQPStatus.LINE_SEARCH_FAILED
                message = (f"no sufficient decrease along QP direction {iteration} "
                           f"(slope {slope:.2e})")
                break
            U, feasible = U_try, True
            stalled = alpha < 1.0 and J - J_try <= DECREASE_RTOL * max(1.0, abs(J))
            if step <= s.step_tol or stalled:
                # A full step this small leaves a smaller one for the next QP: stop rather
                # than pay a QP to confirm it. A cut step that no longer lowers the cost is
                # the QP's own inexactness: another QP would return it again.
                X, J = X_try, J_try
                status = SQPStatus.MINIMAL_STEP
                message = (f"step {alpha * step:.2e} (alpha {alpha:.2g}) after {iteration} QPs"
                           + (", no further decrease" if stalled else ""))
                break
            if iteration == max_iter:
                X, J = X_try, J_try
                message = f"stopped at i_SQP,max = {max_iter}"
                break
            X, J, grad, model = self._model(x0, U, params, x_ref, u_ref)
            if not np.isfinite(J):
                status, message = SQPStatus.NUMERICAL_ERROR, "NaN or inf in the model"
                break
        if status is SQPStatus.QP_FAILED and not feasible:
            message += " (the initial guess violates G U <= g)"
        self._duals = y
        return self._result(status, message, U, X, J, qp_iters, kkt, t_qp, t_ls, t_start, y)

    def _model(self, x0, U, params, x_ref, u_ref):
        """Linearize at U: ``(X, J, gradient, QP data)`` of the formulation in use."""
        t0 = time.perf_counter()
        X, A, B = self.ocp.dynamics.linearize(x0, U, params)
        t1 = time.perf_counter()
        if self._sparse is None:
            J, grad, model = condensing.condense(X, A, B, U, x_ref, u_ref, self._W, self._R)
        else:
            J, grad, q, values = sparse_terms(X, A, B, U, x_ref, u_ref, self._W, self._R,
                                              self.scale)
            model = (q, values)
        self._phase["linearize"] += t1 - t0
        self._phase["condense"] += time.perf_counter() - t1
        return X, J, grad, model

    def _qp(self, model, gs, lbs, ubs, Gs, h, y):
        """The QP in the scaled input steps, condensed (dense) or sparse."""
        if self._sparse is None:
            return self.backend.solve(model * self._scale_outer, gs, lbs, ubs, Gs, h, None, y)
        return self._sparse.solve(model[0], model[1], lbs, ubs, Gs, h)

    def _hessian_product(self, model, dz):
        """Hs dz, for a backend that returns no duals (condensed only: sparse gives duals)."""
        return (model * self._scale_outer) @ dz

    def _result(self, status, message, U, X, J, qp_iters, kkt, t_qp, t_ls, t_start, y):
        measured, a_priori = sqp_flops(self.ocp.n_decision, qp_iters, self.backend.eps)
        if self.settings.warn and not status.converged:
            warnings.warn(f"SQP did not converge: {status.value}: {message}",
                          SQPConvergenceWarning, stacklevel=3)
        total = time.perf_counter() - t_start
        timings = {**self._phase, "qp": t_qp, "line_search": t_ls, "total": total}
        phase = getattr(self._qp_solver, "phase_time", None)
        if phase:  # the backend's own split of the QP time
            timings["qp_update"] = phase["update"] - self._qp_phase0.get("update", 0.0)
            timings["qp_solve"] = phase["solve"] - self._qp_phase0.get("solve", 0.0)
        return SQPResult(status=status, message=message, U=U, X=X, cost=float(J),
                         sqp_iterations=len(qp_iters), qp_iterations=qp_iters, kkt=kkt,
                         timings=timings,
                         flops={"measured": measured, "a_priori": a_priori}, duals=y)


def solve(ocp: OCP, x0, x_ref, u_ref=None, params=None, G=None, g=None, U0=None, *,
          backend: str | QPBackend = "osqp", settings: SQPSettings | None = None,
          formulation: str = "condensed") -> SQPResult:
    """Solve one OCP instance from scratch (a new QP workspace); see :class:`SQPSolver`."""
    return SQPSolver(ocp, backend, settings, formulation).solve(x0, x_ref, u_ref, params, G, g, U0)
