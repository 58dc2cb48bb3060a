"""``sqpmpc solve``: one centralized NMPC problem (7)/(8) of the Falcon, as plain data."""

from __future__ import annotations

import numpy as np

from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc.ocp import OCP
from sqpmpc.sqp import SQPSettings, SQPSolver
from sqpmpc.validation import as_array, positive_float, positive_int


def falcon_centralized_ocp(horizon: int, vehicle: FalconVehicle | None = None) -> OCP:
    """(8) in thrust space: four thrusts a stage within +-500 N, Q, R, P of SPEC.md."""
    vehicle = vehicle or FalconVehicle()
    return OCP(vehicle.thrust_dynamics(), horizon, vehicle.Q, vehicle.r_weight * np.eye(4),
               vehicle.P, -vehicle.thrust_limit, vehicle.thrust_limit)


def solve_once(trajectory: str, time: float, state, horizon: int, backend: str = "osqp",
               max_sqp_iter: int = 50) -> dict:
    """Solve (8) at time ``time`` (s) from ``state``; stage k tracks x_d(time + k delta)."""
    horizon = positive_int(horizon, "horizon N")
    positive_float(time, "time (s)", allow_zero=True)
    x0 = as_array(state, "state", (6,))
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name(trajectory), FALCON,
                                duration=time + (horizon + 1) * vehicle.dt + 1.0)
    ocp = falcon_centralized_ocp(horizon, vehicle)
    solver = SQPSolver(ocp, backend, SQPSettings(max_iter=positive_int(max_sqp_iter, "max-sqp-iter"),
                                                 warn=False))
    times = time + np.arange(horizon + 1) * vehicle.dt
    x_ref = reference.states(times, x0)
    U0 = np.clip(vehicle.allocate(reference.forces(times[:-1])), -500.0, 500.0)
    result = solver.solve(x0, x_ref, U0=U0)
    return {
        "status": result.status.value,
        "message": result.message,
        "cost": result.cost,
        "U": result.U.tolist(),
        "X": result.X.tolist(),
        "sqp_iter": result.sqp_iterations,
        "qp_iter": result.qp_iterations,
        "kkt": result.kkt,
        "solve_ms": result.timings["total"] * 1e3,
        "timings_ms": {k: v * 1e3 for k, v in result.timings.items()},
        "flops": result.flops,
    }
