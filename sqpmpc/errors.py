"""The package's exception tree: one base class, subclasses of ValueError/TypeError.

Messages say what was expected, what was given, and how to fix it.
"""

from __future__ import annotations


class SQPMPCError(Exception):
    """Base class of every error raised by sqpmpc."""


class InvalidParameterError(SQPMPCError, ValueError):
    """A number, weight, bound or setting outside its valid range."""


class DimensionError(SQPMPCError, ValueError):
    """An array of the wrong shape."""


class NonFiniteError(InvalidParameterError):
    """NaN or inf where a finite value is required."""


class UnknownNameError(SQPMPCError, ValueError):
    """A controller, trajectory, backend or setting name that does not exist."""


class TrajectoryError(InvalidParameterError):
    """A reference trajectory that violates Assumption 1 of the paper."""


class BackendError(SQPMPCError, RuntimeError):
    """A QP backend raised; the original exception is chained as ``__cause__``."""


def unknown_name(kind: str, given: object, known: list[str] | tuple[str, ...]) -> UnknownNameError:
    """Build the error for an unknown ``kind`` name, listing the known ones."""
    return UnknownNameError(f"unknown {kind} {given!r}; expected one of: {', '.join(known)}")
