"""The smoother's graph evaluated for all instances of a factor type at once, into the arrowhead system.

:func:`lt_graph.graph.build.build` makes one GTSAM factor per reading and per interval: the
definition of the model, usable in any GTSAM graph, but linearised through one Python callback
each.  :class:`BatchProblem` holds the same graph as flat arrays and evaluates each factor type
for all its instances in one compiled loop, straight into the blocks of
:class:`lt_graph.graph.arrow.ArrowSystem`:

* **readings** of spherical and Cartesian instruments (:func:`factors.spherical.spherical_factor`,
  :func:`factors.cartesian.cartesian_factor`) on an epoch state or a static point, with the
  tracker's pose, latency and range offset as unknowns or constants: the residual of the model of
  [1/5] (Ulrich eq. 1 through :func:`lt_graph.models.spherical.reading_and_jacobian_into`, the
  latency of eq. 20 and 31 through ``p - v L + a L^2 / 2``) and its analytic Jacobians, whitened
  by the reading's square-root information, robust losses re-weighted as GTSAM's
  ``noiseModel.Robust`` does (``sqrt(w(|e|))`` on rows and residual, loss ``rho(|e|)``);
* **motion**: the linear intervals (CV, CA, switch; :func:`factors.switching.interval_factor`) by
  their whitened rows, one table per distinct (mode, step), and the coordinated turn (eq. 26-27)
  through the model's compiled ``ct_propagate_into`` / ``ct_jacobian_into``;
* **everything else** (the scene's priors, the first state's prior, point-on-plane factors, the
  readings of Leica-corrected and gimbal-mirror instruments): the GTSAM factors themselves, few,
  linearised by GTSAM and scattered into the blocks.

A test holds every batched residual and Jacobian equal to its GTSAM factor's to 1e-12.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from numba import njit

from factors.noise import sqrt_information
from factors.switching import DIMENSION, _linear_rows, interval_covariance, modes_with_switches
from lt_graph.models.motion import MODELS, ct_jacobian_into, ct_propagate_into
from lt_graph.models.spherical import reading_and_jacobian_into

from ..errors import InputError
from ..models.instruments import Cartesian, Spherical
from ..types import Log, Scene
from . import keys as K
from .arrow import (ArrowSystem, NotPositiveDefinite, _backward, _backward_vector, _cholesky, _forward, _forward_vector,
                    _marginal_epoch)
from .build import (MotionSettings, STATE_MODEL, first_state_sigmas, epochs_of, plane_factor, reading_factor,
                    row_covariances, scene_unknowns)

__all__ = ["BatchProblem", "BatchValues", "ReadingGroup", "batched_kinds", "evaluate_readings", "ROBUST_CODES"]

ROBUST_CODES = {None: 0, "huber": 1, "cauchy": 2}
_ROBUST_K = {"huber": 1.345, "cauchy": 2.3849}
SPHERICAL, CARTESIAN = 0, 1
_LAYOUT = MODELS["ct"]
_POS = np.array(_LAYOUT.position_index, np.int64)
_VEL = np.array(_LAYOUT.velocity_index, np.int64)
_ACC = np.array(_LAYOUT.acceleration_index, np.int64)
_CT_INDEX = MODELS["ct"]._kernel_index
_BORDER_SLOTS = 8  # pose (6), latency, range offset
#: an interval's density scale is rounded to 2^(j / SCALE_GRID): steps of 9 %, a few dozen classes per step
SCALE_GRID = 8


def batched_kinds() -> tuple[type, ...]:
    """The instrument models whose readings are evaluated in batches (others go through their GTSAM factors)."""
    return (Spherical, Cartesian)


# ----------------------------------------------------------------------------------------- compiled kernels

@njit(cache=True)
def _robust(code, k, norm):
    """(loss, weight) of GTSAM's mEstimator at the whitened norm; code 0 = Gaussian."""
    if code == 0:
        return 0.5 * norm * norm, 1.0
    if code == 1:  # Huber
        if norm <= k:
            return 0.5 * norm * norm, 1.0
        return k * (norm - 0.5 * k), k / norm
    ratio = norm / k  # Cauchy
    return 0.5 * k * k * math.log(1.0 + ratio * ratio), k * k / (k * k + norm * norm)


@njit(cache=True)
def _wrap(a):
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit(cache=True)
def _reading_row(kind, is_state, x, c, present, rot, trans, latency, offset, e, jt, jb, hq, jq):
    """One reading's unwhitened residual ``e`` (3; absent components 0) and Jacobians: ``jt`` on the target
    (3, dim), ``jb`` (3, 8) on pose (6, GTSAM's tangent), latency and range offset."""
    if is_state:
        p0 = x[0] - latency * x[1] + 0.5 * latency * latency * x[2]
        p1 = x[3] - latency * x[4] + 0.5 * latency * latency * x[5]
        p2 = x[6] - latency * x[7] + 0.5 * latency * latency * x[8]
    else:
        p0, p1, p2 = x[0], x[1], x[2]
    d0, d1, d2 = p0 - trans[0], p1 - trans[1], p2 - trans[2]
    q0 = rot[0, 0] * d0 + rot[1, 0] * d1 + rot[2, 0] * d2
    q1 = rot[0, 1] * d0 + rot[1, 1] * d1 + rot[2, 1] * d2
    q2 = rot[0, 2] * d0 + rot[1, 2] * d1 + rot[2, 2] * d2
    if kind == 0:
        reading_and_jacobian_into(q0, q1, q2, hq, jq)
        e[0] = hq[0] - (c[0] + offset)
        e[1] = _wrap(hq[1] - c[1])
        e[2] = hq[2] - c[2]
    else:
        e[0], e[1], e[2] = q0 - c[0], q1 - c[1], q2 - c[2]
        for a in range(3):
            for b in range(3):
                jq[a, b] = 1.0 if a == b else 0.0
    for a in range(3):
        if present[a] == 0.0:
            e[a] = 0.0
            for b in range(3):
                jq[a, b] = 0.0
    jt[:, :] = 0.0
    jb[:, :] = 0.0
    for a in range(3):
        # d e / d p = jq R^T
        dp0 = jq[a, 0] * rot[0, 0] + jq[a, 1] * rot[0, 1] + jq[a, 2] * rot[0, 2]
        dp1 = jq[a, 0] * rot[1, 0] + jq[a, 1] * rot[1, 1] + jq[a, 2] * rot[1, 2]
        dp2 = jq[a, 0] * rot[2, 0] + jq[a, 1] * rot[2, 1] + jq[a, 2] * rot[2, 2]
        if is_state:
            half = 0.5 * latency * latency
            jt[a, 0], jt[a, 3], jt[a, 6] = dp0, dp1, dp2
            jt[a, 1], jt[a, 4], jt[a, 7] = -latency * dp0, -latency * dp1, -latency * dp2
            jt[a, 2], jt[a, 5], jt[a, 8] = half * dp0, half * dp1, half * dp2
            r0 = -(x[1] - latency * x[2])
            r1 = -(x[4] - latency * x[5])
            r2 = -(x[7] - latency * x[8])
            jb[a, 6] = dp0 * r0 + dp1 * r1 + dp2 * r2
        else:
            jt[a, 0], jt[a, 1], jt[a, 2] = dp0, dp1, dp2
        # pose: jq [skew(q), -I]
        jb[a, 0] = jq[a, 1] * q2 - jq[a, 2] * q1
        jb[a, 1] = -jq[a, 0] * q2 + jq[a, 2] * q0
        jb[a, 2] = jq[a, 0] * q1 - jq[a, 1] * q0
        jb[a, 3], jb[a, 4], jb[a, 5] = -jq[a, 0], -jq[a, 1], -jq[a, 2]
    if kind == 0 and present[0] != 0.0:
        jb[0, 7] = -1.0


@njit(cache=True)
def _evaluate_readings(kind, is_state, target, local, c, present, whiten, rot, trans, latency, offset,
                       e_out, w_out, jt_out, jb_out):
    """Every row's residual, whitened residual and Jacobians (for tests and the residual report); with
    ``jt_out`` and ``jb_out`` of one row only, the Jacobians are scratch (residuals alone, no O(n) arrays)."""
    n = target.shape[0]
    hq = np.empty(3)
    jq = np.empty((3, 3))
    keep = jt_out.shape[0] == n
    for i in range(n):
        j = i if keep else 0
        _reading_row(kind, is_state, local[target[i]], c[i], present[i], rot, trans, latency, offset,
                     e_out[i], jt_out[j], jb_out[j], hq, jq)
        w = whiten[i if whiten.shape[0] > 1 else 0]
        for a in range(3):
            w_out[i, a] = w[a, 0] * e_out[i, 0] + w[a, 1] * e_out[i, 1] + w[a, 2] * e_out[i, 2]


@njit(cache=True)
def _whiten_row(w, e, jt, jb, robust, robust_k, we, wt, wb, jacobians):
    """A reading row whitened by ``w`` (``we``, and with ``jacobians`` ``wt``, ``wb``): ``(loss, weight, norm)``
    of GTSAM's robust model (weight 1 and loss ``|we|^2 / 2`` without one)."""
    dim = jt.shape[1]
    for a in range(3):
        we[a] = w[a, 0] * e[0] + w[a, 1] * e[1] + w[a, 2] * e[2]
    norm = math.sqrt(we[0] * we[0] + we[1] * we[1] + we[2] * we[2])
    loss, weight = _robust(robust, robust_k, norm)
    if jacobians:
        for a in range(3):
            for b in range(dim):
                wt[a, b] = w[a, 0] * jt[0, b] + w[a, 1] * jt[1, b] + w[a, 2] * jt[2, b]
            for b in range(8):
                wb[a, b] = w[a, 0] * jb[0, b] + w[a, 1] * jb[1, b] + w[a, 2] * jb[2, b]
    return loss, weight, norm


@njit(cache=True)
def _add_row(wt, wb, we, weight, cols, used, n_used, dk, bk, gk, C, gb):
    """A whitened row's ``weight`` times ``J^T J`` and ``J^T e`` into the target's blocks ``dk`` (both triangles),
    ``bk`` (its border columns), ``gk`` and the border's ``C``, ``gb``; ``used``: the row's border slots."""
    dim = wt.shape[1]
    for a in range(dim):
        for b in range(a + 1):
            t = 0.0
            for l in range(3):
                t += wt[l, a] * wt[l, b]
            dk[a, b] += weight * t
            if b != a:
                dk[b, a] += weight * t
        t = 0.0
        for l in range(3):
            t += wt[l, a] * we[l]
        gk[a] += weight * t
        for uu in range(n_used):
            col = used[uu]
            t = 0.0
            for l in range(3):
                t += wt[l, a] * wb[l, col]
            bk[a, cols[col]] += weight * t
    for uu in range(n_used):
        ca = used[uu]
        t = 0.0
        for l in range(3):
            t += wb[l, ca] * we[l]
        gb[cols[ca]] += weight * t
        for vv in range(n_used):
            cb = used[vv]
            t = 0.0
            for l in range(3):
                t += wb[l, ca] * wb[l, cb]
            C[cols[ca], cols[cb]] += weight * t


@njit(cache=True)
def _accumulate_readings(kind, is_state, target, local, c, present, whiten, rot, trans, latency, offset, cols,
                         robust, robust_k, jacobians, D, B, g, C, gb):
    """Sum the rows' contributions into the blocks; returns (error, 0.5 |whitened, re-weighted residual|^2)."""
    n = target.shape[0]
    dim = local.shape[1]
    hq = np.empty(3)
    jq = np.empty((3, 3))
    e = np.empty(3)
    jt = np.empty((3, dim))
    jb = np.empty((3, 8))
    we = np.empty(3)
    wt = np.empty((3, dim))
    wb = np.empty((3, 8))
    error = 0.0
    linear = 0.0
    used = np.empty(8, np.int64)
    n_used = 0
    for s in range(8):
        if cols[s] >= 0:
            used[n_used] = s
            n_used += 1
    for i in range(n):
        _reading_row(kind, is_state, local[target[i]], c[i], present[i], rot, trans, latency, offset,
                     e, jt, jb, hq, jq)
        loss, weight, norm = _whiten_row(whiten[i if whiten.shape[0] > 1 else 0], e, jt, jb, robust, robust_k,
                                         we, wt, wb, jacobians)
        error += loss
        linear += 0.5 * weight * norm * norm
        if jacobians:
            k = target[i]
            _add_row(wt, wb, we, weight, cols, used, n_used, D[k], B[k], g[k], C, gb)
    return error, linear


@njit(cache=True)
def _accumulate_motion(states, klass, is_ct, rows_k, rows_next, info_kk, info_nn, info_kn, steps, pos, vel, acc, w,
                       jacobians, D, E, g):
    """Intervals ``k -> k+1``: linear ``r = rows_k x_k + rows_next x_{k+1}`` (whitened rows of the class, whose
    products ``info_*`` are the class's constant blocks); CT ``r = W (x_{k+1} - f(x_k))`` with ``W = rows_next``
    (upper triangular) and Jacobian ``-W F(x_k)`` on ``x_k``.  Returns the error ``0.5 sum |r|^2``."""
    n = klass.shape[0]
    dim = states.shape[1]
    f = np.empty(dim)
    jac = np.empty((dim, dim))
    r = np.empty(dim)
    diff = np.empty(dim)
    lf = np.empty((dim, dim))
    u = np.empty(dim)
    nz_row = np.empty(dim * dim, np.int64)
    nz_col = np.empty(dim * dim, np.int64)
    nz_val = np.empty(dim * dim)
    error = 0.0
    for k in range(n):
        c = klass[k]
        x0, x1 = states[k], states[k + 1]
        wn = rows_next[c]
        if is_ct[c]:
            ct_propagate_into(x0, steps[c], pos, vel, acc, w, f)
            for i in range(dim):
                diff[i] = x1[i] - f[i]
            for i in range(dim):
                t = 0.0
                for l in range(i, dim):
                    t += wn[i, l] * diff[l]
                r[i] = t
        else:
            wk = rows_k[c]
            for i in range(dim):
                t = 0.0
                for l in range(dim):
                    t += wk[i, l] * x0[l] + wn[i, l] * x1[l]
                r[i] = t
        for i in range(dim):
            error += 0.5 * r[i] * r[i]
        if not jacobians:
            continue
        dk, dn, ek, gk, gn = D[k], D[k + 1], E[k], g[k], g[k + 1]
        nn = info_nn[c]
        if is_ct[c]:
            # Jacobian -W F on x_k: D[k] += F^T L F, E[k] += -F^T L, g[k] += -F^T W^T r with L = W^T W; F sparse
            ct_jacobian_into(x0, steps[c], pos, vel, acc, w, jac)
            nz = 0
            for l in range(dim):
                for j in range(dim):
                    if jac[l, j] != 0.0:
                        nz_row[nz] = l
                        nz_col[nz] = j
                        nz_val[nz] = jac[l, j]
                        nz += 1
            for i in range(dim):  # G = L F
                for j in range(dim):
                    lf[i, j] = 0.0
            for q in range(nz):
                l, j, v = nz_row[q], nz_col[q], nz_val[q]
                for i in range(dim):
                    lf[i, j] += nn[i, l] * v
            for q in range(nz):  # F^T G
                l, i, v = nz_row[q], nz_col[q], nz_val[q]
                for j in range(dim):
                    dk[i, j] += v * lf[l, j]
            for i in range(dim):
                for j in range(dim):
                    ek[i, j] -= lf[j, i]
            for i in range(dim):  # u = W^T r
                t = 0.0
                for l in range(i + 1):
                    t += wn[l, i] * r[l]
                u[i] = t
            for q in range(nz):
                gk[nz_col[q]] -= nz_val[q] * u[nz_row[q]]
        else:
            wk = rows_k[c]
            kk, kn = info_kk[c], info_kn[c]
            for i in range(dim):
                for j in range(dim):
                    dk[i, j] += kk[i, j]
                    ek[i, j] += kn[i, j]
                t = 0.0
                for l in range(dim):
                    t += wk[l, i] * r[l]
                gk[i] += t
        for i in range(dim):
            for j in range(dim):
                dn[i, j] += nn[i, j]
            t = 0.0
            for l in range(dim):
                t += wn[l, i] * r[l]
            gn[i] += t
    return error


@njit(cache=True)
def _evaluate_motion(states, klass, is_ct, rows_k, rows_next, steps, pos, vel, acc, w, r_out, jk_out, jn_out):
    """Every interval's whitened residual and Jacobians on ``x_k`` and ``x_{k+1}`` (for tests and reports)."""
    n = klass.shape[0]
    dim = states.shape[1]
    f = np.empty(dim)
    jac = np.empty((dim, dim))
    for k in range(n):
        c = klass[k]
        x0, x1 = states[k], states[k + 1]
        wn = rows_next[c]
        if is_ct[c]:
            ct_propagate_into(x0, steps[c], pos, vel, acc, w, f)
            ct_jacobian_into(x0, steps[c], pos, vel, acc, w, jac)
            r_out[k] = wn @ (x1 - f)
            jk_out[k] = -(wn @ jac)
        else:
            r_out[k] = rows_k[c] @ x0 + wn @ x1
            jk_out[k] = rows_k[c]
        jn_out[k] = wn


@njit(cache=True)
def _linearize_factor_chain(states, klass, is_ct, rows_k, rows_next, info_kk, info_nn, info_kn, steps, pos, vel,
                            acc, w, row_start, r_group, r_target, r_ideal, r_present, r_whiten, whiten_table, g_kind,
                            g_rot, g_trans, g_latency, g_offset, g_cols, robust, robust_k, has_extra, lam,
                            D, E, B, g, C, gb, schur, schur_rhs, hdiag):
    """One pass over the epochs: each epoch's blocks of ``H`` and ``g`` (its readings, the motion intervals
    around it, the GTSAM-evaluated extras already in ``D[k]`` where ``has_extra[k]``) and at once its step of
    the block Cholesky of :func:`lt_graph.graph.arrow._factor_chain` with ``lam`` on the diagonal: ``D[k] <- L_k``,
    ``E[k] <- M_k`` (unless ``E`` is empty: then only the motion intervals couple epochs and the backward
    passes recompute ``M_k``), ``B[k] <- Y_k``, ``g[k] <- y_k = (L^-1 (-g))_k``; ``schur += sum Y_k^T Y_k``,
    ``schur_rhs += sum Y_k^T y_k``; the readings' border blocks into ``C``, ``gb``.  Each block is written once
    (no separate Hessian in memory: the pass is bound by memory traffic).  Returns (error, linearised error at
    zero, first failed epoch or -1); the same numbers as :meth:`BatchProblem.linearize` then
    :meth:`ArrowSystem.solve` (test)."""
    n, dim = states.shape
    nb = B.shape[2]
    dk = np.empty((dim, dim))
    ek = np.empty((dim, dim))
    bk = np.empty((dim, nb))
    gk = np.empty(dim)
    carry_d = np.zeros((dim, dim))
    carry_g = np.zeros(dim)
    f = np.empty(dim)
    jac = np.empty((dim, dim))
    r = np.empty(dim)
    diff = np.empty(dim)
    lf = np.empty((dim, dim))
    u = np.empty(dim)
    nz_row = np.empty(dim * dim, np.int64)
    nz_col = np.empty(dim * dim, np.int64)
    nz_val = np.empty(dim * dim)
    hq = np.empty(3)
    jq = np.empty((3, 3))
    e = np.empty(3)
    jt = np.empty((3, dim))
    jb = np.empty((3, 8))
    we = np.empty(3)
    wt = np.empty((3, dim))
    wb = np.empty((3, 8))
    used = np.empty(8, np.int64)
    m_prev = np.zeros((dim, dim))
    store = E.shape[0] == n - 1  # else M_k is not kept: the backward passes recompute it (arrow.MotionCoupling)
    error = 0.0
    linear = 0.0
    for k in range(n):
        # ---- this epoch's blocks: the extras, the interval before, the readings, the interval after
        if has_extra[k]:
            dk[:, :] = D[k]
            bk[:, :] = B[k]
            gk[:] = g[k]
            if k < n - 1 and store:
                ek[:, :] = E[k]
            else:
                ek[:, :] = 0.0
        else:
            dk[:, :] = 0.0
            bk[:, :] = 0.0
            gk[:] = 0.0
            ek[:, :] = 0.0
        for i in range(dim):
            for j in range(dim):
                dk[i, j] += carry_d[i, j]
            gk[i] += carry_g[i]
        for q in range(row_start[k], row_start[k + 1]):
            grp = r_group[q]
            cols = g_cols[grp]
            n_used = 0
            for s in range(8):
                if cols[s] >= 0:
                    used[n_used] = s
                    n_used += 1
            _reading_row(g_kind[grp], True, states[k], r_ideal[q], r_present[q], g_rot[grp], g_trans[grp],
                         g_latency[grp], g_offset[grp], e, jt, jb, hq, jq)
            loss, weight, norm = _whiten_row(whiten_table[r_whiten[q]], e, jt, jb, robust, robust_k, we, wt, wb,
                                             True)
            error += loss
            linear += 0.5 * weight * norm * norm
            _add_row(wt, wb, we, weight, cols, used, n_used, dk, bk, gk, C, gb)
        if k < n - 1:
            c = klass[k]
            x0, x1 = states[k], states[k + 1]
            wn = rows_next[c]
            nn = info_nn[c]
            if is_ct[c]:
                ct_propagate_into(x0, steps[c], pos, vel, acc, w, f)
                for i in range(dim):
                    diff[i] = x1[i] - f[i]
                for i in range(dim):
                    t = 0.0
                    for l in range(i, dim):
                        t += wn[i, l] * diff[l]
                    r[i] = t
                ct_jacobian_into(x0, steps[c], pos, vel, acc, w, jac)
                nz = 0
                for l in range(dim):
                    for j in range(dim):
                        if jac[l, j] != 0.0:
                            nz_row[nz] = l
                            nz_col[nz] = j
                            nz_val[nz] = jac[l, j]
                            nz += 1
                for i in range(dim):
                    for j in range(dim):
                        lf[i, j] = 0.0
                for q in range(nz):
                    l, j, v = nz_row[q], nz_col[q], nz_val[q]
                    for i in range(dim):
                        lf[i, j] += nn[i, l] * v
                for q in range(nz):
                    l, i, v = nz_row[q], nz_col[q], nz_val[q]
                    for j in range(dim):
                        dk[i, j] += v * lf[l, j]
                for i in range(dim):
                    for j in range(dim):
                        ek[i, j] -= lf[j, i]
                for i in range(dim):
                    t = 0.0
                    for l in range(i + 1):
                        t += wn[l, i] * r[l]
                    u[i] = t
                for q in range(nz):
                    gk[nz_col[q]] -= nz_val[q] * u[nz_row[q]]
                for i in range(dim):
                    carry_g[i] = u[i]
            else:
                wk = rows_k[c]
                for i in range(dim):
                    t = 0.0
                    for l in range(dim):
                        t += wk[i, l] * x0[l] + wn[i, l] * x1[l]
                    r[i] = t
                kk, kn = info_kk[c], info_kn[c]
                for i in range(dim):
                    for j in range(dim):
                        dk[i, j] += kk[i, j]
                        ek[i, j] += kn[i, j]
                    t = 0.0
                    for l in range(dim):
                        t += wk[l, i] * r[l]
                    gk[i] += t
                for i in range(dim):
                    t = 0.0
                    for l in range(dim):
                        t += wn[l, i] * r[l]
                    carry_g[i] = t
            for i in range(dim):
                error += 0.5 * r[i] * r[i]
                linear += 0.5 * r[i] * r[i]
                for j in range(dim):
                    carry_d[i, j] = nn[i, j]
        # ---- its step of the block Cholesky
        if hdiag.shape[0] == n:  # the observability's pass: a component no factor touches gets a unit pivot
            for i in range(dim):
                hdiag[k, i] = dk[i, i]
                if dk[i, i] == 0.0:
                    dk[i, i] = 1.0
        for i in range(dim):
            dk[i, i] += lam
            gk[i] = -gk[i]
        if k > 0:
            m = m_prev
            bp, rp = B[k - 1], g[k - 1]
            for i in range(dim):
                for j in range(i + 1):
                    t = 0.0
                    for l in range(dim):
                        t += m[i, l] * m[j, l]
                    dk[i, j] -= t
                for cc in range(nb):
                    t = 0.0
                    for l in range(dim):
                        t += m[i, l] * bp[l, cc]
                    bk[i, cc] -= t
                t = 0.0
                for l in range(dim):
                    t += m[i, l] * rp[l]
                gk[i] -= t
        if not _cholesky(dk):
            return error, linear, k
        _forward(dk, bk)
        _forward_vector(dk, gk)
        D[k] = dk
        B[k] = bk
        g[k] = gk
        if k < n - 1:
            _forward(dk, ek)
            for i in range(dim):
                for j in range(dim):
                    m_prev[i, j] = ek[j, i]
            if store:
                E[k] = m_prev
        for a in range(nb):
            t = 0.0
            for l in range(dim):
                t += bk[l, a] * gk[l]
            schur_rhs[a] += t
            for b in range(a + 1):
                t = 0.0
                for l in range(dim):
                    t += bk[l, a] * bk[l, b]
                schur[a, b] += t
                if b != a:
                    schur[b, a] += t
    return error, linear, -1


@njit(cache=True)
def _coupling_transpose(D, k, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w, jac, lf, out):
    """``out = M_k^T = L_k^-1 H_{k,k+1}``, ``H_{k,k+1}`` of motion interval ``k`` recomputed at ``states`` (as
    :func:`_linearize_factor_chain` formed it: ``info_kn`` of a linear class, ``-F^T Lambda`` of a CT one)."""
    dim = states.shape[1]
    c = klass[k]
    if is_ct[c]:
        ct_jacobian_into(states[k], steps[c], pos, vel, acc, w, jac)
        nn = info_nn[c]
        for i in range(dim):
            for j in range(dim):
                t = 0.0
                for l in range(dim):
                    t += nn[i, l] * jac[l, j]
                lf[i, j] = t
        for i in range(dim):
            for j in range(dim):
                out[i, j] = -lf[j, i]
    else:
        out[:, :] = info_kn[c]
    _forward(D[k], out)


@njit(cache=True)
def _back_chain_recomputed(D, Y, y, border_delta, out, states, klass, is_ct, info_kn, info_nn, steps, pos, vel,
                           acc, w):
    """:func:`lt_graph.graph.arrow._back_chain` with ``M_k`` recomputed (not stored)."""
    n, s, nb = D.shape[0], D.shape[1], Y.shape[2]
    wv = np.empty(s)
    mt = np.empty((s, s))
    jac = np.empty((s, s))
    lf = np.empty((s, s))
    total = 0.0
    for k in range(n - 1, -1, -1):
        yk = Y[k]
        if k < n - 1:
            _coupling_transpose(D, k, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w, jac, lf, mt)
        for i in range(s):
            a = y[k, i]
            for c in range(nb):
                a -= yk[i, c] * border_delta[c]
            total += y[k, i] * a
            if k < n - 1:
                for l in range(s):
                    a -= mt[i, l] * out[k + 1, l]
            wv[i] = a
        _backward_vector(D[k], wv)
        for i in range(s):
            out[k, i] = wv[i]
    return total


@njit(cache=True)
def _chain_border_solve_recomputed(D, Y, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w):
    """``Y <- L^-T Y`` with ``M_k`` recomputed."""
    n, s, nb = D.shape[0], D.shape[1], Y.shape[2]
    mt = np.empty((s, s))
    jac = np.empty((s, s))
    lf = np.empty((s, s))
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            _coupling_transpose(D, k, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w, jac, lf, mt)
            yk, yn = Y[k], Y[k + 1]
            for i in range(s):
                for c in range(nb):
                    t = 0.0
                    for l in range(s):
                        t += mt[i, l] * yn[l, c]
                    yk[i, c] -= t
        _backward(D[k], Y[k])


@njit(cache=True)
def _chain_solve_columns_recomputed(D, Z, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w):
    """``Z <- A^-1 Z`` with ``M_k`` recomputed."""
    n, s, m = Z.shape
    mt = np.empty((s, s))
    jac = np.empty((s, s))
    lf = np.empty((s, s))
    for k in range(n):
        if k > 0:
            _coupling_transpose(D, k - 1, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w, jac, lf,
                                mt)
            zk, zp = Z[k], Z[k - 1]
            for i in range(s):
                for c in range(m):
                    t = 0.0
                    for l in range(s):
                        t += mt[l, i] * zp[l, c]  # M_{k-1} = mt^T
                    zk[i, c] -= t
        _forward(D[k], Z[k])
    _chain_border_solve_recomputed(D, Z, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w)


@njit(cache=True)
def _chain_marginals_recomputed(D, X, border_covariance, index, out, states, klass, is_ct, info_kn, info_nn, steps,
                                pos, vel, acc, w):
    """:func:`lt_graph.graph.arrow._chain_marginals` with ``M_k`` recomputed."""
    n, s, nb = D.shape[0], D.shape[1], X.shape[2]
    m = index.shape[0]
    nxt, sigma, z = np.zeros((s, s)), np.zeros((s, s)), np.empty((s, s))
    t, u, xs = np.empty((s, s)), np.empty((s, s)), np.empty((m, nb))
    mt, jac, lf = np.zeros((s, s)), np.empty((s, s)), np.empty((s, s))
    for k in range(n - 1, -1, -1):
        if k < n - 1:
            _coupling_transpose(D, k, states, klass, is_ct, info_kn, info_nn, steps, pos, vel, acc, w, jac, lf, mt)
        _marginal_epoch(D[k], mt, k < n - 1, nxt, X[k], border_covariance, index, out[k], z, sigma, t, u, xs)


class MotionCoupling:
    """The chain's ``M_k`` blocks by recomputation from the motion intervals at the linearisation point, for an
    :class:`ArrowSystem` whose ``chain_next`` is not stored (long logs: it would be 800 bytes an epoch).  Only
    motion factors may couple epochs then (:attr:`BatchProblem.store_coupling` checks it)."""

    def __init__(self, states: np.ndarray, motion: tuple):
        klass, is_ct, _, _, _, info_nn, info_kn, steps = motion
        self.args = (states, klass, is_ct, info_kn, info_nn, steps, *_CT_INDEX)

    def back_chain(self, system, y, border_delta, out) -> float:
        return _back_chain_recomputed(system.chain_diagonal, system.chain_border, y, border_delta, out, *self.args)

    def border_solve(self, system) -> None:
        _chain_border_solve_recomputed(system.chain_diagonal, system.chain_border, *self.args)

    def solve_columns(self, system, columns) -> None:
        _chain_solve_columns_recomputed(system.chain_diagonal, columns, *self.args)

    def marginals(self, system, border_covariance, index, out) -> None:
        _chain_marginals_recomputed(system.chain_diagonal, system.chain_border, border_covariance, index, out,
                                    *self.args)


# ----------------------------------------------------------------------------------------- problem data

@dataclass
class ReadingGroup:
    """The batched rows of one tracker on one kind of target (epoch states or static points)."""

    tracker_index: int  # in the scene's setups
    kind: int  # SPHERICAL | CARTESIAN
    is_state: bool
    rows: np.ndarray  # log rows
    target: np.ndarray  # epoch or point index per row
    ideal: np.ndarray  # (n, 3): the measured reading made ideal (front form; range without the offset)
    present: np.ndarray  # (n, 3) 1.0 / 0.0
    whiten: np.ndarray  # (n or 1, 3, 3): square-root information, rows of absent components zero
    pose_key: int | None
    fixed_pose: gtsam.Pose3 | None
    latency_key: int | None
    latency_s: float
    offset_key: int | None
    offset_m: float


@dataclass
class BatchValues:
    """The variables: epoch states (N, 10), points (P, 3), the border unknowns as a small ``gtsam.Values``."""

    states: np.ndarray
    points: np.ndarray
    border: gtsam.Values

    def copy(self) -> "BatchValues":
        return BatchValues(self.states.copy(), self.points.copy(), gtsam.Values(self.border))


def _whitening(covariances: np.ndarray, present: np.ndarray) -> np.ndarray:
    """Per row the square-root information of its present components (as :func:`factors.noise.sqrt_information`,
    batched per pattern of present components), placed in a 3 x 3 with zero rows and columns for the others."""
    out = np.zeros((len(covariances), 3, 3))
    patterns, inverse = np.unique(present.astype(bool), axis=0, return_inverse=True)
    for p, pattern in enumerate(patterns):
        rows = np.flatnonzero(inverse.ravel() == p)
        idx = np.flatnonzero(pattern)
        if not len(idx):
            continue
        q = covariances[np.ix_(rows, idx, idx)]
        scale = np.sqrt(np.einsum("nii->ni", q))
        corr = q / (scale[:, :, None] * scale[:, None, :])
        lower = np.linalg.cholesky(np.linalg.inv(0.5 * (corr + np.swapaxes(corr, 1, 2))))
        root = np.swapaxes(lower, 1, 2) / scale[:, None, :]
        out[np.ix_(rows, idx, idx)] = root
    return out


def _diagonal_whitening(sigmas: np.ndarray, present: np.ndarray) -> np.ndarray:
    """One 3 x 3 per row of 1 / sigma on the present components (shared when every row has the same ones)."""
    patterns = np.unique(present.astype(bool), axis=0)
    if len(patterns) == 1:
        return np.diag(np.where(patterns[0], 1.0 / sigmas, 0.0))[None]
    out = np.zeros((len(present), 3, 3))
    for a in range(3):
        out[:, a, a] = np.where(present[:, a] > 0, 1.0 / sigmas[a], 0.0)
    return out


def interval_rows(mode: str, dt: float, motion, level: int = 0) -> tuple[bool, np.ndarray, np.ndarray]:
    """``(is_ct, rows_k, rows_next)``: one interval class's whitened rows on ``x_k`` and ``x_{k+1}`` (CT: zeros and
    the whitening of its nonlinear residual), its densities ``motion.psd`` times ``2^(level / SCALE_GRID)``
    (:meth:`BatchProblem.set_modes`' scale steps; the replay's window makes its classes with it too)."""
    psd = motion.psd if level == 0 else \
        {name: value * 2.0 ** (level / SCALE_GRID) for name, value in motion.psd.items()}
    covariance = interval_covariance(mode, dt, psd, turn_rate_psd=motion.turn_rate_psd, sigma_idle=motion.sigma_idle,
                                     sigma_switch=motion.sigma_switch, sigma_turn_switch=motion.sigma_turn_switch)
    w = sqrt_information(covariance)
    if mode == "ct":
        return True, np.zeros((DIMENSION, DIMENSION)), w
    a_k, a_next = _linear_rows(mode, dt)
    return False, w @ a_k, w @ a_next


class BatchProblem:
    """The graph of :func:`lt_graph.graph.build.build` as flat arrays (same arguments, same model).

    ``linearize(values, lam)`` gives the damped :class:`~lt_graph.graph.arrow.ArrowSystem` and the
    linearised error at zero; ``error(values)`` the nonlinear error (GTSAM's ``graph.error``);
    ``retract(values, delta)`` the update; ``whitened_residuals`` the reading residuals.
    """

    def __init__(self, log: Log, scene: Scene, initial_states: np.ndarray | None, interval_modes, motion:
                 MotionSettings | None, initial_points: dict[int, np.ndarray] | None = None, *,
                 robust: str | None = None, robust_k: float | None = None, angles: bool = True,
                 gap_epoch_s: float | None = None, epoch_times: np.ndarray | None = None, priors: bool = True,
                 extra_epoch_times: np.ndarray | None = None, reading_covariances: np.ndarray | None = None):
        """``epoch_times``: the epochs given (a segment of a longer chain, :mod:`lt_graph.graph.segments`: every
        kinematic stamp of ``log`` must be one of them) instead of :func:`epochs_of`; ``priors=False``: without
        the scene's priors and the first state's (a segment after the first); ``extra_epoch_times``,
        ``reading_covariances``: as :func:`lt_graph.graph.build.build`'s."""
        self._reading_covariances = reading_covariances
        self.log, self.scene, self.motion = log, scene, motion
        self.with_priors = priors
        self.robust, self.robust_code = robust, ROBUST_CODES[robust]
        self.robust_k = float(robust_k if robust_k is not None else _ROBUST_K.get(robust, 1.0))
        parts = scene_unknowns(scene)
        self.parts = parts
        self.unknowns = parts.unknowns
        # border layout: the unknowns in the scene's order
        self.border_keys = [u.key for u in parts.unknowns]
        dims = {int(k): int(d) for k, d in parts.initial.dims().items()}
        self.border_dims = [dims[k] for k in self.border_keys]
        self.border_offsets = dict(zip(self.border_keys, np.concatenate([[0], np.cumsum(self.border_dims)])[:-1]
                                       .astype(int).tolist()))
        self.border_dim = int(sum(self.border_dims))

        if epoch_times is None:
            times, epoch = epochs_of(log, gap_epoch_s, extra_epoch_times)
        else:
            times = np.asarray(epoch_times, float)
            epoch = np.full(len(log), -1, np.int64)
            rows = np.flatnonzero(log.kinematic)
            epoch[rows] = np.searchsorted(times, log.time_s[rows])
            if len(rows) and (epoch[rows].max() >= len(times) or not np.array_equal(times[epoch[rows]],
                                                                                     log.time_s[rows])):
                raise ValueError("every kinematic stamp of the log must be one of epoch_times")
        self.epoch_times, self.row_epoch = times, epoch
        self.epoch_keys = [K.state(k) for k in range(len(times))]
        if len(times) and (initial_states is None or motion is None):
            raise ValueError("a kinematic log needs initial states and motion settings")
        point_ids = np.unique(log.point[log.point >= 0])
        self.point_index = {int(j): i for i, j in enumerate(point_ids)}
        self.point_keys = {int(j): K.point(int(j)) for j in point_ids}
        points = np.zeros((len(point_ids), 3))
        for j, i in self.point_index.items():
            guess = None if initial_points is None else initial_points.get(j)
            if guess is not None:
                points[i] = np.asarray(guess, float)
        states = np.zeros((len(times), DIMENSION)) if not len(times) else \
            np.ascontiguousarray(np.asarray(initial_states, float)[:len(times)])
        self.initial = BatchValues(states, points, gtsam.Values(parts.initial))
        self.interval_modes: list[str] = []
        self.interval_scales: np.ndarray | None = None
        self._workspace: ArrowSystem | None = None
        if len(times):
            self.set_modes(interval_modes)
        self._group_readings(angles)

    # ------------------------------------------------------------------ layout
    def _group_readings(self, angles: bool) -> None:
        log, scene, parts = self.log, self.scene, self.parts
        readings = log.readings()
        covariances = row_covariances(log, scene, readings) if self._reading_covariances is None \
            else np.asarray(self._reading_covariances, float)
        self.groups: list[ReadingGroup] = []
        other_rows = []
        batched = batched_kinds()
        for ti, tracker_id in enumerate(log.tracker_ids):
            setup = parts.tracker(tracker_id)
            instrument = setup.instrument
            tracker_rows = np.flatnonzero(log.tracker == ti)
            if type(instrument) not in batched:
                other_rows.append(tracker_rows)
                continue
            kind = SPHERICAL if isinstance(instrument, Spherical) else CARTESIAN
            for is_state in (True, False):
                rows = tracker_rows[(log.point[tracker_rows] < 0) == is_state]
                if not len(rows):
                    continue
                z = readings[rows].copy()
                if kind == SPHERICAL and not angles:
                    z[:, 1:] = np.nan
                present = np.isfinite(z).astype(float)
                if kind == SPHERICAL:
                    if not present.any(axis=1).all():
                        raise ValueError("a reading needs at least one of range, azimuth, zenith")
                    zenith = np.where(present[:, 2] > 0, z[:, 2], math.pi / 2)
                    back = np.sin(zenith) < 0.0
                    back = np.where(present[:, 2] > 0, back, log.face[rows] == 2)
                    azimuth = np.where(present[:, 1] > 0, z[:, 1], 0.0)
                    ideal = np.column_stack([np.where(present[:, 0] > 0, z[:, 0], 0.0),
                                             np.where(back, azimuth - math.pi, azimuth),
                                             np.where(back, 2 * math.pi - zenith, zenith)])
                    sigmas = setup.tracker.measurement_sigmas
                else:
                    ideal = z
                    sigmas = setup.tracker.cartesian_sigmas
                if covariances is not None:
                    whiten = _whitening(covariances[rows], present)
                else:
                    whiten = _diagonal_whitening(np.asarray(sigmas, float), present)
                target = self.row_epoch[rows] if is_state else np.array([self.point_index[int(j)]
                                                                           for j in log.point[rows]], np.int64)
                fixed = setup.pose if isinstance(setup.pose, gtsam.Pose3) else None
                self.groups.append(ReadingGroup(
                    ti, kind, is_state, rows, np.ascontiguousarray(target, np.int64), np.ascontiguousarray(ideal),
                    np.ascontiguousarray(present), np.ascontiguousarray(whiten),
                    None if fixed is not None else int(setup.pose), fixed,
                    setup.latency_key if is_state else None, float(setup.latency_s) if is_state else 0.0,
                    setup.offset_key if kind == SPHERICAL else None, float(setup.range_offset_m)))
        self._other_rows = np.sort(np.concatenate(other_rows)) if other_rows else np.zeros(0, np.int64)
        self._build_other(readings, covariances, angles)
        self._chain_rows()

    def _chain_rows(self) -> None:
        """The state groups' rows in one epoch-sorted table for the fused pass (:func:`_linearize_factor_chain`)."""
        state_groups = [g for g in self.groups if g.is_state]
        n = len(self.epoch_keys)
        if not state_groups:
            self._chain = None
            return
        group_of = np.concatenate([np.full(len(g.rows), i, np.int64) for i, g in enumerate(state_groups)])
        target = np.concatenate([g.target for g in state_groups])
        if len(state_groups) == 1 and np.all(np.diff(target) >= 0):  # one tracker, rows in time order: no copies
            g = state_groups[0]
            self._chain = dict(
                groups=state_groups, row_start=np.searchsorted(target, np.arange(n + 1)).astype(np.int64),
                group=group_of, target=g.target, ideal=g.ideal, present=g.present,
                whiten_index=np.arange(len(g.rows), dtype=np.int64) if len(g.whiten) > 1 else
                np.zeros(len(g.rows), np.int64), whiten_table=g.whiten, kind=np.array([g.kind], np.int64),
                cols=np.array([self._columns(g)], np.int64).reshape(-1, _BORDER_SLOTS))
            extra = np.zeros(n, bool)
            extra[list(self._other_epochs)] = True
            self._chain["has_extra"] = extra
            self._extra_epochs = np.flatnonzero(extra)
            return
        order = np.argsort(target, kind="stable")
        tables, index, base = [], [], 0
        for g in state_groups:
            tables.append(g.whiten)
            index.append(base + (np.arange(len(g.rows)) if len(g.whiten) > 1 else np.zeros(len(g.rows), np.int64)))
            base += len(g.whiten)
        self._chain = dict(
            groups=state_groups,
            row_start=np.searchsorted(target[order], np.arange(n + 1)).astype(np.int64),
            group=np.ascontiguousarray(group_of[order]), target=np.ascontiguousarray(target[order]),
            ideal=np.ascontiguousarray(np.concatenate([g.ideal for g in state_groups])[order]),
            present=np.ascontiguousarray(np.concatenate([g.present for g in state_groups])[order]),
            whiten_index=np.ascontiguousarray(np.concatenate(index)[order]),
            whiten_table=np.ascontiguousarray(np.concatenate(tables)),
            kind=np.array([g.kind for g in state_groups], np.int64),
            cols=np.array([self._columns(g) for g in state_groups], np.int64).reshape(-1, _BORDER_SLOTS))
        extra = np.zeros(n, bool)
        extra[list(self._other_epochs)] = True
        self._chain["has_extra"] = extra
        self._extra_epochs = np.flatnonzero(extra)

    def _build_other(self, readings, covariances, angles) -> None:
        """The factors evaluated by GTSAM: scene priors, the first state's prior, planes, unbatched readings."""
        log, parts = self.log, self.parts
        other = gtsam.NonlinearFactorGraph()
        if self.with_priors:
            other.push_back(parts.priors)
        if len(self.epoch_keys) and self.with_priors:
            other.add(gtsam.PriorFactorVector(self.epoch_keys[0], np.asarray(self.initial.states[0], float),
                                              gtsam.noiseModel.Diagonal.Sigmas(first_state_sigmas())))
        self.n_prior_factors = other.size()  # the scene's priors and the first state's: the first factors
        setups = [parts.tracker(tid) for tid in log.tracker_ids]
        self.other_reading_index = {}
        for row in self._other_rows.tolist():
            setup = setups[int(log.tracker[row])]
            if log.point[row] >= 0:
                target_key, model = self.point_keys[int(log.point[row])], None
            else:
                target_key, model = self.epoch_keys[int(self.row_epoch[row])], STATE_MODEL
            reading = readings[row].tolist()
            if setup.instrument.range_needs_angles and (math.isnan(reading[1]) or math.isnan(reading[2])):
                raise InputError(log.source or "log", f"tracker {setup.tracker.id} is a {setup.instrument.name} "
                                 "tracker: its readings need both joint angles (they place the beam on the mirror, "
                                 "Zhuang eq. 21); use --measurements distance to leave them out of the fit",
                                 int(log.line[row]) if log.line is not None else None)
            self.other_reading_index[row] = other.size()
            other.add(reading_factor(setup, target_key, model, reading, int(log.face[row]), robust=self.robust,
                                     robust_k=self.robust_k if self.robust else None, angles=angles,
                                     covariance=None if covariances is None else covariances[row]))
        for j in np.unique(log.point[(log.point >= 0) & (log.plane >= 0)]):
            plane_index = int(log.plane[np.flatnonzero(log.point == j)[0]])
            other.add(plane_factor(self.scene, parts, log.plane_ids[plane_index], self.point_keys[int(j)]))
        self.other = other
        # each factor's keys by role: ('e', epoch) | ('p', point) | ('b', border offset), with their dims (no
        # dictionary over the epochs: an epoch key is K.state(k), read back by arithmetic)
        point_of = {key: self.point_index[j] for j, key in self.point_keys.items()}
        first_state, n_epochs = K.state(0), len(self.epoch_times)
        self._border_and_local_dims = {**dict(zip(self.border_keys, self.border_dims)),
                                       **{key: 3 for key in self.point_keys.values()}}
        self._other_layout = []
        self._other_epochs, self._other_points = set(), set()
        for i in range(other.size()):
            roles = []
            for key in other.at(i).keys():
                key = int(key)
                if 0 <= key - first_state < n_epochs:
                    k = key - first_state
                    roles.append(("e", k))
                    self._other_epochs.add(k)
                    self._border_and_local_dims[key] = DIMENSION
                elif key in point_of:
                    roles.append(("p", point_of[key]))
                    self._other_points.add(point_of[key])
                else:
                    roles.append(("b", self.border_offsets[key]))
            self._other_layout.append(roles)

    def set_modes(self, interval_modes, interval_scales: np.ndarray | None = None) -> None:
        """The intervals' modes (before switch marking): the motion tables for them.

        ``interval_scales`` (one per interval, None: all 1): each interval's densities multiplied by its scale,
        rounded to :data:`SCALE_GRID` steps in log2 so that intervals share classes (the Student-t process
        noise's iteratively reweighted scales, :mod:`lt_graph.graph.heavy_motion`).  They stay until the
        next call."""
        modes = list(interval_modes or [])
        if len(modes) != len(self.epoch_times) - 1:
            raise ValueError("one mode per interval")
        self.interval_modes = modes
        motion = self.motion
        marked = modes_with_switches(modes)
        steps = np.diff(self.epoch_times)
        if interval_scales is None:
            grid = np.zeros(len(marked), np.int64)
        else:
            interval_scales = np.asarray(interval_scales, float)
            if interval_scales.shape != (len(marked),) or not np.all(interval_scales > 0.0):
                raise ValueError("one positive scale per interval")
            grid = np.rint(np.log2(interval_scales) * SCALE_GRID).astype(np.int64)
        self.interval_scales = None if interval_scales is None else np.exp2(grid / SCALE_GRID)
        # one class per distinct (mode, step, level): np.unique over one integer code per interval, the rows made
        # once per class (no dictionary lookup per interval: an hour at 1 kHz has 3.6 million of them)
        rows_k, rows_next, is_ct, dts = [], [], [], []
        if len(marked):
            names = sorted(set(marked))
            mode_code = np.fromiter(map({m: i for i, m in enumerate(names)}.__getitem__, marked), np.int64, len(marked))
            step_values, step_code = np.unique(steps, return_inverse=True)
            low, levels = int(grid.min()), int(grid.max() - grid.min()) + 1
            code = (step_code.ravel().astype(np.int64) * len(names) + mode_code) * levels + (grid - low)
            distinct, klass = np.unique(code, return_inverse=True)
            for c in distinct.tolist():
                level = c % levels + low
                mode = names[(c // levels) % len(names)]
                dt = float(step_values[c // levels // len(names)])
                ct, row_k, row_next = interval_rows(mode, dt, motion, level)
                rows_k.append(row_k)
                rows_next.append(row_next)
                is_ct.append(ct)
                dts.append(dt)
            klass = klass.ravel().astype(np.int64)
        else:
            klass = np.zeros(0, np.int64)
        shape = (-1, DIMENSION, DIMENSION)
        rows_k = np.array(rows_k).reshape(shape)
        rows_next = np.array(rows_next).reshape(shape)
        info_kk = np.einsum("cli,clj->cij", rows_k, rows_k)
        info_nn = np.einsum("cli,clj->cij", rows_next, rows_next)
        info_kn = np.einsum("cli,clj->cij", rows_k, rows_next)
        self._motion = (klass, np.array(is_ct, bool), rows_k, rows_next, info_kk, info_nn, info_kn,
                        np.array(dts, float))

    # ------------------------------------------------------------------ evaluation
    def _pose(self, group: ReadingGroup, border: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
        pose = group.fixed_pose if group.fixed_pose is not None else border.atPose3(group.pose_key)
        return np.ascontiguousarray(pose.rotation().matrix()), np.asarray(pose.translation(), float)

    def _scalars(self, group: ReadingGroup, border: gtsam.Values) -> tuple[float, float]:
        latency = border.atDouble(group.latency_key) if group.latency_key is not None else group.latency_s
        offset = border.atDouble(group.offset_key) if group.offset_key is not None else group.offset_m
        return float(latency), float(offset)

    def _columns(self, group: ReadingGroup) -> np.ndarray:
        cols = np.full(_BORDER_SLOTS, -1, np.int64)
        if group.pose_key is not None:
            cols[:6] = self.border_offsets[group.pose_key] + np.arange(6)
        if group.latency_key is not None:
            cols[6] = self.border_offsets[group.latency_key]
        if group.offset_key is not None:
            cols[7] = self.border_offsets[group.offset_key]
        return cols

    def _local(self, group: ReadingGroup, values: BatchValues) -> np.ndarray:
        return values.states if group.is_state else values.points

    def evaluate(self, group: ReadingGroup, values: BatchValues, jacobians: bool = True) -> dict[str, np.ndarray]:
        """A group's rows: ``error`` (n, 3) unwhitened (absent 0), ``whitened`` (n, 3), ``target_jacobian``
        (n, 3, dim), ``border_jacobian`` (n, 3, 8: pose, latency, offset); without ``jacobians`` the residuals."""
        n = len(group.rows)
        local = self._local(group, values)
        rot, trans = self._pose(group, values.border)
        latency, offset = self._scalars(group, values.border)
        rows = n if jacobians else 1
        out = {"error": np.empty((n, 3)), "whitened": np.empty((n, 3)),
               "target_jacobian": np.empty((rows, 3, local.shape[1])), "border_jacobian": np.empty((rows, 3, 8))}
        _evaluate_readings(group.kind, group.is_state, group.target, local, group.ideal, group.present, group.whiten,
                           rot, trans, latency, offset, out["error"], out["whitened"], out["target_jacobian"],
                           out["border_jacobian"])
        return out

    def evaluate_motion(self, values: BatchValues) -> dict:
        """Every interval's ``whitened`` residual (n, 10), ``jacobian_k`` and ``jacobian_next`` (n, 10, 10), whitened,
        and its ``mode`` (switch marked)."""
        n = max(len(self.epoch_keys) - 1, 0)
        klass, is_ct, rows_k, rows_next, _, _, _, steps = self._motion if n else (None,) * 8
        out = {"whitened": np.empty((n, DIMENSION)), "jacobian_k": np.empty((n, DIMENSION, DIMENSION)),
               "jacobian_next": np.empty((n, DIMENSION, DIMENSION)), "mode": modes_with_switches(self.interval_modes)}
        if n:
            _evaluate_motion(values.states, klass, is_ct, rows_k, rows_next, steps, *_CT_INDEX, out["whitened"],
                             out["jacobian_k"], out["jacobian_next"])
        return out

    def _other_values(self, values: BatchValues) -> gtsam.Values:
        out = gtsam.Values(values.border)
        for k in self._other_epochs:
            out.insert(self.epoch_keys[k], values.states[k])
        for j, key in self.point_keys.items():
            if self.point_index[j] in self._other_points:
                out.insert(key, values.points[self.point_index[j]])
        return out

    def error(self, values: BatchValues) -> float:
        """The nonlinear error, ``graph.error`` of the equivalent GTSAM graph."""
        return self._run(values, None)[0]

    def linearize(self, values: BatchValues, reuse: bool = False, measurement_only: bool = False
                  ) -> tuple[ArrowSystem, float]:
        """The Gauss-Newton blocks at ``values`` (no damping: pass ``lam`` to :meth:`ArrowSystem.solve`) and the
        linearised error at zero (``0.5 |b|^2``).  ``reuse``: into the problem's one workspace (the solver's
        loop: no new allocation per iteration; a previous workspace system is overwritten).
        ``measurement_only``: without the priors (the observability's Jacobian)."""
        n = len(self.epoch_keys)
        if reuse and self._workspace is not None and self._workspace.chain_next.shape[0] == max(n - 1, 0):
            system = self._workspace
            system.clear()
        else:
            system = ArrowSystem.zeros(len(self.epoch_keys), DIMENSION, len(self.point_index), 3, self.border_dim)
            if reuse:
                self._workspace = system
        _, linear = self._run(values, system, measurement_only)
        return system, linear

    STORE_COUPLING_BYTES = 1 << 30  # keep the chain's M_k blocks (800 B an epoch) up to this size

    def release(self) -> None:
        """Drop the workspace (the largest array: about 1 kB an epoch); a later linearisation makes a new one."""
        self._workspace = None

    @property
    def store_coupling(self) -> bool:
        """Whether the fused pass keeps the chain's ``M_k`` blocks (fast backward passes) or the backward passes
        recompute them from the motion intervals (:class:`MotionCoupling`: 800 bytes an epoch less, for long logs).
        Recomputing needs every coupling of two epochs to be a motion interval (no GTSAM factor on two)."""
        if self._chain is None:
            return True
        pairs = any(sum(role == "e" for role, _ in roles) > 1 for roles in self._other_layout)
        return pairs or len(self.epoch_keys) * DIMENSION * DIMENSION * 8 <= self.STORE_COUPLING_BYTES

    def linearize_factored(self, values: BatchValues, lam: float, measurement_only: bool = False,
                           hessian_diagonal: np.ndarray | None = None) -> tuple[ArrowSystem, float]:
        """:meth:`linearize` then the chain's factorisation with ``lam``, fused into one pass over the epochs
        (:func:`_linearize_factor_chain`), into the workspace; ``(system, linearised error at zero)`` ready for
        :meth:`ArrowSystem.solve` with the same ``lam``.  Raises :class:`NotPositiveDefinite`.
        ``measurement_only``: without the priors; ``hessian_diagonal`` (N, 10): receives the chain's diagonal of
        ``H`` before the factorisation (the observability's column norms), and a component whose diagonal is zero
        (touched by no factor: a CV interval's first acceleration without the first state's prior) is given a unit
        pivot, as :func:`lt_graph.graph.observability.analyse` does."""
        n = len(self.epoch_keys)
        if self._workspace is None or (self._workspace.chain_next.shape[0] == 0) == (n > 1 and self.store_coupling):
            self._workspace = ArrowSystem.zeros(n, DIMENSION, len(self.point_index), 3, self.border_dim,
                                                store_next=self.store_coupling)
        system = self._workspace
        system.coupling = None if system.chain_next.shape[0] == max(n - 1, 0) else \
            MotionCoupling(values.states, self._motion)
        for a in (system.point_diagonal, system.point_border, system.point_gradient, system.border,
                  system.border_gradient):
            a.fill(0.0)
        system.factored = False
        system.chain_factored = False
        chain_done = self._chain is not None and n > 0
        if chain_done:
            for k in self._extra_epochs.tolist():
                system.chain_diagonal[k] = 0.0
                system.chain_border[k] = 0.0
                system.chain_gradient[k] = 0.0
                if k < system.chain_next.shape[0]:
                    system.chain_next[k] = 0.0
        else:
            for a in (system.chain_diagonal, system.chain_next, system.chain_border, system.chain_gradient):
                a.fill(0.0)
        error = linear = 0.0
        if self.other.size():
            gvalues = self._other_values(values)
            error += self.other.error(gvalues)
            linear += self._scatter_other(gvalues, system, self.n_prior_factors if measurement_only else 0)
        e, lin = self._accumulate_groups(values, system, True, skip_states=chain_done)
        error += e
        linear += lin
        if not chain_done:
            if n > 1:
                motion_error = _accumulate_motion(values.states, *self._motion, *_CT_INDEX, True,
                                                  system.chain_diagonal, system.chain_next, system.chain_gradient)
                error += motion_error
                linear += motion_error
            return system, linear
        c = self._chain
        groups = c["groups"]
        poses = [self._pose(grp, values.border) for grp in groups]
        scalars = [self._scalars(grp, values.border) for grp in groups]
        motion = self._motion if n > 1 else _NO_MOTION
        system.chain_schur = np.zeros((self.border_dim, self.border_dim))
        system.chain_rhs = np.zeros(self.border_dim)
        e, lin, bad = _linearize_factor_chain(
            values.states, *motion, *_CT_INDEX, c["row_start"], c["group"], c["target"], c["ideal"], c["present"],
            c["whiten_index"], c["whiten_table"], c["kind"], np.array([p[0] for p in poses]).reshape(-1, 3, 3),
            np.array([p[1] for p in poses]).reshape(-1, 3), np.array([v[0] for v in scalars], float),
            np.array([v[1] for v in scalars], float), c["cols"], self.robust_code, self.robust_k, c["has_extra"],
            float(lam), system.chain_diagonal, system.chain_next, system.chain_border, system.chain_gradient,
            system.border, system.border_gradient, system.chain_schur, system.chain_rhs,
            hessian_diagonal if hessian_diagonal is not None else _NO_DIAGONAL)
        system.chain_factored = True
        system.factored_lambda = float(lam)
        if bad >= 0:
            raise NotPositiveDefinite(f"epoch {bad}: pivot not positive")
        return system, linear + lin

    def _accumulate_groups(self, values: BatchValues, system: ArrowSystem, jacobians: bool,
                           skip_states: bool = False) -> tuple[float, float]:
        """Every batched reading group into ``system`` (``skip_states``: the point groups only, the fused pass
        takes the states'): ``(error, linearised error at zero)``."""
        error = linear = 0.0
        for group in self.groups:
            if group.is_state and skip_states:
                continue
            rot, trans = self._pose(group, values.border)
            latency, offset = self._scalars(group, values.border)
            if group.is_state:
                D, B, g = system.chain_diagonal, system.chain_border, system.chain_gradient
            else:
                D, B, g = system.point_diagonal, system.point_border, system.point_gradient
            e, lin = _accumulate_readings(group.kind, group.is_state, group.target, self._local(group, values),
                                          group.ideal, group.present, group.whiten, rot, trans, latency, offset,
                                          self._columns(group), self.robust_code, self.robust_k, jacobians,
                                          D, B, g, system.border, system.border_gradient)
            error += e
            linear += lin
        return error, linear

    def _run(self, values: BatchValues, system: ArrowSystem | None, measurement_only: bool = False
             ) -> tuple[float, float]:
        jacobians = system is not None
        if system is None:
            system = _EMPTY
        error = linear = 0.0
        if len(self.epoch_keys) > 1:
            motion_error = _accumulate_motion(values.states, *self._motion, *_CT_INDEX, jacobians,
                                              system.chain_diagonal, system.chain_next, system.chain_gradient)
            error += motion_error
            linear += motion_error
        e, lin = self._accumulate_groups(values, system, jacobians)
        error += e
        linear += lin
        if self.other.size():
            gvalues = self._other_values(values)
            if not jacobians:
                error += self.other.error(gvalues)
            else:
                error += self.other.error(gvalues)
                linear += self._scatter_other(gvalues, system, self.n_prior_factors if measurement_only else 0)
        return error, linear

    def other_linear_blocks(self, gvalues: gtsam.Values, first: int = 0):
        """Each GTSAM-evaluated factor from ``first`` on, linearised: ``(b, [((role, index), A block), ...])``
        with role 'e' (epoch), 'p' (point) or 'b' (border offset)."""
        linear_graph = self.other.linearize(gvalues)
        for i in range(first, len(self._other_layout)):
            factor = linear_graph.at(i)
            a, b = factor.jacobian()
            a, b = np.asarray(a, float), np.asarray(b, float)
            blocks, start = [], 0
            for role, key in zip(self._other_layout[i], factor.keys()):
                dim = self._border_and_local_dims[int(key)]
                blocks.append((role, a[:, start:start + dim]))
                start += dim
            yield b, blocks

    def _scatter_other(self, gvalues: gtsam.Values, system: ArrowSystem, first: int = 0) -> float:
        total = 0.0
        for b, blocks in self.other_linear_blocks(gvalues, first):
            total += 0.5 * float(b @ b)
            for (ra, ia), ja in blocks:
                grad = -(ja.T @ b)
                if ra == "e":
                    system.chain_gradient[ia] += grad
                elif ra == "p":
                    system.point_gradient[ia] += grad
                else:
                    system.border_gradient[ia:ia + ja.shape[1]] += grad
                for (rb, ib), jb in blocks:
                    h = ja.T @ jb
                    if ra == "b" and rb == "b":
                        system.border[ia:ia + ja.shape[1], ib:ib + jb.shape[1]] += h
                    elif ra == "e" and rb == "b":
                        system.chain_border[ia, :, ib:ib + jb.shape[1]] += h
                    elif ra == "p" and rb == "b":
                        system.point_border[ia, :, ib:ib + jb.shape[1]] += h
                    elif ra == "p" and rb == "p" and ia == ib:
                        system.point_diagonal[ia] += h
                    elif ra == "e" and rb == "e" and ia == ib:
                        system.chain_diagonal[ia] += h
                    elif ra == "e" and rb == "e" and ib == ia + 1:
                        system.chain_next[ia] += h
                    elif ra == "e" and rb == "e" and ia == ib + 1:
                        pass  # the transpose of the (ib, ia) block, stored once
                    elif ra == "b":
                        pass  # border-local blocks are stored from the local side
                    else:
                        raise ValueError("a factor couples variables outside the arrow structure")
        return total

    def retract(self, values: BatchValues, delta: tuple[np.ndarray, np.ndarray, np.ndarray],
                out: BatchValues | None = None) -> BatchValues:
        """``values`` moved by ``delta`` (chain, points, border): into ``out``'s arrays when given (the solver's
        second buffer), else new ones."""
        chain, points, border = delta
        vector = gtsam.VectorValues()
        for key, dim in zip(self.border_keys, self.border_dims):
            start = self.border_offsets[key]
            vector.insert(key, border[start:start + dim])
        moved = values.border.retract(vector) if self.border_keys else gtsam.Values(values.border)
        if out is None:
            return BatchValues(values.states + chain if len(chain) else values.states.copy(),
                               values.points + points if len(points) else values.points.copy(), moved)
        np.add(values.states, chain, out=out.states) if len(chain) else np.copyto(out.states, values.states)
        np.add(values.points, points, out=out.points) if len(points) else np.copyto(out.points, values.points)
        out.border = moved
        return out

    def whitened_residuals(self, values: BatchValues) -> np.ndarray:
        """(n_rows, 3) as :func:`lt_graph.graph.smoother.whitened_residuals`: NaN for absent components, robust
        weights not applied; a gimbal-mirror reading's 3-D point residual as it is."""
        out = np.full((len(self.log), 3), np.nan)
        for group in self.groups:
            whitened = self.evaluate(group, values, jacobians=False)["whitened"]
            out[group.rows] = np.where(group.present > 0, whitened, np.nan)
        if self.other_reading_index:
            whitened_factor_rows(self.other, self.other_reading_index, self._other_values(values), self.log, out)
        return out

    def gtsam_values(self, values: BatchValues) -> gtsam.Values:
        """Every variable in one ``gtsam.Values`` (the keys of :func:`~lt_graph.graph.build.build`)."""
        out = gtsam.Values(values.border)
        for k, key in enumerate(self.epoch_keys):
            out.insert(key, values.states[k])
        for j, key in self.point_keys.items():
            out.insert(key, values.points[self.point_index[j]])
        return out


def whitened_factor_rows(graph: gtsam.NonlinearFactorGraph, factor_of_row: dict, values: gtsam.Values, log: Log,
                         out: np.ndarray) -> None:
    """``out[row]``: the whitened residual of each GTSAM reading factor ``graph.at(factor_of_row[row])`` (robust
    weights not applied), in the row's present components, or a 3-D point residual as it is."""
    present = ~np.isnan(log.readings())
    for row, index in factor_of_row.items():
        factor = graph.at(index)
        whitened = np.asarray(factor.noiseModel().unweightedWhiten(np.asarray(factor.unwhitenedError(values), float)),
                              float)
        if whitened.size == int(present[row].sum()):
            out[row, present[row]] = whitened
        else:
            out[row, : whitened.size] = whitened


_EMPTY = ArrowSystem.zeros(0, DIMENSION, 0, 3, 0)
_NO_DIAGONAL = np.zeros((0, DIMENSION))
_NO_MOTION = (np.zeros(0, np.int64), np.zeros(0, bool), *(np.zeros((0, DIMENSION, DIMENSION)),) * 5, np.zeros(0))


def evaluate_readings(problem: BatchProblem, values: BatchValues) -> list[tuple[ReadingGroup, dict]]:
    """Every batched group with its rows' residuals and Jacobians (:meth:`BatchProblem.evaluate`)."""
    return [(group, problem.evaluate(group, values)) for group in problem.groups]
