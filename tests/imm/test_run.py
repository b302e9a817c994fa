"""run_filter: several asynchronous trackers, range-only rows, latency; the path it returns."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.imm import FilterOptions, TrackerReading, run_filter
from lt_graph.io.log import Log
from lt_graph.io.scene import MotionSpec, Scene, TrackerSpec
from lt_graph.models.readings import TrackerPose
from lt_graph.models.spherical import reading_from_point


def tracker(id_, position, rpy, reference=False, latency=0.0, latency_sigma=None):
    return TrackerSpec(id=id_, model="spherical", range_kind="absolute", reference=reference, position_m=position,
                       rotation_rpy_rad=rpy, sigma_range_m=1e-5, sigma_azimuth_rad=5e-6, sigma_zenith_rad=5e-6,
                       latency_s=latency, latency_sigma_s=latency_sigma)


def path(t):
    """A straight line at 0.3 m/s, then a stop: p(t), v(t)."""
    v = np.where(t[:, None] < 1.5, np.array([0.3, 0.1, 0.0]), 0.0)
    p = np.array([3.0, 1.0, 0.5]) + np.where(t[:, None] < 1.5, t[:, None], 1.5) * np.array([0.3, 0.1, 0.0])
    return p, v


def two_tracker_log(seed=0, latency=0.0):
    rng = np.random.default_rng(seed)
    trackers = (tracker("T1", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), True),
                tracker("T2", (6.0, 2.0, 0.3), (0.0, 0.02, 2.8), latency=latency, latency_sigma=2e-6))
    poses = [TrackerPose.of(t) for t in trackers]
    t1 = np.arange(0, 2.0, 1e-3)
    t2 = np.arange(0.0004, 2.0, 1.3e-3)  # asynchronous, another rate
    times = np.concatenate([t1, t2])
    which = np.concatenate([np.zeros(len(t1), np.int32), np.ones(len(t2), np.int32)])
    z = np.empty((len(times), 3))
    for k, pose in enumerate(poses):
        rows = which == k
        seen = times[rows] - (latency if k == 1 else 0.0)
        p, _ = path(seen)
        local = (p - pose.position) @ pose.rotation
        z[rows] = np.column_stack(reading_from_point(local))
    z += rng.normal(0, 1, z.shape) * np.array([1e-5, 5e-6, 5e-6])
    z[(which == 1) & (np.arange(len(times)) % 3 == 0), 1:] = np.nan  # some T2 rows are range only
    order = np.argsort(times, kind="stable")[::-1]  # any row order: run_filter sorts by time
    log = Log(times[order], which[order], ("T1", "T2"), range_m=z[order, 0], azimuth_rad=z[order, 1],
              zenith_rad=z[order, 2])
    scene = Scene(trackers, (), MotionSpec(("cv", "ca", "ct"), {"cv": 1e-4, "ca": 10.0, "ct": 1e-2},
                                           ((0.98, 0.01, 0.01), (0.01, 0.98, 0.01), (0.01, 0.01, 0.98))))
    return log, scene


@pytest.mark.parametrize("method", ["imm", "rmimm"])
def test_two_asynchronous_trackers(method):
    log, scene = two_tracker_log()
    estimate = run_filter(log, scene, method, FilterOptions(progress=False))
    assert len(estimate) == len(log) and np.all(np.diff(estimate.time_s) >= 0)
    p, v = path(estimate.time_s)
    # away from the start and from the instantaneous stop at 1.5 s (an infinite deceleration)
    calm = ((estimate.time_s > 0.5) & (estimate.time_s < 1.5)) | (estimate.time_s > 1.8)
    error = np.linalg.norm(estimate.position_m - p, axis=1)[calm]
    single = np.sqrt(1e-10 + 2 * (5e-6 * 3.3) ** 2)  # one T1 reading's 3-D sigma, about 26 um
    assert np.sqrt(np.mean(error**2)) < 0.5 * single  # measured 8.5 um
    e = (estimate.position_m - p)[calm]
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(estimate.covariance_m2[calm], e[:, :, None])[:, :, 0])
    assert 1.0 < nees.mean() < 6.0  # roughly consistent (3 is ideal)
    total = sum(estimate.modes.values())
    np.testing.assert_allclose(total, 1.0, atol=1e-12)
    assert set(estimate.modes) == {"cv", "ca", "ct"}


def test_latency_is_modelled():
    """T2 reads 2 ms late: with the latency in the scene the path is right, without it biased by v L."""
    log, scene = two_tracker_log(latency=2e-3)
    with_latency = run_filter(log, scene, "imm", FilterOptions(progress=False))
    t2 = scene.trackers[1]
    blind = Scene((scene.trackers[0], TrackerSpec(**{**t2.__dict__, "latency_s": 0.0})), (), scene.motion)
    without = run_filter(log, blind, "imm", FilterOptions(progress=False))
    moving = (with_latency.time_s > 0.5) & (with_latency.time_s < 1.4)
    p, _ = path(with_latency.time_s)
    e_with = np.sqrt(np.mean(np.sum((with_latency.position_m - p)[moving] ** 2, 1)))
    e_without = np.sqrt(np.mean(np.sum((without.position_m - p)[moving] ** 2, 1)))
    assert e_with < 0.7 * e_without  # 0.32 m/s x 2 ms = 0.6 mm of disagreement between the trackers


def test_latency_sigma_inflates_the_reading_covariance_by_hand():
    L, sL = 1e-3, 5e-6
    reading = TrackerReading(np.eye(3), np.zeros(3), np.array([1e-5, 5e-6, 5e-6]), L, sL)
    from lt_graph.imm.mixing import CommonLayout
    from lt_graph.models.motion import MODELS
    from lt_graph.models.spherical import reading_jacobian
    layout = CommonLayout.of([MODELS["ca"]])
    X = np.array([[3.0, 0.5, 2.0, 1.0, -0.2, 0.0, 2.0, 0.1, -1.0]])
    P = np.eye(9)[None] * 1e-4
    slices = (layout.indices("p"), layout.indices("v"), layout.indices("a"))
    z_hat, H, R = reading.predict(X, P, layout, slices)
    p, v, a = X[0, [0, 3, 6]], X[0, [1, 4, 7]], X[0, [2, 5, 8]]
    q = p - L * v + 0.5 * L * L * a
    J = reading_jacobian(q)
    rate = v - L * a
    expected = np.diag([1e-10, 25e-12, 25e-12]) + sL**2 * J @ (np.outer(rate, rate) + 1e-4 * np.eye(3)) @ J.T
    np.testing.assert_allclose(R[0], expected, rtol=1e-12)
    np.testing.assert_allclose(H[0][:, [0, 3, 6]], J, rtol=1e-12)
    np.testing.assert_allclose(H[0][:, [1, 4, 7]], -L * J, rtol=1e-12)
    np.testing.assert_allclose(z_hat[0], reading_from_point(q), rtol=1e-14)


def test_baselines_shape():
    log, scene = two_tracker_log()
    approx = run_filter(log, scene, "approx")
    complete = np.isfinite(log.azimuth_rad)
    assert len(approx) == complete.sum() and np.isnan(approx.velocity_m_s).all() and not approx.modes
    np.testing.assert_allclose(approx.sigma_m, 20e-6 * np.sort(log.range_m[complete])[0] * 0
                               + 20e-6 * log.range_m[complete][np.argsort(log.time_s[complete], kind="stable")],
                               rtol=1e-12)
    kf = run_filter(log, scene, "kf", FilterOptions(progress=False))
    assert len(kf) == len(log) and not kf.modes and np.isfinite(kf.position_m).all()
    with pytest.raises(ValueError):
        run_filter(log, scene, "ukf")


def test_fused_reading_jacobian_matches_the_spherical_model():
    from lt_graph.models.spherical import reading_and_jacobian
    from lt_graph.models.spherical import reading_jacobian
    local = np.array([[4.6, -0.2, -0.45], [-3.0, 1.0, 2.0], [0.5, -4.0, 0.1]])
    z, J = reading_and_jacobian(local)
    np.testing.assert_allclose(z, np.column_stack(reading_from_point(local)), rtol=1e-15)
    np.testing.assert_allclose(J, reading_jacobian(local), rtol=1e-14)
