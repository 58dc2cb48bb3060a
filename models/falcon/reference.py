"""Reference augmentation (6) and reference thrust (17) of the Falcon."""

from __future__ import annotations

import numpy as np
from numba import carray, cfunc, njit, types

from models.trajectories import PlanarTrajectory
from sqpmpc.errors import NonFiniteError
from sqpmpc.vehicle import REFERENCE_FOUND, REFERENCE_MISSED, ReferenceKernel

from .parameters import FALCON, FalconParameters

TWO_PI = 2.0 * np.pi
_ON_GRID, _OFF_GRID, _NOT_FINITE = range(3)
#: The head of the lookup's data: [sample period (s), table rows, nx], then x_d row-major.
_HEAD = 3
_NX = 6  #: [x_d, y_d, psi_d, u_d, v_d, r_d] of (6)
_HEADING = 2  #: psi_d's column, moved to the vehicle's branch
_D = types.CPointer(types.float64)


@njit(cache=True, nogil=True, inline="always")
def _grid_index(t, period):
    """``(k, status)``: k with t = k period (to 1e-9 s), or why t is not on the grid."""
    if not np.isfinite(t):
        return 0, _NOT_FINITE
    r = np.rint(t / period)
    if r < 0 or abs(r * period - t) > 1e-9:
        return 0, _OFF_GRID
    return np.int64(r), _ON_GRID


@njit(cache=True, nogil=True)
def _grid_indices(t, period):
    """Indices k with t = k period (to 1e-9 s), and whether t is on the grid at all."""
    k = np.empty(t.size, dtype=np.int64)
    for i in range(t.size):
        k[i], status = _grid_index(t[i], period)
        if status != _ON_GRID:
            return k, status
    return k, _ON_GRID if t.size else _OFF_GRID


@njit(cache=True, nogil=True, inline="always")
def _branch_turns(heading_now, heading_ref):
    """Python's ``round((heading_now - heading_ref) / 2 pi)`` (to even) as a float."""
    return np.rint((heading_now - heading_ref) / TWO_PI)


@cfunc(types.int32(types.int64, types.int64, _D, types.float64, types.float64, _D, _D),
       cache=True)
def _states_into(n_times, nx, data_ptr, t0, dt, x_now, x_ref):
    """:meth:`FalconReference.states` at t0 + k dt from its table (a ReferenceKernel's)."""
    head = carray(data_ptr, (_HEAD,))
    period, rows = head[0], np.int64(head[1])
    if nx != np.int64(head[2]) or n_times < 1:
        return REFERENCE_MISSED
    table = carray(data_ptr, (_HEAD + rows * nx,))[_HEAD:]
    out = carray(x_ref, (n_times, nx))
    for i in range(n_times):
        k, status = _grid_index(t0 + np.float64(i) * dt, period)
        if status != _ON_GRID or k >= rows:
            return REFERENCE_MISSED
        for j in range(nx):
            out[i, j] = table[k * nx + j]
    turns = _branch_turns(carray(x_now, (nx,))[_HEADING], out[0, _HEADING])
    if turns != 0.0:
        for i in range(n_times):
            out[i, _HEADING] += TWO_PI * turns
    return REFERENCE_FOUND


class FalconReference:
    """x_d(t) of (6) with psi_d unwrapped continuously, and tau_d(t) of (17).

    Parameters
    ----------
    trajectory : PlanarTrajectory
        Desired position p(t) (m); checked against Assumption 1 on ``[0, duration]``.
    parameters : FalconParameters
        Model of the controller, used by (17).
    duration : float
        Time span (s) on which the trajectory is checked.
    """

    def __init__(self, trajectory: PlanarTrajectory, parameters: FalconParameters = FALCON,
                 duration: float = 60.0, sample_period: float = 0.1) -> None:
        trajectory.check_assumption_1(duration)
        self.trajectory = trajectory
        self.parameters = parameters
        self.name = trajectory.name
        self.sample_period = float(sample_period)
        self._grid_t = np.empty(0)
        self._grid_psi = np.empty(0)
        self._extend_grid(max(duration, 1.0))
        #: the compiled lookup's data (:data:`_HEAD`, then the x_d table), replaced as it grows
        self._lookup_data = np.array([self.sample_period, 0.0, _NX])
        #: augment() and tau_d ("forces") at t = k delta, k < its length; grown on demand;
        #: x_d is a view of the lookup's data
        self._tables: dict[str, np.ndarray] = {"x_d": self._lookup_data[_HEAD:].reshape(0, _NX)}

    # -- tables on the sampling grid: the controllers ask for t = k delta only ---------
    def _grid_index(self, t: np.ndarray):
        k, status = _grid_indices(t, self.sample_period)
        if status == _NOT_FINITE:
            raise NonFiniteError(f"reference times must be finite seconds, got {t!r}; "
                                 "check the time passed to the controller")
        if status == _OFF_GRID:
            return None
        needed = int(k.max()) + 1
        if needed > self._tables["x_d"].shape[0]:
            grid = np.arange(max(2 * needed, 512)) * self.sample_period
            augmented = self._augment(grid)
            x_d = self._publish(augmented["x_d"])
            self._tables = {**augmented, "x_d": x_d, "forces": self._forces_of(augmented)}
        return k

    def _publish(self, x_d: np.ndarray) -> np.ndarray:
        """The lookup's data with the table ``x_d``; the old data miss from now on."""
        self._lookup_data[1] = 0.0  # no rows: a controller holding them looks up again
        rows = x_d.shape[0]
        data = np.empty(_HEAD + rows * _NX)
        data[:_HEAD] = self.sample_period, rows, _NX
        table = data[_HEAD:].reshape(rows, _NX)
        table[...] = x_d
        self._lookup_data = data
        return table

    def states_kernel(self) -> ReferenceKernel | None:
        """:meth:`states` compiled, on the sampling grid (sqpmpc.vehicle.ReferenceKernel).

        It finds the times ``t0 + k dt`` that are grid points of the table in hand, and
        misses any other (Python's :meth:`states` then evaluates them, growing the table).
        None for a subclass whose own :meth:`states` the kernel would not compute.
        """
        if type(self).states is not FalconReference.states:
            return None
        return ReferenceKernel(_STATES_INTO, self._lookup_data)

    # -- heading unwrapping -------------------------------------------------------------
    def _extend_grid(self, t_end: float) -> None:
        t = np.arange(0.0, t_end + 0.02, 0.005)
        d = self.trajectory.derivatives(t)
        self._grid_t = t
        self._grid_psi = np.unwrap(np.arctan2(d[1, :, 1], d[1, :, 0]))

    def _unwrapped_heading(self, t: np.ndarray, raw: np.ndarray) -> np.ndarray:
        if t.size and t.max() > self._grid_t[-1]:
            self._extend_grid(2.0 * float(t.max()))
        continuous = np.interp(t, self._grid_t, self._grid_psi)
        return raw + TWO_PI * np.round((continuous - raw) / TWO_PI)

    # -- (6) ----------------------------------------------------------------------------
    def augment(self, t) -> dict[str, np.ndarray]:
        """Reference quantities at times ``t`` (s).

        Returns ``x_d`` (len, 6) = [x_d, y_d, psi_d, u_d, v_d, r_d] of (6),
        ``eta_d_dot`` = [xdot_d, ydot_d, r_d], ``eta_d_ddot`` = [xddot_d, yddot_d, rdot_d]
        and ``nu_d_dot`` = [udot_d, 0, rdot_d].
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        k = self._grid_index(t)
        if k is not None:  # copies: callers may change the arrays they get
            return {name: table[k] for name, table in self._tables.items() if name != "forces"}
        return self._augment(t)

    def _augment(self, t: np.ndarray) -> dict[str, np.ndarray]:
        p, p1, p2, p3 = self.trajectory.derivatives(t)
        xd1, yd1 = p1[:, 0], p1[:, 1]
        xd2, yd2 = p2[:, 0], p2[:, 1]
        xd3, yd3 = p3[:, 0], p3[:, 1]
        speed2 = xd1**2 + yd1**2
        u_d = np.sqrt(speed2)
        cross = xd1 * yd2 - yd1 * xd2
        r_d = cross / speed2
        udot_d = (xd1 * xd2 + yd1 * yd2) / u_d
        rdot_d = ((xd1 * yd3 - yd1 * xd3) * speed2
                  - 2.0 * cross * (xd1 * xd2 + yd1 * yd2)) / speed2**2
        psi_d = self._unwrapped_heading(t, np.arctan2(yd1, xd1))
        x_d = np.column_stack([p[:, 0], p[:, 1], psi_d, u_d, np.zeros_like(u_d), r_d])
        return {
            "x_d": x_d,
            "eta_d_dot": np.column_stack([xd1, yd1, r_d]),
            "eta_d_ddot": np.column_stack([xd2, yd2, rdot_d]),
            "nu_d_dot": np.column_stack([udot_d, np.zeros_like(u_d), rdot_d]),
        }

    def states(self, t, x_now: np.ndarray | None = None) -> np.ndarray:
        """x_d(t) of (6), shape (len, 6); psi_d shifted by 2 pi k to lie nearest ``x_now[2]``.

        Heading errors are compared modulo 2 pi, so the reference heading is moved to the
        branch closest to the vehicle's heading at the first time.
        """
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        k = self._grid_index(t)
        x_d = self._tables["x_d"][k] if k is not None else self._augment(t)["x_d"]
        if x_now is not None:
            turns = _branch_turns(float(x_now[2]), float(x_d[0, 2]))  # the kernel's rule
            if turns:
                x_d[:, 2] += TWO_PI * turns
        return x_d

    # -- (17) ---------------------------------------------------------------------------
    def forces(self, t) -> np.ndarray:
        """Reference thrust tau_d(t) of (17), shape (len, 3); see :meth:`_forces_of`."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        k = self._grid_index(t)
        return self._tables["forces"][k] if k is not None else self._forces_of(self._augment(t))

    def _forces_of(self, a: dict[str, np.ndarray]) -> np.ndarray:
        r"""Reference thrust tau_d = M nu_d_dot + C(nu_d) nu_d + D(nu_d) nu_d of (17), v_d = 0.

        .. math:: F_{ud} = M_{\dot u}\dot u_d + X_u u_d + D_u u_d|u_d|,\quad
                  F_{vd} = M_{\dot u} u_d r_d,\quad
                  F_{rd} = M_{\dot r}\dot r_d + N_r r_d + D_r r_d|r_d|
        """
        P = self.parameters
        u_d, r_d = a["x_d"][:, 3], a["x_d"][:, 5]
        udot_d, rdot_d = a["nu_d_dot"][:, 0], a["nu_d_dot"][:, 2]
        return np.column_stack([
            P.M_udot * udot_d + P.X_u * u_d + P.D_u * u_d * np.abs(u_d),
            P.M_udot * u_d * r_d,
            P.M_rdot * rdot_d + P.N_r * r_d + P.D_r * r_d * np.abs(r_d),
        ])


def _address(function) -> int:
    """The C address of a compiled ``cfunc``."""
    return int(function.address)


_STATES_INTO = _address(_states_into)  #: the compiled lookup's address
