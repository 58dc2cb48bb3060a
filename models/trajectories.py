"""Smooth planar trajectories p(t) = [x_d(t), y_d(t)] with analytic derivatives to third order."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sqpmpc.errors import InvalidParameterError, NonFiniteError, TrajectoryError, unknown_name


class PlanarTrajectory:
    """A desired position p(t) in the plane (m) and its first three time derivatives."""

    name = "trajectory"

    def derivatives(self, t: np.ndarray) -> np.ndarray:
        """Return ``D`` of shape ``(4, len(t), 2)``: ``D[j]`` is the j-th derivative of p."""
        raise NotImplementedError

    def check_assumption_1(self, duration: float, min_speed: float = 1e-3) -> None:
        """Raise :class:`TrajectoryError` if the speed |pdot| falls below ``min_speed`` (m/s).

        Assumption 1 of the paper needs ||pdot(t)|| bounded away from zero: psi_d and
        r_d of (6) are undefined where the reference stops.
        """
        t = np.linspace(0.0, duration, max(2001, int(duration * 200) + 1))
        speed = np.hypot(*self.derivatives(t)[1].T)
        if not np.all(np.isfinite(speed)):
            raise NonFiniteError(f"trajectory {self.name!r} gives NaN or inf on [0, {duration}] s")
        k = int(np.argmin(speed))
        if speed[k] < min_speed:
            raise TrajectoryError(
                f"trajectory {self.name!r} violates Assumption 1: its speed is {speed[k]:.3g} m/s "
                f"at t = {t[k]:.3f} s, expected at least {min_speed} m/s everywhere on "
                f"[0, {duration}] s; give a trajectory that never stops"
            )


@dataclass(frozen=True)
class Sinusoid(PlanarTrajectory):
    """Case I (27): x_d = a t, y_d = b sin(w t)."""

    speed: float = 0.5  #: forward speed a (m/s)
    amplitude: float = 1.0  #: lateral amplitude b (m)
    frequency: float = 0.5  #: angular frequency w (rad/s)
    name = "sine"

    def derivatives(self, t):
        """Position (m) and its first three time derivatives at ``t`` (s), (4, len, 2)."""
        t = np.asarray(t, dtype=np.float64)
        a, b, w = self.speed, self.amplitude, self.frequency
        D = np.zeros((4, t.size, 2))
        D[0, :, 0] = a * t
        D[1, :, 0] = a
        s, c = np.sin(w * t), np.cos(w * t)
        D[0, :, 1] = b * s
        D[1, :, 1] = b * w * c
        D[2, :, 1] = -b * w**2 * s
        D[3, :, 1] = -b * w**3 * c
        return D


@dataclass(frozen=True)
class Lissajous(PlanarTrajectory):
    """x_d = a_x sin(w_x t), y_d = a_y sin(w_y t); Case II (28) is w_x = -0.5, w_y = 0.25."""

    amplitude_x: float = 1.0  #: (m)
    frequency_x: float = -0.5  #: (rad/s)
    amplitude_y: float = 1.0  #: (m)
    frequency_y: float = 0.25  #: (rad/s)
    name = "eight"

    def derivatives(self, t):
        """Position (m) and its first three time derivatives at ``t`` (s), (4, len, 2)."""
        t = np.asarray(t, dtype=np.float64)
        D = np.zeros((4, t.size, 2))
        for col, (a, w) in enumerate(((self.amplitude_x, self.frequency_x),
                                      (self.amplitude_y, self.frequency_y))):
            s, c = np.sin(w * t), np.cos(w * t)
            D[0, :, col] = a * s
            D[1, :, col] = a * w * c
            D[2, :, col] = -a * w**2 * s
            D[3, :, col] = -a * w**3 * c
        return D


@dataclass(frozen=True)
class Circle(PlanarTrajectory):
    """Counter-clockwise circle of ``radius`` (m) about ``center`` at angular rate ``rate``."""

    radius: float = 2.0  #: (m)
    rate: float = 0.25  #: (rad/s)
    center: tuple[float, float] = (0.0, 0.0)  #: (m)
    name = "circle"

    def __post_init__(self):
        if not self.radius > 0 or not np.isfinite(self.radius):
            raise InvalidParameterError(f"circle radius must be positive (m), got {self.radius!r}")

    def derivatives(self, t):
        """Position (m) and its first three time derivatives at ``t`` (s), (4, len, 2)."""
        t = np.asarray(t, dtype=np.float64)
        R, w = self.radius, self.rate
        c, s = np.cos(w * t), np.sin(w * t)
        D = np.empty((4, t.size, 2))
        D[0, :, 0], D[0, :, 1] = self.center[0] + R * c, self.center[1] + R * s
        D[1, :, 0], D[1, :, 1] = -R * w * s, R * w * c
        D[2, :, 0], D[2, :, 1] = -R * w**2 * c, -R * w**2 * s
        D[3, :, 0], D[3, :, 1] = R * w**3 * s, -R * w**3 * c
        return D


class ClosedSpline(PlanarTrajectory):
    """Closed quintic spline through waypoints, traversed at a nominal speed.

    Periodic quintic (C^4), so the derivatives to third order are continuous; knot
    times follow the chord lengths divided by ``speed`` (m/s, 0.5 by default).
    """

    name = "spline"

    def __init__(self, waypoints, speed: float = 0.5) -> None:
        pts = np.asarray(waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 3:
            raise InvalidParameterError(
                f"waypoints must have shape (n >= 3, 2), got {pts.shape}; pass at least three "
                "(x, y) points in metres")
        if not np.all(np.isfinite(pts)):
            k = int(np.argmax(~np.isfinite(pts).all(axis=1)))
            raise NonFiniteError(f"waypoints must be finite, but waypoint {k} is "
                                 f"{pts[k].tolist()}; pass (x, y) points in metres")
        if not (np.isfinite(speed) and speed > 0):
            raise InvalidParameterError(f"speed must be positive (m/s), got {speed!r}")
        closed = np.vstack([pts, pts[:1]])
        chord = np.hypot(*np.diff(closed, axis=0).T)
        if np.any(chord <= 0):
            k = int(np.argmax(chord <= 0))
            raise InvalidParameterError(
                f"consecutive waypoints must differ, but waypoints {k} and "
                f"{(k + 1) % len(pts)} are both {pts[k].tolist()}; drop the repeat (the "
                "spline closes itself: the last waypoint must not repeat the first)")
        knots = np.concatenate([[0.0], np.cumsum(chord)]) / speed
        self.period = float(knots[-1])
        from scipy.interpolate import make_interp_spline  # here: scipy.interpolate loads slowly

        self._spline = make_interp_spline(knots, closed, k=5, bc_type="periodic")

    def derivatives(self, t):
        """Position (m) and its first three time derivatives at ``t`` (s), (4, len, 2)."""
        t = np.mod(np.asarray(t, dtype=np.float64), self.period)
        return np.stack([self._spline(t, nu=j) for j in range(4)])


TRAJECTORIES = {"sine": Sinusoid, "eight": Lissajous, "circle": Circle}


def load_class(path: str, what: str) -> type:
    """The class at ``module:Class``, or an error that says what was expected."""
    import importlib

    module_name, _, class_name = path.partition(":")
    try:
        return getattr(importlib.import_module(module_name), class_name)
    except (ImportError, AttributeError, ValueError) as exc:
        raise InvalidParameterError(f"cannot load the {what} {path!r} ({exc}); pass "
                                    "module:Class with the module on the Python path") from exc


def trajectory_by_name(name: str) -> PlanarTrajectory:
    """The named trajectory with its default parameters (``sine`` = Case I, ``eight`` = Case II).

    ``module:Class`` (for example ``models.bluerov2:PoolSine``) imports a trajectory class
    of your own and builds it with its defaults.
    """
    names = [*TRAJECTORIES, "spline"]
    if not isinstance(name, str):
        raise InvalidParameterError(f"a trajectory name must be a string, got "
                                    f"{type(name).__name__} {name!r}; pass one of "
                                    f"{', '.join(names)} or module:Class")
    if ":" in name:
        trajectory = load_class(name, "trajectory")()
        if not isinstance(trajectory, PlanarTrajectory):
            raise InvalidParameterError(f"{name} must be a PlanarTrajectory "
                                        f"(models.trajectories), got {type(trajectory).__name__}")
        return trajectory
    if name == "spline":
        return ClosedSpline([[0, 0], [3, 1], [5, 0], [3, -2], [0, -1]])
    if name not in TRAJECTORIES:
        raise unknown_name("trajectory", name, [*names, "module:Class"])
    return TRAJECTORIES[name]()
