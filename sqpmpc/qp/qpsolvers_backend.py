"""Any QP solver that ``qpsolvers`` finds installed, behind the same interface."""

from __future__ import annotations

import time
import warnings

import numpy as np
import scipy.sparse as sp

from ..errors import BackendError
from .base import QPSolution, QPStatus


def qpsolvers_module():
    """qpsolvers, imported on first use: its import probes every installed solver.

    So a process that only uses native OSQP (the default backend) never imports it.
    """
    import qpsolvers

    return qpsolvers

#: Tolerances handed to each solver so that its solutions are comparable with native OSQP.
_TOLERANCES = {
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 1e-10},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "osqp": {"eps_abs": 1e-7, "eps_rel": 1e-7, "polishing": True},
}
#: Option names of a solver's termination tolerance, in the order they are looked for.
_TOLERANCE_OPTIONS = ("eps_abs", "tol_gap_abs", "primal_tol", "eps", "tol", "abstol")
#: The tolerance assumed for a solver run at its own defaults, for (9).
DEFAULT_EPS = 1e-9
#: The finite stand-in for an infinite bound, for solvers that need finite bounds.
BIG_BOUND = 1e20
#: The largest violation of a bound or row, relative to 1 + |bound|, that an answer may
#: have and still count as solved (loose beside every solver's own tolerance)
FEASIBILITY_TOL = 1e-6


def _violation(x, lb, ub, G, h) -> float:
    """The largest violation of ``lb <= x <= ub`` and ``G x <= h``, relative to the bound.

    The bounds are finite (infinite ones at the stand-in), so no ratio is inf / inf.
    """
    below = (lb - x) / (1.0 + np.abs(lb))
    above = (x - ub) / (1.0 + np.abs(ub))
    rows = np.zeros(0) if G is None else (G @ x - h) / (1.0 + np.abs(h))
    return float(np.max(np.concatenate([below, above, rows]), initial=0.0))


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
        #: the tolerance it is given, for the a-priori flops of (9)
        self.eps = float(next((self.options[k] for k in _TOLERANCE_OPTIONS
                               if self.options.get(k)), DEFAULT_EPS))
        #: matrices as qpsolvers' sparse interface of this solver takes them
        self.sparse = solver in qpsolvers_module().sparse_solvers
        self.phase_time = {"update": 0.0, "solve": 0.0}  #: qpsolvers sets up in the solve

    def solve(self, H, q, lb, ub, G=None, h=None, x0=None, y0=None) -> QPSolution:
        """Solve one QP; solver exceptions are wrapped in :class:`BackendError`."""
        t0 = time.perf_counter()
        # float64 throughout: some solvers (quadprog, daqp) fail on integer arrays
        H, q, lb, ub = (np.asarray(a, dtype=np.float64) for a in (H, q, lb, ub))
        G = None if G is None else np.asarray(G, dtype=np.float64)
        h = None if h is None else np.asarray(h, dtype=np.float64)
        P = sp.csc_matrix(H) if self.sparse else H
        Gm = None if G is None else (sp.csc_matrix(G) if self.sparse else G)
        # Infinite bounds are replaced by a large finite one for solvers that need it.
        lbf, ubf = np.maximum(lb, -BIG_BOUND), np.minimum(ub, BIG_BOUND)
        qpsolvers = qpsolvers_module()
        problem = qpsolvers.Problem(P, q, Gm, h, None, None, lbf, ubf)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                sol = qpsolvers.solve_problem(problem, solver=self.solver, initvals=x0,
                                              **self.options)
        except Exception as exc:  # a third-party solver may raise anything: wrap it
            raise BackendError(f"qpsolvers solver {self.solver!r} failed: {exc}") from exc
        finally:
            self.phase_time["solve"] += time.perf_counter() - t0
        if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
            return QPSolution(None, None, QPStatus.FAILED, _iterations(sol.extras),
                              f"{self.solver}: no solution found")
        x = np.asarray(sol.x, dtype=np.float64)
        at_stand_in = (np.isinf(lb) & (x <= -0.5 * BIG_BOUND)) | (np.isinf(ub)
                                                                  & (x >= 0.5 * BIG_BOUND))
        if at_stand_in.any():  # the QP is unbounded, not solved
            return QPSolution(None, None, QPStatus.FAILED, _iterations(sol.extras),
                              f"{self.solver}: unbounded (a variable reached +-{BIG_BOUND:g})")
        violation = _violation(x, lbf, ubf, G, None if h is None else np.minimum(h, BIG_BOUND))
        if violation > FEASIBILITY_TOL:  # seen: proxqp "solves" crossed bounds at x = 0
            return QPSolution(None, None, QPStatus.FAILED, _iterations(sol.extras),
                              f"{self.solver}: its answer violates the constraints by "
                              f"{violation:.2g} (relative); the QP may be infeasible")
        return QPSolution(x, _duals(sol, G), QPStatus.SOLVED, _iterations(sol.extras),
                          f"{self.solver}: solved")


def _duals(sol, G) -> np.ndarray | None:
    """``[z_box, z]``, or None if the solver gave either part without its multipliers.

    None, not zeros: zeros would turn the KKT residual into the raw gradient.
    """
    parts = [sol.z_box] + ([] if G is None or G.shape[0] == 0 else [sol.z])
    if any(part is None for part in parts):
        return None
    return np.concatenate([np.asarray(part, dtype=np.float64).ravel() for part in parts])
