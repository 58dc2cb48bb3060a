"""Algorithm 1 with its subproblems solved by CasADi + IPOPT, sharing nothing with the SQP.

``python -m experiments.long_horizon --only schemes`` runs it beside the engine's DMPC;
it needs the bench extra (CasADi).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from models.falcon import FalconVehicle
from sqpmpc.controllers import DMPC
from sqpmpc.controllers.base import SubproblemStats
from sqpmpc.controllers.distributed import _Job
from sqpmpc.controllers.status import Fallback
from sqpmpc.sqp import SQPStatus

#: IPOPT's return statuses read as the engine's SQP statuses
IPOPT_STATUSES = {"Solve_Succeeded": SQPStatus.CONVERGED,
                  "Solved_To_Acceptable_Level": SQPStatus.CONVERGED,
                  "Maximum_Iterations_Exceeded": SQPStatus.MAX_ITERATIONS}


class IpoptSubproblem:
    """One subproblem (13)-(15) in CasADi, solved by IPOPT (exact Hessian, tol 1e-10).

    Single shooting on the Euler model (:func:`experiments.casadi_falcon.falcon_rhs`):
    the subsystem's own states from its decision, the others' from the assumed states,
    the other forces from the assumed thrusts; its own assumed force is not read.
    """

    def __init__(self, vehicle: FalconVehicle, sub, horizon: int, tol: float = 1e-10) -> None:
        import casadi as ca

        from .casadi_falcon import falcon_rhs

        idx = list(sub.states)
        Q, P = vehicle.Q[np.ix_(idx, idx)], vehicle.P[np.ix_(idx, idx)]
        F = ca.SX.sym("F", horizon)
        z0 = ca.SX.sym("z0", len(idx))
        X_hat = ca.SX.sym("X_hat", horizon, 6)
        tau_hat = ca.SX.sym("tau_hat", horizon, 3)
        z_ref = ca.SX.sym("z_ref", horizon + 1, len(idx))
        z, J = z0, ca.SX(0)
        for k in range(horizon):
            e = z - z_ref[k, :].T
            J += ca.mtimes([e.T, Q, e]) + vehicle.r_weight * F[k] ** 2
            xk = [X_hat[k, j] for j in range(6)]
            for a, s in enumerate(idx):
                xk[s] = z[a]
            tk = [tau_hat[k, j] for j in range(3)]
            tk[sub.input] = F[k]
            xn = ca.vertcat(*xk) + vehicle.dt * falcon_rhs(ca.vertcat(*xk), ca.vertcat(*tk),
                                                           vehicle.parameters)
            z = ca.vertcat(*[xn[s] for s in idx])
        e = z - z_ref[horizon, :].T
        J += ca.mtimes([e.T, P, e])
        p = ca.vertcat(z0, ca.reshape(X_hat, -1, 1), ca.reshape(tau_hat, -1, 1),
                       ca.reshape(z_ref, -1, 1))
        opts: dict = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": tol,
                "ipopt.acceptable_tol": tol, "ipopt.max_iter": 3000,
                "ipopt.bound_relax_factor": 0.0}
        self.solver = ca.nlpsol("subproblem", "ipopt", {"x": F, "f": J, "p": p}, opts)
        self.idx, self.horizon, self.limit = idx, horizon, vehicle.force_limit

    def solve(self, x, x_ref, tau_hat, X_hat, U0):
        """``(F, status, iterations)``; CasADi reshapes column-major."""
        p = np.concatenate([x[self.idx], X_hat[:self.horizon].ravel(order="F"),
                            tau_hat.ravel(order="F"), x_ref[:, self.idx].ravel(order="F")])
        sol = self.solver(x0=np.asarray(U0).ravel(), p=p, lbx=-self.limit, ubx=self.limit)
        stats = self.solver.stats()
        return np.array(sol["x"]).ravel(), str(stats["return_status"]), int(stats["iter_count"])


class IpoptDMPC(DMPC):
    """DMPC (one Jacobi pass a step) whose subproblems IPOPT solves instead of sqpmpc."""

    name = "dmpc-ipopt"

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._ipopt: dict[tuple[str, int], IpoptSubproblem] = {}

    def _solve(self, job: _Job, deadline: float | None = None):
        prob = job.prob
        key = (prob.sub.name, prob.ocp.horizon)
        if key not in self._ipopt:
            self._ipopt[key] = IpoptSubproblem(self.vehicle, prob.sub,  # type: ignore[arg-type]
                                               prob.ocp.horizon)
        start = time.perf_counter()
        F, status, iterations = self._ipopt[key].solve(job.x, job.x_ref, job.tau_hat,
                                                       job.X_hat, job.U0[:, 0])
        elapsed = (time.perf_counter() - start) * 1e3
        outcome = _IpoptOutcome(IPOPT_STATUSES.get(status, SQPStatus.NUMERICAL_ERROR),
                                iterations)
        return (F if outcome.status.converged else None), elapsed, outcome

    @staticmethod
    def _stats(prob, result, elapsed, relaxed, unsolved):
        return SubproblemStats(prob.sub.name, elapsed, result.iterations, 0, result.status,
                               0.0, 0.0, relaxed)

    @staticmethod
    def _reason(result) -> Fallback:
        return Fallback.of(result.status)


@dataclass(frozen=True)
class _IpoptOutcome:
    status: SQPStatus  #: IPOPT's return status read as the engine's
    iterations: int
