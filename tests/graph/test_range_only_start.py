"""Range-only calibration from guesses far from the truth: the points placed again from their ranges with the
solution's poses until the fit is good (calibration._replace_range_points).

The tracker guesses here are 0.3 m off (the prior says so: position_sigma_m = 0.3).  From them eq. (2)-(5) place
the points decimetres off and the first joint solve stops in a local minimum; the points placed again with that
solution's poses lead to the truth (docs/multilateration.md has the measurements).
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


def test_a_poor_fit_that_restarts_do_not_mend_stops_after_one_and_says_so():
    """The range noise and the plane roughness understated tenfold (four trackers: the ranges are redundant):
    the fit is poor wherever the points start, so one restart shows it is no local minimum, and the loop stops."""
    sim = simulate(seed=2, trackers=4)
    scene = replace(sim.scene, trackers=tuple(replace(t, sigma_range_m=t.sigma_range_m / 10)
                                              for t in sim.scene.trackers),
                    planes=tuple(replace(p, roughness_m=p.roughness_m / 10) for p in sim.scene.planes))
    result = calibrate(sim.log, scene, CalibrationOptions(progress=False))
    assert result.parameters.rms_whitened > POOR_FIT
    assert len(result.stages) == 3  # the first solve, one restart, the marginals
    text = next(w for w in result.warnings if "placed again" in w)
    assert "is not the points' starts" in text and "away from the fit" not in text
    assert any(w.startswith("poor fit") for w in result.warnings)


def test_warnings_reach_parameters_json_whatever_the_observability_says():
    """An iteration limit's warning (and any other) is in ``parameters.extra['warnings']``, not only in the result."""
    sim = simulate(seed=0)
    result = calibrate(sim.log, sim.scene, CalibrationOptions(progress=False, max_iterations=1))
    assert any(w.startswith("not converged") for w in result.warnings)
    assert result.parameters.extra["warnings"] == result.warnings
    settled = calibrate(sim.log, sim.scene, CalibrationOptions(progress=False))
    assert not any(w.startswith("not converged") for w in settled.warnings)


def test_a_restart_that_reaches_the_truth_leaves_no_false_not_converged():
    """Guesses 1 m off, seed 1: the first solve stops at the iteration limit, a restart converges to the truth; the
    discarded solve's limit is not reported as the result's."""
    sim, scene = _far(1, 1.0)
    result = calibrate(sim.log, scene, CalibrationOptions(progress=False))
    assert result.parameters.rms_whitened < POOR_FIT
    assert not any(w.startswith("not converged") for w in result.warnings), result.warnings
    assert any("away from the fit the data allow" in w for w in result.warnings)
