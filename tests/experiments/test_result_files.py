"""A run's files: summary.json is written last, so its presence marks a finished run."""

import json

import numpy as np
import pytest

from experiments import plotting
from experiments.results import converged, is_timing, write_result
from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc.controllers.base import Command, StepStats
from sqpmpc.controllers.status import OK
from sqpmpc.simulation import simulate


class _Zero:
    name, horizon = "zero", None

    def reset(self):
        pass

    def command(self, t, x):
        return Command(np.zeros(3), np.zeros(4), StepStats(status=OK, solve_ms=0.0))


def _result(steps=5):
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    return simulate(lambda x, tau: x, _Zero(), reference, np.zeros(6), steps, 0.1,
                    channels=vehicle.channels)


def test_a_write_that_fails_at_its_plots_leaves_no_summary(tmp_path, monkeypatch):
    def broken(result, out_dir):
        raise OSError("disk full")

    monkeypatch.setattr(plotting, "save_run_plots", broken)
    with pytest.raises(OSError, match="disk full"):
        write_result(_result(), tmp_path)
    assert (tmp_path / "trajectory.csv").exists()  # written before the plots
    assert not (tmp_path / "summary.json").exists()  # so the run does not look finished
    summary = write_result(_result(), tmp_path / "again", plots=False)
    assert json.loads((tmp_path / "again" / "summary.json").read_text())["steps"] == 5
    assert summary["steps"] == 5


def test_a_run_converges_only_if_whole_finite_and_close_at_its_end():
    result = _result(30)  # the craft stays at the origin while the sine moves on: not close
    assert result.final_error(1.0) > 0.05 and not converged(result, 1.0)
    near = type(result)(**{**result.__dict__, "x_d": result.x.copy()})  # on its reference
    assert converged(near, 1.0)
    assert not converged(type(near)(**{**near.__dict__, "stop_reason": "keyboard_interrupt"}),
                         1.0)
    blown = near.x.copy()
    blown[-1, 0] = np.inf
    assert not converged(type(near)(**{**near.__dict__, "x": blown}), 1.0)


@pytest.mark.parametrize("name, timing", [("solve_wall_ms", True), ("handoff_wall_ms", True),
                                          ("wall_s", True), ("t_proc_ms", False),
                                          ("solve_ms", False), ("sqp_iter", False)])
def test_a_column_measures_the_machine_when_its_name_holds_wall_(name, timing):
    assert is_timing(name) is timing
