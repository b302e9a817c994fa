"""The segmented solve (lt_graph.graph.segments) is the single-machine solve: in-process and on a dask cluster.

Each segment eliminates its interior epochs onto its end states and the unknowns; the coordinator solves
what is left and sends the step back.  That is the same Gauss-Newton system, so paths, parameters and
sigmas equal the one-piece batched engine's to 1e-6 of a sigma, here on a ``LocalCluster`` with two worker
processes as well as in this process.
"""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.demo import DATASETS, load_dataset
from lt_graph.graph.segments import segment_bounds
from lt_graph.graph.smoother import SmootherOptions, smooth


def _equal(a, b, tol=1e-6):
    sigma = np.sqrt(np.einsum("nii->ni", a.path.covariance_m2))
    assert np.array_equal(a.path.time_s, b.path.time_s)
    assert np.max(np.abs(a.path.position_m - b.path.position_m) / sigma) < tol
    assert np.max(np.abs(np.sqrt(np.einsum("nii->ni", b.path.covariance_m2)) / sigma - 1)) < tol
    for pa, pb in zip(a.parameters.parameters, b.parameters.parameters):
        assert pa.name == pb.name
        s = np.asarray(pa.sigma, float)
        assert np.max(np.abs(np.asarray(pa.value, float) - np.asarray(pb.value, float)) / s) < tol
        assert np.max(np.abs(np.asarray(pb.sigma, float) / s - 1)) < tol
    assert a.model.interval_modes == b.model.interval_modes


def test_segment_bounds_share_their_ends_and_cover_the_chain():
    bounds = segment_bounds(1001, 7)
    assert bounds[0] == 0 and bounds[-1] == 1000 and len(bounds) == 8
    assert np.all(np.diff(bounds) >= 1)
    assert len(segment_bounds(3, 10)) == 3  # never a segment without an interval


@pytest.fixture(scope="module")
def cube():
    data = load_dataset(DATASETS / "cube")
    log = data.log.select(data.log.time_s <= data.log.time_s.min() + 2.0)
    log.range_m[500:503] = np.nan  # partial readings across a segment
    return log, data.scene, smooth(log, data.scene, SmootherOptions(progress=False, gap_epoch_s=0.01))


@pytest.mark.parametrize("segments", [1, 3, 8])
def test_in_process_segments_equal_the_one_piece_solve(cube, segments):
    log, scene, whole = cube
    _equal(whole, smooth(log, scene, SmootherOptions(progress=False, gap_epoch_s=0.01, segments=segments)))


def test_two_dask_workers_equal_the_one_piece_solve(cube):
    distributed = pytest.importorskip("dask.distributed")
    log, scene, whole = cube
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) \
            as cluster, distributed.Client(cluster) as client:
        result = smooth(log, scene, SmootherOptions(progress=False, gap_epoch_s=0.01, segments=4, scheduler=client))
        assert len(client.nthreads()) == 2
    _equal(whole, result)
