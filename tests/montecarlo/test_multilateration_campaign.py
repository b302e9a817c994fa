"""The range-only multilateration campaign (issue [5/5]): 100 seeds of three relative-range trackers on three
known planes, the calibrated positions and beam-length offsets scored against the truth.

The issue's target: the parameters' ANEES (d = 9: T2's and T3's positions, three offsets) inside the chi-square
95 % band of 100 runs, [8.19, 9.85].  The simulated noise is the scene's own (Gaussian ranges, Gaussian plane
roughness), so the band holds on any machine; the seeds are fixed, so the test is deterministic.
"""

from __future__ import annotations

import numpy as np

from lt_graph.montecarlo import run_campaign


def test_one_hundred_seeds_are_consistent_inside_the_95_percent_band():
    campaign = run_campaign("multilateration", 100, jobs=1, progress=False)
    summary = campaign.methods["calibrate:one-shot"]
    assert summary.runs == 100 and summary.failed == 0
    q = summary.parameters
    assert np.all(q.dof == 9)
    assert q.consistency.lower <= q.consistency.anees <= q.consistency.upper, q.consistency
    assert q.verdict.label == "consistent"


def test_absolute_ranges_have_no_offsets_to_estimate():
    campaign = run_campaign("multilateration", 30, jobs=1, options={"ranges": "absolute"}, progress=False)
    q = campaign.methods["calibrate:one-shot"].parameters
    assert np.all(q.dof == 6)  # T2's and T3's positions only
    assert q.consistency.lower <= q.consistency.anees <= q.consistency.upper, q.consistency
