"""The safe command's pieces: validity, the clip, the shift of (16), fallback statuses."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from models.falcon import FalconVehicle
from sqpmpc.controllers.base import SafeCommand, shift
from sqpmpc.controllers.status import OK, RELAXED, Fallback, StepStatus, fallback

SAFE = SafeCommand(FalconVehicle(), None)  # the Falcon's 500 N a thruster
values = st.floats(-1e4, 1e4) | st.sampled_from([500.0, -500.0, 500.0 * (1 + 5e-10),
                                                  500.0 * (1 + 2e-9), np.nan, np.inf, -np.inf])


@settings(max_examples=150, deadline=None)
@given(thrusts=arrays(np.float64, 4, elements=values))
def test_a_command_is_valid_when_finite_and_within_the_limit_up_to_rounding(thrusts):
    expected = all(np.isfinite(u) and abs(u) <= 500.0 * (1 + 1e-9) for u in thrusts)
    assert SAFE.valid(thrusts) is expected


@settings(max_examples=100, deadline=None)
@given(thrusts=arrays(np.float64, (3, 4), elements=st.floats(-1e4, 1e4)))
def test_the_clip_moves_only_what_lies_beyond_the_limit_and_onto_it(thrusts):
    clipped = SAFE.clip(thrusts)
    for u, c in zip(thrusts.ravel(), clipped.ravel(), strict=True):
        assert c == (u if abs(u) <= 500.0 else np.sign(u) * 500.0)
    assert SAFE.valid(clipped[0]) and clipped.shape == thrusts.shape


@settings(max_examples=60, deadline=None)
@given(U=arrays(np.float64, st.tuples(st.integers(1, 8), st.integers(1, 4)),
                elements=st.floats(-1e3, 1e3)))
def test_the_shift_of_16_drops_the_first_stage_and_repeats_the_last(U):
    before = U.copy()
    out = shift(U)
    N = U.shape[0]
    for k in range(N):
        np.testing.assert_array_equal(out[k], U[min(k + 1, N - 1)])
    np.testing.assert_array_equal(U, before)  # a new array: the plan it shifts is kept
    assert out.shape == U.shape and out is not U


@pytest.mark.parametrize("reason", list(Fallback))
def test_a_fallback_status_names_its_reason_and_reads_back_from_its_text(reason):
    status = fallback(reason)
    assert str(status) == f"fallback:{reason.value}"
    assert status.fell_back and status.reason is reason
    assert StepStatus.parse(str(status)) == status


def test_ok_and_relaxed_are_no_fallback_and_read_back_from_their_text():
    for status, text in ((OK, "ok"), (RELAXED, "relaxed")):
        assert str(status) == text and not status.fell_back and status.reason is None
        assert StepStatus.parse(text) == status
