"""The coordination study's quick version: the rows it reduces a closed loop to."""

import dataclasses
import math

import numpy as np
import pytest

from experiments.coordination import Point, Row, grid, measure, priority, quick, read_rows, table
from experiments.results import is_timing
from sqpmpc.errors import SQPMPCError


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
    assert len(points) == len(set(points)) == 1 + 4 * 2 * 2


def _row(point, error=0.001):
    return Row(point, error, 1e-3, 2e-3, 0.5, 1.5, 2.0, 0, 3.0, 0.25)


def test_the_grid_runs_the_goals_points_first():
    points = grid()
    assert len(points) == len(set(points)) == 2 * 4 + 2 * 4 * 4 * 4 * 3
    keys = [priority(p) for p in points]
    assert keys == sorted(keys)
    first = points[:6]
    assert {(p.scheme, p.horizon) for p in first} == {("nmpc", N) for N in (10, 20, 40)}
    # then per N = 10, 20, 40: both cases, each scheme, P <= 3, without loss, then at 20%
    for i, N in enumerate((10, 20, 40)):
        block = points[6 + i * 48:6 + (i + 1) * 48]
        assert [(p.horizon, p.passes <= 3, p.loss) for p in block] == [(N, True, 0.0)] * 24 + [
            (N, True, 0.2)] * 24
    assert all(p.horizon == 5 or p.passes == 5 or p.loss == 0.05
               for p in points[6 + 3 * 48:] if p.scheme != "nmpc")


def test_an_interrupted_grid_resumes_without_rerunning_a_finished_point(tmp_path, monkeypatch):
    import experiments.coordination as study

    measured = []
    monkeypatch.setattr(study, "measure", lambda p: measured.append(p) or _row(p))
    points = grid(("sine",), (5,), (1,), (0.0, 0.2))
    out = tmp_path / "rows.jsonl"
    whole = study.run_grid(points, out)
    assert measured == points and [r.point for r in whole] == points
    lines = out.read_text().splitlines(keepends=True)
    out.write_text("".join(lines[:2]) + lines[2][:40])  # an interrupt in the third row's write
    measured.clear()
    again = study.run_grid(points, out)
    assert measured == points[2:]  # the torn row is measured again, the two before it are not
    assert out.read_text().splitlines(keepends=True) == lines and again == whole
    assert read_rows(out) == whole


def test_a_bad_point_fails_before_any_run(monkeypatch):
    import experiments.coordination as study

    monkeypatch.setattr(study, "measure", pytest.fail)
    with pytest.raises(SQPMPCError, match="loss must be a probability"):
        study.run_grid(grid(("sine",), (5,), (1,), (0.0, 1.5)), None)


def test_a_closed_loop_repeats_its_row_but_the_timing_column():
    point = Point("sine", 5, "sensitivity w=0.5", 2, 0.2, steps=6)
    first, second = measure(point), measure(point)
    assert dataclasses.replace(first, ideal_parallel_wall_ms=0.0) == dataclasses.replace(
        second, ideal_parallel_wall_ms=0.0)
    assert [f.name for f in dataclasses.fields(Row) if is_timing(f.name)] == [
        "ideal_parallel_wall_ms"]


def test_a_variant_scheme_is_chosen_by_label_and_an_unknown_one_is_refused():
    [point] = grid(("sine",), (5,), (2,), (0.0,), ["sensitivity-GS w=1"])
    config = point.config()
    assert (config.coordination, config.damping, config.passes) == (
        "sensitivity-gauss-seidel", 1.0, 2)
    with pytest.raises(SQPMPCError, match="unknown scheme 'admm'; expected one of: nmpc"):
        Point("sine", 5, "admm").config()


def test_the_centralized_weights_variants_subproblems_weight_the_kinematic_states_thrice():
    from experiments.coordination import _with_centralized_weights
    from models.falcon import Backstepping, FalconReference, FalconVehicle
    from models.trajectories import Sinusoid

    vehicle = FalconVehicle()
    reference = FalconReference(Sinusoid(), vehicle.parameters, duration=5.0)
    point = Point("sine", 5, "sensitivity-GS w=1 J-weights", 2)
    controller = _with_centralized_weights(point.config(), vehicle, reference,
                                           Backstepping(reference, vehicle.parameters))
    assert controller.coordination.centralized_weights
    for prob in controller.problems(5):
        own = vehicle.Q[np.ix_(prob.idx, prob.idx)]
        kinematic = [k for k, state in enumerate(prob.idx) if state < 3]
        assert np.diag(prob.ocp.Q)[kinematic].tolist() == (3 * np.diag(own)[kinematic]).tolist()


def test_the_goals_table_holds_the_goal_cells_and_names_those_not_run():
    from experiments.coordination import goals

    rows = [_row(Point("sine", 10, "nmpc"), error=0.002),
            _row(Point("sine", 10, "jacobi", 1)), _row(Point("sine", 10, "jacobi", 3), 0.003),
            _row(Point("sine", 10, "jacobi", 2, 0.2), error=0.004),
            _row(Point("sine", 5, "jacobi", 3))]  # N = 5 is no goal's
    text = goals(rows).splitlines()
    assert len(text) == 3  # header, rule, sine N = 10 jacobi
    cells = [c.strip() for c in text[2].strip("|").split("|")]
    assert cells == ["sine", "10", "jacobi", "1.00e-03", "not run", "1.00e-03", "0.003", "1.50",
                     "0.004 (P = 2 only)"]
