"""Range-only calibration report: the points' marginal covariances (one elimination, either engine), the
trackers' error ellipsoids, the section's figures and numbers, the demo section.

Set-up: :func:`lt_graph.sim.multilateration.simulate` seed 0 (three relative-range trackers, three known
planes, 26 points), and a small :mod:`lt_graph.sim.multibeam` calibration (gimbal-mirror trackers, where
``engine="auto"`` takes the batched engine).
"""

from __future__ import annotations

import math
import re

import gtsam
import numpy as np
import pytest

from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.graph.marginals import Marginals
from lt_graph.graph.point_covariances import point_covariances, point_covariances_of
from lt_graph.report.html import Report, plt
from lt_graph.report.range_only import (
    PROJECTIONS,
    _ellipse,
    _truth_of,
    ellipsoid_axes,
    magnification_for,
    range_only_demo_section,
    range_only_section,
    tracker_position_covariances,
)
from lt_graph.sim import multibeam, multilateration


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _worst(found: dict, expected: dict) -> float:
    assert sorted(found) == sorted(expected)
    return max(_relative(found[j], expected[j]) for j in expected)


def _dense(result) -> dict[int, np.ndarray]:
    """Independent: the whole whitened Jacobian J of the graph at the solution, (J^T J)^-1 = V S^-2 V^T by its
    SVD (no squaring of the condition number), the points' 3x3 blocks."""
    linear = result.model.graph.linearize(result.values)
    dims = {int(k): int(d) for k, d in result.values.dims().items()}
    keys = sorted(dims)
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    jacobian, _ = linear.jacobian(ordering)
    _, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    covariance = (vt.T / s ** 2) @ vt
    start = dict(zip(keys, np.concatenate([[0], np.cumsum([dims[k] for k in keys])])))
    return {j: covariance[start[k]:start[k] + 3, start[k]:start[k] + 3] for j, k in result.model.point_keys.items()}


@pytest.fixture(scope="module")
def range_only():
    sim = multilateration.simulate(seed=0, points_per_plane=8, trackers=3, ranges="relative", planes="known",
                                   free_points=2)
    results = {engine: calibrate(sim.log, sim.scene, CalibrationOptions(progress=False, engine=engine))
               for engine in ("gtsam", "batched")}
    return sim, results


@pytest.fixture(scope="module")
def gimbal():
    sim = multibeam.simulate(seed=0, points_per_plane=6)
    return sim, {engine: calibrate(sim.log, sim.scene, CalibrationOptions(progress=False, engine=engine))
                 for engine in ("auto", "gtsam")}


# --------------------------------------------------------------------------- point covariances


def test_range_only_point_covariances_equal_for_both_engines_and_the_dense_inverse(range_only):
    """Both engines' point covariances against each other, the SVD of the dense Jacobian and gtsam.Marginals."""
    _, results = range_only
    assert type(results["batched"].model).__name__ == "DeferredCalibrationGraph"
    found = {engine: point_covariances(r) for engine, r in results.items()}
    assert len(found["gtsam"]) == 26
    assert _worst(found["batched"], found["gtsam"]) < 1e-9
    for engine, result in results.items():
        assert _worst(found[engine], _dense(result)) < 1e-9, engine
        marginals = Marginals(result.model.graph, result.values)
        expected = {j: marginals.covariance(k) for j, k in result.model.point_keys.items()}
        assert _worst(found[engine], expected) < 1e-8, engine
        for covariance in found[engine].values():
            assert np.array_equal(covariance, covariance.T) and np.linalg.eigvalsh(covariance).min() > 0


def test_gimbal_mirror_point_covariances_on_the_batched_and_gtsam_engines(gimbal):
    """Where "auto" takes the batched engine: each engine's covariances equal its graph's dense inverse to
    1e-9; the two engines agree to 1e-7 (the noise pass evaluates the readings' noise at each engine's own
    solution, which differ by about 1e-6 sigma)."""
    _, results = gimbal
    assert type(results["auto"].model).__name__ == "DeferredCalibrationGraph"
    found = {engine: point_covariances(r) for engine, r in results.items()}
    for engine, result in results.items():
        assert _worst(found[engine], _dense(result)) < 1e-9, engine
    assert _worst(found["auto"], found["gtsam"]) < 1e-7


def test_a_factor_tying_two_points_is_refused():
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    noise = gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
    for key in (1, 2):
        values.insert(key, np.full(3, float(key)))
        graph.add(gtsam.PriorFactorPoint3(key, np.full(3, float(key)), noise))
    assert _relative(point_covariances_of(graph, values, {0: 1, 1: 2})[1], np.eye(3) * 1e-6) < 1e-12
    graph.add(gtsam.BetweenFactorPoint3(1, 2, np.ones(3), noise))
    with pytest.raises(ValueError, match="ties points"):
        point_covariances_of(graph, values, {0: 1, 1: 2})


# --------------------------------------------------------------------------- ellipsoids and the section


def test_ellipsoid_axes_and_projected_ellipses():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 3))
    covariance = a @ a.T * 1e-10
    semi, directions = ellipsoid_axes(covariance)
    np.testing.assert_allclose(semi, np.sqrt(np.sort(np.linalg.eigvalsh(covariance))[::-1]), rtol=1e-12)
    np.testing.assert_allclose(covariance @ directions, directions * semi ** 2, atol=1e-12 * semi[0] ** 2)
    assert np.all(directions[np.argmax(np.abs(directions), axis=0), range(3)] > 0)
    fig, ax = plt.subplots()
    for i, j in PROJECTIONS:  # the drawn ellipse is the 2x2 marginal block's, magnified
        _ellipse(ax, np.zeros(3), covariance, i, j, 1000.0)
        patch = ax.patches[-1]
        block_axes = np.sqrt(np.linalg.eigvalsh(covariance[np.ix_([i, j], [i, j])]))[::-1]
        np.testing.assert_allclose([patch.width / 2, patch.height / 2], 1000.0 * block_axes, rtol=1e-12)
    plt.close(fig)
    assert magnification_for(50e-6, 4.0) == 5000.0 and magnification_for(57e-6, 4.0) == 5000.0
    assert magnification_for(100e-6, 4.0) == 2000.0 and magnification_for(0.0, 4.0) == 1.0


def test_section_figures_and_numbers_agree_with_the_covariances(range_only):
    sim, results = range_only
    result = results["gtsam"]
    report = Report("range-only")
    numbers = range_only_section(report, result, sim.log, "seed 0", truth_points=sim.truth.position_m)
    assert [s.title for s in report.sections] == ["seed 0: range-only uncertainty"]
    html = report.render()
    assert len(re.findall(r'<img alt="[^"]*" src="data:image/png;base64,', html)) == 2
    assert html.count("<table>") == 2 and "sigma_max" in html

    covariances = point_covariances(result)
    sigma = {j: math.sqrt(np.linalg.eigvalsh(c).max()) for j, c in covariances.items()}
    assert numbers["point_sigma_max_m"] == pytest.approx(sigma, rel=1e-12)
    values = np.array(list(sigma.values()))
    assert numbers["point_sigma_m"] == pytest.approx({"min": values.min(), "median": np.median(values),
                                                      "max": values.max()}, rel=1e-12)
    assert 5e-6 < numbers["point_sigma_m"]["min"] < numbers["point_sigma_m"]["max"] < 5e-4

    blocks = tracker_position_covariances(result)
    assert sorted(blocks) == ["T2", "T3"]
    for tid in ("T2", "T3"):
        p = result.parameters[f"{tid}.position_m"]
        np.testing.assert_allclose(blocks[tid], p.covariance, rtol=1e-12, atol=0)
        t = numbers["trackers"][tid]
        assert t["estimated"]
        eigen = np.sort(np.linalg.eigvalsh(blocks[tid]))[::-1]
        np.testing.assert_allclose(t["semi_axes_m"], np.sqrt(eigen), rtol=1e-12)
        np.testing.assert_allclose(t["position_sigma_m"], p.sigma, rtol=1e-12)
        major = np.array(t["major_axis"])
        np.testing.assert_allclose(blocks[tid] @ major, eigen[0] * major, atol=1e-9 * eigen[0])
        np.testing.assert_allclose(t["position_m"], p.value, rtol=0, atol=0)
    for tid in ("T1", "T2", "T3"):
        offset = result.parameters[f"{tid}.range_offset_m"]
        assert numbers["trackers"][tid]["range_offset_m"] == offset.value
        assert numbers["trackers"][tid]["range_offset_sigma_m"] == offset.sigma
    assert not numbers["trackers"]["T1"]["estimated"] and numbers["trackers"]["T1"]["semi_axes_m"] is None
    largest = max(numbers["trackers"][t]["semi_axes_m"][0] for t in ("T2", "T3"))
    drawn = np.vstack([np.array(list(result.points.values()))] + [np.array(numbers["trackers"][t]["position_m"])
                                                                  for t in ("T1", "T2", "T3")])
    assert numbers["magnification"] == magnification_for(largest, float(np.ptp(drawn, axis=0).max())) == 2000.0

    truth = sim.truth.position_m
    nees = {j: float((result.points[j] - truth[j]) @ np.linalg.solve(c, result.points[j] - truth[j]))
            for j, c in covariances.items()}
    assert numbers["nees"] == pytest.approx(nees, rel=1e-9)
    assert numbers["nees_mean"] == pytest.approx(np.mean(list(nees.values())), rel=1e-12)
    assert 1.0 < numbers["nees_mean"] < 8.0 and numbers["nees_max"] < 20.0  # chi2(3): 99.98 % below 20
    lo, hi = numbers["nees_interval"]
    assert lo < 3.0 < hi
    # the truth as a mapping (point index -> position) is read as the array is
    mapping = {j: truth[j] for j in nees}
    assert all(np.array_equal(_truth_of(mapping, j), _truth_of(truth, j)) for j in nees)
    assert _truth_of(mapping, 999) is None and _truth_of(truth, 999) is None


def test_demo_section_calibrates_three_and_four_trackers():
    """The demo's range-only section: both set-ups calibrated, their numbers returned."""
    report = Report("demo")
    numbers = range_only_demo_section(report)
    assert sorted(numbers) == ["3 trackers", "4 trackers"]
    assert len(report.sections) == 4
    for name, instrument in (("3 trackers", 9), ("4 trackers", 13)):
        n = numbers[name]
        assert n["unknowns"] == {"instrument": instrument, "point_coordinates": 78}
        z = np.array(list(n["z"].values()))
        assert len(z) == instrument and np.all(np.isfinite(z)) and np.max(np.abs(z)) < 4.0
        assert n["z_rms"] == pytest.approx(np.sqrt(np.mean(z ** 2)))
        assert n["nees_mean"] < 8.0
    # a fourth tracker off the others' plane determines the points better
    assert numbers["4 trackers"]["point_sigma_m"]["median"] < 0.5 * numbers["3 trackers"]["point_sigma_m"]["median"]
    assert report.render().count("<img") == 4  # two figures per set-up
