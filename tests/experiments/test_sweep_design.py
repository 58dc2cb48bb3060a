"""A sweep design's runs: its offsets drawn as documented, BSC once per remaining grid point."""

import itertools

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments.sweep import SweepDesign


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), seeds=st.integers(1, 5), position=st.floats(0.0, 3.0),
       heading=st.floats(0.0, 1.5), velocity=st.floats(0.0, 1.0))
def test_offset_k_is_uniform_from_the_generator_of_seed_and_k_within_its_ranges(
        seed, seeds, position, heading, velocity):
    design = SweepDesign(seeds=seeds, seed=seed, position_offset=position,
                         heading_offset=heading, velocity_offset=velocity)
    offsets = design.offsets()
    half = np.array([position, position, heading, velocity, velocity, velocity])
    assert offsets.shape == (seeds, 6)
    for k in range(seeds):
        expected = np.random.default_rng((seed, k)).uniform(-half, half)
        np.testing.assert_array_equal(offsets[k], expected)
    assert np.all(np.abs(offsets) <= half)
    # a seed's offset does not depend on how many seeds the design has
    np.testing.assert_array_equal(SweepDesign(seeds=seeds + 2, seed=seed,
                                              position_offset=position, heading_offset=heading,
                                              velocity_offset=velocity).offsets()[:seeds],
                                  offsets)


def test_bsc_runs_once_per_remaining_grid_point_and_every_run_shares_its_seeds_offset():
    design = SweepDesign(controllers=("bsc", "nmpc", "mdmpc"), trajectories=("sine", "eight"),
                         horizons=(3, 5), plant_errors=(0.0, 0.2), disturbance_scales=(0.0, 1.0),
                         backends=("osqp", "clarabel"), seeds=2, steps=10)
    runs = design.runs()
    bsc = [r for r in runs if r.controller == "bsc"]
    mpc = [r for r in runs if r.controller != "bsc"]
    # no horizon or backend for the law: trajectories x plant errors x scales x seeds
    assert len(bsc) == 2 * 2 * 2 * 2 and all((r.horizon, r.backend) == (0, "") for r in bsc)
    assert len(mpc) == 2 * 2 * 2 * 2 * 2 * 2 * 2
    grid = set(itertools.product(("nmpc", "mdmpc"), ("sine", "eight"), (3, 5), (0.0, 0.2),
                                 (0.0, 1.0), ("osqp", "clarabel"), (0, 1)))
    assert {(r.controller, r.trajectory, r.horizon, r.plant_error, r.disturbance_scale,
             r.backend, r.seed) for r in mpc} == grid
    offsets = design.offsets()
    for r in runs:
        assert r.offset == tuple(float(v) for v in offsets[r.seed])
        assert r.steps == 10
    assert runs == design.runs()  # a fixed order
