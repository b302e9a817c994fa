"""Observability of the unknowns on the batched engine: the measurement Jacobian reduced onto the border.

The same analysis as :func:`lt_graph.graph.model_observability.observability_of` (formats spec
section 3; Zhuang et al. section 3): the whitened measurement Jacobian (priors left out), its
parameter columns named and scaled to unit norm, the states and points (nuisance) projected out,
then the singular values, null space and gauges of what is left
(:func:`lt_graph.graph.observability.analyse_reduced`).  What changes is how the nuisance is
projected out: never the whole Jacobian at once.

1. The nuisance block of ``J^T J`` is factorised by the arrowhead elimination
   (:mod:`lt_graph.graph.arrow`), giving ``X = (J_n^T J_n)^-1 J_n^T J_p`` per epoch and point:
   the same least-squares solve as :func:`~lt_graph.graph.observability.analyse`'s sparse LU.
2. The reduced rows ``J_p - J_n X`` (one per measurement row) are formed in chunks and folded
   into the triangular ``R`` of a running QR: ``R^T R`` is the Schur complement on the border, but
   its singular values come from rows, without squaring the condition number.  Memory is one
   chunk of rows, time linear in the readings.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from factors.switching import DIMENSION
from lt_graph.models.motion import ct_jacobian_into

from ..types import Scene
from .arrow import (_chain_border_solve, _chain_solve_columns, _factor_chain, _factor_points, _point_border_solve,
                    _point_solve_columns)
from .arrow import NotPositiveDefinite
from .batched import _CT_INDEX, BatchProblem, BatchValues, _reading_row, _robust
from .build import ModelGraph
from .model_observability import _named_maps, gauge_directions
from .observability import Observability, analyse_reduced

__all__ = ["observability_batched"]

_CHUNK = 200_000  # rows of the reduced Jacobian held at once


@njit(cache=True)
def _reduced_reading_rows(kind, is_state, target, local, c, present, whiten, rot, trans, latency, offset, cols,
                          robust, robust_k, X, start, stop, out):
    """Rows ``sqrt(w) W (J_b - J_t X_target)`` of readings ``start:stop`` into ``out`` (3 per reading)."""
    dim = local.shape[1]
    nb = X.shape[2]
    hq = np.empty(3)
    jq = np.empty((3, 3))
    e = np.empty(3)
    jt = np.empty((3, dim))
    jb = np.empty((3, 8))
    we = np.empty(3)
    row = np.empty((3, nb))
    for i in range(start, stop):
        _reading_row(kind, is_state, local[target[i]], c[i], present[i], rot, trans, latency, offset, e, jt, jb,
                     hq, jq)
        w = whiten[i if whiten.shape[0] > 1 else 0]
        for a in range(3):
            we[a] = w[a, 0] * e[0] + w[a, 1] * e[1] + w[a, 2] * e[2]
        norm = math.sqrt(we[0] * we[0] + we[1] * we[1] + we[2] * we[2])
        _, weight = _robust(robust, robust_k, norm)
        root = math.sqrt(weight)
        xk = X[target[i]]
        for a in range(3):
            for b in range(nb):
                acc = 0.0
                for l in range(dim):
                    acc -= jt[a, l] * xk[l, b]
                row[a, b] = acc
            for s in range(8):
                if cols[s] >= 0:
                    row[a, cols[s]] += jb[a, s]
        base = 3 * (i - start)
        for a in range(3):
            for b in range(nb):
                out[base + a, b] = root * (w[a, 0] * row[0, b] + w[a, 1] * row[1, b] + w[a, 2] * row[2, b])


@njit(cache=True)
def _normal_residual_readings(kind, is_state, target, local, c, present, whiten, rot, trans, latency, offset, cols,
                              robust, robust_k, X, acc_out):
    """``acc[target] += J_t^T (J_b - J_t X_target)`` over the readings (whitened, re-weighted rows): minus the
    residual of the normal equations ``J_n^T J_n X = J_n^T J_p`` that ``X`` solves."""
    dim = local.shape[1]
    nb = X.shape[2]
    hq = np.empty(3)
    jq = np.empty((3, 3))
    e = np.empty(3)
    jt = np.empty((3, dim))
    jb = np.empty((3, 8))
    we = np.empty(3)
    row = np.empty((3, nb))
    wrow = np.empty((3, nb))
    wt = np.empty((3, dim))
    for i in range(target.shape[0]):
        _reading_row(kind, is_state, local[target[i]], c[i], present[i], rot, trans, latency, offset, e, jt, jb,
                     hq, jq)
        w = whiten[i if whiten.shape[0] > 1 else 0]
        for a in range(3):
            we[a] = w[a, 0] * e[0] + w[a, 1] * e[1] + w[a, 2] * e[2]
        norm = math.sqrt(we[0] * we[0] + we[1] * we[1] + we[2] * we[2])
        _, weight = _robust(robust, robust_k, norm)
        xk = X[target[i]]
        for a in range(3):
            for b in range(nb):
                t = 0.0
                for l in range(dim):
                    t -= jt[a, l] * xk[l, b]
                row[a, b] = t
            for s in range(8):
                if cols[s] >= 0:
                    row[a, cols[s]] += jb[a, s]
        for a in range(3):
            for b in range(nb):
                wrow[a, b] = w[a, 0] * row[0, b] + w[a, 1] * row[1, b] + w[a, 2] * row[2, b]
            for b in range(dim):
                wt[a, b] = w[a, 0] * jt[0, b] + w[a, 1] * jt[1, b] + w[a, 2] * jt[2, b]
        out = acc_out[target[i]]
        for l in range(dim):
            for b in range(nb):
                t = 0.0
                for a in range(3):
                    t += wt[a, l] * wrow[a, b]
                out[l, b] += weight * t


@njit(cache=True)
def _reduced_motion_block(c, x0, xk, xn, is_ct, rows_k, rows_next, steps, pos, vel, acc, w, jac, jk, red):
    """Interval ``k -> k+1`` of class ``c`` at state ``x0``: its whitened Jacobian on ``x_k`` into ``jk`` and its
    reduced rows ``red = -(J_k X_k + J_{k+1} X_{k+1})`` (``xk``, ``xn`` the two epochs' nuisance solves)."""
    dim = x0.shape[0]
    nb = xk.shape[1]
    wn = rows_next[c]
    if is_ct[c]:
        ct_jacobian_into(x0, steps[c], pos, vel, acc, w, jac)
        for i in range(dim):
            for j in range(dim):
                t = 0.0
                for l in range(dim):
                    t -= wn[i, l] * jac[l, j]
                jk[i, j] = t
    else:
        jk[:, :] = rows_k[c]
    for i in range(dim):
        for b in range(nb):
            t = 0.0
            for l in range(dim):
                t += jk[i, l] * xk[l, b] + wn[i, l] * xn[l, b]
            red[i, b] = -t


@njit(cache=True)
def _normal_residual_motion(states, klass, is_ct, rows_k, rows_next, steps, pos, vel, acc, w, X, acc_out):
    """The motion rows' share of :func:`_normal_residual_readings` (they have no border columns)."""
    dim = states.shape[1]
    nb = X.shape[2]
    jac = np.empty((dim, dim))
    jk = np.empty((dim, dim))
    red = np.empty((dim, nb))
    for k in range(klass.shape[0]):
        c = klass[k]
        _reduced_motion_block(c, states[k], X[k], X[k + 1], is_ct, rows_k, rows_next, steps, pos, vel, acc, w, jac,
                              jk, red)
        wn = rows_next[c]
        for l in range(dim):
            for b in range(nb):
                t0 = 0.0
                t1 = 0.0
                for i in range(dim):
                    t0 += jk[i, l] * red[i, b]
                    t1 += wn[i, l] * red[i, b]
                acc_out[k, l, b] += t0
                acc_out[k + 1, l, b] += t1


@njit(cache=True)
def _reduced_motion_rows(states, klass, is_ct, rows_k, rows_next, steps, pos, vel, acc, w, X, start, stop, out):
    """Rows ``-(J_k X_k + J_{k+1} X_{k+1})`` of intervals ``start:stop`` into ``out`` (10 per interval)."""
    dim = states.shape[1]
    nb = X.shape[2]
    jac = np.empty((dim, dim))
    jk = np.empty((dim, dim))
    red = np.empty((dim, nb))
    for k in range(start, stop):
        _reduced_motion_block(klass[k], states[k], X[k], X[k + 1], is_ct, rows_k, rows_next, steps, pos, vel, acc, w,
                              jac, jk, red)
        base = dim * (k - start)
        out[base:base + dim, :] = red


class _RunningQR:
    """``R`` of the rows seen so far (``R^T R = sum rows^T rows``), folded chunk by chunk."""

    def __init__(self, columns: int):
        self.r = np.zeros((0, columns))

    def add(self, rows: np.ndarray) -> None:
        if len(rows):
            self.r = np.linalg.qr(np.vstack([self.r, rows]), mode="r")


def observability_batched(problem: BatchProblem, values: BatchValues, scene: Scene, model: ModelGraph
                          ) -> Observability:
    """Formats spec section 3 for the batched problem at ``values`` (module docstring)."""
    named = _named_maps(model, values.border, scene)
    names: list[str] = []
    blocks = []
    for unknown in model.unknowns:
        component_names, _, to_tangent = named[unknown.key]
        if not component_names:
            continue
        block = np.zeros((problem.border_dim, len(component_names)))
        start = problem.border_offsets[unknown.key]
        block[start:start + to_tangent.shape[0]] = to_tangent
        blocks.append(block)
        names += component_names
    transform = np.hstack(blocks) if blocks else np.zeros((problem.border_dim, 0))

    from .observability import ZERO_RELATIVE

    notes: list[str] = []
    fused = _fused_nuisance(problem, values)  # the common case: the fused pass, no Hessian kept
    if fused is not None:
        system, chain_diagonal, point_diagonal = fused
        untouched = int((chain_diagonal == 0.0).sum())
        if untouched:
            notes.append(f"{untouched} state or point components are touched by no measurement")
    else:
        system, _ = problem.linearize(values, reuse=True, measurement_only=True)
        chain_diagonal = np.einsum("nii->ni", system.chain_diagonal).copy()  # kept for the ridge below
        point_diagonal = np.einsum("nii->ni", system.point_diagonal).copy()
    norms = np.sqrt(np.clip(np.einsum("ij,ij->j", transform, system.border @ transform), 0.0, None))
    top = np.sqrt(max(np.abs(chain_diagonal).max(initial=0.0), np.abs(point_diagonal).max(initial=0.0),
                      norms.max(initial=0.0) ** 2))
    norms = np.where(norms > ZERO_RELATIVE * top, norms, 0.0)
    scale = np.where(norms > 0, 1.0 / np.where(norms > 0, norms, 1.0), 0.0)
    if fused is None:
        zero_chain = chain_diagonal == 0.0  # touched by nothing (a weak column is information: see analyse)
        zero_points = point_diagonal == 0.0
        if zero_chain.any() or zero_points.any():
            notes.append(f"{int(zero_chain.sum() + zero_points.sum())} state or point components are touched by no "
                         "measurement")
            for k, i in zip(*np.nonzero(zero_chain)):
                system.chain_diagonal[k, i, i] += 1.0
            for j, i in zip(*np.nonzero(zero_points)):
                system.point_diagonal[j, i, i] += 1.0
        diagonal = (chain_diagonal + zero_chain, point_diagonal + zero_points)
        if not _eliminate_nuisance(system):
            notes.append("the states or points are not all determined by the data even with every parameter known")
            system, _ = problem.linearize(values, reuse=True, measurement_only=True)
            for d, target in zip(diagonal, (system.chain_diagonal, system.point_diagonal)):
                idx = np.arange(d.shape[1])
                target[:, idx, idx] = d * (1.0 + 1e-12) + 1e-12 * (d == 0)
            if not _eliminate_nuisance(system):
                raise ArithmeticError("observability: the nuisance block stays singular with a ridge")
    _refine(problem, values, system)
    r_tangent = _reduced_r(problem, values, system)
    reduced = r_tangent @ (transform * scale[None, :])
    if reduced.shape[0] > reduced.shape[1]:
        reduced = np.linalg.qr(reduced, mode="r")
    return analyse_reduced(reduced, tuple(names), norms, notes,
                           gauges=lambda: gauge_directions(model, values.border, scene, named))


def _fused_nuisance(problem: BatchProblem, values: BatchValues):
    """The nuisance eliminated by the fused pass (measurement rows only, lambda 0): ``(system, chain diagonal of
    H, point diagonal of H)`` with ``chain_border``, ``point_border`` holding ``X``; None when a state or point
    component is touched by nothing or a pivot fails (the caller's general path handles those)."""
    n = len(problem.epoch_keys)
    if problem._chain is None or n == 0:
        return None
    chain_diagonal = np.empty((n, DIMENSION))
    try:
        system, _ = problem.linearize_factored(values, 0.0, measurement_only=True, hessian_diagonal=chain_diagonal)
    except NotPositiveDefinite:
        return None
    point_diagonal = np.einsum("nii->ni", system.point_diagonal).copy()
    if (point_diagonal == 0.0).any():
        return None
    if system.coupling is not None:
        system.coupling.border_solve(system)
    else:
        _chain_border_solve(system.chain_diagonal, system.chain_next, system.chain_border)
    if len(system.point_diagonal):
        if _factor_points(system.point_diagonal, system.point_border, np.zeros_like(system.point_gradient),
                          0.0) >= 0:
            return None
        _point_border_solve(system.point_diagonal, system.point_border)
    return system, chain_diagonal, point_diagonal


def _eliminate_nuisance(system) -> bool:
    """Chain and points factorised (lambda 0), the border columns solved: ``chain_border <- X``."""
    r_chain = np.zeros_like(system.chain_gradient)
    r_points = np.zeros_like(system.point_gradient)
    if len(system.chain_diagonal):
        if _factor_chain(system.chain_diagonal, system.chain_next, system.chain_border, r_chain, 0.0) >= 0:
            return False
        _chain_border_solve(system.chain_diagonal, system.chain_next, system.chain_border)
    if len(system.point_diagonal):
        if _factor_points(system.point_diagonal, system.point_border, r_points, 0.0) >= 0:
            return False
        _point_border_solve(system.point_diagonal, system.point_border)
    return True


def _refine(problem: BatchProblem, values: BatchValues, system) -> None:
    """One step of iterative refinement of ``X`` (semi-normal equations): the normal equations' residual from
    the rows themselves, solved with the same factorisation.  A Cholesky of ``J_n^T J_n`` leaves ``X`` wrong by
    ``eps cond(J_n)^2``; that error enters the reduced rows inside the nuisance's span and lifts the small
    singular values (``s^2 + |J_n dX|^2``): one step brings it to ``eps cond``."""
    nb = problem.border_dim
    if not nb:
        return
    x_chain, x_points = system.chain_border, system.point_border
    acc_chain, acc_points = np.zeros_like(x_chain), np.zeros_like(x_points)
    for group in problem.groups:
        rot, trans = problem._pose(group, values.border)
        latency, offset = problem._scalars(group, values.border)
        _normal_residual_readings(group.kind, group.is_state, group.target, problem._local(group, values),
                                  group.ideal, group.present, group.whiten, rot, trans, latency, offset,
                                  problem._columns(group), problem.robust_code, problem.robust_k,
                                  x_chain if group.is_state else x_points, acc_chain if group.is_state else acc_points)
    if len(problem.epoch_keys) > 1:
        klass, is_ct, rows_k, rows_next, _, _, _, steps = problem._motion
        _normal_residual_motion(values.states, klass, is_ct, rows_k, rows_next, steps, *_CT_INDEX, x_chain, acc_chain)
    if problem.other.size() > problem.n_prior_factors:
        gvalues = problem._other_values(values)
        for _, blocks in problem.other_linear_blocks(gvalues, problem.n_prior_factors):
            row = np.zeros((blocks[0][1].shape[0], nb))
            for (role, index), a in blocks:
                if role == "b":
                    row[:, index:index + a.shape[1]] += a
                elif role == "e":
                    row -= a @ x_chain[index]
                else:
                    row -= a @ x_points[index]
            for (role, index), a in blocks:
                if role == "e":
                    acc_chain[index] += a.T @ row
                elif role == "p":
                    acc_points[index] += a.T @ row
    if len(x_chain):
        if system.coupling is not None:
            system.coupling.solve_columns(system, acc_chain)
        else:
            _chain_solve_columns(system.chain_diagonal, system.chain_next, acc_chain)
        x_chain += acc_chain
    if len(x_points):
        _point_solve_columns(system.point_diagonal, acc_points)
        x_points += acc_points


def _reduced_r(problem: BatchProblem, values: BatchValues, system) -> np.ndarray:
    """``R`` (b x b) of the reduced measurement rows over the border's tangent columns."""
    nb = problem.border_dim
    qr = _RunningQR(nb)
    x_chain, x_points = system.chain_border, system.point_border
    for group in problem.groups:
        rot, trans = problem._pose(group, values.border)
        latency, offset = problem._scalars(group, values.border)
        local = problem._local(group, values)
        x = x_chain if group.is_state else x_points
        cols = problem._columns(group)
        step = _CHUNK // 3
        for start in range(0, len(group.rows), step):
            stop = min(start + step, len(group.rows))
            out = np.empty((3 * (stop - start), nb))
            _reduced_reading_rows(group.kind, group.is_state, group.target, local, group.ideal, group.present,
                                  group.whiten, rot, trans, latency, offset, cols, problem.robust_code,
                                  problem.robust_k, x, start, stop, out)
            qr.add(out)
    n_intervals = len(problem.epoch_keys) - 1
    if n_intervals > 0:
        step = _CHUNK // DIMENSION
        klass, is_ct, rows_k, rows_next, _, _, _, steps = problem._motion
        for start in range(0, n_intervals, step):
            stop = min(start + step, n_intervals)
            out = np.empty((DIMENSION * (stop - start), nb))
            _reduced_motion_rows(values.states, klass, is_ct, rows_k, rows_next, steps, *_CT_INDEX, x_chain, start,
                                 stop, out)
            qr.add(out)
    if problem.other.size() > problem.n_prior_factors:
        gvalues = problem._other_values(values)
        rows = []
        for _, blocks in problem.other_linear_blocks(gvalues, problem.n_prior_factors):
            row = np.zeros((blocks[0][1].shape[0], nb))
            for (role, index), a in blocks:
                if role == "b":
                    row[:, index:index + a.shape[1]] += a
                elif role == "e":
                    row -= a @ x_chain[index]
                else:
                    row -= a @ x_points[index]
            rows.append(row)
        qr.add(np.vstack(rows))
    return qr.r if qr.r.shape[0] else np.zeros((0, nb))
