"""The reference over any span in one call: the heading is the analytic one, continuous.

``FalconReference`` unwraps psi_d on a grid it precomputes over its duration and grows on
demand. A single ``states()`` call may reach far beyond that grid (on or off the sampling
grid); on a counter-clockwise circle psi_d(t) = pi/2 + w t exactly (clockwise: -pi/2 + w t).
"""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from models.falcon import FALCON, FalconReference
from models.trajectories import Circle

rates = st.floats(0.05, 2.5) | st.floats(-2.5, -0.05)  # rad/s


def _analytic(rate: float, t: np.ndarray) -> np.ndarray:
    """The unwrapped heading of the circle's velocity (-R w sin wt, R w cos wt)."""
    return np.sign(rate) * np.pi / 2 + rate * t


@settings(max_examples=40, deadline=None)
@given(rate=rates, radius=st.floats(0.5, 5.0), duration=st.floats(1.0, 20.0),
       factor=st.floats(1.5, 4.0), on_grid=st.booleans(), offset=st.floats(0.0, 0.099))
def test_one_call_over_a_span_beyond_the_grid_gives_the_analytic_heading(
        rate, radius, duration, factor, on_grid, offset):
    reference = FalconReference(Circle(radius=radius, rate=rate), FALCON, duration=duration)
    span = factor * duration
    t = (np.arange(0.0, span, 0.1) if on_grid
         else np.sort(np.random.default_rng(7).uniform(0, span, 400)) + offset)
    psi = reference.states(t)[:, 2]
    np.testing.assert_allclose(psi, _analytic(rate, t), rtol=0,
                               atol=1e-9 * (1.0 + abs(rate) * span))
    # continuous: no step of 2 pi anywhere along the span
    assert np.all(np.abs(np.diff(psi)) <= abs(rate) * np.diff(t) + 1e-9)


def test_a_span_three_times_the_duration_agrees_with_the_same_times_asked_in_pieces():
    """One call, or the span asked piece by piece as the grid grows: the same headings."""
    duration = 10.0
    t = np.arange(0.0, 3 * duration, 0.1)
    whole = FalconReference(Circle(rate=0.7), FALCON, duration=duration).states(t)
    pieces = FalconReference(Circle(rate=0.7), FALCON, duration=duration)
    stepwise = np.vstack([pieces.states(t[i:i + 6]) for i in range(0, t.size, 6)])
    np.testing.assert_allclose(whole, stepwise, rtol=0, atol=1e-12)
    np.testing.assert_allclose(whole[:, 2], _analytic(0.7, t), rtol=0, atol=1e-9)


@settings(max_examples=15, deadline=None)
@given(rate=rates, turns=st.integers(-3, 3), start=st.floats(0.0, 50.0))
def test_the_heading_moves_to_the_branch_nearest_the_vehicle_whole_turns_at_a_time(
        rate, turns, start):
    reference = FalconReference(Circle(rate=rate), FALCON, duration=5.0)
    t = start + np.arange(0.0, 30.0, 0.1)  # beyond the grid too
    x_now = np.zeros(6)
    x_now[2] = _analytic(rate, t[:1])[0] + 2 * np.pi * turns + 0.4  # near branch `turns`
    psi = reference.states(t, x_now)[:, 2]
    np.testing.assert_allclose(psi, _analytic(rate, t) + 2 * np.pi * turns, rtol=0,
                               atol=1e-8 * (1.0 + abs(rate) * t[-1]))
