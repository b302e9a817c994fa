"""The motion densities matched to the held-out innovations (noise_estimation.matched_density_scales).

Why: Förstner's update fits each density to one-interval process residuals; the held-out test predicts a reading
across two intervals, and on the real T-Probe stream the moving readings' NIS was 13 % high with the in-sample
densities (docs/noise.md).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

from lt_graph.graph.noise_estimation import (
    SEARCH_STEPS,
    ReadingStatistics,
    _bracketed_scale,
    estimate_noise,
    iterated_density_match,
    held_out_nis,
    matched_density_scales,
    predictive_statistics,
)
from lt_graph.graph.smoother import SmootherOptions
from lt_graph.models.noise import NoiseModel, TrackerNoise
from lt_graph.sim import simulate


def test_held_out_nis_against_an_independent_computation():
    rng = np.random.default_rng(4)
    n = 40
    a = rng.normal(size=(n, 3, 3)) * 1e-5
    offset = np.einsum("nij,nkj->nik", a, a)  # J P J^T
    present = np.ones((n, 3), bool)
    present[:5, 2] = False  # readings without a zenith
    error = rng.normal(size=(n, 3)) * 2e-5
    error[~present] = 0.0
    distance = rng.uniform(1.0, 5.0, n)
    direction = rng.normal(size=(n, 3)) * 0.1
    noise = TrackerNoise((5e-6, 2e-6, 3e-6), (1e-6, 0.0, 0.0), 1e-4)
    st = ReadingStatistics("T1", "spherical", error, present, np.zeros((n, 3, 3)), distance, direction,
                           offset=offset)
    for dof, motion_dof in ((None, None), (4.5, None), (None, 3.0), (4.5, 3.0)):
        nis, k = held_out_nis(st, NoiseModel({"T1": noise}, dof, None, motion_dof))
        for i in range(n):
            c = np.flatnonzero(present[i])
            sigma = np.array(noise.floor) + np.array(noise.per_metre) * distance[i]
            r = np.diag(sigma ** 2) + noise.sigma_time_s ** 2 * np.outer(direction[i], direction[i])
            s = (r + offset[i])[np.ix_(c, c)]
            d2 = float(error[i, c] @ np.linalg.inv(s) @ error[i, c])
            p = len(c)
            # Welch-Satterthwaite (GUM G.2b) over the path's share of S and the reading's
            path_share = np.trace(np.linalg.inv(s) @ offset[i][np.ix_(c, c)]) / p
            inverse = (0.0 if dof is None else (1 - path_share) ** 2 / dof) \
                + (0.0 if motion_dof is None else path_share ** 2 / motion_dof)
            expected = d2 if inverse == 0.0 else stats.chi2.isf(stats.f.sf(d2 / p, p, 1.0 / inverse), p)
            assert k[i] == p
            assert nis[i] == pytest.approx(expected, rel=1e-9)


def _moving_mean(log, scene, options, model):
    st = predictive_statistics(log, scene, options, model)
    nis = np.concatenate([held_out_nis(s, model)[0] for s in st])
    speed = np.concatenate([s.speed for s in st])
    moving = speed >= 0.005  # the validation's bands above rest: the readings the moving densities govern
    return float(np.mean(nis[moving])), int(moving.sum())


def test_densities_far_too_small_are_matched_back_to_a_held_out_nis_of_three():
    """The cube at 30 Hz, as the real stream (a held-out reading's prediction is then mostly the path's own
    covariance), with moving densities a quarter of the estimate's: the held-out NIS far above 3; the match
    scales them up and brings it back near 3."""
    sim = simulate("cube", seed=1002, rate_scale=0.03)
    options = SmootherOptions(progress=False)
    model = estimate_noise(sim.log, sim.scene, options, predictive=0, max_iterations=3,
                           motion_dof=None).model  # a Gaussian motion: its NIS answers the densities fully
    low = replace(model, psd={m: (q * 0.25 if m != "rest" else q) for m, q in model.psd.items()})
    before, n = _moving_mean(sim.log, sim.scene, options, low)
    matched, info = matched_density_scales(sim.log, sim.scene, options, low,
                                           predictive_statistics(sim.log, sim.scene, options, low),
                                           speed_schedule=False)  # the moving group (the speed classes: their own test)
    assert before > 3.0 + 5 * np.sqrt(6.0 / n)
    assert info["moving"]["scale"] > 1.6
    assert info["moving"]["readings"] == n
    assert matched.psd["ca"] == pytest.approx(low.psd["ca"] * info["moving"]["scale"])
    after, _ = _moving_mean(sim.log, sim.scene, options, matched)
    assert abs(after - 3.0) < 5 * np.sqrt(6.0 / n) + 0.15 * 3.0
    assert abs(after - 3.0) < abs(before - 3.0) / 2


def test_densities_more_than_the_clamp_off_are_matched_in_rounds():
    """Moving densities a tenth of the estimate's: one round's scale stops at its clamp (1.6^2), the next goes on
    from there, and the held-out NIS comes back near 3, nearer than after the first round."""
    sim = simulate("cube", seed=1002, rate_scale=0.03)
    options = SmootherOptions(progress=False)
    model = estimate_noise(sim.log, sim.scene, options, predictive=0, max_iterations=3, motion_dof=None).model
    low = replace(model, psd={m: (q * 0.1 if m != "rest" else q) for m, q in model.psd.items()})
    stats = predictive_statistics(sim.log, sim.scene, options, low)
    once, _ = matched_density_scales(sim.log, sim.scene, options, low, stats, speed_schedule=False)
    matched, rounds = iterated_density_match(sim.log, sim.scene, options, low, stats, speed_schedule=False)
    assert rounds[0][0]["moving"]["scale"] == pytest.approx(1.6 ** 2)
    assert len(rounds) >= 2
    total = np.prod([r["moving"]["scale"] for r, _ in rounds if "moving" in r])
    assert matched.psd["ca"] == pytest.approx(low.psd["ca"] * total)
    after_once, n = _moving_mean(sim.log, sim.scene, options, once)
    after, _ = _moving_mean(sim.log, sim.scene, options, matched)
    assert abs(after - 3.0) < 5 * np.sqrt(6.0 / n) + 0.15 * 3.0
    assert abs(after - 3.0) < abs(after_once - 3.0)


def test_a_log_whose_readings_decide_their_predictions_keeps_its_densities():
    """The cube at 1 kHz: a held-out reading is predicted by its neighbours 1 ms away, its NIS hardly moves with the
    densities (less than MIN_RESPONSE over 1/1.6..1.6), and the match leaves them as Förstner's update gave them,
    speed classes and all (the default schedule)."""
    sim = simulate("cube", seed=1003, duration_scale=0.06)
    options = SmootherOptions(progress=False)
    model = estimate_noise(sim.log, sim.scene, options, predictive=0, max_iterations=3).model
    matched, info = matched_density_scales(sim.log, sim.scene, options, model,
                                           predictive_statistics(sim.log, sim.scene, options, model))
    assert info == {}
    assert matched.psd == model.psd and matched.speed_scales is None


def _plateau_then_fall(z, plateau_until, level):
    """Held-out NIS at rest as a function of the rest density's log scale ``u``: flat at ``level`` times ``z`` up
    to ``plateau_until`` (the readings decide the stand-still's path), then falling as ``exp(-(u - u0))``."""
    return lambda u: z * level * math.exp(-max(u - plateau_until, 0.0))


def test_a_rest_density_that_moves_its_nis_only_decades_away_is_found_by_the_search():
    """The held-out NIS at rest 1.5x its dof and flat around the estimate (the line of the local match sees no
    response): the bracketed search finds the log scale where its mean is the dof, 3 + ln 1.5, within a
    fraction of the search's step; counted against a brute-force scan of the same response."""
    z = np.random.default_rng(7).chisquare(3, 400)
    z = z / z.mean()
    rows = np.ones(len(z), bool)
    response = _plateau_then_fall(z, 3.0, 1.5 * 3.0)
    bounds = (math.log(1e-3), math.log(1e3))  # down to REST_SEARCH_DOWN, up to the CV density 1e3 x the rest's
    u, log_sigma, tried = _bracketed_scale(response, rows, 3.0, float(np.mean(response(0.0))), bounds)
    grid = np.linspace(0.0, math.log(1e3), 20001)
    scan = grid[np.argmin([abs(np.mean(response(g)) - 3.0) for g in grid])]
    assert u == pytest.approx(scan, abs=0.05)
    assert u == pytest.approx(3.0 + math.log(1.5), abs=0.05)
    assert 0.0 < log_sigma < 0.1  # sqrt(2 * 3 / 400) / 3 over a slope of 1
    assert len(tried) <= SEARCH_STEPS + 1


def test_the_rest_search_leaves_a_density_whose_nis_is_right_or_out_of_reach():
    z = np.random.default_rng(8).chisquare(3, 400)
    z = z / z.mean()
    rows = np.ones(len(z), bool)
    bounds = (math.log(1e-3), math.log(1e3))
    right = _plateau_then_fall(z, 3.0, 3.0)
    assert _bracketed_scale(right, rows, 3.0, float(np.mean(right(0.0))), bounds) is None
    # too tight at rest even at the CV density (the readings' own noise too small there): nothing to match
    never = _plateau_then_fall(z, 100.0, 6.0)
    assert _bracketed_scale(never, rows, 3.0, float(np.mean(never(0.0))), bounds) is None
    # too loose: searched downwards, found where the (rising) NIS reaches the dof
    loose = lambda u: z * 2.0 * math.exp(-u)  # noqa: E731 - the NIS grows as the density shrinks
    u, _, _ = _bracketed_scale(loose, rows, 3.0, float(np.mean(loose(0.0))), bounds)
    assert u == pytest.approx(-math.log(1.5), abs=0.05)
