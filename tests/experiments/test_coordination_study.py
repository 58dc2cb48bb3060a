"""The coordination study's quick version: the rows it reduces a closed loop to."""

import math

from experiments.coordination import Point, grid, quick, table


def test_the_quick_study_measures_the_gap_rounds_and_iterations_of_each_loop():
    rows = quick()
    assert [r.point.loss for r in rows] == [0.0, 0.2]
    for r in rows:
        assert math.isfinite(r.error_m) and r.error_m < 1.0
        # F* is the centralized optimum: no plan beats it by more than its tolerance
        assert r.gap_median >= -1e-9 and r.gap_max >= r.gap_median
        assert r.first_gap_max_N >= r.first_gap_median_N >= 0.0
        assert r.rounds_per_step == 6.0  # 2 passes of 3 solves in sequence
        assert r.sqp_per_solve >= 1.0
    assert table(rows).count("\n") == 3  # header, rule, two rows


def test_the_grid_has_nmpc_once_per_case_and_horizon_and_every_scheme_point():
    points = grid(("sine",), (10,), (1, 3), (0.0, 0.2))
    assert points[0] == Point("sine", 10, "nmpc")
    assert len(points) == 1 + 4 * 2 * 2
