"""A solve's initial guess: non-finite entries zeroed, clipped into the bounds, a copy."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from sqpmpc import SQPSettings, SQPSolver, kernel
from tests.problems import falcon_instance

entries = st.floats(-2e3, 2e3) | st.sampled_from([np.nan, np.inf, -np.inf])
SOLVER = SQPSolver(falcon_instance()[0], settings=SQPSettings(warn=False), compiled=False)


@settings(max_examples=80, deadline=None)
@given(U0=arrays(np.float64, (5, 4), elements=entries),
       lb=arrays(np.float64, (5, 4), elements=st.floats(-500.0, 0.0)),
       width=arrays(np.float64, (5, 4), elements=st.floats(0.0, 500.0)))
def test_each_entry_is_its_value_or_zero_if_not_finite_clipped_into_its_bounds(U0, lb, width):
    """The guess a solve starts from (``kernel.begin``), within a solve's own bounds."""
    ub = lb + width
    before = U0.copy()
    _, x0, x_ref = falcon_instance()
    SOLVER._load(x0, x_ref, None, None, None, None, U0, False, (lb, ub))
    kernel.begin_entry(SOLVER._driver.ws)
    U = SOLVER._arrays.U
    for u0, u, lo, hi in zip(U0.ravel(), U.ravel(), lb.ravel(), ub.ravel(), strict=True):
        assert u == min(max(u0 if np.isfinite(u0) else 0.0, lo), hi)
    np.testing.assert_array_equal(U0, before)  # the caller's guess is not touched


@pytest.mark.parametrize("compiled", [True, False])
def test_a_solve_from_a_broken_guess_is_the_solve_from_its_repaired_copy(compiled):
    ocp, x0, x_ref = falcon_instance()
    broken = np.full((5, 4), 100.0)
    broken[0, 0], broken[1, 2], broken[2, 3], broken[3, 1] = np.nan, np.inf, 900.0, -750.0
    repaired = broken.copy()
    repaired[0, 0], repaired[1, 2], repaired[2, 3], repaired[3, 1] = 0.0, 0.0, 500.0, -500.0
    s = SQPSettings(warn=False, max_iter=3)
    kept = broken.copy()
    a = SQPSolver(ocp, settings=s, compiled=compiled).solve(x0, x_ref, U0=broken)
    b = SQPSolver(ocp, settings=s, compiled=compiled).solve(x0, x_ref, U0=repaired)
    np.testing.assert_array_equal(a.U, b.U)
    assert (a.status, a.qp_iterations) == (b.status, b.qp_iterations)
    np.testing.assert_array_equal(broken, kept)  # the compiled path writes its own copy
