"""lt.Replay's input checks across pushes (the in-memory counterpart of the file replay's survey)."""

from dataclasses import replace

import numpy as np
import pytest

import lt_graph as lt
from lt_graph.sim import simulate


@pytest.fixture(scope="module")
def cube():
    simulation = simulate("cube", seed=2, duration_scale=0.05)
    return simulation.log, simulation.scene


def test_rows_older_than_the_last_push_are_an_input_error(cube):
    log, scene = cube
    replay = lt.Replay(scene, lag_s=0.1)
    replay.push(log.select(slice(200, 400)))
    with pytest.raises(lt.InputError, match="before the rows pushed earlier"):
        replay.push(log.select(slice(100, 200)))


def test_rows_with_other_tracker_ids_are_an_input_error(cube):
    log, scene = cube
    other = replace(log, tracker_ids=("X1",))
    with pytest.raises(lt.InputError, match="not the scene's"):
        lt.Replay(scene, lag_s=0.1).push(other.select(slice(0, 10)))


def test_a_point_on_two_planes_across_pushes_is_an_input_error():
    simulation = simulate("multibeam", seed=1, points_per_plane=4)
    log, scene = simulation.log, simulation.scene
    j = int(log.point[np.flatnonzero(log.plane >= 0)[0]])
    rows = np.flatnonzero(log.point == j)
    first, second = log.select(rows[:1]), log.select(rows[1:2])
    second = replace(second, plane=(second.plane + 1) % len(log.plane_ids))
    replay = lt.Replay(scene, lag_s=0.1)
    replay.push(first)
    with pytest.raises(lt.InputError, match=f"point '{log.point_ids[j]}' is on"):
        replay.push(second)
