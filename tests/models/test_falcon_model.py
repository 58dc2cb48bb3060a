"""The Falcon model: parameters, dynamics, Jacobians, allocation."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.falcon import (
    B_PINV,
    FALCON,
    TAU_MAX,
    B,
    FalconDynamics,
    FalconParameters,
    FalconVehicle,
    continuous,
    kernels,
    step,
)
from sqpmpc.errors import InvalidParameterError

finite = st.floats(-2.0, 2.0, allow_nan=False)
# Velocities near zero, where u|u| has its kink, but not within the FD step of it.
near_zero = st.one_of(st.floats(1e-4, 1e-2), st.floats(-1e-2, -1e-4))
velocity = st.one_of(finite, near_zero)
state = st.tuples(
    st.floats(-10, 10), st.floats(-10, 10), st.floats(-np.pi, np.pi), velocity, velocity, velocity
).map(np.array)
force = st.tuples(*[st.floats(-400, 400)] * 3).map(np.array)


def test_inertias_follow_from_rigid_body_and_added_mass():
    assert FALCON.M_udot == pytest.approx(283.6)
    assert FALCON.M_vdot == pytest.approx(593.2)
    assert FALCON.M_rdot == pytest.approx(29.0)


def test_plant_error_scales_hydrodynamics_not_rigid_body():
    plant = FALCON.with_hydrodynamic_error(0.2)
    assert plant.m == FALCON.m and plant.I_z == FALCON.I_z
    assert plant.M_udot == pytest.approx(116 + 1.2 * 167.6)  # 317.12, not 1.2 * 283.6
    assert plant.D_v == pytest.approx(1.2 * 503.8)
    assert plant.N_r == pytest.approx(1.2 * 3.5)


def test_bad_parameters_are_rejected():
    with pytest.raises(InvalidParameterError, match="finite"):
        FalconParameters(m=float("nan"))
    with pytest.raises(InvalidParameterError, match="greater than -1"):
        FALCON.with_hydrodynamic_error(-1.5)


def test_allocation_matches_spec():
    assert np.linalg.norm(B_PINV, ord=np.inf) == pytest.approx(1.57166, abs=1e-5)
    assert TAU_MAX == pytest.approx(318.1, abs=0.05)
    np.testing.assert_allclose(B @ B_PINV, np.eye(3), atol=1e-12)
    # (12): every tau with |tau_j| <= tau_max allocates within 500 N.
    corners = np.array(np.meshgrid(*[[-TAU_MAX, TAU_MAX]] * 3)).reshape(3, -1).T
    assert np.max(np.abs(corners @ B_PINV.T)) <= 500.0 + 1e-9


def test_first_step_matches_hand_computation():
    x = np.array([0.5, 0.0, 0.3, 0.2, -0.1, 0.05])
    tau = np.array([100.0, -50.0, 10.0])
    Mu, Mv, Mr = 283.6, 593.2, 29.0
    u, v, r, psi = 0.2, -0.1, 0.05, 0.3
    expected = x + 0.1 * np.array(
        [
            u * np.cos(psi) - v * np.sin(psi),
            u * np.sin(psi) + v * np.cos(psi),
            r,
            (Mv * v * r - 26.9 * u - 241.3 * u * abs(u) + 100.0) / Mu,
            (-Mu * u * r - 35.8 * v - 503.8 * v * abs(v) - 50.0) / Mv,
            ((Mu - Mv) * u * v - 3.5 * r - 76.9 * r * abs(r) + 10.0) / Mr,
        ]
    )
    np.testing.assert_allclose(step(x, tau), expected, rtol=1e-14, atol=1e-15)


def _fd_jacobians(x, tau, theta, method, h=1e-6):
    A = np.empty((6, 6))
    Bt = np.empty((6, 3))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        A[:, j] = (
            kernels.step(x + e, tau, theta, 0.1, method)
            - kernels.step(x - e, tau, theta, 0.1, method)
        ) / (2 * h)
    for j in range(3):
        e = np.zeros(3)
        e[j] = h * 100
        Bt[:, j] = (
            kernels.step(x, tau + e, theta, 0.1, method)
            - kernels.step(x, tau - e, theta, 0.1, method)
        ) / (200 * h)
    return A, Bt


@pytest.mark.parametrize("method", [kernels.EULER, kernels.RK4])
@settings(max_examples=60, deadline=None)
@given(x=state, tau=force)
def test_step_jacobians_match_central_differences(method, x, tau):
    theta = FALCON.as_array()
    _, A, Bt = kernels.step_jacobian(x, tau, theta, 0.1, method)
    A_fd, B_fd = _fd_jacobians(x, tau, theta, method)
    np.testing.assert_allclose(A, A_fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(Bt, B_fd, rtol=1e-6, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(x=state, U=st.lists(force, min_size=3, max_size=3))
def test_embedded_subsystem_jacobians_match_rollout_differences(x, U):
    """The sway subsystem: states (x, y, psi, v), input F_v, assumed u and r in the params."""
    U = np.array(U)
    dyn = FalconDynamics(FALCON, 0.1, np.array([[0.0], [1.0], [0.0]]), (0, 1, 2, 4))
    params = np.zeros((3, 9))
    params[:, :6] = x
    params[:, 6:] = U  # F_v column is overwritten by the input map's own value
    params[:, 7] = 0.0
    z0 = x[[0, 1, 2, 4]]
    Uv = U[:, 1:2].copy()
    Z, A, Bm = dyn.linearize(z0, Uv, params)
    np.testing.assert_allclose(Z, dyn.rollout(z0, Uv, params), rtol=1e-14)
    h = 1e-4
    for k in range(3):
        # B_k by differencing the stage-k input of the rollout one step later
        Up, Um = Uv.copy(), Uv.copy()
        Up[k, 0] += h
        Um[k, 0] -= h
        fd = (dyn.rollout(z0, Up, params)[k + 1] - dyn.rollout(z0, Um, params)[k + 1]) / (2 * h)
        np.testing.assert_allclose(Bm[k, :, 0], fd, rtol=1e-6, atol=1e-10)


def test_continuous_dynamics_at_rest_is_thrust_over_inertia():
    xdot = continuous(np.zeros(6), np.array([283.6, 593.2, 29.0]))
    np.testing.assert_allclose(xdot, [0, 0, 0, 1, 1, 1])


@pytest.mark.parametrize("method", ["euler", "rk4"])
def test_the_default_model_is_the_whole_vehicle_driven_by_generalized_forces(method):
    dyn = FalconDynamics(FALCON, method=method)
    assert (dyn.nx, dyn.nu, dyn.dt) == (6, 3, 0.1)  # the paper's delta of 0.1 s
    rng = np.random.default_rng(3)
    x0, U = rng.uniform(-1, 1, 6), rng.uniform(-200, 200, (4, 3))  # m, rad, m/s; N, N m
    X = dyn.rollout(x0, U, np.zeros((4, 9)))
    for k in range(4):
        np.testing.assert_allclose(X[k + 1], step(X[k], U[k], FALCON, 0.1, method), rtol=1e-14)


@pytest.mark.parametrize("dt, method", [(0.1, "euler"), (0.05, "euler"), (0.05, "rk4")])  # s
@pytest.mark.parametrize("steps", [1, 5])  # not 3: the rows of tau, not its columns
def test_the_vehicles_rollout_under_forces_is_its_step_repeated(steps, dt, method):
    vehicle = FalconVehicle(dt=dt, method=method)
    tau = np.linspace([40.0, -20.0, 5.0], [-30.0, 10.0, -8.0], steps)  # N, N, N m
    x = np.array([0.2, -0.1, 0.5, 0.3, 0.0, 0.05])
    X = vehicle.rollout(x, tau)
    assert X.shape == (steps + 1, 6)
    for k in range(steps):
        x = vehicle.step(x, tau[k])
        np.testing.assert_allclose(X[k + 1], x, rtol=1e-13, atol=1e-15)
