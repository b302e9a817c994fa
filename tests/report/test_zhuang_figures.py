"""Zhuang fig. 7 / fig. 8 study (lt_graph.report.zhuang) on a tiny configuration: 6 and 12 points per plane, one seed.

About 6 s.  The numbers the bounds are set against (seed 0, verification seed 1000, 10 points
per plane, planes known), measured when this test was written:

* with the true parameters the trilateration of eq. (2)-(5) leaves a mean error of 16.7 um (max
  79 um), the per-point least squares of all readings 7.1 um (max 20 um);
* the scene's initial guesses (positions 5 mm, rotations 0.5 deg, offsets 1 mm off) leave mm-level
  errors, several mm;
* mean verification error after calibration: two-stage distance 194 / 74 um, two-stage angles and
  distance 284 / 99 um, one-shot angles and distance 19.5 / 35 um (6 / 12 points per plane); max
  2.5 mm (two-stage distance, 6 points per plane: a target near the trackers' plane y = 0);
* condition numbers 290 (two-stage, angles and distance) to 3.2e4 (one-shot, 42 parameters);
* the ideal distance-only model (fixed centres, tests/report/test_zhuang_ideal.py): 145 / 34 um, its
  trilateration with the true positions and offsets 177 um (the mirror terms dropped).

The paper's claim that the angle-and-distance calibration is an order of magnitude better is not
asserted: with the two-stage procedure it does not hold here (the study reports that); what is
asserted is what holds with a margin of at least 2.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from lt_graph.report.html import Report, plt
from lt_graph.report.zhuang import (StudyConfig, condition_figure, error_figure, floor_rows, parameter_errors,
                                    run_study, summary_rows, trilaterated_targets, zhuang_section)
from lt_graph.sim.multibeam import simulate

CONFIG = StudyConfig(points_per_plane=(6, 12), seeds=(0,))


@pytest.fixture(scope="module")
def study():
    return run_study(CONFIG)


def _rows(study, method):
    return [r for r in summary_rows(study) if r["method"] == method]


def test_every_calibration_identifies_all_its_parameters_with_a_moderate_condition_number(study):
    assert len(study.records) == 2 * 4
    for r in study.records:
        assert r["rank"] == r["n_parameters"] == (42 if r["method"].startswith("one-shot") else 9)
        # measured 290 to 3.2e4; the paper's 1e3-1e4 lies inside this band
        assert 1e2 <= r["condition_number"] <= 1e6, r["method"]


def test_errors_are_finite_and_far_below_the_uncalibrated_scene(study):
    verification = simulate(seed=CONFIG.verification_seed_offset, points_per_plane=CONFIG.verification_points_per_plane)
    guessed = np.linalg.norm(trilaterated_targets(verification.log, verification.scene) - verification.truth.position_m,
                             axis=1).mean()
    assert guessed > 1e-3  # the scene's initial guesses: mm-level
    for r in study.records:
        errors = np.asarray(r["errors_m"])
        assert np.all(np.isfinite(errors))
        assert r["error_min_m"] <= r["error_mean_m"] <= r["error_max_m"] < 5e-3  # max measured 2.5 mm
        assert r["error_mean_m"] < 0.5e-3 < guessed  # means measured 20-290 um
        assert r["error_mean_m"] < guessed / 5


def test_least_squares_beats_trilateration_with_the_true_parameters(study):
    floors = {f["verification"]: f for f in floor_rows(study)}
    assert floors["least-squares"]["mean_m"] < 0.7 * floors["trilateration"]["mean_m"]  # 7.1 against 16.7 um
    assert floors["least-squares"]["max_m"] < 50e-6 and floors["trilateration"]["max_m"] < 200e-6
    # the trilateration errs most near the plane of the three trackers (y = 0), where eq. (4) degenerates
    assert floors["trilateration"]["mean_near_plane_m"] > 2 * floors["trilateration"]["mean_elsewhere_m"]


def test_angle_and_distance_one_shot_beats_distance_only(study):
    distance = _rows(study, "two-stage/distance")
    one_shot = _rows(study, "one-shot/angles-and-distance")
    for d, a in zip(distance, one_shot):
        assert d["points_per_plane"] == a["points_per_plane"]
        assert a["mean_m"] < 0.5 * d["mean_m"]  # measured factors 9.9 and 2.1
        assert a["max_m"] < d["max_m"]


def test_calibration_leaves_errors_above_the_noise_floor(study):
    floors = {f["verification"]: f for f in floor_rows(study)}
    for r in summary_rows(study):
        # the ideal model's 'floor' (true values, mirror terms dropped) is no floor: calibration absorbs part of it
        floor = floors["least-squares" if r["verification"] == "ideal-trilateration" else r["verification"]]
        assert r["mean_m"] > 0.8 * floor["mean_m"]


def test_parameter_errors_of_the_truth_are_zero():
    sim = simulate(seed=0, points_per_plane=3)
    errors = parameter_errors(sim.truth_parameters, sim.truth_parameters)
    assert all(v == pytest.approx(0.0, abs=1e-7) for v in errors["each"].values())
    assert errors["position_um"] == pytest.approx(0.0, abs=1e-6)


def test_figures_section_and_json(study):
    for fig in (error_figure(study), condition_figure(study)):
        assert all(ax.get_yscale() == "log" for ax in fig.axes)
        plt.close(fig)
    report = Report("test")
    numbers = zhuang_section(report, study)
    page = report.render()
    assert page.count("<img") == 3 and page.count("<table>") == 2
    assert "10^3" in page and "order of magnitude" in page
    assert len(numbers["mean_ratio"]) == 2 and all(math.isfinite(x) and x > 0 for x in numbers["mean_ratio"])
    document = json.loads(json.dumps(study.to_json()))
    assert len(document["summary"]) == 8 and len(document["floor_summary"]) == 3
