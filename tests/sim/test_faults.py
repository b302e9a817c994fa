"""Fault injection (issue [8/8]): beam breaks and outliers are what their docstrings say, and deterministic."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.io.log import Log
from lt_graph.io.table import read_table
from lt_graph.models.spherical import point_from_reading
from lt_graph.sim import simulate
from lt_graph.sim.faults import Gap, beam_breaks, outliers, remove_intervals, with_faults, write_faults


@pytest.fixture(scope="module")
def sim():
    return simulate("cube", seed=3, duration_scale=0.15)


def _two_tracker_log(n: int = 2000) -> Log:
    time_s = np.repeat(np.arange(n // 2) * 1e-3, 2)
    tracker = np.tile([0, 1], n // 2)
    rng = np.random.default_rng(0)
    return Log(time_s, tracker, ("T1", "T2"), range_m=4.0 + rng.normal(0, 1e-3, n),
               azimuth_rad=rng.uniform(-3, 3, n), zenith_rad=rng.uniform(0.5, 2.5, n))


def test_remove_intervals_drops_only_that_trackers_rows_inside_the_half_open_interval():
    log = _two_tracker_log()
    out = remove_intervals(log, [Gap("T1", 0.1, 0.2)])
    t1 = out.time_s[out.tracker == 0]
    assert not ((t1 >= 0.1) & (t1 < 0.2)).any()
    assert np.isclose(t1, 0.2).any() and np.isclose(t1, 0.099).any()
    assert (out.tracker == 1).sum() == (log.tracker == 1).sum()  # the other tracker reads on
    assert len(out) == len(log) - 100


def test_beam_breaks_are_deterministic_inside_the_run_and_do_not_overlap():
    log = _two_tracker_log(4000)
    a, gaps_a = beam_breaks(log, np.random.default_rng(7), 6, duration_range_s=(0.05, 0.3), min_separation_s=0.01)
    b, gaps_b = beam_breaks(log, np.random.default_rng(7), 6, duration_range_s=(0.05, 0.3), min_separation_s=0.01)
    assert gaps_a == gaps_b and np.array_equal(a.time_s, b.time_s)
    assert len(gaps_a) == 6
    for gap in gaps_a:
        assert 0.05 <= gap.duration_s <= 0.3
        stamps = log.time_s[log.of_tracker(gap.tracker)]
        assert stamps[0] < gap.start_s and gap.end_s <= stamps[-1]  # readings remain on both sides
        kept = a.time_s[a.of_tracker(gap.tracker)]
        assert not ((kept >= gap.start_s) & (kept < gap.end_s)).any()
    for tracker in ("T1", "T2"):
        mine = sorted((g for g in gaps_a if g.tracker == tracker), key=lambda g: g.start_s)
        assert all(p.end_s + 0.01 <= q.start_s for p, q in zip(mine, mine[1:]))
    only, gaps = beam_breaks(log, np.random.default_rng(1), 3, trackers=["T2"])
    assert {g.tracker for g in gaps} == {"T2"} and (only.tracker == 0).sum() == (log.tracker == 0).sum()


def test_beam_breaks_that_cannot_fit_raise():
    log = _two_tracker_log(200)  # 0.1 s of readings
    with pytest.raises(ValueError, match="could not place"):
        beam_breaks(log, np.random.default_rng(0), 2, duration_range_s=(0.5, 1.0), attempts=50)


def test_point_outliers_move_the_point_by_the_size_and_nothing_else(sim):
    log = sim.log
    bad, rows, sizes = outliers(log, np.random.default_rng(11), fraction=0.01)
    assert len(rows) == round(0.01 * len(log)) and np.all(np.diff(rows) > 0)
    assert np.all((sizes >= 1e-4) & (sizes <= 5e-3))
    again = outliers(log, np.random.default_rng(11), fraction=0.01)
    assert np.array_equal(again[1], rows) and np.array_equal(again[0].range_m, bad.range_m)
    before = point_from_reading(log.range_m, log.azimuth_rad, log.zenith_rad)
    after = point_from_reading(bad.range_m, bad.azimuth_rad, bad.zenith_rad)
    moved = np.linalg.norm(after - before, axis=1)
    np.testing.assert_allclose(moved[rows], sizes, rtol=1e-6)
    others = np.setdiff1d(np.arange(len(log)), rows)
    assert np.array_equal(bad.range_m[others], log.range_m[others])
    assert np.array_equal(bad.azimuth_rad[others], log.azimuth_rad[others])
    # directions are random in 3-D: the range takes only part of the move, the angles the rest
    range_part = np.abs(bad.range_m[rows] - log.range_m[rows]) / sizes
    assert 0.3 < range_part.mean() < 0.7  # E|cos| = 1/2 for a uniform direction
    across = np.abs(bad.azimuth_rad[rows] - log.azimuth_rad[rows]) * log.range_m[rows] * np.sin(log.zenith_rad[rows])
    assert (across / sizes).max() < 1.001 and (across / sizes).max() > 0.5


def test_point_outliers_keep_a_back_face_reading_on_its_branch():
    n = 400
    rng = np.random.default_rng(2)
    points = rng.uniform([3, -1, -1], [5, 1, 1], (n, 3))
    x, y, z = points.T
    azimuth, zenith = np.arctan2(y, x) + np.pi, 2 * np.pi - np.arctan2(np.hypot(x, y), z)  # face 2
    log = Log(np.arange(n) * 1e-3, np.zeros(n, int), ("T1",), range_m=np.linalg.norm(points, axis=1),
              azimuth_rad=azimuth, zenith_rad=zenith, face=np.full(n, 2))
    bad, rows, sizes = outliers(log, rng, fraction=0.1)
    assert np.all(bad.zenith_rad[rows] > np.pi) and np.all(np.abs(bad.azimuth_rad - azimuth) < 0.01)
    moved = np.linalg.norm(point_from_reading(bad.range_m, bad.azimuth_rad, bad.zenith_rad) - points, axis=1)
    np.testing.assert_allclose(moved[rows], sizes, rtol=1e-6)


def test_range_outliers_move_the_range_only(sim):
    bad, rows, sizes = outliers(sim.log, np.random.default_rng(5), fraction=0.02, kind="range",
                                size_range_m=(1e-3, 2e-3))
    np.testing.assert_allclose(np.abs(bad.range_m[rows] - sim.log.range_m[rows]), sizes, rtol=1e-9)
    assert np.array_equal(bad.azimuth_rad, sim.log.azimuth_rad) and np.array_equal(bad.zenith_rad, sim.log.zenith_rad)
    signs = np.sign(bad.range_m[rows] - sim.log.range_m[rows])
    assert (signs > 0).any() and (signs < 0).any()


def test_with_faults_and_faults_csv(sim, tmp_path):
    faulty, faults = with_faults(sim, np.random.default_rng(4), beam_break_count=2, outlier_fraction=0.01,
                                 duration_range_s=(0.05, 0.2))
    assert len(faults.gaps) == 2 and len(faulty.log) < len(sim.log)
    assert faulty.truth is sim.truth and "beam breaks" in faulty.notes[-2] and "outliers" in faulty.notes[-1]
    # the outlier rows index the log after the breaks
    assert faults.outlier_rows.max() < len(faulty.log)
    write_faults(tmp_path / "faults.csv", faults, faulty.log)
    table = read_table(tmp_path / "faults.csv", ("kind", "tracker", "start_s", "end_s", "row", "time_s", "size_m"),
                       text_columns=("kind", "tracker"))
    assert list(table["kind"]).count("gap") == 2
    rows = table["row"][table["kind"] == "outlier"].astype(int)
    assert np.array_equal(rows, faults.outlier_rows)
    np.testing.assert_allclose(table["time_s"][table["kind"] == "outlier"], faulty.log.time_s[rows], atol=1e-7)
