"""The path's NEES given the unknowns' errors (lt_graph.graph.smoother.conditional_consistency) and the positions'
covariances with the unknowns it needs (SmootherOptions.position_border_covariance)."""

from dataclasses import replace
from pathlib import Path

import gtsam
import numpy as np
import pytest

import lt_graph as lt
from lt_graph.graph import keys as K
from lt_graph.graph.smoother import SmootherOptions, conditional_consistency, consistency
from lt_graph.types import PathEstimate

DATASETS = Path(__file__).resolve().parents[2] / "datasets"


def _joint_draws(rng, n, d_value):
    """``n`` epochs whose errors share one unknown's error ``d``: ``e_k = c_k d / s + u_k``, ``Cov(u_k)`` fixed,
    so that ``Cov(e_k) = P_k``, ``Cov(e_k, d) = c_k`` (the joint Gaussian of a smoother and its latency)."""
    s = 4e-6 ** 2
    c = rng.normal(0.0, 1.0, (n, 3, 1)) * 1e-6 * 4e-6  # position (m) x latency (s)
    a = rng.normal(0.0, 1.0, (n, 3, 3)) * 3e-6
    conditional = np.einsum("nij,nkj->nik", a, a) + 1e-12 * np.eye(3)
    u = np.einsum("nij,nj->ni", np.linalg.cholesky(conditional), rng.standard_normal((n, 3)))
    error = u + c[:, :, 0] * d_value / s
    covariance = conditional + np.einsum("nim,njm->nij", c, c) / s
    return error, covariance, c, np.array([[s]])


@pytest.mark.parametrize("z", [0.0, 2.5])
def test_the_nees_given_the_unknowns_error_is_chi_square_whatever_that_error_is(z):
    rng = np.random.default_rng(7)
    n = 20000
    d = z * 4e-6
    error, covariance, cross, s = _joint_draws(rng, n, d)
    path = PathEstimate(np.arange(n) * 1e-3, error, np.zeros((n, 3)), covariance)
    truth = np.zeros((n, 3))
    given = conditional_consistency(path, truth, cross, s, np.array([d]))
    # chi-square(3) draws: mean 3, variance 6 per epoch, independent epochs
    assert abs(given.mean() - 3.0) < 4.0 * np.sqrt(6.0 / n)
    marginal = consistency(path, truth)
    share = np.mean(np.einsum("nij,nji->n", np.linalg.inv(covariance),
                              np.einsum("nim,njm->nij", cross, cross) / s[0, 0])) / 3.0
    # the marginal NEES carries the one draw of d: 3 (1 - share (1 - z^2)) on average
    assert abs(marginal.mean() - 3.0 * (1.0 - share * (1.0 - z * z))) < 4.0 * np.sqrt(6.0 / n) + 0.02 * share


def test_the_positions_covariance_with_the_latency_is_gtsams_joint_marginal():
    log, scene = lt.read(DATASETS / "cube" / "log.csv", DATASETS / "cube" / "scene.toml")
    log = log.select((log.time_s > 3.2) & (log.time_s < 3.5))  # moving: the latency shifts the path
    result = lt.smooth(log, scene, options=SmootherOptions(progress=False, position_border_covariance=True))
    details = result.details
    assert details.covariance_names == ["T1.latency_s"]
    cross = details.position_named_covariance
    assert cross.shape == (len(result.path.time_s), 3, 1)
    marginals = gtsam.Marginals(details.model.graph, details.values)
    latency = next(u.key for u in details.model.unknowns if u.kind == "latency")
    for k in (5, len(result.path.time_s) // 2, len(result.path.time_s) - 5):
        x = details.model.epoch_keys[k]
        joint = marginals.jointMarginalCovariance(gtsam.KeyVector([x, latency])).fullMatrix()
        exact = joint[[0, 3, 6], -1]  # the state's position components against the latency
        np.testing.assert_allclose(cross[k, :, 0], exact, rtol=1e-5, atol=1e-9 * np.abs(exact).max())
        assert np.max(np.abs(exact)) > 1e-3 * np.sqrt(result.path.covariance_m2[k].trace() * joint[-1, -1])


def test_the_gtsam_engine_gives_the_same_covariances_with_the_unknowns():
    log, scene = lt.read(DATASETS / "cube" / "log.csv", DATASETS / "cube" / "scene.toml")
    log = log.select((log.time_s > 3.2) & (log.time_s < 3.3))
    options = SmootherOptions(progress=False, position_border_covariance=True)
    batched = lt.smooth(log, scene, options=options).details
    exact = lt.smooth(log, scene, options=replace(options, engine="gtsam")).details
    assert exact.covariance_names == batched.covariance_names == ["T1.latency_s"]
    scale = np.abs(exact.position_named_covariance).max()
    np.testing.assert_allclose(batched.position_named_covariance, exact.position_named_covariance,
                               rtol=1e-4, atol=1e-6 * scale)
