"""The replay through beam breaks, with epochs in the gaps (``gap_epoch_s``), against the batch smoother.

The cube run from 3.0 to 6.0 s (moving) with two breaks placed by hand, 0.05 s at 3.5 s and
0.5 s at 4.3 s (a corner stop and a ramp): the replay (lag 0.3 s) writes the batch smoother's
epochs, gap epochs included; its sigma grows inside the breaks as the batch's does, and its
positions agree with the batch's to a fraction of the batch's sigma.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.io.log import write_log
from lt_graph.io.path import read_path
from lt_graph.io.scene import write_scene
from lt_graph.replay import ReplayOptions, replay
from lt_graph.sim import simulate
from lt_graph.sim.faults import Gap, remove_intervals

GAPS = ((3.5, 0.05), (4.3, 0.5))
GAP_EPOCH_S = 0.01


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    sim = simulate("cube", seed=1, duration_scale=0.18)
    log = sim.log.select(sim.log.time_s >= 3.0)
    log = remove_intervals(log, [Gap("T1", a, a + d) for a, d in GAPS])
    folder = tmp_path_factory.mktemp("gaps")
    write_log(folder / "log.csv", log)
    write_scene(folder / "scene.toml", sim.scene)
    smoother = SmootherOptions(progress=False, gap_epoch_s=GAP_EPOCH_S)
    batch = smooth(log, sim.scene, smoother)
    replay(folder / "log.csv", folder / "scene.toml", 0.3, folder / "out",
           options=replace(ReplayOptions(progress=False), smoother=smoother))
    return sim, batch.path, read_path(folder / "out" / "path.csv")


def test_the_replay_has_the_batch_smoothers_epochs_through_the_breaks(runs):
    _, batch, online = runs
    np.testing.assert_allclose(online.time_s, batch.time_s, rtol=0, atol=1e-7)  # path.csv: 7 decimals
    for start, duration in GAPS:
        inside = (online.time_s > start) & (online.time_s < start + duration)
        assert inside.sum() >= int(duration / GAP_EPOCH_S) - 1
        assert np.diff(online.time_s[inside]).max() <= GAP_EPOCH_S + 1e-7


def test_the_sigma_grows_in_the_breaks_and_the_replay_agrees_with_the_batch(runs):
    sim, batch, online = runs
    sigma, batch_sigma = online.sigma_m, batch.sigma_m
    error = np.linalg.norm(online.position_m - sim.truth.position_at(online.time_s), axis=1)
    difference = np.linalg.norm(online.position_m - batch.position_m, axis=1)
    for start, duration in GAPS:
        inside = (online.time_s > start) & (online.time_s < start + duration)
        before = (online.time_s > start - 0.3) & (online.time_s < start - 0.1)
        assert sigma[inside].max() > {0.05: 8, 0.5: 500}[duration] * np.median(sigma[before])
        # measured: 0.51 - 0.64 and 0.24 - 1.06 of the batch's sigma (the replay's interval modes are the IMM's,
        # the batch's the Viterbi's: the intervals next to a break differ), error at most 0.62 and 0.33 sigma,
        # at most 0.15 and 0.17 batch sigmas from the batch's estimate
        ratio = sigma[inside] / batch_sigma[inside]
        assert 0.15 < ratio.min() and ratio.max() < 1.5
        assert np.max(error[inside] / sigma[inside]) < 3.0
        assert np.max(difference[inside] / batch_sigma[inside]) < 1.0
    # everywhere: measured at most 1.10 batch sigmas (2.68 before the replay's modes looked ahead, at 4.25 s: an
    # acceleration starting 40 ms before the 0.5 s break, which the IMM's CV held for a few epochs)
    assert np.max(difference / batch_sigma) < 2.0
