"""An independent statement of the distributed NMPC subproblems, solved with scipy.

This module restates, from the paper (Shen & Shi, Automatica 2020) and docs/model.md's
parameters alone, the subproblems that DMPC (Algorithm 1, eqs. 13-15) and mDMPC (Algorithm 2,
eqs. 18-20) solve at one sampling instant, and solves them with scipy: a projected
Gauss-Newton start (``scipy.optimize.lsq_linear`` steps) finished by SLSQP with the exact
gradient (:func:`solve`). It shares no code with the library: the only imports from the
project are the BlueROV2's numeric constants (its parameters, its thruster matrix B and
its thrust limit), which are data; the Falcon's numbers are docs/model.md's, typed in here.

Units: positions m, heading rad, velocities m/s and rad/s, forces N and N m, time s.

Everything is discrete, as the project poses it: explicit Euler with delta = 0.1 s,

    x(k+1) = x(k) + delta f(x(k), tau(k)),

f being the kinematics (2) and the dynamics (4). A subproblem of subsystem j over N stages
minimises (discrete (13a)-(15a), (18a)-(20a))

    J = sum_{k=0}^{N-1} (e_k^T Q_j e_k + r (F_k - F_ref,k)^2) + e_N^T P_j e_N,

e_k = xi_k - xi_ref,k on the subsystem's own four states xi (surge (x, y, psi, u), sway
(x, y, psi, v), yaw (x, y, psi, r)), F_ref = 0 for DMPC and the reference thrust (17) for
mDMPC, subject to the box |F_k| <= tau_max (13c)-(15c) and, for mDMPC, a contraction
condition on F_0 ((18d)-(20d), or the project's sampled-data form).
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import scipy
from scipy.optimize import lsq_linear, minimize

#: Sampling period delta (s), docs/model.md "Settings of Section 5".
DELTA = 0.1
#: Diagonal of the stage weight Q (six entries; the paper prints five), docs/model.md.
Q_DIAG = np.array([1e5, 1e5, 1e3, 1e2, 1e2, 1e2])
#: Diagonal of the terminal weight P, docs/model.md.
P_DIAG = np.array([1e3, 1e3, 1e2, 10.0, 10.0, 10.0])
#: Input weight r on F (DMPC) or F - F_d (mDMPC), docs/model.md.
R_WEIGHT = 1e-4
#: Subsystems in Algorithm 2's order.
NAMES = ("surge", "sway", "yaw")
#: Each subsystem's own states, indices into x = [x, y, psi, u, v, r] (docs/model.md, (13)-(15)).
OWN_STATES = ((0, 1, 2, 3), (0, 1, 2, 4), (0, 1, 2, 5))


# --------------------------------------------------------------------------- vehicle


@dataclass(frozen=True)
class Craft:
    """Model coefficients of eqs. (3)-(4) and the box of (12).

    Attributes
    ----------
    name : str
        A label.
    M : tuple of float
        Inertias with added mass (M_udot, M_vdot, M_rdot), kg, kg, kg m^2.
    lin : tuple of float
        Linear damping (X_u, Y_v, N_r), kg/s, kg/s, kg m^2/s.
    quad : tuple of float
        Quadratic damping (D_u, D_v, D_r), kg/m, kg/m, kg m^2.
    tau_max : float
        Box on each generalized force in the distributed problems, N (N m for F_r).
    """

    name: str
    M: tuple[float, float, float]
    lin: tuple[float, float, float]
    quad: tuple[float, float, float]
    tau_max: float


def falcon() -> Craft:
    """The Falcon AUV with the numbers of docs/model.md (table of eqs. 1-5), tau_max = 318 N."""
    m, i_z = 116.0, 13.1
    return Craft("falcon", (m + 167.6, m + 477.2, i_z + 15.9), (26.9, 35.8, 3.5),
                 (241.3, 503.8, 76.9), 318.0)


def tau_max_of(B: np.ndarray, thrust_limit: float) -> float:
    """Largest box on tau that always allocates feasibly, eq. (12): u_max / ||B+||_inf.

    ``B+`` is the Moore-Penrose pseudoinverse (11); the infinity norm is the largest
    absolute row sum.
    """
    pinv = np.linalg.pinv(np.asarray(B, dtype=float))
    return float(thrust_limit / np.max(np.sum(np.abs(pinv), axis=1)))


def bluerov2() -> Craft:
    """The BlueROV2 Heavy: the numbers of models/bluerov2.py, tau_max from (12)."""
    from models.bluerov2 import B_BLUEROV2, BLUEROV2, THRUST_LIMIT_BLUEROV2

    p = BLUEROV2
    return Craft("bluerov2", (p.m - p.X_udot, p.m - p.Y_vdot, p.I_z - p.N_rdot),
                 (p.X_u, p.Y_v, p.N_r), (p.D_u, p.D_v, p.D_r),
                 tau_max_of(B_BLUEROV2, THRUST_LIMIT_BLUEROV2))


def _rates(c: Craft, psi, u, v, r, F_u, F_v, F_r) -> tuple:
    """The six rates of (2) and (4); works on floats and, elementwise, on arrays."""
    mu, mv, mr = c.M
    xu, yv, nr = c.lin
    du, dv, dr = c.quad
    cs, sn = np.cos(psi), np.sin(psi)
    return (
        u * cs - v * sn,
        u * sn + v * cs,
        r,
        (mv * v * r - xu * u - du * u * abs(u) + F_u) / mu,
        (-mu * u * r - yv * v - dv * v * abs(v) + F_v) / mv,
        ((mu - mv) * u * v - nr * r - dr * r * abs(r) + F_r) / mr,
    )


def f(c: Craft, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Right-hand side of the model, kinematics (2) and dynamics (4).

    Parameters
    ----------
    c : Craft
    x : ndarray, shape (..., 6)
        [x, y, psi, u, v, r].
    tau : ndarray, shape (..., 3)
        [F_u, F_v, F_r] (N, N, N m).

    Returns
    -------
    ndarray, shape (..., 6)
        dx/dt: xdot = u cos psi - v sin psi, ydot = u sin psi + v cos psi, psidot = r,
        M_udot udot = M_vdot v r - X_u u - D_u u|u| + F_u,
        M_vdot vdot = -M_udot u r - Y_v v - D_v v|v| + F_v,
        M_rdot rdot = (M_udot - M_vdot) u v - N_r r - D_r r|r| + F_r.
    """
    x, tau = np.asarray(x, dtype=float), np.asarray(tau, dtype=float)
    rates = _rates(c, x[..., 2], x[..., 3], x[..., 4], x[..., 5],
                   tau[..., 0], tau[..., 1], tau[..., 2])
    return np.stack(np.broadcast_arrays(*rates), axis=-1)


def jac_x(c: Craft, x: np.ndarray) -> np.ndarray:
    """Jacobian df/dx of :func:`f`, shape (..., 6, 6); df/dtau is [0; M^-1] (f is affine in tau)."""
    x = np.asarray(x, dtype=float)
    psi, u, v, r = x[..., 2], x[..., 3], x[..., 4], x[..., 5]
    mu, mv, mr = c.M
    xu, yv, nr = c.lin
    du, dv, dr = c.quad
    cs, sn = np.cos(psi), np.sin(psi)
    J = np.zeros(x.shape[:-1] + (6, 6))
    J[..., 0, 2], J[..., 0, 3], J[..., 0, 4] = -u * sn - v * cs, cs, -sn
    J[..., 1, 2], J[..., 1, 3], J[..., 1, 4] = u * cs - v * sn, sn, cs
    J[..., 2, 5] = 1.0
    J[..., 3, 3] = (-xu - 2 * du * np.abs(u)) / mu
    J[..., 3, 4], J[..., 3, 5] = mv * r / mu, mv * v / mu
    J[..., 4, 3], J[..., 4, 5] = -mu * r / mv, -mu * u / mv
    J[..., 4, 4] = (-yv - 2 * dv * np.abs(v)) / mv
    J[..., 5, 3], J[..., 5, 4] = (mu - mv) * v / mr, (mu - mv) * u / mr
    J[..., 5, 5] = (-nr - 2 * dr * np.abs(r)) / mr
    return J


def euler_step(c: Craft, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """One explicit Euler step x + delta f(x, tau) (docs/model.md "State, input, dynamics")."""
    return np.asarray(x, dtype=float) + DELTA * f(c, x, tau)


def rollout(c: Craft, x0: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Assumed state trajectory of Algorithm 1 step 3: the full model under ``tau`` (N, 3).

    Returns
    -------
    ndarray, shape (N + 1, 6)
        X[0] = x0, X[k+1] = X[k] + delta f(X[k], tau[k]).
    """
    tau = np.asarray(tau, dtype=float)
    X = np.empty((len(tau) + 1, 6))
    X[0] = x0
    for k in range(len(tau)):
        X[k + 1] = euler_step(c, X[k], tau[k])
    return X


# ------------------------------------------------------------------------- references


@dataclass(frozen=True)
class Path:
    """A planar path p(t) = (x_d(t), y_d(t)) with analytic derivatives to third order.

    ``x(t)`` and ``y(t)`` return arrays of shape (4, n): value, first, second and third
    time derivative (m, m/s, m/s^2, m/s^3).
    """

    name: str
    x: Callable[[np.ndarray], np.ndarray]
    y: Callable[[np.ndarray], np.ndarray]


def _line(speed: float) -> Callable[[np.ndarray], np.ndarray]:
    def d(t: np.ndarray) -> np.ndarray:
        z = np.zeros_like(t)
        return np.array([speed * t, speed + z, z, z])
    return d


def _sine(amplitude: float, w: float) -> Callable[[np.ndarray], np.ndarray]:
    """Derivatives of amplitude * sin(w t)."""
    def d(t: np.ndarray) -> np.ndarray:
        s, c = np.sin(w * t), np.cos(w * t)
        return amplitude * np.array([s, w * c, -w**2 * s, -w**3 * c])
    return d


#: Case I: x_d = 0.5 t, y_d = sin(0.5 t) (Section 5, docs/model.md "References (6) and (17)").
CASE_I = Path("sine", _line(0.5), _sine(1.0, 0.5))
#: Case II: x_d = sin(-0.5 t) = -sin(0.5 t), y_d = sin(0.25 t).
CASE_II = Path("eight", _sine(-1.0, 0.5), _sine(1.0, 0.25))
#: The BlueROV2's pool sine: x_d = 0.2 t, y_d = 0.5 sin(0.4 t).
POOL_SINE = Path("pool-sine", _line(0.2), _sine(0.5, 0.4))


@dataclass(frozen=True)
class RefPoint:
    """The reference at one instant, as the backstepping law (23) reads it.

    eta_d = [x_d, y_d, psi_d], eta_d_dot = [xdot_d, ydot_d, r_d] and
    eta_d_ddot = [xddot_d, yddot_d, rdot_d] (docs/model.md "Backstepping law (23)").
    """

    eta_d: np.ndarray
    eta_d_dot: np.ndarray
    eta_d_ddot: np.ndarray


@dataclass(frozen=True)
class Reference:
    """Augmented reference (6) and reference thrust (17) at a sequence of times.

    Attributes
    ----------
    times : ndarray, shape (n,)
    x_ref : ndarray, shape (n, 6)
        [x_d, y_d, psi_d, u_d, v_d = 0, r_d].
    tau_d : ndarray, shape (n, 3)
        [F_ud, F_vd, F_rd] of (17).
    eta_d_dot, eta_d_ddot : ndarray, shape (n, 3)
    """

    times: np.ndarray
    x_ref: np.ndarray
    tau_d: np.ndarray
    eta_d_dot: np.ndarray
    eta_d_ddot: np.ndarray

    def at(self, k: int) -> RefPoint:
        """The reference at ``times[k]``."""
        return RefPoint(self.x_ref[k, :3], self.eta_d_dot[k], self.eta_d_ddot[k])


def reference(c: Craft, path: Path, times: np.ndarray, psi_measured: float) -> Reference:
    """Reference of eqs. (6) and (17) at ``times``.

    psi_d = atan2(ydot_d, xdot_d) is unwrapped continuously along ``times`` and put on the
    branch (a multiple of 2 pi) nearest ``psi_measured`` at ``times[0]``. With
    w = xdot_d^2 + ydot_d^2:

        u_d = sqrt(w),  udot_d = (xdot_d xddot_d + ydot_d yddot_d) / u_d,  v_d = 0,
        r_d = (xdot_d yddot_d - ydot_d xddot_d) / w,
        rdot_d = (xdot_d ydddot_d - ydot_d xdddot_d) / w
                 - 2 (xdot_d yddot_d - ydot_d xddot_d)(xdot_d xddot_d + ydot_d yddot_d) / w^2,
        F_ud = M_udot udot_d + X_u u_d + D_u u_d |u_d|,  F_vd = M_udot u_d r_d,
        F_rd = M_rdot rdot_d + N_r r_d + D_r r_d |r_d|.
    """
    times = np.atleast_1d(np.asarray(times, dtype=float))
    X, Y = path.x(times), path.y(times)
    x1, x2, x3 = X[1], X[2], X[3]
    y1, y2, y3 = Y[1], Y[2], Y[3]
    w = x1**2 + y1**2
    psi = np.unwrap(np.arctan2(y1, x1))
    psi = psi + 2 * np.pi * np.round((psi_measured - psi[0]) / (2 * np.pi))
    u_d = np.sqrt(w)
    udot_d = (x1 * x2 + y1 * y2) / u_d
    cross = x1 * y2 - y1 * x2
    r_d = cross / w
    rdot_d = (x1 * y3 - y1 * x3) / w - 2 * cross * (x1 * x2 + y1 * y2) / w**2
    mu, _, mr = c.M
    xu, _, nr = c.lin
    du, _, dr = c.quad
    tau_d = np.column_stack([
        mu * udot_d + xu * u_d + du * u_d * np.abs(u_d),
        mu * u_d * r_d,
        mr * rdot_d + nr * r_d + dr * r_d * np.abs(r_d),
    ])
    x_ref = np.column_stack([X[0], Y[0], psi, u_d, np.zeros_like(u_d), r_d])
    return Reference(times, x_ref, tau_d, np.column_stack([x1, y1, r_d]),
                     np.column_stack([x2, y2, rdot_d]))


# ---------------------------------------------------- backstepping law and Lyapunov function

#: dR/dt = r R S (docs/model.md).
_S = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])


def rotation(psi: float) -> np.ndarray:
    """R(psi) of (2): the rotation about z from body to earth frame."""
    cs, sn = np.cos(psi), np.sin(psi)
    return np.array([[cs, -sn, 0.0], [sn, cs, 0.0], [0.0, 0.0, 1.0]])


def coriolis(c: Craft, nu: np.ndarray) -> np.ndarray:
    """C(v) of (3) at body velocities nu = [u, v, r]."""
    mu, mv, _ = c.M
    u, v, _ = nu
    return np.array([[0.0, 0.0, -mv * v], [0.0, 0.0, mu * u], [mv * v, -mu * u, 0.0]])


def damping(c: Craft, nu: np.ndarray) -> np.ndarray:
    """D(v) = diag(X_u + D_u|u|, Y_v + D_v|v|, N_r + D_r|r|) of (3)."""
    return np.diag(np.asarray(c.lin) + np.asarray(c.quad) * np.abs(nu))


def _backstepping_terms(x: np.ndarray, ref: RefPoint) -> tuple:
    """eta~, R, s, v_r, v_r_dot of (23) with Lambda = I (docs/model.md)."""
    x = np.asarray(x, dtype=float)
    eta, nu = x[:3], x[3:]
    R = rotation(eta[2])
    eta_t = eta - ref.eta_d
    eta_dot = R @ nu
    eta_r_dot = ref.eta_d_dot - eta_t
    v_r = R.T @ eta_r_dot
    s = eta_dot - eta_r_dot
    v_r_dot = -nu[2] * R.T @ _S @ eta_r_dot + R.T @ (ref.eta_d_ddot - (eta_dot - ref.eta_d_dot))
    return eta_t, R, s, v_r, v_r_dot


def law(c: Craft, x: np.ndarray, ref: RefPoint) -> np.ndarray:
    """Backstepping law (23), K_p = K_d = Lambda = I: the auxiliary controller h(x) (N, N, N m).

    h = M v_r_dot + C(v) v_r + D(v) v_r - R^T K_p eta~ - R^T K_d s.
    """
    eta_t, R, s, v_r, v_r_dot = _backstepping_terms(x, ref)
    nu = np.asarray(x, dtype=float)[3:]
    M = np.diag(c.M)
    return M @ v_r_dot + coriolis(c, nu) @ v_r + damping(c, nu) @ v_r - R.T @ eta_t - R.T @ s


def lyapunov(c: Craft, x: np.ndarray, ref: RefPoint) -> float:
    """V(x) of (24): 1/2 s^T R M R^T s + 1/2 eta~^T K_p eta~, K_p = I (J)."""
    eta_t, R, s, _, _ = _backstepping_terms(x, ref)
    return float(0.5 * s @ R @ np.diag(c.M) @ R.T @ s + 0.5 * eta_t @ eta_t)


def lyapunov_rate(c: Craft, x: np.ndarray, tau: np.ndarray, ref: RefPoint) -> float:
    """Vdot(x, tau) of (25) as docs/model.md writes it, K_p = K_d = Lambda = I (W).

    Vdot = s^T R (tau - M v_r_dot - C v_r - D v_r + R^T K_p eta~) - s^T R D R^T s
           - eta~^T K_p Lambda eta~.
    """
    eta_t, R, s, v_r, v_r_dot = _backstepping_terms(x, ref)
    nu = np.asarray(x, dtype=float)[3:]
    D = damping(c, nu)
    inner = (np.asarray(tau, dtype=float) - np.diag(c.M) @ v_r_dot - coriolis(c, nu) @ v_r
             - D @ v_r + R.T @ eta_t)
    return float(s @ R @ inner - s @ R @ D @ R.T @ s - eta_t @ eta_t)


# ----------------------------------------------------------------- contraction conditions


def paper_condition(c: Craft, j: int, x: np.ndarray, ref0: RefPoint,
                    earlier: np.ndarray) -> Callable[[float], float]:
    """(18d)-(20d): phi(F_j(0)) = Vdot(x, tau_cand) - Vdot(x, h(x)) <= 0.

    tau_cand holds the earlier subsystems' first inputs ``earlier[:j]`` (F_u*(0), F_v*(0)),
    the subsystem's own F_j(0), and h for the later ones (docs/model.md; surge [F_u(0), h_v, h_r],
    sway [F_u*(0), F_v(0), h_r], yaw [F_u*(0), F_v*(0), F_r(0)]).
    """
    h = law(c, x, ref0)
    base = lyapunov_rate(c, x, h, ref0)

    def phi(F0: float) -> float:
        cand = h.copy()
        cand[:j] = earlier[:j]
        cand[j] = F0
        return lyapunov_rate(c, x, cand, ref0) - base
    return phi


def sampled_condition(c: Craft, j: int, x: np.ndarray, ref0: RefPoint,
                      ref1: RefPoint) -> Callable[[float], float]:
    """Sampled-data form of the contraction (docs/distributed.md): psi(F_j(0)) <= 0.

    psi(F) = V(t + delta, x_1(h + (F - h_j) e_j)) - V(t + delta, x_1(h)),
    x_1(tau) = x + delta f(x, tau) and V evaluated against the reference at t + delta.
    h = h(x) is the law (23) at the measured state and time t.
    """
    h = law(c, x, ref0)
    base = lyapunov(c, euler_step(c, x, h), ref1)

    def cond(F0: float) -> float:
        tau = h.copy()
        tau[j] = F0
        return lyapunov(c, euler_step(c, x, tau), ref1) - base
    return cond


@dataclass(frozen=True)
class FirstInputSet:
    """Where the contraction lets F_j(0) lie inside the box, and the fitted condition.

    The condition phi(F) is exactly a quadratic in d = F - h_j (affine for the paper's
    form, docs/model.md; quadratic for the sampled form, docs/distributed.md): phi = a + b d +
    q/2 d^2. ``lo``, ``hi`` are the feasible interval of F_j(0) within |F| <= tau_max,
    or both the least violating bound when the interval misses the box (``relaxed``).
    """

    lo: float
    hi: float
    relaxed: bool
    a: float
    b: float
    q: float
    h_j: float


def first_input_set(phi: Callable[[float], float], h_j: float, tau_max: float,
                    quadratic: bool) -> FirstInputSet:
    """Solve phi(F) <= 0 for F in [-tau_max, tau_max], with the relaxation of MDMPC.

    phi is sampled at h_j and h_j +- tau_max; its coefficients are exact up to rounding
    because phi is a polynomial of degree at most two. When no F in the box meets the
    condition, the bound with the smaller phi (the one violating it least) is returned
    as a pinned interval.
    """
    D = tau_max
    p0, pp, pm = phi(h_j), phi(h_j + D), phi(h_j - D)
    a = p0
    b = (pp - pm) / (2 * D)
    q = (pp + pm - 2 * p0) / D**2 if quadratic else 0.0
    lo, hi = -np.inf, np.inf
    if q > 0.0:
        disc = b * b - 2.0 * q * a
        if disc >= 0.0:
            root = np.sqrt(disc)
            d1, d2 = (-b - root) / q, (-b + root) / q
            lo, hi = h_j + d1, h_j + d2
        else:
            lo, hi = np.inf, -np.inf
    elif b > 0.0:
        hi = h_j - a / b
    elif b < 0.0:
        lo = h_j - a / b
    elif a > 0.0:
        lo, hi = np.inf, -np.inf
    lo, hi = max(lo, -tau_max), min(hi, tau_max)
    relaxed = lo > hi
    if relaxed:
        bound = tau_max if phi(tau_max) < phi(-tau_max) else -tau_max
        lo = hi = bound
    return FirstInputSet(float(lo), float(hi), relaxed, a, b, q, h_j)


# -------------------------------------------------------------------------- subproblem


@dataclass
class Subproblem:
    """One subproblem of (13)-(15) or (18)-(20) in discrete form.

    Subsystem j's own states xi = x[OWN_STATES[j]] evolve by the full model (13b)-(15b):
    at stage k the other two velocities are X_hat[k]'s, the other two forces tau_hat[k]'s,
    and its own force is the decision F_k; tau_hat[:, j] is ignored (docs/model.md).

    Attributes
    ----------
    craft : Craft
    j : int
        0 surge, 1 sway, 2 yaw.
    x0 : ndarray, shape (6,)
        Measured state.
    x_ref : ndarray, shape (N + 1, 6)
    X_hat : ndarray, shape (N + 1, 6)
        Assumed state trajectory (Algorithm 1 step 3).
    tau_hat : ndarray, shape (N, 3)
        Assumed forces (16).
    F_ref : ndarray, shape (N,)
        0 for DMPC, F_d of (17) for mDMPC.
    first : tuple of float
        Bounds on F_0: the box, or its intersection with the contraction set.
    """

    craft: Craft
    j: int
    x0: np.ndarray
    x_ref: np.ndarray
    X_hat: np.ndarray
    tau_hat: np.ndarray
    F_ref: np.ndarray
    first: tuple[float, float] | None = None

    @property
    def N(self) -> int:
        """Horizon length."""
        return len(self.tau_hat)

    @property
    def idx(self) -> list[int]:
        """Own state indices."""
        return list(OWN_STATES[self.j])

    def predict(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Own-state prediction (13b)-(15b) under the force sequence F (N,).

        Returns
        -------
        xi : ndarray, shape (N + 1, 4)
            The subsystem's own states, xi[0] = x0's.
        Z : ndarray, shape (N, 6)
            The full state at each stage as the model sees it: own states from xi, the
            other two velocities from X_hat.
        """
        idx, j, c = self.idx, self.j, self.craft
        Z = np.array(self.X_hat[:-1], dtype=float)
        tau = np.array(self.tau_hat, dtype=float)
        tau[:, j] = F
        now = np.asarray(self.x0, dtype=float)[idx].tolist()
        rows, traj = Z.tolist(), [now]
        for z, t in zip(rows, tau.tolist(), strict=True):
            for i, n in enumerate(idx):
                z[n] = now[i]
            rates = _rates(c, *z[2:], *t)
            now = [now[i] + DELTA * rates[n] for i, n in enumerate(idx)]
            traj.append(now)
        return np.array(traj), np.array(rows)

    def cost(self, F: np.ndarray) -> float:
        """J of (13a)-(15a) / (18a)-(20a), stage-0 constant term included."""
        return self.cost_and_grad(F, grad=False)[0]

    def cost_and_grad(self, F: np.ndarray, grad: bool = True):
        """J and its gradient dJ/dF (N,) by the adjoint of the Euler recursion."""
        F = np.asarray(F, dtype=float).ravel()
        xi, Z = self.predict(F)
        e = xi - self.x_ref[:, self.idx]
        q, p = Q_DIAG[self.idx], P_DIAG[self.idx]
        dF = F - self.F_ref
        J = float(np.sum(e[:-1] ** 2 * q) + R_WEIGHT * dF @ dF + e[-1] ** 2 @ p)
        if not grad:
            return J, None
        idx = self.idx
        # dxi_{k+1}/dxi_k, transposed, as nested lists for a fast scalar loop
        AT = (np.eye(4) + DELTA * jac_x(self.craft, Z)[:, idx][:, :, idx]).transpose(0, 2, 1)
        AT, wq, lam = AT.tolist(), (2 * e[:-1] * q).tolist(), (2 * e[-1] * p).tolist()
        g = (2 * R_WEIGHT * dF).tolist()
        b = DELTA / self.craft.M[self.j]  # dxi_{k+1}/dF_k = b e_4
        for k in range(self.N - 1, -1, -1):
            g[k] += b * lam[3]
            lam = [w + a0 * lam[0] + a1 * lam[1] + a2 * lam[2] + a3 * lam[3]
                   for w, (a0, a1, a2, a3) in zip(wq[k], AT[k], strict=True)]
        return J, np.array(g)

    def residuals(self, F: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Residuals r with J = r . r, and their Jacobian dr/dF (forward sensitivities).

        r = [sqrt(Q_j) e_0, ..., sqrt(Q_j) e_{N-1}, sqrt(P_j) e_N, sqrt(r) (F - F_ref)];
        the rows of e_0 are constant.
        """
        F = np.asarray(F, dtype=float).ravel()
        idx, N = self.idx, self.N
        xi, Z = self.predict(F)
        A = np.eye(4) + DELTA * jac_x(self.craft, Z)[:, idx][:, :, idx]
        S = np.zeros((N + 1, 4, N))  # dxi_k/dF
        for k in range(N):
            S[k + 1] = A[k] @ S[k]
            S[k + 1, 3, k] += DELTA / self.craft.M[self.j]
        e = xi - self.x_ref[:, idx]
        wq, wp, wr = np.sqrt(Q_DIAG[idx]), np.sqrt(P_DIAG[idx]), np.sqrt(R_WEIGHT)
        r = np.concatenate([(e[:-1] * wq).ravel(), e[-1] * wp, wr * (F - self.F_ref)])
        Jr = np.concatenate([(S[:-1] * wq[None, :, None]).reshape(-1, N), S[-1] * wp[:, None],
                             wr * np.eye(N)])
        return r, Jr

    def bounds(self) -> list[tuple[float, float]]:
        """Box (13c)-(15c), with F_0's bounds replaced by ``first`` when set."""
        T = self.craft.tau_max
        b = [(-T, T)] * self.N
        if self.first is not None:
            b[0] = self.first
        return b


@dataclass(frozen=True)
class Solution:
    """The oracle's solve of a :class:`Subproblem`."""

    F: np.ndarray
    cost: float
    success: bool
    message: str
    nit: int


@contextlib.contextmanager
def single_threaded_blas():
    """Run scipy's bundled OpenBLAS on one thread inside the block (best effort).

    SLSQP's tiny dense algebra is 50x slower with OpenBLAS's threads on a shared
    two-core machine. The previous thread count is restored on exit.
    """
    libs = []
    for path in glob.glob(os.path.join(os.path.dirname(scipy.__file__), os.pardir,
                                       "scipy.libs", "*openblas*.so*")):
        try:
            lib = ctypes.CDLL(path)
            libs.append((lib, lib.scipy_openblas_get_num_threads()))
            lib.scipy_openblas_set_num_threads(1)
        except (OSError, AttributeError):
            pass
    try:
        yield
    finally:
        for lib, n in libs:
            lib.scipy_openblas_set_num_threads(n)


def gauss_newton(prob: Subproblem, F: np.ndarray, iters: int = 40,
                 rtol: float = 1e-9) -> np.ndarray:
    """Projected Gauss-Newton on ``prob`` from a point F inside its bounds.

    Each step solves the linearised least squares within the bounds with scipy's
    ``lsq_linear`` (BVLS) and backtracks on the true cost. It stops when a step lowers
    the cost by less than ``rtol`` of it. Fixed variables (lo == hi) stay put.
    """
    bnds = np.array(prob.bounds())
    free = bnds[:, 0] < bnds[:, 1]
    F = np.clip(np.asarray(F, dtype=float), bnds[:, 0], bnds[:, 1])
    if not free.any():
        return F
    J0 = prob.cost(F)
    for _ in range(iters):
        r, Jr = prob.residuals(F)
        d = np.zeros_like(F)
        d[free] = lsq_linear(Jr[:, free], -r, bounds=(bnds[free, 0] - F[free],
                             bnds[free, 1] - F[free]), method="bvls", tol=1e-12).x
        step, J1, F1 = 1.0, np.inf, F
        while step > 1e-6:
            F1 = np.clip(F + step * d, bnds[:, 0], bnds[:, 1])
            J1 = prob.cost(F1)
            if J1 <= J0:
                break
            step *= 0.5
        if not J1 < J0:
            break
        F, J0, gain = F1, J1, J0 - J1
        if gain < rtol * J0:
            break
    return F


def slsqp(prob: Subproblem, start: np.ndarray, restarts: int = 0) -> Solution:
    """Minimise ``prob`` with scipy's SLSQP from ``start`` (clipped into the bounds).

    The variables are scaled by tau_max and the cost by its value at the start; a fixed
    first input (lo == hi) is removed from the variables. SLSQP may be restarted from
    its result, which resets its quasi-Newton matrix.
    """
    T = prob.craft.tau_max
    bnds = np.array(prob.bounds())
    F = np.clip(np.asarray(start, dtype=float).ravel(), bnds[:, 0], bnds[:, 1])
    free = bnds[:, 0] < bnds[:, 1]
    if not free.any():
        return Solution(F, prob.cost(F), True, "all inputs fixed", 0)
    scale = max(prob.cost(F), 1e-12)

    def fun(z):
        Fz = F.copy()
        Fz[free] = z * T
        J, g = prob.cost_and_grad(Fz)
        return J / scale, g[free] * T / scale

    res = None
    z = F[free] / T
    with single_threaded_blas():
        for _ in range(1 + restarts):
            res = minimize(fun, z, jac=True, method="SLSQP", bounds=bnds[free] / T,
                           options={"ftol": 1e-15, "maxiter": 1000})
            z = np.clip(res.x, bnds[free, 0] / T, bnds[free, 1] / T)
    F = F.copy()
    F[free] = z * T
    return Solution(F, prob.cost(F), bool(res.success), str(res.message), int(res.nit))


def solve(prob: Subproblem, guess: np.ndarray, direct: bool = False) -> Solution:
    """The oracle's solution of ``prob`` from ``guess``: SLSQP after a Gauss-Newton start.

    Projected Gauss-Newton (:func:`gauss_newton`) brings the guess near a minimiser in a
    few steps, and SLSQP (:func:`slsqp`), with the exact gradient, finishes from there;
    the better of the two points is kept. SLSQP alone from the guess needs ~100
    quasi-Newton iterations at N = 20, and once in 120 trials stopped at a worse local
    minimum. ``direct=True`` also runs SLSQP from the guess itself and keeps the best.
    """
    bnds = np.array(prob.bounds())
    F0 = np.clip(np.asarray(guess, dtype=float).ravel(), bnds[:, 0], bnds[:, 1])
    with single_threaded_blas():
        Fg = gauss_newton(prob, F0)
    candidates = [Solution(Fg, prob.cost(Fg), True, "gauss-newton", 0), slsqp(prob, Fg)]
    if direct:
        candidates.append(slsqp(prob, F0))
    return min(candidates, key=lambda s: s.cost)


# ------------------------------------------------------------------- Algorithms 1 and 2


def dmpc_subproblem(c: Craft, j: int, x: np.ndarray, x_ref: np.ndarray,
                    tau_hat: np.ndarray) -> Subproblem:
    """Subproblem j of Algorithm 1 (13)-(15): F_ref = 0, box only."""
    tau_hat = np.asarray(tau_hat, dtype=float)
    return Subproblem(c, j, np.asarray(x, dtype=float), np.asarray(x_ref, dtype=float),
                      rollout(c, x, tau_hat), tau_hat, np.zeros(len(tau_hat)))


@dataclass(frozen=True)
class MStage:
    """One subsystem's part of an Algorithm 2 step."""

    problem: Subproblem
    first: FirstInputSet
    condition: Callable[[float], float]
    solution: Solution
    guess: np.ndarray


def mdmpc_step(c: Craft, path: Path, t: float, x: np.ndarray, tau_hat: np.ndarray,
               form: str, upstream: np.ndarray | None = None) -> list[MStage]:
    """One step of Algorithm 2 at time t (a multiple of delta) and measured state x.

    Surge, sway and yaw are solved in sequence. Before subsystem j the assumed state
    trajectory is rebuilt from x under tau_hat whose columns < j are the earlier
    solutions. Subproblem j is (18)-(20): costs on F - F_d, the box, and the contraction
    condition ``form`` ("paper" or "sampled") on F_j(0), relaxed to the least violating
    bound if no F_j(0) in the box meets it. Its guess is tau_hat's column with the first
    input h_j clipped to the box.

    Parameters
    ----------
    upstream : ndarray, shape (N, 3), optional
        If given, the earlier subsystems' solutions passed on are ``upstream``'s columns
        instead of the oracle's own, so each subproblem can be checked given the same
        messages as the implementation under test received.
    """
    if form not in ("paper", "sampled"):
        raise ValueError(f"unknown contraction form {form!r}")
    x = np.asarray(x, dtype=float)
    tau_hat = np.asarray(tau_hat, dtype=float)
    N = len(tau_hat)
    ref = reference(c, path, t + np.arange(N + 1) * DELTA, x[2])
    h = law(c, x, ref.at(0))
    work = tau_hat.copy()
    stages = []
    for j in range(3):
        if form == "paper":
            cond = paper_condition(c, j, x, ref.at(0), work[0])
        else:
            cond = sampled_condition(c, j, x, ref.at(0), ref.at(1))
        fs = first_input_set(cond, h[j], c.tau_max, quadratic=form == "sampled")
        prob = Subproblem(c, j, x, ref.x_ref, rollout(c, x, work), work.copy(),
                          ref.tau_d[:N, j], (fs.lo, fs.hi))
        guess = tau_hat[:, j].copy()
        guess[0] = np.clip(h[j], -c.tau_max, c.tau_max)
        sol = solve(prob, guess)
        stages.append(MStage(prob, fs, cond, sol, guess))
        work[:, j] = sol.F if upstream is None else upstream[:, j]
    return stages
