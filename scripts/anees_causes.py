"""Why is the smoother's ANEES about 2.5, not 3?  Monte Carlo campaigns of SmootherOptions variants (issue 17).

For each scenario (cube, twotrackers; the campaigns' default share of the path, 0.15) and each variant of
:class:`lt_graph.graph.smoother.SmootherOptions` below, seeds ``first_seed .. first_seed + N - 1`` are simulated
(:func:`lt_graph.sim.simulate`, the same draws for every variant), smoothed, and scored as
:func:`lt_graph.montecarlo.runs.run_one` scores the smoother (NEES of every epoch against the truth, settle 0):
ANEES averaged over the epochs with the per-epoch 95 % band ``chi2(3N) / N``
(:func:`lt_graph.montecarlo.stats.path_summary`), the RMSE (rms over the runs), the mean sigma, the ANEES over
the epochs of each true mode, and the share of epochs whose smoothed mode (one-hot path columns) is the true
one.  Writes ``DIR/results.json`` and ``DIR/table.md``; prints the table.

    .venv/bin/python scripts/anees_causes.py --seeds 24 --out out/anees_causes
    .venv/bin/python scripts/anees_causes.py --seeds 4 --variants default,floor10 --scenarios cube --out /tmp/x
    .venv/bin/python scripts/anees_causes.py --seeds 24 --variants kinematic_modes --out out/anees_causes_kinematic
    .venv/bin/python scripts/anees_causes.py --modes data,2,3 --out out/anees_causes   # mode labels vs truth
    .venv/bin/python scripts/anees_causes.py --theory --out /tmp/x   # ANEES of white-noise smoothers, no jerk (~5 min)

Variants (``--variants``, comma-separated names of :data:`VARIANTS`):
``default``; ``floor10`` (jerk_psd_floor 0: CA's density is the scene's own, 10 on these scenes, and CT's
``max(ct, ca)`` = 10); ``margin0`` (manoeuvre_margin_s 0); ``ctscene`` (CT's density the scene's 0.01, not
raised to CA's); ``imm`` (strategy imm: the IMM's modes, no Viterbi); ``kinematic_modes`` (the Viterbi pass
replaced, by a monkeypatch in the worker, by the arg-max of :func:`lt_graph.graph.mode_posterior.kinematic_costs`'
posterior); and combinations.  Findings: ``docs/anees.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np

#: name -> (SmootherOptions fields, what it tests)
VARIANTS = {
    "default": ({}, "viterbi, jerk floor 40, margin 0.02 s, psd ct = max(ct, ca)"),
    "floor10": ({"jerk_psd_floor": 0.0}, "CA (and CT) jerk density the scene's 10, not 40"),
    "floor20": ({"jerk_psd_floor": 20.0}, "jerk floor 20"),
    "floor25": ({"jerk_psd_floor": 25.0}, "jerk floor 25"),
    "floor30": ({"jerk_psd_floor": 30.0}, "jerk floor 30"),
    "margin0": ({"manoeuvre_margin_s": 0.0}, "no widening of manoeuvres"),
    "ctscene": ({"psd": {"ct": 0.01}}, "CT's density the scene's 0.01 (not raised to CA's)"),
    "imm": ({"strategy": "imm"}, "the IMM's modes (no Viterbi re-estimation)"),
    "imm_floor10": ({"strategy": "imm", "jerk_psd_floor": 0.0}, "imm + floor 10"),
    "floor10_margin0": ({"jerk_psd_floor": 0.0, "manoeuvre_margin_s": 0.0}, "floor 10 + margin 0"),
    "floor10_ctscene": ({"jerk_psd_floor": 0.0, "psd": {"ct": 0.01}}, "floor 10 + CT 0.01"),
    "floor20_margin0": ({"jerk_psd_floor": 20.0, "manoeuvre_margin_s": 0.0}, "floor 20 + margin 0"),
    "imm_floor20": ({"strategy": "imm", "jerk_psd_floor": 20.0}, "imm + floor 20"),
    "imm_ctscene": ({"strategy": "imm", "psd": {"ct": 0.01}}, "imm + CT 0.01"),
    # the re-estimated modes from the kinematic posterior (lt_graph.graph.mode_posterior), not the Viterbi pass
    "kinematic_modes": ({}, "viterbi pass replaced by the arg-max of the kinematic mode posterior (+ margin)"),
    "rest": ({"rest_speed_m_s": 2e-3}, "the rest mode below 2 mm/s (its density CV's 1e-4 of the scene's)"),
    # the noise and the motion densities estimated from each run's log (lt_graph.graph.noise_estimation)
    "estimate": ({"noise": "estimate"}, "noise and densities estimated from the log (estimate_noise)"),
    "estimate_rest": ({"noise": "estimate", "rest_speed_m_s": 5e-3}, "estimated, with the rest mode below 5 mm/s"),
    "estimate_nomatch": ({"noise": "estimate_nomatch"}, "estimated, without the held-out density match"),
}
DEFAULT_VARIANTS = ("default", "floor10", "floor20", "floor25", "floor30", "margin0", "ctscene", "imm", "imm_floor20",
                    "floor20_margin0")
MODES = ("cv", "ca", "ct")


def _use_kinematic_modes() -> None:
    """Monkeypatch (this worker only): the smoother's mode re-estimation by the kinematic posterior's arg-max."""
    from lt_graph.graph import smoother as S
    from lt_graph.graph.mode_posterior import kinematic_costs, posterior_modes

    def reestimated(states, times, motion, scene, log, options):
        modes = posterior_modes(kinematic_costs(states), scene.motion.transition_matrix, tuple(scene.motion.models))
        return S.widen_manoeuvres(modes, times, options.manoeuvre_margin_s)

    S.reestimated_modes = reestimated


def one_run(scenario: str, seed: int, variant: str, duration_scale: float) -> dict:
    from lt_graph.graph.smoother import SmootherOptions, smooth
    from lt_graph.imm import metrics
    from lt_graph.sim import simulate

    sim = simulate(scenario, seed=seed, duration_scale=duration_scale)
    if variant == "kinematic_modes":
        _use_kinematic_modes()
    start = time.perf_counter()
    fields = dict(VARIANTS[variant][0])
    try:
        if fields.get("noise") in ("estimate", "estimate_nomatch"):
            from lt_graph.graph.noise_estimation import estimate_noise

            fields["noise"] = estimate_noise(sim.log, sim.scene, SmootherOptions(progress=False, **{
                k: v for k, v in fields.items() if k != "noise"}),
                match_densities=fields["noise"] == "estimate").model
        result = smooth(sim.log, sim.scene, SmootherOptions(progress=False, **fields))
    except Exception as err:  # noqa: BLE001 - reported, not fatal
        return {"scenario": scenario, "seed": seed, "variant": variant, "error": f"{type(err).__name__}: {err}"}
    path = result.path
    keep = np.ones(len(path.time_s), bool)
    truth_mode = sim.truth.mode_at(path.time_s)
    label = np.array(MODES)[np.argmax(np.column_stack([path.modes[m] for m in MODES]), axis=1)]
    return {"scenario": scenario, "seed": seed, "variant": variant, "seconds": time.perf_counter() - start,
            "time_s": np.asarray(path.time_s), "nees": np.asarray(metrics.nees(path, sim.truth)),
            "rmse": float(metrics.rmse(path, sim.truth, keep)), "sigma": float(metrics.mean_sigma(path, keep)),
            "truth_mode": truth_mode, "mode_share_right": float(np.mean(label == truth_mode)),
            "label_share": {m: float(np.mean(label == m)) for m in MODES}}


def summarise(runs: list[dict]) -> dict:
    from lt_graph.montecarlo.stats import path_summary

    good = [r for r in runs if "error" not in r]
    s = path_summary([r["time_s"] for r in good], [r["nees"] for r in good], [r["rmse"] for r in good],
                     [r["sigma"] for r in good])
    nees, modes = np.vstack([r["nees"] for r in good]), np.vstack([r["truth_mode"] for r in good])
    return {"runs": len(good), "failed": len(runs) - len(good), "anees": s.consistency.anees,
            "band": [s.consistency.lower, s.consistency.upper], "inside": s.epochs_inside,
            "run_interval": list(s.run_interval),  # 95 % interval of the ANEES from the runs' spread
            "rmse_um": s.rmse_m * 1e6, "sigma_um": s.mean_sigma_m * 1e6,
            "anees_by_true_mode": {m: float(nees[modes == m].mean()) for m in MODES if np.any(modes == m)},
            "mode_share_right": float(np.mean([r["mode_share_right"] for r in good])),
            "label_share": {m: float(np.mean([r["label_share"][m] for r in good])) for m in MODES},
            "per_run": {str(r["seed"]): {"mean_nees": float(np.mean(r["nees"])), "rmse_um": r["rmse"] * 1e6}
                        for r in good}}


def mode_study(seed: int | None) -> dict:
    """Smoothed modes against the truth on a whole cube run (``seed`` None: datasets/cube): the one-hot path
    modes, the forward-backward posterior over the switching costs (the Viterbi pass's model) and over the
    kinematic costs (:mod:`lt_graph.graph.mode_posterior`), and the mean switching cost per true mode."""
    from lt_graph.graph import smoother as S
    from lt_graph.graph.mode_posterior import (
        epoch_probabilities,
        kinematic_costs,
        mode_posterior,
    )

    if seed is None:
        import lt_graph.api as lt
        from lt_graph.io.truth import read_truth

        log, scene = lt.read("datasets/cube/log.csv", "datasets/cube/scene.toml")
        truth = read_truth("datasets/cube/truth.csv")
    else:
        from lt_graph.sim import simulate

        sim = simulate("cube", seed=seed)
        log, scene, truth = sim.log, sim.scene, sim.truth
    result = S.smooth(log, scene, S.SmootherOptions(progress=False))
    states, times = result.solves[-1].values.states, result.path.time_s
    true = truth.mode_at(times)
    models, transition = tuple(scene.motion.models), scene.motion.transition_matrix

    def right(probabilities: dict) -> float:
        label = np.array(MODES)[np.argmax(np.column_stack([probabilities[m] for m in MODES]), axis=1)]
        return float(np.mean(label == true))

    costs = S.state_costs(states, times, S.motion_settings(scene, S.SmootherOptions()))
    out = {"dataset": "datasets/cube" if seed is None else f"cube seed {seed}", "epochs": len(times),
           "true_share": {m: float(np.mean(true == m)) for m in MODES},
           "onehot_right": right(result.path.modes),
           "switching_posterior_right": right(epoch_probabilities(mode_posterior(costs, transition, models), models)),
           "mean_cost_by_true_mode": {m: [float(x) for x in costs[true[1:] == m].mean(axis=0)] for m in MODES},
           "median_abs_turn_rate_by_true_mode": {m: float(np.median(np.abs(states[true == m, 9]))) for m in MODES},
           "kinematic_posterior_right": {}}
    for sigma in (0.1, 0.2, 0.3):
        for scale in (1.0, 2.0):
            p = epoch_probabilities(mode_posterior(kinematic_costs(states, sigma, scale), transition, models), models)
            out["kinematic_posterior_right"][f"s={sigma},A={scale}"] = right(p)
    return out


def deterministic_truth_ratio(model: str, psd: float, sigma_m: float, n: int = 800, dt: float = 1e-3) -> float:
    """Actual / stated position variance at the middle of an ``n``-epoch 1-D smoother of ``model`` ('cv': white
    acceleration, 'ca': white jerk, density ``psd``) reading positions with noise ``sigma_m`` every ``dt``, when
    the truth has no process noise (a polynomial path the model reproduces exactly: rest, constant velocity or
    acceleration).  The smoother's information ``J = H'R^-1 H + D'Q^-1 D``: stated ``J^-1``, actual
    ``J^-1 H'R^-1 H J^-1`` (the process-noise term of the stated covariance never happens).  3 x this ratio is the
    3-D ANEES such a truth gives."""
    from lt_graph.models.motion import MODELS

    index = [0, 1] if model == "cv" else [0, 1, 2]
    f = MODELS[model].transition(dt)[np.ix_(index, index)]
    q_inv = np.linalg.inv(MODELS[model].process_noise(dt, psd)[np.ix_(index, index)])
    d = len(index)
    size = n * d
    information = np.zeros((size, size))
    for k in range(n - 1):
        a = np.zeros((d, size))
        a[:, k * d:(k + 1) * d] = -f
        a[:, (k + 1) * d:(k + 2) * d] = np.eye(d)
        information += a.T @ q_inv @ a
    readings = np.zeros((size, size))
    readings[np.arange(0, size, d), np.arange(0, size, d)] = 1.0 / sigma_m**2
    stated = np.linalg.inv(information + readings)
    actual = stated @ readings @ stated
    k = (n // 2) * d
    return float(actual[k, k] / stated[k, k])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=24, help="runs per scenario and variant")
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--out", required=True)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--scenarios", default="cube,twotrackers")
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS))
    parser.add_argument("--duration-scale", type=float, default=0.15)
    parser.add_argument("--modes", default=None, help="instead of the campaigns: the mode study on whole cube runs, "
                        "comma-separated seeds, 'data' for datasets/cube (e.g. data,2,3)")
    parser.add_argument("--theory", action="store_true", help="instead of the campaigns: the actual / stated variance "
                        "of white-noise smoothers on a truth without process noise (deterministic_truth_ratio)")
    args = parser.parse_args(argv)
    if args.theory:
        for model, psd in (("ca", 40.0), ("ca", 10.0), ("ca", 1.0), ("cv", 1e-4), ("cv", 1e-2)):
            for sigma in (10e-6, 25e-6):
                ratio = deterministic_truth_ratio(model, psd, sigma)
                print(f"{model} psd {psd:g} sigma {sigma * 1e6:g} um: actual/stated {ratio:.4f}, 3-D ANEES {3 * ratio:.3f}")
        return 0
    if args.modes:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        studies = [mode_study(None if s == "data" else int(s)) for s in args.modes.split(",") if s]
        (out / "modes.json").write_text(json.dumps(studies, indent=1) + "\n")
        for st in studies:
            print(json.dumps(st))
        return 0
    scenarios = [s for s in args.scenarios.split(",") if s]
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {unknown}: known are {sorted(VARIANTS)}")
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(s, seed, v, args.duration_scale) for s in scenarios for v in variants for seed in seeds]
    start = time.perf_counter()
    results: dict = {}
    with ProcessPoolExecutor(args.jobs, mp_context=get_context("spawn")) as pool:
        runs = list(pool.map(one_run, *zip(*jobs)))
    for scenario in scenarios:
        for variant in variants:
            mine = [r for r in runs if r["scenario"] == scenario and r["variant"] == variant]
            results.setdefault(scenario, {})[variant] = summarise(mine)
            for r in mine:
                if "error" in r:
                    print(f"{scenario} {variant} seed {r['seed']}: {r['error']}")
    rows = [("| scenario | variant | ANEES | runs' 95 % interval | per-epoch band | epochs in band | RMSE um | mean sigma um "
             "| ANEES cv/ca/ct epochs | modes right | labels cv/ca/ct |"), "|" + "---|" * 11]
    for scenario, by in results.items():
        for variant, r in by.items():
            by_mode = "/".join(f"{r['anees_by_true_mode'].get(m, float('nan')):.2f}" for m in MODES)
            labels = "/".join(f"{r['label_share'][m] * 100:.0f}" for m in MODES)
            rows.append(f"| {scenario} | {variant} | {r['anees']:.3f} | [{r['run_interval'][0]:.2f}, "
                        f"{r['run_interval'][1]:.2f}] | [{r['band'][0]:.2f}, {r['band'][1]:.2f}] | "
                        f"{r['inside'] * 100:.0f} % | {r['rmse_um']:.2f} | {r['sigma_um']:.2f} | {by_mode} | "
                        f"{r['mode_share_right'] * 100:.0f} % | {labels} |")
    table = "\n".join(rows)
    note = (f"seeds {seeds[0]}..{seeds[-1]} ({len(seeds)} per cell), duration scale {args.duration_scale}, "
            f"{time.perf_counter() - start:.0f} s wall, {args.jobs} processes")
    (out / "results.json").write_text(json.dumps({"note": note, "variants": {v: VARIANTS[v][1] for v in variants},
                                                  "results": results}, indent=1) + "\n")
    (out / "table.md").write_text(note + "\n\n" + table + "\n")
    print(note)
    print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
