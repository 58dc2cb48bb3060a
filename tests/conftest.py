"""Hypothesis profiles, the ``--slow`` switch of the full-length studies, the files' order.

``ci`` (the default profile) draws the same examples on every run, so a red CI is
reproducible; ``explore`` draws new ones on each run:

    python -m pytest --hypothesis-profile=explore tests/controllers/test_reliability.py

Tests marked ``slow`` (the 10 000-step fuzz, the full paper and bench) run with
``--slow``; without it each has a quick version in the default suite.
"""

from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", help="also run the full-length studies")


#: The longest files (whole studies in module fixtures), longest first. They go first, and
#: xdist keeps this order (``--no-loadscope-reorder``), so that the workers (one file at a
#: time each) end on short files, together; by number of tests, xdist's own order, the
#: paper's study comes last and runs on alone.
LONGEST_FIRST = ("experiments/test_paper.py", "experiments/test_sweep.py",
                 "engine/test_sqp.py", "experiments/test_bench.py")


def _longest_first(item) -> int:
    name = Path(item.path).relative_to(Path(__file__).parent).as_posix()
    return LONGEST_FIRST.index(name) if name in LONGEST_FIRST else len(LONGEST_FIRST)


def pytest_collection_modifyitems(config, items):
    items.sort(key=_longest_first)  # stable: otherwise the order pytest collected
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="full-length study: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
