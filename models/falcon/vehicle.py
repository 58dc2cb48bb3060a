"""The Falcon as a :class:`sqpmpc.vehicle.Vehicle`: allocation, partition, weights, dynamics."""

from __future__ import annotations

import numpy as np

from sqpmpc.errors import InvalidParameterError, unknown_name
from sqpmpc.validation import positive_float, weight_matrix
from sqpmpc.vehicle import Channels, Subsystem

from . import allocation, kernels
from .dynamics import METHODS, N_STAGE_PARAMS, FalconDynamics
from .parameters import FALCON, FalconParameters

#: Weights of Section 5 (docs/model.md): Q has six entries (the paper prints five by mistake).
Q_PAPER = np.diag([1e5, 1e5, 1e3, 1e2, 1e2, 1e2])
P_PAPER = np.diag([1e3, 1e3, 1e2, 10.0, 10.0, 10.0])
R_PAPER = 1e-4

#: The three subsystems of (13)-(15): kinematics plus one velocity and its thrust.
SURGE = Subsystem("surge", (0, 1, 2, 3), 0)
SWAY = Subsystem("sway", (0, 1, 2, 4), 1)
YAW = Subsystem("yaw", (0, 1, 2, 5), 2)


class FalconVehicle:
    """The Falcon AUV as the controllers see it: any 3-DOF craft of the model of (2)-(4).

    The defaults are the Falcon's and the paper's (docs/model.md); a craft with the same
    model class (diagonal inertia, linear and quadratic damping), such as
    :class:`models.bluerov2.BlueROV2`, passes its own.

    Parameters
    ----------
    parameters : FalconParameters
        The controller's model.
    dt : float
        Sampling period delta (s).
    method : {"euler", "rk4"}
        Discretization of the prediction model.
    force_limit : float, optional
        tau_max of the distributed problems (N). Default: the paper's 318 for the Falcon's
        B, else ``thrust_limit / ||B+||_inf`` (12).
    B : ndarray, shape (3, n_thrusters)
        Thruster configuration matrix of (5); the Falcon's by default.
    thrust_limit : float
        |u_i| <= thrust_limit (N); the Falcon's 500.
    Q, P : ndarray (6, 6), optional
        Stage and terminal weights of (8); the paper's by default.
    r_weight : float
        Weight on each input, R = r_weight I; the paper's 1e-4.
    """

    nx = 6
    n_force = 3
    subsystems = (SURGE, SWAY, YAW)

    def __init__(self, parameters: FalconParameters = FALCON, dt: float = 0.1,
                 method: str = "euler", force_limit: float | None = None,
                 B: np.ndarray = allocation.B, thrust_limit: float = allocation.THRUST_LIMIT,
                 Q: np.ndarray | None = None, P: np.ndarray | None = None,
                 r_weight: float = R_PAPER) -> None:
        if method not in METHODS:
            raise unknown_name("discretization method", method, list(METHODS))
        self.parameters = parameters
        self.dt = float(dt)
        self.method = method
        self.B = np.ascontiguousarray(B, dtype=np.float64)
        if self.B.ndim != 2 or self.B.shape[0] != 3 or np.linalg.matrix_rank(self.B) < 3:
            raise InvalidParameterError(f"B must be a (3, n) thruster matrix of rank 3, got "
                                        f"shape {self.B.shape}; every force needs a thruster")
        self.B_pinv = np.linalg.pinv(self.B)
        self.n_thrusters = int(self.B.shape[1])
        self.thrust_limit = positive_float(thrust_limit, "thrust limit (N)")
        if force_limit is None:
            falcon = self.B.shape == allocation.B.shape and np.allclose(self.B, allocation.B)
            self.force_limit = float(
                allocation.TAU_MAX_PAPER if falcon and thrust_limit == 500.0
                else self.thrust_limit / np.linalg.norm(self.B_pinv, ord=np.inf))
        else:
            self.force_limit = float(force_limit)
        self.Q = Q_PAPER if Q is None else weight_matrix(Q, "Q", 6)
        self.P = P_PAPER if P is None else weight_matrix(P, "P", 6)
        self.r_weight = positive_float(r_weight, "r_weight")
        self._theta = parameters.as_array()
        self._method = METHODS[method]
        self._full = FalconDynamics(parameters, dt, method=method)  # tau = u
        #: the columns of trajectory.csv: position and heading, body velocities, (5)'s thrusts
        self.channels = Channels(
            states=("x", "y", "psi", "u", "v", "r"), forces=("Fu", "Fv", "Fr"),
            thrusters=tuple(f"T{i + 1}" for i in range(self.n_thrusters)),
            position=(0, 1), pose=(0, 1, 2))

    def allocate(self, tau):
        """u = B+ tau (11)."""
        return np.asarray(tau) @ self.B_pinv.T

    def generalize(self, thrusts):
        """tau = B u."""
        return np.asarray(thrusts) @ self.B.T

    def thrust_dynamics(self) -> FalconDynamics:
        """Full state, the thrusts as inputs (7)."""
        return FalconDynamics(self.parameters, self.dt, self.B, method=self.method)

    def subsystem_dynamics(self, subsystem: Subsystem) -> FalconDynamics:
        """(13b)-(15b): the subsystem's states, its one generalized thrust."""
        input_map = np.zeros((3, 1))
        input_map[subsystem.input, 0] = 1.0
        return FalconDynamics(self.parameters, self.dt, input_map, subsystem.states, self.method)

    def force_dynamics(self) -> FalconDynamics:
        """Full state, the generalized thrusts as inputs: the model of :meth:`rollout`."""
        return FalconDynamics(self.parameters, self.dt, method=self.method)

    def rollout(self, x0, tau):
        """States under generalized thrusts ``tau (N, 3)``."""
        tau = np.ascontiguousarray(tau, dtype=np.float64)
        return self._full.rollout(np.ascontiguousarray(x0, dtype=np.float64), tau,
                                  np.zeros((tau.shape[0], N_STAGE_PARAMS)))

    def step(self, x, tau):
        """One step of the prediction model."""
        return kernels.step(np.asarray(x, dtype=np.float64), np.asarray(tau, dtype=np.float64),
                            self._theta, self.dt, self._method)
