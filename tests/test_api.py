"""The public API (lt_graph/__init__.py): the issue's snippet as written, and what each call promises."""

import json
import math

import numpy as np
import pytest

import lt_graph
from lt_graph.io.log import write_log
from lt_graph.io.scene import write_scene
from lt_graph.sim import simulate

SNIPPET_SMOOTH = '''
import lt_graph as lt
log, scene = lt.read("log.csv", "scene.toml")            # validated, SI; lt.InputError on bad input
result = lt.smooth(log, scene)                            # silent unless progress=True
result.path.time_s, result.path.position_m, result.path.covariance_m2   # (N,), (N, 3), (N, 3, 3)
result.parameters["T2.position_m"].value, result.parameters["T2.position_m"].sigma
result.covariance("T2.position_m", "T2.latency_s")        # joint block in the scene's coordinates (m, deg, s)
result.warnings                                           # what the data do not determine
result.write("out/")                                      # path.csv, parameters.json, report.html
'''
SNIPPET_STATIC = '''
import lt_graph as lt
log, scene = lt.read("log.csv", "scene.toml")
cal = lt.calibrate(log, scene)                            # same shape of result, plus cal.observability
obs = lt.observability(log, scene)                        # .rank, .n_parameters, .condition_number, .null_space (named)
'''
SNIPPET_REPLAY = '''
replay = lt.Replay(scene, lag_s=0.5)                      # in memory: replay.push(rows) -> epochs that left the window
'''


def _write(folder, simulation):
    folder.mkdir()
    write_log(folder / "log.csv", simulation.log)
    write_scene(folder / "scene.toml", simulation.scene)
    return folder


@pytest.fixture(scope="module")
def twotrackers(tmp_path_factory):
    return simulate("twotrackers", seed=5, duration_scale=0.25), tmp_path_factory.mktemp("api")


def test_snippet_smooth_runs_as_written(twotrackers, monkeypatch, capsys):
    simulation, root = twotrackers
    monkeypatch.chdir(_write(root / "smooth", simulation))
    names = {}
    exec(SNIPPET_SMOOTH, names)
    assert capsys.readouterr().err == ""  # silent unless progress=True
    result = names["result"]
    n = len(result.path.time_s)
    assert n > 1000 and result.path.position_m.shape == (n, 3) and result.path.covariance_m2.shape == (n, 3, 3)
    p = result.parameters["T2.position_m"]
    assert np.shape(p.value) == (3,) and np.all(np.asarray(p.sigma) > 0)
    block = result.covariance("T2.position_m", "T2.latency_s")
    assert block.shape == (4, 4)
    np.testing.assert_allclose(np.sqrt(np.diag(block)[:3]), p.sigma, rtol=1e-12)
    assert math.isclose(math.sqrt(block[3, 3]), result.parameters["T2.latency_s"].sigma, rel_tol=1e-12)
    # the truth lies within the estimates' sigmas (units of sigma, not raw differences)
    truth = simulation.truth_parameters
    for name in ("T2.position_m", "T2.latency_s"):
        error = (np.asarray(result.parameters[name].value) - np.asarray(truth[name].value)) / result.parameters[name].sigma
        assert np.all(np.abs(error) < 5), (name, error)
    out = root / "smooth" / "out"
    assert sorted(p.name for p in out.iterdir()) == ["parameters.json", "path.csv", "report.html"]
    assert json.loads((out / "parameters.json").read_text())["format"] == "lt-graph parameters v1"


def test_snippet_calibrate_and_observability_run_as_written(tmp_path, monkeypatch):
    monkeypatch.chdir(_write(tmp_path / "static", simulate("multibeam", seed=3, points_per_plane=6)))
    names = {}
    exec(SNIPPET_STATIC, names)
    cal, obs = names["cal"], names["obs"]
    assert cal.path is None and cal.observability is not None
    assert cal.observability.rank == cal.observability.n_parameters - len(cal.observability.null_space)
    assert obs.n_parameters > 0 and obs.rank <= obs.n_parameters and obs.condition_number > 1
    for direction in obs.null_space:  # named: component names from the scene
        assert all(name.split(".")[0] in {t.id for t in names["scene"].trackers} | {p.id for p in names["scene"].planes}
                   for name in direction)
    written = cal.write(tmp_path / "cal")
    assert {p.name for p in written} == {"parameters.json", "observability.json", "report.html"}


def test_replay_in_memory_equals_the_file_replay(twotrackers, tmp_path):
    simulation, _ = twotrackers
    folder = _write(tmp_path / "file", simulation)
    log, scene = lt_graph.read(folder / "log.csv", folder / "scene.toml")  # the file replay's inputs exactly
    names = {"lt": lt_graph, "scene": scene}
    exec(SNIPPET_REPLAY, names)
    replay = names["replay"]
    cut = np.searchsorted(log.time_s, np.arange(0.0, log.time_s[-1] + 0.25, 0.25))
    emitted = [replay.push(log.select(slice(a, b))) for a, b in zip(cut[:-1], cut[1:])]
    emitted.append(replay.close())
    times = np.concatenate([e.time_s for e in emitted])
    position = np.concatenate([e.position_m for e in emitted])
    assert np.all(np.diff(times) > 0) and sum(len(e) for e in emitted[:-1]) > 0  # epochs left during the pushes
    assert replay.parameters is not None and "T2.position_m" in replay.parameters.names()

    from lt_graph.replay import replay as replay_file
    from lt_graph.replay import ReplayOptions
    from lt_graph.io.path import read_path

    replay_file(folder / "log.csv", folder / "scene.toml", 0.5, tmp_path / "out", options=ReplayOptions(progress=False))
    reference = read_path(tmp_path / "out" / "path.csv")
    np.testing.assert_allclose(times, reference.time_s, rtol=0, atol=1e-6)
    sigma = np.sqrt(np.diagonal(reference.covariance_m2, axis1=1, axis2=2))
    assert np.max(np.abs(position - reference.position_m) / sigma) < 1e-3  # the same loop on the same batches


def test_bad_input_is_an_input_error(tmp_path):
    (tmp_path / "log.csv").write_text("# lt-graph log v1\ntime_s,tracker,range_m\n0.0,T9,1.0\n")
    folder = _write(tmp_path / "scene", simulate("multibeam", seed=1, points_per_plane=4))
    with pytest.raises(lt_graph.InputError, match=r"log.csv:3"):
        lt_graph.read(tmp_path / "log.csv", folder / "scene.toml")


def test_covariance_names_an_unknown_quantity(twotrackers):
    simulation, _ = twotrackers
    log = simulation.log.select(slice(0, 800))
    result = lt_graph.smooth(log, simulation.scene)
    with pytest.raises(KeyError, match="T3.position_m"):
        result.covariance("T3.position_m")


def test_public_names_are_documented():
    for name in lt_graph.__all__:
        assert hasattr(lt_graph, name), name
        if not name.startswith("__") and name not in ("INSTRUMENTS",):
            assert getattr(lt_graph, name).__doc__, name
