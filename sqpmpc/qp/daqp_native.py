"""Native DAQP, the dual active-set backend: its own interface, its own iteration count.

qpsolvers passes DAQP's solution on but not its active-set iterations; ``daqp.solve``
reports them, and its multipliers already follow the interface's convention (bounds
first, positive at an upper bound).
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import BackendError
from .base import QPSolution, QPStatus

#: DAQP's exit flags (``EXIT_*`` in its constants.h): 1 optimal, 2 soft optimal;
#: -1 primal infeasible, -2 cycling, -3 unbounded, -4 iteration limit, -5 non-convex, ...
_OPTIMAL = (1, 2)
_INFEASIBLE = (-1,)


class DAQPBackend:
    """DAQP through ``daqp.solve``; each QP is solved from scratch (no kept workspace)."""

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-9, dual_tol: float = 1e-9,
                 iter_limit: int = 1000) -> None:
        try:
            import daqp
        except ImportError as exc:
            raise BackendError("the daqp backend needs daqp: pip install daqp") from exc
        self._daqp = daqp
        self.options = {"primal_tol": primal_tol, "dual_tol": dual_tol,
                        "iter_limit": int(iter_limit)}
        self.eps = float(primal_tol)
        self.phase_time = {"update": 0.0, "solve": 0.0}  #: DAQP solves from scratch

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None) -> QPSolution:
        """Solve one QP: simple bounds first, then the general rows."""
        m = 0 if G is None else G.shape[0]
        A = np.ascontiguousarray(G if m else np.zeros((0, q.size)), dtype=np.float64)
        upper = np.concatenate([ub, h if m else np.zeros(0)]).astype(np.float64)
        lower = np.concatenate([lb, np.full(m, -np.inf)]).astype(np.float64)
        t0 = time.perf_counter()
        try:
            x, _, flag, info = self._daqp.solve(np.ascontiguousarray(H, dtype=np.float64),
                                                np.ascontiguousarray(q, dtype=np.float64),
                                                A, upper, lower, **self.options)
        except Exception as exc:  # a native solver may raise anything: wrap it
            raise BackendError(f"DAQP failed: {exc}") from exc
        finally:
            self.phase_time["solve"] += time.perf_counter() - t0
        iterations = int(info["iterations"])
        if flag in _OPTIMAL and np.isfinite(x).all():
            return QPSolution(np.asarray(x, dtype=np.float64),
                              np.asarray(info["lam"], dtype=np.float64), QPStatus.SOLVED,
                              iterations, f"daqp: exit flag {flag}")
        status = QPStatus.INFEASIBLE if flag in _INFEASIBLE else QPStatus.FAILED
        return QPSolution(None, None, status, iterations, f"daqp: exit flag {flag}")
