"""The controllers' QPs on each compiled QP solver, side by side in one run.

Closed-loop NMPC (or mDMPC, whose subproblems are condensed) on Case I, 300 steps by
default, for each horizon and each variant (:data:`VARIANTS`: OSQP on the condensed and
the sparse formulation, DAQP on the condensed one, OSQP with 4 scaling passes). The
variants alternate within each round, so a load change hits them alike; a row gives the
median step (ms, the whole ``command``), its ratio to the first variant's, the mean SQP
and QP iterations a step, the position RMSE, and (NMPC) the largest first-thrust
difference to a tight OSQP solve at the states the loop visited (every 10th step, the
same warm start); under each NMPC row, the median phases of a step over all rounds
(:class:`sqpmpc.sqp.Timings`) and of the Python around the solve (the step less it).

    PYTHONPATH=. python tools/compare_qp_solvers.py [--horizons 5,10,20] [--steps 300]
        [--rounds 3] [--variants "osqp sparse,daqp condensed"]

Timings are the machine's: on a shared machine, read the ratios only.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import MDMPC, NMPC
from sqpmpc.qp import OSQPBackend, OSQPSettings

X0 = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
#: each variant by name: a fresh backend, and the formulation
VARIANTS = {
    "osqp condensed": (lambda: "osqp", "condensed"),
    "osqp sparse": (lambda: "osqp", "sparse"),
    "daqp condensed": (lambda: "daqp", "condensed"),
    "osqp condensed scaling 4": (lambda: OSQPBackend(OSQPSettings(scaling=4)), "condensed"),
    "osqp sparse scaling 4": (lambda: OSQPBackend(OSQPSettings(scaling=4)), "sparse"),
}
DEFAULT_VARIANTS = "osqp condensed,osqp sparse,daqp condensed"


def _loop(nmpc, reference: FalconReference, steps: int) -> dict:
    nmpc.command(0.0, X0)  # untimed: loads what the controller runs
    nmpc.reset()
    phases = nmpc.solver.track_phases() if isinstance(nmpc, NMPC) else {}
    x, times, sqp, qp, errors, states, split = X0.copy(), [], [], [], [], [], []
    for k in range(steps):
        t = k * 0.1
        if isinstance(nmpc, NMPC):
            states.append((t, x.copy(), nmpc.warm_start(t)))
        before = dict(phases)
        start = time.perf_counter()
        cmd = nmpc.command(t, x)
        times.append(time.perf_counter() - start)
        split.append({key: phases[key] - before.get(key, 0.0) for key in phases})
        sqp.append(cmd.stats.sqp_iter)
        qp.append(cmd.stats.qp_iter or 0)
        errors.append(np.hypot(*(x[:2] - reference.states(np.array([t]), x)[0, :2])))
        x = step(x, cmd.tau)
    return {"times": times, "sqp": float(np.mean(sqp)), "qp": float(np.mean(qp)),
            "rmse": float(np.sqrt(np.mean(np.square(errors)))), "states": states,
            "split": [dict(d, python=w - d["total"]) for d, w in zip(split, times, strict=True)
                      if d]}


def _first_thrust_gap(nmpc: NMPC, tight: NMPC, states: list) -> float:
    """The largest |u_0 - u_0 of a tight OSQP solve| (N) at the visited states."""
    gap = 0.0
    for t, x, U0 in states[::10]:
        u, v = nmpc.plan(t, x, U0).U[0], tight.plan(t, x, U0).U[0]
        gap = max(gap, float(np.abs(u - v).max()))
    return gap


def _controller(kind: str, reference: FalconReference, N: int, backend, formulation: str):
    if kind == "nmpc":
        return NMPC(FalconVehicle(), reference, horizon=N, backend=backend,
                    formulation=formulation)
    return MDMPC(FalconVehicle(), reference, law=Backstepping(reference), horizon=N,
                 backend=backend, formulation=formulation)


def compare(horizons: list[int], steps: int, rounds: int, variants: list[str],
            kind: str = "nmpc") -> None:
    """Print one row per horizon and variant; ``kind`` nmpc or mdmpc (its subproblems)."""
    reference = FalconReference(trajectory_by_name("sine"), FALCON, steps * 0.1 + 10)
    tight = OSQPBackend(OSQPSettings(eps_abs=1e-10, eps_rel=1e-10, max_iter=200000))
    for N in horizons:
        made = {name: _controller(kind, reference, N, VARIANTS[name][0](), VARIANTS[name][1])
                for name in variants}
        runs: dict[str, list[dict]] = {name: [] for name in made}
        for _ in range(rounds):
            for name, controller in made.items():
                runs[name].append(_loop(controller, reference, steps))
        oracle = NMPC(FalconVehicle(), reference, horizon=N, backend=tight,
                      formulation="condensed")
        base = variants[0]
        medians = {name: statistics.median(t for r in rs for t in r["times"])
                   for name, rs in runs.items()}
        for name, rs in runs.items():
            r = rs[0]
            made[name].reset()
            gap = (f"{_first_thrust_gap(made[name], oracle, r['states']):.1e} N"
                   if kind == "nmpc" else "n/a")
            print(f"{kind} N={N:3d} {name:15s} step {medians[name] * 1e3:7.3f} ms "
                  f"(x{medians[name] / medians[base]:.2f} of {base}) "
                  f"SQP {r['sqp']:.2f} QP {r['qp']:7.1f} RMSE {r['rmse']:.6f} m "
                  f"|u0 - tight| {gap}", flush=True)
            split = [d for r in rs for d in r["split"]]
            if split:
                _print_phases(split)


def _print_phases(split: list[dict]) -> None:
    """Medians over the steps of each phase (us): the solve's, and the Python around it."""
    median = {key: statistics.median(d[key] for d in split) * 1e6 for key in split[0]}
    hand_over = statistics.median(d["qp"] - d["qp_update"] - d["qp_solve"] for d in split) * 1e6
    print(f"    medians a step (us): QP update {median['qp_update']:.0f}, QP solve "
          f"{median['qp_solve']:.0f}, QP hand-over {hand_over:.0f}, engine "
          f"{median['engine']:.0f}, Python around the solve {median['python']:.0f}")


def main() -> None:
    """The command line."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizons", default="5,10,20")
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--variants", default=DEFAULT_VARIANTS,
                        help=f"comma-separated, the first the ratios' base; of {list(VARIANTS)}")
    parser.add_argument("--controller", choices=("nmpc", "mdmpc"), default="nmpc")
    args = parser.parse_args()
    compare([int(n) for n in args.horizons.split(",")], args.steps, args.rounds,
            args.variants.split(","), args.controller)


if __name__ == "__main__":
    main()
