"""Shared fixtures: small valid logs and scenes written to a temporary folder."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

SCENE = textwrap.dedent("""\
    format = "lt-graph scene v1"

    [[trackers]]
    id = "T1"
    model = "spherical"
    range = "absolute"
    reference = true
    position_m = [0.0, 0.0, 0.0]
    rotation_rpy_deg = [0.0, 0.0, 0.0]
    latency_s = 0.0
    latency_sigma_s = 1e-5
    sigma_range_m = 1.0e-5
    sigma_azimuth_rad = 5.0e-6
    sigma_zenith_rad = 5.0e-6

    [[trackers]]
    id = "T2"
    model = "spherical"
    range = "relative"
    position_m = [1.0, 2.0, 0.5]
    rotation_rpy_deg = [0.0, 0.0, 90.0]
    position_sigma_m = 0.01
    rotation_sigma_deg = 1.0
    range_offset_m = 2.0
    range_offset_sigma_m = 0.01
    sigma_range_m = 1.0e-6
    sigma_azimuth_rad = 2.0e-5
    sigma_zenith_rad = 2.0e-5

    [[planes]]
    id = "P1"
    normal = [-1.0, 0.0, 0.0]
    offset_m = 1.0
    normal_sigma_rad = 0.1
    offset_sigma_m = 0.01
    roughness_m = 1.0e-5

    [motion]
    models = ["cv", "ca", "ct"]
    psd = { cv = 1.0, ca = 10.0, ct = 1.0 }
    transition = [[0.98, 0.01, 0.01], [0.01, 0.98, 0.01], [0.01, 0.01, 0.98]]
    """)

LOG = textwrap.dedent("""\
    # lt-graph log v1
    # a small kinematic log
    time_s,tracker,range_m,azimuth_rad,zenith_rad
    0.000,T1,3.0,0.10,1.50
    0.001,T1,3.1,0.11,1.51
    0.0005,T2,1.2,,
    0.002,T1,3.2,0.12,1.52
    0.0015,T2,1.3,,
    """)


@pytest.fixture
def scene_path(tmp_path: Path) -> Path:
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


@pytest.fixture
def log_path(tmp_path: Path) -> Path:
    path = tmp_path / "log.csv"
    path.write_text(LOG)
    return path


@pytest.fixture(scope="module")
def standing_start_cube(tmp_path_factory):
    """5.5 s of the cube run written to a folder, ``(folder, simulation)``: 3 s standing, then the first edge with
    its speed ramps (seed 3; the replay tests)."""
    from lt_graph.sim import cube, write_simulation

    out = tmp_path_factory.mktemp("cube")
    sim = cube.simulate(seed=3, duration_scale=5.5 / cube.cube_trajectory().duration)
    write_simulation(out, sim)
    return out, sim
