"""The command line: parse arguments, call the library, map errors to exit codes.

Exit status (formats spec section 4): 0 done; 2 the input is wrong (message
``FILE:LINE: what is wrong``, no traceback, no partial output); 1 anything else.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from pathlib import Path

from . import __version__  # (the package itself: no API import)
from .errors import InputError


def _multilateration_options(args) -> dict:
    """``--trackers``, ``--ranges``, ``--planes``: options of the multilateration scenario only."""
    given = {key: getattr(args, key) for key in ("trackers", "ranges", "planes") if getattr(args, key) is not None}
    if given and args.scenario != "multilateration":
        raise InputError("--" + next(iter(given)), "applies to the multilateration scenario only")
    return given


def _simulate(args) -> None:
    from .sim import simulate, write_simulation

    options = _multilateration_options(args)
    if args.duration is not None:
        if args.scenario not in ("cube", "twotrackers"):
            raise InputError("--duration", "applies to the kinematic scenarios (cube, twotrackers)")
        from .sim.cube import cube_trajectory

        options["duration_scale"] = min(1.0, args.duration / cube_trajectory().duration)
    if args.white_jerk is not None:
        if args.scenario not in ("cube", "twotrackers"):
            raise InputError("--white-jerk", "applies to the kinematic scenarios (cube, twotrackers)")
        from .sim.process_noise import WhiteJerkMotion

        corner = 2.0 if args.white_jerk_corner is None else args.white_jerk_corner
        options["motion"] = WhiteJerkMotion(args.white_jerk, corner_hz=corner)
    elif args.white_jerk_corner is not None:
        raise InputError("--white-jerk-corner", "needs --white-jerk")
    if args.points_per_plane is not None:
        if args.scenario not in ("multibeam", "multilateration"):
            raise InputError("--points-per-plane", "applies to the multibeam and multilateration scenarios only")
        options["points_per_plane"] = args.points_per_plane
    simulation = simulate(args.scenario, seed=args.seed, **options)
    faults = None
    if args.beam_breaks or args.outliers:
        import numpy as np

        from .sim.faults import with_faults

        try:  # a stream of its own: the same seed gives the same clean readings with or without faults
            simulation, faults = with_faults(simulation, np.random.default_rng([args.seed, 8]),
                                             beam_break_count=args.beam_breaks or 0,
                                             outlier_fraction=args.outliers or 0.0)
        except ValueError as err:
            raise InputError("--beam-breaks", str(err)) from None
    paths = write_simulation(args.out, simulation)
    if faults is not None:
        from .sim.faults import write_faults

        paths.append(Path(args.out) / "faults.csv")
        write_faults(paths[-1], faults, simulation.log)
    for path in paths:
        print(path)


def _demo(args) -> None:
    from .demo import DATASETS, run_demo

    datasets = Path(args.datasets) if args.datasets else DATASETS
    if not (datasets / "cube").is_dir() or not (datasets / "multibeam").is_dir():
        raise InputError(str(datasets), "has no cube/ and multibeam/ datasets (see datasets/README.md)")
    path, _ = run_demo(args.out, datasets)
    print(path)


def _check(args) -> None:
    import numpy as np

    from .io.inputs import read_inputs

    inputs = read_inputs(args.log, args.scene)
    log, scene = inputs.log, inputs.scene
    print(f"{args.log}: {len(log)} readings, {log.time_s[0]:.6f} to {log.time_s[-1]:.6f} s")
    for k, tracker_id in enumerate(log.tracker_ids):
        rows = log.tracker == k
        present = [name for name in ("range_m", "azimuth_rad", "zenith_rad", "x_m", "y_m", "z_m")
                   if np.any(~np.isnan(getattr(log, name)[rows]))]
        print(f"  {tracker_id}: {int(rows.sum())} readings ({', '.join(present) or 'none'})")
    print(f"  {len(log.point_ids)} static points, {int(log.kinematic.sum())} kinematic readings")
    print(f"{args.scene}: {len(scene.trackers)} trackers (reference {scene.reference.id}), {len(scene.planes)} planes, "
          f"motion models {', '.join(scene.motion.models) if scene.motion else 'none'}")


def _import(args) -> None:
    from . import api
    from .io.atomic import write_text
    from .io.inputs import read_inputs
    from .io.log import read_log

    result = api.import_file(args.input, args.format, tracker=args.tracker, keep_repeats=args.keep_repeats,
                             rate_hz=args.rate, columns=args.columns, mapping=args.mapping,
                             length_unit=args.length_unit, angle_unit=args.angle_unit, delimiter=args.delimiter,
                             decimal=args.decimal, keep_nominal=args.keep_nominal)
    for note in result.notes:
        print(f"lt-graph: import: {note}", file=sys.stderr)
    log = result.to_log()
    scene_text = api.starter_scene(log, instrument=args.instrument) if args.scene_out else None
    out = Path(args.out)
    staged_log = out.with_name(f".{out.name}.{os.getpid()}.tmp")
    staged_scene = None
    try:  # staged, checked as `check` would, then renamed: a failure leaves nothing written
        result.write(staged_log)
        if scene_text is not None:
            scene_out = Path(args.scene_out)
            staged_scene = scene_out.with_name(f".{scene_out.name}.{os.getpid()}.tmp.toml")
            write_text(staged_scene, scene_text)
        try:
            read_inputs(staged_log, staged_scene) if staged_scene is not None else read_log(staged_log)
        except InputError as err:  # the importer let through what the log refuses: a defect here, not the input
            raise RuntimeError(f"the imported log of {args.input} fails its own check ({err.message}, row from "
                               f"{args.input}:{_input_line(result, err.line)})") from None
        os.replace(staged_log, out)
        if staged_scene is not None:
            os.replace(staged_scene, args.scene_out)
    finally:
        for path in (staged_log, staged_scene):
            if path is not None and path.exists():
                path.unlink()
    print(f"lt-graph: import: {len(result)} readings written ({result.repeats_dropped} repeated samples dropped)",
          file=sys.stderr)
    print(out)
    if args.scene_out:
        print(args.scene_out)


def _input_line(result, log_line: int | None) -> str:
    """The input file's line of a row of the staged log (its rows follow the import's order)."""
    if log_line is None:
        return "?"
    header = 1 + len(result.notes) + 1 + 1  # the format line, the comments, the header
    k = log_line - header - 1
    return str(int(result.line[k])) if 0 <= k < len(result.line) else "?"


def _init(args) -> None:
    from . import api
    from .io.atomic import write_text
    from .io.log import read_log

    text = api.starter_scene(read_log(args.log), instrument=args.instrument)
    write_text(args.out, text)
    print(args.out)


def _filter(args) -> None:
    from .imm import run_filter
    from .io.inputs import read_inputs
    from .io.path import write_path

    inputs = read_inputs(args.log, args.scene)
    if not inputs.log.kinematic.any():
        raise InputError(args.log, "has no kinematic readings (every row names a static point): nothing to filter")
    estimate = run_filter(inputs.log, inputs.scene, args.method)
    path = Path(args.out) / "path.csv"
    write_path(path, estimate)
    print(path)


def _smooth(args) -> None:
    from . import api

    log, scene = api.read(args.log, args.scene)
    result = api.smooth(log, scene, strategy=args.strategy, robust=args.robust, gap_epoch_s=args.gap_epochs,
                        progress=True, segments=args.segments, scheduler=args.scheduler,
                        rest_speed_m_s=args.rest_speed, **_noise_keyword(args))
    _warn(result.warnings)
    out = Path(args.out)
    written = result.write(out, title=f"lt-graph smooth: {args.log}")
    if args.robust:
        from .graph.downweighting import reading_weights, write_residuals

        write_residuals(out / "residuals.csv", reading_weights(result.details, log), log)
        written.insert(-1, out / "residuals.csv")
    for path in written:
        print(path)


def _calibrate(args) -> None:
    from . import api

    log, scene = api.read(args.log, args.scene)
    result = api.calibrate(log, scene, procedure=args.procedure, measurements=args.measurements, progress=True,
                           **_noise_keyword(args))
    _warn(result.warnings)
    for path in result.write(args.out, title=f"lt-graph calibrate: {args.log}"):
        print(path)


def _noise_keyword(args) -> dict:
    """``{"noise": args.noise}`` for ``--noise estimate``; nothing for the default (the scene's noise), which is what
    the API does without the keyword."""
    return {"noise": args.noise} if args.noise != "scene" else {}


def _validate(args) -> None:
    import numpy as np

    from . import api

    log, scene = api.read(args.log, args.scene)
    epochs = len(np.unique(log.time_s[log.kinematic])) if log.kinematic.any() else int((~log.kinematic).sum())
    if args.folds > epochs:
        raise InputError("--folds", f"{args.folds} folds of {epochs} {'epochs' if log.kinematic.any() else 'readings'}"
                         f": at most {epochs}")
    result = api.validate(log, scene, folds=args.folds, noise=args.noise, gap_epoch_s=args.gap_epochs,
                          robust=args.robust, progress=True, rest_speed_m_s=args.rest_speed)
    s = result.statistics
    if s["n"]:
        print(f"lt-graph: validate: {s['n']} held-out readings (dof {s['dof']}): mean NIS {s['nis_mean']:.3f} "
              f"(chi-square {s['chi2_mean']:.3g}), median {s['nis_median']:.3f} ({s['chi2_median']:.3g}), 95th "
              f"percentile {s['nis_p95']:.3f} ({s['chi2_p95']:.3g}): {result.verdict}", file=sys.stderr)
    for path in result.write(args.out, title=f"lt-graph validate: {args.log}"):
        print(path)


def _observability(args) -> None:
    from . import api

    log, scene = api.read(args.log, args.scene)
    result = api.observability(log, scene, measurements=args.measurements)
    for text in result.describe():
        print(f"lt-graph: warning: not determined by the data: {text}", file=sys.stderr)
    for text in result.findings:
        print(f"lt-graph: note: {text}", file=sys.stderr)
    print(result.write(args.out))


def _replay(args) -> None:
    from .graph.smoother import SmootherOptions
    from .replay import ReplayOptions, replay

    smoother = SmootherOptions(progress=False, robust=args.robust, gap_epoch_s=args.gap_epochs)
    extra = {}
    if args.noise_from is not None:
        if not Path(args.noise_from).is_file():
            raise InputError(args.noise_from, "no such file")
        extra["noise_from"] = args.noise_from
    summary = replay(args.log, args.scene, args.lag, args.out, args.parameters,
                     ReplayOptions(smoother=smoother, settle_max_s=args.warm_up_max, engine=args.engine), **extra)
    print(summary.path)
    if summary.parameters_path is not None:
        print(summary.parameters_path)
    if getattr(summary, "interrupted", False):
        print("lt-graph: interrupted: path.csv holds the epochs emitted so far", file=sys.stderr)


def _multilateration_arguments(p) -> None:
    p.add_argument("--trackers", type=int, choices=(3, 4), help="multilateration: range-only trackers (default 3)")
    p.add_argument("--ranges", choices=("relative", "absolute"),
                   help="multilateration: interferometer counts with unknown offsets, or absolute distances "
                   "(default relative)")
    p.add_argument("--planes", choices=("known", "free", "none"),
                   help="multilateration: planes known and held, estimated, or no plane (default known)")


def _montecarlo(args) -> None:
    from .montecarlo import run_and_write

    options = _multilateration_options(args)
    if args.duration is not None:
        options["duration_scale"] = args.duration
    if args.rate_scale is not None:
        options["rate_scale"] = args.rate_scale
    if args.points_per_plane is not None:
        options["points_per_plane"] = args.points_per_plane
    if args.noise != "scene":
        options["noise"] = args.noise
    try:
        _, paths = run_and_write(args.scenario, args.runs, args.out, jobs=args.jobs, scheduler=args.scheduler,
                                 options=options or None, first_seed=args.first_seed)
    except ValueError as err:
        raise InputError(args.scenario, str(err)) from None
    for path in paths:
        print(path)


def _warn(warnings) -> None:
    for warning in warnings:
        print(f"lt-graph: warning: {warning}", file=sys.stderr)


def _fault_arguments(p, robust_note: str) -> None:
    """``--robust`` and ``--gap-epochs``, shared by smooth and replay (``robust_note``: what the loss writes)."""
    p.add_argument("--robust", choices=("huber", "cauchy"), help="robust loss on the reading factors" + robust_note)
    p.add_argument("--gap-epochs", type=_positive_float, metavar="SECONDS",
                   help="epochs without readings at most SECONDS apart inside longer gaps (beam breaks): path.csv "
                   "then has rows, and sigmas, through them (default: none, a gap is one motion interval)")


def _rest_argument(p) -> None:
    p.add_argument("--rest-speed", type=_positive_float, metavar="M_S",
                   help="stand-stills (the smoothed speed below M_S m/s for 0.2 s or more) get a motion mode of their "
                   "own, 'rest' (CV kinematics, its own density: motion.psd.rest, estimated with --noise estimate; "
                   "it replaces the estimate's densities scheduled by speed, motion.speed_scale.*); default: none")


def _noise_argument(p) -> None:
    p.add_argument("--noise", choices=("scene", "estimate"), default="scene",
                   help="the reading noise: the scene's sigmas (and the log's own per-reading noise; default), or "
                   "estimated from the log itself (each tracker's sigmas, the time-stamp term, the motion densities; "
                   "written to parameters.json with their sigmas)")


def _fold_count(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer of at least 2, got {text}") from None
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be an integer of at least 2 (each fold holds out 1/K of the epochs), "
                                         f"got {text}")
    return value


def _finite_number(text: str, what: str, accepted) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}") from None
    if not accepted(value) or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text}")
    return value


def _positive_float(text: str) -> float:
    return _finite_number(text, "a positive number", lambda v: v > 0)


def _nonnegative_float(text: str) -> float:
    return _finite_number(text, "a number >= 0", lambda v: v >= 0)


def _rate(text: str) -> float | str:
    if text.strip().lower() == "auto":
        return "auto"
    try:
        return _positive_float(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be a positive number or 'auto', got {text}") from None


def _fraction(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text}") from None
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be a number in (0, 1], got {text}")
    return value


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    from .sim import SCENARIOS

    parser = argparse.ArgumentParser(prog="lt-graph", description="Laser-tracker metrology in a factor graph.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = commands.add_parser("simulate", help="write log.csv, scene.toml, truth.csv for a built-in scenario",
                            description="Simulate a built-in scenario: cube (Ulrich section IV: one tracker at "
                            "1 kHz following a reflector on a cube), multibeam (Zhuang et al. section 4.1: three "
                            "trackers, three planes), twotrackers (the cube read by a second tracker of unknown pose) "
                            "or multilateration (range-only trackers on points of three planes). Writes log.csv, "
                            "scene.toml, truth.csv, truth_parameters.json.")
    p.add_argument("scenario", choices=SCENARIOS)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--points-per-plane", type=_positive_int,
                   help="multibeam: points per plane (default 30); multilateration (default 8)")
    _multilateration_arguments(p)
    p.add_argument("--duration", type=_positive_float, help="cube, twotrackers: seconds of the path (default: all of it)")
    p.add_argument("--white-jerk", type=_positive_float, metavar="PSD",
                   help="cube, twotrackers: the target also moves by white jerk of this density [m^2/s^5] per axis, "
                   "the smoother's own CA/CT process noise (truth_parameters.json: motion.white_jerk_psd)")
    p.add_argument("--white-jerk-corner", type=_nonnegative_float, metavar="HZ",
                   help="below this frequency a restoring term holds the white jerk near the path (default 2; "
                   "0: none, the position wanders as PSD T^5 / 20)")
    p.add_argument("--beam-breaks", type=_positive_int, metavar="N",
                   help="interrupt the beam N times for 0.05 to 2 s (log-uniform) while the target moves on; "
                   "the gaps go to faults.csv")
    p.add_argument("--outliers", type=_fraction, metavar="FRACTION",
                   help="move this fraction of the readings by 0.1 to 5 mm (log-uniform, random 3-D direction); "
                   "the corrupted rows go to faults.csv")
    p.set_defaults(run=_simulate)

    p = commands.add_parser("import", help="a tracker's or SpatialAnalyzer's file to an lt-graph log (and a scene)",
                            description="Read a SpatialAnalyzer ASCII export or UDP stream (sa), Leica emScon / LMF "
                            "results (emscon), T-Mac / tracker-software CSV (tmac) or any delimited text (delimited, "
                            "with --columns or --mapping) and write an lt-graph log v1 that `check` accepts; with "
                            "--scene-out also a starter scene. auto detects the format and says which it chose. "
                            "Every decision (units, confidence level, rows dropped) is said on stderr and written as "
                            "a comment at the head of the log.")
    p.add_argument("format", choices=("auto", "sa", "emscon", "tmac", "delimited"))
    p.add_argument("input")
    p.add_argument("--out", required=True, help="the log to write")
    p.add_argument("--tracker", default="T1", help="tracker id for files that name none (default T1)")
    p.add_argument("--scene-out", metavar="SCENE", help="also write a starter scene (guesses commented)")
    p.add_argument("--instrument", help="tracker class for the starter scene's noise (e.g. leica-at960), when the "
                   "file carries no uncertainties")
    p.add_argument("--keep-repeats", action="store_true",
                   help="keep repeated stale samples (identical readings while the target moves); default: dropped")
    p.add_argument("--keep-nominal", action="store_true",
                   help="sa: keep an export's nominal points (no time stamp, no uncertainty: constructed, not measured)")
    p.add_argument("--rate", type=_rate, metavar="HZ",
                   help="re-stamp rows evenly at HZ within each time stamp (for stamps coarser than the sample rate); "
                   "'auto': each stamp's rows spread evenly up to the next stamp (a feed whose rate varies)")
    p.add_argument("--columns", metavar="SPEC", help="delimited: the columns, e.g. 'time:s,x:mm,y:mm,z:mm'")
    p.add_argument("--mapping", metavar="TOML", help="delimited: a mapping file (docs/formats.md)")
    p.add_argument("--length-unit", choices=("m", "mm", "um", "in", "ft"),
                   help="the file's length unit where it does not state one")
    p.add_argument("--angle-unit", choices=("rad", "deg", "gon"), help="the file's angle unit where it does not "
                   "state one")
    p.add_argument("--delimiter", help="delimited: the field separator (default: detected)")
    p.add_argument("--decimal", choices=(".", ","), help="delimited: the decimal mark (default: detected)")
    p.set_defaults(run=_import)

    p = commands.add_parser("init", help="a starter scene for a log: every tracker found, guesses commented",
                            description="Write a scene for LOG: each tracker it reads, its model guessed from the "
                            "columns, noise from the log's own uncertainties or a manufacturer specification "
                            "(--instrument), a [motion] block for kinematic logs; every guessed value is commented.")
    p.add_argument("log")
    p.add_argument("--out", required=True, help="the scene to write")
    p.add_argument("--instrument", help="tracker class for the noise (e.g. leica-at960)")
    p.set_defaults(run=_init)

    p = commands.add_parser("filter", help="forward filtering of a kinematic log: path.csv",
                            description="Forward filtering (Ulrich section III-IV): imm and rmimm run the scene's "
                            "[motion] models (CV, CA in Kalman filters, CT in an unscented filter) with the reading "
                            "model of eq. 1, 19, 21; kf is one constant-velocity Kalman filter with the manufacturer's "
                            "specification (20 um/m) as its measurement model; approx is that specification alone. "
                            "Writes path.csv with mode_* probabilities for imm and rmimm.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--method", required=True, choices=("imm", "rmimm", "kf", "approx"))
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.set_defaults(run=_filter)

    p = commands.add_parser("smooth", help="joint batch smoothing and estimation: path.csv, parameters.json, report",
                            description="One factor graph over the whole path and every unknown of the scene "
                            "(poses, latencies, range offsets, alignment, planes), solved by Levenberg-Marquardt, "
                            "with marginal covariances. Writes path.csv (kinematic logs), parameters.json and "
                            "report.html.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--strategy", choices=("viterbi", "imm"), default="viterbi",
                   help="motion-model switching: the IMM's most probable mode per interval (imm), or that solution's "
                   "modes re-estimated from the smoothed states (viterbi, default)")
    _fault_arguments(p, "; writes residuals.csv (whitened residual, weight and down-weighted flag of every reading)")
    p.add_argument("--segments", type=_positive_int, metavar="K",
                   help="solve over K segments of the path (each eliminates its epochs onto its ends and the "
                   "unknowns: the same solution, the memory of one segment per worker)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="run the segments on this dask.distributed scheduler "
                   "(default: 2 segments per worker thread unless --segments)")
    _noise_argument(p)
    _rest_argument(p)
    p.set_defaults(run=_smooth)

    p = commands.add_parser("calibrate", help="static / multi-beam self-calibration: parameters.json, "
                            "observability.json, report", description="Self-calibration from static readings of "
                            "points (Zhuang et al. section 3): tracker poses, beam-length offsets, gimbal-mirror or "
                            "alignment parameters and planes (known or free, as the scene says), points as nuisance. "
                            "Writes parameters.json (unbounded sigmas null, with the reason), observability.json and "
                            "report.html.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--procedure", choices=("one-shot", "two-stage"), default="one-shot",
                   help="one joint solve (default), or the paper's two stages (each tracker alone, then translations "
                   "and beam-length offsets)")
    p.add_argument("--measurements", choices=("angles-and-distance", "distance"), default="angles-and-distance",
                   help="use the angles as measurements (default) or the distances only (fig. 7 against fig. 8)")
    _noise_argument(p)
    p.set_defaults(run=_calibrate)

    p = commands.add_parser("validate", help="held-out validation of the stated uncertainty, without truth: "
                            "validation.json, report", description="K-fold validation without truth: each fold "
                            "holds out the readings of every K-th epoch (interleaved; static points: one of a point's "
                            "readings where the point keeps enough others), smooths the rest with an epoch at each "
                            "held-out stamp, and predicts each held-out reading with its covariance (the smoothed "
                            "marginal through the reading Jacobian, plus the reading noise). The NIS of every "
                            "held-out reading against chi-square (mean, median, 95th percentile, overall and per "
                            "speed band), a QQ plot and a verdict: validation.json and report.html.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--folds", type=_fold_count, default=5, metavar="K",
                   help="the number of folds, at least 2 and at most the log's epochs (default 5)")
    _noise_argument(p)
    _rest_argument(p)
    _fault_arguments(p, " in every fold")
    p.set_defaults(run=_validate)

    p = commands.add_parser("observability", help="observability.json of a static log without solving",
                            description="Rank, condition number, singular values and named null space of the "
                            "measurement Jacobian at the scene's values (priors left out; points eliminated), as "
                            "formats spec section 3 defines them.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--measurements", choices=("angles-and-distance", "distance"), default="angles-and-distance")
    p.set_defaults(run=_observability)

    p = commands.add_parser("replay", help="fixed-lag smoothing of a log as if it streamed: path.csv as it goes",
                            description="Read LOG as a stream, run the IMM front end online and the smoother's factors "
                            "in a fixed-lag window; each epoch is written to path.csv (smoothed value, marginal "
                            "covariance) when it leaves the window, flushed at least every second of log time. "
                            "Ctrl-C / SIGTERM leave a valid path.csv of what was emitted.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.add_argument("--lag", required=True, type=float, metavar="SECONDS", help="the window's length in log time")
    _fault_arguments(p, " (no residuals.csv)")
    p.add_argument("--warm-up-max", type=float, default=30.0, metavar="SECONDS",
                   help="longest warm-up in log time: no epoch leaves the window before the tracker poses, alignment "
                        "or planes estimated online are settled (default 30; 0: none)")
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--parameters", help="parameters.json of an earlier smooth / calibrate run: the instruments' "
                   "values and covariances as priors")
    p.add_argument("--noise-from", metavar="PARAMETERS_JSON",
                   help="parameters.json of an earlier smooth / calibrate --noise estimate run: the reading noise "
                   "(a + b d, the time-stamp term), motion densities, Student-t shapes and speed scales estimated there "
                   "instead of the scene's")
    p.add_argument("--engine", choices=("batched", "isam2"), default="batched",
                   help="the window: re-solved from flat arrays (batched, default; static points, Leica-corrected "
                   "and gimbal-mirror trackers use isam2) or updated incrementally in ISAM2")
    p.set_defaults(run=_replay)

    p = commands.add_parser("montecarlo", help="Monte Carlo validation of the stated uncertainties: report.html",
                            description="Simulate RUNS seeds of a built-in scenario, run filter, smooth and calibrate "
                            "as applicable, and score the errors against the stated covariances: NEES / ANEES against "
                            "the chi-square 95 % bands, coverage of the 95 % ellipsoids, RMSE. Writes report.html and "
                            "results.json.")
    p.add_argument("scenario", choices=SCENARIOS)
    p.add_argument("--runs", required=True, type=_positive_int)
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--jobs", type=_positive_int, help="local processes (default: every CPU)")
    p.add_argument("--scheduler", metavar="ADDRESS", help="a dask.distributed scheduler to run on instead")
    p.add_argument("--first-seed", type=int, default=1000, help="seed of the first run (default 1000, away from the "
                   "shipped datasets' seed)")
    p.add_argument("--duration", type=float, metavar="FRACTION", help="cube, twotrackers: fraction of the path")
    p.add_argument("--rate-scale", type=float, metavar="FRACTION",
                   help="cube, twotrackers: the trackers' rates as a fraction of the scenario's (e.g. 0.25: 250 Hz)")
    p.add_argument("--points-per-plane", type=_positive_int, help="multibeam, multilateration: points per plane")
    p.add_argument("--noise", choices=("scene", "estimate"), default="scene",
                   help="cube, twotrackers: the smoother's noise and motion densities, the scene's (default) or "
                   "estimated from each run's log")
    _multilateration_arguments(p)
    p.set_defaults(run=_montecarlo)

    p = commands.add_parser("check", help="validate a log against its scene and summarise them",
                            description="Read and validate LOG and SCENE as every estimating command does; "
                            "print a summary. Exit 2 with FILE:LINE: message on the first problem.")
    p.add_argument("log")
    p.add_argument("--scene", required=True)
    p.set_defaults(run=_check)

    p = commands.add_parser("demo", help="process the shipped datasets into out/demo/report.html",
                            description="Run the main job on the shipped datasets and write report.html.")
    p.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    p.add_argument("--datasets", help="folder holding cube/ and multibeam/ (default: the shipped datasets)")
    p.set_defaults(run=_demo)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.run(args)
    except InputError as err:
        print(f"lt-graph: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("lt-graph: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 1
    except Exception as err:  # noqa: BLE001 - the last resort: a bug, not the user's input
        if os.environ.get("LT_GRAPH_DEBUG"):
            traceback.print_exc()
        print(f"lt-graph: internal error: {type(err).__name__}: {err} (set LT_GRAPH_DEBUG=1 for the traceback)",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
