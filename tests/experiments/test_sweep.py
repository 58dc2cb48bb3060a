"""Sweeps: the process pool and a dask cluster agree, reruns resume, failures are rows."""

import dataclasses
import json
import socket

import numpy as np
import pytest

from experiments.cli import main
from experiments.results import FINAL_WINDOW
from experiments.sweep import (
    ROWS_FILE,
    TIMING_COLUMNS,
    SweepDesign,
    SweepRow,
    columns,
    load_rows,
    read_table,
    sweep,
)
from models.falcon import FALCON, TAU_MAX, Backstepping, FalconReference, FalconVehicle, step
from models.falcon.backstepping import reference_bounds, theorem3_condition
from models.trajectories import Sinusoid, trajectory_by_name
from sqpmpc.controllers import BacksteppingController
from sqpmpc.errors import InvalidParameterError, UnknownNameError
from sqpmpc.simulation import simulate

SMALL = SweepDesign(
    controllers=("bsc", "mdmpc"), trajectories=("sine",), seeds=2, steps=20, plant_errors=(0.2,)
)
#: rDMPC on a budget that binds on its (default) cost clock: its decisions read the clock.
BINDING_RDMPC = SweepDesign(controllers=("rdmpc",), trajectories=("eight",), seeds=2, steps=30,
                            time_budget=2e-4)


def _without_timing(rows):
    """Rows (SweepRow, or columns read back) under their columns, timing columns left out."""
    return [{k: v for k, v in (columns(r) if isinstance(r, SweepRow) else r).items()
             if k not in TIMING_COLUMNS} for r in rows]


class Recorded:
    """A Progress that records every call."""

    def __init__(self):
        self.calls = []

    def phase(self, name, total, done=0):
        self.calls.append((name, total, done))

    def advance(self, n=1):
        self.calls.append(n)


def _lines(out):
    return (out / ROWS_FILE).read_text().splitlines()


def _localhost_sockets() -> bool:
    try:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _localhost_sockets(), reason="a LocalCluster needs localhost sockets")
@pytest.mark.timeout(180)  # a cluster that never answers is a failure, not a hang
def test_a_process_pool_and_a_local_dask_cluster_give_a_serial_sweeps_rows(tmp_path):
    pytest.importorskip("distributed")
    design = dataclasses.replace(SMALL, controllers=("bsc", "mdmpc", "rdmpc"), time_budget=2e-4)
    pool = sweep(design, tmp_path / "pool", workers=2, plots=False)
    cluster = sweep(design, tmp_path / "dask", workers=2, dask="local", plots=False)
    serial = sweep(design, tmp_path / "serial", workers=1, plots=False)  # in this process
    assert len(pool) == 6 and not any(r.error for r in pool)
    assert _without_timing(pool) == _without_timing(cluster) == _without_timing(serial)
    assert _without_timing(read_table(tmp_path / "pool")) == _without_timing(pool)


def _connect_timeout():
    """In a pool's worker: the value of a module constant there."""
    from experiments.sweep import execution

    return execution.CONNECT_TIMEOUT


def test_a_pools_workers_start_from_a_fresh_import_not_a_copy_of_this_process(monkeypatch):
    import os
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_all_start_methods

    from experiments.sweep import execution
    from tests.experiments.pool_probe import preloaded_and_parent

    monkeypatch.setattr(execution, "CONNECT_TIMEOUT", "changed in the parent")
    context = execution._clean_start()
    forkserver = "forkserver" in get_all_start_methods()  # Linux and macOS
    assert context.get_start_method() == ("forkserver" if forkserver else "spawn")
    parents = set()
    for _ in range(2):  # a later pool forks from the same server: still the import's value
        with ProcessPoolExecutor(1, mp_context=context) as pool:
            preloaded, parent = pool.submit(preloaded_and_parent).result()  # before the next
            assert pool.submit(_connect_timeout).result() == "10s"  # (which imports the sweep)
        assert preloaded == forkserver  # the server imported the sweep before any task
        parents.add(parent)
    if forkserver:  # both pools' workers are children of one server, not of this process
        assert len(parents) == 1 and os.getpid() not in parents
    monkeypatch.setattr(execution, "get_all_start_methods", lambda: ["spawn"])
    assert execution._clean_start().get_start_method() == "spawn"  # where forkserver is not


def test_two_sweeps_with_rdmpc_on_a_binding_budget_give_identical_rows(tmp_path):
    first = sweep(BINDING_RDMPC, tmp_path / "a", workers=1, plots=False)
    second = sweep(BINDING_RDMPC, tmp_path / "b", workers=1, plots=False)
    assert _without_timing(first) == _without_timing(second)
    # the budget bound: every run has steps that the clock made fall back
    assert all(set(r.outcome.fallback_reasons) & {"deadline", "time_budget"} for r in first)


def test_rows_carry_inputs_and_metrics_and_seeds_share_offsets(tmp_path):
    rows = sweep(SMALL, tmp_path, workers=1, plots=False, save_trajectories=True)
    for row in rows:  # per-run trajectories on request
        lines = (tmp_path / "runs" / row.run_id / "trajectory.csv").read_text().splitlines()
        assert len(lines) == SMALL.steps + 2  # header, then t_0 .. t_K
    by_seed = {}
    for r in map(columns, rows):
        offset = tuple(r[f"offset_{n}"] for n in ("x", "y", "psi", "u", "v", "r"))
        by_seed.setdefault(r["seed"], set()).add(offset)
        # judged before SafeCommand's clip: BSC saturates by design, the MPCs never exceed
        assert r["controller"] == "bsc" or r["max_preclip_excess"] <= 1e-6
        assert np.isfinite(r["position_rmse"])
        assert r["converged"] == (r["final_error"] < 0.05)
    assert all(len(offsets) == 1 for offsets in by_seed.values()), "controllers share x(0)"
    assert len({next(iter(o)) for o in by_seed.values()}) == SMALL.seeds
    assert {r.run.horizon for r in rows if r.controller == "bsc"} == {0}


def test_rerun_skips_finished_runs_and_runs_only_the_new_ones(tmp_path):
    sweep(SMALL, tmp_path, workers=1, plots=False)
    assert len(_lines(tmp_path)) == 4
    again = sweep(SMALL, tmp_path, workers=1, plots=False)
    assert len(_lines(tmp_path)) == 4 and len(again) == 4
    bigger = SweepDesign(**{**SMALL.__dict__, "seeds": 3})
    progress = Recorded()
    rows = sweep(bigger, tmp_path, workers=1, plots=False, progress=progress)
    assert len(_lines(tmp_path)) == 6 and len(rows) == 6
    # the kernels of the two set-ups, the runs (four finished before, each new one), the table
    assert progress.calls == [("kernels", 2, 0), 1, 1, ("runs", 6, 4), 1, 1, ("table", 1, 0), 1]


def test_a_torn_last_line_is_ignored_and_that_run_redone(tmp_path):
    sweep(SMALL, tmp_path, workers=1, plots=False)
    lines = _lines(tmp_path)
    (tmp_path / ROWS_FILE).write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:25])
    assert len(load_rows(tmp_path)) == 3
    rows = sweep(SMALL, tmp_path, workers=1, plots=False)
    assert len(rows) == 4 and len(load_rows(tmp_path)) == 4


def test_a_failing_run_is_recorded_with_its_error_and_the_sweep_goes_on(tmp_path):
    # Backends are a property of the worker, so an unknown one fails that run only.
    design = SweepDesign(controllers=("mdmpc",), backends=("osqp", "no-such-solver"), steps=10)
    rows = sweep(design, tmp_path, workers=2, fmt="csv")
    failed = [r for r in rows if r.error]
    assert len(rows) == 2 and len(failed) == 1
    assert failed[0].run.backend == "no-such-solver" and "UnknownNameError" in failed[0].error
    assert failed[0].traceback.startswith("Traceback (most recent call last)")
    assert "UnknownNameError" in failed[0].traceback and failed[0].outcome is None
    assert not any(r.traceback for r in rows if not r.error)
    ok = next(r for r in rows if not r.error)
    assert np.isfinite(ok.outcome.position_rmse)
    assert (tmp_path / "results.csv").exists()
    # the three figures docs/sweep-2026-12-14.md shows, under their names
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "region_of_attraction.png", "success_vs_plant_error.png", "theorem3.png"]


def test_no_figure_left_in_a_sweeps_folder_shows_other_rows_than_its_table(tmp_path):
    from experiments.sweep.table import FIGURES

    def earlier_figures(out):
        out.mkdir()
        for name in (*FIGURES, "mine"):  # a file of the user's own stays
            (out / f"{name}.png").write_bytes(b"an earlier sweep's figure")

    earlier_figures(tmp_path / "no-plots")
    sweep(SMALL, tmp_path / "no-plots", workers=1, plots=False)
    assert sorted(p.name for p in (tmp_path / "no-plots").glob("*.png")) == ["mine.png"]
    earlier_figures(tmp_path / "all-raised")  # plots on, but nothing to draw
    all_raise = SweepDesign(controllers=("mdmpc",), backends=("no-such-solver",), steps=5)
    rows = sweep(all_raise, tmp_path / "all-raised", workers=1)
    assert rows and all(r.error for r in rows)
    assert sorted(p.name for p in (tmp_path / "all-raised").glob("*.png")) == ["mine.png"]


def test_cli_example_gives_one_row_per_run(tmp_path, capsys):
    out = tmp_path / "cli"
    assert (
        main(
            [
                "sweep",
                "--controllers",
                "bsc,mdmpc",
                "--trajectories",
                "sine,eight",
                "--seeds",
                "3",
                "--plant-error",
                "0.2",
                "--steps",
                "15",
                "--workers",
                "2",
                "--out",
                str(out),
                "--quiet",
            ]
        )
        == 0
    )
    rows = read_table(out)
    assert len(rows) == 12
    assert json.loads((out / "design.json").read_text())["seeds"] == 3


@pytest.mark.timeout(180)
def test_an_unreachable_scheduler_is_one_line_with_status_2(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    monkeypatch.setattr("experiments.sweep.execution.CONNECT_TIMEOUT", "1s")
    argv = [
        "sweep",
        "--controllers",
        "bsc",
        "--steps",
        "5",
        "--dask",
        "tcp://127.0.0.1:9",
        "--out",
        str(tmp_path),
        "--quiet",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "cannot reach a dask scheduler" in err and "\n" not in err


@pytest.mark.parametrize(
    "changes, error, fragment",
    [
        ({"controllers": ("lqr",)}, UnknownNameError, "'lqr'"),
        ({"trajectories": ("spiral",)}, UnknownNameError, "'spiral'"),
        ({"plant_errors": (0.8,)}, InvalidParameterError, "[0, 0.5]"),
        ({"seeds": 0}, InvalidParameterError, "seeds"),
        ({"horizons": ()}, InvalidParameterError, "empty"),
        ({"heading_offset": -0.1}, InvalidParameterError, "heading offset must be"),
        ({"steps": 0}, InvalidParameterError, "steps"),
        ({"coordination": "admm"}, UnknownNameError, "'admm'"),
        ({"passes": 0}, InvalidParameterError, "passes per sampling instant"),
        ({"loss": 1.0}, InvalidParameterError, "loss must be a probability in [0, 1)"),
        ({"jitter": -1}, InvalidParameterError, "jitter (sampling periods)"),
    ],
)
def test_bad_designs_are_rejected(changes, error, fragment):
    from tests.engine.test_validation import says

    with pytest.raises(error) as exc:
        SweepDesign(**changes)
    assert says(str(exc.value), fragment), str(exc.value)


def test_a_design_without_offsets_starts_every_run_on_the_reference():
    design = SweepDesign(position_offset=0.0, heading_offset=0.0, velocity_offset=0.0)
    assert all(not any(run.offset) for run in design.runs())


def test_where_theorem_3_condition_holds_the_law_stays_within_tau_max():
    # (26) is very conservative: it holds only for a slow reference and a small offset.
    reference = FalconReference(Sinusoid(speed=0.05, amplitude=0.05, frequency=0.1), FALCON, 32)
    law = Backstepping(reference)
    bounds = reference_bounds(reference, 30.0)
    x0 = reference.states(0.0)[0] + np.array([0.02, -0.02, 0, 0, 0, 0])
    condition = theorem3_condition(law, x0, TAU_MAX, bounds)
    assert condition.holds
    far = theorem3_condition(law, x0 + np.array([0.5, 0, 0, 0, 0, 0]), TAU_MAX, bounds)
    assert far.chi_norm > condition.chi_norm and far.lhs > condition.lhs
    result = simulate(
        lambda x, tau: step(x, tau),
        BacksteppingController(FalconVehicle(), law),
        reference,
        x0,
        300,
        0.1,
        channels=FalconVehicle().channels,
    )
    h = np.array([law.law(t, x) for t, x in zip(result.t, result.x, strict=True)])
    assert np.max(np.abs(h)) <= TAU_MAX


def test_a_sweep_killed_mid_run_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path):
    """SIGKILL to the sweep's process group mid-run; the rerun completes it, row for row."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    # 24 runs written one by one: a window of seconds in which to kill it mid-run
    # rDMPC on a budget that binds: its rows repeat only because its clock is the cost clock
    args = ["sweep", "--controllers", "bsc,nmpc,rdmpc", "--trajectories", "sine,eight",
            "--seeds", "4", "--steps", "60", "--time-budget", "0.0002", "--workers", "1",
            "--format", "csv", "--quiet", "--no-plots"]
    full, killed = tmp_path / "full", tmp_path / "killed"
    assert main([*args, "--out", str(full)]) == 0
    command = [sys.executable, "-m", "experiments.cli", *args, "--out", str(killed)]
    root = Path(__file__).resolve().parents[2]
    child = subprocess.Popen(command, cwd=root, start_new_session=True,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and child.poll() is None:
        rows = killed / ROWS_FILE
        if rows.exists() and len(rows.read_text().splitlines()) >= 2:
            break
        time.sleep(0.01)
    assert child.poll() is None, "the sweep finished before it could be killed"
    os.killpg(child.pid, signal.SIGKILL)
    child.wait()
    interrupted = load_rows(killed)
    assert 2 <= len(interrupted) < len(load_rows(full))  # killed mid-run, rows kept
    assert subprocess.run(command, cwd=root, capture_output=True).returncode == 0
    resumed, reference = load_rows(killed), load_rows(full)
    assert resumed.keys() == reference.keys()
    for run_id, row in reference.items():
        assert _without_timing([resumed[run_id]]) == _without_timing([row]), run_id
    # no torn file: every line parses, and the table has one row a run
    assert all(json.loads(line) for line in _lines(killed))
    assert len(read_table(killed)) == len(reference)
    assert not list(full.glob("*.png")) and not list(killed.glob("*.png"))  # --no-plots


@pytest.mark.parametrize(
    "largest",
    [{"X_udot": -2000.0}, {"Y_vdot": -2000.0}, {"N_rdot": -2000.0}, {"X_u": 900.0},
     {"Y_v": 900.0}, {"N_r": 900.0}, {"D_u": 4000.0}, {"D_v": 4000.0}, {"D_r": 4000.0}],
)
def test_theorem_3_condition_is_the_quadratic_in_chi_norm_that_26_expands_to(largest):
    # (26) multiplied out: lhs = a0 + a1 X + a2 X^2 with the coefficients below, in the
    # largest inertia m, linear damping d1, quadratic damping d2, gains k_p, k_d and the
    # reference bounds eta_d1, eta_d2. Each case makes another parameter the largest, and
    # the gains are distinct, so a parameter or a gain left out or misplaced shows.
    parameters = dataclasses.replace(FALCON, **largest)
    reference = FalconReference(
        Sinusoid(speed=0.05, amplitude=0.05, frequency=0.1), parameters, 32
    )
    law = Backstepping(reference, parameters,
                       K_p=np.diag([1.0, 2.0, 3.0]), K_d=np.diag([4.0, 0.5, 1.0]))
    P = law.parameters
    m = max(P.m - P.X_udot, P.m - P.Y_vdot, P.I_z - P.N_rdot)
    d1, d2 = max(P.X_u, P.Y_v, P.N_r), max(P.D_u, P.D_v, P.D_r)
    k_p, k_d, e1, e2, r2 = 3.0, 4.0, 0.3, 0.05, np.sqrt(2.0)
    a0 = r2 * m * e2 + 6 * m * e1**2 + r2 * d1 * e1 + 2 * d2 * e1**2
    a1 = 2 * r2 * m + 18 * m * e1 + r2 * d1 + 6 * d2 * e1 + r2 * (k_p + k_d)
    a2 = 12 * m + 4 * d2
    on_reference = reference.states(0.0)[0]
    assert theorem3_condition(law, on_reference, TAU_MAX, (e1, e2)).lhs == pytest.approx(a0)
    offsets = np.random.default_rng(3).normal(scale=0.3, size=(4, 6))
    for offset in offsets:
        condition = theorem3_condition(law, on_reference + offset, TAU_MAX, (e1, e2))
        X = condition.chi_norm
        assert X > 0.05
        assert condition.lhs == pytest.approx(a0 + a1 * X + a2 * X**2, rel=1e-12)
        assert condition.holds == (condition.lhs < TAU_MAX)


@pytest.mark.parametrize("duration", [1.5, 20.0])
def test_reference_bounds_are_the_largest_speed_and_acceleration_along_the_reference(duration):
    # A sinusoid's bounds, read off a finer grid by finite differences of the positions.
    # Its speed peaks at t = 0 s and its acceleration at t = 1.25 s, between whole seconds.
    reference = FalconReference(Sinusoid(speed=0.2, amplitude=1.0, frequency=0.2), FALCON, 32)
    e1, e2 = reference_bounds(reference, duration)
    dt = 1e-3
    eta = reference.augment(np.arange(-dt, duration + 2 * dt, dt))["x_d"][:, :3]
    eta_dot = np.diff(eta, axis=0) / dt
    eta_ddot = np.diff(eta, n=2, axis=0) / dt**2
    assert e1 == pytest.approx(np.max(np.linalg.norm(eta_dot, axis=1)), rel=1e-3)
    assert e2 == pytest.approx(np.max(np.linalg.norm(eta_ddot, axis=1)), rel=1e-3)


@pytest.mark.parametrize("controller, scale, contraction", [
    ("mdmpc", 3.0, "paper"), ("rdmpc", 0.5, "sampled"), ("nmpc", 0.0, "paper")])
def test_a_sweep_run_becomes_the_closed_loop_it_names(controller, scale, contraction):
    from experiments.sweep import SweepRun, run_config

    spec = SweepRun(controller, "eight", 7, 0.2, scale, "osqp", 1, (0.1, 0, 0, 0, 0, 0), 40,
                    contraction=contraction)
    config = run_config(spec, np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0]))
    assert (config.controller, config.trajectory, config.horizon, config.steps) == (
        controller, "eight", 7, 40)
    assert config.plant_error == 0.2 and config.initial_state == (1.0, 2.0, 0.3, 0.0, 0.0, 0.0)
    if scale > 0:  # the paper's disturbance at the run's scale
        assert (config.disturbance, config.disturbance_scale) == ("paper", scale)
    else:
        assert config.disturbance == "none"
    if controller in ("mdmpc", "rdmpc"):
        assert config.contraction == contraction


def test_the_papers_disturbance_is_section_5_3s_at_any_scale():
    from experiments.runs import CyclicDisturbance

    assert CyclicDisturbance().scale == 1.0  # the paper's amplitudes by default
    for scale in (1.0, 2.5):
        w = CyclicDisturbance(scale)
        for t in (0.0, 0.7, 3.1, 12.0):
            expected = scale * np.array([20 * np.sin(t), 30 * np.cos(0.5 * t),
                                         20 * np.sin(0.2 * t)])
            np.testing.assert_allclose(w(t), expected, rtol=1e-15, atol=1e-12)


def test_a_rows_inputs_are_its_runs_under_their_own_names():
    from experiments.sweep import SweepRun, execute

    spec = SweepRun("nmpc", "sine", 4, 0.1, 0.5, "clarabel", 3, (0.1, -0.2, 0.05, 0, 0, 0.01), 3)
    found = execute(spec)
    assert not found.error
    row = columns(found)
    for name in ("run_id", "controller", "trajectory", "horizon", "plant_error",
                 "disturbance_scale", "backend", "seed", "steps"):
        assert row[name] == getattr(spec, name), name
    # the last third of a short run, at most FINAL_WINDOW (s)
    assert row["final_window_s"] == pytest.approx(min(FINAL_WINDOW, spec.steps * 0.1 / 3))
    assert row["wall_s"] > 0.0  # s, measured
    assert [row[f"offset_{n}"] for n in ("x", "y", "psi", "u", "v", "r")] == list(spec.offset)
    failed = execute(dataclasses.replace(spec, backend="no-such-solver"))  # in this process
    assert "UnknownNameError" in failed.error and "UnknownNameError" in failed.traceback


@pytest.mark.filterwarnings("ignore:overflow encountered")  # the error norms: inf, rightly
def test_a_run_whose_plant_state_overflows_is_a_row_marked_interrupted():
    from experiments.sweep import SweepRun, execute

    # a disturbance of 1e300 N drives the plant's state to inf within a step or two
    spec = SweepRun("bsc", "sine", 0, 0.0, 1e300, "", 0, (0.0,) * 6, 20)
    row = execute(spec)
    assert not row.error and row.outcome.interrupted and not row.converged


def test_without_pyarrow_auto_writes_csv_and_parquet_says_what_to_install(tmp_path, monkeypatch):
    import sys

    from experiments.sweep import COLUMNS, SweepRun, write_table

    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow raises ImportError
    runs = [SweepRun("bsc", "sine", 0, 0.0, 0.0, "", k, (0.5 * k,) * 6, 3) for k in range(2)]
    rows = [SweepRow(run, error="ValueError: no run") for run in runs]
    assert write_table(rows, tmp_path) == tmp_path / "results.csv"
    lines = (tmp_path / "results.csv").read_text().splitlines()
    assert lines[0] == ",".join(COLUMNS) and len(lines) == 3
    # read back under the same columns and types; unmeasured numbers are None
    assert read_table(tmp_path) == [columns(r) for r in rows]
    assert read_table(tmp_path)[1]["offset_psi"] == 0.5 and read_table(tmp_path)[1]["seed"] == 1
    with pytest.raises(InvalidParameterError) as exc:
        write_table(rows, tmp_path, fmt="parquet")
    assert "parquet output needs pyarrow" in str(exc.value) and "--format csv" in str(exc.value)


def test_rows_hold_numpy_scalars_as_plain_json_numbers():
    from experiments.sweep.journal import _json_default

    row = {"a": np.float32(0.5), "b": np.int64(3), "c": np.bool_(True)}
    assert json.loads(json.dumps(row, default=_json_default)) == {"a": 0.5, "b": 3, "c": True}
    with pytest.raises(TypeError, match="cannot serialize object"):
        json.dumps({"d": object()}, default=_json_default)


def test_a_rows_metrics_are_its_runs_summary_and_an_interrupted_run_is_no_row(monkeypatch):
    import experiments.sweep.execution as sweep_module
    from experiments.results import summarize
    from experiments.sweep import SweepRun, execute

    runs = []
    real_run = sweep_module.run

    def recorded(config):
        runs.append(real_run(config))
        return runs[-1]

    monkeypatch.setattr(sweep_module, "run", recorded)
    found = execute(SweepRun("nmpc", "sine", 4, 0.1, 0.5, "osqp", 3, (0.1, -0.2, 0, 0, 0, 0), 6))
    summary = summarize(runs[-1])
    assert not found.error
    row = columns(found)
    assert (row["position_rmse"], row["max_thrust"], row["clipped_steps"]) == (
        summary["position_rmse"], summary["max_abs_thrust"], summary["clipped_steps"])
    wall = summary["solve_wall_ms"]
    assert (row["solve_wall_ms_median"], row["solve_wall_ms_p95"], row["solve_wall_ms_max"]) == (
        wall["median"], wall["p95"], wall["max"])
    assert row["fallbacks"] == sum(summary["fallbacks"].values())
    assert json.loads(row["fallback_reasons"]) == summary["fallbacks"]
    assert row["relaxed_steps"] == summary["relaxed_steps"] and row["interrupted"] is False
    # Ctrl-C inside a run: no row (a rerun redoes it), the interrupt goes on up
    monkeypatch.setattr(sweep_module, "run", lambda config: dataclasses.replace(
        real_run(config), stop_reason="keyboard_interrupt"))
    with pytest.raises(KeyboardInterrupt):
        execute(SweepRun("bsc", "sine", 0, 0.0, 0.0, "", 0, (0.0,) * 6, 3))


def test_a_row_read_back_from_its_columns_is_the_row_itself():
    """A journal line (the row's columns) gives back the row, whatever its wall clock."""
    from experiments.sweep import SweepRun, execute
    from experiments.sweep.table import row_of

    run = SweepRun("nmpc", "sine", 4, 0.1, 0.5, "osqp", 3, (0.1, -0.2, 0, 0, 0, 0), 6)
    measured = execute(run)
    failed = SweepRow(run, None, None, "BackendError: no solver", "Traceback ...", 0.0)
    for row in (measured, failed, dataclasses.replace(measured, wall_s=0.0)):
        assert row_of(json.loads(json.dumps(columns(row))), run) == row


def test_an_unknown_results_format_is_refused_before_any_run(tmp_path):
    with pytest.raises(UnknownNameError, match="unknown results format 'xml'; expected one of: "
                                               "auto, parquet, csv"):
        sweep(SMALL, tmp_path, workers=1, fmt="xml", plots=False)
    assert not (tmp_path / ROWS_FILE).exists()


def test_theorem_3_is_evaluated_with_the_reference_bounds_over_the_runs_window():
    """A reference that speeds up: over 200 steps of 0.1 s its speed peaks at 1.2 m/s."""
    from experiments.sweep.theorem3 import theorem3_on

    x_d0, condition = theorem3_on("tests.problems:Accelerating", 200)
    reference = FalconReference(trajectory_by_name("tests.problems:Accelerating"), FALCON, 21.0)
    law = Backstepping(reference, FALCON)
    x0 = x_d0 + np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.0])
    expected = theorem3_condition(law, x0, TAU_MAX, (1.2, 0.01))  # max speed, acceleration
    assert condition(x0).lhs == pytest.approx(expected.lhs, rel=1e-4)


def test_run_ids_are_those_of_earlier_versions_so_old_sweeps_resume():
    # ids written by sqpmpc 0.1.0's experiments/sweep.py for these two designs
    assert [s.run_id for s in SMALL.runs()] == [
        "fa852893d6ab4e1f", "d3595cf96836a2b1", "8b3397cd90d23c44", "fe7abfdeb1a992f8"]
    options = SweepDesign(controllers=("nmpc", "rdmpc"), trajectories=("eight",), steps=30,
                          rti=True, contraction="paper", clock="wall", time_budget=2e-4,
                          horizons=(5, 8))
    assert [s.run_id for s in options.runs()] == [
        "4dc98b82c08ada92", "6897c82fd2346ea1", "1f087d566831baf0", "575d7a37609920e7"]


def test_a_sweep_folder_written_by_an_earlier_version_resumes_without_running(tmp_path):
    """tests/data/sweep-0.1.0: rows.jsonl of a bsc run, an mDMPC run and one that raised."""
    import shutil
    from pathlib import Path

    old = Path(__file__).parents[1] / "data" / "sweep-0.1.0"
    shutil.copytree(old, tmp_path, dirs_exist_ok=True)
    design = SweepDesign(controllers=("bsc", "mdmpc"), backends=("osqp", "no-such-solver"),
                         seeds=1, steps=5)
    progress = Recorded()
    rows = sweep(design, tmp_path, workers=1, plots=False, fmt="csv", progress=progress)
    assert ("runs", 3, 3) in progress.calls and "kernels" not in str(progress.calls)
    assert _lines(tmp_path) == (old / ROWS_FILE).read_text().splitlines()  # nothing appended
    written = [json.loads(line) for line in _lines(tmp_path)]
    for row, before in zip(rows, written, strict=True):
        now = columns(row)
        # every column the old version wrote reads back unchanged
        assert {k: now[k] for k in before} == {k: v for k, v in before.items()}, row.run_id
    assert [bool(r.error) for r in rows] == [False, False, True]
    assert rows[2].outcome is None and rows[1].outcome.unsolved_subproblems is None


def test_a_sweep_reports_each_phase_with_its_size(tmp_path):
    design = SweepDesign(controllers=("bsc",), seeds=3, steps=5)
    progress = Recorded()
    sweep(design, tmp_path, workers=1, progress=progress)
    phases = [c for c in progress.calls if isinstance(c, tuple)]
    assert phases == [("kernels", 1, 0), ("runs", 3, 0), ("table", 1, 0), ("plots", 3, 0)]
    # each phase advances to its total
    ticks, current = {}, None
    for c in progress.calls:
        if isinstance(c, tuple):
            current = c[0]
        else:
            ticks[current] = ticks.get(current, 0) + c
    assert ticks == {"kernels": 1, "runs": 3, "table": 1, "plots": 3}


def test_runs_go_in_the_order_of_their_ids_whatever_the_grid(tmp_path, monkeypatch):
    import experiments.sweep.runner as runner

    order = []

    def recorded(specs, workers, trajectory_dir):
        order.extend(s.run_id for s in specs)
        from experiments.sweep.execution import local

        return local(specs, workers, trajectory_dir)

    monkeypatch.setattr(runner, "local", recorded)
    design = SweepDesign(controllers=("bsc",), trajectories=("sine", "eight"), seeds=3, steps=3)
    rows = sweep(design, tmp_path, workers=1, plots=False)
    assert order == sorted(s.run_id for s in design.runs())
    assert [r.run_id for r in rows] == [s.run_id for s in design.runs()]  # the table: design order


@pytest.mark.parametrize("argv, fragment", [
    (["--controllers", "bsc,mdmpc", "--rti"], "--rti applies to nmpc only"),
    (["--controllers", "bsc,nmpc", "--contraction", "paper"], "--contraction applies to mdmpc"),
    (["--controllers", "nmpc", "--clock", "wall"], "--clock applies to rdmpc only"),
    (["--controllers", "mdmpc", "--time-budget", "0.01"], "--time-budget applies to rdmpc"),
    (["--controllers", "bsc", "--horizons", "3,5"], "--horizons applies to nmpc"),
    (["--controllers", "bsc", "--backends", "daqp"], "--backends applies to nmpc"),
])
def test_a_sweep_option_no_run_reads_is_refused(argv, fragment, tmp_path, capsys):
    assert main(["sweep", *argv, "--steps", "3", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1 and not (tmp_path / "s").exists()


def test_phase_bars_show_each_phase_and_close_it_at_its_last_unit():
    import io

    from experiments.sweep.progress import PhaseBars

    stream = io.StringIO()
    with PhaseBars(file=stream) as bars:
        bars.phase("runs", 4, done=3)  # three finished before: the rate counts the fourth
        bars.advance()
        assert bars._bar is None  # closed at its last unit
        bars.phase("plots", 3)
        bars.advance(2)
    text = stream.getvalue()
    assert "sweep: runs: 100%" in text and "4/4" in text and "sweep: plots" in text
    assert "2/3" in text
