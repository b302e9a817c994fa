"""The joint batch smoother on the batched engine: the steps of :mod:`lt_graph.graph.smoother`, in linear time.

The same initial values (IMM front end), modes (IMM, then Viterbi re-estimation), gap epochs, robust
losses, Levenberg-Marquardt rules and marginals as the GTSAM engine (``SmootherOptions(engine="gtsam")``);
the graph is a :class:`~lt_graph.graph.batched.BatchProblem` (each factor type evaluated for all its
instances at once), solved through its arrow structure (:mod:`lt_graph.graph.arrow`), its marginals by
the selected inversion of the same factorisation.  A test holds the two engines' paths, parameters and
sigmas equal to 1e-6 of a sigma on the shipped datasets.

The result carries a :class:`~lt_graph.graph.build.ModelGraph` whose GTSAM ``graph`` (and ``initial``)
is made only when something asks for it (the robust-weight report does): building a CustomFactor per
reading is what the engine avoids.
"""

from __future__ import annotations

import time

import gtsam
import numpy as np

from factors.target import resolve_model
from ..io.parameters import ParameterSet
from ..models.speed_densities import interval_speed_scales
from ..types import Log, Scene
from .arrow import NotPositiveDefinite
from .batch_solver import optimize_batched
from .batched import BatchProblem, BatchValues
from .build import ModelGraph, build
from .determinacy import apply_observability
from .marginals import Marginals, StructuredMarginals
from .batched_observability import observability_batched
from .naming import named_covariance, named_parameters
from .solver import SolverParams

__all__ = ["smooth_batched", "DeferredModelGraph"]

#: the position components of an epoch's state (the common layout of the motion models)
POSITION_INDEX = np.asarray(resolve_model("ct").position_index)


class DeferredModelGraph(ModelGraph):
    """A :class:`ModelGraph` of a batched solve: its layout at once, its GTSAM graph on first use."""

    def __init__(self, problem: BatchProblem, initial_states: np.ndarray | None, initial_points: dict | None,
                 options):
        self._problem, self._states, self._points, self._options = problem, initial_states, initial_points, options
        self._built: ModelGraph | None = None
        self.epoch_times = problem.epoch_times
        self.epoch_keys = problem.epoch_keys
        self.point_keys = problem.point_keys
        self.unknowns = problem.unknowns
        n_priors = problem.parts.priors.size()
        n_epochs = len(problem.epoch_keys)
        first = n_priors + (1 if n_epochs else 0)
        self.prior_factors = np.arange(first, dtype=int)
        self.motion_factors = np.arange(first, first + max(n_epochs - 1, 0), dtype=int)
        start = first + max(n_epochs - 1, 0)
        self.reading_rows = np.arange(len(problem.log), dtype=int)
        self.reading_factors = start + self.reading_rows

    @property
    def interval_modes(self) -> list[str]:
        return self._problem.interval_modes

    def _model(self) -> ModelGraph:
        if self._built is None:
            o = self._options
            self._built = build(self._problem.log, self._problem.scene, self._states, self.interval_modes or None,
                                self._problem.motion, self._points, robust=o.robust, robust_k=o.robust_k,
                                gap_epoch_s=o.gap_epoch_s, extra_epoch_times=o.extra_epoch_times)
        return self._built

    @property
    def graph(self) -> gtsam.NonlinearFactorGraph:
        return self._model().graph

    @property
    def initial(self) -> gtsam.Values:
        return self._model().initial


#: solves with the speed schedule's classes taken from the last smoothed speeds
SPEED_PASSES = 2


def smooth_batched(log: Log, scene: Scene, options):
    """:func:`lt_graph.graph.smoother.smooth` on the batched engine (the caller checked ``batch_supported``)."""
    from .smoother import SmootherResult, _say, initial_guess, path_of, position_named_covariance, reestimated_modes

    seconds: dict[str, float] = {}
    if options.segments is not None or options.scheduler is not None:
        client, owned = _client(options.scheduler)  # first: an unreachable scheduler fails before any work
        try:
            motion, filtered, states, modes, points = initial_guess(log, scene, options, seconds)
            return _smooth_segmented(log, scene, options, seconds, motion, filtered, states, modes, points, client)
        finally:
            if owned is not None:
                owned.close()
    motion, filtered, states, modes, points = initial_guess(log, scene, options, seconds)
    start = time.perf_counter()
    _say(options, f"building the batched graph ({len(log)} readings)")
    if options.noise is not None:
        problem = noise_problem(log, scene, options, options.noise, BatchValues(states, np.zeros((0, 3)), None),
                                modes, points=points)
    else:
        problem = BatchProblem(log, scene, states, modes, motion, points, robust=options.robust,
                               robust_k=options.robust_k, gap_epoch_s=options.gap_epoch_s,
                               extra_epoch_times=options.extra_epoch_times)
    seconds["build"] = time.perf_counter() - start

    start = time.perf_counter()
    params = SolverParams(max_iterations=options.max_iterations)
    n_epochs = len(problem.epoch_keys)
    _say(options, f"solving: {n_epochs} epochs, {len(problem.point_keys)} points, "
                  f"{problem.border_dim} instrument unknown components")
    result = optimize_batched(problem, problem.initial, params)
    solves = [result]
    if options.noise is not None and _timing(options.noise) and n_epochs:
        # the time-stamp term follows the velocity: the filter's first, the smoothed one from here on
        problem = noise_problem(log, scene, options, options.noise, result.values, problem.interval_modes,
                                points=points)
        result = optimize_batched(problem, result.values, params, overwrite=True)
        solves.append(result)
    if n_epochs > 1 and options.strategy == "viterbi" and scene.motion is not None:
        for _ in range(options.passes):
            _say(options, "re-estimating the modes from the smoothed states (Viterbi)")
            problem.set_modes(reestimated_modes(result.values.states, problem.epoch_times, motion, scene, log,
                                                options))
            result = optimize_batched(problem, result.values, params, overwrite=True)
            solves.append(result)
    base = None
    if options.noise is not None and getattr(options.noise, "speed_scales", None) and n_epochs > 1:
        _say(options, "speed-scheduled motion densities")
        for _ in range(SPEED_PASSES):  # the classes follow the smoothed speeds
            base = interval_speed_scales(result.values.states, options.noise.speed_scales)
            problem.set_modes(problem.interval_modes, base)
            result = optimize_batched(problem, result.values, params, overwrite=True)
            solves.append(result)
    if options.noise is not None and options.noise.motion_dof is not None and n_epochs > 1:
        from .heavy_motion import reweight_motion

        reweighted = reweight_motion(problem, result.values, options.noise.motion_dof,
                                     lambda p, v: optimize_batched(p, v, params, overwrite=True),
                                     say=lambda m: _say(options, m), base=base)
        solves.extend(reweighted)
        result = solves[-1]
    values: BatchValues = result.values
    for solve in solves:  # one copy of the variables (a solve's own buffers would be a state array each)
        solve.values = values
    seconds["solve"] = time.perf_counter() - start

    start = time.perf_counter()
    model = DeferredModelGraph(problem, states, points, options)
    full_values = lambda: problem.gtsam_values(values)
    marginals = None
    if options.noise is not None and options.noise.dof is not None:
        # a Student-t's weights are no information: the marginals (and the residuals) of its expected one
        problem = noise_problem(log, scene, options, options.noise, values, problem.interval_modes, points=points,
                                for_marginals=True, interval_scales=problem.interval_scales)
    if options.marginals:
        _say(options, "marginal covariances")
        marginals = structured_marginals(problem, values, options.position_border_covariance)
        if marginals is None:  # a pivot of the Cholesky failed: GTSAM's marginals (with their QR fallback)
            _say(options, "marginals: the elimination met a non-positive pivot; GTSAM's marginals instead")
            marginals = Marginals(model.graph, full_values())
    seconds["marginals"] = time.perf_counter() - start

    start = time.perf_counter()
    observability = None
    if model.unknowns:
        _say(options, "observability of the unknowns (measurement Jacobian, priors left out)")
        observability = observability_batched(problem, values, scene, model)
    problem.release()  # before the outputs: the result keeps the problem (its deferred graph), not its workspace
    seconds["observability"] = time.perf_counter() - start

    start = time.perf_counter()
    parameters = named_parameters(model, values.border, marginals, scene)
    names, covariance = named_covariance(model, values.border, marginals) if marginals is not None \
        else ([], np.zeros((0, 0)))
    whitened = problem.whitened_residuals(values)
    finite = whitened[np.isfinite(whitened)]
    parameters = ParameterSet(parameters.parameters, float(np.sqrt(np.mean(finite**2))) if finite.size else None,
                              int(finite.size))
    path = None
    if n_epochs:
        covariance_path = marginals.position_covariances(problem.epoch_keys, "ct") if marginals is not None \
            else np.full((n_epochs, 3, 3), np.nan)
        path = path_of(problem.epoch_times, values.states, covariance_path, problem.interval_modes, scene)
    parameters, warnings = apply_observability(parameters, observability, scene)
    position_named = position_named_covariance(model, values.border, marginals) \
        if options.position_border_covariance and marginals is not None and n_epochs else None
    seconds["marginals"] += time.perf_counter() - start
    return SmootherResult(path, parameters, model, full_values, filtered, whitened, names, covariance, solves,
                          seconds, observability, warnings, position_named)


def _timing(noise) -> bool:
    return any(t.sigma_time_s > 0.0 for t in noise.trackers.values())


def noise_problem(log: Log, scene: Scene, options, noise, values: BatchValues, modes, *, points=None,
                  for_marginals: bool = False, interval_scales: np.ndarray | None = None) -> BatchProblem:
    """The batched problem of ``log`` under a :class:`~lt_graph.models.noise.NoiseModel`: each row's ``R``
    (its time-stamp term at the velocities of ``values.states``), the motion densities of ``noise``.

    A Student-t (``noise.dof = nu``) is solved as its iteratively reweighted least squares: GTSAM's Cauchy
    loss with ``k^2 = nu + p`` on the covariance ``R nu / (nu + p)`` has the weight ``(nu + p) / (nu + d2)`` of
    the t's EM (Lange, Little & Taylor 1989, eq. 3; ``p = 3`` components) and its negative log-likelihood up
    to a constant.  ``for_marginals``: the Gaussian of the t's expected (Fisher) information instead,
    ``R (nu + p + 2) / (nu + p)`` (Lange et al. section 3), for marginals and redundancies: the weights at
    the solution are not information.
    """
    from .smoother import motion_settings

    motion = motion_settings(scene, options)
    states = values.states if values.states is not None else np.zeros((0, 10))
    if log.kinematic.any() and len(states):
        velocity = row_velocities(states, _row_epochs(log, options)[1])
    else:
        velocity = np.zeros((len(log), 3))
    covariances, robust, robust_k = noise_covariances(log, scene, options, noise, velocity, for_marginals)
    problem = BatchProblem(log, scene, states if len(states) else None, modes if len(states) else None, motion,
                           points, robust=robust, robust_k=robust_k, gap_epoch_s=options.gap_epoch_s,
                           extra_epoch_times=options.extra_epoch_times, reading_covariances=covariances)
    if interval_scales is not None and len(states) > 1:
        problem.set_modes(problem.interval_modes, interval_scales)
    return problem


def row_velocities(states: np.ndarray, row_epoch: np.ndarray) -> np.ndarray:
    """(n_rows, 3) each row's target velocity: its epoch's (``row_epoch`` into ``states``; zeros where it is
    negative, a static point's), for the time-stamp term of the reading noise."""
    from ..models.motion import MODELS

    velocity = np.zeros((len(row_epoch), 3))
    rows = row_epoch >= 0
    velocity[rows] = states[row_epoch[rows]][:, MODELS["ct"].velocity_index]
    return velocity


def noise_covariances(log: Log, scene: Scene, options, noise, velocity: np.ndarray, for_marginals: bool = False
                      ) -> tuple[np.ndarray, str | None, float | None]:
    """``(R of every row, robust loss, its k)`` under ``noise`` at the targets' ``velocity`` (n_rows, 3): the
    Gaussian's ``R`` and ``options``' loss, or a Student-t's reweighting (:func:`noise_problem`)."""
    covariances = noise.reading_covariances(log, scene, velocity)
    if noise.dof is None:
        return covariances, options.robust, options.robust_k
    factor, robust, robust_k = student_reading_noise(noise.dof, for_marginals)
    return covariances * factor, robust, robust_k


def student_reading_noise(dof: float, for_marginals: bool = False) -> tuple[float, str | None, float | None]:
    """``(factor on R, loss, k)`` of Student-t readings with ``dof`` (:func:`noise_problem`): the Cauchy loss with
    ``k^2 = nu + p`` on ``R nu / (nu + p)`` (the t's reweighting), or for the marginals the Gaussian of the
    expected information ``R (nu + p + 2) / (nu + p)`` and no loss; ``p = 3`` components."""
    p = 3.0
    if for_marginals:
        return (dof + p + 2.0) / (dof + p), None, None
    return dof / (dof + p), "cauchy", float(np.sqrt(dof + p))


def _row_epochs(log: Log, options):
    from .build import epochs_of

    return epochs_of(log, options.gap_epoch_s, options.extra_epoch_times)


def _client(scheduler):
    """``(client, the client if made here)``; an unreachable address is an input error (exit 2, no output)."""
    if scheduler is None:
        return None, None
    try:
        from dask.distributed import Client
    except ImportError as err:
        raise ImportError("a dask scheduler needs dask.distributed: pip install 'lt-graph[dask]'") from err
    if isinstance(scheduler, Client):
        return scheduler, None
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        from ..errors import InputError

        raise InputError("--scheduler", f"cannot reach the dask scheduler {scheduler!r}: {exc}") from None
    return client, client


def _smooth_segmented(log, scene, options, seconds, motion, filtered, states, modes, points, client):
    """The segmented solve (:mod:`lt_graph.graph.segments`); the rest as :func:`smooth_batched`."""
    from .segments import SegmentedProblem, optimize_segmented
    from .smoother import SmootherResult, _say, observed_epochs, path_of, reestimated_modes

    if points:
        from ..errors import InputError

        raise InputError(log.source or "log", "--segments / --scheduler take kinematic logs: this one has static "
                         "points (a point read from several segments would couple them)")
    if options.extra_epoch_times is not None:
        raise ValueError("extra_epoch_times is not supported by the segmented solve")
    times, _ = observed_epochs(log, options.gap_epoch_s)
    n_segments = options.segments or max(1, 2 * (len(client.nthreads()) if client is not None else 1))
    start = time.perf_counter()
    _say(options, f"segments: {n_segments} over {len(times)} epochs"
                  + (f" on {options.scheduler}" if client is not None else ""))
    noise = options.noise
    row_epoch = np.where(log.kinematic, np.clip(np.searchsorted(times, log.time_s), 0, max(len(times) - 1, 0)), -1)

    def reading_noise(at_states, for_marginals=False):
        """Every row's ``R`` under the noise model (its time-stamp term at ``at_states``' velocities), the loss."""
        if noise is None:
            return None, options.robust, options.robust_k
        return noise_covariances(log, scene, options, noise, row_velocities(at_states, row_epoch), for_marginals)

    covariances, robust, robust_k = reading_noise(states)  # the filter's velocities first, as smooth_batched
    segmented = SegmentedProblem(log, scene, states, times, list(modes), motion, segments=n_segments,
                                 robust=robust, robust_k=robust_k, client=client, reading_covariances=covariances)
    seconds["build"] = time.perf_counter() - start
    start = time.perf_counter()
    params = SolverParams(max_iterations=options.max_iterations)
    solves = [optimize_segmented(segmented, params)]
    if noise is not None and _timing(noise) and len(times):
        # the time-stamp term follows the velocity: the smoothed one from here on
        segmented.set_reading_noise(*reading_noise(segmented.states()))
        solves.append(optimize_segmented(segmented, params))
    if len(times) > 1 and options.strategy == "viterbi" and scene.motion is not None:
        for _ in range(options.passes):
            _say(options, "re-estimating the modes from the smoothed states (Viterbi)")
            modes = reestimated_modes(segmented.states(), times, motion, scene, log, options)
            segmented.set_modes(modes)
            solves.append(optimize_segmented(segmented, params))
    speed_scales = getattr(noise, "speed_scales", None) if noise is not None else None
    if len(times) > 1 and speed_scales:
        _say(options, "speed-scheduled motion densities")
        for _ in range(SPEED_PASSES):  # as smooth_batched: the classes follow the smoothed speeds
            segmented.scale_densities(speed_scales, None, base=True)
            solves.append(optimize_segmented(segmented, params))
    if len(times) > 1 and noise is not None and noise.motion_dof is not None:
        from .heavy_motion import MAX_REWEIGHTS, SETTLED_SHARE

        for iteration in range(MAX_REWEIGHTS):  # heavy_motion.reweight_motion, segment by segment
            if segmented.scale_densities(speed_scales, noise.motion_dof) < SETTLED_SHARE and iteration:
                break
            _say(options, f"Student-t process noise (nu = {noise.motion_dof:.3g}), pass {iteration + 1}")
            solves.append(optimize_segmented(segmented, params))
    seconds["solve"] = time.perf_counter() - start
    start = time.perf_counter()
    final_states = segmented.states()
    if noise is not None and noise.dof is not None:
        # a Student-t's weights are no information: the marginals of its expected one (as smooth_batched)
        covariances, robust, robust_k = reading_noise(final_states, for_marginals=True)
        segmented.set_reading_noise(covariances, robust, robust_k)
    positions, border_covariance = segmented.marginals() if options.marginals else (None, None)
    border_values = segmented.border_values
    problem = BatchProblem(log, scene, final_states, modes, motion, None, robust=robust, robust_k=robust_k,
                           gap_epoch_s=options.gap_epoch_s, reading_covariances=covariances)
    values = BatchValues(final_states, problem.initial.points, border_values)
    for s in solves:
        s.values = values
    model = DeferredModelGraph(problem, states, None, options)
    marginals = None if positions is None else StructuredMarginals(
        problem.epoch_keys, positions, [], np.zeros((0, 3, 3)), problem.border_keys, problem.border_dims,
        border_covariance)
    parameters = named_parameters(model, values.border, marginals, scene)
    names, covariance = named_covariance(model, values.border, marginals) if marginals is not None \
        else ([], np.zeros((0, 0)))
    whitened = problem.whitened_residuals(values)
    finite = whitened[np.isfinite(whitened)]
    parameters = ParameterSet(parameters.parameters, float(np.sqrt(np.mean(finite**2))) if finite.size else None,
                              int(finite.size))
    path = path_of(times, final_states, positions if positions is not None else np.full((len(times), 3, 3), np.nan),
                   problem.interval_modes, scene)
    seconds["marginals"] = time.perf_counter() - start
    start = time.perf_counter()
    observability = observability_batched(problem, values, scene, model) if model.unknowns else None
    parameters, warnings = apply_observability(parameters, observability, scene)
    seconds["observability"] = time.perf_counter() - start
    return SmootherResult(path, parameters, model, lambda: problem.gtsam_values(values), filtered, whitened, names,
                          covariance, solves, seconds, observability, warnings)


def structured_marginals(problem: BatchProblem, values: BatchValues, position_border: bool = False
                         ) -> StructuredMarginals | None:
    """The marginals by the arrowhead elimination at ``values``; None when a pivot is not positive.
    ``position_border``: also every epoch's position covariance with the unknowns
    (:meth:`~lt_graph.graph.arrow.ArrowSystem.border_cross_covariances`)."""
    try:
        system, _ = problem.linearize_factored(values, 0.0)
        chain, points, border = system.marginals(POSITION_INDEX)
    except NotPositiveDefinite:
        return None
    cross = system.border_cross_covariances(POSITION_INDEX, border)[0] if position_border else None
    point_keys = [problem.point_keys[j] for j in sorted(problem.point_index, key=problem.point_index.get)]
    return StructuredMarginals(problem.epoch_keys, chain, point_keys, points, problem.border_keys,
                               problem.border_dims, border, cross)
