"""Condensed Gauss-Newton model of a single-shooting OCP, in compiled code.

For ``J(U) = sum_k ||x_k - r_k||^2_{W_k} + ||u_k - v_k||^2_R`` with ``x_k = x_k(U)``,
the kernel returns J, its gradient and the Gauss-Newton Hessian
``2 (S^T W S + R)`` where ``S = dX/dU`` is built by the forward recursion
``S_{k+1} = A_k S_k + [0 .. B_k .. 0]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def cost(X, U, X_ref, U_ref, W, R):
    """Objective of (8): stage weights ``W (N+1, nx, nx)`` (W[N] the terminal P) and ``R``."""
    N = U.shape[0]
    J = 0.0
    for k in range(N + 1):
        e = X[k] - X_ref[k]
        J += e @ (W[k] @ e)
    for k in range(N):
        du = U[k] - U_ref[k]
        J += du @ (R @ du)
    return J


@njit(cache=True, nogil=True)
def condense(X, A, B, U, X_ref, U_ref, W, R):
    """Return ``(J, gradient (N nu,), Gauss-Newton Hessian (N nu, N nu))``."""
    N, nu = U.shape
    nx = X.shape[1]
    n = N * nu
    H = np.zeros((n, n))
    g = np.zeros(n)
    St = np.zeros((n, nx))  # transposed sensitivity dx_k/dU, rows beyond k*nu are zero
    e = X[0] - X_ref[0]
    J = e @ (W[0] @ e)
    for k in range(N):
        m = k * nu
        if m > 0:
            St[:m] = St[:m] @ A[k].T
        St[m:m + nu] = B[k].T
        e = X[k + 1] - X_ref[k + 1]
        We = W[k + 1] @ e
        J += e @ We
        used = St[:m + nu]
        SW = used @ W[k + 1]
        Hk = SW @ used.T
        gk = used @ We
        for i in range(m + nu):
            g[i] += 2.0 * gk[i]
            for j in range(m + nu):
                H[i, j] += 2.0 * Hk[i, j]
    for k in range(N):
        du = U[k] - U_ref[k]
        Rdu = R @ du
        J += du @ Rdu
        for i in range(nu):
            g[k * nu + i] += 2.0 * Rdu[i]
            for j in range(nu):
                H[k * nu + i, k * nu + j] += 2.0 * R[i, j]
    return J, g, H
