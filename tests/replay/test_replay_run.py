"""lt-graph replay end to end: agreement with the batch smoother, interruption, input errors, parameters."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gtsam
import numpy as np
import pytest

from lt_graph.errors import InputError
from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.imm.metrics import anees, rmse
from lt_graph.io.log import Log, read_log, write_log
from lt_graph.io.path import read_path
from lt_graph.io.scene import read_scene
from lt_graph.replay import LagSmoother, ReplayOptions, replay
from lt_graph.replay.stream import time_ordered
from lt_graph.sim import write_simulation

QUIET = ReplayOptions(progress=False)
ROOT = Path(__file__).resolve().parents[2]


def test_replay_agrees_with_the_batch_smoother(standing_start_cube, tmp_path):
    folder, sim = standing_start_cube
    summary = replay(folder / "log.csv", folder / "scene.toml", 0.3, tmp_path, options=QUIET)
    path = read_path(summary.path)
    assert summary.epochs == len(path) == len(sim.log) and not summary.interrupted
    np.testing.assert_array_equal(path.time_s, np.round(sim.log.time_s, 7))  # every epoch, once, in order
    batch = smooth(sim.log, sim.scene, SmootherOptions(progress=False, strategy="imm")).path
    replay_rmse, batch_rmse = rmse(path, sim.truth), rmse(batch, sim.truth)
    assert replay_rmse <= 1.5 * batch_rmse  # issue [7/8]: RMSE at most 1.5x the batch's
    assert 1.0 < anees(path, sim.truth).anees < 5.0
    # the same estimate, nearly: the fixed lag sees 0.3 s of the future, the batch all of it
    difference = np.sqrt(np.mean(np.sum((path.position_m - batch.position_m) ** 2, axis=1)))
    assert difference < 0.5 * np.mean(batch.sigma_m)
    np.testing.assert_allclose(path.sigma_m, batch.sigma_m, rtol=0.2)
    latency = json.loads((tmp_path / "parameters.json").read_text())["parameters"][0]
    assert latency["name"] == "T1.latency_s" and abs(latency["value"] - sim.truth_parameters["T1.latency_s"].value) \
        < 3 * latency["sigma"]


def _start(folder: Path, out: Path) -> subprocess.Popen:
    code = ("import sys; from lt_graph.replay import replay, ReplayOptions; "
            f"s = replay({str(folder / 'log.csv')!r}, {str(folder / 'scene.toml')!r}, 0.1, {str(out)!r}, "
            "options=ReplayOptions(progress=False)); print('interrupted' if s.interrupted else 'done')")
    return subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})


def _wait_for_rows(path: Path, process: subprocess.Popen, rows: int, timeout: float = 25.0) -> None:
    start = time.monotonic()
    while time.monotonic() - start < timeout:
        if path.exists() and path.stat().st_size > rows * 170:  # then count: writes are padded to pages
            data = path.read_bytes()
            if sum(1 for line in data.split(b"\n") if line.strip() and not line.startswith(b"#")) > rows + 1:
                return
        if process.poll() is not None:
            pytest.fail(f"replay ended before the interruption: {process.communicate()}")
        time.sleep(0.05)
    pytest.fail("replay wrote no rows in time")


@pytest.mark.parametrize("number", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
def test_an_interrupted_replay_leaves_a_valid_prefix(standing_start_cube, tmp_path, number):
    folder, _ = standing_start_cube
    full = read_path(replay(folder / "log.csv", folder / "scene.toml", 0.1, tmp_path / "full", options=QUIET).path)
    process = _start(folder, tmp_path / "cut")
    path = tmp_path / "cut" / "path.csv"
    _wait_for_rows(path, process, 500)
    process.send_signal(number)
    stdout, stderr = process.communicate(timeout=30)
    if number == signal.SIGTERM:
        assert process.returncode == 0 and stdout.strip() == "interrupted", stderr
        assert b"\n\n" not in path.read_bytes()  # closed normally: compacted
    else:
        assert process.returncode == -signal.SIGKILL
    cut = read_path(path)
    assert 500 <= len(cut) < len(full)
    np.testing.assert_array_equal(cut.time_s, full.time_s[:len(cut)])  # the first epochs, each once, in order
    np.testing.assert_array_equal(cut.position_m, full.position_m[:len(cut)])  # and the very same rows
    np.testing.assert_array_equal(cut.covariance_m2, full.covariance_m2[:len(cut)])


def test_input_errors_come_before_any_output(standing_start_cube, tmp_path):
    folder, _ = standing_start_cube
    with pytest.raises(InputError, match="--lag"):
        replay(folder / "log.csv", folder / "scene.toml", -1.0, tmp_path / "a", options=QUIET)
    lines = (folder / "log.csv").read_text().splitlines()
    lines[-3] = lines[-3].replace("T1", "T9")  # an unknown tracker near the end of the log
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as error:
        replay(bad, folder / "scene.toml", 0.5, tmp_path / "b", options=QUIET)
    assert error.value.line == len(lines) - 2 and "T9" in str(error.value)
    assert not (tmp_path / "b").exists()
    parameters = tmp_path / "parameters.json"
    parameters.write_text(json.dumps({"format": "lt-graph parameters v1",
                                      "parameters": [{"name": "T1.latncy_s", "value": 0.0, "sigma": 1e-6}]}))
    with pytest.raises(InputError, match="did you mean 'T1.latency_s'"):
        replay(folder / "log.csv", folder / "scene.toml", 0.5, tmp_path / "c", parameters, options=QUIET)
    assert not (tmp_path / "c").exists()


def test_parameters_from_a_previous_run_are_priors(standing_start_cube, tmp_path):
    folder, sim = standing_start_cube
    log = sim.log.select(slice(0, 1500))
    write_log(tmp_path / "log.csv", log)
    parameters = tmp_path / "parameters.json"
    parameters.write_text(json.dumps({"format": "lt-graph parameters v1",
                                      "parameters": [{"name": "T1.latency_s", "value": 3e-6, "sigma": 1e-9}]}))
    summary = replay(tmp_path / "log.csv", folder / "scene.toml", 0.2, tmp_path / "out", parameters, options=QUIET)
    latency = summary.parameters["T1.latency_s"]
    assert latency.value == pytest.approx(3e-6, abs=1e-10) and latency.sigma < 1e-9


def test_trackers_logged_one_after_the_other_stream_in_time_order(tmp_path):
    scene = read_scene(ROOT / "datasets" / "twotrackers" / "scene.toml")
    n = 5000
    t1, t2 = np.arange(n) * 1e-3, 0.37e-3 + np.arange(n) * 1.25e-3
    log = Log(np.concatenate([t1, t2]), np.repeat([0, 1], n), ("T1", "T2"),
              range_m=np.concatenate([np.full(n, 4.0), np.full(n, 3.0)]))  # all of T1's rows, then all of T2's
    write_log(tmp_path / "log.csv", log)
    blocks = list(time_ordered(tmp_path / "log.csv", scene, (0, 1), block_rows=700))
    merged = np.concatenate([b.time_s for b in blocks])
    np.testing.assert_array_equal(merged, np.sort(np.round(np.concatenate([t1, t2]), 7)))
    assert max(len(b) for b in blocks) <= 3 * 700  # each reader buffers a block or two, not its whole stream
    lines = np.concatenate([b.line for b in blocks])
    assert sorted(lines.tolist()) == read_log(tmp_path / "log.csv").line.tolist()
    log = Log(log.time_s, log.tracker, log.tracker_ids, range_m=log.range_m, azimuth_rad=np.full(2 * n, 0.1),
              zenith_rad=np.full(2 * n, 1.5))
    write_log(tmp_path / "complete.csv", log)
    from lt_graph.replay.stream import survey

    assert not survey(tmp_path / "complete.csv", scene).time_sorted


def test_a_time_sorted_log_is_surveyed_as_such_and_read_once(tmp_path, monkeypatch):
    import lt_graph.replay.stream as stream

    scene = read_scene(ROOT / "datasets" / "twotrackers" / "scene.toml")
    surveyed = stream.survey(ROOT / "datasets" / "twotrackers" / "log.csv", scene, block_rows=1000)
    assert surveyed.time_sorted and surveyed.trackers == (0, 1)
    readers = []
    monkeypatch.setattr(stream, "_tracker_blocks", lambda *args: readers.append(args) or iter(()))
    blocks = list(stream.time_ordered(ROOT / "datasets" / "twotrackers" / "log.csv", scene, surveyed.trackers,
                                      2000, surveyed.time_sorted))
    assert not readers and sum(len(b) for b in blocks) == surveyed.rows
    merged = np.concatenate([b.time_s for b in blocks])
    assert np.all(np.diff(merged) >= 0)


def _priors(count: int, sigma: float, start_at_prior: bool):
    """``count`` 10-D states, state k with a prior at k (initial value k, or 0), as one update."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    keys = [gtsam.symbol("x", k) for k in range(count)]
    noise = gtsam.noiseModel.Isotropic.Sigma(10, sigma)
    for k, key in enumerate(keys):
        values.insert(key, np.full(10, float(k)) if start_at_prior else np.zeros(10))
        graph.add(gtsam.PriorFactorVector(key, np.full(10, float(k)), noise))
    return graph, values, keys


def test_the_solver_keeps_its_linearization_point():
    smoother = LagSmoother()
    graph, values, keys = _priors(3, 1.0, True)
    smoother.update(graph, values, keys)
    # notes section 1: a held wrapper is what keeps CustomFactor callbacks from copying the window
    assert smoother.isam.getLinearizationPoint() is smoother.linearization_point
    smoother.rebuild()
    assert smoother.isam.getLinearizationPoint() is smoother.linearization_point
    smoother.marginalize(1)
    assert smoother.size == 2
    np.testing.assert_allclose(smoother.estimate(keys[2]), 2.0)


def test_a_cholesky_failure_restarts_in_qr_from_the_linearization_point():
    smoother = LagSmoother()
    graph, values, keys = _priors(4, 0.1, False)
    smoother.update(graph, values, keys)
    before = [smoother.estimate(k) for k in keys]
    smoother._recover()  # what update() does when ISAM2's Cholesky throws "indeterminate"
    assert smoother.settings.factorization == "QR" and smoother.recoveries == 1
    assert smoother.isam.getLinearizationPoint() is smoother.linearization_point
    for key, value in zip(keys, before):
        np.testing.assert_allclose(smoother.estimate(key), value, atol=1e-9)


def test_a_log_of_static_points_only(tmp_path):
    from lt_graph.sim import simulate

    sim = simulate("multibeam", seed=2, points_per_plane=4)
    write_simulation(tmp_path, sim)
    summary = replay(tmp_path / "log.csv", tmp_path / "scene.toml", 0.5, tmp_path / "out", options=QUIET)
    assert summary.epochs == 0 and len(read_path(summary.path)) == 0  # no path, a valid (empty) path.csv
    offset = summary.parameters["T1.range_offset_m"]
    assert abs(offset.value - sim.truth_parameters["T1.range_offset_m"].value) < 3 * offset.sigma
    assert (tmp_path / "out" / "parameters.json").exists()


def test_a_beam_break_restarts_the_front_end(standing_start_cube, tmp_path):
    from lt_graph.sim.faults import Gap, remove_intervals

    folder, sim = standing_start_cube
    log = remove_intervals(sim.log, [Gap("T1", 4.0, 4.6)])  # 0.6 s without readings on the first edge
    write_log(tmp_path / "log.csv", log)
    summary = replay(tmp_path / "log.csv", folder / "scene.toml", 0.3, tmp_path / "out", options=QUIET)
    path = read_path(summary.path)
    np.testing.assert_array_equal(path.time_s, np.round(log.time_s, 7))
    batch = smooth(log, sim.scene, SmootherOptions(progress=False, strategy="imm")).path
    assert rmse(path, sim.truth) <= 1.5 * rmse(batch, sim.truth)
    error = np.linalg.norm(path.position_m - sim.truth.position_at(path.time_s), axis=1)
    assert np.median(error[path.time_s >= 4.7]) < 2e-5  # the IMM started afresh: the path is right again
