"""The paper's verdicts from small numbers made by hand: each claim flips where it should."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from experiments.paper import step_times
from experiments.paper.claims_effort import (
    Attraction,
    Excess,
    early_effort_claim,
    theorem3_claim,
    thrust_claim,
)
from experiments.paper.claims_time import (
    PAPER_RATIO,
    BudgetRun,
    PeerRatio,
    budget_claim,
    fig5_claims,
    peer_claims,
)
from experiments.paper.claims_tracking import (
    bad_weights_claim,
    converge_claim,
    faster_claim,
    lost_stability_claims,
    mismatched_claim,
    robustness_claim,
    short_horizon_claim,
)
from experiments.paper.config import ALL, CASES, CONCURRENT, MPC
from experiments.paper.fig5 import UpdateWork
from experiments.paper.measures import Convergence, Spread
from experiments.paper.verdicts import Check, Claim, Verdict, judge
from sqpmpc.clock import CostModel

C, N, M, R = Verdict.CONFIRMED, Verdict.NOT_CONFIRMED, Verdict.MARGINAL, Verdict.REFUTED


def steady(error, ratio=1.0):
    """A run whose last 10 s error is ``error`` (m), ``ratio`` times the 10 s before."""
    return Convergence(error, error / ratio, 10.0)


def test_a_margin_is_the_distance_from_the_threshold_over_the_threshold():
    below = Check("run", "error (m)", 0.04, 0.05, above=False)
    assert below.margin == pytest.approx(0.2) and below.holds
    above = Check("run", "error (m)", 0.59, 0.5, above=True)
    assert above.margin == pytest.approx(0.18) and above.holds
    assert Check("run", "t (s)", 2.0, 2.0, above=False).holds is False
    assert Check("run", "t (s)", 2.0, 2.0, above=False, inclusive=True).holds
    # an alternative that holds makes the check hold, with its margin
    either = Check("run", "ratio", 0.9, 0.5, above=False,
                   alternative=Check("run", "error (m)", 2e-4, 1e-3, above=False))
    assert either.holds and either.margin == pytest.approx(0.8)


@pytest.mark.parametrize("values, verdict", [
    ((0.01, 0.02), C),  # both well below 0.05
    ((0.01, 0.045), M),  # holds by 10%: marginal
    ((0.01, 0.055), M),  # fails by 10%: marginal
    ((0.01, 0.2), N),  # fails by 300%
])
def test_a_verdict_under_a_20_percent_margin_is_marginal(values, verdict):
    checks = [Check(f"run {i}", "error (m)", v, 0.05, above=False) for i, v in enumerate(values)]
    assert judge(checks) is verdict


def test_a_claim_without_checks_is_refused_and_a_mechanism_makes_a_failure_refuted():
    with pytest.raises(ValueError, match="no checks"):
        Claim("x", "words", ())
    failing = (Check("run", "error (m)", 0.3, 0.05, above=False),)
    assert Claim("x", "words", failing).verdict is N
    assert Claim("x", "words", failing, mechanism="IPOPT agrees").verdict is R
    holding = (Check("run", "error (m)", 0.001, 0.05, above=False),)
    assert Claim("x", "words", holding, mechanism="unused").verdict is C
    assert Claim("x", "words", holding, inconclusive=True).verdict is M


def test_converged_means_the_error_decays_or_is_below_a_millimetre():
    conv = {(c, case): steady(3e-4) for case in CASES for c in ALL}  # tiny, not decaying
    assert converge_claim(conv).verdict is C
    conv[("mdmpc", "sine")] = steady(0.016, ratio=1.0)  # 1.6 cm, not decaying
    assert converge_claim(conv).verdict is N
    conv[("mdmpc", "sine")] = steady(0.016, ratio=0.3)  # 1.6 cm, but falling fast
    assert converge_claim(conv).verdict is C


def test_mpc_faster_needs_every_mpc_before_bsc_on_both_cases():
    settle = {(c, case): 3.0 for case in CASES for c in MPC}
    settle.update({("bsc", case): 8.0 for case in CASES})
    assert faster_claim(settle).verdict is C
    settle[("dmpc", "sine")] = 8.0  # a tie is not faster, and by a margin of 0
    assert faster_claim(settle).verdict is M
    settle[("dmpc", "sine")] = 12.0
    assert faster_claim(settle).verdict is N


def test_dmpc_at_n2_diverging_by_0_59_m_against_0_5_is_marginal():
    lost = {(c, case, n): steady(0.0005) for case, n in (("sine", 2), ("eight", 1)) for c in MPC}
    for key in (("nmpc", "eight", 1), ("dmpc", "eight", 1)):
        lost[key] = steady(5.0)
    lost[("dmpc", "sine", 2)] = steady(0.59)
    diverge, modified = lost_stability_claims(lost)
    assert diverge.verdict is M and modified.verdict is C
    assert {k.subject for k in diverge.checks} == {"nmpc Case II N=1", "dmpc Case II N=1",
                                                   "dmpc Case I N=2"}
    lost[("dmpc", "sine", 2)] = steady(2.0)
    lost[("rdmpc", "eight", 1)] = steady(0.02)  # 2 cm, not decaying
    diverge, modified = lost_stability_claims(lost)
    assert diverge.verdict is C and modified.verdict is N


def test_nmpc_at_n2_with_an_offset_is_refuted_when_ipopt_keeps_the_same_offset():
    lost = {("nmpc", "sine", 2): steady(0.32)}
    assert short_horizon_claim(lost, None).verdict is N
    assert short_horizon_claim(lost, 0.322).verdict is R  # IPOPT's 0.322 m: the OCP's own
    assert short_horizon_claim(lost, 0.1).verdict is N  # a different optimum: no mechanism


def test_bad_weights_need_nmpc_and_dmpc_diverged_at_the_largest_input_weight():
    conv = {(c, "sine", s): steady(0.001) for c in MPC for s in (1.0, 100.0, 1e4)}
    conv[("nmpc", "sine", 1e4)] = steady(4.0)
    conv[("dmpc", "sine", 1e4)] = steady(5.0)
    conv[("nmpc", "sine", 100.0)] = steady(0.05)  # an offset: not converged, not diverged
    claim = bad_weights_claim(conv)
    assert claim.verdict is C
    where = claim.numbers["where each controller loses convergence and diverges"]
    assert where["nmpc Case I"] == {"first R multiple not converged": 100.0,
                                    "first R multiple diverged": 1e4}
    assert where["mdmpc Case I"]["first R multiple diverged"] is None
    conv[("dmpc", "sine", 1e4)] = steady(0.3)
    assert bad_weights_claim(conv).verdict is N


def _work(step, solves, slowest, flops, iters=6.0):
    def s(v):
        return Spread(v, 0.9 * v, 1.1 * v)
    return UpdateWork(s(step), s(solves), s(slowest), s(0.01), s(step), s(solves), s(slowest),
                      s(iters), s(flops))


def test_each_fig5_form_compares_one_scope_and_names_the_horizons_where_it_holds():
    row5 = {c: _work(0.2, 0.15, 0.05, 10.0) for c in MPC + (CONCURRENT,)}
    row5["nmpc"] = _work(0.1, 0.08, 0.08, 100.0, iters=2.0)
    row20 = {c: _work(3.0, 2.5, 1.8, 10.0) for c in MPC + (CONCURRENT,)}
    row20["nmpc"] = _work(0.5, 0.4, 0.4, 100.0, iters=2.0)
    table = {case: {5: row5, 20: row20} for case in CASES}
    claims = {c.id: c for c in fig5_claims(table)}
    assert claims["distributed_faster_wallclock"].verdict is N
    ideal = claims["dmpc_ideal_parallel_faster"]
    assert ideal.numbers["horizons where it holds"] == {"Case I": [5], "Case II": [5]}
    assert ideal.verdict is N  # its slowest solve 1.8 ms against NMPC's solve 0.4 ms at N = 20
    # solve against solve: 0.05 / 0.08, not against NMPC's whole step
    assert ideal.checks[0].value == pytest.approx(0.05 / 0.08)
    assert claims["distributed_faster_flops"].verdict is C
    only5 = {c.id: c for c in fig5_claims({case: {5: row5} for case in CASES})}
    assert only5["dmpc_ideal_parallel_faster"].verdict is C


def _peer(ratio):
    return PeerRatio(5, ratio, ratio / 3, ratio, 364.0, 364.0 * ratio, 30.0, 45.0)


@pytest.mark.parametrize("ratio, verdict", [(PAPER_RATIO, C), (PAPER_RATIO * 1.15, C),
                                            (PAPER_RATIO * 1.18, M), (0.7, N)])
def test_the_peer_reproduces_the_paper_speedup_within_20_percent_of_its_ratio(ratio, verdict):
    wall, evaluations = peer_claims([_peer(ratio)], {5: 1.5})
    assert wall.verdict is verdict and evaluations.verdict is verdict
    other = PeerRatio(5, ratio, ratio / 3, 0.9, 364.0, 364.0 * ratio, 30.0, 45.0)
    assert peer_claims([other], {5: 1.5})[1].verdict is N  # judged on its own figure


def _budget(late, settings="binding"):
    return BudgetRun(1.6e-4, settings, late, 0.3, (1.0, 10.0), (5.0, 5.0), 0.002)


def test_the_budget_is_judged_on_the_binding_settings_at_a_1_percent_late_share():
    runs = {"Case I paper t_max": _budget(0.0, "paper"), "Case I paper": _budget(0.3, "paper"),
            "Case I binding": _budget(0.0), "Case II binding": _budget(0.0)}
    claim = budget_claim(runs)
    assert claim.verdict is C and len(claim.checks) == 2
    runs["Case II binding"] = _budget(0.005)  # half the allowed share: margin 50%
    assert budget_claim(runs).verdict is C
    runs["Case II binding"] = _budget(0.0095)
    assert budget_claim(runs).verdict is M
    runs["Case II binding"] = _budget(0.05)
    assert budget_claim(runs).verdict is N


def test_early_effort_compares_mean_thrusts_and_bsc_peak_with_the_limit():
    effort = {(c, case): (200.0, 500.0) for case in CASES for c in MPC}
    effort.update({("bsc", case): (80.0, 200.0) for case in CASES})
    aggressive, unused = early_effort_claim(effort, 500.0)
    assert aggressive.verdict is C and unused.verdict is C
    effort[("bsc", "eight")] = (80.0, 500.0)  # BSC at the limit: no margin left
    assert early_effort_claim(effort, 500.0)[1].verdict is M
    effort[("nmpc", "sine")] = (40.0, 500.0)  # one MPC half as hard as BSC
    assert early_effort_claim(effort, 500.0)[0].verdict is N


def test_thrust_limits_judge_computed_commands_not_the_fallbacks_clipped_law():
    excess = {("fig01-02_tracking", "sine", c): Excess(0.0, 0.0, 0) for c in ALL}
    excess[("fig06_rdmpc_time", "eight", "rdmpc_binding")] = Excess(0.0, 17.0, 3)
    claim = thrust_claim(excess)
    assert claim.verdict is C
    assert claim.numbers["largest excess of a fallback's auxiliary law before the clip (N)"] == 17
    excess[("fig09-10_robustness", "eight", "mdmpc")] = Excess(1e-3, 0.0, 0)
    assert thrust_claim(excess).verdict is N


def test_robustness_needs_mpc_converged_and_bsc_visibly_worse():
    conv = {(c, case): steady(5e-4) for case in CASES for c in MPC}
    conv.update({("bsc", case): steady(0.2) for case in CASES})
    assert robustness_claim(conv).verdict is C
    conv[("bsc", "eight")] = steady(0.06)  # above 5 cm by 20%: marginal
    assert robustness_claim(conv).verdict is M


def test_a_mismatch_that_moves_nothing_is_inconclusive():
    conv = {(case, K): steady(5e-4) for case in CASES for K in (0, 1)}
    early = {(case, K): 0.05 for case in CASES for K in (0, 1)}
    assert mismatched_claim(conv, early).verdict is M  # nothing moved by 20%
    conv[("sine", 3)], early[("sine", 3)] = steady(6e-4), 0.2  # start-up error x4
    claim = mismatched_claim(conv, early)
    assert claim.verdict is C
    assert claim.numbers["mismatches that move the error by more than 20%"] == ["Case I K=3"]


def test_theorem3_fails_where_its_left_side_exceeds_tau_max():
    rows = [Attraction("sine", 1.9, 5.7e4, True, True, 15)]
    claim = theorem3_claim({"sine": 3.3e4, "eight": 2.4e5}, {"sine": 2581.0, "eight": 1.1e4},
                           318.0, rows)
    assert claim.verdict is N and math.isclose(claim.checks[0].value, 3.3e4)
    assert claim.numbers["mDMPC from seeded offsets about x_d(0)"]["Case I"]["converged"] == 1
    assert theorem3_claim({"sine": 300.0}, {"sine": 10.0}, 318.0, rows).verdict is M


def test_the_cost_clock_charges_nmpcs_solve_for_every_thruster_and_a_subsystems_for_one():
    m = CostModel()

    def sub(name, i_sqp, i_qp):
        return SimpleNamespace(name=name, sqp_iter=i_sqp, qp_iter=i_qp)

    nmpc = SimpleNamespace(thrusts=np.zeros((1, 4)), solve_ms=np.array([9.0]),
                           stats=[SimpleNamespace(subproblems=(sub("centralized", 2, 30),))])
    dmpc = SimpleNamespace(thrusts=np.zeros((1, 4)), solve_ms=np.array([9.0]),
                           stats=[SimpleNamespace(subproblems=(sub("surge", 2, 10),
                                                               sub("yaw", 3, 12)))])
    n = 5 * 4  # N = 5 stages of four thrusts
    assert step_times(nmpc, "cost", 5)[0] == pytest.approx(
        m.step_s + m.solve_s + n * (2 * m.sqp_iteration_s + 30 * m.qp_iteration_s))
    assert step_times(dmpc, "cost", 5)[0] == pytest.approx(
        m.step_s + 2 * m.solve_s + 5 * ((2 + 3) * m.sqp_iteration_s + 22 * m.qp_iteration_s))
    assert step_times(dmpc, "wall", 5)[0] == pytest.approx(9e-3)
