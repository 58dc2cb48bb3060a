"""The four MPC controllers in closed loop."""

import dataclasses

import numpy as np
import pytest

from experiments.results import CONVERGED_TOL, summarize
from experiments.runs import RunConfig, build_controller, run
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, kernels, step
from models.trajectories import trajectory_by_name
from sqpmpc.clock import CostClock, CostModel
from sqpmpc.controllers import DMPC, NMPC, RDMPC
from sqpmpc.controllers.base import PRECLIP_TOL, shift
from sqpmpc.controllers.communication import Communication, Network
from sqpmpc.controllers.distributed import AssumedThrusts
from sqpmpc.controllers.status import OK, RELAXED
from sqpmpc.errors import InvalidParameterError
from sqpmpc.qp import OSQPBackend
from sqpmpc.simulation import simulate
from tests.problems import ReadingClock


@pytest.fixture(scope="module")
def runs():
    """All four MPC controllers on both cases, N = 5, the paper's settings."""
    return {
        (c, tr): run(RunConfig(controller=c, trajectory=tr))
        for c in ("nmpc", "dmpc", "mdmpc", "rdmpc")
        for tr in ("sine", "eight")
    }


def test_every_controller_converges_with_horizon_five(runs):
    for key, result in runs.items():
        err = summarize(result)["mean_position_error_last_10s"]
        assert err < CONVERGED_TOL, f"{key}: mean error over the last 10 s {err:.4f} m"


def test_computed_commands_stay_within_the_limits_before_any_clipping(runs):
    """Thrusts (500 N) and distributed generalized forces (318 N, N m), as computed.

    Checked before SafeCommand clips them; after the clip the check could not fail.
    """
    for (controller, _), result in runs.items():
        assert np.all(np.isfinite(result.thrusts))
        assert result.preclip_excess.max() <= 1e-6, controller
        assert summarize(result)["clipped_steps"] == 0


def test_a_command_beyond_the_limits_is_recorded_and_not_applied():
    """With tau_max above what the thrusters can allocate, DMPC computes excess thrust."""
    vehicle = FalconVehicle(force_limit=480.0)  # the thrusters allocate at most ~318 N
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    law = Backstepping(reference)
    result = simulate(lambda x, tau: step(x, tau), DMPC(vehicle, reference, horizon=5, law=law),
                      reference, np.array([2.0, -2.0, 1.5, 0.0, 0.0, 0.0]), 40, 0.1,
                      channels=vehicle.channels)
    excessive = result.preclip_excess > 1e-6
    assert excessive.any()  # the accounting sees it
    assert all(str(s) == "fallback:thrust_limit"
               for s, e in zip(result.status, excessive, strict=True) if e)
    assert summarize(result)["max_preclip_excess"] == pytest.approx(result.preclip_excess.max())


@pytest.mark.parametrize("trajectory", ["sine", "eight"])
@pytest.mark.parametrize("form", ["paper", "sampled"])
@pytest.mark.parametrize("plant_error", [0.0, 0.2])
def test_mdmpc_contraction_holds_at_every_unrelaxed_step(trajectory, form, plant_error):
    """Each form's condition, recomputed from the recorded state and command.

    paper, (20d): Vdot(x(0), tau(0)) <= Vdot(x(0), h(x(0))). sampled: V at the next
    instant under the controller's Euler model, tau held, at most V under h held. Under
    the 20% plant (and the paper's disturbance) the condition is still the model's.
    """
    result = run(RunConfig(controller="mdmpc", trajectory=trajectory, contraction=form,
                           plant_error=plant_error,
                           disturbance="paper" if plant_error else "none", steps=200))
    law = Backstepping(FalconReference(trajectory_by_name(trajectory), FALCON, duration=40.0))
    theta = FALCON.as_array()
    checked = 0
    for k in range(result.steps):
        if result.status[k] != OK:
            continue
        t, x, tau = result.t[k], result.x[k], result.tau[k]
        h = law.law(t, x)
        if form == "paper":
            bound = law.vdot(t, x, h)
            assert law.vdot(t, x, tau) <= bound + 1e-4 * (1 + abs(bound))
        else:
            def next_value(command, t=t, x=x):
                return law.value(t + 0.1, kernels.step(x, command, theta, 0.1, kernels.EULER))

            bound = next_value(h)
            assert next_value(tau) <= bound + 1e-6 * (1 + abs(bound))
        checked += 1
    assert checked > 0.9 * result.steps
    # On Case II the law asks for more than tau_max at some steps: those are relaxed.
    assert set(result.status) <= {OK, RELAXED}


def test_dmpc_assumed_trajectories_are_the_shifted_solutions():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    dmpc = build_controller(RunConfig(controller="dmpc"), vehicle, reference, law)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    dmpc.reset()
    dmpc.command(0.0, x)
    for k in range(1, 4):
        previous_hat = dmpc.assumed.current.copy()
        x = vehicle.step(x, vehicle.generalize(vehicle.allocate(previous_hat[0])))
        dmpc.command(k * 0.1, x)
        # Step 3: the assumed states integrate the assumed thrusts from the measured state.
        for X_hat in dmpc.last_step.assumed_states:
            np.testing.assert_allclose(X_hat, vehicle.rollout(x, previous_hat), rtol=1e-12)
        # (16): the new assumed thrusts are the shifted solutions of this step.
        np.testing.assert_array_equal(dmpc.assumed.current, shift(dmpc.last_step.solution))
        assert np.all(dmpc.assumed.current[-1] == dmpc.assumed.current[-2])


def test_dmpc_with_delayed_neighbours_tracks():
    result = run(RunConfig(controller="dmpc", trajectory="sine", latency=1))
    assert summarize(result)["mean_position_error_last_10s"] < CONVERGED_TOL


class FakeClock:
    """A clock whose every reading advances by a set processing time."""

    def __init__(self):
        self.now, self.cost = 0.0, 0.0

    def __call__(self):
        self.now += self.cost
        return self.now


def test_rdmpc_lowers_and_raises_the_iteration_cap():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    clock = FakeClock()
    ctrl = RDMPC(
        vehicle,
        reference,
        law=Backstepping(reference),
        horizon=5,
        t_max=0.1,
        i_max=500,
        alpha=0.5,
        delta_i1=10,
        delta_i2=10,
        clock=ReadingClock(clock),
        stop_at_deadline=False,  # step 8 alone: every step runs to its cap
    )
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    clock.cost = 0.2  # over budget: down by Delta i_1 per step
    caps = [ctrl.command(0.1 * k, x).stats.extra["i_sqp_max"] for k in range(3)]
    assert caps == [500, 490, 480] and ctrl.i_max == 470
    clock.cost = 0.07  # between alpha t_max and t_max: unchanged
    ctrl.command(0.3, x)
    assert ctrl.i_max == 470
    clock.cost = 0.01  # below alpha t_max: up by Delta i_2
    ctrl.command(0.4, x)
    assert ctrl.i_max == 480


def test_rdmpc_cap_never_drops_below_one_and_horizon_adapts():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = RDMPC(
        vehicle,
        reference,
        law=Backstepping(reference),
        horizon=5,
        i_max=15,
        adapt_horizon=True,
        min_horizon=3,
    )
    for _ in range(5):
        ctrl.adapt(1.0)
    assert ctrl.i_max == 1 and ctrl.current_horizon == 3
    ctrl.adapt(0.0)
    assert ctrl.current_horizon == 4 and ctrl.i_max == 1
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    cmd = ctrl.command(0.0, x)
    assert cmd.stats.extra["horizon"] == 4 and cmd.stats.sqp_iter <= 3
    assert cmd.stats.preclip_excess <= PRECLIP_TOL  # as computed, before SafeCommand's clip


def test_rdmpc_by_default_keeps_its_horizon_and_adapts_only_its_iteration_limit():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = RDMPC(FalconVehicle(), reference, law=Backstepping(reference), horizon=5, i_max=15)
    for _ in range(5):  # over budget at i_SQP,max = 1: Algorithm 3 as the paper states it
        ctrl.adapt(1.0)
    assert ctrl.i_max == 1 and ctrl.current_horizon == 5
    ctrl.adapt(0.0)
    assert ctrl.i_max == 1 + ctrl.delta_i2 and ctrl.current_horizon == 5


def test_rdmpc_shortening_its_horizon_step_by_step_refits_its_assumed_thrusts():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = RDMPC(FalconVehicle(), reference, law=Backstepping(reference), horizon=5, i_max=1,
                 t_max=1e-9, adapt_horizon=True, min_horizon=3, apply_late=True,
                 stop_at_deadline=False)  # every step over budget: N shrinks by one a step
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    horizons = []
    for k in range(4):
        cmd = ctrl.command(k * 0.1, x)
        horizons.append(cmd.stats.extra["horizon"])
        assert np.isfinite(cmd.tau).all()
        assert ctrl.assumed.current.shape == (int(horizons[-1]), 3)  # (N, n_force)
    assert horizons == [5, 4, 3, 3]


def test_rdmpc_with_a_binding_budget_adapts_and_converges():
    result = run(RunConfig(controller="rdmpc", trajectory="sine", time_budget=2e-4))
    caps = [s.extra["i_sqp_max"] for s in result.stats]
    assert caps[0] == 500 and min(caps) < 500
    assert np.all(np.diff(caps[:40]) <= 0)
    assert summarize(result)["mean_position_error_last_10s"] < CONVERGED_TOL


def test_rdmpc_shortens_n_only_after_an_overrun_at_one_iteration_and_then_keeps_its_budget():
    """Algorithm 3 with N adapted, at N = 10 on the budget of mDMPC's median step at N = 5.

    There one SQP iteration a subproblem overruns t_max at N = 10, so the cap falls to 1
    and N must fall too; each fall follows a late step (step 8), and once N fits, no step
    is late.
    """
    from experiments.paper.measures import step_times

    mdmpc = run(RunConfig(controller="mdmpc", trajectory="sine", horizon=5, steps=60))
    budget = float(np.median(step_times(mdmpc, "cost", 5)))
    result = run(RunConfig(controller="rdmpc", trajectory="sine", horizon=10, steps=80,
                           time_budget=budget, i_sqp_max=10, delta_i1=1, delta_i2=1,
                           adapt_horizon=True))
    horizon, cap, t_proc = (np.array([s.extra[k] for s in result.stats])
                            for k in ("horizon", "i_sqp_max", "t_proc_ms"))
    late = t_proc > budget * 1e3
    assert horizon.max() == 10 and horizon.min() < 10 and cap.min() < 10
    fell = np.nonzero(np.diff(horizon) < 0)[0]
    assert fell.size and np.all(late[fell]) and np.all(cap[fell] == 1)
    assert not late[50:].any()


def test_rdmpcs_warm_up_solves_every_subproblem_past_its_deadline_and_keeps_its_settings():
    """The warm-up's command ignores the deadline (no subproblem skipped), then restores it."""
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = RDMPC(FalconVehicle(), reference, law=Backstepping(reference), horizon=5,
                 t_max=1e-9)  # every deadline has passed before the first subproblem
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.warm_up(0.0, x)
    assert ctrl.stop_at_deadline and len(ctrl.last_step.assumed_states) == 3  # all solved
    ctrl.reset()
    cmd = ctrl.command(0.0, x)
    assert cmd.stats.extra["deadline_stops"] > 0 and len(ctrl.last_step.assumed_states) < 3


def test_concurrent_subproblems_refuse_a_shared_backend_instance():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    with pytest.raises(InvalidParameterError, match="backend name"):
        DMPC(vehicle, reference, horizon=5, backend=OSQPBackend(), parallel=True)


def test_rdmpc_stops_between_subproblems_at_its_deadline_with_the_feasible_start():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    clock = FakeClock()
    ctrl = RDMPC(vehicle, reference, law=law, horizon=5, t_max=1.0, clock=ReadingClock(clock),
                 deadline_fraction=0.35)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.command(0.0, x)  # step 1 (the centralized solve) and a first update, on time
    # Readings 0.2 s apart: the start, one before each subproblem (0.2: solve; 0.4 and
    # 0.6: past the 0.35 s deadline), the end (0.8 s, within t_max: not late).
    clock.cost = 0.2
    cmd = ctrl.command(0.1, x)
    assert str(cmd.stats.status) == "fallback:deadline"
    assert cmd.stats.extra["deadline_stops"] == 2  # sway and yaw were not solved
    solved, skipped = cmd.stats.subproblems[0], cmd.stats.subproblems[1:]
    assert solved.sqp_iter > 0 and all(s.sqp_iter == 0 for s in skipped)
    h = law.law(0.1, x)
    # the skipped subsystems apply their feasible start: h_j, within the force limit
    np.testing.assert_allclose(cmd.tau[1:], np.clip(h[1:], -318.0, 318.0), atol=1e-9)
    assert ctrl.contracts(0.1, x, cmd.tau) or str(cmd.stats.status) != "ok"


def test_a_subproblem_stopped_in_its_solve_and_two_skipped_are_three_deadline_stops():
    """A cost clock that charges 1 ms per QP iteration and variable, against a 5 ms deadline.

    Surge's solve passes the deadline in its first QP and stops after it; sway and yaw
    are skipped, and their records say so.
    """
    from sqpmpc.clock import CostClock, CostModel

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    clock = CostClock(CostModel(qp_iteration_s=1e-3))
    ctrl = RDMPC(FalconVehicle(), reference, law=Backstepping(reference), horizon=5,
                 t_max=0.01, clock=clock)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.command(0.0, x)
    cmd = ctrl.command(0.1, x)
    assert cmd.stats.extra["deadline_stops"] == 3
    surge, *skipped = cmd.stats.subproblems
    assert surge.sqp_iter == 1 and surge.sqp_status.value == "stopped_at_deadline"
    assert [(s.sqp_iter, s.sqp_status.value) for s in skipped] == [(0, "deadline")] * 2
    # the clock advanced by exactly what the step was charged
    model = clock.model
    assert cmd.stats.extra["t_proc_ms"] == pytest.approx(
        1e3 * (model.step_s + model.solve_cost(5, 1, surge.qp_iter)), rel=1e-12)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_solve_past_its_deadline_stops_after_one_iteration(compiled):
    import time

    from sqpmpc import SQPSolver
    from sqpmpc.controllers import centralized_ocp
    from sqpmpc.sqp import SQPSettings

    ocp = centralized_ocp(FalconVehicle(), 10)
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    x0 = np.array([1.5, -1.0, 1.0, 0.0, 0.0, 0.0])
    x_ref = reference.states(np.arange(11) * 0.1, x0)
    solver = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled)
    assert solver.solve(x0, x_ref).sqp_iterations > 1
    late = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled).solve(
        x0, x_ref, deadline=time.perf_counter())
    assert late.sqp_iterations == 1 and late.status.value == "stopped_at_deadline"
    assert late.message == "stopped at the deadline after 1 QPs"
    assert late.status.usable
    # on a cost clock the deadline is read on the charges: the same stop, on any machine
    on_cost = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled)
    on_cost.clock = CostClock()
    late = on_cost.solve(x0, x_ref, deadline=on_cost.clock.now())
    assert late.sqp_iterations == 1 and late.message == "stopped at the deadline after 1 QPs"
    model = on_cost.clock.model
    assert on_cost.clock.now() == model.solve_cost(40, 1, late.qp_iterations_total)


@pytest.mark.parametrize("compiled", [True, False])
def test_a_cost_clock_deadline_stops_at_the_iteration_whose_charge_reaches_it(compiled):
    """Deadline between the charges after iterations 2 and 3: the solve stops after 3."""
    from sqpmpc import SQPSolver
    from sqpmpc.controllers import centralized_ocp
    from sqpmpc.sqp import SQPSettings

    ocp = centralized_ocp(FalconVehicle(), 10)
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    x0 = np.array([1.5, -1.0, 1.0, 0.0, 0.0, 0.0])
    x_ref = reference.states(np.arange(11) * 0.1, x0)
    free = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled)
    full = free.solve(x0, x_ref)
    assert full.sqp_iterations > 3
    model = CostModel()
    charged = [model.solve_cost(40, i, sum(full.qp_iterations[:i])) for i in (2, 3)]
    solver = SQPSolver(ocp, settings=SQPSettings(warn=False), compiled=compiled)
    solver.clock = CostClock(model)
    cut = solver.solve(x0, x_ref, deadline=0.5 * (charged[0] + charged[1]))
    assert cut.sqp_iterations == 3 and cut.message == "stopped at the deadline after 3 QPs"
    assert cut.qp_iterations == full.qp_iterations[:3]  # the same iterates up to the stop


def test_every_mpc_controller_takes_the_same_keywords_in_one_order():
    import inspect

    from sqpmpc.controllers import DMPC, MDMPC, NMPC, RDMPC

    shared = ["horizon", "law", "backend", "settings", "formulation", "hessian"]
    for cls in (NMPC, DMPC, MDMPC, RDMPC):
        params = list(inspect.signature(cls).parameters.values())
        assert [p.name for p in params[:2]] == ["vehicle", "reference"], cls
        assert all(p.kind is p.KEYWORD_ONLY for p in params[2:]), cls
        names = [p.name for p in params[2:]]
        assert names[:len(shared)] == shared, (cls, names)


def test_dmpc_never_relaxes_and_its_subproblems_say_so():
    """Algorithm 1 has no contraction rows, so nothing can be relaxed."""
    result = run(RunConfig(controller="dmpc", trajectory="eight", steps=15))
    assert all(not sub.relaxed for s in result.stats for sub in s.subproblems)
    assert RELAXED not in result.status


def test_rdmpc_defaults_are_algorithm_3s_and_n_never_grows_past_nominal():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = RDMPC(vehicle, reference, law=Backstepping(reference), horizon=5,
                 adapt_horizon=True)
    assert (ctrl.t_max, ctrl.i_max, ctrl.alpha, ctrl.delta_i1, ctrl.delta_i2) == (
        0.1, 500, 0.5, 10, 10)
    for _ in range(3):  # fast steps at the nominal N: the cap rises, N stays
        ctrl.adapt(0.0)
    assert ctrl.current_horizon == 5 and ctrl.i_max == 530


def test_every_controller_times_its_steps_and_names_its_problems(runs):
    bsc = run(RunConfig(controller="bsc", steps=30))
    assert all(0.0 < s.solve_ms < 1e3 for s in bsc.stats)  # ms
    for (controller, _), result in runs.items():
        assert all(0.0 < s.solve_ms < 1e3 for s in result.stats), controller  # ms
        names = {sub.name for s in result.stats[1:] for sub in s.subproblems}
        expected = {"centralized"} if controller == "nmpc" else {"surge", "sway", "yaw"}
        assert names == expected, controller
        summary = summarize(result)
        assert summary["flops_a_priori_mean"] == pytest.approx(
            np.mean([s.flops_a_priori for s in result.stats]))
        assert summary["flops_measured_mean"] == pytest.approx(
            np.mean([s.flops_measured for s in result.stats]))


@pytest.mark.parametrize("controller, rti", [("bsc", False), ("nmpc", False), ("nmpc", True),
                                             ("dmpc", False), ("mdmpc", False)])
def test_a_heading_one_turn_away_gives_the_same_command(controller, rti):
    """psi and psi + 2 pi are one pose: the reference follows the vehicle's branch."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    x = np.array([0.3, -0.2, 0.4, 0.1, 0.0, 0.05])
    turned = x + np.array([0, 0, 2 * np.pi, 0, 0, 0])
    commands = []
    for state in (x, turned):
        ctrl = build_controller(RunConfig(controller=controller, trajectory="eight", rti=rti),
                                vehicle, reference, Backstepping(reference))
        commands.append([ctrl.command(k * 0.1, state).tau for k in range(2)])  # RTI: prepared
    np.testing.assert_allclose(commands[0], commands[1], atol=1e-6)


def test_the_defaults_are_the_papers_horizon_and_the_given_settings_reach_every_subproblem():
    from sqpmpc.controllers import MDMPC, NMPC
    from sqpmpc.sqp import SQPSettings

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    settings = SQPSettings(max_iter=7, kkt_tol=1e-5)
    for ctrl in (NMPC(vehicle, reference, settings=settings),
                 DMPC(vehicle, reference, settings=settings),
                 MDMPC(vehicle, reference, law=law, settings=settings),
                 RDMPC(vehicle, reference, law=law, settings=settings)):
        assert ctrl.horizon == 5
        solvers = ([ctrl.solver] if isinstance(ctrl, NMPC)
                   else [p.solver for p in ctrl.problems(5)] + [ctrl.centralized(5).solver])
        assert all(s.settings.max_iter == 7 and s.settings.kkt_tol == 1e-5 for s in solvers)


def test_concurrent_dmpc_uses_a_worker_per_core_beyond_the_callers():
    import os

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    with DMPC(vehicle, reference, parallel=True) as ctrl:
        assert ctrl.workers == min(3, os.cpu_count() or 1) - 1
        cmd = ctrl.command(0.0, np.array([0.5, 0, 0, 0, 0, 0.0]))
        assert ("handoff_wall_ms" in cmd.stats.extra) == (ctrl.workers > 0)
    assert DMPC(vehicle, reference).workers == 0


def test_assumed_thrusts_fit_a_new_horizon_by_truncating_or_repeating_the_last_stage():

    tau = np.arange(12.0).reshape(4, 3)
    assumed = AssumedThrusts(tau)
    longer, shorter = assumed.fit(6), assumed.fit(2)
    np.testing.assert_array_equal(longer.current, np.vstack([tau, tau[-1:], tau[-1:]]))
    np.testing.assert_array_equal(shorter.current, tau[:2])


def test_a_subsystem_reads_its_neighbours_plans_k_steps_late_and_its_own_latest():
    """Latency 2, built by hand: the plan sent two steps before, shifted twice."""
    network = Network(Communication(latency=2), 3, (0, 1, 2))
    plans = [100.0 * k + np.arange(12.0).reshape(4, 3) for k in range(4)]
    views = network.next_step(plans[0], fresh=True)
    for k in (1, 2, 3):
        views = network.next_step(plans[k], fresh=False)
    seen_by_sway = views[1]
    # its own column is the latest plan, (301, 304, 307, 310); the others' are the plan
    # meant for step 1, shifted twice: rows (106, 108), (109, 111), (109, 111), (109, 111)
    np.testing.assert_array_equal(seen_by_sway, [[106.0, 301.0, 108.0], [109.0, 304.0, 111.0],
                                                 [109.0, 307.0, 111.0], [109.0, 310.0, 111.0]])
    np.testing.assert_array_equal(plans[3], 300.0 + np.arange(12.0).reshape(4, 3))  # copies


def test_a_lost_plan_leaves_the_receivers_copy_shifted_and_losses_repeat_with_the_seed():
    def run_network(seed):
        network = Network(Communication(loss=0.5, seed=seed), 3, (0, 1, 2))
        seen = [network.next_step(np.full((4, 3), 0.0) + np.arange(4.0)[:, None], True)]
        for k in range(1, 8):
            seen.append(network.next_step(np.full((4, 3), 10.0 * k), False))
        return seen, network.lost, network.sent

    seen, lost, sent = run_network(1)
    again, lost_again, _ = run_network(1)
    assert lost == lost_again and 0 < lost < sent
    for a, b in zip(seen, again, strict=True):
        np.testing.assert_array_equal(a, b)
    for k, views in enumerate(seen[1:], start=1):
        for view in views:
            for column in view.T:  # 10 k on time, else an older plan, shifted
                assert column[0] == 10.0 * k or column[0] < 10.0 * k

def test_late_neighbours_plans_are_the_solutions_of_k_plus_one_steps_before_in_closed_loop():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    dmpc = DMPC(vehicle, reference, horizon=5, communication=Communication(latency=2))
    x, solutions = np.array([0.5, 0, 0, 0, 0, 0.0]), []
    for k in range(4):
        x = vehicle.step(x, dmpc.command(k * 0.1, x).tau)
        solutions.append(dmpc.last_step.solution)
    x4 = x
    dmpc.command(0.4, x4)
    for j, X_hat in enumerate(dmpc.last_step.assumed_states):
        tau = shift(shift(shift(solutions[1])))  # the plan of step 1, three steps old at 4
        tau[:, j] = shift(solutions[3])[:, j]  # its own: the latest
        np.testing.assert_allclose(X_hat, vehicle.rollout(x4, tau), rtol=1e-12)


def test_a_latency_is_a_whole_number_of_steps_and_a_loss_a_probability():
    for bad in (-1, 1.5, True):
        with pytest.raises(InvalidParameterError, match="latency"):
            Communication(latency=bad)
    for bad in (-0.1, 1.0, True):
        with pytest.raises(InvalidParameterError, match="loss must be a probability"):
            Communication(loss=bad)


def test_a_vehicles_own_weights_are_the_ones_its_controllers_use():
    from models.falcon.vehicle import P_PAPER, Q_PAPER
    from sqpmpc.controllers import centralized_ocp

    Q, P = np.diag([2.0, 2, 1, 1, 1, 1]), np.diag([3.0, 3, 1, 1, 1, 1])
    vehicle = FalconVehicle(Q=Q, P=P, r_weight=0.5)
    np.testing.assert_array_equal(vehicle.Q, Q)
    np.testing.assert_array_equal(vehicle.P, P)
    ocp = centralized_ocp(vehicle, 3)
    np.testing.assert_array_equal(ocp.stage_weights[-1], P)
    np.testing.assert_array_equal(ocp.stage_weights[1], Q)
    assert (FalconVehicle().Q == Q_PAPER).all() and (FalconVehicle().P == P_PAPER).all()


def test_the_defaults_are_the_settings_of_section_5_in_docs_model_md():
    """Typed from docs/model.md's table, not read from the code."""
    vehicle = FalconVehicle()
    assert vehicle.dt == 0.1 and vehicle.thrust_limit == 500.0 and vehicle.r_weight == 1e-4
    assert vehicle.force_limit == pytest.approx(318.0, abs=0.5)  # tau_max, N
    np.testing.assert_array_equal(np.diag(vehicle.Q), [1e5, 1e5, 1e3, 1e2, 1e2, 1e2])
    np.testing.assert_array_equal(np.diag(vehicle.P), [1e3, 1e3, 1e2, 10, 10, 10])
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    rdmpc = RDMPC(vehicle, reference, law=Backstepping(reference))
    assert (rdmpc.horizon, rdmpc.t_max, rdmpc.i_max_initial, rdmpc.alpha) == (5, 0.1, 500, 0.5)
    assert (rdmpc.delta_i1, rdmpc.delta_i2, rdmpc.deadline_fraction) == (10, 10, 0.5)


@pytest.mark.parametrize("backend, formulation, hessian", [("clarabel", "condensed", "exact"),
                                                           ("osqp", "sparse", "gauss-newton")])
@pytest.mark.parametrize("controller", ["nmpc", "dmpc", "mdmpc", "rdmpc"])
def test_a_run_config_reaches_every_solver_of_the_controller_it_builds(controller, backend,
                                                                       formulation, hessian):
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    distributed = {"contraction": "paper"} if controller in ("mdmpc", "rdmpc") else {}
    budget = ({"time_budget": 0.05, "adapt_horizon": True, "apply_late": True}
              if controller == "rdmpc" else {})
    # N = 7: "auto" would pick the condensed QP, so "sparse" must have come from the config
    config = RunConfig(controller=controller, horizon=7, backend=backend,
                       formulation=formulation, hessian=hessian, **distributed, **budget)
    ctrl = build_controller(config, FalconVehicle(), reference, Backstepping(reference))
    assert type(ctrl).__name__.lower() == controller  # rDMPC is an mDMPC, not the reverse
    solvers = [ctrl.solver] if controller == "nmpc" else [p.solver for p in ctrl.problems(7)]
    assert [(s.backend.name, s.formulation, s.hessian, s.ocp.horizon) for s in solvers] == (
        [(backend, formulation, hessian, 7)] * len(solvers))
    if distributed:
        assert ctrl.contraction == "paper"
    if budget:
        assert (ctrl.t_max, ctrl.adapt_horizon, ctrl.apply_late) == (0.05, True, True)


def test_a_summary_gives_each_step_extras_range_and_mean():
    # a run of its own, not the module's fixture: mutmut picks a mutant's tests by the
    # functions each test calls, and a fixture's calls count for its first test only
    result = run(RunConfig(controller="rdmpc", trajectory="sine", steps=30))
    summary = summarize(result)
    keys = {"i_sqp_max", "horizon", "t_proc_ms", "t_max_ms", "deadline_stops", "parallel_wall_ms",
            "sequential_wall_ms", "ideal_parallel_wall_ms", "coordination_passes",
            "communication_rounds"}
    # Algorithm 3, the three timings and the coordination's passes and rounds
    assert all(set(s.extra) == keys for s in result.stats)
    assert {s.extra["t_max_ms"] for s in result.stats} == {100.0}  # the paper's 0.1 s
    for name in ("surge", "sway", "yaw"):  # per subproblem, over the steps
        subs = [sub for s in result.stats for sub in s.subproblems if sub.name == name]
        by_name = summary["subproblems"][name]
        assert by_name["solve_wall_ms_mean"] == pytest.approx(np.mean([s.solve_ms for s in subs]))
        assert by_name["sqp_iter_mean"] == pytest.approx(np.mean([s.sqp_iter for s in subs]))
        assert by_name["qp_iter_mean"] == pytest.approx(np.mean([s.qp_iter for s in subs]))
        assert by_name["solve_wall_ms_median"] == pytest.approx(
            np.median([s.solve_ms for s in subs]))
        assert by_name["flops_measured_mean"] == pytest.approx(
            np.mean([s.flops_measured for s in subs]))
        assert by_name["relaxed"] == sum(s.relaxed for s in subs)
    for key in keys:
        values = [s.extra[key] for s in result.stats]
        assert (summary[f"{key}_min"], summary[f"{key}_max"]) == (min(values), max(values))
        assert summary[f"{key}_mean"] == pytest.approx(np.mean(values), rel=1e-12)


@pytest.mark.parametrize("controller", ["bsc", "nmpc", "dmpc", "rdmpc"])
def test_a_runs_record_names_the_inputs_that_applied_to_its_controller(controller):
    config = RunConfig(controller=controller, steps=2, horizon=6, backend="clarabel",
                       plant_error=0.1, disturbance_scale=0.5, time_budget=0.04, apply_late=True,
                       parallel=True, formulation="condensed")
    meta = run(config).meta
    mpc = controller != "bsc"
    assert (meta["controller"], meta["plant_error"], meta["disturbance_scale"], meta["dt"]) == (
        controller, 0.1, 0.5, 0.1)
    assert (meta["horizon"], meta["backend"], meta["formulation"]) == (
        (6, "clarabel", "condensed") if mpc else (None, None, None))
    assert meta["parallel"] == (True if controller == "dmpc" else None)
    assert (meta["time_budget"], meta["apply_late"]) == (
        (0.04, True) if controller == "rdmpc" else (None, None))


class RecordingVehicle(FalconVehicle):
    """The Falcon, noting the settings each run built it with."""

    built: list[dict] = []

    def __init__(self, **settings):
        RecordingVehicle.built.append(settings)
        super().__init__(**settings)


def test_a_run_builds_its_vehicle_with_its_own_sampling_time_and_discretization():
    RecordingVehicle.built.clear()
    config = RunConfig(controller="nmpc", steps=2, horizon=3, dt=0.05, method="rk4",
                       vehicle="tests.controllers.test_controllers:RecordingVehicle")
    meta = run(config).meta
    assert RecordingVehicle.built == [{"dt": 0.05, "method": "rk4"}]
    assert (meta["dt"], meta["method"], meta["vehicle"]) == (0.05, "rk4", config.vehicle)


class HeavyVehicle(FalconVehicle):
    """The Falcon at twice its mass and yaw inertia: another vehicle's parameters."""

    def __init__(self, **settings):
        heavy = dataclasses.replace(FALCON, m=2 * FALCON.m, I_z=2 * FALCON.I_z)
        super().__init__(heavy, **settings)


def test_a_runs_law_and_reference_are_its_own_vehicles_and_it_reports_each_step(tmp_path):
    from experiments.runs import run_and_write

    config = RunConfig(controller="bsc", steps=3,
                       vehicle="tests.controllers.test_controllers:HeavyVehicle",
                       initial_state=(0.05, -0.05, 0.0, 0.0, 0.0, 0.0))
    ticks: list[int] = []
    result = run(config, ticks.append)
    heavy = HeavyVehicle()
    reference = FalconReference(trajectory_by_name("sine"), heavy.parameters, 5.0,
                                sample_period=0.1)
    law = Backstepping(reference, heavy.parameters)
    x0 = np.asarray(config.initial_state)
    expected = heavy.generalize(heavy.allocate(law.law(0.0, x0)))
    assert np.abs(heavy.allocate(law.law(0.0, x0))).max() < heavy.thrust_limit  # unclipped
    np.testing.assert_allclose(result.tau[0], expected, rtol=1e-10)
    assert ticks == [1, 1, 1]  # one tick a step
    ticks.clear()
    run_and_write(config, tmp_path, plots=False, progress=ticks.append)
    assert ticks == [1, 1, 1] and (tmp_path / "summary.json").exists()


def test_the_backstepping_steps_time_is_its_clocks_difference_in_milliseconds(monkeypatch):
    from sqpmpc.controllers import bsc

    ticks = iter(range(100))
    monkeypatch.setattr(bsc.time, "perf_counter", lambda: float(next(ticks)))  # 1 s a reading
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = bsc.BacksteppingController(FalconVehicle(), Backstepping(reference))
    assert ctrl.command(0.0, np.zeros(6)).stats.solve_ms == 1000.0


@pytest.mark.parametrize("controller", ["bsc", "nmpc", "dmpc", "mdmpc", "rdmpc"])
def test_a_steps_solve_time_lies_within_the_call_that_made_it(controller):
    import time

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = build_controller(RunConfig(controller=controller), FalconVehicle(), reference,
                            Backstepping(reference))
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    for k in range(3):
        start = time.perf_counter()
        stats = ctrl.command(k * 0.1, x).stats
        elapsed_ms = (time.perf_counter() - start) * 1e3
        assert 0.0 < stats.solve_ms <= elapsed_ms
        assert all(0.0 < sub.solve_ms <= stats.solve_ms for sub in stats.subproblems)


def test_the_backstepping_law_saturates_by_design_and_records_its_excess():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    vehicle = FalconVehicle()
    bsc = build_controller(RunConfig(controller="bsc"), vehicle, reference,
                           Backstepping(reference))
    cmd = bsc.command(0.0, np.array([0.0, 0.0, 0.0, 3.0, 0.0, 0.0]))  # 3 m/s surge: beyond
    assert str(cmd.stats.status) == "ok"  # clipping is BSC's design, not a fallback
    assert cmd.stats.preclip_excess > 100.0  # N
    assert np.abs(cmd.thrusts).max() == vehicle.thrust_limit


@pytest.mark.parametrize("controller", ["nmpc", "dmpc", "mdmpc", "rdmpc"])
def test_a_steps_counts_are_its_subproblems_sums_and_its_times_their_max_and_sum(controller):
    result = run(RunConfig(controller=controller, trajectory="eight", steps=20))
    names = ["centralized"] if controller == "nmpc" else ["surge", "sway", "yaw"]
    for s in result.stats:
        subs = s.subproblems
        assert [sub.name for sub in subs] == names
        assert (s.sqp_iter, s.qp_iter) == (sum(sub.sqp_iter for sub in subs),
                                           sum(sub.qp_iter for sub in subs))
        assert s.flops_measured == pytest.approx(sum(sub.flops_measured for sub in subs))
        assert s.flops_a_priori == pytest.approx(sum(sub.flops_a_priori for sub in subs))
        if controller != "nmpc":
            assert s.extra["parallel_wall_ms"] == max(sub.solve_ms for sub in subs)
            assert s.extra["sequential_wall_ms"] == pytest.approx(sum(sub.solve_ms for sub in subs))
            assert "handoff_wall_ms" not in s.extra  # only with worker threads


def test_a_subproblem_solved_alone_is_the_one_a_dmpc_step_solves():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    x = np.array([0.3, -0.2, 0.4, 0.1, 0.0, 0.05])
    stepping, alone = (DMPC(vehicle, reference, horizon=5) for _ in range(2))
    for ctrl in (stepping, alone):  # one history, so one warm start each
        ctrl.command(0.0, x)
    x_ref = reference.states(0.1 + np.arange(6) * vehicle.dt, x)
    forces = [alone.solve_subproblem(prob, x, x_ref, alone.assumed.current)
              for prob in alone.problems(5)]
    stepping.command(0.1, x)
    np.testing.assert_allclose(np.column_stack(forces), stepping.last_step.solution, rtol=0,
                               atol=1e-12)


@pytest.mark.parametrize("form", ["paper", "sampled"])
def test_an_applied_mdmpc_step_records_each_subsystems_contraction_row(form):
    from sqpmpc.controllers import MDMPC

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = MDMPC(FalconVehicle(), reference, law=Backstepping(reference), contraction=form)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    ctrl.command(0.0, x)
    cmd = ctrl.command(0.1, x)
    assert not cmd.stats.status.fell_back
    record = ctrl.last_step.contraction  # (c_i, bound, relaxed) or (lower, upper, relaxed)
    assert len(record) == 3 and all(len(r) == 3 and isinstance(r[2], bool) for r in record)
    if form == "sampled":  # the applied first forces lie in their intervals, (F_j(0))
        for (lower, upper, _), F in zip(record, ctrl.last_step.solution[0], strict=True):
            assert lower - 1e-6 <= F <= upper + 1e-6


@pytest.mark.parametrize("controller", ["nmpc", "dmpc"])
def test_step_and_subproblem_times_are_milliseconds_of_the_controllers_clock(controller,
                                                                           monkeypatch):
    """A clock that advances 1 ms at each reading: every interval is a whole ms count."""
    from types import SimpleNamespace

    from sqpmpc.controllers import distributed, nmpc

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = build_controller(RunConfig(controller=controller), FalconVehicle(), reference,
                            Backstepping(reference))
    ticks = iter(np.arange(1e6) * 1e-3)  # s
    clock = SimpleNamespace(perf_counter=lambda: next(ticks))
    monkeypatch.setattr(nmpc, "time", clock)
    monkeypatch.setattr(distributed, "time", clock)
    stats = ctrl.command(0.0, np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])).stats
    # NMPC: start, after the solve (the subproblem: 1 ms), at the record (the step: 2 ms);
    # DMPC: each subproblem is one reading after its start
    expected = [1.0] if controller == "nmpc" else [1.0, 1.0, 1.0]
    assert [sub.solve_ms for sub in stats.subproblems] == pytest.approx(expected, rel=1e-9)
    assert stats.solve_ms == pytest.approx(round(stats.solve_ms), rel=1e-9)  # whole ms
    assert stats.solve_ms >= sum(expected) + (1 if controller == "nmpc" else 0)


@pytest.mark.parametrize("parallel", [True, False])
def test_a_run_configs_parallel_choice_reaches_dmpc(parallel):
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = build_controller(RunConfig(controller="dmpc", parallel=parallel), FalconVehicle(),
                            reference, Backstepping(reference))
    assert ctrl.parallel is parallel


def test_a_subproblems_statistics_are_its_solves():
    from sqpmpc import SQPSolver
    from sqpmpc.controllers.nmpc import subproblem_stats
    from tests.problems import falcon_instance

    ocp, x0, x_ref = falcon_instance("sine", 5, 0.0)
    result = SQPSolver(ocp).solve(x0, x_ref)
    stats = subproblem_stats("surge", result, 1.5, relaxed=True)
    assert (stats.name, stats.solve_ms, stats.sqp_iter, stats.qp_iter, stats.sqp_status) == (
        "surge", 1.5, result.sqp_iterations, sum(result.qp_iterations), result.status)
    assert (stats.flops_measured, stats.flops_a_priori, stats.relaxed) == (
        result.flops["measured"], result.flops["a_priori"], True)
    assert result.flops["a_priori"] != result.flops["measured"]  # the two are told apart


def test_an_rti_controllers_first_step_is_the_feedback_prepared_at_its_initial_guess():
    from sqpmpc import SQPSolver

    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = NMPC(FalconVehicle(), reference, horizon=5, rti=True)
    x = np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    guess = ctrl.initial_guess(0.0)  # B+ tau_d along the horizon, not zeros
    assert np.abs(guess).max() > 1.0
    twin = SQPSolver(ctrl.solver.ocp, settings=ctrl.solver.settings)
    twin.prepare(x, reference.states(0.1 * np.arange(6), x), U0=guess)
    np.testing.assert_allclose(ctrl.command(0.0, x).thrusts, twin.feedback(x).U[0], rtol=1e-12)


@pytest.mark.parametrize("contraction", ["sampled", "paper"])
def test_every_applied_mdmpc_command_meets_its_own_contraction_condition(contraction):
    from sqpmpc.controllers import MDMPC

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    ctrl = MDMPC(vehicle, reference, law=law, horizon=5, contraction=contraction)
    x, applied = np.array([0.1, -0.05, 0.05, 0.0, 0.0, 0.0]), 0
    for k in range(6):
        t = 0.1 * k
        cmd = ctrl.command(t, x)
        # a relaxed row is met only as nearly as the force limit allows
        if str(cmd.stats.status) == "ok" and not any(s.relaxed for s in cmd.stats.subproblems):
            applied += 1
            assert ctrl.contracts(t, x, cmd.tau), (k, cmd.tau)
            # the condition can fail: some push of 300 N or N m away from h(x) breaks it
            h = law.law(t, x)
            pushes = [h + s * 300.0 * np.eye(3)[j] for j in range(3) for s in (-1.0, 1.0)]
            assert not all(ctrl.contracts(t, x, tau) for tau in pushes)
        x = step(x, cmd.tau)
    assert applied >= 3


def test_a_run_configs_rti_and_delayed_neighbours_reach_their_controllers():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    for choice, delay in ((True, 3), (False, 0)):
        nmpc = build_controller(RunConfig(controller="nmpc", rti=choice), FalconVehicle(),
                                reference, law)
        dmpc = build_controller(RunConfig(controller="dmpc", latency=delay),
                                FalconVehicle(), reference, law)
        assert (nmpc.rti, dmpc.communication.latency) == (choice, delay)


class _Raising:
    """Native OSQP that raises ``error`` on every QP."""

    name = "raising"

    def __init__(self, error: Exception) -> None:
        self.inner = OSQPBackend()
        self.eps, self.phase_time, self.error = self.inner.eps, self.inner.phase_time, error

    def solve(self, *args, **kwargs):
        raise self.error


@pytest.mark.parametrize("controller", ["nmpc", "mdmpc"])
def test_a_backend_fault_falls_back_and_a_bug_inside_a_step_propagates(controller):
    """A BackendError is the backend's fault: the step applies the safe command.

    A shape error raised inside the step is a bug in the caller or the engine: it is raised.
    """
    from sqpmpc.controllers import MDMPC
    from sqpmpc.errors import BackendError, DimensionError

    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])

    def make(error):
        backend = _Raising(error)
        if controller == "nmpc":
            return NMPC(vehicle, reference, law=Backstepping(reference), backend=backend)
        return MDMPC(vehicle, reference, law=Backstepping(reference), backend=backend)

    cmd = make(BackendError("injected fault")).command(0.0, x)
    assert str(cmd.stats.status) == "fallback:backend_error"
    with pytest.raises(DimensionError, match="a shape bug"):
        make(DimensionError("a shape bug")).command(0.0, x)
