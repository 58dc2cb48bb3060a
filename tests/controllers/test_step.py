"""NMPC's step path: ``step(t, x, out)`` and ``command()`` on it, against the algorithm spelled out.

The oracle of each step is the NMPC algorithm written with the engine's public pieces:
the shifted previous plan (16) as the warm start, ``SQPSolver.solve``, the refusal tests,
the clipped safe command and tau = B u (5) by numpy. The step path must apply the same
thrusts, bit for bit, and the same generalized thrust up to the summation order of B u.
"""

import numpy as np
import pytest

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc import OCP, SQPSolver
from sqpmpc.controllers import NMPC, OK, Fallback, fallback
from sqpmpc.controllers.nmpc import controller_settings
from sqpmpc.errors import BackendError, DimensionError, InvalidParameterError, NonFiniteError

X0 = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
LIMIT = 500.0  # N, the Falcon's thrust limit


def _reference():
    return FalconReference(trajectory_by_name("sine"), FALCON, 8.0)


class _Oracle:
    """The NMPC step spelled out: warm start, solve, refusal, safe command, B u."""

    def __init__(self, vehicle, reference, compiled, backend="osqp"):
        self.vehicle, self.reference = vehicle, reference
        self.nmpc = NMPC(vehicle, reference, horizon=5, backend=backend, compiled=compiled)
        self.solver = SQPSolver(self.nmpc.ocp, backend, controller_settings(None),
                                compiled=compiled)
        self.B = vehicle.generalize(np.eye(4)).T
        self.U = None

    def step(self, t, x):
        if self.U is None:  # B+ tau_d along the horizon, clipped; (16)'s shift after
            forces = self.reference.forces(t + np.arange(5) * 0.1)
            warm = np.clip(self.vehicle.allocate(forces), -LIMIT, LIMIT)
        else:
            warm = np.vstack([self.U[1:], self.U[-1:]])
        x_ref = self.reference.states(t + np.arange(6) * 0.1, x)
        result = self.solver.solve(x, x_ref, U0=warm, check=False)
        ok = (result.status.usable and np.isfinite(result.U).all()
              and (np.abs(result.U[0]) <= LIMIT * (1 + 1e-9)).all())
        if ok:
            self.U, thrusts, status = result.U, result.U[0], OK
        elif self.U is not None and (np.abs(warm[0]) <= LIMIT * (1 + 1e-9)).all():
            self.U, thrusts, status = warm, warm[0], fallback(Fallback.of(result.status))
        else:
            raise AssertionError("the oracle covers the steps that need no auxiliary law")
        clipped = np.minimum(np.maximum(thrusts, -LIMIT), LIMIT)
        return clipped, clipped @ self.B.T, status, result


@pytest.mark.parametrize("compiled", [True, False])
def test_a_closed_loop_of_steps_applies_the_algorithms_thrusts_bit_for_bit(compiled):
    vehicle, reference = FalconVehicle(), _reference()
    oracle = _Oracle(vehicle, reference, compiled)
    nmpc = NMPC(vehicle, reference, horizon=5, compiled=compiled)
    assert nmpc.solver.compiled is compiled
    out, x = np.empty(7), X0.copy()
    for k in range(25):
        thrusts, tau, status, result = oracle.step(k * 0.1, x)
        assert nmpc.step(k * 0.1, x, out) == status
        np.testing.assert_array_equal(out[:4], thrusts)
        np.testing.assert_allclose(out[4:], tau, rtol=1e-14, atol=1e-9)
        np.testing.assert_array_equal(nmpc.solver.previous_plan, oracle.U)
        assert nmpc.solver.step_summary()[:3] == (result.status, result.sqp_iterations,
                                                  result.qp_iterations_total)
        x = step(x, out[4:])


@pytest.mark.parametrize("compiled", [True, False])
def test_command_is_the_step_in_objects(compiled):
    vehicle, reference = FalconVehicle(), _reference()
    by_step, by_command = (NMPC(vehicle, reference, horizon=5, compiled=compiled)
                           for _ in range(2))
    out, x = np.empty(7), X0.copy()
    for k in range(15):
        status = by_step.step(k * 0.1, x, out)
        command = by_command.command(k * 0.1, x)
        assert command.stats.status == status and command.stats.sqp_iter > 0
        np.testing.assert_array_equal(np.concatenate([command.thrusts, command.tau]), out)
        x = step(x, command.tau)


def test_the_compiled_and_the_plain_step_agree_to_the_qp_tolerance():
    vehicle, reference = FalconVehicle(), _reference()
    runs = []
    for compiled in (True, False):
        nmpc, out, x, seen = NMPC(vehicle, reference, horizon=5, compiled=compiled), \
            np.empty(7), X0.copy(), []
        for k in range(20):
            seen.append((nmpc.step(k * 0.1, x, out), out.copy()))
            x = step(x, out[4:])
        runs.append(seen)
    for (status_c, out_c), (status_p, out_p) in zip(*runs, strict=True):
        assert status_c == status_p
        np.testing.assert_allclose(out_c, out_p, rtol=0, atol=1e-9)


def test_a_backend_error_applies_the_shifted_plan_then_the_law_once_it_is_gone():
    vehicle, reference = FalconVehicle(), _reference()
    law = Backstepping(reference)
    nmpc = NMPC(vehicle, reference, horizon=5, law=law, compiled=False)
    out, x = np.empty(7), X0.copy()
    assert nmpc.step(0.0, x, out) == OK
    plan = nmpc.solver.previous_plan.copy()

    def raising(qp):
        raise BackendError("injected fault")

    nmpc.solver._driver.qp.solve = raising  # the plain driver's QP, after the warm start
    x = step(x, out[4:])
    assert nmpc.step(0.1, x, out) == fallback(Fallback.BACKEND_ERROR)
    np.testing.assert_array_equal(out[:4], np.clip(plan[1], -LIMIT, LIMIT))  # (16)
    np.testing.assert_array_equal(nmpc.solver.previous_plan, np.vstack([plan[1:], plan[-1:]]))
    nmpc.solver.reset()  # no plan left: the auxiliary law, clipped and allocated
    nmpc.solver._driver.qp.solve = raising
    assert nmpc.step(0.2, x, out) == fallback(Fallback.BACKEND_ERROR)
    expected = np.clip(vehicle.allocate(law.law(0.2, x)), -LIMIT, LIMIT)
    np.testing.assert_array_equal(out[:4], expected)
    np.testing.assert_allclose(out[4:], vehicle.generalize(expected), rtol=1e-14, atol=1e-9)
    assert not nmpc.solver.has_previous


def test_a_plan_beyond_the_limit_is_refused_and_a_plan_of_nan_is_a_numerical_error():
    from sqpmpc import closed_loop

    U = np.full((5, 4), 100.0)
    assert closed_loop.refusal(True, U, LIMIT) == closed_loop.APPLIED
    assert closed_loop.refusal(False, U, LIMIT) == closed_loop.UNUSABLE_STATUS
    U[0, 2] = LIMIT * (1 + 2e-9)
    assert closed_loop.refusal(True, U, LIMIT) == closed_loop.BEYOND_LIMIT
    U[3, 1] = np.nan  # a later stage: the plan is the next warm start
    assert closed_loop.refusal(True, U, LIMIT) == closed_loop.NOT_FINITE
    assert Fallback.refused(closed_loop.BEYOND_LIMIT, None) is Fallback.THRUST_LIMIT
    assert Fallback.refused(closed_loop.NOT_FINITE, None) is Fallback.NUMERICAL_ERROR


def test_step_checks_its_measurement_and_its_buffer():
    nmpc = NMPC(FalconVehicle(), _reference(), horizon=5)
    with pytest.raises(NonFiniteError, match="finite"):
        nmpc.step(0.0, np.array([0.5, np.nan, 0, 0, 0, 0]), np.empty(7))
    with pytest.raises(NonFiniteError, match="time t"):
        nmpc.step(float("inf"), X0, np.empty(7))
    with pytest.raises(DimensionError, match=r"shape \(7,\)"):
        nmpc.step(0.0, X0, np.empty(6))
    for wrong in (np.empty(7, dtype=np.int64), np.empty(7, dtype=np.float32)):
        with pytest.raises(DimensionError, match=f"float64 array.*got {wrong.dtype}"):
            nmpc.step(0.0, X0, wrong)
    assert not nmpc.solver.has_previous  # nothing was settled
    status = nmpc.step(0, [0.5, 0, 0, 0, 0, 0])  # any numbers: the checked path, a new out
    assert status == OK and nmpc.solver.has_previous


def test_an_rti_controller_steps_as_it_commands():
    vehicle, reference = FalconVehicle(), _reference()
    by_step, by_command = (NMPC(vehicle, reference, horizon=5, rti=True) for _ in range(2))
    out, x = np.empty(7), X0.copy()
    for k in range(10):
        status = by_step.step(k * 0.1, x, out)
        command = by_command.command(k * 0.1, x)
        assert command.stats.status == status
        np.testing.assert_array_equal(np.concatenate([command.thrusts, command.tau]), out)
        x = step(x, command.tau)


class _Peer:
    """Another solver in the controller's place: any object with SQPSolver.solve."""

    def __init__(self, ocp):
        self.inner, self.resets = SQPSolver(ocp, "osqp", controller_settings(None)), 0

    def solve(self, *args, **kwargs):
        return self.inner.solve(*args, **kwargs)

    def reset(self):
        self.resets += 1
        self.inner.reset()


def test_reset_forgets_the_plan_when_a_peer_solves():
    nmpc = NMPC(FalconVehicle(), _reference(), horizon=5)
    nmpc.solver = peer = _Peer(nmpc.ocp)
    nmpc.command(0.0, X0)
    assert not np.array_equal(nmpc.warm_start(0.0), nmpc.initial_guess(0.0))
    nmpc.reset()
    np.testing.assert_array_equal(nmpc.warm_start(0.0), nmpc.initial_guess(0.0))
    assert peer.resets == 1


def test_a_solvers_step_needs_the_command_attached_a_guess_at_first_and_no_rows():
    nmpc = NMPC(FalconVehicle(), _reference(), horizon=5)
    x_ref = nmpc.reference.states(np.arange(6) * 0.1, X0)
    bare = SQPSolver(nmpc.ocp, "osqp", controller_settings(None))
    with pytest.raises(InvalidParameterError, match="attach_command"):
        bare.step(X0, x_ref, nmpc.initial_guess(0.0))
    with pytest.raises(InvalidParameterError, match="holds none: pass the warm start"):
        nmpc.solver.step(X0, x_ref, None)
    o = nmpc.ocp
    rows = SQPSolver(OCP(o.dynamics, o.horizon, o.Q, o.R, o.P, o.lb, o.ub, n_general=1))
    rows.attach_command(LIMIT, FalconVehicle().generalize(np.eye(4)).T)
    with pytest.raises(InvalidParameterError, match="n_general = 1 rows"):
        rows.step(X0, x_ref, nmpc.initial_guess(0.0))


def test_a_refusal_inside_the_compiled_call_is_the_plain_paths():
    """A command limit below the OCP's bounds: the optimum's first thrusts exceed it."""
    from sqpmpc import closed_loop

    vehicle, reference = FalconVehicle(), _reference()
    nmpc = NMPC(vehicle, reference, horizon=5)
    x_ref = reference.states(np.arange(6) * 0.1, X0)
    guess, outcomes = nmpc.initial_guess(0.0), []
    for compiled in (True, False):
        solver = SQPSolver(nmpc.ocp, "osqp", controller_settings(None), compiled=compiled)
        solver.attach_command(20.0, vehicle.generalize(np.eye(4)).T)
        solver.step(X0, x_ref, guess)
        outcomes.append((*solver.step_outcome(), solver.step_status(), solver.has_previous))
    (code, needs_law, excess, status, kept), plain = outcomes
    assert code == closed_loop.BEYOND_LIMIT and needs_law and not kept  # no plan to shift
    assert (code, needs_law, status, kept) == (plain[0], plain[1], plain[3], plain[4])
    assert excess == plain[2]  # none yet: the law's command is settled after the call
