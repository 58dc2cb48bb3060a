"""The reference hands out copies: a caller that changes what it got changes nothing later.

``FalconReference`` keeps tables on the sampling grid; ``augment``, ``states`` and
``forces`` return copies of them ("callers may change the arrays they get"), and
``states`` moves the heading of its copy only.
"""

import numpy as np
import pytest

from models.falcon import FALCON, FalconReference
from models.trajectories import trajectory_by_name

ON_GRID = np.arange(6) * 0.1
OFF_GRID = ON_GRID + 0.05


@pytest.mark.parametrize("t", [ON_GRID, OFF_GRID], ids=["on-grid", "off-grid"])
def test_changing_what_the_reference_returned_changes_no_later_answer(t):
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    fresh = FalconReference(trajectory_by_name("eight"), FALCON)
    for got in (reference.states(t), reference.forces(t), *reference.augment(t).values()):
        got[...] = 1e9
    x_now = np.array([0.0, 0.0, 4 * np.pi, 0, 0, 0])  # two turns away: a shifted heading
    reference.states(t, x_now)[...] = -1e9
    for asked in (t, t[1:4], t[:1]):
        np.testing.assert_array_equal(reference.states(asked), fresh.states(asked))
        np.testing.assert_array_equal(reference.forces(asked), fresh.forces(asked))
        for name, value in reference.augment(asked).items():
            np.testing.assert_array_equal(value, fresh.augment(asked)[name])


def test_a_heading_moved_to_the_vehicles_branch_is_moved_in_the_copy_only():
    reference = FalconReference(trajectory_by_name("sine"), FALCON)
    base = reference.states(ON_GRID)[:, 2]
    turned = reference.states(ON_GRID, np.array([0, 0, 2 * np.pi, 0, 0, 0]))[:, 2]
    np.testing.assert_allclose(turned, base + 2 * np.pi, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(reference.states(ON_GRID)[:, 2], base)
