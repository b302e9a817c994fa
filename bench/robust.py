"""Robust losses against outliers: RMSE ratio to the clean run, flag precision / recall, time.

One tracker at 1 kHz on the cube path (``simulate cube``, ``duration_scale`` 0.5: 17 s,
14 s of it moving; ``--quick``: 0.15).  1 % of the readings are moved by 0.1 to 5 mm
(log-uniform sizes, random 3-D directions, :func:`lt_graph.sim.faults.outliers`).  The
smoother (default Viterbi strategy, all marginals) runs on the clean log and on the
corrupted one with no robust loss, Huber and Cauchy (GTSAM's defaults, k = 1.345 and
2.3849); the robust losses also run on the clean log (what they cost there: RMSE, sigma,
false flags).  Flags: ``weight < DEFAULT_THRESHOLD`` (:mod:`lt_graph.graph.downweighting`);
precision against the corrupted rows, recall over all of them and over those moved by
>= 0.5 mm.  The goal: a robust loss keeps the RMSE within 1.3x of the clean run's.
"""

from __future__ import annotations

import time

import numpy as np

from lt_graph.graph.downweighting import DEFAULT_THRESHOLD, flag_scores, reading_weights
from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.sim import cube
from lt_graph.sim.faults import outliers

from .harness import note, print_table

BASELINE = "the same smoother without a robust loss, on the clean and on the corrupted log"


def run(quick: bool = False) -> None:
    scale = 0.15 if quick else 0.5
    sim = cube.simulate(seed=2, duration_scale=scale)
    bad, rows, sizes = outliers(sim.log, np.random.default_rng(102), fraction=0.01)
    large = rows[sizes >= 5e-4]
    table = []
    clean_rmse = None
    for data, log, loss in (("clean", sim.log, None), ("outliers", bad, None), ("outliers", bad, "huber"),
                            ("outliers", bad, "cauchy"), ("clean", sim.log, "huber"), ("clean", sim.log, "cauchy")):
        start = time.perf_counter()
        result = smooth(log, sim.scene, SmootherOptions(progress=False, robust=loss))
        seconds = time.perf_counter() - start
        error = result.path.position_m - sim.truth.position_at(result.path.time_s)
        rmse = float(np.sqrt(np.mean(np.sum(error**2, axis=1))))
        clean_rmse = clean_rmse or rmse
        row = [data, loss or "none", rmse * 1e6, rmse / clean_rmse, float(result.path.sigma_m.mean() * 1e6),
               float(result.parameters["T1.latency_s"].value * 1e6)]
        if loss is None:
            row += ["-", "-", "-", "-"]
        else:
            weights = reading_weights(result, log)
            truth = rows if data == "outliers" else np.zeros(0, np.int64)
            scores = flag_scores(weights.flagged_rows, truth)
            row += [scores.flagged, f"{scores.precision:.3f}" if data == "outliers" else "-",
                    f"{scores.recall:.3f}" if data == "outliers" else "-",
                    f"{np.isin(large, weights.flagged_rows).mean():.3f}" if data == "outliers" else "-"]
        table.append(row + [seconds])
    note(f"cube x{scale}: {len(sim.log):,} readings; {len(rows)} outliers (1 %), {len(large)} of them >= 0.5 mm; "
          f"flag: weight < {DEFAULT_THRESHOLD}")
    print_table(["data", "loss", "rmse um", "x clean", "mean sigma um", "latency us", "flagged", "precision",
                 "recall", "recall>=0.5mm", "seconds"], table)
    worst = max(r[3] for r in table[2:4])
    note(f"goal: robust RMSE <= 1.3x clean: measured x{table[2][3]:.2f} (huber), x{table[3][3]:.2f} (cauchy) "
          f"-> {'met' if worst <= 1.3 else 'NOT met'}; no robust loss: x{table[1][3]:.1f}")
