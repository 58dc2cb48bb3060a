"""QP backends behind one interface: native OSQP and every solver qpsolvers has installed."""

from __future__ import annotations

from ..errors import InvalidParameterError, UnknownNameError
from .base import QPBackend, QPSolution, QPStatus
from .clarabel_native import ClarabelBackend
from .daqp_native import DAQPBackend
from .osqp_native import OSQPBackend, OSQPSettings
from .qpsolvers_backend import QpsolversBackend, qpsolvers_module

__all__ = ["QPBackend", "QPSolution", "QPStatus", "ClarabelBackend", "DAQPBackend",
           "OSQPBackend", "OSQPSettings", "QpsolversBackend", "available_backends",
           "make_backend"]

#: Solvers with a native backend here; their qpsolvers path is ``qpsolvers:<name>``.
NATIVE = ("osqp", "clarabel", "daqp")
#: The native backends beside OSQP's, which :func:`make_backend` builds from its settings.
_NATIVE_CLASSES: dict[str, type[ClarabelBackend] | type[DAQPBackend]] = {
    "clarabel": ClarabelBackend, "daqp": DAQPBackend}


def available_backends() -> list[str]:
    """Names accepted by :func:`make_backend`.

    ``osqp`` (native, the compiled path), ``clarabel`` and ``daqp`` (native, when
    installed), and every solver qpsolvers finds; a solver with a native backend is
    reached through qpsolvers as ``qpsolvers:<name>``.
    """
    installed = qpsolvers_module().available_solvers
    names = ["osqp"] + [n for n in ("clarabel", "daqp") if n in installed]
    for solver in installed:
        names.append(f"qpsolvers:{solver}" if solver in NATIVE else solver)
    return names


def make_backend(name: str | QPBackend = "osqp", **options) -> QPBackend:
    """A fresh backend by name, or ``name`` itself if it is already a backend object."""
    if not isinstance(name, str):
        missing = [a for a in ("name", "eps", "phase_time", "solve") if not hasattr(name, a)]
        if missing:
            raise InvalidParameterError(
                f"a QP backend object needs {', '.join(missing)}, which "
                f"{type(name).__name__} lacks; see sqpmpc.qp.QPBackend")
        return name
    if name == "osqp":
        return OSQPBackend(OSQPSettings.from_options(**options))
    qpsolvers = qpsolvers_module()
    if name in _NATIVE_CLASSES and name in qpsolvers.available_solvers:
        return _NATIVE_CLASSES[name](**options)
    solver = name.removeprefix("qpsolvers:")
    if solver in qpsolvers.available_solvers and (name.startswith("qpsolvers:")
                                                  or solver not in NATIVE):
        return QpsolversBackend(solver, **options)
    known = available_backends()
    installable = f"{name}_solve_qp" in qpsolvers.solvers.__all__
    hint = f"; pip install qpsolvers[{name}]" if installable else ""
    raise UnknownNameError(
        f"QP backend {name!r} is not installed (installed: {', '.join(known)}){hint}"
    )
