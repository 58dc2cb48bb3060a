"""Stored reference runs per controller: any change beyond floating-point noise fails.

Regenerate with ``python -m tests.controllers.golden --write`` when a change is meant to move them.

Tolerance. The same code on another CPU rounds differently (FMA, vector widths, the
libraries' code paths), and a closed loop carries those differences along: between two
x86-64 machines the mDMPC run moved by 2e-8 relative, 9e-9 N absolute. A real change of
the algorithm moves a force by far more than 1e-6 of its size. So a number matches when
``|now - stored| <= RTOL (1 + |stored|)``; counts and statuses match exactly. Bit-for-bit
equality stays the test of repeatability on one machine and of the compiled path against
the plain one.
"""

import math

import pytest

from tests.controllers.golden import CONTROLLERS, golden_rows, stored_rows

#: Relative tolerance with a floor of one unit, far above cross-CPU rounding (about 2e-8).
RTOL = 1e-6
#: Columns compared exactly: SQP counts and statuses are decisions, not rounding.
EXACT = ("sqp_iter", "status")
#: ADMM checks its termination every 5 iterations (OSQP's check_termination), so rounding
#: can move a QP's count across one check: 5 iterations, plus 2% of the step's sum.
QP_ITER_SLACK = (5, 0.02)


def _close(new: str, value: str, column: str) -> bool:
    if new == value or column in EXACT:
        return new == value
    if column == "qp_iter":
        fixed, share = QP_ITER_SLACK
        return new.isdigit() and abs(int(new) - int(value)) <= fixed + share * int(value)
    try:
        x, y = float(new), float(value)
    except ValueError:
        return False
    return math.isfinite(x) and abs(x - y) <= RTOL * (1.0 + abs(y))


def _differences(fresh, stored, limit=5):
    out = []
    for k, (a, b) in enumerate(zip(fresh, stored, strict=True)):
        for column, value in b.items():
            if not _close(a[column], value, column):
                out.append(f"row {k} ({column}): stored {value!r}, now {a[column]!r}")
                if len(out) == limit:
                    return out
    return out


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_golden_run_is_reproduced_to_rounding_across_machines(controller):
    fresh, stored = golden_rows(controller), stored_rows(controller)
    assert len(fresh) == len(stored) and fresh[0].keys() == stored[0].keys()
    diff = _differences(fresh, stored)
    rerun = "python -m tests.controllers.golden --write"
    assert not diff, f"golden run moved ({rerun} if meant):\n" + "\n".join(diff)


def test_the_golden_comparison_tells_rounding_from_a_change():
    """Cross-CPU rounding passes; a change of a millionth, a count or a status does not."""
    assert _close("-0.25995421030641097", "-0.259954207527862", "Fr")  # seen across CPUs
    assert _close("1000.0000009", "1000.0", "T1")
    assert not _close("1000.0012", "1000.0", "T1")
    assert not _close("0.0000021", "0.0", "Fu")
    assert not _close("nan", "0.5", "Fu") and not _close("", "0.5", "Fu")
    assert not _close("3", "2", "sqp_iter") and not _close("ok", "relaxed", "status")
    assert _close("505", "500", "qp_iter") and not _close("530", "500", "qp_iter")
