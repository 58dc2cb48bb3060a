"""What the engine asks of a model: discrete dynamics with Jacobians over a horizon."""

from __future__ import annotations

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
