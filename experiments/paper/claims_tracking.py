"""The paper's claims on tracking and stability (Section 5.2-5.3), from measures of the runs.

Each builder takes plain measures keyed by ``(controller, case[, N])`` and returns a
:class:`~experiments.paper.verdicts.Claim`, so the verdict logic is tested on numbers
made by hand (tests/experiments/test_claims.py).
"""

from __future__ import annotations

from ..results import DIVERGED_TOL
from .config import CASES, DISTRIBUTED, MPC
from .measures import CONVERGED_FLOOR, DECAY_RATIO, SETTLE_TOL, Convergence
from .verdicts import Check, Claim

#: The runs of Figs 3-4 that the paper shows diverging: (controller, case, N).
EXPECTED_DIVERGENT = (("nmpc", "eight", 1), ("dmpc", "eight", 1), ("dmpc", "sine", 2),
                      ("dmpc", "sine", 1))
#: IPOPT agrees with the engine's closed loop if their last-window errors differ by less
#: than this fraction.
SAME_OPTIMUM = 0.05


def subject(key: tuple) -> str:
    """``(controller, case)`` or ``(controller, case, N)`` as the report names a run."""
    text = f"{key[0]} {CASES[key[1]]}"
    return text if len(key) == 2 else f"{text} N={key[2]}"


def converged(name: str, conv: Convergence) -> Check:
    """The error decays: the last window's is at most half the one before, or <= 1 mm."""
    w = f"{conv.window_s:.3g} s"
    floor = Check(name, f"mean position error over the last {w} (m)", conv.last,
                  CONVERGED_FLOOR, above=False, inclusive=True)
    return Check(name, f"last-{w} error over the {w} before it", conv.ratio, DECAY_RATIO,
                 above=False, inclusive=True, alternative=floor)


def diverged(name: str, conv: Convergence) -> Check:
    """The last window's error is above DIVERGED_TOL."""
    return Check(name, f"mean position error over the last {conv.window_s:.3g} s (m)",
                 conv.last, DIVERGED_TOL, above=True)


def _errors(conv: dict) -> dict[str, list[float]]:
    """Per run: [last window, the window before] (m)."""
    return {subject(k): [v.last, v.before] for k, v in conv.items()}


def converge_claim(conv: dict[tuple[str, str], Convergence]) -> Claim:
    """Figs 1-2: every controller's error decays on both cases."""
    return Claim("converge_N5",
                 "All the tracking controllers drive the vehicle converging to the desired "
                 "trajectories, N = 5 (Figs 1-2).",
                 tuple(converged(subject(k), v) for k, v in conv.items()),
                 numbers={"position error, last window and the one before (m)": _errors(conv)})


def faster_claim(settle: dict[tuple[str, str], float]) -> Claim:
    """Every MPC settles before BSC on each case."""
    checks = tuple(Check(subject((c, case)), f"settling time to {SETTLE_TOL} m (s), BSC's "
                         "as the threshold", settle[(c, case)], settle[("bsc", case)],
                         above=False)
                   for case in CASES for c in MPC)
    return Claim("mpc_faster",
                 "With the MPC controllers the AUV converges faster than using the "
                 "auxiliary BSC controller (Section 5.2).", checks,
                 numbers={f"settling time to {SETTLE_TOL} m (s)":
                          {subject(k): v for k, v in settle.items()}})


def outperform_claim(rmse: dict[tuple[str, str], float]) -> Claim:
    """NMPC's position RMSE below each distributed controller's."""
    checks = tuple(Check(subject(("nmpc", case)), f"position RMSE over the run (m), {c}'s "
                         "as the threshold", rmse[("nmpc", case)], rmse[(c, case)], above=False)
                   for case in CASES for c in DISTRIBUTED)
    return Claim("nmpc_outperforms_distributed",
                 "The centralized NMPC outperforms the distributed implementations "
                 "(Figs 1-2, Remark 1).", checks,
                 numbers={"position RMSE (m)": {subject(k): v for k, v in rmse.items()}})


def lost_stability_claims(conv: dict[tuple[str, str, int], Convergence]) -> list[Claim]:
    """Figs 3-4: the expected runs diverge, mDMPC and rDMPC converge at the same N."""
    diverging = {k: conv[k] for k in EXPECTED_DIVERGENT if k in conv}
    modified = {k: v for k, v in conv.items() if k[0] in ("mdmpc", "rdmpc")}
    return [
        Claim("lost_stability_diverge",
              "With a bad prediction horizon, NMPC (N = 1) and DMPC (N = 1 and N = 2) "
              "diverge (Figs 3-4).",
              tuple(diverged(subject(k), v) for k, v in diverging.items()),
              numbers={"position error, last window and the one before (m)":
                       _errors(diverging)}),
        Claim("lost_stability_modified_converge",
              "mDMPC and rDMPC demonstrate the guaranteed closed-loop stability with the "
              "same bad horizons (Figs 3-4).",
              tuple(converged(subject(k), v) for k, v in modified.items()),
              numbers={"position error, last window and the one before (m)": _errors(modified)},
              note="Theorem 2 guarantees asymptotic convergence while h stays within "
                   "tau_max; steps where it does not are relaxed."),
    ]


def short_horizon_claim(conv: dict[tuple[str, str, int], Convergence],
                        ipopt_error: float | None) -> Claim:
    """NMPC fails only at N = 1: its N = 2 runs converge. IPOPT checks the OCP itself.

    ``ipopt_error`` is the last-window error of the same closed loop (Case I, N = 2) with
    every OCP solved by IPOPT, None when it was not run.
    """
    runs = {k: v for k, v in conv.items() if k[0] == "nmpc" and k[2] == 2}
    numbers: dict = {"position error, last window and the one before (m)": _errors(runs)}
    mechanism = ""
    engine = runs.get(("nmpc", "sine", 2))
    if ipopt_error is not None and engine is not None:
        numbers["IPOPT on the identical OCP, Case I N=2: last-window error (m)"] = ipopt_error
        if abs(ipopt_error - engine.last) <= SAME_OPTIMUM * engine.last:
            mechanism = (f"IPOPT on the identical OCP keeps {ipopt_error:.3f} m over the last "
                         f"window against the engine's {engine.last:.3f} m: the slow error is "
                         "the N = 2 problem's own, not a solver's")
    return Claim("nmpc_only_n1_fails",
                 "Of the horizons shown, only N = 1 makes NMPC lose stability: with N = 2 it "
                 "converges (Figs 3-4).",
                 tuple(converged(subject(k), v) for k, v in runs.items()),
                 numbers=numbers, mechanism=mechanism)


def bad_weights_claim(conv: dict[tuple[str, str, float], Convergence]) -> Claim:
    """NMPC and DMPC lose stability with a badly chosen input weight; where each does."""
    largest = max(k[2] for k in conv)
    checks = tuple(diverged(f"{subject(k[:2])} R x{k[2]:g}", v) for k, v in conv.items()
                   if k[0] in ("nmpc", "dmpc") and k[2] == largest)
    where: dict[str, dict[str, float | None]] = {}
    for c in MPC:
        for case in CASES:
            scales = sorted(k[2] for k in conv if k[:2] == (c, case))
            if not scales:
                continue
            lost = [s for s in scales if not converged("", conv[(c, case, s)]).holds]
            gone = [s for s in scales if diverged("", conv[(c, case, s)]).holds]
            where[subject((c, case))] = {"first R multiple not converged": min(lost, default=None),
                                         "first R multiple diverged": min(gone, default=None)}
    return Claim("bad_weights",
                 "Similar instability (NMPC and DMPC diverging) can occur if the weighting "
                 "matrices are badly chosen (Section 5.2).", checks,
                 numbers={"position error, last window and the one before (m)":
                          {f"{subject(k[:2])} R x{k[2]:g}": [v.last, v.before]
                           for k, v in conv.items()},
                          "where each controller loses convergence and diverges": where},
                 note="The input weight R of (8) is multiplied, Q and P kept: a heavier R "
                      "makes the controllers spare thrust against the tracking error.")


def robustness_claim(conv: dict[tuple[str, str], Convergence]) -> Claim:
    """Figs 9-10: every MPC converges; BSC's error above 5 cm and twice the worst MPC's."""
    checks = [converged(subject(k), v) for k, v in conv.items() if k[0] != "bsc"]
    for case in CASES:
        worst = max(conv[(c, case)].last for c in MPC)
        checks.append(Check(subject(("bsc", case)), "last-window error (m) against the "
                            "larger of 0.05 m and twice the worst MPC's",
                            conv[("bsc", case)].last, max(0.05, 2 * worst), above=True))
    return Claim("robustness",
                 "Under 20% model error and the cyclic disturbance all MPC controllers lead "
                 "the AUV converging to the desired trajectories, while the BSC exhibits "
                 "visible tracking error (Figs 9-10).", tuple(checks),
                 numbers={"position error, last window and the one before (m)": _errors(conv)},
                 note="A persistent disturbance leaves a bounded error; the decay criterion "
                      "then holds only below its 1 mm floor.")


#: A mismatch moves the error measurably if it changes the start-up or last-window error
#: by more than this fraction of the nominal one.
MEASURABLE = 0.2


def mismatched_claim(conv: dict[tuple[str, int], Convergence],
                     early: dict[tuple[str, int], float]) -> Claim:
    """Figs 11-12 with neighbours K steps late: DMPC converges at every K; which K mattered.

    ``conv`` and ``early`` (the first 10 s mean error) are keyed by (case, K), K = 0 the
    nominal DMPC run.
    """
    checks = tuple(converged(f"dmpc {CASES[case]} K={K}", v)
                   for (case, K), v in conv.items() if K > 0)
    change = {f"{CASES[case]} K={K}": [early[(case, K)] / early[(case, 0)] - 1.0,
                                       conv[(case, K)].last / conv[(case, 0)].last - 1.0]
              for (case, K) in conv if K > 0}
    measurable = sorted(key for key, moved in change.items()
                        if max(abs(m) for m in moved) > MEASURABLE)
    return Claim("mismatched",
                 "DMPC with mismatched assumed trajectories (neighbours' solutions of the "
                 "previous time) tracks satisfactorily: excellent robustness (Figs 11-12).",
                 checks, inconclusive=not measurable,
                 numbers={"position error, last window and the one before (m)":
                          {f"dmpc {CASES[c]} K={K}": [v.last, v.before]
                           for (c, K), v in conv.items()},
                          "relative change against K = 0: first-10 s error, last-window error":
                              change,
                          f"mismatches that move the error by more than {MEASURABLE:.0%}":
                              measurable},
                 note="K is the neighbours' extra latency in sampling periods: K = 1 is the "
                      "paper's previous-time solution, K = 2-3 are stronger.")
