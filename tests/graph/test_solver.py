"""The Python-driven LM / GN solver against gtsam.LevenbergMarquardtOptimizer, and known answers."""

import math

import numpy as np
import pytest
import gtsam

from factors.motion import motion_factor
from factors.plane import plane_from_scene, point_on_plane_factor
from factors.spherical import predicted_reading, spherical_factor
from lt_graph.graph import keys as K
from lt_graph.graph.marginals import Marginals
from lt_graph.graph.solver import SolverParams, gauss_newton, gtsam_levenberg_marquardt, levenberg_marquardt, optimize
from lt_graph.models import spherical
from sigma_compare import SIGMA_CAP, max_sigma_difference, shifted_by_sigma, solver_floor

SIGMAS = np.array([1e-5, 5e-6, 5e-6])

# Solutions are compared in units of their marginal sigma (tests/sigma_compare.py): per variable,
# sqrt(d^T Sigma^-1 d) of the tangent-space difference.  Raw differences are not machine-independent:
# the GN-vs-LM one below came out 1.87e-8 (against 1e-8) on a velocity whose sigma is 0.026 m/s.
#
# Two runs that take the same steps (equal iteration counts at tolerances well above the cost's
# rounding, or a fixed number of iterations) differ by rounding alone, ~1e-10 sigma per step
# (sigma_compare); measured <= 3.3e-10 over 12 starts 1e-9 apart for each test below.
SAME_STEPS_SIGMA = 1e-6
# Runs to tolerances at the cost's rounding (relative_error_tol = 1e-12 of f ~ 20, while f is rounded
# to ~5e-10) stop wherever the next decrease is lost in that rounding: each within solver_floor =
# sqrt(2 (max(rtol f, atol) + rounding)) of the minimum (3.0e-5 here), two such runs within twice
# that.  The bound is computed from the tolerances and the rounding measured at the solution, so it
# holds on any machine; SIGMA_CAP (1e-3) keeps it a test.
TIGHT = dict(relative_error_tol=1e-12, absolute_error_tol=1e-12)


def tight_floor(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, marginals=None) -> float:
    """Where a run to TIGHT may stop: solver_floor at ``values`` (joint sigma), checked below SIGMA_CAP."""
    floor = solver_floor(graph, values, TIGHT["relative_error_tol"], TIGHT["absolute_error_tol"], marginals)
    assert floor < SIGMA_CAP
    return floor


def sigma_apart(graph: gtsam.NonlinearFactorGraph, a: gtsam.Values, b: gtsam.Values) -> float:
    """Largest marginal-sigma difference between two solutions over all variables (whitened at ``b``)."""
    return max_sigma_difference(graph, a, b)[0]


def small_graph(seed=0, n_epochs=15):
    """Two trackers (T0 reference), three static points (one on a plane), a CV path with latency on T1."""
    rng = np.random.default_rng(seed)
    graph = gtsam.NonlinearFactorGraph()
    truth, initial = gtsam.Values(), gtsam.Values()
    poses = [gtsam.Pose3(), gtsam.Pose3(gtsam.Rot3.RzRyRx(0.01, -0.02, 2.5), np.array([4.0, 3.0, 0.2]))]
    for i, pose in enumerate(poses):
        truth.insert(K.pose(i), pose)
        initial.insert(K.pose(i), pose.retract(rng.normal(0, [1e-3] * 3 + [1e-3] * 3)))
    graph.add(gtsam.PriorFactorPose3(K.pose(0), poses[0], gtsam.noiseModel.Isotropic.Sigma(6, 1e-9)))
    graph.add(gtsam.PriorFactorPose3(K.pose(1), initial.atPose3(K.pose(1)), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    latency = 2e-4
    truth.insert(K.latency(1), latency)
    initial.insert(K.latency(1), 0.0)
    graph.add(gtsam.PriorFactorDouble(K.latency(1), 0.0, gtsam.noiseModel.Isotropic.Sigma(1, 1e-3)))
    plane = plane_from_scene([0.1, 0.0, 1.0], 0.3)
    points = [np.array([2.0, 1.0, 0.2]), np.array([1.5, 2.5, 1.0]), np.array([3.0, 0.5, 1.2])]
    n, off = np.array([0.1, 0.0, 1.0]) / math.hypot(0.1, 1.0), 0.3 / math.hypot(0.1, 1.0)
    truth.insert(K.plane(0), plane)
    initial.insert(K.plane(0), plane.retract(np.array([0.01, -0.01, 0.002])))
    for j in range(3):  # three points on the plane determine it
        points[j] = points[j] - (n @ points[j] - off) * n
        graph.add(point_on_plane_factor(K.point(j), plane_key=K.plane(0), roughness_m=1e-5))
    for j, p in enumerate(points):
        truth.insert(K.point(j), p)
        initial.insert(K.point(j), p + rng.normal(0, 1e-3, 3))
        for i, pose in enumerate(poses):
            z = predicted_reading(pose, p) + rng.normal(0, SIGMAS)
            graph.add(spherical_factor(K.pose(i), K.point(j), range_m=z[0], azimuth_rad=z[1], zenith_rad=z[2],
                                       sigmas=SIGMAS))
    dt, psd = 0.01, 1.0
    x = np.array([1.0, 0.3, 1.0, -0.2, 0.5, 0.1])
    for k in range(n_epochs):
        if k:
            x = x @ np.array(motion_cv(dt)).T
            graph.add(motion_factor("cv", K.state(k - 1), K.state(k), dt, psd))
            graph.add(motion_factor("cv", K.state(k - 1), K.state(k), dt, psd, builtin=False))
        truth.insert(K.state(k), x)
        initial.insert(K.state(k), x + rng.normal(0, 1e-3, 6))
        p = x[[0, 2, 4]]
        z0 = predicted_reading(poses[0], p) + rng.normal(0, SIGMAS)
        graph.add(spherical_factor(K.pose(0), K.state(k), range_m=z0[0], azimuth_rad=z0[1], zenith_rad=z0[2],
                                   sigmas=SIGMAS, state_model="cv"))
        seen = p - latency * x[[1, 3, 5]]
        z1 = predicted_reading(poses[1], seen) + rng.normal(0, SIGMAS)
        graph.add(spherical_factor(K.pose(1), K.state(k), azimuth_rad=z1[1], zenith_rad=z1[2], range_m=z1[0],
                                   sigmas=SIGMAS, state_model="cv", latency_key=K.latency(1)))
    return graph, initial, truth


def motion_cv(dt):
    from lt_graph.models.motion import MODELS
    return MODELS["cv"].transition(dt)


def test_same_solution_as_gtsam_lm():
    graph, initial, _ = small_graph()
    params = SolverParams(**TIGHT)
    ours = levenberg_marquardt(graph, initial, params)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial, params)
    # at 1e-12 the last steps are decided by the cost's rounding: the two may stop one step apart
    # (1 of 12 starts 1e-9 apart did: 5.9e-8 sigma, 1.1e-9 raw), anywhere within the floor (4.6e-5
    # here; measured 0 at this start); f differs by at most floor^2 / 2 plus its rounding, < 1e-10 of f
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert abs(ours.iterations - their_iterations) <= 1
    assert sigma_apart(graph, ours.values, theirs) < 2.0 * tight_floor(graph, theirs)
    assert ours.error < 1e-3 * ours.initial_error
    # default tolerances too (stops earlier, same place): step for step the same
    ours = levenberg_marquardt(graph, initial)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial)
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert ours.iterations == their_iterations
    assert sigma_apart(graph, ours.values, theirs) < SAME_STEPS_SIGMA


def test_hub_elimination_path_matches_gtsam_lm():
    """Tracker poses and the latency as hubs: partial elimination + back-substitution, same answer."""
    graph, initial, _ = small_graph(seed=6)
    # a fixed number of iterations: near convergence a round-off difference may stop one a step earlier
    params = SolverParams(hub_degree=5, max_iterations=6)
    ours = optimize(graph, initial, params)
    order = [ours.ordering.at(i) for i in range(ours.ordering.size())]
    assert set(order[-3:]) == {K.pose(0), K.pose(1), K.latency(1)}
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial, SolverParams(max_iterations=6))
    assert ours.iterations == their_iterations == 6
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert sigma_apart(graph, ours.values, theirs) < SAME_STEPS_SIGMA


def test_lambda_search_matches_gtsam_from_a_poor_start():
    """A far start makes LM reject steps and raise lambda; the sequence must still match."""
    graph, initial, _ = small_graph(seed=3, n_epochs=5)
    bad = gtsam.Values(initial)
    bad.update(K.pose(1), initial.atPose3(K.pose(1)).retract(np.array([0.5, 0.3, 0.8, 1.0, 1.0, 1.0])))
    params = SolverParams(lambda_initial=1e-9)
    ours = levenberg_marquardt(graph, bad, params)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, bad, params)
    assert ours.inner_iterations > ours.iterations  # some steps were rejected
    assert ours.iterations == their_iterations
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert sigma_apart(graph, ours.values, theirs) < SAME_STEPS_SIGMA


@pytest.fixture(scope="module")
def lm_and_gn():
    graph, initial, _ = small_graph(seed=1)
    lm = levenberg_marquardt(graph, initial, **TIGHT)
    gn = gauss_newton(graph, initial, **TIGHT)
    marginals = Marginals(graph, lm.values)
    return graph, lm, gn, marginals, 2.0 * tight_floor(graph, lm.values, marginals)


def test_gauss_newton_reaches_the_same_minimum(lm_and_gn):
    graph, lm, gn, marginals, bound = lm_and_gn
    assert gn.error == pytest.approx(lm.error, rel=1e-8)
    # both to the floor: bound 6.1e-5 sigma here (twice solver_floor, rounding 4.4e-10 of f = 19.7);
    # measured 9.7e-7 sigma (x6's velocity; 1.9e-8 raw), up to 6.5e-6 over 40 starts 1e-9 apart
    apart, where = max_sigma_difference(graph, gn.values, lm.values, marginals)
    assert apart < bound, where


def test_a_disagreement_of_a_hundredth_sigma_is_caught(lm_and_gn):
    """The comparison can fail: GN's solution moved by 0.01 marginal sigma on any one variable (a bad tracker pose,
    latency, plane, point or state) is > SIGMA_CAP away, so above any bound used here (and 1e4 x SAME_STEPS_SIGMA)."""
    graph, lm, gn, marginals, bound = lm_and_gn
    rng = np.random.default_rng(7)
    for key in gn.values.keys():
        moved = shifted_by_sigma(gn.values, marginals, key, 0.01, rng)
        apart, where = max_sigma_difference(graph, moved, lm.values, marginals)
        assert apart > SIGMA_CAP > bound and where == gtsam.DefaultKeyFormatter(key)
        assert apart == pytest.approx(0.01, rel=0.01)


def test_static_target_read_many_times_gives_weighted_mean():
    """With the tracker pose pinned, the ML point is eq. (1) of the per-component weighted means."""
    rng = np.random.default_rng(4)
    pose = gtsam.Pose3()
    true_reading = np.array([4.0, 0.3, 1.4])
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(K.pose(0), pose, gtsam.noiseModel.Isotropic.Sigma(6, 1e-12)))
    readings, weights = [], []
    for _ in range(50):
        s = SIGMAS * rng.uniform(0.5, 3.0, 3)
        z = true_reading + rng.normal(0, s)
        readings.append(z)
        weights.append(1.0 / s**2)
        graph.add(spherical_factor(K.pose(0), K.point(0), range_m=z[0], azimuth_rad=z[1], zenith_rad=z[2], sigmas=s))
    readings, weights = np.array(readings), np.array(weights)
    mean = (readings * weights).sum(0) / weights.sum(0)
    initial = gtsam.Values()
    initial.insert(K.pose(0), pose)
    initial.insert(K.point(0), spherical.point_from_reading(*(true_reading + 1e-3)))
    result = levenberg_marquardt(graph, initial, relative_error_tol=1e-14, absolute_error_tol=1e-16)
    expected = gtsam.Values(result.values)
    expected.update(K.point(0), spherical.point_from_reading(*mean))
    # the closed form is the minimum itself (to rounding), so one solver floor bounds the distance: 2.6e-5 sigma
    # (f = 81 rounded to ~3e-10); measured 5.2e-7 sigma (1.7e-12 m), up to 8e-6 over 30 starts
    floor = solver_floor(graph, expected, 1e-14, 1e-16)
    assert floor < SIGMA_CAP
    apart, where = max_sigma_difference(graph, result.values, expected)
    assert apart < floor, where


def test_known_tracker_pose_recovered():
    """Exact readings of 6 points from two trackers: the second tracker's pose comes back to 1e-9."""
    rng = np.random.default_rng(5)
    poses = [gtsam.Pose3(), gtsam.Pose3(gtsam.Rot3.RzRyRx(0.02, -0.01, 1.9), np.array([3.0, 4.0, -0.1]))]
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorPose3(K.pose(0), poses[0], gtsam.noiseModel.Isotropic.Sigma(6, 1e-9)))
    initial = gtsam.Values()
    initial.insert(K.pose(0), poses[0])
    initial.insert(K.pose(1), poses[1].retract(np.array([0.02, -0.03, 0.05, 0.1, -0.2, 0.05])))
    for j in range(6):
        p = rng.uniform([0, 0, -1], [4, 4, 2])
        initial.insert(K.point(j), p + rng.normal(0, 0.01, 3))
        for i, pose in enumerate(poses):
            z = predicted_reading(pose, p)
            graph.add(spherical_factor(K.pose(i), K.point(j), range_m=z[0], azimuth_rad=z[1], zenith_rad=z[2],
                                       sigmas=SIGMAS))
    result = levenberg_marquardt(graph, initial, relative_error_tol=1e-14, absolute_error_tol=1e-18)
    assert result.converged
    recovered = result.values.atPose3(K.pose(1))
    np.testing.assert_allclose(poses[1].localCoordinates(recovered), 0.0, atol=1e-9)


def test_stopping_rules_and_params():
    graph, initial, _ = small_graph(seed=2, n_epochs=4)
    one = levenberg_marquardt(graph, initial, max_iterations=1)
    assert one.iterations == 1 and one.reason == "max_iterations"
    zero = optimize(graph, initial, SolverParams(max_iterations=0))
    assert zero.iterations == 0 and zero.error == zero.initial_error
    done = optimize(graph, initial, SolverParams(error_tol=1e30))
    assert done.converged and done.iterations == 0
    with pytest.raises(ValueError):
        optimize(graph, initial, SolverParams(method="dogleg"))
    # the initial Values is not modified
    assert initial.atPose3(K.pose(1)).equals(small_graph(seed=2, n_epochs=4)[1].atPose3(K.pose(1)), 0.0)
    # diagonal damping and Nielsen's lambda policy also match GTSAM
    for params in (SolverParams(diagonal_damping=True), SolverParams(use_fixed_lambda_factor=False)):
        ours = optimize(graph, initial, params)
        theirs, their_error, _ = gtsam_levenberg_marquardt(graph, initial, params)
        assert ours.error == pytest.approx(their_error, rel=1e-9)
        assert sigma_apart(graph, ours.values, theirs) < SAME_STEPS_SIGMA


def test_no_gtsam_optimizer_on_custom_factors_elsewhere():
    """Only the comparison helper in solver.py (and bench/tests) may construct GTSAM's C++ optimizers; ISAM2 only
    where its linearization point is held (gtsam-python notes section 1: then nothing is copied per callback)."""
    import pathlib
    root = pathlib.Path(__file__).resolve().parents[2]
    offenders = []
    for folder in ("lt_graph", "factors"):
        for path in (root / folder).rglob("*.py"):
            text = path.read_text()
            for name in ("LevenbergMarquardtOptimizer(", "GaussNewtonOptimizer(", "DoglegOptimizer(", "ISAM2("):
                held = name == "ISAM2(" and "self.linearization_point = self.isam.getLinearizationPoint()" in text
                if name in text and not held and not (path.name == "solver.py" and path.parent.name == "graph"):
                    offenders.append(f"{path.relative_to(root)}: {name}")
    assert offenders == []


@pytest.mark.parametrize("hub_degree", [None, 5])
def test_qr_elimination_takes_the_same_steps_as_gtsam_lm_with_qr(hub_degree):
    """``elimination="qr"`` (the calibrations' choice): the same steps as GTSAM's LM with its MULTIFRONTAL_QR
    solver, whole or through the hub split, and the same minimum as Cholesky on a well-conditioned graph."""
    graph, initial, _ = small_graph(seed=6)
    params = SolverParams(max_iterations=6, elimination="qr", hub_degree=hub_degree)
    ours = optimize(graph, initial, params)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial, SolverParams(
        max_iterations=6, elimination="qr"))
    assert ours.iterations == their_iterations == 6
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert sigma_apart(graph, ours.values, theirs) < SAME_STEPS_SIGMA
    cholesky = optimize(graph, initial, SolverParams(max_iterations=6, hub_degree=hub_degree))
    assert sigma_apart(graph, ours.values, cholesky.values) < SAME_STEPS_SIGMA
    with pytest.raises(ValueError, match="elimination"):
        optimize(graph, initial, SolverParams(elimination="QR"))
