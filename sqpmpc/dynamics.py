"""What the engine asks of a model: discrete dynamics with Jacobians over a horizon."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class DiscreteDynamics(Protocol):
    """x_{k+1} = F(x_k, u_k, p_k) evaluated over a whole horizon in compiled code.

    ``nx``, ``nu`` and ``n_params`` fix the shapes: ``x0 (nx,)``, ``U (N, nu)``,
    ``params (N, n_params)``.
    """

    nx: int
    nu: int
    n_params: int

    def rollout(self, x0: np.ndarray, U: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Return the predicted states, shape ``(N + 1, nx)``."""
        ...

    def linearize(
        self, x0: np.ndarray, U: np.ndarray, params: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``X (N+1, nx)``, ``A (N, nx, nx)`` and ``B (N, nx, nu)``."""
        ...


@dataclass(frozen=True)
class CompiledKernels:
    """A model's C kernels, by address (a numba ``cfunc``'s ``.address``), and its constants.

    The engine's compiled SQP path calls them with C-contiguous float64 arrays::

        linearize(int64 N, double* data, double* x0, double* U, double* params,
                  double* X, double* A, double* B)
        rollout(int64 N, double* data, double* x0, double* U, double* params, double* X)
        stage_hessian(int64 N, double* data, double* X, double* U, double* params,
                      double* lam, double* L)

    with the shapes of :class:`DiscreteDynamics`; ``L (N, nx+nu, nx+nu)`` receives the
    Hessian of ``lam[k] . F(x_k, u_k, p_k)`` in ``(x_k, u_k)``. ``stage_hessian`` is 0
    for a model without second-order sensitivities (no exact Hessian then).
    """

    linearize: int
    rollout: int
    stage_hessian: int
    data: np.ndarray  #: the model's constants, read by every kernel

    @property
    def addresses(self) -> np.ndarray:
        """[linearize, rollout, stage_hessian] as the compiled loop takes them."""
        return np.array([self.linearize, self.rollout, self.stage_hessian], dtype=np.int64)


# not mutated: mutmut's trampolines would add members to the protocol, and no model would
# pass isinstance (docs/mutation.md)
@runtime_checkable
class CompiledDynamics(DiscreteDynamics, Protocol):  # pragma: no mutate block
    """Dynamics that also offer C kernels, for the compiled SQP path and the exact Hessian."""

    def kernels(self, second_order: bool = False) -> CompiledKernels:
        """The model's C kernels; the stage Hessian's only if ``second_order`` (else 0 may do)."""
        ...
