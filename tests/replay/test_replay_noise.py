"""``replay --noise-from`` and ``lt.Replay(noise=...)`` with a noise estimate's Student-t shapes and speed scales
(:mod:`lt_graph.replay.batched_window`, :class:`lt_graph.replay.model.ReplayModel`): against the batch smoother with
the same noise model and the IMM's modes, and against the replay without them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import lt_graph as lt
from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.io.path import read_path
from lt_graph.replay import ReplayOptions, replay

QUIET = ReplayOptions(progress=False)


def _z(path, reference) -> np.ndarray:
    """Each epoch's position difference from ``reference`` in ``reference``'s sigmas (Mahalanobis)."""
    d = path.position_m - reference.position_m
    return np.sqrt(np.einsum("ni,ni->n", d, np.linalg.solve(reference.covariance_m2, d[:, :, None])[:, :, 0]))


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


def test_the_replay_takes_the_speed_scales_and_the_student_t_process_noise_of_a_noise_estimate(standing_start_cube,
                                                                                               tmp_path):
    """``replay --noise-from`` with speed-scheduled densities (``motion.speed_scale.*``) and a Student-t process noise
    (``motion.dof``): each interval's density scaled by its speed class and its t weight, reweighted at every update
    it spends in the window once its epochs are solved (a new epoch's class from the front end's speed).  At rest
    (the cube's first 2.9 s) the window's path and sigmas are the batch smoother's with the same noise model and
    modes, and the window's without them is 1.34x off (the first version left both out).  At the manoeuvres the
    two differ (up to 12 sigma at the corner at 4.05 s: the window's newest intervals take the front end's speed
    classes, the batch smoother's all take its smoothed ones; with the speed scales alone the window is the nearer
    of the two to the truth there, RMSE 11.8 against 15.5 um over the run; measured at 1db8a27), not in their
    sigmas' level."""
    folder, sim = standing_start_cube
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


def test_the_replay_takes_the_student_t_readings_of_a_noise_estimate(standing_start_cube, tmp_path):
    """``replay --noise-from`` with Student-t readings (``T1.noise_dof``): the batched window solves them by their
    reweighting and takes its marginals (and its marginal prior's curvature) at their expected information, the
    ISAM2 window takes them as a Gaussian at that information.  Both windows' sigmas are the batch smoother's with
    the same noise model, the batched window's path too (the ISAM2 window's is a Gaussian's estimate, within a
    sigma), and the window's without the t, at the t's scale, about ``sqrt((nu + 3) / (nu + 5))`` below.  (With the
    marginal prior at the weights' information the epochs after each leave were up to 8 % low.)  Compared at rest,
    the cube's first 3 s: with the IMM's modes the batch smoother's own t reweighting loses the later onsets (0.5 mm
    errors against 0.07 mm for the Gaussian), which is its matter, not the window's."""
    folder, sim = standing_start_cube
    runs, batch = _noise_runs(folder, sim, tmp_path, {"T1.noise_dof": 5.0}, ("batched", "isam2"))
    rest = batch.time_s < batch.time_s[0] + 3.0
    batched, isam2 = runs["with_batched"], runs["with_isam2"]
    assert _z(batched, batch)[rest].max() < 0.02  # measured 0.0055
    np.testing.assert_allclose((batched.sigma_m / batch.sigma_m)[rest], 1.0, atol=5e-3)  # measured 0.9990-1.0001
    assert _z(isam2, batch)[rest].max() < 2.0  # measured 0.93
    np.testing.assert_allclose((isam2.sigma_m / batch.sigma_m)[rest], 1.0, atol=5e-3)  # measured 0.9989-1.0000
    without = np.median((runs["without_batched"].sigma_m / batch.sigma_m)[rest])
    assert 0.85 < without < 0.95  # measured 0.920 (sqrt(8 / 10) = 0.894 for the readings' share alone)


def test_the_in_memory_replay_takes_a_noise_estimate_as_the_file_replay(standing_start_cube, tmp_path):
    """``lt.Replay(scene, noise=...)`` (a ``parameters.json`` path or its :class:`NoiseModel`) is ``replay
    --noise-from``: the same epochs and sigmas; a file without a noise estimate is an InputError."""
    from lt_graph.io.parameters import ParameterSet, read_parameters, write_parameters
    from lt_graph.models.noise import noise_model_from_parameters

    folder, sim = standing_start_cube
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
