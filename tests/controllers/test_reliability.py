"""Faults in the closed loop give safe commands, never NaN or excess thrust."""

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.results import summarize, trajectory_csv
from experiments.runs import RunConfig, run
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import DMPC, MDMPC, NMPC, RDMPC
from sqpmpc.controllers.base import shift
from sqpmpc.controllers.status import OK, RELAXED, Fallback, StepStatus, fallback
from sqpmpc.errors import BackendError
from sqpmpc.qp import OSQPBackend
from sqpmpc.simulation import simulate
from sqpmpc.sqp import SQPStatus
from tests.problems import FaultyBackend, ReadingClock


def _assert_safe(result):
    """Finite thrusts, and no computed command beyond its limit but on fallback steps.

    Judged before SafeCommand's clip: the applied thrusts are clipped, so asserting on
    them could not fail. A fallback (the clipped auxiliary law) may exceed before its clip.
    """
    assert np.all(np.isfinite(result.thrusts))
    if result.meta.get("controller") == "bsc":
        return  # u = clip(B+ h(x)): the backstepping law saturates by design
    for status, excess in zip(result.status, result.preclip_excess, strict=True):
        assert status.fell_back or excess <= 1e-6, (status, excess)


def _loop(controller, trajectory="eight", steps=80):
    reference = controller.reference
    return simulate(
        lambda x, tau: step(x, tau),
        controller,
        reference,
        np.array([0.5, 0, 0, 0, 0, 0.0]),
        steps,
        0.1,
        channels=FalconVehicle().channels,
    )


@pytest.mark.parametrize("mode", ["raise", "fail", "garbage"])
@pytest.mark.parametrize("kind", ["nmpc", "mdmpc"])
def test_faulty_backend_gives_valid_commands_and_counts_faults(mode, kind):
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    law = Backstepping(reference)
    backend = FaultyBackend(mode)
    ctrl = (
        NMPC(vehicle, reference, horizon=5, law=law, backend=backend)
        if kind == "nmpc"
        else MDMPC(vehicle, reference, law=law, horizon=5, backend=backend)
    )
    result = _loop(ctrl)
    assert backend.faults > 0
    _assert_safe(result)
    assert np.all(np.isfinite(result.x))
    fallbacks = [s for s in result.status if s.fell_back]
    assert fallbacks, "a fault must be recorded in the step's status"
    # the reason names the fault: a raising backend, or a QP that failed (its SQP status)
    expected = {"raise": "fallback:backend_error", "fail": "fallback:qp_failed",
                "garbage": "fallback:qp_failed"}[mode]
    assert expected in map(str, fallbacks), (mode, set(fallbacks))
    assert summarize(result)["fallbacks"]
    assert summarize(result)["mean_position_error_final_window"] < 0.5  # still tracking


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    controller=st.sampled_from(["bsc", "nmpc", "dmpc", "mdmpc", "rdmpc"]),
    trajectory=st.sampled_from(["sine", "eight"]),
    pos=st.tuples(st.floats(-10, 10), st.floats(-10, 10)),
    psi=st.floats(-np.pi, np.pi),
    vel=st.tuples(*[st.floats(-2, 2)] * 3),
    error=st.floats(0.0, 0.5),
    scale=st.floats(0.0, 3.0),
    horizon=st.integers(1, 20),
)
def test_fuzz_closed_loop_never_emits_nan_or_excess_thrust(
    controller, trajectory, pos, psi, vel, error, scale, horizon
):
    config = RunConfig(
        controller=controller,
        trajectory=trajectory,
        steps=15,
        horizon=horizon,
        plant_error=error,
        disturbance="paper",
        disturbance_scale=scale,
        initial_state=(*pos, psi, *vel),
    )
    result = run(config)
    assert np.all(np.isfinite(result.thrusts))
    _assert_safe(result)
    assert all(isinstance(s, StepStatus) for s in result.status)


def test_same_inputs_give_identical_trajectory_files():
    def csv_without_times(config):
        lines = trajectory_csv(run(config)).splitlines()
        col = lines[0].split(",").index("solve_wall_ms")
        return [",".join(c for i, c in enumerate(line.split(",")) if i != col) for line in lines]

    config = RunConfig(controller="mdmpc", trajectory="eight", steps=60)
    assert csv_without_times(config) == csv_without_times(config)


class SlowBackend(OSQPBackend):
    """Native OSQP on a simulated clock: every QP costs ``cost`` seconds of it."""

    def __init__(self, cost):
        super().__init__()
        self.now, self.cost = 0.0, cost

    def clock(self):
        return self.now

    def solve(self, *args, **kwargs):
        self.now += self.cost
        return super().solve(*args, **kwargs)


def test_an_overrun_time_budget_applies_the_safe_command_and_is_counted():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    slow = SlowBackend(cost=0.02)  # six QPs exceed t_max = 0.1 s, three (i_SQP,max = 1) do not
    ctrl = RDMPC(vehicle, reference, law=law, horizon=5, backend=slow, t_max=0.1, delta_i1=200,
                 clock=ReadingClock(slow.clock), stop_at_deadline=False)
    result = simulate(
        lambda x, tau: step(x, tau), ctrl, reference, np.array([0.5, 0, 0, 0, 0, 0.0]), 60, 0.1,
        channels=vehicle.channels,
    )
    late = [s for s in result.stats if s.extra["t_proc_ms"] > 100.0]
    assert late and all(str(s.status) == "fallback:time_budget" for s in late)
    assert summarize(result)["fallbacks"]["time_budget"] == len(late)
    _assert_safe(result)
    # The cap fell to 1 and the steps fit the budget again (one QP per subproblem).
    assert ctrl.i_max == 1 and all(s in (OK, RELAXED) for s in result.status[-20:])
    assert summarize(result)["mean_position_error_final_window"] < 0.5


@pytest.mark.parametrize("ready_contracts", [True, False])
def test_a_late_step_applies_what_was_ready_on_time(ready_contracts, monkeypatch):
    """Late: the shifted previous solution if it meets the contraction, else the law."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    x = np.array([0.5, 0, 0, 0, 0, 0.0])
    slow = SlowBackend(cost=0.0)
    ctrl = RDMPC(vehicle, reference, law=law, horizon=5, backend=slow, t_max=0.1,
                 clock=ReadingClock(slow.clock), stop_at_deadline=False)
    ctrl.command(0.0, x)
    ready = ctrl.assumed.current.copy()  # the shifted solution of step 0
    asked = []

    def contracts(t, x_now, tau0):
        asked.append(np.array(tau0))
        return ready_contracts

    monkeypatch.setattr(ctrl, "contracts", contracts)
    slow.cost = 1.0
    cmd = ctrl.command(0.1, x)
    assert str(cmd.stats.status) == "fallback:time_budget"
    np.testing.assert_array_equal(asked[-1], ready[0])  # judged on the first ready input
    if ready_contracts:
        np.testing.assert_allclose(cmd.tau, vehicle.generalize(vehicle.allocate(ready[0])),
                                   atol=1e-9)
        np.testing.assert_array_equal(ctrl.assumed.current, shift(ready))  # (16) goes on
    else:
        np.testing.assert_allclose(
            cmd.thrusts, np.clip(vehicle.allocate(law.law(0.1, x)), -500, 500)
        )


def test_a_failed_dmpc_step_keeps_its_shifted_assumed_thrusts():
    """Every subproblem fails: the shifted assumed thrusts are applied, not the law."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    backend = FaultyBackend("raise", every=10**9)  # healthy for step 1
    ctrl = DMPC(vehicle, reference, horizon=5, law=Backstepping(reference), backend=backend)
    x = np.array([0.5, 0, 0, 0, 0, 0.0])
    ctrl.command(0.0, x)
    assumed = ctrl.assumed.current.copy()
    backend.every = 1  # from now on every QP raises
    cmd = ctrl.command(0.1, x)
    assert str(cmd.stats.status) == "fallback:backend_error"
    np.testing.assert_allclose(cmd.tau, vehicle.generalize(vehicle.allocate(assumed[0])),
                               atol=1e-9)
    np.testing.assert_array_equal(ctrl.assumed.current, shift(assumed))


@pytest.mark.parametrize("kind", [DMPC, MDMPC])
def test_forces_beyond_the_thrusters_reach_apply_the_shifted_plan_while_it_is_valid(kind):
    """A force box wider than the thrusters give: the shifted assumed thrusts apply.

    A user's force_limit lets the plan ask for forces whose allocation exceeds the thrust
    limit.
    """
    vehicle = FalconVehicle(force_limit=900.0)  # N, N m; the thrusters give 318 at every corner
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = kind(vehicle, reference, horizon=5, law=Backstepping(reference))
    on_reference = reference.states(np.array([0.0]), np.zeros(6))[0]
    assert str(ctrl.command(0.0, on_reference).stats.status) == "ok"  # small forces
    assumed = ctrl.assumed.current.copy()
    far = np.array([-6.0, 4.0, 0.0, 0.0, 0.0, 0.0])  # m, rad, m/s, rad/s
    cmd = ctrl.command(0.1, far)
    assert str(cmd.stats.status) == "fallback:thrust_limit"
    assert cmd.stats.preclip_excess > 0  # the computed command was beyond the limit
    np.testing.assert_allclose(cmd.thrusts, vehicle.allocate(assumed[0]), atol=1e-12)
    np.testing.assert_array_equal(ctrl.assumed.current, shift(assumed))
    # the refused step is still recorded whole: each subsystem's contraction row (mDMPC)
    assert len(ctrl.last_step.contraction) == (3 if kind is MDMPC else 0)
    assert ctrl.last_step.solution is None  # not applied


@pytest.mark.parametrize("rti", [True, False])
@pytest.mark.parametrize("fault, status", [("fail", "fallback:qp_failed"),
                                           ("raise", "fallback:backend_error")])
def test_an_nmpc_step_whose_qp_fails_or_raises_applies_the_shifted_plan_and_says_why(fault,
                                                                                      status,
                                                                                      rti):
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    backend = FaultyBackend(fault, every=10**9)
    ctrl = NMPC(vehicle, reference, horizon=5, law=Backstepping(reference), backend=backend,
                rti=rti)
    x = np.array([0.5, 0, 0, 0, 0, 0.0])
    first = ctrl.command(0.0, x)
    assert str(first.stats.status) == "ok"
    if rti:  # both in ms: the feedback is the centralized subproblem's time, within the step's
        assert first.stats.extra["feedback_wall_ms"] == pytest.approx(
            first.stats.subproblems[0].solve_ms)
        assert first.stats.extra["feedback_wall_ms"] <= first.stats.solve_ms
    plan = ctrl.warm_start(0.1)  # the shifted solution of step 0
    backend.every = 1  # every QP fails (or raises) from now on
    cmd = ctrl.command(0.1, x)
    assert str(cmd.stats.status) == status
    # kept on failure
    assert not rti or {"feedback_wall_ms", "prepare_wall_ms"} <= set(cmd.stats.extra)
    np.testing.assert_allclose(cmd.thrusts, plan[0], atol=1e-9)


def test_an_rti_controllers_first_step_failing_falls_back_to_the_law():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    ctrl = NMPC(vehicle, reference, horizon=5, law=law, backend=FaultyBackend("fail", every=1),
                rti=True)
    x = np.array([0.5, 0, 0, 0, 0, 0.0])
    cmd = ctrl.command(0.3, x)  # no previous solution to shift
    assert str(cmd.stats.status) == "fallback:qp_failed"
    np.testing.assert_allclose(cmd.thrusts, np.clip(vehicle.allocate(law.law(0.3, x)), -500, 500),
                               atol=1e-9)


class NaNModel:
    """The Falcon thrust-space model whose linearization turns NaN on every third call."""

    def __init__(self, inner):
        self.inner, self.calls, self.faults = inner, 0, 0
        self.nx, self.nu, self.n_params = inner.nx, inner.nu, inner.n_params

    def rollout(self, *args):
        return self.inner.rollout(*args)

    def linearize(self, *args):
        self.calls += 1
        out = self.inner.linearize(*args)
        if self.calls % 3 == 0:
            self.faults += 1
            return tuple(np.full_like(a, np.nan) for a in out)
        return out


def test_nan_from_the_model_gives_the_safe_command():
    class PoisonedFalcon(FalconVehicle):
        def thrust_dynamics(self):
            self.model = NaNModel(super().thrust_dynamics())
            return self.model

    vehicle = PoisonedFalcon()
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    result = _loop(NMPC(vehicle, reference, horizon=5, law=Backstepping(reference)))
    assert vehicle.model.faults > 0
    assert summarize(result)["fallbacks"].get("numerical_error", 0) > 0
    _assert_safe(result)


#: Fallback reasons a fuzzed run may show, each a designed response (docs/reliability.md).
EXPLAINED_FALLBACKS = {"qp_failed", "line_search_failed", "numerical_error", "backend_error",
                       "thrust_limit", "time_budget", "deadline"}


def _fuzz(tmp_path, seeds, horizons, plant_errors, scales, steps):
    from experiments.sweep import SweepDesign, sweep

    design = SweepDesign(controllers=("bsc", "nmpc", "dmpc", "mdmpc", "rdmpc"),
                         trajectories=("sine", "eight"), horizons=horizons,
                         plant_errors=plant_errors, disturbance_scales=scales, seeds=seeds,
                         position_offset=3.0, heading_offset=1.5, velocity_offset=1.0,
                         steps=steps, seed=17)
    rows = sweep(design, tmp_path / "fuzz", workers=2, plots=False)
    assert len(rows) == len(design.runs())
    for row in rows:
        assert row.error == "", row.error  # no exception in any run
        outcome = row.outcome
        assert np.isfinite(outcome.max_thrust) and np.isfinite(outcome.position_rmse)
        reasons = outcome.fallback_reasons
        if row.controller != "bsc":
            # no MPC step computed a command beyond a limit but as a designed fallback
            assert "clipped" not in reasons, row
        assert set(reasons) <= EXPLAINED_FALLBACKS, reasons
    return rows


def test_fuzzed_closed_loops_quick(tmp_path):
    """A seeded subset of the fuzz below: 40 runs of 30 steps."""
    rows = _fuzz(tmp_path, 1, (5,), (0.0, 0.5), (0.0, 3.0), 30)
    assert len(rows) == 40 and sum(r.run.steps for r in rows) == 40 * 30


@pytest.mark.slow
def test_fuzzed_closed_loops_ten_thousand_steps(tmp_path):
    """At least 10 000 closed-loop steps of every controller.

    Both cases, N = 3, 5, 10, plant errors to 50%, 3x the disturbance, large offsets.
    """
    rows = _fuzz(tmp_path, 2, (3, 5, 10), (0.0, 0.25, 0.5), (0.0, 1.0, 3.0), 40)
    assert sum(r.run.steps for r in rows) >= 10_000


def test_a_backstepping_law_that_turns_nan_gives_zero_thrust_and_says_why():
    class NaNLaw:
        def law(self, t, x):
            return np.full(3, np.nan)

    from sqpmpc.controllers import BacksteppingController

    cmd = BacksteppingController(FalconVehicle(), NaNLaw()).command(0.0, np.zeros(6))
    assert str(cmd.stats.status) == "fallback:numerical_error"
    assert np.array_equal(cmd.thrusts, np.zeros(4)) and np.array_equal(cmd.tau, np.zeros(3))


@pytest.mark.parametrize("rti", [False, True])
def test_an_nmpc_solution_beyond_the_thrust_limit_is_refused_and_its_excess_recorded(rti):
    """The solve returns a first thrust 50 N past the limit, the rest of its plan inside.

    The step falls back and says why; its pre-clip excess is that first thrust's, not the
    applied command's (which is within the limit) nor a later stage's.
    """
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    from tests.controllers.test_preclip_excess import edit_the_plan

    ctrl = NMPC(vehicle, reference, horizon=5, law=Backstepping(reference), rti=rti)

    def beyond(U):
        U[0, 2] = vehicle.thrust_limit + 50.0  # N

    if rti:  # the feedback's result is what the step settles on
        feedback = ctrl.solver.feedback

        def edited(*args, **kwargs):
            result = feedback(*args, **kwargs)
            beyond(result.U)
            return result

        ctrl.solver.feedback = edited
    else:
        edit_the_plan(ctrl.solver, beyond)
    cmd = ctrl.command(0.0, np.array([0.5, 0, 0, 0, 0, 0.0]))
    assert str(cmd.stats.status) == "fallback:thrust_limit"
    assert cmd.stats.preclip_excess == pytest.approx(50.0)
    assert np.abs(cmd.thrusts).max() <= vehicle.thrust_limit


def test_a_dmpc_subproblem_that_fails_alone_keeps_its_assumed_force_and_the_others_apply():
    """Sway's solve raises at the second step; surge and yaw give their solutions, (16)."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = DMPC(vehicle, reference, horizon=5, law=Backstepping(reference))
    x = np.array([0.5, 0, 0, 0, 0, 0.0])
    ctrl.command(0.0, x)
    assumed = ctrl.assumed.current.copy()
    sway = next(p for p in ctrl.problems(5) if p.sub.name == "sway")

    def raises(*args, **kwargs):
        raise BackendError("injected fault")

    sway.solver.solve = raises
    cmd = ctrl.command(0.1, x)
    assert str(cmd.stats.status) == "fallback:backend_error"
    tau_star = ctrl.last_step.solution
    assert tau_star is not None and np.isfinite(tau_star).all()
    np.testing.assert_array_equal(tau_star[:, 1], assumed[:, 1])  # sway: its assumed force
    assert np.abs(tau_star[:, [0, 2]] - assumed[:, [0, 2]]).max() > 1e-6  # solved anew
    np.testing.assert_allclose(cmd.tau, tau_star[0], atol=1e-9)  # within the thrusters' reach
    np.testing.assert_array_equal(ctrl.assumed.current, shift(tau_star))


def test_a_non_finite_command_is_an_infinite_excess_without_a_floating_point_error():
    from sqpmpc.controllers.base import SafeCommand, StepStats

    safe = SafeCommand(FalconVehicle(), None)
    ok = StepStats(status=fallback(Fallback.QP_FAILED), solve_ms=1.0)
    with np.errstate(all="raise"):
        for thrusts in ([np.nan, 0, 0, 0], [np.inf, -np.inf, 0, 0]):
            cmd = safe.command(np.array(thrusts), ok, forces=np.array([np.inf, 0, 0]),
                               computed=np.array([np.nan, 0, 0, 0]))
            assert cmd.stats.preclip_excess == np.inf


@pytest.mark.parametrize("outcome", ["fail", "raise"])
def test_dmpcs_first_step_starts_from_the_reference_thrusts_if_the_centralized_solve_fails(
        outcome):
    """Step 1 of Algorithm 1 failing: the assumed thrusts are B+ tau_d, clipped."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    ctrl = DMPC(vehicle, reference, horizon=5, law=Backstepping(reference))
    nmpc = ctrl.centralized(5)

    def failing(*args, **kwargs):
        if outcome == "raise":
            raise BackendError("injected fault")
        result = solve(*args, **kwargs)
        return dataclasses.replace(result, status=SQPStatus.QP_FAILED)

    solve = nmpc.solver.solve
    nmpc.solver.solve = failing
    assumed = ctrl._initialize(0.0, np.array([0.5, 0, 0, 0, 0, 0.0]), 5)
    np.testing.assert_allclose(assumed.current, vehicle.generalize(nmpc.initial_guess(0.0)))
