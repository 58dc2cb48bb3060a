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
    N, nu = U.shape
    nx = X.shape[1]
    J = 0.0
    for k in range(N + 1):
        for i in range(nx):
            e_i = X[k, i] - X_ref[k, i]
            for j in range(nx):
                J += e_i * W[k, i, j] * (X[k, j] - X_ref[k, j])
    for k in range(N):
        for i in range(nu):
            d_i = U[k, i] - U_ref[k, i]
            for j in range(nu):
                J += d_i * R[i, j] * (U[k, j] - U_ref[k, j])
    return J


@njit(cache=True, nogil=True)
def _propagate(St, m, Ak, Bk, row):
    """Stage k's sensitivities: ``St[:m] = St[:m] A_{k-1}^T``, then ``St[m:m+nu] = B_{k-1}^T``."""
    nx, nu = Bk.shape
    for i in range(m):
        for j in range(nx):
            row[j] = St[i, j]
        for j in range(nx):
            acc = 0.0
            for c in range(nx):
                acc += row[c] * Ak[j, c]
            St[i, j] = acc
    for i in range(nu):
        for j in range(nx):
            St[m + i, j] = Bk[j, i]


@njit(cache=True, nogil=True)
def _add_input_terms(U, U_ref, R, J, g, H):
    """Add the input weight's cost, gradient and Hessian (block diagonal 2 R); returns J."""
    N, nu = U.shape
    for k in range(N):
        for i in range(nu):
            acc = 0.0
            for j in range(nu):
                acc += R[i, j] * (U[k, j] - U_ref[k, j])
            g[k * nu + i] += 2.0 * acc
            J += (U[k, i] - U_ref[k, i]) * acc
            for j in range(nu):
                H[k * nu + i, k * nu + j] += 2.0 * R[i, j]
    return J


@njit(cache=True, nogil=True)
def condense(X, A, B, U, X_ref, U_ref, W, R):
    """Return ``(J, gradient (N nu,), Gauss-Newton Hessian (N nu, N nu))``.

    Written as loops: numba hands every ``@`` to BLAS, whose call costs more than these
    products of 6 x 6 blocks.
    """
    N, nu = U.shape
    nx = X.shape[1]
    n = N * nu
    H = np.zeros((n, n))
    g = np.zeros(n)
    St = np.zeros((n, nx))  # transposed sensitivity dx_k/dU, rows beyond k*nu are zero
    SW = np.empty((n, nx))
    row = np.empty(nx)
    e = np.empty(nx)
    We = np.empty(nx)
    J = 0.0
    for k in range(N + 1):
        Wk = W[k]
        for i in range(nx):
            e[i] = X[k, i] - X_ref[k, i]
        for i in range(nx):
            acc = 0.0
            for j in range(nx):
                acc += Wk[i, j] * e[j]
            We[i] = acc
            J += e[i] * acc
        if k == 0:
            continue
        m = (k - 1) * nu
        _propagate(St, m, A[k - 1], B[k - 1], row)
        rows = m + nu
        for i in range(rows):
            acc = 0.0
            for j in range(nx):
                acc += St[i, j] * We[j]
                sw = 0.0
                for c in range(nx):
                    sw += St[i, c] * Wk[c, j]
                SW[i, j] = sw
            g[i] += 2.0 * acc
        for i in range(rows):
            for j in range(i, rows):
                acc = 0.0
                for c in range(nx):
                    acc += SW[i, c] * St[j, c]
                H[i, j] += 2.0 * acc
    J = _add_input_terms(U, U_ref, R, J, g, H)
    for i in range(n):  # the upper triangle was summed: mirror it
        for j in range(i):
            H[i, j] = H[j, i]
    return J, g, H
