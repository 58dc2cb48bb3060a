"""An edit of any module of a package recompiles its cached kernels (sqpmpc.numba_cache).

numba keys a cache on the function's own file, so a kernel that inlines a function of
another module ran stale after that module changed. Here a throwaway package with two
modules, run in fresh processes: the edit of the inlined module must show.
"""

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from sqpmpc.numba_cache import source_hash

ROOT = Path(__file__).resolve().parents[2]

INIT = """
import os
from sqpmpc.numba_cache import stamp_package
stamp_package(os.path.dirname(__file__))
"""
KERNEL = """
from numba import njit
from .helper import value

@njit(cache=True)
def kernel():
    return value()
"""


def _helper(v: float) -> str:
    return f"from numba import njit\n\n@njit(cache=True)\ndef value():\n    return {v}\n"


def _run(tmp_path: Path, stamp: bool) -> float:
    code = "from pkg.kernel import kernel; print(kernel())"
    init = INIT if stamp else ""
    (tmp_path / "pkg" / "__init__.py").write_text(textwrap.dedent(init))
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, env={"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": ""},
                         check=True)
    return float(out.stdout)


@pytest.mark.parametrize("stamp", [True, pytest.param(False, marks=pytest.mark.slow)])
def test_an_edit_of_an_inlined_module_recompiles_the_kernel_only_when_stamped(tmp_path, stamp):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "kernel.py").write_text(KERNEL)
    (package / "helper.py").write_text(_helper(1.0))
    assert _run(tmp_path, stamp) == 1.0
    (package / "helper.py").write_text(_helper(2.0))
    # numba alone keys kernel's cache on kernel.py: the stale 1.0 is what it returned
    assert _run(tmp_path, stamp) == (2.0 if stamp else 1.0)


def test_the_source_hash_sees_content_and_names_not_times(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "junk.py").write_text("ignored")
    first = source_hash(tmp_path)
    (tmp_path / "a.py").write_text("x = 1\n")  # rewritten: same content, a new time
    assert source_hash(tmp_path) == first
    (tmp_path / "__pycache__" / "junk.py").write_text("still ignored")
    assert source_hash(tmp_path) == first
    (tmp_path / "a.py").write_text("x = 2\n")
    assert source_hash(tmp_path) != first
    (tmp_path / "a.py").rename(tmp_path / "b.py")
    assert source_hash(tmp_path) not in (first,)
