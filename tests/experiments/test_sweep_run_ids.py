"""Sweep run ids are stable across versions and distinct for distinct runs.

A rerun into a sweep's directory skips the rows whose run id it finds there, so an id must
not move when options are added (old directories keep resuming), and two runs that differ
in anything must not share one. The pinned ids were computed by the sweep code of the
commits named, not by this one: 3284aaa (the first sweep, before any option), 46c62b2
(with RTI and the contraction form) and d6af284 (with rDMPC's clock and time budget).
"""

import dataclasses

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.sweep import SweepDesign, SweepRun

#: Designs of 3284aaa: the options did not exist, so they take the values that keep ids.
FIRST = SweepDesign(controllers=("bsc", "mdmpc"), trajectories=("sine", "eight"), seeds=2,
                    plant_errors=(0.0, 0.2), steps=100, seed=3, contraction="paper",
                    clock="wall")
FIRST_IDS = {
    ("bsc", "sine", 0.0, 0): "e4020b97cbd3c34d", ("bsc", "sine", 0.0, 1): "366e7ea4c0146162",
    ("bsc", "sine", 0.2, 0): "7945b9488fc2d305", ("bsc", "sine", 0.2, 1): "09ff7d7caa37d7a4",
    ("bsc", "eight", 0.0, 0): "9860f3260eb19ff1", ("bsc", "eight", 0.0, 1): "c3b5c16925ea329b",
    ("bsc", "eight", 0.2, 0): "7853687affdf7a4c", ("bsc", "eight", 0.2, 1): "2d2b129540ad5319",
    ("mdmpc", "sine", 0.0, 0): "1a0d5a0f650d83b9", ("mdmpc", "sine", 0.0, 1): "9133bea6c682182a",
    ("mdmpc", "sine", 0.2, 0): "50cdfbf11db67516", ("mdmpc", "sine", 0.2, 1): "06bdc826bd2b0baa",
    ("mdmpc", "eight", 0.0, 0): "7d5f6751f261bb82",
    ("mdmpc", "eight", 0.0, 1): "a9daa13ad460383a",
    ("mdmpc", "eight", 0.2, 0): "bc27b1071be61a35",
    ("mdmpc", "eight", 0.2, 1): "560931717de4f1ab",
}
SECOND = SweepDesign(controllers=("nmpc", "dmpc", "rdmpc"), trajectories=("sine",),
                     horizons=(3, 5), disturbance_scales=(0.0, 1.0), seeds=1, steps=50,
                     seed=17, position_offset=2.0, heading_offset=0.8, velocity_offset=0.3,
                     contraction="paper", clock="wall")
SECOND_IDS = {
    ("nmpc", 3, 0.0): "63056a26ce6d8067", ("nmpc", 3, 1.0): "93fc907332e9b5ff",
    ("nmpc", 5, 0.0): "3577e8eb64cfb40d", ("nmpc", 5, 1.0): "8b969c11b96e5e30",
    ("dmpc", 3, 0.0): "d902a312fe51fa87", ("dmpc", 3, 1.0): "0e7da2dc064ff3b6",
    ("dmpc", 5, 0.0): "04f13b2296a12ab2", ("dmpc", 5, 1.0): "a8318f51bc11e51a",
    ("rdmpc", 3, 0.0): "6ade7901abae8bda", ("rdmpc", 3, 1.0): "b7618f7a607ac4c0",
    ("rdmpc", 5, 0.0): "7569f5fc383bc7da", ("rdmpc", 5, 1.0): "076cc92f302939c6",
}
#: 46c62b2: RTI for NMPC and the sampled contraction for mDMPC and rDMPC (rDMPC on the wall).
OPTIONS = SweepDesign(controllers=("nmpc", "mdmpc", "rdmpc"), trajectories=("eight",),
                      seeds=1, steps=80, seed=5, rti=True, contraction="sampled", clock="wall")
OPTIONS_IDS = {"nmpc": "53e66adf039fbb4f", "mdmpc": "aba7c2b2365a8afb",
               "rdmpc": "7fdc631cceaf741a"}


def test_the_first_sweeps_run_ids_are_unchanged():
    runs = FIRST.runs()
    assert {(r.controller, r.trajectory, r.plant_error, r.seed): r.run_id
            for r in runs} == FIRST_IDS
    assert {(r.controller, r.horizon, r.disturbance_scale): r.run_id
            for r in SECOND.runs()} == SECOND_IDS


def test_the_run_ids_of_designs_with_rti_and_the_sampled_contraction_are_unchanged():
    assert {r.controller: r.run_id for r in OPTIONS.runs()} == OPTIONS_IDS


def test_a_cost_clock_rdmpc_with_its_own_budget_keeps_the_id_it_was_given_at_d6af284():
    design = SweepDesign(controllers=("rdmpc",), trajectories=("sine",), seeds=1, steps=80,
                         seed=5, clock="cost", time_budget=0.05)
    assert [r.run_id for r in design.runs()] == ["603a393439c526ba"]


BASE = SweepRun("mdmpc", "sine", 5, 0.2, 1.0, "osqp", 0, (0.1, -0.2, 0.3, 0.0, 0.05, -0.01),
                100)
#: For each field, values other than BASE's that a run may take.
OTHERS = {
    "controller": ["bsc", "nmpc", "dmpc", "rdmpc"],
    "trajectory": ["eight", "circle", "spline", "models.bluerov2:PoolSine"],
    "horizon": [0, 1, 3, 10, 40],
    "plant_error": [0.0, 0.1, 0.25, 0.5],
    "disturbance_scale": [0.0, 0.5, 2.0, 3.0],
    "backend": ["", "clarabel", "daqp", "qpsolvers:osqp"],
    "seed": [1, 2, 17, 1000],
    "offset": [(0.1, -0.2, 0.3, 0.0, 0.05, 0.01), (0.0,) * 6, (0.1, -0.2, 0.3, 0.0, 0.05)],
    "steps": [1, 50, 99, 300],
    "rti": [True],
    "contraction": ["sampled"],
    "clock": ["cost"],
    "time_budget": [0.05, 0.0015, 0.2, 1.0],
    "coordination": ["jacobi", "gauss-seidel", "sensitivity", "sensitivity-gauss-seidel"],
    "passes": [2, 3, 5, 40],
    "coordination_tolerance": [0.0, 1e-3, 0.1],
    "damping": [0.3, 0.5, 0.99],
    "latency": [1, 2, 5],
    "jitter": [1, 3],
    "loss": [0.05, 0.2, 0.5],
    "loss_seed": [1, 7, 123],
}
#: every option away from its default: the base of the distinctness test's second half
WITH_OPTIONS = dict(rti=True, contraction="sampled", clock="cost", time_budget=0.02,
                    coordination="sensitivity", passes=3, coordination_tolerance=0.01,
                    damping=0.5, latency=1, jitter=2, loss=0.1, loss_seed=9)


def test_every_field_of_a_run_is_among_the_fields_the_distinctness_test_varies():
    assert set(OTHERS) == {f.name for f in dataclasses.fields(SweepRun) if f.init}


@settings(max_examples=120, deadline=None)
@given(data=st.data())
def test_two_runs_that_differ_in_any_one_field_have_different_ids(data):
    name = data.draw(st.sampled_from(sorted(OTHERS)))
    base = BASE
    if data.draw(st.booleans()):  # from a base with every option set, too
        base = dataclasses.replace(BASE, **WITH_OPTIONS)
    # another value; from the base with options, an option back at its default too
    value = data.draw(st.sampled_from([v for v in OTHERS[name] + [getattr(BASE, name)]
                                       if v != getattr(base, name)]))
    other = dataclasses.replace(base, **{name: value})
    assert other.run_id != base.run_id, (name, value)


def test_the_same_run_built_twice_has_the_same_id():
    again = SweepRun(**{f.name: getattr(BASE, f.name) for f in dataclasses.fields(SweepRun)
                        if f.init})
    assert again.run_id == BASE.run_id and again is not BASE
    assert len(BASE.run_id) == 16 and int(BASE.run_id, 16) >= 0


@pytest.mark.parametrize("design", [FIRST, SECOND, OPTIONS])
def test_a_designs_runs_have_distinct_ids(design):
    runs = design.runs()
    assert len({r.run_id for r in runs}) == len(runs)


def test_a_run_at_the_default_coordination_and_network_keeps_its_id():
    """The coordination options enter a run's id only when set (old sweeps resume)."""
    assert dataclasses.replace(BASE, coordination=None, passes=1, coordination_tolerance=None,
                               damping=1.0, latency=0, jitter=0, loss=0.0,
                               loss_seed=0).run_id == BASE.run_id
    # SECOND's ids were pinned before these options existed, DMPC's and rDMPC's among them
    assert {(r.controller, r.horizon, r.disturbance_scale): r.run_id
            for r in dataclasses.replace(SECOND, passes=1, loss=0.0).runs()} == SECOND_IDS


def test_the_coordination_options_reach_the_distributed_runs_only():
    design = dataclasses.replace(SECOND, coordination="sensitivity-gauss-seidel", passes=3,
                                 damping=0.5, loss=0.2)
    for run, before in zip(design.runs(), SECOND.runs(), strict=True):
        distributed = run.controller in ("dmpc", "rdmpc")
        assert (run.run_id != before.run_id) == distributed, run.controller
        assert (run.passes, run.loss, run.damping) == ((3, 0.2, 0.5) if distributed
                                                       else (1, 0.0, 1.0))
