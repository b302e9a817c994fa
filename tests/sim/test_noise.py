"""Simulated reading noise beyond the white Gaussian (lt_graph.sim.noise): the sample statistics of the drawn
noise match its parameters, each within a few of its own sampling sigmas; the scene keeps the nominal
sigmas and the truth carries the true ones."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.io.parameters import read_parameters
from lt_graph.io.scene import read_scene
from lt_graph.models.spherical import point_from_reading, reading_from_point
from lt_graph.sim import cube, simulate, twotrackers, write_simulation
from lt_graph.sim.noise import ReadingNoiseTruth

NOMINAL = np.array([cube.SIGMA_RANGE_M, cube.SIGMA_ANGLE_RAD, cube.SIGMA_ANGLE_RAD])
N = 100_000
Z = 4.5  # bounds in sampling sigmas


def _readings(log, rows=slice(None)):
    return np.column_stack([log.range_m[rows], log.azimuth_rad[rows], log.zenith_rad[rows]])


def _cube_residuals(sim, readings: int):
    """Readings minus the noise-free readings at each reading's true sampling time (stamp - latency)."""
    latency = sim.truth_parameters["T1.latency_s"].value
    trajectory = cube.cube_trajectory(laps=cube.laps_for(readings, cube.RATE_HZ))
    position = trajectory.sample(sim.log.time_s - latency)[0]
    clean = np.column_stack(reading_from_point(position))
    return _readings(sim.log) - clean, clean, position


def test_the_identity_truth_draws_exactly_the_plain_noise():
    for scenario, options in (("cube", {"duration_scale": 0.2}), ("twotrackers", {"duration_scale": 0.2})):
        plain = simulate(scenario, seed=7, **options)
        same = simulate(scenario, seed=7, noise=ReadingNoiseTruth(), **options)
        np.testing.assert_array_equal(_readings(plain.log), _readings(same.log))
        np.testing.assert_array_equal(plain.log.time_s, same.log.time_s)
        assert plain.noise is None and plain.notes == same.notes[:len(plain.notes)]
        assert ReadingNoiseTruth().is_identity
        # the default truth parameters are untouched; with a truth they gain the true noise
        assert not any("sigma" in name for name in plain.truth_parameters.names())
        assert "T1.sigma_range_m" in same.truth_parameters.names()


def test_readings_gives_exactly_that_many_rows_quickly():
    sim = cube.simulate(seed=1, readings=N)
    assert len(sim.log) == N and np.allclose(np.diff(sim.log.time_s), 1e-3)
    assert len(sim.truth) == N
    assert cube.laps_for(N, cube.RATE_HZ) == 4  # one lap: 34,790 readings, each further one 30,240
    two = twotrackers.simulate(seed=1, readings=50_001)
    assert len(two.log) == 50_001 and np.all(np.diff(two.log.time_s) > 0)
    assert two.truth.time_s[-1] >= two.log.time_s[-1]
    with pytest.raises(ValueError):
        cube.simulate(readings=N, laps=2)


def test_scaled_and_range_proportional_sigmas():
    scale, per_metre = (0.3, 3.0, 1.7), (4e-6, 0.0, 2e-6)  # b: 4 um/m in range, 2 urad/m in zenith
    truth = ReadingNoiseTruth(scale=scale, per_metre=per_metre)
    sim = cube.simulate(seed=11, readings=N, noise=truth)
    residual, clean, _ = _cube_residuals(sim, N)
    sigma = truth.sigmas(NOMINAL, clean[:, 0])
    standardised = residual / sigma
    # the sample variance of n Gaussian draws over sigma^2: 1 +- sqrt(2 / n)
    assert np.all(np.abs(standardised.var(axis=0) - 1.0) < Z * np.sqrt(2.0 / N))
    assert np.all(np.abs(standardised.mean(axis=0)) < Z / np.sqrt(N))
    # the range dependence is there: near and far thirds scatter as a + b d at their own ranges
    near, far = clean[:, 0] < np.quantile(clean[:, 0], 1 / 3), clean[:, 0] > np.quantile(clean[:, 0], 2 / 3)
    for c in (0, 2):
        for rows in (near, far):
            ratio = residual[rows, c].var() / np.mean(sigma[rows, c] ** 2)
            assert abs(ratio - 1.0) < Z * np.sqrt(2.0 / rows.sum())
        assert residual[far, c].std() / residual[near, c].std() > 1.03  # ranges 4.6 .. 5.2 m
    # a constant sigma at the mean level would not fit the ends
    constant = residual[far, 0].var() / np.mean(sigma[:, 0]) ** 2
    assert abs(constant - 1.0) > Z * np.sqrt(2.0 / far.sum())

    # the scene keeps the nominal sigmas (what a user would believe), the truth file the true ones
    tracker = sim.scene.trackers[0]
    np.testing.assert_array_equal(tracker.measurement_sigmas, NOMINAL)
    parameters = sim.truth_parameters
    np.testing.assert_allclose([parameters[f"T1.sigma_{c}"].value for c in ("range_m", "azimuth_rad", "zenith_rad")],
                               np.array(scale) * NOMINAL)
    assert parameters["T1.sigma_range_m_per_m"].value == 4e-6 and parameters["T1.sigma_zenith_rad_per_m"].value == 2e-6
    assert "T1.sigma_azimuth_rad_per_m" not in parameters.names() and "T1.noise_dof" not in parameters.names()


def test_written_scene_is_nominal_and_truth_parameters_true(tmp_path):
    truth = ReadingNoiseTruth(scale=(2.0, 0.5, 0.5), dof=7.0, sigma_time_s=30e-6)
    write_simulation(tmp_path, cube.simulate(seed=2, duration_scale=0.05, noise=truth))
    spec = read_scene(tmp_path / "scene.toml").trackers[0]
    assert (spec.sigma_range_m, spec.sigma_azimuth_rad) == (cube.SIGMA_RANGE_M, cube.SIGMA_ANGLE_RAD)
    written = read_parameters(tmp_path / "truth_parameters.json")
    assert written["T1.sigma_range_m"].value == pytest.approx(2 * cube.SIGMA_RANGE_M, rel=1e-12)
    assert written["T1.sigma_time_s"].value == pytest.approx(30e-6)
    assert written["T1.noise_dof"].value == 7.0


def _t_moment(dof: float, order: int) -> float:
    """E[x^order] of a unit-scale Student-t (even order < dof)."""
    value = 1.0
    for j in range(1, order // 2 + 1):
        value *= (2 * j - 1) * dof / (dof - 2 * j)
    return value


def test_student_t_variance_kurtosis_and_shared_mixing_weight():
    dof = 10.0  # the 8th moment exists for dof > 8: the sample kurtosis has a finite sampling sigma
    truth = ReadingNoiseTruth(scale=(1.0, 2.0, 0.5), dof=dof)
    sim = cube.simulate(seed=5, readings=N, noise=truth)
    residual, clean, _ = _cube_residuals(sim, N)
    x = residual / truth.sigmas(NOMINAL, clean[:, 0])  # unit-scale t draws
    m2, m4, m6, m8 = (_t_moment(dof, k) for k in (2, 4, 6, 8))
    assert truth.variance_factor == pytest.approx(m2) == pytest.approx(1.25)
    # sample variance: E = dof / (dof - 2), sampling sigma sqrt((m4 - m2^2) / n)
    assert np.all(np.abs(x.var(axis=0) - m2) < Z * np.sqrt((m4 - m2**2) / N))
    # kurtosis m4 / m2^2 = 3 + 6 / (dof - 4) = 4; its sampling sigma by the delta method
    kurtosis = np.mean(x**4, axis=0) / x.var(axis=0) ** 2
    k = m4 / m2**2
    assert k == pytest.approx(3 + 6 / (dof - 4))
    var_k = ((m8 - m4**2) / m2**4 - 4 * m4 * (m6 - m2 * m4) / m2**5 + 4 * m4**2 * (m4 - m2**2) / m2**6) / N
    assert np.all(np.abs(kurtosis - k) < Z * np.sqrt(var_k)), (kurtosis, np.sqrt(var_k))
    assert np.all(kurtosis > 3.5)  # clearly not Gaussian (3 +- 0.03 at this n)
    # one mixing weight per reading: the components' squares correlate by Var(1/w) / Var(x^2), not 0
    var_inverse_w = 2 * dof**2 / ((dof - 2) ** 2 * (dof - 4))
    expected = var_inverse_w / (m4 - m2**2)
    squares = x**2
    for a, b in ((0, 1), (0, 2), (1, 2)):
        batches = [np.corrcoef(chunk[:, a], chunk[:, b])[0, 1] for chunk in np.array_split(squares, 25)]
        standard_error = np.std(batches, ddof=1) / np.sqrt(len(batches))
        got = np.corrcoef(squares[:, a], squares[:, b])[0, 1]
        assert abs(got - expected) < Z * standard_error and got > 0.05, (got, expected, standard_error)
        assert abs(np.corrcoef(x[:, a], x[:, b])[0, 1]) < Z / np.sqrt(N)  # uncorrelated all the same


def test_time_jitter_lies_along_the_track_and_grows_with_speed():
    sigma_time = 100e-6
    # white noise made negligible (1e-3 x: ~10 nm) so that the reading error is the kinematic part alone
    truth = ReadingNoiseTruth(scale=1e-3, sigma_time_s=sigma_time)
    sim = cube.simulate(seed=9, readings=N, noise=truth)
    latency = sim.truth_parameters["T1.latency_s"].value
    trajectory = cube.cube_trajectory(laps=cube.laps_for(N, cube.RATE_HZ))
    position, velocity, _, _ = trajectory.sample(sim.log.time_s - latency)
    error = point_from_reading(sim.log.range_m, sim.log.azimuth_rad, sim.log.zenith_rad) - position
    speed = np.linalg.norm(velocity, axis=1)
    moving = speed > 0.05
    direction = velocity[moving] / speed[moving, None]
    along = np.sum(error[moving] * direction, axis=1)
    cross = np.linalg.norm(error[moving] - along[:, None] * direction, axis=1)
    # Ulrich eq. 20: x_k = x + V t_s, so along / speed = t_s ~ N(0, sigma_time) at every speed
    lag = along / speed[moving]
    assert abs(lag.std() / sigma_time - 1.0) < Z * np.sqrt(0.5 / moving.sum())
    for low, high in ((0.05, 0.25), (0.25, 0.45), (0.45, 1.0)):
        band = (speed[moving] > low) & (speed[moving] <= high)
        assert band.sum() > 2000
        assert abs(lag[band].std() / sigma_time - 1.0) < Z * np.sqrt(0.5 / band.sum())
        # the along-track residual is proportional to speed: its RMS is speed * sigma_time
        rms = np.sqrt(np.mean(along[band] ** 2) / np.mean(speed[moving][band] ** 2))
        assert abs(rms / sigma_time - 1.0) < Z * np.sqrt(0.5 / band.sum())
    assert np.sqrt(np.mean(cross**2)) < 0.01 * np.sqrt(np.mean(along**2))  # none across the track
    still = speed == 0.0
    assert still.sum() > 5000 and np.sqrt(np.mean(np.sum(error[still] ** 2, 1))) < 1e-7  # none at rest
    assert sim.truth_parameters["T1.sigma_time_s"].value == sigma_time


def test_twotrackers_noise_per_tracker():
    truth = ReadingNoiseTruth(scale=(0.5, 2.0, 2.0))
    sim = twotrackers.simulate(seed=4, readings=60_000, noise={"T2": truth})
    names = sim.truth_parameters.names()
    assert "T2.sigma_range_m" in names and "T1.sigma_range_m" not in names
    latency = {k: sim.truth_parameters[f"{k}.latency_s"].value for k in ("T1", "T2")}
    from lt_graph.io.units import to_rad
    from lt_graph.models.frames import rotation_from_rpy, to_tracker

    trajectory = cube.cube_trajectory(laps=1)
    poses = {"T1": (np.eye(3), np.zeros(3)),
             "T2": (rotation_from_rpy(*to_rad(twotrackers.T2_RPY_DEG)), twotrackers.T2_POSITION_M)}
    for k, expected in (("T1", NOMINAL), ("T2", truth.floor(NOMINAL))):
        rows = sim.log.of_tracker(k)
        position = trajectory.sample(sim.log.time_s[rows] - latency[k])[0]
        clean = np.column_stack(reading_from_point(to_tracker(position, *poses[k])))
        residual = _readings(sim.log, rows) - clean
        assert np.all(np.abs(residual.std(axis=0) / expected - 1.0) < Z * np.sqrt(0.5 / len(clean)))
    # the scene states T2's nominal sigmas, not the true ones
    np.testing.assert_array_equal(sim.scene.tracker("T2").measurement_sigmas, NOMINAL)
    with pytest.raises(ValueError, match="unknown trackers"):
        twotrackers.simulate(seed=4, duration_scale=0.01, noise={"T3": truth})


def test_bad_truths_are_refused():
    for bad in ({"scale": 0.0}, {"scale": (1.0, -1.0, 1.0)}, {"per_metre": -1e-6}, {"dof": 0.0},
                {"sigma_time_s": -1.0}, {"dof": float("nan")}):
        with pytest.raises(ValueError):
            ReadingNoiseTruth(**bad)
    drawn = ReadingNoiseTruth.drawn(np.random.default_rng(0))
    assert all(0.3 <= s <= 3.0 for s in drawn.scale)
