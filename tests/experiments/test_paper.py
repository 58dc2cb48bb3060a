"""`sqpmpc paper --quick`: every claim is reported, each verdict from the runs."""

import csv
import json

import numpy as np
import pytest

from experiments.cli import main
from experiments.paper import Verdict

CLAIMS = {
    "converge_N5", "mpc_faster", "nmpc_outperforms_distributed", "lost_stability_diverge",
    "lost_stability_modified_converge", "nmpc_only_n1_fails", "bad_weights",
    "distributed_faster_wallclock", "distributed_faster_cost_clock",
    "dmpc_concurrent_faster_wallclock", "dmpc_ideal_parallel_faster",
    "dmpc_ideal_parallel_cost_clock", "distributed_faster_flops", "fmincon_like_speedup",
    "fmincon_like_speedup_evaluations",
    "rdmpc_budget", "mpc_aggressive_early", "bsc_thrust_unused", "thrust_limits", "robustness",
    "mismatched", "theorem3_condition",
}
FIGURES = {"fig01_tracking_sine", "fig02_tracking_eight", "fig03_lost_stability_sine_N2",
           "fig04_lost_stability_eight_N1", "fig05_computation", "fig06_rdmpc_time",
           "fig06b_algorithm3_binding", "fig07_thrusts_sine", "fig08_thrusts_eight",
           "fig09_robustness_sine", "fig10_robustness_eight", "fig11_mismatched_sine",
           "fig12_mismatched_eight"}


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    assert main(["paper", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture(scope="module")
def claims(quick):
    return {c["id"]: c for c in json.loads((quick / "claims.json").read_text())}


def test_report_covers_every_claim_with_its_checks_margin_and_clock(quick, claims):
    assert set(claims) == CLAIMS
    report = (quick / "report.md").read_text()
    for c in claims.values():
        verdict = Verdict(c["verdict"])  # one of the four, by its value
        assert c["checks"], f"{c['id']} has a verdict without a measurement"
        assert f"## {c['id']}: {verdict.value.upper()}" in report
        margins = [k["margin"] for k in c["checks"]]
        failing = [k["margin"] for k in c["checks"] if not k["holds"]]
        assert c["deciding_margin"] == pytest.approx(min(failing or margins))
    for claim_id in ("distributed_faster_wallclock", "dmpc_ideal_parallel_faster"):
        assert claims[claim_id]["clock"] == "wall"
    for claim_id in ("distributed_faster_cost_clock", "dmpc_ideal_parallel_cost_clock",
                     "rdmpc_budget"):
        assert claims[claim_id]["clock"] == "cost"


def _errors(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    t = np.array([float(r["t"]) for r in rows])
    e = np.array([np.hypot(float(r["x"]) - float(r["x_d"]), float(r["y"]) - float(r["y_d"]))
                  for r in rows])
    return t, e


def test_convergence_follows_from_the_written_trajectories(quick, claims):
    """Recomputed from trajectory.csv: the last third's error against the third before."""
    decided = {}
    for path in quick.glob("fig01-02_tracking/*/*/trajectory.csv"):
        t, e = _errors(path)
        w = t[-1] / 3.0
        last, before = e[t >= t[-1] - w].mean(), e[(t >= t[-1] - 2 * w) & (t < t[-1] - w)].mean()
        decided[(path.parent.name, path.parent.parent.name)] = last <= 0.5 * before or last <= 1e-3
    assert len(decided) == 10
    holds = {k["subject"]: k["holds"] for k in claims["converge_N5"]["checks"]}
    names = {"sine": "Case I", "eight": "Case II"}
    assert holds == {f"{c} {names[case]}": v for (c, case), v in decided.items()}
    assert (claims["converge_N5"]["verdict"] == "confirmed") <= all(decided.values())


def test_thrust_limits_follow_from_the_written_commands_before_the_clip(quick, claims):
    """A fallback's auxiliary law is clipped by design; a computed command must not be."""
    computed = []
    for path in quick.glob("*/*/*/trajectory.csv"):
        if path.parent.name == "bsc" or path.parts[-4] == "fmincon_like":
            continue
        with open(path) as f:
            computed += [float(r["preclip_excess"]) for r in csv.DictReader(f)
                         if r["status"] and r["status"].split(":")[-1] not in (
                             "time_budget", "backend_error", "qp_failed", "numerical_error")]
    [check] = claims["thrust_limits"]["checks"]
    assert check["value"] == pytest.approx(max(computed), abs=1e-12)
    assert (claims["thrust_limits"]["verdict"] == "confirmed") == (max(computed) <= 1e-6)


def test_fig5_forms_name_the_horizons_where_each_holds(claims):
    for claim_id in ("distributed_faster_wallclock", "distributed_faster_cost_clock",
                     "dmpc_concurrent_faster_wallclock", "dmpc_ideal_parallel_faster",
                     "dmpc_ideal_parallel_cost_clock", "distributed_faster_flops"):
        c = claims[claim_id]
        where = c["numbers"]["horizons where it holds"]
        assert set(where) == {"Case I", "Case II"}
        everywhere = all(v == [3, 5] for v in where.values())  # the quick plan's N = 3, 5
        assert everywhere == all(k["holds"] for k in c["checks"])
        if not everywhere:
            assert c["verdict"] in ("not confirmed", "marginal")


def test_the_binding_budget_and_the_peer_are_judged_where_they_bind(claims):
    budget = claims["rdmpc_budget"]
    assert {k["subject"] for k in budget["checks"]} == {
        f"{case} binding settings, t_max = mDMPC's median" for case in ("Case I", "Case II")}
    assert all(k["threshold"] == 0.01 for k in budget["checks"])
    [peer] = claims["fmincon_like_speedup"]["checks"]
    assert peer["subject"] == "fmincon-like peer N=5"


def test_at_twice_the_horizon_the_binding_budget_moves_both_the_cap_and_n(claims):
    """Algorithm 3 with N adapted: at N = 10 and mDMPC's N = 5 budget, one iteration overruns."""
    rows = [r for r in claims["rdmpc_budget"]["numbers"].values()
            if r["settings"] == "binding, N adapts"]
    assert len(rows) == 2  # both cases
    for row in rows:
        low, high = row["N range"]
        assert low < high == 10  # N fell from its nominal 10, and never rose past it
        assert row["i_SQP,max range"][0] < row["i_SQP,max range"][1] == 10


def test_figures_are_written_in_both_formats_and_every_run_has_its_files(quick):
    names = {p.stem for p in (quick / "figures").glob("*.png")}
    assert names == FIGURES == {p.stem for p in (quick / "figures").glob("*.pdf")}
    for run_dir in quick.glob("*/*/*/"):
        assert (run_dir / "trajectory.csv").exists() and (run_dir / "summary.json").exists()


def test_the_report_says_how_long_each_phase_took(quick):
    report = (quick / "report.md").read_text()
    for phase in ("closed-loop runs", "fmincon-like peer", "figures"):
        assert f"{phase} " in report.split("\n")[2]


@pytest.mark.slow
def test_the_full_reproduction_reports_every_claim_from_its_runs(tmp_path):
    """`sqpmpc paper` at the paper's lengths (the quick version above runs by default)."""
    assert main(["paper", "--out", str(tmp_path), "--quiet"]) == 0
    claims = json.loads((tmp_path / "claims.json").read_text())
    assert {c["id"] for c in claims} == CLAIMS
    assert all(c["checks"] for c in claims)
