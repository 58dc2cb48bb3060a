"""Bring your own: the BlueROV2 through the CLI, and trajectories by object or path."""

import json

import numpy as np
import pytest

from experiments.cli import main
from experiments.runs import RunConfig, run
from models.bluerov2 import B_BLUEROV2, BLUEROV2, PoolSine, thruster_matrix
from sqpmpc.errors import InvalidParameterError, UnknownNameError


@pytest.mark.parametrize("trajectory", ["models.bluerov2:PoolCircle", "models.bluerov2:PoolSine"])
@pytest.mark.parametrize("controller", ["nmpc", "dmpc", "mdmpc"])
def test_the_bluerov2_tracks_through_the_cli(trajectory, controller, tmp_path):
    out = tmp_path / "run"
    assert main(["simulate", "--vehicle", "bluerov2", "--trajectory", trajectory,
                 "--controller", controller, "--initial-state", "0.3,-0.2,0.2,0,0,0",
                 "--steps", "250", "--out", str(out), "--quiet", "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["vehicle"] == "bluerov2" and s["converged"], s["mean_position_error_last_10s"]
    assert s["max_preclip_excess"] <= 1e-6  # within the T200's 40 N as computed


def test_the_bluerov2_thruster_matrix_follows_its_geometry():
    # a thruster at +45 degrees at the front left pushes forward, to the right, and turns
    # the craft clockwise about z (x F_v - y F_u with y < 0: positive)
    B = thruster_matrix(np.array([[0.156, -0.111]]), np.array([np.pi / 4]))
    np.testing.assert_allclose(B[:, 0], [np.sqrt(0.5), np.sqrt(0.5),
                                         0.156 * np.sqrt(0.5) + 0.111 * np.sqrt(0.5)])
    assert np.linalg.matrix_rank(B_BLUEROV2) == 3
    assert BLUEROV2.M_udot == pytest.approx(13.5 + 6.36)


def test_a_trajectory_object_is_taken_as_it_is():
    result = run(RunConfig(controller="nmpc", vehicle="bluerov2", trajectory=PoolSine(speed=0.15),
                           steps=40, initial_state=(0.0, 0.0, 0.67, 0.0, 0.0, 0.0)))
    assert result.meta["trajectory"] == "pool-sine"
    assert np.isfinite(result.x).all()


@pytest.mark.parametrize("what, value, error", [
    ("vehicle", "no.such.module:Vehicle", InvalidParameterError),
    ("vehicle", "submarine", UnknownNameError),
    ("vehicle", "models.trajectories:Circle", InvalidParameterError),
    ("trajectory", "models.bluerov2:BlueROV2", InvalidParameterError),
    ("trajectory", 3.0, InvalidParameterError),
])
def test_a_bad_vehicle_or_trajectory_says_what_was_expected(what, value, error):
    with pytest.raises(error):
        RunConfig(controller="nmpc", **{what: value})


@pytest.mark.parametrize("B, thrust_limit", [
    (B_BLUEROV2, 40.0), (np.array([[1.0, 1, 0.5], [0, 1, 2], [-1, 0, 1]]), 7.0)])
def test_a_vehicles_force_box_is_the_largest_its_thrusters_reach_at_every_corner(B, thrust_limit):
    from itertools import product

    from models.falcon import FalconVehicle

    vehicle = FalconVehicle(B=B, thrust_limit=thrust_limit)
    corners = np.array(list(product((-1.0, 1.0), repeat=3))) * vehicle.force_limit
    thrusts = corners @ vehicle.B_pinv.T  # the least-norm allocation of each corner
    # every corner of the box allocates within the limit, and one reaches it: no larger box
    assert np.abs(thrusts).max() == pytest.approx(thrust_limit, rel=1e-12)
