"""Monte Carlo consistency of the joint batch smoother on the cube scenario: is its stated sigma honest?

For each seed: simulate the cube run (noise and latency drawn anew), smooth it, and keep
the per-epoch NEES of the path against truth.  The epochs are the same 1 kHz stamps in
every run, so the ANEES at epoch k is the mean over the N runs, whose 95 % band is
chi2(0.025 / 0.975, 3N) / N.  Printed: the band, the mean ANEES over epochs, the share of
epochs inside the band, the smoother's RMSE and mean sigma against the IMM's per run.

    .venv/bin/python scripts/smoother_montecarlo.py --runs 20 --jobs 2
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
from scipy import stats


def one_run(seed: int, options: dict | None = None) -> dict:
    from lt_graph.graph.smoother import SmootherOptions, consistency, smooth
    from lt_graph.imm.metrics import corner_overshoot_sigmas
    from lt_graph.sim import simulate

    sim = simulate("cube", seed=seed)
    result = smooth(sim.log, sim.scene, SmootherOptions(progress=False, **(options or {})))
    path, filtered = result.path, result.filter_path
    truth = sim.truth.position_at(path.time_s)
    filter_error = filtered.position_m - sim.truth.position_at(filtered.time_s)
    steady = filtered.time_s >= filtered.time_s[0] + 0.5
    latency = result.parameters["T1.latency_s"]
    return {
        "seed": seed,
        "nees": consistency(path, truth),
        "rmse": float(np.sqrt(np.mean(np.sum((path.position_m - truth) ** 2, axis=1)))),
        "sigma": float(path.sigma_m.mean()),
        "imm_rmse": float(np.sqrt(np.mean(np.sum(filter_error[steady] ** 2, axis=1)))),
        "imm_sigma": float(filtered.sigma_m[steady].mean()),
        "latency_z": float((latency.value - sim.truth_parameters["T1.latency_s"].value) / latency.sigma),
        "corners": corner_overshoot_sigmas(path, sim.truth, 0.3, 0.3),
        "imm_corners": corner_overshoot_sigmas(filtered, sim.truth, 0.3, 0.3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--first-seed", type=int, default=100)
    parser.add_argument("--strategy", choices=("viterbi", "imm"), default="viterbi")
    parser.add_argument("--jerk-psd-floor", type=float, help="SmootherOptions.jerk_psd_floor (default: its default)")
    args = parser.parse_args()
    options = {"strategy": args.strategy}
    if args.jerk_psd_floor is not None:
        options["jerk_psd_floor"] = args.jerk_psd_floor
    start = time.perf_counter()
    seeds = range(args.first_seed, args.first_seed + args.runs)
    with ProcessPoolExecutor(args.jobs) as pool:
        runs = list(pool.map(one_run, seeds, [options] * len(seeds)))
    nees = np.array([r["nees"] for r in runs])
    n = len(runs)
    low, high = stats.chi2.ppf([0.025, 0.975], 3 * n) / n
    anees = nees.mean(axis=0)
    print(f"{n} runs of the cube scenario, {nees.shape[1]} epochs each, {time.perf_counter() - start:.0f} s, "
          f"{args.jobs} processes")
    print(f"ANEES per epoch over the runs: 95 % band [{low:.3f}, {high:.3f}]; mean over epochs {anees.mean():.3f}; "
          f"epochs inside the band {np.mean((anees >= low) & (anees <= high)) * 100:.1f} %, above "
          f"{np.mean(anees > high) * 100:.1f} %, below {np.mean(anees < low) * 100:.1f} %")
    print("seed  rmse_um  imm_rmse_um  sigma_um  imm_sigma_um  latency_z")
    for r in runs:
        print(f"{r['seed']:4d}  {r['rmse'] * 1e6:7.2f}  {r['imm_rmse'] * 1e6:11.2f}  {r['sigma'] * 1e6:8.2f}  "
              f"{r['imm_sigma'] * 1e6:12.2f}  {r['latency_z']:9.2f}")
    ratio_sigma = np.mean([r["sigma"] / r["imm_sigma"] for r in runs])
    ratio_rmse = np.mean([r["rmse"] / r["imm_rmse"] for r in runs])
    z = np.array([r["latency_z"] for r in runs])
    print(f"mean sigma / IMM's: {ratio_sigma:.3f}; RMSE / IMM's: {ratio_rmse:.3f}; latency z: mean {z.mean():+.2f}, "
          f"rms {np.sqrt(np.mean(z**2)):.2f} (1 when the latency sigma is honest)")
    corners, imm_corners = np.concatenate([r["corners"] for r in runs]), np.concatenate([r["imm_corners"] for r in runs])
    print(f"corner overshoot (max |e| / sqrt(trace P) within 0.3 s of a true model change, {len(corners)} changes): "
          f"smoother max {np.nanmax(corners):.2f}, above 3: {int(np.sum(corners > 3))} "
          f"(runs with any: {sum(int(np.any(r['corners'] > 3)) for r in runs)}); IMM max {np.nanmax(imm_corners):.2f}, "
          f"above 3: {int(np.sum(imm_corners > 3))}")


if __name__ == "__main__":
    main()
