"""The gimbal-mirror readings' noise J S J^T is taken at the calibration's estimate, not at the scene's guesses.

Made at the guesses (beam direction ~10 mrad off, Zhuang's practical range), J S J^T turns the 70 um
angle axis of the noise into the 0.6 um range direction; the Monte Carlo of ``multibeam`` then gave a
parameter ANEES of 53.3 for d = 51 (band [49.0, 53.0], 100 runs), 50.0 with the noise at the estimate.
"""

import numpy as np

from factors.distance_sphere import gimbal_reading_noise
from lt_graph.graph import keys as K
from lt_graph.graph.build import build
from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.models import gimbal_mirror
from lt_graph.sim import simulate


def _covariance(noise) -> np.ndarray:
    r = noise.R()
    return np.linalg.inv(r.T @ r)


def _ratios(a, b) -> np.ndarray:
    """Eigenvalues of cov(a)^-1 cov(b): 1 where the two noise models agree."""
    return np.linalg.eigvals(np.linalg.solve(_covariance(a), _covariance(b))).real


def test_the_final_graph_weighs_the_readings_at_the_estimate():
    sim = simulate("multibeam", seed=3, points_per_plane=6)
    result = calibrate(sim.log, sim.scene, CalibrationOptions(progress=False, marginals=False))
    i = 2
    tracker = sim.scene.trackers[i]
    rows = list(result.model.reading_rows)
    for row in np.flatnonzero(sim.log.tracker == sim.log.tracker_ids.index(tracker.id))[:3]:
        reading = sim.log.range_m[row], sim.log.azimuth_rad[row], sim.log.zenith_rad[row]
        used = result.model.graph.at(int(result.model.reading_factors[rows.index(int(row))])).noiseModel()
        at_estimate = gimbal_reading_noise(*reading, tracker.measurement_sigmas, result.values.atVector(K.mirror(i)),
                                           result.values.atDouble(K.offset(i)))
        at_guess = gimbal_reading_noise(*reading, tracker.measurement_sigmas,
                                        gimbal_mirror.params_from_dict(tracker.alignment), tracker.range_offset_m)
        assert np.abs(_ratios(at_estimate, used) - 1).max() < 0.01  # at the first solution, one noise pass
        assert np.abs(_ratios(at_estimate, at_guess) - 1).max() > 0.2
    # the priors stay the scene's guesses
    plain = build(sim.log, sim.scene)
    reweighted = build(sim.log, sim.scene, noise_values=result.values)
    for index in plain.prior_factors:
        assert plain.graph.at(int(index)).error(result.values) == reweighted.graph.at(int(index)).error(result.values)


def test_the_smoother_weighs_gimbal_readings_at_its_solution_too():
    from lt_graph.graph.smoother import SmootherOptions, smooth

    sim = simulate("multibeam", seed=4, points_per_plane=6)
    result = smooth(sim.log, sim.scene, SmootherOptions(progress=False, marginals=False))
    assert len(result.solves) == 2  # the solve, then the one with the noise at its solution
    i = 1
    tracker = sim.scene.trackers[i]
    rows = list(result.model.reading_rows)
    row = int(np.flatnonzero(sim.log.tracker == i)[0])
    reading = sim.log.range_m[row], sim.log.azimuth_rad[row], sim.log.zenith_rad[row]
    used = result.model.graph.at(int(result.model.reading_factors[rows.index(row)])).noiseModel()
    first = result.solves[0].values
    at_first = gimbal_reading_noise(*reading, tracker.measurement_sigmas, first.atVector(K.mirror(i)),
                                    first.atDouble(K.offset(i)))
    np.testing.assert_allclose(_ratios(at_first, used), 1.0, atol=1e-9)
