"""The validation report's advice for a failing speed band (lt_graph.report.validation.failing_band)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
from scipy import stats

from lt_graph.graph.validation import nis_statistics, verdict_of
from lt_graph.report.validation import failing_band, verdict_words


def _result(rest_scale: float, slow_scale: float = 1.0):
    rng = np.random.default_rng(7)
    speed = np.concatenate([np.full(3000, 0.3), np.full(200, 0.001), np.full(100, 0.02)])
    nis = stats.chi2.rvs(3, size=len(speed), random_state=rng)
    nis[3000:3200] *= rest_scale
    nis[3200:] *= slow_scale
    dof = np.full(len(speed), 3)
    statistics = nis_statistics(nis, nis, dof, speed)
    verdict, reason = verdict_of(statistics)
    return SimpleNamespace(statistics=statistics, verdict=verdict, reason=reason)


def test_a_too_wide_rest_band_is_named_and_the_rest_mode_suggested():
    result = _result(rest_scale=0.3)
    assert result.verdict == "sigmas too large"
    assert failing_band(result) == ("rest", "sigmas too large")
    assert "--rest-speed" in verdict_words(result)


def test_a_too_wide_slow_band_suggests_a_higher_rest_speed_and_a_pass_suggests_nothing():
    result = _result(rest_scale=1.0, slow_scale=0.3)
    assert failing_band(result) == ("slow", "sigmas too large")
    assert "higher --rest-speed" in verdict_words(result)
    fine = _result(rest_scale=1.0)
    assert fine.verdict == "consistent" and failing_band(fine) is None
    assert "--rest-speed" not in verdict_words(fine)
