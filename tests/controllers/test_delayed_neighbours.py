"""The assumed forces each DMPC subsystem sees, stage for stage, against arrays built by hand.

(16): at step k every subsystem assumes the last plan shifted once, ``shift(tau*_{k-1})``,
so that its stage i is the force planned for t_k + i delta. With delayed neighbours (Figs
11-12) subsystem j keeps its own column of that, and takes the others from the plan one
step older, shifted twice to the same alignment: ``shift(shift(tau*_{k-2}))``. Before any
plan there is the centralized solution of step 1, tau_0, already aligned for t_0: at the
first step every subsystem sees it as it is, however late the links.
"""

import numpy as np
import pytest

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import DMPC
from sqpmpc.controllers.communication import Communication

STEPS = 6


def _shifted(tau: np.ndarray, times: int) -> np.ndarray:
    """tau advanced by ``times`` stages, its last stage repeated (written out, not shift())."""
    rows = [tau[min(i + times, tau.shape[0] - 1)] for i in range(tau.shape[0])]
    return np.array(rows)


def _recorded_run(delayed: bool):
    """Per step: the assumed forces each subsystem was given, and the plan applied."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = DMPC(vehicle, reference, horizon=5, law=Backstepping(reference),
                communication=Communication(latency=int(delayed)))
    seen, initial = [], []
    solve, initialize = ctrl._solve, ctrl._initialize

    def recording_solve(job, *args, **kwargs):
        seen[-1][job.prob.sub.input] = job.tau_hat.copy()
        return solve(job, *args, **kwargs)

    def recording_initialize(*args, **kwargs):
        assumed = initialize(*args, **kwargs)
        initial.append(assumed.current.copy())
        return assumed

    ctrl._solve, ctrl._initialize = recording_solve, recording_initialize
    x, plans = np.array([0.5, 0.1, 0.1, 0.0, 0.0, 0.0]), []
    for k in range(STEPS):
        seen.append({})
        cmd = ctrl.command(k * 0.1, x)
        assert str(cmd.stats.status) in ("ok", "relaxed")
        plans.append(ctrl.last_step.solution.copy())
        x = step(x, cmd.tau)
    assert len(initial) == 1
    return seen, plans, initial[0]


@pytest.mark.parametrize("delayed", [False, True])
def test_each_subsystem_sees_the_plans_aligned_to_its_own_step(delayed):
    seen, plans, tau_0 = _recorded_run(delayed)
    # (16), or the neighbours' plan one step older: both aligned for t_k, stage for stage
    current = [tau_0] + [_shifted(plans[k - 1], 1) for k in range(1, STEPS)]
    older = [tau_0, _shifted(tau_0, 1)] + [_shifted(plans[k - 2], 2) for k in range(2, STEPS)]
    for k in range(STEPS):
        assert sorted(seen[k]) == [0, 1, 2]  # surge, sway and yaw each solved once
        for j, tau_hat in seen[k].items():
            expected = (older[k] if delayed else current[k]).copy()
            expected[:, j] = current[k][:, j]  # its own column: its own plan, shifted once
            np.testing.assert_array_equal(tau_hat, expected, err_msg=f"step {k}, input {j}")


def test_delayed_neighbours_differ_from_the_current_plan_from_step_two_on():
    """The precondition: the plans move from step to step, so the delay is visible."""
    seen, plans, tau_0 = _recorded_run(True)
    for k in range(2, STEPS):
        own = _shifted(plans[k - 1], 1)
        for j, tau_hat in seen[k].items():
            others = [i for i in range(3) if i != j]
            assert np.abs(tau_hat[:, others] - own[:, others]).max() > 1e-6
