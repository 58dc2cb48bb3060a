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
from .validation import as_array, positive_float, positive_int
from .vehicle import Channels, Reference


class NoDisturbance:
    """w(t) = 0."""

    name = "none"

    def __init__(self, n_force: int = 3) -> None:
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
    status: list[str]  #: (K,) ok, relaxed or fallback:<reason>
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


def simulate(plant_step: Callable[[np.ndarray, np.ndarray], np.ndarray], controller: Controller,
             reference: Reference, x0, steps: int, dt: float, *, channels: Channels,
             disturbance: Callable[[float], np.ndarray] | None = None,
             meta: dict | None = None, progress: Callable[[int], None] | None = None,
             ) -> SimulationResult:
    """Run the closed loop for ``steps`` sampling periods of ``dt`` seconds.

    At each t_k = k dt the controller sees the measured state and returns thrusts;
    the plant advances with ``tau = B u + w(t_k)``, held over [t_k, t_k + dt).
    A non-finite plant state ends the run (marked ``interrupted``); so does
    KeyboardInterrupt, keeping the steps recorded so far. ``channels`` names the
    vehicle's signals (its ``channels`` attribute).
    """
    steps = positive_int(steps, "steps")
    dt = positive_float(dt, "dt (s)")
    x0 = as_array(x0, "initial state", (None,))
    nx = x0.size
    disturbance = disturbance or NoDisturbance()
    controller.reset()
    x = np.empty((steps + 1, nx))
    x[0] = x0
    # sized at the first command, when the controller's output sizes are known
    tau = thrusts = w_log = np.zeros((0, 0))
    solve_ms = np.zeros(steps)
    sqp_iter = np.zeros(steps, dtype=np.int64)
    qp_iter = np.zeros(steps, dtype=np.int64)
    status: list[str] = []
    stats: list[StepStats] = []
    stop_reason = ""
    k = 0
    try:
        for k in range(steps):
            t = k * dt
            cmd = controller.command(t, x[k])
            if k == 0:
                n_tau, n_thr = cmd.tau.size, cmd.thrusts.size
                tau = np.zeros((steps, n_tau))
                thrusts = np.zeros((steps, n_thr))
                w_log = np.zeros((steps, n_tau))
            tau[k], thrusts[k] = cmd.tau, cmd.thrusts
            w_log[k] = disturbance(t)
            solve_ms[k] = cmd.stats.solve_ms
            sqp_iter[k], qp_iter[k] = cmd.stats.sqp_iter, cmd.stats.qp_iter
            status.append(cmd.stats.status)
            stats.append(cmd.stats)
            x[k + 1] = plant_step(x[k], cmd.tau + w_log[k])
            if progress is not None:
                progress(1)
            if not np.all(np.isfinite(x[k + 1])):
                stop_reason = "non_finite_state"
                k += 1
                break
        else:
            k = steps
    except KeyboardInterrupt:
        stop_reason = "keyboard_interrupt"
    done = k if stop_reason else steps
    t_grid = np.arange(done + 1) * dt
    x = x[:done + 1]
    with np.errstate(all="ignore"):
        x_d = reference.states(t_grid, x[0])
    return SimulationResult(
        t=t_grid, x=x, x_d=x_d, tau=tau[:done], thrusts=thrusts[:done],
        disturbance=w_log[:done], solve_ms=solve_ms[:done], sqp_iter=sqp_iter[:done],
        qp_iter=qp_iter[:done], status=status[:done], stats=stats[:done],
        channels=channels, meta={"dt": dt, **(meta or {})}, stop_reason=stop_reason)
