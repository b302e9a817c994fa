"""The fixed-lag window on the batched engine: the batch smoother's linear algebra over a sliding window.

:mod:`.smoother` keeps the window in ISAM2 because, before :mod:`lt_graph.graph.batched` existed,
relinearising the whole window at each update meant a Python callback per factor.  With the
batched kernels one fused linearise-and-factorise pass over a window of ``N`` epochs costs about
2.5 us per epoch (:func:`lt_graph.graph.batched._linearize_factor_chain`), so the window is simply
solved again at every update:

* **Window**: the epoch states (N, 10) with their readings as flat arrays (the rows of
  :class:`~lt_graph.graph.batched.BatchProblem`: ideal reading, present components, whitening,
  tracker group), the intervals' classes (one whitened table per distinct mode and step, as
  ``BatchProblem.set_modes``), the instrument unknowns (the border) as a small ``gtsam.Values``
  with their prior factors (linearised by GTSAM: a few), and the *marginal prior*: a dense
  Gaussian on ``[oldest state, border]`` from the epochs that left.
* **Update** (:meth:`BatchedWindow.update`): Gauss-Newton on the whole window (every state and
  unknown relinearised at every iteration, warm-started: the new epochs from the IMM front end,
  the others from the previous update), until the predicted decrease ``-g^T delta / 2`` is below
  :data:`DECREASE_TOL` (or ``max_iterations``, 2 by default).  After the first pass it also stops
  when the epochs solved before were converged (their forward-eliminated gradient's share of the
  decrease below :data:`OLD_DECREASE_TOL`) and the new epochs' IMM guesses were good (the decrease
  per new epoch below :data:`NEW_DECREASE_PER_EPOCH`): they are refined at the next updates, before
  they leave.  Measured on the cube (lag 0.3 s) the path is then within 0.03 sigma of the fully
  converged window's, with 1.35 passes per update instead of 2.  The system is the arrowhead of
  :mod:`lt_graph.graph.arrow` (chain, no points, border), factorised in the same pass that forms it.
  A pivot that fails at ``lambda = 0`` is retried with a small damping.  The blocks live in two
  sets of buffers kept from pass to pass (first touches of new memory are slow here).
* **Leaving** (:meth:`BatchedWindow.leave`): the marginals of the leaving epochs come from the last
  factorisation by selected inversion (:meth:`ArrowSystem.marginals`' recursion in one backward pass,
  the border's share only for the leaving epochs: :func:`_leaving_marginals`), as ISAM2's
  ``marginalCovariance`` comes from its Bayes tree at its linearisation point; the leaving epochs'
  factors (their readings, the intervals after them, the previous marginal prior) are eliminated
  into the new marginal prior on ``[first remaining state, border]`` from the same factorisation:
  with ``L``, ``M_k``, ``Y_k = (L^-1 B)_k``, ``y_k = (L^-1 (-g))_k`` of the chain's block
  Cholesky (epochs in time order, so the first ``m`` pivots are exactly the leaving epochs'),

      H_xx = J_n^T J_n - M_{m-1} M_{m-1}^T,   H_xb = -M_{m-1} Y_{m-1},   H_bb = C_leaving - sum_{k<m} Y_k^T Y_k
      g_x  = J_n^T r_n + M_{m-1} y_{m-1},     g_b  = g_b,leaving + sum_{k<m} Y_k^T y_k

  (``J_n``, ``r_n``: the interval from epoch ``m-1`` to ``m`` on ``x_m``; ``C_leaving``, ``g_b,leaving``:
  the border blocks of the leaving readings and of the previous prior, one extra pass over those
  rows only).  The prior keeps its linearisation point (the values of that factorisation), and its
  gradient follows the variables (``g + H dz``, ``dz`` the border's local coordinates from that point).
  A test holds the rest's Gauss-Newton step and marginals with the prior equal to the whole window's
  (1e-9).  :mod:`.run`'s warm-up applies unchanged; it matters less here than for the ISAM2 window, which
  keeps the unknowns at their linearisation point: without it, T2's pose of ``datasets/twotrackers``
  ends 7e-4 sigma from the batch smoother's here, 6.5 sigma in ISAM2 (``tests/replay/test_replay_warm_up``).
* **A noise estimate** (``replay --noise-from``, the model's ``noise``): Student-t readings are solved by the
  t's reweighting (the batch smoother's Cauchy rule, :func:`lt_graph.graph.batched_smoother.student_reading_noise`),
  and the leaving marginals, the unknowns' covariance and the marginal prior's curvature come from one more
  factorisation of the window at the t's expected information (``R (nu + p + 2) / (nu + p)``, the batch
  smoother's marginals; the prior's gradient stays the t's).  Each interval's density is scaled by its speed
  class's scale (:mod:`lt_graph.models.speed_densities`: the front end's speeds while its epochs are new, the
  window's solution once they are solved) and by the Student-t process noise's weight of its residual
  (:func:`lt_graph.graph.heavy_motion.scales_of_distances`), recomputed before every update
  (:meth:`BatchedWindow._schedule`): the batch smoother's reweighted passes, spread over the updates an
  interval spends in the window.  A new epoch's IMM guess gets no t weight: its residual is not a solution's,
  and a loosened interval can stay at the t's looser fixed point (docs/noise.md).
* **Threads**: no numpy call of a size that wakes OpenBLAS' threads (they spin after each call and take
  the other core: the replay's CPU time was 1.6x its own work before ``_half_square`` and ``_gram``).

What it does not do (:func:`supported` says so; the replay then uses the ISAM2 window): static
points, and readings of instruments whose factors are not batched (Leica-corrected, gimbal mirror).
"""

from __future__ import annotations

import math

import gtsam
import numpy as np
from numba import njit

from factors.switching import DIMENSION

from ..graph.arrow import (
    ArrowSystem,
    NotPositiveDefinite,
    _backward,
    _border_inverse,
    _marginal_epoch,
)
from ..graph.batched import (
    _BORDER_SLOTS,
    _CT_INDEX,
    _ROBUST_K,
    CARTESIAN,
    ROBUST_CODES,
    SPHERICAL,
    _accumulate_readings,
    _diagonal_whitening,
    _evaluate_motion,
    _linearize_factor_chain,
    _whitening,
    SCALE_GRID,
    batched_kinds,
    interval_rows,
)
from ..graph.build import STATE_MODEL, first_state_sigmas, row_covariances
from ..graph.heavy_motion import PSD_ROWS, scales_of_distances
from ..graph.marginals import JointCovariance
from ..models.instruments import Spherical
from ..models.motion import MODELS
from ..models.readings import instrument_of
from ..types import Log, Scene
from .smoother import SETTLED_SIGMA

__all__ = ["DECREASE_TOL", "BatchedWindow", "supported"]


@njit(cache=True)
def _half_square(y, count):
    """``0.5 sum_{k<count} |y_k|^2`` (compiled: numpy's dot of this size wakes OpenBLAS' threads, which then spin
    for a while and take the other core's time: the replay's CPU time was 1.6x its own work)."""
    acc = 0.0
    for k in range(count):
        for i in range(y.shape[1]):
            acc += y[k, i] * y[k, i]
    return 0.5 * acc


@njit(cache=True)
def _gram(Y, y, m, out, rhs):
    """``out += sum_{k<m} Y_k^T Y_k``, ``rhs += sum_{k<m} Y_k^T y_k``."""
    s, nb = Y.shape[1], Y.shape[2]
    for k in range(m):
        yk, vk = Y[k], y[k]
        for a in range(nb):
            acc = 0.0
            for l in range(s):
                acc += yk[l, a] * vk[l]
            rhs[a] += acc
            for b in range(a + 1):
                acc = 0.0
                for l in range(s):
                    acc += yk[l, a] * yk[l, b]
                out[a, b] += acc
                if b != a:
                    out[b, a] += acc


@njit(cache=True)
def _leaving_marginals(D, E, Y, border_covariance, m, index, out):
    """:meth:`ArrowSystem.marginals`' chain part in one backward pass, kept for the ``m`` oldest epochs only:
    ``Y <- X = A^-1 B`` (:func:`lt_graph.graph.arrow._chain_border_solve`) and the selected inversion
    (:func:`lt_graph.graph.arrow._marginal_epoch`: ``Sigma_kk = Z^T Z + T^T Sigma_{k+1} T``), the border's
    share ``X_k S^-1 X_k^T`` kept only where ``k < m``: ``out[k] = Sigma_kk[index, index]``."""
    n, s, nb = D.shape[0], D.shape[1], Y.shape[2]
    q = index.shape[0]
    nxt = np.zeros((s, s))
    sigma = np.zeros((s, s))
    z = np.empty((s, s))
    t = np.empty((s, s))
    u = np.empty((s, s))
    xs = np.empty((q, nb))
    mt = np.zeros((s, s))
    scratch = np.empty((q, q))
    for k in range(n - 1, -1, -1):
        yk = Y[k]
        if k < n - 1:
            mk, yn = E[k], Y[k + 1]
            for i in range(s):
                for c in range(nb):
                    acc = 0.0
                    for l in range(s):
                        acc += mk[l, i] * yn[l, c]
                    yk[i, c] -= acc
            mt[:, :] = mk.T
        _backward(D[k], yk)
        _marginal_epoch(D[k], mt, k < n - 1, nxt, yk, border_covariance, index, out[k] if k < m else scratch, z,
                        sigma, t, u, xs)


_POSITION = np.asarray(MODELS[STATE_MODEL].position_index, np.int64)
_VELOCITY = np.asarray(MODELS[STATE_MODEL].velocity_index, np.int64)
#: predicted decrease of the cost (0.5 chi^2) below which an update's Gauss-Newton stops
DECREASE_TOL = 1e-2
#: after the first pass of an update: the share of the predicted decrease on the epochs solved before (all but the
#: newest of them, which the new interval touches; the chain's forward-eliminated gradient ``0.5 sum |y_k|^2``)
#: below which the update stops there (module docstring: "Update")
OLD_DECREASE_TOL = 1e-2
#: ... and the first pass's predicted decrease per new epoch below which their IMM guesses count as good (measured on
#: the cube: about 2e3 per epoch for one tracker, 7e3 for three on their own clocks, 2e5 - 1e7 where a manoeuvre
#: starts; stopping after one pass there left epochs 0.4 sigma from the converged window's)
NEW_DECREASE_PER_EPOCH = 3e4
_DAMPING = (1e-9, 1e-6, 1e-3)  # lambdas tried when a pivot fails at lambda 0
_NO_DIAGONAL = np.zeros((0, DIMENSION))  # (the kernel's optional copy of H's diagonal: not kept)
_NO_MOTION = (np.zeros(0, np.int64), np.zeros(0, bool), *(np.zeros((0, DIMENSION, DIMENSION)),) * 5, np.zeros(0))


def supported(scene: Scene, static_rows: int) -> bool:
    """Whether :class:`BatchedWindow` evaluates every reading: no static points, spherical or Cartesian trackers."""
    return not static_rows and all(type(instrument_of(t)) in batched_kinds() for t in scene.trackers)


class _Tables:
    """The intervals' whitened rows, one class per distinct (factor mode, step, density scale step)
    (``BatchProblem.set_modes``, :func:`lt_graph.graph.batched.interval_rows`)."""

    def __init__(self, motion):
        self.motion = motion
        self.index: dict[tuple[str, float, int], int] = {}
        self.rows_k, self.rows_next, self.is_ct, self.steps = [], [], [], []
        self._arrays = None

    def classify(self, mode: str, dt: float, level: int = 0) -> int:
        key = (mode, round(float(dt), 12), int(level))
        c = self.index.get(key)
        if c is None:
            ct, row_k, row_next = interval_rows(mode, float(dt), self.motion, int(level))
            self.rows_k.append(row_k)
            self.rows_next.append(row_next)
            self.is_ct.append(ct)
            self.steps.append(float(dt))
            c = self.index[key] = len(self.steps) - 1
            self._arrays = None
        return c

    def arrays(self):
        if self._arrays is None:
            rows_k, rows_next = np.array(self.rows_k), np.array(self.rows_next)
            self._arrays = (np.array(self.is_ct, bool), rows_k, rows_next,
                            np.einsum("cli,clj->cij", rows_k, rows_k), np.einsum("cli,clj->cij", rows_next, rows_next),
                            np.einsum("cli,clj->cij", rows_k, rows_next), np.array(self.steps, float))
        return self._arrays

    def compact(self, used: np.ndarray) -> np.ndarray:
        """Keep only the classes in ``used`` (the window's); returns the old-to-new map."""
        keep = np.unique(used)
        remap = np.full(len(self.steps), -1, np.int64)
        remap[keep] = np.arange(len(keep))
        self.rows_k = [self.rows_k[i] for i in keep]
        self.rows_next = [self.rows_next[i] for i in keep]
        self.is_ct = [self.is_ct[i] for i in keep]
        self.steps = [self.steps[i] for i in keep]
        self.index = {k: int(remap[c]) for k, c in self.index.items() if remap[c] >= 0}
        self._arrays = None
        return remap


class BatchedWindow:
    """The epochs of the window and the unknowns, solved by the batched engine (module docstring).

    The interface :class:`.run._Run` drives (``size``, ``updates``, ``rebuilds``, ``unsettled``,
    ``needs_rebuild``, ``rebuild``, ``estimates``, ``joint``) plus :meth:`add`, :meth:`update` and
    :meth:`leave`, which take and give arrays instead of GTSAM factors.
    """

    def __init__(self, model, scene: Scene, max_iterations: int = 4):
        self.model, self.scene = model, scene
        self.max_iterations = int(max_iterations)
        # Student-t readings (a noise estimate's): the t's reweighting to solve, the expected information's
        # whitening (this factor on the solve's) for the marginals, as the batch smoother (module docstring)
        factor, robust, robust_k = model.reading_loss(expected=False)
        self.robust_code = ROBUST_CODES[robust]
        self.robust_k = float(robust_k if robust_k is not None else _ROBUST_K.get(robust, 1.0))
        self._expected_whitening = None if factor == 1.0 else math.sqrt(factor / model.reading_loss(expected=True)[0])
        noise = model.noise
        #: the density schedule of a noise estimate: speed scales and / or the Student-t process noise's dof
        self._speed_scales = bool(getattr(noise, "speed_scales", None)) if noise is not None else False
        self._motion_dof = getattr(noise, "motion_dof", None) if noise is not None else None
        self.priors, initial = model.unknowns()
        self.border = gtsam.Values(initial)
        self.border_keys = [int(k) for k in model.unknown_keys]
        dims = {int(k): int(d) for k, d in initial.dims().items()}
        self.border_dims = [dims[k] for k in self.border_keys]
        starts = np.concatenate([[0], np.cumsum(self.border_dims)]).astype(int)
        self.border_offsets = {k: int(starts[i]) for i, k in enumerate(self.border_keys)}
        self.nb = int(starts[-1])
        self._prior_layout = []
        for i in range(self.priors.size()):
            self._prior_layout.append([(self.border_offsets[int(k)], dims[int(k)]) for k in self.priors.at(i).keys()])
        self._setups = model.base.trackers
        self._groups = self._group_tables()
        self.tables = _Tables(model.motion)
        self.first = 0  # number of the window's oldest epoch
        self.states = np.zeros((0, DIMENSION))
        self.klass = np.zeros(0, np.int64)  # class of the interval k -> k + 1, for k < size - 1
        # and its factor mode (an index into _mode_names), step and density scale step (the class's key)
        self.interval_mode = np.zeros(0, np.int64)
        self._mode_names: list[str] = []
        self.interval_step = np.zeros(0)
        self.interval_level = np.zeros(0, np.int64)
        self.interval_base = np.ones(0)  # its speed class's density scale as it entered (the schedule's base)
        self._entry_speed: float | None = None  # the front end's speed at the newest epoch, as it entered
        self.row_epoch = np.zeros(0, np.int64)  # absolute epoch numbers, nondecreasing
        self.row_group = np.zeros(0, np.int64)
        self.row_ideal = np.zeros((0, 3))
        self.row_present = np.zeros((0, 3))
        self.row_whiten = np.zeros((0, 3, 3))
        self.first_prior: np.ndarray | None = None  # mean of the first state's prior while epoch 0 is in the window
        self._first_information = 1.0 / first_state_sigmas() ** 2
        #: the marginal prior on [first state, border]: (H, g at its point, state point, border point)
        self.marginal: tuple[np.ndarray, np.ndarray, np.ndarray, gtsam.Values] | None = None
        self._last = None  # the last factorisation (see _solve_once)
        self._last_time: float | None = None
        self._solved = 0
        self.updates = self.rebuilds = self.iterations = self.damped = 0
        self.settings = None

    # ------------------------------------------------------------------ layout

    def _group_tables(self):
        """Per scene tracker: kind, pose (key or fixed), latency, offset and the border columns of the kernel."""
        groups = []
        for setup in self._setups:
            kind = SPHERICAL if isinstance(setup.instrument, Spherical) else CARTESIAN
            fixed = setup.pose if isinstance(setup.pose, gtsam.Pose3) else None
            cols = np.full(_BORDER_SLOTS, -1, np.int64)
            pose_key = None if fixed is not None else int(setup.pose)
            if pose_key is not None:
                cols[:6] = self.border_offsets[pose_key] + np.arange(6)
            if setup.latency_key is not None:
                cols[6] = self.border_offsets[int(setup.latency_key)]
            offset_key = setup.offset_key if kind == SPHERICAL else None
            if offset_key is not None:
                cols[7] = self.border_offsets[int(offset_key)]
            groups.append({"kind": kind, "fixed": fixed, "pose_key": pose_key, "latency_key": setup.latency_key,
                           "latency": float(setup.latency_s), "offset_key": offset_key,
                           "offset": float(setup.range_offset_m), "cols": cols})
        self._kinds = np.array([g["kind"] for g in groups], np.int64)
        self._cols = np.array([g["cols"] for g in groups], np.int64).reshape(-1, _BORDER_SLOTS)
        return groups

    def _group_values(self, border: gtsam.Values):
        rot, trans, lat, off = [], [], [], []
        for g in self._groups:
            pose = g["fixed"] if g["fixed"] is not None else border.atPose3(g["pose_key"])
            rot.append(pose.rotation().matrix())
            trans.append(np.asarray(pose.translation(), float))
            lat.append(border.atDouble(g["latency_key"]) if g["latency_key"] is not None else g["latency"])
            off.append(border.atDouble(g["offset_key"]) if g["offset_key"] is not None else g["offset"])
        return (np.ascontiguousarray(np.array(rot).reshape(-1, 3, 3)), np.ascontiguousarray(np.array(trans).reshape(-1, 3)),
                np.array(lat, float), np.array(off, float))

    @property
    def size(self) -> int:
        return len(self.states)

    @property
    def persistent(self) -> list[int]:
        return self.border_keys

    # ------------------------------------------------------------------ adding

    def add(self, times: np.ndarray, states: np.ndarray, modes, numbers: range, rows: Log,
            row_numbers: np.ndarray) -> None:
        """New epochs (numbers ``numbers``, after the window's): their initial ``states``, the factor mode of the
        interval ending at each (``times`` its end; the first epoch of all gets the first-state prior instead),
        and their kinematic ``rows`` with each row's epoch number."""
        n_new = len(numbers)
        if n_new:
            if numbers.start != self.first + self.size:
                raise ValueError("epochs must enter in order")
            new_classes, new_modes, new_steps = [], [], []
            previous = self._last_time if self.size else None
            for i in range(n_new):
                t = float(times[i])
                if numbers.start + i == 0:
                    self.first_prior = np.array(states[0], float)
                elif previous is not None:
                    new_classes.append(self.tables.classify(modes[i], t - previous))
                    new_modes.append(modes[i])
                    new_steps.append(t - previous)
                previous = t
            self._last_time = previous
            states = np.asarray(states, float).reshape(-1, DIMENSION)
            self.states = np.concatenate([self.states, states])
            # each new interval's speed class: of the front end's speeds at its two epochs as they entered (the
            # window's own solution would hold a path starting from rest at the tight density of rest)
            entered = np.linalg.norm(states[:, _VELOCITY], axis=1)
            speed = np.concatenate([[entered[0] if self._entry_speed is None else self._entry_speed], entered])
            self._entry_speed = float(entered[-1])
            if new_classes:
                speed = speed[-(len(new_classes) + 1):]
                self.klass = np.concatenate([self.klass, np.asarray(new_classes, np.int64)])
                self.interval_mode = np.concatenate([self.interval_mode, [self._mode_code(m) for m in new_modes]])
                self.interval_step = np.concatenate([self.interval_step, new_steps])
                self.interval_base = np.concatenate([self.interval_base,
                                                     self.model.speed_scales(0.5 * (speed[:-1] + speed[1:]))])
                self.interval_level = np.concatenate([self.interval_level, np.zeros(len(new_classes), np.int64)])
            if len(self.tables.steps) > 4096:
                self.klass = self.tables.compact(self.klass)[self.klass]
        if len(rows):
            self._add_rows(rows, np.asarray(row_numbers, np.int64))
        if n_new or len(rows):
            self._last = None  # (the last factorisation is of another window)

    def _add_rows(self, rows: Log, numbers: np.ndarray) -> None:
        readings = rows.readings()
        # the time-stamp term's velocity: the front end's at each row's epoch (the states as they entered)
        covariances = self.model.reading_covariances(rows, readings, self.states[numbers - self.first][:, _VELOCITY],
                                                     expected=False)
        n = len(rows)
        ideal = np.zeros((n, 3))
        present = np.isfinite(readings).astype(float)
        whiten = np.zeros((n, 3, 3))
        trackers = rows.tracker.astype(np.int64)
        for ti in np.unique(trackers).tolist():
            sel = np.flatnonzero(trackers == ti)
            setup = self._setups[ti]
            z = readings[sel]
            p = present[sel]
            if self._groups[ti]["kind"] == SPHERICAL:
                if not p.any(axis=1).all():
                    raise ValueError("a reading needs at least one of range, azimuth, zenith")
                zenith = np.where(p[:, 2] > 0, z[:, 2], math.pi / 2)
                back = np.where(p[:, 2] > 0, np.sin(zenith) < 0.0, rows.face[sel] == 2)
                azimuth = np.where(p[:, 1] > 0, z[:, 1], 0.0)
                ideal[sel] = np.column_stack([np.where(p[:, 0] > 0, z[:, 0], 0.0),
                                              np.where(back, azimuth - math.pi, azimuth),
                                              np.where(back, 2 * math.pi - zenith, zenith)])
                sigmas = setup.tracker.measurement_sigmas
            else:
                ideal[sel] = np.where(p > 0, z, 0.0)
                sigmas = setup.tracker.cartesian_sigmas
            if covariances is not None:
                whiten[sel] = _whitening(covariances[sel], p)
            else:
                whiten[sel] = _diagonal_whitening(np.asarray(sigmas, float), p)
        order = np.argsort(numbers, kind="stable")
        self.row_epoch = np.concatenate([self.row_epoch, numbers[order]])
        self.row_group = np.concatenate([self.row_group, trackers[order]])
        self.row_ideal = np.concatenate([self.row_ideal, ideal[order]])
        self.row_present = np.concatenate([self.row_present, present[order]])
        self.row_whiten = np.concatenate([self.row_whiten, whiten[order]])

    # ------------------------------------------------------------------ solving

    def _border_vector(self, lin: gtsam.Values, current: gtsam.Values) -> np.ndarray:
        """``current - lin`` in the border's tangent (GTSAM's local coordinates), in the border's order."""
        delta = lin.localCoordinates(current)
        out = np.empty(self.nb)
        for key, dim in zip(self.border_keys, self.border_dims):
            start = self.border_offsets[key]
            out[start:start + dim] = delta.at(key)
        return out

    def _extras(self, states, border, D, B, g, C, gb, has_extra) -> None:
        """The factors outside the kernel: the unknowns' priors (GTSAM), the first state's prior, the marginal
        prior, into the blocks (gradient convention: ``+ J^T r``)."""
        if self.priors.size():
            linear = self.priors.linearize(border)
            for i, layout in enumerate(self._prior_layout):
                a, b = linear.at(i).jacobian()
                a, b = np.asarray(a, float), np.asarray(b, float)
                cols = np.concatenate([np.arange(s, s + d) for s, d in layout])
                C[np.ix_(cols, cols)] += a.T @ a
                gb[cols] -= a.T @ b
        if not len(states):
            return
        if self.first == 0 and self.first_prior is not None:
            has_extra[0] = True
            D[0] += np.diag(self._first_information)
            g[0] += self._first_information * (states[0] - self.first_prior)
        if self.marginal is not None:
            H, g0, x_lin, b_lin = self.marginal
            dz = np.concatenate([states[0] - x_lin, self._border_vector(b_lin, border)])
            grad = g0 + H @ dz
            has_extra[0] = True
            D[0] += H[:DIMENSION, :DIMENSION]
            B[0] += H[:DIMENSION, DIMENSION:]
            g[0] += grad[:DIMENSION]
            C += H[DIMENSION:, DIMENSION:]
            gb += grad[DIMENSION:]

    def _reading_weights(self, expected: bool):
        """``(whitening, loss code, k)`` of the window's rows: the solve's, or at the Student-t's expected
        information (no loss)."""
        if expected:
            return self.row_whiten * self._expected_whitening, ROBUST_CODES[None], 1.0
        return self.row_whiten, self.robust_code, self.robust_k

    def _solve_once(self, lam: float, expected: bool = False):
        """One fused linearise-and-factorise pass at the current values and its step (not applied).
        ``expected``: the readings at the Student-t's expected information, no loss, factorised only (the
        marginals' system: returns it alone)."""
        states, border = self.states, self.border
        whiten, robust_code, robust_k = self._reading_weights(expected)
        n, nb = len(states), self.nb
        D, E, B, g, y = self._workspace(n)
        C = np.zeros((nb, nb))
        gb = np.zeros(nb)
        has_extra = np.zeros(n, bool)
        if n:
            D[0] = 0.0
            B[0] = 0.0
            g[0] = 0.0
            if n > 1:
                E[0] = 0.0
        self._extras(states, border, D, B, g, C, gb, has_extra)
        schur, schur_rhs = np.zeros((nb, nb)), np.zeros(nb)
        if n:
            rot, trans, lat, off = self._group_values(border)
            row_start = np.searchsorted(self.row_epoch, self.first + np.arange(n + 1)).astype(np.int64)
            motion = (self.klass, *self.tables.arrays()) if n > 1 else _NO_MOTION
            _, _, bad = _linearize_factor_chain(
                states, *motion, *_CT_INDEX, row_start, self.row_group, self.row_epoch - self.first, self.row_ideal,
                self.row_present, np.arange(len(self.row_epoch), dtype=np.int64), whiten, self._kinds, rot,
                trans, lat, off, self._cols, robust_code, robust_k, has_extra, float(lam), D, E, B, g, C,
                gb, schur, schur_rhs, _NO_DIAGONAL)
            if bad >= 0:
                raise NotPositiveDefinite(f"window epoch {bad}: pivot not positive")
        system = ArrowSystem(D, E, B, g, np.zeros((0, 3, 3)), np.zeros((0, 3, nb)), np.zeros((0, 3)), C, gb,
                             chain_factored=True, chain_schur=schur, chain_rhs=schur_rhs, factored_lambda=float(lam))
        if expected:
            return system
        np.copyto(y, g)  # (L^-1 (-g)): the solve overwrites it, the marginalisation needs it
        chain, _, border_delta = system.solve(float(lam), in_place=True)
        return system, y, chain, border_delta

    def _workspace(self, n: int):
        """The blocks of an ``n``-epoch window: views into buffers kept from pass to pass (first touches of new
        memory are slow, and a pass over a warming-up window of 20,000 epochs would otherwise fault in 60 MB).
        Two sets alternate, so that the last factorisation (kept for :meth:`leave`) survives the next pass."""
        self._flip = 1 - getattr(self, "_flip", 0)
        buffers = getattr(self, "_buffers", [None, None])
        self._buffers = buffers
        current = buffers[self._flip]
        if current is None or len(current[0]) < n:
            size = max(n, int(1.25 * (len(current[0]) if current is not None else 0)), 64)
            current = (np.empty((size, DIMENSION, DIMENSION)), np.empty((size, DIMENSION, DIMENSION)),
                       np.empty((size, DIMENSION, self.nb)), np.empty((size, DIMENSION)), np.empty((size, DIMENSION)))
            buffers[self._flip] = current
        D, E, B, g, y = current
        return D[:n], E[:max(n - 1, 0)], B[:n], g[:n], y[:n]

    def _factorised(self):
        for lam in (0.0,) + _DAMPING:
            try:
                result = self._solve_once(lam)
            except NotPositiveDefinite:
                continue
            if lam:
                self.damped += 1
            return lam, result
        raise NotPositiveDefinite("the window's system is indeterminate even damped")

    def update(self, max_iterations: int | None = None) -> None:
        """Gauss-Newton on the window until the predicted decrease is below :data:`DECREASE_TOL` (module
        docstring), at most ``max_iterations`` (default: the window's); the last factorisation is kept for
        :meth:`leave` and the unknowns' covariance."""
        self.updates += 1
        solved = min(self._solved, self.size)  # epochs solved at an update before (the others are IMM guesses)
        self._schedule()
        for i in range(max(1, max_iterations or self.max_iterations)):
            lam, (system, y, chain, border_delta) = self._factorised()
            states, border = self.states.copy(), gtsam.Values(self.border)
            self._last = (system, y, states, border, lam)
            self.states = self.states + chain
            if self.nb:
                vector = gtsam.VectorValues()
                for key, dim in zip(self.border_keys, self.border_dims):
                    start = self.border_offsets[key]
                    vector.insert(key, border_delta[start:start + dim])
                self.border = self.border.retract(vector)
            self.iterations += 1
            if -0.5 * system.gradient_step < DECREASE_TOL:
                break
            if i == 0 and solved > 1 and _half_square(y, solved - 1) < OLD_DECREASE_TOL and \
                    -0.5 * system.gradient_step < NEW_DECREASE_PER_EPOCH * max(1, self.size - solved):
                break  # the older part was converged and the new epochs' guesses were good: they are refined later
        self._solved = self.size

    def _schedule(self) -> None:
        """The intervals' density scales under a noise estimate's schedule, at the window's current states (the
        last update's solution, the new epochs' IMM guesses), before the update solves: each interval's speed
        class's scale (:func:`lt_graph.models.speed_densities.interval_speed_scales`: the mean of its two epochs'
        speeds, the window's solution's once both are solved, the front end's as they entered before) and the
        Student-t process noise's weight of its residual on top, once solved
        (:func:`lt_graph.graph.heavy_motion.student_scales`), rounded to the batch problem's scale steps.  One
        reweighting per update: an interval is reweighted at every update it spends in the window, the batch
        smoother's iteratively reweighted passes spread over the lag."""
        n = len(self.klass)
        if not n or not (self._speed_scales or self._motion_dof is not None):
            return
        solved = max(min(self._solved, self.size) - 1, 0)  # the intervals [0, solved) have both epochs solved
        scale = self.interval_base.copy()
        if self._speed_scales and solved:
            speed = np.linalg.norm(self.states[:solved + 1, _VELOCITY], axis=1)
            scale[:solved] = self.model.speed_scales(0.5 * (speed[:-1] + speed[1:]))
        if self._motion_dof is not None and solved:
            is_ct, rows_k, rows_next, _, _, _, steps = self.tables.arrays()
            r, jk, jn = self._motion_buffers(solved)
            _evaluate_motion(np.ascontiguousarray(self.states[:solved + 1]), self.klass[:solved], is_ct, rows_k,
                             rows_next, steps, *_CT_INDEX, r, jk, jn)
            p = np.array([PSD_ROWS.get(m, 0) for m in self._mode_names], np.int64)[self.interval_mode[:solved]]
            d2 = np.sum(np.where(np.arange(DIMENSION)[None, :] < p[:, None], r, 0.0) ** 2, axis=1) \
                * np.exp2(self.interval_level[:solved] / SCALE_GRID)  # (the distance at the unscaled density)
            # an interval's weight from a solution only: a new epoch's IMM guess is not one (its residual would
            # loosen the interval, and a loosened interval can stay at the t's looser fixed point)
            scale[:solved] = scales_of_distances(d2, p, self._motion_dof, scale[:solved])
        level = np.rint(np.log2(scale) * SCALE_GRID).astype(np.int64)
        changed = np.flatnonzero(level != self.interval_level)
        if not len(changed):
            return
        # the new classes, one table lookup per distinct (mode, step, level) of the intervals that moved
        keys = np.rec.fromarrays([self.interval_mode[changed], np.round(self.interval_step[changed], 12),
                                  level[changed]])
        distinct, inverse = np.unique(keys, return_inverse=True)
        classes = np.array([self.tables.classify(self._mode_names[int(m)], float(dt), int(lv))
                            for m, dt, lv in distinct.tolist()], np.int64)
        self.klass[changed] = classes[inverse.ravel()]
        self.interval_level = level
        self._last = None
        if len(self.tables.steps) > 4096:
            self.klass = self.tables.compact(self.klass)[self.klass]

    def _motion_buffers(self, n: int):
        """``(r, jk, jn)`` of ``n`` intervals for :func:`_evaluate_motion`: views into buffers kept from update to
        update (as :meth:`_workspace`, first touches of new memory are slow)."""
        buffers = getattr(self, "_motion_scratch", None)
        if buffers is None or len(buffers[0]) < n:
            size = max(n, int(1.25 * (len(buffers[0]) if buffers is not None else 0)), 64)
            buffers = (np.empty((size, DIMENSION)), np.empty((size, DIMENSION, DIMENSION)),
                       np.empty((size, DIMENSION, DIMENSION)))
            self._motion_scratch = buffers
        return tuple(b[:n] for b in buffers)

    def _mode_code(self, mode: str) -> int:
        if mode not in self._mode_names:
            self._mode_names.append(mode)
        return self._mode_names.index(mode)

    # ------------------------------------------------------------------ leaving

    def leave(self, count: int, marginalize: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The ``count`` oldest epochs: their current states and marginal position covariances (from the last
        factorisation); with ``marginalize`` they are eliminated into the marginal prior (module docstring)."""
        if count <= 0:
            return np.zeros((0, DIMENSION)), np.zeros((0, 3, 3))
        if self._last is None:
            self.update()
        system, y, lin_states, lin_border, _ = self._last
        n = len(lin_states)
        if count > n:
            raise ValueError(f"cannot remove {count} of {n} epochs")
        prior = self._marginal_prior(count, system, y, lin_states, lin_border) if marginalize and count < n else None
        if prior is not None and self._expected_whitening is not None:
            # Student-t readings: the prior's curvature at their expected information, its gradient the t's
            # (the solve's): the epochs after it get the batch smoother's marginals, not the weights' information
            curvature = self._marginal_prior(count, self._marginal_system()[0], y, lin_states, lin_border,
                                             expected=True)[0]
            prior = (curvature,) + prior[1:]
        border_covariance = self.border_covariance()
        system = self._marginal_system()[0]
        chain = np.empty((count, len(_POSITION), len(_POSITION)))
        _leaving_marginals(system.chain_diagonal, system.chain_next, system.chain_border, border_covariance, count,
                           _POSITION, chain)
        self._border_covariance = border_covariance
        states = self.states[:count].copy()
        self._drop(count)
        if marginalize:
            self.marginal = prior
        self._last = None
        return states, chain[:count]

    def _marginal_prior(self, m, system, y, lin_states, lin_border, expected: bool = False):
        """The marginal prior on ``[epoch m, border]`` from ``system`` (module docstring); ``expected``: the leaving
        readings at the Student-t's expected information (``system`` then :meth:`_marginal_system`'s)."""
        nb, dim = self.nb, DIMENSION
        whiten, robust_code, robust_k = self._reading_weights(expected)
        Y, L_next = system.chain_border, system.chain_next  # Y_k and M_k of the chain's factorisation
        M, Yl, yl = L_next[m - 1], Y[m - 1], y[m - 1]
        # the leaving epochs' readings' border blocks, and the previous prior's, at the factorisation's point
        C = np.zeros((nb, nb))
        gb = np.zeros(nb)
        stop = int(np.searchsorted(self.row_epoch, self.first + m))
        if nb and stop:
            rot, trans, lat, off = self._group_values(lin_border)
            groups = self.row_group[:stop]
            D0, B0, g0 = np.zeros((m, dim, dim)), np.zeros((m, dim, nb)), np.zeros((m, dim))
            for gi in np.unique(groups).tolist():
                sel = np.flatnonzero(groups == gi)
                _accumulate_readings(self._kinds[gi], True, np.ascontiguousarray(self.row_epoch[sel] - self.first),
                                     lin_states, np.ascontiguousarray(self.row_ideal[sel]),
                                     np.ascontiguousarray(self.row_present[sel]), np.ascontiguousarray(whiten[sel]),
                                     rot[gi], trans[gi], lat[gi], off[gi], self._cols[gi], robust_code, robust_k,
                                     True, D0, B0, g0, C, gb)
        if self.marginal is not None and nb:
            H, g_old, x_lin, b_lin = self.marginal
            dz = np.concatenate([lin_states[0] - x_lin, self._border_vector(b_lin, lin_border)])
            grad = g_old + H @ dz
            C += H[dim:, dim:]
            gb += grad[dim:]
        # the interval m-1 -> m on x_m
        is_ct, rows_k, rows_next, _, _, _, steps = self.tables.arrays()
        r, jk, jn = np.empty((1, dim)), np.empty((1, dim, dim)), np.empty((1, dim, dim))
        _evaluate_motion(np.ascontiguousarray(lin_states[m - 1:m + 1]), self.klass[m - 1:m], is_ct, rows_k, rows_next,
                         steps, *_CT_INDEX, r, jk, jn)
        H = np.zeros((dim + nb, dim + nb))
        grad = np.zeros(dim + nb)
        H[:dim, :dim] = jn[0].T @ jn[0] - M @ M.T
        grad[:dim] = jn[0].T @ r[0] + M @ yl
        if nb:
            Ys = Y[:m]
            cross = -M @ Yl
            H[:dim, dim:] = cross
            H[dim:, :dim] = cross.T
            gram, rhs = np.zeros((nb, nb)), np.zeros(nb)
            _gram(Ys, y, m, gram, rhs)  # (a compiled loop: a BLAS call this size starts OpenBLAS' spinning threads)
            H[dim:, dim:] = C - gram
            grad[dim:] = gb + rhs
        return 0.5 * (H + H.T), grad, lin_states[m].copy(), gtsam.Values(lin_border)

    def _drop(self, count: int) -> None:
        self.first += count
        self._solved = max(0, self._solved - count)
        self.states = self.states[count:]
        self.klass = self.klass[count:] if len(self.klass) >= count else self.klass[:0]
        self.interval_mode = self.interval_mode[count:]
        self.interval_step = self.interval_step[count:]
        self.interval_level = self.interval_level[count:]
        self.interval_base = self.interval_base[count:]
        stop = int(np.searchsorted(self.row_epoch, self.first))
        self.row_epoch, self.row_group = self.row_epoch[stop:], self.row_group[stop:]
        self.row_ideal, self.row_present, self.row_whiten = self.row_ideal[stop:], self.row_present[stop:], \
            self.row_whiten[stop:]
        if self.first > 0:
            self.first_prior = None

    # ------------------------------------------------------------------ the unknowns

    def border_covariance(self) -> np.ndarray:
        """The unknowns' joint covariance (tangent, the border's order) from the last factorisation."""
        if self._last is None:
            if not self.size:
                return getattr(self, "_border_covariance", np.zeros((self.nb, self.nb)))
            self.update()
        if not self.nb:
            return np.zeros((0, 0))
        system, lam = self._marginal_system()
        schur = system.border + lam * np.eye(self.nb) - system.chain_schur
        return _border_inverse(0.5 * (schur + schur.T))  # (as ArrowSystem.marginals)

    def _marginal_system(self) -> tuple[ArrowSystem, float]:
        """``(system, lambda)``: the last factorisation's, or for Student-t readings the same window factorised at
        their expected information (one more pass, kept until the next update: the marginals' system, as
        ``smooth``'s; the marginal prior keeps the solve's factorisation, the eliminated epochs' weights at the t's
        solution).  A pivot that fails there is retried with more damping (and, if every damping fails, the
        solve's system is taken: its marginals at the weights' information)."""
        system, _, states, border, lam = self._last
        if self._expected_whitening is None:
            return system, lam
        cached = getattr(self, "_expected", None)
        if cached is not None and cached[0] is self._last:
            return cached[1]
        current = self.states, self.border
        self.states, self.border = states, border  # (the factorisation's point)
        found = (system, lam)
        try:
            for damping in (lam,) + tuple(d for d in _DAMPING if d > lam):
                try:
                    found = (self._solve_once(damping, expected=True), damping)
                    break
                except NotPositiveDefinite:
                    self._flip = 1 - self._flip  # (the next try writes where this one did, not into the last's)
        finally:
            self.states, self.border = current
        self._expected = (self._last, found)
        return found

    def estimates(self) -> gtsam.Values:
        return gtsam.Values(self.border)

    def joint(self, keys) -> JointCovariance:
        keys = tuple(int(k) for k in keys)
        covariance = self.border_covariance()
        index = np.concatenate([np.arange(self.border_offsets[k], self.border_offsets[k] + d)
                                for k in keys for d in [self.border_dims[self.border_keys.index(k)]]])
        slices, start = {}, 0
        for k in keys:
            d = self.border_dims[self.border_keys.index(k)]
            slices[k] = slice(start, start + d)
            start += d
        return JointCovariance(keys, covariance[np.ix_(index, index)], slices)

    def unsettled(self) -> list[int]:
        """As :meth:`.smoother.LagSmoother.unsettled`, from the window's last factorisation."""
        covariance = None
        out = []
        for key, dim in zip(self.border_keys, self.border_dims):
            limit = SETTLED_SIGMA.get(chr(gtsam.Symbol(key).chr()))
            if limit is None:
                continue
            if covariance is None:
                covariance = self.border_covariance()
            start = self.border_offsets[key]
            if float(np.max(np.diag(covariance)[start:start + dim])) > limit**2:
                out.append(key)
        return out

    def needs_rebuild(self, beyond_sigma: bool = False) -> bool:
        """Never: every factor of the window is relinearised at every update (only the marginal prior is frozen,
        and no rebuild could relinearise it either)."""
        return False

    def rebuild(self) -> None:
        self.rebuilds += 1

    def use_qr(self) -> None:
        pass
