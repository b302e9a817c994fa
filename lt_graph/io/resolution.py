"""The resolution of a log: the quantisation step of each reading column, a floor under the reading noise.

A tracker's software prints its readings with a fixed number of decimals (``range_mm`` with 4 decimals:
steps of 1e-4 mm = 1e-7 m; degrees with 6 decimals: 1e-6 deg = 1.745e-8 rad), so every reading of a
column is an integer multiple of one step ``q``, in SI after the unit conversion of :mod:`lt_graph.io.log`.
Rounding to a step adds an error uniform on ``[-q/2, q/2]``, of standard deviation ``q / sqrt(12)``
(:func:`noise_floor`): no noise estimate can honestly go below it (Sheppard's correction, 1898; Widrow &
Kollar, *Quantization Noise*, Cambridge University Press, 2008).  The time column's step is the same kind
of floor under the time-stamp uncertainty ``sigma_time_s`` (:func:`time_resolution`).

**Method** (:func:`column_step`).  The finite values are sorted and made unique; gaps between neighbours
smaller than ``FLOOR_RELATIVE * max|v|`` are taken as float round-off of one printed value (the mm -> m or
deg -> rad product is not exact in binary) and merged.  Every remaining gap is an integer multiple of
``q``, so ``q = d / k`` for the smallest gap ``d`` and an integer ``k``:

1. *divisor search*: the candidates ``d / k``, ``k = 1 .. MAX_DIVISOR`` (largest first), are screened on
   up to 96 gaps (the smallest and a spread), each gap used only while the round-off of its ratio to the
   candidate stays below a tenth of ``tolerance``; the first candidate on which they all lie within
   ``tolerance`` (in steps) of an integer multiple is refined by least squares through the origin over
   all gaps (``q = sum(n g) / sum(n^2)``, ``n`` the rounded multiples, admitted from the small gaps up as
   the step's precision allows) and kept if every gap then lies on it.  Gaps, not values: the test is blind
   to an offset of the grid and keeps the multiples small.
2. *decimal grids*, for sparse columns whose smallest gap is more than ``MAX_DIVISOR`` steps wide: the
   coarsest ``unit * 10^-n`` (``unit`` one of :data:`UNITS`: m, mm, um, in, rad, deg, gon) that holds the
   values themselves (a printed decimal's grid passes through zero).

A step within 1e-6 of a decimal grid is reported as that grid (1e-06, not 9.9999999995e-07).  A column
without quantisation passes a candidate with probability about ``(2 tolerance)^m`` over ``m`` gaps: with
at least ``MIN_VALUES`` distinct values and ``tolerance`` 1e-3 a false step is out of reach.  Float
round-off of a unit conversion is a few ulps, below 1e-5 steps at the floor, so the tolerance is not
what it rests on.

**Limits.**

* It needs ``MIN_VALUES`` (8) distinct values, or 3 repeated 4 times each on average (exact repeats of a
  continuous quantity are themselves the mark of a grid); fewer (a handful of static points, a target at
  rest read into one or two steps): None.
* It finds the *finest* step common to the column.  A file printing a fixed number of *significant*
  digits (the T-Mac exports of ``datasets/real/ipa-robot-accuracy``: 8 digits, 1e-4 mm above 1 m and
  1e-5 mm below) holds values on two grids; the step returned is the finer one, a conservative floor.
* Steps finer than ``FLOOR_RELATIVE`` (2^-36, about 1.5e-11) of the column's largest magnitude are not
  told from binary round-off: a column printed with 17 significant digits (a full double, as the
  SpatialAnalyzer streams of ``datasets/real/look-where-you-work``) gives None, and so would a genuinely
  quantised one that fine (11+ significant digits).
* One row off the grid (a value recomputed and printed otherwise) makes the step the finer grid that
  holds it too when that grid is beyond chance (a decimal more: :func:`_beyond_chance`), else None;
  ``coverage`` below 1 lets that share of gaps off the grid (a column mostly on a grid is then reported
  at it, and a column printed with significant digits possibly at a grid in between).
* The grid found may be a multiple of the true one when every value happens to be an even (or a
  k-fold) multiple: likely only with few distinct values.
"""

from __future__ import annotations

import math

import numpy as np

from ..types import Log

__all__ = [
    "FLOOR_RELATIVE",
    "MIN_VALUES",
    "column_step",
    "log_resolution",
    "noise_floor",
    "reading_fields",
    "time_resolution",
]

#: steps below this share of the column's largest |value| are taken as binary round-off, not quantisation
FLOOR_RELATIVE = 2.0**-36
#: the fewest distinct values a step is detected from ...
MIN_VALUES = 8
#: ... unless each of at least this many distinct values comes REPEATS times on average: a continuous
#: quantity read without quantisation does not repeat exactly, so repeats are evidence of a grid
REPEATED_VALUES = 3
REPEATS = 4
#: the most candidates d / k the divisor search tries (finer steps: the decimal grids of ``UNITS`` only)
MAX_DIVISOR = 1 << 16
#: units a file may print decimals in (SI factor): m, mm, um, in; rad, mrad, urad, deg, gon; a step
#: ``unit * 10^-n`` of one of them is tried on the values themselves when the divisor search finds none
UNITS = (1.0, 1e-3, 1e-6, 0.0254, math.pi / 180.0, math.pi / 200.0)
#: a finer grid forced by the gaps off one holding this share of them must beat chance by CHANCE
CHANCE_COVERAGE = 0.99
CHANCE = 1e-3
#: a gap lies on a grid when within this many times its estimated round-off of a multiple
ROUNDOFF_MARGIN = 16.0
EPS = float(np.finfo(float).eps)
#: gaps the candidates are screened on before the full test (the smallest and a spread)
_SCREEN = 48
SPHERICAL_FIELDS = ("range_m", "azimuth_rad", "zenith_rad")
CARTESIAN_FIELDS = ("x_m", "y_m", "z_m")


def noise_floor(step):
    """The standard deviation ``step / sqrt(12)`` of the rounding error of a uniform quantiser (NaN or None
    stays NaN)."""
    if step is None:
        return math.nan
    return np.asarray(step, float) / math.sqrt(12.0) if np.ndim(step) else float(step) / math.sqrt(12.0)


def _near_integer(ratio: np.ndarray, tolerance: float, roundoff) -> np.ndarray:
    """Whether each ratio is an integer to within its own round-off (``ROUNDOFF_MARGIN`` times it), and never
    further than ``tolerance``: a grid must explain the gaps to float precision, not approximately (an
    approximate rational fits any ratio with a denominator of about 1 / sqrt(tolerance))."""
    return np.abs(ratio - np.rint(ratio)) <= np.minimum(tolerance, ROUNDOFF_MARGIN * roundoff)


def column_step(values, *, tolerance: float = 1e-3, coverage: float = 1.0,
                min_values: int = MIN_VALUES) -> float | None:
    """The quantisation step of one column (SI), or None when it is not quantised or cannot tell
    (module docstring: method and limits).  NaN cells are ignored.

    ``tolerance``: how far (in steps) a gap may lie from an integer multiple of the step; ``coverage``: the
    share of gaps that must; ``min_values``: the fewest distinct values to decide from.
    """
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    total = len(v)
    v = np.unique(v)
    if len(v) < min_values and not (len(v) >= REPEATED_VALUES and total >= REPEATS * len(v)):
        return None
    scale = float(np.max(np.abs(v)))
    if scale == 0.0:
        return None
    floor = FLOOR_RELATIVE * scale
    gaps = np.diff(v)
    gaps = gaps[gaps >= floor]  # smaller: the float round-off of one printed value, merged
    if len(gaps) < min(min_values, len(v)) - 1:
        return None
    ulp = 4.0 * float(np.spacing(scale))  # a gap's round-off: a few ulps of the values
    needed = min(min_values - 1, len(gaps))  # fewer only for a column of a few repeated values
    step = _divisor_search(gaps, ulp, floor, tolerance, coverage, needed)
    if step is None:
        return _decimal_grid(v, floor, tolerance, coverage, needed + 1)
    if coverage > CHANCE_COVERAGE and not _beyond_chance(step, gaps, ulp, floor, tolerance, needed):
        return None
    return _snapped(step, gaps, ulp, tolerance, coverage)


def _beyond_chance(step: float, gaps: np.ndarray, ulp: float, floor: float, tolerance: float, needed: int) -> bool:
    """Whether a step forced by a few gaps off a coarser grid is more than luck.  When ``CHANCE_COVERAGE``
    of the gaps lie on a grid ``m`` times coarser, the others could fit the finer one by chance: some
    fraction ``n / m'`` with ``m' <= m`` lies within ``delta`` of any number with probability about
    ``m^2 delta`` (the fractions of denominator up to ``m`` number ~ 0.3 m^2).  The finer step stands only
    when that is below ``CHANCE``: a decimal refinement (m = 10, delta ~ 1e-7) passes, a fit of one stray
    value by m ~ 1 / sqrt(delta) does not."""
    coarse = _divisor_search(gaps, ulp, floor, tolerance, CHANCE_COVERAGE, needed)
    if coarse is None or coarse < 1.5 * step:
        return True
    m = coarse / step
    ratio = gaps / coarse
    off = ~_near_integer(ratio, tolerance, ratio * 4 * EPS + ulp / coarse)
    delta = np.minimum(tolerance, ROUNDOFF_MARGIN * (ratio[off] * 4 * EPS + ulp / coarse))
    return bool(m * m * float(np.max(delta, initial=0.0)) < CHANCE)


def _snapped(step: float, gaps: np.ndarray, ulp: float, tolerance: float, coverage: float) -> float:
    """``unit * 10^-n`` (a unit of :data:`UNITS`) when the step found is that to 1e-6 and the gaps sit on it
    as well (1e-06 rather than 9.9999999995e-07), else the step as found."""
    for unit in UNITS:
        grid = unit * 10.0 ** round(math.log10(step / unit))
        ratio = gaps / grid
        if abs(grid / step - 1.0) < 1e-6 and \
                np.mean(_near_integer(ratio, tolerance, ratio * 4 * EPS + ulp / grid)) >= coverage:
            return grid
    return step


def _divisor_search(gaps: np.ndarray, ulp: float, floor: float, tolerance: float, coverage: float,
                    needed: int) -> float | None:
    """The largest ``q = d / k`` (``d`` the smallest gap, ``k <= MAX_DIVISOR``) that every screened gap is a
    multiple of and that survives :func:`_refine` over all gaps."""
    smallest = float(gaps.min())
    screen = np.concatenate([np.sort(gaps)[:_SCREEN], gaps[:: max(1, len(gaps) // _SCREEN)][:_SCREEN]])
    divisors = np.arange(1, int(min(smallest / floor, MAX_DIVISOR)) + 1)
    for start in range(0, len(divisors), 4096):
        k = divisors[start:start + 4096, None]
        q = smallest / k  # (K, 1), the largest first
        ratio = screen[None, :] / q
        # a gap screens a candidate while its ratio's round-off, (g/q)(ulp/d) + ulp/q, stays << tolerance
        roundoff = ratio * (ulp / smallest) + ulp / q
        usable = roundoff < 0.1 * tolerance
        hits = (usable & _near_integer(ratio, tolerance, roundoff)).sum(axis=1)
        count = usable.sum(axis=1)
        # screened with a little slack when rows may lie off the grid (the full test in _refine is exact)
        misses = 0 if coverage >= 1.0 else np.maximum(2, np.ceil((1.0 - coverage) * count))
        for j in np.flatnonzero((count >= needed) & (hits >= count - misses)):
            step = _refine(gaps, float(q[j, 0]), ulp / float(k[j, 0]), ulp, tolerance, coverage, needed)
            if step is not None and step >= floor:
                return step
    return None


def _decimal_grid(values: np.ndarray, floor: float, tolerance: float, coverage: float, needed: int) -> float | None:
    """The coarsest grid ``unit * 10^-n`` (a unit of :data:`UNITS`) holding the values themselves (a grid
    through zero, as printed decimals are): for sparse columns, whose smallest gap is too many steps wide
    for the divisor search."""
    if len(values) < needed:
        return None
    best = None
    scale = float(np.max(np.abs(values)))
    for unit in UNITS:
        exponent = math.floor(math.log10(scale / unit))  # the coarsest step worth trying: about the values' size
        while True:
            q = unit * 10.0**exponent
            if q < floor:
                break
            ratio = values / q
            roundoff = np.abs(ratio) * 4 * EPS + 4 * np.spacing(scale) / q
            if np.mean(_near_integer(ratio, tolerance, roundoff)) >= coverage:
                if best is None or q > best:
                    best = q
                break
            exponent -= 1
    return best


def _refine(gaps: np.ndarray, q: float, error: float, ulp: float, tolerance: float, coverage: float,
            needed: int) -> float | None:
    """The least-squares step through the origin, ``sum(n g) / sum(n^2)``, over the gaps near multiples
    ``n`` of ``q``, taken from the small gaps up: each pass admits the gaps whose multiple the current
    step's precision (``ulp / sqrt(sum n^2)``) still rounds right.  None when fewer than ``coverage`` of the
    admitted gaps lie on the grid at the end.  ``error``: the candidate's own (the smallest gap's ulps over k)."""
    for _ in range(8):
        ratio = gaps / q
        roundoff = ratio * (error / q) + ulp / q
        usable = roundoff < 0.1 * tolerance
        on_grid = usable & _near_integer(ratio, tolerance, roundoff)
        if usable.sum() < needed or on_grid.sum() < np.ceil(coverage * usable.sum()):
            return None
        n = np.rint(ratio[on_grid])
        q = float(np.sum(n * gaps[on_grid]) / np.sum(n * n))
        error = ulp / math.sqrt(float(np.sum(n * n)))
        if usable.all():
            break
    ratio = gaps / q
    roundoff = ratio * (error / q) + ulp / q
    usable = roundoff < 0.1 * tolerance
    if usable.sum() < needed or \
            np.sum(usable & _near_integer(ratio, tolerance, roundoff)) < np.ceil(coverage * usable.sum()):
        return None
    return q


def reading_fields(log: Log, tracker: int) -> tuple[str, str, str]:
    """The reading columns of tracker index ``tracker``: (range, azimuth, zenith) when its rows hold
    spherical readings, else (x, y, z)."""
    rows = log.tracker == tracker
    spherical = any(np.isfinite(getattr(log, f)[rows]).any() for f in SPHERICAL_FIELDS)
    return SPHERICAL_FIELDS if spherical else CARTESIAN_FIELDS


def log_resolution(log: Log, **options) -> dict[str, np.ndarray]:
    """Per tracker id, the step (3,) of each of its reading columns (:func:`reading_fields`: range,
    azimuth, zenith or x, y, z), SI, NaN where none is detected; ``options`` go to :func:`column_step`."""
    out = {}
    for k, tracker_id in enumerate(log.tracker_ids):
        rows = log.tracker == k
        steps = [column_step(getattr(log, f)[rows], **options) for f in reading_fields(log, k)]
        out[tracker_id] = np.array([np.nan if s is None else s for s in steps], float)
    return out


def time_resolution(log: Log, **options) -> dict[str, float]:
    """Per tracker id, the step its time stamps are rounded to (s), NaN where none is detected: a floor
    under its ``sigma_time_s`` (30 Hz stamps printed to 1 ms, 33 and 34 ms apart, are off by up to 0.5 ms,
    0.29 ms rms).  Stamps of a regular rate lie on a grid of their own period: a step of half the median
    interval or more is that, not a rounding, and gives NaN."""
    out = {}
    for k, tracker_id in enumerate(log.tracker_ids):
        stamps = log.time_s[log.tracker == k]
        step = column_step(stamps, **options)
        intervals = np.diff(np.unique(stamps[np.isfinite(stamps)]))
        if step is not None and len(intervals) and step >= 0.5 * float(np.median(intervals)):
            step = None
        out[tracker_id] = math.nan if step is None else step
    return out
