"""``simulate twotrackers``: the cube run read by two trackers at their own rates and latencies.

The test of the 4D path (position and time) estimated jointly with the instruments: the second
tracker's pose and latency are unknowns of the graph, and its readings interleave with the first's.

* **Path**: the cube run of :mod:`lt_graph.sim.cube` (edges and semicircles).
* **T1**: as in ``cube``: the reference (world) frame, 1 kHz from t = 0,
  latency drawn from N(0, 5 us), prior 0 +- 5 us.
* **T2**: on the other side of the cube, 3.4 m from its centre, at
  (7.6, 2.0, 0.3) m, turned (roll, pitch, yaw) = (0.3, -0.4, 215) deg to face
  it; 800 Hz from t = 0.37 ms (its own clock: its stamps never coincide with
  T1's); latency drawn from N(100 us, 20 us) (a tracker whose readings are
  processed later than the reference's, "about 100 us"); the scene states the
  pose with a prior of 5 mm and 0.2 deg around a guess drawn from that prior,
  and the latency as 100 us +- 50 us.
* **Noise**: both AT901 class, as in ``cube``.
* ``truth.csv`` holds the path on a 1 kHz grid (at least as dense as either
  tracker's readings); cubic Hermite interpolation between its samples is
  within a.h^2/8 = 0.25 um of the path (a = 2 m/s^2 ramps, h = 1 ms).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from ..io.log import Log
from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.scene import Scene, TrackerSpec
from ..io.truth import Truth
from ..io.units import to_rad
from ..models.readings import TrackerPose
from . import Simulation, cube
from .noise import ReadingNoiseTruth, known_trackers, noise_parameters, truth_for
from .process_noise import WhiteJerkMotion, motion_parameters, moving
from .readings import noisy_spherical_readings

T2_POSITION_M = np.array([7.6, 2.0, 0.3])
T2_RPY_DEG = np.array([0.3, -0.4, 215.0])
T2_RATE_HZ = 800.0
T2_START_S = 0.37e-3
T2_LATENCY_S = 100e-6
T2_LATENCY_SPREAD_S = 20e-6
T2_LATENCY_PRIOR_S = 50e-6
PRIOR_POSITION_M = 5e-3
PRIOR_ROTATION_DEG = 0.2


def simulate(seed: int = 0, duration_scale: float = 1.0, rate_scale: float = 1.0, *, laps: int = 1,
             noise: ReadingNoiseTruth | Mapping[str, ReadingNoiseTruth] | None = None,
             readings: int | None = None, motion: WhiteJerkMotion | None = None) -> Simulation:
    """Simulate the two-tracker run (module docstring); ``rate_scale`` scales both trackers' rates (the truth
    stays on the 1 kHz grid); ``laps``: the cube path run that many times (as in ``cube``).

    ``noise``: the readings' true noise, one :class:`lt_graph.sim.noise.ReadingNoiseTruth` for both trackers
    or a mapping ``{"T1": ..., "T2": ...}`` (a tracker left out keeps the plain noise); the scene states the
    nominal sigmas, the truth parameters carry the true ones.  ``readings``: exactly that many rows of both
    trackers together, the path repeated as often as needed (instead of ``laps`` and ``duration_scale``).
    ``motion``: a random motion of the target on top of the commanded path, as in ``cube.simulate``."""
    known_trackers(noise, ("T1", "T2"))
    rng = np.random.default_rng(seed)
    rates = {"T1": cube.scaled_rate(cube.RATE_HZ, rate_scale), "T2": cube.scaled_rate(T2_RATE_HZ, rate_scale)}
    if readings is not None:
        if laps != 1 or duration_scale != 1.0:
            raise ValueError("give readings, or laps and duration_scale, not both")
        # rows by time t: about t * (r1 + r2) + 2; one reading's period of margin, trimmed below
        laps = cube.laps_for(int(np.ceil(readings * rates["T1"] / (rates["T1"] + rates["T2"]))) + 2, rates["T1"])
    trajectory = cube.cube_trajectory(laps=laps)
    duration = trajectory.duration * duration_scale
    reference = cube.scene().trackers[0]
    t2_true = TrackerSpec(
        id="T2", model="spherical", range_kind="absolute", reference=False,
        position_m=tuple(T2_POSITION_M), rotation_rpy_rad=tuple(to_rad(T2_RPY_DEG)),
        sigma_range_m=cube.SIGMA_RANGE_M, sigma_azimuth_rad=cube.SIGMA_ANGLE_RAD, sigma_zenith_rad=cube.SIGMA_ANGLE_RAD,
    )
    latency = {"T1": float(rng.normal(0.0, cube.LATENCY_SIGMA_S)),
               "T2": float(rng.normal(T2_LATENCY_S, T2_LATENCY_SPREAD_S))}
    stamps = {"T1": np.arange(int(np.floor(duration * rates["T1"])) + 1) / rates["T1"],
              "T2": T2_START_S + np.arange(int(np.floor((duration - T2_START_S) * rates["T2"])) + 1) / rates["T2"]}
    if readings is not None:  # the first ``readings`` rows in time (the two trackers' stamps never coincide)
        if len(stamps["T1"]) + len(stamps["T2"]) < readings:
            raise ValueError(f"readings={readings} is more than the path holds at these rates")
        last = np.sort(np.concatenate([stamps["T1"], stamps["T2"]]))[int(readings) - 1]
        stamps = {k: v[v <= last] for k, v in stamps.items()}
        duration = float(last) + 1.0 / cube.RATE_HZ  # the truth's grid reaches past the last reading
    trajectory = moving(trajectory, motion, seed, np.array([0.0, duration]))
    values = {tracker.id: noisy_spherical_readings(trajectory, stamps[tracker.id], latency[tracker.id],
                                                   TrackerPose.of(tracker), tracker.measurement_sigmas,
                                                   truth_for(noise, tracker.id), rng)
              for tracker in (reference, t2_true)}
    time_s = np.concatenate([stamps["T1"], stamps["T2"]])
    which = np.concatenate([np.zeros(len(stamps["T1"]), np.int32), np.ones(len(stamps["T2"]), np.int32)])
    order = np.argsort(time_s, kind="stable")
    column = lambda k: np.concatenate([values["T1"][k], values["T2"][k]])[order]  # noqa: E731
    log = Log(time_s[order], which[order], ("T1", "T2"), range_m=column(0), azimuth_rad=column(1), zenith_rad=column(2))

    guess = replace(
        t2_true,
        position_m=tuple(T2_POSITION_M + rng.normal(0.0, PRIOR_POSITION_M, 3)),
        rotation_rpy_rad=tuple(to_rad(T2_RPY_DEG + rng.normal(0.0, PRIOR_ROTATION_DEG, 3))),
        position_sigma_m=PRIOR_POSITION_M, rotation_sigma_rad=to_rad(PRIOR_ROTATION_DEG),
        latency_s=T2_LATENCY_S, latency_sigma_s=T2_LATENCY_PRIOR_S,
    )
    base = cube.scene()
    scene = Scene((reference, guess), (), base.motion)
    grid = np.arange(int(np.floor(duration * cube.RATE_HZ)) + 1) / cube.RATE_HZ
    position, velocity, _, mode = trajectory.sample(grid)
    truth = Truth(grid, position, velocity, mode)
    parameters = ParameterSet((
        ParameterEstimate("T1.latency_s", latency["T1"]),
        ParameterEstimate("T2.position_m", T2_POSITION_M.copy()),
        ParameterEstimate("T2.rotation_rpy_deg", T2_RPY_DEG.copy()),
        ParameterEstimate("T2.latency_s", latency["T2"]),
    ) + noise_parameters(noise, (reference, t2_true)) + motion_parameters(motion))
    notes = (f"T1 at the origin, {rates['T1']:g} Hz; T2 at {T2_POSITION_M.tolist()} m, {rates['T2']:g} Hz from "
             f"{T2_START_S} s; the cube path of 'simulate cube'",)
    if noise is not None:
        notes += ("the scene states the nominal noise; the true reading noise is in truth_parameters.json",)
    if motion is not None:
        notes += (motion.describe(),)
    return Simulation("twotrackers", seed, log, scene, truth, parameters, notes, noise=noise)
