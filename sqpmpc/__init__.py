"""sqpmpc: nonlinear and distributed MPC on a hand-written SQP engine."""

from .errors import (
    BackendError,
    DimensionError,
    InvalidParameterError,
    NonFiniteError,
    SQPMPCError,
    TrajectoryError,
    UnknownNameError,
)
from .ocp import OCP
from .sqp import SQPConvergenceWarning, SQPResult, SQPSettings, SQPSolver, SQPStatus, solve

__version__ = "0.1.0"

__all__ = [
    "OCP",
    "SQPSolver",
    "SQPSettings",
    "SQPResult",
    "SQPStatus",
    "SQPConvergenceWarning",
    "solve",
    "SQPMPCError",
    "InvalidParameterError",
    "DimensionError",
    "NonFiniteError",
    "UnknownNameError",
    "TrajectoryError",
    "BackendError",
    "__version__",
]
