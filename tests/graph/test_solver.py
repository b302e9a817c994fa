"""The Python-driven LM / GN solver against gtsam.LevenbergMarquardtOptimizer, and known answers."""

import math

import numpy as np
import pytest
import gtsam

from factors.motion import motion_factor
from factors.plane import plane_from_scene, point_on_plane_factor
from factors.spherical import predicted_reading, spherical_factor
from lt_graph.graph import keys as K
from lt_graph.graph.solver import SolverParams, gauss_newton, gtsam_levenberg_marquardt, levenberg_marquardt, optimize
from lt_graph.models import spherical

SIGMAS = np.array([1e-5, 5e-6, 5e-6])


def max_relative_difference(a: gtsam.Values, b: gtsam.Values) -> float:
    """Largest |a - b| / max(|b|, 1) over all variables (tangent-space difference)."""
    worst = 0.0
    local = b.localCoordinates(a)  # VectorValues: a = b.retract(local)
    for key in b.keys():
        d = np.asarray(local.at(key))
        worst = max(worst, float(np.max(np.abs(d))))
    return worst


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
    params = SolverParams(relative_error_tol=1e-12, absolute_error_tol=1e-12)
    ours = levenberg_marquardt(graph, initial, params)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial, params)
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert ours.iterations == their_iterations
    assert max_relative_difference(ours.values, theirs) < 1e-9
    assert ours.error < 1e-3 * ours.initial_error
    # default tolerances too (stops earlier, same place)
    ours = levenberg_marquardt(graph, initial)
    theirs, their_error, their_iterations = gtsam_levenberg_marquardt(graph, initial)
    assert ours.error == pytest.approx(their_error, rel=1e-9)
    assert ours.iterations == their_iterations
    assert max_relative_difference(ours.values, theirs) < 1e-9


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
    assert max_relative_difference(ours.values, theirs) < 1e-9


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
    assert max_relative_difference(ours.values, theirs) < 1e-9


def test_gauss_newton_reaches_the_same_minimum():
    graph, initial, _ = small_graph(seed=1)
    lm = levenberg_marquardt(graph, initial, relative_error_tol=1e-12, absolute_error_tol=1e-12)
    gn = gauss_newton(graph, initial, relative_error_tol=1e-12, absolute_error_tol=1e-12)
    assert gn.error == pytest.approx(lm.error, rel=1e-8)
    assert max_relative_difference(gn.values, lm.values) < 1e-8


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
    expected = spherical.point_from_reading(*mean)
    np.testing.assert_allclose(result.values.atPoint3(K.point(0)), expected, rtol=0, atol=1e-10)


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
        assert max_relative_difference(ours.values, theirs) < 1e-9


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
