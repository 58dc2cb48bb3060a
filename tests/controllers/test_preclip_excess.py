"""The pre-clip excess is the largest of what exceeded a limit before the clip.

``SafeCommand.command`` records, before clipping the applied thrusts, the largest of: the
applied thrusts beyond the thrust limit, the computed thrusts a fallback replaced beyond
it, and the computed generalized forces beyond the force limit. A step that falls back
to a command that itself exceeds a limit keeps the larger of the two excesses.
"""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from models.falcon import B_PINV, FALCON, Backstepping, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import DMPC, NMPC, StepStats
from sqpmpc.controllers.base import PRECLIP_TOL, SafeCommand
from sqpmpc.controllers.status import OK, Fallback, fallback

VEHICLE = FalconVehicle()
LIMIT, FORCE_LIMIT = VEHICLE.thrust_limit, VEHICLE.force_limit  # 500 N, 318 N
#: Far from Case I's start: the auxiliary law's allocation exceeds 500 N by about 50 N.
FAR = np.array([3.0, 2.0, 1.0, 0.5, 0.2, 0.1])

forces_of = st.floats(-2000.0, 2000.0)


def _excess(values, limit):
    return float(np.max(np.abs(values))) - limit


@settings(max_examples=80, deadline=None)
@given(thrusts=arrays(np.float64, 4, elements=forces_of),
       computed=st.none() | arrays(np.float64, 4, elements=forces_of),
       forces=st.none() | arrays(np.float64, 3, elements=forces_of),
       fell_back=st.booleans(), clipping_is_fallback=st.booleans())
def test_the_excess_is_the_largest_of_the_applied_the_refused_and_the_forces(
        thrusts, computed, forces, fell_back, clipping_is_fallback):
    safe = SafeCommand(VEHICLE, None)
    status = fallback(Fallback.QP_FAILED) if fell_back else OK
    cmd = safe.command(thrusts, StepStats(status=status, solve_ms=1.0), forces, FORCE_LIMIT,
                       computed, clipping_is_fallback)
    candidates = [0.0, _excess(thrusts, LIMIT)]
    if computed is not None:
        candidates.append(_excess(computed, LIMIT))
    if forces is not None:
        candidates.append(_excess(forces, FORCE_LIMIT))
    assert cmd.stats.preclip_excess == max(candidates)
    np.testing.assert_array_equal(cmd.thrusts, np.clip(thrusts, -LIMIT, LIMIT))
    np.testing.assert_allclose(cmd.tau, VEHICLE.B @ np.clip(thrusts, -LIMIT, LIMIT))
    # a fallback keeps its own reason; an exceeded limit marks any other step, unless
    # clipping is the design (the backstepping law)
    clipped = max(candidates) > PRECLIP_TOL and clipping_is_fallback and not fell_back
    assert cmd.stats.status == (fallback(Fallback.CLIPPED) if clipped else status)


def test_a_refused_computed_command_that_is_not_finite_adds_no_excess():
    """NaN thrusts are a failed solve, not a large one: the applied command's excess."""
    safe = SafeCommand(VEHICLE, None)
    cmd = safe.command(np.array([520.0, 0, 0, 0]), StepStats(status=fallback(Fallback.QP_FAILED),
                                                               solve_ms=0.0),
                       computed=np.array([np.nan, 9e9, 0, 0]))
    assert cmd.stats.preclip_excess == pytest.approx(20.0)


@pytest.fixture(scope="module")
def case_one():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    law = Backstepping(reference)
    auxiliary = B_PINV @ law.law(0.0, FAR)  # the safe command of a first step, unclipped
    assert _excess(auxiliary, LIMIT) > 10.0  # it exceeds the limit itself
    return reference, law, auxiliary


@pytest.mark.parametrize("beyond", [20.0, 200.0])  # N: below and above the fallback's excess
def test_an_nmpc_step_that_falls_back_to_a_law_beyond_the_limit_keeps_the_larger_excess(
        case_one, beyond):
    reference, law, auxiliary = case_one
    ctrl = NMPC(VEHICLE, reference, horizon=5, law=law)

    def beyond_the_limit(U):
        U[0, 1] = LIMIT + beyond

    edit_the_plan(ctrl.solver, beyond_the_limit)
    cmd = ctrl.command(0.0, FAR)  # a first step: no shifted plan, the clipped law applies
    assert str(cmd.stats.status) == "fallback:thrust_limit"
    np.testing.assert_allclose(cmd.thrusts, np.clip(auxiliary, -LIMIT, LIMIT), atol=1e-9)
    assert cmd.stats.preclip_excess == pytest.approx(max(_excess(auxiliary, LIMIT), beyond),
                                                     abs=1e-9)


def edit_the_plan(solver, edit):
    """Each step of ``solver`` settles on its solve's plan as ``edit(U)`` changed it.

    The real step runs (and settles); its settlement is undone, then the step settles
    again on the edited plan, the solve's status unchanged. Both forms of the step are
    edited, :meth:`SQPSolver.step` and :meth:`SQPSolver.step_at` (a lookup that missed
    solved nothing, and its step follows).
    """

    def edited_form(step):
        def edited(*args):
            had, before = solver.has_previous, solver.previous_plan.copy()
            step(*args)
            if step.__name__ == "step_at" and solver.reference_missed:
                return
            solver._flags["has_previous"][0] = had
            solver.previous_plan[...] = before
            U = solver._arrays.U.copy()
            edit(U)
            solver.settle(-1, U)

        return edited

    solver.step, solver.step_at = edited_form(solver.step), edited_form(solver.step_at)


def _patched(ctrl, first_surge):
    """Surge's solve returns its solution with its first force set to ``first_surge``.

    Returns the first force of each subsystem's solution, in input order, as solved.
    """
    first = {}
    for prob in ctrl.problems(5):
        solve, name, i = prob.solver.solve, prob.sub.name, prob.sub.input

        def patched(*args, solve=solve, name=name, i=i, **kwargs):
            result = solve(*args, **kwargs)
            U = result.U.copy()
            if name == "surge":
                U[0, 0] = first_surge
            first[i] = float(U[0, 0])
            return dataclasses.replace(result, U=U)

        prob.solver.solve = patched
    return first


def test_a_dmpc_force_beyond_the_box_but_within_the_thrusters_is_its_excess(case_one):
    """330 N of surge allocates within 500 N a thruster: applied, its 12 N over tau_max kept."""
    reference, law, _ = case_one
    ctrl = DMPC(VEHICLE, reference, horizon=5, law=law)
    _patched(ctrl, FORCE_LIMIT + 12.0)
    cmd = ctrl.command(0.0, np.array([0.5, 0, 0, 0, 0, 0.0]))
    assert np.abs(cmd.thrusts).max() < LIMIT  # within the thrusters: not refused
    assert cmd.tau[0] == pytest.approx(FORCE_LIMIT + 12.0)
    assert str(cmd.stats.status) == "fallback:clipped"
    assert cmd.stats.preclip_excess == pytest.approx(12.0)


@pytest.mark.parametrize("surge, law_larger", [(450.0, True), (1200.0, False)])  # N
def test_a_dmpc_step_that_falls_back_to_a_law_beyond_the_limit_keeps_the_larger_excess(
        case_one, surge, law_larger):
    """The step's forces allocate beyond 500 N, and no stored plan is valid: the law.

    Sway and yaw solve at their bound, 318 N; surge at 450 N exceeds 500 N a thruster by
    about 28 N, less than the law's 50 N; at 1200 N by about 249 N.
    """
    from sqpmpc.controllers.distributed import AssumedThrusts

    reference, law, auxiliary = case_one
    ctrl = DMPC(VEHICLE, reference, horizon=5, law=law)
    stale = np.full((5, 3), 2.0 * FORCE_LIMIT)  # beyond the box: _keep refuses it
    ctrl.assumed = AssumedThrusts(stale)
    first = _patched(ctrl, surge)
    cmd = ctrl.command(0.0, FAR)
    computed = B_PINV @ np.array([first[0], first[1], first[2]])
    assert _excess(computed, LIMIT) > 0 and ctrl.last_step.solution is None  # refused
    assert (_excess(auxiliary, LIMIT) > _excess(computed, LIMIT)) is law_larger
    assert str(cmd.stats.status) == "fallback:thrust_limit"
    np.testing.assert_allclose(cmd.thrusts, np.clip(auxiliary, -LIMIT, LIMIT), atol=1e-9)
    assert cmd.stats.preclip_excess == pytest.approx(
        max(_excess(auxiliary, LIMIT), _excess(computed, LIMIT)), abs=1e-9)


@pytest.mark.parametrize("relative, kept", [(0.5, True), (2.0, False)])  # x LIMIT_RTOL
def test_a_stored_sequence_is_kept_within_the_force_box_up_to_the_commands_rounding(
        case_one, relative, kept):
    """The stored plan's bound is the one every command meets: the box up to LIMIT_RTOL."""
    from sqpmpc.closed_loop import LIMIT_RTOL

    reference, law, _ = case_one
    ctrl = DMPC(VEHICLE, reference, horizon=5, law=law)
    tau = np.zeros((5, 3))
    tau[:, 1] = FORCE_LIMIT * (1 + relative * LIMIT_RTOL)  # sway alone: within the thrusters
    assert (ctrl._keep(tau) is not None) is kept
