"""Range-only spherical trackers (interferometers) on points of three known planes: the classic multilateration
set-up (Zhuang et al. section 3.2, Theorem 4), through ``calibrate`` and ``observability``.

The set-up is ``lt-graph simulate multilateration`` (:mod:`lt_graph.sim.multilateration`): three relative-range trackers not on one line (T1 the reference; T2, T3 placed by
5 mm priors), every beam-length offset estimated (1 mm priors), three known planes with several points each,
1 um range noise, 5 um plane roughness.  The scene states no angle sigmas (the log holds no angle).  The trackers
stand about 0.1-0.3 m above z = 0 and every point lies below them, so the mirror root of each point (through the
trackers' plane) is the wrong one by 0.5 m or more: the initial points must come from the ranges and the planes.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lt_graph.cli import main
from lt_graph.errors import InputError
from lt_graph.graph.calibration import CalibrationOptions, calibrate, target_points
from lt_graph.graph.initial_points import range_points
from lt_graph.graph.marginals import Marginals
from lt_graph.io.inputs import read_inputs
from lt_graph.io.log import Log, read_log
from lt_graph.io.scene import read_scene
from lt_graph.sim import multilateration, write_simulation

TRACKERS = multilateration.TRACKERS[:3]  # id, centre, true beam-length offset
SIGMA_RANGE_M = multilateration.SIGMA_RANGE_M
POSITION_SIGMA_M = multilateration.PRIOR_POSITION_M
OFFSET_SIGMA_M = multilateration.PRIOR_OFFSET_M


def simulate(out: Path, *, seed: int = 0, per_plane: int = 8, free_points: bool = True,
             trackers=TRACKERS, estimate_rotation: bool = False) -> dict[str, np.ndarray]:
    """``lt-graph simulate multilateration`` into ``out`` (its points renamed Q00, Q01, ..., in order; with
    ``estimate_rotation`` T2's and T3's rotations estimated too, 1 degree priors); the true points by id."""
    from dataclasses import replace

    sim = multilateration.simulate(seed=seed, points_per_plane=per_plane, trackers=len(trackers),
                                   free_points=2 if free_points else 0)
    ids = tuple(f"Q{j:02d}" for j in range(len(sim.log.point_ids)))
    scene = sim.scene
    if estimate_rotation:
        scene = replace(scene, trackers=tuple(t if t.reference else replace(t, rotation_sigma_rad=np.radians(1.0))
                                              for t in scene.trackers))
    write_simulation(out, replace(sim, log=replace(sim.log, point_ids=ids), scene=scene))
    return dict(zip(ids, sim.truth.position_m))


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def _errors_of(points: dict[int, np.ndarray], log: Log, truth: dict[str, np.ndarray]) -> np.ndarray:
    return np.array([np.linalg.norm(points[j] - truth[log.point_ids[j]]) for j in sorted(points)])


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    folder = tmp_path_factory.mktemp("range-only")
    truth = simulate(folder, seed=0)
    return folder, truth


# --------------------------------------------------------------------------- initial points


def test_initial_points_come_from_the_ranges_and_the_right_root(setup):
    """Multilateration (eq. 2-5) with the scene's guesses: within the guesses' reach (5 mm poses, 1 mm offsets),
    on the right side of the trackers' plane."""
    folder, truth = setup
    inputs = read_inputs(folder / "log.csv", folder / "scene.toml")
    assert inputs.scene.tracker("T2").sigma_azimuth_rad is None  # defect A: no angle sigma for range-only trackers
    points = target_points(inputs.log, inputs.scene)
    assert sorted(points) == list(range(len(inputs.log.point_ids)))
    errors = _errors_of(points, inputs.log, truth)
    assert errors.max() < 0.05
    # the choice mattered: every point's mirror image through the trackers' plane is far from the truth
    centres = np.array([c for _, c, _ in TRACKERS])
    normal = np.cross(centres[1] - centres[0], centres[2] - centres[0])
    normal /= np.linalg.norm(normal)
    for j, point in points.items():
        mirror = point - 2 * ((point - centres[0]) @ normal) * normal
        assert np.linalg.norm(mirror - truth[inputs.log.point_ids[j]]) > 0.5
        assert point[2] < 0  # below the trackers: rule 3 (the larger z) alone would have been wrong
    # the free points (no plane) follow the side of the points their planes placed (rule 2)
    free = [j for j, pid in enumerate(inputs.log.point_ids) if int(pid[1:]) >= 3 * 8]
    assert len(free) == 2 and all(np.linalg.norm(points[j] - truth[inputs.log.point_ids[j]]) < 0.05 for j in free)


def test_at_the_true_poses_the_initial_points_are_good_to_the_noise(tmp_path):
    """With the scene at the truth (poses and offsets), eq. (2)-(5) gives the points to the range noise's reach
    (l dl / r_z: well under 0.1 mm here); four trackers go through the least-squares branch."""
    four = TRACKERS + (("T4", (1.1, 1.3, 1.9), 1.1),)
    for trackers in (TRACKERS, four):
        truth = simulate(tmp_path, seed=3, trackers=trackers)
        scene = read_scene(tmp_path / "scene.toml")
        from dataclasses import replace

        exact = replace(scene, trackers=tuple(replace(t, position_m=c, range_offset_m=o)
                                              for t, (_, c, o) in zip(scene.trackers, trackers)))
        log = read_log(tmp_path / "log.csv", scene.tracker_ids, scene.plane_ids)
        errors = _errors_of(range_points(log, exact), log, truth)
        assert errors.max() < 1e-4, (len(trackers), errors.max())


def test_without_any_plane_or_angle_the_larger_z_root_is_taken(tmp_path):
    """Rule 3 of range_points (documented guess): nothing tells the side, the root with the larger world z."""
    truth = simulate(tmp_path, seed=1, per_plane=3)
    scene = read_scene(tmp_path / "scene.toml")
    log = read_log(tmp_path / "log.csv", scene.tracker_ids, scene.plane_ids)
    from dataclasses import replace

    free = replace(log, plane=np.full(len(log), -1), plane_ids=())
    points = range_points(free, replace(scene, planes=()))
    for j, point in points.items():
        assert point[2] > 0 and np.linalg.norm(point - truth[log.point_ids[j]]) > 0.5  # the mirror root, above


# --------------------------------------------------------------------------- calibrate and observability


def test_calibrate_cli_and_library_recover_the_offsets_positions_and_points(setup, tmp_path, capsys):
    """Theorem 4's set-up: T2, T3 positions and the three beam-length offsets from ranges on three known planes.

    The points' NEES bound is loose: their errors share the parameters' errors (docs/multilateration.md has the
    Monte Carlo campaign that tests the parameters' covariance over 100 seeds)."""
    folder, truth = setup
    out = tmp_path / "out"
    code, stdout, err = _run(["calibrate", folder / "log.csv", "--scene", folder / "scene.toml", "--out", out], capsys)
    assert code == 0, err
    assert "internal error" not in err
    parameters = {p["name"]: p for p in json.loads((out / "parameters.json").read_text())["parameters"]}
    z = []
    for i, (tid, centre, offset) in enumerate(TRACKERS):
        p = parameters[f"{tid}.range_offset_m"]
        z.append((p["value"] - offset) / p["sigma"])
        assert p["sigma"] < 0.2 * OFFSET_SIGMA_M  # determined by the data, not the prior
        if i:
            p = parameters[f"{tid}.position_m"]
            z += list((np.array(p["value"]) - np.array(centre)) / np.array(p["sigma"]))
    z = np.array(z)
    assert len(z) == 9 and np.max(np.abs(z)) < 4.0 and np.sqrt(np.mean(z ** 2)) < 2.0, z
    observability = json.loads((out / "observability.json").read_text())
    assert observability["rank"] == observability["n_parameters"] == 9 and observability["unobservable"] == []

    inputs = read_inputs(folder / "log.csv", folder / "scene.toml")
    result = calibrate(inputs.log, inputs.scene, CalibrationOptions(progress=False))
    library = {p.name: p.value for p in result.parameters.parameters}
    for name in ("T1.range_offset_m", "T2.position_m", "T3.position_m"):
        np.testing.assert_allclose(library[name], parameters[name]["value"], rtol=0, atol=1e-12)
    marginals = Marginals(result.model.graph, result.values)
    nees = []
    for j, key in result.model.point_keys.items():
        error = result.points[j] - truth[inputs.log.point_ids[j]]
        nees.append(float(error @ np.linalg.solve(marginals.covariance(key), error)))
    nees = np.array(nees)
    assert len(nees) == 26 and nees.max() < 20.0 and nees.mean() < 8.0, nees  # chi2(3): 99.98 % at 20
    assert max(_errors_of(result.points, inputs.log, truth)) < 1e-3


def test_observability_cli_names_the_range_only_null_space(tmp_path, capsys):
    """At the initial guess (points from the ranges): 9 determined components; with T2's and T3's rotations
    estimated as well, a range (|R^T (p - t)| = |p - t|) sees no rotation: rank 9 of 15, the six rotation
    components named in the null space."""
    simulate(tmp_path, seed=2)
    out = tmp_path / "out"
    code, _, err = _run(["observability", tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out],
                        capsys)
    assert code == 0, err
    result = json.loads((out / "observability.json").read_text())
    assert result["n_parameters"] == 9 and result["rank"] == 9 and result["unobservable"] == []
    assert 10 < result["condition_number"] < 1e4

    simulate(tmp_path, seed=2, estimate_rotation=True)
    code, _, err = _run(["observability", tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out],
                        capsys)
    assert code == 0, err
    result = json.loads((out / "observability.json").read_text())
    assert result["n_parameters"] == 15 and result["rank"] == 9
    named = {name for d in result["unobservable"] for name in d["direction"]}
    assert named == {f"{t}.rotation_rpy_deg[{i}]" for t in ("T2", "T3") for i in range(3)}
    assert "not determined by the data" in err


# --------------------------------------------------------------------------- points that cannot be placed


def _without_row(folder: Path, tracker: str, point: str) -> int:
    """Drop one tracker's reading of one point from the log; the line of the point's first remaining row."""
    lines = (folder / "log.csv").read_text().splitlines(keepends=True)
    kept = [line for line in lines if not line.startswith(("#", "time_s")) and f",{tracker}," in line
            and f",{point}," in line]
    assert len(kept) == 1
    lines.remove(kept[0])
    (folder / "log.csv").write_text("".join(lines))
    return next(n for n, line in enumerate(lines, start=1) if f",{point}," in line)


@pytest.mark.parametrize("command", ["calibrate", "observability"])
def test_a_point_ranged_by_two_trackers_only_exits_2(tmp_path, capsys, command):
    simulate(tmp_path, seed=4)
    line = _without_row(tmp_path, "T3", "Q05")
    out = tmp_path / "out"
    code, stdout, err = _run([command, tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out], capsys)
    assert code == 2, err
    assert err.startswith(f"lt-graph: {tmp_path / 'log.csv'}:{line}: point 'Q05' cannot be placed: it has no complete "
                          "reading (range, azimuth and zenith) and ranges from 2 trackers only (T1, T2)"), err
    assert "Traceback" not in err and err.count("\n") == 1
    assert not out.exists() or not any(out.iterdir())


def test_ranges_that_do_not_meet_exit_2_naming_the_point_and_line(tmp_path, capsys):
    """Spheres that miss each other by far more than the noise and the priors allow: T2's distance to Q07 read as
    0.2 m (its sphere reaches neither T1's nor T3's about the point).  A wrong range whose sphere still meets the
    others only moves the point: that is no input error (calibrate flags the poor fit)."""
    simulate(tmp_path, seed=4)
    lines = (tmp_path / "log.csv").read_text().splitlines(keepends=True)
    n = next(n for n, line in enumerate(lines) if ",T2," in line and ",Q07," in line)
    cells = lines[n].rstrip("\n").split(",")
    cells[2] = f"{0.2 - read_scene(tmp_path / 'scene.toml').tracker('T2').range_offset_m:.9f}"
    lines[n] = ",".join(cells) + "\n"
    (tmp_path / "log.csv").write_text("".join(lines))
    code, _, err = _run(["calibrate", tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out",
                         tmp_path / "out"], capsys)
    assert code == 2, err
    assert err.startswith(f"lt-graph: {tmp_path / 'log.csv'}:{n + 1}: point 'Q07' cannot be placed: the ranges of "
                          "T1, T2, T3 do not meet at one point"), err


def test_collinear_trackers_name_their_null_space_and_cannot_be_calibrated(tmp_path, capsys):
    simulate(tmp_path, seed=4)
    scene = tmp_path / "scene.toml"
    text = scene.read_text()
    start = text.index('id = "T3"')
    head, tail = text[:start], text[start:]
    line = next(x for x in tail.splitlines() if x.startswith("position_m"))
    t2 = 2 * np.array(read_scene(scene).tracker("T2").position_m)  # on the line T1-T2
    scene.write_text(head + tail.replace(line, f"position_m = [{', '.join(repr(float(x)) for x in t2)}]", 1))
    # observability names the null space (Theorem 1); a calibration cannot place the points and says so
    code, _, err = _run(["observability", tmp_path / "log.csv", "--scene", scene, "--out", tmp_path / "out"], capsys)
    assert code == 0, err
    findings = json.loads((tmp_path / "out" / "observability.json").read_text())["findings"]
    assert any("stand on one line" in f and "Theorem 1" in f and "(Q24, Q25) can turn about the line" in f
               for f in findings), findings
    code, _, err = _run(["calibrate", tmp_path / "log.csv", "--scene", scene, "--out", tmp_path / "cal"], capsys)
    assert code == 2 and "stand on one line" in err and "point 'Q00'" in err, err
    assert not (tmp_path / "cal").exists()


def test_two_stage_needs_angles(setup, tmp_path, capsys):
    folder, _ = setup
    code, _, err = _run(["calibrate", folder / "log.csv", "--scene", folder / "scene.toml", "--out", tmp_path / "o",
                         "--procedure", "two-stage"], capsys)
    assert code == 2 and "tracker T1 has no angle readings" in err and "Traceback" not in err, err


def test_library_raises_input_error_naming_the_point(tmp_path):
    simulate(tmp_path, seed=4)
    _without_row(tmp_path, "T1", "Q02")
    _without_row(tmp_path, "T2", "Q02")
    inputs = read_inputs(tmp_path / "log.csv", tmp_path / "scene.toml")
    with pytest.raises(InputError, match=r"point 'Q02' cannot be placed: .* ranges from 1 tracker only \(T3\)"):
        calibrate(inputs.log, inputs.scene, CalibrationOptions(progress=False))
