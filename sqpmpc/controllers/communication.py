"""The links between a distributed controller's subsystems: latency, jitter and loss.

Every subsystem sends its plan to every other after each step (the assumed thrusts of
(16)) and, within a step, after each solve of the coordination (:mod:`.coordination`).
A plan sent after step s is meant for step s + 1 and arrives ``latency`` (K) plus a
uniform draw of 0..``jitter`` sampling periods late; it is lost with probability
``loss``. A receiver reads the newest plan that has arrived, shifted by (16) to the
step (once per sampling period of age): a lost or late plan is replaced by the
receiver's shifted copy. Its own plan a subsystem always reads unshifted and on time.

The exchanges within a step (passes, the Gauss-Seidel sequence) are assumed to complete
inside the sampling period; each is lost with probability ``loss``, the receiver then
keeping what it held. With K = 0, no jitter and no loss every subsystem reads the
plans of the step before: Algorithm 1; K = 1 is Figs 11-12's "solution of its neighbors
for the previous time".
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidParameterError
from ..validation import positive_int
from .base import shift


@dataclass(frozen=True)
class Communication:
    """The links' settings; the default is the ideal network of Algorithms 1-3."""

    latency: int = 0  #: K, sampling periods beyond the next step a plan takes to arrive
    jitter: int = 0  #: J: each plan takes a further uniform 0..J periods
    loss: float = 0.0  #: p, the probability that a plan does not arrive
    seed: int = 0  #: of the draws of jitter and loss

    def __post_init__(self) -> None:
        positive_int(self.latency, "latency (sampling periods)", minimum=0)
        positive_int(self.jitter, "jitter (sampling periods)", minimum=0)
        positive_int(self.seed, "communication seed", minimum=0)
        if not (isinstance(self.loss, (int, float)) and not isinstance(self.loss, bool)
                and 0.0 <= self.loss < 1.0):
            raise InvalidParameterError(
                f"loss must be a probability in [0, 1), got {self.loss!r}; 0.2 for 20%")

    @property
    def ideal(self) -> bool:
        """No latency, jitter or loss: every plan arrives for the next step."""
        return self.latency == 0 and self.jitter == 0 and self.loss == 0.0


@dataclass
class _Copy:
    """A receiver's copy of one sender's plan: the force column and the step it is for."""

    column: np.ndarray
    step: int


@dataclass
class Network:
    """The links' state over a run: each receiver's copies and the plans in flight."""

    settings: Communication
    n: int  #: subsystems (and generalized forces: subsystem j owns force ``inputs[j]``)
    inputs: tuple[int, ...]
    copies: dict[tuple[int, int], _Copy] = field(default_factory=dict)  #: (receiver, sender)
    in_flight: list[tuple[int, int, int, _Copy]] = field(default_factory=list)
    step: int = 0  #: the current step's index
    lost: int = 0  #: plans lost so far
    sent: int = 0  #: plans sent so far
    started: bool = False  #: a step has begun since construction or :meth:`reset`

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.settings.seed)

    def reset(self) -> None:
        """Forget every copy and plan in flight; the draws restart from the seed."""
        self.copies.clear()
        self.in_flight.clear()
        self.step, self.lost, self.sent, self.started = 0, 0, 0, False
        self.rng = np.random.default_rng(self.settings.seed)

    def _pairs(self):
        return ((j, i) for j in range(self.n) for i in range(self.n) if i != j)

    def _lost(self) -> bool:
        """One draw: whether a message is lost (no draw on a lossless link)."""
        self.sent += 1
        if self.settings.loss == 0.0:
            return False
        lost = bool(self.rng.random() < self.settings.loss)
        self.lost += lost
        return lost

    def start(self, tau: np.ndarray) -> None:
        """Step 1: every receiver holds the initial plan ``tau``, meant for this step.

        It is step 1's centralized solution, aligned for this step, so a receiver reads it
        unshifted however late the links are; the plans of later steps age as they travel.
        """
        self.in_flight.clear()
        for j, i in self._pairs():
            self.copies[j, i] = _Copy(tau[:, self.inputs[i]].copy(), self.step)
        self.send(tau, self.step)

    def send(self, tau: np.ndarray, step: int) -> None:
        """Each subsystem's plan ``tau[:, own]``, meant for ``step``, to every other."""
        K, J = self.settings.latency, self.settings.jitter
        for j, i in self._pairs():
            if self._lost():
                continue
            delay = K + (int(self.rng.integers(0, J + 1)) if J else 0)
            self.in_flight.append((step + delay, j, i, _Copy(tau[:, self.inputs[i]].copy(),
                                                              step)))

    def views(self, own: np.ndarray) -> list[np.ndarray]:
        """Each receiver's assumed thrusts at this step: its copies, shifted, and its own plan.

        Delivers the plans that have arrived by this step first.
        """
        arrived = [m for m in self.in_flight if m[0] <= self.step]
        self.in_flight = [m for m in self.in_flight if m[0] > self.step]
        for _, j, i, message in arrived:
            if message.step > self.copies[j, i].step:
                self.copies[j, i] = message
        views = []
        for j in range(self.n):
            tau = own.copy()
            for i in range(self.n):
                if i != j:
                    copy = self.copies[j, i]
                    column = copy.column
                    for _ in range(self.step - copy.step):
                        column = shift(column)
                    tau[:, self.inputs[i]] = column
            views.append(tau)
        return views

    def exchange(self, views: list[np.ndarray], sender: int, column: np.ndarray) -> None:
        """Within the step: ``sender``'s new plan ``column`` to every other receiver's view.

        The copies that later steps read are the plans sent between steps, not these.
        """
        i = self.inputs[sender]
        for j in range(self.n):
            if j == sender or not self._lost():
                views[j][:, i] = column

    def next_step(self, current: np.ndarray, fresh: bool) -> list[np.ndarray]:
        """A step begins: the plans ``current`` meant for it were sent; the views it reads.

        ``fresh``: step 1 (or a restart after a fallback): ``current`` is the initial plan.
        """
        if self.started:
            self.step += 1
        self.started = True
        if fresh:
            self.start(current)
        else:
            self.send(current, self.step)
        return self.views(current)

    def fit(self, fitted) -> None:
        """Every copy and plan in flight through ``fitted`` (a change of N)."""
        for key, copy in self.copies.items():
            self.copies[key] = _Copy(fitted(copy.column), copy.step)
        self.in_flight = [(at, j, i, _Copy(fitted(m.column), m.step))
                          for at, j, i, m in self.in_flight]
