"""Native OSQP: set up once per problem structure, afterwards only updated and warm-started."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import osqp
import scipy.sparse as sp

from ..errors import BackendError, InvalidParameterError
from .base import QPSolution, QPStatus

_STATUS = {
    "solved": QPStatus.SOLVED,
    "solved inaccurate": QPStatus.INACCURATE,
    # The last ADMM iterate is still a usable step: the line search checks it.
    "maximum iterations reached": QPStatus.INACCURATE,
    "primal infeasible": QPStatus.INFEASIBLE,
    "primal infeasible inaccurate": QPStatus.INFEASIBLE,
    "dual infeasible": QPStatus.FAILED,
    "dual infeasible inaccurate": QPStatus.FAILED,
}


@dataclass(frozen=True)
class OSQPSettings:
    """The OSQP settings this project exposes."""

    eps_abs: float = 1e-6  #: absolute tolerance
    eps_rel: float = 1e-6  #: relative tolerance
    max_iter: int = 4000  #: ADMM iteration cap
    #: active-set polishing of the ADMM solution; off by default: it costs a third of
    #: the step time on the Falcon problems and the SQP iterations refine the step anyway
    polishing: bool = False
    adaptive_rho: bool = True  #: rho adaptation
    #: Ruiz equilibration passes, redone at each update(Px=) (13 us with 10 passes, 6 with
    #: 1 at n = 20); one pass would suit NMPC but costs the subproblems 10x ADMM iterations
    scaling: int = 10
    check_termination: int = 5  #: ADMM iterations between termination checks

    def __post_init__(self) -> None:
        for name in ("eps_abs", "eps_rel"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InvalidParameterError(
                    f"OSQP {name} must be positive, got {getattr(self, name)!r}")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise InvalidParameterError(
                f"OSQP max_iter must be an integer >= 1, got {self.max_iter!r}")

    @classmethod
    def from_options(cls, **options) -> OSQPSettings:
        """Build from keyword options, rejecting unknown ones with the list of known ones."""
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(options) - known)
        if unknown:
            raise InvalidParameterError(
                f"unrecognized OSQP settings {unknown}; known: {sorted(known)}"
            )
        return cls(**options)


class OSQPBackend:
    """OSQP through its native interface, with the sparsity pattern fixed at first use.

    ``H`` enters as its dense upper triangle and ``A = [I; G]`` with ``G`` dense, so a
    later call with the same ``(n, m)`` only calls ``update(Px=, q=, Ax=, l=, u=)``.
    """

    name = "osqp"

    def __init__(self, settings: OSQPSettings | None = None, direct: bool = True) -> None:
        self.settings = settings or OSQPSettings()
        self.eps = self.settings.eps_abs
        self._solver: Any = None  # osqp.OSQP once set up
        self._ext: Any = None  # its compiled solver object
        self._shape: tuple[int, int] | None = None
        self.setups = 0  #: how many times a workspace was set up (a test checks it stays 1)
        #: cumulative seconds in setup/update and in the ADMM solve (the profile's split)
        self.phase_time = {"update": 0.0, "solve": 0.0}
        #: Call the compiled solver object under ``osqp.OSQP`` directly after setup. The
        #: Python wrapper's update() and solve() cost about 35 us per QP at n = 20 (an
        #: importlib lookup per bound, a namespace of every info field), more than the
        #: ADMM iterations; the calls made are the wrapper's own (osqp 1.x).
        self.direct = bool(direct)

    def _setup(self, H, q, lb, ub, G, h, n, m) -> None:
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # CSC order: by column, then row
        self._triu = (rows[order], cols[order])
        indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        P = sp.csc_matrix((H[self._triu], self._triu[0], indptr), shape=(n, n))
        # A = [I; G] column by column: the identity entry, then the m rows of G.
        a_rows = np.empty(n * (m + 1), dtype=np.int64)
        for j in range(n):
            a_rows[j * (m + 1)] = j
            a_rows[j * (m + 1) + 1:(j + 1) * (m + 1)] = n + np.arange(m)
        a_indptr = np.arange(0, n * (m + 1) + 1, m + 1)
        A = sp.csc_matrix((self._a_data(G, n, m), a_rows, a_indptr), shape=(n + m, n))
        lower, upper = self._limits(lb, ub, h, m)
        opts = asdict(self.settings)
        self._solver = osqp.OSQP()
        self._solver.setup(P=P, q=q, A=A, l=lower, u=upper, verbose=False, warm_starting=True,
                           **opts)
        ext = getattr(self._solver, "_solver", None)
        usable = all(hasattr(ext, name) for name in ("update_data_vec", "update_data_mat",
                                                       "warm_start", "solve", "info", "solution"))
        self._ext = ext if self.direct and usable else None
        self._infinity = float(osqp.constant("OSQP_INFTY"))
        self._zeros = np.zeros(n), np.zeros(n + m)
        self._shape = (n, m)
        self.setups += 1

    @staticmethod
    def _a_data(G, n, m):
        data = np.empty((n, m + 1))
        data[:, 0] = 1.0
        if m:
            data[:, 1:] = G.T
        return data.ravel()

    @staticmethod
    def _limits(lb, ub, h, m):
        if m == 0:
            return lb, ub
        return np.concatenate([lb, np.full(m, -np.inf)]), np.concatenate([ub, h])

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None) -> QPSolution:
        """Solve, setting up on first use and updating on every later call."""
        n = q.size
        m = 0 if G is None else G.shape[0]
        if self._ext is not None and self._shape == (n, m):
            return self._solve_direct(H, q, lb, ub, G, h, x0, y0, m)
        try:
            t0 = time.perf_counter()
            if self._shape != (n, m):
                self._setup(H, q, lb, ub, G, h, n, m)
            else:
                lower, upper = self._limits(lb, ub, h, m)
                kwargs = {"Px": H[self._triu], "q": q, "l": lower, "u": upper}
                if m:
                    kwargs["Ax"] = self._a_data(G, n, m)
                self._solver.update(**kwargs)
            self._solver.warm_start(x=np.zeros(n) if x0 is None else x0,
                                    y=np.zeros(n + m) if y0 is None else y0)
            t1 = time.perf_counter()
            res = self._solver.solve(raise_error=False)
            self.phase_time["update"] += t1 - t0
            self.phase_time["solve"] += time.perf_counter() - t1
        except (ValueError, RuntimeError) as exc:
            raise BackendError(f"OSQP failed: {exc}") from exc
        status = _STATUS.get(res.info.status, QPStatus.FAILED)
        x = res.x if status.usable and np.isfinite(res.x).all() else None
        if x is None and status.usable:
            status = QPStatus.FAILED
        return QPSolution(x=x, y=res.y if x is not None else None, status=status,
                          iterations=int(res.info.iter), message=res.info.status)

    def _solve_direct(self, H, q, lb, ub, G, h, x0, y0, m) -> QPSolution:
        """The same update, warm start and solve on the compiled solver object."""
        ext, inf = self._ext, self._infinity
        lower, upper = self._limits(lb, ub, h, m)
        try:
            t0 = time.perf_counter()
            ext.update_data_vec(q=q, l=np.maximum(lower, -inf), u=np.minimum(upper, inf))
            ext.update_data_mat(P_x=H[self._triu], P_i=None,
                                A_x=self._a_data(G, q.size, m) if m else None, A_i=None)
            ext.warm_start(self._zeros[0] if x0 is None else x0,
                           self._zeros[1] if y0 is None else y0)
            t1 = time.perf_counter()
            ext.solve()
            self.phase_time["update"] += t1 - t0
            self.phase_time["solve"] += time.perf_counter() - t1
        except (ValueError, RuntimeError) as exc:
            raise BackendError(f"OSQP failed: {exc}") from exc
        info = ext.info
        status = _STATUS.get(info.status, QPStatus.FAILED)
        x = ext.solution.x
        if status.usable and not np.isfinite(x).all():
            status = QPStatus.FAILED
        if not status.usable:
            return QPSolution(None, None, status, int(info.iter), info.status)
        return QPSolution(x=x.copy(), y=ext.solution.y.copy(), status=status,
                          iterations=int(info.iter), message=info.status)
