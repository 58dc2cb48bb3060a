"""A control step's status: ok, relaxed, or a fallback to the safe command with its reason.

Statuses are values of these types; their text (``ok``, ``relaxed``,
``fallback:<reason>``) is made only where a result file is written, and read back with
:meth:`StepStatus.parse`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from .. import closed_loop
from ..errors import InvalidParameterError
from ..sqp import SQPStatus


class Fallback(Enum):
    """Why a step applied the safe command instead of the solution it computed."""

    BACKEND_ERROR = "backend_error"  #: the QP backend raised
    QP_FAILED = "qp_failed"  #: a QP had no usable solution
    NUMERICAL_ERROR = "numerical_error"  #: NaN or inf in the model, the solution or the law
    THRUST_LIMIT = "thrust_limit"  #: the solution's thrusts lie beyond the limit
    CLIPPED = "clipped"  #: the command lay beyond its limit by more than PRECLIP_TOL
    DEADLINE = "deadline"  #: rDMPC: a subproblem was not solved before the deadline
    TIME_BUDGET = "time_budget"  #: rDMPC: the step overran t_max, so came too late

    @classmethod
    def of(cls, status: SQPStatus) -> Fallback:
        """The reason a solve with ``status`` gives no applicable solution.

        A usable status whose solution is not finite is a numerical error.
        """
        return cls.QP_FAILED if status is SQPStatus.QP_FAILED else cls.NUMERICAL_ERROR

    @classmethod
    def refused(cls, code: int, status: SQPStatus) -> Fallback | None:
        """The reason for a refusal ``code`` of :mod:`sqpmpc.closed_loop` (None: APPLIED).

        ``status`` is the solve's; an unusable one gives :meth:`of` its reason.
        """
        if code == closed_loop.UNUSABLE_STATUS:
            return cls.of(status)
        return _REFUSALS[code]


class Outcome(Enum):
    """What a step applied."""

    OK = "ok"  #: its own solution
    RELAXED = "relaxed"  #: its own solution, with a contraction condition relaxed to the box
    FALLBACK = "fallback"  #: the safe command


@dataclass(frozen=True)
class StepStatus:
    """A step's outcome, and for a fallback its reason."""

    outcome: Outcome
    reason: Fallback | None = None

    def __post_init__(self) -> None:
        if (self.reason is None) == (self.outcome is Outcome.FALLBACK):
            raise InvalidParameterError(
                f"a fallback needs a reason and only a fallback has one, got outcome "
                f"{self.outcome.value!r} with reason {self.reason!r}")

    @property
    def fell_back(self) -> bool:
        """Whether the step applied the safe command."""
        return self.outcome is Outcome.FALLBACK

    def __str__(self) -> str:
        """``ok``, ``relaxed`` or ``fallback:<reason>``, as result files write it."""
        if self.reason is None:
            return self.outcome.value
        return f"{self.outcome.value}:{self.reason.value}"

    @classmethod
    def parse(cls, text: str) -> StepStatus:
        """The status that :meth:`__str__` wrote as ``text``."""
        outcome, _, reason = text.partition(":")
        try:
            return cls(Outcome(outcome), Fallback(reason) if reason else None)
        except ValueError:
            known = ["ok", "relaxed", *(f"fallback:{r.value}" for r in Fallback)]
            raise InvalidParameterError(
                f"unknown step status {text!r}; expected one of: {', '.join(known)}") from None


OK = StepStatus(Outcome.OK)
RELAXED = StepStatus(Outcome.RELAXED)
#: Each refusal code's reason, but for UNUSABLE_STATUS's (the status's, Fallback.of).
_REFUSALS = {closed_loop.APPLIED: None, closed_loop.NOT_FINITE: Fallback.NUMERICAL_ERROR,
             closed_loop.BEYOND_LIMIT: Fallback.THRUST_LIMIT,
             closed_loop.BACKEND_RAISED: Fallback.BACKEND_ERROR}
#: One status per reason: statuses are values, so a step's is shared, not built.
_FALLBACKS = {reason: StepStatus(Outcome.FALLBACK, reason) for reason in Fallback}


def fallback(reason: Fallback) -> StepStatus:
    """The status of a step that fell back to the safe command for ``reason``."""
    return _FALLBACKS[reason]
