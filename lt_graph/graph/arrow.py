"""The smoother's normal equations by their structure: a chain of epoch states, independent points, a border.

A log's Gauss-Newton system ``(H + lambda I) delta = -g`` has a fixed shape.  The epoch states
(10 each) form a chain: a reading touches one epoch, a motion factor two neighbours, so their
block of ``H`` is block-tridiagonal.  Static points (3 each) touch no other point.  The instrument
unknowns (poses, latencies, offsets, alignments, planes: a few tens of columns) are the *border*
every reading may touch.  Ordered chain, points, border, the matrix is an arrowhead::

    [ A_chain    0       B_chain ]
    [ 0        A_points  B_points]
    [ B^T        B^T     C       ]

Eliminating chain and points first (a block Cholesky ``A = L L^T`` of the chain, one ``3 x 3``
Cholesky per point) leaves the Schur complement ``S = C - B^T A^-1 B`` on the border, a dense
matrix of the border's size; its solve is sent back through the chain.  Every step is linear in
the number of epochs, and the memory is the blocks themselves (the factorisation overwrites them).
This is the elimination order that GTSAM's multifrontal solver would choose for this graph with
the border constrained last (its Bayes tree is the chain's clique path with the border at its
root); here it runs over flat arrays in compiled loops instead of one C++ object per factor.

Marginals (Rauch-Tung-Striebel in information form, a *selected inversion*): with ``A = L L^T``,
``L`` block lower-bidiagonal with diagonal ``L_k`` and sub-diagonal ``M_k``, ``Z_k = L_k^-1``,
``T_k = M_k Z_k``, the chain's own covariance blocks follow backwards from the last epoch::

    Sigma_kk = Z_k^T Z_k + T_k^T Sigma_{k+1,k+1} T_k

and the border adds ``X_k S^-1 X_k^T`` with ``X = A^-1 B`` (one backward pass over the border's
columns).  The border's joint covariance is ``S^-1``.  The same quantities as ``gtsam.Marginals``
(test), in O(N) time and with only the requested blocks stored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["ArrowSystem", "NotPositiveDefinite"]


class NotPositiveDefinite(ArithmeticError):
    """A pivot of the elimination is not positive: the system is indeterminate (or lambda too small)."""


# ----------------------------------------------------------------------------------------- small dense kernels

@njit(cache=True)
def _cholesky(a) -> bool:
    """In-place lower Cholesky of the square ``a`` (upper triangle zeroed); False if a pivot is not positive."""
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        d = np.sqrt(s)
        a[j, j] = d
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / d
        for i in range(j):
            a[i, j] = 0.0
    return True


@njit(cache=True)
def _forward(lower, b):
    """``b <- L^-1 b`` for a matrix ``b`` (n, m)."""
    n, m = b.shape
    for c in range(m):
        for i in range(n):
            s = b[i, c]
            for k in range(i):
                s -= lower[i, k] * b[k, c]
            b[i, c] = s / lower[i, i]


@njit(cache=True)
def _forward_vector(lower, b):
    n = b.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= lower[i, k] * b[k]
        b[i] = s / lower[i, i]


@njit(cache=True)
def _backward(lower, b):
    """``b <- L^-T b`` for a matrix ``b`` (n, m)."""
    n, m = b.shape
    for c in range(m):
        for i in range(n - 1, -1, -1):
            s = b[i, c]
            for k in range(i + 1, n):
                s -= lower[k, i] * b[k, c]
            b[i, c] = s / lower[i, i]


@njit(cache=True)
def _backward_vector(lower, b):
    n = b.shape[0]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= lower[k, i] * b[k]
        b[i] = s / lower[i, i]


# ----------------------------------------------------------------------------------------- elimination

@njit(cache=True)
def _factor_chain(D, E, B, r, lam):
    """Block Cholesky of the chain, in place: ``D[k] <- L_k``, ``E[k] <- M_k``, ``B[k] <- Y_k = (L^-1 B)_k``,
    ``r[k] <- (L^-1 r)_k``.  Returns the first epoch whose pivot failed, or -1.  Explicit loops: for blocks
    of ten, a BLAS call (and its allocation) costs more than the arithmetic."""
    n, s = D.shape[0], D.shape[1]
    nb = B.shape[2]
    for k in range(n):
        dk = D[k]
        for i in range(s):
            dk[i, i] += lam
        if k > 0:
            m = E[k - 1]
            bk, bp, rk, rp = B[k], B[k - 1], r[k], r[k - 1]
            for i in range(s):
                for j in range(i + 1):  # the lower triangle is all the Cholesky reads
                    acc = 0.0
                    for l in range(s):
                        acc += m[i, l] * m[j, l]
                    dk[i, j] -= acc
                for c in range(nb):
                    acc = 0.0
                    for l in range(s):
                        acc += m[i, l] * bp[l, c]
                    bk[i, c] -= acc
                acc = 0.0
                for l in range(s):
                    acc += m[i, l] * rp[l]
                rk[i] -= acc
        if not _cholesky(dk):
            return k
        _forward(dk, B[k])
        _forward_vector(dk, r[k])
        if k < n - 1:
            ek = E[k]  # H_{k,k+1}; M_k = H_{k+1,k} L_k^-T = (L_k^-1 H_{k,k+1})^T
            _forward(dk, ek)
            for i in range(s):
                for j in range(i + 1, s):
                    t = ek[i, j]
                    ek[i, j] = ek[j, i]
                    ek[j, i] = t
    return -1


@njit(cache=True)
def _factor_points(D, B, r, lam):
    """Each point's block eliminated on its own (the same outputs as :func:`_factor_chain`)."""
    s = D.shape[1]
    for j in range(D.shape[0]):
        dj = D[j]
        for i in range(s):
            dj[i, i] += lam
        if not _cholesky(dj):
            return j
        _forward(dj, B[j])
        _forward_vector(dj, r[j])
    return -1


@njit(cache=True)
def _schur(Y, y, S, rhs):
    """``S -= sum Y_k^T Y_k``, ``rhs -= sum Y_k^T y_k``."""
    s, nb = Y.shape[1], Y.shape[2]
    for k in range(Y.shape[0]):
        yk, vk = Y[k], y[k]
        for a in range(nb):
            acc = 0.0
            for l in range(s):
                acc += yk[l, a] * vk[l]
            rhs[a] -= acc
            for b in range(a + 1):
                acc = 0.0
                for l in range(s):
                    acc += yk[l, a] * yk[l, b]
                S[a, b] -= acc
                if b != a:
                    S[b, a] -= acc


@njit(cache=True)
def _back_chain(D, E, Y, y, border_delta, out):
    """``out = L^-T (y - Y delta_b)`` through the chain (last epoch first; ``out`` may be ``y``).  Returns
    ``sum y_k . (y_k - Y_k delta_b)`` = ``-g^T delta`` of the chain (``L^T delta = y - Y delta_b``)."""
    n, s, nb = D.shape[0], D.shape[1], Y.shape[2]
    w = np.empty(s)
    total = 0.0
    for k in range(n - 1, -1, -1):
        yk = Y[k]
        for i in range(s):
            acc = y[k, i]
            for c in range(nb):
                acc -= yk[i, c] * border_delta[c]
            total += y[k, i] * acc
            if k < n - 1:
                m = E[k]
                for l in range(s):
                    acc -= m[l, i] * out[k + 1, l]
            w[i] = acc
        _backward_vector(D[k], w)
        for i in range(s):
            out[k, i] = w[i]
    return total


@njit(cache=True)
def _back_points(D, Y, y, border_delta, out):
    total = 0.0
    for j in range(D.shape[0]):
        w = y[j] - Y[j] @ border_delta
        total += y[j] @ w
        _backward_vector(D[j], w)
        out[j] = w
    return total


@njit(cache=True)
def _chain_border_solve(D, E, Y):
    """``Y <- X = L^-T Y`` in place (``A^-1 B`` from ``L^-1 B``), last epoch first."""
    n, s, nb = D.shape[0], D.shape[1], Y.shape[2]
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            m, yk, yn = E[k], Y[k], Y[k + 1]
            for i in range(s):
                for c in range(nb):
                    acc = 0.0
                    for l in range(s):
                        acc += m[l, i] * yn[l, c]
                    yk[i, c] -= acc
        _backward(D[k], Y[k])


@njit(cache=True)
def _chain_solve_columns(D, E, Z):
    """``Z <- A^-1 Z`` for columns ``Z`` (N, s, m) with the factorised chain (``D`` = L, ``E`` = M)."""
    n, s, m = Z.shape
    for k in range(n):
        if k > 0:
            mk, zk, zp = E[k - 1], Z[k], Z[k - 1]
            for i in range(s):
                for c in range(m):
                    acc = 0.0
                    for l in range(s):
                        acc += mk[i, l] * zp[l, c]
                    zk[i, c] -= acc
        _forward(D[k], Z[k])
    _chain_border_solve(D, E, Z)


@njit(cache=True)
def _point_solve_columns(D, Z):
    for j in range(D.shape[0]):
        _forward(D[j], Z[j])
        _backward(D[j], Z[j])


@njit(cache=True)
def _point_border_solve(D, Y):
    for j in range(D.shape[0]):
        _backward(D[j], Y[j])


@njit(cache=True)
def _marginal_epoch(lower, m_transposed, has_next, nxt, xk, border_covariance, index, out_k, z, sigma, t, u, xs):
    """One step of the selected inversion (module docstring), last epoch first: ``sigma = Z^T Z + T^T nxt T``
    with ``Z = L_k^-1``, ``T = M_k Z`` (``m_transposed`` = ``M_k^T``); ``nxt <- sigma``; ``out_k`` the
    ``index`` block of ``sigma + X_k S^-1 X_k^T``."""
    s = lower.shape[0]
    nb = xk.shape[1]
    m = index.shape[0]
    for i in range(s):
        for j in range(s):
            z[i, j] = 1.0 if i == j else 0.0
    _forward(lower, z)  # Z_k = L_k^-1 (lower triangular)
    for i in range(s):
        for j in range(i + 1):
            acc = 0.0
            for l in range(i, s):  # z[l, i] = 0 for l < i
                acc += z[l, i] * z[l, j]
            sigma[i, j] = acc
    if has_next:
        for i in range(s):  # T = M_k Z_k
            for j in range(s):
                acc = 0.0
                for l in range(j, s):
                    acc += m_transposed[l, i] * z[l, j]
                t[i, j] = acc
        for i in range(s):  # U = Sigma_{k+1} T
            for j in range(s):
                acc = 0.0
                for l in range(s):
                    acc += nxt[i, l] * t[l, j]
                u[i, j] = acc
        for i in range(s):  # Sigma += T^T U
            for j in range(i + 1):
                acc = 0.0
                for l in range(s):
                    acc += t[l, i] * u[l, j]
                sigma[i, j] += acc
    for i in range(s):
        for j in range(i):
            sigma[j, i] = sigma[i, j]
    for i in range(s):
        for j in range(s):
            nxt[i, j] = sigma[i, j]
    for a in range(m):
        for c in range(nb):
            acc = 0.0
            for d in range(nb):
                acc += xk[index[a], d] * border_covariance[d, c]
            xs[a, c] = acc
    for a in range(m):
        for b in range(m):
            acc = sigma[index[a], index[b]]
            for c in range(nb):
                acc += xs[a, c] * xk[index[b], c]
            out_k[a, b] = acc


@njit(cache=True)
def _chain_marginals(D, E, X, border_covariance, index, out, lag):
    """Selected inversion (module docstring): ``out[k] = Sigma_kk[index, index]`` for every epoch; and, when
    ``lag`` is not empty (``index`` then every component), ``lag[k] = Sigma_{k+1,k}``: the step's
    ``U = Sigma_{k+1} M_k L_k^-1`` (``Sigma_{k+1,k} = -U`` on the chain) plus the border's ``X_{k+1} S^-1 X_k^T``."""
    n, s, nb = D.shape[0], D.shape[1], X.shape[2]
    m = index.shape[0]
    with_lag = lag.shape[0] > 0
    nxt, sigma, z = np.zeros((s, s)), np.zeros((s, s)), np.empty((s, s))
    t, u, xs = np.empty((s, s)), np.empty((s, s)), np.empty((m, nb))
    mt = np.zeros((s, s))
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            mt[:, :] = E[k].T
        _marginal_epoch(D[k], mt, k < n - 1, nxt, X[k], border_covariance, index, out[k], z, sigma, t, u, xs)
        if with_lag and k < n - 1:  # xs = X_k S^-1 after the step
            for i in range(s):
                for j in range(s):
                    acc = -u[i, j]
                    for c in range(nb):
                        acc += X[k + 1, i, c] * xs[j, c]
                    lag[k, i, j] = acc


_NO_LAG = np.zeros((0, 1, 1))  # _chain_marginals without the lag-one blocks


@njit(cache=True)
def _point_marginals(D, X, border_covariance, out):
    s = D.shape[1]
    eye = np.eye(s)
    for j in range(D.shape[0]):
        z = eye.copy()
        _forward(D[j], z)
        xj = X[j]
        out[j] = z.T @ z + xj @ border_covariance @ xj.T


# ----------------------------------------------------------------------------------------- the system

@dataclass
class ArrowSystem:
    """``H`` and the gradient ``g`` of ``0.5 |J delta + r|^2`` in arrowhead blocks (module docstring).

    ``chain_diagonal`` (N, s, s), ``chain_next`` (N-1, s, s) = ``H[k, k+1]``, ``chain_border`` (N, s, b),
    ``chain_gradient`` (N, s); the same for points (P, p, p), (P, p, b), (P, p); ``border`` (b, b) and
    ``border_gradient`` (b,).  :meth:`solve` and :meth:`marginals` overwrite the blocks (factorise in place).
    """

    chain_diagonal: np.ndarray
    chain_next: np.ndarray
    chain_border: np.ndarray
    chain_gradient: np.ndarray
    point_diagonal: np.ndarray
    point_border: np.ndarray
    point_gradient: np.ndarray
    border: np.ndarray
    border_gradient: np.ndarray
    factored: bool = False
    gradient_step: float = float("nan")  # g^T delta of the last solve
    # set by a fused pass that factorised the chain as it formed it (lt_graph.graph.batched): the chain's
    # blocks then hold L, M, Y, y already, and its share of the Schur complement is here
    chain_factored: bool = False
    chain_schur: np.ndarray | None = None
    chain_rhs: np.ndarray | None = None
    factored_lambda: float = 0.0
    # when ``chain_next`` is not stored (empty): the object that recomputes the M_k blocks in the backward passes
    # (lt_graph.graph.batched.MotionCoupling: the motion intervals at the linearisation point)
    coupling: object = None

    @classmethod
    def zeros(cls, n_epochs: int, state_dim: int, n_points: int, point_dim: int, border_dim: int,
              store_next: bool = True) -> "ArrowSystem":
        """Zero blocks; ``store_next=False`` leaves ``chain_next`` empty (see ``coupling``)."""
        return cls(np.zeros((n_epochs, state_dim, state_dim)),
                   np.zeros((max(n_epochs - 1, 0) if store_next else 0, state_dim, state_dim)),
                   np.zeros((n_epochs, state_dim, border_dim)), np.zeros((n_epochs, state_dim)),
                   np.zeros((n_points, point_dim, point_dim)), np.zeros((n_points, point_dim, border_dim)),
                   np.zeros((n_points, point_dim)), np.zeros((border_dim, border_dim)), np.zeros(border_dim))

    def clear(self) -> None:
        """Every block zero again (for the next linearisation into the same memory)."""
        for a in (self.chain_diagonal, self.chain_next, self.chain_border, self.chain_gradient, self.point_diagonal,
                  self.point_border, self.point_gradient, self.border, self.border_gradient):
            a.fill(0.0)
        self.factored = self.chain_factored = False
        self.coupling = None

    @property
    def border_dim(self) -> int:
        return self.border.shape[0]

    def _eliminate(self, lam: float):
        if self.factored:
            raise RuntimeError("the system is factorised already (its blocks were overwritten)")
        self.factored = True
        r_points = np.negative(self.point_gradient, out=self.point_gradient)  # in place: no O(N) temporaries
        if self.chain_factored:
            if lam != self.factored_lambda:
                raise ValueError("the chain was factorised with another lambda")
            r_chain = self.chain_gradient
        else:
            r_chain = np.negative(self.chain_gradient, out=self.chain_gradient)
            bad = _factor_chain(self.chain_diagonal, self.chain_next, self.chain_border, r_chain, lam) \
                if len(self.chain_diagonal) else -1
            if bad >= 0:
                raise NotPositiveDefinite(f"epoch {bad}: pivot not positive")
        bad = _factor_points(self.point_diagonal, self.point_border, r_points, lam) if len(self.point_diagonal) else -1
        if bad >= 0:
            raise NotPositiveDefinite(f"point {bad}: pivot not positive")
        schur = self.border + lam * np.eye(self.border_dim)
        rhs = -self.border_gradient.copy()
        if self.border_dim:
            if self.chain_factored:
                schur -= self.chain_schur
                rhs -= self.chain_rhs
            else:
                _schur(self.chain_border, r_chain, schur, rhs)
            _schur(self.point_border, r_points, schur, rhs)
        return r_chain, r_points, 0.5 * (schur + schur.T), rhs

    def solve(self, lam: float = 0.0, in_place: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(H + lam I) delta = -g``: ``(delta_chain (N, s), delta_points (P, p), delta_border (b,))``.

        ``in_place``: the steps are written over the gradient blocks (views into the system, valid until it is
        refilled): a solve allocates nothing of the chain's size.  ``gradient_step`` is then ``g^T delta``."""
        border_gradient = self.border_gradient.copy()
        r_chain, r_points, schur, rhs = self._eliminate(lam)
        border_delta = _border_solve(schur, rhs)
        chain = r_chain if in_place else np.empty_like(r_chain)
        points = r_points if in_place else np.empty_like(r_points)
        total = float(border_gradient @ border_delta)
        if len(chain) and self.coupling is not None:
            total -= self.coupling.back_chain(self, r_chain, border_delta, chain)
        elif len(chain):
            total -= _back_chain(self.chain_diagonal, self.chain_next, self.chain_border, r_chain, border_delta, chain)
        if len(points):
            total -= _back_points(self.point_diagonal, self.point_border, r_points, border_delta, points)
        self.gradient_step = total
        return chain, points, border_delta

    def marginals(self, state_index) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """At ``lambda = 0``: every epoch's covariance block over ``state_index`` (N, m, m), every point's
        (P, p, p), and the border's joint covariance (b, b)."""
        _, _, schur, _ = self._eliminate(0.0)
        border_covariance = _border_inverse(schur)
        index = np.asarray(state_index, np.int64)
        chain = np.empty((len(self.chain_diagonal), len(index), len(index)))
        points = np.empty(self.point_diagonal.shape)
        if len(chain) and self.coupling is not None:
            self.coupling.border_solve(self)
            self.coupling.marginals(self, border_covariance, index, chain)
        elif len(chain):
            _chain_border_solve(self.chain_diagonal, self.chain_next, self.chain_border)
            _chain_marginals(self.chain_diagonal, self.chain_next, self.chain_border, border_covariance, index, chain,
                             _NO_LAG)
        if len(points):
            _point_border_solve(self.point_diagonal, self.point_border)
            _point_marginals(self.point_diagonal, self.point_border, border_covariance, points)
        return chain, points, border_covariance

    def border_cross_covariances(self, state_index, border_covariance) -> tuple[np.ndarray, np.ndarray]:
        """After :meth:`marginals`: every epoch's covariance with the border over ``state_index`` (N, m, b) and
        every point's (P, p, b), ``Sigma_kb = -X_k Sigma_bb`` with ``X = A^-1 B`` (the chain's and the points'
        border columns solved by :meth:`marginals`, in place): the block inverse of ``[[A, B], [B^T, C]]``.
        A prediction from a state and the border together needs it (the held-out readings of the validation):
        a latency, for one, is strongly anti-correlated with the path it shifts."""
        index = np.asarray(state_index, np.int64)
        border_covariance = np.asarray(border_covariance, float)
        chain = -np.einsum("kib,bc->kic", self.chain_border[:, index, :], border_covariance)
        points = -np.einsum("kib,bc->kic", self.point_border, border_covariance)
        return chain, points


def joint_marginals(system: "ArrowSystem") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """At ``lambda = 0``: every epoch's whole covariance block (N, s, s), the lag-one blocks
    ``Sigma_{k+1,k}`` (N-1, s, s), every point's (P, p, p) and the border's (b, b): what an expectation over
    an interval's two states needs (the noise estimation's redundancies, :mod:`lt_graph.graph.noise_estimation`).
    Needs the stored coupling blocks (``chain_next``)."""
    if system.coupling is not None:
        raise ValueError("joint marginals need the stored coupling blocks (a log of at most "
                         "STORE_COUPLING_BYTES of them)")
    _, _, schur, _ = system._eliminate(0.0)
    border_covariance = _border_inverse(schur)
    n, s = system.chain_diagonal.shape[:2]
    chain = np.empty((n, s, s))
    lag = np.empty((max(n - 1, 0), s, s))
    points = np.empty(system.point_diagonal.shape)
    if n:
        _chain_border_solve(system.chain_diagonal, system.chain_next, system.chain_border)
        _chain_marginals(system.chain_diagonal, system.chain_next, system.chain_border, border_covariance,
                         np.arange(s, dtype=np.int64), chain, lag)
    if len(points):
        _point_border_solve(system.point_diagonal, system.point_border)
        _point_marginals(system.point_diagonal, system.point_border, border_covariance, points)
    return chain, lag, points, border_covariance


def _border_solve(schur: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    if not len(rhs):
        return np.zeros(0)
    lower = schur.copy()
    if not _cholesky(lower):
        raise NotPositiveDefinite("border: the Schur complement is not positive definite")
    x = rhs.copy()
    _forward_vector(lower, x)
    _backward_vector(lower, x)
    return x


def _border_inverse(schur: np.ndarray) -> np.ndarray:
    n = schur.shape[0]
    if not n:
        return np.zeros((0, 0))
    lower = schur.copy()
    if not _cholesky(lower):
        raise NotPositiveDefinite("border: the Schur complement is not positive definite")
    z = np.eye(n)
    _forward(lower, z)
    return z.T @ z
