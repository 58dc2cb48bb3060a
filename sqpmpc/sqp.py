"""The SQP solver: it validates, chooses the path, packs the workspace, assembles the result.

Single shooting: the decision variables are the N m inputs, so (9)-(10) apply as the
paper writes them. The Gauss-Newton Hessian ``2 (S^T W S + R)`` is positive
semidefinite (definite, since R is), so every QP is convex.

The loop and its decisions are :mod:`sqpmpc.kernel`'s, run by one of two drivers: the
compiled one on OSQP's or DAQP's C API (:mod:`sqpmpc.compiled`) or the plain one on any
backend (:mod:`sqpmpc.plain`). Both read and write one workspace (:mod:`sqpmpc.workspace`).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, fields

import numpy as np

from . import kernel
from .callbacks import PythonKernels
from .ccall import monotonic_clock
from .clock import Clock
from .closed_loop import CLOSED_LOOP
from .compiled import CompiledDAQP, CompiledSQP, c_api_reason, compiled_unavailable
from .dynamics import CompiledDynamics, CompiledKernels
from .errors import DimensionError, InvalidParameterError, unknown_name
from .flops import sqp_flops
from .iteration_qp import DEFAULT_FORMULATION, choose_formulation, make_iteration_qp
from .kernel import SQPStatus
from .ocp import OCP
from .plain import PlainSQP
from .qp import DAQPBackend, OSQPBackend, QPBackend, daqp_c, make_backend
from .sparse import SparseStructure
from .validation import positive_float, positive_int
from .vehicle import ReferenceKernel
from .workspace import OPTIONS, SETTINGS, STATE, Outcome, WorkspaceArrays, entry_point

__all__ = ["HESSIANS", "SQPConvergenceWarning", "SQPResult", "SQPSettings", "SQPSolver",
           "SQPStatus", "Timings", "solve"]

#: Largest half bound range used to scale an input; wider ranges leave it unscaled.
SCALE_LIMIT = 1e8
#: Hessians of the QPs: Gauss-Newton, or the exact Lagrangian Hessian made positive
#: definite (``exact`` is ``exact-mirror``, chosen by measurement: docs/engine.md).
HESSIANS = ("gauss-newton", "exact", "exact-mirror", "exact-project")
#: Each Hessian as the workspace's ``exact`` field: None prunes the exact Hessian's code.
_HESSIAN_CODES = {"gauss-newton": None, "exact": kernel.EXACT_MIRROR,
                  "exact-mirror": kernel.EXACT_MIRROR, "exact-project": kernel.EXACT_PROJECT}
#: ``compiled`` choices: ``auto`` takes the compiled path where it can run.
COMPILED = ("auto", True, False)
#: The optional inputs of a solve whose defaults the workspace holds at set-up.
_DEFAULTS = ("u_ref", "params", "lb", "ub")


class SQPConvergenceWarning(UserWarning):
    """An SQP solve stopped without reaching a stationary point."""


@dataclass(frozen=True)
class SQPSettings:
    """Settings of the SQP loop."""

    max_iter: int = 50  #: i_SQP,max, the exact cap on SQP iterations (QP solves)
    kkt_tol: float = 1e-6  #: stationarity tolerance, relative to max(1, cost)
    #: minimal step, in units of each input's half bound range (1e-4: 0.05 N of 500); the
    #: closed-loop controllers use :data:`sqpmpc.controllers.nmpc.CLOSED_LOOP_STEP_TOL`
    step_tol: float = 1e-4
    armijo: float = 1e-4  #: sufficient-decrease constant of the line search, below 0.5
    backtrack: float = 0.5  #: step-length reduction factor, in (0, 1)
    min_alpha: float = 1e-8  #: smallest step length tried
    #: a predicted (or, after a cut step, realized) decrease below this fraction of
    #: max(1, cost) is rounding, and ends the solve: the floor of what a tight solve resolves
    #: (docs/engine.md, "The rounding stop")
    decrease_rtol: float = 1e-13
    warn: bool = True  #: warn on non-convergence (controllers record the status instead)

    def __post_init__(self) -> None:
        positive_int(self.max_iter, "max_iter")
        for name in ("kkt_tol", "step_tol", "armijo", "min_alpha", "decrease_rtol"):
            positive_float(getattr(self, name), name)
        if not 0.0 < self.backtrack < 1.0:
            raise InvalidParameterError(f"backtrack must be in (0, 1), got {self.backtrack!r}")
        if not self.armijo < 0.5:
            raise InvalidParameterError(f"armijo must be below 0.5, got {self.armijo!r}")
        if not self.decrease_rtol < 1.0:  # a fraction of the cost: 1 stops every solve at once
            raise InvalidParameterError(f"decrease_rtol must be below 1 (a fraction of the "
                                        f"cost; the default is 1e-13), got {self.decrease_rtol!r}")


@dataclass(frozen=True, eq=False)
class Timings(Mapping[str, float]):
    """Seconds of one solve by phase, the same phases on both paths; read as a mapping too."""

    total: float  #: the whole call
    #: the QP solves, with the hand-over of their data and of their answers
    qp: float
    qp_update: float  #: within ``qp``: the backend's own set-up and data updates
    qp_solve: float  #: within ``qp``: the backend's own iterations
    #: ``total - qp``: the model, condensing, the decisions, the line search, the Python
    engine: float

    def __getitem__(self, key: str) -> float:
        if key not in _TIMING_KEYS:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(_TIMING_KEYS)

    def __len__(self) -> int:
        return len(_TIMING_KEYS)


_TIMING_KEYS = tuple(f.name for f in fields(Timings))


@dataclass
class SQPResult:
    """Solution of one SQP solve."""

    status: SQPStatus  #: outcome; ``status.usable`` tells whether U can be applied
    message: str  #: what ended the solve, in words
    U: np.ndarray  #: inputs (N, nu)
    X: np.ndarray  #: predicted states under U (N + 1, nx)
    cost: float  #: the objective of (8) at U
    sqp_iterations: int  #: QPs solved (i_SQP of (10))
    #: the backend's own count for each QP; None where it reports none
    qp_iterations: list[int | None]
    kkt: float  #: stationarity residual ||grad + A^T y||_inf in the scaled inputs
    timings: Timings  #: seconds by phase
    #: (10) with the measured QP iterations (``measured``) and a priori (``a_priori``),
    #: for the N nu inputs as the paper models the QP, whichever formulation solved it
    flops: dict[str, float]
    #: the last QP's multipliers of the input bounds and general rows; None if it gave none
    duals: np.ndarray | None = field(default=None, repr=False)

    @property
    def qp_iterations_total(self) -> int:
        """Sum of the reported QP iterations."""
        return int(sum(i for i in self.qp_iterations if i is not None))


def _as_float(value, name: str) -> np.ndarray:
    """``value`` as a float64 array, or a DimensionError that names it."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionError(f"{name} must be numeric, got {value!r}; pass numbers, "
                             "not strings or objects") from exc


def _write(into: np.ndarray, value, name: str) -> None:
    """Copy ``value`` into the workspace's array ``into``, its shape checked.

    Compiled code reads raw memory: a wrong shape would read past the array.
    """
    array = _as_float(value, name)
    if array.shape != into.shape:
        raise DimensionError(f"{name} must have shape {into.shape} for this OCP, got "
                             f"{array.shape}; pass arrays of the OCP's sizes")
    into[...] = array


def _message(status: SQPStatus, out: Outcome, max_iter: int) -> str:
    """What ended a solve, in words, but for a failed QP (which its driver words)."""
    if status is SQPStatus.CONVERGED:
        return f"KKT residual {out.kkt:.2e} after {out.iteration} QPs"
    if status is SQPStatus.MINIMAL_STEP:
        if out.detail == kernel.STEP_SMALL:
            return f"step {out.step:.2e} after {out.iteration} QPs"
        if out.detail == kernel.DECREASE_ROUNDING:
            return f"predicted decrease {-out.slope:.2e} below rounding after {out.iteration} QPs"
        return (f"step {out.alpha * out.step:.2e} (alpha {out.alpha:.2g}) after "
                f"{out.iteration} QPs"
                + (", no further decrease" if out.detail == kernel.STALLED else ""))
    if status is SQPStatus.LINE_SEARCH_FAILED:
        return (f"no sufficient decrease along QP direction {out.iteration} "
                f"(slope {out.slope:.2e})")
    if status is SQPStatus.MAX_ITERATIONS:
        return f"stopped at i_SQP,max = {max_iter}"
    if status is SQPStatus.DEADLINE:
        return f"stopped at the deadline after {out.iteration} QPs"
    if out.iteration == 0:
        return "NaN or inf in the model at the initial guess"
    return "NaN or inf in the model"


def _input_scale(ocp: OCP) -> np.ndarray:
    """Each input's half bound range; 1 where there is none or it exceeds SCALE_LIMIT."""
    lb, ub = ocp.lb.ravel(), ocp.ub.ravel()
    with np.errstate(over="ignore"):  # ub - lb overflows for bounds near +-1.8e308
        span = 0.5 * (ub - lb)
    return np.where(np.isfinite(span) & (span > 0) & (span <= SCALE_LIMIT), span, 1.0)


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
        ``auto`` (sparse for large problems, see
        :data:`sqpmpc.iteration_qp.SPARSE_FROM_HORIZON`).
    hessian : str
        ``gauss-newton`` or ``exact`` (see :data:`HESSIANS`); exact needs the condensed
        formulation and a model with second-order kernels.
    compiled : {"auto", True, False}
        Run each SQP solve in compiled code on OSQP's or DAQP's C API
        (:mod:`sqpmpc.compiled`). ``auto`` does so on native OSQP, or native DAQP on the
        condensed formulation, with a model that offers C kernels, and warns once if the
        installed solver has no usable C API; ``False`` keeps the plain driver.
    rti : bool
        Load the real-time iteration's compiled calls at construction too (a solver
        built without it loads them at its first :meth:`prepare`, compiling them there if
        no cache has them): ``NMPC(rti=True)`` passes it.
    """

    def __init__(self, ocp: OCP, backend: str | QPBackend = "osqp",
                 settings: SQPSettings | None = None, formulation: str = DEFAULT_FORMULATION,
                 hessian: str = "gauss-newton", compiled: bool | str = "auto",
                 rti: bool = False) -> None:
        self.ocp = ocp
        self.backend = make_backend(backend)
        self.settings = settings or SQPSettings()
        if hessian not in HESSIANS:
            raise unknown_name("Hessian", hessian, HESSIANS)
        if compiled not in COMPILED:
            raise InvalidParameterError(f"compiled must be 'auto', True or False, got {compiled!r}")
        self.hessian = hessian
        self.rti = bool(rti)  #: whether the RTI calls were loaded at construction
        self.scale = _input_scale(ocp)  #: each input's scale: its half bound range
        self.formulation = choose_formulation(formulation, ocp.horizon, ocp.nu, self.backend,
                                              hessian)
        dyn = ocp.dynamics
        #: a model without C kernels, called back (sqpmpc.callbacks); None if it has them
        self._callbacks = None if isinstance(dyn, CompiledDynamics) else PythonKernels(dyn)
        self._kernels = self._model_kernels(hessian)
        self._structure = (SparseStructure(ocp.horizon, ocp.nx, ocp.nu, ocp.n_general,
                                           ocp.stage_weights, ocp.R, self.scale)
                           if self.formulation == "sparse" else None)
        self._compiled = self._compiled_path(compiled)
        #: the clock that deadlines are read on and every solve is charged to (a cost
        #: clock's :class:`sqpmpc.clock.CostModel`); None: the wall clock, uncharged
        self.clock: Clock | None = None
        #: seconds by phase summed over the solves since :meth:`track_phases`, else None
        self.phase_totals: dict[str, float] | None = None
        self._prepared = False  #: whether the workspace holds an RTI preparation
        #: a controller's thrust limit (N) and B of (5), once attached (attach_command)
        self._command: tuple[float, np.ndarray] | None = None
        #: a controller's reference lookup, once attached: (address, data, dt (s))
        self._reference: tuple[int, np.ndarray, float] | None = None
        self._flags: dict[str, np.ndarray] = {}
        self.command = np.zeros(0)  #: an attached solver's last command, [thrusts, tau]
        self._options_of: tuple | None = None  #: (max_iter, deadline) the options record holds
        self._capacity = self.settings.max_iter  #: QPs a solve may take before re-packing
        self._arrays = self._allocate()  #: the workspace's arrays, by name
        self._defaults = set(_DEFAULTS)  #: the optional inputs that hold their defaults
        self._driver = self._new_driver()

    # -- set-up ------------------------------------------------------------------------
    def _model_kernels(self, hessian: str) -> CompiledKernels:
        dyn = self.ocp.dynamics
        if isinstance(dyn, CompiledDynamics):
            kernels = dyn.kernels(second_order=hessian != "gauss-newton")
        else:
            assert self._callbacks is not None
            kernels = self._callbacks.kernels
        if hessian != "gauss-newton" and not kernels.stage_hessian:
            raise InvalidParameterError(
                "the exact Hessian needs a model with second-order kernels "
                "(CompiledKernels.stage_hessian); use hessian='gauss-newton'")
        return kernels

    def _compiled_path(self, compiled) -> bool:
        if compiled is False:
            return False
        installed = ""  # why the installed solver's C API cannot be used: warned once
        native = self._native_class()
        if native is None:
            reason = (f"backend {self.backend.name!r} is not native OSQP, nor native DAQP on "
                      "the condensed formulation")
        elif type(self.backend).solve is not native.solve:
            reason = f"{type(self.backend).__name__} overrides {native.__name__}.solve"
        elif self._callbacks is not None:
            reason = "the model offers no C kernels (sqpmpc.dynamics.CompiledDynamics)"
        else:
            reason = installed = (c_api_reason() if native is OSQPBackend
                                  else daqp_c.c_api()[1])
        if reason:
            if compiled is True:
                raise InvalidParameterError(f"compiled=True cannot run: {reason}")
            if installed:
                compiled_unavailable(installed)
            return False
        return True

    def _native_class(self) -> type[OSQPBackend] | type[DAQPBackend] | None:
        """The native backend class whose C API the compiled path would call, if any."""
        if isinstance(self.backend, OSQPBackend):
            return OSQPBackend
        if isinstance(self.backend, DAQPBackend) and self.formulation == "condensed":
            return DAQPBackend
        return None

    def _new_driver(self) -> CompiledSQP | CompiledDAQP | PlainSQP:
        """The driver of the chosen path, on the workspace's arrays."""
        if self._compiled and isinstance(self.backend, DAQPBackend):
            return CompiledDAQP(self._arrays, self.backend.options, self.rti)
        if self._compiled:
            assert isinstance(self.backend, OSQPBackend)
            return CompiledSQP(self._arrays, self.backend.settings, self._structure, self.rti)
        qp = make_iteration_qp(self.formulation, self.backend, self._structure)
        return PlainSQP(qp, self._arrays, self._callbacks, self.rti)

    def _settings(self) -> np.ndarray:
        s, st = self.settings, self._structure
        floor = 2.0 * float(np.linalg.eigvalsh(self.ocp.R).min()) * float(self.scale.min()) ** 2
        record = np.zeros(1, SETTINGS)
        record[0] = (s.kkt_tol, s.step_tol, s.armijo, s.backtrack, s.min_alpha,
                     s.decrease_rtol, floor, 0 if st is None else st.N * st.nx)
        return record

    def _allocate(self) -> WorkspaceArrays:
        """The workspace of this OCP and formulation, with the OCP's bounds and no data yet."""
        ocp, st, k = self.ocp, self._structure, self._kernels
        N, nx, nu, m = ocp.horizon, ocp.nx, ocp.nu, ocp.n_general
        n, f = N * nu, np.zeros
        if st is None:  # condensed: the scaled steps alone, a dense Hessian
            rows, n_var, H, A_values = n + m, n, f((n, n)), f(0)
            sensitivity, to_csc = f((n, nx)), np.zeros(0, np.int64)
        else:  # sparse: steps and states, P fixed, A's values in CSC order
            rows, n_var, H, A_values = st.n_rows, st.n, f((0, 0)), f(st.to_csc.size)
            sensitivity, to_csc = f((nx, nx)), st.to_csc
        return WorkspaceArrays(
            sparse=None if st is None else True, exact=_HESSIAN_CODES[self.hessian],
            model=k.addresses, model_data=np.ascontiguousarray(k.data, dtype=np.float64),
            W=np.ascontiguousarray(ocp.stage_weights, dtype=np.float64),
            R=np.ascontiguousarray(ocp.R, dtype=np.float64), scale=self.scale,
            settings=self._settings(), to_csc=to_csc, x0=f(nx), x_ref=f((N + 1, nx)),
            u_ref=f((N, nu)), params=f((N, ocp.dynamics.n_params)), G=f((m, n)), g=f(m),
            lb=ocp.lb.astype(np.float64), ub=ocp.ub.astype(np.float64), U=f((N, nu)),
            x0_feedback=f(nx), options=f(1, OPTIONS), state=f(1, STATE), X=f((N + 1, nx)),
            grad=f(n), dz=f(n), y=f(n + m), Gs=f((m, n)), U_try=f((N, nu)),
            X_try=f((N + 1, nx)), qp_iters=f(self._capacity, np.int64), q=f(n_var),
            lower=f(rows), upper=f(rows), H=H, A_values=A_values, sensitivity=sensitivity,
            q_prepared=f(n_var))

    def _attach(self, arrays: WorkspaceArrays) -> None:
        """Size the closed-loop arrays of ``arrays`` for the attached command, if any."""
        if self._command is None:
            return
        limit, command_map = self._command
        N, nu = self.ocp.horizon, self.ocp.nu
        arrays.closed_loop[0]["limit"] = limit
        arrays.guess, arrays.previous = np.zeros((N, nu)), np.zeros((N, nu))
        arrays.computed, arrays.chosen = np.zeros(nu), np.zeros(nu)
        #: the command, [thrusts, tau]: one array, so that a step copies it out at once
        self.command = np.zeros(nu + command_map.shape[0])
        arrays.thrusts, arrays.tau = self.command[:nu], self.command[nu:]
        arrays.command_map = command_map
        #: views of the closed-loop record's fields, read and written without a record
        self._flags = {name: arrays.closed_loop[name] for name in CLOSED_LOOP.names or ()}
        self._attach_reference(arrays)

    def _attach_reference(self, arrays: WorkspaceArrays) -> None:
        """Put the attached reference lookup, if any, in the closed-loop fields of ``arrays``."""
        if self._reference is not None:
            address, data, dt = self._reference
            arrays.reference, arrays.reference_data = np.array([address], np.int64), data
            arrays.closed_loop[0]["dt"] = dt

    def attach_command(self, limit: float, command_map: np.ndarray) -> None:
        """Make the solver a controller's: :meth:`step` then settles its command.

        ``limit`` bounds each input of the command (|u_i| <= limit) and ``command_map``,
        ``(n_force, nu)``, maps it to the command's generalized force (tau = B u, (5)).
        Loads the compiled calls that a step's Python side needs (nothing runs).
        """
        command_map = np.ascontiguousarray(command_map, dtype=np.float64)
        if command_map.ndim != 2 or command_map.shape[1] != self.ocp.nu:
            raise DimensionError(f"command_map must have shape (n_force, {self.ocp.nu}), got "
                                 f"{command_map.shape}; pass B of tau = B u")
        self._command = (positive_float(limit, "limit"), command_map)
        self._attach(self._arrays)
        self._driver.repack()
        ws = self._driver.ws
        self._settle = entry_point(kernel.settle_entry, ws, 0, self._arrays.U, False)

    def attach_reference(self, lookup: ReferenceKernel, dt: float) -> None:
        """Let :meth:`step` look x_ref up in its compiled call, at the times t + k dt.

        ``lookup`` is a reference's compiled lookup (:class:`sqpmpc.vehicle.ReferenceKernel`),
        ``dt`` (s) the spacing of the horizon's times. Attach it again when the
        reference's data change (its lookup misses then). Needs :meth:`attach_command`.
        """
        if self._command is None:
            raise InvalidParameterError("attach_reference() serves a controller's step: call "
                                        "attach_command(limit, command_map) first")
        if not isinstance(lookup, ReferenceKernel) or not lookup.states_into:
            raise InvalidParameterError(f"expected a ReferenceKernel with a lookup's address, "
                                        f"got {lookup!r}; pass reference.states_kernel()")
        data = lookup.data
        if (type(data) is not np.ndarray or data.dtype != np.float64 or data.ndim != 1
                or not data.flags.c_contiguous):
            raise DimensionError(f"a reference kernel's data must be a contiguous 1-d float64 "
                                 f"array, got "
                                 f"{getattr(data, 'dtype', type(data).__name__)} of shape "
                                 f"{np.shape(data)}; lay the reference's data out in one")
        self._reference = (int(lookup.states_into), data, positive_float(dt, "dt"))
        self._attach_reference(self._arrays)
        self._driver.repack()

    def reset(self) -> None:
        """Forget what earlier solves left: the next solve is a fresh solver's, bit for bit.

        The workspace and the QP's solver are set up again as at construction (OSQP's
        adapted rho and the duals that warm-start the next QP go with them), and the RTI
        preparation is dropped. A backend object with a ``reset()`` of its own is reset too.
        """
        reset = getattr(self.backend, "reset", None)
        if reset is not None and not self._compiled:
            reset()
        self._prepared = False
        self._arrays = self._allocate()
        self._attach(self._arrays)
        self._options_of = None
        self._defaults = set(_DEFAULTS)
        self._driver = self._new_driver()

    def track_phases(self) -> dict[str, float]:
        """Start summing every solve's phase timings into :attr:`phase_totals` (from zero)."""
        self.phase_totals = {}
        return self.phase_totals

    @property
    def compiled(self) -> bool:
        """Whether solves run on the compiled driver."""
        return self._compiled

    # -- one solve ---------------------------------------------------------------------
    def solve(self, x0, x_ref, u_ref=None, params=None, G=None, g=None, U0=None,
              max_iter: int | None = None, *, check: bool = True,
              deadline: float | None = None, bounds=None) -> SQPResult:
        """Solve from the initial guess ``U0`` (default zeros, clipped into the bounds).

        ``max_iter`` overrides ``settings.max_iter`` for this solve (rDMPC's lever).
        ``check=False`` skips the input validation for callers that built the data
        themselves (the controllers); shapes are checked always. ``deadline`` (s on
        :attr:`clock`; on the wall clock, ``time.perf_counter`` seconds) ends the solve
        after the first SQP iteration that finishes past it, with status
        ``stopped_at_deadline``; the iterate is then feasible, as at i_SQP,max.
        ``bounds``, ``(lb, ub)`` of shape ``(N, nu)`` within the OCP's, tightens the
        input bounds for this solve; every iterate meets them exactly (the line search
        clips into them), where general rows hold only to the QP's accuracy.
        """
        t_start = time.perf_counter()
        max_iter = self.settings.max_iter if max_iter is None else positive_int(max_iter,
                                                                                "max_iter")
        self._load(x0, x_ref, u_ref, params, G, g, U0, check, bounds)
        self._options(max_iter, deadline)
        self._prepared = False
        self._driver.solve()
        return self._finish(t_start, max_iter, rti=False)

    # -- a controller's step (attach_command) ------------------------------------------
    def step(self, x0: np.ndarray, x_ref: np.ndarray, guess: np.ndarray | None) -> None:
        """One solve as a controller's step, settled in the same compiled call.

        For an OCP without general constraints (``n_general = 0``, as a controller's).
        ``x0`` is a finite float64 array of ``nx`` entries (the controller checked it),
        ``x_ref`` the reference ``(N + 1, nx)``; ``guess`` the warm start when the
        solver holds no previous plan (:attr:`has_previous`; the step clips it to the
        limit), else None: the step shifts that plan (16). The solve ends as :meth:`solve`
        would from that guess (the defaults of the optional inputs, settings.max_iter, no
        deadline, no clock charged); then :func:`sqpmpc.closed_loop.settle` chooses the
        command and :func:`~sqpmpc.closed_loop.safe_values` clips and allocates it: read
        them with :meth:`step_outcome`, :attr:`command_thrusts` and :attr:`command_tau`.
        On the plain path a backend error propagates; :meth:`settle` then settles the step.
        """
        self._check_step(guess, look_up=False)
        if x_ref.shape != self._arrays.x_ref.shape:
            raise DimensionError(f"x_ref must have shape {self._arrays.x_ref.shape} for this "
                                 f"OCP, got {x_ref.shape}; pass the reference at N + 1 "
                                 "times, or call step_at(x0, t, guess) to look it up")
        self._arrays.x_ref[:] = x_ref
        self._step(x0, guess, look_up=False)

    def step_at(self, x0: np.ndarray, t: float, guess: np.ndarray | None) -> None:
        """:meth:`step`, with x_ref looked up at the times ``t + k dt`` (s), k = 0..N.

        The attached reference's compiled lookup (:meth:`attach_reference`) writes x_ref
        in the same call. A lookup that misses (:data:`sqpmpc.vehicle.REFERENCE_MISSED`)
        solves and settles nothing: :attr:`reference_missed` says so, and the caller
        takes the :meth:`step` with x_ref instead.
        """
        self._check_step(guess, look_up=True)
        if type(t) is not float or not math.isfinite(t):
            raise InvalidParameterError(f"step_at() looks x_ref up at a time t (s): expected a "
                                        f"finite float, got {t!r}; pass float(t)")
        self._flags["t"][0] = t
        self._step(x0, guess, look_up=True)

    def _step(self, x0: np.ndarray, guess: np.ndarray | None, look_up: bool) -> None:
        """The step of :meth:`step` and :meth:`step_at`, its x_ref or its time written."""
        t_start = time.perf_counter()
        a, flags = self._arrays, self._flags
        a.x0[:] = x0
        if guess is not None:
            _write(a.guess, guess, "guess")
        if len(self._defaults) != len(_DEFAULTS):  # an earlier solve's optional inputs
            self._load(x0, a.x_ref, None, None, None, None, None, False, None)
        if self._options_of != (self.settings.max_iter, None):
            self._options(self.settings.max_iter, None)
        self._prepared = False
        flags["active"][0] = True
        if look_up:  # else it is False already: left untouched, as a write costs a step
            flags["look_up"][0] = True
        try:
            self._driver.solve()
            if look_up and flags["missed"][0]:
                return
            if not self._compiled:  # the compiled loop settles in its call; this, here
                self._settle(self._driver.ws, -1, a.U, False)
        finally:
            flags["active"][0] = False
            if look_up:
                flags["look_up"][0] = False
        if self.phase_totals is not None:
            self._timings(t_start, float(a.state[0]["qp_seconds"]))

    @property
    def reference_missed(self) -> bool:
        """Whether the last step's reference lookup missed (it solved nothing then)."""
        return bool(self._flags["missed"][0])

    def _check_step(self, guess: np.ndarray | None, look_up: bool) -> None:
        """Refuse a step this solver cannot take, with what to do instead."""
        if "active" not in self._flags:
            raise InvalidParameterError("step() settles a controller's command: call "
                                        "attach_command(limit, command_map) first")
        if self.ocp.n_general:
            raise InvalidParameterError(
                f"step() poses no general constraints G u <= g, and this OCP has n_general = "
                f"{self.ocp.n_general} rows of them: call solve(G=..., g=...)")
        if guess is None and not self.has_previous:
            raise InvalidParameterError("step() without a guess shifts the previous plan, "
                                        "and this solver holds none: pass the warm start")
        if look_up and self._reference is None:
            raise InvalidParameterError("step_at() looks x_ref up, and this solver has no "
                                        "reference: call attach_reference(lookup, dt) first, "
                                        "or step(x0, x_ref, guess)")

    def settle(self, reason: int, U: np.ndarray | None = None) -> None:
        """Settle a step whose solve Python ended (a backend error, an RTI feedback).

        ``reason`` is a code of :mod:`sqpmpc.closed_loop`; -1: test the plan ``U`` (by
        default the workspace's iterate) and the last solve's status.
        """
        a = self._arrays
        if U is None:
            U = a.U
        elif np.shape(U) != a.U.shape:
            raise DimensionError(f"U must have shape {a.U.shape}, got {np.shape(U)}")
        self._settle(self._driver.ws, reason, np.ascontiguousarray(U, np.float64), False)

    def command_values(self, thrusts: np.ndarray) -> float:
        """Clip and allocate ``thrusts`` (the auxiliary law's) as the step's command; its excess."""
        _write(self._arrays.chosen, thrusts, "thrusts")
        self._settle(self._driver.ws, 0, self._arrays.U, True)
        return float(self._flags["excess"][0])

    def step_outcome(self) -> tuple[int, bool, float]:
        """The last step's ``(refusal code, needs_law, excess)`` (sqpmpc.closed_loop)."""
        flags = self._flags
        return int(flags["refusal"][0]), bool(flags["needs_law"][0]), float(flags["excess"][0])

    @property
    def has_previous(self) -> bool:
        """Whether the solver holds a plan a step applied (the next step shifts it)."""
        return bool(self._flags["has_previous"][0])

    @property
    def previous_plan(self) -> np.ndarray:
        """The plan the last step applied (N, nu), valid while :attr:`has_previous`."""
        return self._arrays.previous

    @property
    def guess(self) -> np.ndarray:
        """The warm start of the last step, or for :meth:`settle`, (N, nu)."""
        return self._arrays.guess

    @property
    def command_thrusts(self) -> np.ndarray:
        """The last step's thrusts, clipped: the head of :attr:`command` (copy to keep it)."""
        return self._arrays.thrusts

    @property
    def command_tau(self) -> np.ndarray:
        """Their generalized force B u: the tail of :attr:`command` (copy to keep it)."""
        return self._arrays.tau

    def step_status(self) -> SQPStatus:
        """The status of the last step's solve."""
        return SQPStatus.of(int(self._arrays.state[0]["status"]))

    def step_summary(self) -> tuple[SQPStatus, int, int, float, float]:
        """The last step's solve: status, SQP and QP iterations, (10) measured, a priori."""
        out = Outcome(*self._arrays.state.item())
        counts: list[int] = self._arrays.qp_iters[:out.iteration].tolist()
        reported = [i for i in counts if i != kernel.NOT_REPORTED]
        qp_iters: list[int | None] = list(counts)
        if len(reported) != len(counts):
            qp_iters = [None if i == kernel.NOT_REPORTED else i for i in counts]
        measured, a_priori = sqp_flops(self.ocp.n_decision, qp_iters, self.backend.eps)
        return (SQPStatus.of(out.status), out.iteration, int(sum(reported)), measured,
                a_priori)

    def _load(self, x0, x_ref, u_ref, params, G, g, U0, check: bool, bounds) -> None:
        """Write one solve's inputs into the workspace (validated unless ``check=False``)."""
        ocp, a = self.ocp, self._arrays
        N, nu = ocp.horizon, ocp.nu
        if check:
            x0, x_ref, u_ref, params, G, g = ocp.check_data(x0, x_ref, u_ref, params, G, g)
            if bounds is not None:
                bounds = ocp.check_bounds(*bounds)
        if U0 is not None and np.size(U0) != N * nu:  # always: reshape would fail anyway
            raise DimensionError(f"U0 must hold N x nu = {N} x {nu} inputs, got shape "
                                 f"{np.shape(U0)}; pass an ({N}, {nu}) array or None")
        _write(a.x0, x0, "x0")
        _write(a.x_ref, x_ref, "x_ref")
        self._input("u_ref", a.u_ref, u_ref, 0.0)
        self._input("params", a.params, params, 0.0)
        lb, ub = (None, None) if bounds is None else bounds
        self._input("lb", a.lb, lb, ocp.lb)
        self._input("ub", a.ub, ub, ocp.ub)
        if G is not None or a.G.shape[0]:
            _write(a.G, np.zeros((0, N * nu)) if G is None else G, "G")
            _write(a.g, np.zeros(0) if g is None else g, "g")
        if U0 is None:
            a.U.fill(0.0)
        else:
            _write(a.U, _as_float(U0, "U0").reshape(N, nu), "U0")

    def _input(self, name: str, into: np.ndarray, value, default) -> None:
        """Write an optional input, or its default unless the workspace holds it already."""
        if value is not None:
            _write(into, value, name)
            self._defaults.discard(name)
        elif name not in self._defaults:
            into[...] = default
            self._defaults.add(name)

    def _options(self, max_iter: int, deadline: float | None) -> None:
        """The iteration cap and the deadline, on :attr:`clock`, as the loop reads them."""
        if max_iter > self._capacity:  # room for every QP's iteration count: re-pack
            self._capacity = max(max_iter, 2 * self._capacity)
            self._arrays.qp_iters = np.zeros(self._capacity, np.int64)
            self._driver.repack()
        model = None if self.clock is None else self.clock.model
        kind, at, cost = kernel.NO_DEADLINE, np.inf, (0.0, 0.0, 0.0)
        if deadline is not None and model is None:
            kind, at = kernel.WALL_DEADLINE, float(deadline)
            if not monotonic_clock():
                raise InvalidParameterError(
                    "a wall-clock deadline reads clock_gettime(CLOCK_MONOTONIC), which is "
                    "not time.perf_counter's clock here; use a cost clock (sqpmpc.clock)")
        elif deadline is not None:
            assert self.clock is not None and model is not None
            n = self.ocp.n_decision
            kind, at = kernel.COST_DEADLINE, float(deadline)
            cost = (self.clock.now() + model.solve_s, n * model.sqp_iteration_s,
                    n * model.qp_iteration_s)
        self._arrays.options[0] = (max_iter, kind, at, *cost, monotonic_clock())
        self._options_of = (max_iter, deadline)

    # -- real-time iteration -----------------------------------------------------------
    def prepare(self, x0, x_ref, u_ref=None, params=None, G=None, g=None, U0=None, *,
                check: bool = True) -> float:
        """RTI preparation phase at the predicted state ``x0`` and the guess ``U0``.

        Linearizes, builds the QP but for its x0 terms and, on the compiled path, hands
        the matrices to OSQP (its factorization happens here). :meth:`feedback` then
        needs only the measured state; a :meth:`solve` in between drops the preparation.
        Gauss-Newton Hessian only. Returns the seconds.
        """
        t_start = time.perf_counter()
        if self.hessian != "gauss-newton":
            raise InvalidParameterError("the real-time iteration uses the Gauss-Newton "
                                        f"Hessian, got hessian={self.hessian!r}")
        self._load(x0, x_ref, u_ref, params, G, g, U0, check, None)
        self._options(1, None)
        self._driver.prepare()
        self._prepared = True
        return time.perf_counter() - t_start

    def feedback(self, x0) -> SQPResult:
        """RTI feedback phase: the prepared QP at the measured ``x0``, one full step.

        The result's status is ``max_iterations`` (one QP by design) or ``qp_failed``,
        with the prepared guess as U; ``timings["total"]`` is the feedback latency.
        """
        t_start = time.perf_counter()
        if not self._prepared:
            raise InvalidParameterError("feedback() needs a prepare() first")
        x0 = _as_float(x0, "x0")
        shape = self._arrays.x0_feedback.shape
        if x0.shape != shape:
            raise DimensionError(f"x0 must have shape {shape}, got {x0.shape}")
        self._arrays.x0_feedback[:] = x0
        self._driver.feedback()
        return self._finish(t_start, 1, rti=True)

    # -- the result --------------------------------------------------------------------
    def _finish(self, t_start: float, max_iter: int, rti: bool) -> SQPResult:
        """The result of the solve (or RTI feedback) the workspace holds; warns, charges."""
        a = self._arrays
        out = Outcome(*a.state.item())
        status = SQPStatus.of(out.status)
        qp_iters: list[int | None] = a.qp_iters[:out.iteration].tolist()
        if kernel.NOT_REPORTED in qp_iters:
            qp_iters = [None if i == kernel.NOT_REPORTED else i for i in qp_iters]
        failed = status is SQPStatus.QP_FAILED
        if rti:
            why = "model not finite" if not out.rti_ok else self._driver.qp_failure()
            message = f"RTI QP failed: {why}" if failed else "real-time iteration: one QP"
        elif failed:
            message = f"QP {out.iteration} failed: {self._driver.qp_failure()}" + (
                "" if out.initially_feasible else " (the initial guess violates G U <= g)")
        else:
            message = _message(status, out, max_iter)
        if self.settings.warn and not status.converged and (failed or not rti):
            warnings.warn(f"SQP did not converge: {status.value}: {message}",
                          SQPConvergenceWarning, stacklevel=3)
        measured, a_priori = sqp_flops(self.ocp.n_decision, qp_iters, self.backend.eps)
        if self.clock is not None and self.clock.model is not None:
            self.clock.charge(self.clock.model.solve_cost(
                self.ocp.n_decision, len(qp_iters), int(sum(i or 0 for i in qp_iters))))
        U, X = (a.U_try, a.X_try) if rti else (a.U, a.X)
        return SQPResult(status=status, message=message, U=U.copy(), X=X.copy(),
                         cost=float(out.J), sqp_iterations=len(qp_iters),
                         qp_iterations=qp_iters, kkt=np.nan if rti else float(out.kkt),
                         timings=self._timings(t_start, out.qp_seconds),
                         flops={"measured": measured, "a_priori": a_priori},
                         duals=a.y.copy() if out.has_duals and not failed else None)

    def _timings(self, t_start: float, qp: float) -> Timings:
        update, solve = self._driver.backend_seconds()
        total = time.perf_counter() - t_start
        timings = Timings(total=total, qp=qp, qp_update=update, qp_solve=solve,
                          engine=total - qp)
        if self.phase_totals is not None:
            for key, seconds in timings.items():
                self.phase_totals[key] = self.phase_totals.get(key, 0.0) + seconds
        return timings


def solve(ocp: OCP, x0, x_ref, u_ref=None, params=None, G=None, g=None, U0=None, *,
          backend: str | QPBackend = "osqp", settings: SQPSettings | None = None,
          formulation: str = DEFAULT_FORMULATION, hessian: str = "gauss-newton",
          compiled: bool | str = "auto") -> SQPResult:
    """Solve one OCP instance from scratch (a new QP workspace); see :class:`SQPSolver`."""
    return SQPSolver(ocp, backend, settings, formulation, hessian, compiled).solve(
        x0, x_ref, u_ref, params, G, g, U0)
