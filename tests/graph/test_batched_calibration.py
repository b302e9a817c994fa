"""The batched calibration engine (lt_graph/graph/batched_calibration.py) against the GTSAM graph it replaces.

Row by row, the batched gimbal-mirror residuals and Jacobians equal the factors' of factors/distance_sphere.py
(angles and distance; the distance sphere) to 1e-12; the assembled normal equations and the cost equal the
GTSAM graph's linearisation; and calibrate() on both engines gives the same parameters, sigmas, points and
observability on datasets/multibeam and on small simulated set-ups, compared in units of their sigma.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

from factors.testing import analytic_jacobians
from lt_graph.api import read
from lt_graph.graph import batched_calibration as B
from lt_graph.graph.build import build
from lt_graph.graph.calibration import CalibrationOptions, calibrate, target_points
from lt_graph.graph.marginals import Marginals
from lt_graph.io.scene import Scene
from lt_graph.report.zhuang import known_planes
from lt_graph.sim import multibeam

DATASET = Path(__file__).resolve().parents[2] / "datasets" / "multibeam"


@pytest.fixture(scope="module")
def small():
    return multibeam.simulate(2, 4)


def _held_mirrors(scene: Scene) -> Scene:
    """Stage 2 of the two-stage procedure: mirrors and rotations held, translations and offsets estimated."""
    return Scene(tuple(replace(t, rotation_sigma_rad=None, alignment_sigma={}) for t in scene.trackers),
                 scene.planes, scene.motion)


def _scenes(sim):
    return {"free planes": sim.scene, "known planes": known_planes(sim.scene, sim.truth_parameters),
            "held mirrors": _held_mirrors(sim.scene)}


def _moved(problem: B.CalibrationProblem, seed: int = 0) -> B.BatchValues:
    """The initial values moved off the guesses (points by ~0.1 mm, every unknown by a small tangent step)."""
    rng = np.random.default_rng(seed)
    values = problem.initial.copy()
    values.points += rng.normal(scale=1e-4, size=values.points.shape)
    step = gtsam.VectorValues()
    for key, dim in zip(problem.border_keys, problem.border_dims):
        step.insert(key, rng.normal(scale=1e-4, size=dim))
    values.border = values.border.retract(step)
    return values


def _factor_variables(factor, values: gtsam.Values) -> dict:
    out = {}
    for key in factor.keys():
        chr_ = chr(gtsam.Symbol(key).chr())
        out[key] = {"T": values.atPose3, "p": values.atPoint3, "o": values.atDouble, "g": values.atVector}[chr_](key)
    return out


@pytest.mark.parametrize("angles", [True, False], ids=["angles", "distance"])
@pytest.mark.parametrize("which", ["free planes", "known planes", "held mirrors"])
def test_rows_equal_the_gimbal_factors(small, which, angles):
    scene = _scenes(small)[which]
    points = target_points(small.log, scene)
    problem = B.CalibrationProblem(small.log, scene, points, angles=angles)
    model = build(small.log, scene, initial_points=points, angles=angles)
    values = _moved(problem)
    gvalues = problem.gtsam_values(values)
    checked = 0
    for group in problem.groups:
        rotation, translation, l_r, rho = group._unknowns(values.border)
        p = values.points[group.target]
        compute = group._reading if angles else group._distance
        e, j_point, j_slots = compute(p, rotation, translation, l_r, rho, True)
        j_point = np.broadcast_to(j_point, (len(p),) + j_point.shape[-2:])
        for i, row in enumerate(group.rows.tolist()):
            factor = model.graph.at(int(model.reading_factors[row]))
            error, jacobians = analytic_jacobians(factor, _factor_variables(factor, gvalues))
            assert np.abs(e[i] - error).max() < 1e-12  # metres; the terms that cancel are ~1 m
            ours = []
            used = list(group.used)
            for slot, dim in ((B.POSE, 6), (B.OFFSET, 1), (B.MIRROR, B.N_MIRROR)):
                if slot in used:
                    start = used.index(slot)
                    ours.append((slot, j_slots[i][:, start:start + dim]))
            ours.insert(1 if group.pose_key is not None else 0, ("point", j_point[i]))
            assert len(ours) == len(jacobians)
            for (_, a), b in zip(ours, jacobians):
                assert np.abs(a - b).max() <= 1e-12 * max(np.abs(b).max(), 1e-300)
            noise = factor.noiseModel()
            if angles:
                r = np.asarray(noise.R(), float)
                assert np.abs(group.whiten[i] - r).max() <= 1e-10 * np.abs(r).max()
            else:
                assert group.whiten[i] == pytest.approx(1.0 / noise.sigmas()[0], rel=1e-14)
            checked += 1
    assert checked == len(small.log)


def _hessian(model, gvalues, problem):
    """GTSAM's H and g over (points in the problem's order, then the border), and its error at zero."""
    linear = model.graph.linearize(gvalues)
    ordering = gtsam.Ordering()
    for j in sorted(problem.point_index, key=problem.point_index.get):
        ordering.push_back(problem.point_keys[j])
    for key in problem.border_keys:
        ordering.push_back(key)
    jacobian = np.asarray(linear.jacobian(ordering)[0], float)  # whitened; a held pose's prior is "constrained"
    a, b = jacobian, np.asarray(linear.jacobian(ordering)[1], float)
    return a.T @ a, -(a.T @ b)


@pytest.mark.parametrize("angles", [True, False], ids=["angles", "distance"])
@pytest.mark.parametrize("which", ["free planes", "known planes", "held mirrors"])
def test_normal_equations_and_cost_equal_the_graphs(small, which, angles):
    """Every block of H and g (readings, point-on-plane factors, priors) and the cost, against GTSAM's."""
    scene = _scenes(small)[which]
    points = target_points(small.log, scene)
    problem = B.CalibrationProblem(small.log, scene, points, angles=angles)
    model = build(small.log, scene, initial_points=points, angles=angles)
    values = _moved(problem, 1)
    gvalues = problem.gtsam_values(values)
    assert problem.error(values) == pytest.approx(model.graph.error(gvalues), rel=1e-12)
    system, linear = problem.linearize(values)
    assert linear == pytest.approx(model.graph.error(gvalues), rel=1e-12)
    h, g = _hessian(model, gvalues, problem)
    n = 3 * len(problem.point_index)
    ours = np.zeros_like(h)
    for i in range(len(problem.point_index)):
        ours[3 * i:3 * i + 3, 3 * i:3 * i + 3] = system.point_diagonal[i]
        ours[3 * i:3 * i + 3, n:] = system.point_border[i]
    ours[n:, n:] = system.border
    ours[n:, :n] = ours[:n, n:].T
    gradient = np.concatenate([system.point_gradient.ravel(), system.border_gradient])
    blocks = [(slice(0, n), slice(0, n)), (slice(0, n), slice(n, None)), (slice(n, None), slice(n, None))]
    for rows, cols in blocks:
        assert np.linalg.norm(ours[rows, cols] - h[rows, cols]) <= 1e-11 * np.linalg.norm(h[rows, cols])
    assert np.linalg.norm(gradient - g) <= 1e-10 * np.linalg.norm(g)


def test_sqrt_informations_are_the_noise_modules():
    from factors.noise import sqrt_information

    rng = np.random.default_rng(3)
    a = rng.normal(size=(5, 3, 3)) * np.array([1e-6, 1e-4, 1e-2])
    covariances = a @ np.swapaxes(a, 1, 2) + 1e-14 * np.eye(3)
    found = B.sqrt_informations(covariances)
    for q, r in zip(covariances, found):
        assert np.abs(r - sqrt_information(q)).max() <= 1e-13 * np.abs(r).max()


# ----------------------------------------------------------------------------------------- calibrate on both engines

def _differences(a, b, point_covariance) -> dict[str, float]:
    """Max |a - b| in units of a's sigma over the parameters and points, relative sigma and covariance differences."""
    value = sigma = 0.0
    for p in a.parameters.parameters:
        q = b.parameters[p.name]
        assert np.all(np.isnan(np.atleast_1d(p.sigma) if p.sigma is not None else [np.nan])) == \
            np.all(np.isnan(np.atleast_1d(q.sigma) if q.sigma is not None else [np.nan]))
        s = np.atleast_1d(np.asarray(p.sigma if p.sigma is not None else np.nan, float))
        if not np.all(np.isfinite(s)):
            continue
        value = max(value, float(np.max(np.abs(np.atleast_1d(p.value) - np.atleast_1d(q.value)) / s)))
        sigma = max(sigma, float(np.max(np.abs(np.atleast_1d(q.sigma) - s) / s)))
    points = max(float(np.max(np.abs(a.points[j] - b.points[j]) / np.sqrt(np.diag(point_covariance(key)))))
                 for j, key in a.model.point_keys.items())
    d = np.sqrt(np.diag(a.covariance))
    covariance = float(np.abs((a.covariance - b.covariance) / np.outer(d, d)).max())
    return {"value": value, "sigma": sigma, "points": points, "covariance": covariance}


def _both(log, scene, **options):
    gtsam_result = calibrate(log, scene, CalibrationOptions(progress=False, engine="gtsam", **options))
    batched_result = calibrate(log, scene, CalibrationOptions(progress=False, **options))
    assert batched_result.model.__class__ is B.DeferredCalibrationGraph  # auto took the batched engine
    return gtsam_result, batched_result


def _same_report(a, b) -> None:
    assert a.covariance_names == b.covariance_names
    assert a.warnings == b.warnings
    assert [p.name for p in a.parameters.parameters] == [p.name for p in b.parameters.parameters]
    assert a.parameters.rms_whitened == pytest.approx(b.parameters.rms_whitened, rel=1e-8)
    np.testing.assert_allclose(b.whitened, a.whitened, rtol=0, atol=1e-5)  # whitened units
    oa, ob = a.observability, b.observability
    assert (oa.names, oa.rank, oa.directions.__len__()) == (ob.names, ob.rank, ob.directions.__len__())
    np.testing.assert_allclose(ob.singular_values / oa.singular_values[0], oa.singular_values / oa.singular_values[0],
                               rtol=0, atol=1e-7)  # at values 1e-8 sigma apart
    np.testing.assert_allclose(ob.column_norms, oa.column_norms, rtol=1e-7)


def test_engines_agree_on_the_multibeam_dataset():
    """datasets/multibeam, 3 trackers x 90 points, free planes, one-shot with the noise pass.

    At relative_error_tol 1e-9 both engines stop on the same Levenberg-Marquardt step (measured: 13
    iterations each; values 3.7e-10 sigma apart, sigmas 2.5e-9 relative).  At calibrate's default 1e-10 the
    last iterations reach the cost's rounding (the cost is ~300 and rounds at ~1e-10, the Gauss-Newton step
    left there predicts a decrease of 2e-12): whether a last step of ~1e-6 sigma is taken is decided by
    rounding, and the two engines' results are 1.3e-6 sigma apart (the GTSAM engine alone would move as
    much under another rounding)."""
    log, scene = read(DATASET / "log.csv", DATASET / "scene.toml")
    a, b = _both(log, scene, relative_error_tol=1e-9)
    marginals = Marginals(a.model.graph, a.values)
    d = _differences(a, b, marginals.covariance)
    assert d["value"] < 1e-8 and d["points"] < 1e-8, d
    assert d["sigma"] < 1e-7 and d["covariance"] < 1e-7, d
    assert [s.iterations for s in a.stages] == [s.iterations for s in b.stages]
    _same_report(a, b)


def test_engines_agree_on_a_small_simulation_at_the_defaults(small):
    a, b = _both(small.log, small.scene)
    d = _differences(a, b, Marginals(a.model.graph, a.values).covariance)
    assert d["value"] < 1e-6 and d["points"] < 1e-6, d  # measured 2e-8
    assert d["sigma"] < 1e-6 and d["covariance"] < 1e-6, d
    _same_report(a, b)


def test_engines_agree_with_distances_only(small):
    """Stage 2 of the two-stage procedure with distances only (Zhuang Case 2: mirrors and rotations held, the
    distance sphere of eq. 21), known planes.  The two engines take different Levenberg-Marquardt paths here
    (GTSAM's elimination reports the damped system indeterminate at the first lambdas: the held rotations'
    1e-9 priors are a "constrained" noise model to it) and meet at the same minimum: measured 1.7e-8 sigma."""
    scene = _held_mirrors(known_planes(small.scene, small.truth_parameters))
    a, b = _both(small.log, scene, measurements="distance")
    assert all(s.iterations < 30 for s in a.stages + b.stages)  # converged, not stopped
    d = _differences(a, b, Marginals(a.model.graph, a.values).covariance)
    assert d["value"] < 1e-6 and d["points"] < 1e-6, d
    assert d["sigma"] < 1e-6 and d["covariance"] < 1e-6, d
    _same_report(a, b)


def test_the_deferred_graph_is_the_solved_one(small):
    """The batched result's model builds, on request, the GTSAM graph with the noise the last solve used: its
    cost at the result's values is the batched one."""
    result = calibrate(small.log, small.scene, CalibrationOptions(progress=False, marginals=False))
    assert result.model.graph.error(result.values) == pytest.approx(result.stages[0].error, rel=1e-10)  # 1.5e-12 seen


def test_supported_set_ups(small):
    assert B.supported(small.log, small.scene)
    broken = replace(small.log, azimuth_rad=np.where(np.arange(len(small.log)) == 0, np.nan, small.log.azimuth_rad))
    assert not B.supported(broken, small.scene)  # the GTSAM engine names the missing angle
    with pytest.raises(ValueError, match="engine"):
        calibrate(small.log, small.scene, CalibrationOptions(progress=False, engine="fast"))
