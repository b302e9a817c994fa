"""``simulate cube``: Ulrich's kinematic experiment (section IV, fig. 5 and 7).

A robot carries a cat's-eye reflector along the edges of a cube and then around
semicircles on its faces, stopping at every corner, with long stand-stills at
the start and the end; one tracker reads it at 1 kHz.  The numbers, and why:

* **Cube**: edge 0.40 m, nearest corner 4.6 m from the tracker (ranges 4.6 to
  5.1 m).  At about 4.9 m the manufacturer's kinematic approximation of
  20 um/m (Ulrich section V) gives sigma ~ 0.1 mm, the size of Ulrich's
  "Approx." column in Table II (0.1019 mm), so the geometry is comparable.
* **Path**: the 12 edges need 15 traversals (a cube has no Euler path; three
  edges are run twice), then six semicircles of radius 0.20 m, one on each face,
  chained corner to corner.  3 s stand-still at start and end ("long" against a
  1 s edge), 0.2 s at each corner ("near stand-still at the corners").
* **Speed**: 500 mm/s cruise (Ulrich's constant speed), 2 m/s^2 ramps (an
  industrial robot's TCP acceleration on such a path: 0.25 s to cruise speed,
  visible as the dips of fig. 7).
* **Noise** (AT901 class, Gaussian): range 10 um (the ADM's +-10 um MPE taken as
  1 sigma, conservative), azimuth and zenith 5 urad each (transverse MPE
  15 um + 6 um/m at 5 m is 45 um; the typical value, half of it, is ~22 um,
  i.e. 4.5 urad; rounded up).
* **Latency**: drawn per seed from N(0, 5 us): Ulrich takes the delay as
  +-5 us (section V); the scene states latency 0 with sigma 5 us, so the prior
  is honest for Monte Carlo runs.
* **Rate**: 1 kHz readings stamped exactly on the 1 kHz trigger; a reading
  stamped t measures the target at t - latency.

``truth.csv`` holds the path at every reading's stamp, with the true mode
(:mod:`lt_graph.sim.trajectory`).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..io.log import Log
from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.scene import MotionSpec, Scene, TrackerSpec
from ..io.truth import Truth
from ..models.readings import TrackerPose
from . import Simulation
from .noise import ReadingNoiseTruth, known_trackers, noise_parameters, truth_for
from .process_noise import WhiteJerkMotion, motion_parameters, moving
from .readings import noisy_spherical_readings
from .trajectory import Arc, Dwell, Line, Move, SpeedProfile, Trajectory

EDGE_M = 0.40
CUBE_ORIGIN_M = np.array([4.6, -0.2, -0.45])  # the corner (0, 0, 0) of the cube
SPEED_M_S = 0.5
ACCELERATION_M_S2 = 2.0
START_STOP_DWELL_S = 3.0
CORNER_DWELL_S = 0.2
RATE_HZ = 1000.0
SIGMA_RANGE_M = 10e-6
SIGMA_ANGLE_RAD = 5e-6
LATENCY_SIGMA_S = 5e-6

#: corners visited along the edges: bottom square, up, top square, then the three
#: remaining verticals with the top/bottom edges between them run a second time
EDGE_WALK = ("000", "100", "110", "010", "000", "001", "101", "111", "011", "001",
             "101", "100", "110", "111", "011", "010")
#: semicircles: (from, to, the face they lie in: axis and side), one per face
SEMICIRCLES = (("010", "000", 0, 0), ("000", "100", 2, 0), ("100", "101", 1, 0),
               ("101", "111", 0, 1), ("111", "011", 2, 1), ("011", "010", 1, 1))


def corner(label: str) -> np.ndarray:
    return CUBE_ORIGIN_M + EDGE_M * np.array([int(c) for c in label], float)


def semicircle(start: str, end: str, axis: int, side: int) -> Arc:
    """The half circle over the edge start-end that bulges into the face ``x[axis] = side``."""
    a, b = corner(start), corner(end)
    center = 0.5 * (a + b)
    face_center = CUBE_ORIGIN_M + EDGE_M * 0.5
    face_center = face_center.copy()
    face_center[axis] = CUBE_ORIGIN_M[axis] + EDGE_M * side
    w = face_center - center
    w -= np.dot(w, b - a) / np.dot(b - a, b - a) * (b - a)
    return Arc(center, EDGE_M / 2, (a - center) / np.linalg.norm(a - center), w / np.linalg.norm(w))


def scaled_rate(rate_hz: float, rate_scale: float) -> float:
    if not (np.isfinite(rate_scale) and 0.0 < rate_scale <= 1.0):
        raise ValueError(f"rate_scale must be in (0, 1], got {rate_scale!r}")
    return float(rate_hz) * float(rate_scale)


def cube_trajectory(speed: float = SPEED_M_S, acceleration: float = ACCELERATION_M_S2, laps: int = 1) -> Trajectory:
    """The run; with ``laps`` > 1 the path is repeated, an edge from its last corner back to the first between laps."""
    steps: list = [Dwell(corner(EDGE_WALK[0]), START_STOP_DWELL_S)]
    for lap in range(laps):
        if lap:
            back = Line(corner(SEMICIRCLES[-1][1]), corner(EDGE_WALK[0]))
            steps += [Move(back, SpeedProfile(back.length, speed, acceleration)), Dwell(corner(EDGE_WALK[0]), CORNER_DWELL_S)]
        for a, b in zip(EDGE_WALK[:-1], EDGE_WALK[1:]):
            line = Line(corner(a), corner(b))
            steps += [Move(line, SpeedProfile(line.length, speed, acceleration)), Dwell(corner(b), CORNER_DWELL_S)]
        for start, end, axis, side in SEMICIRCLES:
            arc = semicircle(start, end, axis, side)
            steps += [Move(arc, SpeedProfile(arc.length, speed, acceleration)), Dwell(corner(end), CORNER_DWELL_S)]
    steps[-1] = Dwell(corner(SEMICIRCLES[-1][1]), START_STOP_DWELL_S)
    return Trajectory(steps)


def scene() -> Scene:
    tracker = TrackerSpec(
        id="T1", model="spherical", range_kind="absolute", reference=True,
        position_m=(0.0, 0.0, 0.0), rotation_rpy_rad=(0.0, 0.0, 0.0),
        sigma_range_m=SIGMA_RANGE_M, sigma_azimuth_rad=SIGMA_ANGLE_RAD, sigma_zenith_rad=SIGMA_ANGLE_RAD,
        latency_s=0.0, latency_sigma_s=LATENCY_SIGMA_S,
    )
    motion = MotionSpec(
        models=("cv", "ca", "ct"),
        psd={"cv": 1e-4, "ca": 10.0, "ct": 1e-2},
        transition=((0.98, 0.01, 0.01), (0.01, 0.98, 0.01), (0.01, 0.01, 0.98)),
    )
    return Scene((tracker,), (), motion)


def laps_for(readings: int, rate_hz: float) -> int:
    """The fewest laps of the path that hold ``readings`` readings at ``rate_hz``."""
    if int(readings) != readings or readings < 2:
        raise ValueError(f"readings must be an integer >= 2, got {readings!r}")
    laps = 1
    while np.floor(cube_trajectory(laps=laps).duration * rate_hz) + 1 < readings:
        laps += 1
    return laps


def simulate(seed: int = 0, duration_scale: float = 1.0, laps: int = 1, rate_scale: float = 1.0, *,
             noise: ReadingNoiseTruth | Mapping[str, ReadingNoiseTruth] | None = None,
             readings: int | None = None, motion: WhiteJerkMotion | None = None) -> Simulation:
    """Simulate the cube run with noise and latency drawn from ``seed`` (``laps`` times round, for long logs;
    ``rate_scale``: the tracker's rate as a share of ``RATE_HZ``, for Monte Carlo campaigns over the whole path).

    ``noise``: the readings' true noise (:class:`lt_graph.sim.noise.ReadingNoiseTruth`, or a mapping
    ``{"T1": ...}``); the scene still states the nominal sigmas, the truth parameters carry the true ones.
    ``readings``: exactly that many readings, the path repeated as often as needed (instead of ``laps`` and
    ``duration_scale``; 100,000 readings at 1 kHz: four laps, 0.1 s to simulate).  ``motion``: a random motion of
    the target on top of the commanded path (:class:`lt_graph.sim.process_noise.WhiteJerkMotion`, drawn from its
    own stream of ``seed``: the readings' draws stay those of ``motion=None``); its density goes to the truth
    parameters as ``motion.white_jerk_psd``."""
    known_trackers(noise, ("T1",))
    rng = np.random.default_rng(seed)
    rate_hz = scaled_rate(RATE_HZ, rate_scale)
    if readings is not None:
        if laps != 1 or duration_scale != 1.0:
            raise ValueError("give readings, or laps and duration_scale, not both")
        laps = laps_for(readings, rate_hz)
    trajectory = cube_trajectory(laps=laps)
    count = int(np.floor(trajectory.duration * duration_scale * rate_hz)) + 1 if readings is None else int(readings)
    stamps = np.arange(count) / rate_hz
    latency = float(rng.normal(0.0, LATENCY_SIGMA_S))
    trajectory = moving(trajectory, motion, seed, stamps)
    the_scene = scene()
    tracker = the_scene.trackers[0]  # the reference: its frame is the world frame
    range_m, azimuth, zenith = noisy_spherical_readings(trajectory, stamps, latency, TrackerPose.of(tracker),
                                                        tracker.measurement_sigmas, truth_for(noise, "T1"), rng)
    log = Log(stamps, np.zeros(count, np.int32), ("T1",), range_m=range_m, azimuth_rad=azimuth, zenith_rad=zenith)
    truth_position, truth_velocity, _, truth_mode = trajectory.sample(stamps)
    truth = Truth(stamps, truth_position, truth_velocity, truth_mode)
    parameters = ParameterSet((ParameterEstimate("T1.latency_s", latency),) + noise_parameters(noise, (tracker,))
                              + motion_parameters(motion))
    notes = (
        f"cube edge {EDGE_M} m at {CUBE_ORIGIN_M.tolist()} m, {SPEED_M_S} m/s, {ACCELERATION_M_S2} m/s^2, "
        f"{rate_hz:g} Hz, noise range {SIGMA_RANGE_M} m, angles {SIGMA_ANGLE_RAD} rad",
    )
    if noise is not None:
        notes += ("the scene states the nominal noise; the true reading noise is in truth_parameters.json",)
    if motion is not None:
        notes += (motion.describe(),)
    return Simulation("cube", seed, log, the_scene, truth, parameters, notes, noise=noise)
