"""The first compilation is announced before it starts, with a timer, and no step pays for it."""

import io
import json
import os
import subprocess
import sys
import threading
from pathlib import Path
from types import SimpleNamespace

import numba
import pytest

from experiments import cli, console
from sqpmpc import compiled

ROOT = Path(__file__).resolve().parents[2]


class Terminal(io.StringIO):
    """A stream that says it is a terminal and signals each write."""

    def __init__(self):
        super().__init__()
        self.wrote = threading.Event()

    def isatty(self):
        return True

    def write(self, text):
        n = super().write(text)
        self.wrote.set()
        return n


@pytest.fixture
def fresh(monkeypatch):
    """A process that has announced nothing, with announcements on."""
    monkeypatch.setattr(compiled, "_warned", set())
    monkeypatch.setitem(compiled.ANNOUNCE, "compilation", True)


def test_the_command_lines_notice_is_the_engines():
    assert console.COMPILE_NOTICE == compiled.COMPILE_NOTICE
    for fact in ("compiling", "numba", "once per install", "minutes"):
        assert fact in compiled.COMPILE_NOTICE


LOCK, COMPILE = (SimpleNamespace(kind=k) for k in ("numba:compiler_lock", "numba:compile"))


def _compilation(notice, nested=1):
    """The events of a compilation: the lock taken, ``nested`` compilations, the lock let go."""
    notice.on_start(LOCK)
    for _ in range(nested):
        notice.on_start(COMPILE)
        notice.on_end(COMPILE)
    notice.on_end(LOCK)


def test_a_process_announces_its_first_compilation_once_and_quiet_none(fresh, monkeypatch):
    stream = io.StringIO()
    notice = compiled.CompileNotice(stream)
    _compilation(notice, nested=0)  # a cache load: nothing compiled, nothing said
    assert stream.getvalue() == ""
    _compilation(notice, nested=2)
    _compilation(notice)
    assert stream.getvalue() == compiled.COMPILE_NOTICE + "\n"  # no timer off a terminal
    monkeypatch.setattr(compiled, "_warned", set())
    monkeypatch.setitem(compiled.ANNOUNCE, "compilation", False)
    quiet = io.StringIO()
    _compilation(compiled.CompileNotice(quiet))
    assert quiet.getvalue() == ""


def test_a_stream_that_is_no_file_gets_the_notice_and_no_timer(fresh):
    """A writer with only write and flush (the bench's lines above its bar) is no terminal."""

    class Lines:
        def __init__(self):
            self.text = ""

        def write(self, text):
            self.text += text

        def flush(self):
            pass

    stream = Lines()
    _compilation(compiled.CompileNotice(stream))
    assert stream.text == compiled.COMPILE_NOTICE + "\n"


def test_numba_compiling_anything_starts_the_notice(fresh, capsys):
    @numba.njit(cache=False)
    def new_kernel(x):
        return x + 1

    assert new_kernel(1) == 2
    assert capsys.readouterr().err.startswith(compiled.COMPILE_NOTICE + "\n")


def test_on_a_terminal_a_timer_counts_until_the_compilation_ends(fresh):
    terminal = Terminal()
    notice = compiled.CompileNotice(terminal, interval=0.01)
    notice.on_start(LOCK)
    notice.on_start(COMPILE)
    notice.on_end(COMPILE)  # the lock, still held, is what the timer follows
    terminal.wrote.clear()
    assert terminal.wrote.wait(timeout=60), "the timer never wrote"
    notice.on_end(LOCK)
    text = terminal.getvalue()
    assert text.startswith(compiled.COMPILE_NOTICE + "\n")
    assert "\rsqpmpc: compiling ... " in text and text.endswith("\r")  # erased at the end
    after = len(text)
    notice.on_start(LOCK)  # a later hold of the lock, after the first compilation: timed
    terminal.wrote.clear()
    assert terminal.wrote.wait(timeout=60)
    notice.on_end(LOCK)
    assert "compiling" in terminal.getvalue()[after:]
    assert notice.line(61.4) == "\rsqpmpc: compiling ...  61 s"


def test_the_command_line_finds_the_cache_where_numba_keeps_it(tmp_path, monkeypatch):
    from numba.core import caching, config

    from models.falcon import ckernels

    py_func = ckernels.linearize._pyfunc
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(config, "CACHE_DIR", str(tmp_path))
    assert not console._kernels_cached()
    # numba's own locator says where the index of the linearize kernel goes
    locator = caching.UserProvidedCacheLocator(py_func, ckernels.__file__)
    folder = Path(locator.get_cache_path())
    folder.mkdir(parents=True)
    (folder / f"ckernels.linearize-{py_func.__code__.co_firstlineno}.py311.nbi").touch()
    assert console._kernels_cached()


@pytest.mark.parametrize("quiet", [False, True])
def test_a_first_run_says_it_compiles_before_anything_else(quiet, tmp_path, monkeypatch,
                                                           capsys, fresh):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "empty"))  # no cache found there
    argv = ["simulate", "--controller", "bsc", "--steps", "1", "--out", str(tmp_path / "r")]
    assert cli.main(argv + (["--quiet"] if quiet else [])) == 0
    err = capsys.readouterr().err
    if quiet:
        assert compiled.COMPILE_NOTICE not in err
    else:
        assert err.startswith(compiled.COMPILE_NOTICE + "\n")
        assert err.count(compiled.COMPILE_NOTICE) == 1  # the engine's listener stays silent


_CHILD = """
import json, sys
from numba.core import event
from experiments import runs

state = {"commands": 0, "inside": False, "compiled_in_steps": [], "compiled": 0}

class Listener(event.Listener):
    def on_start(self, ev):
        state["compiled"] += 1
        if state["inside"] and state["commands"] > 1:  # command 1 is simulate's warm-up
            state["compiled_in_steps"].append(str(ev.data["dispatcher"]))
    def on_end(self, ev):
        pass

event.register("numba:compile", Listener())
build = runs.build_controller

def timed(*args, **kwargs):
    controller = build(*args, **kwargs)
    command = controller.command
    def counted(t, x):
        state["commands"] += 1
        state["inside"] = True
        try:
            return command(t, x)
        finally:
            state["inside"] = False
    controller.command = counted
    return controller

runs.build_controller = timed
report = {}
for name, options in json.loads(sys.argv[1]).items():
    state.update(commands=0, compiled_in_steps=[])
    runs.run(runs.RunConfig(steps=4, **options))
    report[name] = list(state["compiled_in_steps"])
print(json.dumps({"steps": report, "compiled": state["compiled"]}))
"""


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_from_an_empty_cache_no_timed_step_compiles(tmp_path):
    """Every controller and RTI, in a process whose numba cache starts empty."""
    configs = {"nmpc-rti": {"controller": "nmpc", "rti": True},
               "nmpc": {"controller": "nmpc"}, "bsc": {"controller": "bsc"},
               "dmpc": {"controller": "dmpc", "parallel": True},
               "mdmpc": {"controller": "mdmpc"}, "rdmpc": {"controller": "rdmpc"},
               "exact": {"controller": "mdmpc", "hessian": "exact"},
               "sparse": {"controller": "nmpc", "horizon": 20, "formulation": "sparse"},
               "daqp": {"controller": "nmpc", "backend": "daqp"},
               "daqp-rti": {"controller": "nmpc", "backend": "daqp", "rti": True}}
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "PYTHONPATH": str(ROOT)}
    out = subprocess.run([sys.executable, "-c", _CHILD, json.dumps(configs)], env=env,
                         cwd=ROOT, capture_output=True, text=True, check=True)
    report = json.loads(out.stdout.splitlines()[-1])
    assert report["compiled"] > 10  # the cache was empty: numba compiled
    assert report["steps"] == {name: [] for name in configs}


def test_the_command_line_looks_for_the_cache_before_numpy_or_numba_loads():
    """So that a first run's notice comes at once, not after a second of imports."""
    child = ("import sys\n"
             "import experiments.console as console\n"
             "from experiments.cli import main\n"
             "look = console.announce_first_compile\n"
             "def spy(argv):\n"
             "    print(sorted(m for m in ('numpy', 'numba', 'sqpmpc') if m in sys.modules))\n"
             "    return look(argv)\n"
             "console.announce_first_compile = spy\n"
             "main(['--version'])\n")
    out = subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True,
                         text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert out.stdout.splitlines()[0] == "[]", out.stdout + out.stderr
