"""Zhuang fig. 7 as the paper defines it: the ideal distance-only model (fixed sphere centres, distances only)
against the angle-and-distance calibrations (lt_graph.report.zhuang, ``ideal/distance``); ``summary.json``.

One seed (0, verification seed 1000, 10 points per plane), 6 and 12 points per plane, planes known.
docs/zhuang.md has the measurements of the three-seed study.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from lt_graph.graph.calibration import CalibrationOptions, calibrated_scene
from lt_graph.report.html import Report, plt
from lt_graph.report.zhuang import (METHODS, StudyConfig, angle_targets, comparison, floor_rows, ideal_calibrate,
                                    ideal_figure, ideal_log, ideal_scene, ideal_targets, known_planes, run_study,
                                    summary_json, summary_rows, zhuang_section)
from lt_graph.sim.multibeam import simulate

CONFIG = StudyConfig(points_per_plane=(6, 12), seeds=(0,),
                     methods=("ideal/distance", "one-shot/angles-and-distance", "two-stage/angles-and-distance"))


@pytest.fixture(scope="module")
def study():
    return run_study(CONFIG)


def _rows(study, method):
    return [r for r in summary_rows(study) if r["method"] == method]


def test_the_ideal_scene_is_range_only_with_the_papers_unknowns():
    sim = simulate(seed=0, points_per_plane=4)
    scene = ideal_scene(known_planes(sim.scene, sim.truth_parameters))
    for tracker, original in zip(scene.trackers, sim.scene.trackers):
        assert tracker.model == "spherical" and tracker.range_kind == "relative"
        assert tracker.alignment == {} and tracker.rotation_sigma_rad is None and tracker.sigma_azimuth_rad is None
        assert tracker.position_m == original.position_m and tracker.range_offset_m == original.range_offset_m
    log = ideal_log(sim.log)
    assert np.isnan(log.azimuth_rad).all() and np.isnan(log.zenith_rad).all()
    assert np.array_equal(log.range_m, sim.log.range_m)
    result = ideal_calibrate(sim.log, known_planes(sim.scene, sim.truth_parameters), CalibrationOptions(progress=False))
    # eq. (31)-(38): 1t_2, 1t_3 and the three beam-length offsets, nothing else
    assert result.observability.rank == result.observability.n_parameters == 9
    held = 1e-7  # the graph holds a fixed component by a 1e-9 prior: its sigma is below this (m or deg)
    assert sorted(p.name for p in result.parameters.parameters if p.sigma is not None and np.all(
        np.asarray(p.sigma) > held)) == ["T1.range_offset_m", "T2.position_m", "T2.range_offset_m", "T3.position_m",
                                         "T3.range_offset_m"]


def test_ideal_trilateration_is_exact_for_an_ideal_system():
    """Ranges from fixed centres (no mirror): eq. (2)-(5) gives the targets back; the hint picks the right root."""
    sim = simulate(seed=3, points_per_plane=5)
    scene = calibrated_scene(sim.scene, sim.truth_parameters)
    centres = np.array([t.position_m for t in scene.trackers])
    exact = np.linalg.norm(sim.truth.position_m[sim.log.point] - centres[sim.log.tracker], axis=1) \
        - np.array([t.range_offset_m for t in scene.trackers])[sim.log.tracker]
    log = replace(sim.log, range_m=exact)
    found = ideal_targets(log, scene, angle_targets(sim.log, sim.scene))
    assert np.abs(found - sim.truth.position_m).max() < 1e-9


def test_ignoring_the_mirror_offsets_costs_far_more_than_the_noise(study):
    floors = {f["verification"]: f for f in floor_rows(study)}
    ideal, exact = floors["ideal-trilateration"], floors["least-squares"]
    assert 50e-6 < ideal["mean_m"] < 500e-6  # measured 177 um
    assert ideal["mean_m"] > 10 * exact["mean_m"]  # 7.1 um


def test_the_ideal_calibration_absorbs_part_of_the_mirror_terms(study):
    floors = {f["verification"]: f for f in floor_rows(study)}
    rows = _rows(study, "ideal/distance")
    assert [r["points_per_plane"] for r in rows] == [6, 12]
    for r in rows:
        assert r["rank_min"] == r["n_parameters"] == 9
        assert 1e3 <= r["condition_number"] <= 1e4  # the paper's band; measured 4.5e3, 3.1e3
        assert floors["least-squares"]["mean_m"] < r["mean_m"] < 0.5e-3
    assert rows[-1]["mean_m"] < 0.5 * floors["ideal-trilateration"]["mean_m"]  # measured 34 against 177 um


def test_angles_and_distance_are_not_an_order_of_magnitude_better_here(study):
    numbers = comparison(study)
    ratio = numbers["ideal_mean_ratio"]
    assert numbers["ideal_points_per_plane"] == [6, 12] and len(ratio) == 2
    assert ratio[0] > 2  # measured 7.4 at 6 points per plane
    assert 0.5 < ratio[1] < 2  # measured 0.93 at 12: the paper's order of magnitude does not hold
    assert max(numbers["ideal_two_stage_mean_ratio"]) < 1  # the two-stage angle-and-distance one is worse: 0.51, 0.34


def test_summary_json_is_aligned_with_the_sizes(study):
    document = json.loads(json.dumps(summary_json(study)))
    assert set(document) == {"points_per_plane", "ideal_distance_only_mean_um", "angles_and_distance_mean_um",
                             "two_stage_angles_and_distance_mean_um", "condition_numbers"}
    assert document["points_per_plane"] == [6, 12]
    for key in ("ideal_distance_only_mean_um", "angles_and_distance_mean_um", "two_stage_angles_and_distance_mean_um"):
        assert len(document[key]) == 2 and all(math.isfinite(x) and x > 0 for x in document[key])
    ideal = _rows(study, "ideal/distance")
    assert document["ideal_distance_only_mean_um"] == pytest.approx([r["mean_m"] * 1e6 for r in ideal])
    assert set(document["condition_numbers"]) == set(CONFIG.methods)
    assert all(len(v) == 2 for v in document["condition_numbers"].values())


def test_section_shows_the_comparison_and_the_verdict(study):
    fig = ideal_figure(study)
    assert len(fig.axes) == 3 and all(ax.get_yscale() == "log" for ax in fig.axes)
    plt.close(fig)
    report = Report("test")
    numbers = zhuang_section(report, study)
    page = report.render()
    assert "ideal" in page and "order of magnitude does not hold" in page
    assert f"{numbers['ideal_mean_ratio_geomean']:.2g}" in page
    assert page.count("<img") == 3


def test_the_script_writes_summary_json(tmp_path):
    import runpy
    from pathlib import Path

    main = runpy.run_path(str(Path(__file__).parents[2] / "scripts" / "zhuang_simulation.py"))["main"]
    assert main(["--seeds", "0", "--points", "4", "--verification-points", "3", "--methods", "ideal/distance",
                 "one-shot/angles-and-distance", "--out", str(tmp_path)]) == 0
    document = json.loads((tmp_path / "summary.json").read_text())
    assert document["points_per_plane"] == [4]
    assert math.isnan(document["two_stage_angles_and_distance_mean_um"][0])  # not run
    assert document["ideal_distance_only_mean_um"][0] > 0 and set(document["condition_numbers"]) == {
        "ideal/distance", "one-shot/angles-and-distance"}
    assert (tmp_path / "report.html").is_file() and (tmp_path / "zhuang.json").is_file()


def test_the_ideal_method_is_listed():
    assert METHODS["ideal/distance"].model == "ideal" and METHODS["ideal/distance"].verification == \
        "ideal-trilateration"
