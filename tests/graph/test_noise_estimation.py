"""The noise estimated from the data (lt_graph.graph.noise_estimation, lt_graph.models.noise)."""

import json

import numpy as np
import pytest

import lt_graph as lt
from lt_graph.graph.smoother import SmootherOptions
from lt_graph.models.noise import NoiseModel, TrackerNoise, noise_model_from_parameters, timing_directions
from lt_graph.models.spherical import reading_from_point
from lt_graph.models.readings import TrackerPose
from lt_graph.models.frames import to_tracker


def test_the_time_stamp_direction_is_the_reading_change_per_second_of_stamp_error():
    # Ulrich eq. 20 carried into the reading's components: an independent finite difference of the reading
    rng = np.random.default_rng(3)
    sim = __import__("lt_graph.sim.twotrackers", fromlist=["simulate"]).simulate(1, duration_scale=0.05)
    tracker = sim.scene.trackers[1]
    pose = TrackerPose.of(tracker)
    points = rng.normal([3.0, 1.0, 0.5], 0.5, (20, 3))
    velocity = rng.normal(0.0, 0.6, (20, 3))
    readings = np.column_stack(reading_from_point(to_tracker(points, pose.rotation, pose.position)))
    u = timing_directions(tracker, readings, velocity)
    dt = 1e-6
    ahead = np.column_stack(reading_from_point(to_tracker(points + velocity * dt, pose.rotation, pose.position)))
    expected = (ahead - readings) / dt
    assert np.allclose(u, expected, rtol=1e-4, atol=1e-9)


def test_a_noise_model_at_the_scenes_sigmas_reproduces_the_scenes_covariances():
    log, scene = lt.read("datasets/cube/log.csv", "datasets/cube/scene.toml")
    log = log.select(np.arange(200))
    t = scene.trackers[0]
    model = NoiseModel({"T1": TrackerNoise(tuple(t.measurement_sigmas))})
    cov = model.reading_covariances(log, scene, np.zeros((len(log), 3)))
    assert np.allclose(cov, np.diag(t.measurement_sigmas ** 2)[None], rtol=1e-12, atol=0)


def test_parameters_round_trip_into_a_noise_model():
    _, scene = lt.read("datasets/cube/log.csv", "datasets/cube/scene.toml")
    parameters = lt.ParameterSet((lt.ParameterEstimate("T1.sigma_range_m", 2e-5, 1e-7),
                                  lt.ParameterEstimate("T1.sigma_time_s", 3e-4, 1e-5),
                                  lt.ParameterEstimate("T1.noise_dof", 5.0),
                                  lt.ParameterEstimate("motion.psd.ct", 2.0, 0.1)))
    model = noise_model_from_parameters(parameters, scene)
    noise = model.trackers["T1"]
    assert noise.floor[0] == 2e-5 and noise.floor[1] == scene.trackers[0].sigma_azimuth_rad
    assert noise.sigma_time_s == 3e-4 and model.dof == 5.0 and model.psd == {"ct": 2.0}


@pytest.fixture(scope="module")
def scaled_estimate():
    from lt_graph.sim import cube
    from lt_graph.sim.noise import ReadingNoiseTruth

    truth = ReadingNoiseTruth(scale=(2.5, 0.4, 1.3))
    sim = cube.simulate(5, readings=6000, noise=truth)
    result = lt.smooth(sim.log, sim.scene, noise="estimate", options=SmootherOptions(progress=False))
    return sim, result


def test_sigmas_estimated_from_a_log_whose_noise_is_not_the_scenes(scaled_estimate):
    # noise 2.5x / 0.4x / 1.3x what the scene states: each estimate within 4 of its own sigmas of the truth
    sim, result = scaled_estimate
    truth = {p.name: p.value for p in sim.truth_parameters.parameters}
    for name in ("T1.sigma_range_m", "T1.sigma_azimuth_rad", "T1.sigma_zenith_rad"):
        est = result.parameters[name]
        assert est.sigma is not None and 0 < est.sigma < 0.05 * est.value
        assert abs(est.value - truth[name]) < 4 * est.sigma, (name, est.value, truth[name], est.sigma)


def test_the_estimate_goes_to_parameters_json_and_the_report(scaled_estimate, tmp_path):
    _, result = scaled_estimate
    result.write(tmp_path, held_out=False)
    document = json.loads((tmp_path / "parameters.json").read_text())
    names = {p["name"]: p for p in document["parameters"]}
    for name in ("T1.sigma_range_m", "T1.sigma_azimuth_rad", "T1.sigma_zenith_rad"):
        assert names[name]["sigma"] is not None and names[name]["sigma"] > 0
    timing = names["T1.sigma_time_s"]  # a sigma, or null with the reason (an estimate on its bound)
    assert (timing["sigma"] is not None and timing["sigma"] > 0) or "bound" in timing["reason"]
    assert any(n.startswith("motion.psd.") for n in names)
    assert "noise estimated from the log" in (tmp_path / "report.html").read_text()
    from lt_graph.io.parameters import read_parameters

    again = noise_model_from_parameters(read_parameters(tmp_path / "parameters.json"), result.scene)
    assert np.allclose(again.trackers["T1"].floor, result.noise_estimate.model.trackers["T1"].floor, rtol=1e-12)


@pytest.mark.parametrize("dof", [None, 4.0])
def test_the_fits_likelihood_is_scipys_multivariate_normal_and_t(dof):
    from scipy import stats

    from lt_graph.graph.noise_estimation import ReadingStatistics, _per_reading_nll

    rng = np.random.default_rng(1)
    n = 300
    present = rng.random((n, 3)) > 0.2
    e = np.where(present, rng.normal(size=(n, 3)) * 1e-5, 0.0)
    s = ReadingStatistics("T1", "spherical", e, present, np.zeros((n, 3, 3)), rng.uniform(2, 8, n),
                          rng.normal(size=(n, 3)) * 0.3)
    noise = TrackerNoise((1e-5, 2e-5, 1.5e-5), (1e-6, 0.0, 0.0), 3e-5, correlation=(0.6, -0.3, 0.2))
    cov = noise.covariances(s.distance, s.direction)
    sigma = noise.sigmas(s.distance)
    timing = 3e-5 ** 2 * s.direction[0, 0] * s.direction[0, 1]
    assert cov[0, 0, 1] == pytest.approx(0.6 * sigma[0, 0] * sigma[0, 1] + timing, rel=1e-12)
    got = _per_reading_nll(s, e, noise, dof)
    for i in range(n):
        idx = np.flatnonzero(present[i])
        if not len(idx):
            assert got[i] == 0.0
            continue
        c, x = cov[i][np.ix_(idx, idx)], e[i, idx]
        law = stats.multivariate_normal(np.zeros(len(idx)), c) if dof is None else \
            stats.multivariate_t(np.zeros(len(idx)), c, df=dof)
        assert got[i] == pytest.approx(-law.logpdf(x), abs=1e-9)


def test_the_correlations_parametrisation_is_positive_definite_and_inverts():
    from lt_graph.graph.noise_estimation import correlations_of, partial_correlations_of

    rng = np.random.default_rng(8)
    for z in rng.uniform(-3.5, 3.5, (200, 3)):  # inside the fit's bounds (|partial correlation| <= 0.999)
        r = correlations_of(z)
        c = TrackerNoise((1.0, 1.0, 1.0), correlation=r).correlation_matrix()
        assert np.linalg.eigvalsh(c).min() > 0
        np.testing.assert_allclose(partial_correlations_of(r), z, atol=1e-7)


def _correlated_cartesian_log(tmp_path, n=3000, rate=200.0, seed=1):
    """A Cartesian tracker's log in a frame that is not the instrument's: its noise an ellipsoid 3 um along
    the beam, 15 and 18 um across it (x-y correlation 0.91), on a slow circle."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    path = np.column_stack([2.0 + 0.05 * np.sin(0.7 * t), -2.5 + 0.05 * np.cos(0.7 * t), -0.3 + 0.002 * t])
    beam = np.array([1.0, -1.0, -0.1]) / np.linalg.norm([1.0, -1.0, -0.1])
    across = np.cross(beam, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    axes = np.column_stack([beam, across, np.cross(beam, across)])
    cov = axes @ np.diag(np.square([3e-6, 15e-6, 18e-6])) @ axes.T
    z = path + rng.multivariate_normal(np.zeros(3), cov, n)
    rows = "\n".join(f"{ti:.6f},T1,,{x:.9f},{y:.9f},{w:.9f}" for ti, (x, y, w) in zip(t, z))
    (tmp_path / "log.csv").write_text("# lt-graph log v1\ntime_s,tracker,point,x_m,y_m,z_m\n" + rows + "\n")
    (tmp_path / "scene.toml").write_text(
        'format = "lt-graph scene v1"\n[[trackers]]\nid = "T1"\nmodel = "cartesian"\nreference = true\n'
        "position_m = [0.0, 0.0, 0.0]\nrotation_rpy_deg = [0.0, 0.0, 0.0]\n"
        "sigma_x_m = 2e-5\nsigma_y_m = 2e-5\nsigma_z_m = 2e-5\n"
        '[motion]\nmodels = ["cv", "ca", "ct"]\npsd = { cv = 0.0001, ca = 10.0, ct = 0.01 }\n'
        "transition = [[0.98, 0.01, 0.01], [0.01, 0.98, 0.01], [0.01, 0.01, 0.98]]\n")
    return cov


def test_a_cartesian_trackers_correlations_are_estimated_with_their_sigmas(tmp_path):
    # the true correlations (0.910, 0.080, -0.080) within 4 of their own sigmas, and written to parameters.json
    cov = _correlated_cartesian_log(tmp_path)
    sd = np.sqrt(np.diag(cov))
    truth = cov / np.outer(sd, sd)
    log, scene = lt.read(tmp_path / "log.csv", tmp_path / "scene.toml")
    result = lt.smooth(log, scene, noise="estimate", options=SmootherOptions(progress=False))
    for (a, b), name in zip(((0, 1), (0, 2), (1, 2)), ("x_y", "x_z", "y_z")):
        est = result.parameters[f"T1.correlation_{name}"]
        assert est.sigma is not None and 0 < est.sigma < 0.1
        assert abs(est.value - truth[a, b]) < 4 * est.sigma, (name, est.value, truth[a, b], est.sigma)
    for c, name in enumerate("xyz"):
        est = result.parameters[f"T1.sigma_{name}_m"]
        assert abs(est.value - sd[c]) < 4 * est.sigma, (name, est.value, sd[c], est.sigma)
    result.write(tmp_path / "out", held_out=False)
    from lt_graph.io.parameters import read_parameters

    again = noise_model_from_parameters(read_parameters(tmp_path / "out" / "parameters.json"), scene)
    np.testing.assert_allclose(again.trackers["T1"].correlation, result.noise_estimate.model.trackers["T1"].correlation,
                               rtol=1e-12)


def test_a_held_out_refit_that_puts_a_component_on_its_floor_is_named():
    # the guard of the held-out refinement: a component the refit drives from above its floor onto it
    from lt_graph.graph.noise_estimation import ReadingStatistics, _collapsed, _Layout

    layout = _Layout(np.full(3, 1e-5), False, False, np.zeros(3), 1.0, 1e-4)  # floors: 1e-3 of 1e-5 m
    stats = [ReadingStatistics("T1", "cartesian", np.zeros((1, 3)), np.ones((1, 3), bool), np.zeros((1, 3, 3)),
                               np.ones(1), np.zeros((1, 3)))]
    before = {"T1": TrackerNoise((1e-6, 1e-6, 1e-6))}
    assert _collapsed(before, {"T1": TrackerNoise((1e-8, 2e-6, 1e-8))}, {"T1": layout}, stats) == \
        ["T1.sigma_x_m", "T1.sigma_z_m"]
    assert _collapsed(before, {"T1": TrackerNoise((5e-7, 2e-6, 1e-7))}, {"T1": layout}, stats) == []
    already = {"T1": TrackerNoise((1e-8, 1e-6, 1e-6))}  # on the floor before: nothing the refit did
    assert _collapsed(already, {"T1": TrackerNoise((1e-8, 1e-6, 1e-6))}, {"T1": layout}, stats) == []


def test_a_readings_leverage_is_over_its_state_and_the_latency_together():
    # J P J^T of the in-sample redundancies against the dense inverse of the whole information matrix, on a
    # moving stretch of the cube whose latency is an unknown (strongly anti-correlated with the path)
    from lt_graph.graph.arrow import joint_marginals
    from lt_graph.graph.noise_estimation import reading_statistics
    from lt_graph.graph.smoother import smooth

    log, scene = lt.read("datasets/cube/log.csv", "datasets/cube/scene.toml")
    log = log.select((log.time_s > 3.2) & (log.time_s < 3.35))
    model = NoiseModel({"T1": TrackerNoise(tuple(scene.trackers[0].measurement_sigmas))})
    result = smooth(log, scene, SmootherOptions(progress=False, noise=model, marginals=False))
    problem, values = result.model._problem, result.solves[-1].values
    raw, _ = problem.linearize(values)
    n, s = raw.chain_diagonal.shape[:2]
    b = raw.border.shape[0]
    assert b == 1 and len(raw.point_diagonal) == 0  # the latency alone
    h = np.zeros((n * s + b, n * s + b))
    for k in range(n):
        h[k * s:(k + 1) * s, k * s:(k + 1) * s] = raw.chain_diagonal[k]
        h[k * s:(k + 1) * s, n * s:] = raw.chain_border[k]
        h[n * s:, k * s:(k + 1) * s] = raw.chain_border[k].T
        if k + 1 < n:
            h[k * s:(k + 1) * s, (k + 1) * s:(k + 2) * s] = raw.chain_next[k]
            h[(k + 1) * s:(k + 2) * s, k * s:(k + 1) * s] = raw.chain_next[k].T
    h[n * s:, n * s:] = raw.border
    inverse = np.linalg.inv(h)

    system, _ = problem.linearize_factored(values, 0.0)
    chain, _, points, border = joint_marginals(system)
    chain_cross, point_cross = system.border_cross_covariances(np.arange(s), border)
    stats = reading_statistics(problem, values, chain, points, border, chain_cross, point_cross)[0]
    group = problem.groups[0]
    out = problem.evaluate(group, values)
    column = problem._columns(group)[6]  # the latency's
    for i in (0, len(group.rows) // 2, len(group.rows) - 1):
        k = group.target[i]
        jac = np.zeros((3, n * s + b))
        jac[:, k * s:(k + 1) * s] = out["target_jacobian"][i]
        jac[:, n * s + column] = out["border_jacobian"][i][:, 6]
        expected = jac @ inverse @ jac.T
        row = int(np.flatnonzero(np.concatenate([g.rows for g in problem.groups]) == group.rows[i])[0])
        # the dense inverse of this ill-conditioned H keeps about six digits of its largest entries
        np.testing.assert_allclose(stats.leverage[row], expected, rtol=0, atol=1e-5 * np.abs(expected).max())
    # and without the latency's terms the leverage is another (the test tells the two apart)
    alone = reading_statistics(problem, values, chain, points)[0]
    assert np.max(np.abs(alone.leverage - stats.leverage)) > 1e-3 * np.max(np.abs(stats.leverage))


def test_the_motion_density_estimated_from_a_target_with_white_jerk_is_the_truth():
    """A target at rest that moves by white jerk of 1e-3 m^2/s^5 (lt_graph.sim.process_noise, the CA model's own
    process noise), read at 1 kHz for 2.8 s, smoothed with CA from a guess ten times too large: Förstner's
    update lands within 4 of its own sigmas of the truth.  Gaussian motion: the Student-t's shape is fitted on
    redundancy-deflated distances, which a dense log's prior-fixed process rows make look heavy-tailed
    (docs/noise.md, A Student-t process noise)."""
    import dataclasses

    from lt_graph.graph.noise_estimation import estimate_noise
    from lt_graph.sim import cube
    from lt_graph.sim.process_noise import WhiteJerkMotion

    sim = cube.simulate(2, duration_scale=0.08, motion=WhiteJerkMotion(1e-3, corner_hz=0.0))
    assert set(sim.truth.mode) == {"cv"}  # the commanded path stands still: all motion is the white jerk
    motion = dataclasses.replace(sim.scene.motion, models=("ca",), psd={"ca": 1e-2}, transition=((1.0,),))
    estimate = estimate_noise(sim.log, dataclasses.replace(sim.scene, motion=motion),
                              SmootherOptions(progress=False), motion_dof=None)
    psd = next(p for p in estimate.parameters if p.name == "motion.psd.ca")
    assert 0 < psd.sigma < 0.25 * psd.value
    assert abs(psd.value - 1e-3) < 4 * psd.sigma, (psd.value, psd.sigma)
