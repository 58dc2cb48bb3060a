"""The plain driver: :mod:`sqpmpc.kernel`'s loop with each QP on a Python backend.

Every qpsolvers backend runs here, and native OSQP with ``compiled=False``. The loop and
every decision are the compiled driver's (:mod:`sqpmpc.compiled`), called one step at a
time: between them, the driver hands the workspace's QP to an
:class:`sqpmpc.iteration_qp.IterationQP` and copies its step and duals back.
"""

from __future__ import annotations

import time

from . import kernel
from .callbacks import PythonKernels
from .iteration_qp import IterationQP
from .workspace import WorkspaceArrays, entry_point

#: The types of a QP's outcome as the compiled steps take it: (usable, iterations, has_duals).
_OUTCOME = (True, 0, True)


class PlainSQP:
    """The plain driver of one solver.

    Parameters
    ----------
    qp : IterationQP
        The formulation's QP on its backend.
    arrays : WorkspaceArrays
        The solver's workspace.
    callbacks : PythonKernels, optional
        The model's callbacks, when it has no C kernels: their exceptions are raised
        here, after the compiled call that met them.
    rti : bool
        Whether the RTI steps' entries are loaded here too; else at the first
        :meth:`prepare`.
    """

    def __init__(self, qp: IterationQP, arrays: WorkspaceArrays,
                 callbacks: PythonKernels | None, rti: bool = False) -> None:
        self.qp = qp
        self.arrays = arrays
        self.ws = arrays.pack()  #: the packed workspace the compiled steps take
        self._callbacks = callbacks
        self._failure = ""  #: why the last QP gave no step
        self._phases = (0.0, 0.0)  #: the backend's phase times when the solve began
        # the steps' compiled entries, loaded here, where no step is timed
        self._look_up = entry_point(kernel.look_up_entry, self.ws)
        self._begin = entry_point(kernel.begin_entry, self.ws)
        self._after_qp = entry_point(kernel.after_qp_entry, self.ws, *_OUTCOME)
        self._rti: tuple | None = None  #: the RTI steps' entries, once loaded
        if rti:
            self.rti_entries()

    def rti_entries(self) -> tuple:
        """The RTI steps' entries (prepare, shift, step), loaded on first use."""
        if self._rti is None:
            ws = self.ws
            self._rti = (entry_point(kernel.rti_prepare_entry, ws),
                         entry_point(kernel.rti_shift_entry, ws),
                         entry_point(kernel.rti_step_entry, ws, *_OUTCOME))
        return self._rti

    def repack(self) -> None:
        """Pack the workspace again, after one of its arrays was replaced."""
        self.ws = self.arrays.pack()

    def solve(self) -> None:
        """One SQP solve: the shared steps, a backend QP between them.

        A controller's step that looks its reference up and misses solves nothing.
        """
        if not self._look_up(self.ws):
            return
        self._phases = self._phase_time()
        self._call(self._begin, self.ws)
        while self.arrays.state[0]["status"] == kernel.RUNNING:
            self._call(self._after_qp, self.ws, *self._solve_qp())

    def prepare(self) -> None:
        """RTI preparation."""
        self._call(self.rti_entries()[0], self.ws)

    def feedback(self) -> None:
        """RTI feedback: the prepared QP at the measured state, one full step."""
        self._phases = self._phase_time()
        self._failure = kernel.UNSOLVED
        self.arrays.state[0]["qp_seconds"] = 0.0
        _, shift, step = self.rti_entries()
        outcome = (False, 0, False)
        if self._call(shift, self.ws):
            outcome = self._solve_qp()
        self._call(step, self.ws, *outcome)

    def qp_failure(self) -> str:
        """Why the last QP gave no step, in its backend's words."""
        return self._failure

    def backend_seconds(self) -> tuple[float, float]:
        """The backend's own update and solve seconds in the last solve."""
        update, solve = self._phase_time()
        return update - self._phases[0], solve - self._phases[1]

    def _phase_time(self) -> tuple[float, float]:
        phase = self.qp.phase_time
        return phase["update"], phase["solve"]

    def _solve_qp(self) -> tuple[bool, int, bool]:
        """The workspace's QP on the backend: ``(usable, iterations, has_duals)``."""
        a = self.arrays
        start = time.perf_counter()
        qp = self.qp.solve(a)
        usable = qp.status.usable and qp.x is not None
        if usable:
            a.dz[:] = qp.x
        if qp.y is not None:
            a.y[:] = qp.y
        self._failure = qp.message or qp.status.value
        a.state[0]["qp_seconds"] += time.perf_counter() - start
        iterations = kernel.NOT_REPORTED if qp.iterations is None else int(qp.iterations)
        return bool(usable), iterations, qp.y is not None

    def _call(self, entry, *args):
        result = entry(*args)
        if self._callbacks is not None:
            self._callbacks.reraise()
        return result

