"""The replay's warm-up: a tracker pose estimated online agrees with the batch smoother's.

``datasets/twotrackers`` cut at 8 s (3 s standing, then five edges): T2's pose is an unknown
with a 5 mm / 0.2 deg prior.  Before the target moves its rotation is not determined; the
factors marginalised then would keep Jacobians taken 3e-3 rad from the truth.  With the
warm-up nothing leaves the window until T2's pose is settled (measured: at 6.6 s of log time
on the full dataset); then its estimate equals the batch smoother's to 0.01 sigma.  Without
it (``settle_max_s=0``) the ISAM2 window's T2 rotation ends 6.5 sigma from the batch smoother's (measured on this
cut; on the full dataset T2's pose ended 2.3 - 4.8 sigma off its truth); the batched window's does not (7e-4 sigma:
it relinearises the unknowns at every update, only its marginal prior is linear in them).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.io.log import read_log, write_log
from lt_graph.io.scene import read_scene
from lt_graph.replay import ReplayOptions, replay

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "datasets" / "twotrackers"
QUIET = ReplayOptions(progress=False)
POSE = ("T2.position_m", "T2.rotation_rpy_deg")


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    log = read_log(DATA / "log.csv")
    log = log.select(log.time_s < 8.0)
    folder = tmp_path_factory.mktemp("twotrackers")
    write_log(folder / "log.csv", log)
    batch = smooth(log, read_scene(DATA / "scene.toml"), SmootherOptions(progress=False))
    return folder, {p.name: p for p in batch.parameters.parameters}


def _z(online, batch, name) -> np.ndarray:
    """Difference of the replay's estimate from the batch smoother's, in the batch's sigmas."""
    return (np.atleast_1d(online[name].value) - np.atleast_1d(batch[name].value)) / np.atleast_1d(batch[name].sigma)


def test_an_online_pose_agrees_with_the_batch_smoother_after_the_warm_up(short, tmp_path):
    folder, batch = short
    summary = replay(folder / "log.csv", DATA / "scene.toml", 0.5, tmp_path, options=QUIET)
    assert summary.settled_s is not None and 3.0 < summary.settled_s < 7.5  # settled once the target moved
    online = {p.name: p for p in summary.parameters.parameters}
    for name in POSE:
        assert np.abs(_z(online, batch, name)).max() < 0.1, name
        np.testing.assert_allclose(online[name].sigma, batch[name].sigma, rtol=0.02)
    for name in ("T1.latency_s", "T2.latency_s"):  # prior-dominated (99 %): looser
        assert abs(_z(online, batch, name)[0]) < 0.5


def test_without_the_warm_up_the_isam2_windows_pose_is_off_by_sigmas(short, tmp_path):
    folder, batch = short
    summary = replay(folder / "log.csv", DATA / "scene.toml", 0.5, tmp_path,
                     options=replace(QUIET, settle_max_s=0.0, engine="isam2"))
    online = {p.name: p for p in summary.parameters.parameters}
    assert max(np.abs(_z(online, batch, name)).max() for name in POSE) > 1.0


def test_without_the_warm_up_the_batched_windows_pose_is_the_batch_smoothers(short, tmp_path):
    """The batched window relinearises the unknowns at every update; only the marginal prior is linear in them, and
    its gradient follows them (``g + H dz``): factors marginalised before T2's rotation was determined do not hold it
    off (measured 7e-4 sigma; the ISAM2 window, which keeps the unknowns at their linearisation point: 6.5 sigma)."""
    folder, batch = short
    summary = replay(folder / "log.csv", DATA / "scene.toml", 0.5, tmp_path, options=replace(QUIET, settle_max_s=0.0))
    online = {p.name: p for p in summary.parameters.parameters}
    assert summary.settled_s is None
    assert max(np.abs(_z(online, batch, name)).max() for name in POSE) < 0.05


def test_known_poses_need_no_warm_up(tmp_path):
    from lt_graph.sim import cube, write_simulation

    sim = cube.simulate(seed=4, duration_scale=3.5 / cube.cube_trajectory().duration)
    write_simulation(tmp_path / "in", sim)
    summary = replay(tmp_path / "in" / "log.csv", tmp_path / "in" / "scene.toml", 0.2, tmp_path / "out", options=QUIET)
    assert summary.settled_s is None and summary.epochs == len(sim.log)
