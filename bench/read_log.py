"""Batch and streaming read of a 1,000,000-row log against numpy.loadtxt and csv (goal: batch read <= 3 s).

The file: one tracker at 1 kHz, range and both angles in every row, as the
cube simulator writes it.  The baselines parse the same file: ``numpy.loadtxt``
on the numeric columns only (it cannot take the tracker ids or empty cells),
and ``csv.reader`` with ``float()`` per cell.  Neither validates anything; ours
checks every rule of the format and keeps line numbers.
"""

from __future__ import annotations

import csv
import tempfile
from pathlib import Path

import numpy as np

from lt_graph.io.log import Log, iter_log, read_log, write_log

from .harness import best_time, note, print_table

BASELINE = ("``numpy.loadtxt`` (numeric columns only, no checks) and ``csv.reader`` + ``float`` (no checks) "
            "on the same file")


def make_log(path: Path, rows: int) -> None:
    rng = np.random.default_rng(0)
    log = Log(np.arange(rows) / 1000.0, np.zeros(rows, np.int32), ("T1",), range_m=rng.uniform(4.5, 5.1, rows),
              azimuth_rad=rng.uniform(-0.1, 0.1, rows), zenith_rad=rng.uniform(1.5, 1.7, rows))
    write_log(path, log)


def csv_baseline(path: Path) -> int:
    with path.open(newline="") as handle:
        reader = csv.reader(row for row in handle if not row.startswith("#"))
        next(reader)
        values = [(float(r[0]), r[1], float(r[2]), float(r[3]), float(r[4])) for r in reader]
    return len(values)


def run(quick: bool = False) -> None:
    rows = 100_000 if quick else 1_000_000
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "log.csv"
        make_log(path, rows)
        size_mb = path.stat().st_size / 1e6
        assert len(read_log(path)) == rows
        timings = [
            ["lt_graph read_log (batch, validated)", best_time(lambda: read_log(path))],
            ["lt_graph iter_log (streaming, 4096-row blocks)", best_time(lambda: sum(len(b) for b in iter_log(path)))],
            ["numpy.loadtxt (numeric columns, no checks)",
             best_time(lambda: np.loadtxt(path, delimiter=",", comments="#", skiprows=2, usecols=(0, 2, 3, 4)))],
            ["csv.reader + float (no checks)", best_time(lambda: csv_baseline(path))],
        ]
    note(f"{rows:,} rows, {size_mb:.1f} MB; best of 3 runs")
    print_table(["reader", "seconds"], [[name, t] for name, t in timings])
    note(f"goal: batch read <= 3 s for 1,000,000 rows; measured {timings[0][1]:.2f} s for {rows:,}")
