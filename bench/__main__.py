"""``python -m bench [NAME ...]``: run benchmarks by name; ``all`` runs every one."""

from __future__ import annotations

import argparse
import importlib
import sys

BENCHMARKS = {
    "read_log": "bench.read_log",
    "monte_carlo": "bench.monte_carlo",
    "solver": "bench.solver",
    "imm_step": "bench.imm_step",
    "smoother": "bench.smoother",
    "replay": "bench.replay",
    "calibration_peer": "bench.calibration_peer",
    "robust": "bench.robust",
}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__)
    parser.add_argument("names", nargs="*", default=["all"], help=f"any of: {', '.join(BENCHMARKS)}, all")
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run, not for quoting)")
    args = parser.parse_args(argv)
    names = list(BENCHMARKS) if "all" in args.names else args.names
    for name in names:
        if name not in BENCHMARKS:
            parser.error(f"unknown benchmark {name!r}")
        print(f"== {name}", flush=True)
        importlib.import_module(BENCHMARKS[name]).run(quick=args.quick)
    return 0


if __name__ == "__main__":
    sys.exit(main())
