"""`sqpmpc paper --quick`: every claim is reported, each verdict from the runs (issue 5)."""

import json

import pytest

from experiments.cli import main

CLAIMS = {
    "converge_N5",
    "mpc_faster",
    "lost_stability_diverge",
    "lost_stability_modified_converge",
    "distributed_faster_wallclock",
    "dmpc_concurrent_faster_wallclock",
    "dmpc_ideal_parallel_faster",
    "distributed_faster_flops",
    "rdmpc_budget",
    "thrust_limits",
    "robustness",
    "mismatched",
}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


def test_report_covers_every_claim_with_numbers(quick):
    claims = json.loads((quick / "claims.json").read_text())
    assert {c["id"] for c in claims} == CLAIMS
    report = (quick / "report.md").read_text()
    for c in claims:
        assert c["verdict"] in ("CONFIRMED", "NOT CONFIRMED")
        assert c["numbers"], f"{c['id']} has a verdict without numbers"
        assert f"## {c['id']}: {c['verdict']}" in report


def test_verdicts_follow_from_the_written_runs(quick):
    claims = {c["id"]: c for c in json.loads((quick / "claims.json").read_text())}
    # Recompute two verdicts from the files on disk, not from the study's memory.
    errors = {}
    for summary in quick.glob("fig01-02_tracking/*/*/summary.json"):
        s = json.loads(summary.read_text())
        errors[(s["controller"], s["trajectory"])] = s["mean_position_error_last_10s"]
    assert len(errors) == 10
    expected = all(v < 0.05 for v in errors.values())
    assert (claims["converge_N5"]["verdict"] == "CONFIRMED") == expected
    # judged on the commands as computed, before the clip (BSC saturates by design)
    largest = max(
        json.loads(p.read_text())["max_preclip_excess"]
        for p in quick.glob("*/*/*/summary.json") if p.parent.name != "bsc"
    )
    numbers = claims["thrust_limits"]["numbers"]
    key = "largest excess of a computed MPC command over its limit, before clipping (N)"
    assert numbers[key] == pytest.approx(largest, abs=1e-12)
    assert (claims["thrust_limits"]["verdict"] == "CONFIRMED") == (largest <= 1e-6)


def test_figures_are_written_in_both_formats(quick):
    names = {p.stem for p in (quick / "figures").glob("*.png")}
    pdfs = {p.stem for p in (quick / "figures").glob("*.pdf")}
    assert names == pdfs and len(names) == 12  # Figs 1-12 (3-4 as two, 5 and 6 one each)
    for run_dir in quick.glob("*/*/*/"):
        assert (run_dir / "trajectory.csv").exists() and (run_dir / "summary.json").exists()


def test_fig5_claims_name_the_horizons_where_each_form_holds(quick):
    claims = {c["id"]: c for c in json.loads((quick / "claims.json").read_text())}
    for claim_id in ("distributed_faster_wallclock", "dmpc_concurrent_faster_wallclock",
                     "dmpc_ideal_parallel_faster", "distributed_faster_flops"):
        where = claims[claim_id]["numbers"]["horizons where it holds"]
        assert set(where) == {"Case I", "Case II"}
        everywhere = all(len(v) == 2 for v in where.values())  # the quick plan's N = 3, 5
        assert (claims[claim_id]["verdict"] == "CONFIRMED") == everywhere


@pytest.mark.slow
def test_the_full_reproduction_reports_every_claim_from_its_runs(tmp_path):
    """`sqpmpc paper` at the paper's lengths (the quick version above runs by default)."""
    assert main(["paper", "--out", str(tmp_path), "--quiet"]) == 0
    claims = json.loads((tmp_path / "claims.json").read_text())
    assert {c["id"] for c in claims} == CLAIMS
    assert all(c["numbers"] for c in claims)
