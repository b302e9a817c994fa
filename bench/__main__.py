"""``python -m bench [NAME ...]``: run benchmarks by name; ``all`` runs every one.

Each benchmark's figures also go to ``docs/benchmarks.md`` (its section replaced, the others
kept; :mod:`bench.page`), written after each benchmark so that an interrupted ``all`` keeps
what it finished.  ``--no-page`` only prints.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path

from . import page
from .harness import recording

BENCHMARKS = {
    "read_log": "bench.read_log",
    "monte_carlo": "bench.monte_carlo",
    "solver": "bench.solver",
    "imm_step": "bench.imm_step",
    "smoother": "bench.smoother",
    "scale": "bench.scale",
    "replay": "bench.replay",
    "calibration_peer": "bench.calibration_peer",
    "robust": "bench.robust",
    "noise": "bench.noise",
    "replay_noise": "bench.replay_noise",
}


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("names", nargs="*", default=["all"], help=f"any of: {', '.join(BENCHMARKS)}, all")
    parser.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run, not for quoting)")
    parser.add_argument("--page", type=Path, default=page.PAGE,
                        help="the benchmarks page to update (default docs/benchmarks.md; its .json beside it)")
    parser.add_argument("--no-page", action="store_true", help="print only, leave the benchmarks page alone")
    args = parser.parse_args(argv)
    names = list(BENCHMARKS) if "all" in args.names else args.names
    for name in names:
        if name not in BENCHMARKS:
            parser.error(f"unknown benchmark {name!r}")
    for name in names:
        print(f"== {name}", flush=True)
        started, start = page.machine(), time.perf_counter()
        with recording() as record:
            importlib.import_module(BENCHMARKS[name]).run(quick=args.quick)
        if args.no_page:
            continue
        entry = page.section(name, BENCHMARKS[name], record, argv, args.quick, time.perf_counter() - start, started)
        if page.update(entry, BENCHMARKS, args.page):
            print(f"-> {args.page}: section {name} updated", flush=True)
        else:
            print(f"-> {args.page}: section {name} kept (its full-size figures; a --quick run does not replace "
                  "them)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
