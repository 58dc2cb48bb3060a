"""The quick benchmark runs every item and reports what the issue asks (issue 6).

Times are reported by the benchmark, never asserted; these tests check its contract.
"""

import json
import sys

import pytest

from experiments.bench import run_benchmarks


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    saved = sys.modules.get("casadi")
    sys.modules["casadi"] = None  # as on a machine without the bench extra: engine only
    try:
        run_benchmarks(out, quick=True)
    finally:
        if saved is None:
            del sys.modules["casadi"]
        else:
            sys.modules["casadi"] = saved
    return out, json.loads((out / "bench.json").read_text())


def test_every_item_is_written_with_the_machine_header(report):
    out, r = report
    assert {"peers", "horizon_scaling", "distributed", "backends", "profile"} <= set(r)
    assert r["machine"]["cores"] >= 1 and r["machine"]["osqp"]
    for name in ("bench.md", "horizon_scaling.png", "backends.png", "distributed.png"):
        assert (out / name).exists()
    assert "# sqpmpc benchmarks" in (out / "bench.md").read_text()


def test_sparse_and_condensed_track_alike_and_crossover_is_reported(report):
    scaling = report[1]["horizon_scaling"]
    for dense, banded in zip(
        scaling["nmpc condensed"]["rows"], scaling["nmpc sparse"]["rows"], strict=True
    ):
        assert banded["N"] == dense["N"]
        assert banded["position_rmse"] == pytest.approx(dense["position_rmse"], abs=1e-4)
        assert banded["decision_variables_per_qp"] == 10 * dense["N"]


def test_distributed_item_has_concurrent_dmpc_and_the_flops_model(report):
    d = report[1]["distributed"]
    assert {"nmpc", "dmpc", "dmpc concurrent", "mdmpc", "rdmpc"} <= set(d)
    for dmpc, concurrent in zip(d["dmpc"], d["dmpc concurrent"], strict=True):
        # Concurrency changes the time, not the solution.
        assert concurrent["position_rmse"] == pytest.approx(dmpc["position_rmse"], rel=1e-9)
        assert concurrent["flops_a_priori"] == pytest.approx(dmpc["flops_a_priori"])
    for nmpc, dmpc in zip(d["nmpc"], d["dmpc"], strict=True):
        assert dmpc["flops_a_priori"] < nmpc["flops_a_priori"]  # the model's claim (10)


def test_profile_phases_are_measured_not_left_over(report):
    """Every phase is a time measured inside the step: none negative, OSQP's own nonzero."""
    for name in ("nmpc", "nmpc, Python loop", "mdmpc"):
        phases = report[1]["profile"][name]["phases_ms_per_step"]
        assert all(v >= 0.0 for v in phases.values()), (name, phases)
        osqp = [v for k, v in phases.items() if k.startswith("QP solve")]
        assert osqp and osqp[0] > 0.0, (name, phases)


def test_interior_point_iterations_are_measured_for_nmpc_and_every_subproblem(report):
    ip = report[1]["interior_point"]
    names = {row["problem"] for row in ip["rows"]}
    assert {"centralized", "surge", "sway", "yaw"} <= names
    assert all(row["i_ip_measured"] >= 1 for row in ip["rows"])  # Clarabel's own count
    assert set(ip["fits"]) == names  # a fitted constant and exponent for each
    assert (report[0] / "interior_point.png").exists()


def test_the_cold_start_is_measured(report):
    load = report[1]["cold_start"]["cache load"]
    assert load["import_s"] > 0 and load["build_s"] > 0 and load["first_step_s"] > 0


def test_no_backend_is_shown_with_zero_iterations(report):
    out, r = report
    for name, row in r["backends"].items():
        assert row["qp_iter_per_step"] is None or row["qp_iter_per_step"] > 0, name
    unreported = [n for n, row in r["backends"].items() if row["qp_iter_per_step"] is None]
    assert ("not reported" in (out / "bench.md").read_text()) == bool(unreported)


@pytest.mark.slow
def test_the_full_benchmark_writes_every_item(tmp_path):
    """`sqpmpc bench` at full length (the quick version above runs by default)."""
    report = run_benchmarks(tmp_path)
    assert {"peers", "horizon_scaling", "distributed", "backends", "profile"} <= set(report)
    assert (tmp_path / "bench.md").exists()
