"""Faults in the closed loop give safe commands, never NaN or a thrust beyond its limit (issue 7)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.runs import RunConfig, run
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import MDMPC, NMPC
from sqpmpc.errors import BackendError
from sqpmpc.qp import OSQPBackend, QPSolution, QPStatus
from sqpmpc.results import trajectory_csv
from sqpmpc.simulation import simulate


class FaultyBackend:
    """Native OSQP that raises, fails or returns garbage on chosen calls."""

    def __init__(self, mode, every=3):
        self.inner = OSQPBackend()
        self.name, self.eps = "faulty", self.inner.eps
        self.mode, self.every, self.calls, self.faults = mode, every, 0, 0

    def solve(self, *args, **kwargs):
        self.calls += 1
        if self.calls % self.every:
            return self.inner.solve(*args, **kwargs)
        self.faults += 1
        if self.mode == "raise":
            raise BackendError("injected fault")
        if self.mode == "fail":
            return QPSolution(None, None, QPStatus.FAILED, 0, "injected failure")
        n = args[1].size
        return QPSolution(np.full(n, np.nan), None, QPStatus.SOLVED, 1, "garbage")


def _loop(controller, trajectory="eight", steps=80):
    reference = controller.reference
    return simulate(lambda x, tau: step(x, tau), controller, reference,
                    np.array([0.5, 0, 0, 0, 0, 0.0]), steps, 0.1)


@pytest.mark.parametrize("mode", ["raise", "fail", "garbage"])
@pytest.mark.parametrize("kind", ["nmpc", "mdmpc"])
def test_faulty_backend_gives_valid_commands_and_counts_faults(mode, kind):
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    law = Backstepping(reference)
    backend = FaultyBackend(mode)
    ctrl = (NMPC(vehicle, reference, 5, backend, safe_law=law) if kind == "nmpc"
            else MDMPC(vehicle, reference, law, 5, backend))
    result = _loop(ctrl)
    assert backend.faults > 0
    assert np.all(np.isfinite(result.thrusts)) and np.max(np.abs(result.thrusts)) <= 500.0
    assert np.all(np.isfinite(result.x))
    fallbacks = [s for s in result.status if s.startswith("fallback:")]
    assert fallbacks, "a fault must be recorded in the step's status"
    assert result.summary()["fallbacks"]
    assert result.summary()["mean_position_error_last_10s"] < 0.5  # still tracking


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(controller=st.sampled_from(["bsc", "nmpc", "dmpc", "mdmpc", "rdmpc"]),
       trajectory=st.sampled_from(["sine", "eight"]),
       pos=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
       psi=st.floats(-np.pi, np.pi),
       vel=st.tuples(*[st.floats(-2, 2)] * 3),
       error=st.floats(0.0, 0.5), scale=st.floats(0.0, 3.0), horizon=st.integers(1, 20))
def test_fuzz_closed_loop_never_emits_nan_or_excess_thrust(controller, trajectory, pos, psi, vel,
                                                          error, scale, horizon):
    config = RunConfig(controller=controller, trajectory=trajectory, steps=15, horizon=horizon,
                       plant_error=error, disturbance="paper", disturbance_scale=scale,
                       initial_state=(*pos, psi, *vel))
    result = run(config)
    assert np.all(np.isfinite(result.thrusts))
    assert np.max(np.abs(result.thrusts)) <= 500.0
    assert all(s == "ok" or s == "relaxed" or s.startswith("fallback:") for s in result.status)


def test_same_inputs_give_identical_trajectory_files():
    def csv_without_times(config):
        lines = trajectory_csv(run(config)).splitlines()
        col = lines[0].split(",").index("solve_ms")
        return [",".join(c for i, c in enumerate(line.split(",")) if i != col) for line in lines]

    config = RunConfig(controller="mdmpc", trajectory="eight", steps=60)
    assert csv_without_times(config) == csv_without_times(config)
