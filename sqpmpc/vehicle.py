"""What the controllers ask of a vehicle, a reference and an auxiliary law.

The engine never imports a model: the vehicle package supplies objects with these
methods (see :mod:`models.falcon` for the Falcon AUV).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from .dynamics import DiscreteDynamics


@dataclass(frozen=True)
class Subsystem:
    """One block of a distributed controller: its states and its one generalized input."""

    name: str
    states: tuple[int, ...]  #: indices into the full state
    input: int  #: index into the generalized thrust


@dataclass(frozen=True)
class Channels:
    """A vehicle's signal names, for result files and plots, and where its position is."""

    states: tuple[str, ...]  #: one name per state
    forces: tuple[str, ...]  #: one name per generalized thrust
    thrusters: tuple[str, ...]  #: one name per thruster
    position: tuple[int, ...]  #: the state indices of the position (m), for the tracking error
    pose: tuple[int, ...]  #: the states whose reference the result files record


class Vehicle(Protocol):
    """A vehicle with generalized thrusts allocated to thrusters.

    Subsystem dynamics take per-stage parameters ``[x_hat_k (nx), tau_hat_k (n_force)]``:
    the assumed full state and generalized thrust of (16), of which the subsystem's own
    entries (its ``states`` and its ``input``) are ignored. Its own states evolve by the
    model, driven by its own force, which is the decision variable; the other states and
    forces are the assumed ones, (13b)-(15b).
    """

    nx: int
    n_force: int
    n_thrusters: int
    dt: float  #: sampling period (s)
    thrust_limit: float  #: |u_i| <= thrust_limit (N)
    force_limit: float  #: |tau_j| <= force_limit in the distributed problems, (12) (N)
    channels: Channels  #: signal names and the position's place in the state

    @property
    def subsystems(self) -> tuple[Subsystem, ...]:
        """The subsystems of the distributed problems, in solving order."""
        ...

    Q: np.ndarray  #: stage weight of (8)
    P: np.ndarray  #: terminal weight of (8)
    r_weight: float  #: weight on each input, R = r_weight I

    def allocate(self, tau: np.ndarray) -> np.ndarray:
        """Thrusts from a generalized thrust, u = B+ tau (11)."""
        ...

    def generalize(self, thrusts: np.ndarray) -> np.ndarray:
        """Generalized thrust from thrusts, tau = B u."""
        ...

    def thrust_dynamics(self) -> DiscreteDynamics:
        """The whole vehicle with the thrusts as inputs (the centralized problem (7))."""
        ...

    def subsystem_dynamics(self, subsystem: Subsystem) -> DiscreteDynamics:
        """One subsystem with its generalized input, (13b)-(15b)."""
        ...

    def force_dynamics(self) -> DiscreteDynamics:
        """The whole vehicle with the generalized thrusts as inputs (stage parameters zero).

        The model whose rollout is :meth:`rollout`: the centralized problem of the
        distributed controllers' coordination and gap (docs/coordination.md).
        """
        ...

    def rollout(self, x0: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """States ``(N + 1, nx)`` under generalized thrusts ``tau (N, n_force)``."""
        ...


class Reference(Protocol):
    """A desired state trajectory and the generalized thrust that keeps the vehicle on it."""

    name: str

    def states(self, t: np.ndarray, x_now: np.ndarray | None = None) -> np.ndarray:
        """x_d at times ``t``, shape (len, nx); angles on the branch nearest ``x_now``."""
        ...

    def forces(self, t: np.ndarray) -> np.ndarray:
        """tau_d at times ``t``, shape (len, n_force), as (17)."""
        ...


#: What a reference's compiled lookup returns: x_ref written; else it has no entry for one
#: of the times (off its table, or its data mismatch), and Python evaluates the reference.
REFERENCE_FOUND, REFERENCE_MISSED = 0, 1


@dataclass(frozen=True)
class ReferenceKernel:
    """A reference's compiled lookup of x_d by address (a numba ``cfunc``'s), and its data.

    A controller's compiled step calls it with C-contiguous float64 arrays::

        int32 states_into(int64 n_times, int64 nx, double* data, double t0, double dt,
                          double* x_now, double* x_ref)

    It writes ``x_ref (n_times, nx)`` = :meth:`Reference.states` at the times
    ``t0 + k dt``, k = 0..n_times-1, and ``x_now``, bit for bit, and returns
    :data:`REFERENCE_FOUND`; or it returns :data:`REFERENCE_MISSED` (``x_ref`` then holds
    anything), and the controller calls :meth:`Reference.states`. ``data`` stays valid
    while the reference holds it: a reference that replaces it makes the old one miss.
    """

    states_into: int  #: the lookup's address
    data: np.ndarray  #: what the lookup reads (float64), laid out by the reference


# not mutated: mutmut's trampolines would add members to the protocol, and no reference
# would pass isinstance (docs/mutation.md)
@runtime_checkable
class CompiledReference(Reference, Protocol):  # pragma: no mutate block
    """A reference that also offers its lookup in compiled code, for a controller's step."""

    def states_kernel(self) -> ReferenceKernel | None:
        """The compiled lookup of :meth:`states` and the data it reads now.

        None when this object's :meth:`states` has no compiled form (a subclass that
        overrides it): its controllers look it up in Python.
        """
        ...


class LyapunovDesign(Protocol):
    """An auxiliary stabilizing law h and its Lyapunov function V, as Theorem 2 needs."""

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The generalized thrust of the auxiliary law."""
        ...

    def value(self, t: float, x: np.ndarray) -> float:
        """V(x)."""
        ...

    def vdot_coefficients(self, t: float, x: np.ndarray) -> tuple[np.ndarray, float]:
        """``(c, d)`` with Vdot(x, tau) = c . tau + d."""
        ...

    def contraction_terms(self, t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(law(t, x), c, d)`` in one evaluation."""
        ...

    def sampled_contraction_terms(self, t: float, x: np.ndarray,
                                  dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(h, g, q, decrease)`` of the sampled-data contraction condition.

        ``V(t+dt, x_1(tau)) - V(t+dt, x_1(h)) = g . (tau - h) + 1/2 sum_i q_i d_i^2``,
        ``d = tau - h``, for tau held over dt; ``decrease = V(t, x) - V(t+dt, x_1(h))``.
        """
        ...
