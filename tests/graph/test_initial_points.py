"""Static points' initial values for smooth and the replay too (lt_graph.graph.initial_points): a range-only
log (interferometers, no angles) is smoothed and replayed from points placed by multilateration, and a point
that cannot be placed is an input error there as in calibrate."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from lt_graph.cli import main
from lt_graph.graph.initial_points import complete_points, initial_points
from lt_graph.io.inputs import read_inputs

sys.path.insert(0, str(Path(__file__).parent))
from test_range_only import TRACKERS, _without_row, simulate  # noqa: E402 (the range-only set-up)


def _run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.err


def test_range_only_points_are_placed_by_their_ranges(tmp_path):
    truth = simulate(tmp_path, seed=1)
    inputs = read_inputs(tmp_path / "log.csv", tmp_path / "scene.toml")
    assert complete_points(inputs.log, inputs.scene) == {}  # no complete reading: nothing from the angles
    points = initial_points(inputs.log, inputs.scene)
    errors = [np.linalg.norm(points[j] - truth[inputs.log.point_ids[j]]) for j in range(len(inputs.log.point_ids))]
    assert len(points) == len(inputs.log.point_ids) and max(errors) < 0.05  # the tracker poses' 5 mm priors


@pytest.mark.parametrize("command", ["smooth", "replay"])
def test_smooth_and_replay_estimate_the_offsets_of_a_range_only_log(tmp_path, capsys, command):
    simulate(tmp_path, seed=2)
    out = tmp_path / "out"
    extra = ["--lag", "0.5"] if command == "replay" else []
    code, err = _run([command, tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out] + extra, capsys)
    assert code == 0, err
    parameters = {p["name"]: p for p in json.loads((out / "parameters.json").read_text())["parameters"]}
    for tracker_id, _, offset in TRACKERS:
        p = parameters[f"{tracker_id}.range_offset_m"]
        assert abs(p["value"] - offset) < 5 * p["sigma"], (tracker_id, p)


@pytest.mark.parametrize("command", ["smooth", "replay"])
def test_a_point_ranged_by_two_trackers_only_exits_2(tmp_path, capsys, command):
    simulate(tmp_path, seed=4)
    line = _without_row(tmp_path, "T3", "Q05")
    out = tmp_path / "out"
    extra = ["--lag", "0.5"] if command == "replay" else []
    code, err = _run([command, tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out] + extra, capsys)
    assert code == 2, err
    assert f"log.csv:{line}: point 'Q05' cannot be placed" in err and "Traceback" not in err


def test_the_replay_finds_an_unplaceable_point_before_writing(tmp_path, capsys):
    simulate(tmp_path, seed=4)
    _without_row(tmp_path, "T3", "Q05")
    out = tmp_path / "out"
    code, err = _run(["replay", tmp_path / "log.csv", "--scene", tmp_path / "scene.toml", "--out", out, "--lag", "0.5"],
                     capsys)
    assert code == 2 and "point 'Q05' cannot be placed" in err
    assert not out.exists() or not any(out.iterdir())
