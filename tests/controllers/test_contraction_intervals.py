"""mDMPC's contraction conditions as intervals of F(0): exactly the box points that meet them.

``MDMPC.contraction_interval`` turns the paper's row ``c_i F <= bound`` and
``MDMPC.sampled_interval`` the sampled condition ``g d + 1/2 q d^2 <= 0`` (``d = F - h``)
into ``(lower, upper, relaxed)`` inside ``|F| <= limit``. Checked against the conditions
themselves on a grid over the box: a point lies in the interval if and only if it meets
the condition; where no point of the box meets it, the interval is the one point that
violates it least, and the step is relaxed.
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sqpmpc.controllers import MDMPC
from sqpmpc.controllers.distributed import CONTRACTION_DEGENERATE

GRID = np.linspace(-1.0, 1.0, 2001)  # the box, in units of the limit


def assert_interval_is_the_condition(lower, upper, relaxed, violation, limit):
    """``violation(F) <= 0`` is the condition; compare it with the interval on the grid."""
    F = GRID * limit
    meets = violation(F) <= 0.0
    assert -limit <= lower <= upper <= limit
    if relaxed:
        assert not meets.any()  # nothing in the box meets the condition
        assert lower == upper
        assert violation(np.array([lower]))[0] <= violation(F).min() + 1e-9 * limit
        return
    inside = (F >= lower) & (F <= upper)
    # away from the interval's ends (rounding), inside is exactly where the condition holds
    away = (np.abs(F - lower) > 1e-6 * limit) & (np.abs(F - upper) > 1e-6 * limit)
    np.testing.assert_array_equal(inside[away], meets[away])
    for end in (lower, upper):  # the ends themselves meet it, to rounding
        assert violation(np.array([end]))[0] <= 1e-9 * (1.0 + abs(end)) * limit


@settings(max_examples=150, deadline=None)
@given(c=st.floats(-1e3, 1e3), bound=st.floats(-1e5, 1e5), limit=st.floats(1.0, 1e3))
def test_the_papers_row_is_the_interval_of_the_box_where_c_f_is_within_its_bound(c, bound,
                                                                                   limit):
    lower, upper, relaxed = MDMPC.contraction_interval(c, bound, limit)
    if abs(c) < CONTRACTION_DEGENERATE:  # the row says nothing on F(0): the whole box
        assert (lower, upper) == (-limit, limit) and relaxed == (bound < 0)
        return
    scale = abs(c) * limit + abs(bound)
    assert_interval_is_the_condition(lower, upper, relaxed,
                                     lambda F: (c * F - bound) / scale, limit)


@settings(max_examples=150, deadline=None)
@given(h=st.floats(-2e3, 2e3), g=st.floats(-1e2, 1e2), q=st.floats(1e-6, 1.0),
       limit=st.floats(1.0, 1e3))
def test_the_sampled_condition_is_the_interval_of_the_box_between_its_roots(h, g, q, limit):
    lower, upper, relaxed = MDMPC.sampled_interval(h, g, q, limit)

    def violation(F):
        d = F - h
        return (g * d + 0.5 * q * d * d) / (abs(g) * (limit + abs(h)) + q * (limit + abs(h))**2)

    assert_interval_is_the_condition(lower, upper, relaxed, violation, limit)


def test_a_relaxed_row_takes_the_bound_that_violates_it_least_on_either_side():
    assert MDMPC.contraction_interval(2.0, -1000.0, 10.0) == (-10.0, -10.0, True)  # F <= -500
    assert MDMPC.contraction_interval(-2.0, -1000.0, 10.0) == (10.0, 10.0, True)  # F >= 500
    assert MDMPC.sampled_interval(50.0, 1.0, 0.1, 10.0) == (10.0, 10.0, True)  # [30, 50]
    assert MDMPC.sampled_interval(-50.0, -1.0, 0.1, 10.0) == (-10.0, -10.0, True)  # [-50, -30]
