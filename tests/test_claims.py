"""The paper's verdicts from small synthetic numbers: each claim flips where it should."""

import pytest

from experiments.paper import (
    ALL,
    CASES,
    CONCURRENT,
    MPC,
    budget_claim,
    converge_claim,
    faster_claim,
    fig5_claims,
    lost_stability_claims,
    mismatched_claim,
    robustness_claim,
    thrust_claim,
)
from experiments.results import CONVERGED_TOL, DIVERGED_TOL


def _confirmed(claim) -> bool:
    assert claim["verdict"] in ("CONFIRMED", "NOT CONFIRMED")
    return claim["verdict"] == "CONFIRMED"


def _errors(value):
    return {(c, case): value for case in CASES for c in ALL}


def test_convergence_fails_with_one_controller_above_the_threshold():
    errors = _errors(0.01)
    assert _confirmed(converge_claim(errors))
    errors[("rdmpc", "eight")] = CONVERGED_TOL * 1.01
    claim = converge_claim(errors)
    assert not _confirmed(claim)
    assert claim["numbers"]["mean position error over the last 10 s (m)"]["rdmpc Case II"] > 0.05


def test_mpc_faster_needs_every_mpc_before_bsc_on_both_cases():
    settle = {(c, case): 3.0 for case in CASES for c in MPC}
    settle.update({("bsc", case): 8.0 for case in CASES})
    assert _confirmed(faster_claim(settle))
    settle[("dmpc", "sine")] = 8.0  # a tie is not faster
    assert not _confirmed(faster_claim(settle))


def test_lost_stability_judges_the_expected_divergent_runs_and_the_modified_ones_apart():
    lost = {(c, case, N): 0.01 for case, N in (("sine", 2), ("eight", 1)) for c in MPC}
    for key in (("nmpc", "eight", 1), ("dmpc", "eight", 1), ("dmpc", "sine", 2)):
        lost[key] = 5.0
    diverge, modified = lost_stability_claims(lost)
    assert _confirmed(diverge) and _confirmed(modified)
    assert set(diverge["numbers"]["mean position error over the last 10 s (m)"]) == {
        "nmpc Case II N=1", "dmpc Case II N=1", "dmpc Case I N=2"}
    lost[("dmpc", "sine", 2)] = DIVERGED_TOL  # at the threshold: not divergent
    lost[("rdmpc", "eight", 1)] = 0.2  # a modified controller that did not converge
    diverge, modified = lost_stability_claims(lost)
    assert not _confirmed(diverge) and not _confirmed(modified)


def _fig5(nmpc_ms, dmpc_ms, slowest_ms, concurrent_ms, nmpc_flops=100.0, dmpc_flops=10.0):
    row = {"time": dmpc_ms, "parallel": slowest_ms, "handoff": 0.01, "sqp_iter": 6.0,
           "flops": dmpc_flops}
    table = {c: dict(row) for c in MPC}
    table["nmpc"] = {"time": nmpc_ms, "parallel": nmpc_ms, "handoff": 0.0, "sqp_iter": 2.0,
                     "flops": nmpc_flops}
    table[CONCURRENT] = {**row, "time": concurrent_ms}
    return table


def test_fig5_forms_hold_at_the_horizons_where_each_is_below_nmpc():
    fig5 = {case: {5: _fig5(0.1, 0.2, 0.05, 0.3), 20: _fig5(0.5, 3.0, 1.8, 2.6)}
            for case in CASES}
    sequential, concurrent, ideal, flops = fig5_claims(fig5, (5, 20))
    assert not _confirmed(sequential) and not _confirmed(concurrent)
    assert ideal["numbers"]["horizons where it holds"] == {"Case I": [5], "Case II": [5]}
    assert not _confirmed(ideal)  # not at N = 20
    assert _confirmed(flops)
    assert _confirmed(fig5_claims({case: {5: fig5[case][5]} for case in CASES}, (5,))[2])


def test_the_budget_is_judged_at_the_papers_t_max_only():
    rows = {(case, budget): {"fraction of steps within t_max": fraction}
            for case in CASES for budget, fraction in ((0.1, 1.0), (3e-4, 0.4))}
    claim = budget_claim(rows)
    assert _confirmed(claim) and "Case I t_max=0.3 ms" in claim["numbers"]
    rows[("eight", 0.1)] = {"fraction of steps within t_max": 0.99}
    assert not _confirmed(budget_claim(rows))


def test_thrust_limits_judge_the_mpc_commands_before_the_clip_and_show_bsc_apart():
    excess = {("fig01-02_tracking", "sine", c): 0.0 for c in ALL}
    excess[("fig01-02_tracking", "sine", "bsc")] = 250.0  # BSC saturates by design
    claim = thrust_claim(excess)
    assert _confirmed(claim)
    assert claim["numbers"]["BSC's largest excess before its own saturation (N)"] == 250.0
    excess[("fig09-10_robustness", "eight", "mdmpc")] = 1e-3
    assert not _confirmed(thrust_claim(excess))


def test_robustness_needs_bsc_visibly_worse_than_every_mpc():
    errors = _errors(0.01)
    errors.update({("bsc", case): 0.2 for case in CASES})
    assert _confirmed(robustness_claim(errors))
    errors[("nmpc", "sine")] = 0.11  # converged? no: above 0.05
    assert not _confirmed(robustness_claim(errors))
    errors[("nmpc", "sine")] = 0.04  # converged, and BSC's 0.2 is more than twice 0.04
    assert _confirmed(robustness_claim(errors))
    errors[("bsc", "eight")] = 0.07  # above the threshold, but below twice the worst MPC (0.08)
    errors[("mdmpc", "eight")] = 0.04
    assert not _confirmed(robustness_claim(errors))


@pytest.mark.parametrize("sine, eight, expected", [(0.01, 0.02, True), (0.01, 0.3, False)])
def test_mismatched_tracks_on_both_cases(sine, eight, expected):
    assert _confirmed(mismatched_claim({"sine": sine, "eight": eight})) is expected
