"""Random motion of the target on top of its commanded path: white jerk, the process noise the smoother's CA and
CT models assume (Ulrich eq. 4-6, ``Q = q Qbar(dt)`` with ``Qbar``'s white-jerk blocks).

The simulators' commanded paths are piecewise polynomial: between the commanded changes their jerk is exactly
zero, so a white-noise smoother's stated covariance holds only its measurement part there (docs/anees.md,
section b).  A :class:`WhiteJerkMotion` adds, per world axis and independently, the motion ``x`` of

    x''' = -3 w x'' - 3 w^2 x' - w^3 x + j(t),     E[j(t) j(s)] = psd * delta(t - s),

a white jerk of density ``psd`` [m^2/s^5] held near the commanded path by a critically damped restoring term of
corner ``w = 2 pi corner_hz`` (transfer function ``1 / (s + w)^3``).  Above the corner the motion *is* white
jerk of density ``psd``; with ``corner_hz = 0`` it is white jerk at every frequency (its position wanders as
``psd T^5 / 20``).  Its stationary variances (``corner_hz > 0``, from the spectrum
``psd / (W^2 + w^2)^3`` integrated over W):

    var x = 3 psd / (16 w^5),    var x' = psd / (16 w^3),    var x'' = 3 psd / (16 w).

Exact discretisation.  In the cascade coordinates ``z3 = x'' + 2 w x' + w^2 x``, ``z2 = x' + w x``, ``z1 = x``
the system is three first-order lags in series (``z1' = -w z1 + z2``, ``z2' = -w z2 + z3``, ``z3' = -w z3 + j``),
whose transition over a step ``h`` is ``exp(-w h) [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]`` and whose step noise
has the covariance ``psd * int_0^h exp(-2 w t) g g^T dt``, ``g = (t^2/2, t, 1)`` (regularised incomplete gamma
functions; Van Loan 1978 gives the same).  The recursion runs as three first-order filters (``scipy.signal.
lfilter``, no Python loop per step) on a grid of ``step_s``; between grid points position and velocity are
cubic Hermite (the path is twice differentiable; the interpolation error is about ``sqrt(psd step^5)``).
The motion starts in its stationary distribution (``corner_hz > 0``) or at rest (``corner_hz = 0``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import lfilter
from scipy.special import gammainc

__all__ = ["WhiteJerkMotion", "DrawnMotion", "MovingTrajectory", "moving", "motion_parameters"]


@dataclass(frozen=True)
class WhiteJerkMotion:
    """White jerk of density ``psd_m2_s5`` per axis, held by a restoring corner at ``corner_hz`` (module docstring);
    drawn on a grid of ``step_s``."""

    psd_m2_s5: float
    corner_hz: float = 2.0
    step_s: float = 5e-4

    def __post_init__(self):
        if not (math.isfinite(self.psd_m2_s5) and self.psd_m2_s5 >= 0.0):
            raise ValueError(f"psd_m2_s5 must be finite and >= 0, got {self.psd_m2_s5!r}")
        if not (math.isfinite(self.corner_hz) and self.corner_hz >= 0.0):
            raise ValueError(f"corner_hz must be finite and >= 0, got {self.corner_hz!r}")
        if not (math.isfinite(self.step_s) and self.step_s > 0.0):
            raise ValueError(f"step_s must be finite and > 0, got {self.step_s!r}")

    def describe(self) -> str:
        """One line for a simulation's notes."""
        held = f"held by a {self.corner_hz:g} Hz corner" if self.corner_hz > 0 else "without a corner"
        return f"the target moves off the commanded path by white jerk of {self.psd_m2_s5:g} m^2/s^5 per axis, {held}"

    @property
    def omega(self) -> float:
        return 2.0 * math.pi * self.corner_hz

    def stationary_cascade_covariance(self) -> np.ndarray:
        """The stationary covariance of ``(z1, z2, z3)`` (``corner_hz > 0``): ``psd * int_0^inf exp(-2 w t) g g^T``."""
        if self.corner_hz <= 0.0:
            raise ValueError("white jerk without a corner has no stationary distribution")
        return self.psd_m2_s5 * _moments(self.omega, math.inf)

    def stationary_variances(self) -> tuple[float, float, float]:
        """``(var x, var x', var x'')`` of the stationary motion (closed forms of the module docstring)."""
        w, q = self.omega, self.psd_m2_s5
        if w <= 0.0:
            raise ValueError("white jerk without a corner has no stationary distribution")
        return 3.0 * q / (16.0 * w**5), q / (16.0 * w**3), 3.0 * q / (16.0 * w)

    def draw(self, start_s: float, end_s: float, rng: np.random.Generator) -> "DrawnMotion":
        """One realisation over ``[start_s, end_s]``, three independent axes."""
        if not end_s > start_s:
            raise ValueError(f"end_s must be after start_s, got {start_s!r} .. {end_s!r}")
        h, w = self.step_s, self.omega
        n = int(math.ceil((end_s - start_s) / h)) + 2
        times = start_s + h * np.arange(n)
        decay = math.exp(-w * h)
        step = _moments(w, h)  # per unit psd
        scale = np.array([h * h / 2.0, h, 1.0]) * math.sqrt(h)
        lower = scale[:, None] * np.linalg.cholesky(step / np.outer(scale, scale))  # well conditioned in scaled units
        lower *= math.sqrt(self.psd_m2_s5)
        if self.corner_hz > 0.0:
            start_lower = np.linalg.cholesky(self.stationary_cascade_covariance()
                                             + 1e-300 * np.eye(3))
        position = np.empty((n, 3))
        velocity = np.empty((n, 3))
        acceleration = np.empty((n, 3))
        for axis in range(3):
            z0 = start_lower @ rng.standard_normal(3) if self.corner_hz > 0.0 else np.zeros(3)
            noise = rng.standard_normal((n - 1, 3)) @ lower.T
            z = _cascade(z0, noise, decay, h)
            position[:, axis] = z[:, 0]
            velocity[:, axis] = z[:, 1] - w * z[:, 0]
            acceleration[:, axis] = z[:, 2] - 2.0 * w * z[:, 1] + w * w * z[:, 0]
        return DrawnMotion(times, position, velocity, acceleration)


def _moments(w: float, h: float) -> np.ndarray:
    """``int_0^h exp(-2 w t) g g^T dt`` with ``g = (t^2/2, t, 1)``: entries ``c * int t^k exp(-2 w t)``, ``k`` the
    summed powers; ``int_0^h t^k exp(-a t) dt = k! / a^(k+1) P(k+1, a h)`` (``P`` the regularised lower
    incomplete gamma), ``h^(k+1) / (k+1)`` without decay."""
    coefficient = np.array([0.5, 1.0, 1.0])
    power = np.array([2, 1, 0])
    out = np.empty((3, 3))
    a = 2.0 * w
    for i in range(3):
        for j in range(3):
            k = int(power[i] + power[j])
            if a == 0.0:
                integral = h ** (k + 1) / (k + 1)
            elif math.isinf(h):
                integral = math.factorial(k) / a ** (k + 1)
            else:
                integral = math.factorial(k) / a ** (k + 1) * float(gammainc(k + 1, a * h))
            out[i, j] = coefficient[i] * coefficient[j] * integral
    return out


def _cascade(z0: np.ndarray, noise: np.ndarray, decay: float, h: float) -> np.ndarray:
    """``z_{k+1} = decay * E z_k + noise_k`` (``E`` the unit upper triangle with ``h``, ``h^2/2``) from ``z0``,
    solved from the last lag up, each one a first-order filter."""
    n = len(noise) + 1
    z = np.empty((n, 3))
    a = [1.0, -decay]
    z[0] = z0
    # z3_{k+1} = decay z3_k + n3_k
    z[1:, 2] = lfilter([1.0], a, noise[:, 2], zi=[decay * z0[2]])[0]
    # z2_{k+1} = decay z2_k + decay h z3_k + n2_k
    z[1:, 1] = lfilter([1.0], a, decay * h * z[:-1, 2] + noise[:, 1], zi=[decay * z0[1]])[0]
    # z1_{k+1} = decay z1_k + decay (h z2_k + h^2/2 z3_k) + n1_k
    z[1:, 0] = lfilter([1.0], a, decay * (h * z[:-1, 1] + 0.5 * h * h * z[:-1, 2]) + noise[:, 0],
                       zi=[decay * z0[0]])[0]
    return z


@dataclass(frozen=True)
class DrawnMotion:
    """One realisation of a :class:`WhiteJerkMotion` on its grid, sampled anywhere inside it."""

    times: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray

    def sample(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity (cubic Hermite of position-velocity and of velocity-acceleration) and acceleration
        (linear) at ``times``, (n, 3) each; times outside the grid are clamped to it."""
        times = np.clip(np.asarray(times, float), self.times[0], self.times[-1])
        k = np.clip(np.searchsorted(self.times, times, side="right") - 1, 0, len(self.times) - 2)
        h = (self.times[k + 1] - self.times[k])[:, None]
        s = ((times - self.times[k])[:, None]) / h
        return (_hermite(self.position, self.velocity, k, h, s), _hermite(self.velocity, self.acceleration, k, h, s),
                (1.0 - s) * self.acceleration[k] + s * self.acceleration[k + 1])


def _hermite(value: np.ndarray, slope: np.ndarray, k: np.ndarray, h: np.ndarray, s: np.ndarray) -> np.ndarray:
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * value[k] + (s3 - 2 * s2 + s) * h * slope[k]
            + (-2 * s3 + 3 * s2) * value[k + 1] + (s3 - s2) * h * slope[k + 1])


class MovingTrajectory:
    """A commanded :class:`~lt_graph.sim.trajectory.Trajectory` with a drawn random motion added: the same
    ``duration`` and ``sample`` (position, velocity, acceleration, commanded mode)."""

    def __init__(self, trajectory, motion: DrawnMotion):
        self.trajectory = trajectory
        self.motion = motion
        self.duration = trajectory.duration

    def sample(self, times: np.ndarray):
        position, velocity, acceleration, mode = self.trajectory.sample(times)
        dp, dv, da = self.motion.sample(times)
        return position + dp, velocity + dv, acceleration + da, mode


#: the seed stream of a simulation's random motion (``numpy.random.default_rng((seed, MOTION_STREAM))``): apart
#: from the readings' stream, so that a motion leaves every other draw as it was
MOTION_STREAM = 0x6D6F74


def moving(trajectory, motion: WhiteJerkMotion | None, seed: int, stamps: np.ndarray, margin_s: float = 1.0):
    """``trajectory`` with ``motion`` drawn over the stamps (and ``margin_s`` either side: latencies and jitter
    sample a little outside them); ``motion=None``: ``trajectory`` itself."""
    if motion is None:
        return trajectory
    rng = np.random.default_rng((int(seed), MOTION_STREAM))
    return MovingTrajectory(trajectory, motion.draw(float(np.min(stamps)) - margin_s,
                                                    float(np.max(stamps)) + margin_s, rng))


def motion_parameters(motion: WhiteJerkMotion | None) -> tuple:
    """The truth parameter of a random motion: ``motion.white_jerk_psd`` [m^2/s^5] (none without one)."""
    from ..io.parameters import ParameterEstimate

    return () if motion is None else (ParameterEstimate("motion.white_jerk_psd", float(motion.psd_m2_s5)),)
