"""The compiled drivers: each SQP solve in one numba call on OSQP's or DAQP's C API.

The loop is :mod:`sqpmpc.kernel`'s (``begin; while running: QP; after_qp``); what this
module adds is the QP: the workspace's QP handed to OSQP in its own form (bounds clamped
to +-OSQP_INFTY; the condensed P and ``A = [I; G S]`` in CSC order), updated, warm-started
and solved through the C API, its step and duals copied back. The plain driver
(:mod:`sqpmpc.plain`) does the same through osqp's Python wrapper. Both set OSQP up once
on the same neutral data (:func:`~sqpmpc.qp.osqp_native.neutral_condensed`,
:meth:`sqpmpc.sparse.SparseStructure.neutral`) and then update the vectors before the
matrices, so the two see the same sequence of calls and return the same iterates.

On DAQP (the condensed formulation only) the QP goes to ``daqp_quadprog`` as the
workspace holds it, the dense scaled H and ``G S`` in place, the bounds clamped to
+-DAQP_INF; the working set starts from the last usable QP's multipliers, as the plain
driver's ``daqp.solve(..., dual_start=)`` starts it (:mod:`sqpmpc.qp.daqp_c`).
"""

from __future__ import annotations

import sys
import threading
import time
import warnings

import numba
import numba.core.event
import numpy as np
from numba import njit

from .kernel import (
    RUNNING,
    UNSOLVED,
    after_qp,
    begin,
    copy_into,
    end_step,
    look_up_reference,
    monotonic,
    rti_prepare,
    rti_shift,
    rti_step,
)
from .qp.daqp_c import CDAQP, clamp_bounds, solve_dense, usable_exit
from .qp.daqp_native import exit_text
from .qp.osqp_c import (
    CWorkspace,
    c_api,
    solve_qp,
    update_matrices,
    update_vectors,
    usable_status,
    warm_solve,
)
from .qp.osqp_native import OSQP_INFINITY, OSQPSettings, neutral_condensed
from .sparse import SparseStructure
from .workspace import WorkspaceArrays, entry_point

_warned: set[str] = set()
#: Whether numba's compilations are announced on stderr, with a timer (``--quiet``: no).
ANNOUNCE = {"compilation": True}
#: The code of the last QP when OSQP did not solve one: the QP's data were not finite.
NO_QP = -2
#: What a failed QP's text says when OSQP refused its data (its update's exit code).
REFUSED = ("OSQP refused the QP's data: is a lower bound above its upper bound, or H not "
           "positive semidefinite?")
#: The notice printed as numba starts the first compilation of a process.
COMPILE_NOTICE = ("sqpmpc: compiling the SQP kernels with numba, once per install: about 1-2 "
                  "minutes on 2 cores")


class CompileNotice(numba.core.event.Listener):
    """Says on stderr when numba starts compiling, then counts the seconds on a terminal.

    numba announces a compilation (a cache miss, never a cache load) as a
    ``numba:compile`` event: the first one of a process prints :data:`COMPILE_NOTICE`.
    From then on, while numba holds its compiler lock (``numba:compiler_lock``, held
    through a whole compilation, a C callback's included), a terminal shows the seconds
    compiled so far, in place, erased when the lock is let go.
    """

    def __init__(self, stream=None, interval: float = 1.0) -> None:
        self.stream, self.interval = stream, interval
        self.held, self.seconds, self._started = 0, 0.0, 0.0
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None

    def on_start(self, event) -> None:  # noqa: D102
        if event.kind == "numba:compiler_lock":
            self.held += 1
            if self.held == 1:
                self._started = time.perf_counter()
                if "announced" in _warned:
                    self._start_timer()
        elif ANNOUNCE["compilation"] and "announced" not in _warned:
            _warned.add("announced")
            stream = self.stream or sys.stderr
            stream.write(COMPILE_NOTICE + "\n")
            stream.flush()
            self._start_timer()

    def on_end(self, event) -> None:  # noqa: D102
        if event.kind != "numba:compiler_lock":
            return
        self.held -= 1
        if self.held == 0:
            self.seconds += time.perf_counter() - self._started
            self._stop.set()
            if self._ticker is not None:
                self._ticker.join()  # its line erased before anything else is written
                self._ticker = None

    def line(self, seconds: float) -> str:
        """The timer's text after ``seconds`` of compiling."""
        return f"\rsqpmpc: compiling ... {seconds:3.0f} s"

    def _start_timer(self) -> None:
        stream = self.stream or sys.stderr
        isatty = getattr(stream, "isatty", None)  # a stream that is no file has none
        if self._ticker is None and ANNOUNCE["compilation"] and isatty is not None and isatty():
            self._stop.clear()
            self._ticker = threading.Thread(target=self._tick, args=(stream,), daemon=True)
            self._ticker.start()

    def _tick(self, stream) -> None:
        wrote = False
        while not self._stop.wait(self.interval):
            stream.write(self.line(self.seconds + time.perf_counter() - self._started))
            stream.flush()
            wrote = True
        if wrote:  # the next output starts on a clean line
            stream.write("\r" + " " * len(self.line(0.0)) + "\r")
            stream.flush()


_NOTICE = CompileNotice()
numba.core.event.register("numba:compile", _NOTICE)
numba.core.event.register("numba:compiler_lock", _NOTICE)


def compiled_unavailable(reason: str) -> None:
    """Warn once per reason that the engine keeps to its plain path."""
    if reason not in _warned:
        _warned.add(reason)
        warnings.warn(f"sqpmpc uses its Python SQP path: {reason}", RuntimeWarning, stacklevel=4)


def c_api_reason() -> str:
    """Why the OSQP C API cannot be used, or '' when it can."""
    return c_api()[1]


# -- the QP on OSQP's C API ------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _clamp(out, values):
    for i in range(values.size):
        out[i] = min(max(values[i], -OSQP_INFINITY), OSQP_INFINITY)


@njit(cache=True, nogil=True)
def _matrices(ws):
    """P and A for OSQP: the condensed ones from H and G S; sparse, A alone (P is fixed)."""
    return _formulation_matrices(ws, ws.sparse)


@njit(cache=True, nogil=True)
def _formulation_matrices(ws, sparse):
    """:func:`_matrices` of the formulation; ``sparse`` None (condensed) prunes the other."""
    if sparse is not None:
        return ws.Px[:0], ws.A_values
    for k in range(ws.triu_rows.size):
        ws.Px[k] = ws.H[ws.triu_rows[k], ws.triu_cols[k]]
    Gs = ws.Gs
    m = Gs.shape[0]
    for j in range(Gs.shape[1]):
        ws.Ax[j * (m + 1)] = 1.0
        for i in range(m):
            ws.Ax[j * (m + 1) + 1 + i] = Gs[i, j]
    return ws.Px, ws.Ax


@njit(cache=True, nogil=True)
def _solve(ws, with_matrices):
    """OSQP's solve of the workspace's QP; the step and duals copied back: (code, iterations).

    The vectors are always updated, the matrices if ``with_matrices`` (an RTI feedback
    keeps those of its preparation).
    """
    _clamp(ws.osqp_lower, ws.lower)
    _clamp(ws.osqp_upper, ws.upper)
    info = (ws.osqp_status, ws.osqp_iter, ws.osqp_update_time, ws.osqp_solve_time)
    if with_matrices:
        Px, Ax = _matrices(ws)
        code, iterations = solve_qp(ws.handle, info, ws.q, ws.osqp_lower, ws.osqp_upper, Px,
                                    Ax, ws.y_warm, ws.x_warm, ws.qp_times)
    elif update_vectors(ws.handle, ws.q, ws.osqp_lower, ws.osqp_upper) == 0:
        code, iterations = warm_solve(ws.handle, info, ws.y_warm, ws.x_warm, ws.qp_times)
    else:
        code, iterations = -1, 0
    for i in range(ws.dz.size):
        ws.dz[i] = ws.osqp_x[ws.input_columns[i]]
    n_dyn = ws.settings[0].n_dyn
    for i in range(ws.y.size):
        ws.y[i] = ws.osqp_y[n_dyn + i]
    ws.qp_code[0] = code
    return code, iterations


@njit(cache=True, nogil=True)
def sqp_loop(ws):
    """One SQP solve from the workspace's inputs; the outcome in its ``state``."""
    _sqp_loop(ws, None)


@njit(cache=True, nogil=True)
def _sqp_loop(ws, daqp):
    """The SQP loop around one QP solver: OSQP if ``daqp`` is None (pruned), else DAQP.

    A controller's step that looks its reference up and misses solves nothing.
    """
    if not look_up_reference(ws):
        return
    ws.qp_times[:] = 0.0
    clock = ws.options[0].clock
    begin(ws)
    while ws.state[0].status == RUNNING:
        start = monotonic(clock)
        usable, iterations = _qp(ws, daqp, True)
        ws.state[0].qp_seconds += monotonic(clock) - start
        if after_qp(ws, usable, iterations, True):
            _keep_duals(ws, daqp)
    if ws.closed_loop[0].active:  # a controller's step: settled in this same call
        end_step(ws, np.int64(-1), ws.U, np.bool_(False))  # typed as settle_entry's


@njit(cache=True, nogil=True)
def _qp(ws, daqp, with_matrices):
    """The QP of the workspace on OSQP (``daqp`` None) or DAQP: (usable, iterations)."""
    if daqp is None:
        code, iterations = _solve(ws, with_matrices)
        return usable_status(code), iterations
    code, iterations = _solve_daqp(ws)
    return usable_exit(code), iterations


@njit(cache=True, nogil=True)
def _keep_duals(ws, daqp):
    """The last usable QP's multipliers, the next QP's warm start."""
    if daqp is None:
        copy_into(ws.y_warm, ws.osqp_y)
    else:
        copy_into(ws.y_warm, ws.daqp_lam)


@njit(cache=True, nogil=True)
def rti_prepare_osqp(ws):
    """RTI preparation; P and A go to OSQP here, which refactors then."""
    rti_prepare(ws)
    if ws.state[0].rti_ok:
        Px, Ax = _matrices(ws)
        ws.state[0].rti_ok = update_matrices(ws.handle, Px, Ax) == 0


@njit(cache=True, nogil=True)
def rti_feedback_osqp(ws):
    """RTI feedback: the prepared QP at the measured state, one full step."""
    _rti_feedback(ws, None)


@njit(cache=True, nogil=True)
def _rti_feedback(ws, daqp):
    """RTI's feedback around one QP solver (OSQP's keeps its prepared matrices)."""
    ws.qp_times[:] = 0.0
    clock = ws.options[0].clock
    start = monotonic(clock)
    usable, iterations = False, 0
    ws.qp_code[0] = NO_QP
    if rti_shift(ws):
        usable, iterations = _qp(ws, daqp, False)
    ws.state[0].qp_seconds = monotonic(clock) - start
    if rti_step(ws, usable, iterations, True):
        _keep_duals(ws, daqp)


class _CompiledDriver:
    """What both compiled drivers share: the packed workspace and the entries of its calls.

    A subclass names its compiled calls (:attr:`LOOP`, :attr:`RTI`) and fills its QP
    solver's fields of the workspace before :meth:`_load`.
    """

    LOOP: object  #: the compiled SQP solve
    RTI: tuple  #: the compiled RTI preparation and feedback

    def _load(self, arrays: WorkspaceArrays, rti: bool) -> None:
        self.arrays = arrays
        self.ws = arrays.pack()  #: the packed workspace the compiled calls take
        self._loop = entry_point(self.LOOP, self.ws)
        self._rti: tuple | None = None  #: the RTI calls' entries, once loaded
        if rti:
            self.rti_entries()

    def rti_entries(self) -> tuple:
        """The RTI calls compiled for the workspace's type, or loaded from the cache.

        The SQP loop's entry is loaded at construction; these only by a solver built for
        RTI, or at its first :meth:`prepare`. Nothing runs. :class:`CompileNotice`
        announces a compilation as it starts.
        """
        if self._rti is None:
            self._rti = tuple(entry_point(f, self.ws) for f in self.RTI)
        return self._rti

    def repack(self) -> None:
        """Pack the workspace again, after one of its arrays was replaced."""
        self.ws = self.arrays.pack()

    def solve(self) -> None:
        """One SQP solve."""
        self._loop(self.ws)

    def prepare(self) -> None:
        """RTI preparation."""
        self.rti_entries()[0](self.ws)

    def feedback(self) -> None:
        """RTI feedback."""
        self.rti_entries()[1](self.ws)

    def backend_seconds(self) -> tuple[float, float]:
        """The QP solver's own set-up/update and solve seconds in the last solve."""
        times = self.arrays.qp_times
        return float(times[0]), float(times[1])


class CompiledSQP(_CompiledDriver):
    """The compiled driver of one solver on OSQP: its C workspace and the compiled calls.

    Parameters
    ----------
    arrays : WorkspaceArrays
        The solver's workspace; its OSQP fields are filled here (:meth:`link`).
    settings : OSQPSettings
        OSQP's settings.
    structure : SparseStructure, optional
        The sparse formulation's structure; None for the condensed one.
    rti : bool
        Whether the RTI calls are compiled (or loaded) here too; else on the first
        :meth:`prepare`.
    """

    LOOP = sqp_loop
    RTI = (rti_prepare_osqp, rti_feedback_osqp)

    def __init__(self, arrays: WorkspaceArrays, settings: OSQPSettings,
                 structure: SparseStructure | None, rti: bool = False) -> None:
        n, m = arrays.scale.size, arrays.G.shape[0]
        if structure is None:
            P, A, arrays.triu_rows, arrays.triu_cols = neutral_condensed(n, m)
            lower, upper = -np.ones(n + m), np.ones(n + m)
            arrays.input_columns = np.arange(n)
        else:
            P, A, lower, upper = structure.neutral()
            arrays.input_columns = structure.input_columns
        self.workspace = CWorkspace(P, np.zeros(P.shape[0]), A, lower, upper, settings)
        self.link(arrays, P.nnz, A.nnz)
        self._load(arrays, rti)

    def link(self, arrays: WorkspaceArrays, nnz_P: int, nnz_A: int) -> None:
        """Point the workspace's OSQP fields at this C solver; its buffers at set-up values."""
        c = self.workspace
        arrays.handle = c.handle
        arrays.osqp_status, arrays.osqp_iter, arrays.osqp_update_time, arrays.osqp_solve_time = (
            c.info)
        arrays.osqp_x, arrays.osqp_y = c.x, c.y
        arrays.osqp_lower, arrays.osqp_upper = np.zeros(c.m), np.zeros(c.m)
        arrays.Px, arrays.Ax = np.zeros(nnz_P), np.zeros(nnz_A)
        arrays.y_warm, arrays.x_warm = np.zeros(c.m), np.zeros(c.n)

    def qp_failure(self) -> str:
        """Why the last QP gave no step, in OSQP's words."""
        code = int(self.arrays.qp_code[0])
        if code == NO_QP:
            return UNSOLVED
        return REFUSED if code == -1 else self.workspace.status_text()
# -- the QP on DAQP's C API ------------------------------------------------------------------
@njit(cache=True, nogil=True)
def _solve_daqp(ws):
    """DAQP's solve of the condensed QP, warm-started; step and duals copied back."""
    clamp_bounds(ws.lower, ws.upper, ws.daqp_lower, ws.daqp_upper)
    info = (ws.daqp_exitflag, ws.daqp_iter, ws.daqp_setup_time, ws.daqp_solve_time)
    code, iterations = solve_dense(ws.daqp_handle, info, ws.daqp_sense, ws.y_warm, ws.qp_times)
    copy_into(ws.dz, ws.daqp_x)
    copy_into(ws.y, ws.daqp_lam)
    ws.qp_code[0] = code
    return code, iterations


@njit(cache=True, nogil=True)
def sqp_loop_daqp(ws):
    """One SQP solve with each QP on DAQP; the outcome in the workspace's ``state``."""
    _sqp_loop(ws, True)


@njit(cache=True, nogil=True)
def rti_prepare_daqp(ws):
    """RTI preparation; DAQP factors H in the feedback, with the rest of its set-up."""
    rti_prepare(ws)


@njit(cache=True, nogil=True)
def rti_feedback_daqp(ws):
    """RTI feedback on DAQP: the prepared QP at the measured state, one full step."""
    _rti_feedback(ws, True)


class CompiledDAQP(_CompiledDriver):
    """The compiled driver of one solver on DAQP (condensed QPs): its C problem and calls.

    Parameters
    ----------
    arrays : WorkspaceArrays
        The solver's workspace (condensed); its DAQP fields are filled here.
    options : dict
        DAQP's settings by name (:attr:`sqpmpc.qp.daqp_native.DAQPBackend.options`).
    rti : bool
        Whether the RTI calls are compiled (or loaded) here too; else on the first
        :meth:`prepare`.
    """

    LOOP = sqp_loop_daqp
    RTI = (rti_prepare_daqp, rti_feedback_daqp)

    def __init__(self, arrays: WorkspaceArrays, options: dict, rti: bool = False) -> None:
        rows = arrays.lower.size
        arrays.daqp_lower, arrays.daqp_upper = np.zeros(rows), np.zeros(rows)
        self.problem = CDAQP(arrays.H, arrays.q, arrays.Gs, arrays.daqp_upper,
                             arrays.daqp_lower, options)
        p = self.problem
        arrays.daqp_handle, arrays.daqp_sense = p.handle, p.sense
        arrays.daqp_x, arrays.daqp_lam = p.x, p.lam
        (arrays.daqp_exitflag, arrays.daqp_iter, arrays.daqp_setup_time,
         arrays.daqp_solve_time) = p.info
        arrays.y_warm = np.zeros(rows)
        self._load(arrays, rti)

    def qp_failure(self) -> str:
        """Why the last QP gave no step, in DAQP's terms."""
        code = int(self.arrays.qp_code[0])
        return UNSOLVED if code == NO_QP else exit_text(code)
