"""Every estimated point's marginal covariance from one square-root elimination of a calibration graph.

A static calibration graph (Zhuang et al. section 3; the distance-only case, section 3.2, eq. 31-38, is the
one of range-only trackers) has the arrowhead structure of :mod:`lt_graph.graph.arrow`: a reading or a
point-on-plane factor touches one point and some instrument unknowns (poses, beam-length offsets, mirror
parameters, planes: the *border*); no factor touches two points.  The graph is linearised once at the
solution (the whitened Jacobian, as ``gtsam.Marginals`` does), and:

* each point's rows ``[A_p | A_b]`` are reduced by one Householder QR (points with the same number of rows
  at once) to ``[R_pp  R_pb]`` (its three rows) and the rows they leave on the border;
* the border's rows (those left by every point and the factors that touch no point) are reduced by one more
  QR to ``R_bb``; ``Sigma_bb = R_bb^-1 R_bb^-T`` by triangular solves, never forming ``A^T A``;
* a point's covariance is ``R_pp^-1 R_pp^-T + K Sigma_bb K^T`` with ``K = R_pp^-1 R_pb``.

This is the covariance of the Gauss-Newton linearisation that ``gtsam.Marginals(graph, values)`` gives for a
``Point3`` key (a test holds them equal), in O(number of points) work, for either calibration engine: a
batched result's :class:`lt_graph.graph.batched_calibration.DeferredCalibrationGraph` builds the GTSAM graph
with the noise its solve used.  Point covariances are in the world frame, m^2 (a ``Point3``'s tangent is its
world coordinates).
"""

from __future__ import annotations

from collections.abc import Mapping

import gtsam
import numpy as np

__all__ = ["point_covariances", "point_covariances_of"]


def point_covariances(result) -> dict[int, np.ndarray]:
    """Each estimated point's (3, 3) marginal covariance, world frame, m^2, by log point index.

    ``result``: a :class:`lt_graph.graph.calibration.CalibrationResult` (either engine).  The batched engine's
    marginals already hold them (its arrowhead elimination, the same square-root steps); otherwise they are
    computed here.  Raises ``ValueError`` if a factor of the graph ties two points together, is a hard
    constraint (a zero sigma), or a point or the border is not determined (a rank-deficient elimination).
    """
    from .marginals import StructuredMarginals

    marginals = getattr(result, "marginals", None)
    if isinstance(marginals, StructuredMarginals) and result.model.point_keys:
        keys = list(result.model.point_keys.values())
        found = marginals.position_covariances(keys)
        found = 0.5 * (found + np.swapaxes(found, 1, 2))  # symmetric to the bit, as the QR path's
        return {int(j): found[i] for i, j in enumerate(result.model.point_keys)}
    return point_covariances_of(result.model.graph, result.values, result.model.point_keys)


def point_covariances_of(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                         point_keys: Mapping[int, int]) -> dict[int, np.ndarray]:
    """:func:`point_covariances` of ``graph`` linearised at ``values``; ``point_keys`` maps a point's index to
    its ``Point3`` key (every other variable is border)."""
    if not point_keys:
        return {}
    linear = graph.linearize(values)
    dims = {int(k): int(d) for k, d in values.dims().items()}
    index_of = {int(key): i for i, key in enumerate(point_keys.values())}
    for key in index_of:
        if dims.get(key) != 3:
            raise ValueError(f"key {gtsam.DefaultKeyFormatter(key)} is no 3-d point")
    border_keys = sorted(k for k in dims if k not in index_of)
    offsets = np.concatenate([[0], np.cumsum([dims[k] for k in border_keys])]).astype(int)
    column = {k: int(offsets[i]) for i, k in enumerate(border_keys)}
    nb = int(offsets[-1])

    point_rows: list[list[np.ndarray]] = [[] for _ in index_of]  # per point: (m, 3 + nb) blocks
    border_rows: list[np.ndarray] = []
    for i in range(linear.size()):
        factor = linear.at(i)
        if factor is None:
            continue
        keys = [int(k) for k in factor.keys()]  # noqa: SIM118 (a KeyVector)
        points = [k for k in keys if k in index_of]
        if len(points) > 1:
            raise ValueError(f"factor {i} ties points {[gtsam.DefaultKeyFormatter(k) for k in points]} together")
        if not isinstance(factor, gtsam.JacobianFactor):  # the binding may hand a Jacobian factor as its base
            factor = gtsam.JacobianFactor(factor)
        a, _ = factor.jacobian()  # whitened by the factor's noise model
        if factor.isConstrained():  # GTSAM keeps a (unit) constrained model on a tiny-sigma prior's factor
            sigmas = np.asarray(factor.get_model().sigmas(), float)
            if not np.all(sigmas > 0):
                raise ValueError(f"factor {i} is a hard constraint (a zero sigma): no square-root information")
            a = a / sigmas[:, None]
        rows = np.zeros((a.shape[0], 3 + nb))
        start = 0
        for key in keys:
            d = dims[key]
            if key in index_of:
                rows[:, :3] = a[:, start:start + d]
            else:
                rows[:, 3 + column[key]:3 + column[key] + d] = a[:, start:start + d]
            start += d
        if points:
            point_rows[index_of[points[0]]].append(rows)
        else:
            border_rows.append(rows[:, 3:])

    stacked = [np.vstack(r) if r else np.zeros((0, 3 + nb)) for r in point_rows]
    n = len(stacked)
    r_pp = np.empty((n, 3, 3))
    r_pb = np.empty((n, 3, nb))
    by_count: dict[int, list[int]] = {}
    for i, rows in enumerate(stacked):
        by_count.setdefault(rows.shape[0], []).append(i)
    names = list(point_keys)
    for count, members in by_count.items():
        if count < 3:
            raise ValueError(f"point {names[members[0]]} has {count} measurement rows: not determined")
        r = np.linalg.qr(np.stack([stacked[i] for i in members]), mode="r")  # (g, min(count, 3 + nb), 3 + nb)
        r_pp[members] = r[:, :3, :3]
        r_pb[members] = r[:, :3, 3:]
        if r.shape[1] > 3 and nb:
            border_rows.extend(r[:, 3:, 3:])
    diagonal = np.abs(np.einsum("nii->ni", r_pp))
    scale = np.abs(r_pp).reshape(n, -1).max(axis=1)
    bad = np.flatnonzero(~(diagonal.min(axis=1) > 1e-13 * scale))
    if len(bad):
        raise ValueError(f"point {names[int(bad[0])]} is not determined by its factors (rank-deficient)")
    eye = np.broadcast_to(np.eye(3), (n, 3, 3))
    r_inv = np.linalg.solve(r_pp, eye)  # R_pp^-1
    own = r_inv @ np.swapaxes(r_inv, 1, 2)
    if nb:
        border = np.vstack(border_rows) if border_rows else np.zeros((0, nb))
        if border.shape[0] < nb:
            raise ValueError("the border (instrument unknowns) is not determined: fewer rows than unknowns")
        r_bb = np.linalg.qr(border, mode="r")
        d = np.abs(np.diag(r_bb))
        if not d.min() > 1e-13 * np.abs(r_bb).max():
            raise ValueError("the border (instrument unknowns) is not determined (rank-deficient)")
        z = np.linalg.solve(r_bb, np.eye(nb))  # R_bb^-1: Sigma_bb = Z Z^T
        k = r_inv @ r_pb @ z  # (n, 3, nb): K Z
        own = own + k @ np.swapaxes(k, 1, 2)
    own = 0.5 * (own + np.swapaxes(own, 1, 2))
    return {j: own[i] for i, j in enumerate(names)}
