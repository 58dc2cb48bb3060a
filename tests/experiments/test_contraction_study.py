"""The contraction study's variant of mDMPC (``python -m experiments.contraction steady``).

Its baseline row must be the library's sampled form, bit for bit, or every other row
of the study compares against something else; and ``free`` must drop the bound.
"""

from __future__ import annotations

import numpy as np

from experiments import contraction_steady as contraction
from experiments.runs import RunConfig, run
from sqpmpc.controllers import MDMPC

STEPS = 40


def test_the_study_variant_unchanged_is_the_sampled_form_bit_for_bit():
    library = run(RunConfig(controller="mdmpc", contraction="sampled", steps=STEPS))
    variant, ctrl = contraction.variant_run("sine", 5, steps=STEPS)
    np.testing.assert_array_equal(variant.tau, library.tau)
    # three intervals a step (and the warm-up's), each the library's from h, g and q
    assert len(ctrl.records) == 3 * (STEPS + 1)
    limit = ctrl.vehicle.force_limit
    for _, h, g, q, lower, upper in ctrl.records:
        assert (lower, upper) == MDMPC.sampled_interval(h, g, q, limit)[:2]


def test_without_the_bound_the_first_input_leaves_the_interval():
    free, ctrl = contraction.variant_run("sine", 5, steps=STEPS, free=True)
    limit = ctrl.vehicle.force_limit
    assert all((lo, up) == (-limit, limit) for *_, lo, up in ctrl.records)
    bounded = run(RunConfig(controller="mdmpc", contraction="sampled", steps=STEPS))
    assert np.abs(free.tau - bounded.tau).max() > 1.0
