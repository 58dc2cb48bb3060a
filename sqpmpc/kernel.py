"""The SQP algorithm's decisions, compiled once and called by both drivers.

A driver runs ``begin; while running: solve the QP; after_qp``. Only the QP solve differs
between the two: the compiled driver (:mod:`sqpmpc.compiled`) calls OSQP's C API, the
plain one (:mod:`sqpmpc.plain`) any backend in Python. Everything else is here, once:
the linearization and the formulation's QP data, the QP outcome test, stationarity and
the minimal-step test, the slope and its rounding test, the Armijo line search, the
acceptance, the stop tests and the status codes. The real-time iteration likewise:
:func:`rti_prepare`, :func:`rti_shift` and :func:`rti_step`.

Each function reads and writes one :class:`sqpmpc.workspace.Workspace`. The model enters
by the addresses of its C kernels (:class:`sqpmpc.dynamics.CompiledKernels`; a Python
model through :mod:`sqpmpc.callbacks`), so these functions are cached on disk like any
other. A function that Python calls has an entry point of its own (``*_entry``): a
cached function called from Python and also linked into another cached kernel once
failed in a process with a warm cache ("SystemError ... descr is NULL").
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numba import njit

from . import closed_loop
from .ccall import c_function
from .condensing import condense, cost
from .qp.osqp_c import finite_problem
from .sparse import sparse_terms
from .vehicle import REFERENCE_FOUND


class SQPStatus(Enum):
    """Outcome of one SQP solve."""

    CONVERGED = "converged"  #: KKT residual below tolerance
    MINIMAL_STEP = "minimal_step"  #: the step fell below step_tol (a stationary point)
    MAX_ITERATIONS = "max_iterations"  #: stopped at i_SQP,max; the iterate is feasible
    LINE_SEARCH_FAILED = "line_search_failed"  #: no decrease along the QP direction
    QP_FAILED = "qp_failed"  #: a QP could not be solved; the last iterate is returned
    NUMERICAL_ERROR = "numerical_error"  #: NaN or inf in the model or the cost
    #: stopped after the iteration that ended past its deadline; the iterate is feasible
    DEADLINE = "stopped_at_deadline"

    @property
    def converged(self) -> bool:
        """True for a first-order stationary point."""
        return self in (SQPStatus.CONVERGED, SQPStatus.MINIMAL_STEP)

    @property
    def usable(self) -> bool:
        """True if U is feasible and at least as good as the (feasible) initial guess."""
        return self.code in USABLE

    @property
    def code(self) -> int:
        """The status's code in compiled code: its place in this enum."""
        return _BY_CODE.index(self)

    @staticmethod
    def of(code: int) -> SQPStatus:
        """The status of a code (:attr:`code`)."""
        return _BY_CODE[code]


_BY_CODE = tuple(SQPStatus)
# The status codes of compiled code; RUNNING while the loop goes on.
CONVERGED = SQPStatus.CONVERGED.code
MINIMAL_STEP = SQPStatus.MINIMAL_STEP.code
MAX_ITERATIONS = SQPStatus.MAX_ITERATIONS.code
LINE_SEARCH_FAILED = SQPStatus.LINE_SEARCH_FAILED.code
QP_FAILED = SQPStatus.QP_FAILED.code
NUMERICAL_ERROR = SQPStatus.NUMERICAL_ERROR.code
STOPPED_AT_DEADLINE = SQPStatus.DEADLINE.code
RUNNING = -1
#: The codes of the usable statuses (:attr:`SQPStatus.usable`, and compiled code's test).
USABLE = (CONVERGED, MINIMAL_STEP, MAX_ITERATIONS, LINE_SEARCH_FAILED, STOPPED_AT_DEADLINE)
# What ended a MINIMAL_STEP solve (for its message).
STEP_SMALL, DECREASE_ROUNDING, STEP_AFTER_SEARCH, STALLED = range(4)
# How a solve's deadline is read: none, the wall clock, or the time a cost clock charges.
NO_DEADLINE, WALL_DEADLINE, COST_DEADLINE = range(3)
# How the exact Hessian is made definite: mirroring or projection (Gauss-Newton's is None).
EXACT_MIRROR, EXACT_PROJECT = 1, 2
#: Feasibility tolerance of the general rows G U <= g at the initial guess, relative to 1 + |g|.
FEASIBILITY_TOL = 1e-9
#: A QP's iteration count its backend does not report.
NOT_REPORTED = -1
#: Why an RTI feedback's QP was left unsolved, in words (its shifted data not finite).
UNSOLVED = "its data are not finite"

# The model's C kernels: (N, data, ...) with every array a pointer to float64 memory.
_linearize = c_function("lppppppp", returns_int=False)  # x0, U, params -> X, A, B
_rollout = c_function("lppppp", returns_int=False)  # x0, U, params -> X
_stage_hessian = c_function("lpppppp", returns_int=False)  # X, U, params, lam -> H
_clock_gettime = c_function("ip", returns_int=True)  # clock_gettime(clockid, timespec*)
# A reference's lookup (sqpmpc.vehicle.ReferenceKernel): n_times, nx, data, t0, dt, x_now, x_ref
_states_into = c_function("llpddpp", returns_int=True)
#: Linux's CLOCK_MONOTONIC, the clock of ``time.perf_counter``.
CLOCK_MONOTONIC = 1


@njit(cache=True, nogil=True)
def copy_into(dst, src):
    """``dst[...] = src`` entry by entry, for two C-contiguous arrays of one size.

    An array-to-array slice assignment compiles numba's formatted shape-mismatch message
    for each pair of ranks (seconds of a first compile); this loop compiles to a copy.
    """
    d, s = dst.reshape(dst.size), src.reshape(src.size)
    for i in range(d.size):
        d[i] = s[i]


@njit(cache=True, nogil=True)
def monotonic(clock):
    """Seconds on CLOCK_MONOTONIC through ``clock_gettime`` at address ``clock``; 0 if none."""
    if clock == 0:
        return 0.0
    spec = np.zeros(2, dtype=np.int64)  # struct timespec {tv_sec, tv_nsec}
    _clock_gettime(clock, (np.int32(CLOCK_MONOTONIC), spec.ctypes.data))
    return spec[0] + 1e-9 * spec[1]


# -- the model -------------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def linearize(model, data, x0, U, params, nx):
    """X (N+1, nx), A (N, nx, nx), B (N, nx, nu) from the model's linearize kernel."""
    N, nu = U.shape
    X = np.empty((N + 1, nx))
    A = np.empty((N, nx, nx))
    B = np.empty((N, nx, nu))
    _linearize(model[0], (N, data.ctypes.data, x0.ctypes.data, U.ctypes.data,
                          params.ctypes.data, X.ctypes.data, A.ctypes.data, B.ctypes.data))
    return X, A, B


@njit(cache=True, nogil=True)
def rollout(model, data, x0, U, params, nx):
    """X (N+1, nx) from the model's rollout kernel."""
    N = U.shape[0]
    X = np.empty((N + 1, nx))
    _rollout(model[1], (N, data.ctypes.data, x0.ctypes.data, U.ctypes.data,
                        params.ctypes.data, X.ctypes.data))
    return X


@njit(cache=True, nogil=True)
def exact_hessian(model, data, X, A, B, U, params, x_ref, W, H):
    """Add the second-order term of the condensed cost to the Gauss-Newton ``H`` (in place).

    With the adjoints ``lam_N = 2 W_N e_N``, ``lam_k = 2 W_k e_k + A_k^T lam_{k+1}``, the
    exact Hessian of ``J(U)`` is ``H_GN + sum_k T_k^T L_k T_k``, where ``L_k`` is the
    Hessian of ``lam_{k+1}^T F(x_k, u_k)`` in ``(x_k, u_k)`` (the model's stage_hessian
    kernel) and ``T_k = [dx_k/dU; du_k/dU]``. A model without that kernel (address 0)
    makes H NaN, which ends the solve as a numerical error, rather than calling address 0.
    """
    N, nu = U.shape
    if model[2] == 0:
        H.fill(np.nan)
        return
    nx = X.shape[1]
    n = N * nu
    lam = np.empty((N, nx))  # lam[k] multiplies F(x_k, u_k), i.e. the adjoint lam_{k+1}
    adjoint = 2.0 * (W[N] @ (X[N] - x_ref[N]))
    for k in range(N - 1, -1, -1):
        lam[k] = adjoint
        if k > 0:
            adjoint = 2.0 * (W[k] @ (X[k] - x_ref[k])) + A[k].T @ adjoint
    width = nx + nu
    L = np.empty((N, width, width))
    _stage_hessian(model[2], (N, data.ctypes.data, X.ctypes.data, U.ctypes.data,
                              params.ctypes.data, lam.ctypes.data, L.ctypes.data))
    S = np.zeros((nx, n))  # dx_k/dU, zero at k = 0
    T = np.zeros((width, n))
    for k in range(N):
        T[:nx] = S
        T[nx:] = 0.0
        for j in range(nu):
            T[nx + j, k * nu + j] = 1.0
        H += T.T @ (L[k] @ T)
        S = A[k] @ S
        for i in range(nx):
            for j in range(nu):
                S[i, k * nu + j] += B[k, i, j]


@njit(cache=True, nogil=True)
def make_definite(H, mode, floor):
    """Eigenvalues below ``floor`` mirrored (|lambda|) or projected (to ``floor``)."""
    values, vectors = np.linalg.eigh(0.5 * (H + H.T))
    if values[0] >= floor:
        return H
    for i in range(values.size):
        v = abs(values[i]) if mode == EXACT_MIRROR else values[i]
        values[i] = max(v, floor)
    return (vectors * values) @ vectors.T


@njit(cache=True, nogil=True)
def condensed_data(X, A, B, U, x_ref, u_ref, W, R, scale, hessian, floor, model, data, params):
    """``(J, gradient, Hessian)`` of the condensed QP at U, in unscaled inputs.

    ``hessian``: None for Gauss-Newton (the exact Hessian's code is then pruned before
    numba types it), else EXACT_MIRROR or EXACT_PROJECT.
    """
    J, grad, H = condense(X, A, B, U, x_ref, u_ref, W, R)
    if hessian is not None:
        exact_hessian(model, data, X, A, B, U, params, x_ref, W, H)
        if _all_finite(H):  # else the QP's check ends the solve as a numerical error
            # the floor is in scaled units (the QP's): divide by the scale on both sides
            outer = np.outer(scale, scale)
            H = make_definite(H * outer, hessian, floor) / outer
    return J, grad, H


@njit(cache=True, nogil=True)
def x0_gradient(A, B, W):
    """d(gradient)/dx0 of the condensed Gauss-Newton model, ``2 sum_k S_k^T W_k Phi_k``.

    ``Phi_k = dx_k/dx0 = A_{k-1} ... A_0``; with it the RTI feedback moves the gradient
    prepared at a predicted x0 to the measured one, ``g + Gx (x0 - x0_pred)``.
    """
    N, nx, nu = B.shape
    n = N * nu
    Gx = np.zeros((n, nx))
    St = np.zeros((n, nx))
    Phi = np.eye(nx)
    for k in range(N):
        m = k * nu
        if m > 0:
            St[:m] = St[:m] @ A[k].T
        St[m:m + nu] = B[k].T
        Phi = A[k] @ Phi
        Gx[:m + nu] += 2.0 * (St[:m + nu] @ (W[k + 1] @ Phi))
    return Gx


# -- the QP of an iteration ------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _all_finite(values):
    for v in values.ravel():
        if not np.isfinite(v):
            return False
    return True


@njit(cache=True, nogil=True)
def _step_bounds(ws, offset):
    """Scaled step bounds from row ``offset`` on: inputs, then the rows G du <= g - G u."""
    lower, upper, scale = ws.lower, ws.upper, ws.scale
    u, lb, ub = ws.U.ravel(), ws.lb.ravel(), ws.ub.ravel()
    n = scale.size
    for i in range(n):
        lower[offset + i] = (lb[i] - u[i]) / scale[i]
        upper[offset + i] = (ub[i] - u[i]) / scale[i]
    h = ws.g - ws.G @ u
    for i in range(h.size):
        lower[offset + n + i] = -np.inf
        upper[offset + n + i] = h[i]


@njit(cache=True, nogil=True)
def _sparse_qp(ws, X, A, B):
    """The sparse QP's q, constraint values and bounds at the iterate; returns J."""
    J, grad, q, values = sparse_terms(X, A, B, ws.U, ws.x_ref, ws.u_ref, ws.W, ws.R, ws.scale)
    copy_into(ws.grad, grad)
    copy_into(ws.q, q)
    n_values, Gs = values.size, ws.Gs.ravel()
    for k in range(ws.to_csc.size):
        e = ws.to_csc[k]
        ws.A_values[k] = values[e] if e < n_values else Gs[e - n_values]
    n_dyn = ws.settings[0].n_dyn
    for i in range(n_dyn):  # the dynamics rows; an RTI feedback moves the first ones
        ws.lower[i] = ws.upper[i] = 0.0
    _step_bounds(ws, n_dyn)
    return J


@njit(cache=True, nogil=True)
def _condensed_qp(ws, X, A, B):
    """The condensed QP's scaled Hessian, q and bounds at the iterate; returns J."""
    s, scale = ws.settings[0], ws.scale
    J, grad, H = condensed_data(X, A, B, ws.U, ws.x_ref, ws.u_ref, ws.W, ws.R, scale,
                                ws.exact, s.eigen_floor, ws.model, ws.model_data, ws.params)
    copy_into(ws.grad, grad)
    n = scale.size
    for i in range(n):
        ws.q[i] = grad[i] * scale[i]
        for j in range(n):
            ws.H[i, j] = H[i, j] * (scale[i] * scale[j])
    _step_bounds(ws, 0)
    return J


@njit(cache=True, nogil=True)
def _formulation_qp(ws, sparse, X, A, B):
    """The QP of the formulation: ``(J, its matrix's values)``; ``sparse`` None: condensed.

    ``sparse`` is an argument so that numba prunes the other formulation before typing.
    """
    if sparse is not None:
        return _sparse_qp(ws, X, A, B), ws.A_values
    return _condensed_qp(ws, X, A, B), ws.H.ravel()


@njit(cache=True, nogil=True)
def _linearize_qp(ws):
    """Linearize at the iterate and write X, J, the gradient and the QP: ``(A, B, finite)``.

    ``finite``: J and every QP entry finite, no bound NaN and every lower <= upper.
    """
    X, A, B = linearize(ws.model, ws.model_data, ws.x0, ws.U, ws.params, ws.x0.size)
    copy_into(ws.X, X)
    J, matrix = _formulation_qp(ws, ws.sparse, X, A, B)
    ws.state[0].J = J
    finite = np.isfinite(J) and finite_problem(ws.q, ws.lower, ws.upper, matrix, ws.Gs.ravel())
    return A, B, finite


# -- the decisions ---------------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _meets_rows(G, g, U):
    """Whether U meets the general rows G U <= g (to FEASIBILITY_TOL relative)."""
    u = U.ravel()
    for i in range(G.shape[0]):
        if G[i] @ u > g[i] + FEASIBILITY_TOL * (1.0 + abs(g[i])):
            return False
    return True


@njit(cache=True, nogil=True)
def _start_at_guess(ws):
    """A fresh loop state; the guess (non-finite entries zeroed) clipped into the bounds."""
    st = ws.state[0]
    st.status, st.detail, st.iteration = RUNNING, 0, 0
    st.kkt, st.step, st.alpha, st.slope, st.qp_seconds = np.inf, 0.0, 1.0, 0.0, 0.0
    st.has_duals = st.rti_ok = False
    U, lb, ub = ws.U, ws.lb, ws.ub
    for k in range(U.shape[0]):
        for i in range(U.shape[1]):
            u = U[k, i] if np.isfinite(U[k, i]) else 0.0
            U[k, i] = min(max(u, lb[k, i]), ub[k, i])
    G, Gs, scale = ws.G, ws.Gs, ws.scale
    for i in range(G.shape[0]):
        for j in range(G.shape[1]):
            Gs[i, j] = G[i, j] * scale[j]
    st.feasible = st.initially_feasible = _meets_rows(ws.G, ws.g, U)


@njit(cache=True, nogil=True)
def begin(ws):
    """Start a solve at the guess: its feasibility, its linearization and its QP.

    A controller's step (the ``closed_loop`` record active) starts from its warm start;
    its driver settles it when the solve has ended (:func:`end_step`).
    """
    stepping = ws.closed_loop[0].active
    if stepping:  # the warm start: the shifted previous plan (16), else the guess clipped
        if ws.closed_loop[0].has_previous:
            closed_loop.shift_into(ws.guess, ws.previous)
        else:
            closed_loop.clip_into(ws.guess, ws.guess, ws.closed_loop[0].limit)
        copy_into(ws.U, ws.guess)
    _start_at_guess(ws)
    _, _, finite = _linearize_qp(ws)
    if not (finite and _all_finite(ws.grad)):
        ws.state[0].status = NUMERICAL_ERROR


# -- a controller's step around the solve (sqpmpc.closed_loop) -----------------------------
@njit(cache=True, nogil=True)
def look_up_reference(ws):
    """x_ref from the reference kernel at the step's times, if the step asks; False: it missed.

    The times are ``t + k dt``, k = 0..N, as a controller's ``t + np.arange(N + 1) * dt``;
    the heading's branch follows ``x0``. A miss leaves x_ref to Python
    (:data:`sqpmpc.vehicle.REFERENCE_MISSED`): the step then solves nothing.
    """
    cl = ws.closed_loop[0]
    cl.missed = False
    if cl.look_up:
        x_ref = ws.x_ref
        code = _states_into(ws.reference[0], (x_ref.shape[0], x_ref.shape[1],
                                              ws.reference_data.ctypes.data, cl.t, cl.dt,
                                              ws.x0.ctypes.data, x_ref.ctypes.data))
        cl.missed = code != REFERENCE_FOUND
    return not cl.missed


@njit(cache=True, nogil=True)
def end_step(ws, reason, U, values_only):
    """Settle a step on its solve's ``U``, and its safe command's values (or only these).

    ``reason`` is a refusal code of :mod:`sqpmpc.closed_loop`; -1: test ``U`` and the
    solve's status. ``values_only``: the auxiliary law's thrusts are in ``chosen``.
    """
    cl = ws.closed_loop[0]
    if not values_only:
        if reason < 0:
            usable = False
            for code in USABLE:
                usable = usable or ws.state[0].status == code
            reason = closed_loop.refusal(usable, U, cl.limit)
        closed_loop.settle(cl, reason, U, ws.guess, ws.previous, ws.chosen, ws.computed)
    if not cl.needs_law or values_only:
        cl.excess = closed_loop.safe_values(ws.chosen, ws.computed, cl.has_computed,
                                            ws.chosen[:0], np.inf, cl.limit, ws.command_map,
                                            ws.thrusts, ws.tau)


@njit(cache=True, nogil=True)
def _stationary(ws):
    """The KKT and minimal-step tests at the QP's step ``dz``: True if the solve ends.

    The residual is ``S grad + [I; G S]^T y`` at the QP's duals; without duals, the QP's
    own ``S H S dz``.
    """
    st, s, n = ws.state[0], ws.settings[0], ws.scale.size
    if st.has_duals:
        residual = ws.grad * ws.scale + ws.y[:n] + ws.Gs.T @ ws.y[n:]
    else:
        residual = ws.H @ ws.dz
    st.kkt = np.abs(residual).max()
    st.step = np.abs(ws.dz).max()
    if st.feasible and st.kkt <= s.kkt_tol * max(1.0, abs(st.J)):
        st.status = CONVERGED
    elif st.feasible and st.step <= s.step_tol:
        st.status, st.detail = MINIMAL_STEP, STEP_SMALL
    return st.status != RUNNING


@njit(cache=True, nogil=True)
def _line_search(ws, d):
    """Backtracking Armijo search along ``d``: ``(accepted, J at the accepted point)``.

    The accepted point goes to ``U_try`` and ``X_try``. From an infeasible guess the
    first step is taken whole; it meets the linear rows.
    """
    st, s = ws.state[0], ws.settings[0]
    alpha = 1.0
    while alpha >= s.min_alpha:
        U_try = np.minimum(np.maximum(ws.U + alpha * d, ws.lb), ws.ub)
        X_try = rollout(ws.model, ws.model_data, ws.x0, U_try, ws.params, ws.x0.size)
        J_try = cost(X_try, U_try, ws.x_ref, ws.u_ref, ws.W, ws.R)
        sufficient = J_try <= st.J + s.armijo * alpha * st.slope
        if np.isfinite(J_try) and (not st.feasible or sufficient):
            st.alpha = alpha
            copy_into(ws.U_try, U_try)
            copy_into(ws.X_try, X_try)
            return True, J_try
        alpha *= s.backtrack
    st.alpha = alpha
    return False, st.J


@njit(cache=True, nogil=True)
def past_deadline(options, iterations, qp_iterations):
    """Whether a solve is past its deadline after ``iterations`` SQP iterations.

    WALL_DEADLINE reads CLOCK_MONOTONIC; COST_DEADLINE compares the time a cost clock
    charges, ``cost_start + cost_sqp iterations + cost_qp qp_iterations`` (s), so the
    stop is the same on any machine; NO_DEADLINE never stops.
    """
    o = options[0]
    if o.deadline_kind == WALL_DEADLINE:
        return monotonic(o.clock) >= o.deadline
    if o.deadline_kind == COST_DEADLINE:
        return o.cost_start + o.cost_sqp * iterations + o.cost_qp * qp_iterations >= o.deadline
    return False


@njit(cache=True, nogil=True)
def _reported(qp_iters, count):
    """The sum of the first ``count`` reported QP iteration counts."""
    total = 0
    for i in range(count):
        if qp_iters[i] != NOT_REPORTED:
            total += qp_iters[i]
    return total


@njit(cache=True, nogil=True)
def _accept(ws, J_try):
    """Move to the searched point; then whether the solve stops there (and why).

    A full step this small leaves a smaller one for the next QP: stop rather than pay a
    QP to confirm it. A cut step that no longer lowers the cost is the QP's own
    inexactness: another QP would return it again. Then i_SQP,max and the deadline.
    """
    st, s = ws.state[0], ws.settings[0]
    stalled = st.alpha < 1.0 and st.J - J_try <= s.decrease_rtol * max(1.0, abs(st.J))
    copy_into(ws.U, ws.U_try)
    copy_into(ws.X, ws.X_try)
    st.J, st.feasible = J_try, True
    if st.step <= s.step_tol or stalled:
        st.status, st.detail = MINIMAL_STEP, STALLED if stalled else STEP_AFTER_SEARCH
    elif st.iteration == ws.options[0].max_iter:
        st.status = MAX_ITERATIONS
    elif past_deadline(ws.options, st.iteration, _reported(ws.qp_iters, st.iteration)):
        st.status = STOPPED_AT_DEADLINE
    return st.status != RUNNING


@njit(cache=True, nogil=True)
def after_qp(ws, usable, qp_iterations, has_duals):
    """Everything after a QP whose step and duals are in ``dz`` and ``y``.

    ``usable``: the QP's solver gave a step. Records its iteration count; ends the solve
    if the step is not finite, at a stationary point or a rounding-sized decrease, if the
    line search fails or a stop test holds; else linearizes at the new iterate and writes
    the next QP. Returns whether the QP's step was usable (its duals then warm-start the
    next QP).
    """
    st, s = ws.state[0], ws.settings[0]
    ws.qp_iters[st.iteration] = qp_iterations
    st.iteration += 1
    st.has_duals = has_duals
    if not (usable and _all_finite(ws.dz)):
        st.status = QP_FAILED
        return False
    if _stationary(ws):
        return True
    d = (ws.dz * ws.scale).reshape(ws.U.shape)
    st.slope = ws.grad @ d.ravel()
    if st.feasible and -st.slope <= s.decrease_rtol * max(1.0, abs(st.J)):
        st.status, st.detail = MINIMAL_STEP, DECREASE_ROUNDING
        return True
    accepted, J_try = _line_search(ws, d)
    if not accepted:
        st.status = LINE_SEARCH_FAILED
    elif not _accept(ws, J_try):
        _, _, finite = _linearize_qp(ws)
        if not finite:
            st.status = NUMERICAL_ERROR
    return True


# -- the real-time iteration -----------------------------------------------------------------
@njit(cache=True, nogil=True)
def rti_prepare(ws):
    """Preparation at the predicted ``x0`` and the guess: the QP but its x0 terms.

    Writes the QP, its linear term at the predicted x0 (``q_prepared``) and how x0
    enters it (``sensitivity``): the gradient's ``Gx`` (condensed) or ``A_0`` (sparse,
    whose first dynamics rows become ``A_0 dx0``). ``rti_ok`` says whether it is finite.
    """
    _start_at_guess(ws)
    A, B, finite = _linearize_qp(ws)
    _rti_sensitivity(ws, ws.sparse, A, B)
    copy_into(ws.q_prepared, ws.q)
    ws.state[0].rti_ok = finite and _all_finite(ws.grad)


@njit(cache=True, nogil=True)
def _rti_sensitivity(ws, sparse, A, B):
    """How x0 enters the QP: ``A_0`` (sparse) or the gradient's ``Gx`` (``sparse`` None)."""
    if sparse is not None:
        copy_into(ws.sensitivity, A[0])
    else:
        copy_into(ws.sensitivity, x0_gradient(A, B, ws.W))


@njit(cache=True, nogil=True)
def _rti_shifted_qp(ws, sparse, shift):
    """The x0 terms of the feedback QP: the first dynamics rows (sparse) or q (condensed)."""
    if sparse is not None:
        copy_into(ws.q, ws.q_prepared)
        for i in range(shift.size):
            ws.lower[i] = ws.upper[i] = shift[i]
    else:
        for i in range(ws.q.size):
            ws.q[i] = ws.q_prepared[i] + shift[i] * ws.scale[i]


@njit(cache=True, nogil=True)
def rti_shift(ws):
    """The feedback QP at the measured ``x0_feedback``; False if it is not finite."""
    shift = ws.sensitivity @ (ws.x0_feedback - ws.x0)
    _rti_shifted_qp(ws, ws.sparse, shift)
    return ws.state[0].rti_ok and _all_finite(ws.q) and _all_finite(shift)


@njit(cache=True, nogil=True)
def rti_step(ws, usable, qp_iterations, has_duals):
    """The feedback's full step from the prepared guess, clipped, into ``U_try``; or QP_FAILED.

    A failed QP leaves the prepared guess. Either way ``X_try`` and J are those of
    ``U_try`` from the measured state; the preparation stays for another feedback.
    Returns whether the QP's step was usable.
    """
    st = ws.state[0]
    ws.qp_iters[0] = qp_iterations
    st.iteration, st.has_duals = 1, has_duals
    usable = usable and _all_finite(ws.dz)
    if usable:
        d = (ws.dz * ws.scale).reshape(ws.U.shape)
        copy_into(ws.U_try, np.minimum(np.maximum(ws.U + d, ws.lb), ws.ub))
        st.status = MAX_ITERATIONS
    else:
        copy_into(ws.U_try, ws.U)
        st.status = QP_FAILED
    copy_into(ws.X_try, rollout(ws.model, ws.model_data, ws.x0_feedback, ws.U_try, ws.params,
                                ws.x0.size))
    st.J = cost(ws.X_try, ws.U_try, ws.x_ref, ws.u_ref, ws.W, ws.R)
    return usable


# -- entry points for Python callers (the plain driver) ---------------------------------------
@njit(cache=True, nogil=True)
def begin_entry(ws):
    """:func:`begin`, for Python callers."""
    begin(ws)


@njit(cache=True, nogil=True)
def after_qp_entry(ws, usable, qp_iterations, has_duals):
    """:func:`after_qp`, for Python callers."""
    return after_qp(ws, usable, qp_iterations, has_duals)


@njit(cache=True, nogil=True)
def rti_prepare_entry(ws):
    """:func:`rti_prepare`, for Python callers."""
    rti_prepare(ws)


@njit(cache=True, nogil=True)
def rti_shift_entry(ws):
    """:func:`rti_shift`, for Python callers."""
    return rti_shift(ws)


@njit(cache=True, nogil=True)
def rti_step_entry(ws, usable, qp_iterations, has_duals):
    """:func:`rti_step`, for Python callers."""
    return rti_step(ws, usable, qp_iterations, has_duals)


@njit(cache=True, nogil=True)
def look_up_entry(ws):
    """:func:`look_up_reference`, for Python callers (the plain driver)."""
    return look_up_reference(ws)


@njit(cache=True, nogil=True)
def settle_entry(ws, reason, U, values_only):
    """:func:`end_step` on a plan ``U`` (N, nu), for Python callers."""
    end_step(ws, reason, U, values_only)


@njit(cache=True, nogil=True)
def line_search_entry(ws, d):
    """:func:`_line_search` along ``d`` (N, nu) from the workspace's iterate, for tests."""
    return _line_search(ws, d)
