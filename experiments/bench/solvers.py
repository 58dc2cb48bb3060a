"""The solvers the bench closes its loops around: the engine's NMPC and CasADi's.

Each factory returns a :data:`~.loop.MakeSolve`. Building the solver and one untimed
solve happen there, outside every timed step: the engine loads or compiles what its mode
runs (its SQP kernel, or the RTI kernels) and is then reset, so the timed run is a fresh
solver's; a peer's first call allocates what it needs.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import numpy as np

from models.falcon import FALCON, B, FalconReference, FalconVehicle
from sqpmpc.controllers import NMPC

from ..casadi_falcon import falcon_rhs
from .loop import DT, THRUST_LIMIT, X0, MakeSolve, Outcome, Solve


def casadi_available() -> bool:
    """Whether CasADi imports (the ``bench`` extra)."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        return False
    return True


def engine(horizon: int, backend: str = "osqp", rti: bool = False, **options) -> MakeSolve:
    """The engine's NMPC; ``rti`` times a preparation and its feedback as one step.

    ``options`` go to :class:`~sqpmpc.controllers.NMPC` (formulation, hessian, compiled).
    """

    def make_solve(reference: FalconReference) -> Solve:
        nmpc = NMPC(FalconVehicle(), reference, horizon=horizon, backend=backend, rti=rti,
                    **options)
        times = np.arange(horizon + 1) * DT

        def solve(t: float, x: np.ndarray, U_warm: np.ndarray) -> Outcome:
            if rti:
                nmpc.solver.prepare(x, reference.states(t + times, x), U0=U_warm, check=False)
                result = nmpc.solver.feedback(x)
            else:
                result = nmpc.plan(t, x, U_warm)
            reported = None not in result.qp_iterations
            return Outcome(result.U, result.status.usable, result.sqp_iterations,
                           result.qp_iterations_total if reported else None,
                           result.timings.get("qp_update", 0.0),
                           result.timings.get("qp_solve", 0.0))

        solve(0.0, X0, nmpc.initial_guess(0.0))  # untimed: loads what this mode runs
        nmpc.reset()
        return solve

    return make_solve


def casadi(horizon: int, method: str) -> MakeSolve:
    """CasADi on the identical single-shooting OCP: ``ipopt``, or ``sqpmethod`` with OSQP."""
    import casadi as ca

    nlp = _casadi_nlp(horizon)
    opts = _IPOPT if method == "ipopt" else _SQPMETHOD

    def make_solve(reference: FalconReference) -> Solve:
        solver = ca.nlpsol("s", method, nlp, opts)

        def solve(t: float, x0: np.ndarray, U_warm: np.ndarray) -> Outcome:
            return _casadi_solve(solver, reference, horizon, t, x0, U_warm)

        solve(0.0, X0, np.zeros((horizon, 4)))  # untimed: the first call's allocations
        return solve

    return make_solve


_IPOPT: dict[str, Any] = {
    "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
    "ipopt.warm_start_init_point": "yes", "ipopt.bound_relax_factor": 0.0}
_SQPMETHOD: dict[str, Any] = {
    "qpsol": "osqp", "print_time": False, "print_header": False, "print_iteration": False,
    "print_status": False, "error_on_fail": False,
    "qpsol_options": {"osqp": {"verbose": False}, "error_on_fail": False}}


def _casadi_nlp(N: int) -> dict:
    """The engine's OCP (8) in thrust space, single shooting, as a CasADi NLP."""
    import casadi as ca

    vehicle = FalconVehicle()
    U = ca.SX.sym("U", 4, N)
    p = ca.SX.sym("p", 6 + 6 * (N + 1))
    x = p[:6]
    xref = ca.reshape(p[6:], 6, N + 1)
    J: Any = 0  # a CasADi expression once the first term is added
    for k in range(N):
        e = x - xref[:, k]
        J += ca.mtimes([e.T, ca.DM(vehicle.Q), e]) + vehicle.r_weight * ca.sumsqr(U[:, k])
        x = x + DT * falcon_rhs(x, ca.mtimes(ca.DM(B), U[:, k]), FALCON)
    e = x - xref[:, N]
    J += ca.mtimes([e.T, ca.DM(vehicle.P), e])
    return {"x": ca.vec(U), "p": p, "f": J}


def _casadi_solve(solver, reference, N, t, x0, U_warm) -> Outcome:
    """One CasADi solve from the warm start; a solver exception counts as a failure."""
    x_ref = reference.states(t + np.arange(N + 1) * DT, x0)
    try:
        # vec(U) of a 4 x N matrix stacks the stages: the row-major ravel of U (N, 4)
        sol = solver(x0=U_warm.ravel(), p=np.concatenate([x0, x_ref.ravel()]),
                     lbx=-THRUST_LIMIT, ubx=THRUST_LIMIT)
    except RuntimeError:
        return Outcome(np.full((N, 4), np.nan), False)
    stats = solver.stats()
    return Outcome(np.array(sol["x"]).reshape(N, 4), bool(stats["success"]),
                   stats.get("iter_count"))


@contextmanager
def silenced() -> Iterator[None]:
    """Send the process's stdout and stderr (C level included) to /dev/null."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    with open(os.devnull, "w") as null:
        os.dup2(null.fileno(), 1)
        os.dup2(null.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved[0], 1)
            os.dup2(saved[1], 2)
            for fd in saved:
                os.close(fd)
