"""Falcon AUV parameters in the horizontal plane (paper eqs. 1-5, docs/model.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from sqpmpc.errors import InvalidParameterError

#: Fields scaled by a hydrodynamic error: the added masses and the damping coefficients.
HYDRODYNAMIC_FIELDS = ("X_udot", "Y_vdot", "N_rdot", "X_u", "Y_v", "N_r", "D_u", "D_v", "D_r")


@dataclass(frozen=True)
class FalconParameters:
    """Rigid-body, added-mass and damping coefficients of the Falcon AUV."""

    m: float = 116.0  #: rigid-body mass (kg)
    I_z: float = 13.1  #: rigid-body yaw inertia (kg m^2)
    X_udot: float = -167.6  #: surge added mass (kg)
    Y_vdot: float = -477.2  #: sway added mass (kg)
    N_rdot: float = -15.9  #: yaw added inertia (kg m^2)
    X_u: float = 26.9  #: linear surge damping (kg/s)
    Y_v: float = 35.8  #: linear sway damping (kg/s)
    N_r: float = 3.5  #: linear yaw damping (kg m^2/s)
    D_u: float = 241.3  #: quadratic surge damping (kg/m)
    D_v: float = 503.8  #: quadratic sway damping (kg/m)
    D_r: float = 76.9  #: quadratic yaw damping (kg m^2)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise InvalidParameterError(
                    f"FalconParameters.{f.name} must be a finite number, got {value!r}; "
                    "models.falcon.FALCON holds the Falcon values"
                )
        for name in ("m", "I_z", "X_u", "Y_v", "N_r", "D_u", "D_v", "D_r"):
            if getattr(self, name) < 0.0 or (name in ("m", "I_z") and getattr(self, name) == 0):
                raise InvalidParameterError(
                    f"FalconParameters.{name} must be positive, got {getattr(self, name)!r}; "
                    "a negative mass or damping makes the model unstable"
                )
        for name, inertia, added in (("M_udot", "m", "X_udot"), ("M_vdot", "m", "Y_vdot"),
                                     ("M_rdot", "I_z", "N_rdot")):
            if getattr(self, name) <= 0.0:
                raise InvalidParameterError(
                    f"{name} = {inertia} - added mass must be positive, got "
                    f"{getattr(self, name)!r}; keep {added} below {inertia}")

    @property
    def M_udot(self) -> float:
        """Surge inertia including added mass, m - X_udot (kg)."""
        return self.m - self.X_udot

    @property
    def M_vdot(self) -> float:
        """Sway inertia including added mass, m - Y_vdot (kg)."""
        return self.m - self.Y_vdot

    @property
    def M_rdot(self) -> float:
        """Yaw inertia including added inertia, I_z - N_rdot (kg m^2)."""
        return self.I_z - self.N_rdot

    def with_hydrodynamic_error(self, fraction: float) -> FalconParameters:
        """Return the plant with every hydrodynamic coefficient scaled by ``1 + fraction``.

        The added masses and the six damping coefficients are scaled; the rigid-body
        ``m`` and ``I_z`` are not (docs/model.md, Robustness). A 20% error gives
        ``M_udot = 116 + 1.2 * 167.6 = 317.12`` kg.
        """
        if not isinstance(fraction, (int, float)) or not math.isfinite(fraction):
            raise InvalidParameterError(f"plant error must be a finite number, got {fraction!r}")
        if fraction <= -1.0:
            raise InvalidParameterError(
                f"plant error must be greater than -1 (a fraction, 0.2 for 20%), got {fraction!r}"
            )
        scale = 1.0 + float(fraction)
        return replace(self, **{name: getattr(self, name) * scale for name in HYDRODYNAMIC_FIELDS})

    def as_array(self) -> np.ndarray:
        """Coefficients in the order the compiled kernels read them.

        ``[M_udot, M_vdot, M_rdot, X_u, Y_v, N_r, D_u, D_v, D_r]``.
        """
        return np.array(
            [self.M_udot, self.M_vdot, self.M_rdot, self.X_u, self.Y_v, self.N_r,
             self.D_u, self.D_v, self.D_r],
            dtype=np.float64,
        )

    def inertia_matrix(self) -> np.ndarray:
        """M = diag(M_udot, M_vdot, M_rdot) of (3)."""
        return np.diag([self.M_udot, self.M_vdot, self.M_rdot])

    def coriolis_matrix(self, nu: np.ndarray) -> np.ndarray:
        """C(v) of (3) for body velocities ``nu = [u, v, r]``."""
        u, v, _ = nu
        return np.array(
            [[0.0, 0.0, -self.M_vdot * v],
             [0.0, 0.0, self.M_udot * u],
             [self.M_vdot * v, -self.M_udot * u, 0.0]]
        )

    def damping_matrix(self, nu: np.ndarray) -> np.ndarray:
        """D(v) = diag(X_u + D_u|u|, Y_v + D_v|v|, N_r + D_r|r|) of (3)."""
        u, v, r = nu
        return np.diag([self.X_u + self.D_u * abs(u), self.Y_v + self.D_v * abs(v),
                        self.N_r + self.D_r * abs(r)])


FALCON = FalconParameters()
