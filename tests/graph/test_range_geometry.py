"""Range-only set-ups named by Zhuang's conditions (lt_graph.graph.range_geometry), each held against the numerical
null space of the same set-up (lt.observability): the sentence says why, the rank says how much."""

from __future__ import annotations

import json

import pytest

from lt_graph.api import observability
from lt_graph.cli import main
from lt_graph.graph.range_geometry import range_findings, redundancy
from lt_graph.sim import write_simulation
from lt_graph.sim.multilateration import simulate


def _case(**options):
    sim = simulate(seed=0, **options)
    return sim, observability(sim.log, sim.scene)


def test_three_known_planes_determine_everything_and_say_so_only_of_the_free_points():
    sim, result = _case()
    assert result.rank == result.n_parameters == 9
    findings = result.findings
    assert len(findings) == 1 and "mirror image" in findings[0] and "F-01, F-02" in findings[0]
    assert "rule 2" in findings[0]  # the side of the plane points: the planes decide it for the free points too


def test_free_planes_leave_the_three_rotations_about_the_reference():
    sim, result = _case(planes="free")
    assert result.n_parameters - result.rank == 3
    assert sum("rotation of the whole set-up" in (n or "") for n in result.direction_notes) == 3
    assert any("free planes (P1, P2, P3)" in f and "three rotations" in f for f in result.findings)


def test_one_known_plane_is_theorem_4():
    sim, result = _case(plane_ids=("P3",), free_points=0)
    assert result.n_parameters - result.rank == 1
    assert result.direction_notes == ("rotation of the whole set-up about the reference tracker's z axis",)
    assert any("Theorem 4" in f and "(P3)" in f for f in result.findings)
    assert redundancy(sim.log, sim.scene)["gauges"] == 1


def test_one_free_plane_also_trades_the_offsets_and_is_short_of_readings():
    sim, result = _case(plane_ids=("P3",), planes="free", free_points=0)
    count = redundancy(sim.log, sim.scene)
    assert result.n_parameters - result.rank == count["gauges"] - count["redundancy"] == 4
    assert any("Theorem 4" in f and "beam-length offsets" in f for f in result.findings)
    assert any(f.startswith("too few readings") and "1 short" in f for f in result.findings)


def test_two_known_planes_suffice():
    sim, result = _case(plane_ids=("P1", "P3"), free_points=0)
    assert result.rank == result.n_parameters and result.findings == ()


def test_three_trackers_and_free_points_only_determine_nothing():
    sim, result = _case(planes="none")
    assert result.rank == 0
    text = " ".join(result.findings)
    assert "no plane" in text and "rule 3, a guess" in text and "add no information on the trackers" in text


def test_four_trackers_off_one_plane_calibrate_free_points_but_for_the_rotations():
    sim, result = _case(planes="none", trackers=4)
    count = redundancy(sim.log, sim.scene)
    assert count["redundancy"] > 0 and result.n_parameters - result.rank == 3
    assert not any("mirror image" in f for f in result.findings)  # T4 is off the others' plane: one root


def test_too_few_points_counts_what_is_missing():
    sim, result = _case(points_per_plane=1, free_points=0)
    assert result.n_parameters - result.rank == 6
    assert any("6 short" in f and "at least 6 points more are needed" in f for f in result.findings), result.findings


def test_set_ups_with_angles_have_no_range_only_findings():
    from lt_graph.sim.multibeam import simulate as multibeam

    sim = multibeam(seed=0, points_per_plane=4)
    assert range_findings(sim.log, sim.scene) == ()


@pytest.mark.parametrize("command", ["observability", "calibrate"])
def test_the_findings_reach_the_files_and_stderr(tmp_path, capsys, command):
    write_simulation(tmp_path, simulate(seed=1, plane_ids=("P3",), free_points=0))
    code = main([command, str(tmp_path / "log.csv"), "--scene", str(tmp_path / "scene.toml"), "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "Theorem 4" in err
    assert any("Theorem 4" in f for f in json.loads((tmp_path / "out" / "observability.json").read_text())["findings"])
    if command == "calibrate":
        warnings = json.loads((tmp_path / "out" / "parameters.json").read_text())["warnings"]
        assert any("Theorem 4" in w for w in warnings)
        assert "range-only uncertainty" in (tmp_path / "out" / "report.html").read_text()
