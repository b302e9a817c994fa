"""The scene reader and writer: SI values, round trip, every error with key path and line."""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

from conftest import SCENE
from lt_graph.errors import InputError
from lt_graph.io.scene import read_scene, scene_to_toml, write_scene


def test_reads_scene_in_si(scene_path):
    scene = read_scene(scene_path)
    assert scene.tracker_ids == ("T1", "T2") and scene.reference.id == "T1"
    t2 = scene.tracker("T2")
    assert t2.range_kind == "relative" and not t2.reference
    assert t2.rotation_rpy_rad == pytest.approx((0.0, 0.0, math.pi / 2), abs=1e-15)
    assert t2.rotation_sigma_rad == pytest.approx(math.pi / 180, rel=1e-15)
    assert scene.tracker("T1").position_sigma_m is None  # fixed
    assert scene.tracker("T1").latency_sigma_s == 1e-5
    assert scene.plane("P1").normal == (-1.0, 0.0, 0.0)
    assert scene.motion.models == ("cv", "ca", "ct")
    assert scene.motion.transition_matrix[1, 1] == 0.98
    assert scene.motion.psd == {"cv": 1.0, "ca": 10.0, "ct": 1.0}


def test_round_trip(tmp_path, scene_path):
    scene = read_scene(scene_path)
    path = tmp_path / "again.toml"
    write_scene(path, scene, comments=("written by a test",))
    again = read_scene(path)
    for a, b in zip(scene.trackers + scene.planes, again.trackers + again.planes):
        for f in fields(a):
            va, vb = getattr(a, f.name), getattr(b, f.name)
            if isinstance(va, tuple):
                assert vb == pytest.approx(va, rel=1e-15, abs=1e-300)
            elif isinstance(va, float):
                assert vb == pytest.approx(va, rel=1e-15)
            else:
                assert va == vb
    assert again.motion == scene.motion
    assert scene_to_toml(again) == scene_to_toml(scene)


def _line_of(text: str, needle: str, occurrence: int = 1) -> int:
    count = 0
    for number, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            count += 1
            if count == occurrence:
                return number
    raise AssertionError(needle)


ERRORS = [
    # (name, edit of the scene text, key path, phrase, line locator (needle, occurrence) or None)
    ("unknown key", lambda s: s.replace("position_sigma_m = 0.01", "positon_sigma_m = 0.01"),
     "trackers[1].positon_sigma_m", "unknown key (did you mean 'position_sigma_m'?)", ("positon_sigma_m", 1)),
    ("unknown top key", lambda s: s + "\n[extra]\nx = 1\n", "extra", "unknown key", None),
    ("missing tracker field", lambda s: s.replace("position_m = [1.0, 2.0, 0.5]\n", ""),
     "trackers[1].position_m", "missing required key", ("[[trackers]]", 2)),
    ("no reference", lambda s: s.replace("reference = true", "reference = false"),
     "trackers", "exactly one tracker must have reference = true (found: none)", None),
    ("two references", lambda s: s.replace('range = "relative"', 'range = "relative"\nreference = true')
     .replace("position_sigma_m = 0.01\n", "").replace("rotation_sigma_deg = 1.0\n", "")
     .replace("position_m = [1.0, 2.0, 0.5]", "position_m = [0.0, 0.0, 0.0]").replace("[0.0, 0.0, 90.0]", "[0.0, 0.0, 0.0]"),
     "trackers", "found: T1, T2", None),
    ("non-unit normal", lambda s: s.replace("normal = [-1.0, 0.0, 0.0]", "normal = [-1.0, 0.1, 0.0]"),
     "planes[0].normal", "must be a unit vector, its norm is 1.00498756", ("normal = [", 1)),
    ("bad model", lambda s: s.replace('model = "spherical"', 'model = "spherial"', 1),
     "trackers[0].model", "did you mean 'spherical'", ("spherial", 1)),
    ("row sum", lambda s: s.replace("[0.98, 0.01, 0.01], [0.01, 0.98", "[0.98, 0.01, 0.02], [0.01, 0.98"),
     "motion.transition", "row 0 sums to 1.01", ("transition", 1)),
    ("not a number", lambda s: s.replace("offset_m = 1.0", 'offset_m = "one"'),
     "planes[0].offset_m", "expected a number", ("offset_m = \"one\"", 1)),
    ("bad format", lambda s: s.replace("scene v1", "scene v2"), "format", "expected 'lt-graph scene v1'", ("format", 1)),
    ("negative sigma", lambda s: s.replace("sigma_range_m = 1.0e-6", "sigma_range_m = -1.0e-6"),
     "trackers[1].sigma_range_m", "must be positive", ("sigma_range_m = -1.0e-6", 1)),
    ("psd missing", lambda s: s.replace("ct = 1.0 }", "}").replace("ca = 10.0,", "ca = 10.0"),
     "motion.psd.ct", "missing required key", ("psd", 1)),
]


@pytest.mark.parametrize("name, edit, key, phrase, locator", ERRORS, ids=[e[0] for e in ERRORS])
def test_errors_name_key_path_and_line(tmp_path, name, edit, key, phrase, locator):
    text = edit(SCENE)
    assert text != SCENE
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_scene(path)
    message = str(info.value)
    assert f": {key}: " in message and phrase in message, message
    if locator is not None:
        assert message.startswith(f"{path}:{_line_of(text, *locator)}: "), message
    else:
        assert message.startswith(f"{path}")


def test_noise_sigmas_are_optional_and_held_as_none(tmp_path):
    """A range-only interferometer states no angle sigmas: the scene alone accepts that (the log decides whether
    a sigma is needed: lt_graph.io.inputs.check_sigmas); the missing ones are None, NaN in measurement_sigmas,
    and left out when written."""
    text = SCENE.replace("sigma_azimuth_rad = 2.0e-5\n", "").replace("sigma_zenith_rad = 2.0e-5\n", "")
    path = tmp_path / "scene.toml"
    path.write_text(text)
    scene = read_scene(path)
    t2 = scene.tracker("T2")
    assert t2.sigma_range_m == 1e-6 and t2.sigma_azimuth_rad is None and t2.sigma_zenith_rad is None
    sigmas = t2.measurement_sigmas
    assert sigmas[0] == 1e-6 and np.isnan(sigmas[1:]).all()
    assert np.array_equal(scene.tracker("T1").measurement_sigmas, [1e-5, 5e-6, 5e-6])
    written = scene_to_toml(scene)
    assert written.count("sigma_azimuth_rad") == 1 and written.count("sigma_range_m") == 2
    write_scene(tmp_path / "again.toml", scene)
    assert read_scene(tmp_path / "again.toml").tracker("T2").sigma_zenith_rad is None
    no_range = SCENE.replace("sigma_range_m = 1.0e-6\n", "")
    path.write_text(no_range)
    assert read_scene(path).tracker("T2").sigma_range_m is None


def test_key_error_after_reading_has_the_key_or_table_line(scene_path):
    """Scene.key_error: errors found after reading (against the log) carry the key's line, or its table's."""
    scene = read_scene(scene_path)
    present = scene.key_error("trackers[1].sigma_range_m", "some problem")
    assert str(present) == f"{scene_path}:{_line_of(SCENE, 'sigma_range_m = 1.0e-6')}: trackers[1].sigma_range_m: " \
        "some problem"
    missing = scene.key_error("trackers[1].sigma_nothing", "missing")
    assert missing.line == _line_of(SCENE, "[[trackers]]", 2) and missing.key == "trackers[1].sigma_nothing"


def test_alignment_keys_are_checked_per_model(tmp_path):
    text = SCENE.replace('id = "T2"\nmodel = "spherical"', 'id = "T2"\nmodel = "leica-mirror"')
    text = text.replace("sigma_zenith_rad = 2.0e-5\n", "sigma_zenith_rad = 2.0e-5\n[trackers.alignment]\ntransit_ofset_m = 1e-5\n")
    path = tmp_path / "scene.toml"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_scene(path)
    assert "trackers[1].alignment.transit_ofset_m: unknown key (did you mean 'transit_offset_m'?)" in str(info.value)
    assert str(info.value).startswith(f"{path}:{_line_of(text, 'transit_ofset_m')}:")
    good = text.replace("transit_ofset_m", "transit_offset_m")
    path.write_text(good)
    assert read_scene(path).tracker("T2").alignment == {"transit_offset_m": 1e-5}
    spherical = SCENE.replace("sigma_zenith_rad = 2.0e-5\n", "sigma_zenith_rad = 2.0e-5\n[trackers.alignment]\nmirror_offset_m = 1e-5\n")
    path.write_text(spherical)
    with pytest.raises(InputError, match="the 'spherical' model has no alignment parameters"):
        read_scene(path)


def test_toml_syntax_error_has_its_line(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE.replace("offset_m = 1.0", "offset_m = = 1.0"))
    with pytest.raises(InputError) as info:
        read_scene(path)
    assert str(info.value).startswith(f"{path}:{_line_of(SCENE, 'offset_m = 1.0')}: not valid TOML")


def test_missing_and_empty_scene(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_scene(tmp_path / "none.toml")
    (tmp_path / "empty.toml").write_text("\n")
    with pytest.raises(InputError, match="empty"):
        read_scene(tmp_path / "empty.toml")
