"""Properties that catch single-line bugs: the plant, the law's gains, the search."""

import dataclasses
import json

import numpy as np
import pytest

from experiments.runs import RunConfig, run
from models.falcon import FALCON, Backstepping, FalconReference, step
from models.falcon.backstepping import rotation
from models.trajectories import trajectory_by_name
from sqpmpc import SQPSolver
from sqpmpc.condensing import cost
from sqpmpc.controllers import centralized_ocp
from sqpmpc.controllers.status import OK, Fallback, StepStatus, fallback
from sqpmpc.sqp import SQPSettings, SQPStatus


@pytest.mark.parametrize("controller", ["bsc", "nmpc", "mdmpc"])
def test_every_recorded_step_is_the_plant_under_the_recorded_command_and_disturbance(controller):
    """x(k+1) = plant(x(k), tau(k) + w(k)) at every recorded step.

    A plant that ignored w, or applied another command than the recorded one, fails here.
    """
    result = run(RunConfig(controller=controller, trajectory="eight", steps=60,
                           plant_error=0.2, disturbance="paper", disturbance_scale=2.0))
    plant = FALCON.with_hydrodynamic_error(0.2)
    assert np.abs(result.disturbance).max() > 10.0  # the disturbance is there to matter
    # the position error is the planar distance to the reference (m)
    np.testing.assert_allclose(result.position_error(), np.hypot(*(result.x - result.x_d)[:, :2].T))
    for k in range(result.steps):
        expected = step(result.x[k], result.tau[k] + result.disturbance[k], plant, 0.1)
        np.testing.assert_allclose(result.x[k + 1], expected, rtol=0, atol=1e-12)


def test_each_backstepping_gain_enters_the_law_where_23_puts_it():
    """h = ... - R^T K_p eta~ - R^T K_d s is linear in each gain.

    The change of h with a gain is built here from the gain and the law's terms, so a
    swap of K_p and K_d fails.
    """
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    base = Backstepping(reference)
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, t = rng.normal(size=6) * [1, 1, 1, 0.5, 0.3, 0.2], 0.1 * int(rng.integers(0, 200))
        terms = base.terms(t, x)
        R = rotation(x[2])
        dKp, dKd = np.diag(rng.uniform(0.5, 3, 3)), np.diag(rng.uniform(0.5, 3, 3))
        h0 = base.law(t, x)
        with_kp = Backstepping(reference, K_p=np.eye(3) + dKp).law(t, x)
        with_kd = Backstepping(reference, K_d=np.eye(3) + dKd).law(t, x)
        np.testing.assert_allclose(with_kp - h0, -R.T @ dKp @ terms.eta_err, atol=1e-9)
        np.testing.assert_allclose(with_kd - h0, -R.T @ dKd @ terms.s, atol=1e-9)
        # V = 1/2 s^T M* s + 1/2 eta~^T K_p eta~: K_p enters V by its quadratic form only
        dV = Backstepping(reference, K_p=np.eye(3) + dKp).value(t, x) - base.value(t, x)
        assert dV == pytest.approx(0.5 * terms.eta_err @ dKp @ terms.eta_err, abs=1e-9)


def test_the_line_search_cuts_a_step_that_overshoots_and_keeps_sufficient_decrease():
    """The step -2 e from U* + e passes the optimum U* by as much again.

    Armijo refuses it, the search halves it, and the cut step lowers the cost enough.
    """
    from models.falcon import FalconVehicle
    from sqpmpc.condensing import condense
    from sqpmpc.controllers import NMPC

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    nmpc, x = NMPC(vehicle, reference, horizon=5), np.array([0.5, 0, 0, 0, 0, 0.0])
    for k in range(50):
        x = step(x, nmpc.command(k * 0.1, x).tau)
    ocp = centralized_ocp(vehicle, 5)
    x_ref = reference.states(5.0 + np.arange(6) * 0.1, x)
    settings = SQPSettings(armijo=1e-4, backtrack=0.5, step_tol=1e-10, kkt_tol=1e-12,
                           max_iter=100, warn=False)
    solver = SQPSolver(ocp, settings=settings, compiled=False)
    optimum = solver.solve(x, x_ref, U0=nmpc.warm_start(5.0)).U
    assert np.abs(optimum).max() < 400.0  # unsaturated: the cost is smooth around it
    params, u_ref, W, R = np.zeros((5, 9)), np.zeros((5, 4)), ocp.stage_weights, ocp.R
    e = np.random.default_rng(0).normal(scale=5.0, size=(5, 4))
    U = optimum + e
    X, A, B = ocp.dynamics.linearize(x, U, params)
    J, grad, _ = condense(X, A, B, U, x_ref, u_ref, W, R)
    d = -2.0 * e
    slope = float(grad @ d.ravel())
    full = cost(ocp.dynamics.rollout(x, U + d, params), U + d, x_ref, u_ref, W, R)
    assert slope < 0 and full > J + settings.armijo * slope  # Armijo refuses the full step
    from sqpmpc import kernel

    solver.prepare(x, x_ref, U0=U)  # the workspace at U: its cost and linearization
    state = solver._arrays.state
    assert state[0]["J"] == J and state[0]["feasible"]
    state[0]["slope"] = slope
    accepted, J_try = kernel.line_search_entry(solver._driver.ws, d)
    alpha = state[0]["alpha"]
    assert accepted and alpha == 0.5  # halved once: back at the optimum, to first order
    assert J_try <= J + settings.armijo * alpha * slope
    np.testing.assert_allclose(solver._arrays.U_try, optimum, atol=0.5)
    state[0]["slope"] = -slope  # an ascent direction is never accepted
    assert not kernel.line_search_entry(solver._driver.ws, -d)[0]


class _Origin:
    """The reference of the unit-mass craft below: rest at the origin."""

    name = "origin"

    def states(self, t, x_now=None):
        return np.zeros((np.size(t), 2))


def _unit_mass(x, tau):
    """A 1-DOF craft of unit mass, [p (m), v (m/s)], Euler at 0.1 s."""
    return x + 0.1 * np.array([x[1], tau[0]])


def _unit_mass_channels():
    """Its one force, its two thrusters (half the force each), its 1-D position."""
    from sqpmpc.vehicle import Channels

    return Channels(states=("p", "v"), forces=("F",), thrusters=("left", "right"),
                    position=(0,), pose=(0,))


def test_the_closed_loop_and_its_files_take_any_vehicle_by_its_channels(tmp_path):
    """A 1-DOF craft with one force and two thrusters, not a Falcon: names come from it."""
    from experiments.results import summarize, trajectory_columns, write_result
    from sqpmpc.controllers.base import Command, StepStats
    from sqpmpc.simulation import simulate

    channels = _unit_mass_channels()

    class Hold:  # a PD law on the position, split over the two thrusters
        name, horizon = "pd", None

        def reset(self):
            pass

        def command(self, t, x):
            force = -4.0 * x[0] - 3.0 * x[1]
            return Command(np.array([force]), np.array([force, force]) / 2,
                           StepStats(status=OK, solve_ms=0.0))

    result = simulate(_unit_mass, Hold(), _Origin(), [1.0, 0.0], 200, 0.1, channels=channels)
    np.testing.assert_allclose(result.position_error(), np.abs(result.x[:, 0]))
    assert result.final_error(1.0) < 0.05
    write_result(result, tmp_path)  # with its plots, by default
    header = (tmp_path / "trajectory.csv").read_text().splitlines()[0].split(",")
    assert header == trajectory_columns(channels)
    assert header[:7] == ["t", "p", "v", "p_d", "F", "left", "right"]
    assert summarize(result)["converged"] and (tmp_path / "thrusts.png").exists()
    # the largest force of each channel over the run
    assert summarize(result)["max_abs_force"] == pytest.approx(np.abs(result.tau).max(axis=0))
    # a result that records no dt (one built by hand) takes it from its time grid
    assert summarize(dataclasses.replace(result, meta={}))["dt"] == pytest.approx(0.1)
    # numpy values in the record are plain JSON: an integer, a list, NaN as null
    tagged = dataclasses.replace(result, meta={**result.meta, "seed": np.int64(3),
                                               "x0": np.array([1.0, np.nan])})
    write_result(tagged, tmp_path / "tagged", plots=False)
    on_disk = json.loads((tmp_path / "tagged" / "summary.json").read_text())
    assert on_disk["seed"] == 3 and type(on_disk["seed"]) is int
    assert on_disk["x0"] == [1.0, None]


def test_a_run_interrupted_at_its_first_step_still_writes_its_files(tmp_path):
    """KeyboardInterrupt before any command: the files say so, nothing raises."""
    import json

    from experiments.results import write_result
    from models.falcon import FalconVehicle
    from sqpmpc.simulation import simulate

    class Interrupted:
        name, horizon = "interrupted", None

        def reset(self):
            pass

        def command(self, t, x):
            raise KeyboardInterrupt

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    result = simulate(lambda x, tau: x, Interrupted(), reference, np.zeros(6), 50, 0.1,
                      channels=vehicle.channels)
    assert result.steps == 0 and result.stop_reason == "keyboard_interrupt"
    summary = write_result(result, tmp_path, plots=True)
    on_disk = json.loads((tmp_path / "summary.json").read_text())
    assert on_disk["interrupted"] and on_disk["steps"] == 0 and not on_disk["converged"]
    assert summary["max_abs_force"] == [] and summary["max_abs_thrust"] == 0.0
    assert len((tmp_path / "trajectory.csv").read_text().splitlines()) == 2  # header, x(0)


def test_a_command_clipped_by_more_than_rounding_is_marked_and_a_fallback_keeps_its_reason():
    from models.falcon import FalconVehicle
    from sqpmpc.controllers.base import PRECLIP_TOL, SafeCommand, StepStats

    safe = SafeCommand(FalconVehicle(), None)
    ok = StepStats(status=OK, solve_ms=1.0)
    clipped = safe.command(np.array([600.0, 0, 0, 0]), ok)
    assert str(clipped.stats.status) == "fallback:clipped"
    assert clipped.stats.preclip_excess == pytest.approx(100.0)
    assert np.abs(clipped.thrusts).max() == 500.0
    assert str(safe.command(np.array([500.0 + PRECLIP_TOL / 2, 0, 0, 0]), ok).stats.status) == "ok"
    failed = StepStats(status=fallback(Fallback.QP_FAILED), solve_ms=1.0)
    assert str(safe.command(np.array([600.0, 0, 0, 0]), failed).stats.status) == (
        "fallback:qp_failed")


@pytest.mark.parametrize("law", [None, "nan"])
def test_the_auxiliary_thrust_without_a_finite_law_is_zero(law):
    from models.falcon import FalconVehicle
    from sqpmpc.controllers.base import SafeCommand

    class NaNLaw:
        def law(self, t, x):
            return np.full(3, np.nan)

    safe = SafeCommand(FalconVehicle(), None if law is None else NaNLaw())
    np.testing.assert_array_equal(safe.auxiliary(0.0, np.zeros(6)), np.zeros(4))
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    finite = SafeCommand(FalconVehicle(), Backstepping(reference)).auxiliary(0.0, np.zeros(6))
    assert np.isfinite(finite).all() and np.abs(finite).max() > 1.0  # B+ h(x) of a real law


def test_the_falcon_allocation_is_the_pseudo_inverse_of_its_thruster_matrix():
    from models.falcon import B, FalconVehicle, allocate, generalize

    tau = np.array([[100.0, -50.0, 20.0], [0.0, 30.0, -10.0]])  # rows of (X, Y, N)
    thrusts = allocate(tau)
    np.testing.assert_allclose(generalize(thrusts), tau, atol=1e-9)  # B B+ = I (rank 3)
    # the least-norm thrusts: orthogonal to B's null space
    null = np.linalg.svd(B)[2][-1]
    np.testing.assert_allclose(thrusts @ null, 0.0, atol=1e-9)
    vehicle = FalconVehicle()
    np.testing.assert_allclose(vehicle.allocate(tau[0]), thrusts[0], rtol=1e-12)
    np.testing.assert_allclose(vehicle.generalize(thrusts[0]), tau[0], atol=1e-9)


def test_an_interrupted_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path, monkeypatch):
    import os

    from experiments.results import atomic_write

    path = tmp_path / "summary.json"
    atomic_write(path, "old")

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, "new")
    assert path.read_text() == "old" and list(tmp_path.iterdir()) == [path]


def test_a_plant_state_that_turns_non_finite_ends_the_run_with_that_step_recorded():
    from models.falcon import FalconVehicle
    from sqpmpc.controllers import BacksteppingController
    from sqpmpc.simulation import simulate

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    calls = []

    def plant(x, tau):
        calls.append(1)
        return step(x, tau) * (np.nan if len(calls) == 4 else 1.0)

    result = simulate(plant, BacksteppingController(vehicle, Backstepping(reference)), reference,
                      np.array([0.5, 0, 0, 0, 0, 0.0]), 50, 0.1, channels=vehicle.channels)
    assert result.stop_reason == "non_finite_state" and result.steps == 4
    assert result.x.shape == (5, 6) and np.isnan(result.x[-1]).all()
    assert np.isfinite(result.x[:-1]).all() and result.t[-1] == pytest.approx(0.4)


def test_the_controllers_record_non_convergence_instead_of_warning():
    import warnings

    from models.falcon import FalconVehicle
    from sqpmpc.controllers import NMPC

    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    ctrl = NMPC(FalconVehicle(), reference, settings=SQPSettings(max_iter=1, kkt_tol=1e-14))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an SQPConvergenceWarning would raise here
        cmd = ctrl.command(0.0, np.array([0.5, 0, 0, 0, 0, 0.0]))
    assert cmd.stats.subproblems[0].sqp_status.value == "max_iterations"


def test_a_reference_input_enters_the_cost_of_a_checked_solve():
    from models.falcon import FalconVehicle

    vehicle = FalconVehicle()
    ocp = centralized_ocp(vehicle, 5)
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    x0 = np.array([0.5, 0, 0, 0, 0, 0.0])
    x_ref = reference.states(np.arange(6) * 0.1, x0)
    u_ref = np.full((5, 4), 300.0)
    for compiled in (True, False):
        result = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled).solve(
            x0, x_ref, u_ref=u_ref)
        assert result.cost == pytest.approx(
            cost(result.X, result.U, x_ref, u_ref, ocp.stage_weights, ocp.R), rel=1e-12)
        assert result.cost != pytest.approx(
            cost(result.X, result.U, x_ref, np.zeros_like(u_ref), ocp.stage_weights, ocp.R))


def _scripted_run(forces, x0=(1.0, 0.0), progress=None, extras=None, subproblems=None):
    """A unit mass under a scripted force sequence, its reference the origin (no solver).

    ``subproblems`` names, per step, the subproblems that step records.
    """
    from sqpmpc.controllers.base import Command, StepStats, SubproblemStats
    from sqpmpc.simulation import simulate

    class Script:
        name, horizon = "script", None

        def reset(self):
            self.k = 0

        def command(self, t, x):
            force, extra = forces[self.k], (extras[self.k] if extras else {})
            names = subproblems[self.k] if subproblems else ()
            subs = tuple(SubproblemStats(n, 0.25, 2, 30, SQPStatus.CONVERGED, 1e3, 2e3)
                         for n in names)
            self.k += 1
            return Command(np.array([force]), np.array([force, force]) / 2,
                           StepStats(status=OK, solve_ms=0.5, extra=extra, subproblems=subs))

    return simulate(_unit_mass, Script(), _Origin(), list(x0), len(forces), 0.1,
                    channels=_unit_mass_channels(), progress=progress)


def test_a_runs_error_and_chatter_are_the_means_over_their_windows():
    forces = [0.0, 2.0, -1.0, 3.0, 3.0, -2.0, 0.5, 0.0, 1.0, -1.0]  # N
    ticks = []
    result = _scripted_run(forces, progress=ticks.append)
    assert result.steps == 10 and sum(ticks) == 10  # progress: one tick a step
    p = result.x[:, 0]
    np.testing.assert_allclose(result.tau[:, 0], forces)
    t = 0.1 * np.arange(11)
    for window in (0.0, 0.25, 0.3, 1.0):  # s; the last sample at 1.0 s
        assert result.final_error(window) == pytest.approx(
            np.abs(p[t >= 1.0 - window - 1e-12]).mean(), rel=1e-12)
    for after in (0.0, 0.35, 0.6):  # s: the steps from t >= after on
        tail = np.array(forces)[t[:-1] >= after]
        assert result.chatter(after)[0] == pytest.approx(np.abs(np.diff(tail)).mean())
    assert result.chatter(0.9)[0] == 0.0  # one step left: no change to measure


def test_a_run_that_blows_up_stops_there_with_infinite_error():
    ticks = []
    result = _scripted_run([1.0, np.inf, 0.0, 0.0], progress=ticks.append)
    assert result.stop_reason == "non_finite_state" and result.interrupted
    assert result.steps == 2 and sum(ticks) == 2 and result.x.shape == (3, 2)
    assert result.final_error(1.0) == np.inf


def test_trajectory_csv_holds_every_recorded_value_of_each_step():
    import csv

    from experiments.results import trajectory_csv

    result = run(RunConfig(controller="nmpc", trajectory="eight", steps=4))
    rows = list(csv.DictReader(trajectory_csv(result).splitlines()))
    channels = result.channels
    assert len(rows) == result.steps + 1  # and the final state
    for k, row in enumerate(rows[:-1]):
        assert float(row["t"]) == result.t[k]
        assert [float(row[n]) for n in channels.states] == list(result.x[k])
        assert [float(row[n]) for n in channels.forces] == list(result.tau[k])
        assert [float(row[n]) for n in channels.thrusters] == list(result.thrusts[k])
        assert float(row["solve_wall_ms"]) == result.solve_ms[k] > 0.0
        assert int(row["sqp_iter"]) == result.sqp_iter[k]
        assert int(row["qp_iter"]) == result.qp_iter[k]
        assert StepStatus.parse(row["status"]) == result.status[k]
        assert float(row["preclip_excess"]) == result.stats[k].preclip_excess
    assert [float(rows[-1][n]) for n in channels.states] == list(result.x[-1])
    assert rows[-1]["solve_wall_ms"] == rows[-1]["status"] == ""


def test_a_step_without_one_of_the_subproblems_leaves_its_cells_empty():
    import csv

    from experiments.results import subproblems_csv

    result = _scripted_run([0.0, 1.0, 2.0],
                           subproblems=[("surge", "sway"), ("surge",), ("surge", "sway")])
    header, *rows = csv.reader(subproblems_csv(result).splitlines())
    assert all(len(row) == len(header) for row in rows)
    sway = [i for i, name in enumerate(header) if name.startswith("sway_")]
    assert len(sway) == 5 and [rows[1][i] for i in sway] == [""] * 5
    assert [rows[0][i] for i in sway] == ["0.25", "2", "30", "converged", "0"]


def test_a_step_without_an_extra_leaves_its_cell_empty():
    from experiments.results import subproblems_csv

    result = _scripted_run([0.0, 1.0, 2.0], extras=[{"budget_ms": 2.5}, {}, {"budget_ms": 4.0}])
    lines = subproblems_csv(result).splitlines()
    column = lines[0].split(",").index("budget_ms")
    assert [line.split(",")[column] for line in lines[1:]] == ["2.5", "", "4.0"]
