"""Reference augmentation (6), reference thrust (17), Assumption 1."""

import numpy as np
import pytest

from models.falcon import FALCON, FalconReference, continuous, rotation
from models.trajectories import Circle, ClosedSpline, Lissajous, Sinusoid
from sqpmpc.errors import TrajectoryError

TRAJECTORIES = [
    Sinusoid(),
    Lissajous(),
    Circle(),
    Circle(radius=0.8, rate=-0.4),  # under 1 m: any positive radius is a circle
    ClosedSpline([[0, 0], [3, 1], [5, 0], [3, -2], [0, -1]]),
]
T = np.linspace(0.0, 40.0, 801)


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=lambda t: t.name)
def test_analytic_derivatives_match_differences(traj):
    h = 1e-5
    D = traj.derivatives(T)
    assert D.shape == (4, T.size, 2)  # position and three derivatives of (x, y)
    for j in range(3):
        fd = (traj.derivatives(T + h)[j] - traj.derivatives(T - h)[j]) / (2 * h)
        np.testing.assert_allclose(D[j + 1], fd, atol=1e-6 * max(1, np.abs(D[j + 1]).max()))


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=lambda t: t.name)
def test_augmented_reference_satisfies_kinematics(traj):
    ref = FalconReference(traj, FALCON, duration=40.0)
    a = ref.augment(T)
    x_d = a["x_d"]
    for k in range(0, T.size, 7):
        eta_dot = rotation(x_d[k, 2]) @ x_d[k, 3:6]
        np.testing.assert_allclose(eta_dot, a["eta_d_dot"][k], atol=1e-9)
    # psi_d is continuous and its derivative is r_d.
    h = 1e-6
    dpsi = (ref.augment(T + h)["x_d"][:, 2] - ref.augment(T - h)["x_d"][:, 2]) / (2 * h)
    np.testing.assert_allclose(dpsi, x_d[:, 5], atol=1e-5)
    assert np.max(np.abs(np.diff(x_d[:, 2]))) < 0.5


def test_eight_heading_is_unwrapped_through_pi():
    ref = FalconReference(Lissajous(), FALCON, duration=60.0)
    psi = ref.states(np.linspace(0, 50.3, 5000))[:, 2]
    assert np.ptp(psi) > np.pi  # it turns through +-pi ...
    assert np.max(np.abs(np.diff(psi))) < 0.05  # ... without jumps


def test_the_heading_reference_is_continuous_from_t_0_on_a_circle_that_turns_fast():
    # built here, not at collection, so that a mutation tool pairs the calls with this test
    circle = Circle(radius=0.2, rate=4.0)  # 0.8 m/s; over half a turn in its first second
    reference = FalconReference(circle, FALCON, duration=2.0)
    t = np.linspace(0.0, 2.0, 2001)
    # counter-clockwise from (R, 0): heading +y at t = 0, then turning at the circle's rate
    np.testing.assert_allclose(reference.states(t)[:, 2], np.pi / 2 + 4.0 * t, atol=1e-9)


@pytest.mark.parametrize("traj", TRAJECTORIES, ids=lambda t: t.name)
def test_reference_thrust_reproduces_reference_acceleration(traj):
    ref = FalconReference(traj, FALCON, duration=40.0)
    a = ref.augment(T)
    tau_d = ref.forces(T)
    for k in range(0, T.size, 11):
        nu_dot = continuous(a["x_d"][k], tau_d[k], FALCON)[3:]
        np.testing.assert_allclose(nu_dot, a["nu_d_dot"][k], atol=1e-9)


def test_stopping_trajectory_violates_assumption_1():
    with pytest.raises(TrajectoryError, match="Assumption 1"):
        FalconReference(Sinusoid(speed=0.0), FALCON, duration=20.0)
    with pytest.raises(TrajectoryError, match="speed"):
        FalconReference(Lissajous(frequency_x=0.5, frequency_y=0.5), FALCON, duration=20.0)


def test_heading_aligned_to_vehicle_branch():
    ref = FalconReference(Lissajous(), FALCON)
    x_now = np.array([0, 0, 2.68 - 4 * np.pi, 0, 0, 0])
    psi = ref.states(np.array([0.0, 0.1]), x_now)[:, 2]
    assert abs(psi[0] - x_now[2]) < np.pi


@pytest.mark.parametrize("speed", [0.4, None])  # m/s; None: the documented default, 0.5
def test_a_closed_spline_passes_its_waypoints_at_its_speed_and_closes(speed):
    waypoints = np.array([[0, 0], [3, 1], [5, 0], [3, -2], [0, -1.0]])
    spline = ClosedSpline(waypoints) if speed is None else ClosedSpline(waypoints, speed=speed)
    speed = speed or 0.5
    chords = np.hypot(*np.diff(np.vstack([waypoints, waypoints[:1]]), axis=0).T)
    knots = np.concatenate([[0.0], np.cumsum(chords)]) / speed
    assert spline.period == pytest.approx(chords.sum() / speed)
    np.testing.assert_allclose(spline.derivatives(knots[:-1])[0], waypoints, atol=1e-12)
    # closed to third order: the end of one lap meets the start of the next
    D = spline.derivatives(np.array([0.0, spline.period - 1e-9]))
    np.testing.assert_allclose(D[:, 0], D[:, 1], atol=1e-6)


@pytest.mark.parametrize("speed", [0.0, -0.5, np.inf, np.nan])
def test_a_closed_spline_refuses_a_speed_that_is_not_positive(speed):
    from sqpmpc.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="speed must be positive"):
        ClosedSpline([[0, 0], [1, 0], [0, 1]], speed=speed)


@pytest.mark.parametrize("trajectory", [Lissajous(), Sinusoid()], ids=lambda t: t.name)
@pytest.mark.parametrize("turns", [-2, -1, 0, 1, 2])
def test_the_heading_reference_takes_the_vehicles_branch_whole_turns_away(trajectory, turns):
    reference = FalconReference(trajectory, FALCON)
    t = np.linspace(0.0, 40.0, 81)  # the eight's heading reaches +-2.68 rad on the way
    base = reference.states(t)
    for k, t_k in enumerate(t):
        for error in (-2.5, -1.0, 0.3, 1.0, 2.5):  # any heading error below pi
            x_now = base[k].copy()
            x_now[2] += 2 * np.pi * turns + error
            aligned = reference.states(np.array([t_k, t_k + 0.1]), x_now)
            assert aligned[0, 2] - base[k, 2] == pytest.approx(2 * np.pi * turns, abs=1e-9)


@pytest.mark.parametrize("traj", TRAJECTORIES[:3], ids=lambda t: t.name)
def test_the_tabled_reference_on_the_sampling_grid_is_the_computed_one(traj):
    ref = FalconReference(traj, FALCON, duration=40.0)
    tabled = ref.augment(np.arange(0, 100) * 0.1)  # builds the table
    grid = np.arange(0, 900) * 0.1  # grows it
    tabled = ref.augment(grid)
    computed = ref.augment(np.append(grid, 0.033))  # one time off the grid: computed
    assert set(tabled) == set(computed) == {"x_d", "eta_d_dot", "eta_d_ddot", "nu_d_dot"}
    for name, table in tabled.items():
        np.testing.assert_allclose(table, computed[name][:-1], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ref.forces(grid), ref.forces(np.append(grid, 0.033))[:-1],
                               rtol=1e-12, atol=1e-9)


def test_the_named_spline_is_a_smooth_closed_loop_the_reference_accepts():
    from models.trajectories import trajectory_by_name

    spline = trajectory_by_name("spline")
    assert isinstance(spline, ClosedSpline)
    D = spline.derivatives(np.array([0.0, spline.period]))
    np.testing.assert_allclose(D[:, 0], D[:, 1], atol=1e-9)  # it closes, smoothly
    FalconReference(spline, FALCON, duration=2 * spline.period)  # Assumption 1 holds


@pytest.mark.parametrize("radius, rate, center", [(0.5, 0.4, (0.0, 0.0)),
                                                  (3.0, -0.1, (2.0, -1.0))])
def test_a_circle_of_any_positive_radius_keeps_its_radius_and_speed(radius, rate, center):
    t = np.linspace(0.0, 30.0, 7)  # s
    p, v = Circle(radius=radius, rate=rate, center=center).derivatives(t)[:2]
    np.testing.assert_allclose(p[0], np.add(center, [radius, 0.0]))  # east of its center at t = 0
    np.testing.assert_allclose(np.linalg.norm(p - center, axis=1), radius)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), radius * abs(rate))


def test_a_trajectory_must_give_its_derivatives():
    from models.trajectories import PlanarTrajectory

    class Unfinished(PlanarTrajectory):
        name = "unfinished"

    with pytest.raises(NotImplementedError):
        Unfinished().derivatives(np.zeros(3))
