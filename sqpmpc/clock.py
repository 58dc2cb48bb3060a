"""Clocks for real-time logic: the wall clock, or a deterministic cost clock.

A controller that decides by time (rDMPC's deadline stops and its i_SQP,max adaptation,
Algorithm 3) reads one :class:`Clock`. On the wall clock its result depends on the
machine and its load; on a :class:`CostClock` every SQP solve and every step is charged
a time from a :class:`CostModel`, so two runs with the same inputs and the same model
give the same result on any machine, under any load.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Protocol

from .errors import InvalidParameterError, unknown_name
from .validation import positive_float

#: Clock names accepted where a clock is chosen by name (``--clock``).
CLOCKS = ("cost", "wall")


@dataclass(frozen=True)
class CostModel:
    """The time a cost clock charges, linear in the work counted.

    A solve of n = N nu decision variables that took ``i_sqp`` SQP iterations and
    ``i_qp`` QP iterations in all costs
    ``solve_s + n (sqp_iteration_s i_sqp + qp_iteration_s i_qp)``; a control step adds
    ``step_s`` for the controller's own work around its solves. The defaults are fixed
    constants, not a fit, so that the documented cost-clock figures repeat;
    ``python -m experiments.clock_calibration`` fits the four to a machine
    (docs/distributed.md, "The cost clock's constants", gives this machine's fit).
    """

    step_s: float = 60e-6  #: the controller's own work per step (s)
    solve_s: float = 25e-6  #: fixed cost of one SQP solve (s)
    sqp_iteration_s: float = 0.6e-6  #: per SQP iteration and decision variable (s)
    qp_iteration_s: float = 0.02e-6  #: per QP iteration and decision variable (s)

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            positive_float(value, f"cost model {name} (s)", allow_zero=True)

    def solve_cost(self, n_decision: int, sqp_iterations: int, qp_iterations: int) -> float:
        """Seconds charged for one solve."""
        return self.solve_s + n_decision * (self.sqp_iteration_s * sqp_iterations
                                            + self.qp_iteration_s * qp_iterations)


class Clock(Protocol):
    """What real-time logic reads: the time, and where the time comes from."""

    @property
    def name(self) -> str:
        """``cost`` or ``wall``."""
        ...

    @property
    def repeatable(self) -> bool:
        """Whether the same inputs give the same readings."""
        ...

    @property
    def model(self) -> CostModel | None:
        """What a cost clock charges; None on the wall clock."""
        ...

    def now(self) -> float:
        """The time (s)."""
        ...

    def charge(self, seconds: float) -> None:
        """Advance a cost clock by ``seconds``; the wall clock advances by itself."""
        ...

    def reset(self) -> None:
        """Start a cost clock again from zero (a controller's reset); the wall clock runs on."""
        ...


class WallClock:
    """``time.perf_counter``: real time, not repeatable."""

    name = "wall"
    repeatable = False
    model = None

    def now(self) -> float:
        """``time.perf_counter()`` (s)."""
        return time.perf_counter()

    def charge(self, seconds: float) -> None:
        """Nothing: real time passes by itself."""

    def reset(self) -> None:
        """Nothing: real time runs on."""


class CostClock:
    """A clock that advances only by the costs charged to it: repeatable anywhere."""

    name = "cost"
    repeatable = True

    def __init__(self, model: CostModel | None = None) -> None:
        self.model = model or CostModel()
        self._t = 0.0

    def now(self) -> float:
        """The sum of the charges so far (s)."""
        return self._t

    def charge(self, seconds: float) -> None:
        """Advance by ``seconds`` (s)."""
        self._t += seconds

    def reset(self) -> None:
        """Back to zero, so that a rerun reads the same times bit for bit."""
        self._t = 0.0


def make_clock(clock: str | Clock) -> Clock:
    """A clock by name (:data:`CLOCKS`), or ``clock`` itself if it is a clock object."""
    if isinstance(clock, str):
        if clock == "cost":
            return CostClock()
        if clock == "wall":
            return WallClock()
        raise unknown_name("clock", clock, CLOCKS)
    missing = [a for a in ("name", "repeatable", "model", "now", "charge", "reset")
               if not hasattr(clock, a)]
    if missing:
        raise InvalidParameterError(
            f"a clock needs {', '.join(missing)}, which {type(clock).__name__} lacks; pass "
            "'cost', 'wall' or an object like sqpmpc.clock.CostClock")
    return clock
