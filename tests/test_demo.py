"""The demo job on the shipped datasets: a self-contained report whose numbers hold."""

from __future__ import annotations

import re

import numpy as np
import pytest

from lt_graph.demo import DATASETS, cube_section, load_dataset, multibeam_section, run_demo
from lt_graph.report.html import Report


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    return run_demo(tmp_path_factory.mktemp("demo"), DATASETS)


def test_demo_writes_a_self_contained_report(demo):
    path, _ = demo
    text = path.read_text()
    assert text.startswith("<!DOCTYPE html>")
    images = re.findall(r'<img alt="[^"]*" src="data:image/png;base64,', text)
    assert len(images) >= 5
    assert "http://" not in text and "https://" not in text  # nothing to fetch


def test_cube_first_order_covariance_covers_the_truth():
    stats = cube_section(Report("t"), load_dataset(DATASETS / "cube"))
    # 34,790 readings: the binomial standard error of a 95 % coverage is 0.12 %
    assert stats["coverage"] == pytest.approx(0.95, abs=0.005)
    assert stats["eq19_gap"] < 1e-12
    assert 30e-6 < stats["mean_sigma_m"] < 40e-6  # 10 um range, 5 urad at ~4.8 m: sqrt(10^2 + 2 * 24^2) um


def test_multibeam_true_poses_reproduce_points_to_the_noise():
    stats = multibeam_section(Report("t"), load_dataset(DATASETS / "multibeam"))
    for tracker in ("T1", "T2", "T3"):
        assert stats[(tracker, "true pose, offset and alignment")] < 80e-6
        assert stats[(tracker, "scene's initial guess")] > 10 * stats[(tracker, "true pose, offset and alignment")]


def test_kinematic_virtual_tracker_section_on_a_subset():
    from lt_graph.demo import kinematic_uncertainty_section

    stats = kinematic_uncertainty_section(Report("t"), load_dataset(DATASETS / "cube"), points=400, samples=3000, jobs=1)
    # 1,200 tests per method of nearly normal draws: 95 % +- 0.6 % (binomial); allow 4 standard errors
    assert stats["ad_pass"] == pytest.approx(0.95, abs=0.025)
    assert stats["lf_pass"] == pytest.approx(0.95, abs=0.025)
    # Monte Carlo and first order agree to the sampling error of 3,000 draws (1.3 % on a sigma; the systematic
    # inputs are drawn once per chunk, so the readings' errors are correlated and the mean does not average down)
    assert abs(stats["ratio"].mean() - 1) < 0.015 and abs(stats["ratio"] - 1).max() < 0.06
    assert {"range_zero_offset_m", "horizontal_scale_cos2_rad", "horizontal_scale_sin2_rad"} <= set(stats["hidden"])


def test_demo_smoother_targets_on_the_shipped_runs(demo):
    _, numbers = demo
    cube = numbers["cube_smoother"]
    # issue [5/8]: mean sigma at most 0.7 x the IMM filter's, RMSE at most the IMM's (one run, seed 1)
    assert cube["mean_sigma_m"] <= 0.7 * cube["filter_mean_sigma_m"]
    result = cube["result"]
    filtered = result.filter_path
    data_truth = load_dataset(DATASETS / "cube").truth
    filter_error = filtered.position_m - data_truth.position_at(filtered.time_s)
    assert cube["rmse_m"] <= np.sqrt(np.mean(np.sum(filter_error[500:] ** 2, axis=1)))
    two = numbers["twotrackers_smoother"]["result"]
    truth = numbers["twotrackers"].truth_parameters
    for name in ("T2.position_m", "T2.rotation_rpy_deg", "T2.latency_s"):
        estimate = two.parameters[name]
        error = np.atleast_1d(np.asarray(estimate.value, float) - np.asarray(truth[name].value, float))
        if name.endswith("_deg"):
            error = (error + 180.0) % 360.0 - 180.0
        assert np.all(np.abs(error) <= 3 * np.atleast_1d(estimate.sigma)), (name, error, estimate.sigma)
    assert abs(two.parameters["T2.latency_s"].value - truth["T2.latency_s"].value) < 10e-6


def test_demo_corner_overshoot_against_the_imm(demo):
    """Issue [5/8]'s corner target: max |error| / sqrt(trace P) within 0.3 s of each of the 72 true model
    changes of datasets/cube is at most 3 (measured 2.44; the IMM filter 4.35, 12 changes above 3).

    Over 20 Monte Carlo seeds (scripts/smoother_montecarlo.py) 2 of 1,440 changes exceeded 3 (max 3.37, one run).
    """
    _, numbers = demo
    cube = numbers["cube_smoother"]
    assert cube["corner_max_sigmas"] <= 3.0
    assert cube["corners_above_3"] == 0
    assert cube["filter_corners_above_3"] > 0


def test_demo_calibration_one_shot_against_two_stage(demo):
    """Issue [6/8]: one-shot and two-stage calibration of the multibeam dataset, free and known planes."""
    _, numbers = demo
    runs = numbers["calibration"]["procedures"]
    for planes in ("free (the dataset's scene)", "known (Table 1)"):
        one = runs[(planes, "one-shot")]
        assert one["z_rms"] < 1.6 and one["z_max"] < 4.0  # errors consistent with the marginal sigmas
        assert 1e3 < one["condition_number"] < 1e5  # Zhuang sec. 4.1: 10^3-10^4
        assert 0.6 < one["rms_whitened"] < 1.0
        two = runs[(planes, "two-stage")]
        assert two["translation_error_max_m"] > one["translation_error_max_m"]  # measured: 3.9x / 3.3x worse
    assert runs[("known (Table 1)", "one-shot")]["point_error_mean_m"] < 40e-6
    curve = numbers["calibration"]["curve"]
    assert [c[0] for c in curve] == [24, 45, 66, 90]
    assert all(c[2] < 8e-6 for c in curve)  # mean |plane residual|: the roughness U(+-10 um)


def test_demo_zhuang_figures_7_and_8(demo):
    """Issues [6/8] and [5/5]: the reduced fig. 7/8 study in the demo (6, 12, 20 points per plane, seed 0), with
    the paper's ideal distance-only model (docs/zhuang.md has the 3-seed study and its ratios)."""
    _, numbers = demo
    zhuang = numbers["zhuang"]
    assert min(zhuang["one_shot_mean_ratio"]) > 1.5
    assert all(zhuang["two-stage/distance"]["in_paper_band"])
    path, _ = demo
    assert "ideal" in path.read_text() and "order of magnitude" in path.read_text()


def test_demo_range_only_section(demo):
    """Issue [5/5]: the range-only set-ups (3 and 4 trackers) calibrated in the demo, the points' sigmas shown."""
    path, numbers = demo
    assert "range-only uncertainty" in path.read_text()
    assert numbers["range_only"]


def test_demo_montecarlo_summary(demo):
    """Issue [8/8]: the kept 100-run campaigns (docs/montecarlo) in the demo report: the smoother consistent."""
    _, numbers = demo
    campaigns = numbers["montecarlo"]  # keyed by (campaign title, method, quantity)
    smoother = [(k, v) for k, v in campaigns.items() if k[1] == "smooth"]
    assert {v["scenario"] for _, v in smoother} == {"cube", "twotrackers"}
    for (title, _, quantity), block in smoother:
        assert block["verdict"] == "consistent", (title, quantity, block["text"])
        assert block["runs"] >= 100
    kf = [v for k, v in campaigns.items() if k[1] == "filter:kf" and v["scenario"] == "cube"]
    assert kf and all(v["verdict"] == "conservative" for v in kf)
    calibration = [v for k, v in campaigns.items() if k[1] == "calibrate:one-shot"]
    assert calibration and all(v["runs"] >= 100 and v["verdict"] == "consistent" for v in calibration)
    assert {v["scenario"] for v in calibration} == {"multibeam", "multilateration"}


def test_demo_imports_and_smooths_the_real_t_probe_stream(demo):
    path, numbers = demo
    real = numbers["real_stream"]
    # datasets/real/look-where-you-work/UDP_dyn1_trajectory.csv: 2,355 key/value rows, none a stale repeat
    assert real["format"] == "sa" and real["rows"] == 2355 and real["repeats_dropped"] == 0
    assert 1e-6 < real["median_sigma_m"] < 1e-3
    assert 0.3 < real["max_speed_m_s"] < 0.6  # a cart pushed through the lab, 0.42 m/s at its fastest
    assert all(0 < v < 10 for v in real["whitened_rms"].values())
    text = path.read_text()
    assert "Real data: a Leica T-Probe stream" in text and "does not fit" in text or "fits" in text
    assert (path.parent / "UDP_dyn1_trajectory.log.csv").is_file()
    # the stream replayed with the noise estimated from it: the smoother's sigmas per band (measured 1.000 at rest,
    # 1.009 slow, 1.004 fast; without the estimate's Student-t shapes and speed scales 1.30 at rest)
    assert "fixed-lag replay with the estimated noise" in text
    ratio = real["replay_sigma_ratio"]
    assert set(ratio) == {"rest", "slow", "fast"}
    assert all(0.95 < r < 1.1 for r in ratio.values()), ratio
