"""Compiled Falcon dynamics (2), (4) and the analytic Jacobians of their discrete steps.

Coefficient vector ``theta = [M_udot, M_vdot, M_rdot, X_u, Y_v, N_r, D_u, D_v, D_r]``
(see :meth:`FalconParameters.as_array`), state ``x = [x, y, psi, u, v, r]`` and
generalized thrust ``tau = [F_u, F_v, F_r]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: Per-stage parameter layout of every Falcon dynamics: the assumed full state (6), then the
#: assumed generalized thrust (3); the entries a (sub)system owns are ignored.
N_STAGE_PARAMS = 9
EULER = 0
RK4 = 1


@njit(cache=True, nogil=True)
def continuous(x, tau, theta):
    """Right-hand side f(x, tau) of (2) and (4)."""
    Mu, Mv, Mr, Xu, Yv, Nr, Du, Dv, Dr = theta
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = np.cos(psi), np.sin(psi)
    out = np.empty(6)
    out[0] = u * c - v * s
    out[1] = u * s + v * c
    out[2] = r
    out[3] = (Mv * v * r - Xu * u - Du * u * abs(u) + tau[0]) / Mu
    out[4] = (-Mu * u * r - Yv * v - Dv * v * abs(v) + tau[1]) / Mv
    out[5] = ((Mu - Mv) * u * v - Nr * r - Dr * r * abs(r) + tau[2]) / Mr
    return out


@njit(cache=True, nogil=True)
def continuous_jacobian(x, theta):
    """Jacobians (df/dx, df/dtau) of (2), (4); d(u|u|)/du = 2|u|."""
    Mu, Mv, Mr, Xu, Yv, Nr, Du, Dv, Dr = theta
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = np.cos(psi), np.sin(psi)
    Jx = np.zeros((6, 6))
    Jx[0, 2] = -u * s - v * c
    Jx[0, 3] = c
    Jx[0, 4] = -s
    Jx[1, 2] = u * c - v * s
    Jx[1, 3] = s
    Jx[1, 4] = c
    Jx[2, 5] = 1.0
    Jx[3, 3] = (-Xu - 2.0 * Du * abs(u)) / Mu
    Jx[3, 4] = Mv * r / Mu
    Jx[3, 5] = Mv * v / Mu
    Jx[4, 3] = -Mu * r / Mv
    Jx[4, 4] = (-Yv - 2.0 * Dv * abs(v)) / Mv
    Jx[4, 5] = -Mu * u / Mv
    Jx[5, 3] = (Mu - Mv) * v / Mr
    Jx[5, 4] = (Mu - Mv) * u / Mr
    Jx[5, 5] = (-Nr - 2.0 * Dr * abs(r)) / Mr
    Jt = np.zeros((6, 3))
    Jt[3, 0] = 1.0 / Mu
    Jt[4, 1] = 1.0 / Mv
    Jt[5, 2] = 1.0 / Mr
    return Jx, Jt


@njit(cache=True, nogil=True)
def step(x, tau, theta, dt, method):
    """One discrete step: explicit Euler (the paper's) or classical RK4."""
    if method == EULER:
        return x + dt * continuous(x, tau, theta)
    k1 = continuous(x, tau, theta)
    k2 = continuous(x + 0.5 * dt * k1, tau, theta)
    k3 = continuous(x + 0.5 * dt * k2, tau, theta)
    k4 = continuous(x + dt * k3, tau, theta)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


@njit(cache=True, nogil=True)
def step_jacobian(x, tau, theta, dt, method):
    """Discrete step and its analytic Jacobians (x_next, dx_next/dx, dx_next/dtau)."""
    eye = np.eye(6)
    if method == EULER:
        Jx, Jt = continuous_jacobian(x, theta)
        return x + dt * continuous(x, tau, theta), eye + dt * Jx, dt * Jt
    k1 = continuous(x, tau, theta)
    J1x, J1t = continuous_jacobian(x, theta)
    x2 = x + 0.5 * dt * k1
    k2 = continuous(x2, tau, theta)
    J2x, J2t = continuous_jacobian(x2, theta)
    K2x = J2x @ (eye + 0.5 * dt * J1x)
    K2t = J2x @ (0.5 * dt * J1t) + J2t
    x3 = x + 0.5 * dt * k2
    k3 = continuous(x3, tau, theta)
    J3x, J3t = continuous_jacobian(x3, theta)
    K3x = J3x @ (eye + 0.5 * dt * K2x)
    K3t = J3x @ (0.5 * dt * K2t) + J3t
    x4 = x + dt * k3
    k4 = continuous(x4, tau, theta)
    J4x, J4t = continuous_jacobian(x4, theta)
    K4x = J4x @ (eye + dt * K3x)
    K4t = J4x @ (dt * K3t) + J4t
    x_next = x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    A = eye + dt / 6.0 * (J1x + 2.0 * K2x + 2.0 * K3x + K4x)
    B = dt / 6.0 * (J1t + 2.0 * K2t + 2.0 * K3t + K4t)
    return x_next, A, B


@njit(cache=True, nogil=True)
def _euler_jacobian_into(x, tau, theta, dt, xn, A, Bt):
    """The Euler step and its Jacobians written into ``xn``, ``A`` and ``Bt`` (no allocation).

    The same numbers as :func:`step_jacobian` for EULER, which allocates nine arrays a stage.
    """
    Mu, Mv, Mr, Xu, Yv, Nr, Du, Dv, Dr = theta
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = np.cos(psi), np.sin(psi)
    xn[0] = x[0] + dt * (u * c - v * s)
    xn[1] = x[1] + dt * (u * s + v * c)
    xn[2] = x[2] + dt * r
    xn[3] = x[3] + dt * ((Mv * v * r - Xu * u - Du * u * abs(u) + tau[0]) / Mu)
    xn[4] = x[4] + dt * ((-Mu * u * r - Yv * v - Dv * v * abs(v) + tau[1]) / Mv)
    xn[5] = x[5] + dt * (((Mu - Mv) * u * v - Nr * r - Dr * r * abs(r) + tau[2]) / Mr)
    A[:] = 0.0
    for i in range(6):
        A[i, i] = 1.0
    A[0, 2] = dt * (-u * s - v * c)
    A[0, 3] = dt * c
    A[0, 4] = dt * -s
    A[1, 2] = dt * (u * c - v * s)
    A[1, 3] = dt * s
    A[1, 4] = dt * c
    A[2, 5] = dt
    A[3, 3] += dt * ((-Xu - 2.0 * Du * abs(u)) / Mu)
    A[3, 4] = dt * (Mv * r / Mu)
    A[3, 5] = dt * (Mv * v / Mu)
    A[4, 3] = dt * (-Mu * r / Mv)
    A[4, 4] += dt * ((-Yv - 2.0 * Dv * abs(v)) / Mv)
    A[4, 5] = dt * (-Mu * u / Mv)
    A[5, 3] = dt * ((Mu - Mv) * v / Mr)
    A[5, 4] = dt * ((Mu - Mv) * u / Mr)
    A[5, 5] += dt * ((-Nr - 2.0 * Dr * abs(r)) / Mr)
    Bt[:] = 0.0
    Bt[3, 0] = dt * (1.0 / Mu)
    Bt[4, 1] = dt * (1.0 / Mv)
    Bt[5, 2] = dt * (1.0 / Mr)


@njit(cache=True, nogil=True)
def _embed(z, fill, states):
    x = fill[:6].copy()
    for i in range(states.size):
        x[states[i]] = z[i]
    return x


@njit(cache=True, nogil=True)
def _thrust(params_k, input_map, u):
    """The generalized thrust of a stage: the assumed ``p[6:9]`` with the decision's own entries.

    A force that the decision drives (a nonzero row of ``input_map``) is ``input_map u``
    alone: the assumed value of that entry is ignored, as (13b)-(15b) take only the other
    subsystems' forces from the assumed trajectories (16). Every other force is the assumed
    one. Written as loops: a BLAS call costs more than this product.
    """
    tau = np.empty(3)
    for i in range(3):
        driven = False
        acc = 0.0
        for j in range(u.size):
            driven = driven or input_map[i, j] != 0.0
            acc += input_map[i, j] * u[j]
        tau[i] = acc if driven else params_k[6 + i]
    return tau


@njit(cache=True, nogil=True)
def rollout(z0, U, params, theta, dt, method, states, input_map):
    """Predicted trajectory of an embedded (sub)system over the horizon.

    The full state at stage k is ``params[k, :6]`` with the owned ``states``
    overwritten by the subsystem state; the thrust is
    ``tau = params[k, 6:9] + input_map @ U[k]``.
    """
    N = U.shape[0]
    nz = states.size
    Z = np.empty((N + 1, nz))
    for i in range(nz):  # a loop: a slice assignment compiles numba's error message
        Z[0, i] = z0[i]
    for k in range(N):
        x = _embed(Z[k], params[k], states)
        tau = _thrust(params[k], input_map, U[k])
        xn = step(x, tau, theta, dt, method)
        for i in range(nz):
            Z[k + 1, i] = xn[states[i]]
    return Z


@njit(cache=True, nogil=True)
def linearize(z0, U, params, theta, dt, method, states, input_map):
    """Trajectory and stage Jacobians A_k = dz_{k+1}/dz_k, B_k = dz_{k+1}/du_k."""
    N = U.shape[0]
    nz = states.size
    nu = U.shape[1]
    Z = np.empty((N + 1, nz))
    A = np.empty((N, nz, nz))
    B = np.empty((N, nz, nu))
    for i in range(nz):  # a loop: a slice assignment compiles numba's error message
        Z[0, i] = z0[i]
    xn, Ax, Bt = np.empty(6), np.empty((6, 6)), np.empty((6, 3))
    for k in range(N):
        x = _embed(Z[k], params[k], states)
        tau = _thrust(params[k], input_map, U[k])
        if method == EULER:
            _euler_jacobian_into(x, tau, theta, dt, xn, Ax, Bt)
        else:
            xn, Ax, Bt = step_jacobian(x, tau, theta, dt, method)
        for i in range(nz):
            si = states[i]
            Z[k + 1, i] = xn[si]
            for j in range(nz):
                A[k, i, j] = Ax[si, states[j]]
            for j in range(nu):
                acc = 0.0
                for c in range(3):  # B_k = (d x_next / d tau) input_map
                    acc += Bt[si, c] * input_map[c, j]
                B[k, i, j] = acc
    return Z, A, B


@njit(cache=True, nogil=True)
def continuous_hessian(x, lam, theta):
    """Hessian of lam^T f(x, tau) in x, (6, 6); f is affine in tau, so that is all of it.

    d^2(u|u|)/du^2 = 2 sign(u), the derivative of the Jacobian's 2|u|.
    """
    Mu, Mv, Mr, Xu, Yv, Nr, Du, Dv, Dr = theta
    psi, u, v, r = x[2], x[3], x[4], x[5]
    c, s = np.cos(psi), np.sin(psi)
    H = np.zeros((6, 6))
    H[2, 2] = lam[0] * (-u * c + v * s) + lam[1] * (-u * s - v * c)
    H[2, 3] = H[3, 2] = -lam[0] * s + lam[1] * c
    H[2, 4] = H[4, 2] = -lam[0] * c - lam[1] * s
    H[3, 3] = -2.0 * lam[3] * Du * np.sign(u) / Mu
    H[4, 4] = -2.0 * lam[4] * Dv * np.sign(v) / Mv
    H[5, 5] = -2.0 * lam[5] * Dr * np.sign(r) / Mr
    H[4, 5] = H[5, 4] = lam[3] * Mv / Mu
    H[3, 5] = H[5, 3] = -lam[4] * Mu / Mv
    H[3, 4] = H[4, 3] = lam[5] * (Mu - Mv) / Mr
    return H


@njit(cache=True, nogil=True)
def stage_hessians(Z, U, params, lam, theta, dt, states):
    """Hessians of lam_k^T F(z_k, u_k) in (z_k, u_k) for the explicit Euler step, (N, nz+nu, nz+nu).

    F = x + dt f(x, tau) and tau is affine in u, so only the owned-state block is nonzero.
    """
    N, nu = U.shape
    nz = states.size
    L = np.zeros((N, nz + nu, nz + nu))
    for k in range(N):
        x = _embed(Z[k], params[k], states)
        full_lam = np.zeros(6)
        for i in range(nz):
            full_lam[states[i]] = lam[k, i]
        H = continuous_hessian(x, full_lam, theta)
        for i in range(nz):
            for j in range(nz):
                L[k, i, j] = dt * H[states[i], states[j]]
    return L
