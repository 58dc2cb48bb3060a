"""Hypothesis profiles, the ``--slow`` switch of the full-length studies, the files' order.

``ci`` (the default profile) draws the same examples on every run, so a red CI is
reproducible; ``explore`` draws new ones on each run:

    python -m pytest --hypothesis-profile=explore tests/controllers/test_reliability.py

Tests marked ``slow`` (the 10 000-step fuzz, the full paper and bench) run with
``--slow``; without it each has a quick version in the default suite.
"""

from collections import Counter
from pathlib import Path

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", help="also run the full-length studies")


#: Seconds each slow file takes on one idle core (its tests' time in ``pytest --durations=0``,
#: rounded; a file not named is taken as 0.01 s a test). xdist hands each worker one file
#: at a time in the order this module leaves them (``--no-loadscope-reorder``), so the
#: files go longest first, and the workers end together on short ones. In xdist's own
#: order, by number of tests, the paper's study (few tests, one long fixture) went last
#: and ran on alone.
SECONDS = {"experiments/test_paper.py": 24, "experiments/test_sweep.py": 18,
           "engine/test_sqp.py": 14, "experiments/test_bench.py": 10,
           "controllers/test_subproblem_oracles.py": 6, "controllers/test_controllers.py": 6,
           "controllers/test_reliability.py": 5, "engine/test_malformed.py": 5,
           "engine/test_compiled.py": 4, "experiments/test_plotting.py": 4,
           "controllers/test_repeatability.py": 3, "engine/test_numba_cache.py": 3,
           "controllers/test_reference_lookup.py": 3, "controllers/test_coordination.py": 3,
           "experiments/test_docs.py": 3}


def _file(item) -> str:
    return Path(item.path).relative_to(Path(__file__).parent).as_posix()


def pytest_collection_modifyitems(config, items):
    tests_in = Counter(_file(item) for item in items)

    def position(item):
        name = _file(item)
        return -SECONDS.get(name, 0.01 * tests_in[name]), name

    items.sort(key=position)  # stable: within a file, the order pytest collected
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="full-length study: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
