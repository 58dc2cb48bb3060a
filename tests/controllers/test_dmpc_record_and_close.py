"""What DMPC keeps for inspection decides nothing; closing its workers is idempotent."""

import numpy as np
import pytest

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import DMPC, MDMPC, RDMPC
from sqpmpc.controllers.distributed import StepRecord

X0 = np.array([0.5, 0.1, 0.1, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def setting():
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    return FalconVehicle(), reference, Backstepping(reference)


@pytest.mark.parametrize("kind", [DMPC, MDMPC, RDMPC])
def test_a_step_record_changed_between_steps_changes_no_command(setting, kind):
    """StepRecord is "for inspection: nothing reads it to decide"."""
    vehicle, reference, law = setting
    kept, meddled = (kind(vehicle, reference, horizon=5, law=law) for _ in range(2))
    x = X0.copy()
    for k in range(4):
        a, b = kept.command(k * 0.1, x), meddled.command(k * 0.1, x)
        np.testing.assert_array_equal(a.thrusts, b.thrusts)
        assert str(a.stats.status) == str(b.stats.status)
        junk = np.full((5, 3), 1e6)
        meddled.last_step = StepRecord((junk,) * 3, ((1.0, -1.0, True),) * 3, junk)
        for X_hat in kept.last_step.assumed_states:  # and the record holds what it says
            assert X_hat.shape == (6, 6)
        x = step(x, a.tau)


def test_closing_a_concurrent_dmpc_twice_is_harmless_and_it_then_solves_in_sequence(setting):
    vehicle, reference, law = setting
    sequential = DMPC(vehicle, reference, horizon=5, law=law)
    with DMPC(vehicle, reference, horizon=5, law=law, parallel=True) as ctrl:
        if ctrl.workers == 0:
            pytest.skip("one core: no worker threads to stop")
        first = ctrl.command(0.0, X0)
        assert "handoff_wall_ms" in first.stats.extra
    assert ctrl._pool is None  # the context manager stopped the workers
    ctrl.close()  # idempotent
    np.testing.assert_array_equal(first.thrusts, sequential.command(0.0, X0).thrusts)
    later = ctrl.command(0.1, X0)  # no pool: the subproblems in turn, the same answer
    assert "handoff_wall_ms" not in later.stats.extra
    np.testing.assert_array_equal(later.thrusts, sequential.command(0.1, X0).thrusts)
