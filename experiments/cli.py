"""The ``sqpmpc`` command: the one place that wires the engine, the models and the studies.

It imports the engine only after :func:`experiments.console.announce_first_compile`.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .arguments import EXIT_USAGE, Parser, comma_list, vector

#: What ``sqpmpc --help`` opens with.
DESCRIPTION = (
    "Nonlinear model predictive control of an autonomous underwater vehicle on an SQP engine "
    "of its own: simulate a closed loop (backstepping, centralized NMPC, or the distributed "
    "DMPC, mDMPC and rDMPC), solve one NMPC problem, reproduce Shen & Shi (Automatica "
    "2020), benchmark the engine, or sweep a grid of runs.")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from experiments.runs import DISTURBANCES, RunConfig
    from sqpmpc.controllers import CONTROLLERS
    from sqpmpc.controllers.distributed import CONTRACTIONS
    from sqpmpc.iteration_qp import FORMULATIONS
    from sqpmpc.sqp import HESSIANS

    d = RunConfig()
    p.add_argument("--trajectory", default=d.trajectory,
                   help="sine (Case I), eight (Case II), circle, spline, or module:Class of your "
                        "own PlanarTrajectory (default: %(default)s)")
    p.add_argument("--vehicle", default=d.vehicle,
                   help="falcon, bluerov2, or module:Class of your own FalconVehicle")
    p.add_argument("--controller", default=d.controller, choices=CONTROLLERS,
                   help="bsc (the backstepping law), nmpc, dmpc, mdmpc or rdmpc")
    p.add_argument("--steps", type=int, default=d.steps, help="closed-loop steps (default: 300)")
    p.add_argument("--horizon", type=int, default=d.horizon,
                   help="prediction horizon N (default: 5)")
    p.add_argument("--plant-error", type=float, default=d.plant_error,
                   help="hydrodynamic error of the plant, a fraction (0.2 = 20%%)")
    p.add_argument("--disturbance", default=d.disturbance, choices=DISTURBANCES,
                   help="none, or paper: the cyclic disturbance of Section 5.3")
    p.add_argument("--disturbance-scale", type=float, default=d.disturbance_scale,
                   help="multiplies the paper's disturbance")
    p.add_argument("--initial-state", type=vector(6, "--initial-state x,y,psi,u,v,r"),
                   default=d.initial_state, help="x,y,psi,u,v,r (default: 0.5,0,0,0,0,0)")
    p.add_argument("--backend", default=d.backend, help="QP backend (default: native osqp)")
    _add_coordination_options(p, d)
    p.add_argument("--diagnose-gap", action="store_true",
                   help="each step also solves the centralized problem to tight tolerance and "
                        "records the relative cost gap and |F(0) - F*(0)| (docs/coordination.md)")
    _add_rdmpc_options(p, d)
    p.add_argument("--parallel", action="store_true",
                   help="DMPC solves its subproblems concurrently on a thread pool")
    p.add_argument("--method", default=d.method, choices=("euler", "rk4"),
                   help="discretization of the model and the plant (the paper's: euler)")
    p.add_argument("--dt", type=float, default=d.dt, help="sampling period delta (s, default: 0.1)")
    p.add_argument("--formulation", default=d.formulation, choices=FORMULATIONS,
                   help="QP of each SQP iteration (default: auto: sparse from N = 12 for "
                        "problems of 2 or more inputs a stage, on native OSQP; condensed "
                        "otherwise)")
    p.add_argument("--hessian", default=d.hessian, choices=HESSIANS,
                   help="Hessian of the QPs (default: %(default)s; exact = mirrored "
                        "eigenvalues, condensed QPs only)")
    p.add_argument("--rti", action="store_true",
                   help="NMPC real-time iteration: one QP per step from the shifted warm start")
    p.add_argument("--contraction", default=d.contraction, choices=CONTRACTIONS,
                   help="mDMPC/rDMPC contraction constraint: sampled (V at the next instant, "
                        "the default) or paper ((18d)-(20d)) (default: %(default)s)")
    _add_clock_option(p, d.clock)
    from experiments.runs import APPLIES_TO

    for action in p._actions:  # the help says which controllers read an option
        if action.dest in APPLIES_TO and action.help:
            action.help += f" [{', '.join(APPLIES_TO[action.dest])} only]"


def _add_rdmpc_options(p: argparse.ArgumentParser, d) -> None:
    """rDMPC's budget and Algorithm 3's settings."""
    p.add_argument("--time-budget", type=float, default=d.time_budget,
                   help="rDMPC t_max in seconds (default: 0.1)")
    p.add_argument("--adapt-horizon", action="store_true", help="rDMPC also adapts N")
    p.add_argument("--i-sqp-max", type=int, default=d.i_sqp_max,
                   help="rDMPC's initial i_SQP,max (Algorithm 3; the paper's 500)")
    p.add_argument("--delta-i1", type=int, default=d.delta_i1,
                   help="rDMPC's Delta i_1: the cap's fall after a step over t_max")
    p.add_argument("--delta-i2", type=int, default=d.delta_i2,
                   help="rDMPC's Delta i_2: the cap's rise after a step under alpha t_max")
    p.add_argument("--apply-late", action="store_true",
                   help="rDMPC applies a solution that overran the time budget, instead of "
                        "the safe command")


def _add_coordination_options(p: argparse.ArgumentParser, d) -> None:
    """The distributed controllers' coordination and network (docs/coordination.md).

    The same options of ``simulate``, ``sweep`` and ``bench``: ``d`` holds their defaults
    under the names of :data:`experiments.runs.COORDINATION_FIELDS` (a RunConfig,
    SweepDesign or BenchConfig), and :func:`experiments.runs.check_coordination` their check.
    """
    from sqpmpc.controllers.coordination import COORDINATIONS

    p.add_argument("--coordination", default=d.coordination, choices=COORDINATIONS,
                   help="how a step's subproblems are coordinated: jacobi (Algorithm 1), "
                        "gauss-seidel (Algorithm 2's order) or sensitivity (each cost gains "
                        "the others' sensitivities; docs/coordination.md) (default: dmpc "
                        "jacobi, mdmpc/rdmpc gauss-seidel)")
    p.add_argument("--passes", type=int, default=d.passes, metavar="P",
                   help="coordination passes per sampling instant (default: %(default)s)")
    p.add_argument("--coordination-tolerance", type=float, default=d.coordination_tolerance,
                   metavar="N", help="stop the passes once no force moves more than this (N)")
    p.add_argument("--damping", type=float, default=d.damping, metavar="W",
                   help="each pass moves the plan by W of the way to its solutions, in (0, 1] "
                        "(default: %(default)s)")
    p.add_argument("--latency", type=int, default=d.latency, metavar="K",
                   help="the neighbours' plans arrive K sampling periods late "
                        "(Figs 11-12: 1; default: %(default)s)")
    p.add_argument("--jitter", type=int, default=d.jitter, metavar="J",
                   help="each plan takes up to J further sampling periods, drawn uniformly")
    p.add_argument("--loss", type=float, default=d.loss, metavar="P",
                   help="the probability that a plan does not arrive (0.2 = 20%%); the receiver "
                        "keeps its shifted copy, as (16)")
    p.add_argument("--loss-seed", type=int, default=d.loss_seed,
                   help="seed of the network's draws of jitter and loss")


def _add_clock_option(p: argparse.ArgumentParser, default: str) -> None:
    from sqpmpc.clock import CLOCKS

    p.add_argument("--clock", default=default, choices=CLOCKS,
                   help="rDMPC's clock: cost (a deterministic charge per SQP solve and step, "
                        "repeatable on any machine) or wall (real time, not repeatable)")


def simulate_config(args):
    """The RunConfig of ``sqpmpc simulate``'s arguments; an option it ignores is an error."""
    from dataclasses import fields

    from experiments.runs import RunConfig, inapplicable
    from sqpmpc.errors import InvalidParameterError

    # Every RunConfig field has its flag, of the same name.
    config = RunConfig(**{f.name: getattr(args, f.name) for f in fields(RunConfig)
                          if hasattr(args, f.name)})
    problem = inapplicable(config, getattr(args, "given", set()))
    if problem:
        raise InvalidParameterError(problem)
    return config


def _simulate(args) -> int:
    from experiments.console import LazyBar
    from experiments.results import summary_line
    from experiments.runs import run_and_write

    config = simulate_config(args)
    with LazyBar(config.steps, f"{config.controller} {config.trajectory}", args.quiet) as bar:
        summary = run_and_write(config, Path(args.out), plots=args.plots, progress=bar.update)
    if not args.quiet:
        print(summary_line(summary, args.out))
        if not summary.get("repeatable", True):
            print(f"  {config.controller} read the wall clock: a rerun can differ "
                  "(--clock cost repeats bit for bit)")
    return 0


def _solve(args) -> int:
    from experiments.single_solve import solve_once

    out = solve_once(args.trajectory, args.time, args.state, args.horizon, args.backend,
                     args.max_sqp_iter, args.formulation)
    if args.json:
        print(json.dumps(out))
    else:
        print(f"status {out['status']} ({out['message']}; relative to max(1, cost): "
              f"{out['kkt_relative']:.2e}, tolerance {out['kkt_tol']:.0e}), cost "
              f"{out['cost']:.6g}, {out['sqp_iter']} SQP iterations, "
              f"{out['solve_wall_ms']:.3f} ms; first thrusts {out['U'][0]}")
    return 0


def _paper(args) -> int:
    import time

    started = time.perf_counter()  # the import loads (or first compiles) the kernels
    from experiments.paper import StudyConfig, Verdict, reproduce

    out = Path(args.out)
    claims = reproduce(StudyConfig(out, quick=args.quick, progress=not args.quiet,
                                   contraction=args.contraction, clock=args.clock), started)
    confirmed = [c for c in claims if c.verdict is Verdict.CONFIRMED]
    print(f"{len(confirmed)} of {len(claims)} claims confirmed; report: {out / 'report.md'}")
    for c in claims:
        if c.verdict is not Verdict.CONFIRMED:
            print(f"  {c.verdict.value}: {c.id}: {c.paper}")
    return 0


def _bench(args) -> int:
    # run_benchmarks from its module, not the package's lazy attribute: one name for it
    from experiments.bench.config import BenchConfig
    from experiments.bench.suite import run_benchmarks
    from experiments.runs import COORDINATION_FIELDS

    run_benchmarks(Path(args.out), BenchConfig(
        quick=args.quick, rti=args.rti, contraction=args.contraction, clock=args.clock,
        **{name: getattr(args, name) for name in COORDINATION_FIELDS}))
    return 0


def sweep_design(args):
    """The SweepDesign of ``sqpmpc sweep``'s arguments; an option no run reads is an error."""
    from experiments.runs import COORDINATION_FIELDS
    from experiments.sweep import SweepDesign, inapplicable_to_design
    from sqpmpc.errors import InvalidParameterError

    design = SweepDesign(
        controllers=args.controllers, trajectories=args.trajectories, horizons=args.horizons,
        plant_errors=args.plant_error, disturbance_scales=args.disturbance_scale,
        backends=args.backends, seeds=args.seeds, position_offset=args.position_offset,
        heading_offset=args.heading_offset, velocity_offset=args.velocity_offset,
        steps=args.steps, seed=args.seed, rti=args.rti, contraction=args.contraction,
        clock=args.clock, time_budget=args.time_budget,
        **{name: getattr(args, name) for name in COORDINATION_FIELDS})
    given = {_DESIGN_FIELDS.get(name, name) for name in getattr(args, "given", set())}
    problem = inapplicable_to_design(design, given)
    if problem:
        raise InvalidParameterError(problem)
    return design


#: sweep options whose dest is not the name of their SweepDesign field
_DESIGN_FIELDS = {"plant_error": "plant_errors", "disturbance_scale": "disturbance_scales"}


def _sweep(args) -> int:
    from experiments.sweep import sweep
    from experiments.sweep.progress import PhaseBars

    design = sweep_design(args)
    with PhaseBars(disable=args.quiet) as bars:
        rows = sweep(design, Path(args.out), workers=args.workers, dask=args.dask,
                     save_trajectories=args.save_trajectories, fmt=args.format,
                     progress=bars, plots=args.plots)
    if not args.quiet:
        failed = sum(bool(r.error) for r in rows)
        converged = sum(bool(r.converged) for r in rows)
        print(f"{len(rows)} runs: {converged} converged, {failed} raised -> {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    from sqpmpc import __version__
    from sqpmpc.controllers.distributed import CONTRACTIONS
    from sqpmpc.iteration_qp import FORMULATIONS

    parser = Parser(prog="sqpmpc", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"sqpmpc {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)

    _add_simulate_parser(sub)

    p = sub.add_parser("solve", help="one centralized NMPC solve")
    p.add_argument("--trajectory", default="sine", help="sine (Case I), eight (Case II), "
                   "circle, spline, or module:Class of your own PlanarTrajectory")
    p.add_argument("--time", type=float, default=0.0, help="T (s): stage k tracks x_d(T + k delta)")
    p.add_argument("--state", type=vector(6, "--state x,y,psi,u,v,r"),
                   default=(0.5, 0.0, 0.0, 0.0, 0.0, 0.0),
                   help="the measured state x,y,psi,u,v,r (m, m, rad, m/s, m/s, rad/s)")
    p.add_argument("--horizon", type=int, default=5, help="prediction horizon N")
    p.add_argument("--backend", default="osqp",
                   help="QP backend: osqp (native, compiled), clarabel, daqp or a qpsolvers name")
    p.add_argument("--max-sqp-iter", type=int, default=50, help="i_SQP,max")
    p.add_argument("--formulation", default="auto", choices=FORMULATIONS,
                   help="QP of each SQP iteration (default: auto, sparse for N >= 12)")
    p.add_argument("--json", action="store_true", help="print the solution as JSON")
    p.set_defaults(func=_solve)

    p = sub.add_parser("paper", help="reproduce Section 5 of the paper: figures and report.md")
    p.add_argument("--out", default="results", help="folder of the figures, runs and report")
    p.add_argument("--quick", action="store_true", help="fewer steps and horizons (CI)")
    p.add_argument("--quiet", action="store_true", help="no progress bar, no compilation notice")
    p.add_argument("--contraction", default="paper", choices=CONTRACTIONS,
                   help="mDMPC/rDMPC contraction: the paper's (18d)-(20d), the reproduction's "
                        "default, or sampled (default: %(default)s)")
    _add_clock_option(p, "cost")
    p.set_defaults(func=_paper)

    _add_sweep_parser(sub)

    p = sub.add_parser("bench", help="benchmarks against CasADi + IPOPT and across N and backends")
    p.add_argument("--out", default="bench-results", help="folder of bench.md, bench.json, plots")
    p.add_argument("--quick", action="store_true", help="fewer steps and horizons (CI)")
    p.add_argument("--rti", action="store_true",
                   help="add real-time-iteration NMPC series to the horizon scaling (the peers "
                        "and variants tables have RTI rows either way)")
    p.add_argument("--contraction", default="sampled", choices=CONTRACTIONS,
                   help="mDMPC/rDMPC contraction constraint (default: %(default)s)")
    _add_clock_option(p, "wall")
    from experiments.bench import BenchConfig

    _add_coordination_options(p, BenchConfig())
    p.set_defaults(func=_bench)
    return parser


def _add_simulate_parser(sub) -> None:
    p = sub.add_parser("simulate", help="one closed-loop run, written to --out")
    _add_run_options(p)
    p.add_argument("--out", required=True, help="result folder")
    p.add_argument("--quiet", action="store_true",
                   help="no progress bar, no summary line, no compilation notice")
    p.add_argument("--no-plots", dest="plots", action="store_false",
                   help="the files without path.png and thrusts.png (for batches of runs; "
                        "drawing them takes most of a short run's time)")
    p.set_defaults(func=_simulate)


def _add_sweep_parser(sub) -> None:
    from experiments.sweep import SweepDesign
    from sqpmpc.controllers.distributed import CONTRACTIONS

    d = SweepDesign()
    p = sub.add_parser("sweep", help="Monte Carlo / region-of-attraction sweep (grid x seeds)")
    p.add_argument("--controllers", type=comma_list(str, "--controllers"), default=d.controllers,
                   help="comma-separated: bsc, nmpc, dmpc, mdmpc, rdmpc")
    p.add_argument("--trajectories", type=comma_list(str, "--trajectories"), default=d.trajectories,
                   help="comma-separated: sine, eight, circle, spline, module:Class")
    p.add_argument("--horizons", type=comma_list(int, "--horizons"), default=d.horizons,
                   help="comma-separated horizons N")
    p.add_argument("--plant-error", type=comma_list(float, "--plant-error"), default=d.plant_errors,
                   help="hydrodynamic error fractions, e.g. 0,0.2,0.5")
    p.add_argument("--disturbance-scale", type=comma_list(float, "--disturbance-scale"),
                   default=d.disturbance_scales,
                   help="multiples of the paper's disturbance (0: none)")
    p.add_argument("--backends", type=comma_list(str, "--backends"), default=d.backends,
                   help="comma-separated QP backends")
    p.add_argument("--seeds", type=int, default=d.seeds, help="initial offsets per grid point")
    p.add_argument("--seed", type=int, default=d.seed, help="base seed of the offsets")
    p.add_argument("--position-offset", type=float, default=d.position_offset,
                   help="x, y offsets in +- (m)")
    p.add_argument("--heading-offset", type=float, default=d.heading_offset,
                   help="psi offset in +- (rad)")
    p.add_argument("--velocity-offset", type=float, default=d.velocity_offset,
                   help="u, v (m/s), r (rad/s) offsets in +-")
    p.add_argument("--steps", type=int, default=d.steps, help="closed-loop steps a run")
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on a dask.distributed scheduler, or 'local' for a LocalCluster")
    p.add_argument("--save-trajectories", action="store_true",
                   help="also write each run's trajectory.csv under DIR/runs/")
    p.add_argument("--format", default="auto", choices=("auto", "parquet", "csv"),
                   help="results table: parquet (needs pyarrow), csv, or auto")
    p.add_argument("--rti", action="store_true",
                   help="the NMPC runs use the real-time iteration (one QP per step)")
    p.add_argument("--contraction", default=d.contraction, choices=CONTRACTIONS,
                   help="mDMPC/rDMPC contraction constraint (default: %(default)s)")
    _add_clock_option(p, d.clock)
    p.add_argument("--time-budget", type=float, default=d.time_budget,
                   help="rDMPC t_max in seconds (default: 0.1)")
    _add_coordination_options(p, d)
    p.add_argument("--out", required=True, help="result folder; a rerun resumes it")
    p.add_argument("--quiet", action="store_true", help="no progress bars, no compilation notice")
    p.add_argument("--no-plots", dest="plots", action="store_false", help="the table, no figures")
    p.set_defaults(func=_sweep)


def main(argv: list[str] | None = None) -> int:
    """Entry point; errors of the package print one line to stderr and exit with status 2."""
    from experiments.console import announce_first_compile

    argv = sys.argv[1:] if argv is None else list(argv)
    announced = announce_first_compile(argv)  # before anything imports numpy or numba
    from experiments.files import check_folder
    from sqpmpc.compiled import ANNOUNCE, _warned
    from sqpmpc.errors import SQPMPCError

    if announced:
        _warned.add("announced")  # said above; the engine's notice keeps only its timer
    args = build_parser().parse_args(argv)
    if getattr(args, "quiet", False):
        ANNOUNCE["compilation"] = False
    try:
        if getattr(args, "out", None) is not None:
            check_folder(Path(args.out))
        return args.func(args)
    except SQPMPCError as exc:
        sys.stderr.write(f"sqpmpc: error: {exc}\n")
        return EXIT_USAGE
    except OSError as exc:  # a result folder that cannot be written, a full disk, ...
        where = f" {exc.filename}" if exc.filename else ""
        sys.stderr.write(f"sqpmpc: error: cannot write{where}: {exc.strerror or exc}\n")
        return EXIT_USAGE


if __name__ == "__main__":
    raise SystemExit(main())
