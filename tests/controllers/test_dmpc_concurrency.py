"""Concurrent DMPC: the sequential steps bit for bit, whoever finishes last; errors surface.

``DMPC(parallel=True)`` has the caller and a worker thread draw the three subproblems
from one queue. The order in which they finish is forced here without any clock: hooks on
the subproblems' solves wait on threading primitives, so that the worker's subproblem
finishes after all of the caller's, or the caller's after all of the worker's. Either
way each step equals the sequential controller's, bit for bit.
"""

import threading

import numpy as np
import pytest

from experiments.results import is_timing
from models.falcon import FALCON, Backstepping, FalconReference, FalconVehicle, step
from models.trajectories import trajectory_by_name
from sqpmpc.controllers import DMPC
from sqpmpc.controllers.status import Fallback, fallback
from sqpmpc.errors import BackendError

#: A guard against a hook that would wait forever (a failure, not a measurement).
STUCK = 120.0  # s


class Choreography:
    """Hooks on a controller's subproblem solves that order who finishes when.

    Each side's first subproblem waits until the other side has taken one, so both sides
    solve whichever thread starts first. Then ``late`` ("worker", "caller" or None) holds
    its subproblems until the other side has finished all of its own. :meth:`step` starts
    the count for a step.
    """

    def __init__(self, ctrl: DMPC, n_jobs: int = 3) -> None:
        self.caller = threading.current_thread()
        self.n_jobs = n_jobs
        self.lock = threading.Condition()
        for prob in ctrl.problems(ctrl.horizon):
            prob.solver.solve = self._hooked(prob.sub.name, prob.solver.solve)
        self.step(None)

    def step(self, late: str | None, fault: BaseException | None = None) -> None:
        """The next step: ``late`` held back; ``fault`` raised by the worker's first solve."""
        self.late, self.fault = late, fault
        self.worker_started, self.caller_started = threading.Event(), threading.Event()
        self.taken = {"caller": 0, "worker": 0}
        self.done = {"caller": 0, "worker": 0}
        self.order: list[tuple[str, str]] = []  #: (subsystem, side) in finishing order

    def side(self) -> str:
        return "caller" if threading.current_thread() is self.caller else "worker"

    def _hooked(self, name, solve):
        def hooked(*args, **kwargs):
            side = self.side()
            other = "worker" if side == "caller" else "caller"
            with self.lock:
                self.taken[side] += 1
            if side == "worker":
                self.worker_started.set()
                fault, self.fault = self.fault, None
                if fault is not None:  # once: the worker's first subproblem
                    raise fault
                assert self.caller_started.wait(STUCK), "the caller never took a subproblem"
            else:
                self.caller_started.set()
                assert self.worker_started.wait(STUCK), "the worker never took a subproblem"
            if side == self.late:
                with self.lock:  # until the other side has solved every one it took
                    assert self.lock.wait_for(
                        lambda: self.done[other] == self.n_jobs - self.taken[side], STUCK)
            result = solve(*args, **kwargs)
            with self.lock:
                self.done[side] += 1
                self.order.append((name, side))
                self.lock.notify_all()
            return result
        return hooked


@pytest.fixture
def setting(monkeypatch):
    """Two cores, whatever the machine: the caller and one worker thread."""
    import sqpmpc.controllers.distributed as distributed

    monkeypatch.setattr(distributed.os, "cpu_count", lambda: 2)
    reference = FalconReference(trajectory_by_name("eight"), FALCON)
    return FalconVehicle(), reference, Backstepping(reference)


def _record(cmd, ctrl):
    stats = cmd.stats
    subs = [(s.name, s.sqp_iter, s.qp_iter, s.sqp_status, s.flops_measured) for s in
            stats.subproblems]
    return (cmd.thrusts.copy(), str(stats.status), stats.sqp_iter, stats.qp_iter,
            stats.preclip_excess, subs,
            {k: v for k, v in stats.extra.items() if not is_timing(k)},
            ctrl.last_step.solution.copy(), ctrl.assumed.current.copy())


def _assert_same(a, b):
    for x, y in zip(a, b, strict=True):
        if isinstance(x, np.ndarray):
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y


def test_parallel_steps_equal_sequential_ones_while_either_side_is_held_back(setting):
    vehicle, reference, law = setting
    sequential = DMPC(vehicle, reference, horizon=5, law=law)
    with DMPC(vehicle, reference, horizon=5, law=law, parallel=True) as parallel:
        assert parallel.workers == 1
        x = np.array([0.4, -0.3, 0.3, 0.1, 0.0, 0.0])
        hooks = Choreography(parallel)
        for k in range(6):
            late = "worker" if k % 2 else "caller"
            hooks.step(late)
            a, b = sequential.command(k * 0.1, x), parallel.command(k * 0.1, x)
            assert hooks.taken["worker"] >= 1 and hooks.taken["caller"] >= 1
            assert len(hooks.order) == 3 and hooks.order[-1][1] == late  # held back: last
            _assert_same(_record(a, sequential), _record(b, parallel))
            x = step(x, a.tau)
        assert "handoff_wall_ms" in b.stats.extra


def test_a_worker_threads_exception_reaches_the_caller(setting):
    vehicle, reference, law = setting
    with DMPC(vehicle, reference, horizon=5, law=law, parallel=True) as ctrl:
        x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
        ctrl.command(0.0, x)
        hooks = Choreography(ctrl)
        hooks.step(None, RuntimeError("injected in a worker"))
        with pytest.raises(RuntimeError, match="injected in a worker"):
            ctrl.command(0.1, x)
        assert hooks.taken["worker"] == 1  # raised there, on the worker thread


def test_a_worker_subproblems_backend_error_is_that_subproblems_failure_as_in_sequence(
        setting):
    """A package error in a worker's solve fails that subproblem only, as it would in turn."""
    vehicle, reference, law = setting
    x = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    with DMPC(vehicle, reference, horizon=5, law=law, parallel=True) as ctrl:
        ctrl.command(0.0, x)
        hooks = Choreography(ctrl)
        hooks.step(None, BackendError("injected"))
        cmd = ctrl.command(0.1, x)
        failed = [s.name for s in cmd.stats.subproblems if s.sqp_status is Fallback.BACKEND_ERROR]
        assert cmd.stats.status == fallback(Fallback.BACKEND_ERROR) and len(failed) == 1
    sequential = DMPC(vehicle, reference, horizon=5, law=law)
    sequential.command(0.0, x)
    prob = next(p for p in sequential.problems(5) if p.sub.name == failed[0])

    def raises(*args, **kwargs):
        raise BackendError("injected")

    prob.solver.solve = raises
    expected = sequential.command(0.1, x)
    np.testing.assert_array_equal(cmd.thrusts, expected.thrusts)
    assert str(expected.stats.status) == str(cmd.stats.status)
