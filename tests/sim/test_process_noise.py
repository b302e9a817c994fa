"""The simulated white-jerk motion against closed forms (lt_graph.sim.process_noise)."""

import math

import numpy as np
import pytest
from scipy.linalg import expm

from lt_graph.sim.process_noise import MovingTrajectory, WhiteJerkMotion
from lt_graph.sim.trajectory import Dwell, Trajectory


def _van_loan(psd: float, w: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition and step noise of (x, x', x'') by Van Loan's matrix exponential (1978), an independent route."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-w**3, -3 * w**2, -3 * w]])
    m = np.zeros((6, 6))
    m[:3, :3], m[:3, 3:], m[3:, 3:] = -a, np.diag([0.0, 0.0, psd]), a.T
    e = expm(m * h)
    phi = e[3:, 3:].T
    return phi, phi @ e[:3, 3:]


def test_the_stationary_variances_are_the_spectrums_integrals():
    motion = WhiteJerkMotion(10.0, corner_hz=5.0)
    # the cascade covariance mapped to (x, x', x''), against the closed forms
    w = motion.omega
    to_state = np.array([[1.0, 0.0, 0.0], [-w, 1.0, 0.0], [w * w, -2 * w, 1.0]])
    state = to_state @ motion.stationary_cascade_covariance() @ to_state.T
    np.testing.assert_allclose(np.diag(state), motion.stationary_variances(), rtol=1e-12)
    # and the stationary covariance of Van Loan's discretisation (discrete Lyapunov equation)
    from scipy.linalg import solve_discrete_lyapunov

    phi, q = _van_loan(10.0, w, 1e-3)
    np.testing.assert_allclose(solve_discrete_lyapunov(phi, q), state, rtol=1e-6, atol=1e-12 * np.abs(state).max())


def test_a_drawn_motion_scatters_with_the_stationary_variances():
    motion = WhiteJerkMotion(10.0, corner_hz=5.0, step_s=5e-4)
    drawn = motion.draw(0.0, 400.0, np.random.default_rng(3))
    # samples 1 s apart (31 time constants of the corner): independent, 3 axes x 400
    p, v, a = drawn.sample(np.arange(0.5, 400.0, 1.0))
    for values, variance in zip((p, v, a), motion.stationary_variances()):
        n = values.size
        estimate = float(np.mean(values**2))
        # the sample variance of n independent normal draws: sd variance * sqrt(2 / n)
        assert abs(estimate / variance - 1.0) < 4.0 * math.sqrt(2.0 / n)


def test_without_a_corner_the_acceleration_is_a_brownian_motion_of_the_density():
    psd, step = 2.5, 1e-4
    drawn = WhiteJerkMotion(psd, corner_hz=0.0, step_s=step).draw(0.0, 20.0, np.random.default_rng(5))
    np.testing.assert_array_equal(drawn.position[0], 0.0)  # at rest at the start
    lag = 50  # 5 ms
    increments = drawn.acceleration[lag::lag] - drawn.acceleration[:-lag:lag]
    n = increments.size
    assert abs(np.mean(increments**2) / (psd * lag * step) - 1.0) < 4.0 * math.sqrt(2.0 / n)
    # the velocity integrates the acceleration: a step's velocity change less the trapezoid of a Brownian
    # acceleration is the bridge's integral, independent from step to step, variance psd h^3 / 12
    bridge = np.diff(drawn.velocity, axis=0) - 0.5 * step * (drawn.acceleration[1:] + drawn.acceleration[:-1])
    assert abs(np.mean(bridge**2) / (psd * step**3 / 12.0) - 1.0) < 4.0 * math.sqrt(2.0 / bridge.size)


def test_the_cascade_recursion_is_van_loans_discretisation():
    """One step of the drawn recursion, mean and covariance, against the matrix exponential of (x, x', x'')."""
    motion = WhiteJerkMotion(4.0, corner_hz=3.0, step_s=1e-3)
    w, h = motion.omega, motion.step_s
    phi, q = _van_loan(4.0, w, h)
    to_state = np.array([[1.0, 0.0, 0.0], [-w, 1.0, 0.0], [w * w, -2 * w, 1.0]])
    decay = math.exp(-w * h)
    transition = decay * np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(to_state @ transition @ np.linalg.inv(to_state), phi, rtol=1e-9, atol=1e-12)
    from lt_graph.sim.process_noise import _moments

    step = 4.0 * _moments(w, h)
    np.testing.assert_allclose(to_state @ step @ to_state.T, q, rtol=1e-7, atol=1e-9 * np.abs(q).max())


def test_a_moving_trajectory_adds_the_motion_to_the_commanded_path():
    rest = Trajectory([Dwell(np.array([1.0, 2.0, 3.0]), 2.0)])
    drawn = WhiteJerkMotion(1.0, corner_hz=2.0).draw(-0.5, 2.5, np.random.default_rng(0))
    moving = MovingTrajectory(rest, drawn)
    times = np.linspace(0.0, 2.0, 7)
    p, v, a, mode = moving.sample(times)
    dp, dv, da = drawn.sample(times)
    np.testing.assert_allclose(p, np.array([1.0, 2.0, 3.0]) + dp)
    np.testing.assert_allclose(v, dv)
    assert moving.duration == rest.duration and list(mode) == ["cv"] * 7
    # Hermite between grid points: velocity is the position's derivative
    t = np.array([0.73])
    eps = 1e-6
    derivative = (drawn.sample(t + eps)[0] - drawn.sample(t - eps)[0]) / (2 * eps)
    np.testing.assert_allclose(derivative, drawn.sample(t)[1], rtol=1e-5, atol=1e-9)


@pytest.mark.parametrize("kwargs", [{"psd_m2_s5": -1.0}, {"psd_m2_s5": 1.0, "corner_hz": -2.0},
                                    {"psd_m2_s5": 1.0, "step_s": 0.0}, {"psd_m2_s5": float("nan")}])
def test_bad_motions_are_refused(kwargs):
    with pytest.raises(ValueError):
        WhiteJerkMotion(**kwargs)
