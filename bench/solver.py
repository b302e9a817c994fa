"""lt-graph's Python-driven LM against gtsam.LevenbergMarquardtOptimizer on the same graph.

Goals: at least 20x faster than GTSAM's LM at the largest common size; time at most x2.3 per doubling of N.

The graph: one tracker (pose variable, tight prior) reading a target moving at 1 kHz along
a smooth path; per epoch a CV state (6-vector), a spherical reading factor (range, azimuth,
zenith; a Python ``CustomFactor``) and a CV motion factor to the next state (GTSAM's C++ ``LinearContainerFactor``, the
default for linear models).  Initial states: truth + 0.1 mm / 1 mm/s noise.  (No latency variable here: with one
tracker a constant latency only shifts the path in time and is hardly observable.)
Both solvers use GTSAM's default LM settings and reach the same final error; GTSAM's C++
optimizer copies the whole Values into Python at every CustomFactor callback
(``shared/notes/gtsam-python.md``), so its time grows as N^2.
"""

from __future__ import annotations

import time

import numpy as np
import gtsam

from factors.motion import motion_factor, process_noise_model
from factors.spherical import predicted_reading, reading_noise, spherical_factor
from lt_graph.graph import keys as K
from lt_graph.graph.solver import SolverParams, gtsam_levenberg_marquardt, optimize

from .harness import note, print_table

BASELINE = "``gtsam.LevenbergMarquardtOptimizer`` (C++, default settings) on the same graph and initial values"

SIGMAS = np.array([1e-5, 5e-6, 5e-6])
DT = 1e-3
PSD = 1.0


def make_problem(n: int, seed: int = 0):
    """(graph, initial, truth) for N epochs."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) * DT
    # a smooth 3-D path (m), about 0.5 m/s, 3-5 m from the tracker
    omega = 2 * np.pi * 0.2
    pos = np.stack([3.5 + 0.4 * np.cos(omega * t), 1.0 + 0.4 * np.sin(omega * t), 0.3 + 0.1 * np.sin(2 * omega * t)], 1)
    vel = np.stack([-0.4 * omega * np.sin(omega * t), 0.4 * omega * np.cos(omega * t),
                    0.2 * omega * np.cos(2 * omega * t)], 1)
    states = np.empty((n, 6))
    states[:, 0::2], states[:, 1::2] = pos, vel
    pose = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.001, -0.002, 0.3), np.array([0.05, -0.02, 0.01]))
    graph = gtsam.NonlinearFactorGraph()
    initial, truth = gtsam.Values(), gtsam.Values()
    graph.add(gtsam.PriorFactorPose3(K.pose(0), pose, gtsam.noiseModel.Isotropic.Sigma(6, 1e-6)))
    initial.insert(K.pose(0), pose)
    truth.insert(K.pose(0), pose)
    noise = reading_noise(SIGMAS, (True, True, True))
    q = process_noise_model("cv", DT, PSD)
    for k in range(n):
        x = states[k]
        z = predicted_reading(pose, x[0::2]) + rng.normal(0, SIGMAS)
        graph.add(spherical_factor(K.pose(0), K.state(k), range_m=z[0], azimuth_rad=z[1], zenith_rad=z[2],
                                   noise=noise, state_model="cv"))
        if k:
            graph.add(motion_factor("cv", K.state(k - 1), K.state(k), DT, PSD, noise=q))
        guess = x.copy()
        guess[0::2] += rng.normal(0, 1e-4, 3)
        guess[1::2] += rng.normal(0, 1e-3, 3)
        initial.insert(K.state(k), guess)
        truth.insert(K.state(k), x)
    return graph, initial, truth


def rms_error(values, truth, n) -> float:
    d = [values.atVector(K.state(k))[0::2] - truth.atVector(K.state(k))[0::2] for k in range(n)]
    return float(np.sqrt(np.mean(np.square(d))))


def time_ours(graph, initial):
    start = time.perf_counter()
    result = optimize(graph, initial, SolverParams())
    return time.perf_counter() - start, result


def time_gtsam(graph, initial):
    start = time.perf_counter()
    values, error, iterations = gtsam_levenberg_marquardt(graph, initial, SolverParams())
    return time.perf_counter() - start, error, iterations


def run(quick: bool = False) -> None:
    both = [250, 500, 1000] if quick else [1000, 2000, 4000]
    alone = [2000, 4000, 8000] if quick else [10000, 20000, 40000]
    rows = []
    ours_times: dict[int, float] = {}
    speedup_at_largest = None
    for n in both:
        graph, initial, truth = make_problem(n)
        t_ours, result = time_ours(graph, initial)
        t_gtsam, gtsam_error, gtsam_iterations = time_gtsam(graph, initial)
        ours_times[n] = t_ours
        rel = abs(result.error - gtsam_error) / gtsam_error
        rows.append([n, graph.size(), result.iterations, t_ours, t_gtsam, f"{t_gtsam / t_ours:.1f}x",
                     f"{result.error:.6g}", f"{rel:.1e}", f"{rms_error(result.values, truth, n) * 1e6:.2f}"])
        speedup_at_largest = t_gtsam / t_ours
        print(f"  N={n}: ours {t_ours:.2f} s, gtsam LM {t_gtsam:.2f} s", flush=True)
    for n in alone:
        graph, initial, truth = make_problem(n)
        t_ours, result = time_ours(graph, initial)
        ours_times[n] = t_ours
        rows.append([n, graph.size(), result.iterations, t_ours, "-", "-", f"{result.error:.6g}", "-",
                     f"{rms_error(result.values, truth, n) * 1e6:.2f}"])
        print(f"  N={n}: ours {t_ours:.2f} s", flush=True)
    note("CV path at 1 kHz, one spherical reading per epoch; default LM settings; times include the COLAMD ordering")
    print_table(["epochs N", "factors", "iterations", "ours s", "gtsam LM s", "speed-up", "final error",
                 "rel. error diff", "rms pos. err um"], rows)
    sizes = sorted(ours_times)
    ratios = [ours_times[b] / ours_times[a] for a, b in zip(sizes, sizes[1:]) if b == 2 * a]
    note(f"goal: >= 20x faster than gtsam LM at N = {both[-1]}: measured {speedup_at_largest:.1f}x")
    note(f"goal: time x <= 2.3 per doubling of N: measured {', '.join(f'{r:.2f}' for r in ratios)}"
          f" (max {max(ratios):.2f})")


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    run(parser.parse_args().quick)
