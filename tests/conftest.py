"""Hypothesis profiles, and the ``--slow`` switch of the full-length studies.

``ci`` (the default profile) draws the same examples on every run, so a red CI is
reproducible; ``explore`` draws new ones on each run:

    python -m pytest --hypothesis-profile=explore tests/controllers/test_reliability.py

Tests marked ``slow`` (the 10 000-step fuzz, the full paper and bench) run with
``--slow``; without it each has a quick version in the default suite.
"""

import pytest
from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")


def pytest_addoption(parser):
    parser.addoption("--slow", action="store_true", help="also run the full-length studies")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="full-length study: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
