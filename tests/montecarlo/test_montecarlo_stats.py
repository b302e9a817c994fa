"""The aggregation of lt_graph.montecarlo.stats against synthetic errors with a known answer."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from lt_graph.io.parameters import ParameterEstimate, ParameterSet
from lt_graph.montecarlo.runs import ParameterRun, parameter_errors, tangent_basis, unit_vectors_to_tangent
from lt_graph.montecarlo.stats import (anees_band, parameter_nees, parameter_summary, path_summary, verdict)
from lt_graph.imm.metrics import Consistency


def _gaussian_runs(rng, covariance, runs, stated_scale=1.0):
    """Errors drawn from ``covariance``; the stated covariance is ``stated_scale`` times it."""
    chol = np.linalg.cholesky(covariance)
    names = [f"p[{i}]" for i in range(len(covariance))]
    errors = [chol @ rng.standard_normal(len(covariance)) for _ in range(runs)]
    return [names] * runs, errors, [covariance * stated_scale] * runs


def _covariance(rng, d):
    a = rng.standard_normal((d, d)) * np.logspace(-6, 1, d)  # components of very different scales
    return a @ a.T + np.diag(np.logspace(-14, 0, d))


def test_band_is_the_chi_square_band_of_the_mean():
    lower, upper = anees_band(3 * 100, 100)
    assert lower == pytest.approx(stats.chi2.ppf(0.025, 300) / 100)
    assert upper == pytest.approx(stats.chi2.ppf(0.975, 300) / 100)
    assert lower < 3 < upper


def test_honest_covariance_is_consistent():
    rng = np.random.default_rng(1)
    covariance = _covariance(rng, 6)
    summary = parameter_summary(*_gaussian_runs(rng, covariance, 400))
    assert summary.verdict.label == "consistent"
    assert summary.consistency.lower <= summary.consistency.anees <= summary.consistency.upper
    assert summary.dof.tolist() == [6] * 400
    assert summary.verdict.factor == pytest.approx(1.0, abs=0.05)
    assert summary.coverage == pytest.approx(0.95, abs=0.03)
    block = summary.blocks["p"]
    assert block.consistency.anees == pytest.approx(summary.consistency.anees)
    assert np.allclose(block.z_rms, 1.0, atol=0.12)


def test_sigmas_half_the_truth_are_optimistic_by_two():
    rng = np.random.default_rng(2)
    covariance = _covariance(rng, 4)
    summary = parameter_summary(*_gaussian_runs(rng, covariance, 500, stated_scale=0.25))
    assert summary.verdict.label == "optimistic"
    assert summary.consistency.anees == pytest.approx(16.0, rel=0.08)
    assert summary.verdict.factor == pytest.approx(2.0, rel=0.05)
    assert "too small by a factor 2" in summary.verdict.text
    assert summary.coverage < 0.6


def test_sigmas_twice_the_truth_are_conservative():
    rng = np.random.default_rng(3)
    summary = parameter_summary(*_gaussian_runs(rng, np.diag([1e-12, 4e-6, 9.0]), 300, stated_scale=4.0))
    assert summary.verdict.label == "conservative"
    assert 1 / summary.verdict.factor == pytest.approx(2.0, rel=0.06)
    assert summary.coverage == 1.0


def test_verdict_edges():
    assert verdict(Consistency(3.0, 2.5, 3.5, 100), 3).label == "consistent"
    assert verdict(Consistency(12.0, 2.5, 3.5, 100), 3).factor == pytest.approx(2.0)
    assert verdict(Consistency(math.nan, 2.5, 3.5, 100), 3).label == "no data"


def test_parameter_nees_pseudo_inverse_and_rank():
    basis = tangent_basis(np.array([0.0, 0.6, 0.8]))
    assert np.allclose(basis.T @ basis, np.eye(2)) and np.allclose(basis.T @ [0.0, 0.6, 0.8], 0.0)
    near = [tangent_basis(np.array([-1.0, a, b])) for a, b in ((1e-6, -2e-6), (-2e-6, 1e-6))]
    assert np.allclose(near[0], near[1], atol=1e-5)  # the same basis for nearby normals along an axis
    covariance = basis @ np.diag([4e-6, 1e-6]) @ basis.T  # a unit normal's rank-2 covariance
    error = basis @ np.array([2e-3, -1e-3])
    value, rank = parameter_nees(error, covariance)
    assert rank == 2
    assert value == pytest.approx(1.0 + 1.0)


def test_unit_normals_go_to_their_tangent_plane():
    rng = np.random.default_rng(4)
    normal = np.array([-1.0, 1e-5, -2e-5])
    normal /= np.linalg.norm(normal)
    basis = tangent_basis(normal)
    tangent_cov = np.diag([1e-8, 4e-8])
    covariance = np.zeros((4, 4))
    covariance[:3, :3] = basis @ tangent_cov @ basis.T
    covariance[3, 3] = 1e-6
    covariance[:3, 3] = covariance[3, :3] = basis @ [5e-8, 0.0]
    delta = rng.standard_normal(2) * 1e-4
    error = np.append(normal - (normal - basis @ delta) / np.linalg.norm(normal - basis @ delta), 1e-3)
    run = ParameterRun(("P1.normal[0]", "P1.normal[1]", "P1.normal[2]", "P1.offset_m"), error, covariance)
    out = unit_vectors_to_tangent(run, {"P1.normal": normal})
    assert out.names == ("P1.normal[t1]", "P1.normal[t2]", "P1.offset_m")
    assert np.allclose(out.error[:2], basis.T @ error[:3])
    assert np.allclose(out.covariance[:2, :2], tangent_cov, rtol=1e-9, atol=1e-20)
    value, rank = parameter_nees(out.error, out.covariance)
    assert rank == 3 and np.isfinite(value)


def test_parameter_errors_wrap_degrees_and_skip_unbounded():
    estimate = ParameterSet((
        ParameterEstimate("T2.rotation_rpy_deg", np.array([0.1, 0.0, 179.9]), np.array([0.1, 0.1, 0.1]),
                          np.diag([0.01, 0.01, 0.01])),
        ParameterEstimate("T2.latency_s", 1e-4, 1e-6),
        ParameterEstimate("T2.range_offset_m", 2.0, math.nan, reason="not determined"),
        ParameterEstimate("T9.latency_s", 0.0, 1e-6),  # no truth
    ))
    truth = ParameterSet((ParameterEstimate("T2.rotation_rpy_deg", np.array([0.0, 0.0, -179.9])),
                          ParameterEstimate("T2.latency_s", 1.01e-4), ParameterEstimate("T2.range_offset_m", 2.0)))
    names = ["T2.rotation_rpy_deg[0]", "T2.rotation_rpy_deg[1]", "T2.rotation_rpy_deg[2]", "T2.latency_s"]
    covariance = np.diag([0.01, 0.01, 0.01, 1e-12])
    covariance[0, 3] = covariance[3, 0] = 5e-8
    run = parameter_errors(estimate, names, covariance, truth)
    assert run.names == tuple(names)
    assert np.allclose(run.error, [0.1, 0.0, -0.2, -1e-6])
    assert run.covariance[0, 3] == 5e-8


def test_path_summary_per_epoch_band_and_verdict():
    rng = np.random.default_rng(5)
    runs, epochs = 50, 400
    time_s = np.arange(epochs) * 1e-3
    honest = [np.sum(rng.standard_normal((epochs, 3)) ** 2, axis=1) for _ in range(runs)]
    summary = path_summary([time_s] * runs, honest, [1e-5] * runs, [1.7e-5] * runs)
    assert summary.verdict.label == "consistent"
    assert summary.epochs_inside == pytest.approx(0.95, abs=0.04)
    assert summary.coverage == pytest.approx(0.95, abs=0.01)
    assert summary.consistency.lower == pytest.approx(stats.chi2.ppf(0.025, 3 * runs) / runs)
    optimistic = path_summary([time_s] * runs, [2.25 * v for v in honest], [1e-5] * runs, [1e-5] * runs)
    assert optimistic.verdict.label == "optimistic"
    assert optimistic.verdict.factor == pytest.approx(1.5, rel=0.03)
    assert optimistic.epochs_above > 0.9
    assert summary.spread_verdict.label == "consistent"
    assert optimistic.spread_verdict.label == "optimistic"
    assert optimistic.spread_verdict.factor == pytest.approx(1.5, rel=0.03)
    shifted = path_summary([time_s, time_s + 1e-4], honest[:2], [1e-5] * 2, [1e-5] * 2)
    assert shifted.anees_per_epoch is None and math.isnan(shifted.epochs_inside)
