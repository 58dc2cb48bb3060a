"""The long-horizon study's quick version (``python -m experiments.long_horizon --quick``).

Algorithm 1's one Jacobi pass a step is a stable iteration at N = 10 and an unstable one
at N = 40 (an oscillating complex pair), at the same closed-loop state; below the
threshold DMPC tracks as well as the subproblems allow (docs/distributed.md, "Long
horizons: one Jacobi pass a step").
"""

from __future__ import annotations

import pytest

from experiments import long_horizon


@pytest.fixture(scope="module")
def quick():
    return long_horizon.quick()


def test_dmpc_tracks_below_a_millimetre_at_n_20(quick):
    loop, _ = quick
    assert loop.error_m < 1e-3
    assert loop.sqp_median <= 3


def test_the_jacobi_pass_is_stable_at_n_10_and_unstable_at_n_40(quick):
    _, (n10, n40) = quick
    assert (n10.horizon, n40.horizon) == (10, 40)
    assert n10.rho_jacobi < 0.9
    assert n40.rho_jacobi > 1.2
    # the unstable mode alternates from step to step: a complex pair, negative real part
    assert n40.lead_jacobi.real < 0 and abs(n40.lead_jacobi.imag) > 0.1
    # the fixed point itself is next to the centralized optimum
    assert n40.gap_N < 1.0 and n40.residual_N < 1e-6
