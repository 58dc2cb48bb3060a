"""Passes of a sensitivity scheme to its fixed point, by horizon, weights and damping.

``python tools/coordination_passes.py [STATES]`` (default 2) solves, at STATES seeded
states near Case I's reference, the first step of DMPC under ``sensitivity-gauss-seidel``
with tight SQP settings and DAQP, until no force moves by more than 1e-6 N in a pass or
300 passes have run, for N = 10 and 40, the subsystems' own weights and the centralized
ones, damping 0.5 and 1. It prints the passes taken per state ("not in 300": the cap
stopped it). docs/coordination.md quotes its output.
"""

from __future__ import annotations

import sys

import numpy as np

from models.falcon import Backstepping, FalconReference, FalconVehicle
from models.trajectories import Sinusoid
from sqpmpc.controllers import DMPC
from sqpmpc.controllers.coordination import Coordination
from sqpmpc.sqp import SQPSettings

#: tight, at the default rounding stop (decrease_rtol 1e-13, which the passes do not need
#: below: the KKT tests' 1e-15 is for the residual's floor, docs/coordination.md)
TIGHT = SQPSettings(max_iter=300, kkt_tol=1e-14, step_tol=1e-15, warn=False)
PASSES, TOLERANCE = 300, 1e-6  #: the cap, and the largest force change (N) of a fixed point
#: Offsets of the measured state from the reference: m, m, rad, m/s, m/s, rad/s.
OFFSET = np.array([0.1, 0.1, 0.15, 0.05, 0.05, 0.1])


def states(reference: FalconReference, count: int, seed: int = 5):
    """``count`` seeded (t, x): t on the 0.1 s grid of [0, 30] s, x near the reference."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        t = int(rng.integers(0, 301)) / 10
        x = reference.states(np.array([t]), np.zeros(6))[0] + rng.uniform(-1, 1, 6) * OFFSET
        out.append((t, x))
    return out


def passes(horizon: int, centralized_weights: bool, damping: float, t: float,
           x: np.ndarray) -> str:
    """The passes the first step takes to its fixed point (the tolerance stopped it)."""
    vehicle = FalconVehicle()
    reference = FalconReference(Sinusoid(), vehicle.parameters, duration=60.0)
    dmpc = DMPC(vehicle, reference, horizon=horizon, law=Backstepping(reference,
                                                                       vehicle.parameters),
                settings=TIGHT, backend="daqp",
                coordination=Coordination("sensitivity-gauss-seidel", PASSES, TOLERANCE,
                                          damping, centralized_weights=centralized_weights))
    taken = int(dmpc.command(t, x).stats.extra["coordination_passes"])
    return str(taken) if taken < PASSES else f"not in {PASSES}"


def main(count: int = 2) -> None:
    """Print one row per horizon and weights, one column per damping."""
    vehicle = FalconVehicle()
    points = states(FalconReference(Sinusoid(), vehicle.parameters, duration=60.0), count)
    print("states (t s, x): " + "; ".join(f"{t:.1f}, {np.round(x, 3).tolist()}"
                                         for t, x in points))
    print("| N | weights | w = 0.5 | w = 1 |\n|---|---|---|---|")
    for horizon in (10, 40):
        for centralized in (False, True):
            cells = [", ".join(passes(horizon, centralized, w, t, x) for t, x in points)
                     for w in (0.5, 1.0)]
            print(f"| {horizon} | {'centralized' if centralized else 'own'} | "
                  + " | ".join(cells) + " |")


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 2)
