"""Hypothesis profiles: ``ci`` (the default) and ``explore``.

``ci`` draws the same examples on every run, so a red CI is reproducible; ``explore``
draws new ones on each run:

    python -m pytest --hypothesis-profile=explore tests/test_reliability.py
"""

from hypothesis import settings

settings.register_profile("ci", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("ci")
