"""Malformed engine calls end in clean errors, never a crash.

The calls run in a child process (tests/engine/malformed_worker.py): a bad pointer or size in
the compiled path would kill the interpreter, which no exception can catch.
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_a_thousand_malformed_calls_raise_package_errors_or_return_safe_results():
    child = subprocess.run([sys.executable, "-m", "tests.engine.malformed_worker", "1000", "0"],
                           cwd=ROOT, capture_output=True, text=True, timeout=600)
    # a negative return code is the signal that killed it (-11: a segfault)
    assert child.returncode == 0, (child.returncode, child.stderr[-2000:])
    counts = json.loads(child.stdout.strip().splitlines()[-1])
    assert counts["raised"] + counts["returned"] == 1000
    assert counts["raised"] > 0 and counts["returned"] > 0  # both kinds were exercised
