"""Post-process a kinematic log: how well is the tool point known, where along the path?

What you learn from this example:

* reading a log and its scene with ``lt.read`` (validated, SI inside; a bad file raises
  ``lt.InputError`` naming the file and line) and keeping a part of the log with
  ``log.select(mask)``;
* smoothing the path and every unknown of the scene jointly with ``lt.smooth``;
* the position uncertainty of each epoch: ``result.path.covariance_m2`` is (n, 3, 3) in m^2,
  and sqrt(trace) of it (``result.path.sigma_m``, the scalar of Ulrich's fig. 5 / 6) drawn
  against time and over the path in plan view -- it rises at the ends of the log, in beam
  breaks and where the motion model changes;
* the estimated instrument parameters with their sigmas (``result.parameters``), and
  ``result.warnings``: the quantities the data do not determine (sigma from the prior alone).

Writes ``sigma_along_path.png`` and ``sigma_along_path.csv`` (time, position, sigma) into
``--out``; prints the parameters and the warnings::

    python examples/postprocess_sigma_along_path.py                       # datasets/twotrackers, all 15 s
    python examples/postprocess_sigma_along_path.py --duration 5 --out out/sigma
    python examples/postprocess_sigma_along_path.py my/log.csv --scene my/scene.toml
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import lt_graph as lt  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
NAME = Path(__file__).stem


def format_parameter(p: lt.ParameterEstimate) -> str:
    """``name = value +- sigma`` in the scene's units (m, deg, s), or the reason the sigma is missing."""
    value = np.atleast_1d(np.asarray(p.value, float))
    text = ", ".join(f"{v:.9g}" for v in value)
    if p.sigma is None:
        return f"{p.name} = {text}  (no sigma: {p.reason or 'not determined'})"
    sigma = ", ".join(f"{s:.3g}" for s in np.atleast_1d(np.asarray(p.sigma, float)))
    if p.is_vector:
        return f"{p.name} = [{text}] +- [{sigma}]"
    return f"{p.name} = {text} +- {sigma}"


def plot(time_s: np.ndarray, position_m: np.ndarray, sigma_um: np.ndarray, title: str, path: Path) -> None:
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.8), gridspec_kw={"width_ratios": [1.4, 1]})
    left.plot(time_s, sigma_um, lw=0.8)
    left.set_xlabel("time (s)")
    left.set_ylabel("position sigma sqrt(trace P) (um)")
    left.set_title("sigma against time")
    left.grid(alpha=0.3)
    order = np.argsort(sigma_um)  # the largest sigmas drawn last, on top
    top = float(np.percentile(sigma_um, 99.0))  # the colour scale for the bulk: the few end / corner peaks saturate
    points = right.scatter(position_m[order, 0] * 1e3, position_m[order, 1] * 1e3, c=sigma_um[order], s=3,
                           cmap="viridis", vmin=float(sigma_um.min()), vmax=max(top, float(sigma_um.min()) + 1e-3))
    right.set_aspect("equal", adjustable="datalim")
    right.set_xlabel("x (mm)")
    right.set_ylabel("y (mm)")
    right.set_title("path in plan view, coloured by sigma")
    fig.colorbar(points, ax=right, label="sigma (um)", extend="max")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log", nargs="?", type=Path, default=ROOT / "datasets" / "twotrackers" / "log.csv",
                        help="kinematic log (default: datasets/twotrackers/log.csv)")
    parser.add_argument("--scene", type=Path, default=None, help="scene file (default: scene.toml beside the log)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="keep only the first S seconds of the log (from its first time stamp)")
    parser.add_argument("--out", type=Path, default=Path("out") / "examples" / NAME, help="output folder")
    args = parser.parse_args(argv)
    scene_path = args.scene or args.log.with_name("scene.toml")

    try:
        log, scene = lt.read(args.log, scene_path)
    except lt.InputError as err:
        print(err, file=sys.stderr)
        return 2
    if args.duration is not None:
        log = log.select(log.time_s <= log.time_s[0] + args.duration)
    print(f"{args.log}: {len(log)} readings of {', '.join(log.tracker_ids)} over "
          f"{log.time_s[-1] - log.time_s[0]:.3f} s")

    start = time.perf_counter()
    result = lt.smooth(log, scene)
    path = result.path
    sigma_um = path.sigma_m * 1e6  # sqrt(trace(covariance_m2)) per epoch
    worst = int(np.argmax(sigma_um))
    print(f"smoothed {len(path)} epochs in {time.perf_counter() - start:.1f} s; position sigma median "
          f"{np.median(sigma_um):.2f} um, min {sigma_um.min():.2f} um, max {sigma_um[worst]:.2f} um "
          f"(at t = {path.time_s[worst]:.4f} s)")

    print("estimated parameters (value +- sigma, in m / deg / s):")
    for p in result.parameters.parameters:
        print("  " + format_parameter(p))
    if result.parameters.rms_whitened is not None:
        print(f"  whitened residual RMS: {result.parameters.rms_whitened:.3f}")
    print("warnings:" if result.warnings else "warnings: none")
    for warning in result.warnings:
        print("  " + warning)

    args.out.mkdir(parents=True, exist_ok=True)
    figure = args.out / f"{NAME}.png"
    plot(path.time_s, path.position_m, sigma_um, f"{args.log.parent.name}/{args.log.name}: position sigma along "
         f"the path ({len(path)} epochs)", figure)
    table = args.out / f"{NAME}.csv"
    np.savetxt(table, np.column_stack([path.time_s, path.position_m, sigma_um]), delimiter=",",
               fmt=["%.7f", "%.10f", "%.10f", "%.10f", "%.4f"], header="time_s,x_m,y_m,z_m,sigma_um", comments="")
    print(f"wrote {figure} and {table}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
