"""Marginal covariances at the solution through ``gtsam.Marginals``.

``gtsam.Marginals(graph, values)`` linearizes the graph at ``values``; called from Python on a
Python-owned Values that is linear in the graph size (no copies, notes section 1).  It then
eliminates once (multifrontal Cholesky) and answers per-key and joint queries from the
Bayes tree.

* :func:`position_covariances`: the 3x3 position block of every epoch's state (or of
  ``Point3`` keys), one query per key on the one factorization.
* :func:`joint_covariance`: the joint covariance of a few parameter keys (tracker poses,
  offsets, plane, ...) as one dense matrix with its block layout.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import gtsam

from factors.target import resolve_model

__all__ = ["Marginals", "StructuredMarginals", "position_covariances", "joint_covariance", "JointCovariance"]


@dataclass(frozen=True)
class JointCovariance:
    """A joint covariance over ``keys`` in the caller's order; ``slices[key]`` is each block's rows/columns."""

    keys: tuple[int, ...]
    matrix: np.ndarray
    slices: dict[int, slice]

    def block(self, k1: int, k2: int | None = None) -> np.ndarray:
        return self.matrix[self.slices[k1], self.slices[k1 if k2 is None else k2]]


class Marginals:
    """One factorization of the graph at ``values``, queried for many blocks."""

    def __init__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                 factorization=None):
        self._values_dims = {int(k): int(d) for k, d in values.dims().items()}
        self._tree = self._linear = None
        self._graph, self._values = graph, values
        if factorization is None:
            try:
                self._marginals = gtsam.Marginals(graph, values)
            except RuntimeError:
                self._use_qr()
        else:
            self._marginals = gtsam.Marginals(graph, values, factorization)

    def _use_qr(self) -> None:
        """Cholesky squares the condition number: a nearly unobservable unknown held only by its prior (one
        tracker's latency, a held pose component) can cancel to a non-positive pivot.  Householder QR of the
        whitened Jacobian does not square it; the Bayes tree it gives answers the same queries."""
        self._marginals = None
        self._linear = self._graph.linearize(self._values)
        ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(self._graph)
        self._tree = self._linear.eliminateMultifrontal(ordering, gtsam.EliminateQR)

    @property
    def gtsam(self) -> gtsam.Marginals | None:
        return self._marginals

    def _marginal(self, key: int) -> np.ndarray:
        if self._marginals is not None:
            try:
                return self._marginals.marginalCovariance(int(key))
            except RuntimeError:  # as in joint(): a per-key elimination can meet an indeterminate pivot
                self._use_qr()
        try:
            return self._tree.marginalCovariance(int(key))
        except RuntimeError:  # the tree's marginal re-eliminates by Cholesky: stay with QR throughout
            return self._qr_marginal(int(key))

    def _qr_marginal(self, key: int) -> np.ndarray:
        """The marginal of one key by QR alone: the Bayes tree's marginal factor eliminated by Householder QR,
        its square-root information ``R`` (upper triangular), and ``Sigma = R^-1 R^-T`` by triangular solves
        (never forming ``R^T R``, whose condition number is the square of ``R``'s)."""
        factor = self._tree.marginalFactor(key, gtsam.EliminateQR)
        a, _ = factor.jacobian()
        r = np.linalg.qr(np.asarray(a, float), mode="r")
        inverse = np.linalg.solve(r, np.eye(r.shape[0]))
        return inverse @ inverse.T

    def covariance(self, key: int) -> np.ndarray:
        """The marginal covariance of one variable (tangent space)."""
        return np.asarray(self._marginal(key))

    def position_cross(self, epoch_keys: Sequence[int], keys: Sequence[int], state_model="ct") -> np.ndarray:
        """Every epoch's position covariance with the variables ``keys`` (len(epoch_keys), 3, their stacked
        tangent dimensions): one GTSAM joint marginal per epoch, for the GTSAM engine's (short) logs; the
        batched engine keeps them from its elimination (:meth:`StructuredMarginals.position_cross`)."""
        index = np.asarray(resolve_model(state_model).position_index)
        marginals = self.gtsam
        if marginals is None:
            raise KeyError("the positions' covariances with the unknowns need GTSAM's marginals")
        rows = []
        for epoch in epoch_keys:
            joint = marginals.jointMarginalCovariance(gtsam.KeyVector([int(epoch)] + [int(k) for k in keys]))
            rows.append(np.hstack([np.asarray(joint.at(int(epoch), int(k)))[index] for k in keys])
                        if len(keys) else np.zeros((3, 0)))
        return np.array(rows).reshape(len(epoch_keys), 3, -1)

    def position_covariances(self, keys: Sequence[int], state_model=None) -> np.ndarray:
        """(len(keys), 3, 3): position blocks; ``state_model`` gives the position components of state vectors
        (None: ``Point3`` keys, or vectors whose first three entries are the position)."""
        model = resolve_model(state_model)
        index = np.arange(3) if model is None else np.asarray(model.position_index)
        out = np.empty((len(keys), 3, 3))
        ix = np.ix_(index, index)
        marginal = self._marginal
        for i, key in enumerate(keys):
            out[i] = marginal(int(key))[ix]
        return out

    def joint(self, keys: Sequence[int]) -> JointCovariance:
        """Joint covariance of ``keys`` (in this order)."""
        keys = tuple(int(k) for k in keys)
        if len(set(keys)) != len(keys):
            raise ValueError("keys must be distinct")
        dims = [self._values_dims[k] for k in keys]
        offsets = np.concatenate([[0], np.cumsum(dims)])
        slices = {k: slice(int(offsets[i]), int(offsets[i + 1])) for i, k in enumerate(keys)}
        matrix = np.empty((offsets[-1], offsets[-1]))
        if self._marginals is not None:
            try:
                joint = self._marginals.jointMarginalCovariance(gtsam.KeyVector(list(keys)))
            except RuntimeError:  # the joint's own elimination can meet what the per-key one did not
                self._use_qr()
                return self.joint(keys)
            for k1 in keys:
                for k2 in keys:
                    matrix[slices[k1], slices[k2]] = joint.at(k1, k2)
            return JointCovariance(keys, matrix, slices)
        ordering = gtsam.Ordering()
        for key in keys:
            ordering.push_back(key)
        net = self._linear.marginalMultifrontalBayesNet(ordering, gtsam.EliminateQR)
        r, _ = net.matrix()  # columns in the order of the net's frontal variables
        net_order = []
        for i in range(net.size()):  # a conditional's frontal keys come first and fill the rows of its R
            conditional, rows = net.at(i), 0
            for key in conditional.keys():
                if rows >= conditional.R().shape[0]:
                    break
                net_order.append(int(key))
                rows += self._values_dims[int(key)]
        columns = np.concatenate([np.arange(offsets[keys.index(k)], offsets[keys.index(k) + 1]) for k in net_order])
        inverse = np.linalg.solve(np.asarray(r, float), np.eye(r.shape[0]))
        matrix[np.ix_(columns, columns)] = inverse @ inverse.T
        return JointCovariance(keys, matrix, slices)


def position_covariances(graph, values, keys: Sequence[int], state_model=None) -> np.ndarray:
    """(N, 3, 3) marginal position covariances of the epochs ``keys`` (see :meth:`Marginals.position_covariances`)."""
    return Marginals(graph, values).position_covariances(keys, state_model)


def joint_covariance(graph, values, keys: Sequence[int]) -> JointCovariance:
    """Joint marginal covariance of parameter ``keys`` (see :meth:`Marginals.joint`)."""
    return Marginals(graph, values).joint(keys)


class StructuredMarginals:
    """The answers of :class:`Marginals` from the arrowhead elimination (:meth:`lt_graph.graph.arrow.ArrowSystem.marginals`).

    Holds what the smoother reports: every epoch's position covariance (N, 3, 3), every point's
    covariance, and the border unknowns' joint covariance; :meth:`joint` answers for border keys
    (and points, whose cross-covariances with the border are not kept: a joint over points and
    unknowns is refused rather than given wrong).  ``position_border`` (N, 3, b), when given: every epoch's
    position covariance with the border, for :meth:`position_cross`.
    """

    def __init__(self, epoch_keys: Sequence[int], epoch_positions: np.ndarray, point_keys: Sequence[int],
                 point_covariances: np.ndarray, border_keys: Sequence[int], border_dims: Sequence[int],
                 border_covariance: np.ndarray, position_border: np.ndarray | None = None):
        self._epoch_keys = np.asarray(epoch_keys, dtype=np.uint64)  # sorted: K.state(k) in k order (no dict)
        self._source_keys = epoch_keys
        self._positions = epoch_positions
        self._point = {int(k): i for i, k in enumerate(point_keys)}
        self._points = point_covariances
        offsets = np.concatenate([[0], np.cumsum(np.asarray(border_dims, int))]).astype(int)
        self._border = {int(k): slice(int(offsets[i]), int(offsets[i + 1])) for i, k in enumerate(border_keys)}
        self._border_covariance = border_covariance
        self._position_border = position_border

    def position_cross(self, epoch_keys: Sequence[int], keys: Sequence[int], state_model="ct") -> np.ndarray:
        """Every epoch's position covariance with the border unknowns ``keys`` (N, 3, their stacked tangent
        dimensions), in the order of ``keys``; kept only when the marginals were asked for it, for every epoch
        (``epoch_keys``: all of them, in order, as :class:`Marginals.position_cross` takes them)."""
        if len(epoch_keys) != len(self._epoch_keys):
            raise KeyError("the positions' covariances with the unknowns are kept for every epoch at once")
        if self._position_border is None:
            raise KeyError("the positions' covariances with the unknowns were not kept "
                           "(SmootherOptions.position_border_covariance)")
        index = np.concatenate([np.arange(self._border[int(k)].start, self._border[int(k)].stop) for k in keys]) \
            if len(keys) else np.zeros(0, int)
        return self._position_border[:, :, index]

    @property
    def gtsam(self) -> None:
        return None

    def covariance(self, key: int) -> np.ndarray:
        """The marginal covariance of a point or a border unknown (an epoch's full state is not kept)."""
        key = int(key)
        if key in self._point:
            return self._points[self._point[key]].copy()
        if key in self._border:
            s = self._border[key]
            return self._border_covariance[s, s].copy()
        raise KeyError(f"no marginal kept for key {key} (epochs keep their position block)")

    def position_covariances(self, keys: Sequence[int], state_model=None) -> np.ndarray:
        """(len(keys), 3, 3) for epoch keys (their position block) or point keys."""
        if len(keys) == len(self._epoch_keys) and (keys is self._source_keys or
                                                   np.array_equal(np.asarray(keys, np.uint64), self._epoch_keys)):
            return self._positions  # every epoch in order: the array itself, not a copy
        wanted = np.asarray([int(k) for k in keys], dtype=np.uint64)
        index = np.searchsorted(self._epoch_keys, wanted)
        inside = index < len(self._epoch_keys)
        if len(wanted) and inside.all() and np.array_equal(self._epoch_keys[index], wanted):
            return self._positions[index]
        if not len(wanted):
            return np.zeros((0, 3, 3))
        return np.array([self.covariance(int(k))[:3, :3] for k in wanted]).reshape(len(wanted), 3, 3)

    def joint(self, keys: Sequence[int]) -> JointCovariance:
        keys = tuple(int(k) for k in keys)
        if len(set(keys)) != len(keys):
            raise ValueError("keys must be distinct")
        if not all(k in self._border for k in keys):
            if len(keys) == 1:
                c = self.covariance(keys[0])
                return JointCovariance(keys, c, {keys[0]: slice(0, c.shape[0])})
            raise KeyError("a joint covariance is kept for the instrument unknowns only")
        index = np.concatenate([np.arange(self._border[k].start, self._border[k].stop) for k in keys]) \
            if keys else np.zeros(0, int)
        dims = [self._border[k].stop - self._border[k].start for k in keys]
        offsets = np.concatenate([[0], np.cumsum(dims)]).astype(int)
        slices = {k: slice(int(offsets[i]), int(offsets[i + 1])) for i, k in enumerate(keys)}
        return JointCovariance(keys, self._border_covariance[np.ix_(index, index)], slices)
