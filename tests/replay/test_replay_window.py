"""The fixed-lag window's arithmetic: update batches on a grid of log time, which epochs leave when."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.io.log import Log, concatenate
from lt_graph.replay.window import MAX_PERIOD_S, MIN_PERIOD_S, Batcher, EpochWindow, update_period


def _log(times, tracker=None) -> Log:
    times = np.asarray(times, float)
    tracker = np.zeros(len(times), np.int32) if tracker is None else np.asarray(tracker, np.int32)
    return Log(times, tracker, ("T1", "T2"), range_m=np.full(len(times), 4.0))


def _blocks(times, size):
    for start in range(0, len(times), size):
        yield _log(times[start:start + size])


def test_update_period_is_a_fifth_of_two_lags_clipped():
    assert update_period(0.5) == pytest.approx(0.2)
    assert update_period(0.1) == pytest.approx(0.04)
    assert update_period(2.0) == pytest.approx(0.8)
    assert update_period(10.0) == MAX_PERIOD_S == 1.0
    assert update_period(0.0) == MIN_PERIOD_S
    assert update_period(0.5, 0.05) == 0.05
    for bad in (-1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError):
            update_period(bad)
    with pytest.raises(ValueError):
        update_period(0.5, 2.0)  # the output must be flushed at least once per second of log time


def test_batches_follow_the_grid_keep_stamps_whole_and_skip_gaps():
    # 1 kHz with pairs of readings at one stamp (two trackers), a gap of 0.35 s, stamps exactly on grid lines
    stamps = np.concatenate([np.arange(0, 300) * 1e-3, 0.65 + np.arange(0, 100) * 1e-3])
    times = np.repeat(stamps, 2)
    batcher = Batcher(0.1)
    batches = []
    for block in _blocks(times, 37):  # blocks that cut stamps and grid cells anywhere
        batches += list(batcher.push(block))
    batches += list(batcher.finish())
    merged = concatenate(batches)
    np.testing.assert_array_equal(merged.time_s, times)  # every row once, in order
    for batch in batches:
        assert len(batch)
        cell = np.floor((batch.time_s - times[0]) / 0.1 + 1e-9)
        assert np.all(cell == cell[0])  # one grid cell per batch: [0.1 k, 0.1 (k + 1))
    starts = [b.time_s[0] for b in batches]
    np.testing.assert_allclose(starts, [0.0, 0.1, 0.2, 0.65, 0.7], atol=1e-12)  # no batch for the empty cells
    ends = [b.time_s[-1] for b in batches]
    np.testing.assert_allclose(ends, [0.099, 0.199, 0.299, 0.699, 0.749], atol=1e-12)


def test_a_stamp_on_a_rounded_grid_line_does_not_stall():
    # (4.3 - 0) / 0.1 = 42.99999999999999 in floating point: the cut must still move past 4.3
    batcher = Batcher(0.1)
    batches = list(batcher.push(_log(np.arange(0, 4400) * 1e-3))) + list(batcher.finish())
    assert sum(len(b) for b in batches) == 4400
    assert len(batches) == 44


def test_window_emits_each_epoch_once_in_order_after_at_least_the_lag():
    lag, period, rate = 0.5, 0.2, 1000.0
    times = np.arange(0, 3217) / rate
    window = EpochWindow(lag)
    batcher = Batcher(period)
    emitted, at = [], []
    for batch in list(batcher.push(_log(times))) + list(batcher.finish()):
        window.enter(np.unique(batch.time_s))
        due = window.due()
        assert due.start == window.first  # the oldest leave first, contiguously
        emitted += list(due)
        at += [window.latest] * len(due)
        window.leave(len(due))
        assert window.size >= 1  # the newest epoch stays (the next interval attaches to it)
        assert window.size <= round((lag + period) * rate) + 1
    drained = list(window.drain())
    window.leave(len(drained))
    assert emitted + drained == list(range(len(times)))  # each epoch exactly once, in order
    waited = np.array(at) - times[emitted]
    assert waited.min() >= lag - 1e-12  # every emitted epoch has seen at least the lag of later data
    assert waited.max() <= lag + period + 1 / rate + 1e-12  # and at most one period (and a sample) more
    assert window.size == 0 and window.first == len(times)


def test_window_with_zero_lag_keeps_only_the_newest_epoch():
    window = EpochWindow(0.0)
    window.enter([0.0, 0.001, 0.002])
    assert list(window.due()) == [0, 1]
    window.leave(2)
    window.enter([0.003])
    assert list(window.due()) == [2]
    assert window.times(2, 4).tolist() == [0.002, 0.003]


def test_window_rejects_epochs_out_of_order_and_overdrafts():
    window = EpochWindow(0.1)
    window.enter([0.0, 0.5])
    with pytest.raises(ValueError):
        window.enter([0.4])
    with pytest.raises(ValueError):
        window.enter([0.7, 0.6])
    with pytest.raises(ValueError):
        window.leave(3)


def test_window_memory_stays_bounded_over_a_long_stream():
    window = EpochWindow(0.05)
    for k in range(200):
        window.enter(k * 0.1 + np.arange(100) * 1e-3)
        window.leave(len(window.due()))
    assert window.size <= 100
    assert len(window._times) < 20000  # the consumed prefix is dropped now and then
