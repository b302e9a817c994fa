"""``lt-graph replay``: a log smoothed with a fixed lag, as if it streamed, ``path.csv`` written as it goes.

One pass over the log (:mod:`.stream`, after a validating survey), cut into batches of log
time (:mod:`.window`); per batch:

1. the IMM front end filters the anchored trackers' rows (:mod:`.frontend`) and gives the
   new epochs' initial states and interval modes;
2. the batch's factors -- the batch smoother's: readings, motion, first-state prior, the
   unknowns' priors at the first batch, static points when first seen (:mod:`.model`) --
   go into the ISAM2 window in one update (:mod:`.smoother`); or, with the batched window
   (``ReplayOptions.engine="batched"``, the default where :func:`.batched_window.supported`),
   the batch's epochs and rows go in as arrays and the whole window is solved again
   (:mod:`.batched_run`, :mod:`.batched_window`: 10-30x faster, and equal to the batch smoother's
   path within a few hundredths of a sigma on the cube, where the ISAM2 window is within 0.6);
3. every epoch older than ``newest - lag`` leaves the window: its smoothed state and
   marginal position covariance at that moment are appended to ``path.csv``
   (:mod:`.writer`), and it is marginalised.

The instrument unknowns (and static points) are never marginalised: from ``--parameters``
their priors are a previous run's estimates with covariance, otherwise the scene's, and
they are estimated online; ``parameters.json`` holds their values at the end of the log.
Progress (log time done, real-time factor, window size) goes to stderr twice a second.

The solver factorises by Cholesky when the problem allows and by QR otherwise: from the start for
static points and for unknown tracker poses, alignment, mirror parameters or planes
(:func:`_ill_conditioned`), and from the first motion factor too stiff for Cholesky
(:data:`STIFF_FOR_CHOLESKY`); :mod:`.smoother` also switches when Cholesky fails.

Warm-up: factors leave the window linearised, and a marginalised factor keeps the Jacobians of
its linearisation point for good (:meth:`.smoother.LagSmoother.rebuild` cannot relinearise it).
For an unknown the readings are curved in (a rotation: a pose, alignment or mirror parameters, a
plane; :data:`SETTLING_KINDS`) estimated online, factors marginalised before the data determine
it would be linearised far from its final value, and their frozen Jacobians would hold the
estimate off its truth for the rest of the log: on ``datasets/twotrackers`` T2's rotation is not
determined while the target stands (its first 3 s), and factors marginalised then left T2's pose
several sigma off its truth at the end, where the batch smoother's is within its sigma.  So
nothing leaves the window until every such unknown's marginal sigma is below
:data:`.smoother.SETTLED_SIGMA` with no rebuild pending, or ``settle_max_s`` of log time have
passed (then the window is relinearised at the current estimate); then the due epochs leave.  While
warming up, a rebuild waits until an unknown has moved by more than its own marginal sigma.
The warm-up ends once the motion has determined the unknowns (on ``datasets/twotrackers``, a few
seconds into the motion, T2's pose then as the batch smoother's; figures: ``docs/history.md``).
The lag holds from then on; ``path.csv``'s first rows come late.

Interruption: SIGINT and SIGTERM set a flag that the loop checks after each batch (the work
runs on a large-stack thread, as the batch smoother's, because the Bayes-tree recursions
are as deep as the window is long); then the rows emitted so far are flushed and the file
closed.  An exception closes the file the same way before it propagates.  Either way
``path.csv`` holds every emitted epoch; after ``kill -9`` too (:mod:`.writer`).
"""

from __future__ import annotations

import gc
import math
import os
import signal
import sys
import threading
import time
from collections import deque
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field, replace
from pathlib import Path

import gtsam
import numpy as np

from ..errors import InputError
from ..graph import keys as K
from ..graph.build import STATE_MODEL, fill_gaps, row_covariances
from ..graph.naming import named_parameters
from ..graph.smoother import MODE_NAMES, SmootherOptions, motion_settings
from ..graph.stack import with_large_stack
from ..imm import FilterOptions
from ..io.log import Log, concatenate
from ..io.parameters import ParameterSet, read_parameters, write_parameters
from ..io.scene import Scene, read_scene
from ..models.motion import MODELS
from .frontend import OnlineFront, anchored_trackers
from .model import ReplayModel
from .smoother import LagSmoother, SmootherSettings
from .stream import Survey, survey, time_ordered
from .window import Batcher, EpochWindow, update_period
from .writer import PathAppender

__all__ = ["ReplayOptions", "ReplaySummary", "replay"]

#: an interval factor's largest whitened coefficient above which Cholesky is not used (its square is the
#: scale of the normal equations' largest entries).  Set between the cube's intervals (1 ms; CV 1.1e7, CA 1.3e8),
#: which ISAM2's Cholesky factorises, and twotrackers' CV intervals of 0.12 ms (2.6e8), on which it meets an
#: indeterminate system
STIFF_FOR_CHOLESKY = 1.5e8
#: unknowns in which the readings are curved (rotations): estimated online, they ask for a warm-up (module
#: docstring) and for QR (:func:`_ill_conditioned`)
SETTLING_KINDS = ("pose", "alignment", "mirror", "plane")
_LAYOUT = MODELS[STATE_MODEL]
_POSITION = np.asarray(_LAYOUT.position_index)
_VELOCITY = np.asarray(_LAYOUT.velocity_index)


@dataclass(frozen=True)
class ReplayOptions:
    """Settings of :func:`replay`; the motion and robust settings are the batch smoother's."""

    smoother: SmootherOptions = field(default_factory=lambda: SmootherOptions(progress=False))
    period_s: float | None = None  # update period in log time (None: lag / 2.5, see window.update_period)
    settings: SmootherSettings = field(default_factory=SmootherSettings)
    rebuild_check_s: float = 1.0  # log time between checks of the unknowns' linearisation (smoother.rebuild)
    settle_max_s: float = 30.0  # longest warm-up in log time (module docstring: "Warm-up")
    block_rows: int = 4096
    fsync_interval_s: float = 1.0
    progress: bool = True
    progress_interval_s: float = 0.5
    parameters_json: bool = True  # write parameters.json (the unknowns at the end) when the log is done
    #: "batched": the window on the batched engine (:mod:`.batched_window`) where it supports the log (no static
    #: points, spherical or Cartesian trackers), else ISAM2; "isam2": the ISAM2 window (:mod:`.smoother`) always
    engine: str = "batched"
    max_iterations: int = 2  # the batched window's Gauss-Newton iterations per update (at most)


@dataclass
class ReplaySummary:
    path: Path
    parameters_path: Path | None
    epochs: int  # emitted epochs (rows of path.csv)
    rows: int  # log rows processed
    log_seconds: float
    wall_seconds: float
    max_window: int
    updates: int
    rebuilds: int  # relinearisations of the whole window (the unknowns moved; a switch to QR)
    interrupted: bool
    settled_s: float | None = None  # log time at which the warm-up ended (None: no warm-up)
    parameters: ParameterSet | None = None

    @property
    def real_time_factor(self) -> float:
        return self.log_seconds / self.wall_seconds if self.wall_seconds > 0 else math.inf


def replay(log_path: str | os.PathLike, scene_path: str | os.PathLike, lag_s: float, out_dir: str | os.PathLike,
           parameters_path: str | os.PathLike | None = None, options: ReplayOptions | None = None, *,
           noise_from: str | os.PathLike | None = None) -> ReplaySummary:
    """Fixed-lag smoothing of ``log_path`` (module docstring); writes ``out_dir/path.csv`` as it goes.

    ``noise_from``: a ``parameters.json`` of ``smooth --noise estimate``: its reading noise (``a + b d`` per
    component, and the time-stamp term of Ulrich eq. 20-21 at the front end's velocity of each reading's epoch)
    and motion densities replace the scene's (:func:`lt_graph.models.noise.noise_model_from_parameters`), in the
    window and in the front end's IMM; its speed scales scale each interval's density by its speed class
    (:mod:`lt_graph.models.speed_densities`), and its Student-t shapes apply as in the batch smoother: the
    readings' in both windows (:meth:`.model.ReplayModel.reading_loss`), the process noise's in the batched
    window (:meth:`.batched_window.BatchedWindow.update`; the ISAM2 window keeps one density per mode and class).

    Raises :class:`~lt_graph.errors.InputError` (before writing anything) for a bad log, scene, parameters file
    or lag.  Returns the summary with ``interrupted=True`` after SIGINT / SIGTERM (the file then holds the
    epochs emitted so far).
    """
    options = options or ReplayOptions()
    if not (isinstance(lag_s, (int, float)) and math.isfinite(lag_s) and lag_s >= 0.0):
        raise InputError("--lag", f"must be a number of seconds >= 0, got {lag_s!r}")
    if not (math.isfinite(options.settle_max_s) and options.settle_max_s >= 0.0):
        raise InputError("--warm-up-max", f"must be a number of seconds >= 0, got {options.settle_max_s!r}")
    scene = read_scene(scene_path)
    parameters = read_parameters(parameters_path) if parameters_path is not None else None
    surveyed = survey(log_path, scene)
    noise = None
    if noise_from is not None:
        from ..models.noise import read_noise_model

        noise = read_noise_model(noise_from, scene)
        options = replace(options, smoother=replace(options.smoother, noise=noise))
    model = ReplayModel(scene, motion_settings(scene, options.smoother), parameters, str(parameters_path or ""),
                        options.smoother.robust, options.smoother.robust_k, noise)
    # (ReplayModel raises the parameters file's input errors: before any output)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    writer = PathAppender(out / "path.csv", MODE_NAMES, options.fsync_interval_s)
    stop = threading.Event()
    run = run_class(scene, surveyed, options)(log_path, scene, surveyed, float(lag_s), model, writer, stop, options)
    with _stop_on_signals(stop):
        return with_large_stack(run.run)


def run_class(scene: Scene, surveyed: Survey, options: ReplayOptions) -> type:
    """The loop for ``options.engine``: the batched window where it supports the log, else the ISAM2 window."""
    if options.engine not in ("batched", "isam2"):
        raise ValueError(f"engine must be 'batched' or 'isam2', got {options.engine!r}")
    from .batched_window import supported

    if options.engine == "batched" and surveyed.kinematic_rows and supported(scene, surveyed.static_rows):
        from .batched_run import BatchedRun

        return BatchedRun
    return _Run


@contextmanager
def _stop_on_signals(stop: threading.Event):
    """SIGINT and SIGTERM set ``stop`` (a second one acts as usual); nothing is changed outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(number, frame):
        if stop.is_set():
            signal.signal(number, previous.get(number) or signal.SIG_DFL)
            signal.raise_signal(number)
        stop.set()

    for number in (signal.SIGINT, signal.SIGTERM):
        previous[number] = signal.signal(number, handler)
    try:
        yield
    finally:
        for number, old in previous.items():
            signal.signal(number, old)


def _ill_conditioned(model: ReplayModel) -> bool:
    """Unknowns whose Cholesky pivots can cancel: a tracker pose, alignment or mirror parameters, a plane.

    Their information from thousands of readings dwarfs that of their prior-only directions (a second tracker's
    pose at standstill, a mirror parameter the path hardly excites): ISAM2's Cholesky, which squares the
    condition number, meets an "indeterminate" system on them early in the log (``datasets/twotrackers``,
    three trackers with a common trigger); QR does not square it and runs them.  Latencies and range offsets
    alone factorise (the cube).
    """
    return any(u.kind in SETTLING_KINDS for u in model.base.unknowns)


class _Run:
    """One replay: the stream, the window, the front end, the smoother, the output (module docstring)."""

    def __init__(self, log_path, scene: Scene, surveyed: Survey, lag_s: float, model: ReplayModel,
                 writer: PathAppender, stop: threading.Event, options: ReplayOptions):
        self.log_path, self.scene, self.survey, self.model, self.writer = log_path, scene, surveyed, model, writer
        self.stop, self.options = stop, options
        self.window = EpochWindow(lag_s)
        self.batcher = Batcher(update_period(lag_s, options.period_s))
        self.front = None
        if surveyed.kinematic_rows:
            # the front end's densities: a noise estimate's (its modes then agree with the window's densities)
            noise = options.smoother.noise
            filter_options = FilterOptions(psd=getattr(noise, "psd", None),
                                           turn_rate_psd=options.smoother.turn_rate_psd, progress=False)
            self.front = OnlineFront(scene, anchored_trackers(scene, surveyed.complete_kinematic), filter_options,
                                     options.smoother.manoeuvre_margin_s)
        settings = options.settings
        if settings.factorization != "QR" and (surveyed.static_rows or _ill_conditioned(model)):
            settings = replace(settings, factorization="QR")
        self.smoother = LagSmoother(settings)
        self._modes: deque = deque()  # IMM mode of the interval ending at each window epoch
        self._held: list[Log] = []  # batches before the IMM's first complete reading
        self._ahead: Log | None = None  # the newest rows, filtered but not yet in the smoother (_look_ahead)
        self._deferred: Log | None = None  # rows of static points not yet initialised
        self._started_unknowns = False
        self._previous_time: float | None = None
        self._previous_speed: float | None = None  # the front end's speed at the last epoch entered
        self._relinearize_next: list[int] = []
        self._rows = 0
        self._latest = -math.inf
        self._max_window = 0
        self._next_rebuild_check = -math.inf
        self._start = time.perf_counter()
        self._next_progress = 0.0
        self._first_time = surveyed.first_time_s
        #: warm-up (module docstring): nothing leaves the window until the curved unknowns are settled
        self._settling = options.settle_max_s > 0.0 and self.front is not None and _ill_conditioned(model)
        self._settled_at: float | None = None

    # ------------------------------------------------------------------ the loop

    def run(self) -> ReplaySummary:
        interrupted = False
        parameters = None
        # the garbage collector's full passes would scan every object of the process (numba's, gtsam's ...) each
        # few thousand epochs, a cost per epoch that grows with the process; frozen, they scan only what the replay
        # made since (figures: docs/history.md)
        gc.collect()
        gc.freeze()
        failed = True
        try:
            for block in time_ordered(self.log_path, self.scene, self.survey.trackers, self.options.block_rows,
                                      self.survey.time_sorted):
                self.feed(block)
                if self.stop.is_set():
                    interrupted = True
                    break
            if not interrupted:
                parameters = self.finish()
            failed = False
        finally:
            gc.unfreeze()
            if failed:  # keep what was emitted; the original error is the one to report
                with suppress(OSError):
                    self.writer.close()
            else:
                self.writer.close()
            self._progress(force=True)
        return self._summary(interrupted, parameters)

    def feed(self, block: Log) -> None:
        """Rows in time order (after the rows fed before): the batches they complete go into the window."""
        for batch in self.batcher.push(block):
            self._batch(batch)
            if self.stop.is_set():
                break

    def finish(self) -> ParameterSet | None:
        """The end of the log: the last batch, then every epoch still in the window; the unknowns' estimates."""
        for batch in self.batcher.finish():
            self._batch(batch, final=True)
        if self._ahead is not None and len(self._ahead):  # (no last batch took them)
            self._process(self._ahead, np.zeros(0), True)
            self._ahead = None
        self._flush_deferred()
        self._emit(self.window.drain(), marginalize=False)
        return self._parameters()

    def _batch(self, batch: Log, final: bool = False) -> None:
        if self.front is not None:
            self.front.feed(batch)
            if batch.kinematic.any() and not self.front.started and not final:
                self._held.append(batch)  # no initial states before the IMM's first complete reading
                return
        if self._held:
            batch = concatenate(self._held + [batch])
            self._held = []
        batch, lookahead = self._look_ahead(batch, final)
        if len(batch):
            self._process(batch, lookahead, final)

    def _look_ahead(self, batch: Log, final: bool) -> tuple[Log, np.ndarray]:
        """The rows for the smoother now and the stamps the filter has seen after them: the newest
        ``manoeuvre_margin_s`` of rows wait for the next batch, so that the modes of the intervals before them
        see a manoeuvre the filter finds there (:meth:`.frontend.OnlineFront.guesses`; the lag grows by it)."""
        margin = self.options.smoother.manoeuvre_margin_s
        if self._ahead is not None:
            batch = concatenate([self._ahead, batch])
            self._ahead = None
        if final or self.front is None or margin <= 0.0 or not len(batch):
            return batch, np.zeros(0)
        cut = int(np.searchsorted(batch.time_s, float(batch.time_s[-1]) - margin, side="right"))
        self._ahead = batch.select(slice(cut, len(batch)))
        ahead = self._ahead
        return batch.select(slice(0, cut)), np.unique(ahead.time_s[ahead.kinematic])

    def _process(self, batch: Log, lookahead: np.ndarray, final: bool) -> None:
        """One update of the smoother with the factors of ``batch`` (module docstring, steps 2 and 3)."""
        self._rows += len(batch)
        graph, values, persistent = gtsam.NonlinearFactorGraph(), gtsam.Values(), []
        if not self._started_unknowns:
            priors, initial = self.model.unknowns()
            graph.push_back(priors)
            values.insert(initial)
            persistent += self.model.unknown_keys
            self._started_unknowns = True
        keys, ready = self._static(batch.select(batch.point >= 0), graph, values, final)
        persistent += keys
        numbers, epoch_of_row, relinearizable = self._epochs(batch, graph, values, lookahead)
        targets = [K.state(numbers.start + int(e)) for e in epoch_of_row]
        velocity = None
        if self.model.noise is not None and len(numbers):
            # the time-stamp term's velocity: the front end's at each reading's (new) epoch, as it entered
            at_epoch = np.array([values.atVector(K.state(n))[_VELOCITY] for n in numbers]).reshape(-1, 3)
            velocity = at_epoch[np.asarray(epoch_of_row, np.int64)]
        self._add_readings(graph, batch.select(batch.kinematic), targets, True, velocity)
        self._add_readings(graph, ready, [self.model.point_key(j) for j in ready.point.tolist()], False)
        self.smoother.update(graph, values, [K.state(n) for n in numbers], persistent, relinearizable)
        self._latest = max(self._latest, float(batch.time_s[-1]))
        self._max_window = max(self._max_window, self.smoother.size)
        if not self._settling:
            self._emit(self.window.due())
        self._maybe_rebuild()
        self._progress()

    def _static(self, rows: Log, graph, values, final: bool) -> tuple[list[int], Log]:
        """Variables of static points seen for the first time; returns them and the rows whose point has a
        variable (the others wait, with those of later batches, for a complete reading: ``build`` starts a
        point from its complete readings, or at the origin when it has none, as ``final`` does here)."""
        if self._deferred is not None:
            rows = concatenate([self._deferred, rows])
            self._deferred = None
        if not len(rows):
            return [], rows
        g, v, keys = self.model.new_points(rows, final)
        graph.push_back(g)
        values.insert(v)
        waiting = np.array([self.model.point_key(j) is None for j in rows.point.tolist()], bool)
        if waiting.any():
            self._deferred = rows.select(waiting)
        return keys, rows.select(~waiting)

    def _flush_deferred(self) -> None:
        """Rows of static points that never had a complete reading, at the end of the log."""
        if self._deferred is None:
            return
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        keys, ready = self._static(self._deferred.select(np.zeros(0, int)), graph, values, True)
        self._add_readings(graph, ready, [self.model.point_key(j) for j in ready.point.tolist()], False)
        self.smoother.update(graph, values, [], keys)

    def _epochs(self, batch: Log, graph, values, lookahead=()) -> tuple[range, np.ndarray, list[int]]:
        """The batch's new epochs: states, their initial values, motion factors (the first: its prior); and the
        states ISAM2 may relinearise now: the previous batch's, which have seen one period of later data
        (relinearising them matters: at the IMM's velocities the latency's Jacobian ``-J v`` (Ulrich eq. 31) is
        off, and a state kept at its IMM linearisation point leaves a visible bias in the path; figures:
        ``docs/history.md``)."""
        relinearizable, self._relinearize_next = self._relinearize_next, []
        numbers, times, inverse, states, modes = self._new_epochs(batch, lookahead)
        if not len(numbers):
            return numbers, inverse, relinearizable
        previous = self._previous_time
        # each interval's speed class (the noise's speed scales): the front end's speeds as the epochs enter
        speed = np.linalg.norm(np.asarray(states, float)[:, _VELOCITY], axis=1)
        before = np.concatenate([[self._previous_speed if self._previous_speed is not None else speed[0]], speed[:-1]])
        levels = self.model.speed_levels(0.5 * (before + speed)).tolist()
        self._previous_speed = float(speed[-1])
        self._check_conditioning(times, modes, previous, levels)
        for i, number in enumerate(numbers):
            key = K.state(number)
            values.insert(key, states[i])
            if number == 0:
                graph.add(self.model.first_state_prior(key, states[i]))
            else:
                graph.add(self.model.interval(modes[i], K.state(number - 1), key, float(times[i]) - previous,
                                              levels[i]))
            previous = float(times[i])
        self._previous_time = previous
        self._relinearize_next = [K.state(n) for n in numbers]
        return numbers, inverse, relinearizable

    def _new_epochs(self, batch: Log, lookahead=()):
        """The batch's new epochs (gap epochs included) entered in the window: their numbers, times, each kinematic
        row's epoch (index into them), initial states and the factor modes of the intervals ending at them (the
        front end's); the IMM modes are queued for the output.  ``_previous_time`` is left to the caller."""
        moving = batch.kinematic
        if not moving.any():
            return range(self.window.end, self.window.end), np.zeros(0), np.zeros(0, int), np.zeros((0, 10)), []
        times, inverse = np.unique(batch.time_s[moving], return_inverse=True)
        observed = None
        gap = self.options.smoother.gap_epoch_s
        if gap is not None:  # epochs without readings in beam breaks, as the batch smoother's (build.epochs_of)
            head = [] if self._previous_time is None else [self._previous_time]
            filled = fill_gaps(np.concatenate([head, times]), gap)[len(head):]
            if len(filled) != len(times):
                observed = np.isin(filled, times)  # fill_gaps keeps the stamps exactly
                inverse = np.searchsorted(filled, times)[inverse]
                times = filled
        numbers = self.window.enter(times)
        states, modes, raw = self.front.guesses(times, observed, lookahead)
        self._modes.extend(raw)
        return numbers, times, inverse, states, modes

    def _check_conditioning(self, times: np.ndarray, modes: list, previous: float | None, levels: list) -> None:
        """Switch the smoother to QR before the first interval whose factor is too stiff for Cholesky."""
        if self.smoother.settings.factorization == "QR":
            return
        steps = np.diff(np.concatenate([[previous], times])) if previous is not None else np.diff(times)
        intervals = modes if previous is not None else modes[1:]
        scaled = levels if previous is not None else levels[1:]
        for mode, dt, level in set(zip(intervals, np.round(steps, 12).tolist(), scaled)):
            if self.model.stiffness(mode, dt, level) > STIFF_FOR_CHOLESKY:
                self.smoother.use_qr()
                return

    def _add_readings(self, graph, rows: Log, targets: list[int], is_state: bool, velocity=None) -> None:
        """One reading factor per row, on its target (a state or a point key); ``velocity`` (n, 3): the target's
        at each row, for the time-stamp term (None: static points, zero)."""
        if not len(rows):
            return
        make = self.model.reading
        readings = rows.readings()
        covariances = self.model.reading_covariances(rows, readings,
                                                     np.zeros((len(rows), 3)) if velocity is None else velocity)
        triples = readings.tolist()
        trackers, faces = rows.tracker.tolist(), rows.face.tolist()
        for i in range(len(rows)):
            graph.add(make(trackers[i], targets[i], is_state, triples[i], faces[i],
                           None if covariances is None else covariances[i]))

    # ------------------------------------------------------------------ leaving

    def _emit(self, numbers: range, marginalize: bool = True) -> None:
        count = len(numbers)
        if not count:
            return
        keys = [K.state(n) for n in numbers]
        smoother = self.smoother
        states = np.array([smoother.estimate(k) for k in keys])
        covariance = np.array([smoother.position_covariance(k) for k in keys])
        if marginalize:
            smoother.marginalize(count)
        self._write(numbers, states, covariance)

    def _write(self, numbers: range, states: np.ndarray, covariance: np.ndarray) -> None:
        """The epochs ``numbers`` (the window's oldest) leave: their rows to the output."""
        count = len(numbers)
        modes = np.zeros((count, len(MODE_NAMES)))
        for i in range(count):
            mode = self._modes[i] if self._modes[i] is not None else \
                (self._modes[i + 1] if len(self._modes) > i + 1 and self._modes[i + 1] is not None else "cv")
            modes[i, MODE_NAMES.index(mode)] = 1.0
        times = self.window.times(numbers.start, numbers.stop)
        self.writer.add_epochs(times, states[:, _POSITION], states[:, _VELOCITY], covariance, modes)
        for _ in range(count):
            self._modes.popleft()
        self.window.leave(count)
        self.writer.flush(float(times[-1]))

    def _maybe_rebuild(self) -> None:
        latest = self.window.latest
        if latest < self._next_rebuild_check:
            return
        self._next_rebuild_check = latest + self.options.rebuild_check_s
        if self._settling and latest - self._first_time >= self.options.settle_max_s:
            self._end_warm_up(latest, rebuild=True)  # the longest warm-up: some unknown is not determined yet
        elif self.smoother.needs_rebuild(beyond_sigma=self._settling):
            self.smoother.rebuild()
        elif self._settling and not self.smoother.unsettled():
            self._end_warm_up(latest, rebuild=False)

    def _end_warm_up(self, latest: float, rebuild: bool) -> None:
        """The unknowns are settled (or the warm-up is over): let the due epochs leave.  With ``rebuild`` the
        whole window is relinearised at the current estimate first; without, the unknowns are within
        ``REBUILD_DELTA`` of their linearisation point already (no rebuild was pending, and a settled sigma is
        below that threshold)."""
        self._settling = False
        self._settled_at = latest
        if rebuild:
            self.smoother.rebuild()
        self._emit(self.window.due())

    # ------------------------------------------------------------------ reporting

    def _parameters(self) -> ParameterSet | None:
        if not self.model.base.unknowns:
            return None
        values = self.smoother.estimates()
        return named_parameters(self.model.base, values, self.smoother, self.scene)

    def _progress(self, force: bool = False) -> None:
        if not self.options.progress:
            return
        now = time.perf_counter()
        if not force and now < self._next_progress:
            return
        self._next_progress = now + self.options.progress_interval_s
        done = max(0.0, self._latest - self._first_time)
        wall = now - self._start
        factor = done / wall if wall > 0 else 0.0
        print(f"\rlt-graph: replay: log {done:.1f} / {self.survey.duration_s:.1f} s, {factor:.2f}x real time, "
              f"window {self.smoother.size} epochs{' (warm-up)' if self._settling else ''}   ",
              end="\n" if force else "", file=sys.stderr, flush=True)

    def _summary(self, interrupted: bool, parameters: ParameterSet | None) -> ReplaySummary:
        parameters_path = None
        if parameters is not None and self.options.parameters_json and not interrupted:
            parameters_path = self.writer.path.parent / "parameters.json"
            write_parameters(parameters_path, parameters)
        done = max(0.0, self._latest - self._first_time)
        return ReplaySummary(self.writer.path, parameters_path, self.writer.rows, self._rows, done,
                             time.perf_counter() - self._start, self._max_window, self.smoother.updates,
                             self.smoother.rebuilds, interrupted, parameters=parameters, settled_s=self._settled_at)
