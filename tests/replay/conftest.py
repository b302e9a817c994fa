"""Shared fixtures of the replay tests."""

from __future__ import annotations

import pytest

from lt_graph.sim import cube, write_simulation


@pytest.fixture(scope="module")
def short_cube(tmp_path_factory):
    """5.5 s of the cube (seed 3) written to a folder: ``(folder, simulation)``."""
    out = tmp_path_factory.mktemp("cube")
    sim = cube.simulate(seed=3, duration_scale=5.5 / cube.cube_trajectory().duration)
    write_simulation(out, sim)
    return out, sim
