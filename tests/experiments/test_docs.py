"""Every code block of README.md and docs/*.md runs, so that no example can rot.

Python blocks are executed. Shell blocks: each ``sqpmpc ...`` command is parsed by the
command line's own parser; ``simulate`` and ``solve`` commands also run, with at most
two steps and their ``--out`` in a temporary folder (the longer studies, ``paper``,
``bench`` and ``sweep``, have tests of their own). Lines of other programs (git, pip,
mutmut) and blocks of C signatures or printed output are left alone.
"""

import re
import shlex
from pathlib import Path

import pytest

from experiments.cli import build_parser, main

ROOT = Path(__file__).resolve().parents[2]
DOCUMENTS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
#: Commands that run here, shortened; the others are parsed only.
RUNNABLE = ("simulate", "solve")


def _blocks(kind: str):
    """``(document, n, text)`` of every fenced block of that language ('' for plain)."""
    for path in DOCUMENTS:
        for n, match in enumerate(_FENCE.finditer(path.read_text())):
            if match.group(1) == kind:
                yield pytest.param(match.group(2), id=f"{path.name}:{n}")


def blocks(kind: str) -> list:
    """The fenced blocks of that language ('' for plain) as pytest parameters."""
    return list(_blocks(kind))


def commands(text: str) -> list[list[str]]:
    """The ``sqpmpc`` commands of a shell block, continuation lines joined, comments cut."""
    out = []
    for line in text.replace("\\\n", " ").splitlines():
        for part in line.split("&&"):
            if re.match(r"\s*sqpmpc(\s|$)", part):
                out.append(shlex.split(part, comments=True)[1:])
    return out


def test_the_documents_hold_blocks_of_both_kinds():
    assert len(list(blocks("python"))) >= 3
    assert sum(len(commands(p.values[0])) for p in blocks("")) >= 15


@pytest.mark.parametrize("code", blocks("python"))
def test_a_python_block_runs(code, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # whatever it writes stays here
    namespace = {"__name__": "__docs__"}
    exec(compile(code + "\n__ran_to_its_end__ = True\n", "<docs>", "exec"), namespace)
    assert namespace.get("__ran_to_its_end__") is True  # no early exit skipped its end


@pytest.mark.parametrize("text", blocks(""))
def test_every_command_of_a_shell_block_parses_and_the_short_ones_run(text, tmp_path, capsys):
    for n, argv in enumerate(commands(text)):
        args = build_parser().parse_args(argv)  # a wrong option exits with status 2
        if argv[0] not in RUNNABLE or _placeholder(argv):
            continue
        if argv[0] == "simulate":
            argv = _shortened(argv, tmp_path / f"run{n}")
        assert main(argv) == 0, (argv, capsys.readouterr().err)
        assert args.command == argv[0]


def _placeholder(argv: list[str]) -> bool:
    """A command that names a module of the reader's own (mypackage.craft:MyCraft)."""
    return any(word.startswith("mypackage.") for word in argv)


def _shortened(argv: list[str], out: Path) -> list[str]:
    """``argv`` with two steps, its ``--out`` in ``out``, no progress bar and no plots.

    The plots of a simulate run are tested in tests/experiments/test_cli.py; here they would
    take most of each command's time.
    """
    argv = list(argv)
    for flag, value in (("--steps", "2"), ("--out", str(out))):
        if flag in argv:
            argv[argv.index(flag) + 1] = value
        else:
            argv += [flag, value]
    return [*argv, "--quiet", "--no-plots"]
