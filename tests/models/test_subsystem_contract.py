"""The subsystem model's contract, (13b)-(15b): own states by the model, driven by own force.

``sqpmpc.vehicle.Vehicle`` says a subsystem's per-stage parameters are the assumed full
state and generalized thrust, "of which the subsystem's own entries are ignored". These
tests state that against the full vehicle's one-step model, for every vehicle and every
subsystem, on the numba kernels the Python path calls and on the C kernels of the compiled
path (called here through ctypes at their addresses).
"""

import ctypes

import numpy as np
import pytest

from models.bluerov2 import BlueROV2
from models.falcon import FalconVehicle

VEHICLES = {"falcon": FalconVehicle, "falcon-rk4": lambda: FalconVehicle(method="rk4"),
            "bluerov2": BlueROV2}
CASES = [(name, j) for name in VEHICLES for j in range(3)]
N = 4

_P = ctypes.c_void_p
_LINEARIZE = ctypes.CFUNCTYPE(None, ctypes.c_int64, _P, _P, _P, _P, _P, _P, _P)
_ROLLOUT = ctypes.CFUNCTYPE(None, ctypes.c_int64, _P, _P, _P, _P, _P)
_HESSIAN = ctypes.CFUNCTYPE(None, ctypes.c_int64, _P, _P, _P, _P, _P, _P)


def _ptr(a):
    return a.ctypes.data_as(_P)


def _c_rollout(dyn, z0, U, params):
    k = dyn.kernels()
    Z = np.empty((U.shape[0] + 1, dyn.nx))
    _ROLLOUT(k.rollout)(U.shape[0], _ptr(k.data), _ptr(z0), _ptr(U), _ptr(params), _ptr(Z))
    return Z


def _c_linearize(dyn, z0, U, params):
    k = dyn.kernels()
    n = U.shape[0]
    Z, A, B = np.empty((n + 1, dyn.nx)), np.empty((n, dyn.nx, dyn.nx)), np.empty((n, dyn.nx, 1))
    _LINEARIZE(k.linearize)(n, _ptr(k.data), _ptr(z0), _ptr(U), _ptr(params), _ptr(Z),
                            _ptr(A), _ptr(B))
    return Z, A, B


def _c_hessian(dyn, Z, U, params, lam):
    k = dyn.kernels(second_order=True)
    n = U.shape[0]
    L = np.empty((n, dyn.nx + 1, dyn.nx + 1))
    _HESSIAN(k.stage_hessian)(n, _ptr(k.data), _ptr(Z), _ptr(U), _ptr(params), _ptr(lam),
                              _ptr(L))
    return L


def _random_stage_data(vehicle, rng):
    """An assumed state trajectory, assumed thrusts and a decision, all of moderate size."""
    X_hat = rng.uniform([-2, -2, -np.pi, -1, -0.5, -0.5], [2, 2, np.pi, 1, 0.5, 0.5], (N + 1, 6))
    limit = vehicle.force_limit
    tau_hat = rng.uniform(-limit, limit, (N, 3))  # N, N, N m
    U = rng.uniform(-limit, limit, (N, 1))
    return X_hat, tau_hat, U


@pytest.mark.parametrize("name, j", CASES)
def test_a_subsystem_predicts_the_full_model_with_its_own_force_as_the_decision(name, j):
    """z_{k+1} = F(x_hat_k with own states z_k, tau_hat_k with own force u_k)[own states]."""
    vehicle = VEHICLES[name]()
    sub = vehicle.subsystems[j]
    dyn = vehicle.subsystem_dynamics(sub)
    idx = list(sub.states)
    rng = np.random.default_rng(100 + j)
    X_hat, tau_hat, U = _random_stage_data(vehicle, rng)
    params = np.ascontiguousarray(np.hstack([X_hat[:-1], tau_hat]))
    z0 = X_hat[0, idx] + rng.uniform(-0.1, 0.1, len(idx))  # not the assumed state
    expected = [z0]
    for k in range(N):
        x = X_hat[k].copy()
        x[idx] = expected[-1]
        tau = tau_hat[k].copy()
        tau[sub.input] = U[k, 0]  # the decision replaces the assumed own force
        expected.append(vehicle.step(x, tau)[idx])
    expected = np.array(expected)
    for Z in (dyn.rollout(z0, U, params), dyn.linearize(z0, U, params)[0],
              _c_rollout(dyn, z0, U, params), _c_linearize(dyn, z0, U, params)[0]):
        np.testing.assert_allclose(Z, expected, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("name, j", CASES)
def test_a_subsystems_own_assumed_entries_change_nothing(name, j):
    """Its own columns of x_hat and tau_hat: rollout, Jacobians and stage Hessians, bit for bit."""
    vehicle = VEHICLES[name]()
    sub = vehicle.subsystems[j]
    dyn = vehicle.subsystem_dynamics(sub)
    idx = list(sub.states)
    rng = np.random.default_rng(200 + j)
    X_hat, tau_hat, U = _random_stage_data(vehicle, rng)
    z0 = X_hat[0, idx]
    params = np.ascontiguousarray(np.hstack([X_hat[:-1], tau_hat]))
    moved = params.copy()
    moved[:, 6 + sub.input] += rng.uniform(-300, 300, N)  # N or N m
    moved[:, idx] += rng.uniform(-1, 1, (N, len(idx)))
    lam = rng.uniform(-1, 1, (N, len(idx)))
    for kernel_of in (lambda p: dyn.linearize(z0, U, p), lambda p: _c_linearize(dyn, z0, U, p),
                      lambda p: (dyn.rollout(z0, U, p), _c_rollout(dyn, z0, U, p))):
        for a, b in zip(kernel_of(params), kernel_of(moved), strict=True):
            np.testing.assert_array_equal(a, b)
    if vehicle.method == "euler":  # the exact Hessian's kernels are Euler's
        Z = dyn.rollout(z0, U, params)
        np.testing.assert_array_equal(dyn.stage_hessians(Z, U, params, lam),
                                      dyn.stage_hessians(Z, U, moved, lam))
        np.testing.assert_array_equal(_c_hessian(dyn, Z, U, params, lam),
                                      _c_hessian(dyn, Z, U, moved, lam))
    # the other subsystems' assumed velocities do enter: not "ignore the assumed data"
    other = params.copy()
    other[:, 3 + (sub.input + 1) % 3] += 0.5  # m/s or rad/s
    assert not np.array_equal(dyn.rollout(z0, U, params), dyn.rollout(z0, U, other))


@pytest.mark.parametrize("name", list(VEHICLES))
def test_the_whole_vehicle_in_thrust_space_ignores_the_assumed_data(name):
    """Every force is driven by the thrusters, and every state is its own."""
    vehicle = VEHICLES[name]()
    dyn = vehicle.thrust_dynamics()
    rng = np.random.default_rng(7)
    x0 = rng.uniform(-1, 1, 6)
    U = rng.uniform(-50, 50, (N, vehicle.n_thrusters))
    params = rng.uniform(-100, 100, (N, dyn.n_params))
    zeros = np.zeros((N, dyn.n_params))
    np.testing.assert_array_equal(dyn.rollout(x0, U, params), dyn.rollout(x0, U, zeros))
    X = vehicle.rollout(x0, vehicle.generalize(U))
    np.testing.assert_allclose(dyn.rollout(x0, U, params), X, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("j", range(3))
def test_the_stage_hessian_c_kernel_made_in_a_fresh_process_is_the_numba_kernels(j, monkeypatch):
    """The C stage Hessian, compiled (or loaded) on first use, gives ``stage_hessians``' L.

    A process compiles it once and keeps it (``ckernels._STAGE_HESSIAN``): emptying that
    memo makes this test's call the first, as in a fresh process.
    """
    from models.falcon import ckernels

    monkeypatch.setattr(ckernels, "_STAGE_HESSIAN", [])
    vehicle = FalconVehicle()
    dyn = vehicle.subsystem_dynamics(vehicle.subsystems[j])
    rng = np.random.default_rng(300 + j)
    X_hat, tau_hat, U = _random_stage_data(vehicle, rng)
    params = np.ascontiguousarray(np.hstack([X_hat[:-1], tau_hat]))
    Z = dyn.rollout(X_hat[0, list(vehicle.subsystems[j].states)], U, params)
    lam = rng.uniform(-1, 1, (N, Z.shape[1]))
    np.testing.assert_allclose(_c_hessian(dyn, Z, U, params, lam),
                               dyn.stage_hessians(Z, U, params, lam), rtol=1e-12, atol=1e-12)
    assert ckernels._STAGE_HESSIAN  # the memo is this call's
