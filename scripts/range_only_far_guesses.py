"""Range-only calibration from tracker guesses far from the truth (docs/multilateration.md, "Guesses far from the truth").

For each offset (m) and seed: ``lt-graph simulate multilateration`` (3 trackers on odd seeds, 4 on even), its
non-reference trackers' guessed positions moved by N(0, offset) per axis with the prior saying so
(``position_sigma_m = offset``), calibrated; prints the largest parameter error against the truth, the whitened
RMS and the number of solves (the first, and those with the points placed again from the ranges).

    .venv/bin/python scripts/range_only_far_guesses.py --offsets 0.1 0.3 1.0 --seeds 0 1 2 3 4 5 6 7
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace

import numpy as np

from lt_graph.graph.calibration import CalibrationOptions, calibrate
from lt_graph.sim.multilateration import simulate


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--offsets", type=float, nargs="+", default=[0.1, 0.3, 1.0])
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)))
    args = parser.parse_args(argv)
    reached = total = 0
    for offset in args.offsets:
        for seed in args.seeds:
            sim = simulate(seed=seed, trackers=3 if seed % 2 else 4)
            rng = np.random.default_rng(seed + 100)
            trackers = tuple(t if t.reference else replace(
                t, position_m=tuple(np.array(t.position_m) + rng.normal(0.0, offset, 3)), position_sigma_m=offset)
                for t in sim.scene.trackers)
            truth = {p.name: np.atleast_1d(p.value) for p in sim.truth_parameters.parameters}
            start = time.perf_counter()
            result = calibrate(sim.log, replace(sim.scene, trackers=trackers), CalibrationOptions(progress=False))
            error = max(float(np.max(np.abs(np.atleast_1d(p.value) - truth[p.name])))
                        for p in result.parameters.parameters if p.name in truth)
            total += 1
            reached += error < 1e-3
            print(f"offset {offset:g} m  seed {seed}  trackers {len(trackers)}  largest error {error:.2e} m  "
                  f"RMS {result.parameters.rms_whitened:.3g}  solves {len(result.stages) - 1}  "
                  f"{time.perf_counter() - start:.2f} s")
    print(f"{reached} of {total} within 1 mm of the truth")
    return 0


if __name__ == "__main__":
    sys.exit(main())
