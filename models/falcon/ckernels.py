"""The Falcon's C kernels for the engine's compiled SQP path (sqpmpc.dynamics.CompiledKernels).

Each is a numba ``cfunc`` over the kernels of :mod:`.kernels`; the model's constants travel
in one float64 vector, laid out by :func:`kernel_data`:
``[theta (9), dt, method, nz, nu, states (nz), input_map (3 nu, row-major)]``.
"""

from __future__ import annotations

import numpy as np
from numba import carray, cfunc, njit, types

from sqpmpc.kernel import copy_into

from . import kernels
from .kernels import N_STAGE_PARAMS

_D = types.CPointer(types.float64)
_N_HEAD = 13  # theta, dt, method, nz, nu


def kernel_data(theta, dt: float, method: int, states, input_map) -> np.ndarray:
    """The constants vector every Falcon C kernel reads."""
    head = np.concatenate([theta, [dt, method, len(states), input_map.shape[1]]])
    return np.concatenate([head, np.asarray(states, dtype=np.float64),
                           np.ascontiguousarray(input_map).ravel()])


@njit(cache=True, nogil=True)
def _unpack(data_ptr):
    head = carray(data_ptr, (_N_HEAD,))
    nz, nu = int(head[11]), int(head[12])
    data = carray(data_ptr, (_N_HEAD + nz + 3 * nu,))
    states = data[_N_HEAD:_N_HEAD + nz].astype(np.int64)
    input_map = data[_N_HEAD + nz:].copy().reshape(3, nu)
    return data[:9].copy(), head[9], int(head[10]), states, input_map, nz, nu


@cfunc(types.void(types.int64, _D, _D, _D, _D, _D, _D, _D), cache=True)
def linearize(N, data_ptr, x0, U, params, X, A, B):
    """X (N+1, nz), A (N, nz, nz), B (N, nz, nu) at the inputs U (N, nu)."""
    theta, dt, method, states, input_map, nz, nu = _unpack(data_ptr)
    Xk, Ak, Bk = kernels.linearize(carray(x0, (nz,)), carray(U, (N, nu)),
                                   carray(params, (N, N_STAGE_PARAMS)), theta, dt, method,
                                   states, input_map)
    copy_into(carray(X, (N + 1, nz)), Xk)
    copy_into(carray(A, (N, nz, nz)), Ak)
    copy_into(carray(B, (N, nz, nu)), Bk)


@cfunc(types.void(types.int64, _D, _D, _D, _D, _D), cache=True)
def rollout(N, data_ptr, x0, U, params, X):
    """X (N+1, nz) under the inputs U (N, nu)."""
    theta, dt, method, states, input_map, nz, nu = _unpack(data_ptr)
    copy_into(carray(X, (N + 1, nz)), kernels.rollout(carray(x0, (nz,)), carray(U, (N, nu)),
                                                      carray(params, (N, N_STAGE_PARAMS)),
                                                      theta, dt, method, states, input_map))


# not mutated: numba compiles it at first use, and it cannot compile mutmut's trampoline
def _stage_hessian(N, data_ptr, X, U, params, lam, L):  # pragma: no mutate block
    """L (N, nz+nu, nz+nu): Hessians of lam_k^T F(z_k, u_k), explicit Euler only."""
    theta, dt, method, states, input_map, nz, nu = _unpack(data_ptr)
    copy_into(carray(L, (N, nz + nu, nz + nu)), kernels.stage_hessians(
        carray(X, (N + 1, nz)), carray(U, (N, nu)), carray(params, (N, N_STAGE_PARAMS)),
        carray(lam, (N, nz)), theta, dt, states))


_STAGE_HESSIAN: list = []  #: the stage-Hessian cfunc, once it is compiled


def stage_hessian_address() -> int:
    """The stage-Hessian cfunc's address; it is compiled (or loaded) on first use only.

    Only the exact Hessian calls it, so a solver of the Gauss-Newton Hessian never
    compiles it.
    """
    if not _STAGE_HESSIAN:
        _STAGE_HESSIAN.append(cfunc(types.void(types.int64, _D, _D, _D, _D, _D, _D),
                                    cache=True)(_stage_hessian))
    address = _STAGE_HESSIAN[0].address
    assert address
    return int(address)
