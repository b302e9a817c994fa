"""Faults injected into a simulated (or any) log: beam breaks and outliers, to test robustness.

Pure functions: they take a :class:`~lt_graph.io.log.Log` (or a
:class:`~lt_graph.sim.Simulation`) and a ``numpy.random.Generator`` and return a new
log plus the ground truth of what they did; the same generator state gives the
same faults.  The truth (``truth.csv``) is not touched: the target moves on
whatever the tracker reads.

* :func:`beam_breaks`: the beam is interrupted while the target moves on, i.e. the
  rows of one tracker inside an interval are removed (``start <= time_s < end``).
  Durations are drawn log-uniformly in ``duration_range_s`` (default 0.05 to 2 s:
  every decade as likely, so short and long breaks both occur in a few draws),
  start times uniformly such that the gap lies inside the tracker's readings with
  at least one reading on either side; gaps of one tracker do not overlap (and
  are at least ``min_separation_s`` apart).  :func:`remove_intervals` removes
  given intervals (for tests with gaps placed by hand).
* :func:`outliers`: a ``fraction`` of the readings is moved by a size drawn
  log-uniformly in ``size_range_m`` (default 0.1 to 5 mm; about 41 % of the draws
  are below 0.5 mm).  Two kinds:

  - ``"point"`` (default): the measured point is displaced by the size in a
    uniformly random 3-D direction, and the reading is recomputed from the
    displaced point by the spherical model (eq. 1 of Ulrich, exact, no
    linearisation): a range change of up to the size plus angle changes of
    ``size / distance`` (5 mm across the beam at 4.6 m is ~1.1 mrad, 200 sigma of
    a 5 urad angle).  The angles stay on the reading's own branch (azimuth
    unwrapped to the old value, a back-face zenith stays a back-face zenith).
    Exact for ``spherical`` trackers with absolute range (the simulators'
    trackers); for relative ranges pass ``scene`` so the range offset is added
    before the conversion; for mirror models the raw reading is treated as
    spherical, so the displacement is the size only to first order.
  - ``"range"``: only the range is moved, by ``+-size`` (random sign).

  Only rows carrying every component the kind needs (all three for ``"point"``,
  the range for ``"range"``) are eligible; ``round(fraction * eligible)`` of them
  are drawn without replacement.  The returned row indices (sorted, into the
  returned log) are the ground truth a flagging step is scored against.

:func:`with_faults` applies both to a :class:`Simulation` (beam breaks first, so
the outlier rows index the final log) and :func:`write_faults` writes that ground
truth as ``faults.csv`` beside the simulation's files.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..io.log import Log
from ..io.table import write_table
from ..models.spherical import point_from_reading, reading_from_point, wrap_angle

__all__ = ["Gap", "Faults", "beam_breaks", "remove_intervals", "outliers", "with_faults", "write_faults"]

OUTLIER_KINDS = ("point", "range")


@dataclass(frozen=True)
class Gap:
    """One beam break: ``tracker``'s rows with ``start_s <= time_s < end_s`` are gone."""

    tracker: str
    start_s: float
    end_s: float

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s


@dataclass(frozen=True, eq=False)
class Faults:
    """Ground truth of :func:`with_faults`: the gaps and the corrupted rows of the final log."""

    gaps: tuple[Gap, ...] = ()
    outlier_rows: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))  # 0-based rows of the faulty log
    outlier_sizes_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    outlier_kind: str = "point"


def _log_uniform(rng: np.random.Generator, bounds: Sequence[float], count: int | None = None):
    low, high = float(bounds[0]), float(bounds[1])
    if not 0 < low <= high:
        raise ValueError(f"need 0 < low <= high, got {bounds}")
    return np.exp(rng.uniform(math.log(low), math.log(high), count))


def remove_intervals(log: Log, gaps: Sequence[Gap]) -> Log:
    """The log without the rows of each gap's tracker inside ``[start_s, end_s)`` (every row: kinematic or not)."""
    drop = np.zeros(len(log), bool)
    for gap in gaps:
        drop |= log.of_tracker(gap.tracker) & (log.time_s >= gap.start_s) & (log.time_s < gap.end_s)
    return log.select(~drop)


def beam_breaks(log: Log, rng: np.random.Generator, count: int, duration_range_s: tuple[float, float] = (0.05, 2.0),
                trackers: Sequence[str] | None = None, min_separation_s: float = 0.0,
                attempts: int = 1000) -> tuple[Log, tuple[Gap, ...]]:
    """``count`` beam breaks: the new log and the gaps (sorted by tracker order, then start).

    Each gap picks its tracker uniformly from ``trackers`` (default: every tracker of
    the log with readings), a log-uniform duration in ``duration_range_s`` and a start
    such that readings remain before and after it; a draw that overlaps (or comes
    closer than ``min_separation_s`` to) a gap of the same tracker is drawn again, at
    most ``attempts`` times in all (then ``ValueError``: the log is too short for
    that many gaps).
    """
    if count < 0:
        raise ValueError("count must be >= 0")
    names = [t for t in (log.tracker_ids if trackers is None else trackers) if log.of_tracker(t).any()]
    if count and not names:
        raise ValueError("no tracker with readings to break")
    gaps: list[Gap] = []
    tries = 0
    while len(gaps) < count:
        tries += 1
        if tries > attempts:
            raise ValueError(f"could not place {count} non-overlapping beam breaks of {duration_range_s} s "
                             f"in {attempts} draws (placed {len(gaps)})")
        tracker = names[int(rng.integers(len(names)))]
        stamps = log.time_s[log.of_tracker(tracker)]
        duration = float(_log_uniform(rng, duration_range_s))
        first, last = float(stamps[0]), float(stamps[-1])
        # keep at least the first and the last reading: start > first, start + duration <= last
        if last - first <= duration:
            start = None
        else:
            start = float(rng.uniform(first, last - duration))
        if start is None or start <= first:
            continue
        gap = Gap(tracker, start, start + duration)
        if any(g.tracker == tracker and gap.start_s < g.end_s + min_separation_s
               and g.start_s < gap.end_s + min_separation_s for g in gaps):
            continue
        gaps.append(gap)
    order = sorted(gaps, key=lambda g: (names.index(g.tracker), g.start_s))
    return remove_intervals(log, order), tuple(order)


def _absolute_ranges(log: Log, rows: np.ndarray, scene) -> np.ndarray:
    offsets = np.zeros(len(log.tracker_ids))
    if scene is not None:
        for k, tracker_id in enumerate(log.tracker_ids):
            tracker = scene.tracker(tracker_id)
            if tracker.range_kind == "relative":
                offsets[k] = tracker.range_offset_m
    return offsets[log.tracker[rows]]


def _displace_readings(range_m, azimuth, zenith, offset_m, displacement):
    """Readings of the points displaced by ``displacement`` (n, 3), on the branch of the old angles."""
    point = point_from_reading(range_m + offset_m, azimuth, zenith) + displacement
    new_range, new_azimuth, new_zenith = reading_from_point(point)
    # (az, ze), (az + pi, -ze) and (az + pi, 2 pi - ze) are the same direction: keep the old reading's branch
    candidates = np.stack([new_zenith, -new_zenith, 2 * np.pi - new_zenith])
    pick = np.argmin(np.abs(candidates - zenith[None, :]), axis=0)
    zenith_out = candidates[pick, np.arange(len(pick))]
    azimuth_out = np.where(pick == 0, new_azimuth, new_azimuth + np.pi)
    azimuth_out = azimuth + wrap_angle(azimuth_out - azimuth)
    return new_range - offset_m, azimuth_out, zenith_out


def outliers(log: Log, rng: np.random.Generator, fraction: float = 0.01,
             size_range_m: tuple[float, float] = (1e-4, 5e-3), kind: str = "point",
             scene=None) -> tuple[Log, np.ndarray, np.ndarray]:
    """Corrupt ``fraction`` of the eligible readings: ``(new log, sorted row indices, sizes in m)``.

    See the module docstring for the two kinds; ``scene`` (optional) supplies the
    range offsets of relative-range trackers for the ``"point"`` kind.
    """
    if kind not in OUTLIER_KINDS:
        raise ValueError(f"kind must be one of {OUTLIER_KINDS}, got {kind!r}")
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"fraction must be in [0, 1], got {fraction}")
    has_range = ~np.isnan(log.range_m)
    if kind == "point":
        eligible = np.flatnonzero(has_range & ~np.isnan(log.azimuth_rad) & ~np.isnan(log.zenith_rad))
    else:
        eligible = np.flatnonzero(has_range)
    count = int(round(fraction * len(eligible)))
    rows = np.sort(rng.choice(eligible, size=count, replace=False)) if count else np.zeros(0, np.int64)
    sizes = _log_uniform(rng, size_range_m, count) if count else np.zeros(0)
    range_m, azimuth, zenith = log.range_m.copy(), log.azimuth_rad.copy(), log.zenith_rad.copy()
    if count and kind == "range":
        range_m[rows] += np.where(rng.random(count) < 0.5, -1.0, 1.0) * sizes
    elif count:
        direction = rng.normal(size=(count, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        range_m[rows], azimuth[rows], zenith[rows] = _displace_readings(
            range_m[rows], azimuth[rows], zenith[rows], _absolute_ranges(log, rows, scene),
            direction * sizes[:, None])
    return replace(log, range_m=range_m, azimuth_rad=azimuth, zenith_rad=zenith), rows.astype(np.int64), sizes


def with_faults(simulation, rng: np.random.Generator, beam_break_count: int = 0, outlier_fraction: float = 0.0,
                **options):
    """A :class:`~lt_graph.sim.Simulation` with beam breaks, then outliers: ``(simulation, Faults)``.

    ``options``: ``duration_range_s``, ``trackers``, ``min_separation_s`` go to
    :func:`beam_breaks`; ``size_range_m``, ``kind`` to :func:`outliers`.  The notes
    (the log's header comments) say what was done; the truth is unchanged.
    """
    break_keys = ("duration_range_s", "trackers", "min_separation_s")
    outlier_keys = ("size_range_m", "kind")
    unknown = set(options) - set(break_keys) - set(outlier_keys)
    if unknown:
        raise TypeError(f"unknown options {sorted(unknown)}")
    log, gaps = simulation.log, ()
    notes = list(simulation.notes)
    if beam_break_count:
        log, gaps = beam_breaks(log, rng, beam_break_count, **{k: options[k] for k in break_keys if k in options})
        notes.append(f"{len(gaps)} beam breaks: " + ", ".join(f"{g.tracker} {g.start_s:.3f}-{g.end_s:.3f} s"
                                                              for g in gaps))
    rows, sizes = np.zeros(0, np.int64), np.zeros(0)
    kind = options.get("kind", "point")
    if outlier_fraction:
        log, rows, sizes = outliers(log, rng, outlier_fraction, scene=simulation.scene,
                                    **{k: options[k] for k in outlier_keys if k in options})
        low, high = options.get("size_range_m", (1e-4, 5e-3))
        notes.append(f"{len(rows)} outliers ({kind}, {low * 1e3:g} to {high * 1e3:g} mm log-uniform): "
                     "rows in faults.csv")
    faulty = replace(simulation, log=log, notes=tuple(notes))
    return faulty, Faults(tuple(gaps), rows, sizes, kind)


def write_faults(path: str | os.PathLike, faults: Faults, log: Log) -> None:
    """``faults.csv``: one row per gap (``kind = gap``) and per outlier (``kind = outlier``), written whole.

    Columns: ``kind, tracker, start_s, end_s, row, time_s, size_m``; ``row`` is the
    0-based reading row of ``log.csv`` (the log as written), empty for gaps.
    """
    n_gaps, n_out = len(faults.gaps), len(faults.outlier_rows)
    rows = faults.outlier_rows
    columns = {
        "kind": ["gap"] * n_gaps + ["outlier"] * n_out,
        "tracker": [g.tracker for g in faults.gaps] + [log.tracker_ids[i] for i in log.tracker[rows]],
        "start_s": np.concatenate([[g.start_s for g in faults.gaps], np.full(n_out, np.nan)]),
        "end_s": np.concatenate([[g.end_s for g in faults.gaps], np.full(n_out, np.nan)]),
        "row": np.concatenate([np.full(n_gaps, np.nan), rows.astype(float)]),
        "time_s": np.concatenate([np.full(n_gaps, np.nan), log.time_s[rows]]),
        "size_m": np.concatenate([np.full(n_gaps, np.nan), faults.outlier_sizes_m]),
    }
    write_table(Path(path), columns, {"start_s": "%.7f", "end_s": "%.7f", "row": "%.0f", "time_s": "%.7f",
                                      "size_m": "%.9f"})
