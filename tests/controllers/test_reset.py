"""reset() restores the whole initial state: of every controller with state, and of a solver.

tests/test_repeatability.py checks a second run against the first on a few controllers.
Here: rDMPC's adaptation (i_SQP,max, N and the clock) undone by name; the whole rows of a
second ``simulate()`` with the same object (every file column but the wall times, and
every statistic of every subproblem) for each controller and engine variant that keeps
state between steps; and ``SQPSolver.reset`` on each path, formulation and kept backend.
"""

import csv
import io

import numpy as np
import pytest

from experiments.results import is_timing, subproblems_csv, trajectory_csv
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc import SQPSettings, SQPSolver
from sqpmpc.controllers import DMPC, MDMPC, NMPC, RDMPC
from sqpmpc.controllers.communication import Communication
from sqpmpc.controllers.distributed import StepRecord
from sqpmpc.errors import InvalidParameterError
from sqpmpc.simulation import simulate
from tests.problems import falcon_instance

X0 = np.array([0.4, -0.3, 0.2, 0.0, 0.0, 0.0])
STEPS = 15


@pytest.fixture(scope="module")
def setting():
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("eight"), FALCON, duration=10.0)
    return vehicle, reference, Backstepping(reference)


def _adaptive(vehicle, reference, law):
    """An rDMPC whose budget cuts i_SQP,max to 1 and then the horizon, on the cost clock."""
    return RDMPC(vehicle, reference, law=law, horizon=5, t_max=1.5e-4, i_max=3, delta_i1=1,
                 delta_i2=1, adapt_horizon=True, min_horizon=2)


def test_rdmpc_reset_after_adaptation_returns_to_its_initial_cap_horizon_and_clock(setting):
    vehicle, reference, law = setting
    ctrl = _adaptive(vehicle, reference, law)
    x = X0.copy()
    for k in range(12):
        x = step(x, ctrl.command(k * 0.1, x).tau)
    # the precondition: the run moved every piece of state reset() must restore
    assert ctrl.i_max == 1 and ctrl.current_horizon < 5
    assert ctrl.timer.now() > 0 and ctrl.assumed is not None
    assert ctrl.last_step != StepRecord()
    ctrl.reset()
    assert (ctrl.i_max, ctrl.current_horizon) == (3, 5)
    assert ctrl.i_max == ctrl.i_max_initial and ctrl.current_horizon == ctrl.horizon
    assert ctrl.timer.now() == 0.0
    assert ctrl.assumed is None and ctrl.last_step == StepRecord()
    # and the next command is a fresh controller's, adaptation record included
    fresh = _adaptive(vehicle, reference, law)
    a, b = ctrl.command(0.0, X0), fresh.command(0.0, X0)
    np.testing.assert_array_equal(a.thrusts, b.thrusts)
    assert _stats(a.stats) == _stats(b.stats)


def _stats(stats):
    """Every field of a step's statistics but the wall times."""
    subs = [(s.name, s.sqp_iter, s.qp_iter, s.sqp_status, s.flops_measured,
             s.flops_a_priori, s.relaxed) for s in stats.subproblems]
    extra = {k: v for k, v in stats.extra.items() if not is_timing(k)}
    return (str(stats.status), stats.sqp_iter, stats.qp_iter, stats.flops_measured,
            stats.flops_a_priori, stats.preclip_excess, subs, extra)


def _rows(text):
    """A CSV's rows without its wall-time columns."""
    rows = list(csv.reader(io.StringIO(text)))
    keep = [i for i, name in enumerate(rows[0]) if not is_timing(name)]
    return [[row[i] for i in keep] for row in rows]


#: Every controller and engine variant that carries state from one step to the next.
VARIANTS = {
    "nmpc": lambda v, r, law: NMPC(v, r, horizon=5, law=law),
    "nmpc-python": lambda v, r, law: NMPC(v, r, horizon=5, law=law, compiled=False),
    "nmpc-sparse": lambda v, r, law: NMPC(v, r, horizon=5, law=law, formulation="sparse"),
    "nmpc-sparse-python": lambda v, r, law: NMPC(v, r, horizon=5, law=law,
                                                 formulation="sparse", compiled=False),
    "nmpc-rti": lambda v, r, law: NMPC(v, r, horizon=5, law=law, rti=True),
    "nmpc-rti-python": lambda v, r, law: NMPC(v, r, horizon=5, law=law, rti=True,
                                              compiled=False),
    "nmpc-exact": lambda v, r, law: NMPC(v, r, horizon=5, law=law, hessian="exact"),
    "nmpc-clarabel": lambda v, r, law: NMPC(v, r, horizon=5, law=law, backend="clarabel"),
    "dmpc": lambda v, r, law: DMPC(v, r, horizon=5, law=law),
    "dmpc-delayed": lambda v, r, law: DMPC(v, r, horizon=5, law=law,
                                                  communication=Communication(latency=1)),
    "dmpc-parallel": lambda v, r, law: DMPC(v, r, horizon=5, law=law, parallel=True),
    "mdmpc": lambda v, r, law: MDMPC(v, r, horizon=5, law=law),
    "mdmpc-paper": lambda v, r, law: MDMPC(v, r, horizon=5, law=law, contraction="paper"),
    "rdmpc-adaptive": _adaptive,
}


#: The variants of the default suite, one for each kind of state reset() drops; --slow: all.
QUICK = ("nmpc", "nmpc-python", "nmpc-rti", "dmpc-delayed", "dmpc-parallel", "mdmpc",
         "rdmpc-adaptive")


@pytest.mark.parametrize("variant", [
    name if name in QUICK else pytest.param(name, marks=pytest.mark.slow) for name in VARIANTS])
def test_a_second_simulate_with_the_same_controller_gives_the_first_runs_rows(setting,
                                                                              variant):
    vehicle, reference, law = setting
    ctrl = VARIANTS[variant](vehicle, reference, law)
    try:
        runs = [simulate(lambda x, tau: step(x, tau), ctrl, reference, X0, STEPS, 0.1,
                         channels=vehicle.channels) for _ in range(2)]
    finally:
        getattr(ctrl, "close", lambda: None)()
    first, second = runs
    assert _rows(trajectory_csv(second)) == _rows(trajectory_csv(first))
    subs = subproblems_csv(first)
    if subs is not None:
        assert _rows(subproblems_csv(second)) == _rows(subs)
    assert [_stats(s) for s in second.stats] == [_stats(s) for s in first.stats]
    np.testing.assert_array_equal(second.x, first.x)  # bit for bit, beyond the CSV's repr


@pytest.mark.parametrize("compiled", [True, False])
def test_a_reset_rti_controller_prepares_anew_even_at_the_time_it_last_prepared_for(
        setting, compiled):
    """After reset(), a step at the time the last preparation was for is a fresh one's.

    A step at 0.1 s leaves the QP of 0.2 s prepared; after reset() a step at 0.2 s is a
    fresh controller's first step there, not a feedback on that preparation.
    """
    vehicle, reference, law = setting
    ctrl = NMPC(vehicle, reference, horizon=5, law=law, rti=True, compiled=compiled)
    ctrl.command(0.1, X0)
    ctrl.reset()
    x = X0 + [0.1, 0.1, -0.1, 0.05, 0.0, 0.0]
    fresh = NMPC(vehicle, reference, horizon=5, law=law, rti=True, compiled=compiled)
    a, b = ctrl.command(0.2, x), fresh.command(0.2, x)
    np.testing.assert_array_equal(a.thrusts, b.thrusts)
    assert _stats(a.stats) == _stats(b.stats)


def _solver_runs(solver, x_ref, states):
    """Solve from each state in turn (the warm start carried), then the first one again."""
    return [solver.solve(x, x_ref) for x in states]


SOLVERS = {
    "compiled-condensed": dict(compiled=True),
    "compiled-sparse": dict(compiled=True, formulation="sparse"),
    "python-condensed": dict(compiled=False),
    "python-sparse": dict(compiled=False, formulation="sparse"),
    "python-clarabel": dict(compiled=False, backend="clarabel"),
    "compiled-exact": dict(compiled=True, hessian="exact"),
}


@pytest.mark.parametrize("kind", list(SOLVERS))
def test_a_reset_solver_solves_as_a_fresh_one_bit_for_bit(kind):
    ocp, x0, x_ref = falcon_instance()
    settings = SQPSettings(warn=False, max_iter=3)
    solver = SQPSolver(ocp, settings=settings, **SOLVERS[kind])
    fresh = SQPSolver(ocp, settings=settings, **SOLVERS[kind])
    states = [x0, x0 + [0.2, -0.1, 0.1, 0.1, 0.0, 0.05], x0 + [-0.3, 0.2, -0.2, 0.0, 0.1, 0.0]]
    _solver_runs(solver, x_ref, states)
    solver.reset()
    a, b = solver.solve(x0, x_ref), fresh.solve(x0, x_ref)
    np.testing.assert_array_equal(a.U, b.U)
    assert a.qp_iterations == b.qp_iterations and a.status is b.status
    assert (a.duals is None) == (b.duals is None)
    if a.duals is not None:
        np.testing.assert_array_equal(a.duals, b.duals)


@pytest.mark.parametrize("kind", ["compiled-condensed", "python-condensed", "python-sparse"])
def test_without_a_reset_the_carried_warm_start_shows(kind):
    """The precondition of the test above: what reset() drops does change the next solve."""
    ocp, x0, x_ref = falcon_instance()
    settings = SQPSettings(warn=False, max_iter=3)
    solver = SQPSolver(ocp, settings=settings, **SOLVERS[kind])
    fresh = SQPSolver(ocp, settings=settings, **SOLVERS[kind])
    _solver_runs(solver, x_ref, [x0 + [0.2, -0.1, 0.1, 0.1, 0.0, 0.05],
                                 x0 + [-0.3, 0.2, -0.2, 0.0, 0.1, 0.0]])
    a, b = solver.solve(x0, x_ref), fresh.solve(x0, x_ref)
    assert a.qp_iterations != b.qp_iterations or not np.array_equal(a.U, b.U)


def test_a_reset_drops_the_rti_preparation_on_both_paths():
    ocp, x0, x_ref = falcon_instance()
    for compiled in (True, False):
        solver = SQPSolver(ocp, compiled=compiled)
        solver.prepare(x0, x_ref)
        solver.reset()
        with pytest.raises(InvalidParameterError, match="prepare"):
            solver.feedback(x0)
