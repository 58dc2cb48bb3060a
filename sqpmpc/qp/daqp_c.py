"""DAQP's C API, reached from compiled code: the dense QP of an SQP iteration, warm-started.

DAQP (a dual active-set method) ships its C library inside its Python extension, which
exports ``daqp_quadprog`` and ``daqp_dual_init_active``. The structures below copy
``DAQPProblem``, ``DAQPSettings`` (``include/types.h``) and ``DAQPResult``
(``include/api.h``) as far as this module uses them. Each is allocated with room to
spare, zeroed, so that fields a release appends stay zero (the problem) or DAQP's own
defaults (the settings, filled by ``daqp_default_settings``). :func:`c_api` checks the
installed release, the settings' defaults at the expected offsets, and that a probe QP
solved through these structures gives the answer of daqp's own Python interface, before
anything else is called; any mismatch makes it return None with a reason.

One :class:`CDAQP` holds a solver's problem, settings and result structures, pointing at
the workspace's arrays: the scaled Hessian and q, the general rows ``G S``, the bounds
clamped to +-DAQP_INF and the constraints' sense. Each QP is set up and solved from
scratch by ``daqp_quadprog`` (DAQP factors H there, which the SQP changes every
iteration), its working set started from the last usable QP's multipliers, as
``daqp.solve(..., dual_start=)`` starts it (:class:`sqpmpc.qp.daqp_native.DAQPBackend`,
the plain path, gives the same iterates).
"""

from __future__ import annotations

import ctypes
import importlib.metadata
from dataclasses import dataclass
from functools import cache

import numpy as np
from numba import njit

from ..ccall import c_function
from .daqp_native import DAQP_INFINITY, OPTIMAL, SOFT_OPTIMAL

#: daqp releases whose structures match the layout below (checked at run time too).
TESTED_DAQP = ("0.11.",)
#: Bytes allocated for each structure: its known fields and room for appended ones.
_ROOM = 512

_Int, _Float, _Ptr = ctypes.c_int32, ctypes.c_double, ctypes.c_void_p


class _Problem(ctypes.Structure):
    _fields_ = [("n", _Int), ("m", _Int), ("ms", _Int), ("H", _Ptr), ("f", _Ptr), ("A", _Ptr),
                ("bupper", _Ptr), ("blower", _Ptr), ("sense", _Ptr), ("break_points", _Ptr),
                ("nh", _Int), ("problem_type", _Int)]


class _Settings(ctypes.Structure):
    _fields_ = [("primal_tol", _Float), ("dual_tol", _Float), ("zero_tol", _Float),
                ("pivot_tol", _Float), ("progress_tol", _Float), ("cycle_tol", _Int),
                ("iter_limit", _Int), ("fval_bound", _Float)]


class _Result(ctypes.Structure):
    _fields_ = [("x", _Ptr), ("lam", _Ptr), ("fval", _Float), ("soft_slack", _Float),
                ("exitflag", _Int), ("iter", _Int), ("nodes", _Int), ("solve_time", _Float),
                ("setup_time", _Float)]


#: Slots of :attr:`CDAQP.handle`.
PROBLEM, SETTINGS, RESULT, QUADPROG, DUAL_INIT = range(5)


@dataclass(frozen=True)
class CAPI:
    """The loaded library and the addresses the kernels call."""

    library: ctypes.CDLL
    addresses: tuple[int, int]  #: daqp_quadprog, daqp_dual_init_active


def _version() -> str:
    try:
        return importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:
        return "not installed"


def _room(kind):
    """A zeroed buffer of :data:`_ROOM` bytes viewed as the structure ``kind``."""
    buffer = ctypes.create_string_buffer(_ROOM)
    return buffer, kind.from_buffer(buffer)


@cache
def c_api() -> tuple[CAPI | None, str]:
    """The C API of the installed daqp, or ``(None, why not)``."""
    version = _version()
    if not version.startswith(TESTED_DAQP):
        return None, (f"daqp {version} is not a tested release ({', '.join(TESTED_DAQP)}x); "
                      "pip install 'daqp>=0.11,<0.12'")
    try:
        import daqp  # its extension module holds the C library

        library = ctypes.CDLL(daqp.__file__)
        names = ("daqp_quadprog", "daqp_dual_init_active")
        addresses = tuple(ctypes.cast(getattr(library, n), _Ptr).value for n in names)
        library.daqp_default_settings  # noqa: B018 (the layout check calls it)
    except (ImportError, OSError, AttributeError) as exc:
        return None, f"daqp {version} exports no usable C API ({exc})"
    api = CAPI(library, addresses)  # type: ignore[arg-type]
    _, defaults = _room(_Settings)
    library.daqp_default_settings(ctypes.byref(defaults))
    expected = {"primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11,
                "progress_tol": 1e-14, "cycle_tol": 10, "iter_limit": 10000,
                "fval_bound": DAQP_INFINITY}
    if any(getattr(defaults, k) != v for k, v in expected.items()):
        return None, f"daqp {version}'s DAQPSettings does not have the layout of types.h"
    if not _probe_agrees(api):
        return None, (f"daqp {version}'s DAQPProblem or DAQPResult does not have the layout "
                      "of types.h and api.h (a probe QP's answer differs from daqp.solve's)")
    return api, ""


def _probe_agrees(api: CAPI) -> bool:
    """Whether a small QP solved through these structures gives daqp.solve's answer."""
    import daqp

    H = np.array([[2.0, 0.5], [0.5, 1.0]])
    f = np.array([-2.0, -3.0])
    A = np.array([[1.0, 1.0]])
    upper, lower = np.array([0.5, 4.0, 1.2]), np.array([-4.0, -4.0, -DAQP_INFINITY])
    x, _, flag, info = daqp.solve(H, f, A, upper, lower)
    solver = CDAQP(H, f, A, upper, lower, {}, api)
    solver.solve()
    return bool(solver.exitflag[0] == flag and solver.iterations[0] == info["iterations"]
                and np.array_equal(solver.x, x) and np.array_equal(solver.lam, info["lam"]))


class CDAQP:
    """One DAQP problem on arrays the caller keeps alive, solved through the C API.

    Parameters
    ----------
    H, f, A, upper, lower
        The dense QP ``min 1/2 x^T H x + f^T x`` s.t. ``lower <= [x; A x] <= upper``:
        H (n, n), A (m, n) C-contiguous, the bounds (n + m,) within +-DAQP_INF. The
        structures point at these arrays: their values may change between solves.
    options : dict
        DAQP settings by name (``primal_tol``, ``dual_tol``, ``iter_limit``).
    """

    def __init__(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, upper: np.ndarray,
                 lower: np.ndarray, options: dict, api: CAPI | None = None) -> None:
        if api is None:
            api, why = c_api()
            if api is None:
                raise RuntimeError(why)
        n, m = f.size, A.shape[0]
        for array, shape in ((H, (n, n)), (A, (m, n)), (upper, (n + m,)), (lower, (n + m,))):
            if array.shape != shape or array.dtype != np.float64 or not array.flags.c_contiguous:
                raise ValueError(f"DAQP's data must be C-contiguous float64 of shape {shape}, "
                                 f"got {array.shape} {array.dtype}")
        self.arrays = (H, f, A, upper, lower)  # kept alive with the structures
        self.sense = np.zeros(n + m, dtype=np.int32)  #: the constraints' states, 0: free
        self.x = np.zeros(n)  #: the last solution
        self.lam = np.zeros(n + m)  #: its multipliers, bounds first, positive at an upper
        self._buffers = [_room(kind) for kind in (_Problem, _Settings, _Result)]
        (_, problem), (_, settings), (_, result) = self._buffers
        api.library.daqp_default_settings(ctypes.byref(settings))
        for name, value in options.items():
            setattr(settings, name, value)
        problem.n, problem.m, problem.ms = n, n + m, n
        problem.H, problem.f, problem.A = H.ctypes.data, f.ctypes.data, A.ctypes.data
        problem.bupper, problem.blower = upper.ctypes.data, lower.ctypes.data
        problem.sense = self.sense.ctypes.data
        result.x, result.lam = self.x.ctypes.data, self.lam.ctypes.data
        addresses = [ctypes.addressof(b) for _, b in self._buffers]
        #: problem, settings, result, then daqp_quadprog and daqp_dual_init_active
        self.handle = np.array([*addresses, *api.addresses], dtype=np.int64)
        base = addresses[RESULT]
        #: views of the result's exit flag, iterations, setup and solve seconds
        self.exitflag = _view(base + _Result.exitflag.offset, _Int)
        self.iterations = _view(base + _Result.iter.offset, _Int)
        self.setup_time = _view(base + _Result.setup_time.offset, _Float)
        self.solve_time = _view(base + _Result.solve_time.offset, _Float)

    @property
    def info(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Views of exitflag, iter, setup_time and solve_time, for :func:`solve_dense`."""
        return self.exitflag, self.iterations, self.setup_time, self.solve_time

    def solve(self, y0: np.ndarray | None = None) -> int:
        """Solve from the working set of the multipliers ``y0`` (none: cold); the exit flag."""
        start = np.zeros(self.lam.size) if y0 is None else np.ascontiguousarray(y0, np.float64)
        return int(solve_dense(self.handle, self.info, self.sense, start, np.zeros(2))[0])


def _view(address: int, ctype) -> np.ndarray:
    return np.ctypeslib.as_array(ctypes.cast(address, ctypes.POINTER(ctype)), (1,))


_quadprog = c_function("ppp", returns_int=False)
_dual_init = c_function("pp", returns_int=False)


@njit(cache=True, nogil=True)
def usable_exit(exitflag):
    """Whether DAQP's exit flag gives a solution (optimal or soft optimal)."""
    return exitflag == OPTIMAL or exitflag == SOFT_OPTIMAL


@njit(cache=True, nogil=True)
def clamp_bounds(lower, upper, daqp_lower, daqp_upper):
    """The bounds clamped to +-DAQP_INF, as DAQP reads them."""
    for i in range(lower.size):
        daqp_lower[i] = min(max(lower[i], -DAQP_INFINITY), DAQP_INFINITY)
        daqp_upper[i] = min(max(upper[i], -DAQP_INFINITY), DAQP_INFINITY)


@njit(cache=True, nogil=True)
def solve_dense(handle, info, sense, y0, times):
    """Set up and solve the problem at ``handle``; its working set from the duals ``y0``.

    Returns ``(exitflag, iterations)``; ``times`` accumulates DAQP's own set-up and solve
    seconds. The caller has checked the entries (finite, lower <= upper).
    """
    exitflag, iterations, setup_time, solve_time = info
    iterations[0] = 0  # a set-up that fails (H not positive definite) leaves it as it was
    setup_time[0] = solve_time[0] = 0.0
    sense.fill(0)
    _dual_init(handle[DUAL_INIT], (handle[PROBLEM], y0.ctypes.data))
    _quadprog(handle[QUADPROG], (handle[RESULT], handle[PROBLEM], handle[SETTINGS]))
    times[0] += setup_time[0]
    times[1] += solve_time[0]
    return exitflag[0], iterations[0]
