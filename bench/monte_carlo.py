"""Monte Carlo covariance of 7,900 kinematic readings x 5,000 draws (goal: <= 30 s).

Ours: vectorised over (readings x draws) in chunks, 31 inputs per draw, in one
process and in two.  Baseline: the same model and draws looped reading by reading
(vectorised over the draws only), timed on 300 readings and scaled to 7,900.
"""

from __future__ import annotations

import time

import numpy as np

from lt_graph.models.monte_carlo import Kinematics, at901_budget, monte_carlo_covariance

from .harness import note, print_table

BASELINE = ("the same model and draws looped reading by reading (vectorised over the draws only), scaled from "
            "300 readings")


def _inputs(n: int):
    rng = np.random.default_rng(0)
    reading = (rng.uniform(4.6, 5.1, n), rng.uniform(-0.1, 0.1, n), rng.uniform(1.5, 1.7, n))
    velocity = rng.normal(size=(n, 3)) * 0.3
    kinematics = Kinematics(velocity, np.tile(np.eye(3) * 1e-6, (n, 1, 1)), np.zeros((n, 3)), np.zeros((n, 3, 3)))
    return reading, kinematics


def run(quick: bool = False) -> None:
    points, samples = (1000, 5000) if quick else (7900, 5000)
    budget = at901_budget(1e-5, 5e-6, 5e-6)
    reading, kinematics = _inputs(points)
    rows = []
    for jobs in (1, 2):
        start = time.perf_counter()
        monte_carlo_covariance(*reading, budget, kinematics, samples=samples, jobs=jobs)
        rows.append([f"lt_graph, vectorised, {jobs} process(es)", time.perf_counter() - start])
    loop_points = 300
    start = time.perf_counter()
    for i in range(loop_points):
        monte_carlo_covariance(*(r[i:i + 1] for r in reading), budget, kinematics.take(slice(i, i + 1)), samples=samples)
    per_point = (time.perf_counter() - start) / loop_points
    rows.append([f"baseline: reading by reading (x {points} from {loop_points})", per_point * points])
    note(f"{points:,} readings x {samples:,} draws, 31 inputs each")
    print_table(["method", "seconds"], rows)
    note(f"goal: <= 30 s for 7,900 x 5,000; measured {rows[0][1]:.1f} s (1 process), {rows[1][1]:.1f} s (2)")
