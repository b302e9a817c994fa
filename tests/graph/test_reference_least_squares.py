"""Peer cross-check (issue [6/8]): one multibeam calibration by scipy's least_squares and by our graph.

The reference (:mod:`lt_graph.graph.reference_least_squares`) writes the problem in plain numpy
from the instrument models and solves it with ``least_squares(method="trf")`` and an analytic
sparse Jacobian, then a few Gauss-Newton steps (TRF alone stops up to 2e-5 sigma short, see
:func:`solve`); the graph is :func:`build` + our Levenberg-Marquardt.  Zhuang et al. section 4.1
(:mod:`lt_graph.sim.multibeam`, seed 1 as ``datasets/multibeam``, 10 points per plane): three
gimbal-mirror trackers, T2 and T3 poses, three beam-length offsets (eq. 10), 27 mirror
parameters and three free planes; 141 unknowns, 351 residuals.
"""

import gtsam
import numpy as np
import pytest

from lt_graph.graph import keys as K
from lt_graph.graph.build import build
from lt_graph.graph.marginals import Marginals
from lt_graph.graph.reference_least_squares import (Calibration, ReferenceProblem, covariance, se3_log_translation,
                                                    so3_right_jacobian, solve, unit3_basis)
from lt_graph.graph.initial_points import initial_points
from lt_graph.graph.solver import SolverParams, optimize
from lt_graph.models import gimbal_mirror
from lt_graph.sim import multibeam
from sigma_compare import SIGMA_CAP, solver_floor

POINTS_PER_PLANE = 10
KEY_OF = {"point": K.point, "pose": K.pose, "offset": K.offset, "mirror": K.mirror, "plane": K.plane}
# The two solutions are compared in posterior sigma (tests/sigma_compare.py), not in raw units.
# The minimum itself is defined to ~1e-9 posterior sigma (the polished reference's last Gauss-Newton
# step), but our LM, like TRF, stops where the cost's rounding hides the next decrease: f = 113.67 is
# rounded to ~3e-9 (relative_error_tol = 1e-14 is below that), so it ends within solver_floor =
# sqrt(2 (rtol f + rounding)) of the minimum, 7.3e-5 sigma here, computed at the solution so that it
# holds on any machine (SIGMA_CAP keeps it a test).  A raw bound of 1e-8 max(|b|, 1 unit) sat below
# that for the loosest unknowns (posterior sigma up to 0.63 mm: 1.6e-5 sigma), so it held only while
# the stopping point happened to be good (seeds 1-8: raw up to 1.5e-9, 4.7e-6 sigma).
SOLVER_TOLERANCES = dict(relative_error_tol=1e-14, absolute_error_tol=1e-20)


def _values(problem: ReferenceProblem, scene, x: np.ndarray) -> gtsam.Values:
    """The gtsam.Values of a reference vector x, under the graph's keys."""
    calibration = problem.unpack(x)
    values = gtsam.Values()
    points = iter(calibration.points)
    for block in problem.blocks:
        key = KEY_OF[block.kind](block.index)
        if block.kind == "point":
            values.insert(key, np.array(next(points)))
            continue
        if block.kind == "plane":
            plane_id = scene.planes[block.index].id
            values.insert(key, gtsam.OrientedPlane3(gtsam.Unit3(calibration.normals[plane_id]),
                                                    -calibration.plane_offsets[plane_id]))
            continue
        tracker_id = scene.trackers[block.index].id
        if block.kind == "pose":
            values.insert(key, gtsam.Pose3(gtsam.Rot3(calibration.rotations[tracker_id]),
                                           calibration.positions[tracker_id]))
        elif block.kind == "offset":
            values.insert(key, float(calibration.offsets[tracker_id]))
        else:
            values.insert(key, np.array(calibration.mirrors[tracker_id]))
    return values


def _calibration(problem: ReferenceProblem, scene, values: gtsam.Values) -> Calibration:
    """The graph's solution read as the reference's :class:`Calibration` (held quantities from the scene)."""
    held = problem.unpack(problem.x0)
    rotations, positions = dict(held.rotations), dict(held.positions)
    offsets, mirrors = dict(held.offsets), dict(held.mirrors)
    normals, plane_offsets = dict(held.normals), dict(held.plane_offsets)
    points = []
    for block in problem.blocks:
        key = KEY_OF[block.kind](block.index)
        if block.kind == "point":
            points.append(values.atPoint3(key))
        elif block.kind == "plane":
            plane = values.atOrientedPlane3(key)
            normals[scene.planes[block.index].id] = plane.normal().point3()
            plane_offsets[scene.planes[block.index].id] = -plane.distance()
        else:
            tracker_id = scene.trackers[block.index].id
            if block.kind == "pose":
                pose = values.atPose3(key)
                rotations[tracker_id], positions[tracker_id] = pose.rotation().matrix(), pose.translation()
            elif block.kind == "offset":
                offsets[tracker_id] = values.atDouble(key)
            else:
                mirrors[tracker_id] = values.atVector(key)
    return Calibration(np.array(points), rotations, positions, offsets, mirrors, normals, plane_offsets)


def _named(calibration: Calibration) -> dict[str, np.ndarray]:
    """Every estimated and held quantity by name, in SI (rotations as roll, pitch, yaw)."""
    out = {"points_m": calibration.points.ravel()}
    for tracker_id in calibration.rotations:
        out[f"{tracker_id}.rotation_rpy_rad"] = calibration.rpy(tracker_id)
        out[f"{tracker_id}.position_m"] = calibration.positions[tracker_id]
        out[f"{tracker_id}.range_offset_m"] = np.array([calibration.offsets[tracker_id]])
        for name, value in zip(gimbal_mirror.PARAMETER_NAMES, calibration.mirrors[tracker_id]):
            out[f"{tracker_id}.alignment.{name}"] = np.array([value])
    for plane_id in calibration.normals:
        out[f"{plane_id}.normal"] = calibration.normals[plane_id]
        out[f"{plane_id}.offset_m"] = np.array([calibration.plane_offsets[plane_id]])
    return out


@pytest.fixture(scope="module")
def solved():
    sim = multibeam.simulate(1, POINTS_PER_PLANE)
    points = initial_points(sim.log, sim.scene)
    problem = ReferenceProblem(sim.log, sim.scene, points)
    reference = solve(problem)
    model = build(sim.log, sim.scene, None, None, None, points)
    graph = optimize(model.graph, model.initial,
                     SolverParams(max_iterations=100, **SOLVER_TOLERANCES))
    return sim.scene, problem, reference, model, graph


def test_so3_se3_and_unit3_helpers_match_gtsam():
    rng = np.random.default_rng(0)
    for angle in (1e-6, 0.05, 0.1, 0.3, 2.0):  # both sides of the series switch at 0.1 rad
        w = rng.normal(size=3)
        w *= angle / np.linalg.norm(w)
        u = rng.normal(size=3)
        np.testing.assert_allclose(so3_right_jacobian(w), gtsam.Rot3.ExpmapDerivative(w), atol=1e-15)
        pose = gtsam.Pose3(gtsam.Rot3.Expmap(w), u)
        rho, d_w, _ = se3_log_translation(w, u)
        np.testing.assert_allclose(rho, gtsam.Pose3.Logmap(pose)[3:], atol=1e-15)
        step = 1e-6
        numeric = np.column_stack([(se3_log_translation(w + e, u)[0] - se3_log_translation(w - e, u)[0]) / (2 * step)
                                   for e in np.eye(3) * step])
        np.testing.assert_allclose(d_w, numeric, atol=1e-9)
    for _ in range(20):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        np.testing.assert_allclose(unit3_basis(n), gtsam.Unit3(n).basis(), atol=1e-15)


def test_reference_jacobian_matches_central_differences():
    sim = multibeam.simulate(1, 4)
    problem = ReferenceProblem(sim.log, sim.scene, initial_points(sim.log, sim.scene))
    x = problem.x0 + np.random.default_rng(3).normal(0.0, 1e-3, problem.width)  # rotation vectors, alphas != 0
    jac = problem.jacobian(x).toarray()
    step = 1e-5
    numeric = np.empty_like(jac)
    for k in range(problem.width):
        e = np.zeros(problem.width)
        e[k] = step
        numeric[:, k] = (problem.residuals(x + e) - problem.residuals(x - e)) / (2 * step)
    # measured 1.1e-9 (the mirror and pose columns; truncation and rounding of the differences)
    assert (np.abs(jac - numeric).max(axis=0) / np.abs(jac).max(axis=0)).max() < 1e-8


def test_reference_cost_is_the_graph_error(solved):
    """The same problem: residuals equal, as costs, at the start and away from it."""
    scene, problem, _, model, _ = solved
    assert set(int(k) for k in model.initial.keys()) == {KEY_OF[b.kind](b.index) for b in problem.blocks}
    for shift in (0.0, 1e-4):
        x = problem.x0 + np.random.default_rng(1).normal(0.0, shift, problem.width)
        error = model.graph.error(_values(problem, scene, x))
        assert problem.cost(x) == pytest.approx(error, rel=1e-12)  # measured 2.1e-14 and 1.7e-14


def _worst_relative(a: Calibration, b: Calibration) -> float:
    """max |a - b| / max(|b|, 1) over every named quantity (1 m, 1 rad or 1 for a unit normal's components)."""
    ours, theirs = _named(a), _named(b)
    assert ours.keys() == theirs.keys()
    return max(float((np.abs(ours[name] - value) / np.maximum(np.abs(value), 1.0)).max())
               for name, value in theirs.items())


def _flat_named(calibration: Calibration) -> np.ndarray:
    return np.concatenate([np.ravel(v) for v in _named(calibration).values()])


def _named_sigmas(problem: ReferenceProblem, x: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Posterior sigma of every named quantity (in :func:`_flat_named` order), ``cov`` propagated by central
    differences over +-1 sigma of each unknown; 0 for held quantities."""
    sigma = np.sqrt(np.diag(cov))
    columns = []
    for i in range(problem.width):
        step = np.zeros(problem.width)
        step[i] = sigma[i]
        columns.append((_flat_named(problem.unpack(x + step)) - _flat_named(problem.unpack(x - step))) / (2 * sigma[i]))
    jac = np.column_stack(columns)
    return np.sqrt(np.einsum("ij,jk,ik->i", jac, cov, jac))


def test_same_calibration_as_the_graph(solved):
    scene, problem, reference, model, graph = solved
    assert reference.success
    # Below the cost's rounding (~1e-11 of it here) no step is a measurable decrease: with
    # relative_error_tol = 1e-14 the loop ends by raising lambda to its bound, at the last
    # accepted step (7 iterations); a looser 1e-10 "converges" at 5, 1e-5 sigma short.
    assert graph.converged or graph.reason == "lambda reached lambda_upper_bound"
    assert graph.iterations < 100
    # the costs differ by at most floor^2 / 2 (2.7e-9) plus each sum's rounding (2.6e-9 the graph's, 4.2e-9
    # numpy's, measured as sigma_compare.cost_rounding does): 8.4e-11 of 113.67 at worst
    assert reference.cost == pytest.approx(graph.error, rel=1e-10)  # measured 1.8e-11 (its rounding)
    # where the two may be apart: our LM's floor plus the reference's own distance (its last polish step,
    # |J dx| in sigma): 7.3e-5 here (rounding 2.6e-9); over seeds 1-8 5.1e-5 .. 8.4e-5
    bound = solver_floor(model.graph, graph.values, **SOLVER_TOLERANCES) + reference.gauss_newton_steps[-1]
    assert bound < SIGMA_CAP
    ours = _calibration(problem, scene, graph.values)
    cov = covariance(reference.jac)
    sigma = np.sqrt(np.diag(cov))
    in_sigmas = np.abs(problem.pack(ours) - reference.x) / sigma
    # measured 2.2e-8; over seeds 1-8 up to 4.7e-6
    assert in_sigmas.max() < bound
    # the named quantities as reported (roll-pitch-yaw, unit normals, plane offsets, held ones too), in their own
    # posterior sigma: measured 2.2e-8 (seeds 1-8 as in_sigmas); the 6 held ones (T1's pose) identical
    named_sigma = _named_sigmas(problem, reference.x, cov)
    apart = np.abs(_flat_named(ours) - _flat_named(problem.unpack(reference.x)))
    held = named_sigma == 0.0
    assert held.sum() == 6 and np.all(apart[held] == 0.0)
    assert (apart[~held] / named_sigma[~held]).max() < bound


def test_trf_alone_stops_short_by_its_cost_rounding(solved):
    """TRF's own point, before the Gauss-Newton polish: within a few 1e-5 posterior sigma (its floor)."""
    scene, problem, reference, _, _ = solved
    assert len(reference.gauss_newton_steps) >= 1 and reference.gauss_newton_steps[-1] < 1e-7
    sigma = np.sqrt(np.diag(covariance(reference.jac)))
    assert (np.abs(reference.trf_x - reference.x) / sigma).max() < 1e-4  # measured 3.9e-8; seeds 1-8 <= 1.9e-5
    # the same in raw units, unit-floored: 1e-7 is >= 1.6e-4 sigma of every unknown (sigma <= 0.63 mm), so implied
    # by the line above up to the rpy / normal readout; measured 2.5e-11; seeds 1-8 up to 1.1e-8 (T3's beam zenith)
    assert _worst_relative(problem.unpack(reference.trf_x), problem.unpack(reference.x)) <= 1e-7


def _mapped_marginals(problem: ReferenceProblem, model, values: gtsam.Values, x: np.ndarray) -> np.ndarray:
    """The graph's joint marginal of every unknown at ``values`` (tangent spaces), mapped to the chart at x."""
    keys = [KEY_OF[b.kind](b.index) for b in problem.blocks]
    joint = Marginals(model.graph, values).joint(keys).matrix
    bases = {b.index: values.atOrientedPlane3(KEY_OF["plane"](b.index)).normal().basis()
             for b in problem.blocks if b.kind == "plane"}
    chart = problem.chart_from_tangent(x, bases)
    return chart @ joint @ chart.T


def _relative_differences(ours: np.ndarray, theirs: np.ndarray) -> tuple[float, float]:
    """Relative Frobenius differences: of the correlation-scaled matrices (m and rad mixed), and raw."""
    d = np.sqrt(np.diag(theirs))
    scaled = np.linalg.norm((ours - theirs) / np.outer(d, d)) / np.linalg.norm(theirs / np.outer(d, d))
    return float(scaled), float(np.linalg.norm(ours - theirs) / np.linalg.norm(theirs))


def test_marginal_covariance_is_the_inverse_information(solved):
    """The graph's joint marginal of all 141 unknowns, mapped to the chart, against (J^T J)^-1 of scipy's J."""
    scene, problem, reference, model, graph = solved
    theirs = covariance(reference.jac)
    # Rounding: gtsam.Marginals inverts the information H = J^T J by Cholesky, to first order a relative
    # error of cond(H) eps with H column-scaled (Cholesky does not see a diagonal scaling): cond(J scaled)
    # = 1.7e4 here, so cond(H) eps = 6e-8.  A bound below that (it was 1e-8) rests on the rounding
    # being kinder than its estimate; measured 8.1e-10.
    j = reference.jac.toarray()
    inverse_rounding = np.linalg.cond(j / np.linalg.norm(j, axis=0)) ** 2 * np.finfo(float).eps
    assert inverse_rounding < 1e-6  # still a test: a missing tangent map alone is 0.42
    # each at its own solution: rounding plus the covariance's change between the two linearization
    # points, at most ~1e-2 (relative) per posterior sigma they are apart (measured 3.1e-10 at 2.2e-8
    # sigma apart; seeds 2-8 up to 7e-9 at 5e-6 sigma: 1.4e-3 per sigma); bound 6.2e-8 here
    ours_x = problem.pack(_calibration(problem, scene, graph.values))
    apart = float((np.abs(ours_x - reference.x) / np.sqrt(np.diag(theirs))).max())
    ours = _mapped_marginals(problem, model, graph.values, ours_x)
    assert max(_relative_differences(ours, theirs)) <= inverse_rounding + 1e-2 * apart
    # the graph linearized at scipy's solution: the factors' Jacobians and the marginals alone;
    # measured 8.1e-10 and 4.6e-10
    ours = _mapped_marginals(problem, model, _values(problem, scene, reference.x), reference.x)
    assert max(_relative_differences(ours, theirs)) <= inverse_rounding
