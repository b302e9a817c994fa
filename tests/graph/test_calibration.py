"""Self-calibration (Zhuang et al. section 3) in the graph: one-shot and two-stage, unbounded sigmas, the CLI."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from lt_graph.cli import main
from lt_graph.graph.calibration import (CalibrationOptions, calibrate, calibrated_scene, plane_residuals,
                                        register_points)
from lt_graph.io.scene import Scene
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.sim import write_simulation
from lt_graph.report.zhuang import known_planes
from lt_graph.sim.multibeam import simulate


def _z_scores(result, truth) -> np.ndarray:
    values = {p.name: p.value for p in truth.parameters}
    out = []
    for p in result.parameters.parameters:
        if p.name in values and p.sigma is not None and not p.name.endswith(".normal"):
            error = np.atleast_1d(np.asarray(p.value, float) - np.asarray(values[p.name], float))
            out += list(error / np.atleast_1d(np.asarray(p.sigma, float)))
    return np.array(out)


@pytest.fixture(scope="module")
def simulation():
    return simulate(seed=5, points_per_plane=12)


def test_register_points_recovers_a_rigid_motion():
    rng = np.random.default_rng(0)
    source = rng.normal(size=(20, 3))
    rotation = rotation_from_rpy(0.3, -0.2, 1.1)
    translation = np.array([0.5, -1.0, 2.0])
    found_rotation, found_translation = register_points(source, source @ rotation.T + translation)
    assert np.allclose(found_rotation, rotation, atol=1e-12)
    assert np.allclose(found_translation, translation, atol=1e-12)


def test_one_shot_recovers_the_instruments_within_their_sigmas(simulation):
    """Known planes, angles and distances: 42 parameter components, errors consistent with the marginal sigmas."""
    result = calibrate(simulation.log, known_planes(simulation.scene, simulation.truth_parameters), CalibrationOptions(progress=False))
    z = _z_scores(result, simulation.truth_parameters)
    assert len(z) == 42
    assert np.sqrt(np.mean(z ** 2)) < 1.6  # 1 for a consistent estimate; 42 draws
    assert np.max(np.abs(z)) < 4.0
    assert 0.6 < result.parameters.rms_whitened < 1.2  # uniform noise, sigmas a / sqrt(3): ~0.8 expected
    assert result.observability.rank == result.observability.n_parameters == 42
    assert 1e3 < result.observability.condition_number < 1e5  # Zhuang sec. 4.1: 10^3-10^4 (here ~1.4e4)
    truth = simulation.truth.position_m
    errors = np.linalg.norm(np.array([result.points[j] for j in sorted(result.points)]) - truth, axis=1)
    assert errors.mean() < 40e-6  # angles 17 urad at ~1 m, three trackers


def test_two_stage_holds_stage_one_and_refines_translations(simulation):
    """Stage 1 per tracker, stage 2 translations + offsets: the result carries both stages' quantities."""
    scene = known_planes(simulation.scene, simulation.truth_parameters)
    result = calibrate(simulation.log, scene, CalibrationOptions(procedure="two-stage", progress=False))
    names = [s.name for s in result.stages]
    assert names[:3] == ["stage 1, T1 alone", "stage 1, T2 alone", "stage 1, T3 alone"]
    assert names[3].startswith("stage 2")
    parameters = result.parameters
    assert np.all(np.isfinite(parameters["T2.rotation_rpy_deg"].sigma))  # from stage 1, not the held 1e-9
    assert float(np.min(parameters["T2.rotation_rpy_deg"].sigma)) > 1e-4
    truth = {p.name: p.value for p in simulation.truth_parameters.parameters}
    for tracker in ("T2", "T3"):
        assert np.linalg.norm(parameters[f"{tracker}.position_m"].value - truth[f"{tracker}.position_m"]) < 2e-3
    assert result.observability.n_parameters == 9  # two translations and three offsets
    assert any("conditional" in w for w in result.warnings)


def test_plane_residuals_are_the_roughness(simulation):
    result = calibrate(simulation.log, known_planes(simulation.scene, simulation.truth_parameters), CalibrationOptions(progress=False))
    residuals = plane_residuals(result, simulation.log)
    assert set(residuals) == {"P1", "P2", "P3"}
    for values in residuals.values():
        assert len(values) == 12
        assert np.sqrt(np.mean(values ** 2)) < 12e-6  # roughness U(+-10 um): rms 5.8 um, plus the points' error


def test_calibrated_scene_carries_the_values(simulation):
    result = calibrate(simulation.log, known_planes(simulation.scene, simulation.truth_parameters), CalibrationOptions(progress=False))
    scene = calibrated_scene(simulation.scene, result.parameters)
    assert np.allclose(scene.tracker("T2").position_m, result.parameters["T2.position_m"].value)
    assert scene.tracker("T3").range_offset_m == pytest.approx(result.parameters["T3.range_offset_m"].value)
    assert scene.tracker("T1").alignment["mirror_center_x_m"] == pytest.approx(
        result.parameters["T1.alignment.mirror_center_x_m"].value)


def test_an_undetermined_parameter_is_reported_unbounded(simulation):
    """A latency on a static log: no reading moves it; its sigma is null with the reason, not the prior's 1e-5."""
    scene = known_planes(simulation.scene, simulation.truth_parameters)
    scene = Scene((replace(scene.trackers[0], latency_sigma_s=1e-5),) + scene.trackers[1:], scene.planes, None)
    result = calibrate(simulation.log, scene, CalibrationOptions(progress=False))
    latency = result.parameters["T1.latency_s"]
    assert np.isnan(latency.sigma) and "not determined by the data" in latency.reason
    assert result.observability.rank == result.observability.n_parameters - 1
    assert result.observability.directions[-1] == {"T1.latency_s": 1.0}
    assert any("T1.latency_s" in w for w in result.warnings)
    assert np.isfinite(result.parameters["T2.range_offset_m"].sigma)


def test_cli_calibrate_and_observability(tmp_path, capsys):
    simulation = simulate(seed=2, points_per_plane=8)
    write_simulation(tmp_path / "in", simulation)
    log, scene = str(tmp_path / "in" / "log.csv"), str(tmp_path / "in" / "scene.toml")
    assert main(["calibrate", log, "--scene", scene, "--out", str(tmp_path / "cal")]) == 0
    parameters = json.loads((tmp_path / "cal" / "parameters.json").read_text())
    assert parameters["format"] == "lt-graph parameters v1"
    assert {"T2.position_m", "P1.normal", "T1.alignment.mirror_center_x_m"} <= {p["name"] for p in parameters["parameters"]}
    observability = json.loads((tmp_path / "cal" / "observability.json").read_text())
    assert observability["n_parameters"] == 51 and observability["rank"] == 51
    assert "<img" in (tmp_path / "cal" / "report.html").read_text()
    assert main(["observability", log, "--scene", scene, "--out", str(tmp_path / "obs")]) == 0
    again = json.loads((tmp_path / "obs" / "observability.json").read_text())
    assert again["n_parameters"] == 51 and len(again["singular_values"]) == 51


def test_cli_calibrate_refuses_a_kinematic_log(tmp_path, capsys):
    from lt_graph.sim.cube import simulate as cube

    write_simulation(tmp_path / "in", cube(seed=1, duration_scale=0.02))
    code = main(["calibrate", str(tmp_path / "in" / "log.csv"), "--scene", str(tmp_path / "in" / "scene.toml"),
                 "--out", str(tmp_path / "out")])
    assert code == 2
    message = capsys.readouterr().err
    assert "log.csv:" in message and "kinematic" in message
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------ Zhuang's stage 1
def _stage_one(sim, k: int):
    """Stage 1 of the two-stage procedure for tracker k exactly as ``_two_stage`` runs it (planes known)."""
    from lt_graph.graph.calibration import _alone

    scene = known_planes(sim.scene, sim.truth_parameters)
    sub = Scene((scene.tracker(sim.log.tracker_ids[k]),), scene.planes, None)
    one = _alone(sim.log, k)
    return one, sub, calibrate(one, sub, CalibrationOptions(progress=False))


def test_stage_one_is_the_least_squares_solution_and_its_errors_are_its_sigmas():
    """Zhuang's stage 1 (one tracker alone: its pose, mirror parameters and beam-length offset from its own angles
    and distances, the planes known) leaves the rotations and mirror parameters mrad off the truth with 17 urad
    of angle noise.  That is the problem's, not a defect: an independent solve of the same problem
    (``scipy.optimize.least_squares``, residuals in reading space, finite-difference Jacobians:
    ``_zhuang_setups.independent_stage_one``) reaches the same parameters to a small fraction of their sigmas
    with the same sigmas, the fit is at the noise (whitened RMS below 1: each point's three readings and three
    coordinates leave only its plane constraint as redundancy), and the errors are within their sigmas
    (docs/zhuang.md has the measurements)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    import _zhuang_setups as Z
    from lt_graph.models import gimbal_mirror

    sim = simulate(seed=0, points_per_plane=6)
    one, sub, graph = _stage_one(sim, 1)
    tid = "T2"
    found = {p.name: p for p in graph.parameters.parameters}
    independent = Z.independent_stage_one(one, sub, 0)
    assert independent["status"] > 0
    names = gimbal_mirror.PARAMETER_NAMES
    params = np.array([found[f"{tid}.alignment.{n}"].value for n in names], float)
    sigmas = np.array([found[f"{tid}.alignment.{n}"].sigma for n in names], float)
    assert np.all(np.abs(params - independent["params"]) < 0.1 * sigmas)  # measured <= 0.01 sigma
    at = len(independent["names"]) - 10
    assert independent["sigma"][at:at + 9] == pytest.approx(sigmas, rel=0.02)  # measured 0.1 %
    position = np.asarray(found[f"{tid}.position_m"].value, float)
    assert np.all(np.abs(position - independent["position"]) < 0.1 * np.asarray(found[f"{tid}.position_m"].sigma))
    rotation = rotation_from_rpy(*np.radians(found[f"{tid}.rotation_rpy_deg"].value))
    rotation_sigma = np.radians(np.asarray(found[f"{tid}.rotation_rpy_deg"].sigma, float))
    apart = np.arccos(np.clip((np.trace(rotation.T @ independent["rotation"]) - 1) / 2, -1, 1))
    assert apart < 0.1 * rotation_sigma.min()  # measured 19 urad against 1.0 mrad
    offset = found[f"{tid}.range_offset_m"]
    assert abs(offset.value - independent["offset"]) < 0.1 * offset.sigma
    # the fit is at the noise, on both solvers
    assert graph.parameters.rms_whitened < 1.0
    assert graph.parameters.rms_whitened == pytest.approx(independent["rms_whitened"], rel=0.01)
    # the errors against the truth are mrad, and within their sigmas
    truth = {p.name: p.value for p in sim.truth_parameters.parameters}
    true_rotation = rotation_from_rpy(*np.radians(truth[f"{tid}.rotation_rpy_deg"]))
    error = np.arccos(np.clip((np.trace(rotation.T @ true_rotation) - 1) / 2, -1, 1))
    assert error > 20 * (30e-6 / np.sqrt(3))  # far above the angle noise: measured 2.2 mrad
    z = _z_scores(graph, sim.truth_parameters)
    assert len(z) == 16 and np.all(np.abs(z) < 4.0)  # measured at most 2.4


def test_stage_one_errors_are_unit_normal_in_their_sigmas_across_seeds():
    """Over the three trackers of seeds 0-3 (12 points per plane), stage 1's 252 errors / sigmas (poses, offsets,
    mirror parameters) have an RMS near 1: the sigmas are honest and the errors are the data's (docs/zhuang.md)."""
    scores, fits = [], []
    for seed in range(4):
        sim = simulate(seed=seed, points_per_plane=12)
        for k in range(3):
            _, _, result = _stage_one(sim, k)
            fits.append(result.parameters.rms_whitened)
            scores.append(_z_scores(result, sim.truth_parameters))
    scores = np.concatenate(scores)
    assert len(scores) == 4 * (10 + 16 + 16)
    assert 0.7 < np.sqrt(np.mean(scores ** 2)) < 1.3
    assert np.abs(scores).max() < 4.5
    assert max(fits) < 1.0


def test_initial_points_are_one_shot_only(simulation):
    scene = known_planes(simulation.scene, simulation.truth_parameters)
    with pytest.raises(ValueError, match="one-shot"):
        calibrate(simulation.log, scene, CalibrationOptions(procedure="two-stage", progress=False),
                  initial_points={0: np.zeros(3)})
