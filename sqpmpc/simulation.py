"""Closed loop: a plant, a disturbance, a controller and a recorder.

The plant may differ from the controller's model; the disturbance adds to the thrust.
Any vehicle: the recorder takes its signal names and its position from
:class:`sqpmpc.vehicle.Channels`. Result files and plots are the application's
(:mod:`experiments.results`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .controllers.base import Controller, StepStats
from .controllers.status import StepStatus
from .validation import as_array, positive_float, positive_int
from .vehicle import Channels, Reference


class NoDisturbance:
    """w(t) = 0, one entry per generalized force."""

    name = "none"

    def __init__(self, n_force: int) -> None:
        self._zero = np.zeros(n_force)

    def __call__(self, t: float) -> np.ndarray:
        """Zero, at any t."""
        return self._zero


@dataclass
class SimulationResult:
    """A closed-loop run with named arrays; row k of the states is at t = k delta."""

    t: np.ndarray  #: (K + 1,) s
    x: np.ndarray  #: (K + 1, nx) measured states
    x_d: np.ndarray  #: (K + 1, nx) reference states
    tau: np.ndarray  #: (K, n_force) commanded generalized thrust on [t_k, t_k + delta)
    thrusts: np.ndarray  #: (K, n_thrusters) commanded thrusts (N)
    disturbance: np.ndarray  #: (K, n_force) w(t_k)
    solve_ms: np.ndarray  #: (K,) controller time per step (ms)
    sqp_iter: np.ndarray  #: (K,)
    qp_iter: np.ndarray  #: (K,)
    status: list[StepStatus]  #: (K,) ok, relaxed or a fallback with its reason
    stats: list[StepStats] = field(repr=False)
    channels: Channels = field(repr=False)  #: the vehicle's signal names and position
    #: controller, trajectory, horizon, ... for summary.json
    meta: dict = field(default_factory=dict)
    stop_reason: str = ""  #: why the run stopped early: "non_finite_state", "keyboard_interrupt"

    @property
    def interrupted(self) -> bool:
        """The run stopped before its last step (non-finite state or KeyboardInterrupt)."""
        return bool(self.stop_reason)

    @property
    def steps(self) -> int:
        """Number of control steps K."""
        return self.tau.shape[0]

    def position_error(self) -> np.ndarray:
        """||p(t_k) - p_d(t_k)|| (m) at every sampling instant."""
        position = list(self.channels.position)
        return np.linalg.norm(self.x[:, position] - self.x_d[:, position], axis=1)

    def final_error(self, window: float) -> float:
        """Mean position error over the last ``window`` seconds (m), inf if the state blew up."""
        if not np.all(np.isfinite(self.x)):
            return math.inf
        return float(np.mean(self.position_error()[self.t >= self.t[-1] - window]))

    @property
    def preclip_excess(self) -> np.ndarray:
        """(K,) how far each computed command exceeded a limit before it was clipped."""
        return np.array([s.preclip_excess for s in self.stats])

    def chatter(self, after: float) -> np.ndarray:
        """Mean |tau_{k+1} - tau_k| per step over the steps after ``after`` seconds, per force.

        In the force's units per sampling period (N, N, N m); docs/engine.md, "Chatter".
        """
        tau = self.tau[self.t[:-1] >= after]
        if tau.shape[0] < 2:
            return np.zeros(self.tau.shape[1])
        return np.abs(np.diff(tau, axis=0)).mean(axis=0)


class _Recorder:
    """The arrays of a run, sized by the vehicle's channels."""

    def __init__(self, steps: int, x0: np.ndarray, channels: Channels) -> None:
        self.x = np.empty((steps + 1, x0.size))
        self.x[0] = x0
        n_force, n_thrusters = len(channels.forces), len(channels.thrusters)
        self.tau = np.zeros((steps, n_force))
        self.thrusts = np.zeros((steps, n_thrusters))
        self.w = np.zeros((steps, n_force))
        self.solve_ms = np.zeros(steps)
        self.sqp_iter = np.zeros(steps, dtype=np.int64)
        self.qp_iter = np.zeros(steps, dtype=np.int64)
        self.status: list[StepStatus] = []
        self.stats: list[StepStats] = []

    def record(self, k: int, cmd, w: np.ndarray) -> None:
        """Step k's command and disturbance."""
        self.tau[k], self.thrusts[k], self.w[k] = cmd.tau, cmd.thrusts, w
        self.solve_ms[k] = cmd.stats.solve_ms
        self.sqp_iter[k], self.qp_iter[k] = cmd.stats.sqp_iter, cmd.stats.qp_iter
        self.status.append(cmd.stats.status)
        self.stats.append(cmd.stats)

    def result(self, done: int, dt: float, reference: Reference, channels: Channels,
               meta: dict, stop_reason: str) -> SimulationResult:
        """The first ``done`` steps as a :class:`SimulationResult`."""
        t_grid = np.arange(done + 1) * dt
        x = self.x[:done + 1]
        with np.errstate(all="ignore"):
            x_d = reference.states(t_grid, x[0])
        return SimulationResult(
            t=t_grid, x=x, x_d=x_d, tau=self.tau[:done], thrusts=self.thrusts[:done],
            disturbance=self.w[:done], solve_ms=self.solve_ms[:done],
            sqp_iter=self.sqp_iter[:done], qp_iter=self.qp_iter[:done],
            status=self.status[:done], stats=self.stats[:done], channels=channels,
            meta=meta, stop_reason=stop_reason)


def simulate(plant_step: Callable[[np.ndarray, np.ndarray], np.ndarray], controller: Controller,
             reference: Reference, x0, steps: int, dt: float, *, channels: Channels,
             disturbance: Callable[[float], np.ndarray] | None = None,
             meta: dict | None = None, progress: Callable[[int], None] | None = None,
             warm_up: bool = True) -> SimulationResult:
    """Run the closed loop for ``steps`` sampling periods of ``dt`` seconds.

    At each t_k = k dt the controller sees the measured state and returns thrusts;
    the plant advances with ``tau = B u + w(t_k)``, held over [t_k, t_k + dt).
    A non-finite plant state ends the run (marked ``interrupted``); so does
    KeyboardInterrupt, keeping the steps recorded so far. ``channels`` names the
    vehicle's signals (its ``channels`` attribute).

    ``warm_up`` first has the controller compute one command at (0, x0), by its
    ``warm_up(t, x)`` if it has one (a command that takes every path a step can take,
    such as rDMPC's without its deadlines), and then ``reset()`` it: whatever its steps
    compile or load (kernels, QP workspaces, worker threads) is ready before step 0, so
    no step's time includes it and a wall-clock controller cannot fall back at its first
    steps for it. The reset makes the run the one a fresh controller gives.
    """
    steps = positive_int(steps, "steps")
    dt = positive_float(dt, "dt (s)")
    x0 = as_array(x0, "initial state", (None,))
    disturbance = disturbance or NoDisturbance(len(channels.forces))
    log = _Recorder(steps, x0, channels)
    stop_reason, done = "", 0
    try:
        if warm_up:
            controller.reset()
            getattr(controller, "warm_up", controller.command)(0.0, x0)
        controller.reset()
        for k in range(steps):
            t = k * dt
            cmd = controller.command(t, log.x[k])
            log.record(k, cmd, disturbance(t))
            log.x[k + 1] = plant_step(log.x[k], cmd.tau + log.w[k])
            done = k + 1
            if progress is not None:
                progress(1)
            if not np.all(np.isfinite(log.x[k + 1])):
                stop_reason = "non_finite_state"
                break
    except KeyboardInterrupt:
        stop_reason = "keyboard_interrupt"
    return log.result(done, dt, reference, channels, {"dt": dt, **(meta or {})}, stop_reason)
