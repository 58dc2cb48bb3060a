"""Malformed calls into the engine API, run in a child process by test_malformed.py.

``python -m tests.engine.malformed_worker CALLS SEED`` makes CALLS seeded malformed calls: wrong
shapes (also with ``check=False``, which skips validation but not the compiled path's
own checks), NaN, inf, empty, huge and non-numeric arrays, and rows given to an OCP
without any. Each must raise a package error or return a result whose usable U is
finite and within the bounds. The counts are printed as JSON; anything else exits 3,
and a crash of the interpreter shows as a signal in the parent.
"""

from __future__ import annotations

import json
import sys
import warnings

import numpy as np

from models.falcon import FALCON, FalconReference, FalconVehicle
from models.trajectories import trajectory_by_name
from sqpmpc import OCP, SQPSolver
from sqpmpc.controllers import centralized_ocp
from sqpmpc.errors import SQPMPCError
from sqpmpc.sqp import SQPSettings

SETTINGS = SQPSettings(max_iter=8, warn=False)


def _solvers() -> list[tuple[str, SQPSolver]]:
    vehicle = FalconVehicle()
    rows = centralized_ocp(vehicle, 5)
    with_rows = OCP(rows.dynamics, 5, rows.Q, rows.R, rows.P, rows.lb, rows.ub, n_general=2)
    return [
        ("compiled condensed", SQPSolver(centralized_ocp(vehicle, 5), settings=SETTINGS)),
        ("compiled sparse", SQPSolver(centralized_ocp(vehicle, 12), settings=SETTINGS,
                                      formulation="sparse")),
        ("compiled rows", SQPSolver(with_rows, settings=SETTINGS)),
        ("python", SQPSolver(centralized_ocp(vehicle, 5), settings=SETTINGS, compiled=False)),
        ("compiled huge bounds", SQPSolver(OCP(rows.dynamics, 5, rows.Q, rows.R, rows.P,
                                               np.full(4, -1e300), np.full(4, 1e300)),
                                           settings=SETTINGS)),
    ]


def _spoil(rng, shape):
    """A malformed stand-in for an array of ``shape``."""
    kind = rng.integers(9)
    good = rng.normal(size=shape)
    if kind == 0:
        return good[..., :-1] if good.ndim else np.zeros(2)  # one entry short
    if kind == 1:
        return np.concatenate([good.ravel(), [1.0]])  # one too many, flattened
    if kind == 2:
        bad = good.copy()
        bad.flat[rng.integers(bad.size)] = np.nan
        return bad
    if kind == 3:
        bad = good.copy()
        bad.flat[rng.integers(bad.size)] = np.inf if rng.random() < 0.5 else -np.inf
        return bad
    if kind == 4:
        return np.empty((0,) + tuple(shape[1:]))
    if kind == 5:
        return good * 1e300
    if kind == 6:
        return np.asfortranarray(np.atleast_2d(good).T)  # transposed, Fortran order
    if kind == 7:
        return good.astype(np.int32)  # a valid shape in the wrong dtype
    return [["not", "numbers"]]


def _call(rng, solver: SQPSolver):
    ocp = solver.ocp
    N, nx, nu = ocp.horizon, ocp.nx, ocp.nu
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    args = {"x0": np.array([0.5, 0, 0, 0, 0, 0.0]),
            "x_ref": reference.states(np.arange(N + 1) * 0.1),
            "u_ref": np.zeros((N, nu)), "params": np.zeros((N, ocp.dynamics.n_params)),
            "U0": np.zeros((N, nu))}
    if ocp.n_general:
        args["G"], args["g"] = np.ones((ocp.n_general, N * nu)), np.full(ocp.n_general, 100.0)
    elif rng.random() < 0.1:  # rows given to an OCP that has none
        args["G"], args["g"] = np.ones((1, N * nu)), np.ones(1)
    shapes = {"x0": (nx,), "x_ref": (N + 1, nx), "u_ref": (N, nu),
              "params": (N, ocp.dynamics.n_params), "U0": (N, nu), "G": (2, N * nu),
              "g": (2,)}
    for name in rng.choice(list(args), size=int(rng.integers(1, 3)), replace=False):
        args[name] = _spoil(rng, shapes[name])
    check = bool(rng.random() < 0.5)
    if rng.random() < 0.15:  # the RTI pair
        solver.prepare(**args, check=check)
        return solver.feedback(_spoil(rng, (nx,)) if rng.random() < 0.5 else args["x0"])
    return solver.solve(**args, check=check)


def main(calls: int, seed: int) -> dict[str, int]:
    """Make ``calls`` malformed calls; returns how many raised and how many returned."""
    rng = np.random.default_rng(seed)
    solvers = _solvers()
    counts = {"raised": 0, "returned": 0}
    for i in range(calls):
        name, solver = solvers[i % len(solvers)]
        try:
            with warnings.catch_warnings(), np.errstate(all="ignore"):
                warnings.simplefilter("ignore")
                result = _call(rng, solver)
        except SQPMPCError:
            counts["raised"] += 1
            continue
        except Exception as exc:  # not a package error: an unclean failure
            print(f"call {i} on {name}: {type(exc).__name__}: {exc}", file=sys.stderr)
            raise SystemExit(3) from exc
        if result.status.usable:
            U, ocp = result.U, solver.ocp
            if not (np.isfinite(U).all() and (U >= ocp.lb - 1e-9).all()
                    and (U <= ocp.ub + 1e-9).all()):
                print(f"call {i} on {name}: usable U out of bounds or not finite",
                      file=sys.stderr)
                raise SystemExit(3)
        counts["returned"] += 1
    return counts


if __name__ == "__main__":
    print(json.dumps(main(int(sys.argv[1]), int(sys.argv[2]))))
