"""acados builds the engine's OCP and agrees with it (skipped, with why, without acados)."""

import numpy as np
import pytest

from experiments import acados_peer

AVAILABLE, WHY = acados_peer.available()
pytestmark = pytest.mark.skipif(not AVAILABLE, reason=WHY or "acados is available")


@pytest.mark.parametrize("horizon", [5, 20])
def test_acados_and_the_engine_give_the_same_first_thrusts(horizon, tmp_path):
    from models.falcon import FALCON, FalconReference, FalconVehicle, step
    from models.trajectories import trajectory_by_name
    from sqpmpc import SQPSolver
    from sqpmpc.controllers import NMPC, centralized_ocp
    from sqpmpc.qp import OSQPBackend, OSQPSettings
    from sqpmpc.sqp import SQPSettings

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    nmpc, x = NMPC(vehicle, reference, horizon=horizon), np.array([0.5, 0, 0, 0, 0, 0.0])
    for k in range(50):  # a state of the closed loop, thrusts off their limits
        x = step(x, nmpc.command(k * 0.1, x).tau)
    t = 5.0
    x_ref = reference.states(t + np.arange(horizon + 1) * 0.1, x)
    U0 = nmpc.warm_start(t)
    X0 = vehicle.thrust_dynamics().rollout(x, U0, np.zeros((horizon, 9)))
    solver = acados_peer.build(horizon, rti=False, folder=tmp_path, tolerance=1e-10)
    U, status, _, _ = acados_peer.solve(solver, x, x_ref, U0, X0)
    tight = OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=100_000))
    engine = SQPSolver(centralized_ocp(vehicle, horizon), tight,
                       SQPSettings(step_tol=1e-12, kkt_tol=1e-12, max_iter=200, warn=False))
    ours = engine.solve(x, x_ref, U0=U0)
    assert status == 0 and np.max(np.abs(U[0])) < 499.0
    np.testing.assert_allclose(U[0], ours.U[0], atol=1e-3)  # N
