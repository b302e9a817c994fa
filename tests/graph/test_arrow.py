"""The arrowhead elimination (lt_graph.graph.arrow) against dense linear algebra on random systems."""

import numpy as np
import pytest

from lt_graph.graph.arrow import ArrowSystem, NotPositiveDefinite


def _random_system(rng, n, s, p, q, b):
    """A random SPD system of the arrow's shape as J^T J of random sparse rows, in blocks and dense."""
    size = n * s + p * q + b
    rows = []
    for k in range(n):  # 'readings' on epoch k and the border, 'motion' between k and k+1
        j = np.zeros((s + 2, size))
        j[:, k * s:(k + 1) * s] = rng.normal(size=(s + 2, s))
        j[:, n * s + p * q:] = rng.normal(size=(s + 2, b)) * 0.3
        rows.append(j)
        if k + 1 < n:
            j = np.zeros((s, size))
            j[:, k * s:(k + 2) * s] = rng.normal(size=(s, 2 * s))
            rows.append(j)
    for i in range(p):
        j = np.zeros((q + 1, size))
        j[:, n * s + i * q:n * s + (i + 1) * q] = rng.normal(size=(q + 1, q))
        j[:, n * s + p * q:] = rng.normal(size=(q + 1, b))
        rows.append(j)
    rows.append(np.hstack([np.zeros((b, n * s + p * q)), np.eye(b)]))
    jac = np.vstack(rows)
    r = rng.normal(size=jac.shape[0])
    h, g = jac.T @ jac, jac.T @ r
    system = ArrowSystem.zeros(n, s, p, q, b)
    for k in range(n):
        sl = slice(k * s, (k + 1) * s)
        system.chain_diagonal[k] = h[sl, sl]
        system.chain_border[k] = h[sl, n * s + p * q:]
        system.chain_gradient[k] = g[sl]
        if k + 1 < n:
            system.chain_next[k] = h[sl, (k + 1) * s:(k + 2) * s]
    for i in range(p):
        sl = slice(n * s + i * q, n * s + (i + 1) * q)
        system.point_diagonal[i] = h[sl, sl]
        system.point_border[i] = h[sl, n * s + p * q:]
        system.point_gradient[i] = g[sl]
    system.border[:] = h[n * s + p * q:, n * s + p * q:]
    system.border_gradient[:] = g[n * s + p * q:]
    return system, h, g


def _copy(system):
    return ArrowSystem(*(a.copy() for a in (system.chain_diagonal, system.chain_next, system.chain_border,
                                            system.chain_gradient, system.point_diagonal, system.point_border,
                                            system.point_gradient, system.border, system.border_gradient)))


@pytest.mark.parametrize("n,p,b", [(7, 4, 5), (1, 0, 3), (12, 0, 0), (0, 5, 2)])
def test_solve_and_marginals_equal_dense_algebra(n, p, b):
    rng = np.random.default_rng(n * 100 + p * 10 + b)
    s, q = 10, 3
    system, h, g = _random_system(rng, n, s, p, q, b)
    lam = 0.37
    chain, points, border = _copy(system).solve(lam)
    expected = np.linalg.solve(h + lam * np.eye(len(g)), -g)
    got = np.concatenate([chain.ravel(), points.ravel(), border])
    assert np.allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())

    index = [0, 3, 6]
    chain_cov, point_cov, border_cov = system.marginals(index)
    inverse = np.linalg.inv(h)
    for k in range(n):
        block = inverse[k * s:(k + 1) * s, k * s:(k + 1) * s][np.ix_(index, index)]
        assert np.allclose(chain_cov[k], block, rtol=1e-9, atol=1e-12 * np.abs(block).max())
    for i in range(p):
        sl = slice(n * s + i * q, n * s + (i + 1) * q)
        assert np.allclose(point_cov[i], inverse[sl, sl], rtol=1e-9, atol=1e-12)
    assert np.allclose(border_cov, inverse[n * s + p * q:, n * s + p * q:], rtol=1e-9, atol=1e-12)
    chain_cross, point_cross = system.border_cross_covariances(index, border_cov)
    border = slice(n * s + p * q, None)
    for k in range(n):
        block = inverse[k * s:(k + 1) * s, border][index]
        assert np.allclose(chain_cross[k], block, rtol=1e-9, atol=1e-12 * np.abs(inverse).max())
    for i in range(p):
        block = inverse[n * s + i * q:n * s + (i + 1) * q, border]
        assert np.allclose(point_cross[i], block, rtol=1e-9, atol=1e-12 * np.abs(inverse).max())


def test_an_indeterminate_chain_is_reported_not_solved():
    rng = np.random.default_rng(3)
    system, _, _ = _random_system(rng, 5, 10, 0, 3, 2)
    system.chain_diagonal[2] = 0.0  # an epoch nothing determines
    system.chain_next[1] = 0.0
    system.chain_next[2] = 0.0
    system.chain_border[2] = 0.0
    with pytest.raises(NotPositiveDefinite, match="epoch 2"):
        system.solve(0.0)


def test_a_factorised_system_cannot_be_reused():
    rng = np.random.default_rng(4)
    system, _, _ = _random_system(rng, 3, 10, 1, 3, 1)
    system.solve(0.1)
    with pytest.raises(RuntimeError, match="factorised"):
        system.solve(0.1)


@pytest.mark.parametrize("n,p,b", [(7, 4, 5), (9, 0, 0), (2, 1, 3)])
def test_joint_marginals_give_the_lag_one_blocks_of_the_dense_inverse(n, p, b):
    from lt_graph.graph.arrow import joint_marginals

    rng = np.random.default_rng(7 * n + p + b)
    s, q = 10, 3
    system, h, _ = _random_system(rng, n, s, p, q, b)
    chain, lag, points, border = joint_marginals(system)
    inverse = np.linalg.inv(h)
    scale = np.abs(inverse).max()
    for k in range(n):
        sl = slice(k * s, (k + 1) * s)
        assert np.allclose(chain[k], inverse[sl, sl], rtol=1e-9, atol=1e-12 * scale)
        if k + 1 < n:
            nxt = slice((k + 1) * s, (k + 2) * s)
            assert np.allclose(lag[k], inverse[nxt, sl], rtol=1e-9, atol=1e-12 * scale)
    for i in range(p):
        sl = slice(n * s + i * q, n * s + (i + 1) * q)
        assert np.allclose(points[i], inverse[sl, sl], rtol=1e-9, atol=1e-12 * scale)
    assert np.allclose(border, inverse[n * s + p * q:, n * s + p * q:], rtol=1e-9, atol=1e-12 * scale)
