"""Fixed-lag smoothing of a live feed: push readings as they arrive, take the epochs that leave the window.

What you learn from this example:

* ``lt.Replay(scene, lag_s=...)``: the in-memory fixed-lag smoother behind ``lt-graph replay``;
  each ``replay.push(rows)`` takes the readings that arrived since the last push (an
  ``lt.Log``, here cut from a log file with ``log.select``) and returns the epochs that left
  the window (an ``lt.PathEstimate``: time, position, velocity, marginal position covariance),
  each final from then on; ``replay.close()`` returns the rest and sets ``replay.parameters``;
* how late an epoch comes out: at least ``lag_s`` of log time after its own time stamp, and
  longer at the start, where the window stays open until the unknowns estimated online
  (here T2's pose and the latencies) have settled -- at most ``--warm-up-max`` seconds of log;
* the unknowns' estimates at the end of the stream, with their sigmas.

The replay takes its motion modes from the IMM front end, as ``lt.smooth(log, scene,
strategy="imm")`` does; compare it with that batch run, not with ``lt.smooth``'s default
``viterbi`` strategy, whose sigmas differ (on the stand-still of datasets/twotrackers they
come out about a fifth larger).

The log is fed in chunks of ``--chunk`` seconds of log time, as a live feed would arrive.  Each
epoch leaving the window is printed (one in ``--every``) as
``epoch t=... s  x=... y=... z=... mm  sigma=... um  out at ... s``; ``epochs.csv`` (every
epoch, with the log time at which it left the window) and ``parameters.csv`` go to ``--out``::

    python examples/stream_replay.py                               # datasets/twotrackers, lag 0.5 s
    python examples/stream_replay.py --duration 5 --warm-up-max 1 --every 100 --out out/replay
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

import lt_graph as lt

ROOT = Path(__file__).resolve().parent.parent
NAME = Path(__file__).stem


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log", nargs="?", type=Path, default=ROOT / "datasets" / "twotrackers" / "log.csv",
                        help="kinematic log to replay (default: datasets/twotrackers/log.csv)")
    parser.add_argument("--scene", type=Path, default=None, help="scene file (default: scene.toml beside the log)")
    parser.add_argument("--lag", type=float, default=0.5, metavar="S", help="the window's lag, s of log time")
    parser.add_argument("--chunk", type=float, default=0.1, metavar="S", help="log time per push, s")
    parser.add_argument("--every", type=int, default=200, metavar="N", help="print one epoch in N")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="replay only the first S seconds")
    parser.add_argument("--warm-up-max", type=float, default=30.0, metavar="S",
                        help="longest warm-up, s of log time, before the lag holds")
    parser.add_argument("--out", type=Path, default=Path("out") / "examples" / NAME, help="output folder")
    args = parser.parse_args(argv)
    if args.chunk <= 0 or args.every < 1:
        parser.error("--chunk must be > 0 and --every >= 1")

    try:
        log, scene = lt.read(args.log, args.scene or args.log.with_name("scene.toml"))
        replay = lt.Replay(scene, lag_s=args.lag, settle_max_s=args.warm_up_max)
    except lt.InputError as err:
        print(err, file=sys.stderr)
        return 2
    if args.duration is not None:
        log = log.select(log.time_s <= log.time_s[0] + args.duration)
    order = np.argsort(log.time_s, kind="stable")  # a feed delivers in time order across trackers
    log = log.select(order)
    print(f"{args.log}: {len(log)} readings over {log.time_s[-1] - log.time_s[0]:.3f} s, fed in chunks of "
          f"{args.chunk} s to a window of lag {args.lag} s")

    edges = log.time_s[0] + args.chunk * np.arange(1, int(np.ceil((log.time_s[-1] - log.time_s[0]) / args.chunk)) + 2)
    cuts = np.unique(np.concatenate([[0], np.searchsorted(log.time_s, edges, side="left"), [len(log)]]))
    parts, printed, start = [], 0, time.perf_counter()

    def take(epochs: lt.PathEstimate, out_at_s: float) -> None:
        nonlocal printed
        if not len(epochs):
            return
        sigma_um = epochs.sigma_m * 1e6
        parts.append(np.column_stack([epochs.time_s, epochs.position_m * 1e3, sigma_um,
                                      np.full(len(epochs), out_at_s)]))
        for k in range(len(epochs)):
            if printed % args.every == 0:
                x, y, z = epochs.position_m[k] * 1e3
                print(f"epoch t={epochs.time_s[k]:.4f} s  x={x:.4f} y={y:.4f} z={z:.4f} mm  "
                      f"sigma={sigma_um[k]:.2f} um  out at {out_at_s:.2f} s")
            printed += 1

    for a, b in zip(cuts[:-1], cuts[1:]):
        rows = log.select(slice(a, b))
        take(replay.push(rows), float(rows.time_s[-1]))
    take(replay.close(), float(log.time_s[-1]))
    wall = time.perf_counter() - start

    epochs = np.vstack(parts) if parts else np.zeros((0, 6))
    log_span = log.time_s[-1] - log.time_s[0]
    print(f"closed: {len(epochs)} epochs in {wall:.1f} s wall time for {log_span:.2f} s of log "
          f"(real-time factor {log_span / wall:.2f}); {len(cuts) - 1} pushes")
    if len(epochs):
        delay = epochs[:, 5] - epochs[:, 0]
        print(f"an epoch left the window {np.median(delay):.2f} s of log time after its own time stamp "
              f"(median; max {delay.max():.2f} s)")
    print("final parameters (value +- sigma, in m / deg / s):")
    parameter_rows = []
    for p in (replay.parameters.parameters if replay.parameters is not None else ()):
        value = np.atleast_1d(np.asarray(p.value, float))
        sigma = np.full(len(value), np.nan) if p.sigma is None else np.atleast_1d(np.asarray(p.sigma, float))
        print(f"  {p.name} = " + ", ".join(f"{v:.9g} +- {s:.3g}" for v, s in zip(value, sigma)))
        parameter_rows += [(p.name if len(value) == 1 else f"{p.name}[{i}]", v, s)
                           for i, (v, s) in enumerate(zip(value, sigma))]

    args.out.mkdir(parents=True, exist_ok=True)
    np.savetxt(args.out / "epochs.csv", epochs, delimiter=",", fmt=["%.7f", "%.7f", "%.7f", "%.7f", "%.4f", "%.7f"],
               header="time_s,x_mm,y_mm,z_mm,sigma_um,out_at_s", comments="")
    with open(args.out / "parameters.csv", "w", encoding="utf-8") as handle:
        handle.write("name,value,sigma\n")
        handle.writelines(f"{name},{value:.12g},{sigma:.6g}\n" for name, value, sigma in parameter_rows)
    print(f"wrote {args.out / 'epochs.csv'} and {args.out / 'parameters.csv'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
