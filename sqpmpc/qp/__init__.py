"""QP backends behind one interface: native OSQP and every solver qpsolvers has installed."""

from __future__ import annotations

import qpsolvers

from ..errors import UnknownNameError
from .base import QPBackend, QPSolution, QPStatus
from .osqp_native import OSQPBackend, OSQPSettings
from .qpsolvers_backend import QpsolversBackend

__all__ = ["QPBackend", "QPSolution", "QPStatus", "OSQPBackend", "OSQPSettings",
           "QpsolversBackend", "available_backends", "make_backend"]


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend`: ``osqp`` (native) and qpsolvers' installed ones.

    qpsolvers' own OSQP path is ``qpsolvers:osqp``.
    """
    names = ["osqp"]
    for solver in qpsolvers.available_solvers:
        names.append("qpsolvers:osqp" if solver == "osqp" else solver)
    return names


def make_backend(name: str | QPBackend = "osqp", **options) -> QPBackend:
    """A fresh backend by name, or ``name`` itself if it is already a backend object."""
    if not isinstance(name, str):
        return name
    if name == "osqp":
        return OSQPBackend(OSQPSettings.from_options(**options))
    solver = "osqp" if name == "qpsolvers:osqp" else name
    if solver in qpsolvers.available_solvers and name != "osqp":
        return QpsolversBackend(solver, **options)
    known = available_backends()
    installable = f"{name}_solve_qp" in qpsolvers.solvers.__all__
    hint = f"; pip install qpsolvers[{name}]" if installable else ""
    raise UnknownNameError(
        f"QP backend {name!r} is not installed (installed: {', '.join(known)}){hint}"
    )
