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
from lt_graph.sim import cube

QUIET = ReplayOptions(progress=False)
ROOT = Path(__file__).resolve().parents[2]


def _z(path, reference) -> np.ndarray:
    """Each epoch's position difference from ``reference`` in ``reference``'s sigmas (Mahalanobis)."""
    d = path.position_m - reference.position_m
    return np.sqrt(np.einsum("ni,ni->n", d, np.linalg.solve(reference.covariance_m2, d[:, :, None])[:, :, 0]))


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


def test_the_marginal_prior_is_the_exact_schur_complement(standing_start_cube):
    _, sim = standing_start_cube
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
def cube_runs(standing_start_cube, tmp_path_factory):
    folder, sim = standing_start_cube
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


def test_the_replay_takes_the_time_stamp_term_of_a_noise_estimate(standing_start_cube, tmp_path):
    """``replay --noise-from`` with a ``T1.sigma_time_s`` (Ulrich eq. 20-21, ``sigma_time * v`` along the target's
    velocity): both windows' sigmas equal the batch smoother's with the same noise model (the window takes the
    front end's velocity, the batch smoother the smoothed one), and at speed they are well above those without the
    term (so the comparison can tell the two apart).  (The first version took the velocity from the wrong rows of
    the interleaved state, ``[x, vx, ax, y, ...]``: sigmas 0.6-5.8x the batch smoother's.)"""
    from lt_graph.io.parameters import ParameterSet, write_parameters
    from lt_graph.models.noise import noise_model_from_parameters
    from lt_graph.types import ParameterEstimate

    folder, sim = standing_start_cube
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
