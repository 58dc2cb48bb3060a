"""The quick benchmark runs every item and reports what the issues ask.

Times are reported by the benchmark, never asserted; these tests check its contract.
tests/experiments/test_bench_report.py checks each table's columns on recorded rows.
"""

import json
import sys

import pytest

from experiments.bench import BenchConfig, run_benchmarks
from experiments.bench.item5_profile import Phase
from experiments.bench.suite import ITEMS, load, write


class RecordingBar:
    """A progress bar that keeps what it was told."""

    def __init__(self, total=None):
        self.updates, self.descriptions, self.written, self.closed = [], [], [], False
        self.total = total

    def update(self, n):
        self.updates.append(n)

    def set_description_str(self, text):
        self.descriptions.append(text)

    def write(self, text, file=None):
        self.written.append(text)

    def reset(self):
        self.updates.append("reset")

    def close(self):
        self.closed = True


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    saved = sys.modules.get("casadi")
    sys.modules["casadi"] = None  # as on a machine without the bench extra: engine only
    bars = []
    try:
        planned = [title for title, module in ITEMS if module.plan(BenchConfig(quick=True))]
        report = run_benchmarks(out, BenchConfig(quick=True),
                                make_bar=lambda total: bars.append(RecordingBar(total)) or bars[0])
    finally:
        if saved is None:
            del sys.modules["casadi"]
        else:
            sys.modules["casadi"] = saved
    bars[0].planned = planned
    return out, report, json.loads((out / "bench.json").read_text()), bars[0]


def test_every_item_is_written_with_the_machine_header(bench):
    out, report, data, _ = bench
    assert list(data) == ["machine", "config", "peers", "scaling", "backends", "distributed",
                          "profile", "variants", "mdmpc_hessians", "interior_point",
                          "cold_start", "acados", "coordination"]
    assert data["machine"]["cores"] >= 1 and data["machine"]["versions"]["osqp"]
    assert data["config"]["quick"] is True and data["config"]["clock"] == "wall"
    for name in ("bench.md", "horizon_scaling.png", "backends.png", "distributed.png",
                 "interior_point.png"):
        assert (out / name).exists()
    text = (out / "bench.md").read_text()
    headings = [line for line in text.splitlines() if line.startswith("## ")]
    assert headings[0].startswith("## Peers") and headings[-1].startswith("## Coordination")


def test_bench_json_is_strict_json_and_reads_back_as_the_same_rows(bench, tmp_path):
    out, report, _, _ = bench
    json.loads((out / "bench.json").read_text(), parse_constant=pytest.fail)  # no NaN
    again = load(out / "bench.json")
    assert again == report
    write(again, tmp_path)
    assert (tmp_path / "bench.md").read_text() == (out / "bench.md").read_text()


def test_the_bar_shows_every_item_and_phase_and_reaches_its_total(bench):
    _, _, _, bar = bench
    assert bar.closed
    shown = " ".join(bar.descriptions)
    assert "acados" not in bar.planned  # acados_template needs the CasADi blocked here
    for i, (title, _) in enumerate(ITEMS, 1):
        assert (f"[{i}/{len(ITEMS) + 1}] {title}:" in shown) == (title in bar.planned)
    assert "bench.json, bench.md" in shown and "plots" in shown
    assert bar.descriptions[0].startswith(f"[0/{len(ITEMS) + 1}] loading the engine's kernels")
    # the clock restarts after the kernels load; then every unit of the plan, once
    assert bar.updates.index("reset") == 0
    assert all(n > 0 for n in bar.updates[1:]) and sum(bar.updates[1:]) == bar.total
    assert any("CasADi is not installed" in line for line in bar.written)  # above the bar


def test_sparse_and_condensed_track_alike(bench):
    by = {(s.series.controller, s.series.formulation): s.rows for s in bench[1].scaling.series}
    for dense, banded in zip(by["nmpc", "condensed"], by["nmpc", "sparse"], strict=True):
        assert banded.N == dense.N
        assert banded.position_rmse_m == pytest.approx(dense.position_rmse_m, abs=1e-4)
        assert banded.decision_variables == 10 * dense.N


def test_distributed_item_has_concurrent_dmpc_and_the_flops_model(bench):
    rows = bench[1].distributed
    by = {(r.controller.name, r.controller.concurrent, r.N): r for r in rows}
    horizons = sorted({r.N for r in rows})
    assert horizons[0] == 3
    for N in horizons:
        dmpc, concurrent = by["dmpc", False, N], by["dmpc", True, N]
        # Concurrency changes the time, not the solution.
        assert concurrent.position_rmse_m == pytest.approx(dmpc.position_rmse_m, rel=1e-9)
        assert concurrent.flops_a_priori == pytest.approx(dmpc.flops_a_priori)
        assert concurrent.wall_handoff_ms is not None and dmpc.wall_handoff_ms is None
        assert dmpc.flops_a_priori < by["nmpc", False, N].flops_a_priori  # the model's claim (10)
        assert by["nmpc", False, N].wall_slowest_subproblem_ms is None


def test_profile_phases_are_measured_not_left_over(bench):
    """Every phase is a time measured inside the step: none negative, OSQP's own nonzero."""
    profiles = bench[1].profile
    assert [(p.controller, p.compiled) for p in profiles] == [("nmpc", True), ("nmpc", False),
                                                              ("mdmpc", True)]
    for p in profiles:
        assert all(v >= 0.0 for v in p.wall_phase_median_ms.values()), p
        assert p.wall_phase_median_ms[Phase.QP_SOLVE] > 0.0, p


def test_mdmpc_with_both_hessians_counts_every_subproblem_solve(bench):
    rows = bench[1].mdmpc_hessians
    assert {(h.N, h.hessian) for h in rows} == {(5, "gauss-newton"), (5, "exact"),
                                               (10, "gauss-newton"), (10, "exact")}
    for h in rows:  # three subproblems an update, every update after the first of 30
        assert h.subproblem_solves == 3 * 29
        assert 0 <= h.cap_hits <= h.subproblem_solves


def test_interior_point_iterations_are_measured_for_nmpc_and_every_subproblem(bench):
    ip = bench[1].interior_point
    names = {row.problem for row in ip.rows}
    assert {"centralized", "surge", "sway", "yaw"} <= names
    assert all(row.i_ip_measured.median >= 1 for row in ip.rows)  # Clarabel's own count
    assert {fit.problem for fit in ip.fits} == names


def test_the_cold_start_is_measured_in_a_child_process(bench):
    (load_,) = bench[1].cold_start
    assert load_.cache.value == "warm"
    assert load_.wall_import_s > 0 and load_.wall_build_s > 0 and load_.wall_first_step_s > 0


def test_no_backend_is_shown_with_zero_iterations(bench):
    out, report, _, _ = bench
    for row in report.backends:
        assert row.run.qp_iter is None or row.run.qp_iter.median > 0, row.backend
    unreported = [row for row in report.backends if row.run.qp_iter is None]
    table = (out / "bench.md").read_text().split("## QP backends")[1].split("##")[0]
    assert ("not reported" in table) == bool(unreported)


def test_acados_is_one_line_when_it_is_not_installed(bench):
    out, report, _, _ = bench
    if report.acados.skipped is None:
        pytest.skip("acados is installed here: item 9 ran")
    acados = (out / "bench.md").read_text().split("## acados")[1].split("\n## ")[0]
    assert acados.strip().count("\n") == 0 and "docs/acados.md" in acados


def test_the_coordination_item_measures_each_schemes_gap_rounds_and_iterations(bench):
    rows = bench[1].coordination
    assert [(r.point.scheme, r.point.passes) for r in rows] == [
        ("jacobi", 2), ("sensitivity-GS w=0.5", 2)]
    jacobi, sensitivity = rows
    # 2 parallel passes are 2 rounds; 2 passes of 3 solves in sequence, 6
    assert (jacobi.rounds_per_step, sensitivity.rounds_per_step) == (2.0, 6.0)
    for r in rows:
        assert r.gap_max >= r.gap_median >= -1e-9  # F* is optimal to its tolerance
        assert r.sqp_per_solve >= 1.0 and r.point.horizon == 5
    text = (bench[0] / "bench.md").read_text()
    assert text.count("| sine | 5 | ") == 2


def test_the_bench_network_reaches_the_distributed_controllers_only(monkeypatch):
    from experiments.bench import item10_coordination, loop

    seen = []
    monkeypatch.setattr(loop, "run", lambda config, progress=None: seen.append(config))
    config = BenchConfig(quick=True, coordination="gauss-seidel", passes=2, latency=1,
                         loss=0.2, loss_seed=3)
    for controller in ("nmpc", "dmpc", "mdmpc"):
        loop.case_i(config, controller, 5, 3)
    nmpc, dmpc, mdmpc = seen
    assert (nmpc.coordination, nmpc.passes, nmpc.latency, nmpc.loss) == (None, 1, 0, 0.0)
    for c in (dmpc, mdmpc):
        assert (c.coordination, c.passes, c.latency, c.loss, c.loss_seed) == (
            "gauss-seidel", 2, 1, 0.2, 3)
    points = item10_coordination.points(config)  # the item's own schemes, the bench's network
    assert {(p.latency, p.loss, p.loss_seed) for p in points} == {(1, 0.2, 3)}
    assert {p.scheme for p in points} == set(item10_coordination.QUICK_SCHEMES)


@pytest.mark.slow
def test_the_full_benchmark_writes_every_item(tmp_path):
    """`sqpmpc bench` at full length (the quick version above runs by default)."""
    report = run_benchmarks(tmp_path, make_bar=RecordingBar)
    assert {r.N for r in report.distributed} == {3, 5, 10, 20, 40, 80}
    assert {r.point.horizon for r in report.coordination} == {10, 20, 40}
    assert (tmp_path / "bench.md").exists()


def test_the_cli_passes_its_options_as_one_config(monkeypatch, tmp_path):
    from experiments import cli
    from experiments.bench import suite

    seen = []
    monkeypatch.setattr(suite, "run_benchmarks", lambda out, config: seen.append((out, config)))
    assert cli.main(["bench", "--out", str(tmp_path)]) == 0
    assert cli.main(["bench", "--quick", "--rti", "--contraction", "paper", "--clock", "cost",
                     "--out", str(tmp_path)]) == 0
    assert seen == [(tmp_path, BenchConfig(clock="wall")),  # the bench's default clock
                    (tmp_path, BenchConfig(quick=True, rti=True, contraction="paper",
                                           clock="cost"))]


def test_an_unknown_clock_is_one_line_and_exit_2(capsys, tmp_path):
    from experiments import cli

    with pytest.raises(SystemExit) as exit_:
        cli.main(["bench", "--clock", "sundial", "--out", str(tmp_path)])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip().count("\n") == 0
    with pytest.raises(ValueError, match="unknown clock 'sundial'; expected one of: cost, wall"):
        BenchConfig(clock="sundial")
