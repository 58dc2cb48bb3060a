"""The SQP workspace: every array of one solver, packed once into one numba record.

Compiled code reads a :class:`Workspace` (a numba ``structref``); Python keeps a
:class:`WorkspaceArrays` of the same numpy arrays, so it writes a solve's inputs and
reads its outcome without a call into compiled code. Two fields are not arrays but
choices fixed at set-up, None or a value (``sparse``, ``exact``): numba prunes a branch on
``is None`` before it types it, so each solver compiles only the formulation and the
Hessian it uses. Scalars live in three one-entry structured arrays, typed records both
sides read by field name:

- ``settings`` (:data:`SETTINGS`): the solver's constants;
- ``options`` (:data:`OPTIONS`): one solve's iteration cap and deadline;
- ``state`` (:class:`Outcome`): where the loop stands, and at its end how it ended.

The compiled drivers' fields come last: OSQP's C solver (its handle, views of its
solution and info memory) and the buffers of the QP in OSQP's own form, then DAQP's C
problem likewise; a driver leaves the other solver's fields empty. Last come a
controller's step's fields (:mod:`sqpmpc.closed_loop`): its warm start, the plan it
applied, the command it chose and its allocation, and the reference lookup that gives its
x_ref; empty unless a controller attached them.

A call with one record costs less than one with its arrays spelled out: the dispatch of
a numba function grows with the number of arguments (docs/engine.md, "The workspace").
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import NamedTuple, Protocol, get_type_hints

import numba
import numpy as np
from numba import njit, types
from numba.experimental import structref

from .closed_loop import CLOSED_LOOP


class Outcome(NamedTuple):
    """Where an SQP solve stands; after the solve, how it ended (the ``state`` record)."""

    status: int  #: a status code of :mod:`sqpmpc.kernel` (RUNNING while the loop goes on)
    detail: int  #: which test ended a MINIMAL_STEP solve (kernel.STEP_SMALL, ...)
    iteration: int  #: QPs solved
    J: float  #: cost at the iterate
    kkt: float  #: stationarity residual at the last QP's duals (scaled inputs)
    step: float  #: the last QP's step, max |dz| (scaled inputs)
    alpha: float  #: the last step length
    slope: float  #: the last directional derivative grad . d
    feasible: bool  #: whether the iterate meets the general rows
    initially_feasible: bool  #: whether the initial guess met them
    has_duals: bool  #: whether the last QP gave multipliers
    rti_ok: bool  #: whether the RTI preparation is finite
    qp_seconds: float  #: time in the QP solves, their data hand-over included (s)


_entries: dict[tuple, object] = {}
_KINDS = {int: np.int64, float: np.float64, bool: np.bool_}
#: The ``state`` record's dtype, field by field that of :class:`Outcome`.
STATE = np.dtype([(name, _KINDS[kind]) for name, kind in get_type_hints(Outcome).items()])
#: The solver's constants: loop settings, the exact Hessian's floor, the dynamics rows.
SETTINGS = np.dtype([("kkt_tol", np.float64), ("step_tol", np.float64),
                     ("armijo", np.float64), ("backtrack", np.float64),
                     ("min_alpha", np.float64), ("decrease_rtol", np.float64),
                     ("eigen_floor", np.float64),
                     ("n_dyn", np.int64)])
#: One solve's options: the iteration cap and the deadline (sqpmpc.kernel.past_deadline).
OPTIONS = np.dtype([("max_iter", np.int64), ("deadline_kind", np.int64),
                    ("deadline", np.float64), ("cost_start", np.float64),
                    ("cost_sqp", np.float64), ("cost_qp", np.float64), ("clock", np.int64)])


@dataclass
class WorkspaceArrays:
    """The arrays of one solver, in the field order of :class:`Workspace`."""

    #: the sparse formulation: True; the condensed one: None (its type prunes the other's
    #: code before numba types it, so a solver compiles only its own formulation)
    sparse: bool | None
    #: the exact Hessian's convexification (kernel.EXACT_MIRROR or EXACT_PROJECT); the
    #: Gauss-Newton Hessian: None, whose type prunes the exact Hessian's code likewise
    exact: int | None
    model: np.ndarray  #: the model's kernel addresses (linearize, rollout, stage_hessian)
    model_data: np.ndarray  #: the model's constants
    W: np.ndarray  #: stage weights (N + 1, nx, nx)
    R: np.ndarray  #: input weight (nu, nu)
    scale: np.ndarray  #: each input's scale (N nu,)
    settings: np.ndarray  #: :data:`SETTINGS` record
    to_csc: np.ndarray  #: sparse: the constraint value of each CSC slot (empty: condensed)
    x0: np.ndarray  #: initial state (nx,)
    x_ref: np.ndarray  #: (N + 1, nx)
    u_ref: np.ndarray  #: (N, nu)
    params: np.ndarray  #: (N, n_params)
    G: np.ndarray  #: general rows (m, N nu)
    g: np.ndarray  #: (m,)
    lb: np.ndarray  #: this solve's input bounds (N, nu)
    ub: np.ndarray  #: (N, nu)
    U: np.ndarray  #: the iterate (N, nu): the initial guess in, the solution out
    x0_feedback: np.ndarray  #: RTI: the measured state (nx,)
    options: np.ndarray  #: :data:`OPTIONS` record
    state: np.ndarray  #: :data:`STATE` record
    X: np.ndarray  #: states under U (N + 1, nx)
    grad: np.ndarray  #: cost gradient in U (N nu,)
    dz: np.ndarray  #: the last QP's step in the scaled inputs (N nu,)
    y: np.ndarray  #: the last QP's duals of the input bounds and general rows (N nu + m,)
    Gs: np.ndarray  #: the general rows in the scaled inputs (m, N nu)
    U_try: np.ndarray  #: the line search's accepted point (N, nu)
    X_try: np.ndarray  #: its states (N + 1, nx)
    qp_iters: np.ndarray  #: each QP's own iteration count (-1: not reported)
    q: np.ndarray  #: the QP's linear term
    lower: np.ndarray  #: the QP's row bounds, unclamped (OSQP's row order)
    upper: np.ndarray
    H: np.ndarray  #: condensed: the scaled Hessian (N nu, N nu); sparse: (0, 0)
    A_values: np.ndarray  #: sparse: the constraint matrix in CSC order; condensed: empty
    sensitivity: np.ndarray  #: RTI: how x0 enters the QP (condensed Gx, sparse A_0)
    q_prepared: np.ndarray  #: RTI: the linear term at the predicted x0
    # OSQP's C solver as the compiled driver reaches it, and the QP in OSQP's own form;
    # empty on the plain driver (:meth:`sqpmpc.compiled.CompiledSQP.link` fills them)
    handle: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  #: addresses
    osqp_status: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  #: status_val
    osqp_iter: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  #: ADMM iterations
    osqp_update_time: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: info (s)
    osqp_solve_time: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: info (s)
    osqp_x: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: OSQP's primal solution
    osqp_y: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: OSQP's dual solution
    osqp_lower: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: clamped row bounds
    osqp_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    Px: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: condensed P, CSC order
    Ax: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: condensed [I; G S], CSC
    y_warm: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: the last usable duals
    x_warm: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: primal warm start (0)
    #: the QP solver's own set-up/update and solve seconds in one solve
    qp_times: np.ndarray = field(default_factory=lambda: np.zeros(2))
    #: the last QP's status (OSQP's status_val, -1: its data refused; DAQP's exit flag;
    #: sqpmpc.compiled.NO_QP: not solved)
    qp_code: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    triu_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  #: of Px
    triu_cols: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    input_columns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  #: in z
    # DAQP's C problem as the compiled driver reaches it (sqpmpc.qp.daqp_c.CDAQP); empty
    # on every other driver
    daqp_handle: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  #: addresses
    daqp_sense: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  #: states
    daqp_lower: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: clamped bounds
    daqp_upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    daqp_x: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: DAQP's solution
    daqp_lam: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: its multipliers
    daqp_exitflag: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  #: result
    daqp_iter: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int32))  #: result
    daqp_setup_time: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: result (s)
    daqp_solve_time: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: result (s)
    # a controller's step around the solve (:mod:`sqpmpc.closed_loop`); inactive and
    # empty but for a solver a controller attached (SQPSolver.attach_command)
    closed_loop: np.ndarray = field(default_factory=lambda: np.zeros(1, CLOSED_LOOP))
    guess: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: the warm start
    previous: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: applied plan
    computed: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: solve's u(0) (N)
    chosen: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: to apply, unclipped
    thrusts: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: applied, clipped (N)
    tau: np.ndarray = field(default_factory=lambda: np.zeros(0))  #: B thrusts (N, N, N m)
    command_map: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: B of (5)
    #: a controller's reference lookup (sqpmpc.vehicle.ReferenceKernel): [its address], or
    #: empty; and the data it reads
    reference: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    reference_data: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def pack(self) -> Workspace:
        """The compiled record of these arrays (they are shared, not copied)."""
        return Workspace(*(getattr(self, f.name) for f in fields(self)))


class QPData(Protocol):
    """A QP of an SQP iteration as the workspace holds it (:mod:`sqpmpc.workspace`)."""

    q: np.ndarray  #: the linear term
    lower: np.ndarray  #: row bounds, unclamped: [dynamics (sparse); inputs; general rows]
    upper: np.ndarray
    H: np.ndarray  #: condensed: the scaled Hessian
    Gs: np.ndarray  #: the general rows in the scaled inputs (m, N nu)
    A_values: np.ndarray  #: sparse: the constraint matrix's values in CSC order


@structref.register
class WorkspaceType(types.StructRef):
    """numba's type of :class:`Workspace`."""

    def preprocess_fields(self, fields):
        """The fields' types, literal values widened (a record holds any value)."""
        return tuple((name, types.unliteral(kind)) for name, kind in fields)


class Workspace(structref.StructRefProxy):
    """The compiled record of a :class:`WorkspaceArrays` (built by its ``pack``)."""

    def __new__(cls, *arrays):
        """The record of ``arrays``, in the field order of :class:`WorkspaceArrays`."""
        return _new_workspace(*arrays)


structref.define_constructor(Workspace, WorkspaceType,
                             [f.name for f in fields(WorkspaceArrays)])
structref.define_boxing(WorkspaceType, Workspace)


@njit(cache=True)
def _new_workspace(*arrays):
    return Workspace(*arrays)


def entry_point(function, *args):
    """``function``'s compiled entry for the types of ``args``, bypassing numba's dispatch.

    A call through the entry skips the dispatcher's typing of the arguments, which for
    a workspace costs far more than the call (docs/engine.md, "The workspace"). The
    caller passes arguments of these types only.
    """
    signature = tuple(numba.typeof(a) for a in args)
    key = (function, signature)
    if key not in _entries:
        function.compile(signature)
        _entries[key] = function.overloads[signature].entry_point
    return _entries[key]
