"""Any QP solver that ``qpsolvers`` finds installed, behind the same interface."""

from __future__ import annotations

import warnings

import numpy as np
import qpsolvers
import scipy.sparse as sp

from ..errors import BackendError
from .base import QPSolution, QPStatus

#: Solvers that want sparse matrices through qpsolvers.
_SPARSE = {"osqp", "clarabel", "highs", "piqp", "scs", "ecos", "qpalm", "cvxopt"}
#: Tolerances handed to each solver so that its solutions are comparable with native OSQP.
_TOLERANCES = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 1e-10},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True},
}


def _iterations(extras) -> int | None:
    """The solver's own iteration count, from whichever field it reports it in."""
    if not isinstance(extras, dict):
        return None
    info = extras.get("info")
    if info is not None and hasattr(info, "iter"):
        return int(info.iter)
    for key in ("iterations", "iter", "iter_count"):
        value = extras.get(key)
        if value is not None:
            return int(np.sum(value)) if np.ndim(value) else int(value)
    return None


class QpsolversBackend:
    """A backend calling ``qpsolvers.solve_problem`` with one named solver.

    qpsolvers sets the solver up anew on every call, so this is the portable path,
    not the fast one.
    """

    def __init__(self, solver: str, **options) -> None:
        self.solver = solver
        self.name = solver
        self.options = {**_TOLERANCES.get(solver, {}), **options}
        self.eps = 1e-9

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None) -> QPSolution:
        """Solve one QP; solver exceptions are wrapped in :class:`BackendError`."""
        n = q.size
        P = sp.csc_matrix(H) if self.solver in _SPARSE else H
        Gm = None if G is None else (sp.csc_matrix(G) if self.solver in _SPARSE else G)
        # Infinite bounds are replaced by a large finite one for solvers that need it.
        lbf, ubf = np.maximum(lb, -1e20), np.minimum(ub, 1e20)
        problem = qpsolvers.Problem(P, q, Gm, h, None, None, lbf, ubf)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(problem, solver=self.solver, initvals=x0,
                                              **self.options)
        except Exception as exc:  # a third-party solver may raise anything: wrap it
            raise BackendError(f"qpsolvers solver {self.solver!r} failed: {exc}") from exc
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return QPSolution(None, None, QPStatus.FAILED, _iterations(sol.extras),
                              f"{self.solver}: no solution found")
        m = 0 if G is None else G.shape[0]
        y = np.zeros(n + m)
        if sol.z_box is not None:
            y[:n] = sol.z_box
        if m and sol.z is not None:
            y[n:] = sol.z
        return QPSolution(np.asarray(sol.x, dtype=np.float64), y, QPStatus.SOLVED,
                          _iterations(sol.extras), f"{self.solver}: solved")
