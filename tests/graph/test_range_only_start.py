"""Range-only calibration from guesses far from the truth: the points placed again from their ranges with the
solution's poses until the fit is good (calibration._replace_range_points).

The tracker guesses here are 0.3 m off (the prior says so: position_sigma_m = 0.3).  From them eq. (2)-(5) place
the points decimetres off and the first joint solve stops in a local minimum (whitened RMS 146 and 123 for these
seeds); the points placed again with that solution's poses lead to the truth.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from lt_graph.graph.calibration import POOR_FIT, CalibrationOptions, calibrate
from lt_graph.sim.multilateration import simulate


def _far(seed: int, off: float):
    sim = simulate(seed=seed)
    rng = np.random.default_rng(seed + 100)
    trackers = tuple(t if t.reference else replace(t, position_m=tuple(np.array(t.position_m) + rng.normal(0, off, 3)),
                                                     position_sigma_m=off) for t in sim.scene.trackers)
    return sim, replace(sim.scene, trackers=trackers)


@pytest.mark.parametrize("seed", [1, 3])
def test_guesses_a_third_of_a_metre_off_reach_the_truth(seed):
    sim, scene = _far(seed, 0.3)
    first = calibrate(sim.log, scene, CalibrationOptions(progress=False), initial_points=None)
    assert first.parameters.rms_whitened < POOR_FIT
    assert len(first.stages) >= 3  # the first solve, at least one more, the marginals
    assert any("placed again from the ranges" in w for w in first.warnings)
    truth = {p.name: np.atleast_1d(p.value) for p in sim.truth_parameters.parameters}
    for p in first.parameters.parameters:
        if p.name in truth:
            z = (np.atleast_1d(p.value) - truth[p.name]) / np.atleast_1d(p.sigma)
            assert np.max(np.abs(z)) < 4.5, (p.name, z)


def test_the_first_solve_alone_is_the_local_minimum():
    """What the restart repairs: the same start with the points held to the first placement's solve."""
    from lt_graph.graph.calibration import target_points

    sim, scene = _far(1, 0.3)
    stuck = calibrate(sim.log, scene, CalibrationOptions(progress=False), initial_points=target_points(sim.log, scene))
    assert stuck.parameters.rms_whitened > 10 * POOR_FIT
