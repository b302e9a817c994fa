"""``lt-graph demo``: the main job on the shipped datasets, written to one HTML report.

Each dataset is read through the same validated readers as any user's files.
Sections so far: the cube run (Ulrich section IV) with the per-reading
first-order covariance along the path (eq. 1 and 19, fig. 5a); the kinematic
virtual laser tracker (eq. 28-33: Monte Carlo covariance, the Table I normality
analogue, Monte Carlo against first order, the two-face sensitivity of the
alignment model); a real T-Probe stream imported from SpatialAnalyzer's file and smoothed
(datasets/real, :mod:`lt_graph.report.real_data`); and the multi-beam scene (Zhuang section 4.1).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import stats

from .io.log import Log, read_log
from .io.parameters import ParameterSet, read_parameters
from .io.scene import Scene, read_scene
from .io.truth import Truth, read_truth
from .models.readings import TrackerPose, absolute_range, local_points, world_covariances, world_points
from .models.frames import rotation_from_rpy
from .models import leica_mirror
from .models.monte_carlo import Kinematics, at901_budget, linear_covariance, monte_carlo_covariance
from .models.spherical import eq19_variances
from .io.units import to_rad
from .progress import Progress, stage
from .report.figures import path_3d, path_3d_by_mode, shade_modes
from .report.filtering import filter_comparison_section
from .report.smoothing import smoother_sections
from .report.html import Report, plt

DATASETS = Path(__file__).resolve().parent.parent / "datasets"
CAMPAIGNS = Path(__file__).resolve().parent.parent / "docs" / "montecarlo"  # scripts/montecarlo_campaigns.py, kept


@dataclass(frozen=True, eq=False)
class Dataset:
    name: str
    log: Log
    scene: Scene
    truth: Truth
    truth_parameters: ParameterSet


def load_dataset(folder: str | os.PathLike) -> Dataset:
    """``log.csv``, ``scene.toml``, ``truth.csv`` and ``truth_parameters.json`` of one folder."""
    folder = Path(folder)
    scene = read_scene(folder / "scene.toml")
    log = read_log(folder / "log.csv", scene.tracker_ids, scene.plane_ids)
    return Dataset(folder.name, log, scene, read_truth(folder / "truth.csv"),
                   read_parameters(folder / "truth_parameters.json"))


def true_pose(dataset: Dataset, tracker_id: str) -> TrackerPose:
    """A tracker's true pose from ``truth_parameters.json`` (the scene's value when not listed)."""
    tracker = dataset.scene.tracker(tracker_id)
    names = dataset.truth_parameters.names()
    position = (dataset.truth_parameters[f"{tracker_id}.position_m"].value
                if f"{tracker_id}.position_m" in names else np.asarray(tracker.position_m))
    rpy = (to_rad(dataset.truth_parameters[f"{tracker_id}.rotation_rpy_deg"].value)
           if f"{tracker_id}.rotation_rpy_deg" in names else np.asarray(tracker.rotation_rpy_rad))
    return TrackerPose(rotation_from_rpy(*rpy), np.asarray(position, float))


def true_scalar(dataset: Dataset, name: str, default: float) -> float:
    return float(dataset.truth_parameters[name].value) if name in dataset.truth_parameters.names() else default


def true_alignment(dataset: Dataset, tracker_id: str) -> dict[str, float]:
    """A tracker's true alignment parameters (the scene's values where the truth does not list them)."""
    alignment = dict(dataset.scene.tracker(tracker_id).alignment)
    prefix = f"{tracker_id}.alignment."
    for p in dataset.truth_parameters.parameters:
        if p.name.startswith(prefix):
            alignment[p.name[len(prefix):]] = float(p.value)
    return alignment


# --------------------------------------------------------------------------- cube


def cube_section(report: Report, dataset: Dataset) -> dict:
    """The cube run: path, speed, readings against truth, first-order sigma along the path."""
    log, truth, scene = dataset.log, dataset.truth, dataset.scene
    tracker = scene.tracker(log.tracker_ids[0])
    pose = true_pose(dataset, tracker.id)
    latency = true_scalar(dataset, f"{tracker.id}.latency_s", 0.0)
    rng = absolute_range(log.range_m, tracker)
    points = world_points(rng, log.azimuth_rad, log.zenith_rad, pose)
    covariance = world_covariances(rng, log.azimuth_rad, log.zenith_rad, tracker.measurement_sigmas, pose)
    sigma = np.sqrt(np.trace(covariance, axis1=1, axis2=2))
    error = points - truth.position_at(log.time_s - latency)
    mahalanobis2 = np.einsum("ni,nij,nj->n", error, np.linalg.inv(covariance), error)
    bound95 = stats.chi2.ppf(0.95, 3)
    coverage = float(np.mean(mahalanobis2 <= bound95))
    eq19 = eq19_variances(rng, log.azimuth_rad, log.zenith_rad, *tracker.measurement_sigmas)
    eq19_gap = float(np.max(np.abs(np.diagonal(covariance, axis1=1, axis2=2) - eq19) / eq19))
    speed = np.linalg.norm(truth.velocity_m_s, axis=1)

    s = report.section(f"Cube run ({dataset.name}): path and readings")
    s.text(
        f"{len(log)} readings of tracker {tracker.id} over {log.time_s[-1] - log.time_s[0]:.1f} s "
        f"({1 / np.median(np.diff(log.time_s)):.0f} Hz), ranges {rng.min():.2f} to {rng.max():.2f} m. "
        "The reflector runs the cube's edges, then a semicircle on each face (Ulrich section IV, fig. 5)."
    )
    s.figure(path_3d_by_mode(truth.position_m, truth.mode, "True path, coloured by the true motion mode"),
             "True path: cv = stand-still or cruise on an edge, ca = speeding up or slowing down, ct = on a semicircle.")
    fig, ax = plt.subplots(figsize=(10, 3))
    shade_modes(ax, truth.time_s, truth.mode)
    ax.plot(truth.time_s, speed * 1e3, lw=0.8, color="k")
    ax.set_xlabel("time [s]"), ax.set_ylabel("speed [mm/s]"), ax.set_title("Speed of the reflector (cf. Ulrich fig. 7)")
    s.figure(fig, "True speed over time, bands coloured by the true mode (blue cv, orange ca, green ct).")

    s = report.section("Cube run: first-order uncertainty of single readings (eq. 1, 19)")
    s.text(
        "Each reading converted to a point by eq. (1); its covariance is the full first-order propagation "
        "J S J^T of the scene's reading noise (range, azimuth, zenith). Its diagonal is eq. (19): "
        f"the largest relative difference between the two over all readings is {eq19_gap:.1e}."
    )
    s.figure(path_3d(points, sigma, "sigma [um]", "Per-reading position sigma sqrt(trace P) (cf. Ulrich fig. 5a)",
                     scale=1e6, cmap="plasma"),
             "Readings converted to points, coloured by the first-order position sigma: it grows with range.")
    fig, axes = plt.subplots(3, 1, figsize=(10, 6.5), sharex=True)
    axis_sigma = np.sqrt(np.diagonal(covariance, axis1=1, axis2=2))
    for k, (ax, name) in enumerate(zip(axes, "xyz")):
        ax.plot(log.time_s, error[:, k] * 1e6, ",", color="tab:blue", alpha=0.5)
        ax.plot(log.time_s, 2 * axis_sigma[:, k] * 1e6, color="k", lw=0.8)
        ax.plot(log.time_s, -2 * axis_sigma[:, k] * 1e6, color="k", lw=0.8)
        ax.set_ylabel(f"{name} error [um]")
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title("Reading minus truth, per axis, with the +-2 sigma band of J S J^T")
    s.figure(fig, "Single readings against the truth at t - latency: the errors stay inside the predicted band.")
    s.table(
        ["quantity", "value"],
        [
            ["mean position sigma sqrt(trace P) [um]", float(sigma.mean() * 1e6)],
            ["min / max position sigma [um]", f"{sigma.min() * 1e6:.1f} / {sigma.max() * 1e6:.1f}"],
            ["RMS error per axis x, y, z [um]", ", ".join(f"{v:.1f}" for v in np.sqrt(np.mean(error**2, 0)) * 1e6)],
            ["mean predicted sigma per axis x, y, z [um]", ", ".join(f"{v:.1f}" for v in axis_sigma.mean(0) * 1e6)],
            ["readings inside their 95 % ellipsoid", f"{coverage * 100:.2f} %"],
            ["max |diag(J S J^T) - eq. 19| / eq. 19", f"{eq19_gap:.1e}"],
        ],
        "Consistency of the first-order covariance of single readings with the simulated truth.",
    )
    return {"coverage": coverage, "mean_sigma_m": float(sigma.mean()), "eq19_gap": eq19_gap}


# --------------------------------------------------------------------------- kinematic virtual laser tracker

#: assumed velocity uncertainty of the kVLT inputs until the IMM supplies per-model estimates
VELOCITY_SIGMA_M_S = 1e-3


def kinematic_uncertainty_section(report: Report, dataset: Dataset, points: int = 7900, samples: int = 5000,
                                  jobs: int | None = None) -> dict:
    """Ulrich eq. (28)-(33) on the cube run: Monte Carlo covariance, Table I, Monte Carlo vs first order."""
    log, truth, scene = dataset.log, dataset.truth, dataset.scene
    tracker = scene.tracker(log.tracker_ids[0])
    rows = np.unique(np.linspace(0, len(log) - 1, points).round().astype(int))
    latency = true_scalar(dataset, f"{tracker.id}.latency_s", 0.0)
    velocity = truth.velocity_at(log.time_s[rows] - latency)
    kinematics = Kinematics(velocity, np.tile(np.eye(3) * VELOCITY_SIGMA_M_S**2, (len(rows), 1, 1)),
                            np.zeros_like(velocity), np.zeros((len(rows), 3, 3)))
    budget = at901_budget(*tracker.measurement_sigmas, latency_sigma_s=tracker.latency_sigma_s or 0.0)
    reading = (absolute_range(log.range_m[rows], tracker), log.azimuth_rad[rows], log.zenith_rad[rows])
    jobs = jobs or os.cpu_count() or 1
    with Progress(len(rows), f"Monte Carlo, {samples} samples per reading, {jobs} processes") as progress:
        result = monte_carlo_covariance(*reading, budget, kinematics, samples=samples, seed=0, test_normality=True,
                                        jobs=jobs, progress=progress.update)
    linear = linear_covariance(*reading, budget, kinematics)
    sigma_linear = np.sqrt(np.trace(linear, axis1=1, axis2=2))
    ratio = result.sigma / sigma_linear
    ad, lf = result.anderson_darling_pass, result.lilliefors_pass
    speed = np.linalg.norm(velocity, axis=1)

    s = report.section("Kinematic virtual laser tracker: Monte Carlo covariance (eq. 28-33)")
    s.text(
        f"{len(rows)} readings of the cube run (its tracker taken as an AT901-class beam-steering-mirror tracker with "
        f"a compensated alignment), {samples} draws each, of the 31 uncertain inputs of eq. (31): "
        "reading noise (3), the Leica-style alignment parameters about their calibrated values (18), the air "
        "(temperature, pressure, humidity: the distance correction of eq. 29 by Ciddor's group index at 780 nm) (3), "
        "the latency (1), the target's velocity (3) and acceleration (3). Eq. (33) is the sample covariance."
    )
    alignment_sigma = budget.alignment_sigma
    s.table(["input", "sigma"], [
        ["range noise [um]", budget.sigma_range_m * 1e6],
        ["azimuth, zenith noise [urad]", f"{budget.sigma_azimuth_rad * 1e6:.3g}, {budget.sigma_zenith_rad * 1e6:.3g}"],
        ["alignment offsets x1n, x1z, x2, x3 [um]", alignment_sigma[leica_mirror.X1N] * 1e6],
        ["alignment angles x4 ... x9z [urad]", alignment_sigma[leica_mirror.X4] * 1e6],
        ["range zero x10 [um]", alignment_sigma[leica_mirror.X10] * 1e6],
        ["encoder harmonics x11, x12 [urad]", alignment_sigma[leica_mirror.X11A] * 1e6],
        ["temperature [K], pressure [hPa], humidity [%RH]",
         f"{budget.temperature_sigma_c:g}, {budget.pressure_sigma_pa / 100:g}, {budget.humidity_sigma_pct:g}"],
        ["latency [us]", budget.latency_sigma_s * 1e6],
        ["velocity, per axis [mm/s] (assumed until the filter supplies it)", VELOCITY_SIGMA_M_S * 1e3],
    ], "The AT901-class uncertainty budget (lt_graph.models.monte_carlo.at901_budget documents each value).")
    s.table(
        ["test (alpha = 0.05)", "x", "y", "z", "all axes", "Ulrich Table I"],
        [["Anderson-Darling, normal [%]", *(100 * ad.mean(axis=0)), 100 * ad.mean(), 95.07],
         ["Lilliefors, normal [%]", *(100 * lf.mean(axis=0)), 100 * lf.mean(), 94.90]],
        "Table I analogue: the share of readings whose Monte Carlo point distribution passes the normality test, "
        "per axis. For truly normal distributions about 95 % pass at alpha = 0.05 (the test's own false rejections).",
    )
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True)
    t = log.time_s[rows]
    axes[0].plot(t, result.sigma * 1e6, lw=0.7, label="Monte Carlo (eq. 33)")
    axes[0].plot(t, sigma_linear * 1e6, lw=0.7, ls="--", label="first order")
    axes[0].set_ylabel("sigma [um]"), axes[0].legend()
    axes[0].set_title("Position sigma sqrt(trace R) of kinematic readings along the cube run")
    axes[1].plot(t, (ratio - 1) * 100, ",", color="k")
    axes[1].axhline(2, color="r", lw=0.6), axes[1].axhline(-2, color="r", lw=0.6)
    axes[1].set_ylabel("MC / linear - 1 [%]"), axes[1].set_xlabel("time [s]")
    s.figure(fig, "Monte Carlo against first-order propagation of the same 31 inputs. The scatter of the ratio is the "
             f"sampling error of {samples} draws (about {100 / np.sqrt(2 * samples):.1f} % on a sigma); the red lines "
             "are +-2 %.")
    worst = int(np.argmax(np.abs(ratio - 1)))
    sampling = 1 / np.sqrt(2 * samples)  # standard error of a sample sigma, relative
    excess = np.abs(ratio - 1) > 4 * sampling
    verdict = (
        "The differences are those of the Monte Carlo sampling alone (mean |ratio - 1| within 20 % of the "
        f"{np.sqrt(2 / np.pi) * sampling * 100:.2f} % a pure sampling error gives, no reading beyond 4 standard errors): "
        "at these ranges and noise levels the model is nearly linear along the whole path."
        if np.mean(np.abs(ratio - 1)) <= 1.2 * np.sqrt(2 / np.pi) * sampling and not excess.any() else
        f"{int(excess.sum())} readings differ by more than 4 sampling standard errors ({4 * sampling * 100:.1f} %), "
        f"between t = {t[excess].min():.2f} and {t[excess].max():.2f} s: there the first-order covariance is not enough."
    )
    s.text(
        f"Mean sigma: Monte Carlo {result.sigma.mean() * 1e6:.2f} um, first order {sigma_linear.mean() * 1e6:.2f} um; "
        f"mean |ratio - 1| = {np.mean(np.abs(ratio - 1)) * 100:.2f} %, largest {abs(ratio[worst] - 1) * 100:.2f} % at "
        f"t = {t[worst]:.2f} s (speed {speed[worst] * 1e3:.0f} mm/s). " + verdict
    )

    pointings = (reading[0][::50], reading[1][::50], reading[2][::50])
    cube_test = leica_mirror.two_face_observability(*pointings)
    rng = np.random.default_rng(0)
    wide = (rng.uniform(1.5, 40, 60), rng.uniform(-np.pi, np.pi, 60), rng.uniform(0.35, 2.6, 60))
    wide_test = leica_mirror.two_face_observability(*wide)
    combined = {name for group in wide_test.combinations for name in group}
    table = []
    for name in leica_mirror.PARAMETER_NAMES:
        verdict = "revealed" if name in wide_test.revealed else "hidden"
        if name in combined:
            verdict += " (only in combination)"
        table.append([name, verdict, f"{cube_test.relative_norms[name]:.3g}", f"{wide_test.relative_norms[name]:.3g}"])
    s2 = report.section("Alignment model: what a two-face test reveals")
    s2.text("Front minus back of the same point, through the alignment model (eq. 28): a parameter is revealed when it "
            "moves the two-face difference, hidden when its effect is the same on both faces. Relative norm: the "
            "parameter's effect on the two-face difference against its effect on a single reading (2 = doubled, "
            "0 = invisible).")
    s2.table(["parameter", "two-face test", "relative norm, cube pointings", "relative norm, 60 pointings 1.5-40 m"],
             table, f"Revealed rank {wide_test.rank} of {len(wide_test.revealed)} revealed parameters; combinations: "
             + "; ".join(" + ".join(g) for g in wide_test.combinations) + ".")
    return {"ad_pass": float(ad.mean()), "lf_pass": float(lf.mean()), "ratio": ratio,
            "hidden": sorted(wide_test.hidden), "mc_sigma_mean_m": float(result.sigma.mean())}


# --------------------------------------------------------------------------- multibeam


def multibeam_section(report: Report, dataset: Dataset) -> dict:
    """The multi-beam scene: trackers, planes and points, readings converted with true and guessed poses."""
    log, scene, truth = dataset.log, dataset.scene, dataset.truth
    truth_points = truth.position_m  # row k is point k
    point_row = np.array([int(round(t)) for t in truth.time_s])
    s = report.section(f"Multi-beam scene ({dataset.name}): three trackers, three planes")
    s.text(
        f"{len(scene.trackers)} trackers, {len(scene.planes)} planes, {len(log.point_ids)} target points, "
        f"{len(log)} readings (Zhuang et al. section 4.1, Tables 1 and 3). Every point is read by every tracker."
    )
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    colours = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple")
    for k, plane_id in enumerate(log.plane_ids):
        rows = np.flatnonzero(log.plane == k)
        ids = np.unique(log.point[rows])
        ax.scatter(*truth_points[point_row[ids]].T, s=12, color=colours[k % 5], label=f"points on {plane_id}")
    for tracker in scene.trackers:
        pose = true_pose(dataset, tracker.id)
        ax.scatter(*pose.position, marker="^", s=70, color="k")
        ax.text(*pose.position, f" {tracker.id}")
        for axis, colour in zip(range(3), ("r", "g", "b")):
            ax.plot(*np.column_stack([pose.position, pose.position + 0.15 * pose.rotation[:, axis]]), color=colour, lw=1.5)
        for point_id in (0, len(log.point_ids) // 2, len(log.point_ids) - 1):
            target = truth_points[point_row[point_id]]
            ax.plot(*np.column_stack([pose.position, target]), color="grey", lw=0.5)
    ax.set_xlabel("x [m]"), ax.set_ylabel("y [m]"), ax.set_zlabel("z [m]")
    ax.legend(fontsize=8)
    ax.set_title("Trackers (axes x red, y green, z blue), planes' points, a few beams")
    s.figure(fig, "The multi-beam set-up in the frame of the reference tracker T1.")

    rows = []
    stats_out = {}
    for j, tracker in enumerate(scene.trackers):
        mine = np.flatnonzero(log.tracker == j)
        target = truth_points[point_row[log.point[mine]]]
        offset_true = true_scalar(dataset, f"{tracker.id}.range_offset_m", tracker.range_offset_m)
        for label, pose, offset, alignment in (
                ("true pose, offset and alignment", true_pose(dataset, tracker.id), offset_true,
                 true_alignment(dataset, tracker.id)),
                ("scene's initial guess", TrackerPose.of(tracker), tracker.range_offset_m, tracker.alignment)):
            local = local_points(tracker, log.range_m[mine], log.azimuth_rad[mine], log.zenith_rad[mine],
                                 log.face[mine], alignment, offset)
            points = local @ pose.rotation.T + pose.position
            error = np.linalg.norm(points - target, axis=1)
            rows.append([tracker.id, label, float(np.sqrt(np.mean(error**2)) * 1e6), float(error.max() * 1e6)])
            stats_out[(tracker.id, label)] = float(np.sqrt(np.mean(error**2)))
    s.table(["tracker", "converted with", "RMS point error [um]", "max [um]"], rows,
            "Readings converted to points by each tracker's model (here the gimbal-mirror tracker of Zhuang section 2) "
            "and its pose (Zhuang eq. 1), against the true points. With the true values the error is the reading "
            "noise (+-30 urad on the joint angles, doubled by the mirror); with the scene's initial guess it is what "
            "calibration must remove.")
    return stats_out


def smooth_dataset(report: Report, dataset: Dataset) -> dict:
    """The joint batch smoother on a dataset, compared with its truth; the numbers and the result."""
    from .graph.smoother import SmootherOptions, smooth

    result = smooth(dataset.log, dataset.scene, SmootherOptions())
    numbers = smoother_sections(report, result, dataset.name, dataset.truth, dataset.truth_parameters)
    numbers["result"] = result
    return numbers


def calibration_section(report: Report, dataset: Dataset) -> dict:
    """``calibrate`` on the multibeam dataset; one-shot against two-stage, free planes against known (Table 1)."""
    from dataclasses import replace

    from .graph.calibration import CalibrationOptions, calibrate, residual_curve
    from .report.calibration import calibration_sections
    from .report.zhuang import known_planes

    log, scene = dataset.log, dataset.scene
    known = known_planes(scene, dataset.truth_parameters)
    options = CalibrationOptions(progress=False)
    result = calibrate(log, scene, options)
    numbers = calibration_sections(report, result, log, dataset.name, residual_curve(log, scene, options),
                                   dataset.truth_parameters)
    truth = {p.name: p.value for p in dataset.truth_parameters.parameters}
    rows, runs = [], {}
    for planes, sc in (("free (the dataset's scene)", scene), ("known (Table 1)", known)):
        for procedure in ("one-shot", "two-stage"):
            run = result if (procedure == "one-shot" and sc is scene) else \
                calibrate(log, sc, replace(options, procedure=procedure))
            z = []
            for p in run.parameters.parameters:
                if p.name in truth and p.sigma is not None and not p.name.endswith(".normal"):
                    error = np.atleast_1d(np.asarray(p.value, float) - np.asarray(truth[p.name], float))
                    if p.name.endswith("_deg"):
                        error = (error + 180.0) % 360.0 - 180.0
                    z += list(error / np.atleast_1d(np.asarray(p.sigma, float)))
            z = np.array(z)
            order = sorted(run.points)
            point_error = np.linalg.norm(np.array([run.points[j] for j in order]) - dataset.truth.position_m[order],
                                         axis=1)
            translation = max(np.linalg.norm(run.parameters[f"{t}.position_m"].value - truth[f"{t}.position_m"])
                              for t in ("T2", "T3"))
            runs[(planes, procedure)] = {"seconds": run.seconds, "z_rms": float(np.sqrt(np.mean(z ** 2))),
                                         "z_max": float(np.max(np.abs(z))), "point_error_mean_m": float(point_error.mean()),
                                         "translation_error_max_m": float(translation),
                                         "rms_whitened": run.parameters.rms_whitened,
                                         "condition_number": run.observability.condition_number}
            r = runs[(planes, procedure)]
            rows.append([planes, procedure, f"{r['seconds']:.2f}", f"{r['rms_whitened']:.3f}", f"{r['z_rms']:.2f}",
                         f"{r['z_max']:.1f}", f"{translation * 1e6:.1f}", f"{r['point_error_mean_m'] * 1e6:.1f}",
                         f"{r['condition_number']:.3g}"])
    s = report.section(f"{dataset.name}: one-shot against two-stage calibration")
    s.table(["planes", "procedure", "time [s]", "whitened RMS", "|error| / sigma, rms", "max",
             "T2/T3 translation error, max [um]", "point error, mean [um]", "condition number"], rows,
            "The same readings calibrated four ways. Errors against the simulation's truth; 'error / sigma' over "
            "every parameter component with a sigma. Two-stage sigmas are conditional on stage 1 (Zhuang's procedure "
            "does not carry the correlation between the stages), which is why its error / sigma is large: its "
            "rotations and mirror parameters come from each tracker alone. With free planes the whole set-up's "
            "orientation rests on the reference tracker's own mirror parameters: the points' world coordinates are "
            "less certain (hundreds of um) although the fit is as good.")
    numbers["procedures"] = runs
    numbers["result"] = result
    return numbers


def montecarlo_section(report: Report, folder: Path = CAMPAIGNS) -> dict:
    """The validation campaigns (100 runs per scenario, too long for the demo), from their kept summary."""
    import json

    summary_path = folder / "summary.json"
    if not summary_path.exists():
        return {}
    summary = json.loads(summary_path.read_text())
    s = report.section("Is the stated uncertainty honest? Monte Carlo validation (100 runs per scenario)")
    s.text(f"{summary.get('note', '')}. The whole report with its plots: {folder / 'report.html'} (in the repository: "
           "docs/montecarlo/report.html). ANEES over the runs against the chi-square 95 % band of the mean; "
           "coverage: the share of errors inside the stated 95 % ellipsoid.")
    rows, out, inconsistent = [], {}, []
    for campaign in summary["campaigns"]:
        title = campaign.get("title", campaign["scenario"])
        for key, method in campaign["methods"].items():
            for quantity in ("path", "parameters"):
                block = method.get(quantity)
                if not isinstance(block, dict) or "anees" not in block:
                    continue
                band = block.get("band") or [float("nan")] * 2
                rows.append([title, method.get("label", key), quantity, f"{block['anees']:.3f}",
                             f"[{band[0]:.3f}, {band[1]:.3f}]", f"{block.get('coverage', float('nan')) * 100:.1f} %",
                             block.get("text", "")])
                out[(title, key, quantity)] = dict(block, scenario=campaign["scenario"])
                if block.get("verdict") != "consistent":
                    inconsistent.append(f"{title}, {method.get('label', key)} ({quantity}): {block.get('text', '')}")
        s.text(f"{title}: {campaign['runs']} runs in {campaign['wall_seconds']:.0f} s on "
               f"{campaign['workers']} {campaign['backend']}.")
    s.table(["campaign", "method", "quantity", "ANEES", "95 % band", "coverage", "verdict"], rows,
            "Not consistent: " + "; ".join(inconsistent) + "." if inconsistent else "Every method is consistent.")
    return out


def run_demo(out: str | os.PathLike, datasets: str | os.PathLike = DATASETS) -> tuple[Path, dict]:
    """Process the shipped datasets and write ``report.html`` into ``out``: its path and each section's numbers."""
    datasets, out = Path(datasets), Path(out)
    stage(f"reading {datasets / 'cube'}")
    cube = load_dataset(datasets / "cube")
    stage(f"reading {datasets / 'multibeam'}")
    multibeam = load_dataset(datasets / "multibeam")
    report = Report("lt-graph demo", "The main job of lt-graph on its shipped datasets (regenerate them as "
                    "datasets/README.md says). Every figure below is computed from the files, not stored.")
    numbers: dict = {}
    stage("cube: readings, first-order covariance")
    numbers["cube"] = cube_section(report, cube)
    stage("cube: kinematic virtual laser tracker (Monte Carlo)")
    numbers["kinematic"] = kinematic_uncertainty_section(report, cube)
    stage("cube: IMM, RMIMM, KF and the manufacturer's approximation (Table II)")
    numbers["filtering"] = filter_comparison_section(report, cube)
    stage("cube: joint batch smoother")
    numbers["cube_smoother"] = smooth_dataset(report, cube)
    if (datasets / "twotrackers").is_dir():
        stage(f"reading {datasets / 'twotrackers'}")
        two = load_dataset(datasets / "twotrackers")
        stage("twotrackers: joint batch smoother (second tracker's pose and latency)")
        numbers["twotrackers_smoother"] = smooth_dataset(report, two)
        numbers["twotrackers"] = two
    stream = datasets / "real" / "look-where-you-work" / "UDP_dyn1_trajectory.csv"
    if stream.is_file():
        from .report.real_data import real_stream_section

        stage(f"real data: importing and smoothing {stream.name} (SpatialAnalyzer T-Probe stream)")
        numbers["real_stream"] = real_stream_section(
            report, stream, out, title="Real data: a Leica T-Probe stream from SpatialAnalyzer, imported and smoothed")
    stage("multibeam: scene and readings")
    numbers["multibeam"] = multibeam_section(report, multibeam)
    stage("multibeam: self-calibration (one-shot, two-stage; free and known planes)")
    numbers["calibration"] = calibration_section(report, multibeam)
    stage("multibeam: Zhuang fig. 7 / 8, distance-only against angle-and-distance calibration")
    from .report.zhuang import zhuang_demo_section

    numbers["zhuang"] = zhuang_demo_section(report)
    stage("multilateration: range-only trackers on three planes (simulated), self-calibration")
    from .report.range_only import range_only_demo_section

    numbers["range_only"] = range_only_demo_section(report)
    numbers["montecarlo"] = montecarlo_section(report)
    path = out / "report.html"
    stage(f"writing {path}")
    report.write(path)
    return path, numbers
