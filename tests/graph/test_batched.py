"""The batched engine against the GTSAM factors that define the model (lt_graph.graph.batched, .arrow).

* every batched reading's residual and Jacobians equal its GTSAM factor's to 1e-12 (spherical and
  Cartesian, on states and points, partial readings, back face, per-reading covariances, robust losses);
* every motion interval's whitened residual and Jacobians equal its factor's linearisation to 1e-12;
* the whole graph's error, Hessian and gradient equal GTSAM's linearisation;
* the arrowhead solve and marginals equal ``GaussianFactorGraph.optimize`` and ``gtsam.Marginals``.
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest

from factors.testing import analytic_jacobians
from lt_graph.graph import keys as K
from lt_graph.graph.batched import BatchProblem
from lt_graph.graph.batched_smoother import structured_marginals
from lt_graph.graph.build import MotionSettings, build
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.models.spherical import reading_from_point
from lt_graph.types import Log, MotionSpec, Scene, TrackerSpec

PSD = {"cv": 1e-4, "ca": 10.0, "ct": 10.0}


def _trackers():
    t1 = TrackerSpec("T1", "spherical", "absolute", True, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1e-5, 5e-6, 5e-6,
                     latency_s=1e-4, latency_sigma_s=5e-6)
    t2 = TrackerSpec("T2", "spherical", "relative", False, (6.0, 1.5, 0.3), (0.01, -0.02, 2.9), 2e-6, 8e-6, 9e-6,
                     position_sigma_m=0.005, rotation_sigma_rad=0.003, latency_s=2e-4, range_offset_m=2.5,
                     range_offset_sigma_m=1e-3)
    t3 = TrackerSpec("T3", "cartesian", "absolute", False, (1.0, 6.0, -0.4), (0.1, 0.05, -1.2), None, None, None,
                     position_sigma_m=0.002, rotation_sigma_rad=0.002, latency_s=-3e-4, latency_sigma_s=1e-5,
                     sigma_x_m=2e-5, sigma_y_m=3e-5, sigma_z_m=1.5e-5)
    return t1, t2, t3


def _scene() -> Scene:
    motion = MotionSpec(("cv", "ca", "ct"), PSD, ((0.98, 0.01, 0.01), (0.01, 0.98, 0.01), (0.01, 0.01, 0.98)))
    return Scene(_trackers(), motion=motion)


def _truth(t):
    return np.column_stack([3.0 + 0.4 * np.cos(2.0 * t), 2.0 + 0.4 * np.sin(2.0 * t), 0.5 + 0.05 * t])


def _mixed_log(per_reading_noise: bool) -> Log:
    """Three trackers on one path (each its own stamps), partial and back-face readings, two static points."""
    rng = np.random.default_rng(11)
    rows = []
    trackers = _trackers()
    for ti, tracker in enumerate(trackers):
        rotation = rotation_from_rpy(*tracker.rotation_rpy_rad)
        stamps = np.arange(0.0, 0.04, 0.001 * (1 + ti)) + 3.7e-4 * ti
        for k, t in enumerate(stamps):
            q = rotation.T @ (_truth(np.array([t]))[0] - np.asarray(tracker.position_m)) + rng.normal(0, 2e-5, 3)
            rows.append((t, ti, q, -1, k))
    for j, p in enumerate(([2.0, 1.0, 0.2], [4.0, 3.0, 1.0])):
        for ti in (0, 2):
            tracker = trackers[ti]
            q = rotation_from_rpy(*tracker.rotation_rpy_rad).T @ (np.asarray(p) - np.asarray(tracker.position_m))
            rows.append((0.5 + j, ti, q + rng.normal(0, 2e-5, 3), j, 0))
    n = len(rows)
    r, a, z = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    x, y, w = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    face = np.ones(n, int)
    for i, (t, ti, q, j, k) in enumerate(rows):
        if trackers[ti].model == "cartesian":
            x[i], y[i], w[i] = q
            continue
        d, theta, phi = (float(v) for v in reading_from_point(q))
        if ti == 1:
            d -= 2.5 + 1e-4  # relative: reading = distance - offset
        r[i], a[i], z[i] = d, theta, phi
        if ti == 0 and k % 5 == 1:  # back face
            a[i], z[i], face[i] = theta + math.pi, 2 * math.pi - phi, 2
        if ti == 0 and k % 7 == 3:
            a[i] = z[i] = np.nan  # range only
        if ti == 1 and k % 4 == 2:
            r[i] = np.nan  # angles only
    columns = {}
    if per_reading_noise:
        cart = np.array([trackers[ti].model == "cartesian" for _, ti, *_ in rows])
        columns = dict(sigma_x_m=np.where(cart, rng.uniform(1e-5, 3e-5, n), np.nan),
                       sigma_y_m=np.where(cart, rng.uniform(1e-5, 3e-5, n), np.nan),
                       sigma_z_m=np.where(cart, rng.uniform(1e-5, 3e-5, n), np.nan),
                       cov_xy_m2=np.where(cart, rng.uniform(-1e-10, 1e-10, n), np.nan),
                       sigma_range_m=np.where(~cart & np.isfinite(r), rng.uniform(5e-6, 2e-5, n), np.nan))
        columns = {k: v for k, v in columns.items()}
    time = np.array([row[0] for row in rows])
    return Log(time, np.array([row[1] for row in rows]), ("T1", "T2", "T3"), range_m=r, azimuth_rad=a, zenith_rad=z,
               face=face, point=np.array([row[3] for row in rows]), point_ids=("P0", "P1"), x_m=x, y_m=y, z_m=w,
               **_noise_columns(columns, n))


def _noise_columns(columns: dict, n: int) -> dict:
    if not columns:
        return {}
    out = dict(columns)
    for name in ("cov_xz_m2", "cov_yz_m2"):
        out.setdefault(name, np.where(np.isfinite(columns["sigma_x_m"]), 0.0, np.nan))
    return out


def _inputs(log: Log, scene: Scene, seed: int = 3, consistent: bool = False):
    """States off the path (every term of every factor large) or, ``consistent``, near it (a well-posed solve)."""
    from lt_graph.graph.build import epochs_of

    rng = np.random.default_rng(seed)
    times, _ = epochs_of(log)
    states = np.zeros((len(times), 10))
    truth = _truth(times)
    velocity = np.column_stack([-0.8 * np.sin(2 * times), 0.8 * np.cos(2 * times), np.full(len(times), 0.05)])
    acceleration = np.column_stack([-1.6 * np.cos(2 * times), -1.6 * np.sin(2 * times), np.zeros(len(times))])
    spread = 1e-6 if consistent else 1.0
    states[:, [0, 3, 6]] = truth + rng.normal(0, 1e-4 * spread, truth.shape)
    states[:, [1, 4, 7]] = velocity + rng.normal(0, 1e-3 * spread, truth.shape)
    states[:, [2, 5, 8]] = acceleration + rng.normal(0, 0.5 * spread, truth.shape)
    states[:, 9] = 2.0 + rng.normal(0, 1.0 * spread, len(times))
    modes = (["cv", "ca", "ca", "ct", "ct", "cv", "ct"] * len(times))[:len(times) - 1]
    motion = MotionSettings(PSD, 25.0, 1.0, 5.0)
    points = {0: np.array([2.0, 1.0, 0.2]) + 1e-4, 1: np.array([4.0, 3.0, 1.0]) - 1e-4}
    return states, modes, motion, points


def _moved(values: gtsam.Values) -> gtsam.Values:
    """The unknowns off their scene values (so that every Jacobian term is exercised)."""
    out = gtsam.Values(values)
    for key in K.parameter_keys(values):
        if gtsam.Symbol(key).chr() == ord("T"):
            out.update(key, values.atPose3(key).retract(np.array([1e-3, -2e-3, 1.5e-3, 2e-3, -1e-3, 3e-3])))
        elif gtsam.Symbol(key).chr() in (ord("l"), ord("o")):
            out.update(key, values.atDouble(key) + 3e-5)
    return out


def _pair(robust=None, per_reading_noise=False, consistent=False):
    log, scene = _mixed_log(per_reading_noise), _scene()
    states, modes, motion, points = _inputs(log, scene, consistent=consistent)
    problem = BatchProblem(log, scene, states, modes, motion, points, robust=robust)
    model = build(log, scene, states, modes, motion, points, robust=robust)
    values = problem.initial.copy()
    values.border = _moved(values.border)
    full = problem.gtsam_values(values)
    return problem, model, values, full


def _close(a, b, tol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return np.linalg.norm(a - b) <= tol * max(np.linalg.norm(b), 1e-300) or np.array_equal(a, b)


@pytest.mark.parametrize("robust,per_reading_noise", [(None, False), ("huber", True), ("cauchy", False)])
def test_every_batched_reading_equals_its_factor(robust, per_reading_noise):
    problem, model, values, full = _pair(robust, per_reading_noise)
    factor_of_row = dict(zip(model.reading_rows.tolist(), model.reading_factors.tolist()))
    checked = 0
    for group in problem.groups:
        out = problem.evaluate(group, values)
        for i, row in enumerate(group.rows.tolist()):
            factor = model.graph.at(factor_of_row[row])
            keys = [int(k) for k in factor.keys()]
            variables = {k: _value(full, k) for k in keys}
            error, jacobians = analytic_jacobians(factor, variables)
            present = group.present[i] > 0
            assert _close(out["error"][i][present], error), (row, out["error"][i], error)
            by_key = dict(zip(keys, jacobians))
            target = keys[1] if group.pose_key is not None else keys[0]
            assert _close(out["target_jacobian"][i][present], by_key[target])
            if group.pose_key is not None:
                assert _close(out["border_jacobian"][i][present][:, :6], by_key[group.pose_key])
            if group.latency_key is not None:
                assert _close(out["border_jacobian"][i][present][:, 6:7], by_key[group.latency_key])
            if group.offset_key is not None and present[0]:
                assert _close(out["border_jacobian"][i][present][:, 7:8], by_key[group.offset_key])
            whitened = np.asarray(factor.noiseModel().unweightedWhiten(error), float)
            assert _close(out["whitened"][i][present], whitened)
            checked += 1
    assert checked == len(problem.log)  # every row is batched in this set-up
    kinds = {(g.kind, g.is_state) for g in problem.groups}
    assert kinds == {(0, True), (1, True), (0, False), (1, False)}


def _value(values: gtsam.Values, key: int):
    c = chr(gtsam.Symbol(key).chr())
    if c == "T":
        return values.atPose3(key)
    if c in ("l", "o"):
        return values.atDouble(key)
    if c == "p":
        return values.atPoint3(key)
    return values.atVector(key)


def test_every_motion_interval_equals_its_factor():
    """The residual of a linear interval is ``A x`` with terms far larger than their sum (whitened rows of
    1e9 times metres): it is compared to 1e-12 of the terms' size ``|A| |x|``, the round-off of either sum."""
    problem, model, values, full = _pair()
    out = problem.evaluate_motion(values)
    modes = set()
    for k, index in enumerate(model.motion_factors.tolist()):
        linear = model.graph.at(index).linearize(full)
        a, b = linear.jacobian()
        a = np.asarray(a, float)
        x = np.concatenate([values.states[k], values.states[k + 1]])
        size = np.linalg.norm(a) * np.linalg.norm(x)
        assert np.linalg.norm(out["whitened"][k] + np.asarray(b, float)) <= 1e-12 * size
        assert _close(out["jacobian_k"][k], a[:, :10])
        assert _close(out["jacobian_next"][k], a[:, 10:])
        modes.add(out["mode"][k])
    assert modes == {"cv", "ca", "ct", "switch"}


@pytest.mark.parametrize("robust", [None, "huber", "cauchy"])
def test_the_whole_graph_linearises_as_gtsam_does(robust):
    problem, model, values, full = _pair(robust, per_reading_noise=robust == "huber")
    assert problem.error(values) == pytest.approx(model.graph.error(full), rel=1e-12)
    system, linear0 = problem.linearize(values)
    linear = model.graph.linearize(full)
    assert linear0 == pytest.approx(linear.error(gtsam.VectorValues.Zero(linear.optimize())), rel=1e-12)
    ordering = gtsam.Ordering()
    keys = problem.epoch_keys + [problem.point_keys[j] for j in sorted(problem.point_keys)] + problem.border_keys
    for key in keys:
        ordering.push_back(key)
    h, eta = linear.hessian(ordering)
    n, p, b = len(problem.epoch_keys), len(problem.point_keys), problem.border_dim
    ours = np.zeros_like(h)
    chain = slice(0, 10 * n)
    pts = slice(10 * n, 10 * n + 3 * p)
    border = slice(10 * n + 3 * p, 10 * n + 3 * p + b)
    for k in range(n):
        s = slice(10 * k, 10 * k + 10)
        ours[s, s] = system.chain_diagonal[k]
        ours[s, border] = system.chain_border[k]
        if k + 1 < n:
            ours[s, 10 * k + 10:10 * k + 20] = system.chain_next[k]
            ours[10 * k + 10:10 * k + 20, s] = system.chain_next[k].T
    for j in range(p):
        s = slice(10 * n + 3 * j, 10 * n + 3 * j + 3)
        ours[s, s] = system.point_diagonal[j]
        ours[s, border] = system.point_border[j]
    ours[border, border] = system.border
    ours[border, chain] = ours[chain, border].T
    ours[border, pts] = ours[pts, border].T
    scale = np.sqrt(np.outer(np.diag(h), np.diag(h)))
    assert np.max(np.abs(ours - h) / scale) < 1e-10
    gradient = np.concatenate([system.chain_gradient.ravel(), system.point_gradient.ravel(), system.border_gradient])
    assert np.max(np.abs(gradient + eta) / np.sqrt(np.diag(h))) < 1e-10 * np.max(np.abs(eta) / np.sqrt(np.diag(h)))


def test_the_arrowhead_solve_and_marginals_equal_gtsam():
    """Two Cholesky eliminations of one system in different orders agree to round-off, ``eps`` times the
    Jacobi-scaled condition number (here ~1e11: sub-millisecond CA steps next to a weak acceleration prior); the
    bound is that, not a fixed figure."""
    problem, model, values, full = _pair(consistent=True)
    linear = model.graph.linearize(full)
    expected = linear.optimize()
    ordering = gtsam.Ordering()
    keys = problem.epoch_keys + [problem.point_keys[j] for j in sorted(problem.point_keys)] + problem.border_keys
    for key in keys:
        ordering.push_back(key)
    h, _ = linear.hessian(ordering)
    d = np.sqrt(np.diag(h))
    bound = 10 * np.finfo(float).eps * np.linalg.cond(h / np.outer(d, d))
    assert bound < 1e-3  # a meaningful comparison

    system, _ = problem.linearize(values)
    chain, points, border = system.solve(0.0)
    marginals = gtsam.Marginals(model.graph, full)
    ours = np.concatenate([chain.ravel(), points.ravel(), border])
    theirs = np.concatenate([expected.at(k) for k in keys])
    sigma = np.concatenate([np.sqrt(np.diag(marginals.marginalCovariance(k))) for k in keys])
    assert np.max(np.abs(ours - theirs) / sigma) < bound

    structured = structured_marginals(problem, values)
    positions = structured.position_covariances(problem.epoch_keys)
    for k, key in enumerate(problem.epoch_keys):
        want = marginals.marginalCovariance(key)[np.ix_([0, 3, 6], [0, 3, 6])]
        scale = np.sqrt(np.outer(np.diag(want), np.diag(want)))
        assert np.max(np.abs(positions[k] - want) / scale) < bound
    for key in problem.point_keys.values():
        want = marginals.marginalCovariance(key)
        scale = np.sqrt(np.outer(np.diag(want), np.diag(want)))
        assert np.max(np.abs(structured.covariance(key) - want) / scale) < bound
    joint = structured.joint(problem.border_keys).matrix
    want = gtsam.Marginals(model.graph, full).jointMarginalCovariance(gtsam.KeyVector(problem.border_keys)).fullMatrix()
    scale = np.sqrt(np.outer(np.diag(want), np.diag(want)))
    assert np.max(np.abs(joint - want) / scale) < bound


@pytest.mark.parametrize("robust", [None, "huber"])
def test_the_fused_pass_equals_linearising_then_factorising(robust):
    """:meth:`BatchProblem.linearize_factored` (form and factorise the chain in one pass) gives the step and the
    linearised error of :meth:`linearize` then :meth:`ArrowSystem.solve`: the same arithmetic summed in another
    order, equal to round-off (``eps`` times the scaled condition number, in units of each variable's sigma)."""
    problem, model, values, full = _pair(robust, per_reading_noise=robust is not None, consistent=True)
    lam = 1e-3
    system, linear = problem.linearize(values)
    expected = system.solve(lam)
    step = system.gradient_step
    fused, fused_linear = problem.linearize_factored(values, lam)
    got = fused.solve(lam, in_place=True)
    assert fused_linear == pytest.approx(linear, rel=1e-12)
    keys = problem.epoch_keys + [problem.point_keys[j] for j in sorted(problem.point_keys)] + problem.border_keys
    ordering = gtsam.Ordering()
    for key in keys:
        ordering.push_back(key)
    h, _ = model.graph.linearize(full).hessian(ordering)
    d = np.sqrt(np.diag(h))
    bound = 10 * np.finfo(float).eps * np.linalg.cond(h / np.outer(d, d))
    marginals = gtsam.Marginals(model.graph, full)
    sigma = np.concatenate([np.sqrt(np.diag(marginals.marginalCovariance(k))) for k in keys])
    a, b = np.concatenate([x.ravel() for x in got]), np.concatenate([x.ravel() for x in expected])
    assert np.max(np.abs(a - b) / sigma) < bound
    assert fused.gradient_step == pytest.approx(step, rel=bound)


def test_recomputing_the_chain_coupling_equals_storing_it(monkeypatch):
    """A long log's fused pass keeps no M_k blocks (800 bytes an epoch): the backward passes recompute them from
    the motion intervals.  Solve and marginals are the stored blocks' to round-off."""
    problem, _, values, _ = _pair(consistent=True)
    lam = 1e-4
    stored, _ = problem.linearize_factored(values, lam)
    assert stored.coupling is None and stored.chain_next.shape[0] == len(problem.epoch_keys) - 1
    expected = [a.copy() for a in stored.solve(lam, in_place=True)]
    stored_step = stored.gradient_step
    expected_marginals = structured_marginals(problem, values)

    monkeypatch.setattr(BatchProblem, "STORE_COUPLING_BYTES", 0)
    assert not problem.store_coupling
    recomputed, _ = problem.linearize_factored(values, lam)
    assert recomputed.coupling is not None and recomputed.chain_next.shape[0] == 0
    got = recomputed.solve(lam, in_place=True)
    for a, b in zip(got, expected):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-14 * np.abs(b).max())
    assert recomputed.gradient_step == pytest.approx(stored_step, rel=1e-12)
    marginals = structured_marginals(problem, values)
    keys = problem.epoch_keys
    assert np.allclose(marginals.position_covariances(keys), expected_marginals.position_covariances(keys),
                       rtol=1e-10, atol=0.0)
    joint, want = marginals.joint(problem.border_keys).matrix, expected_marginals.joint(problem.border_keys).matrix
    assert np.allclose(joint, want, rtol=1e-10, atol=1e-14 * np.abs(want).max())
