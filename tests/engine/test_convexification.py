"""The exact Hessian made definite: what the QP gets never has an eigenvalue below the floor.

``kernel.make_definite`` mirrors (``|lambda|``) or projects (to the floor) the eigenvalues
below the floor; ``kernel.condensed_data`` applies it in the QP's scaled inputs. Checked
as a property of the map, and on the Hessian that reaches OSQP on both SQP paths, for
exact Hessians whose smallest eigenvalue lies just below 0, between 0 and the floor, and
far below.
"""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from sqpmpc import SQPSettings, SQPSolver, kernel
from sqpmpc.condensing import condense
from sqpmpc.qp import OSQPBackend
from tests.problems import falcon_instance

MODES = {"exact-mirror": kernel.EXACT_MIRROR, "exact-project": kernel.EXACT_PROJECT}
#: where the smallest eigenvalue lies, as a fraction of the floor: (low, high)
REGIMES = {"just below 0": (-1e-3, -1e-9), "between 0 and the floor": (1e-3, 1.0 - 1e-3),
           "far below": (-1e4, -10.0)}


def _lifted(values: np.ndarray, mode: int, floor: float) -> np.ndarray:
    """The spectrum the map promises, sorted: max(|lambda|, floor) or max(lambda, floor)."""
    kept = np.abs(values) if mode == kernel.EXACT_MIRROR else values
    return np.sort(np.maximum(kept, floor))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 8), regime=st.sampled_from(list(REGIMES)),
       mode=st.sampled_from(list(MODES.values())), floor=st.floats(1e-3, 1e3),
       fraction=st.floats(0.0, 1.0))
def test_every_eigenvalue_below_the_floor_is_lifted_to_it_or_mirrored_above_it(
        seed, n, regime, mode, floor, fraction):
    low, high = REGIMES[regime]
    smallest = floor * (low + fraction * (high - low))
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    values = np.concatenate([[smallest], rng.uniform(smallest, 1e3 * floor, n - 1)])
    H = (Q * values) @ Q.T
    out = kernel.make_definite(H, mode, floor)
    spectrum = np.linalg.eigvalsh(0.5 * (out + out.T))
    tol = 1e-12 * n * max(floor, float(np.abs(values).max()))
    assert spectrum.min() >= floor - tol
    np.testing.assert_allclose(spectrum, _lifted(values, mode, floor), rtol=0, atol=tol)
    np.testing.assert_allclose(out, out.T, rtol=0, atol=tol)  # the QP takes its upper triangle


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 8),
       mode=st.sampled_from(list(MODES.values())), floor=st.floats(1e-3, 1e3))
def test_a_hessian_at_or_above_the_floor_is_left_as_it_is(seed, n, mode, floor):
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, n)))[0]
    H = (Q * rng.uniform(1.01 * floor, 1e3 * floor, n)) @ Q.T
    np.testing.assert_array_equal(kernel.make_definite(H, mode, floor), H)


# -- the Hessian that reaches OSQP, on the Falcon's centralized OCP -----------------------
U0 = np.full((5, 4), 20.0)  # N, well inside the bounds: the first QP is taken at U0
DIRECTION = np.array([0.3, -0.2, 0.2, 0.3, 0.2, 0.1])  # the state's offset from x_d(0)


def _scaled_exact_hessian(solver: SQPSolver, x0, x_ref) -> np.ndarray:
    """S H S of the exact condensed Hessian at (x0, U0), before any convexification."""
    ocp, k = solver.ocp, solver._kernels
    params, u_ref = np.zeros((5, ocp.dynamics.n_params)), np.zeros((5, 4))
    X, A, B = ocp.dynamics.linearize(x0, U0, params)
    _, _, H = condense(X, A, B, U0, x_ref, u_ref, ocp.stage_weights, ocp.R)
    kernel.exact_hessian(k.addresses, k.data, X, A, B, U0, params, x_ref, ocp.stage_weights, H)
    return H * np.outer(solver.scale, solver.scale)


@pytest.fixture(scope="module")
def states():
    """A state per regime: the smallest eigenvalue of the scaled exact Hessian there.

    Along x_d(0) + t DIRECTION the exact Hessian goes from the Gauss-Newton one (whose
    smallest eigenvalue is the floor, 2 R scale^2) to indefinite; a root finder puts the
    smallest eigenvalue where each regime needs it.
    """
    ocp, _, x_ref = falcon_instance()
    solver = SQPSolver(ocp, hessian="exact")
    floor = float(solver._arrays.settings[0]["eigen_floor"])

    def smallest(t):
        return np.linalg.eigvalsh(_scaled_exact_hessian(solver, x_ref[0] + t * DIRECTION,
                                                        x_ref)).min()

    targets = {"just below 0": -1e-4 * floor, "between 0 and the floor": 0.5 * floor}
    out = {name: x_ref[0] + brentq(lambda t, v=v: smallest(t) - v, 0.3, 1.0, xtol=1e-14)
           * DIRECTION for name, v in targets.items()}
    out["far below"] = x_ref[0] + 10.0 * DIRECTION
    return out, x_ref, floor


class RecordingOSQP(OSQPBackend):
    """Native OSQP that keeps every Hessian it is given (so the Python loop runs)."""

    def __init__(self):
        super().__init__()
        self.hessians = []

    def solve(self, H, *args, **kwargs):
        self.hessians.append(H.copy())
        return super().solve(H, *args, **kwargs)


def _qp_hessian(hessian: str, compiled: bool, x0, x_ref) -> tuple[np.ndarray, SQPSolver]:
    """The first QP's Hessian (scaled inputs) as OSQP received it, and the solver."""
    ocp, _, _ = falcon_instance()
    backend = OSQPBackend() if compiled else RecordingOSQP()
    solver = SQPSolver(ocp, backend, SQPSettings(warn=False), hessian=hessian,
                       compiled=compiled)
    assert solver.compiled is compiled
    solver.solve(x0, x_ref, U0=U0, max_iter=1)
    if not compiled:
        return backend.hessians[0], solver
    arrays = solver._arrays  # one QP, so the workspace's Px is that QP's upper triangle
    P = np.zeros((20, 20))
    P[arrays.triu_rows, arrays.triu_cols] = arrays.Px
    return P + np.triu(P, 1).T, solver


@pytest.mark.parametrize("compiled", [True, False])
@pytest.mark.parametrize("hessian", list(MODES))
@pytest.mark.parametrize("regime", list(REGIMES))
def test_the_qp_never_gets_an_eigenvalue_below_the_floor_on_either_path(states, regime,
                                                                          hessian, compiled):
    by_regime, x_ref, floor = states
    x0 = by_regime[regime]
    H, solver = _qp_hessian(hessian, compiled, x0, x_ref)
    raw = np.linalg.eigvalsh(_scaled_exact_hessian(solver, x0, x_ref))
    low, high = REGIMES[regime]
    assert floor * low <= raw.min() <= floor * high  # the regime holds: work for the map
    tol = 1e-12 * 20 * float(np.abs(raw).max())
    spectrum = np.linalg.eigvalsh(H)
    assert spectrum.min() >= floor - tol
    np.testing.assert_allclose(spectrum, _lifted(raw, MODES[hessian], floor), rtol=0,
                               atol=tol)


@pytest.mark.parametrize("hessian", list(MODES))
def test_both_paths_give_osqp_the_same_convexified_hessian(states, hessian):
    by_regime, x_ref, _ = states
    x0 = by_regime["far below"]
    compiled, _ = _qp_hessian(hessian, True, x0, x_ref)
    python, _ = _qp_hessian(hessian, False, x0, x_ref)
    np.testing.assert_allclose(compiled, python, rtol=1e-13, atol=1e-13 * np.abs(python).max())
