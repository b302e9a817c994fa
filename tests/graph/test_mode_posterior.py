"""The forward-backward mode posterior against brute-force enumeration of every mode sequence."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lt_graph.graph.mode_posterior import (
    epoch_probabilities,
    log_evidence,
    mode_posterior,
    posterior_modes,
)
from lt_graph.graph.smoother import viterbi_modes

MODELS = ("cv", "ca", "ct")


def _sequence_log_weights(costs, transition, models):
    """Every mode sequence and its log joint probability, by the conventions of ``viterbi_modes``."""
    column = {"cv": 0, "ca": 1, "ct": 2}
    r = len(models)
    out = []
    for seq in itertools.product(range(r), repeat=costs.shape[0]):
        w = -np.log(r) - costs[0, column[models[seq[0]]]]
        for k in range(1, len(seq)):
            prev, cur = seq[k - 1], seq[k]
            w += np.log(transition[prev, cur])
            entering = prev != cur and models[cur] in ("ca", "ct")
            w -= costs[k, 3] if entering else costs[k, column[models[cur]]]
        out.append((seq, w))
    return out


def _brute_force(costs, transition, models):
    weights = _sequence_log_weights(costs, transition, models)
    logs = np.array([w for _, w in weights])
    top = logs.max()
    z = top + np.log(np.exp(logs - top).sum())
    posterior = np.zeros((costs.shape[0], len(models)))
    for (seq, _), lw in zip(weights, logs):
        for k, m in enumerate(seq):
            posterior[k, m] += np.exp(lw - z)
    best = weights[int(np.argmax(logs))][0]
    return posterior, z, [models[i] for i in best]


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("models", [MODELS, ("cv", "ca"), ("cv", "ct")])
def test_matches_enumeration(seed, models):
    rng = np.random.default_rng(seed)
    n = 6
    costs = rng.normal(0.0, 2.0, (n, 4))
    r = len(models)
    transition = rng.uniform(0.1, 1.0, (r, r))
    transition /= transition.sum(axis=1, keepdims=True)
    posterior, z, best = _brute_force(costs, transition, models)
    got = mode_posterior(costs, transition, models)
    assert got.shape == (n, r)
    np.testing.assert_allclose(got, posterior, atol=1e-12)
    np.testing.assert_allclose(got.sum(axis=1), 1.0, atol=1e-12)
    assert log_evidence(costs, transition, models) == pytest.approx(z, abs=1e-10)
    assert viterbi_modes(costs, transition, models) == best  # the same model as the Viterbi pass


def test_large_costs_stay_finite():
    """Log domain: costs of thousands (whitened errors of a bad mode) neither underflow nor give NaN."""
    rng = np.random.default_rng(3)
    costs = rng.uniform(-50.0, 5000.0, (2000, 4))
    transition = np.full((3, 3), 0.01) + np.eye(3) * 0.97
    p = mode_posterior(costs, transition, MODELS)
    assert np.all(np.isfinite(p)) and np.allclose(p.sum(axis=1), 1.0)


def test_argmax_follows_a_synthetic_cost_table():
    """cv cheap on 0-19, ca cheap on 20-39, ct cheap on 40-59, cv again after; switch dear (entering costs)."""
    n = 80
    truth = np.array(["cv"] * 20 + ["ca"] * 20 + ["ct"] * 20 + ["cv"] * 20)
    costs = np.full((n, 4), 3.0)
    for j, m in enumerate(MODELS):
        costs[truth == m, j] = 0.0
    costs[:, 3] = 4.0
    transition = np.array([[0.98, 0.01, 0.01], [0.01, 0.98, 0.01], [0.01, 0.01, 0.98]])
    p = mode_posterior(costs, transition, MODELS)
    assert posterior_modes(costs, transition, MODELS) == list(truth)
    changes = np.flatnonzero(truth[1:] != truth[:-1]) + 1  # the entering intervals pay the switch: less sure
    inner = np.ones(n, bool)
    inner[np.concatenate([changes - 1, changes])] = False
    assert np.all(p.max(axis=1)[inner] > 0.9)
    # a single interval where another mode is slightly cheaper does not flip the label: the chain holds it
    costs[10, 1] = -0.5
    assert posterior_modes(costs, transition, MODELS)[10] == "cv"
    # an ambiguous interval (every mode equal) in the middle of a ca stretch follows its neighbours
    costs[30, :3] = 1.0
    assert posterior_modes(costs, transition, MODELS)[30] == "ca"


def test_epoch_probabilities_layout():
    p = np.array([[0.2, 0.8], [0.6, 0.4], [1.0, 0.0]])
    out = epoch_probabilities(p, ("cv", "ca"))
    np.testing.assert_allclose(out["cv"], [0.2, 0.2, 0.6, 1.0])
    np.testing.assert_allclose(out["ca"], [0.8, 0.8, 0.4, 0.0])
    np.testing.assert_allclose(out["ct"], 0.0)
    assert mode_posterior(np.zeros((0, 4)), np.eye(3), MODELS).shape == (0, 3)


def test_kinematic_costs_label_standstill_ramp_and_arc():
    """Rest (a = 0) is cv, a straight speed ramp (a along v) ca, a turn (a across v) ct, with noise on a."""
    from lt_graph.graph.mode_posterior import kinematic_costs

    rng = np.random.default_rng(4)
    n = 300
    states = np.zeros((n, 10))
    truth = np.array(["cv"] * 100 + ["ca"] * 100 + ["ct"] * 100)
    states[100:200, 1] = np.linspace(0.0, 0.5, 100)  # vx ramps up, ax = 2
    states[100:200, 2] = 2.0
    states[200:, 1] = 0.5  # moving along x, turning: a along y
    states[200:, 5] = 1.25
    states[:, [2, 5, 8]] += rng.normal(0.0, 0.1, (n, 3))
    costs = kinematic_costs(states)
    assert costs.shape == (n - 1, 3)
    labels = posterior_modes(costs, np.full((3, 3), 0.01) + np.eye(3) * 0.97, MODELS)
    right = np.mean(np.array(labels) == truth[1:])
    assert right > 0.97


def test_path_mode_probabilities_rows():
    from lt_graph.graph.mode_posterior import path_mode_probabilities

    states = np.zeros((50, 10))
    out = path_mode_probabilities(states, MODELS, np.full((3, 3), 1 / 3))
    assert set(out) == set(MODELS) and all(len(v) == 50 for v in out.values())
    np.testing.assert_allclose(sum(out.values()), 1.0)
    assert np.all(out["cv"] > 0.5)  # at rest
    one = path_mode_probabilities(states[:1], MODELS, np.eye(3))
    assert one["cv"][0] == 1.0 and one["ct"][0] == 0.0


def test_the_smoothed_mode_probabilities_name_the_true_mode_on_the_cube():
    # the path's mode columns (smoothed probabilities): their arg-max against the simulated truth's mode
    import lt_graph as lt

    log, scene = lt.read("datasets/cube/log.csv", "datasets/cube/scene.toml")
    log = log.select(log.time_s < 12.0)
    result = lt.smooth(log, scene)
    truth = np.genfromtxt("datasets/cube/truth.csv", delimiter=",", names=True, dtype=None, encoding=None)
    true_mode = dict(zip(np.round(truth["time_s"], 7), truth["mode"]))
    names = np.array(["cv", "ca", "ct"])
    best = names[np.argmax([result.path.modes[m] for m in names], axis=0)]
    expected = np.array([true_mode[t] for t in np.round(result.path.time_s, 7)])
    assert np.mean(best == expected) >= 0.9
