"""A function for a pool's worker to run, from a module that imports nothing of the project.

So that unpickling it in the worker imports no more than what the worker already had.
"""

import os
import sys


def preloaded_and_parent() -> tuple[bool, int]:
    """Whether the sweep's execution module was there before the task; the worker's parent."""
    return "experiments.sweep.execution" in sys.modules, os.getppid()
