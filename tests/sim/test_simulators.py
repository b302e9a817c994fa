"""The built-in scenarios: their readings reproduce the truth within the stated noise."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.models import gimbal_mirror
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.models.spherical import reading_from_point
from lt_graph.io.units import to_rad
from lt_graph.sim import cube, multibeam, simulate, write_simulation
from lt_graph.demo import load_dataset


def test_cube_readings_scatter_with_the_stated_noise():
    sim = simulate("cube", seed=4)
    log, truth = sim.log, sim.truth
    latency = sim.truth_parameters["T1.latency_s"].value
    assert abs(latency) < 5 * cube.LATENCY_SIGMA_S
    expected = np.column_stack(reading_from_point(truth.position_at(log.time_s - latency)))
    residual = np.column_stack([log.range_m, log.azimuth_rad, log.zenith_rad]) - expected
    n = len(log)
    assert n == pytest.approx(34790, abs=2)
    # sample sigma of n Gaussian draws: relative standard error 1/sqrt(2n) ~ 0.4 %
    np.testing.assert_allclose(residual.std(axis=0), [cube.SIGMA_RANGE_M, cube.SIGMA_ANGLE_RAD, cube.SIGMA_ANGLE_RAD],
                               rtol=0.02)
    np.testing.assert_allclose(residual.mean(axis=0), 0.0, atol=4 * cube.SIGMA_RANGE_M / np.sqrt(n))
    assert np.all(np.diff(log.time_s) == pytest.approx(1e-3))
    assert 3.0 <= truth.time_s[np.argmax(np.linalg.norm(truth.velocity_m_s, axis=1) > 0)] <= 3.01  # start dwell


def test_multibeam_geometry_and_noise(tmp_path):
    sim = simulate("multibeam", seed=5, points_per_plane=30)
    log, truth = sim.log, sim.truth
    assert len(log) == 270 and log.tracker_ids == ("T1", "T2", "T3") and len(log.point_ids) == 90
    for plane_id, normal, offset in multibeam.PLANES:
        k = log.plane_ids.index(plane_id)
        points = truth.position_m[np.unique(log.point[log.plane == k])]
        distance = points @ normal - offset
        assert np.abs(distance).max() <= multibeam.ROUGHNESS_M
        assert np.abs(distance).max() > 0.5 * multibeam.ROUGHNESS_M  # roughness was applied
    for j, (tracker_id, position, rpy_deg) in enumerate(multibeam.TRACKERS):
        rows = log.tracker == j
        rotation = rotation_from_rpy(*to_rad(rpy_deg))
        local = gimbal_mirror.target_from_reading(log.range_m[rows], log.azimuth_rad[rows], log.zenith_rad[rows],
                                                  gimbal_mirror.params_from_dict(gimbal_mirror.TABLE2),
                                                  multibeam.BEAM_LENGTH_OFFSET_M)
        error = np.linalg.norm(local @ rotation.T + position - truth.position_m[log.point[rows]], axis=1)
        # uniform +-30 urad on two joint angles, doubled by the mirror, at <= 1.3 m; +-1 um in range
        assert error.max() <= 2 * 1.3 * 30e-6 * np.sqrt(2) + 1e-6
        assert error.mean() > 5e-6  # the noise is there
    truth_names = set(sim.truth_parameters.names())
    assert {"T2.position_m", "T3.rotation_rpy_deg", "T1.range_offset_m", "P3.normal",
            "T2.alignment.mirror_center_x_m"} <= truth_names
    assert all(t.model == "gimbal-mirror" for t in sim.scene.trackers)
    np.testing.assert_allclose(sim.truth_parameters["T2.rotation_rpy_deg"].value, [0, -10, 10], atol=1e-12)
    paths = write_simulation(tmp_path, sim)
    assert [p.name for p in paths] == ["log.csv", "scene.toml", "truth.csv", "truth_parameters.json"]
    again = load_dataset(tmp_path)
    np.testing.assert_allclose(again.log.range_m, log.range_m, atol=1e-9)


def test_seeds_are_reproducible_and_differ():
    a, b, c = (simulate("multibeam", seed=s, points_per_plane=5) for s in (1, 1, 2))
    np.testing.assert_array_equal(a.log.range_m, b.log.range_m)
    assert not np.allclose(a.log.range_m, c.log.range_m)


def test_twotrackers_second_tracker_sees_the_path_with_its_pose_and_latency():
    from lt_graph.models.readings import TrackerPose, world_points
    from lt_graph.sim import twotrackers

    sim = simulate("twotrackers", seed=3, duration_scale=0.3)
    log, truth = sim.log, sim.truth
    assert log.tracker_ids == ("T1", "T2") and np.all(np.diff(log.time_s) >= 0)
    t1, t2 = log.of_tracker("T1"), log.of_tracker("T2")
    assert np.median(np.diff(log.time_s[t2])) == pytest.approx(1 / twotrackers.T2_RATE_HZ)
    assert not np.intersect1d(log.time_s[t1], log.time_s[t2]).size  # asynchronous
    pose = TrackerPose(rotation_from_rpy(*to_rad(twotrackers.T2_RPY_DEG)), twotrackers.T2_POSITION_M)
    latency = sim.truth_parameters["T2.latency_s"].value
    assert 30e-6 < latency < 170e-6
    points = world_points(log.range_m[t2], log.azimuth_rad[t2], log.zenith_rad[t2], pose)
    error = points - truth.position_at(log.time_s[t2] - latency)
    # 10 um range, 5 urad at ~3.4 m: the per-axis scatter stays below 25 um (1 sigma), mean ~ 0
    assert np.sqrt(np.mean(error**2, axis=0)).max() < 25e-6
    np.testing.assert_allclose(error.mean(axis=0), 0.0, atol=3e-6)
    # ignoring the latency leaves a bias of -v L along the motion (0.5 m/s x ~100 us = ~50 um when cruising)
    velocity = truth.velocity_at(log.time_s[t2])
    speed = np.linalg.norm(velocity, axis=1)
    cruising = speed > 0.45
    stale = points - truth.position_at(log.time_s[t2])
    along = np.einsum("ni,ni->n", stale[cruising], velocity[cruising] / speed[cruising, None])
    assert along.mean() == pytest.approx(-np.mean(speed[cruising]) * latency, abs=2e-6)
    guess = sim.scene.tracker("T2")
    assert guess.position_sigma_m == twotrackers.PRIOR_POSITION_M and guess.latency_sigma_s == twotrackers.T2_LATENCY_PRIOR_S


def test_rate_scale_thins_the_readings_over_the_whole_path():
    full = simulate("cube", seed=2, duration_scale=0.1)
    thin = simulate("cube", seed=2, duration_scale=1.0, rate_scale=0.1)
    np.testing.assert_allclose(np.diff(thin.log.time_s), 0.01, atol=1e-12)  # 100 Hz
    assert thin.log.time_s[-1] == pytest.approx(cube.cube_trajectory().duration, abs=0.01)
    assert abs(len(thin.log) - len(full.log)) <= 2  # a tenth of the path at 1 kHz: as many readings
    two = simulate("twotrackers", seed=2, duration_scale=1.0, rate_scale=0.1)
    for index, rate in ((0, 100.0), (1, 80.0)):
        np.testing.assert_allclose(np.diff(two.log.time_s[two.log.tracker == index]), 1.0 / rate, atol=1e-12)
    np.testing.assert_allclose(np.diff(two.truth.time_s), 1e-3, atol=1e-12)  # the truth stays on the 1 kHz grid
    with pytest.raises(ValueError, match="rate_scale"):
        simulate("cube", seed=2, rate_scale=0.0)
