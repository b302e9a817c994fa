"""The command line: exit codes, FILE:LINE messages without traceback, no partial output."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import LOG, SCENE
from lt_graph.cli import main

BAD_LOGS = {
    "non-number": (LOG.replace("3.1,0.11", "3.1x,0.11"), 5, "'3.1x' is not a number"),
    "nan": (LOG.replace("3.1,0.11", "NaN,0.11"), 5, "not a finite number"),
    "infinity": (LOG.replace("0.12,1.52", "-inf,1.52"), 7, "not a finite number"),
    "cells": (LOG.replace("1.3,,", "1.3,"), 8, "row has 4 cells"),
    "tracker": (LOG.replace("0.0015,T2", "0.0015,T9"), 8, "unknown tracker id 'T9'"),
    "backwards": (LOG.replace("0.0015,T2", "0.0001,T2"), 8, "goes back"),
    "column": (LOG.replace("zenith_rad", "zenit_rad"), 3, "unknown column 'zenit_rad'"),
    "suffix": (LOG.replace("azimuth_rad", "azimuth_mdeg"), 3, "unknown unit 'mdeg'"),
    "required": (LOG.replace("time_s,", "").replace("0.000,", "").replace("0.001,", "").replace("0.0005,", "")
                 .replace("0.002,", "").replace("0.0015,", ""), 3, "missing required column 'time_s'"),
    "empty": ("", None, "empty"),
}


def run(argv, capsys):
    code = main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


@pytest.mark.parametrize("case", sorted(BAD_LOGS))
def test_bad_log_exits_2_with_file_and_line(tmp_path, capsys, scene_path, case):
    text, line, phrase = BAD_LOGS[case]
    log = tmp_path / "log.csv"
    log.write_text(text)
    code, _, err = run(["check", log, "--scene", scene_path], capsys)
    assert code == 2
    where = f"{log}:{line}: " if line else f"{log}"
    assert err.startswith(f"lt-graph: {where}") and phrase in err, err
    assert "Traceback" not in err


def test_missing_files_exit_2(tmp_path, capsys, scene_path, log_path):
    code, _, err = run(["check", tmp_path / "none.csv", "--scene", scene_path], capsys)
    assert code == 2 and f"{tmp_path / 'none.csv'}: no such file" in err
    code, _, err = run(["check", log_path, "--scene", tmp_path / "none.toml"], capsys)
    assert code == 2 and f"{tmp_path / 'none.toml'}: no such file" in err


@pytest.mark.parametrize("edit, phrase", [
    (lambda s: s.replace("roughness_m", "roughnes_m"), "planes[0].roughnes_m: unknown key (did you mean 'roughness_m'?)"),
    (lambda s: s.replace('id = "T2"\n', ""), "trackers[1].id: missing required key"),
    (lambda s: s.replace("reference = true", ""), "exactly one tracker must have reference = true"),
    (lambda s: s.replace("[-1.0, 0.0, 0.0]", "[-2.0, 0.0, 0.0]"), "planes[0].normal: the normal must be a unit vector"),
])
def test_bad_scene_exits_2_with_key_path(tmp_path, capsys, log_path, edit, phrase):
    scene = tmp_path / "bad.toml"
    scene.write_text(edit(SCENE))
    code, _, err = run(["check", log_path, "--scene", scene], capsys)
    assert code == 2 and phrase in err and err.startswith(f"lt-graph: {scene}"), err


def test_plane_cell_must_match_a_point(tmp_path, capsys, scene_path):
    log = tmp_path / "log.csv"
    log.write_text("time_s,tracker,range_m,point,plane\n0,T1,1,a,P1\n1,T1,1,a,\n")
    code, _, err = run(["check", log, "--scene", scene_path], capsys)
    assert code == 2 and f"{log}:3: point 'a' is on no plane here but on P1 at line 2" in err


def test_check_summarises_valid_input(capsys, log_path, scene_path):
    code, out, _ = run(["check", log_path, "--scene", scene_path], capsys)
    assert code == 0
    assert "5 readings" in out and "T2: 2 readings (range_m)" in out


def test_demo_with_bad_dataset_writes_nothing(tmp_path, capsys):
    datasets = tmp_path / "datasets"
    for name in ("cube", "multibeam"):
        assert main(["simulate", name, "--out", str(datasets / name), "--seed", "2"] +
                    (["--points-per-plane", "4"] if name == "multibeam" else [])) == 0
    log = datasets / "multibeam" / "log.csv"
    lines = log.read_text().splitlines()
    bad = next(i for i, line in enumerate(lines) if ",T2," in line)
    lines[bad] = lines[bad].replace(",T2,", ",T7,")
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    capsys.readouterr()
    code, _, err = run(["demo", "--datasets", datasets, "--out", out], capsys)
    assert code == 2 and f"{log}:{bad + 1}: unknown tracker id 'T7'" in err
    assert not out.exists() or not any(out.iterdir())


def test_console_script_gives_no_traceback(tmp_path, scene_path):
    log = tmp_path / "log.csv"
    log.write_text(LOG.replace("3.1,0.11", "abc,0.11"))
    exe = shutil.which("lt-graph", path=os.path.dirname(sys.executable))
    command = [exe] if exe else [sys.executable, "-m", "lt_graph.cli"]
    done = subprocess.run(command + ["check", str(log), "--scene", str(scene_path)], capture_output=True, text=True)
    assert done.returncode == 2
    assert done.stderr.strip() == f"lt-graph: {log}:5: column 'range_m': 'abc' is not a number"


def test_usage_errors_exit_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["simulate", "nowhere", "--out", "x"])
    assert info.value.code == 2


@pytest.fixture(scope="module")
def short_cube(tmp_path_factory):
    from lt_graph.sim import simulate, write_simulation

    folder = tmp_path_factory.mktemp("cube")
    write_simulation(folder, simulate("cube", seed=3, duration_scale=0.15))
    return folder


@pytest.mark.parametrize("method", ["imm", "rmimm", "kf", "approx"])
def test_filter_writes_path_csv(tmp_path, capsys, short_cube, method):
    from lt_graph.io.path import HEADER, read_path

    out = tmp_path / "out"
    code, stdout, _ = run(["filter", short_cube / "log.csv", "--scene", short_cube / "scene.toml", "--method", method,
                           "--out", out], capsys)
    assert code == 0 and stdout.strip() == str(out / "path.csv")
    header = (out / "path.csv").read_text().splitlines()[0].split(",")
    assert tuple(header[:13]) == HEADER
    modes = [h for h in header if h.startswith("mode_")]
    assert modes == (["mode_cv", "mode_ca", "mode_ct"] if method in ("imm", "rmimm") else [])
    path = read_path(out / "path.csv")
    assert len(path) > 4000 and np.all(np.linalg.eigvalsh(path.covariance_m2) > 0)


def _bad_range_log(short_cube, tmp_path):
    """The short cube log with line 101's range made unreadable."""
    log = tmp_path / "log.csv"
    lines = (short_cube / "log.csv").read_text().splitlines()
    lines[100] = lines[100].replace(",T1,", ",T1,x")
    log.write_text("\n".join(lines) + "\n")
    return log


def test_filter_bad_input_writes_nothing(tmp_path, capsys, short_cube):
    log = _bad_range_log(short_cube, tmp_path)
    out = tmp_path / "out"
    code, _, err = run(["filter", log, "--scene", short_cube / "scene.toml", "--method", "imm", "--out", out], capsys)
    assert code == 2 and f"{log}:101: column 'range_m'" in err
    assert not out.exists()


def test_smooth_writes_path_parameters_and_report(tmp_path, capsys):
    from lt_graph.io.parameters import read_parameters
    from lt_graph.io.path import read_path
    from lt_graph.sim import simulate, write_simulation

    folder = tmp_path / "cube"
    write_simulation(folder, simulate("cube", seed=4, duration_scale=0.05))
    out = tmp_path / "out"
    code, stdout, _ = run(["smooth", folder / "log.csv", "--scene", folder / "scene.toml", "--out", out], capsys)
    assert code == 0
    assert stdout.split() == [str(out / "path.csv"), str(out / "parameters.json"), str(out / "report.html")]
    parameters = read_parameters(out / "parameters.json")
    assert parameters.names() == ("T1.latency_s",) and parameters.rms_whitened == pytest.approx(1.0, abs=0.1)
    path = read_path(out / "path.csv")
    assert len(path) == 1740 and set(path.modes) == {"cv", "ca", "ct"}
    assert "<img" in (out / "report.html").read_text()


def test_smooth_bad_scene_writes_nothing(tmp_path, capsys, log_path):
    scene = tmp_path / "scene.toml"
    scene.write_text(SCENE.replace("roughness_m", "rougness_m"))
    out = tmp_path / "out"
    code, _, err = run(["smooth", log_path, "--scene", scene, "--out", out], capsys)
    assert code == 2 and "planes[0].rougness_m: unknown key" in err and not out.exists()


def test_simulate_duration_shortens_kinematic_scenarios(tmp_path, capsys):
    code, _, _ = run(["simulate", "twotrackers", "--out", tmp_path / "tt", "--seed", "2", "--duration", "2.5"], capsys)
    assert code == 0
    from lt_graph.io.log import read_log

    log = read_log(tmp_path / "tt" / "log.csv")
    assert log.time_s[-1] <= 2.5 and len(log) == 2501 + 2000
    code, _, err = run(["simulate", "multibeam", "--out", tmp_path / "mb", "--duration", "2"], capsys)
    assert code == 2 and "applies to the kinematic scenarios" in err


def test_simulate_white_jerk_moves_the_truth_and_names_its_density(tmp_path, capsys):
    args = ["simulate", "twotrackers", "--seed", "3", "--duration", "1.5"]
    assert run(args + ["--out", tmp_path / "plain"], capsys)[0] == 0
    assert run(args + ["--out", tmp_path / "moving", "--white-jerk", "10", "--white-jerk-corner", "5"], capsys)[0] == 0
    from lt_graph.io.parameters import read_parameters
    from lt_graph.io.truth import read_truth

    plain, moving = (read_truth(tmp_path / k / "truth.csv") for k in ("plain", "moving"))
    offset = moving.position_m - plain.position_m
    # a 5 Hz corner holds 10 m^2/s^5 of white jerk to sqrt(3 psd / (16 w^5)) = 248 um per axis (stationary)
    assert 20e-6 < np.std(offset) < 2e-3
    truth = read_parameters(tmp_path / "moving" / "truth_parameters.json")
    assert truth["motion.white_jerk_psd"].value == 10.0
    code, _, err = run(["simulate", "multibeam", "--out", tmp_path / "mb", "--white-jerk", "1"], capsys)
    assert code == 2 and "--white-jerk: applies to the kinematic scenarios" in err and not (tmp_path / "mb").exists()
    code, _, err = run(["simulate", "cube", "--out", tmp_path / "c", "--white-jerk-corner", "1"], capsys)
    assert code == 2 and "needs --white-jerk" in err


def test_replay_writes_path_and_refuses_bad_input(tmp_path, capsys, short_cube):
    out = tmp_path / "out"
    code, stdout, _ = run(["replay", short_cube / "log.csv", "--scene", short_cube / "scene.toml", "--lag", "0.2",
                           "--out", out], capsys)
    assert code == 0 and (out / "path.csv").exists()
    rows = (out / "path.csv").read_text().splitlines()
    assert rows[0].startswith("time_s,x_m") and len(rows) > 1000  # every 1 kHz epoch of the 5 s log
    log = _bad_range_log(short_cube, tmp_path)
    bad = tmp_path / "bad"
    code, _, err = run(["replay", log, "--scene", short_cube / "scene.toml", "--lag", "0.2", "--out", bad], capsys)
    assert code == 2 and f"{log}:101: column 'range_m'" in err
    assert not bad.exists()


def test_montecarlo_writes_report_and_refuses_bad_options(tmp_path, capsys):
    out = tmp_path / "mc"
    code, _, _ = run(["montecarlo", "multibeam", "--runs", "2", "--jobs", "1", "--points-per-plane", "5",
                      "--out", out], capsys)
    assert code == 0 and (out / "report.html").exists() and (out / "results.json").exists()
    code, _, err = run(["montecarlo", "multibeam", "--runs", "2", "--duration", "0.5", "--out", tmp_path / "x"], capsys)
    assert code == 2 and not (tmp_path / "x").exists()


def test_version_is_the_package_version(capsys):
    import lt_graph
    from lt_graph.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"lt-graph {lt_graph.__version__}"
