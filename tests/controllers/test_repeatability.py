"""Repeatability: the same inputs give the same files, apart from the timing columns.

rDMPC decides by its clock (Algorithm 3). On the default cost clock every decision is a
function of the inputs, so two runs agree bit for bit on any machine, under any load;
only the columns that measure the machine (their names hold ``wall_``) differ.
"""

import csv
import io
import json

import numpy as np
import pytest

from experiments.results import is_timing
from experiments.runs import RunConfig, build_controller, run, run_and_write
from experiments.sweep import TIMING_COLUMNS
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import CONTROLLERS
from sqpmpc.controllers.status import OK
from sqpmpc.simulation import simulate

#: rDMPC with a budget that binds on the cost clock: deadline stops and adaptation.
BINDING = RunConfig(controller="rdmpc", trajectory="eight", steps=60, time_budget=2e-4,
                    adapt_horizon=True)


def _without_timing(value):
    if isinstance(value, dict):
        return {k: _without_timing(v) for k, v in value.items() if not is_timing(k)}
    return value


def _csv_without_timing(text: str) -> list[list[str]]:
    rows = list(csv.reader(io.StringIO(text)))
    keep = [i for i, name in enumerate(rows[0]) if not is_timing(name)]
    return [[row[i] for i in keep] for row in rows]


def test_two_identical_rdmpc_runs_write_identical_files_but_for_timing(tmp_path):
    first = run_and_write(BINDING, tmp_path / "a", plots=False)
    run_and_write(BINDING, tmp_path / "b", plots=False)
    assert first["clock"] == "cost" and first["repeatable"] is True
    for name in ("trajectory.csv", "subproblems.csv"):
        a, b = ((tmp_path / d / name).read_text() for d in ("a", "b"))
        assert _csv_without_timing(a) == _csv_without_timing(b), name
        assert a != b  # the timing columns are there, and they did differ
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in ("a", "b"))
    assert _without_timing(a) == _without_timing(b)
    # the budget bound: the clock decided something in this run
    assert first["deadline_stops_max"] > 0 and first["i_sqp_max_min"] < 500
    assert first["cost_model"] == a["cost_model"] and set(a["cost_model"]) == {
        "step_s", "solve_s", "sqp_iteration_s", "qp_iteration_s"}


def test_a_wall_clock_run_says_it_is_not_repeatable(tmp_path):
    summary = run_and_write(RunConfig(controller="rdmpc", steps=3, clock="wall"),
                            tmp_path, plots=False)
    assert summary["clock"] == "wall" and summary["repeatable"] is False
    assert summary["cost_model"] is None


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_second_simulate_with_the_same_controller_repeats_the_first(controller):
    """reset() restores the whole initial state, and a fresh controller agrees.

    The warm start, the QP workspaces, the assumed trajectories, rDMPC's i_SQP,max, N and
    clock.
    """
    config = BINDING if controller == "rdmpc" else RunConfig(controller=controller,
                                                               trajectory="eight")
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON, duration=10.0)
    law = Backstepping(reference)

    def loop(ctrl):
        return simulate(lambda x, tau: step(x, tau), ctrl, reference,
                        np.array([0.4, -0.3, 0.2, 0.0, 0.0, 0.0]), 40, 0.1,
                        channels=vehicle.channels)

    ctrl = build_controller(config, vehicle, reference, law)
    runs = [loop(ctrl), loop(ctrl), loop(build_controller(config, vehicle, reference, law))]
    for other in runs[1:]:
        np.testing.assert_array_equal(other.x, runs[0].x)
        np.testing.assert_array_equal(other.thrusts, runs[0].thrusts)
        assert other.status == runs[0].status
        np.testing.assert_array_equal(other.qp_iter, runs[0].qp_iter)
        assert ([_without_timing(s.extra) for s in other.stats]
                == [_without_timing(s.extra) for s in runs[0].stats])


def test_a_second_simulate_repeats_the_gap_to_the_centralized_optimum():
    """--diagnose-gap's tight centralized solver is reset with its controller."""
    config = RunConfig(controller="dmpc", trajectory="eight", horizon=5, diagnose_gap=True)
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON, duration=10.0)
    ctrl = build_controller(config, vehicle, reference, Backstepping(reference))

    def gaps():
        result = simulate(lambda x, tau: step(x, tau), ctrl, reference,
                          np.array([0.4, -0.3, 0.2, 0.0, 0.0, 0.0]), 20, 0.1,
                          channels=vehicle.channels)
        return [(s.extra["gap_cost_rel"], s.extra["gap_first_input"]) for s in result.stats[1:]]

    first = gaps()
    assert len(first) == 19 and np.isfinite(first).all()
    assert gaps() == first


def test_the_sweeps_timing_columns_are_the_ones_the_rule_names():
    assert all(is_timing(c) for c in TIMING_COLUMNS)
    row_names = ("position_rmse", "sqp_iter_total", "fallbacks", "converged", "run_id")
    assert not any(is_timing(c) for c in row_names)


def test_a_run_repeats_whatever_ran_before_it_in_the_process():
    """A cold run and one after others in the same process: the same rows (no state leaks)."""
    before = run(BINDING)
    run(RunConfig(controller="rdmpc", trajectory="sine", steps=20, time_budget=1e-4))
    after = run(BINDING)
    np.testing.assert_array_equal(before.thrusts, after.thrusts)
    assert before.status == after.status


def test_a_run_warms_its_controller_up_and_resets_it_before_step_0():
    """One command at (0, x0), then reset(): the run's steps are a fresh controller's."""
    calls = []

    class Recording:
        name, horizon = "recording", None

        def reset(self):
            calls.append("reset")

        def command(self, t, x):
            calls.append(("command", t))
            from sqpmpc.controllers import Command, StepStats
            return Command(np.zeros(3), np.zeros(4), StepStats(status=OK, solve_ms=0.0))

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON, duration=5.0)
    simulate(lambda x, tau: x, Recording(), reference, np.zeros(6), 2, 0.1,
             channels=vehicle.channels)
    assert calls == ["reset", ("command", 0.0), "reset", ("command", 0.0), ("command", 0.1)]
    calls.clear()
    simulate(lambda x, tau: x, Recording(), reference, np.zeros(6), 1, 0.1,
             channels=vehicle.channels, warm_up=False)
    assert calls == ["reset", ("command", 0.0)]


def test_no_step_of_a_wall_clock_rdmpc_compiles_or_loads_a_kernel():
    """simulate()'s warm-up takes every path of a step, deadlines off, in a fresh process.

    A kernel first needed inside a step would compile there (an empty cache) or load from
    numba's cache, and a wall-clock rDMPC could fall back for it. The child process
    (tests/controllers/first_steps_worker.py) lists the kernels each step's command
    loaded: none after the warm-up, which loads them all.
    """
    import json
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    child = subprocess.run([sys.executable, "-m", "tests.controllers.first_steps_worker",
                            "rdmpc", "wall"], cwd=root, capture_output=True, text=True,
                           check=True)
    loaded = json.loads(child.stdout)
    assert "models.falcon.kernels.rollout" in loaded["warm_up"]  # the subproblems ran
    assert loaded["steps"] == [[]] * 5
