"""Fixed-lag replay: real-time factors, accuracy against the batch smoother, flat memory.

Two windows behind the same replay loop: the **batched window** (``ReplayOptions(engine="batched")``, the
default: :mod:`lt_graph.replay.batched_window`, the whole window relinearised and solved by the batched
engine at every update) and the **ISAM2 window** (``engine="isam2"``, :mod:`lt_graph.replay.smoother`: the
baseline, today's replay before the batched one), each row of the new one beside the baseline's row, in the
same run, on the same log.

* **Real-time factor** (log seconds per wall second, and per CPU second of the replay process: the machine
  is shared, the CPU figure is what a quiet machine would give) at lags 0.1, 0.5 and 2 s for one tracker at
  1 kHz (the cube run, twice round), and at lag 0.5 s for three trackers at 1 kHz each (the cube run read
  from three sides; the second and third tracker's poses and latencies unknowns with priors): once with a
  common trigger (one epoch per stamp, three readings), once on their own clocks (stamps 1/3 ms apart: three
  times the epochs).  Targets: >= 10x at lag 0.5 s for one tracker, >= 3x for three trackers on
  their own clocks.
* **Candidates** (10 s of the cube, lag 0.5 s): the batched window, the window over ISAM2 and
  ``gtsam.IncrementalFixedLagSmoother`` fed the ISAM2 window's factors, its linearization point held.
* **Accuracy** on ``datasets/cube``: RMSE and ANEES of both replays (lag 0.5 s) and of the batch smoother, and
  each replay's difference from the batch smoother in units of the batch's sigma (Mahalanobis distance of the
  positions, ratio of the sigmas); over seeds (Monte Carlo, as ``scripts/smoother_montecarlo.py``, the default
  replay): the per-epoch ANEES over the runs against its 95 % band ``chi2(3N) / N``.
* **Memory**: peak resident size of the replay process for 1 min and 10 min of log (quick: 10 s and 60 s).

Every replay runs in its own process; its peak resident size is ``VmHWM`` of ``/proc/self/status`` (not
``ru_maxrss``, which a forked child inherits from its parent).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from scipy import stats

from lt_graph.io.log import Log, write_log
from lt_graph.io.scene import Scene, TrackerSpec, write_scene
from lt_graph.io.truth import Truth, write_truth
from lt_graph.io.units import to_rad
from lt_graph.models.readings import TrackerPose
from lt_graph.sim import cube, write_simulation
from lt_graph.sim.readings import spherical_readings

from .harness import note, print_table

BASELINE = ("the ISAM2 window (today's replay, engine='isam2') on the same log in the same run (real time, "
            "accuracy), ``gtsam.IncrementalFixedLagSmoother`` fed the same factors (candidates), the batch smoother on "
            "the same log (accuracy)")

ROOT = Path(__file__).resolve().parents[1]

_CHILD = """
import json, resource, sys, time
import lt_graph.replay.run as run
from lt_graph.replay import ReplayOptions, replay
log, scene, lag, out, smoother = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5]
engine = "batched" if smoother == "batched" else "isam2"
if smoother == "ifls":
    from bench.replay import IFLSWindow
    run.LagSmoother = IFLSWindow
usage = resource.getrusage(resource.RUSAGE_SELF)
cpu0 = usage.ru_utime + usage.ru_stime
s = replay(log, scene, lag, out, options=ReplayOptions(progress=False, engine=engine))
usage = resource.getrusage(resource.RUSAGE_SELF)
# the peak resident size of this program: VmHWM is per address space (ru_maxrss would keep the parent's, forked)
peak = [int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM")][0]
print(json.dumps({"log_s": s.log_seconds, "wall_s": s.wall_seconds, "cpu_s": usage.ru_utime + usage.ru_stime - cpu0,
                  "epochs": s.epochs, "window": s.max_window, "rebuilds": s.rebuilds, "rss_mb": peak / 1024}))
"""


def _replay(folder: Path, lag: float, out: Path, smoother: str = "batched") -> dict:
    result = subprocess.run([sys.executable, "-c", _CHILD, str(folder / "log.csv"), str(folder / "scene.toml"),
                             str(lag), str(out), smoother], cwd=ROOT, capture_output=True, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)}, check=False)
    if result.returncode:
        raise RuntimeError(result.stderr[-2000:])
    return json.loads(result.stdout.strip().splitlines()[-1])


def _cube(folder: Path, seconds: float, seed: int = 1) -> Path:
    laps = max(1, int(np.ceil(seconds / cube.cube_trajectory().duration)))
    total = cube.cube_trajectory(laps=laps).duration
    write_simulation(folder, cube.simulate(seed=seed, duration_scale=seconds / total, laps=laps))
    return folder


#: the second and third trackers around the cube (position, roll-pitch-yaw in degrees), facing it
_OTHERS = (("T2", (7.6, 2.0, 0.3), (0.3, -0.4, 215.0)), ("T3", (4.4, -3.6, 1.1), (0.0, 8.0, 92.0)))


def _three_trackers(folder: Path, seconds: float, own_clocks: bool, seed: int = 1) -> Path:
    """The cube run read by three trackers at 1 kHz: a common trigger, or stamps 1/3 ms apart."""
    rng = np.random.default_rng(seed)
    laps = max(1, int(np.ceil(seconds / cube.cube_trajectory().duration)))
    trajectory = cube.cube_trajectory(laps=laps)
    reference = cube.scene().trackers[0]
    trackers, guesses = [reference], [reference]
    for name, position, rpy in _OTHERS:
        true = TrackerSpec(id=name, model="spherical", range_kind="absolute", reference=False, position_m=position,
                           rotation_rpy_rad=tuple(to_rad(np.array(rpy))), sigma_range_m=cube.SIGMA_RANGE_M,
                           sigma_azimuth_rad=cube.SIGMA_ANGLE_RAD, sigma_zenith_rad=cube.SIGMA_ANGLE_RAD,
                           latency_s=1e-4)
        trackers.append(true)
        guesses.append(dataclasses.replace(true, position_m=tuple(np.array(position) + rng.normal(0, 5e-3, 3)),
                                           rotation_rpy_rad=tuple(to_rad(np.array(rpy) + rng.normal(0, 0.2, 3))),
                                           position_sigma_m=5e-3, rotation_sigma_rad=to_rad(0.2),
                                           latency_sigma_s=5e-5))
    count = int(seconds * cube.RATE_HZ)
    times, which, columns = [], [], []
    for i, tracker in enumerate(trackers):
        stamps = np.arange(count) / cube.RATE_HZ + (i / 3e3 if own_clocks else 0.0)
        readings = spherical_readings(trajectory, stamps, tracker.latency_s, TrackerPose.of(tracker),
                                      tracker.measurement_sigmas, rng)
        times.append(stamps)
        which.append(np.full(count, i, np.int32))
        columns.append(np.column_stack(readings))
    order = np.lexsort((np.concatenate(which), np.concatenate(times)))
    z = np.concatenate(columns)[order]
    log = Log(np.concatenate(times)[order], np.concatenate(which)[order], tuple(t.id for t in trackers),
              range_m=z[:, 0], azimuth_rad=z[:, 1], zenith_rad=z[:, 2])
    folder.mkdir(parents=True, exist_ok=True)
    write_log(folder / "log.csv", log)
    write_scene(folder / "scene.toml", Scene(tuple(guesses), (), cube.scene().motion))
    grid = np.arange(count) / cube.RATE_HZ
    position, velocity, _, mode = trajectory.sample(grid)
    write_truth(folder / "truth.csv", Truth(grid, position, velocity, mode))
    return folder


def _accuracy(path_csv: Path, truth_csv: Path) -> tuple[float, float, float]:
    from lt_graph.imm.metrics import anees, rmse
    from lt_graph.io.path import read_path
    from lt_graph.io.truth import read_truth

    path, truth = read_path(path_csv), read_truth(truth_csv)
    nees_ok = _inside(path, truth)
    return rmse(path, truth), anees(path, truth).anees, nees_ok


def _inside(path, truth) -> float:
    from lt_graph.imm.metrics import nees

    low, high = stats.chi2.ppf([0.025, 0.975], 3)
    values = nees(path, truth)
    return float(np.mean((values >= low) & (values <= high)))


def run(quick: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="lt-graph-replay-") as tmp:
        tmp = Path(tmp)
        # numba's compiled kernels into its cache first (a changed source recompiles them): not timed below
        _replay(_three_trackers(tmp / "compile", 0.5, True), 0.1, tmp / "out-compile")
        _replay(_cube(tmp / "compile-one", 1.0), 0.1, tmp / "out-compile-one")
        _real_time(tmp, quick)
        _candidates(tmp, quick)
        _accuracy_table(tmp, quick)
        _memory(tmp, quick)


#: the replays measured: (label, the child's smoother argument)
ENGINES = (("batched window", "batched"), ("ISAM2 window (baseline)", "window"))


def _real_time(tmp: Path, quick: bool) -> None:
    seconds = 10.0 if quick else 70.0
    one = _cube(tmp / "one", seconds)
    rows = []
    for lag in (0.1, 0.5, 2.0):
        for label, smoother in ENGINES:
            r = _replay(one, lag, tmp / f"out-one-{lag}-{smoother}", smoother)
            rows.append(["1 tracker, 1 kHz", label, lag, r["epochs"], r["window"], r["log_s"] / r["wall_s"],
                         r["log_s"] / r["cpu_s"], 1e6 * r["cpu_s"] / r["epochs"]])
    three_seconds = 5.0 if quick else 20.0
    for own, label in ((False, "3 trackers, common trigger"), (True, "3 trackers, own clocks")):
        folder = _three_trackers(tmp / f"three-{own}", three_seconds, own)
        for engine, smoother in ENGINES:
            r = _replay(folder, 0.5, tmp / f"out-three-{own}-{smoother}", smoother)
            rows.append([label, engine, 0.5, r["epochs"], r["window"], r["log_s"] / r["wall_s"],
                         r["log_s"] / r["cpu_s"], 1e6 * r["cpu_s"] / r["epochs"]])
    note(f"real-time factor (log s per s; {seconds:g} s of the cube for one tracker, {three_seconds:g} s for three; "
         "targets: >= 10x for one tracker at lag 0.5 s, >= 3x for three trackers on their own clocks)")
    print_table(["case", "window", "lag s", "epochs", "max window", "x real time (wall)", "x real time (CPU)",
                 "CPU us/epoch"], rows)


def _candidates(tmp: Path, quick: bool) -> None:
    folder = _cube(tmp / "candidates", 6.0 if quick else 10.0)
    rows = []
    for name, label in (("batched", "batched window (this)"), ("window", "window over ISAM2 (baseline)"),
                        ("ifls", "IncrementalFixedLagSmoother")):
        r = _replay(folder, 0.5, tmp / f"out-{name}", name)
        error, consistency, _ = _accuracy(tmp / f"out-{name}" / "path.csv", folder / "truth.csv")
        rows.append([label, r["log_s"] / r["cpu_s"], 1e6 * r["cpu_s"] / r["epochs"], error * 1e6, consistency])
    note("candidates, the same factors, lag 0.5 s")
    print_table(["smoother", "x real time (CPU)", "CPU us/epoch", "RMSE um", "ANEES"], rows)


def _accuracy_table(tmp: Path, quick: bool) -> None:
    from lt_graph.graph.smoother import SmootherOptions, smooth
    from lt_graph.io.inputs import read_inputs
    from lt_graph.io.path import read_path, write_path

    folder = _cube(tmp / "short", 8.0) if quick else ROOT / "datasets" / "cube"
    inputs = read_inputs(folder / "log.csv", folder / "scene.toml")
    write_path(tmp / "batch.csv", smooth(inputs.log, inputs.scene, SmootherOptions(progress=False)).path)
    batch_row = _accuracy(tmp / "batch.csv", folder / "truth.csv")
    # the replay's modes are the IMM's (no Viterbi pass online): the agreement is measured against the batch
    # smoother with the same modes
    batch = smooth(inputs.log, inputs.scene, SmootherOptions(progress=False, strategy="imm")).path
    write_path(tmp / "batch-imm.csv", batch)
    imm_row = _accuracy(tmp / "batch-imm.csv", folder / "truth.csv")
    rows, factors = [], {}
    for label, smoother in ENGINES:
        r = _replay(folder, 0.5, tmp / f"out-accuracy-{smoother}", smoother)
        factors[label] = r["log_s"] / r["cpu_s"]
        path_csv = tmp / f"out-accuracy-{smoother}" / "path.csv"
        z, ratio = _agreement(read_path(path_csv), batch)
        error, consistency, inside = _accuracy(path_csv, folder / "truth.csv")
        rows.append([f"replay, {label}", error * 1e6, consistency, inside, float(np.max(z)),
                     float(np.sqrt(np.mean(z**2))), float(ratio.min()), float(ratio.max())])
    rows.append(["batch smoother, IMM modes", imm_row[0] * 1e6, *imm_row[1:], 0.0, 0.0, 1.0, 1.0])
    rows.append(["batch smoother (Viterbi modes, default)", batch_row[0] * 1e6, *batch_row[1:], "", "", "", ""])
    note(f"accuracy on {'8 s of the cube' if quick else 'datasets/cube'} (lag 0.5 s; NEES band: per epoch, chi2(3); "
         "vs batch: each epoch's position difference from the batch smoother's with the replay's (IMM) modes, in "
         "that smoother's sigmas (Mahalanobis), and the ratio of the position sigmas)")
    print_table(["estimator", "RMSE um", "ANEES", "epochs with NEES in 95 % band", "vs batch: max sigma",
                 "vs batch: rms sigma", "sigma ratio min", "sigma ratio max"], rows)
    note("RMSE ratio replay / batch: " + ", ".join(f"{label} {row[1] / (batch_row[0] * 1e6):.3f}" for (label, _), row
                                                  in zip(ENGINES, rows)) + " (target <= 1.5); "
         + ", ".join(f"{label} {f:.2f}x real time (CPU)" for label, f in factors.items()))
    _monte_carlo(tmp, 3 if quick else 10, 8.0 if quick else None)


def _agreement(path, batch) -> tuple[np.ndarray, np.ndarray]:
    """Per epoch: the position difference from ``batch`` in the batch's sigmas (Mahalanobis) and the sigma ratio."""
    if not np.array_equal(np.round(path.time_s, 6), np.round(batch.time_s, 6)):
        raise RuntimeError("the replay and the batch smoother have different epochs")
    d = path.position_m - batch.position_m
    z = np.sqrt(np.einsum("ni,ni->n", d, np.linalg.solve(batch.covariance_m2, d[:, :, None])[:, :, 0]))
    return z, path.sigma_m / batch.sigma_m


def _monte_carlo(tmp: Path, runs: int, seconds: float | None) -> None:
    from lt_graph.io.path import read_path
    from lt_graph.io.truth import read_truth

    nees, errors = [], []
    for seed in range(100, 100 + runs):
        folder = tmp / f"mc-{seed}"
        if seconds is None:
            write_simulation(folder, cube.simulate(seed=seed))
        else:
            _cube(folder, seconds, seed)
        _replay(folder, 0.5, folder / "out")
        path, truth = read_path(folder / "out" / "path.csv"), read_truth(folder / "truth.csv")
        e = path.position_m - truth.position_at(path.time_s)
        nees.append(np.einsum("ni,ni->n", e, np.linalg.solve(path.covariance_m2, e[:, :, None])[:, :, 0]))
        errors.append(np.sqrt(np.mean(np.sum(e**2, 1))))
    per_epoch = np.mean(nees, axis=0)
    low, high = stats.chi2.ppf([0.025, 0.975], 3 * runs) / runs
    note(f"Monte Carlo, {runs} seeds, lag 0.5 s: ANEES per epoch over the runs, 95 % band [{low:.2f}, {high:.2f}]: "
          f"mean {per_epoch.mean():.2f}, inside {np.mean((per_epoch >= low) & (per_epoch <= high)) * 100:.0f} %, "
          f"above {np.mean(per_epoch > high) * 100:.0f} %, below {np.mean(per_epoch < low) * 100:.0f} %; "
          f"RMSE {np.mean(errors) * 1e6:.2f} um mean")


def _memory(tmp: Path, quick: bool) -> None:
    rows = []
    for seconds in ((10.0, 60.0) if quick else (60.0, 600.0)):
        folder = _cube(tmp / f"memory-{seconds:g}", seconds)
        r = _replay(folder, 0.5, tmp / f"out-memory-{seconds:g}")
        rows.append([f"{seconds:g} s of log", r["epochs"], r["rss_mb"], r["log_s"] / r["cpu_s"]])
        (folder / "log.csv").unlink()
    note("peak memory of the replay process (one tracker, 1 kHz, lag 0.5 s)")
    print_table(["log", "epochs", "peak RSS MB", "x real time (CPU)"], rows)
    note(f"peak ratio long / short: {rows[1][2] / rows[0][2]:.3f} (target within 1.2)")


# --------------------------------------------------------------------------------------- the IFLS candidate


class IFLSWindow:
    """``gtsam.IncrementalFixedLagSmoother`` behind :class:`lt_graph.replay.smoother.LagSmoother`'s interface.

    Its linearization point is held; states leave when the replay marginalises them (they get a timestamp far
    in the past at the next update), the persistent variables never (the lag is huge).
    """

    def __init__(self, settings=None):
        import gtsam

        from lt_graph.replay import SmootherSettings

        self.settings = settings or SmootherSettings()
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(1e-3)
        params.relinearizeSkip = 1
        params.findUnusedFactorSlots = True
        params.setFactorization(self.settings.factorization)
        self.smoother = gtsam.IncrementalFixedLagSmoother(1e9, params)
        self.linearization_point = self.smoother.getLinearizationPoint()
        self.isam = self.smoother.getISAM2()
        self.states, self.persistent, self._leaving = [], [], []
        self.updates = self.rebuilds = self.relinearized = 0
        self._time = 0.0

    @property
    def size(self) -> int:
        return len(self.states)

    def update(self, graph, values, new_states, new_persistent=(), relinearizable=None) -> None:
        stamps = {}
        for key in new_states:
            self._time += 1.0
            stamps[int(key)] = self._time
        for key in new_persistent:
            stamps[int(key)] = 0.0
        for key in self._leaving:
            stamps[int(key)] = -1e10
        self._leaving = []
        self.states += [int(k) for k in new_states]
        self.persistent += [int(k) for k in new_persistent]
        self.smoother.update(graph, values, stamps)
        self.isam = self.smoother.getISAM2()
        self.updates += 1

    def estimate(self, key):
        return np.asarray(self.smoother.calculateEstimateVector(int(key)), float)

    def position_covariance(self, key):
        index = np.array([0, 3, 6])
        return np.asarray(self.smoother.marginalCovariance(int(key)), float)[np.ix_(index, index)]

    def estimates(self):
        return self.smoother.calculateEstimate()

    def joint(self, keys):
        from lt_graph.replay.smoother import LagSmoother

        return LagSmoother.joint(self, keys)

    def marginalize(self, count: int) -> None:
        self._leaving += self.states[:count]
        del self.states[:count]

    def needs_rebuild(self, beyond_sigma: bool = False) -> bool:
        return False

    def use_qr(self) -> None:
        raise RuntimeError("the IFLS candidate is measured on the cube (Cholesky) only")
