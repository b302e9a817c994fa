"""Fixed-lag replay with a noise estimate: ``replay --noise-from`` with its Student-t shapes and speed scales.

``smooth --noise estimate`` writes the reading noise, the motion densities, the Student-t shapes of the readings
(``T1.noise_dof``) and of the process noise (``motion.dof``) and the speed classes' density scales
(``motion.speed_scale.*``) to ``parameters.json``; ``replay --noise-from`` reads them back.

* **Simulated logs with truth** (the cube at 1 kHz; Gaussian readings, Student-t readings, time-stamp jitter,
  all three with a larger range noise): the noise estimated once by ``smooth --noise estimate``, then the batched
  replay (lag 0.5 s) with the whole file, beside the **baseline**, the same replay with the file's shapes and
  speed scales taken out (the reading noise and densities alone: what ``--noise-from`` took before), and the
  batch smoother's own result: RMSE and ANEES against the truth, and the replays' real-time factors (CPU).
* **The committed real streams** (datasets/real/look-where-you-work, 30 Hz T-Probe): no truth; each replay's
  position sigmas and positions against the batch smoother's with the same estimate, per speed band.

``python -m bench replay_noise`` (``--quick``: 10k readings).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .harness import note, print_table

ROOT = Path(__file__).resolve().parents[1]
BASELINE = ("the same replay with the estimate's Student-t shapes and speed scales left out of its noise file (the "
            "reading noise and the densities alone, what --noise-from took before), same log, same run")
#: the parameters the baseline's file leaves out
SCHEDULE = ("noise_dof", "motion.dof", "motion.speed_scale.")
LAG_S = 0.5

_CHILD = """
import json, resource, sys
from lt_graph.graph.smoother import SmootherOptions
from lt_graph.replay import ReplayOptions, replay
log, scene, out, noise, lag, gap = sys.argv[1:7]
smoother = SmootherOptions(progress=False, gap_epoch_s=None if gap == "-" else float(gap))
options = ReplayOptions(progress=False, smoother=smoother)
usage = resource.getrusage(resource.RUSAGE_SELF)
cpu0 = usage.ru_utime + usage.ru_stime
s = replay(log, scene, float(lag), out, options=options, noise_from=noise)
usage = resource.getrusage(resource.RUSAGE_SELF)
print(json.dumps({"log_s": s.log_seconds, "wall_s": s.wall_seconds, "cpu_s": usage.ru_utime + usage.ru_stime - cpu0,
                  "epochs": s.epochs}))
"""


def _replay(log: Path, scene: Path, out: Path, noise: Path, gap_epoch_s: float | None = None) -> dict:
    """One replay in its own process (its CPU time alone); ``gap_epoch_s`` as ``--gap-epochs``."""
    gap = "-" if gap_epoch_s is None else str(gap_epoch_s)
    result = subprocess.run([sys.executable, "-c", _CHILD, str(log), str(scene), str(out), str(noise), str(LAG_S), gap],
                            cwd=ROOT, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(ROOT)},
                            check=False)
    if result.returncode:
        raise RuntimeError(result.stderr[-2000:])
    return json.loads(result.stdout.strip().splitlines()[-1])


def _without_schedule(source: Path, target: Path) -> Path:
    """``source``'s parameters without the Student-t shapes and the speed scales (the baseline's noise file)."""
    data = json.loads(source.read_text())
    data["parameters"] = [p for p in data["parameters"] if not any(s in p["name"] for s in SCHEDULE)]
    target.write_text(json.dumps(data, indent=1) + "\n")
    return target


def _schedule_of(parameters: Path) -> str:
    values = {p["name"]: p["value"] for p in json.loads(parameters.read_text())["parameters"]}
    parts = []
    if "T1.noise_dof" in values:
        parts.append(f"readings t {values['T1.noise_dof']:.3g}")
    if "motion.dof" in values:
        parts.append(f"motion t {values['motion.dof']:.3g}")
    from lt_graph.models.speed_densities import CLASS_LABELS, CLASS_NAMES

    scales = [(label, values[f"motion.speed_scale.{n}"]) for n, label in zip(CLASS_NAMES, CLASS_LABELS)
              if f"motion.speed_scale.{n}" in values]
    if scales:
        parts.append("speed scales " + ", ".join(f"{label} {s:.2g}" for label, s in scales))
    return "; ".join(parts) or "none"


def _nees(path, truth_at) -> tuple[float, float]:
    e = path.position_m - truth_at(path.time_s)
    nees = np.einsum("ni,ni->n", e, np.linalg.solve(path.covariance_m2, e[..., None])[..., 0])
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))), float(np.mean(nees))


def run(quick: bool = False) -> None:
    with tempfile.TemporaryDirectory(prefix="lt-graph-replay-noise-") as tmp:
        tmp = Path(tmp)
        _simulated(tmp, 10_000 if quick else 50_000)
        _real(tmp)


def _simulated(tmp: Path, readings: int) -> None:
    import lt_graph as lt
    from lt_graph.io.path import read_path
    from lt_graph.sim import cube, write_simulation
    from lt_graph.sim.noise import ReadingNoiseTruth

    cases = [("Gaussian", ReadingNoiseTruth()), ("Student-t dof 4", ReadingNoiseTruth(dof=4.0)),
             ("time-stamp jitter 20 us", ReadingNoiseTruth(sigma_time_s=20e-6)),
             ("t dof 5 + jitter 20 us + 2x range", ReadingNoiseTruth(scale=(2.0, 1.0, 1.0), dof=5.0,
                                                                     sigma_time_s=20e-6))]
    rows = []
    for seed, (label, truth) in enumerate(cases, start=1):
        folder = tmp / f"sim{seed}"
        sim = cube.simulate(seed, readings=readings, noise=truth)
        write_simulation(folder, sim)
        result = lt.smooth(sim.log, sim.scene, noise="estimate")
        result.write(folder / "S", held_out=False)
        full = folder / "S" / "parameters.json"
        plain = _without_schedule(full, folder / "plain.json")
        skip = sim.log.time_s[0] + 2.0  # the replays' warm-up (the latency settling) left out of their rows
        for out, name, file in (("R", "replay, the whole estimate", full),
                                ("R0", "replay without shapes and scales (baseline)", plain)):
            r = _replay(folder / "log.csv", folder / "scene.toml", folder / out, file)
            path = read_path(folder / out / "path.csv")
            error, anees = _nees(_rows(path, path.time_s > skip), sim.truth.position_at)
            rows.append([label, name, error * 1e6, anees, r["log_s"] / r["cpu_s"], 1e6 * r["cpu_s"] / r["epochs"]])
        error, anees = _nees(result.path, sim.truth.position_at)
        rows.append([label, "batch smoother (smooth --noise estimate)", error * 1e6, anees, "", ""])
        note(f"{label}: the estimate's schedule: {_schedule_of(full)}")
    note(f"the cube at 1 kHz, {readings} readings, the noise estimated once (smooth --noise estimate), the replays at "
         f"lag {LAG_S:g} s (rows from 2 s on: the warm-up left out); ANEES against the truth (d = 3)")
    print_table(["noise", "estimator", "RMSE um", "ANEES", "x real time (CPU)", "CPU us/epoch"], rows)


def _rows(path, keep):
    from dataclasses import replace

    return replace(path, **{f: getattr(path, f)[keep] for f in ("time_s", "position_m", "covariance_m2")})


def _real(tmp: Path) -> None:
    import lt_graph as lt
    from lt_graph.io.path import read_path

    source = ROOT / "datasets" / "real" / "look-where-you-work"
    rows = []
    for name in ("UDP_dyn1_trajectory", "UDP_dyn2_3D_orientation"):
        folder = tmp / name
        folder.mkdir()
        command = str(Path(sys.executable).parent / "lt-graph")
        subprocess.run([command, "import", "auto", str(source / f"{name}.csv"), "--out",
                        str(folder / "log.csv"), "--scene-out", str(folder / "scene.toml")], cwd=ROOT, check=True,
                       capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
        log, scene = lt.read(folder / "log.csv", folder / "scene.toml")
        result = lt.smooth(log, scene, noise="estimate", gap_epoch_s=0.1)
        result.write(folder / "S", held_out=False)
        full = folder / "S" / "parameters.json"
        plain = _without_schedule(full, folder / "plain.json")
        batch = result.path
        speed = np.linalg.norm(batch.velocity_m_s, axis=1)
        for out, label, file in (("R", "replay, the whole estimate", full),
                                 ("R0", "replay without shapes and scales (baseline)", plain)):
            out = folder / out
            _replay(folder / "log.csv", folder / "scene.toml", out, file, gap_epoch_s=0.1)
            path = read_path(out / "path.csv")
            index = np.searchsorted(np.round(batch.time_s, 7), np.round(path.time_s, 7))
            ratio = path.sigma_m / batch.sigma_m[index]
            d = np.linalg.norm(path.position_m - batch.position_m[index], axis=1)
            cells = []
            for _, low, high in (("rest", 0.0, 0.005), ("slow", 0.005, 0.05), ("fast", 0.05, np.inf)):
                band = (speed[index] >= low) & (speed[index] < high)
                cells.append(f"{np.median(ratio[band]):.3f} ({np.median(d[band]) * 1e6:.1f} um)" if band.any()
                             else "")
            rows.append([name, label, *cells])
        note(f"{name}: the estimate's schedule: {_schedule_of(full)}")
    note(f"the committed 30 Hz T-Probe streams, no truth: each replay (lag {LAG_S:g} s, gap epochs 0.1 s) against the "
         "batch smoother with the same estimate, per band of the smoother's speed: the median ratio of the position "
         "sigmas, and the median distance of the positions in brackets")
    print_table(["stream", "replay", "rest (< 5 mm/s)", "slow (5-50 mm/s)", "fast (> 50 mm/s)"], rows)
