"""Small solves on every compiled entry, run in a child process by test_compiled.py.

``python -m tests.engine.cache_worker`` solves one small OCP on each driver and formulation
(the compiled one, the plain one, the plain one with a Python model), with a full SQP
solve and an RTI preparation and feedback each, and prints their outcomes as JSON, with
the slow imports (``DEFERRED``) that the process made. Run
after the parent has solved the same problems, the child loads every kernel from numba's
warm on-disk cache: a cached function also linked into another cached kernel once failed
to load there ("SystemError ... descr is NULL").
"""

from __future__ import annotations

import json
import sys

import numpy as np

from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc import OCP, SQPSettings, SQPSolver
from sqpmpc.controllers import centralized_ocp
from tests.problems import LinearDynamics

SETTINGS = SQPSettings(max_iter=6, warn=False)


def outcomes() -> dict[str, list]:
    """Each solver's solve and RTI feedback: status, QPs and the inputs, by name."""
    vehicle = FalconVehicle()
    reference = FalconReference(trajectory_by_name("sine"), FALCON, 5.0)
    x0 = np.array([0.5, 0.1, 0.0, 0.0, 0.0, 0.0])
    x_ref = reference.states(np.arange(6) * 0.1, x0)
    lq = OCP(LinearDynamics([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]]), 5, [10.0, 1.0],
             [0.1], [20.0, 2.0], -1.0, 1.0)
    cases = {f"{'compiled' if c else 'plain'} {f}": (centralized_ocp(vehicle, 5), c, f, x0,
                                                      x_ref)
             for c in (True, False) for f in ("condensed", "sparse")}
    cases["plain python model"] = (lq, False, "condensed", np.array([1.0, 0.0]),
                                   np.zeros((6, 2)))
    out = {}
    for name, (ocp, compiled, formulation, x, ref) in cases.items():
        solver = SQPSolver(ocp, settings=SETTINGS, formulation=formulation, compiled=compiled)
        r = solver.solve(x, ref)
        solver.prepare(x, ref, U0=r.U)
        f = solver.feedback(x)
        out[name] = [r.status.value, r.qp_iterations, r.U.ravel().tolist(), f.status.value,
                     f.U.ravel().tolist()]
    return out


#: Modules that load slowly and that solves on the default backend never need.
DEFERRED = ("qpsolvers", "scipy.interpolate")


if __name__ == "__main__":
    solved = outcomes()
    print(json.dumps({"outcomes": solved,
                      "deferred imports made": [m for m in DEFERRED if m in sys.modules]}))
