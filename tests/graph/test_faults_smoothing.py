"""Issue [8/8], faults: beam breaks and outliers through the IMM and the smoother (short cube runs).

Beam breaks: one cube log (3.0 to 8.2 s of the run, moving) with three breaks placed by
hand, 0.05 s at 3.5 s, 0.5 s at 4.3 s and 2 s at 5.6 s (through a corner stop and two
ramps).  Outliers: 1 % of the readings of the first 4.2 s (1.2 s of motion) moved by
0.1 to 5 mm (log-uniform, random 3-D directions, :func:`lt_graph.sim.faults.outliers`).
The numbers the assertions leave margin to were measured on these seeds (see each test).
"""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.graph.downweighting import DEFAULT_THRESHOLD, flag_scores, reading_weights, write_residuals
from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.imm import FilterOptions, run_filter
from lt_graph.io.table import read_table
from lt_graph.sim import simulate
from lt_graph.sim.faults import Gap, outliers, remove_intervals

GAPS = ((3.5, 0.05), (4.3, 0.5), (5.6, 2.0))
GAP_EPOCH_S = 0.01


def _errors(path, truth) -> np.ndarray:
    return np.linalg.norm(path.position_m - truth.position_at(path.time_s), axis=1)


def _rmse(path, truth) -> float:
    return float(np.sqrt(np.mean(_errors(path, truth) ** 2)))


# --------------------------------------------------------------------------- beam breaks


def test_gap_epochs_fill_only_the_long_intervals_and_keep_every_reading_on_its_stamp():
    from lt_graph.graph.build import epochs_of, fill_gaps
    from lt_graph.io.log import Log

    stamps = np.array([0.0, 0.001, 0.002, 0.052, 0.053, 0.553])
    times = fill_gaps(stamps, 0.01)
    assert np.isin(stamps, times).all() and np.diff(times).max() <= 0.01 + 1e-12
    assert len(times) == 6 + 4 + 49  # 0.05 s in 5 pieces, 0.5 s in 50
    np.testing.assert_array_equal(fill_gaps(stamps, 1.0), stamps)
    log = Log(np.repeat(stamps, 2), np.zeros(12, int), ("T1",), range_m=np.ones(12))
    epochs, epoch = epochs_of(log, 0.01)
    np.testing.assert_array_equal(epochs, times)
    np.testing.assert_array_equal(epochs[epoch], log.time_s)



@pytest.fixture(scope="module")
def broken():
    sim = simulate("cube", seed=1, duration_scale=0.25)
    log = sim.log.select((sim.log.time_s >= 3.0) & (sim.log.time_s < 8.2))
    return sim, remove_intervals(log, [Gap("T1", a, a + d) for a, d in GAPS])


@pytest.fixture(scope="module")
def bridged(broken):
    sim, log = broken
    return smooth(log, sim.scene, SmootherOptions(progress=False, gap_epoch_s=GAP_EPOCH_S))


def test_the_imm_runs_through_beam_breaks_and_is_right_again_after_them(broken):
    sim, log = broken
    path = run_filter(log, sim.scene, "imm", FilterOptions(progress=False))
    assert len(path) == len(log) and np.isfinite(path.position_m).all() and np.isfinite(path.covariance_m2).all()
    error, sigma = _errors(path, sim.truth), path.sigma_m
    for start, duration in GAPS:
        after = (path.time_s >= start + duration) & (path.time_s < start + duration + 0.1)
        # measured: at most 31, 56, 56 um in the 0.1 s after the breaks, 2.0 sigma.  The 0.5 and 2 s breaks
        # are longer than FilterOptions.reacquire_s: the filter starts afresh after them.  Predicting through
        # them instead: 0.45 mm (4.2 sigma) and 684 mm (6900 sigma) in that 0.1 s
        assert error[after].max() < 200e-6
        assert np.max(error[after] / sigma[after]) < 5.0


def test_the_smoother_bridges_beam_breaks_with_a_sigma_that_grows_inside_and_recovers_after(bridged, broken):
    sim, log = broken
    path = bridged.path
    assert np.isfinite(path.covariance_m2).all() and all("latency" in w for w in bridged.warnings)
    error, sigma = _errors(path, sim.truth), path.sigma_m
    for start, duration in GAPS:
        end = start + duration
        inside = (path.time_s > start) & (path.time_s < end)
        assert inside.sum() >= int(duration / GAP_EPOCH_S) - 1  # epochs without readings through the gap
        assert np.diff(path.time_s[inside]).max() <= GAP_EPOCH_S + 1e-9
        outside = np.median(sigma[(path.time_s > start - 0.3) & (path.time_s < start - 0.1)])  # ~10 um
        peak = int(np.argmax(np.where(inside, sigma, 0.0)))
        # measured peaks: 177 um (x19), 21.5 mm (x2200), 657 mm (x68000), at 0.49-0.51 of their gaps
        assert sigma[peak] > {0.05: 8, 0.5: 500, 2.0: 10000}[duration] * outside
        assert 0.3 < (path.time_s[peak] - start) / duration < 0.7
        # the error inside stays inside the sigma: measured at most 0.35, 0.34, 0.67 sigma (44 um, 6.9 mm,
        # 186 mm: CA's jerk density bridges a gap, so its sigma is generous)
        assert np.max(error[inside] / sigma[inside]) < 3.0
        # and the sigma is back after the gap: measured <= 2.6x in the first 10 ms, <= 1.6x from 10 to 300 ms
        # (the reference is a cruise stretch; the clean run's own sigma is 1.4x that in the speed ramps)
        assert sigma[(path.time_s >= end) & (path.time_s < end + 0.01)].max() < 3.0 * outside
        assert sigma[(path.time_s >= end + 0.01) & (path.time_s < end + 0.3)].max() < 2.0 * outside
        assert error[(path.time_s >= end) & (path.time_s < end + 0.3)].max() < 60e-6  # measured <= 22 um


def test_the_default_smoother_bridges_a_beam_break_with_one_interval(broken, bridged):
    sim, log = broken
    result = smooth(log, sim.scene, SmootherOptions(progress=False))
    path = result.path
    assert len(path) == len(np.unique(log.time_s))  # no epochs in the gaps
    observed = np.isin(bridged.path.time_s, path.time_s)
    # at the epochs with readings both agree with the truth as well (measured 9.63 and 9.62 um RMSE)
    assert _rmse(path, sim.truth) < 15e-6
    assert abs(_rmse(path, sim.truth) - float(np.sqrt(np.mean(_errors(bridged.path, sim.truth)[observed] ** 2)))) < 3e-6


# --------------------------------------------------------------------------- outliers


@pytest.fixture(scope="module")
def corrupted():
    sim = simulate("cube", seed=1, duration_scale=0.12)
    log, rows, sizes = outliers(sim.log, np.random.default_rng(101), fraction=0.01)
    return sim, log, rows, sizes


_RUNS: dict = {}


def _run(corrupted, name: str):
    """One smoother run per case, shared by the tests (marginals off: RMSE and weights need none)."""
    if name not in _RUNS:
        sim, log, _, _ = corrupted
        options = {"clean": dict(passes=1), "plain": dict(strategy="imm"),
                   "huber": dict(passes=1, robust="huber"), "cauchy": dict(passes=1, robust="cauchy")}[name]
        _RUNS[name] = smooth(sim.log if name == "clean" else log, sim.scene,
                             SmootherOptions(progress=False, marginals=False, **options))
    return _RUNS[name]


def test_outliers_drag_the_plain_smoother(corrupted):
    sim = corrupted[0]
    clean, plain = _run(corrupted, "clean"), _run(corrupted, "plain")
    ratio = _rmse(plain.path, sim.truth) / _rmse(clean.path, sim.truth)
    # measured x6.8 (55.6 um against 8.1 um), partly through the latency, one unknown every reading shares,
    # dragged to -17 us (its prior: 0 +- 5 us).  (Before the smoother's manoeuvre margin: x58, the latency at
    # 2.3 ms: a CV interval next to a manoeuvre left the latency as the only give.)
    assert ratio > 3
    assert abs(plain.parameters["T1.latency_s"].value) > 10e-6


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_a_robust_loss_keeps_the_rmse_near_the_clean_run(corrupted, loss):
    sim = corrupted[0]
    ratio = _rmse(_run(corrupted, loss).path, sim.truth) / _rmse(_run(corrupted, "clean").path, sim.truth)
    assert ratio <= 1.3  # the bound; measured x1.05 (huber), x1.03 (cauchy)


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_the_down_weighted_readings_are_the_corrupted_ones(corrupted, loss):
    sim, log, rows, sizes = corrupted
    weights = reading_weights(_run(corrupted, loss), log)
    assert weights.loss == loss and weights.threshold == DEFAULT_THRESHOLD
    scores = flag_scores(weights.flagged_rows, rows)
    large = rows[sizes >= 5e-4]
    recall_large = np.isin(large, weights.flagged_rows).mean()
    # measured on 42 corrupted rows (27 of >= 0.5 mm): huber P 1.00, R 1.00; cauchy P 0.89 (5 clean readings
    # with whitened norms 4.2 to 4.9, the chi-3 tail beyond Cauchy's 4.13), R 1.00.  Other seeds (0.15 of the
    # run, 52 rows): huber R 0.96-1.00 (misses: 0.11 mm moves), cauchy P 0.88-0.96
    assert recall_large >= 0.9
    assert scores.recall >= 0.8
    assert scores.precision >= {"huber": 0.95, "cauchy": 0.8}[loss]
    # weight 0.5 would flag many clean readings (the norm of 3 whitened components): measured P 0.16, 0.09
    assert flag_scores(weights.rows[weights.weight < 0.5], rows).precision < 0.5


@pytest.mark.parametrize("loss", ["huber", "cauchy"])
def test_the_weights_are_the_m_estimators_at_the_plain_whitened_residual(corrupted, loss):
    sim, log, _, _ = corrupted
    result = _run(corrupted, loss)
    weights = reading_weights(result, log)
    r = weights.norm
    np.testing.assert_allclose(r, np.sqrt(np.nansum(weights.whitened**2, axis=1)), rtol=1e-12)
    expected = np.minimum(1.0, 1.345 / r) if loss == "huber" else 1.0 / (1.0 + (r / 2.3849) ** 2)
    np.testing.assert_allclose(weights.weight, expected, rtol=1e-9)
    plain = reading_weights(_run(corrupted, "clean"), sim.log)
    assert plain.loss is None and (plain.weight == 1.0).all() and not plain.downweighted.any()


def test_residuals_csv_lists_every_reading_with_its_weight_and_flag(corrupted, tmp_path):
    sim, log, rows, _ = corrupted
    weights = reading_weights(_run(corrupted, "cauchy"), log)
    write_residuals(tmp_path / "residuals.csv", weights, log)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["residuals.csv"]  # written whole, no temporary left
    table = read_table(tmp_path / "residuals.csv", ("row", "line", "time_s", "tracker", "point", "z_range",
                                                    "z_azimuth", "z_zenith", "z_norm", "weight", "downweighted"),
                       text_columns=("tracker", "point"))
    assert len(table["row"]) == len(log)
    np.testing.assert_array_equal(table["row"].astype(int), weights.rows)
    np.testing.assert_array_equal(table["line"].astype(int), log.line[weights.rows])
    flagged = table["row"][table["downweighted"] == 1].astype(int)
    np.testing.assert_array_equal(flagged, weights.flagged_rows)
    assert np.all(table["weight"][table["downweighted"] == 1] < DEFAULT_THRESHOLD)
    np.testing.assert_allclose(table["z_norm"], weights.norm, atol=1e-4)
