"""The joint batch smoother: the 4D path and every unknown instrument quantity in one graph.

Steps of :func:`smooth`:

1. **Initial values** from the IMM front end (:func:`lt_graph.imm.run_filter`, method
   ``imm``): positions and velocities at every epoch, accelerations from the filter's
   velocities, turn rates by Ulrich eq. (26), and the scene's values for the
   instrument unknowns; static points from their readings.
2. **Modes** of the intervals (the motion factor each interval gets, see
   :mod:`factors.switching`), by one of two strategies:

   * ``imm``: the IMM's most probable model at the interval's end;
   * ``viterbi`` (default): the ``imm`` solution, then the modes re-estimated from
     the smoothed states: each interval's negative log-likelihood under every
     mode's factor (whitened error plus ``1/2 log det 2 pi Q``), the scene's Markov
     chain as transition cost, the most probable sequence by the Viterbi
     algorithm, and the graph solved again with it (``passes`` times).

   ``viterbi`` is the default, for the honesty of the stated uncertainty: the IMM's mode changes
   (eq. 13-15) lag the true ones, and with the ``imm`` modes a tracker's latency absorbs that lag
   (a biased latency, a path sigma too small for its error); modes re-estimated from the smoothed
   states follow the true changes more closely, so the smoother's ANEES over Monte Carlo seeds
   (``scripts/smoother_montecarlo.py``) and its latency errors come nearer their chi-square
   expectations, at the cost of ``passes`` further solves.  Both strategies give about the same
   RMSE.  Figures: ``docs/history.md``.

   With ``gap_epoch_s`` (beam breaks) an interval between stamps longer than
   that gets epochs without readings (:func:`lt_graph.graph.build.fill_gaps`): their initial
   states lie on the chord between the observed epochs around them (:func:`bridge_gaps`) and
   every interval touching them is CA, in both strategies (:func:`gap_modes`).

   Either strategy's CV intervals within ``manoeuvre_margin_s`` (20 ms) of a CA or CT stretch take
   that stretch's mode (:func:`widen_manoeuvres`): both place a mode change a few epochs late or early
   (a commanded acceleration step is only a few um of path in its first milliseconds), and CV's
   density (1e-4) then holds the path to a constant velocity while it already accelerates, with a
   sigma far below the error: the NEES peaks at the motion onset and at the mode changes.  The
   margin gives the stretch's mode to those few epochs; where the path does not yet accelerate, a CA
   factor over a few epochs only widens their sigma a little.  Figures: ``docs/history.md``.

3. **Solve** with the Python-driven Levenberg-Marquardt of :mod:`lt_graph.graph.solver`.
4. **Marginals**: the 3x3 position covariance of every epoch and the joint
   covariance of the unknowns (:mod:`lt_graph.graph.marginals`), named as in the
   scene (:mod:`lt_graph.graph.naming`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numba import njit

from factors.switching import interval_costs

from ..io.log import Log
from ..io.parameters import ParameterSet
from ..io.path import PathEstimate
from ..io.scene import Scene
from ..models.motion import MODELS, turn_rate_from_kinematics
from ..progress import stage
from .build import MotionSettings, ModelGraph, build, epochs_of, gimbal_noise_varies, with_modes
from .determinacy import apply_observability
from .model_observability import observability_of
from .observability import Observability
from .marginals import Marginals
from .naming import named_covariance, named_parameters, named_transform
from .solver import SolverParams, SolverResult, optimize
from .initial_points import initial_points
from .stack import with_large_stack

MODE_NAMES = ("cv", "ca", "ct")
STRATEGIES = ("imm", "viterbi")
ENGINES = ("batched", "gtsam")


def batch_supported(log: Log, scene: Scene) -> bool:
    """Whether the batched engine evaluates every reading of ``log``: all its trackers spherical or Cartesian
    (Leica-corrected and gimbal-mirror readings, whose noise may follow the estimate, go through GTSAM)."""
    from ..models.readings import instrument_of
    from .batched import batched_kinds

    return all(type(instrument_of(scene.tracker(t))) in batched_kinds() for t in log.tracker_ids)


@dataclass(frozen=True)
class SmootherOptions:
    strategy: str = "viterbi"
    passes: int = 2  # Viterbi re-estimations after the IMM-moded solve
    robust: str | None = None  # "huber" | "cauchy"
    robust_k: float | None = None
    psd: dict | None = None  # overrides of the scene's [motion] psd
    # floor of CA's (and so CT's) jerk density in the smoother [m^2/s^5].  A commanded acceleration starts and
    # stops within a millisecond; a white-jerk model with the filter's tuning (10 on the cube) resists such a
    # step over tens of epochs and biases the corners.  40 keeps every corner of datasets/cube within the
    # 3-sigma overshoot bound (lt_graph.imm.metrics.corner_overshoot_sigmas) at a small cost in RMSE, still
    # well below the IMM's (figures: docs/history.md).
    jerk_psd_floor: float = 40.0
    turn_rate_psd: float = 25.0
    sigma_idle: float = 1.0
    sigma_switch: float = 5.0
    # a target standing still: intervals of a run at least rest_dwell_s long whose smoothed speed stays below
    # rest_speed_m_s get the "rest" mode (CV's kinematics, density psd["rest"], by default rest_psd_scale of CV's);
    # None: no rest mode
    rest_speed_m_s: float | None = None
    rest_dwell_s: float = 0.2
    rest_psd_scale: float = 1e-4
    max_iterations: int = 30
    gap_epoch_s: float | None = None  # epochs (path rows) at most this far apart inside longer gaps
    # epochs at these times too, read or not (held-out readings' times, lt_graph.graph.validation): the motion
    # model treats them as observed epochs (their intervals keep their modes, unlike a beam break's)
    extra_epoch_times: np.ndarray | None = None
    # the reading noise and motion densities to smooth with (lt_graph.models.noise.NoiseModel, as
    # lt_graph.graph.noise_estimation estimates it) instead of the scene's sigmas, psd and the jerk floor
    noise: object = None
    manoeuvre_margin_s: float = 0.02  # CV intervals this close to a CA / CT stretch take its mode (docstring)
    marginals: bool = True
    # keep every epoch's position covariance with the named unknowns (SmootherResult.position_named_covariance):
    # (n_epochs, 3, unknowns) floats; the batched engine from its elimination, the GTSAM engine by one joint
    # marginal per epoch; not the segmented solve
    position_border_covariance: bool = False
    progress: bool = True
    # "batched": the graph evaluated in batches and solved by its arrow structure (lt_graph.graph.batched, .arrow),
    # for logs whose trackers are all spherical or Cartesian; "gtsam": the GTSAM factor graph itself (every model)
    engine: str = "batched"
    # the batched engine's solve over this many segments of the chain (lt_graph.graph.segments), in this
    # process or, with ``scheduler`` (a dask.distributed address, or a Client), on a cluster
    segments: int | None = None
    scheduler: object = None


@dataclass(eq=False)
class SmootherResult:
    path: PathEstimate | None
    parameters: ParameterSet
    model: ModelGraph
    values_source: object  # the solution: a gtsam.Values, or a callable that makes it (see ``values``)
    filter_path: PathEstimate | None
    whitened: np.ndarray  # (n_readings, 3) whitened residuals, NaN for absent components
    covariance_names: list[str] = field(default_factory=list)  # named components of the unknowns
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  # their joint covariance
    solves: list[SolverResult] = field(default_factory=list)
    seconds: dict = field(default_factory=dict)
    observability: Observability | None = None  # of the unknowns at the solution (None without unknowns)
    warnings: list[str] = field(default_factory=list)  # what the data do not determine
    # with SmootherOptions.position_border_covariance: every epoch's position covariance with the named unknowns
    # (n_epochs, 3, len(covariance_names)), for conditional_consistency or a user's own error propagation
    position_named_covariance: np.ndarray | None = None

    @property
    def values(self) -> gtsam.Values:
        """Every variable of the solution (made on first use by the batched engine: one insert per epoch)."""
        if callable(self.values_source):
            self.values_source = self.values_source()
        return self.values_source


def _say(options: SmootherOptions, message: str) -> None:
    if options.progress:
        stage(message)


def initial_states(times: np.ndarray, filtered: PathEstimate) -> np.ndarray:
    """Epoch states (n, 10) in the common layout from a filtered path, interpolated at ``times``."""
    t, keep = np.unique(filtered.time_s[::-1], return_index=True)  # the last row of repeated stamps
    keep = len(filtered.time_s) - 1 - keep
    position = np.column_stack([np.interp(times, t, filtered.position_m[keep, i]) for i in range(3)])
    velocity = np.column_stack([np.interp(times, t, filtered.velocity_m_s[keep, i]) for i in range(3)])
    velocity = np.nan_to_num(velocity)
    if len(times) > 2:
        acceleration = np.gradient(velocity, times, axis=0)
        width = min(21, len(times))
        kernel = np.ones(width) / width
        acceleration = np.column_stack([np.convolve(acceleration[:, i], kernel, mode="same") for i in range(3)])
    else:
        acceleration = np.zeros_like(velocity)
    omega = np.clip(turn_rate_from_kinematics(velocity, acceleration), 0.0, 10.0)
    model = MODELS["ct"]
    states = np.zeros((len(times), model.dimension))
    states[:, model.position_index] = position
    states[:, model.velocity_index] = velocity
    states[:, model.acceleration_index] = acceleration
    states[:, model.turn_rate_index] = omega
    return states


def observed_epochs(log: Log, gap_epoch_s: float | None, extra_times: np.ndarray | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The epochs (:func:`~lt_graph.graph.build.epochs_of`) and which of them have readings (or are one of
    ``extra_times``: held out, not blind)."""
    times, epoch = epochs_of(log, gap_epoch_s, extra_times)
    observed = np.zeros(len(times), bool)
    observed[epoch[epoch >= 0]] = True
    if extra_times is not None and len(extra_times):
        observed[np.searchsorted(times, np.asarray(extra_times, float))] = True
    return times, observed


def gap_modes(modes: list[str], observed: np.ndarray, models) -> list[str]:
    """``modes`` with every interval that touches an epoch without readings set to CA (CV without CA).

    Inside a beam break nothing tells the modes apart; the most permissive linear model
    keeps the bridge convex and its sigma honest.  CT would not: its turn rate is free there
    and its factor nonlinear, so a long bridge can diverge (speeds and sigmas far beyond the
    target's).  CV would not either: its small density holds a long bridge to a straight line
    with a sigma far below its error when the target turns a corner inside the gap.  CA's
    white jerk lets the bridge bend with a sigma that grows with the gap.  Figures:
    ``docs/history.md``.
    """
    fill = "ca" if "ca" in models else "cv" if "cv" in models else None
    if fill is None:
        return list(modes)
    blind = ~observed[:-1] | ~observed[1:]
    return [fill if b else m for m, b in zip(modes, blind)]


def widen_manoeuvres(modes: list[str], times: np.ndarray, margin_s: float) -> list[str]:
    """``modes`` (one per interval between ``times``) with every CV interval that starts within ``margin_s``
    after a CA / CT stretch ends, or ends within ``margin_s`` before one starts, in that stretch's mode (the
    nearer one's if both; module docstring, step 2).  Other modes (None, 'switch' labels) are kept."""
    out = list(modes)
    n = len(out)
    if margin_s <= 0.0 or n < 2:
        return out
    times = np.asarray(times, float)
    moving = np.array([m in ("ca", "ct") for m in modes], bool)
    idle = np.array([m == "cv" for m in modes], bool)
    if not (moving.any() and idle.any()):
        return out
    index = np.arange(n)
    before = np.maximum.accumulate(np.where(moving, index, -1))  # the latest moving interval <= i
    after = np.minimum.accumulate(np.where(moving, index, n)[::-1])[::-1]  # the first one >= i
    since = np.where(before >= 0, times[:n] - times[before + 1], np.inf)  # from the end of the stretch before
    until = np.where(after < n, times[after] - times[1:], np.inf)  # to the start of the stretch after
    for i in np.flatnonzero(idle & (np.minimum(since, until) < margin_s)):
        out[i] = modes[before[i]] if since[i] <= until[i] else modes[after[i]]
    return out


def bridge_gaps(times: np.ndarray, states: np.ndarray, observed: np.ndarray) -> np.ndarray:
    """Initial states of epochs without readings: on the chord between the observed epochs around them.

    The filter's path says nothing useful inside a beam break (it predicts, then its first
    update after a long one can land far off): the positions are interpolated linearly
    between the bracketing observed epochs, the velocity is the chord's, acceleration and
    turn rate zero (the CT factor is nonlinear in them: from the filter's values inside a
    long gap Levenberg-Marquardt can settle in a spurious minimum with absurd speeds and turn
    rates; figures: ``docs/history.md``).
    """
    out = states.copy()
    layout = MODELS["ct"]
    known = np.flatnonzero(observed)
    gaps = np.flatnonzero(~observed)
    if not len(gaps) or len(known) < 1:
        return out
    after = np.clip(np.searchsorted(known, gaps), 1, len(known) - 1)
    left, right = known[after - 1], known[after]
    span = np.where(right > left, times[right] - times[left], 1.0)
    s = np.clip((times[gaps] - times[left]) / span, 0.0, 1.0)[:, None]
    p_left, p_right = states[left][:, layout.position_index], states[right][:, layout.position_index]
    out[np.ix_(gaps, layout.position_index)] = p_left + s * (p_right - p_left)
    out[np.ix_(gaps, layout.velocity_index)] = (p_right - p_left) / span[:, None]
    out[np.ix_(gaps, layout.acceleration_index)] = 0.0
    out[gaps, layout.turn_rate_index] = 0.0
    return out


def imm_modes(times: np.ndarray, filtered: PathEstimate) -> list[str]:
    """The IMM's most probable model at the end of each interval."""
    names = [m for m in MODE_NAMES if m in filtered.modes]
    probabilities = np.column_stack([filtered.modes[m] for m in names])
    row = np.clip(np.searchsorted(filtered.time_s, times[1:], side="right") - 1, 0, len(filtered.time_s) - 1)
    return [names[i] for i in np.argmax(probabilities[row], axis=1)]


def _anchored_rows(log: Log, scene: Scene) -> Log:
    """The rows of trackers whose pose the scene holds (the reference at least), when they read the path.

    The filter takes the scene's poses as exact: a second tracker's pose guess (millimetres, tenths of a
    degree off) would pull the initial path centimetres off; the smoother then estimates that pose.
    """
    fixed = [k for k, tracker_id in enumerate(log.tracker_ids)
             if (t := scene.tracker(tracker_id)).reference or (t.position_sigma_m is None and t.rotation_sigma_rad is None)]
    rows = np.isin(log.tracker, fixed) & log.kinematic
    return log.select(rows) if rows.any() else log


def motion_settings(scene: Scene, options: SmootherOptions) -> MotionSettings | None:
    if scene.motion is None:
        return None
    noise = options.noise
    psd = dict(scene.motion.psd)
    if noise is not None and noise.psd:
        # densities estimated from the data: taken as they are, without the jerk floor below (a floor tuned on the
        # simulated cube, whose jerk comes in steps, is far too flexible for a real robot's slower path: the held-out
        # check of a real stream then calls its sigmas far too large; figures both ways in docs/noise.md)
        psd.update(noise.psd)
        for name in MODE_NAMES:
            psd.setdefault(name, psd.get("ca", 1.0))
        psd.setdefault("rest", psd["cv"] * options.rest_psd_scale)
        psd.update(options.psd or {})
        return MotionSettings(psd, options.turn_rate_psd, options.sigma_idle, options.sigma_switch)
    for name in MODE_NAMES:
        psd.setdefault(name, psd.get("ca", 1.0))
    # a CT stretch of the smoother carries the speed ramps at an arc's ends (a tangential acceleration the
    # turn model does not have): its jerk density is at least CA's.  With the scene's smaller CT density the
    # modes' fit breaks at the arcs' ends (the path's ANEES far above 3, the latency pulled off its truth);
    # at CA's it holds (figures: docs/history.md).
    psd["ca"] = max(psd["ca"], options.jerk_psd_floor)
    psd["ct"] = max(psd["ct"], psd["ca"])
    psd.setdefault("rest", psd["cv"] * options.rest_psd_scale)
    psd.update(options.psd or {})
    return MotionSettings(psd, options.turn_rate_psd, options.sigma_idle, options.sigma_switch)


def mode_costs(model: ModelGraph, values: gtsam.Values, motion: MotionSettings) -> np.ndarray:
    """(n_intervals, 4): negative log-likelihood of each interval under cv, ca, ct and switch at ``values``."""
    return state_costs(_states_of(model, values), model.epoch_times, motion)


COST_CHUNK = 200_000  # intervals per call of interval_costs: its temporaries stay those of a chunk


def state_costs(states: np.ndarray, times: np.ndarray, motion: MotionSettings) -> np.ndarray:
    """(n_intervals, 4): negative log-likelihood of each interval under cv, ca, ct and switch, from the states
    (in chunks of :data:`COST_CHUNK` intervals: the same numbers, bounded temporaries)."""
    n = max(len(times) - 1, 0)
    out = np.empty((n, 4))
    for start in range(0, n, COST_CHUNK):
        stop = min(start + COST_CHUNK, n)
        out[start:stop] = interval_costs(("cv", "ca", "ct", "switch"), states[start:stop + 1], times[start:stop + 1],
                                         motion.psd, turn_rate_psd=motion.turn_rate_psd, sigma_idle=motion.sigma_idle,
                                         sigma_switch=motion.sigma_switch, sigma_turn_switch=motion.sigma_turn_switch)
    return out


def reestimated_modes(states: np.ndarray, times: np.ndarray, motion: MotionSettings, scene: Scene, log: Log,
                      options: SmootherOptions) -> list[str]:
    """One Viterbi re-estimation (module docstring, step 2) from smoothed ``states`` at ``times``."""
    modes = widen_manoeuvres(viterbi_modes(state_costs(states, times, motion), scene.motion.transition_matrix,
                                           scene.motion.models), times, options.manoeuvre_margin_s)
    if options.gap_epoch_s is not None:
        modes = gap_modes(modes, observed_epochs(log, options.gap_epoch_s, options.extra_epoch_times)[1],
                          scene.motion.models)
    if options.rest_speed_m_s is not None:
        modes = rest_modes(modes, states, times, options.rest_speed_m_s, options.rest_dwell_s,
                           options.manoeuvre_margin_s)
    return modes


def _runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(starts, stops)`` of the runs of True in ``mask`` (stops exclusive)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def rest_modes(modes: list[str], states: np.ndarray, times: np.ndarray, speed_m_s: float, dwell_s: float,
               margin_s: float = 0.0) -> list[str]:
    """``modes`` with every interval of a run at least ``dwell_s`` long whose smoothed speed (both ends) stays
    below ``speed_m_s`` in the "rest" mode; a blip of speed inside a stand-still (the smoothed speed's noise)
    shorter than half the dwell counts as still.  The intervals within ``margin_s`` of a run's ends keep their
    mode: the states a rest stretch was smoothed with stay slow where the motion already starts (a commanded
    acceleration moves the target only micrometres in its first milliseconds), so the speed alone places the
    end of a stand-still late, and its small density then holds the first moving epochs still (figures:
    docs/noise.md)."""
    times = np.asarray(times, float)
    speed = np.linalg.norm(states[:, MODELS["ct"].velocity_index], axis=1)
    still = (speed[:-1] < speed_m_s) & (speed[1:] < speed_m_s)
    starts, stops = _runs(~still)
    inside = (starts > 0) & (stops < len(still)) & (times[stops] - times[starts] < 0.5 * dwell_s)
    for a, b in zip(starts[inside], stops[inside]):
        still[a:b] = True
    out = np.array(modes, dtype=object)
    starts, stops = _runs(still)
    for a, b in zip(starts, stops):
        if times[b] - times[a] >= dwell_s:
            inner = (times[a:b] >= times[a] + margin_s) & (times[a + 1:b + 1] <= times[b] - margin_s)
            out[a:b][inner] = "rest"
    return out.tolist()


@njit(cache=True)
def _viterbi_path(emission_same, emission_enter, log_transition, start):
    """The Viterbi recursion over intervals (compiled: one step per interval, r x r each)."""
    n, r = emission_same.shape
    back = np.empty((n, r), np.int8)
    score = start + emission_same[0]
    for j in range(r):
        back[0, j] = j
    new = np.empty(r)
    for k in range(1, n):
        for cur in range(r):
            best, arg = np.inf, 0
            for prev in range(r):
                emission = emission_same[k, cur] if prev == cur else emission_enter[k, cur]
                total = score[prev] - log_transition[prev, cur] + emission
                if total < best:
                    best, arg = total, prev
            back[k, cur] = arg
            new[cur] = best
        score[:] = new
    path = np.empty(n, np.int64)
    path[-1] = int(np.argmin(score))
    for k in range(n - 1, 0, -1):
        path[k - 1] = back[k, path[k]]
    return path


def viterbi_modes(costs: np.ndarray, transition: np.ndarray, models: tuple[str, ...]) -> list[str]:
    """The most probable mode sequence: emission ``costs`` (cv, ca, ct, switch per interval), Markov ``transition``.

    Entering ca or ct from another mode costs the 'switch' emission (:mod:`factors.switching`).
    """
    index = [MODE_NAMES.index(m) for m in models]
    r = len(models)
    log_transition = np.log(np.clip(transition, 1e-300, None))
    n = costs.shape[0]
    emission_same = costs[:, index]  # staying in (or, for cv, entering) a mode
    emission_enter = np.where(np.array([m in ("ca", "ct") for m in models]), costs[:, 3:4], emission_same)
    path = _viterbi_path(np.ascontiguousarray(emission_same), np.ascontiguousarray(emission_enter),
                         np.ascontiguousarray(log_transition), -np.log(1.0 / r))
    return [models[i] for i in path]


def _reweighed(model: ModelGraph, log: Log, scene: Scene, values: gtsam.Values, motion, options: SmootherOptions
               ) -> ModelGraph:
    """The same graph (modes included) with the gimbal-mirror readings' noise at ``values``."""
    states = np.array([values.atVector(k) for k in model.epoch_keys]) if model.epoch_keys else None
    points = {j: np.asarray(values.atPoint3(key), float) for j, key in model.point_keys.items()}
    return build(log, scene, states, model.interval_modes if model.epoch_keys else None, motion, points,
                 robust=options.robust, robust_k=options.robust_k, gap_epoch_s=options.gap_epoch_s,
                 noise_values=values, extra_epoch_times=options.extra_epoch_times)


def _solve(model: ModelGraph, values: gtsam.Values, options: SmootherOptions) -> SolverResult:
    params = SolverParams(max_iterations=options.max_iterations)
    return optimize(model.graph, values, params)


def whitened_residuals(model: ModelGraph, values: gtsam.Values, log: Log) -> np.ndarray:
    """(n_readings, 3) whitened reading residuals (range, azimuth, zenith; NaN where absent), robust weights not applied."""
    out = np.full((len(model.reading_factors), 3), np.nan)
    present = ~np.isnan(log.readings())[model.reading_rows]
    for i, index in enumerate(model.reading_factors):
        factor = model.graph.at(int(index))
        residual = np.asarray(factor.unwhitenedError(values), float)
        # unweightedWhiten: a Robust model's whiten() returns sqrt(weight) times the whitened residual
        whitened = np.asarray(factor.noiseModel().unweightedWhiten(residual), float)
        if whitened.size == int(present[i].sum()):
            out[i, present[i]] = whitened
        else:  # a 3-D point residual (gimbal-mirror reading): keep it as is
            out[i, : whitened.size] = whitened
    return out


def prepare(log: Log, scene: Scene, options: SmootherOptions, seconds: dict | None = None):
    """Initial values and the graph (before any solve): ``(model, motion settings, IMM path or None, points)``."""
    seconds = {} if seconds is None else seconds
    motion, filtered, states, modes, points = initial_guess(log, scene, options, seconds)
    start = time.perf_counter()
    _say(options, f"building the graph ({len(log)} readings)")
    model = build(log, scene, states, modes, motion, points, robust=options.robust, robust_k=options.robust_k,
                  gap_epoch_s=options.gap_epoch_s, extra_epoch_times=options.extra_epoch_times)
    seconds["build"] = time.perf_counter() - start
    return model, motion, filtered, points


def initial_guess(log: Log, scene: Scene, options: SmootherOptions, seconds: dict):
    """``(motion settings, IMM path or None, epoch states or None, interval modes or None, points)``."""
    motion = motion_settings(scene, options)
    filtered = None
    states = modes = None
    start = time.perf_counter()
    if log.kinematic.any():
        from ..imm import FilterOptions, run_filter

        _say(options, "IMM front end: initial path and modes")
        filtered = run_filter(_anchored_rows(log, scene), scene, "imm",
                              FilterOptions(turn_rate_psd=options.turn_rate_psd, progress=options.progress))
        times, observed = observed_epochs(log, options.gap_epoch_s, options.extra_epoch_times)
        states = initial_states(times, filtered)
        modes = widen_manoeuvres(imm_modes(times, filtered), times, options.manoeuvre_margin_s)
        if not observed.all():  # epochs without readings (gap_epoch_s)
            states = bridge_gaps(times, states, observed)
            modes = gap_modes(modes, observed, scene.motion.models)
    seconds["filter"] = time.perf_counter() - start
    points = initial_points(log, scene)
    return motion, filtered, states, modes, points


def smooth(log: Log, scene: Scene, options: SmootherOptions | None = None) -> SmootherResult:
    """Joint batch smoothing and estimation of a validated log and scene (on a large-stack thread)."""
    return with_large_stack(lambda: _smooth(log, scene, options or SmootherOptions()))


def _smooth(log: Log, scene: Scene, options: SmootherOptions) -> SmootherResult:
    if options.strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {STRATEGIES}")
    if options.engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}")
    if options.engine == "batched" and batch_supported(log, scene):
        from .batched_smoother import smooth_batched

        return smooth_batched(log, scene, options)
    if options.segments is not None or options.scheduler is not None:
        from ..errors import InputError

        raise InputError("--segments", "the segmented solve is the batched engine's: every tracker must be "
                         "spherical or cartesian (Leica-corrected and gimbal-mirror readings are not batched)")
    if options.noise is not None:
        # the GTSAM graph takes its readings' noise from the scene (and the log's own columns): a noise model
        # here would be left out in silence, and the path's sigmas be the scene's
        from ..errors import InputError

        raise InputError(log.source or "log", "a noise model (noise='estimate', or a parameters.json of one) "
                         "takes the batched engine: every tracker spherical or cartesian (Leica-corrected and "
                         "gimbal-mirror readings are not batched)")
    seconds: dict[str, float] = {}
    model, motion, filtered, points = prepare(log, scene, options, seconds)
    start = time.perf_counter()
    _say(options, f"solving: {model.graph.size()} factors, {model.initial.size()} variables")
    result = _solve(model, model.initial, options)
    solves = [result]
    values = result.values
    if len(model.epoch_keys) > 1 and options.strategy == "viterbi" and scene.motion is not None:  # intervals to label
        for _ in range(options.passes):
            _say(options, "re-estimating the modes from the smoothed states (Viterbi)")
            modes = reestimated_modes(_states_of(model, values), model.epoch_times, motion, scene, log, options)
            model = with_modes(model, modes, motion)
            warm = _warm_start(model, values)
            result = _solve(model, warm, options)
            solves.append(result)
            values = result.values
    if gimbal_noise_varies(model, scene):
        _say(options, "gimbal-mirror readings' noise at the solution: solving again")
        model = _reweighed(model, log, scene, values, motion, options)
        result = _solve(model, values, options)
        solves.append(result)
        values = result.values
    seconds["solve"] = time.perf_counter() - start

    start = time.perf_counter()
    path = parameters = None
    marginals = None
    if options.marginals:
        _say(options, "marginal covariances")
        marginals = Marginals(model.graph, values)
    parameters = named_parameters(model, values, marginals, scene)
    names, covariance = named_covariance(model, values, marginals) if marginals is not None else ([], np.zeros((0, 0)))
    whitened = whitened_residuals(model, values, log)
    finite = whitened[np.isfinite(whitened)]
    parameters = ParameterSet(parameters.parameters, float(np.sqrt(np.mean(finite**2))) if finite.size else None,
                              int(finite.size))
    if model.epoch_keys:
        path = _path(model, values, marginals, scene)
    seconds["marginals"] = time.perf_counter() - start
    start = time.perf_counter()
    observability = None
    if model.unknowns:
        _say(options, "observability of the unknowns (measurement Jacobian, priors left out)")
        observability = observability_of(model, values, scene)
    parameters, warnings = apply_observability(parameters, observability, scene)
    seconds["observability"] = time.perf_counter() - start
    position_named = position_named_covariance(model, values, marginals) \
        if options.position_border_covariance and marginals is not None and model.epoch_keys else None
    return SmootherResult(path, parameters, model, values, filtered, whitened, names, covariance, solves, seconds,
                          observability, warnings, position_named)


def position_named_covariance(model: ModelGraph, values, marginals) -> np.ndarray:
    """Every epoch's position covariance with the named unknowns (n_epochs, 3, len(covariance_names)): the
    marginals' position-unknown blocks carried to the names by :func:`~lt_graph.graph.naming.named_transform`."""
    _, keys, transform = named_transform(model, values)
    if not keys:
        return np.zeros((len(model.epoch_keys), 3, 0))
    return marginals.position_cross(model.epoch_keys, keys) @ transform.T


def _states_of(model: ModelGraph, values: gtsam.Values) -> np.ndarray:
    return np.array([values.atVector(k) for k in model.epoch_keys])


def _warm_start(model: ModelGraph, values: gtsam.Values) -> gtsam.Values:
    """The new graph's variables (the same keys: only motion factors changed) at the previous solution."""
    return gtsam.Values(values)


def _path(model: ModelGraph, values: gtsam.Values, marginals: Marginals | None, scene: Scene | None = None
          ) -> PathEstimate:
    states = _states_of(model, values)
    if marginals is not None:
        covariance = marginals.position_covariances(model.epoch_keys, "ct")
    else:
        covariance = np.full((len(states), 3, 3), np.nan)
    return path_of(model.epoch_times, states, covariance, model.interval_modes, scene)


def path_of(times: np.ndarray, states: np.ndarray, covariance: np.ndarray, interval_modes: list[str],
            scene: Scene | None = None) -> PathEstimate:
    """The path rows: positions, velocities, position covariances, and the modes: with a ``scene`` that has a
    motion model, the smoothed mode probabilities (:func:`lt_graph.graph.mode_posterior.path_mode_probabilities`,
    the forward-backward posterior over the smoothed accelerations; the interval factors' modes are CT almost
    everywhere and carry no meaning, docs/anees.md); else the interval modes as one-hot columns."""
    layout = MODELS["ct"]
    if scene is not None and scene.motion is not None and len(states):
        from .mode_posterior import path_mode_probabilities

        modes = path_mode_probabilities(states, tuple(scene.motion.models), scene.motion.transition_matrix)
    else:
        modes = {m: np.zeros(len(states)) for m in MODE_NAMES}
        if len(states):
            modes[interval_modes[0] if interval_modes else "cv"][0] = 1.0
            for k, mode in enumerate(interval_modes):
                modes[mode][k + 1] = 1.0
    return PathEstimate(times, states[:, layout.position_index], states[:, layout.velocity_index],
                        covariance, modes)


def consistency(path: PathEstimate, truth_position: np.ndarray) -> np.ndarray:
    """Per-epoch NEES of the path against true positions (n,)."""
    error = path.position_m - truth_position
    return np.einsum("ni,nij,nj->n", error, np.linalg.inv(path.covariance_m2), error)


def conditional_consistency(path: PathEstimate, truth_position: np.ndarray, position_named: np.ndarray,
                            named_covariance: np.ndarray, named_error: np.ndarray) -> np.ndarray:
    """Per-epoch NEES of the path given the errors of the unknowns (n,): what a single run's mean NEES is tested on.

    The path's error ``e_k`` and the unknowns' error ``d`` (estimate minus truth, in the units of
    ``covariance_names``) are jointly Gaussian with ``Cov(e_k, d) = C_k`` (``position_named``, n x 3 x m) and
    ``Cov(d) = S`` (``named_covariance``).  Conditioned on ``d``, ``e_k - C_k S^+ d`` has the covariance
    ``P_k - C_k S^+ C_k^T`` (the Schur complement), and its NEES is chi-square(3) whatever ``d`` is.  A latency
    that the data leave at its prior shifts the whole path along its track by one draw per run: the marginal NEES
    of every moving epoch then carries the same ``(d / sigma)^2``, a run-constant term that does not average
    out over the epochs of one run (a Monte Carlo campaign averages it over runs).  ``S^+``: the pseudo-inverse
    (a plane's three normal components have a rank-2 covariance)."""
    gain = position_named @ np.linalg.pinv(named_covariance)  # (n, 3, m)
    error = path.position_m - truth_position - gain @ np.asarray(named_error, float)
    covariance = path.covariance_m2 - np.einsum("nim,njm->nij", gain, position_named)
    return np.einsum("ni,nij,nj->n", error, np.linalg.inv(covariance), error)


__all__ = ["SmootherOptions", "SmootherResult", "smooth", "STRATEGIES", "viterbi_modes", "mode_costs",
           "motion_settings", "widen_manoeuvres", "ENGINES", "batch_supported",
           "initial_states", "imm_modes", "consistency", "conditional_consistency"]
