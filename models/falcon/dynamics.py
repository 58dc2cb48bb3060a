"""The Falcon as :class:`sqpmpc.dynamics.DiscreteDynamics`: whole vehicle or one subsystem."""

from __future__ import annotations

import numpy as np

from sqpmpc.dynamics import CompiledKernels
from sqpmpc.errors import DimensionError, InvalidParameterError, unknown_name

from . import ckernels, kernels
from .parameters import FALCON, FalconParameters

N_STAGE_PARAMS = kernels.N_STAGE_PARAMS
METHODS = {"euler": kernels.EULER, "rk4": kernels.RK4}


class FalconDynamics:
    """Discrete Falcon model, embedded as a subsystem with its own states and inputs.

    The stage parameter ``p = [x_hat (6), tau_hat (3)]`` is the assumed full state and
    generalized thrust of (16). The full state at a stage is ``x_hat`` with the owned
    ``states`` replaced by the decision trajectory, and the generalized thrust is
    ``tau_hat`` with the forces the input drives (the nonzero rows of ``input_map``)
    replaced by ``input_map @ u``: a subsystem's own assumed entries are ignored. The whole
    vehicle in thrust space is ``states = (0..5)``, ``input_map = B``, and ignores ``p``;
    the surge subsystem of (13) is ``states = (x, y, psi, u)``, ``input_map = e_1``, with
    the assumed ``v, r`` and ``F_v, F_r`` in ``p``.

    Parameters
    ----------
    parameters : FalconParameters
        Model coefficients.
    dt : float
        Sampling period delta (s).
    input_map : ndarray, shape (3, nu)
        Map from the decision input to tau (N per input unit).
    states : sequence of int
        Indices of the owned states in ``[x, y, psi, u, v, r]``.
    method : {"euler", "rk4"}
        Discretization; explicit Euler is the paper's.
    """

    n_params = N_STAGE_PARAMS

    def __init__(
        self,
        parameters: FalconParameters = FALCON,
        dt: float = 0.1,
        input_map: np.ndarray | None = None,
        states: tuple[int, ...] = (0, 1, 2, 3, 4, 5),
        method: str = "euler",
    ) -> None:
        if method not in METHODS:
            raise unknown_name("discretization method", method, list(METHODS))
        if not (isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0):
            raise InvalidParameterError(f"dt must be a positive number of seconds, got {dt!r}; "
                                        "the paper samples at 0.1 s")
        self.parameters = parameters
        self.dt = float(dt)
        self.method = method
        self.theta = parameters.as_array()
        self.states = np.ascontiguousarray(states, dtype=np.int64)
        if input_map is None:
            input_map = np.eye(3)
        self.input_map = np.ascontiguousarray(input_map, dtype=np.float64)
        if self.input_map.ndim != 2 or self.input_map.shape[0] != 3:
            raise InvalidParameterError(
                f"input_map must have shape (3, nu), got {self.input_map.shape}"
            )
        self.nx = int(self.states.size)
        self.nu = int(self.input_map.shape[1])
        self._method = METHODS[method]
        self._kernels: CompiledKernels | None = None

    def _check_shapes(self, x0, U, params) -> None:
        """numba does not check bounds: a wrong shape would read past an array."""
        N = np.shape(U)[0] if np.ndim(U) == 2 else -1
        expected = ((self.nx,), (N, self.nu), (N, self.n_params))
        given = (np.shape(x0), np.shape(U), np.shape(params))
        if N < 0 or given != expected:
            raise DimensionError(f"x0, U and params must have shapes (nx,), (N, nu) and "
                                 f"(N, {self.n_params}) = {expected} for this model, got "
                                 f"{given}")

    def rollout(self, x0: np.ndarray, U: np.ndarray, params: np.ndarray) -> np.ndarray:
        """Predicted states ``(N + 1, nx)``."""
        self._check_shapes(x0, U, params)
        return kernels.rollout(x0, U, params, self.theta, self.dt, self._method,
                               self.states, self.input_map)

    def linearize(self, x0: np.ndarray, U: np.ndarray, params: np.ndarray):
        """Predicted states and the stage Jacobians ``A (N, nx, nx)``, ``B (N, nx, nu)``."""
        self._check_shapes(x0, U, params)
        return kernels.linearize(x0, U, params, self.theta, self.dt, self._method,
                                 self.states, self.input_map)

    def stage_hessians(self, Z: np.ndarray, U: np.ndarray, params: np.ndarray,
                       lam: np.ndarray) -> np.ndarray:
        """Hessians of ``lam_k . F(z_k, u_k)`` in ``(z_k, u_k)``, (N, nx+nu, nx+nu); Euler only."""
        if self._method != kernels.EULER:
            raise InvalidParameterError("second-order sensitivities are implemented for the "
                                        f"explicit Euler step, got method {self.method!r}; "
                                        "use method='euler' for the exact Hessian")
        return kernels.stage_hessians(Z, U, params, lam, self.theta, self.dt, self.states)

    def kernels(self, second_order: bool = False) -> CompiledKernels:
        """The C kernels of :mod:`.ckernels` for the engine's compiled path.

        The stage Hessian's (explicit Euler only) is compiled and given only when
        ``second_order`` asks for it; its address is 0 otherwise.
        """
        second_order = second_order and self._method == kernels.EULER
        if self._kernels is None or (second_order and not self._kernels.stage_hessian):
            hessian = ckernels.stage_hessian_address() if second_order else 0
            data = ckernels.kernel_data(self.theta, self.dt, self._method, self.states,
                                        self.input_map)
            self._kernels = CompiledKernels(_address(ckernels.linearize),
                                            _address(ckernels.rollout), hessian, data)
        return self._kernels


def _address(kernel) -> int:
    """A compiled cfunc's address (numba types it as optional)."""
    address = kernel.address
    assert address is not None
    return int(address)


def step(x: np.ndarray, tau: np.ndarray, parameters: FalconParameters = FALCON,
         dt: float = 0.1, method: str = "euler") -> np.ndarray:
    """One discrete step of the full model, x(k+1) = x(k) + delta f(x(k), tau(k)) for Euler."""
    return kernels.step(np.asarray(x, dtype=np.float64), np.asarray(tau, dtype=np.float64),
                        parameters.as_array(), float(dt), METHODS[method])


def continuous(x: np.ndarray, tau: np.ndarray, parameters: FalconParameters = FALCON):
    """Continuous dynamics f(x, tau) of (2), (4)."""
    return kernels.continuous(np.asarray(x, dtype=np.float64), np.asarray(tau, dtype=np.float64),
                              parameters.as_array())
