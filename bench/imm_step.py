"""Time per step of our three-model IMM (CV-KF, CA-KF, CT-UKF) against FilterPy's IMMEstimator.

Goal: at most 1/5 of FilterPy's time per step.

Same run, same readings: the first cube readings (1 kHz).  Ours filters the tracker
readings (range, azimuth, zenith) through the spherical model, linearised per model, with
the latency inflation; FilterPy gets the converted points (3-D position measurement) and
three 9-state constant-acceleration Kalman filters (it cannot mix dimensions nor KF with
UKF), the fastest configuration it has for this job.  A step is predict + update +
combined estimate.

Ours is timed two ways, both on the same numba-compiled kernels: the whole log inside
compiled code (what :func:`lt_graph.imm.run_filter` does), and step by step through the
:class:`~lt_graph.imm.IMMEstimator` methods from Python.  Times are warm (compiled code
loaded); the cold start -- numba compiling every kernel, in a fresh process with an
empty cache -- and the start with the on-disk cache are measured in subprocesses and
printed separately.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from filterpy.kalman import IMMEstimator as FilterPyIMM
from filterpy.kalman import KalmanFilter

from lt_graph.demo import DATASETS, load_dataset
from lt_graph.imm import FilterOptions, IMMEstimator, IMMSettings, ModelFilter, readings_of
from lt_graph.imm.run import initialize_estimator, run_readings
from lt_graph.models.motion import MODELS

from .harness import note, print_table

BASELINE = "FilterPy's ``IMMEstimator`` over three 9-state constant-acceleration Kalman filters on the converted points"

TRANSITION = np.full((3, 3), 0.01) + 0.97 * np.eye(3)
FILTERS = [ModelFilter("cv", 1e-4), ModelFilter("ca", 10.0), ModelFilter("ct", 1e-2, turn_rate_psd=25)]


def stepwise(readings, points, steps: int, settings: IMMSettings) -> float:
    imm = IMMEstimator(FILTERS, TRANSITION, settings=settings)
    initialize_estimator(imm, readings, points, 0, "imm", FilterOptions())
    z, tracker, t = readings.z, readings.trackers[0], readings.time_s
    start = time.perf_counter()
    for k in range(1, steps):
        imm.predict(t[k] - t[k - 1])
        imm.update(z[k], tracker)
        imm.position_estimate()
    return (time.perf_counter() - start) / (steps - 1)


def whole_log(readings, scene, method: str) -> float:
    options = FilterOptions(progress=False, transition=tuple(map(tuple, TRANSITION)),
                            psd={f.model: f.psd for f in FILTERS}, turn_rate_psd=25.0)
    start = time.perf_counter()
    run_readings(readings, scene, method, options)
    return (time.perf_counter() - start) / len(readings)


def filterpy(points, steps: int) -> float:
    ca = MODELS["ca"]
    filters = []
    for q in (1e-2, 10.0, 1e3):
        kf = KalmanFilter(9, 3)
        kf.F, kf.Q = ca.transition(1e-3), ca.process_noise(1e-3, q)
        kf.H = np.zeros((3, 9))
        kf.H[0, 0] = kf.H[1, 3] = kf.H[2, 6] = 1.0
        kf.R = np.eye(3) * (25e-6) ** 2
        kf.x = np.zeros(9)
        kf.x[[0, 3, 6]] = points[0]
        kf.P = np.diag([1e-9, 0.25, 4.0] * 3)
        filters.append(kf)
    imm = FilterPyIMM(filters, np.ones(3) / 3, TRANSITION)
    start = time.perf_counter()
    for k in range(1, steps):
        imm.predict()
        imm.update(points[k])
    return (time.perf_counter() - start) / (steps - 1)


_START = """
import time
start = time.perf_counter()
import numpy as np
from lt_graph.demo import DATASETS, load_dataset
from lt_graph.imm import FilterOptions, run_filter
cube = load_dataset(DATASETS / "cube")
log = cube.log.select(np.arange(200))
ready = time.perf_counter()
for method in ("imm", "rmimm", "kf"):
    run_filter(log, cube.scene, method, FilterOptions(progress=False))
first = time.perf_counter()
for method in ("imm", "rmimm", "kf"):
    run_filter(log, cube.scene, method, FilterOptions(progress=False))
print(first - ready - (time.perf_counter() - first), ready - start)
"""


def start_up(cache_dir: str) -> tuple[float, float]:
    """(seconds the first imm + rmimm + kf runs of a fresh process take beyond warm runs, import seconds)."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    out = subprocess.run([sys.executable, "-c", _START], env=env, check=True, capture_output=True, text=True)
    first, imports = map(float, out.stdout.split())
    return first, imports


def run(quick: bool = False) -> None:
    steps = 2000 if quick else 10000
    cube = load_dataset(DATASETS / "cube")
    readings = readings_of(cube.log.select(np.arange(steps)), cube.scene)
    points, _ = readings.points()
    for method in ("imm", "rmimm"):  # load the compiled kernels before timing
        whole_log(readings_of(cube.log.select(np.arange(50)), cube.scene), cube.scene, method)
    stepwise(readings, points, 50, IMMSettings(ukf_update="unscented"))
    rows = []
    theirs = min(filterpy(points, steps) for _ in range(3))
    rows.append(["FilterPy IMMEstimator, 3 x KF (9-state), 3-D point", theirs * 1e6, 1.0])
    for label, method in (("lt_graph IMM: CV-KF, CA-KF, CT-UKF, tracker reading; whole log compiled", "imm"),
                          ("lt_graph RMIMM (same, residual mean); whole log compiled", "rmimm")):
        t = min(whole_log(readings, cube.scene, method) for _ in range(3))
        rows.append([label, t * 1e6, theirs / t])
    for label, settings in (("lt_graph IMM, step by step (IMMEstimator methods)", IMMSettings()),
                            ("lt_graph RMIMM, step by step", IMMSettings(residual_mean=True)),
                            ("lt_graph IMM, CT with unscented update (numpy UT), step by step",
                             IMMSettings(ukf_update="unscented"))):
        t = min(stepwise(readings, points, steps, settings) for _ in range(3))
        rows.append([label, t * 1e6, theirs / t])
    note(f"{steps:,} steps of the cube log at 1 kHz; best of 3 runs; warm (compiled kernels loaded)")
    print_table(["estimator", "us/step", "speed-up vs FilterPy"], rows)
    note(f"goal: <= 1/5 of FilterPy's time per step ({theirs * 1e6 / 5:.0f} us); measured {rows[1][1]:.1f} us "
          f"(whole log), {rows[3][1]:.1f} us (step by step)")
    with tempfile.TemporaryDirectory() as cache:
        cold, imports = start_up(cache)  # empty cache: numba compiles every kernel
        cached, _ = start_up(cache)  # the kernels just compiled, loaded from disk
    note(f"start-up, first imm + rmimm + kf run of a fresh process beyond a warm run: {cold:.1f} s with an empty "
          f"numba cache (compilation), {cached:.2f} s from the on-disk cache; imports and the cube log {imports:.1f} s")
