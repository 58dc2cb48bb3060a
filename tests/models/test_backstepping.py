"""Backstepping law (23), V (24), Vdot (25) and the BSC closed loop."""

import numpy as np
import pytest

from experiments.runs import RunConfig, run
from models.falcon import FALCON, Backstepping, FalconReference, continuous
from models.trajectories import Lissajous, Sinusoid, trajectory_by_name


@pytest.fixture(params=[Sinusoid(), Lissajous()], ids=["sine", "eight"])
def law(request):
    return Backstepping(FalconReference(request.param, FALCON, duration=40.0))


def test_vdot_is_the_time_derivative_of_v_along_the_model(law):
    """Vdot(x, tau) equals dV/dt along xdot = f(x, tau) (finite difference in time)."""
    rng = np.random.default_rng(0)
    for _ in range(10):
        t = rng.uniform(0, 20)
        x = np.concatenate(
            [rng.uniform(-1, 1, 2), rng.uniform(-0.5, 0.5, 1), rng.uniform(-0.5, 0.5, 3)]
        )
        x[:2] += law.reference.states(np.array([t]))[0, :2]
        tau = rng.uniform(-200, 200, 3)
        h = 1e-6
        xdot = continuous(x, tau, FALCON)
        fd = (law.value(t + h, x + h * xdot) - law.value(t - h, x - h * xdot)) / (2 * h)
        assert law.vdot(t, x, tau) == pytest.approx(fd, rel=1e-5, abs=1e-6)


def test_vdot_under_h_is_negative_definite_form(law):
    """Vdot(x, h(x)) = -s^T (K_d + D*) s - eta~^T K_p Lambda eta~ (the right side of (25))."""
    x = np.array([0.5, 0.1, 0.2, 0.1, 0.05, -0.02])
    b = law.terms(3.0, x)
    expected = -b.s @ (np.eye(3) + b.R @ b.D @ b.R.T) @ b.s - b.eta_err @ b.eta_err
    assert law.vdot(3.0, x, law.law(3.0, x)) == pytest.approx(expected, rel=1e-12)
    assert expected < 0


def test_law_vanishes_to_reference_thrust_on_the_reference(law):
    t = 5.0
    x_d = law.reference.states(np.array([t]))[0]
    np.testing.assert_allclose(
        law.law(t, x_d), law.reference.forces(np.array([t]))[0], rtol=1e-9, atol=1e-9
    )
    assert law.value(t, x_d) == pytest.approx(0.0, abs=1e-20)


@pytest.mark.parametrize("trajectory", ["sine", "eight"])
def test_v_decreases_along_the_bsc_closed_loop(trajectory):
    result = run(RunConfig(controller="bsc", trajectory=trajectory, steps=300))
    law = Backstepping(
        FalconReference(Sinusoid() if trajectory == "sine" else Lissajous(), FALCON, duration=40.0)
    )
    V = np.array([law.value(t, x) for t, x in zip(result.t, result.x, strict=True)])
    # Theorem: Vdot < 0 in continuous time. Sampled with Euler at delta = 0.1 s, V falls
    # at every step until it reaches a floor of about 0.1-0.2 set by the discretization
    # (seen: the first rise at V = 0.085 on Case I, 0.17 on Case II), and stays there.
    first_rise = int(np.argmax(np.diff(V) > 0))
    assert np.all(np.diff(V[: first_rise + 1]) < 0)
    assert V[first_rise] < 2e-3 * V[0]
    assert np.max(V[150:]) < 2e-3 * V[0]


def test_compiled_contraction_terms_equal_the_numpy_law_at_distinct_gains():
    """The compiled (h, c, d) of mDMPC's rows against :meth:`law` and :meth:`vdot_coefficients`."""
    reference = FalconReference(trajectory_by_name("eight"))
    law = Backstepping(reference, K_p=np.diag([1.0, 2.0, 3.0]), K_d=np.diag([0.5, 1.5, 2.5]),
                       Lambda=np.diag([0.7, 1.1, 1.3]))
    rng = np.random.default_rng(1)
    for _ in range(20):
        x = rng.normal(size=6) * [2, 2, 3, 1, 0.5, 0.5]
        t = 0.1 * int(rng.integers(0, 300))
        h, c, d = law.contraction_terms(t, x)
        c_numpy, d_numpy = law.vdot_coefficients(t, x)
        np.testing.assert_allclose(h, law.law(t, x), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(c, c_numpy, rtol=1e-12, atol=1e-12)
        assert d == pytest.approx(d_numpy, rel=1e-12, abs=1e-9)


def test_the_sampled_contraction_terms_are_v_at_the_next_instant_exactly():
    """V(t+dt, x_1(tau)) - V(t+dt, x_1(h)) = g . d + 1/2 sum q_i d_i^2 under the Euler model."""
    from models.falcon import kernels

    reference = FalconReference(trajectory_by_name("sine"))
    law = Backstepping(reference, K_p=np.diag([1.0, 2.0, 3.0]), K_d=np.diag([0.5, 1.5, 2.5]))
    theta = FALCON.as_array()
    rng = np.random.default_rng(4)
    for _ in range(10):
        x = rng.normal(size=6) * [1, 1, 1, 0.5, 0.3, 0.2]
        t = 0.1 * int(rng.integers(0, 200))
        h, g, q, decrease = law.sampled_contraction_terms(t, x, 0.1)

        def next_value(tau, t=t, x=x):
            return law.value(t + 0.1, kernels.step(x, tau, theta, 0.1, kernels.EULER))

        assert decrease == pytest.approx(law.value(t, x) - next_value(h), rel=1e-12, abs=1e-12)
        d = rng.normal(size=3) * 100.0
        quadratic = g @ d + 0.5 * np.sum(q * d * d)
        assert next_value(h + d) - next_value(h) == pytest.approx(quadratic, rel=1e-9, abs=1e-9)
