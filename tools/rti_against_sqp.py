"""Bench item 1's engine loops, full SQP and RTI, interleaved round by round in one process.

``python tools/rti_against_sqp.py [ROUNDS]`` (default 4) runs, in each round, the engine's
full-SQP closed loop and its RTI loop (Case I and Case II, N = 5, 300 steps, condensed,
native OSQP; item 1's loop and solvers) and prints each loop's median step (ms) per round.
Interleaving makes a slow stretch of a shared machine hit both alike, so the comparison
is a ratio within a round, not a single run's median as in the bench record.
"""

from __future__ import annotations

import sys

import numpy as np

from experiments.bench.loop import closed_loop
from experiments.bench.solvers import engine

STEPS, HORIZON = 300, 5


def main(rounds: int = 4) -> None:
    """Print the median step of each mode and case, round by round."""
    medians: dict[tuple[str, str], list[float]] = {}
    for _ in range(rounds):
        for mode, rti in (("SQP", False), ("RTI", True)):
            for trajectory in ("sine", "eight"):
                loop = closed_loop(engine(HORIZON, rti=rti), trajectory, STEPS, HORIZON)
                medians.setdefault((mode, trajectory), []).append(float(np.median(loop.wall_ms)))
    for (mode, trajectory), values in medians.items():
        print(f"{mode} {trajectory}: median step per round (ms) "
              + " ".join(f"{v:.4f}" for v in values))


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
