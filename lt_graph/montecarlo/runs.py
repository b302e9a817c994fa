"""One Monte Carlo run: simulate a seed, estimate, score against the truth (numbers, not graphs).

:func:`run_one` is a module-level, picklable function of ``(scenario, seed, options)``, so
that it can be sent to worker processes (:class:`concurrent.futures.ProcessPoolExecutor`)
or to a Dask cluster alike.  It returns a :class:`RunResult`: per method the path's NEES
per epoch against the truth, the RMSE and mean sigma, and the errors of the named
parameters with the covariance the method states for them.  The NEES of the parameters and
every aggregate over runs are computed afterwards (:mod:`lt_graph.montecarlo.stats`).

Methods per scenario (:func:`methods_of`):

* ``cube``, ``twotrackers`` (kinematic): the filters of :func:`lt_graph.imm.run_filter`
  (``filter:imm``, ``filter:rmimm``, ``filter:kf``, ``filter:approx``) and the joint batch
  smoother (``smooth``, :func:`lt_graph.graph.smoother.smooth`).  The filters take the
  scene's tracker poses as exact; in ``twotrackers`` the second tracker's pose is an
  uncertain guess (millimetres off), so the filters read the rows of the trackers whose
  pose the scene fixes (the reference), as the smoother's front end does.  The first
  ``settle_s`` (0.5 s) of a filtered path are left out (the filters start from one
  reading with the velocity unknown), as in :func:`lt_graph.imm.compare`.
* ``multibeam``, ``multilateration`` (static): self-calibration (``calibrate:one-shot``, optionally
  ``calibrate:two-stage``, :func:`lt_graph.graph.calibration.calibrate`).

Parameter errors are ``estimate - truth`` per named component (``T2.position_m[1]``,
``T2.latency_s``), in the units of the name; angles in degrees (``*_deg``) are wrapped
to [-180, 180); unit plane normals by their two tangent components
(:func:`unit_vectors_to_tangent`).  A component enters only when the method gives it a finite sigma (the
quantities the data do not determine have none) and the simulation knows its truth.  The
covariance is the method's joint covariance of those components
(``covariance_names``/``covariance``); a component outside it (two-stage: stage-1
quantities held in stage 2) takes its own sigma with no correlation to the others.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..sim import SCENARIOS

__all__ = ["CampaignOptions", "PathRun", "ParameterRun", "MethodRun", "RunResult", "run_one", "methods_of",
           "campaign_options", "parameter_errors", "unit_vectors_to_tangent", "tangent_basis", "KINEMATIC", "STATIC",
           "FILTERS", "PROCEDURES"]

KINEMATIC = ("cube", "twotrackers")
STATIC = ("multibeam", "multilateration")
FILTERS = ("imm", "rmimm", "kf", "approx")
PROCEDURES = ("one-shot", "two-stage")

#: default share of the ~35 s cube path simulated per run (5.2 s: the 3 s stand-still and about two edges),
#: so that a campaign of 100 runs takes minutes, not hours (the smoother's time grows linearly with the log).
#: Much shorter twotrackers logs hold little motion to determine T1's latency; near that nearly indeterminate
#: direction the smoother's per-epoch marginals can meet GTSAM's IndeterminateLinearSystem (docs/history.md).
DEFAULT_DURATION_SCALE = 0.15


@dataclass(frozen=True)
class CampaignOptions:
    """What each run simulates and which methods it runs (a picklable value).

    ``duration_scale`` (cube, twotrackers): share of the full path simulated
    (:func:`lt_graph.sim.cube.simulate`); ``rate_scale``: the trackers' rates as a share of the scenario's
    (whole paths in a campaign's time: 0.25 is the cube at 250 Hz); ``points_per_plane`` (multibeam); ``filters``:
    methods of :func:`lt_graph.imm.run_filter` (kinematic scenarios); ``smoother``: run
    :func:`~lt_graph.graph.smoother.smooth` with ``strategy``; ``procedures``: calibration
    procedures (multibeam); ``settle_s``: leading seconds of a filtered path left out; ``noise``: the smoother's
    reading noise and motion densities, ``"scene"`` (the scene's sigmas and densities) or ``"estimate"``
    (estimated from each run's log first, :func:`lt_graph.graph.noise_estimation.estimate_noise`).
    """

    duration_scale: float | None = None
    rate_scale: float = 1.0
    points_per_plane: int | None = None
    trackers: int | None = None  # multilateration: 3 or 4 range-only trackers
    ranges: str | None = None  # multilateration: "relative" | "absolute"
    planes: str | None = None  # multilateration: "known" | "free" | "none"
    filters: tuple[str, ...] = FILTERS
    smoother: bool = True
    strategy: str = "viterbi"
    procedures: tuple[str, ...] = ("one-shot",)
    settle_s: float = 0.5
    noise: str = "scene"

    def simulation_options(self, scenario: str) -> dict:
        if scenario in KINEMATIC:
            return {"duration_scale": self.duration_scale, "rate_scale": self.rate_scale}
        options = {} if self.points_per_plane is None else {"points_per_plane": self.points_per_plane}
        if scenario == "multilateration":
            options.update({k: v for k in ("trackers", "ranges", "planes") if (v := getattr(self, k)) is not None})
        return options

    def to_json(self) -> dict:
        return {f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)}


def campaign_options(scenario: str, options: dict | CampaignOptions | None = None) -> CampaignOptions:
    """Validated options for ``scenario`` (a dict of :class:`CampaignOptions` fields, or one); ValueError if wrong."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}: one of {', '.join(SCENARIOS)}")
    if isinstance(options, CampaignOptions):
        result = options
    else:
        options = dict(options or {})
        known = {f.name for f in fields(CampaignOptions)}
        unknown = sorted(set(options) - known)
        if unknown:
            raise ValueError(f"unknown campaign option(s) {', '.join(unknown)}: known are {', '.join(sorted(known))}")
        for key in ("filters", "procedures"):
            if key in options:
                value = options[key]
                options[key] = (value,) if isinstance(value, str) else tuple(value)
        result = CampaignOptions(**options)
    if scenario in KINEMATIC:
        if result.points_per_plane is not None:
            raise ValueError("points_per_plane applies to the static scenarios only (multibeam, multilateration)")
        scale = DEFAULT_DURATION_SCALE if result.duration_scale is None else float(result.duration_scale)
        if not 0.0 < scale <= 1.0:
            raise ValueError(f"duration_scale must be in (0, 1], got {scale}")
        if not 0.0 < float(result.rate_scale) <= 1.0:
            raise ValueError(f"rate_scale must be in (0, 1], got {result.rate_scale}")
        bad = [m for m in result.filters if m not in FILTERS]
        if bad:
            raise ValueError(f"unknown filter(s) {', '.join(bad)}: one of {', '.join(FILTERS)}")
        from ..graph.smoother import STRATEGIES

        if result.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}")
        if not result.filters and not result.smoother:
            raise ValueError("no method to run: give filters or the smoother")
        if result.noise not in ("scene", "estimate"):
            raise ValueError(f"noise must be scene or estimate, got {result.noise!r}")
        result = replace(result, duration_scale=scale, procedures=())
    else:
        if result.duration_scale is not None:
            raise ValueError("duration_scale applies to the kinematic scenarios (cube, twotrackers)")
        if result.rate_scale != 1.0:
            raise ValueError("rate_scale applies to the kinematic scenarios (cube, twotrackers)")
        if result.noise != "scene":
            raise ValueError("noise applies to the kinematic scenarios (cube, twotrackers)")
        if result.points_per_plane is not None and int(result.points_per_plane) < 1:
            raise ValueError("points_per_plane must be at least 1")
        bad = [p for p in result.procedures if p not in PROCEDURES]
        if bad or not result.procedures:
            raise ValueError(f"procedures must be some of {', '.join(PROCEDURES)}")
        result = replace(result, filters=(), smoother=False)
    if scenario != "multilateration":
        given = [k for k in ("trackers", "ranges", "planes") if getattr(result, k) is not None]
        if given:
            raise ValueError(f"{', '.join(given)} apply to the multilateration scenario only")
    else:
        from ..sim.multilateration import PLANE_CHOICES, RANGE_CHOICES

        if result.trackers is not None and result.trackers not in (3, 4):
            raise ValueError("trackers must be 3 or 4")
        if result.ranges is not None and result.ranges not in RANGE_CHOICES:
            raise ValueError(f"ranges must be one of {', '.join(RANGE_CHOICES)}")
        if result.planes is not None and result.planes not in PLANE_CHOICES:
            raise ValueError(f"planes must be one of {', '.join(PLANE_CHOICES)}")
    if result.settle_s < 0:
        raise ValueError("settle_s must not be negative")
    return result


def methods_of(scenario: str, options: CampaignOptions) -> tuple[str, ...]:
    """The method labels a run of ``scenario`` produces, in report order."""
    if scenario in KINEMATIC:
        return tuple(f"filter:{m}" for m in options.filters) + (("smooth",) if options.smoother else ())
    return tuple(f"calibrate:{p}" for p in options.procedures)


@dataclass(eq=False)
class PathRun:
    """A path against truth: per-epoch NEES (n,) at ``time_s``, RMSE and mean sqrt(trace P) (m)."""

    time_s: np.ndarray
    nees: np.ndarray
    rmse_m: float
    mean_sigma_m: float


@dataclass(eq=False)
class ParameterRun:
    """Errors of the named parameter components and the covariance stated for them (units of the names)."""

    names: tuple[str, ...]
    error: np.ndarray  # (m,)
    covariance: np.ndarray  # (m, m)


@dataclass(eq=False)
class MethodRun:
    method: str
    seconds: float
    path: PathRun | None = None
    parameters: ParameterRun | None = None
    rms_whitened: float | None = None
    point_rmse_m: float | None = None  # calibration: estimated target points against the true ones
    error: str | None = None  # the exception, when the method failed on this seed


@dataclass(eq=False)
class RunResult:
    scenario: str
    seed: int
    methods: dict[str, MethodRun] = field(default_factory=dict)
    seconds: float = 0.0


def _component_names(p) -> list[str]:
    return [f"{p.name}[{i}]" for i in range(np.size(p.value))] if p.is_vector else [p.name]


def parameter_errors(parameters, covariance_names, covariance, truth) -> ParameterRun | None:
    """Errors of every component with a finite sigma and a truth, and their stated covariance (module docstring)."""
    truth_names = set(truth.names())
    index = {name: i for i, name in enumerate(covariance_names)}
    names, errors, sigmas, blocks = [], [], [], []
    for p in parameters.parameters:
        if p.name not in truth_names or p.sigma is None:
            continue
        error = np.atleast_1d(np.asarray(p.value, float) - np.asarray(truth[p.name].value, float))
        if p.name.endswith("_deg"):
            error = (error + 180.0) % 360.0 - 180.0
        sigma = np.atleast_1d(np.asarray(p.sigma, float))
        own = np.asarray(p.covariance, float) if p.covariance is not None else np.diag(sigma**2)
        for i, component in enumerate(_component_names(p)):
            if not np.isfinite(sigma[i]) or sigma[i] <= 0 or not np.isfinite(error[i]):
                continue
            names.append(component)
            errors.append(error[i])
            sigmas.append(sigma[i])
            blocks.append((p.name, i, own))
    if not names:
        return None
    m = len(names)
    out = np.zeros((m, m))
    for a in range(m):
        for b in range(m):
            na, nb = names[a], names[b]
            if na in index and nb in index:
                out[a, b] = covariance[index[na], index[nb]]
            elif blocks[a][0] == blocks[b][0]:
                out[a, b] = blocks[a][2][blocks[a][1], blocks[b][1]]
            elif a == b:
                out[a, b] = sigmas[a] ** 2
    values = {p.name: np.atleast_1d(np.asarray(p.value, float)) for p in parameters.parameters}
    return unit_vectors_to_tangent(ParameterRun(tuple(names), np.array(errors), out), values)


def tangent_basis(direction: np.ndarray) -> np.ndarray:
    """An orthonormal (3, 2) basis of the plane perpendicular to ``direction``, the same for nearby directions.

    The helper axis crossed with the direction is the first with ``|n_i| < 0.6`` (a unit
    vector has one, at most 1/sqrt(3)): not the smallest component, which for a normal
    along an axis would flip between the other two from run to run.
    """
    n = np.asarray(direction, float) / np.linalg.norm(direction)
    helper = np.eye(3)[int(np.flatnonzero(np.abs(n) < 0.6)[0])]
    t1 = np.cross(n, helper)
    t1 /= np.linalg.norm(t1)
    return np.column_stack([t1, np.cross(n, t1)])


def unit_vectors_to_tangent(run: ParameterRun, values: dict) -> ParameterRun:
    """Unit vectors (``*.normal``) by their two tangent components at the estimate: ``T^T e``, ``T^T P T``.

    A unit normal has two degrees of freedom; its three Cartesian components have a rank-2
    covariance, and the error along the normal itself is second order (``|delta|^2 / 2``).
    Near an axis one Cartesian component has a sigma of that second order too, so in the
    three components the second-order error would weigh as much as the first-order one.
    Projected on an orthonormal basis ``T`` of the estimate's tangent plane, the error is
    first order and the covariance full rank; the components are named ``P1.normal[t1]``,
    ``P1.normal[t2]`` (the observability module's names).
    """
    names = list(run.names)
    groups: dict[str, list[int]] = {}
    for i, name in enumerate(names):
        base = name.split("[", 1)[0]
        if base.endswith(".normal") and base in values and values[base].size == 3:
            groups.setdefault(base, []).append(i)
    groups = {k: v for k, v in groups.items() if len(v) == 3}
    if not groups:
        return run
    rows, new_names, done = [], [], set()
    for i, name in enumerate(names):
        base = name.split("[", 1)[0]
        if base in groups:
            if base in done:
                continue
            done.add(base)
            basis = tangent_basis(values[base])
            for k in range(2):
                row = np.zeros(len(names))
                row[groups[base]] = basis[:, k]
                rows.append(row)
                new_names.append(f"{base}[t{k + 1}]")
        else:
            row = np.zeros(len(names))
            row[i] = 1.0
            rows.append(row)
            new_names.append(name)
    transform = np.vstack(rows)
    return ParameterRun(tuple(new_names), transform @ run.error, transform @ run.covariance @ transform.T)


def _path_run(path, truth, settle_s: float) -> PathRun:
    from ..imm import metrics

    keep = path.time_s >= path.time_s[0] + settle_s
    if not keep.any():
        raise ValueError(f"the path ({path.time_s[-1] - path.time_s[0]:.3g} s) is not longer than "
                         f"settle_s = {settle_s} s")
    nees = metrics.nees(path, truth)[keep]
    return PathRun(np.asarray(path.time_s[keep], float), np.asarray(nees, float), metrics.rmse(path, truth, keep),
                   metrics.mean_sigma(path, keep))


def _timed(method: str, work) -> MethodRun:
    start = time.perf_counter()
    try:
        out = work()
    except Exception as err:  # a failed seed is reported, not fatal to the campaign
        message = " ".join(str(err).split())
        message = message if len(message) <= 240 else message[:237] + "..."
        return MethodRun(method, time.perf_counter() - start, error=f"{type(err).__name__}: {message}")
    out.seconds = time.perf_counter() - start
    return out


def run_one(scenario: str, seed: int, options: CampaignOptions | dict | None = None) -> RunResult:
    """Simulate ``scenario`` with ``seed``, run its methods, score them against the truth (module docstring)."""
    options = campaign_options(scenario, options)
    start = time.perf_counter()
    from ..sim import simulate

    sim = simulate(scenario, seed=int(seed), **options.simulation_options(scenario))
    result = RunResult(scenario, int(seed))
    if scenario in KINEMATIC:
        for method in options.filters:
            result.methods[f"filter:{method}"] = _timed(f"filter:{method}", lambda m=method: _filter(sim, m, options))
        if options.smoother:
            result.methods["smooth"] = _timed("smooth", lambda: _smooth(sim, options))
    else:
        for procedure in options.procedures:
            label = f"calibrate:{procedure}"
            result.methods[label] = _timed(label, lambda p=procedure: _calibrate(sim, p))
    result.seconds = time.perf_counter() - start
    return result


def _filter(sim, method: str, options: CampaignOptions) -> MethodRun:
    from ..graph.smoother import _anchored_rows
    from ..imm import FilterOptions, run_filter

    path = run_filter(_anchored_rows(sim.log, sim.scene), sim.scene, method, FilterOptions(progress=False))
    return MethodRun(f"filter:{method}", 0.0, path=_path_run(path, sim.truth, options.settle_s))


def _smooth(sim, options: CampaignOptions) -> MethodRun:
    from ..graph.smoother import SmootherOptions, smooth

    smoother = SmootherOptions(strategy=options.strategy, progress=False)
    if options.noise == "estimate":
        from ..graph.noise_estimation import estimate_noise

        smoother = replace(smoother, noise=estimate_noise(sim.log, sim.scene, smoother).model)
    result = smooth(sim.log, sim.scene, smoother)
    return MethodRun("smooth", 0.0, path=_path_run(result.path, sim.truth, 0.0),
                     parameters=parameter_errors(result.parameters, result.covariance_names, result.covariance,
                                                 sim.truth_parameters),
                     rms_whitened=result.parameters.rms_whitened)


def _calibrate(sim, procedure: str) -> MethodRun:
    from ..graph.calibration import CalibrationOptions, calibrate

    result = calibrate(sim.log, sim.scene, CalibrationOptions(procedure=procedure, progress=False))
    order = sorted(j for j in result.points if j < len(sim.truth.position_m))
    point_rmse = None
    if order:
        error = np.array([result.points[j] for j in order]) - sim.truth.position_m[order]
        point_rmse = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
    return MethodRun(f"calibrate:{procedure}", 0.0,
                     parameters=parameter_errors(result.parameters, result.covariance_names, result.covariance,
                                                 sim.truth_parameters),
                     rms_whitened=result.parameters.rms_whitened, point_rmse_m=point_rmse)
