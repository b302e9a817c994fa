"""The appendable path.csv: the bytes of write_path, whole rows at every page boundary, compaction at close."""

from __future__ import annotations

import os

import numpy as np

from lt_graph.io.path import PathEstimate, read_path, write_path
from lt_graph.replay.writer import PAGE_BYTES, PathAppender, format_rows

MODES = ("cv", "ca", "ct")


def _estimate(n: int, seed: int = 0) -> PathEstimate:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3, 3)) * 1e-5
    covariance = a @ np.swapaxes(a, 1, 2)
    modes = np.eye(3)[rng.integers(0, 3, n)]
    return PathEstimate(np.arange(n) * 1e-3 + 12.5, rng.normal(size=(n, 3)) * 3, rng.normal(size=(n, 3)), covariance,
                        {m: modes[:, j] for j, m in enumerate(MODES)})


def _rows(e: PathEstimate, start: int = 0, stop: int | None = None) -> list[bytes]:
    s = slice(start, stop)
    return format_rows(e.time_s[s], e.position_m[s], e.velocity_m_s[s], e.covariance_m2[s],
                       np.column_stack([e.modes[m][s] for m in MODES]))


def test_rows_are_the_bytes_write_path_writes(tmp_path):
    e = _estimate(300)
    write_path(tmp_path / "batch.csv", e)
    with PathAppender(tmp_path / "path.csv", MODES) as out:
        for start in range(0, 300, 37):
            out.add(_rows(e, start, start + 37))
            out.flush(float(e.time_s[min(start + 36, 299)]))
    assert (tmp_path / "path.csv").read_bytes() == (tmp_path / "batch.csv").read_bytes()  # compacted at close


def test_every_page_boundary_is_a_row_boundary(tmp_path):
    e = _estimate(2000, seed=1)
    path = tmp_path / "path.csv"
    out = PathAppender(path, MODES)
    for start in range(0, 2000, 101):
        out.add(_rows(e, start, start + 101))
        out.flush()
    data = path.read_bytes()
    assert out.padding_bytes > 0
    for boundary in range(PAGE_BYTES, len(data), PAGE_BYTES):
        assert data[boundary - 1:boundary] == b"\n"  # what a SIGKILL between two pages leaves ends a row
        torn = tmp_path / "torn.csv"
        torn.write_bytes(data[:boundary])
        back = read_path(torn)  # a valid path.csv (padding lines are blank lines, skipped)
        np.testing.assert_array_equal(back.time_s, np.round(e.time_s[:len(back)], 7))
    out.close()
    assert b"\n\n" not in path.read_bytes()
    np.testing.assert_allclose(read_path(path).position_m, e.position_m, atol=1e-10)


def test_a_failed_write_leaves_the_last_whole_row(tmp_path, monkeypatch):
    e = _estimate(50, seed=2)
    path = tmp_path / "path.csv"
    out = PathAppender(path, MODES)
    out.add(_rows(e, 0, 20))
    out.flush()
    size = path.stat().st_size
    calls = {"n": 0}
    real_write = os.write

    def failing(fd, data):
        calls["n"] += 1
        if calls["n"] == 2:
            raise OSError(28, "No space left on device")
        return real_write(fd, data[: len(data) // 2] if calls["n"] == 1 else data)  # a short write first

    monkeypatch.setattr(os, "write", failing)
    try:
        out.add(_rows(e, 20, 50))
        out.flush()
    except OSError:
        pass
    monkeypatch.setattr(os, "write", real_write)
    assert path.stat().st_size == size
    assert len(read_path(path)) == 20
    out.close()  # the rows that failed are written now, once
    back = read_path(path)
    np.testing.assert_array_equal(back.time_s, np.round(e.time_s, 7))
