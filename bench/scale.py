"""Speed and scale of the batched smoother: each figure beside its baseline, in one run.

* **100,000 readings** (one tracker at 1 kHz, the cube path, ``simulate cube`` as ``bench/smoother.py``):
  ``smooth`` with every marginal on the batched engine against today's GTSAM engine
  (``SmootherOptions(engine="gtsam")``: one CustomFactor per reading, our LM over
  ``GaussianFactorGraph.optimize``, ``gtsam.Marginals``) on the same log; target <= 10 s and <= 1/10.
* **Growth**: 100k to 1.6M readings on the batched engine, the time per doubling (target <= 2.1), the time per
  LM iteration (the iteration count follows the log, not the engine) and the peak resident size per reading.
* **An hour at 1 kHz**: 3.6 million readings, time and peak RSS (targets 10 min, 8 GB).
* **Segments x workers**: 400k readings solved over 1 / 4 / 8 segments in one process and over 4 segments on
  a dask ``LocalCluster`` of 2 worker processes, against the one-piece solve.

Every size runs in its own process (its ``VmHWM`` is the peak RSS; a process starts at about 180 MB with
numpy, GTSAM and numba loaded).  The machine has 2 cores; timings move by 10-30 % between runs.
"""

from __future__ import annotations

import json
import subprocess
import sys

from .harness import note, print_table

_CHILD = r"""
import json, sys, time
import numpy as np
import lt_graph
from lt_graph.sim import cube
from lt_graph.graph.smoother import SmootherOptions, smooth

n, engine, segments, workers = int(sys.argv[1]), sys.argv[2], sys.argv[3], int(sys.argv[4])
laps = max(3, int(np.ceil(n / 34000)))
total = cube.cube_trajectory(laps=laps).duration
sim = cube.simulate(seed=1, duration_scale=(n - 1) / cube.RATE_HZ / total, laps=laps)
options = dict(progress=False, engine=engine)
if segments != "none":
    options["segments"] = int(segments)
client = cluster = None
if workers:
    from dask.distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
    client = Client(cluster)
    options["scheduler"] = client
start = time.perf_counter()
result = smooth(sim.log, sim.scene, SmootherOptions(**options))
seconds = time.perf_counter() - start
error = result.path.position_m - sim.truth.position_at(result.path.time_s)
with open("/proc/self/status") as f:
    hwm = next(int(line.split()[1]) for line in f if line.startswith("VmHWM")) / 1024
iterations = sum(s.iterations for s in result.solves)
print(json.dumps({"readings": len(sim.log), "seconds": seconds, "parts": result.seconds, "iterations": iterations,
                  "inner": sum(s.inner_iterations for s in result.solves), "peak_mb": hwm,
                  "rmse_um": float(np.sqrt(np.mean(np.sum(error**2, 1))) * 1e6),
                  "sigma_um": float(np.median(result.path.sigma_m) * 1e6)}))
if client is not None:
    client.close(); cluster.close()
"""


def _run(n: int, engine: str = "batched", segments: str = "none", workers: int = 0) -> dict:
    out = subprocess.run([sys.executable, "-c", _CHILD, str(n), engine, segments, str(workers)], capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def run(quick: bool = False) -> None:
    run_candidates(quick)
    small = 20_000 if quick else 100_000
    batched, today = _run(small), _run(small, "gtsam")
    note(f"{small:,} readings, one tracker at 1 kHz (cube x3), every marginal; baseline: today's GTSAM engine")
    print_table(["engine", "seconds", "filter", "build", "solve", "marginals", "observability", "LM iterations",
                 "peak MB", "rmse um"],
                [[name, r["seconds"], *(r["parts"][k] for k in ("filter", "build", "solve", "marginals",
                                                                 "observability")), r["iterations"], r["peak_mb"],
                  r["rmse_um"]] for name, r in (("batched", batched), ("gtsam (today)", today))])
    note(f"batched / today: {batched['seconds'] / today['seconds']:.3f} (target <= 0.1); batched "
         f"{batched['seconds']:.1f} s (target <= 10 s)")

    sizes = [20_000, 40_000, 80_000] if quick else [100_000, 200_000, 400_000, 800_000, 1_600_000]
    rows, previous = [], None
    for n in sizes:
        r = batched if n == small else _run(n)
        per_iteration = r["parts"]["solve"] / max(r["inner"], 1)
        rows.append([n, r["seconds"], r["seconds"] / previous if previous else None, r["iterations"], per_iteration,
                     r["parts"]["filter"], r["peak_mb"], (r["peak_mb"] - 180.0) * 2**20 / n])
        previous = r["seconds"]
    note("growth on the batched engine (per doubling target <= 2.1); 'solve / trial' is the solve time per LM trial")
    print_table(["readings", "seconds", "x previous", "LM iterations", "solve / trial s", "IMM s", "peak MB",
                 "bytes / reading"], rows)

    hour = 360_000 if quick else 3_600_000
    r = _run(hour)
    note(f"an hour at 1 kHz: {r['readings']:,} readings in {r['seconds']:.0f} s (target 600 s), peak "
         f"{r['peak_mb'] / 1024:.2f} GB (target 8 GB); parts: "
         + ", ".join(f"{k} {v:.0f} s" for k, v in r["parts"].items()))

    n = 80_000 if quick else 400_000
    one = _run(n)
    rows = [["one piece", 1, 0, one["seconds"], one["parts"]["solve"], one["peak_mb"]]]
    for segments, workers in ((4, 0), (8, 0), (4, 2)):
        r = _run(n, segments=str(segments), workers=workers)
        rows.append(["segments" if not workers else "dask LocalCluster", segments, workers, r["seconds"],
                     r["parts"]["solve"], r["peak_mb"]])
    note(f"{n:,} readings over segments (workers 0: in this process; the workers' own memory is not in peak MB)")
    print_table(["how", "segments", "workers", "seconds", "solve s", "peak MB (coordinator)"], rows)


def _candidates(n: int) -> list[list]:
    """The linear solve of one Gauss-Newton step at the IMM's initial values, two ways, on the same Jacobians:
    GTSAM's elimination of a ``GaussianFactorGraph`` of ``JacobianFactor`` s built from the batched Jacobians
    (the epochs in time order, the border last, as :mod:`lt_graph.graph.solver` eliminates around its hubs:
    with the latency in a COLAMD ordering the elimination tree is O(N^2)), and the fused arrowhead pass.
    Returns table rows."""
    import time

    import gtsam
    import numpy as np

    from lt_graph.graph.batched import BatchProblem
    from lt_graph.graph.smoother import SmootherOptions, initial_guess
    from lt_graph.sim import cube

    laps = max(3, int(np.ceil(n / 34000)))
    total = cube.cube_trajectory(laps=laps).duration
    sim = cube.simulate(seed=1, duration_scale=(n - 1) / cube.RATE_HZ / total, laps=laps)
    motion, _, states, modes, points = initial_guess(sim.log, sim.scene, SmootherOptions(progress=False), {})
    problem = BatchProblem(sim.log, sim.scene, states, modes, motion, points)
    values = problem.initial
    problem.linearize_factored(values, 0.0)  # compile and touch the workspace once

    start = time.perf_counter()
    system, _ = problem.linearize_factored(values, 0.0)
    chain, _, _ = system.solve(0.0, in_place=True)
    arrow_s = time.perf_counter() - start
    chain = chain.copy()

    start = time.perf_counter()
    graph = gtsam.GaussianFactorGraph()
    unit = {m: gtsam.noiseModel.Unit.Create(m) for m in (1, 2, 3, 10)}
    keys = problem.epoch_keys
    for group in problem.groups:
        out = problem.evaluate(group, values)
        present = group.present > 0
        w = group.whiten if len(group.whiten) > 1 else np.broadcast_to(group.whiten, (len(group.rows), 3, 3))
        jt = np.einsum("nab,nbc->nac", w, out["target_jacobian"])
        jb = np.einsum("nab,nbc->nac", w, out["border_jacobian"])
        latency = group.latency_key
        for i in range(len(group.rows)):
            rows = present[i]
            m = int(rows.sum())
            if latency is not None:
                graph.push_back(gtsam.JacobianFactor(keys[group.target[i]], jt[i][rows], latency, jb[i][rows][:, 6:7],
                                                     -out["whitened"][i][rows], unit[m]))
            else:
                graph.push_back(gtsam.JacobianFactor(keys[group.target[i]], jt[i][rows], -out["whitened"][i][rows],
                                                     unit[m]))
    motion_rows = problem.evaluate_motion(values)
    for k in range(len(keys) - 1):
        graph.push_back(gtsam.JacobianFactor(keys[k], motion_rows["jacobian_k"][k], keys[k + 1],
                                             motion_rows["jacobian_next"][k], -motion_rows["whitened"][k], unit[10]))
    graph.push_back(problem.other.linearize(problem._other_values(values)))
    build_s = time.perf_counter() - start
    start = time.perf_counter()
    head = gtsam.Ordering()  # the epochs in time order (a chain's best order), the latency left to the end
    for key in keys:
        head.push_back(key)
    colamd_s = time.perf_counter() - start
    start = time.perf_counter()
    bayes_net, rest = graph.eliminatePartialSequential(head)  # as lt_graph.graph.solver does with its hubs
    delta = bayes_net.optimize(rest.optimize())
    solve_s = time.perf_counter() - start
    got = np.array([delta.at(k) for k in keys])
    difference = float(np.max(np.abs(got - chain)) / np.max(np.abs(chain)))
    return [["GTSAM elimination of batched JacobianFactors", build_s + colamd_s + solve_s, build_s, colamd_s,
             solve_s, difference],
            ["arrowhead (fused linearise + factorise + solve)", arrow_s, None, None, None, 0.0]]


def run_candidates(quick: bool = False) -> None:
    n = 20_000 if quick else 100_000
    note(f"one Gauss-Newton step at {n:,} readings (linearisation included in the arrowhead's time only: GTSAM's "
         "column starts from batched Jacobians already computed)")
    print_table(["candidate", "seconds", "JacobianFactors from Python", "ordering", "eliminate + solve",
                 "max |delta - arrow| / max |delta|"], _candidates(n))
