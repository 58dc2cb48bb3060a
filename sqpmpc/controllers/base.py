"""What every controller returns, and the safe command it falls back to."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from .. import closed_loop
from ..sqp import SQPStatus
from ..vehicle import LyapunovDesign, Vehicle
from .status import Fallback, StepStatus, fallback

#: A computed command beyond its limit by more than this (N, or N m) had to be clipped.
PRECLIP_TOL = 1e-6


@dataclass(frozen=True)
class SubproblemStats:
    """Statistics of one (sub)problem solve within a control step."""

    name: str
    solve_ms: float
    sqp_iter: int
    qp_iter: int
    sqp_status: SQPStatus | Fallback  #: the solve's status, or why there was no solve
    flops_measured: float
    flops_a_priori: float
    relaxed: bool = False


@dataclass(frozen=True)
class StepStats:
    """Statistics of one control step."""

    status: StepStatus  #: ok, relaxed, or a fallback with its reason
    solve_ms: float  #: wall-clock time of the whole step (ms)
    sqp_iter: int = 0  #: summed over the subproblems
    qp_iter: int = 0  #: summed over the subproblems and SQP iterations
    flops_measured: float = 0.0  #: (10) with the measured QP iterations
    flops_a_priori: float = 0.0  #: (10) with i_IP = sqrt(N m) log(1/eps)
    subproblems: tuple[SubproblemStats, ...] = ()
    extra: dict[str, float] = field(default_factory=dict)  #: controller-specific numbers
    #: how far the computed command exceeded a thrust limit (N) or, for the distributed
    #: controllers, a generalized-force limit (N, N m) before SafeCommand clipped it
    preclip_excess: float = 0.0


@dataclass(frozen=True)
class Command:
    """A command to apply on [t, t + delta): thrusts and their generalized thrust."""

    tau: np.ndarray  #: generalized thrust B u (N, N, N m)
    thrusts: np.ndarray  #: thruster forces (N), each within the thrust limit
    stats: StepStats


class Controller(Protocol):
    """A receding-horizon (or static) feedback law."""

    name: str
    horizon: int | None

    def reset(self) -> None:
        """Forget every warm start; the next command is the first of a run."""
        ...

    def command(self, t: float, x: np.ndarray) -> Command:
        """The command for the state ``x`` measured at time ``t`` (s)."""
        ...


class SafeCommand:
    """The theory's safe choice when a solve fails: the auxiliary law, allocated and clipped.

    A command is valid when it is finite and every thrust lies within the limit.
    """

    def __init__(self, vehicle: Vehicle, law: LyapunovDesign | None) -> None:
        self.vehicle = vehicle
        self.law = law
        self.limit = float(vehicle.thrust_limit)
        self.command_map = command_map(vehicle)  #: B of tau = B u (5)

    def valid(self, thrusts: np.ndarray) -> bool:
        """Finite, and within the thrust limit up to rounding (:func:`sqpmpc.closed_loop.valid`)."""
        return bool(closed_loop.valid_entry(_floats(thrusts), self.limit))

    def clip(self, thrusts: np.ndarray) -> np.ndarray:
        """Thrusts clipped to the limit (rounding beyond it removed)."""
        thrusts = _floats(thrusts)
        out = np.empty_like(thrusts)
        closed_loop.clip_entry(out, thrusts, self.limit)
        return out

    def status(self, status: StepStatus, excess: float,
               clipping_is_fallback: bool = True) -> StepStatus:
        """A step's status once its command was clipped by ``excess``.

        A step clipped by more than :data:`PRECLIP_TOL` is a fallback for
        :attr:`Fallback.CLIPPED`, unless it fell back already or ``clipping_is_fallback``
        is False (the backstepping law saturates by design).
        """
        if excess > PRECLIP_TOL and clipping_is_fallback and not status.fell_back:
            return fallback(Fallback.CLIPPED)
        return status

    def auxiliary(self, t: float, x: np.ndarray) -> np.ndarray:
        """B+ h(x), unclipped; zero thrust if the law is absent or not finite.

        :meth:`command` clips it and records by how much.
        """
        if self.law is not None:
            with np.errstate(all="ignore"):
                thrusts = self.vehicle.allocate(self.law.law(t, x))
            if np.all(np.isfinite(thrusts)):
                return thrusts
        return np.zeros(self.vehicle.n_thrusters)

    def command(self, thrusts: np.ndarray, stats: StepStats, forces: np.ndarray | None = None,
                force_limit: float = np.inf, computed: np.ndarray | None = None,
                clipping_is_fallback: bool = True) -> Command:
        """Clip the thrusts to the limit and package them, recording the excess first.

        The excess is the largest of: ``thrusts`` beyond the thrust limit, ``computed``
        (the thrusts the controller computed, if it replaced them by a safe command)
        beyond it, and ``forces`` (the generalized thrust it computed) beyond
        ``force_limit``. A step clipped by more than :data:`PRECLIP_TOL` is marked
        a fallback for :attr:`Fallback.CLIPPED` (unless it fell back already, or
        ``clipping_is_fallback`` is False: the backstepping law saturates by design).
        """
        thrusts = _floats(thrusts)
        clipped, tau = np.empty_like(thrusts), np.empty(self.command_map.shape[0])
        excess = float(closed_loop.safe_values_entry(
            thrusts, _floats(_NONE if computed is None else computed), computed is not None,
            _floats(_NONE if forces is None else forces), float(force_limit), self.limit,
            self.command_map, clipped, tau))
        status = self.status(stats.status, excess, clipping_is_fallback)
        return Command(tau, clipped, replace(stats, status=status, preclip_excess=excess))


_NONE = np.zeros(0)


def _floats(values) -> np.ndarray:
    """``values`` as a C-contiguous float64 array, the one type the compiled checks take."""
    return np.ascontiguousarray(values, dtype=np.float64)


def command_map(vehicle: Vehicle) -> np.ndarray:
    """B of tau = B u (5), read off the vehicle's linear ``generalize``: (n_force, n_thrusters)."""
    return np.ascontiguousarray(vehicle.generalize(np.eye(vehicle.n_thrusters)).T,
                                dtype=np.float64)


def shift(U: np.ndarray) -> np.ndarray:
    """[u(1), ..., u(N-1), u(N-1)], the shifted previous solution of (16).

    Any array whose first axis is the stage (:func:`sqpmpc.closed_loop.shift_into`).
    """
    U = _floats(U)
    out = np.empty_like(U)
    closed_loop.shift_entry(out.reshape(U.shape[0], -1), U.reshape(U.shape[0], -1))
    return out
