"""The line search, on both drivers: the first step length of the sequence that meets Armijo.

``alpha`` runs through 1, b, b^2, ... while it is at least ``min_alpha``; the point
``clip(U + alpha d)`` is accepted as soon as its cost is finite and
``J(alpha) <= J + c alpha (grad . d)`` (from an infeasible guess, as soon as it is finite).
So every accepted step meets Armijo with its own alpha, and no step length of the sequence
that meets it is passed over. The costs here are summed with numpy from the model's
rollout, not by the code under test.
"""

import functools

import numpy as np
import pytest
from hypothesis import event, given, settings
from hypothesis import strategies as st

from sqpmpc import SQPSettings, SQPSolver, kernel
from sqpmpc.condensing import condense
from tests.problems import falcon_instance

N, NU = 5, 4
PARAMS, U_REF = np.zeros((N, 9)), np.zeros((N, NU))


@functools.cache
def _problem():
    """The Falcon's centralized OCP at Case I's start (built in a test, not at collection)."""
    return falcon_instance(horizon=N)


def _cost(U: np.ndarray) -> float:
    """(8) at U: sum_k e_k^T W_k e_k + sum_k u_k^T R u_k, from the model's states."""
    OCP, X0, X_REF = _problem()
    E = OCP.dynamics.rollout(X0, U, PARAMS) - X_REF
    return float(np.einsum("ki,kij,kj->", E, OCP.stage_weights, E)
                 + np.einsum("ki,ij,kj->", U, OCP.R, U))


def _lengths(s: SQPSettings):
    alpha = 1.0
    while alpha >= s.min_alpha:
        yield alpha
        alpha *= s.backtrack


def _expected(U, d, J, slope, feasible, s: SQPSettings):
    """The first alpha of the sequence whose clipped point is finite and meets Armijo."""
    OCP = _problem()[0]
    for alpha in _lengths(s):
        trial = np.clip(U + alpha * d, OCP.lb, OCP.ub)
        cost = _cost(trial)
        if np.isfinite(cost) and (not feasible or cost <= J + s.armijo * alpha * slope):
            return alpha, trial, cost
    return None


@functools.cache
def _solver(compiled: bool) -> SQPSolver:
    return SQPSolver(_problem()[0], settings=SQPSettings(warn=False), compiled=compiled)


def _both(s: SQPSettings, U, d, J, slope, feasible):
    """``(alpha, U, J)`` or None from the line search on each driver's workspace.

    Both drivers call one ``kernel._line_search``; it is run here on the plain driver's
    workspace and on the compiled one's, at U with the settings ``s``.
    """
    OCP, X0, X_REF = _problem()
    found = []
    for compiled in (False, True):
        solver = _solver(compiled)
        record = solver._arrays.settings[0]
        record["armijo"], record["backtrack"], record["min_alpha"] = (s.armijo, s.backtrack,
                                                                      s.min_alpha)
        solver.prepare(X0, X_REF, U0=U)  # the workspace at U: its cost and linearization
        state = solver._arrays.state[0]
        assert state["J"] == pytest.approx(J, rel=1e-12)
        state["J"], state["feasible"], state["slope"] = J, feasible, slope
        accepted, J_k = kernel.line_search_entry(solver._driver.ws, d)
        found.append((float(state["alpha"]), solver._arrays.U_try.copy(), J_k)
                     if accepted else None)
    return tuple(found)


SETTINGS = st.builds(
    lambda armijo, backtrack, cuts, extra: SQPSettings(
        armijo=armijo, backtrack=backtrack, warn=False,
        # min_alpha exactly a power of the backtrack factor, or just above or below one
        min_alpha=backtrack**cuts * extra),
    armijo=st.sampled_from([1e-4, 0.1, 0.3, 0.49]), backtrack=st.sampled_from([0.5, 0.25, 0.8]),
    cuts=st.integers(0, 12), extra=st.sampled_from([1.0, 1.0 + 1e-12, 1.0 - 1e-12]))


@settings(max_examples=80, deadline=None)
@given(s=SETTINGS, seed=st.integers(0, 2**32 - 1), scale=st.floats(-3.0, 6.0),
       kind=st.sampled_from(["newton", "newton", "gradient", "random"]),
       feasible=st.sampled_from([True, True, True, False]))
def test_each_driver_accepts_the_first_step_length_that_meets_armijo(s, seed, scale, kind,
                                                                      feasible):
    """Directions: Gauss-Newton steps 1/8 to 64 times too long, the gradient's, random ones."""
    OCP, X0, X_REF = _problem()
    rng = np.random.default_rng(seed)
    U = rng.uniform(-300.0, 300.0, (N, NU))
    X, A, B = OCP.dynamics.linearize(X0, U, PARAMS)
    J, grad, H = condense(X, A, B, U, X_REF, U_REF, OCP.stage_weights, OCP.R)
    assert J == pytest.approx(_cost(U), rel=1e-12)
    d = {"newton": lambda: -np.linalg.solve(H, grad),
         "gradient": lambda: -100.0 * grad / np.abs(grad).max(),
         "random": lambda: 100.0 * rng.normal(size=N * NU)}[kind]().reshape(N, NU)
    d *= 2.0**scale
    slope = float(grad @ d.ravel())
    expected = _expected(U, d, J, slope, feasible, s)
    cuts = None if expected is None else round(np.log(expected[0]) / np.log(s.backtrack))
    event("refused" if expected is None else f"alpha = b^{cuts}")
    for found in _both(s, U, d, J, slope, feasible):
        if expected is None:
            assert found is None  # every step length of the sequence fails Armijo
            continue
        assert found is not None  # a step that meets Armijo was not refused
        alpha, trial, cost = expected
        assert found[0] == alpha  # the first one: none before it was passed over
        np.testing.assert_array_equal(found[1], trial)
        assert found[2] == pytest.approx(cost, rel=1e-12)
        if feasible:  # the accepted step meets Armijo with its own alpha
            assert found[2] <= J + s.armijo * found[0] * slope


def test_a_step_that_meets_armijo_only_at_min_alpha_is_accepted_there():
    """min_alpha = b^k exactly: the last step length of the sequence is tried, and taken."""
    OCP, X0, X_REF = _problem()
    U = np.zeros((N, NU))
    X, A, B = OCP.dynamics.linearize(X0, U, PARAMS)
    J, grad, H = condense(X, A, B, U, X_REF, U_REF, OCP.stage_weights, OCP.R)
    d = -4.0 * np.linalg.solve(H, grad).reshape(N, NU)  # four Gauss-Newton steps: too far
    slope = float(grad @ d.ravel())
    lengths = [0.5**k for k in range(12)]
    meets = [_cost(np.clip(U + a * d, OCP.lb, OCP.ub)) <= J + 0.49 * a * slope for a in lengths]
    first = meets.index(True)
    assert first >= 2  # the full step and the first cut fail
    s = SQPSettings(armijo=0.49, backtrack=0.5, min_alpha=lengths[first], warn=False)
    for found in _both(s, U, d, J, slope, True):
        assert found is not None and found[0] == lengths[first]
    refused = SQPSettings(armijo=0.49, backtrack=0.5, min_alpha=lengths[first] * 1.5,
                          warn=False)
    assert _both(refused, U, d, J, slope, True) == (None, None)


def test_from_an_infeasible_guess_the_first_finite_step_is_taken_whole_by_both_drivers():
    OCP, X0, X_REF = _problem()
    U = np.zeros((N, NU))
    X, A, B = OCP.dynamics.linearize(X0, U, PARAMS)
    J, grad, _ = condense(X, A, B, U, X_REF, U_REF, OCP.stage_weights, OCP.R)
    d = grad.reshape(N, NU) / np.abs(grad).max() * 100.0  # uphill: Armijo would refuse it
    slope = float(grad @ d.ravel())
    assert slope > 0
    for found in _both(SQPSettings(warn=False), U, d, J, slope, False):
        assert found is not None and found[0] == 1.0
        np.testing.assert_array_equal(found[1], np.clip(U + d, OCP.lb, OCP.ub))
