"""Range-only multilateration calibrated by lt-graph against an independent least-squares solution (scipy).

The problem written out by hand, with nothing of lt-graph's but the simulated log and scene: unknowns the
positions of T2.., every relative tracker's beam-length offset and every point; residuals the ranges
(``|p_j - t_k| - l_r,k - reading``)/sigma (Zhuang eq. 31, with fixed sphere centres), the points' distances
from their known planes over the roughness, and the scene's priors.  ``scipy.optimize.least_squares`` solves
it, the covariance is ``(J^T J)^-1`` at its solution.  The issue's target: ``calibrate`` equals it to 0.1
sigma with sigmas within 10 % -- asserted here far tighter than that, because both solve the same problem.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import least_squares

from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.sim.multilateration import simulate


def _independent(log, scene):
    """The scipy solution: (named values, named sigmas, point values, point sigmas)."""
    trackers = [scene.tracker(t) for t in log.tracker_ids]
    free = [k for k, t in enumerate(trackers) if t.position_sigma_m is not None]
    offsets = [k for k, t in enumerate(trackers) if t.range_kind == "relative" and t.range_offset_sigma_m is not None]
    points = sorted(set(int(j) for j in log.point))
    index = {j: i for i, j in enumerate(points)}
    planes = {p.id: p for p in scene.planes}
    kind = log.tracker  # tracker index per row
    rows_point = np.array([index[int(j)] for j in log.point])
    reading = log.range_m
    sigma = np.array([trackers[k].sigma_range_m for k in kind])
    plane_of = {}
    for j, k in zip(log.point, log.plane):
        if k >= 0:
            plane_of[index[int(j)]] = planes[log.plane_ids[k]]

    n_pos, n_off = 3 * len(free), len(offsets)

    def unpack(x):
        position = np.array([t.position_m for t in trackers], float)
        position[free] = x[:n_pos].reshape(-1, 3)
        offset = np.array([t.range_offset_m if t.range_kind == "relative" else 0.0 for t in trackers])
        offset[offsets] = x[n_pos:n_pos + n_off]
        return position, offset, x[n_pos + n_off:].reshape(-1, 3)

    def residuals(x):
        position, offset, p = unpack(x)
        ranges = (np.linalg.norm(p[rows_point] - position[kind], axis=1) - offset[kind] - reading) / sigma
        on_plane = [(np.dot(plane.normal, p[i]) - plane.offset_m) / plane.roughness_m for i, plane in plane_of.items()]
        prior = [(x[3 * i:3 * i + 3] - trackers[k].position_m) / trackers[k].position_sigma_m
                 for i, k in enumerate(free)]
        prior += [[(x[n_pos + i] - trackers[k].range_offset_m) / trackers[k].range_offset_sigma_m]
                  for i, k in enumerate(offsets)]
        return np.concatenate([ranges, on_plane, np.concatenate(prior)])

    # start: the scene's guesses, every point where the three first ranges place it on the right side of the
    # trackers' plane: as far from the solution as a user's start, independently computed
    position, offset, _ = unpack(np.zeros(n_pos + n_off + 3 * len(points)))
    start_points = np.array([_trilaterate_below(position, offset, log, j) for j in points])
    x0 = np.concatenate([position[free].ravel(), offset[offsets], start_points.ravel()])
    for _ in range(2):  # a free point may cross the trackers' plane in the first solve: place it again, solve again
        fit = least_squares(residuals, x0, method="trf", xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000)
        position, offset, _ = unpack(fit.x)
        x0 = np.concatenate([fit.x[:n_pos + n_off]] + [_trilaterate_below(position, offset, log, j) for j in points])
    covariance = np.linalg.inv(fit.jac.T @ fit.jac)
    sigma_x = np.sqrt(np.diag(covariance))
    names, values, sigmas = [], [], []
    for i, k in enumerate(free):
        for a in range(3):
            names.append(f"{trackers[k].id}.position_m[{a}]")
            values.append(fit.x[3 * i + a])
            sigmas.append(sigma_x[3 * i + a])
    for i, k in enumerate(offsets):
        names.append(f"{trackers[k].id}.range_offset_m")
        values.append(fit.x[n_pos + i])
        sigmas.append(sigma_x[n_pos + i])
    p = fit.x[n_pos + n_off:].reshape(-1, 3)
    sp = sigma_x[n_pos + n_off:].reshape(-1, 3)
    return dict(zip(names, values)), dict(zip(names, sigmas)), dict(zip(points, p)), dict(zip(points, sp)), fit


def _trilaterate_below(position, offset, log, j):
    """Three spheres' intersection (by Gauss-Newton from below the trackers' plane: the simulated side)."""
    rows = np.flatnonzero(log.point == j)
    centres = position[log.tracker[rows]]
    lengths = log.range_m[rows] + offset[log.tracker[rows]]
    p = centres.mean(axis=0) - np.array([0.0, 0.0, 2.0])
    for _ in range(50):
        d = np.linalg.norm(p - centres, axis=1)
        J = (p - centres) / d[:, None]
        p = p - np.linalg.lstsq(J, d - lengths, rcond=None)[0]
    return p


def _named(result):
    values, sigmas = {}, {}
    for p in result.parameters.parameters:
        if p.sigma is None:
            continue
        v, s = np.atleast_1d(np.asarray(p.value, float)), np.atleast_1d(np.asarray(p.sigma, float))
        if v.size == 1:
            values[p.name], sigmas[p.name] = float(v[0]), float(s[0])
        else:
            for a in range(v.size):
                values[f"{p.name}[{a}]"], sigmas[f"{p.name}[{a}]"] = float(v[a]), float(s[a])
    return values, sigmas


@pytest.mark.parametrize("seed,ranges,trackers", [(0, "relative", 3), (5, "relative", 3), (1, "absolute", 3),
                                                  (2, "relative", 4)])
def test_calibrate_equals_an_independent_scipy_solution(seed, ranges, trackers):
    sim = simulate(seed=seed, ranges=ranges, trackers=trackers)
    reference, reference_sigma, points, point_sigma, fit = _independent(sim.log, sim.scene)
    assert fit.success
    result = calibrate(sim.log, sim.scene, CalibrationOptions(progress=False))
    values, sigmas = _named(result)
    assert set(reference) <= set(values), (sorted(reference), sorted(values))
    for name in reference:
        z = (values[name] - reference[name]) / reference_sigma[name]
        assert abs(z) < 0.01, (name, z)  # the issue asks 0.1 sigma
        assert abs(sigmas[name] / reference_sigma[name] - 1.0) < 0.01, (name, sigmas[name], reference_sigma[name])
    for j, p in points.items():
        z = (result.points[j] - p) / point_sigma[j]
        assert np.max(np.abs(z)) < 0.01, (j, z)
    # and both are near the truth: the parameters' errors in units of their sigma
    truth = {}
    for p in sim.truth_parameters.parameters:
        v = np.atleast_1d(np.asarray(p.value, float))
        for a in range(v.size):
            truth[p.name if v.size == 1 else f"{p.name}[{a}]"] = float(v[a])
    z = np.array([(values[n] - truth[n]) / sigmas[n] for n in reference])
    assert np.max(np.abs(z)) < 4.5, z


def test_range_only_logs_take_the_batched_engine_and_it_equals_the_gtsam_one():
    """The default engine of a range-only log is the batched one (the GTSAM engine stopped at its 100-iteration
    limit 93 sigma off on 1,000 points of four trackers, where the batched one converged in 5); both give the
    same solution where both converge."""
    from lt_graph.graph import batched_calibration

    sim = simulate(seed=3, trackers=4)
    assert batched_calibration.supported(sim.log, sim.scene)
    results = {engine: calibrate(sim.log, sim.scene, CalibrationOptions(progress=False, engine=engine))
               for engine in ("batched", "gtsam")}
    (values_b, sigmas_b), (values_g, sigmas_g) = (_named(results[e]) for e in ("batched", "gtsam"))
    for name in values_g:
        if name in sigmas_g and "rotation" not in name:
            assert abs(values_b[name] - values_g[name]) < 1e-4 * sigmas_g[name], name
            assert abs(sigmas_b[name] / sigmas_g[name] - 1.0) < 1e-6, name
    assert not any(w.startswith("not converged") for r in results.values() for w in r.warnings)
