"""The fmincon-like peer solves the engine's own OCPs: same optimum on a few states."""

import numpy as np
import pytest

from experiments.fmincon_like import SLSQPPeer, with_peer
from experiments.runs import RunConfig, build_controller, run
from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc import SQPSolver
from sqpmpc.controllers import DMPC, centralized_ocp
from sqpmpc.errors import InvalidParameterError
from sqpmpc.sqp import SQPSettings

TIGHT = SQPSettings(step_tol=1e-9, kkt_tol=1e-10, max_iter=200, warn=False)
N = 5
STATES = [(0.0, (0.5, 0, 0, 0, 0, 0)), (2.0, (1.2, 0.4, 0.3, 0.2, -0.1, 0.05)),
          (6.0, (3.0, -0.8, -0.2, 0.5, 0.1, -0.1))]


@pytest.fixture(scope="module")
def reference():
    return FalconReference(trajectory_by_name("sine"), FALCON, 20.0)


@pytest.mark.parametrize("t, x0", STATES)
def test_the_peer_finds_the_engines_centralized_optimum(reference, t, x0):
    x0 = np.array(x0, dtype=float)
    ocp = centralized_ocp(FalconVehicle(), N)
    x_ref = reference.states(t + np.arange(N + 1) * 0.1, x0)
    engine = SQPSolver(ocp, "osqp", TIGHT).solve(x0, x_ref)
    peer = SLSQPPeer(ocp)
    result = peer.solve(x0, x_ref)
    assert result.status.converged and np.all(np.abs(result.U) <= 500.0)
    # the same objective at the same optimum, to the finite differences' accuracy
    assert result.cost == pytest.approx(engine.cost, rel=1e-4)
    assert result.cost >= engine.cost * (1 - 1e-9)  # no better than the engine's optimum
    np.testing.assert_allclose(result.U[0], engine.U[0], atol=1.0)  # N, the applied thrusts
    [solve] = peer.log
    assert solve.stage_evaluations == solve.evaluations * N and solve.iterations > 0


def test_the_peer_finds_the_engines_subproblem_optimum_against_assumed_thrusts(reference):
    vehicle = FalconVehicle()
    t, x0 = 2.0, np.array(STATES[1][1], dtype=float)
    sway = DMPC(vehicle, reference, horizon=N).problems(N)[1]
    tau_hat = np.tile(reference.forces(np.array([t]))[0], (N, 1))
    params = np.hstack([vehicle.rollout(x0, tau_hat)[:-1], tau_hat])
    x_ref = reference.states(t + np.arange(N + 1) * 0.1, x0)[:, sway.idx]
    args = (x0[sway.idx], x_ref, None, params)
    engine = SQPSolver(sway.ocp, "osqp", TIGHT).solve(*args, U0=tau_hat[:, 1:2])
    result = SLSQPPeer(sway.ocp).solve(*args, U0=tau_hat[:, 1:2])
    assert result.cost == pytest.approx(engine.cost, rel=1e-4)
    np.testing.assert_allclose(result.U[0], engine.U[0], atol=1.0)


def test_a_closed_loop_with_the_peer_logs_one_solve_per_subproblem_and_step():
    peers = {}
    def make(config, *args):
        controller = build_controller(config, *args)
        peers.update(with_peer(controller, 5))
        return controller

    result = run(RunConfig(controller="dmpc", steps=3), make_controller=make)
    assert {name: len(p.log) for name, p in peers.items()} == {
        "centralized": 1, "surge": 3, "sway": 3, "yaw": 3}  # step 1 solves (7) once
    assert [s.sqp_iter for s in result.stats] == [
        sum(peers[n].log[k].iterations for n in ("surge", "sway", "yaw")) for k in range(3)]


def test_the_peer_refuses_general_rows_and_other_controllers():
    ocp = centralized_ocp(FalconVehicle(), 2)
    with pytest.raises(InvalidParameterError, match="box-bounded"):
        SLSQPPeer(ocp).solve(np.zeros(6), np.zeros((3, 6)), G=np.zeros((1, 8)), g=np.zeros(1))
    with pytest.raises(InvalidParameterError, match="nmpc or dmpc"):
        run(RunConfig(controller="mdmpc", steps=1),
            make_controller=lambda *args: with_peer(build_controller(*args), 5))
