"""A thousand static points: the default calibration engine keeps the problem where the GTSAM engine lost it.

Three spherical trackers with angles (1 um ranges, 5 urad angles) read 1,001 points on three known planes, T2's
and T3's positions estimated, their rotations held (the 1e-9 prior of a held component).  The GTSAM engine's
multifrontal Cholesky refused every step of this problem (docs/multilateration.md): ``auto`` takes the batched
engine, whose square-root elimination converges, and the GTSAM engine now takes its steps by QR (the
whitened Jacobian's condition number, not its square) and converges to the same solution.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from lt_graph.graph import batched_calibration
from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.models.spherical import reading_from_point
from lt_graph.sim.multilateration import TRACKERS, simulate


def _thousand_points():
    sim = simulate(seed=0, points_per_plane=333, ranges="absolute")
    rng = np.random.default_rng(5)
    log = sim.log
    centres = np.array([c for _, c, _ in TRACKERS[:3]])[log.tracker]
    r, azimuth, zenith = reading_from_point(sim.truth.position_m[log.point] - centres)
    log = replace(log, range_m=r + rng.normal(0.0, 1e-6, len(r)), azimuth_rad=azimuth + rng.normal(0.0, 5e-6, len(r)),
                  zenith_rad=zenith + rng.normal(0.0, 5e-6, len(r)))
    scene = replace(sim.scene, trackers=tuple(replace(t, sigma_azimuth_rad=5e-6, sigma_zenith_rad=5e-6)
                                              for t in sim.scene.trackers))
    return sim, log, scene


def test_a_thousand_points_with_angles_calibrate_to_the_truth():
    sim, log, scene = _thousand_points()
    assert batched_calibration.supported(log, scene)
    result = calibrate(log, scene, CalibrationOptions(progress=False))
    assert result.parameters.rms_whitened < 1.5
    assert not any(w.startswith(("not converged", "poor fit")) for w in result.warnings)
    truth = {p.name: np.atleast_1d(p.value) for p in sim.truth_parameters.parameters}
    z = np.concatenate([(np.atleast_1d(p.value) - truth[p.name]) / np.atleast_1d(p.sigma)
                        for p in result.parameters.parameters if p.name in truth])
    assert len(z) == 6 and np.max(np.abs(z)) < 4.5, z


def test_the_gtsam_engine_reaches_the_same_solution():
    _, log, scene = _thousand_points()
    results = {e: calibrate(log, scene, CalibrationOptions(progress=False, engine=e)) for e in ("gtsam", "batched")}
    gtsam_result = results["gtsam"]
    assert not any(w.startswith(("not converged", "poor fit")) for w in gtsam_result.warnings)
    batched = {p.name: p for p in results["batched"].parameters.parameters}
    for p in gtsam_result.parameters.parameters:
        if p.name.endswith(".position_m") and p.sigma is not None:
            q = batched[p.name]
            assert np.all(np.abs(np.subtract(p.value, q.value)) < 1e-3 * np.asarray(q.sigma)), p.name
            np.testing.assert_allclose(p.sigma, q.sigma, rtol=1e-4)
