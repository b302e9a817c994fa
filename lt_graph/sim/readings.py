"""Simulated tracker readings of a moving target: the spherical model (Ulrich eq. 1) plus Gaussian noise.

A reading stamped t sees the target at t - latency (formats spec section 2,
Ulrich eq. 20); the target's world position is taken into the tracker frame by
the tracker's true pose.
"""

from __future__ import annotations

import numpy as np

from ..models.frames import to_tracker
from ..models.readings import TrackerPose
from ..models.spherical import reading_from_point
from .trajectory import Trajectory


def spherical_readings(trajectory: Trajectory, stamps: np.ndarray, latency_s: float, pose: TrackerPose,
                       sigmas: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range, azimuth, zenith) at ``stamps`` with noise of the (range, azimuth, zenith) ``sigmas``."""
    position, _, _, _ = trajectory.sample(stamps - latency_s)
    range_m, azimuth, zenith = reading_from_point(to_tracker(position, pose.rotation, pose.position))
    count = len(stamps)
    range_m = range_m + rng.normal(0.0, sigmas[0], count)
    azimuth = azimuth + rng.normal(0.0, sigmas[1], count)
    zenith = zenith + rng.normal(0.0, sigmas[2], count)
    return range_m, azimuth, zenith


def noisy_spherical_readings(trajectory: Trajectory, stamps: np.ndarray, latency_s: float, pose: TrackerPose,
                             nominal_sigmas: np.ndarray, noise, rng: np.random.Generator
                             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(range, azimuth, zenith) at ``stamps`` with the true noise ``noise``
    (:class:`lt_graph.sim.noise.ReadingNoiseTruth`) around the scene's ``nominal_sigmas``: each reading is
    taken at its stamp minus the latency plus its time-stamp jitter (Ulrich eq. 20) and scattered by
    ``sigma_c(d)`` at its true range, Gaussian or Student-t.  ``noise=None`` or the identity truth: exactly
    :func:`spherical_readings`."""
    if noise is None:
        return spherical_readings(trajectory, stamps, latency_s, pose, nominal_sigmas, rng)
    offsets = noise.draw_time_offsets(len(stamps), rng)
    position, _, _, _ = trajectory.sample(stamps - latency_s + offsets)
    range_m, azimuth, zenith = reading_from_point(to_tracker(position, pose.rotation, pose.position))
    errors = noise.draw_errors(nominal_sigmas, range_m, rng)
    return range_m + errors[:, 0], azimuth + errors[:, 1], zenith + errors[:, 2]
