"""Joint batch smoother at 25,000, 50,000 and 100,000 readings (goals: 100 k in <= 10 s, linear growth).

One tracker at 1 kHz on the cube path, run three times round (``simulate cube`` with
``laps=3``), cut to N readings.  The whole job is timed: IMM front end, graph build,
Levenberg-Marquardt with the Viterbi re-estimation of the modes, marginal covariances of
every epoch and of the unknowns.  The baseline is the IMM filter alone on the same log.
"""

from __future__ import annotations

import time

import numpy as np

from lt_graph.graph.smoother import SmootherOptions, smooth
from lt_graph.imm import FilterOptions, run_filter
from lt_graph.sim import cube

from .harness import note, print_table

BASELINE = "the IMM filter alone (``run_filter``, method imm) on the same log"


def run(quick: bool = False) -> None:
    sizes = (5000, 10000, 20000) if quick else (25000, 50000, 100000)
    total = cube.cube_trajectory(laps=3).duration
    rows = []
    for n in sizes:
        sim = cube.simulate(seed=1, duration_scale=(n - 1) / cube.RATE_HZ / total, laps=3)
        start = time.perf_counter()
        run_filter(sim.log, sim.scene, "imm", FilterOptions(progress=False))
        filter_s = time.perf_counter() - start
        start = time.perf_counter()
        result = smooth(sim.log, sim.scene, SmootherOptions(progress=False))
        seconds = time.perf_counter() - start
        error = result.path.position_m - sim.truth.position_at(result.path.time_s)
        rows.append([len(sim.log), seconds, filter_s, *(result.seconds[k] for k in ("filter", "build", "solve",
                     "marginals")), float(np.sqrt(np.mean(np.sum(error**2, 1))) * 1e6)])
    note("one tracker at 1 kHz, cube path x3; smoother = IMM + build + LM (viterbi) + all marginals")
    print_table(["readings", "smoother s", "IMM alone s", "filter", "build", "solve", "marginals", "rmse um"], rows)
    growth = [rows[i + 1][1] / rows[i][1] for i in range(len(rows) - 1)]
    note(f"goal: 100,000 readings <= 10 s (the batched engine; bench/scale.py sets it beside the GTSAM engine): measured {rows[-1][1]:.1f} s for {rows[-1][0]:,}; "
          f"time x per doubling: {', '.join(f'{g:.2f}' for g in growth)} (linear: 2.0)")
