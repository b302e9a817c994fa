"""The quantisation step of a log's reading columns (lt_graph.io.resolution): the steps printed decimals imply,
on synthetic columns and on the committed real files, and None where a column is not quantised."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import lt_graph
from lt_graph.demo import load_dataset
from lt_graph.io.log import read_log
from lt_graph.io.resolution import (
    column_step,
    log_resolution,
    noise_floor,
    reading_fields,
    time_resolution,
)
from lt_graph.types import Log

ROOT = Path(__file__).resolve().parents[2]
REAL = ROOT / "datasets" / "real"
DEG, GON = math.pi / 180.0, math.pi / 200.0
rng = np.random.default_rng(17)


def printed(values, decimals: int, factor: float) -> np.ndarray:
    """``values`` printed with ``decimals`` decimals in a unit and read back into SI, as a file is."""
    return np.array([float(f"{v:.{decimals}f}") for v in values]) * factor


@pytest.mark.parametrize("values, decimals, factor", [
    (rng.normal(4900.0, 300.0, 20_000), 4, 1e-3),  # range_mm, 4 decimals: 1e-7 m
    (rng.normal(12.0, 30.0, 20_000), 6, DEG),  # azimuth_deg, 6 decimals: 1.745e-8 rad
    (rng.normal(95.0, 5.0, 5_000), 4, GON),  # zenith_gon, 4 decimals
    (rng.normal(190.0, 10.0, 5_000), 5, 0.0254),  # inches, 5 decimals
    (rng.normal(1.5, 0.2, 5_000), 6, 1.0),  # metres, 6 decimals: 1 um
    (rng.normal(-0.04, 0.001, 5_000), 10, 1.0),  # lt-graph's own writer: angles with 10 decimals
    (rng.uniform(-6000.0, 6000.0, 16), 2, 1e-3),  # 16 static points over 12 m, 2 decimals of a mm
    (rng.uniform(-180.0, 180.0, 40), 6, DEG),  # sparse: the smallest gap is >> 65536 steps (decimal grids)
])
def test_printed_decimals_give_their_step(values, decimals, factor):
    step = column_step(printed(values, decimals, factor))
    assert step == pytest.approx(10.0**-decimals * factor, rel=1e-9)


def test_a_grid_that_is_not_decimal_nor_through_zero():
    encoder = 2 * np.pi / 2**20  # a 20-bit encoder's count
    counts = np.round(rng.normal(1.0, 0.01, 5_000) / encoder)
    assert column_step(counts * encoder) == pytest.approx(encoder, rel=1e-9)
    shifted = printed(rng.normal(1000.0, 10.0, 5_000), 4, 1e-3) + 0.123456789  # the gaps are what counts
    assert column_step(shifted) == pytest.approx(1e-7, rel=1e-9)


def test_columns_without_a_grid_give_none():
    assert column_step(rng.normal(4.9, 0.2, 50_000)) is None  # full doubles
    # SpatialAnalyzer's streams: mm with 17 significant digits, converted to m
    assert column_step(np.array([float(f"{v:.16e}") for v in rng.normal(1790.8, 50.0, 3_000)]) * 1e-3) is None
    assert column_step(rng.uniform(-5.0, 5.0, 16)) is None  # sparse
    assert column_step(np.round(rng.normal(1.0, 1.0, 5), 3)) is None  # five values: cannot tell
    assert column_step(np.full(100, np.nan)) is None and column_step([]) is None and column_step(np.zeros(50)) is None


def test_repeats_of_a_few_values_are_a_grid():
    # a target at rest, 0.6 um noise, printed to 1 um: about 5 distinct values, each read many times
    at_rest = printed(rng.normal(1234.5, 0.0006, 300), 3, 1e-3)
    assert len(np.unique(at_rest)) < 8
    assert column_step(at_rest) == pytest.approx(1e-6, rel=1e-9)
    assert column_step(np.unique(at_rest)) is None  # the same values once each: too few to tell


def test_round_off_nans_and_rows_off_the_grid():
    values = printed(rng.normal(1687.0, 30.0, 2_000), 4, 1e-3)
    values[::50] *= 1.0 + 4e-16  # float round-off of a recomputed value (1687.3570000000002 in a T-Mac file)
    values[7] = np.nan
    assert column_step(values) == pytest.approx(1e-7, rel=1e-9)
    odd = values.copy()
    odd[3] += 0.5e-7  # one row printed with a further decimal: the finer grid holds every row
    assert column_step(odd) == pytest.approx(0.5e-7, rel=1e-9)
    odd[3] = values[3] + 0.3183e-7  # off every grid above the floor: 0.3183 is 120/377 only to 1e-6
    assert column_step(odd) is None
    assert column_step(odd, coverage=0.99) == pytest.approx(1e-7, rel=1e-9)  # a share may be let off


def test_significant_digits_give_the_finer_grid():
    # 8 significant digits of a mm (the T-Mac exports): 1e-4 mm above 1000 mm, 1e-5 mm below
    values = rng.uniform(100.0, 1500.0, 3_000) * rng.choice([-1.0, 1.0], 3_000)
    values = np.array([float(f"{v:.8g}") for v in values]) * 1e-3
    assert column_step(values) == pytest.approx(1e-8, rel=1e-9)
    assert column_step(values[np.abs(values) >= 1.0]) == pytest.approx(1e-7, rel=1e-9)


def test_noise_floor_is_the_uniform_quantiser_sigma():
    assert noise_floor(1e-7) == pytest.approx(1e-7 / math.sqrt(12))
    np.testing.assert_allclose(noise_floor(np.array([1e-6, np.nan])), [1e-6 / math.sqrt(12), np.nan])
    assert math.isnan(noise_floor(None))
    # the sample sigma of the rounding error of a noisy column is that floor
    values = rng.normal(4.9, 1e-4, 100_000)
    error = np.round(values, 6) - values
    assert error.std() == pytest.approx(noise_floor(1e-6), rel=4 * math.sqrt(0.8 / 100_000))  # Var(U^2) = 0.8 s^4


def test_a_log_read_from_file_per_tracker_and_component(tmp_path):
    n = 3_000
    rows = ["# lt-graph log v1", "time_s,tracker,range_mm,azimuth_deg,zenith_gon"]
    r, a, z = rng.normal(4900.0, 200.0, n), rng.normal(10.0, 5.0, n), rng.normal(99.0, 2.0, n)
    rows += [f"{k * 1e-3:.3f},T1,{r[k]:.4f},{a[k]:.6f},{z[k]:.5f}" for k in range(0, n, 2)]
    rows += [f"{k * 1e-3:.3f},T2,{r[k]:.3f},{a[k]:.5f},{z[k]:.17g}" for k in range(1, n, 2)]
    path = tmp_path / "log.csv"
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    log = read_log(path)
    steps = log_resolution(log)
    np.testing.assert_allclose(steps["T1"], [1e-7, 1e-6 * DEG, 1e-5 * GON], rtol=1e-9)
    np.testing.assert_allclose(steps["T2"][:2], [1e-6, 1e-5 * DEG], rtol=1e-9)
    assert np.isnan(steps["T2"][2])  # printed in full: no grid
    assert reading_fields(log, 0) == ("range_m", "azimuth_rad", "zenith_rad")

    cartesian = Log(np.arange(400) * 0.01, np.zeros(400, np.int32), ("P",),
                    x_m=printed(rng.normal(2000.0, 5.0, 400), 3, 1e-3), y_m=rng.normal(1.0, 0.1, 400),
                    z_m=printed(rng.normal(300.0, 5.0, 400), 4, 1e-3))
    assert reading_fields(cartesian, 0) == ("x_m", "y_m", "z_m")
    np.testing.assert_allclose(log_resolution(cartesian)["P"], [1e-6, np.nan, 1e-7], rtol=1e-9)


def test_the_shipped_simulated_datasets_carry_the_writers_decimals():
    # lt-graph's log writer prints lengths with 9 decimals (1e-9 m) and angles with 10 (1e-10 rad)
    for name in ("cube", "twotrackers", "multibeam"):
        for steps in log_resolution(load_dataset(ROOT / "datasets" / name).log).values():
            np.testing.assert_allclose(steps, [1e-9, 1e-10, 1e-10], rtol=1e-9)


#: each committed real file's reading columns (x, y, z in SI) and the step their printed decimals imply
REAL_STEPS = {
    # SpatialAnalyzer ASCII export: mm with 2 decimals
    "look-where-you-work/Ref_Measurements_LaserTrackerT-Probe_static.txt": [1e-5, 1e-5, 1e-5],
    # SpatialAnalyzer key/value streams: mm with 17 significant digits (full doubles): no grid
    "look-where-you-work/UDP_dyn1_trajectory.csv": [None, None, None],
    "look-where-you-work/UDP_dyn2_3D_orientation.csv": [None, None, None],
    # emScon SingleMeasResult2: mm with 4 decimals
    "vive-accuracy-experiment/20200710_Exp1_laserData.csv": [1e-7, 1e-7, 1e-7],
    "vive-accuracy-experiment/20200917_Exp2_laserData.csv": [1e-7, 1e-7, 1e-7],
    # T-Mac: mm with 8 significant digits, trailing zeros dropped: 4 decimals for |v| >= 1000 mm, 5 below
    # 1000, 6 below 100, 7 below 10; the finest that occurs in the column is its step
    "ipa-robot-accuracy/Series_A_measurements_grid_first600.csv": [1e-7, 1e-7, 1e-8],  # z: 100 .. 999 mm
    "ipa-robot-accuracy/Series_D_measurements_iso_cubes.csv": [1e-7, 1e-8, 1e-9],  # z: some 10 .. 99 mm
    "ipa-robot-accuracy/Series_D_calibration_handeye.csv": [1e-7, 1e-8, 1e-10],  # z: one at 6.7 mm
}


@pytest.mark.parametrize("name", sorted(REAL_STEPS))
def test_committed_real_files(name):
    log = lt_graph.import_file(REAL / name).to_log()
    assert reading_fields(log, 0) == ("x_m", "y_m", "z_m")
    steps = log_resolution(log)["T1"]
    expected = np.array([np.nan if s is None else s for s in REAL_STEPS[name]])
    np.testing.assert_allclose(steps, expected, rtol=1e-9)


def test_every_committed_real_file_has_its_steps():
    committed = {str(p.relative_to(REAL)) for p in REAL.rglob("*") if p.is_file() and not p.name.startswith("LICENSE")}
    assert committed == set(REAL_STEPS)


def test_time_stamps_rounded_to_a_millisecond():
    # the T-Probe streams: 30 Hz stamps printed to 1 ms (33 and 34 ms apart), 0.29 ms rms of rounding
    log = lt_graph.import_file(REAL / "look-where-you-work/UDP_dyn1_trajectory.csv").to_log()
    assert time_resolution(log)["T1"] == pytest.approx(1e-3, rel=1e-9)
    # a regular rate's stamps lie on their own period's grid: that is no rounding
    assert all(math.isnan(s) for s in time_resolution(load_dataset(ROOT / "datasets" / "twotrackers").log).values())
