"""No option is silently ignored: each one reaches the run, or is refused (exit 2, one line).

Every option of every subcommand is given a value other than its default. For
``simulate`` it is walked against every controller: where the controller reads it, it
reaches the run's configuration; where it does not, the command refuses it. For the
other subcommands, the value reaches the function the subcommand calls.
"""

import argparse

import pytest

from experiments import cli
from experiments.runs import APPLIES_TO, RunConfig
from sqpmpc.controllers import CONTROLLERS

#: The distributed controllers' coordination and network: options of simulate, sweep and bench.
COORDINATION = {"--coordination": "sensitivity", "--passes": "3",
                "--coordination-tolerance": "0.1", "--damping": "0.5", "--latency": "2",
                "--jitter": "1", "--loss": "0.2", "--loss-seed": "4"}
#: A value other than the default for each option ('' for a flag), by subcommand.
SAMPLES = {
    "simulate": {
        "--trajectory": "eight", "--vehicle": "bluerov2", "--steps": "7", "--horizon": "3",
        "--plant-error": "0.1", "--disturbance": "paper", "--disturbance-scale": "2",
        "--initial-state": "0.1,0,0,0,0,0", "--backend": "daqp", **COORDINATION,
        "--diagnose-gap": "",
        "--time-budget": "0.05", "--adapt-horizon": "", "--i-sqp-max": "7", "--delta-i1": "3",
        "--delta-i2": "4", "--apply-late": "", "--parallel": "", "--method": "rk4",
        "--dt": "0.05", "--formulation": "sparse", "--hessian": "exact", "--rti": "",
        "--contraction": "paper", "--clock": "wall",
    },
    "solve": {"--trajectory": "eight", "--time": "1.5", "--state": "0.1,0,0,0,0,0",
              "--horizon": "3", "--backend": "daqp", "--max-sqp-iter": "7",
              "--formulation": "sparse"},
    "paper": {"--out": "elsewhere", "--quick": "", "--quiet": "", "--contraction": "sampled",
              "--clock": "wall"},
    "bench": {"--out": "elsewhere", "--quick": "", "--rti": "", "--contraction": "paper",
              "--clock": "cost", **COORDINATION},
    "sweep": {"--controllers": "nmpc,rdmpc", "--trajectories": "eight", "--horizons": "3",
              "--plant-error": "0.1", "--disturbance-scale": "1", "--backends": "daqp",
              "--seeds": "2", "--seed": "3", "--position-offset": "0.5",
              "--heading-offset": "0.2", "--velocity-offset": "0.1", "--steps": "7",
              "--workers": "1", "--dask": "local", "--save-trajectories": "",
              "--format": "csv", "--rti": "", "--contraction": "paper", "--clock": "wall",
              "--time-budget": "0.05", **COORDINATION},
}
#: Options that shape what a command prints or where it writes, not the run itself.
OUTPUT = {"simulate": {"--out", "--quiet", "--no-plots", "--controller"}, "solve": {"--json"},
          "paper": set(), "bench": set(), "sweep": {"--out", "--quiet", "--no-plots"}}


def _subparsers():
    return next(a for a in cli.build_parser()._actions
                if isinstance(a, argparse._SubParsersAction)).choices


def _argv(option: str, value: str) -> list[str]:
    return [option] + ([value] if value else [])


def test_every_option_of_every_subcommand_has_a_sample():
    for name, parser in _subparsers().items():
        options = {a.option_strings[-1] for a in parser._actions
                   if a.option_strings and not isinstance(a, argparse._HelpAction)}
        assert options == set(SAMPLES[name]) | OUTPUT[name], name


def _simulate_args(controller, option, value):
    extra = ["--disturbance", "paper"] if option == "--disturbance-scale" else []
    argv = ["simulate", "--controller", controller, *_argv(option, value), *extra,
            "--out", "x"]
    return argv, cli.build_parser().parse_args(argv)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_a_simulate_option_reaches_the_run_or_is_refused(controller, capsys):
    default = RunConfig(controller=controller)
    for option, value in SAMPLES["simulate"].items():
        field = option[2:].replace("-", "_")
        argv, args = _simulate_args(controller, option, value)
        if controller in APPLIES_TO.get(field, CONTROLLERS):
            config = cli.simulate_config(args)
            assert getattr(config, field) != getattr(default, field), option
        else:
            assert cli.main(argv) == 2, option
            err = capsys.readouterr().err
            assert f"{option} applies to" in err and err.count("\n") == 1, err


def test_a_disturbance_scale_without_the_disturbance_is_refused(capsys):
    assert cli.main(["simulate", "--disturbance-scale", "2", "--out", "x"]) == 2
    assert "--disturbance paper" in capsys.readouterr().err


class Called:
    """Stands in for a subcommand's study function and records its arguments."""

    def __init__(self, result):
        self.calls, self.result = [], result

    def __call__(self, *args, **kwargs):
        self.calls.append((args, kwargs))
        return self.result


_TARGETS = {
    "solve": ("experiments.single_solve.solve_once",
              {"status": "converged", "message": "", "cost": 1.0, "sqp_iter": 1,
               "solve_wall_ms": 0.1, "U": [[0.0]], "kkt_relative": 0.0, "kkt_tol": 1e-6}),
    "paper": ("experiments.paper.reproduce", []),
    "bench": ("experiments.bench.suite.run_benchmarks", None),
    "sweep": ("experiments.sweep.sweep", []),
}


@pytest.mark.parametrize("command", sorted(_TARGETS))
def test_every_option_of_a_study_reaches_the_function_it_calls(command, monkeypatch,
                                                              tmp_path):
    target, result = _TARGETS[command]
    monkeypatch.chdir(tmp_path)
    base = ["--out", "s"] if command == "sweep" else []
    if command == "sweep":  # every option applies to some run of the base design
        base += ["--controllers", "bsc,nmpc,mdmpc,rdmpc"]

    def call(argv):
        called = Called(result)
        monkeypatch.setattr(target, called)
        assert cli.main([command, *base, *argv]) == 0, argv
        return called.calls

    default = call([])
    for option, value in SAMPLES[command].items():
        assert call(_argv(option, value)) != default, option


def test_the_coordination_options_are_one_decision_on_simulate_sweep_and_bench():
    """Each coordination option parses alike (type, choices, default) on all three."""
    parsers = _subparsers()

    def spec(command):
        return {a.option_strings[-1]: (a.type, a.choices, a.default, a.metavar)
                for a in parsers[command]._actions if a.option_strings[-1] in COORDINATION}

    assert set(spec("simulate")) == set(COORDINATION)
    assert spec("sweep") == spec("simulate") == spec("bench")


@pytest.mark.parametrize("command", ["simulate", "sweep", "bench"])
@pytest.mark.parametrize("option, value, expected", [
    ("--passes", "0", "passes per sampling instant must be an integer >= 1, got 0"),
    ("--loss", "1.5", "loss must be a probability in [0, 1), got 1.5"),
    ("--latency", "-1", "latency (sampling periods) must be an integer >= 0, got -1"),
    ("--damping", "0", "damping must be in (0, 1], got 0.0"),
    ("--coordination-tolerance", "-1", "coordination tolerance (N) must be a finite number"),
    ("--passes", "two", "argument --passes: invalid int value: 'two'"),
])
def test_a_bad_coordination_value_is_one_line_and_exit_2(command, option, value, expected,
                                                          capsys, monkeypatch, tmp_path):
    monkeypatch.setattr("experiments.bench.suite.run_benchmarks", Called(None))
    monkeypatch.setattr("experiments.sweep.sweep", Called([]))
    argv = [command, option, value, "--out", str(tmp_path / "out")]
    if command != "bench":
        argv[1:1] = ["--controllers" if command == "sweep" else "--controller", "dmpc"]
    try:
        code = cli.main(argv)
    except SystemExit as exit_:  # argparse's own refusal of a value of the wrong type
        code = exit_.code
    err = capsys.readouterr().err
    assert code == 2 and expected in err and err.count("\n") == 1, err
