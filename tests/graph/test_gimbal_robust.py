"""Issue [8/8], outliers: gimbal-mirror readings with angles take the robust loss too.

The multibeam simulation (Zhuang's set-up, 6 points per plane) built with ``robust="huber"``:
every gimbal-mirror reading factor's noise model is a ``Robust`` around the 3-D Gaussian
``J diag(s^2) J^T`` of :func:`factors.distance_sphere.gimbal_reading_noise`, and a reading moved
by 2 mrad in theta1 (about 115 sigma) costs Huber's linear tail, not the quadratic.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from factors.distance_sphere import gimbal_reading_noise
from lt_graph.graph.build import build
from lt_graph.io.log import Log
from lt_graph.sim import simulate

HUBER_K = 1.345


@pytest.fixture(scope="module")
def sim():
    return simulate("multibeam", seed=3, points_per_plane=6)


def _with_outlier(log: Log, row: int, dtheta: float) -> Log:
    azimuth = log.azimuth_rad.copy()
    azimuth[row] += dtheta
    return Log(log.time_s, log.tracker, log.tracker_ids, range_m=log.range_m, azimuth_rad=azimuth,
               zenith_rad=log.zenith_rad, point=log.point, point_ids=log.point_ids, plane=log.plane,
               plane_ids=log.plane_ids)


def _reading_error(model, row: int, values: gtsam.Values) -> float:
    index = int(model.reading_factors[list(model.reading_rows).index(row)])
    return float(model.graph.at(index).error(values))


def test_every_gimbal_reading_factor_is_robust(sim):
    model = build(sim.log, sim.scene, robust="huber")
    assert len(model.reading_factors) == len(sim.log)
    for index in model.reading_factors:
        noise = model.graph.at(int(index)).noiseModel()
        assert isinstance(noise, gtsam.noiseModel.Robust)


def test_an_outlier_costs_the_linear_tail(sim):
    row = 7
    log = _with_outlier(sim.log, row, 2e-3)
    plain = build(log, sim.scene)
    robust = build(log, sim.scene, robust="huber")
    values = plain.initial
    gaussian = _reading_error(plain, row, values)  # 0.5 r^2
    r = np.sqrt(2.0 * gaussian)
    assert r > 50.0
    # Huber: rho(r) = k r - k^2 / 2 for r > k
    assert _reading_error(robust, row, values) == pytest.approx(HUBER_K * r - HUBER_K**2 / 2, rel=1e-9)


def test_the_robust_noise_is_the_gaussian_of_the_reading(sim):
    assert sim.log.tracker[1] == 1
    tracker = sim.scene.trackers[1]
    from lt_graph.models import gimbal_mirror

    rho = gimbal_mirror.params_from_dict(tracker.alignment)
    r, h, v = sim.log.range_m[1], sim.log.azimuth_rad[1], sim.log.zenith_rad[1]
    noise = gimbal_reading_noise(r, h, v, tracker.measurement_sigmas, rho, tracker.range_offset_m)
    j_read, _ = gimbal_mirror.target_jacobians(r, h, v, rho, tracker.range_offset_m)
    covariance = j_read @ np.diag(tracker.measurement_sigmas ** 2) @ j_read.T
    r_info = noise.R()
    np.testing.assert_allclose(np.linalg.inv(r_info.T @ r_info), covariance, rtol=1e-9, atol=1e-24)
