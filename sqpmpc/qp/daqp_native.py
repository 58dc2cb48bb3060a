"""Native DAQP, the dual active-set backend: its own interface, its own iteration count.

qpsolvers passes DAQP's solution on but not its active-set iterations; ``daqp.solve``
reports them, and its multipliers already follow the interface's convention (bounds
first, positive at an upper bound). A solve given the last QP's multipliers (``y0``)
starts DAQP's working set from their nonzero entries (``dual_start``), as the compiled
path does through DAQP's C API (:mod:`sqpmpc.qp.daqp_c`); the bounds reach DAQP clamped
to +-DAQP_INF on both paths.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import BackendError
from .base import QPSolution, QPStatus

#: DAQP's exit flags of a solution (1 optimal, 2 soft optimal) and of infeasibility
OPTIMAL, SOFT_OPTIMAL, INFEASIBLE = 1, 2, -1
_OPTIMAL = (OPTIMAL, SOFT_OPTIMAL)
#: DAQP's infinity (``DAQP_INF``): bounds beyond it are clamped to it.
DAQP_INFINITY = 1e30
#: What DAQP's exit flags mean (``DAQP_EXIT_*`` of its ``constants.h``).
_EXIT_TEXT = {2: "soft optimal", 1: "optimal", -1: "infeasible", -2: "cycling",
              -3: "unbounded", -4: "iteration limit", -5: "nonconvex",
              -6: "overdetermined initial working set", -7: "time limit", -8: "unsupported"}


def exit_text(flag: int) -> str:
    """DAQP's exit flag in words, as a failed QP's message gives it."""
    return f"daqp: exit flag {flag} ({_EXIT_TEXT.get(flag, 'unknown')})"


class DAQPBackend:
    """DAQP through ``daqp.solve``; each QP is set up from scratch, its working set warm."""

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
        upper = np.clip(np.concatenate([ub, h if m else np.zeros(0)]), -DAQP_INFINITY,
                        DAQP_INFINITY).astype(np.float64)
        lower = np.clip(np.concatenate([lb, np.full(m, -np.inf)]), -DAQP_INFINITY,
                        DAQP_INFINITY).astype(np.float64)
        start = None if y0 is None else np.ascontiguousarray(y0, dtype=np.float64)
        t0 = time.perf_counter()
        try:
            x, _, flag, info = self._daqp.solve(np.ascontiguousarray(H, dtype=np.float64),
                                                np.ascontiguousarray(q, dtype=np.float64),
                                                A, upper, lower, dual_start=start,
                                                **self.options)
        except Exception as exc:  # a native solver may raise anything: wrap it
            raise BackendError(f"DAQP failed: {exc}") from exc
        finally:
            self.phase_time["solve"] += time.perf_counter() - t0
        iterations = int(info["iterations"])
        if flag in _OPTIMAL and np.isfinite(x).all():
            return QPSolution(np.asarray(x, dtype=np.float64),
                              np.asarray(info["lam"], dtype=np.float64), QPStatus.SOLVED,
                              iterations, exit_text(flag))
        status = QPStatus.INFEASIBLE if flag == INFEASIBLE else QPStatus.FAILED
        return QPSolution(None, None, status, iterations, exit_text(flag))
