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


#: Seconds each long file of the default suite takes on one idle core (its tests' time in
#: ``pytest --durations=0``, rounded); a file not named is taken as 0.01 s a test. On an
#: xdist worker the files are put longest first, and xdist hands them out in that order
#: (``--no-loadscope-reorder``): a worker holds its file and the next one, and takes a
#: further file when two or fewer of its tests are left. So the long files start first and
#: the workers end together on short ones; in xdist's own order, by number of tests, the
#: paper's study (few tests, one long fixture) would start last and run on alone. With
#: ``--slow`` the table's seconds are not the files' (the full studies are unranked).
SECONDS_BY_FILE = {
    "experiments/test_paper.py": 24, "experiments/test_sweep.py": 18,
    "engine/test_sqp.py": 14, "experiments/test_bench.py": 10,
    "controllers/test_subproblem_oracles.py": 6, "controllers/test_controllers.py": 6,
    "controllers/test_reliability.py": 5, "engine/test_malformed.py": 5,
    "engine/test_compiled.py": 4, "experiments/test_plotting.py": 4,
    "controllers/test_repeatability.py": 3, "engine/test_numba_cache.py": 3,
    "controllers/test_reference_lookup.py": 3, "controllers/test_coordination.py": 3,
    "experiments/test_docs.py": 3,
}
TESTS = Path(__file__).parent


def _file(item: pytest.Item) -> str:
    """The item's file relative to tests/, or its node id's file for one outside it."""
    path = Path(item.path)
    return path.relative_to(TESTS).as_posix() if path.is_relative_to(TESTS) \
        else item.nodeid.split("::")[0]


def _longest_first(items: list[pytest.Item]) -> None:
    tests_in = Counter(_file(item) for item in items)

    def seconds(item):
        name = _file(item)
        return -SECONDS_BY_FILE.get(name, 0.01 * tests_in[name]), name

    items.sort(key=seconds)  # stable: within a file, the order pytest collected


def pytest_collection_modifyitems(config, items):
    # only a worker's order reaches xdist's scheduler; elsewhere (-n 0, mutmut's runs)
    # pytest's own order stands
    if hasattr(config, "workerinput"):
        _longest_first(items)
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="full-length study: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
