"""The code's size limits: no function over 60 lines, no study module over 400.

A long function does several things, and a long study module holds several ideas; both
are harder to read and to extend. The limits hold for sqpmpc/ and experiments/.
"""

import ast
import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FUNCTION_LINES, STUDY_MODULE_LINES = 60, 400
#: mutmut's copy of the sources holds every mutant of a function beside it
MUTATED = pytest.mark.skipif("MUTANT_UNDER_TEST" in os.environ,
                             reason="mutmut's copy of the sources holds every mutant")


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@MUTATED
@pytest.mark.parametrize("package", ["sqpmpc", "experiments"])
def test_no_function_is_over_60_lines(package):
    long = []
    for path in _sources(package):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                lines = node.end_lineno - node.lineno + 1
                if lines > FUNCTION_LINES:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({lines})")
    assert not long, long


@MUTATED
def test_no_study_module_is_over_400_lines():
    long = [f"{p.relative_to(ROOT)} ({n})" for p in _sources("experiments")
            if (n := len(p.read_text().splitlines())) > STUDY_MODULE_LINES]
    assert not long, long
