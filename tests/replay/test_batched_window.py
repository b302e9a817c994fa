"""The replay's batched window (:mod:`lt_graph.replay.batched_window`): its algebra, and its paths against the batch
smoother and the ISAM2 window.

* The marginal prior is the exact Schur complement: after the oldest epochs leave, the Gauss-Newton step of the rest
  at the same point equals the whole window's step, and so do their marginals (1e-9 of a sigma).
* The compiled marginals of the leaving epochs equal :meth:`ArrowSystem.marginals`.
* On 5.5 s of the cube (lag 0.3 s) the replay's path equals the batch smoother's with the same (IMM) modes: measured
  at most 0.026 of a sigma per epoch (Mahalanobis) and 0.006 rms, sigmas within 0.13 %, the latency to 1e-4 sigma
  (the lag costs nothing measurable here); the ISAM2 window's path is within 0.67 sigma of the batched one's
  (0.04 rms; it is as far from the batch smoother's).
* Three trackers on their own clocks, the second and third trackers' poses and latencies estimated (8 s, lag 0.5 s):
  the unknowns equal the batch smoother's to 1e-4 sigma (measured), the path within 0.10 sigma per epoch.
"""

from __future__ import annotations

import copy
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import lt_graph as lt
from lt_graph.graph.arrow import ArrowSystem
from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.io.inputs import read_inputs
from lt_graph.io.path import read_path
from lt_graph.replay import ReplayOptions, replay
from lt_graph.replay.batched_run import BatchedRun
from lt_graph.replay.batched_window import _POSITION, _leaving_marginals
from lt_graph.replay.run import _Run, run_class
from lt_graph.replay.stream import Survey
from lt_graph.sim import cube, write_simulation

QUIET = ReplayOptions(progress=False)
ROOT = Path(__file__).resolve().parents[2]


def _z(path, reference) -> np.ndarray:
    """Each epoch's position difference from ``reference`` in ``reference``'s sigmas (Mahalanobis)."""
    d = path.position_m - reference.position_m
    return np.sqrt(np.einsum("ni,ni->n", d, np.linalg.solve(reference.covariance_m2, d[:, :, None])[:, :, 0]))


@pytest.fixture(scope="module")
def short_cube(tmp_path_factory):
    out = tmp_path_factory.mktemp("cube")
    sim = cube.simulate(seed=3, duration_scale=5.5 / cube.cube_trajectory().duration)
    write_simulation(out, sim)
    return out, sim


def _window(sim, rows: int):
    """A batched window after ``rows`` rows pushed (lag 0.3 s), its last factorisation current."""
    online = lt.Replay(sim.scene, lag_s=0.3)
    online.push(sim.log.select(slice(0, rows)))
    assert isinstance(online._run, BatchedRun)
    window = online._run.smoother
    window.update()
    return window


def _at(window, point, border):
    """The window's factorisation and step at ``point`` (kept as its last, for :meth:`leave`)."""
    window.states, window.border = point.copy(), border
    lam, (system, y, step, border_step) = window._factorised()
    window._last = (system, y, point.copy(), border, lam)
    return step.copy(), border_step.copy(), window.border_covariance()


def test_the_marginal_prior_is_the_exact_schur_complement(short_cube):
    _, sim = short_cube
    window, full = _window(sim, 4200), _window(sim, 4200)  # moving (the target stands still for 3 s)
    n, m = window.size, 100
    assert n > 2 * m
    _, _, point, border, _ = window._last
    step, border_step, full_covariance = _at(full, point, border)
    _, whole = full.leave(n)  # every epoch's marginal, nothing marginalised
    window.leave(m)
    # the rest at the same point: one step with the marginal prior must be the whole window's step
    rest_step, rest_border, rest_covariance = _at(window, point[m:], border)
    sigma = np.sqrt(np.einsum("nii->ni", whole[m:]))
    np.testing.assert_allclose(rest_step[:, _POSITION] / sigma, step[m:, _POSITION] / sigma, atol=1e-9)
    np.testing.assert_allclose(rest_border, border_step, atol=1e-9 * np.sqrt(np.diag(full_covariance)).max())
    np.testing.assert_allclose(rest_covariance, full_covariance, rtol=1e-8)
    _, rest = window.leave(window.size)
    np.testing.assert_allclose(rest, whole[m:], rtol=1e-8, atol=0)


def test_the_leaving_marginals_are_the_arrow_systems():
    rng = np.random.default_rng(4)
    n, s, nb = 40, 10, 7
    # a random block-tridiagonal chain with a border, factorised by ArrowSystem.solve
    def make():
        a = rng.normal(size=(n, s, s))
        d = np.einsum("nij,nkj->nik", a, a) + 5 * np.eye(s)
        e = 0.3 * rng.normal(size=(n - 1, s, s))
        b = 0.2 * rng.normal(size=(n, s, nb))
        return d, e, b
    d, e, b = make()
    c = 50 * np.eye(nb)
    system = ArrowSystem(d.copy(), e.copy(), b.copy(), rng.normal(size=(n, s)), np.zeros((0, 3, 3)),
                         np.zeros((0, 3, nb)), np.zeros((0, 3)), c.copy(), rng.normal(size=nb))
    other = copy.deepcopy(system)
    chain, _, border = system.marginals(_POSITION)
    other._eliminate(0.0)  # (factorised in place, as the window's fused pass leaves it)
    out = np.empty((12, 3, 3))
    _leaving_marginals(other.chain_diagonal, other.chain_next, other.chain_border, border, 12, _POSITION, out)
    np.testing.assert_allclose(out, chain[:12], rtol=1e-12, atol=1e-15)


@pytest.fixture(scope="module")
def cube_runs(short_cube, tmp_path_factory):
    folder, sim = short_cube
    out = tmp_path_factory.mktemp("runs")
    batched = replay(folder / "log.csv", folder / "scene.toml", 0.3, out / "batched", options=QUIET)
    isam2 = replay(folder / "log.csv", folder / "scene.toml", 0.3, out / "isam2", options=replace(QUIET, engine="isam2"))
    batch = smooth(sim.log, sim.scene, SmootherOptions(progress=False, strategy="imm"))
    return batched, isam2, batch


def test_the_batched_replay_is_the_batch_smoother_with_a_lag(cube_runs):
    batched, _, batch = cube_runs
    path = read_path(batched.path)
    np.testing.assert_array_equal(path.time_s, np.round(batch.path.time_s, 7))
    z = _z(path, batch.path)
    assert z.max() < 0.1 and np.sqrt(np.mean(z**2)) < 0.02  # measured 0.026, 0.006
    np.testing.assert_allclose(path.sigma_m, batch.path.sigma_m, rtol=0.005)  # measured 0.13 %
    latency, reference = batched.parameters["T1.latency_s"], batch.parameters["T1.latency_s"]
    assert abs(latency.value - reference.value) < 0.01 * reference.sigma  # measured < 1e-4
    assert latency.sigma == pytest.approx(reference.sigma, rel=0.01)


def test_the_batched_and_isam2_windows_agree(cube_runs):
    batched, isam2, _ = cube_runs
    new, old = read_path(batched.path), read_path(isam2.path)
    np.testing.assert_array_equal(new.time_s, old.time_s)
    z = _z(new, old)
    # measured 0.67 max and 0.04 rms, sigmas within 4.6 %: the ISAM2 window is the one off (it relinearises only the
    # previous batch's states; against the batch smoother it is 0.61 max, 0.04 rms, sigmas 4.5 % low)
    assert z.max() < 1.0 and np.sqrt(np.mean(z**2)) < 0.1
    np.testing.assert_allclose(new.sigma_m, old.sigma_m, rtol=0.08)


def test_three_trackers_on_their_own_clocks_estimate_the_poses_as_the_batch_smoother(tmp_path):
    from bench.replay import _three_trackers

    folder = _three_trackers(tmp_path / "three", 8.0, True)
    summary = replay(folder / "log.csv", folder / "scene.toml", 0.5, tmp_path / "out", options=QUIET)
    inputs = read_inputs(folder / "log.csv", folder / "scene.toml")
    batch = smooth(inputs.log, inputs.scene, SmootherOptions(progress=False, strategy="imm"))
    assert summary.settled_s is not None
    for p in batch.parameters.parameters:
        online = summary.parameters[p.name]
        z = (np.atleast_1d(online.value) - np.atleast_1d(p.value)) / np.atleast_1d(p.sigma)
        assert np.abs(z).max() < 0.01, p.name  # measured 1e-4 (the ISAM2 window: 0.09)
        np.testing.assert_allclose(online.sigma, p.sigma, rtol=1e-3)
    path = read_path(summary.path)
    z = _z(path, batch.path)
    assert z.max() < 0.25 and np.sqrt(np.mean(z**2)) < 0.15  # measured 0.10, 0.074 (the ISAM2 window: 0.35, 0.084)
    np.testing.assert_allclose(path.sigma_m, batch.path.sigma_m, rtol=0.01)  # measured 0.3 %


def test_the_isam2_window_takes_what_the_batched_one_does_not():
    sim = cube.simulate(seed=1, duration_scale=0.01)
    survey = Survey(10, 0.0, 1.0, (0,), 10, 0, (0,), True)
    assert run_class(sim.scene, survey, QUIET) is BatchedRun
    assert run_class(sim.scene, survey, replace(QUIET, engine="isam2")) is _Run
    assert run_class(sim.scene, replace(survey, static_rows=3), QUIET) is _Run  # static points
    with pytest.raises(ValueError, match="engine"):
        run_class(sim.scene, survey, replace(QUIET, engine="gpu"))
    for engine, kind in (("isam2", _Run), ("batched", BatchedRun)):
        online = lt.Replay(sim.scene, lag_s=0.05, engine=engine)
        emitted = len(online.push(sim.log).time_s)
        assert type(online._run) is kind
        assert emitted + len(online.close().time_s) == len(sim.log)


def test_the_replay_takes_the_time_stamp_term_of_a_noise_estimate(short_cube, tmp_path):
    """``replay --noise-from`` with a ``T1.sigma_time_s`` (Ulrich eq. 20-21, ``sigma_time * v`` along the target's
    velocity): both windows' sigmas equal the batch smoother's with the same noise model (the window takes the
    front end's velocity, the batch smoother the smoothed one), and at speed they are well above those without the
    term (so the comparison can tell the two apart).  (The first version took the velocity from the wrong rows of
    the interleaved state, ``[x, vx, ax, y, ...]``: sigmas 0.6-5.8x the batch smoother's.)"""
    from lt_graph.io.parameters import ParameterSet, write_parameters
    from lt_graph.models.noise import noise_model_from_parameters
    from lt_graph.types import ParameterEstimate

    folder, sim = short_cube
    sigmas = sim.scene.tracker("T1").measurement_sigmas
    names = ("T1.sigma_range_m", "T1.sigma_azimuth_rad", "T1.sigma_zenith_rad")
    estimate = [ParameterEstimate(n, float(s), None) for n, s in zip(names, sigmas)]
    paths = {}
    for label, extra in (("timed", [ParameterEstimate("T1.sigma_time_s", 2e-4, None)]), ("plain", [])):
        write_parameters(tmp_path / f"{label}.json", ParameterSet(estimate + extra, None, 0))
        paths[label] = tmp_path / f"{label}.json"
    timed = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path / "timed", options=QUIET,
                   noise_from=paths["timed"])
    timed_isam2 = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path / "timed_isam2",
                         options=replace(QUIET, engine="isam2"), noise_from=paths["timed"])
    plain = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path / "plain", options=QUIET,
                   noise_from=paths["plain"])
    from lt_graph.io.parameters import read_parameters

    model = noise_model_from_parameters(read_parameters(paths["timed"]), sim.scene)
    assert model.trackers["T1"].sigma_time_s == 2e-4
    batch = smooth(sim.log, sim.scene, SmootherOptions(progress=False, strategy="imm", noise=model))
    new, old, none = read_path(timed.path), read_path(timed_isam2.path), read_path(plain.path)
    moving = np.linalg.norm(batch.path.velocity_m_s, axis=1) > 0.1
    assert moving.sum() > 500
    ratio = new.sigma_m[moving] / batch.path.sigma_m[moving]
    assert np.all(np.abs(ratio - 1.0) < 0.02), (ratio.min(), ratio.max())  # measured 0.994-1.008
    np.testing.assert_allclose(old.sigma_m[moving], new.sigma_m[moving], rtol=0.02)  # measured 0.7 %
    # along a 0.5 m/s path 2e-4 s is 100 um of reading noise: the path's sigma grows by far more than 2 %
    assert np.median(new.sigma_m[moving] / none.sigma_m[moving]) > 1.2


def _noise_file(path, sim, extra):
    """A ``parameters.json`` of a noise estimate: the scene's sigmas and densities, plus ``extra`` (name: value)."""
    from lt_graph.io.parameters import ParameterSet, write_parameters
    from lt_graph.types import ParameterEstimate

    sigmas = sim.scene.tracker("T1").measurement_sigmas
    names = ("T1.sigma_range_m", "T1.sigma_azimuth_rad", "T1.sigma_zenith_rad")
    estimate = [ParameterEstimate(n, float(s), None) for n, s in zip(names, sigmas)]
    estimate += [ParameterEstimate(f"motion.psd.{m}", float(q), None) for m, q in sim.scene.motion.psd.items()]
    estimate += [ParameterEstimate(n, float(v), None) for n, v in extra.items()]
    write_parameters(path, ParameterSet(estimate, None, 0))
    return path


SPEED_SCALES = {"motion.speed_scale.below_1mm_s": 0.25, "motion.speed_scale.1_10mm_s": 0.5,
                "motion.speed_scale.10_100mm_s": 1.0, "motion.speed_scale.above_100mm_s": 3.0}


def _noise_runs(folder, sim, tmp_path, extra, engines):
    """The replay (lag 0.3 s) with a noise file of ``extra`` on each engine, the one without, and the batch smoother
    with the same noise model and the IMM's modes (the replay's: it has no Viterbi pass)."""
    from lt_graph.io.parameters import read_parameters
    from lt_graph.models.noise import noise_model_from_parameters

    files = {"with": _noise_file(tmp_path / "with.json", sim, extra),
             "without": _noise_file(tmp_path / "without.json", sim, {})}
    runs = {}
    for label, engine in [("with", e) for e in engines] + [("without", "batched")]:
        summary = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path / f"{label}_{engine}",
                         options=replace(QUIET, engine=engine), noise_from=files[label])
        runs[f"{label}_{engine}"] = read_path(summary.path)
    model = noise_model_from_parameters(read_parameters(files["with"]), sim.scene)
    batch = smooth(sim.log, sim.scene, SmootherOptions(progress=False, strategy="imm", noise=model)).path
    return runs, batch


def test_the_replay_takes_the_speed_scales_and_the_student_t_process_noise_of_a_noise_estimate(short_cube, tmp_path):
    """``replay --noise-from`` with speed-scheduled densities (``motion.speed_scale.*``) and a Student-t process noise
    (``motion.dof``): each interval's density scaled by its speed class and its t weight, reweighted at every update
    it spends in the window once its epochs are solved (a new epoch's class from the front end's speed).  At rest
    (the cube's first 2.9 s) the window's path and sigmas are the batch smoother's with the same noise model and
    modes, and the window's without them is 1.34x off (the first version left both out).  At the manoeuvres the
    two differ (up to 12 sigma at the corner at 4.05 s: the window's newest intervals take the front end's speed
    classes, the batch smoother's all take its smoothed ones; with the speed scales alone the window is the nearer
    of the two to the truth there, RMSE 11.8 against 15.5 um over the run), not in their sigmas' level."""
    folder, sim = short_cube
    runs, batch = _noise_runs(folder, sim, tmp_path, {"motion.dof": 4.0, **SPEED_SCALES}, ("batched",))
    path = runs["with_batched"]
    np.testing.assert_array_equal(path.time_s, np.round(batch.time_s, 7))
    rest = batch.time_s < batch.time_s[0] + 2.9
    z = _z(path, batch)
    ratio = path.sigma_m / batch.sigma_m
    assert z[rest].max() < 0.05  # measured 0.0037 (rms 3e-4)
    np.testing.assert_allclose(ratio[rest], 1.0, atol=5e-3)  # measured 1e-3 at most
    assert abs(np.median(ratio) - 1.0) < 0.01  # measured 1e-6
    assert np.all(np.abs(np.percentile(ratio, [1, 99]) - 1.0) < 0.15)  # measured 0.977, 1.088
    without = runs["without_batched"].sigma_m / batch.sigma_m
    assert np.median(without[rest]) > 1.2  # measured 1.34


def test_the_replay_takes_the_student_t_readings_of_a_noise_estimate(short_cube, tmp_path):
    """``replay --noise-from`` with Student-t readings (``T1.noise_dof``): the batched window solves them by their
    reweighting and takes its marginals (and its marginal prior's curvature) at their expected information, the
    ISAM2 window takes them as a Gaussian at that information.  Both windows' sigmas are the batch smoother's with
    the same noise model, the batched window's path too (the ISAM2 window's is a Gaussian's estimate, within a
    sigma), and the window's without the t, at the t's scale, about ``sqrt((nu + 3) / (nu + 5))`` below.  (With the
    marginal prior at the weights' information the epochs after each leave were up to 8 % low.)  Compared at rest,
    the cube's first 3 s: with the IMM's modes the batch smoother's own t reweighting loses the later onsets (0.5 mm
    errors against 0.07 mm for the Gaussian), which is its matter, not the window's."""
    folder, sim = short_cube
    runs, batch = _noise_runs(folder, sim, tmp_path, {"T1.noise_dof": 5.0}, ("batched", "isam2"))
    rest = batch.time_s < batch.time_s[0] + 3.0
    batched, isam2 = runs["with_batched"], runs["with_isam2"]
    assert _z(batched, batch)[rest].max() < 0.02  # measured 0.0055
    np.testing.assert_allclose((batched.sigma_m / batch.sigma_m)[rest], 1.0, atol=5e-3)  # measured 0.9990-1.0001
    assert _z(isam2, batch)[rest].max() < 2.0  # measured 0.93
    np.testing.assert_allclose((isam2.sigma_m / batch.sigma_m)[rest], 1.0, atol=5e-3)  # measured 0.9989-1.0000
    without = np.median((runs["without_batched"].sigma_m / batch.sigma_m)[rest])
    assert 0.85 < without < 0.95  # measured 0.920 (sqrt(8 / 10) = 0.894 for the readings' share alone)


def test_the_in_memory_replay_takes_a_noise_estimate_as_the_file_replay(short_cube, tmp_path):
    """``lt.Replay(scene, noise=...)`` (a ``parameters.json`` path or its :class:`NoiseModel`) is ``replay
    --noise-from``: the same epochs and sigmas; a file without a noise estimate is an InputError."""
    from lt_graph.io.parameters import ParameterSet, read_parameters, write_parameters
    from lt_graph.models.noise import noise_model_from_parameters

    folder, sim = short_cube
    file = _noise_file(tmp_path / "noise.json", sim, {"T1.noise_dof": 5.0, "motion.dof": 4.0, **SPEED_SCALES})
    summary = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path / "file", options=QUIET,
                     noise_from=file)
    reference = read_path(summary.path)
    model = noise_model_from_parameters(read_parameters(file), sim.scene)
    for noise in (file, model):
        online = lt.Replay(sim.scene, lag_s=0.3, noise=noise)
        parts = [online.push(sim.log), online.close()]
        sigma = np.concatenate([np.sqrt(np.trace(p.covariance_m2, axis1=1, axis2=2)) for p in parts])
        position = np.concatenate([p.position_m for p in parts])
        np.testing.assert_allclose(sigma, reference.sigma_m, rtol=1e-5)  # (path.csv: 7 digits)
        np.testing.assert_allclose(position, reference.position_m, atol=1e-9)
    write_parameters(tmp_path / "empty.json", ParameterSet([], None, 0))
    with pytest.raises(lt.InputError, match="holds no noise estimate"):
        lt.Replay(sim.scene, lag_s=0.3, noise=tmp_path / "empty.json")
