"""The sqpmpc command and its result files."""

import csv
import json

import numpy as np
import pytest

from experiments.cli import main
from experiments.results import trajectory_columns
from models.falcon import FalconVehicle


def test_simulate_writes_the_result_contract(tmp_path, capsys):
    out = tmp_path / "run"
    assert (
        main(
            [
                "simulate",
                "--controller",
                "bsc",
                "--trajectory",
                "eight",
                "--steps",
                "40",
                "--plant-error",
                "0.2",
                "--disturbance",
                "paper",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == ",".join(trajectory_columns(FalconVehicle().channels))
    rows = list(csv.reader(lines[1:]))
    assert len(rows) == 41
    assert all(cell == "" for cell in rows[-1][10:])  # the final state carries no command
    assert float(rows[1][0]) == pytest.approx(0.1)
    summary = json.loads((out / "summary.json").read_text())
    for key in (
        "controller",
        "trajectory",
        "horizon",
        "steps",
        "dt",
        "plant_error",
        "disturbance",
        "initial_state",
        "position_rmse",
        "final_position_error",
        "mean_position_error_last_10s",
        "mean_position_error_final_window",
        "final_window_s",
        "run_shorter_than_window",
        "fallbacks",
        "unsolved_subproblems",
        "max_abs_thrust",
        "solve_wall_ms",
        "sqp_iter_total",
        "qp_iter_total",
        "diverged",
        "version",
    ):
        assert key in summary
    assert summary["horizon"] is None and summary["plant_error"] == 0.2
    assert set(summary["solve_wall_ms"]) == {"mean", "median", "p95", "max"}
    assert (out / "path.png").stat().st_size > 0 and (out / "thrusts.png").exists()
    # Row k holds the command applied on [t, t + delta): the recorded thrusts give the tau column.
    from models.falcon import B

    thr = np.array([[float(c) for c in r[13:17]] for r in rows[:-1]])
    tau = np.array([[float(c) for c in r[10:13]] for r in rows[:-1]])
    np.testing.assert_allclose(thr @ B.T, tau, rtol=1e-12, atol=1e-9)


def test_no_plots_writes_the_same_files_but_the_plots(tmp_path):
    from experiments.results import is_timing

    argv = ["simulate", "--controller", "nmpc", "--steps", "4", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "with")]) == 0
    assert main([*argv, "--no-plots", "--out", str(tmp_path / "without")]) == 0
    written = {p.name for p in (tmp_path / "with").iterdir()}
    assert {p.name for p in (tmp_path / "without").iterdir()} == written - {
        "path.png", "thrusts.png"} and {"path.png", "thrusts.png"} <= written

    def untimed(value):
        if isinstance(value, dict):
            return {k: untimed(v) for k, v in value.items() if not is_timing(k)}
        return [untimed(v) for v in value] if isinstance(value, list) else value

    def files(folder):
        with open(folder / "trajectory.csv") as f:
            rows = list(csv.DictReader(f))
        return untimed([rows, json.loads((folder / "summary.json").read_text())])

    assert files(tmp_path / "without") == files(tmp_path / "with")
    # into a folder with an earlier run's plots: they go, as they no longer show its files
    assert main([*argv, "--no-plots", "--out", str(tmp_path / "with")]) == 0
    assert not {"path.png", "thrusts.png"} & {p.name for p in (tmp_path / "with").iterdir()}


def test_simulate_mpc_records_iterations(tmp_path):
    out = tmp_path / "m"
    assert (
        main(
            [
                "simulate",
                "--no-plots",
                "--controller",
                "mdmpc",
                "--trajectory",
                "sine",
                "--steps",
                "20",
                "--horizon",
                "3",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    summary = json.loads((out / "summary.json").read_text())
    assert summary["horizon"] == 3 and summary["sqp_iter_total"] > 0
    assert set(summary["subproblems"]) == {"surge", "sway", "yaw"}
    assert (out / "subproblems.csv").read_text().startswith("k,surge_solve_wall_ms")


def test_solve_prints_json(capsys):
    assert (
        main(
            [
                "solve",
                "--trajectory",
                "sine",
                "--time",
                "1.0",
                "--state",
                "0.5,0,0,0,0,0",
                "--horizon",
                "5",
                "--json",
            ]
        )
        == 0
    )
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "converged"
    assert np.array(out["U"]).shape == (5, 4) and np.array(out["X"]).shape == (6, 6)
    assert set(out["flops"]) == {"measured", "a_priori"}
    assert len(out["qp_iter"]) == out["sqp_iter"]


@pytest.mark.parametrize(
    "argv, match",
    [
        (["simulate", "--controller", "nope", "--out", "x"], "invalid choice"),
        (["simulate", "--trajectory", "nope", "--out", "x"], "unknown trajectory 'nope'"),
        (["simulate", "--initial-state", "1,2,3", "--out", "x"], "6 finite comma-separated"),
        (["simulate", "--initial-state", "1,2,3,4,5,nan", "--out", "x"], "6 finite"),
        (["simulate", "--steps", "0", "--out", "x"], "steps must be an integer >= 1"),
        (["simulate", "--controller", "nmpc", "--horizon", "0", "--out", "x"], "horizon"),
        (
            ["simulate", "--controller", "nmpc", "--backend", "nosuch", "--out", "x"],
            "not installed",
        ),
        (["simulate", "--plant-error", "-3", "--out", "x"], "greater than -1"),
        # malformed values
        (["simulate", "--steps", "ten", "--out", "x"], "invalid int value: 'ten'"),
        (["simulate", "--dt", "0", "--out", "x"], "dt"),
        (["simulate", "--plant-error", "nan", "--out", "x"], "plant error"),
        (["simulate", "--disturbance-scale", "-1", "--out", "x"], "disturbance scale"),
        (["simulate", "--controller", "rdmpc", "--time-budget", "0", "--out", "x"], "time budget"),
        (["simulate", "--method", "rk45", "--out", "x"], "invalid choice"),
        (["solve", "--time", "inf"], "finite"),
        (["solve", "--trajectory", "circle", "--state", "0,0,0,0,0"], "6 finite comma-separated"),
        (["solve", "--max-sqp-iter", "0"], "max-sqp-iter"),
        (["solve", "--backend", "gurobi"], "installed: osqp"),
        (["solve", "--horizon", "-1"], "horizon"),
    ],
)
def test_bad_input_is_one_line_on_stderr_with_status_2(argv, match, capsys, tmp_path):
    with pytest.raises(SystemExit) as exc:
        raise SystemExit(main(argv))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert match in err and "\n" not in err and "Traceback" not in err


def test_version_is_printed(capsys):
    from sqpmpc import __version__

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"sqpmpc {__version__}"


@pytest.mark.parametrize("suffix", ["", "/sub"])
def test_an_out_that_is_a_file_is_one_line_and_status_2(suffix, tmp_path, capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    rc = main(["simulate", "--controller", "bsc", "--steps", "3", "--out", f"{afile}{suffix}",
               "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "existing file, not a folder" in err
    assert "Traceback" not in err


def test_usage_errors_name_the_program_once(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["no-such-command"])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "(see sqpmpc --help)" in err and "sqpmpc sqpmpc" not in err


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600)])
def test_result_files_respect_the_umask(umask, mode, tmp_path):
    import os

    from experiments.files import atomic_write

    previous = os.umask(umask)
    try:
        atomic_write(tmp_path / "summary.json", "{}")
    finally:
        os.umask(previous)
    assert (tmp_path / "summary.json").stat().st_mode & 0o777 == mode


def test_every_option_has_help_and_shows_its_default_and_no_flag_does():
    import argparse

    from experiments.cli import build_parser

    subcommands = next(a for a in build_parser()._actions
                       if isinstance(a, argparse._SubParsersAction))
    for name, parser in subcommands.choices.items():
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            assert action.help, f"{name} {action.option_strings}: no help"
            shown = "default" in action.help % vars(action)
            if action.nargs == 0:  # a flag: its default is its absence ("default: True" on
                assert not shown, f"{name} {action.option_strings}"  # --no-plots misled)
            elif action.default not in (None, False) and not action.required:
                assert shown, f"{name} {action.option_strings}"


@pytest.mark.parametrize("flag, value, fragment", [("--plant-error", "5", "above 100%"),
                                                   ("--horizon", "500", "implausible")])
def test_an_implausible_run_is_a_one_line_error(flag, value, fragment, tmp_path, capsys):
    rc = main(["simulate", "--controller", "nmpc", flag, value, "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and fragment in err and err.count("\n") == 1


def test_subproblems_csv_holds_each_steps_recorded_statistics(tmp_path):
    import csv

    from experiments.results import subproblems_csv
    from experiments.runs import RunConfig, run

    result = run(RunConfig(controller="mdmpc", trajectory="eight", steps=12,
                           contraction="paper"))
    rows = list(csv.DictReader(subproblems_csv(result).splitlines()))
    assert len(rows) == result.steps
    for row, stats in zip(rows, result.stats, strict=True):
        assert float(row["flops_measured"]) == stats.flops_measured
        assert float(row["flops_a_priori"]) == stats.flops_a_priori
        for sub in stats.subproblems:
            assert int(row[f"{sub.name}_relaxed"]) == int(sub.relaxed)
            assert int(row[f"{sub.name}_sqp_iter"]) == sub.sqp_iter
            assert float(row[f"{sub.name}_solve_wall_ms"]) == sub.solve_ms
            assert row[f"{sub.name}_sqp_status"] == sub.sqp_status.value


@pytest.mark.parametrize("dt", [0.1, 0.05])
def test_summary_json_states_the_runs_sampling_period_and_length(tmp_path, dt):
    out = tmp_path / "run"
    assert main(["simulate", "--no-plots", "--controller", "bsc", "--steps", "7", "--dt", str(dt),
                 "--out", str(out), "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dt"] == dt and summary["steps"] == 7
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert float(lines[-1].split(",")[0]) == pytest.approx(7 * dt)


def test_a_run_shorter_than_the_window_says_so(tmp_path, capsys):
    out = tmp_path / "short"
    assert main(["simulate", "--no-plots", "--controller", "bsc", "--steps", "5", "--out",
                 str(out)]) == 0
    line = capsys.readouterr().out
    assert "over the whole 0.5 s run (under the 10 s window)" in line and "last 10 s" not in line
    summary = json.loads((out / "summary.json").read_text())
    assert summary["run_shorter_than_window"] and summary["final_window_s"] == 0.5
    assert summary["mean_position_error_last_10s"] is None
    assert summary["mean_position_error_final_window"] > 0.3  # x(0) is 0.5 m off


def test_a_run_of_10_s_reports_its_last_10_s(tmp_path, capsys):
    assert main(["simulate", "--no-plots", "--controller", "bsc", "--steps", "100", "--out",
                 str(tmp_path)]) == 0
    assert "mean error over the last 10 s" in capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert not summary["run_shorter_than_window"]
    assert summary["mean_position_error_last_10s"] == summary["mean_position_error_final_window"]


def test_the_summary_counts_fallbacks_by_reason_and_the_subproblems_never_solved(tmp_path,
                                                                                 capsys):
    from experiments.results import summarize, unsolved_subproblems
    from experiments.runs import RunConfig, run
    from sqpmpc.controllers.status import Fallback

    # on the cost clock 0.1 ms is below what one subproblem's solve is charged
    argv = ["simulate", "--no-plots", "--controller", "rdmpc", "--time-budget", "0.0001",
            "--steps", "12",
            "--out", str(tmp_path)]
    assert main(argv) == 0
    line = capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    fallbacks, unsolved = summary["fallbacks"], summary["unsolved_subproblems"]
    assert sum(fallbacks.values()) == 12 and set(unsolved) == {"deadline"}
    assert f"12 of 12 steps fell back to the safe command ({fallbacks['time_budget']} " \
           "time_budget" in line
    assert f"{unsolved['deadline']} subproblems never solved ({unsolved['deadline']} deadline)" \
        in line
    # the counts are those of the steps' own records
    result = run(RunConfig(controller="rdmpc", time_budget=1e-4, steps=12))
    never = [sub for s in result.stats for sub in s.subproblems
             if isinstance(sub.sqp_status, Fallback)]
    assert unsolved_subproblems(result) == {"deadline": len(never)} and never
    assert summarize(result)["fallbacks"] == fallbacks


def test_a_run_that_falls_back_nowhere_says_so(tmp_path, capsys):
    assert main(["simulate", "--no-plots", "--controller", "nmpc", "--steps", "3", "--out",
                 str(tmp_path)]) == 0
    assert "; no step fell back -> " in capsys.readouterr().out


def test_help_opens_with_what_the_tool_does(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    description = text.split("\n\n")[1]
    assert description.startswith("Nonlinear model predictive control of an autonomous "
                                   "underwater vehicle")
    assert "``" not in text and ":func:" not in text  # no reStructuredText


def test_an_unknown_controller_lists_every_choice(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--controller", "lqr", "--out", "x"])
    err = capsys.readouterr().err
    assert all(name in err for name in ("bsc", "nmpc", "dmpc", "mdmpc", "rdmpc"))


def test_an_unknown_vehicle_lists_every_form(capsys):
    assert main(["simulate", "--vehicle", "nautilus", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert all(form in err for form in ("falcon", "bluerov2", "module:Class"))


def test_solve_states_the_residual_its_test_compared(capsys):
    from sqpmpc.sqp import SQPSettings

    assert main(["solve", "--horizon", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    # the KKT test is relative to max(1, |cost|): the residual it compared is that ratio
    assert out["kkt_relative"] == pytest.approx(out["kkt"] / max(1.0, abs(out["cost"])))
    assert out["kkt_tol"] == SQPSettings().kkt_tol
    if out["status"] == "converged":
        assert out["kkt_relative"] <= out["kkt_tol"] < out["kkt"]
    assert main(["solve", "--horizon", "10"]) == 0
    assert f"relative to max(1, cost): {out['kkt_relative']:.2e}" in capsys.readouterr().out
