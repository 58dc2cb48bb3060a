"""The QP of one SQP iteration: one shape for every formulation and every solver.

The Python SQP loop sees a single interface, :class:`IterationQP`. Each formulation builds
its QP from a linearization (:meth:`IterationQP.terms`), solves it on its solver, and owns
the two things that outlive one QP: the dual warm start and the cumulative phase timings.

- :class:`CondensedQP`: the states eliminated, a dense QP in the N nu scaled input steps,
  on any :class:`sqpmpc.qp.QPBackend`.
- :class:`sqpmpc.sparse.SparseQP`: the states kept, a banded QP, on native OSQP.

The formulation and the solver are one validated choice, :func:`make_iteration_qp`, as
acados' ``qp_solver`` option names both.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

from . import kernel
from .dynamics import CompiledKernels
from .errors import InvalidParameterError, unknown_name
from .qp import OSQPBackend, QPBackend, QPSolution
from .qp.base import stationarity
from .sparse import SparseQP, SparseStructure

#: Formulations of the QP of each SQP iteration.
FORMULATIONS = ("condensed", "sparse", "auto")
#: ``auto`` takes the sparse QP from this horizon on, for problems with at least
#: SPARSE_MIN_INPUTS inputs a stage. Measured by `sqpmpc bench` (horizon scaling): the
#: Falcon NMPC (4 inputs) crosses over between N = 10 and 20 (at N = 12, 0.41 ms sparse
#: against 0.49 ms condensed); the one-input subproblems of the distributed controllers
#: are faster condensed at every N up to 80.
SPARSE_FROM_HORIZON = 12
SPARSE_MIN_INPUTS = 2


class IterationQP(Protocol):
    """The QP of an SQP iteration in one formulation, on one solver."""

    formulation: str  #: ``condensed`` or ``sparse``

    @property
    def phase_time(self) -> dict[str, float]:
        """Cumulative seconds in the solver's ``update`` (set-up, data) and ``solve``.

        A solver that does not split them counts all of its call as ``solve``.
        """
        ...

    def terms(self, X, A, B, U, x_ref, u_ref, params) -> tuple[float, np.ndarray, Any]:
        """``(J, gradient in U, QP data)`` at the linearization ``(X, A, B)``."""
        ...

    def sensitivity(self, A, B) -> np.ndarray:
        """How the initial state enters the QP (RTI): ``x0_shift = S @ dx0`` for :meth:`solve`."""
        ...

    def solve(self, data, grad, lbs, ubs, Gs, h, x0_shift=None) -> QPSolution:
        """Solve in the scaled input steps; ``x`` holds them, ``y`` the bound and row duals.

        Warm-started from the last usable QP's duals; a usable solution becomes the next
        warm start.
        """
        ...

    def stationarity(self, gs, y, Gs, data, dz) -> np.ndarray:
        """The KKT stationarity residual in the scaled inputs."""
        ...


class CondensedQP:
    """The condensed QP (dense, the N nu scaled input steps) on any QP backend."""

    formulation = "condensed"

    def __init__(self, backend: QPBackend, W: np.ndarray, R: np.ndarray, scale: np.ndarray,
                 hessian: int, eigen_floor: float, kernels: CompiledKernels | None) -> None:
        self.backend = backend
        self._W, self._R, self._scale = W, R, scale
        self._scale_outer = np.outer(scale, scale)
        self._hessian, self._floor = hessian, eigen_floor
        self._addresses = np.zeros(3, np.int64) if kernels is None else kernels.addresses
        self._kernel_data = np.zeros(1) if kernels is None else kernels.data
        self._duals: np.ndarray | None = None

    @property
    def phase_time(self) -> dict[str, float]:
        """The backend's own split of its time."""
        return self.backend.phase_time

    def terms(self, X, A, B, U, x_ref, u_ref, params):
        """``(J, gradient, Hessian)`` in unscaled inputs, Gauss-Newton or exact."""
        return kernel.condensed_data(X, A, B, U, x_ref, u_ref, self._W, self._R, self._scale,
                                     self._hessian, self._floor, self._addresses,
                                     self._kernel_data, params)

    def sensitivity(self, A, B) -> np.ndarray:
        """The gradient's derivative in x0, ``Gx``: the shift enters as ``Gx dx0``."""
        return kernel.x0_gradient(A, B, self._W)

    def solve(self, data, grad, lbs, ubs, Gs, h, x0_shift=None) -> QPSolution:
        """The dense QP ``1/2 dz^T S H S dz + (S (grad + shift))^T dz``."""
        gs = (grad if x0_shift is None else grad + x0_shift) * self._scale
        qp = self.backend.solve(data * self._scale_outer, gs, lbs, ubs, Gs, h, None,
                                self._duals)
        if qp.status.usable and qp.x is not None and qp.y is not None:
            self._duals = qp.y
        return qp

    def stationarity(self, gs, y, Gs, data, dz) -> np.ndarray:
        """From the duals; a backend that gives none leaves ``S H S dz`` (the QP's own)."""
        if y is None:
            return (data * self._scale_outer) @ dz
        return stationarity(gs, y, Gs)


def choose_formulation(formulation: str, horizon: int, n_inputs: int, backend: QPBackend,
                       hessian: str) -> str:
    """``condensed`` or ``sparse`` for this backend; the one check of the pairing.

    ``auto`` picks by problem size on native OSQP, and the condensed QP for an exact
    Hessian; ``sparse`` needs native OSQP and the Gauss-Newton Hessian.
    """
    if formulation not in FORMULATIONS:
        raise unknown_name("QP formulation", formulation, FORMULATIONS)
    native = isinstance(backend, OSQPBackend)
    gauss_newton = hessian == "gauss-newton"
    if formulation == "auto":
        large = horizon >= SPARSE_FROM_HORIZON and n_inputs >= SPARSE_MIN_INPUTS
        return "sparse" if native and large and gauss_newton else "condensed"
    if formulation == "sparse" and not native:
        raise InvalidParameterError(
            f"the sparse formulation runs on native OSQP, got backend {backend.name!r}; "
            "pass backend='osqp' or formulation='condensed'")
    if formulation == "sparse" and not gauss_newton:
        raise InvalidParameterError("the exact Hessian needs formulation='condensed', "
                                    "got 'sparse'")
    return formulation


def make_iteration_qp(formulation: str, backend: QPBackend, structure: SparseStructure | None,
                      condensed: dict) -> IterationQP:
    """The QP of the chosen formulation (see :func:`choose_formulation`) on ``backend``.

    ``condensed`` holds :class:`CondensedQP`'s arguments beside the backend.
    """
    if formulation == "sparse":
        assert isinstance(backend, OSQPBackend) and structure is not None
        return SparseQP(structure, backend.settings)
    return CondensedQP(backend, **condensed)
