"""The fixed-lag smoother: a window of epoch states over ISAM2, instrument unknowns kept for good.

(Since the batched engine, the replay's default window is :mod:`.batched_window`, which solves the whole
window again at every update; this one remains for what that one does not support -- static points,
Leica-corrected and gimbal-mirror trackers -- and as ``ReplayOptions(engine="isam2")``.  What follows is
the choice as it was made before the batched engine existed.)

Why ISAM2 driven from here and not ``gtsam.IncrementalFixedLagSmoother`` (IFLS) nor our Python
Levenberg-Marquardt over the window: the work per update, with each solver's linearization point held
as ``shared/notes/gtsam-python.md`` section 1 says (without it every callback copies the window).  Our
LM would relinearise the whole window at every update (a Python callback per factor, at least two
linearisations per solve) and marginalise by a Schur complement besides: O(window) Python work per
update before any elimination.  IFLS re-eliminates every clique between the marginalised states and the
root at every update (it constrains them first and marks them for re-elimination so that they become
leaves): O(window) per update.  Here the Bayes tree is kept in time order instead, so the oldest epochs
always are its leaves and ``ISAM2.marginalizeLeaves`` removes them without re-elimination.
``python -m bench replay`` measures this window against IFLS fed the same factors, with the same replay
around them (``docs/benchmarks.md``; the figures that chose it: ``docs/history.md``).


* **Ordering** (``constrainedKeys``): each update's new states get one constraint group each, in
  time order, after the window's newest states that may be relinearised (also one group each, and
  re-eliminated with ``extraReelimKeys``), and the persistent variables (tracker poses, latencies,
  offsets, alignment, planes, static points) one last group.  CCOLAMD needs every group number below
  the number of re-eliminated variables (a larger one corrupts memory): the numbering here stays below
  it by construction (:meth:`LagSmoother._plan`).  The two newest states share the root clique: both
  are always ordered (``recent >= 2``), or ISAM2 may swap them and a later marginalisation fails.
* **Relinearisation**: ISAM2's own (threshold ``relinearize_threshold`` on the delta), allowed only for
  the states the caller names (the replay: the previous batch's) and kept from the others by
  ``noRelinKeys``, so that it never pulls older, unordered states into a re-elimination.  The
  persistent variables are never relinearised by ISAM2 (each relinearisation would re-eliminate the
  whole window; after the first marginalisation ISAM2 holds them fixed anyway): :meth:`LagSmoother.rebuild`
  relinearises everything (a new ISAM2 from the current factors, marginal ones included, at the current
  estimate) when a persistent variable has moved from its linearisation point by more than
  :data:`REBUILD_DELTA` (the replay checks once per second of log time).
* **Factorisation**: Cholesky (GTSAM's default) where it holds, QR otherwise: Cholesky squares the
  condition number, and unknown tracker poses or stiff sub-millisecond motion factors take it past double
  precision (the replay chooses, :mod:`lt_graph.replay.run`).  If Cholesky still meets an indeterminate
  system, :meth:`LagSmoother.update` restarts the solver in QR from the factors at the linearisation point
  (ISAM2 throws after taking the new factors and variables, in the elimination).
* **Held linearization point**: ``lp = isam.getLinearizationPoint()`` is taken right after each ISAM2 is
  made and kept alive with it (:attr:`LagSmoother.linearization_point`).
* **Estimates**: full back-substitution at every update (wildfire threshold 0, so the oldest epochs'
  deltas are current when they leave); an epoch's value is ``calculateEstimateVector(key)``, its
  covariance ``marginalCovariance(key)`` (the first query of an update walks the tree from the root,
  in time linear in the window; the next ones reuse its cached separator marginals, a constant each).
* ``findUnusedFactorSlots``: removed factors' slots are reused, so memory stays flat.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, replace

import gtsam
import numpy as np

from ..graph.build import STATE_MODEL
from ..graph.marginals import JointCovariance
from ..models.motion import MODELS

__all__ = ["REBUILD_DELTA", "SETTLED_SIGMA", "LagSmoother", "SmootherSettings"]

_POSITION = np.asarray(MODELS[STATE_MODEL].position_index)
_POSITION_BLOCK = np.ix_(_POSITION, _POSITION)

#: tangent-space change of a persistent variable (by symbol) since its linearisation that asks for a rebuild.
#: The factors marginalised meanwhile keep the Jacobians of the old point, so the rotations' threshold is set by
#: what the estimates show on ``datasets/twotrackers`` (T2's pose estimated online, lag 0.5 s): at 3e-5 rad T2's
#: pose ends within a few sigma of its truth, at ten times that several times further off, and the few extra
#: rebuilds cost little (figures: docs/history.md).  (A pose's tangent holds its rotation in rad and its
#: translation in m: either may trigger.)  Translations,
#: offsets and latencies enter the readings (nearly) linearly: their limits are loose.
REBUILD_DELTA = {"T": 3e-5, "a": 3e-5, "g": 3e-5, "n": 3e-5, "p": 1e-4, "l": 1e-3, "o": 1e-2}

#: marginal sigma (largest tangent component, by symbol) below which a persistent variable counts as settled
#: (:meth:`LagSmoother.settled`): a third of its rebuild threshold, so that once the replay starts to
#: marginalise, every factor it marginalises is linearised within about ``REBUILD_DELTA`` of the final estimate.
#: Only the kinds whose readings are curved in them (rotations: a pose, alignment or mirror parameters, a plane
#: normal); translations, latencies and offsets enter (nearly) linearly.
SETTLED_SIGMA = {symbol: REBUILD_DELTA[symbol] / 3.0 for symbol in ("T", "a", "g", "n")}


@dataclass(frozen=True)
class SmootherSettings:
    #: on a state's delta (SI): one number for every component, or (position, velocity, acceleration, turn rate)
    relinearize_threshold: float | tuple[float, float, float, float] = 1e-3
    relinearize_skip: int = 1
    recent: int = 100  # newest old states re-ordered (and relinearisable) at each update, >= 2

    def __post_init__(self):
        if self.recent < 2:  # the root clique holds the two newest states: both must be ordered
            raise ValueError(f"recent must be >= 2, got {self.recent}")
    factorization: str = "CHOLESKY"


class LagSmoother:
    """States in a time-ordered window, persistent variables for good (module docstring)."""

    def __init__(self, settings: SmootherSettings | None = None):
        self.settings = settings or SmootherSettings()
        self.states: deque[int] = deque()  # keys of the window's states, oldest first
        self.persistent: list[int] = []
        self.updates = self.rebuilds = self.relinearized = self.recoveries = 0
        self._new_isam()

    def _params(self) -> gtsam.ISAM2Params:
        s = self.settings
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(_thresholds(s.relinearize_threshold))
        params.relinearizeSkip = s.relinearize_skip
        params.findUnusedFactorSlots = True
        params.setFactorization(s.factorization)
        params.setOptimizationParams(gtsam.ISAM2GaussNewtonParams(0.0))
        return params

    def _new_isam(self) -> None:
        self.isam = gtsam.ISAM2(self._params())
        #: held for the solver's life: callbacks then get this Values, not a copy (notes section 1)
        self.linearization_point = self.isam.getLinearizationPoint()

    @property
    def size(self) -> int:
        return len(self.states)

    # ------------------------------------------------------------------ update

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, new_states: Sequence[int],
               new_persistent: Sequence[int] = (), relinearizable: Sequence[int] | None = None) -> None:
        """Add factors and variables: ``new_states`` (time order, after the window's) and ``new_persistent``.

        ``relinearizable``: the window's states ISAM2 may relinearise in this update (None: the newest
        ``settings.recent - 1``); the others keep their linearisation point.
        """
        groups, no_relin, extra = self._plan(list(new_states), list(new_persistent), relinearizable)
        self.states.extend(int(k) for k in new_states)
        self.persistent.extend(int(k) for k in new_persistent)
        self.updates += 1
        try:
            result = self.isam.update(graph, values, [], groups, no_relin, extra, False)
        except RuntimeError as error:
            if "ndetermin" not in str(error) or self.settings.factorization == "QR":
                raise
            self._recover()
            return
        self.relinearized += result.getVariablesRelinearized()

    def _recover(self) -> None:
        """After Cholesky met an indeterminate system: QR from now on, from the factors at the linearization point.

        ISAM2 throws in the elimination, after it has taken the new factors and variables: its factors and its
        linearization point are whole, its Bayes tree and deltas are not.  The new ISAM2 solves from that point.
        """
        self.settings = replace(self.settings, factorization="QR")
        self._restart(gtsam.Values(self.linearization_point))
        self.recoveries += 1

    def _span(self, relinearizable: Sequence[int] | None) -> tuple[int, set[int]]:
        """How many of the newest window states are ordered, and the relinearisable ones (all among them)."""
        old = self.states
        n = len(old)
        if relinearizable is None:
            recent = min(self.settings.recent, n)
            return recent, {old[i] for i in range(n - max(recent - 1, 0), n)}
        allowed = {int(k) for k in relinearizable}
        oldest, remaining, i = n, len(allowed), n - 1
        while i >= 0 and remaining:  # they are among the newest: scan back until all are found
            if old[i] in allowed:
                oldest, remaining = i, remaining - 1
            i -= 1
        recent = min(n, max(2, n - oldest + 1))  # the oldest one's older neighbour is ordered too
        return recent, allowed & {old[j] for j in range(n - recent, n)}

    def _plan(self, new_states: list[int], new_persistent: list[int], relinearizable: Sequence[int] | None):
        """Constraint groups, keys held at their linearization point, keys re-eliminated (module docstring).

        Re-eliminated for sure: the ``extra`` keys (``recent`` or ``recent + 1`` old states), the new states, and
        (when any is touched) the persistent ones: at least ``len(extra) + len(new)`` variables, so group numbers
        up to ``len(extra) + len(new) - 1`` are valid, and the persistent group ``len(extra) + len(new)`` only
        exists when a persistent variable is in the re-elimination.  A relinearised state pulls its neighbours
        into the re-elimination: the ordered ones reach one state past the oldest relinearisable one.
        """
        old = self.states
        recent, allowed = self._span(relinearizable)
        ordered = [old[i] for i in range(len(old) - recent, len(old))]
        below = len(old) - recent - 1  # the state just older than the ordered ones (group 0), if any
        extra = gtsam.KeyList()
        groups = gtsam.KeyGroupMap()
        first = 0
        if below >= 0:
            extra.push_back(old[below])
            first = 1
        for i, key in enumerate(ordered):
            extra.push_back(key)
            groups.insert2(key, first + i)
        first += recent
        for i, key in enumerate(new_states):
            groups.insert2(int(key), first + i)
        last = first + len(new_states)
        for key in self.persistent + new_persistent:
            groups.insert2(int(key), last)
        no_relin = gtsam.KeyList()
        for key in old:
            if key not in allowed:
                no_relin.push_back(key)
        for key in self.persistent:
            no_relin.push_back(key)
        return groups, no_relin, extra

    # ------------------------------------------------------------------ queries

    def estimate(self, key: int) -> np.ndarray:
        return np.asarray(self.isam.calculateEstimateVector(int(key)), float)

    def position_covariance(self, key: int) -> np.ndarray:
        """The 3x3 marginal covariance of a state's position."""
        return np.asarray(self.isam.marginalCovariance(int(key)), float)[_POSITION_BLOCK]

    def estimates(self) -> gtsam.Values:
        return self.isam.calculateEstimate()

    def joint(self, keys: Sequence[int]) -> JointCovariance:
        """Joint marginal covariance of persistent ``keys`` (for :func:`lt_graph.graph.naming.named_parameters`)."""
        keys = tuple(int(k) for k in keys)
        joint = self.isam.jointMarginalCovariance(list(keys))
        dims = [int(joint.at(k, k).shape[0]) for k in keys]
        offsets = np.concatenate([[0], np.cumsum(dims)]).astype(int)
        slices = {k: slice(int(offsets[i]), int(offsets[i + 1])) for i, k in enumerate(keys)}
        matrix = np.empty((offsets[-1], offsets[-1]))
        for a in keys:
            for b in keys:
                matrix[slices[a], slices[b]] = joint.at(a, b)
        return JointCovariance(keys, matrix, slices)

    # ------------------------------------------------------------------ leaving, rebuilding

    def marginalize(self, count: int) -> None:
        """Marginalise the ``count`` oldest states (they are leaves of the time-ordered tree)."""
        if count <= 0:
            return
        leaving = [self.states.popleft() for _ in range(count)]
        self.isam.marginalizeLeaves(_key_list(leaving))

    def needs_rebuild(self, beyond_sigma: bool = False) -> bool:
        """True when a persistent variable has moved from its linearisation point by more than ``REBUILD_DELTA``
        (``beyond_sigma``: and by more than its own marginal sigma, the replay's warm-up: while nothing leaves
        the window a move within the variable's uncertainty is relinearised later at no loss)."""
        if not self.persistent:
            return False
        delta = self.isam.getDelta()
        for key in self.persistent:
            limit = REBUILD_DELTA.get(chr(gtsam.Symbol(key).chr()))
            if limit is None or not delta.exists(key):
                continue
            step = np.abs(np.asarray(delta.at(key), float))
            if float(step.max()) <= limit:
                continue
            if not beyond_sigma or np.any(step > np.sqrt(np.diag(self.isam.marginalCovariance(key)))):
                return True
        return False

    def unsettled(self) -> list[int]:
        """The persistent variables of a kind in :data:`SETTLED_SIGMA` whose marginal sigma is above it (one
        marginal query each: a walk of the Bayes tree from the root, linear in the window)."""
        out = []
        for key in self.persistent:
            limit = SETTLED_SIGMA.get(chr(gtsam.Symbol(key).chr()))
            if limit is not None and float(np.max(np.diag(self.isam.marginalCovariance(key)))) > limit**2:
                out.append(key)
        return out

    def use_qr(self) -> None:
        """Factorise by QR from now on (a rebuild): Cholesky squares the condition number of the normal
        equations, and stiff motion factors (a CV model of a tiny noise density over sub-millisecond steps, as
        two asynchronous trackers' interleaved stamps give) push it past double precision."""
        if self.settings.factorization != "QR":
            self.settings = replace(self.settings, factorization="QR")
            self.rebuild()

    def rebuild(self) -> None:
        """A new ISAM2 with the same factors (marginal ones included), relinearised at the current estimate."""
        self._restart(self.isam.calculateEstimate() if not self.isam.empty() else gtsam.Values())
        self.rebuilds += 1

    def _restart(self, values: gtsam.Values) -> None:
        old = self.isam.getFactorsUnsafe()
        graph = gtsam.NonlinearFactorGraph()
        for i in range(old.size()):
            factor = old.at(i)
            if factor is not None:
                graph.add(factor)
        groups = gtsam.KeyGroupMap()
        for i, key in enumerate(self.states):
            groups.insert2(int(key), i)
        for key in self.persistent:
            groups.insert2(int(key), len(self.states))
        self._new_isam()
        try:
            self.isam.update(graph, values, [], groups, None, None, False)
        except RuntimeError as error:  # Cholesky, indeterminate: the same in QR (graph and values are ours)
            if "ndetermin" not in str(error) or self.settings.factorization == "QR":
                raise
            self.settings = replace(self.settings, factorization="QR")
            self._new_isam()
            self.isam.update(graph, values, [], groups, None, None, False)
            self.recoveries += 1


def _key_list(keys) -> gtsam.KeyList:
    out = gtsam.KeyList()
    for key in keys:
        out.push_back(int(key))
    return out


#: dimension of each persistent kind of variable (relinearisation thresholds; they are never relinearised here)
_DIMENSIONS = {"T": 6, "l": 1, "o": 1, "a": 18, "g": 9, "n": 3, "p": 3}


def _thresholds(threshold):
    """ISAM2's relinearisation threshold: a number, or a map by symbol with the state's per-component values."""
    if np.ndim(threshold) == 0:
        return float(threshold)
    position, velocity, acceleration, turn = (float(t) for t in threshold)
    layout = MODELS[STATE_MODEL]
    state = np.empty(layout.dimension)
    state[np.asarray(layout.position_index)] = position
    state[np.asarray(layout.velocity_index)] = velocity
    state[np.asarray(layout.acceleration_index)] = acceleration
    state[layout.turn_rate_index] = turn
    out = gtsam.ISAM2ThresholdMap()
    out.insert(("x", state))
    for symbol, dim in _DIMENSIONS.items():
        out.insert((symbol, np.full(dim, np.inf)))
    return out
