"""Monte Carlo campaigns: deterministic over processes and Dask, the kinematic run, the report files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lt_graph.montecarlo import run_campaign, run_one, write_campaign

SMALL = {"points_per_plane": 4}
RUNS = 3


def _numbers(campaign) -> list:
    """Everything a campaign computed except the times."""
    out = []
    for run in campaign.runs:
        for name, m in sorted(run.methods.items()):
            out.append((run.seed, name, m.error, m.rms_whitened, m.point_rmse_m))
            if m.parameters is not None:
                out.append((m.parameters.names, m.parameters.error.tobytes(), m.parameters.covariance.tobytes()))
    for name, s in campaign.methods.items():
        out.append((name, s.runs, s.parameters.consistency.anees, s.parameters.verdict.label))
    return out


@pytest.fixture(scope="module")
def serial():
    return run_campaign("multibeam", RUNS, jobs=1, options=SMALL, progress=False)


def test_serial_campaign(serial):
    assert serial.seeds == list(range(serial.seeds[0], serial.seeds[0] + RUNS))
    assert [r.seed for r in serial.runs] == serial.seeds
    summary = serial.methods["calibrate:one-shot"]
    assert summary.runs == RUNS and summary.failed == 0
    q = summary.parameters
    assert q.runs == RUNS and np.all(q.dof > 10)
    assert "P1.normal" in q.blocks and q.blocks["P1.normal"].components == ("P1.normal[t1]", "P1.normal[t2]")
    assert q.consistency.lower < q.consistency.upper


def test_processes_give_the_serial_numbers(serial):
    parallel = run_campaign("multibeam", RUNS, jobs=2, options=SMALL, progress=False)
    assert parallel.backend == "processes" and parallel.workers == 2
    assert _numbers(parallel) == _numbers(serial)


def test_dask_local_cluster_gives_the_serial_numbers(serial):
    distributed = pytest.importorskip("distributed", reason="dask.distributed not installed (pip install "
                                                            "'lt-graph[dask]')")
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        by_client = run_campaign("multibeam", RUNS, scheduler=client, options=SMALL, progress=False)
        assert by_client.backend.startswith("dask") and by_client.workers == 1
        assert _numbers(by_client) == _numbers(serial)
        by_address = run_campaign("multibeam", 1, scheduler=cluster.scheduler_address, options=SMALL, progress=False)
        assert by_address.runs[0].seed == serial.seeds[0]
        assert np.array_equal(by_address.runs[0].methods["calibrate:one-shot"].parameters.error,
                              serial.runs[0].methods["calibrate:one-shot"].parameters.error)


def test_kinematic_run_scores_every_method():
    run = run_one("cube", 3, {"duration_scale": 0.03})
    assert list(run.methods) == ["filter:imm", "filter:rmimm", "filter:kf", "filter:approx", "smooth"]
    for m in run.methods.values():
        assert m.error is None
        assert m.path is not None and len(m.path.nees) == len(m.path.time_s) > 0
        assert np.all(np.isfinite(m.path.nees)) and m.path.rmse_m > 0
    assert run.methods["filter:imm"].path.time_s[0] >= 0.5  # settle_s left out
    assert run.methods["smooth"].parameters.names == ("T1.latency_s",)


def test_bad_requests_raise_value_error():
    with pytest.raises(ValueError, match="scenario"):
        run_campaign("nosuch", 2)
    with pytest.raises(ValueError, match="runs"):
        run_campaign("multibeam", 0)
    with pytest.raises(ValueError, match="jobs"):
        run_campaign("multibeam", 2, jobs=0)
    with pytest.raises(ValueError, match="unknown campaign option"):
        run_campaign("multibeam", 2, options={"duration": 1})
    with pytest.raises(ValueError, match="kinematic"):
        run_campaign("multibeam", 2, options={"duration_scale": 0.1})
    with pytest.raises(ValueError, match="filter"):
        run_campaign("cube", 2, options={"filters": ["ukf"]})


def test_report_files(serial, tmp_path):
    paths = write_campaign(serial, tmp_path / "mc")
    assert [p.name for p in paths] == ["report.html", "results.json"]
    document = json.loads(paths[1].read_text())
    assert document["format"] == "lt-graph montecarlo v1"
    campaign = document["campaigns"][0]
    assert campaign["scenario"] == "multibeam" and campaign["runs"] == RUNS
    parameters = campaign["methods"]["calibrate:one-shot"]["parameters"]
    assert parameters["verdict"] in ("consistent", "optimistic", "conservative")
    assert len(campaign["per_run"]) == RUNS
    html = paths[0].read_text()
    assert html.startswith("<!DOCTYPE html>") and "ANEES" in html and "data:image/png;base64" in html
    assert not [p for p in (tmp_path / "mc").iterdir() if p.name.startswith(".")]  # no temporary files left


def test_run_and_write_is_the_command(tmp_path):
    from lt_graph.montecarlo import run_and_write

    result, paths = run_and_write("multibeam", 1, tmp_path, jobs=1, options=SMALL, progress=False)
    assert result.backend == "serial" and len(result.runs) == 1
    assert all(p.is_file() for p in paths)


def test_rate_scale_is_a_kinematic_option():
    from lt_graph.montecarlo.runs import campaign_options

    assert campaign_options("cube", {"rate_scale": 0.1}).simulation_options("cube")["rate_scale"] == 0.1
    with pytest.raises(ValueError, match="rate_scale"):
        campaign_options("cube", {"rate_scale": 1.5})
    with pytest.raises(ValueError, match="rate_scale"):
        campaign_options("multibeam", {"rate_scale": 0.5})


def test_a_campaign_can_smooth_with_the_noise_estimated_from_each_log():
    """``noise="estimate"``: each run's smoother takes estimate_noise's model of that run's log (the campaign
    then scores the sigmas a user without a noise guess gets), the same numbers as doing it by hand."""
    from lt_graph.graph.noise_estimation import estimate_noise
    from lt_graph.graph.smoother import SmootherOptions, smooth
    from lt_graph.imm import metrics
    from lt_graph.montecarlo.runs import campaign_options
    from lt_graph.sim import simulate

    run = run_one("cube", 5, {"duration_scale": 0.05, "noise": "estimate", "filters": ()})
    scene_run = run_one("cube", 5, {"duration_scale": 0.05, "filters": ()})
    sim = simulate("cube", seed=5, duration_scale=0.05)
    options = SmootherOptions(progress=False)
    by_hand = smooth(sim.log, sim.scene, SmootherOptions(progress=False,
                                                         noise=estimate_noise(sim.log, sim.scene, options).model))
    path = run.methods["smooth"].path
    np.testing.assert_allclose(path.nees, metrics.nees(by_hand.path, sim.truth), rtol=1e-6)
    assert path.mean_sigma_m != pytest.approx(scene_run.methods["smooth"].path.mean_sigma_m, rel=1e-3)
    with pytest.raises(ValueError, match="noise"):
        campaign_options("cube", {"noise": "guess"})
    with pytest.raises(ValueError, match="kinematic"):
        campaign_options("multibeam", {"noise": "estimate"})
