"""Fit the cost clock's constants (:class:`sqpmpc.clock.CostModel`) to this machine.

``python -m experiments.clock_calibration`` runs NMPC and mDMPC closed loops on Case I at
several horizons on the wall clock, and fits, by nonnegative least squares on each loop's
medians in relative error, ``solve time = solve_s + n (sqp_iteration_s i_sqp +
qp_iteration_s i_qp)`` with n = N nu the decision variables, and ``step_s`` as the median
of each distributed step's time beyond its solves. It prints the fitted model and how
well it predicts each loop's median step. Pass the result to
``CostClock(CostModel(...))`` to charge this machine's times.
"""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
from scipy.optimize import nnls

from sqpmpc.clock import CostModel

from .runs import RunConfig, run

#: The closed loops of the fit: (controller, horizons), Case I, this many steps.
LOOPS = (("nmpc", (5, 10, 20, 40)), ("mdmpc", (5, 10, 20, 40)))
STEPS = 150


def _solves(controller: str, horizon: int, steps: int):
    """Per solve ``(n, i_sqp, i_qp, seconds)`` and per step the seconds beyond its solves."""
    result = run(RunConfig(controller=controller, trajectory="sine", horizon=horizon,
                           steps=steps))
    nu = 4 if controller == "nmpc" else 1
    solves: list[tuple[int, int, int, float]] = []
    overhead: list[float] = []
    for stats in result.stats[1:]:  # the first update holds the centralized start
        subs = stats.subproblems
        solves += [(horizon * nu, s.sqp_iter, s.qp_iter, s.solve_ms / 1e3) for s in subs]
        overhead.append(stats.solve_ms / 1e3 - sum(s.solve_ms for s in subs) / 1e3)
    return solves, overhead


def calibrate(loops=LOOPS, steps: int = STEPS) -> tuple[CostModel, dict]:
    """The fitted model and, per loop, the measured and the modelled median step (ms).

    Each loop gives one equation: its median of a step's summed solve times against
    k solve_s + sqp_iteration_s (n i_sqp) + qp_iteration_s (n i_qp), with the work terms
    at their medians over the loop's steps and k the solves a step. The equations are
    weighted by 1 / the measured median, so that the fit is in relative error and the
    slow long-horizon loops do not outweigh the short ones.
    """
    rows: list[list[float]] = []
    targets: list[float] = []
    overhead: list[float] = []
    per_loop: dict[str, np.ndarray] = {}
    for controller, horizons in loops:
        k = 1 if controller == "nmpc" else 3
        for N in horizons:
            s, o = _solves(controller, N, steps)
            overhead += o if controller != "nmpc" else []
            solves = np.array(s, dtype=np.float64).reshape(-1, k, 4)  # steps x solves x 4
            n, sqp, qp, seconds = (solves[..., c] for c in range(4))
            rows.append([k, float(np.median((n * sqp).sum(1))), float(np.median((n * qp).sum(1)))])
            targets.append(float(np.median(seconds.sum(1))))
            per_loop[f"{controller} N={N}"] = solves
    design, target = np.array(rows), np.array(targets)
    (solve_s, sqp_s, qp_s), _ = nnls(design / target[:, None], np.ones_like(target))
    model = CostModel(step_s=float(np.median(overhead)), solve_s=float(solve_s),
                      sqp_iteration_s=float(sqp_s), qp_iteration_s=float(qp_s))
    check = {}
    for (name, loop), measured in zip(per_loop.items(), target, strict=True):
        modelled = [sum(model.solve_cost(int(a), int(b), int(c)) for a, b, c, _ in step)
                    for step in loop]
        check[name] = (1e3 * measured, 1e3 * float(np.median(modelled)))
    return model, check


def main() -> None:
    """Print the fitted cost model and its check against the measured medians."""
    model, check = calibrate()
    print(json.dumps(asdict(model), indent=2))
    print("median solves per step (ms), measured against modelled:")
    for name, (measured, modelled) in check.items():
        print(f"  {name}: {measured:.4f} / {modelled:.4f} ({modelled / measured - 1:+.0%})")


if __name__ == "__main__":
    main()
