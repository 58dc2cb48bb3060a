"""Backstepping law (23), Lyapunov function (24) and its derivative Vdot(x, tau) (25)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from . import kernels
from .parameters import FALCON, FalconParameters
from .reference import FalconReference

#: S with dR/dt = r R S (docs/model.md).
S_SKEW = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def rotation(psi: float) -> np.ndarray:
    """R(psi) of (1), the rotation about z from the body to the global frame."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def wrap_angle(a):
    """Angle modulo 2 pi in [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


@njit(cache=True, nogil=True)
def _terms_kernel(x, x_d, eta_d_dot, eta_d_ddot, Lambda):
    """``(R, eta~, s, v_r, v_r_dot)`` of (23)-(24), as :meth:`Backstepping.terms` computes them."""
    u, v, r = x[3], x[4], x[5]
    c_, s_ = np.cos(x[2]), np.sin(x[2])
    R = np.array([[c_, -s_, 0.0], [s_, c_, 0.0], [0.0, 0.0, 1.0]])
    eta_err = np.array([x[0] - x_d[0], x[1] - x_d[1],
                        (x[2] - x_d[2] + np.pi) % (2.0 * np.pi) - np.pi])
    eta_r_dot = eta_d_dot - Lambda @ eta_err
    nu = np.array([u, v, r])
    nu_r = R.T @ eta_r_dot
    eta_dot = R @ nu
    s = eta_dot - eta_r_dot
    S_eta = np.array([-eta_r_dot[1], eta_r_dot[0], 0.0])  # S_SKEW @ eta_r_dot
    nu_r_dot = -r * (R.T @ S_eta) + R.T @ (eta_d_ddot - Lambda @ (eta_dot - eta_d_dot))
    return R, eta_err, s, nu_r, nu_r_dot


@njit(cache=True, nogil=True)
def _contraction_kernel(x, x_d, eta_d_dot, eta_d_ddot, theta, K_p, K_d, Lambda):
    """``(h, c, d)`` of (23) and (25) in one compiled pass.

    :meth:`Backstepping.terms` is the plain path; a test holds the two to rounding.
    """
    Mu, Mv, Mr, Xu, Yv, Nr, Du, Dv, Dr = theta
    u, v, r = x[3], x[4], x[5]
    R, eta_err, s, nu_r, nu_r_dot = _terms_kernel(x, x_d, eta_d_dot, eta_d_ddot, Lambda)
    M = np.array([Mu, Mv, Mr])
    C = np.array([[0.0, 0.0, -Mv * v], [0.0, 0.0, Mu * u], [Mv * v, -Mu * u, 0.0]])
    D = np.array([Xu + Du * abs(u), Yv + Dv * abs(v), Nr + Dr * abs(r)])
    feedforward = M * nu_r_dot + C @ nu_r + D * nu_r - R.T @ (K_p @ eta_err)
    h = feedforward - R.T @ (K_d @ s)
    c = R.T @ s
    Rs = R.T @ s  # s^T R D R^T s = (R^T s)^T D (R^T s), D diagonal
    d = -(c @ feedforward) - (Rs * D) @ Rs - eta_err @ (K_p @ (Lambda @ eta_err))
    return h, c, d


@njit(cache=True, nogil=True)
def _lyapunov_kernel(R, eta_err, s, M, K_p):
    """V = 1/2 s^T R M R^T s + 1/2 eta~^T K_p eta~ of (24), M diagonal."""
    Rs = R.T @ s
    return 0.5 * ((Rs * M) @ Rs) + 0.5 * (eta_err @ (K_p @ eta_err))


@njit(cache=True, nogil=True)
def _sampled_kernel(x, ref_now, ref_next, theta, K_p, K_d, Lambda, dt):
    """``(h, g, q, decrease)`` of the sampled-data condition in one compiled pass.

    ``ref_now`` and ``ref_next`` hold [x_d, eta_d_dot, eta_d_ddot] (12 values) at t and
    t + dt. The plain path is :meth:`Backstepping.law`, the Euler step and
    :meth:`Backstepping.value`; a test holds the two to rounding.
    """
    M = theta[0:3].copy()
    h, _, _ = _contraction_kernel(x, ref_now[0:6], ref_now[6:9], ref_now[9:12], theta,
                                  K_p, K_d, Lambda)
    R0, e0, s0, _, _ = _terms_kernel(x, ref_now[0:6], ref_now[6:9], ref_now[9:12], Lambda)
    x1 = kernels.step(x, h, theta, dt, kernels.EULER)
    R1, e1, s1, _, _ = _terms_kernel(x1, ref_next[0:6], ref_next[6:9], ref_next[9:12], Lambda)
    decrease = _lyapunov_kernel(R0, e0, s0, M, K_p) - _lyapunov_kernel(R1, e1, s1, M, K_p)
    return h, dt * (R1.T @ s1), dt * dt / M, decrease


@dataclass(frozen=True)
class BacksteppingTerms:
    """The intermediate quantities of (23)-(25) at one state and time."""

    R: np.ndarray  #: R(psi)
    eta_err: np.ndarray  #: eta~ = eta - eta_d (heading modulo 2 pi) (m, m, rad)
    s: np.ndarray  #: s = eta_dot - eta_r_dot (m/s, m/s, rad/s)
    nu_r: np.ndarray  #: v_r = R^T eta_r_dot
    nu_r_dot: np.ndarray  #: dv_r/dt
    M: np.ndarray
    C: np.ndarray  #: C(v) at the measured velocity
    D: np.ndarray  #: D(v) at the measured velocity


@dataclass(frozen=True)
class Backstepping:
    """The auxiliary law h(x) of (23) and its Lyapunov function V of (24).

    Parameters
    ----------
    reference : FalconReference
        Desired trajectory.
    parameters : FalconParameters
        Controller's model.
    K_p, K_d, Lambda : ndarray (3, 3)
        Gains, all the identity in the paper (docs/model.md).
    """

    reference: FalconReference
    parameters: FalconParameters = FALCON
    K_p: np.ndarray = field(default_factory=lambda: np.eye(3))
    K_d: np.ndarray = field(default_factory=lambda: np.eye(3))
    Lambda: np.ndarray = field(default_factory=lambda: np.eye(3))

    def terms(self, t: float, x: np.ndarray) -> BacksteppingTerms:
        """Evaluate the quantities of (23)-(24) at time ``t`` (s) and state ``x``."""
        a = self.reference.augment(t)
        x_d = a["x_d"][0]
        eta_d_dot, eta_d_ddot = a["eta_d_dot"][0], a["eta_d_ddot"][0]
        P = self.parameters
        nu = np.asarray(x[3:6], dtype=np.float64)
        R = rotation(x[2])
        eta_err = np.asarray(x[0:3], dtype=np.float64) - x_d[0:3]
        eta_err[2] = wrap_angle(eta_err[2])
        eta_r_dot = eta_d_dot - self.Lambda @ eta_err
        nu_r = R.T @ eta_r_dot
        eta_dot = R @ nu
        s = eta_dot - eta_r_dot
        nu_r_dot = (-nu[2] * R.T @ S_SKEW @ eta_r_dot
                    + R.T @ (eta_d_ddot - self.Lambda @ (eta_dot - eta_d_dot)))
        return BacksteppingTerms(R, eta_err, s, nu_r, nu_r_dot, P.inertia_matrix(),
                                 P.coriolis_matrix(nu), P.damping_matrix(nu))

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """h(x) = M v_r_dot + C v_r + D v_r - R^T K_p eta~ - R^T K_d s of (23) (N, N, N m)."""
        return self._law(self.terms(t, x))

    def _law(self, b: BacksteppingTerms) -> np.ndarray:
        return self._feedforward(b) - b.R.T @ self.K_d @ b.s

    def _feedforward(self, b: BacksteppingTerms) -> np.ndarray:
        """M v_r_dot + C v_r + D v_r - R^T K_p eta~, the part of (23) that (25) subtracts."""
        return b.M @ b.nu_r_dot + b.C @ b.nu_r + b.D @ b.nu_r - b.R.T @ self.K_p @ b.eta_err

    def value(self, t: float, x: np.ndarray) -> float:
        """V(x) = 1/2 s^T M* s + 1/2 eta~^T K_p eta~ of (24), M* = R M R^T."""
        return self._value(self.terms(t, x))

    def _value(self, b: BacksteppingTerms) -> float:
        return float(0.5 * b.s @ (b.R @ b.M @ b.R.T) @ b.s + 0.5 * b.eta_err @ self.K_p @ b.eta_err)

    def vdot_coefficients(self, t: float, x: np.ndarray) -> tuple[np.ndarray, float]:
        """Vdot(x, tau) = c . tau + d, affine in tau (docs/model.md's reading of (25)).

        ``Vdot = s^T R (tau - M v_r_dot - C v_r - D v_r + R^T K_p eta~) - s^T D* s
        - eta~^T K_p Lambda eta~`` with ``D* = R D R^T``.
        """
        return self._vdot_coefficients(self.terms(t, x))

    def _vdot_coefficients(self, b: BacksteppingTerms) -> tuple[np.ndarray, float]:
        c = b.R.T @ b.s
        d = (-c @ self._feedforward(b) - b.s @ (b.R @ b.D @ b.R.T) @ b.s
             - b.eta_err @ self.K_p @ self.Lambda @ b.eta_err)
        return c, float(d)

    def contraction_terms(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(h(x), c, d)`` from one evaluation of (23)-(25): what mDMPC needs each step.

        One compiled kernel (:func:`_contraction_kernel`); :meth:`law` and
        :meth:`vdot_coefficients` evaluate the same quantities in numpy.
        """
        a = self.reference.augment(t)
        h, c, d = _contraction_kernel(np.asarray(x, dtype=np.float64), a["x_d"][0],
                                      a["eta_d_dot"][0], a["eta_d_ddot"][0], self._theta,
                                      self._gains[0], self._gains[1], self._gains[2])
        return h, c, float(d)

    def sampled_contraction_terms(self, t: float, x: np.ndarray,
                                  dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(h, g, q, decrease)`` of the sampled-data contraction condition (docs/engine.md).

        With the thrust tau held over [t, t + dt] and the explicit Euler model
        ``x_1(tau) = x + dt f(x, tau)``, the Lyapunov function at the next instant is
        exactly quadratic in tau with a diagonal Hessian:
        ``V(t+dt, x_1(tau)) - V(t+dt, x_1(h)) = g . (tau - h) + 1/2 sum_i q_i (tau_i - h_i)^2``
        with ``g = dt R(psi_1)^T s_1`` (s_1, psi_1 of (24) at x_1(h)) and
        ``q = dt^2 / diag(M)``; h is the law (23) at (t, x), and ``decrease`` is
        ``V(t, x) - V(t+dt, x_1(h))``, what the held law lowers V by.

        One compiled kernel (:func:`_sampled_kernel`); :meth:`law`, the Euler step and
        :meth:`value` evaluate the same quantities in numpy.
        """
        a = self.reference.augment(np.array([t, t + dt]))
        refs = np.column_stack([a["x_d"], a["eta_d_dot"], a["eta_d_ddot"]])
        h, g, q, decrease = _sampled_kernel(np.asarray(x, dtype=np.float64), refs[0], refs[1],
                                            self._theta, *self._gains, float(dt))
        return h, g, q, float(decrease)

    @property
    def _theta(self) -> np.ndarray:
        return self.parameters.as_array()

    @property
    def _gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.ascontiguousarray(g, dtype=np.float64)  # type: ignore[return-value]
                     for g in (self.K_p, self.K_d, self.Lambda))

    def vdot(self, t: float, x: np.ndarray, tau: np.ndarray) -> float:
        """Vdot(x, tau) of (25) for a generalized thrust ``tau``."""
        c, d = self.vdot_coefficients(t, x)
        return float(c @ np.asarray(tau) + d)


@dataclass(frozen=True)
class Theorem3Condition:
    """Condition (26) of Theorem 3 at one initial state.

    ``lhs < tau_max`` guarantees ``||h(x(t))||_inf <= tau_max`` along the closed loop,
    hence the recursive feasibility of Algorithm 2.
    """

    chi_norm: float  #: ||chi(0)||_2, chi = [eta~, s]
    lhs: float  #: left-hand side of (26) (N)
    tau_max: float  #: (N)

    @property
    def holds(self) -> bool:
        """Whether (26) is satisfied."""
        return bool(self.lhs < self.tau_max)


def reference_bounds(reference: FalconReference, duration: float, step: float = 0.01):
    """eta_d1 = max ||eta_d_dot||_2 and eta_d2 = max ||eta_d_ddot||_2 over [0, duration] s."""
    a = reference.augment(np.arange(0.0, duration + step, step))
    return (float(np.max(np.linalg.norm(a["eta_d_dot"], axis=1))),
            float(np.max(np.linalg.norm(a["eta_d_ddot"], axis=1))))


def theorem3_condition(law: Backstepping, x0: np.ndarray, tau_max: float,
                       eta_bounds: tuple[float, float], t0: float = 0.0) -> Theorem3Condition:
    """Evaluate (26) for the law's gains and model at ``x(t0) = x0``.

    With m = max inertia, d1 = max linear and d2 = max quadratic damping, k_p and k_d the
    largest gains and X = ||chi(0)||_2 (the paper's k_n is k_p; Lambda = I, as (26) assumes):
    ``m v_r1 + (c + d) v_r + sqrt2 (k_p + k_d) X < tau_max`` with
    ``c = 2 sqrt2 m eta_d1 + 4 sqrt2 m X``, ``d = d1 + d2 (sqrt2 eta_d1 + 2 sqrt2 X)``,
    ``v_r1 = sqrt2 eta_d2 + 2 eta_d1^2 + (2 sqrt2 + 6 eta_d1) X + 4 X^2`` and
    ``v_r = sqrt2 (eta_d1 + X)``.
    """
    b = law.terms(t0, x0)
    X = float(np.linalg.norm(np.concatenate([b.eta_err, b.s])))
    P = law.parameters
    m = max(P.M_udot, P.M_vdot, P.M_rdot)
    d1, d2 = max(P.X_u, P.Y_v, P.N_r), max(P.D_u, P.D_v, P.D_r)
    k_p, k_d = float(np.max(np.diag(law.K_p))), float(np.max(np.diag(law.K_d)))
    e1, e2 = eta_bounds
    r2 = np.sqrt(2.0)
    c = 2 * r2 * m * e1 + 4 * r2 * m * X
    d = d1 + d2 * (r2 * e1 + 2 * r2 * X)
    v_r1 = r2 * e2 + 2 * e1**2 + (2 * r2 + 6 * e1) * X + 4 * X**2
    v_r = r2 * (e1 + X)
    lhs = m * v_r1 + (c + d) * v_r + r2 * (k_p + k_d) * X
    return Theorem3Condition(X, float(lhs), float(tau_max))
