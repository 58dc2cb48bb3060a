r"""How a distributed controller's subproblems are coordinated within a sampling instant.

Three schemes (docs/coordination.md derives the third):

- ``jacobi``: every subproblem against the same assumed thrusts, Algorithm 1's pass;
- ``gauss-seidel``: in sequence, each against the solutions before it, Algorithm 2's order;
- ``sensitivity``: a Jacobi pass whose subproblem j adds to its cost the first-order
  change of the centralized cost that its own prediction misses,
  :math:`g_j^T F_j`, :math:`g_j = \nabla_{F_j} J(\hat F) - \nabla_{F_j} \Phi_j(\hat F_j;
  \hat F)`; at a fixed point the subproblems' optimality conditions are the centralized
  problem's KKT conditions;
- ``sensitivity-gauss-seidel``: the same subproblems in sequence, each g_j from the
  plans solved before it.

The centralized problem is the sum of the subsystems' costs with the assumed trajectories
recomputed from all forces: the full model in generalized forces, the stage weight
:math:`Q' = \sum_j E_j Q_j E_j^T` (the kinematic rows counted once per subsystem),
likewise P', R = r I and the box :math:`|F| \le \tau_{max}` (:class:`CentralizedCost`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InvalidParameterError, unknown_name
from ..ocp import OCP
from ..sqp import SQPSettings, SQPSolver
from ..validation import positive_float, positive_int
from ..vehicle import Subsystem, Vehicle

#: The coordination schemes, by name.
COORDINATIONS = ("jacobi", "gauss-seidel", "sensitivity", "sensitivity-gauss-seidel")
#: The schemes whose subproblems add the sensitivity term.
SENSITIVITY_SCHEMES = ("sensitivity", "sensitivity-gauss-seidel")
#: The schemes whose subproblems of a pass are independent of each other.
PARALLEL_SCHEMES = ("jacobi", "sensitivity")
#: The centralized solve of the gap: tight, so the gap is the distributed plan's.
GAP_SETTINGS = SQPSettings(max_iter=300, kkt_tol=1e-10, step_tol=1e-9, warn=False)


@dataclass(frozen=True)
class Coordination:
    """The coordination of one sampling instant's subproblems."""

    scheme: str = "jacobi"  #: jacobi, gauss-seidel or sensitivity
    passes: int = 1  #: P, the passes (iterations) per sampling instant
    #: stop before P passes once no force moved more than this in a pass (N); None: never
    tolerance: float | None = None
    #: w in (0, 1]: each pass's plan is ``F + w (F_solved - F)``; 1 takes the solutions
    damping: float = 1.0
    #: rho >= 0 (1/N^2 in the cost's units): each subproblem's cost gains
    #: ``rho ||F_j - F_j_hat||^2``, a proximal term that vanishes at a fixed point
    proximal: float = 0.0
    #: each subproblem weights its states as the centralized problem does (Q' and P' on
    #: them: the kinematic states x, y, psi three times), so that its curvature through
    #: them is J's; a sensitivity scheme only, whose term then matches J's gradient
    centralized_weights: bool = False

    def __post_init__(self) -> None:
        if self.scheme not in COORDINATIONS:
            raise unknown_name("coordination", self.scheme, COORDINATIONS)
        positive_int(self.passes, "passes per sampling instant")
        if self.tolerance is not None:
            positive_float(self.tolerance, "coordination tolerance (N)", allow_zero=True)
        if not (isinstance(self.damping, (int, float)) and 0.0 < self.damping <= 1.0):
            raise InvalidParameterError(
                f"damping must be in (0, 1], got {self.damping!r}; 1 is undamped")
        positive_float(self.proximal, "proximal weight rho", allow_zero=True)
        if self.centralized_weights and not self.sensitivity:
            raise InvalidParameterError(
                f"centralized weights change the fixed point of {self.scheme!r}; they need a "
                f"sensitivity scheme ({', '.join(SENSITIVITY_SCHEMES)})")

    @property
    def sensitivity(self) -> bool:
        """Whether each subproblem's cost gains the sensitivity term g_j . F_j."""
        return self.scheme in SENSITIVITY_SCHEMES

    @property
    def parallel(self) -> bool:
        """Whether a pass's subproblems are independent (Jacobi order)."""
        return self.scheme in PARALLEL_SCHEMES


def adjoint_gradient(X, A, B, U, x_ref, u_ref, W, r_weight: float) -> np.ndarray:
    r"""Gradient in U of :math:`\sum_{k=1}^{N} \|x_k - x_{ref,k}\|^2_{W_k} + r \|U - U_{ref}\|^2`.

    ``X (N+1, nx)``, ``A (N, nx, nx)``, ``B (N, nx, nu)`` from a model's ``linearize``;
    ``W (N+1, nx, nx)``, W[N] the terminal weight (x_0 is fixed, so W[0] does not count).
    The adjoint recursion :math:`\lambda_N = 2 W_N e_N`,
    :math:`\lambda_k = 2 W_k e_k + A_k^T \lambda_{k+1}`, gradient
    :math:`B_k^T \lambda_{k+1} + 2 r (u_k - u_{ref,k})`.
    """
    N = U.shape[0]
    grad = 2.0 * r_weight * (U - u_ref)
    lam = 2.0 * W[N] @ (X[N] - x_ref[N])
    for k in range(N - 1, -1, -1):
        grad[k] += B[k].T @ lam
        lam = 2.0 * W[k] @ (X[k] - x_ref[k]) + A[k].T @ lam
    return grad


def stage_weights(Q: np.ndarray, P: np.ndarray, horizon: int) -> np.ndarray:
    """``W (N+1, nx, nx)``: Q at stages 0..N-1, P at N."""
    W = np.empty((horizon + 1, *Q.shape))
    W[:horizon], W[horizon] = Q, P
    return W


class CentralizedCost:
    """The centralized problem of the distributed controllers in generalized forces.

    ``J(F) = sum_j Phi_j(F_j; F)``: the subsystems' costs with the assumed trajectories
    recomputed from all forces, which is the full model's rollout weighted by
    ``Q' = sum_j E_j Q_j E_j^T`` and ``P'``, plus ``r ||F - F_ref||^2`` per force.
    """

    def __init__(self, vehicle: Vehicle, horizon: int) -> None:
        self.vehicle = vehicle
        self.horizon = horizon
        self.dynamics = vehicle.force_dynamics()
        nx = vehicle.nx
        self.Q, self.P = np.zeros((nx, nx)), np.zeros((nx, nx))
        for sub in vehicle.subsystems:
            idx = np.ix_(sub.states, sub.states)
            self.Q[idx] += vehicle.Q[idx]
            self.P[idx] += vehicle.P[idx]
        self.W = stage_weights(self.Q, self.P, horizon)
        self.r_weight = float(vehicle.r_weight)
        self._params = np.zeros((horizon, self.dynamics.n_params))
        self._solver: SQPSolver | None = None

    def _u_ref(self, F, u_ref):
        return np.zeros_like(F) if u_ref is None else u_ref

    def value(self, x0, F, x_ref, u_ref=None) -> float:
        """J(F) from the state x0 (the reference ``x_ref (N+1, nx)``, ``u_ref (N, n_force)``)."""
        X = self.dynamics.rollout(x0, np.ascontiguousarray(F), self._params)
        e, d = X[1:] - x_ref[1:], F - self._u_ref(F, u_ref)
        return float(np.einsum("ki,kij,kj->", e, self.W[1:], e) + self.r_weight * np.sum(d * d))

    def gradient(self, x0, F, x_ref, u_ref=None) -> np.ndarray:
        """dJ/dF, ``(N, n_force)``, by the adjoint of the full model's Jacobians."""
        F = np.ascontiguousarray(F, dtype=np.float64)
        X, A, B = self.dynamics.linearize(x0, F, self._params)
        return adjoint_gradient(X, A, B, F, x_ref, self._u_ref(F, u_ref), self.W,
                                self.r_weight)

    def reset(self) -> None:
        """Forget the tight solver's warm start (a controller's reset)."""
        if self._solver is not None:
            self._solver.reset()

    def optimum(self, x0, x_ref, u_ref, U0, backend="osqp", lower=None, upper=None):
        """F* (N, n_force) of this problem at x0 to tight tolerance, and its SQP result.

        ``lower``/``upper`` ``(N, n_force)`` tighten the box (mDMPC's contraction on F(0)).
        """
        if self._solver is None:
            limit = self.vehicle.force_limit
            n = self.vehicle.n_force
            ocp = OCP(self.dynamics, self.horizon, self.Q, np.eye(n) * self.r_weight, self.P,
                      np.full(n, -limit), np.full(n, limit))
            self._solver = SQPSolver(ocp, backend, GAP_SETTINGS, formulation="condensed")
        bounds = None if lower is None else (lower, upper)
        result = self._solver.solve(x0, x_ref, u_ref, None, None, None, U0, check=False,
                                    bounds=bounds)
        return result.U, result


def subsystem_weights(vehicle: Vehicle, sub: Subsystem,
                      centralized: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """``(Q_j, P_j)`` of subsystem j's cost.

    Its own rows of Q and P of (8), or with ``centralized`` the centralized problem's Q'
    and P' on its states (the kinematic weights counted once per subsystem).
    """
    idx = np.ix_(sub.states, sub.states)
    if not centralized:
        return vehicle.Q[idx], vehicle.P[idx]
    Q, P = np.zeros_like(vehicle.Q), np.zeros_like(vehicle.P)
    for other in vehicle.subsystems:
        own = np.ix_(other.states, other.states)
        Q[own] += vehicle.Q[own]
        P[own] += vehicle.P[own]
    return Q[idx], P[idx]


def subsystem_gradient(vehicle: Vehicle, sub: Subsystem, dynamics, x0, x_ref, u_ref,
                       tau_hat, X_hat, weights=None) -> np.ndarray:
    """d Phi_j / d F_j, ``(N,)``: subsystem j's own cost against fixed assumed trajectories.

    ``dynamics`` is the subsystem's model (13b)-(15b); ``tau_hat``, ``X_hat`` the assumed
    thrusts and states it sees, its own force ``tau_hat[:, j]``; ``weights`` its cost's
    ``(Q_j, P_j)`` (default: :func:`subsystem_weights`, its own rows of (8)).
    """
    idx = np.asarray(sub.states)
    N = tau_hat.shape[0]
    params = np.ascontiguousarray(np.hstack([X_hat[:-1], tau_hat]))
    F = np.ascontiguousarray(tau_hat[:, sub.input:sub.input + 1])
    X, A, B = dynamics.linearize(np.ascontiguousarray(x0[idx]), F, params)
    Q, P = weights or subsystem_weights(vehicle, sub)
    W = stage_weights(Q, P, N)
    ref = np.zeros_like(F) if u_ref is None else u_ref
    return adjoint_gradient(X, A, B, F, x_ref[:, idx], ref, W, vehicle.r_weight)[:, 0]


def sensitivity(central: CentralizedCost, sub: Subsystem, dynamics, x0, x_ref,
                tau_hat, X_hat, weights=None) -> np.ndarray:
    r"""g_j ``(N,)``: what subsystem j's cost gradient misses of the centralized one.

    :math:`g_j = \nabla_{F_j} J(\hat F) - \nabla_{F_j}\Phi_j(\hat F_j; \hat F)`, both at
    the plans ``tau_hat`` subsystem j holds: the other subsystems' cost sensitivities to
    F_j plus its own cost's through the others' states. The input-weight terms cancel, so
    g_j does not depend on the reference input. ``weights``: subproblem j's ``(Q_j, P_j)``.
    """
    full = central.gradient(x0, tau_hat, x_ref)[:, sub.input]
    own = subsystem_gradient(central.vehicle, sub, dynamics, x0, x_ref, None, tau_hat, X_hat,
                             weights)
    return full - own


def reference_with_terms(u_ref, r_weight: float, g=None, rho: float = 0.0,
                         centre=None) -> np.ndarray | None:
    r"""The reference input of weight ``r + rho`` that adds ``g . F + rho ||F - centre||^2``.

    :math:`(r + \rho)(F - \tilde u)^2 = r (F - u)^2 + g F + \rho (F - c)^2 + const` with
    :math:`\tilde u = (r u + \rho c - g / 2) / (r + \rho)`: the engine's least-squares
    cost carries the sensitivity scheme's linear term and the proximal term.
    """
    if g is None and rho == 0.0:
        return u_ref
    n = (g if g is not None else centre).shape[0]
    base = np.zeros((n, 1)) if u_ref is None else u_ref
    total = r_weight * base
    if g is not None:
        total = total - 0.5 * g.reshape(-1, 1)
    if rho:
        total = total + rho * centre.reshape(-1, 1)
    return total / (r_weight + rho)
