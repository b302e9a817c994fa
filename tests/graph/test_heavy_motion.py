"""The Student-t process noise (lt_graph.graph.heavy_motion): its reweighting against a direct minimisation of the
t's negative log-likelihood, its shape estimate against draws of known shape, and the batched problem's scaled
densities against the unscaled ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import optimize, stats

from lt_graph.graph.batched import SCALE_GRID, BatchProblem
from lt_graph.graph.heavy_motion import (
    PSD_ROWS,
    effective_dof,
    fit_motion_dof,
    process_distances,
    reweight_motion,
    student_scales,
)
from lt_graph.graph.noise_estimation import HEAVY_TAIL_LR, MAX_DOF, MIN_DOF
from lt_graph.graph.smoother import SmootherOptions, motion_settings, smooth
from lt_graph.sim import simulate


class _RandomWalk:
    """A scalar random walk ``x_{k+1} = x_k + w_k`` read with Gaussian noise, in the interface the reweighting
    uses (``interval_modes``, ``interval_scales``, ``set_modes``, ``evaluate_motion``), with the scales kept
    exact (no grid): its reweighted path must be the t's MAP itself."""

    def __init__(self, y, sigma, q):
        self.y, self.sigma, self.q = y, sigma, q
        self.interval_modes = ["cv"] * (len(y) - 1)
        self.interval_scales = None

    def set_modes(self, modes, scales=None):
        self.interval_scales = None if scales is None else np.asarray(scales, float)

    def _scales(self):
        return np.ones(len(self.y) - 1) if self.interval_scales is None else self.interval_scales

    def evaluate_motion(self, values):
        r = np.zeros((len(self.y) - 1, 10))
        r[:, 0] = np.diff(values.states) / np.sqrt(self.q * self._scales())
        return {"whitened": r, "mode": self.interval_modes}

    def solve(self, values):
        """The weighted least squares at the current scales (a tridiagonal normal system)."""
        n = len(self.y)
        w = 1.0 / (self.q * self._scales())
        h = np.diag(np.full(n, 1.0 / self.sigma ** 2))
        for k in range(n - 1):
            h[k, k] += w[k]
            h[k + 1, k + 1] += w[k]
            h[k, k + 1] -= w[k]
            h[k + 1, k] -= w[k]
        return _Result(_Values(np.linalg.solve(h, self.y / self.sigma ** 2)))


class _Values:
    def __init__(self, states):
        self.states = states


class _Result:
    def __init__(self, values):
        self.values = values


def test_reweighting_reaches_the_student_t_map():
    rng = np.random.default_rng(7)
    n, sigma, q, dof = 60, 0.2, 0.01, 3.0
    p = PSD_ROWS["cv"]
    steps = np.sqrt(q) * rng.standard_t(dof, n - 1)
    steps[[15, 40]] += (1.5, -1.0)  # two jumps the t lets through and a Gaussian would smear
    truth = np.concatenate([[0.0], np.cumsum(steps)])
    y = truth + sigma * rng.normal(size=n)
    walk = _RandomWalk(y, sigma, q)
    start = walk.solve(None).values

    def nll(x):  # the t's negative log-likelihood (module docstring: p rows, shape dof, scale q)
        d2 = np.diff(x) ** 2 / q
        return 0.5 * np.sum((y - x) ** 2) / sigma ** 2 + 0.5 * (dof + p) * np.sum(np.log1p(d2 / dof))

    direct = optimize.minimize(nll, start.states, method="BFGS", options={"gtol": 1e-10, "maxiter": 10_000})
    results = []
    for _ in range(6):  # each call runs up to MAX_REWEIGHTS solves from where the last one stopped
        results += reweight_motion(walk, results[-1].values if results else start, dof, lambda p_, v: walk.solve(v))
    x = results[-1].values.states
    assert nll(x) == pytest.approx(direct.fun, rel=1e-8)
    np.testing.assert_allclose(x, direct.x, atol=1e-3 * sigma)
    # the jumps' intervals get large scales, the quiet ones less than one
    scales = student_scales(walk, results[-1].values, dof)
    assert scales[15] > 10.0 and scales[40] > 5.0
    assert np.median(scales) < 1.0


def test_shape_estimate_recovers_a_known_dof_and_rejects_a_gaussian():
    rng = np.random.default_rng(3)
    p = np.repeat([6, 9], 1500)
    modes = np.repeat(["cv", "ca"], 1500)
    scale = np.where(modes == "cv", 2.0, 0.3)
    dof = 4.0
    # a p-variate t's squared distance: p F(p, dof) times its scale
    d2 = scale * p * stats.f.rvs(p, dof, random_state=rng)
    nu, nu_sigma, lr = fit_motion_dof(d2, p, modes, (MIN_DOF, MAX_DOF))
    assert np.isfinite(nu_sigma) and nu_sigma > 0
    assert abs(nu - dof) < 4.0 * nu_sigma
    assert lr > HEAVY_TAIL_LR
    gaussian = scale * stats.chi2.rvs(p, random_state=rng)
    nu_g, _, lr_g = fit_motion_dof(gaussian, p, modes, (MIN_DOF, MAX_DOF))
    assert lr_g < HEAVY_TAIL_LR or nu_g > 50.0


def test_effective_dof_is_welch_satterthwaite():
    share = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(effective_dof(share, 6.0, 3.0), [6.0, 1.0 / (0.25 / 6 + 0.25 / 3), 3.0])
    np.testing.assert_allclose(effective_dof(share, None, 3.0)[1:], [12.0, 3.0])
    assert np.isinf(effective_dof(share, None, 3.0)[0])
    assert effective_dof(share, None, None) is None


def test_scaled_densities_scale_the_process_distances():
    """An interval whose density is multiplied by s has its process distance at the unscaled density unchanged
    (``process_distances`` multiplies back), and its whitened residual shrinks by sqrt(s)."""
    sim = simulate("cube", seed=5, duration_scale=0.03)
    options = SmootherOptions(progress=False, marginals=False)
    result = smooth(sim.log, sim.scene, options)
    values = result.solves[-1].values
    modes = list(result.model.interval_modes)
    problem = BatchProblem(sim.log, sim.scene, values.states, modes, motion_settings(sim.scene, options))
    plain, p = process_distances(problem, values)
    raw = problem.evaluate_motion(values)["whitened"]
    level = 5
    problem.set_modes(modes, np.full(len(modes), 2.0 ** (level / SCALE_GRID) * 1.01))  # rounds to the grid step
    np.testing.assert_allclose(problem.interval_scales, 2.0 ** (level / SCALE_GRID))
    scaled, p2 = process_distances(problem, values)
    np.testing.assert_array_equal(p, p2)
    assert (p > 0).sum() > 10
    np.testing.assert_allclose(scaled[p > 0], plain[p > 0], rtol=1e-9)
    whitened = problem.evaluate_motion(values)["whitened"]
    k = np.flatnonzero(p > 0)
    rows = p[k[0]]
    np.testing.assert_allclose(whitened[k[0], :rows] * 2.0 ** (level / SCALE_GRID / 2), raw[k[0], :rows],
                               rtol=1e-9, atol=1e-12)


def test_each_interval_gets_the_rows_of_its_own_mode_step_and_scale():
    """``BatchProblem.set_modes`` shares one class among the intervals of one (mode, step, scale step): every
    interval's rows equal :func:`lt_graph.graph.batched.interval_rows` of its own mode (switches marked), step and
    scale, made for it alone."""
    from factors.switching import modes_with_switches
    from lt_graph.graph.batched import interval_rows

    sim = simulate("cube", seed=5, duration_scale=0.03)
    options = SmootherOptions(progress=False, marginals=False)
    result = smooth(sim.log, sim.scene, options)
    values = result.solves[-1].values
    n = len(result.model.interval_modes)
    modes = [("cv", "ca", "ct", "ca")[(k // 37) % 4] for k in range(n)]  # stretches of each mode, switches between
    motion = motion_settings(sim.scene, options)
    problem = BatchProblem(sim.log, sim.scene, values.states, modes, motion)
    levels = np.random.default_rng(2).integers(-12, 12, len(modes))
    problem.set_modes(modes, 2.0 ** (levels / SCALE_GRID))
    klass, is_ct, rows_k, rows_next = problem._motion[:4]
    steps = np.diff(problem.epoch_times)
    marked = modes_with_switches(modes)
    assert len(set(marked)) >= 3 and len(np.unique(klass)) < len(modes) / 5  # classes are shared
    for k in np.random.default_rng(3).choice(len(modes), 200, replace=False).tolist() + [0, len(modes) - 1]:
        ct, row_k, row_next = interval_rows(marked[k], float(steps[k]), motion, int(levels[k]))
        assert is_ct[klass[k]] == ct
        np.testing.assert_array_equal(rows_k[klass[k]], row_k)
        np.testing.assert_array_equal(rows_next[klass[k]], row_next)
