"""Held-out validation (lt_graph.graph.validation): the folds, the NIS against a hand computation, its
chi-square calibration on simulated data, validation.json."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

import lt_graph as lt
from lt_graph.graph.smoother import SmootherOptions
from lt_graph.graph.validation import (FORMAT, chi2_equivalent, fold_split, held_out_check, nis_statistics,
                                       tolerances, validate, verdict_of)
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.types import Log, Scene, TrackerSpec

DATASETS = Path(__file__).resolve().parents[2] / "datasets"


@pytest.fixture(scope="module")
def cube_slice():
    """Two seconds of datasets/cube's stand-still and three of its first edge (6,000 readings at 1 kHz)."""
    log, scene = lt.read(DATASETS / "cube" / "log.csv", DATASETS / "cube" / "scene.toml")
    return log.select(log.time_s < 6.0), scene


def test_kinematic_split_holds_every_reading_out_once_and_interleaves():
    log, _ = lt.read(DATASETS / "twotrackers" / "log.csv", DATASETS / "twotrackers" / "scene.toml")
    log = log.select(log.time_s < 0.5)  # two trackers on their own clocks
    split = fold_split(log, 5)
    assert split.min() == 0 and split.max() == 4  # every row in exactly one fold (none left at -1)
    _, epoch = np.unique(log.time_s, return_inverse=True)
    np.testing.assert_array_equal(split, epoch.ravel() % 5)
    for f in range(5):  # each fold's epochs have training neighbours: no two consecutive epochs held out
        held = np.unique(epoch.ravel()[split == f])
        assert np.all(np.diff(held) == 5)


def _determined(log, split, folds):
    components = np.isfinite(log.readings()).sum(axis=1)
    for j in np.unique(log.point[log.point >= 0]):
        rows = log.point == j
        for f in range(folds):
            kept = rows & (split != f)
            if kept.sum() < 1 or components[kept].sum() < 3:
                return False
    return True


def test_static_split_keeps_every_point_determined():
    log, _ = lt.read(DATASETS / "multibeam" / "log.csv", DATASETS / "multibeam" / "scene.toml")
    for folds in (2, 3, 5):
        split = fold_split(log, folds)
        assert _determined(log, split, folds)
        assert (split >= 0).sum() == len(log)  # three full readings per point: every one can be held out
    # range-only readings from three trackers: none can go (two ranges leave a circle); a point read once: kept
    n = 4
    ranges = Log(np.zeros(3 * n + 1), np.r_[np.tile([0, 1, 2], n), 0], ("A", "B", "C"),
                 range_m=np.full(3 * n + 1, 2.0), azimuth_rad=np.full(3 * n + 1, np.nan),
                 zenith_rad=np.full(3 * n + 1, np.nan), point=np.r_[np.repeat(np.arange(n), 3), n],
                 point_ids=tuple(f"P{j}" for j in range(n + 1)))
    split = fold_split(ranges, 3)
    assert np.all(split == -1)


def _cartesian(tracker_id, position, rpy, sigmas, reference=False):
    return TrackerSpec(id=tracker_id, model="cartesian", range_kind="absolute", reference=reference,
                       position_m=position, rotation_rpy_rad=rpy, sigma_range_m=None, sigma_azimuth_rad=None,
                       sigma_zenith_rad=None, sigma_x_m=sigmas[0], sigma_y_m=sigmas[1], sigma_z_m=sigmas[2])


@pytest.mark.parametrize("engine", ["batched", "gtsam"])
def test_nis_of_a_point_read_by_two_trackers_is_the_hand_computation(engine):
    """Each point read once by T1 and once by T2 (fixed poses, Cartesian: linear).  With two folds the fold
    holding out T1's reading estimates the point from T2's alone: p = R2 z2 + t2, P = R2 C2 R2^T, and the
    held-out reading's innovation e = R1^T (p - t1) - z1 has S = C1 + R1^T P R1."""
    rng = np.random.default_rng(4)
    n = 12
    t1, rpy1, s1 = np.zeros(3), (0.0, 0.0, 0.0), (2e-5, 1e-5, 3e-5)
    t2, rpy2, s2 = np.array([2.0, -1.0, 0.5]), (0.2, -0.1, 1.3), (1e-5, 4e-5, 2e-5)
    r1, r2 = rotation_from_rpy(*rpy1), rotation_from_rpy(*rpy2)
    truth = rng.uniform(-1, 1, (n, 3)) + np.array([3.0, 1.0, 0.0])
    z1 = (truth - t1) @ r1 + rng.normal(size=(n, 3)) * s1
    z2 = (truth - t2) @ r2 + rng.normal(size=(n, 3)) * s2
    z = np.empty((2 * n, 3))
    z[0::2], z[1::2] = z1, z2
    log = Log(np.zeros(2 * n), np.tile([0, 1], n), ("T1", "T2"), x_m=z[:, 0], y_m=z[:, 1], z_m=z[:, 2],
              point=np.repeat(np.arange(n), 2), point_ids=tuple(f"P{j}" for j in range(n)))
    scene = Scene((_cartesian("T1", tuple(t1), rpy1, s1, reference=True), _cartesian("T2", tuple(t2), rpy2, s2)))
    result = validate(log, scene, folds=2, options=SmootherOptions(engine=engine))
    assert len(result.row) == 2 * n and np.all(result.dof == 3)
    c1, c2 = np.diag(np.square(s1)), np.diag(np.square(s2))
    expected = np.empty(2 * n)
    for j in range(n):
        for held, (z_h, r_h, t_h, c_h), (z_o, r_o, t_o, c_o) in (
                (2 * j, (z1[j], r1, t1, c1), (z2[j], r2, t2, c2)),
                (2 * j + 1, (z2[j], r2, t2, c2), (z1[j], r1, t1, c1))):
            p = r_o @ z_o + t_o
            covariance = r_o @ c_o @ r_o.T
            e = r_h.T @ (p - t_h) - z_h
            s = c_h + r_h.T @ covariance @ r_h
            expected[held] = e @ np.linalg.solve(s, e)
    np.testing.assert_allclose(result.d2, expected[result.row], rtol=1e-5)
    np.testing.assert_array_equal(result.nis, result.d2)  # Gaussian readings


def test_student_t_nis_is_the_chi_square_equivalent():
    d2 = np.array([0.5, 3.0, 12.0, 60.0])
    p = np.full(4, 3)
    nis = chi2_equivalent(d2, p, 4.0)
    # the same tail probability under chi-square(p) as d2 / p under F(p, nu)
    np.testing.assert_allclose(stats.chi2.sf(nis, 3), stats.f.sf(d2 / 3, 3, 4.0), rtol=1e-8)
    assert np.all(nis[1:] < d2[1:])  # heavy tails: a large d2 is less surprising under the t
    np.testing.assert_array_equal(chi2_equivalent(d2, p, None), d2)


def test_verdict_names_the_misfit():
    rng = np.random.default_rng(0)
    n = 20000

    def verdict(nis):
        return verdict_of(nis_statistics(nis, nis, np.full(n, 3), np.full(n, 0.1)))[0]

    chi2 = rng.chisquare(3, n)
    assert verdict(chi2) == "consistent"
    assert verdict(0.5 * chi2) == "sigmas too large"
    assert verdict(1.5 * chi2) == "sigmas too small"
    t = stats.f.rvs(3, 3, size=n, random_state=1) * 3  # d2 of Student-t readings with 3 dof, taken as Gaussian
    assert verdict(t) == "tails heavier than the model"
    # a small band is held to its sampling band, not to 10 %: 30 readings have a mean sigma of 15 % of dof
    assert tolerances(30, 3)[0] > 0.25 and tolerances(100000, 3) == (0.10, 0.25)


def test_nis_is_chi_square_on_the_cube_with_the_noise_the_scene_states(cube_slice, tmp_path):
    """The cube is simulated with the noise its scene states: the held-out NIS is chi-square(3).  The mean of n
    independent chi-square(3) values has sigma sqrt(6 / n); the bound is 3.5 of them above 3 and, below, the
    same plus the shortfall that the smoother's path sigmas (8-10 % large in the Monte Carlo campaigns, issue
    17) can cause: the path's share of S is a small part of it at 1 kHz, so at most 5 % of 3."""
    log, scene = cube_slice
    result = validate(log, scene, folds=5)
    s = result.statistics
    assert s["n"] == len(log) and s["dof"] == 3 and result.not_held_out == 0
    sigma = np.sqrt(6.0 / s["n"])
    assert 3.0 - 3.5 * sigma - 0.05 * 3.0 < s["nis_mean"] < 3.0 + 3.5 * sigma, s["nis_mean"]
    # the 95th percentile: its sampling sigma sqrt(0.05 0.95 / n) / f(q95)
    q95 = stats.chi2.ppf(0.95, 3)
    p95_sigma = np.sqrt(0.05 * 0.95 / s["n"]) / stats.chi2.pdf(q95, 3)
    assert q95 * 0.95 - 3.5 * p95_sigma < s["nis_p95"] < q95 + 3.5 * p95_sigma, s["nis_p95"]
    assert s["bands"]["rest"]["n"] > 1000 and s["bands"]["fast"]["n"] > 1000
    assert result.verdict == "consistent", result.reason

    # validation.json and report.html, written whole
    written = result.write(tmp_path / "out")
    assert [p.name for p in written] == ["validation.json", "report.html"]
    data = json.loads((tmp_path / "out" / "validation.json").read_text())
    for key in ("format", "nis_mean", "nis_median", "nis_p95", "dof", "n", "verdict", "chi2_mean", "chi2_p95",
                "folds", "bands", "noise", "seconds"):
        assert key in data, key
    assert data["format"] == FORMAT and data["noise"] == "scene" and data["folds"] == 5
    assert set(data["bands"]) == {"rest", "slow", "fast"}
    assert data["bands"]["fast"]["n"] == s["bands"]["fast"]["n"]
    page = (tmp_path / "out" / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 2 and "Verdict: consistent" in page
    assert not [p for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]  # no temporary left


def test_held_out_check_holds_out_every_tenth_epoch_and_reports(cube_slice):
    from lt_graph.report.html import Report
    from lt_graph.report.validation import held_out_section

    log, scene = cube_slice
    log = log.select(log.time_s < 2.0)
    result = held_out_check(log, scene, SmootherOptions(progress=False), every=10)
    assert len(result.row) == len(log) // 10 and np.all(result.row % 10 == 5)  # one reading per epoch at 1 kHz
    assert result.folds == 1 and result.to_json()["held_out_every"] == 10
    report = Report("t")
    numbers = held_out_section(report, result)
    assert numbers["n"] == len(result.row) and "Held-out check" in report.render()


def test_a_given_noise_model_is_the_one_predicted_with(cube_slice):
    """The scene's own sigmas as a NoiseModel give the scene's d2; a Student-t one keeps d2's definition and maps
    it to the chi-square equivalent (smaller, for the t's heavier tails)."""
    from lt_graph.models.noise import NoiseModel, TrackerNoise

    log, scene = cube_slice
    log = log.select(log.time_s < 1.5)
    t1 = scene.tracker("T1")
    gaussian = NoiseModel({"T1": TrackerNoise(tuple(t1.measurement_sigmas))})
    by_scene = validate(log, scene, folds=2)
    given = validate(log, scene, folds=2, noise=gaussian)
    assert given.noise == "given" and given.noise_dof is None
    np.testing.assert_allclose(given.d2, by_scene.d2, rtol=1e-6)
    heavy = validate(log, scene, folds=2, noise=NoiseModel(gaussian.trackers, dof=5.0))
    assert heavy.noise_dof == 5.0 and np.all(heavy.nis[heavy.d2 > 8] < heavy.d2[heavy.d2 > 8])


def test_the_batched_prediction_takes_the_latencys_cross_covariance_with_the_path(cube_slice):
    """On the move a latency shifts the readings along the path and is anti-correlated with it: the batched
    engine's held-out S (the arrowhead marginals and their border cross-covariance) is the GTSAM route's
    joint marginal of the factor's keys.  Without the cross term the d2 of this slice differ by up to 10 %."""
    log, scene = cube_slice
    assert scene.tracker("T1").latency_sigma_s is not None  # the latency is an unknown of every fold
    log = log.select((log.time_s > 3.2) & (log.time_s < 3.8))
    batched = validate(log, scene, folds=2, options=SmootherOptions(progress=False))
    exact = validate(log, scene, folds=2, options=SmootherOptions(progress=False, engine="gtsam"))
    np.testing.assert_array_equal(batched.row, exact.row)
    np.testing.assert_allclose(batched.d2, exact.d2, rtol=1e-6)
