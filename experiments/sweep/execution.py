"""Running a sweep's runs: one closed loop a run, in this process, a process pool or dask.

A run is deterministic, so the same run gives the same row anywhere, timing columns aside.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace
from multiprocessing import get_all_start_methods, get_context
from pathlib import Path

import numpy as np

from sqpmpc.errors import BackendError, InvalidParameterError, SQPMPCError

from ..runs import run
from .design import SweepRun, run_config
from .row import Outcome, SweepRow, Theorem3
from .theorem3 import theorem3_on

CONNECT_TIMEOUT = "10s"  #: to an existing dask scheduler


def execute(spec: SweepRun, trajectory_dir: str | None = None) -> SweepRow:
    """Run one closed loop and summarize it as a row; an exception becomes the row's error."""
    start = time.perf_counter()
    theorem3 = None
    try:
        x_d0, condition = theorem3_on(spec.trajectory, spec.steps)
        x0 = x_d0 + np.asarray(spec.offset)
        bound = condition(x0)
        theorem3 = Theorem3(bound.chi_norm, bound.lhs, bound.holds)
        result = run(run_config(spec, x0))
        if result.stop_reason == "keyboard_interrupt":  # not finished: a rerun redoes it
            raise KeyboardInterrupt
        if trajectory_dir is not None:
            from ..results import write_result

            write_result(result, Path(trajectory_dir) / spec.run_id, plots=False)
        outcome = Outcome.of(result)
    except Exception as exc:  # recorded in the row; the sweep goes on
        return SweepRow(spec, theorem3, None, f"{type(exc).__name__}: {exc}",
                        traceback.format_exc(limit=4), time.perf_counter() - start)
    return SweepRow(spec, theorem3, outcome, wall_s=time.perf_counter() - start)


def kinds(specs: list[SweepRun]) -> list[SweepRun]:
    """One run of each kind of controller set-up in ``specs``, one step long."""
    seen: dict[tuple, SweepRun] = {}
    for spec in specs:
        key = (spec.controller, spec.horizon, spec.backend, spec.rti, spec.contraction,
               spec.coordination)
        seen.setdefault(key, replace(spec, steps=1))
    return list(seen.values())


def warm_up(spec: SweepRun) -> None:
    """Compile, or load from numba's cache, the kernels of ``spec``'s controller here.

    Before the runs start, so that workers load the kernels instead of each compiling
    them, and no run's time includes a compilation. A set-up that fails is skipped: its
    runs record the error in their rows.
    """
    x_d0, _ = theorem3_on(spec.trajectory, spec.steps)
    try:
        run(run_config(spec, x_d0 + np.asarray(spec.offset)))
    except SQPMPCError:
        return


def _quiet_worker() -> None:
    """A worker keeps the compilation notice to itself: the sweep's own bars say enough."""
    from sqpmpc.compiled import ANNOUNCE

    ANNOUNCE["compilation"] = False


def _clean_start():
    """A start method whose workers begin clean, without the parent's threads or workspaces.

    forkserver where the platform has it: one server process, started with this process's
    first pool, imports this module once and forks every worker of every later pool from
    that import. Those workers see the environment (``os.environ``) of that first start,
    not a later one; in a process whose forkserver something else started first, they
    import the package on first use instead. spawn elsewhere: each worker imports the
    package afresh, in the environment of its own pool's start.
    """
    if "forkserver" not in get_all_start_methods():
        return get_context("spawn")
    context = get_context("forkserver")
    context.set_forkserver_preload([__name__])
    return context


def local(specs: list[SweepRun], workers: int, trajectory_dir: str | None) -> Iterator[SweepRow]:
    """The rows of ``specs`` as they finish, on ``workers`` processes (1: this one)."""
    if workers == 1:
        for spec in specs:
            yield execute(spec, trajectory_dir)
        return
    with ProcessPoolExecutor(workers, mp_context=_clean_start(),
                             initializer=_quiet_worker) as pool:
        futures = [pool.submit(execute, spec, trajectory_dir) for spec in specs]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def on_dask(specs: list[SweepRun], address: str, workers: int,
            trajectory_dir: str | None) -> Iterator[SweepRow]:
    """The rows of ``specs`` as they finish on a dask cluster (``local``: a LocalCluster)."""
    try:
        from distributed import Client, LocalCluster
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise InvalidParameterError(
            "--dask needs dask.distributed; install it with python -m pip install -e '.[dask]'"
        ) from exc
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0")
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            raise BackendError(
                f"cannot reach a dask scheduler at {address!r} ({exc}); start one with "
                "`dask scheduler`, or pass --dask local") from exc
    try:
        futures = client.map(execute, specs, trajectory_dir=trajectory_dir, pure=False)
        for future in dask_completed(futures):
            yield future.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
