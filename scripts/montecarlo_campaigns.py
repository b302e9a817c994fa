"""The demo's Monte Carlo campaigns: cube, twotrackers, multibeam and multilateration, N seeds each.

Runs :func:`lt_graph.montecarlo.run_campaign` for the built-in scenarios and writes
one ``report.html`` and ``results.json`` for all of them into ``--out`` (default
``out/montecarlo``); prints the verdict table and the wall times.  The kinematic runs are
short (``--duration-scale`` of the ~35 s cube path, default 0.15: the 3 s stand-still and
about two edges) so that 100 runs of each take minutes; ``--scheduler ADDRESS`` sends the
runs to a Dask cluster instead of ``--jobs`` local processes.

    .venv/bin/python scripts/montecarlo_campaigns.py --runs 100 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    from lt_graph.montecarlo import run_campaign, write_campaign
    from lt_graph.io.atomic import write_text
    from lt_graph.montecarlo.report import HEADER, findings, summary_json, summary_rows

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address (default: local processes)")
    parser.add_argument("--out", default="out/montecarlo")
    parser.add_argument("--duration-scale", type=float, default=0.15, help="cube (share of the full path)")
    parser.add_argument("--twotrackers-duration-scale", type=float, default=None,
                        help="twotrackers (default: --duration-scale)")
    parser.add_argument("--rate-scale", type=float, default=1.0,
                        help="cube, twotrackers: the trackers' rates as a share of the scenario's (0.25: 250 Hz)")
    parser.add_argument("--noise", choices=("scene", "estimate"), default="scene",
                        help="cube, twotrackers: the smoother's noise, the scene's or estimated from each run's log")
    parser.add_argument("--points-per-plane", type=int, default=30, help="multibeam")
    parser.add_argument("--procedures", default="one-shot", help="multibeam calibration, comma-separated")
    parser.add_argument("--scenarios", default="cube,twotrackers,multibeam,multilateration")
    parser.add_argument("--first-seed", type=int, default=1000)
    parser.add_argument("--save", default=None, help="also pickle the campaigns here (to re-render with --load)")
    parser.add_argument("--summary", action="store_true", help="also write summary.json (no per-run arrays)")
    parser.add_argument("--note", default=None, help="summary.json's note on how the campaigns were run")
    parser.add_argument("--load", default=None, help="re-render the report from --save pickles (comma-separated: "
                        "their campaigns in that order), run nothing")
    args = parser.parse_args(argv)

    options = {"cube": {"duration_scale": args.duration_scale, "rate_scale": args.rate_scale, "noise": args.noise},
               "twotrackers": {"duration_scale": args.twotrackers_duration_scale or args.duration_scale,
                               "rate_scale": args.rate_scale, "noise": args.noise},
               "multibeam": {"points_per_plane": args.points_per_plane,
                             "procedures": [p for p in args.procedures.split(",") if p]},
               "multilateration": {}}
    campaigns = []
    start = time.perf_counter()
    if args.load:
        for name in args.load.split(","):
            with open(name, "rb") as handle:
                campaigns += pickle.load(handle)
    else:
        for scenario in [s for s in args.scenarios.split(",") if s]:
            campaigns.append(run_campaign(scenario, args.runs, jobs=args.jobs, scheduler=args.scheduler,
                                          options=options[scenario], first_seed=args.first_seed))
        if args.save:
            with open(args.save, "wb") as handle:
                pickle.dump(campaigns, handle)
    paths = write_campaign(campaigns, args.out)
    if args.summary:  # what docs/montecarlo keeps for the demo report
        note = args.note or ("summary of results.json from `.venv/bin/python scripts/montecarlo_campaigns.py " +
                             " ".join(argv if argv is not None else sys.argv[1:]) + "`")
        note += "; per-run and per-epoch arrays left out"
        summary = Path(args.out) / "summary.json"
        write_text(summary, json.dumps(summary_json(campaigns, note), indent=1) + "\n")
        paths.append(summary)
    total = time.perf_counter() - start

    rows = [HEADER] + [[str(c) for c in row] for row in summary_rows(campaigns)]
    widths = [max(len(r[i]) for r in rows) for i in range(len(HEADER))]
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths)))
    print()
    for line in findings(campaigns):
        print("-", line)
    print()
    for c in campaigns:
        print(f"{c.title}: {len(c.runs)} runs in {c.wall_seconds:.0f} s on {c.workers} workers ({c.backend}); "
              f"{c.run_seconds / len(c.runs):.1f} s per run")
    print(f"total {total:.0f} s")
    for path in paths:
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
