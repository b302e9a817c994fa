"""Before going on site: compare candidate tracker placements by what their readings could determine.

What you learn from this example:

* making variants of a scene with ``dataclasses.replace`` on ``scene.trackers`` entries (a
  ``lt.TrackerSpec`` is frozen; positions in m, rotations in rad inside the scene);
* predicting the readings a set-up would give of a set of points with the instruments' own
  models (``lt.INSTRUMENTS[tracker.model]``: ``point_from_reading`` / ``reading_from_point``
  in the tracker frame, ``p_world = R p_tracker + t`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)``),
  so that each candidate is analysed on readings consistent with its own geometry;
* ``lt.observability(log, scene, measurements=...)``: the rank of the measurement Jacobian over
  the named unknowns, their number, the condition number (how much worse the weakest determined
  combination is known than the best) and the null space by name (what the data cannot
  determine), all without solving anything.

The candidates, made from the given scene (``--move`` names the tracker that is moved, by
default the last one; ``--other`` the one it is lined up with):

* ``as-given``: the scene as read;
* ``raised``: the moved tracker 0.5 m higher;
* ``collinear``: the moved tracker on the line through the reference tracker and ``--other``,
  as far from the reference as ``--other`` but on the other side (Zhuang et al. Theorem 1: with
  spherical trackers and distances only this leaves the line free to swing about the reference);
* ``without-MOVED``: the moved tracker left out (one station fewer).

Each is analysed for every ``--measurements`` kind (default both): ``angles-and-distance`` and
``distance`` (interferometer distances only, Zhuang's eq. 21).  On the shipped
``datasets/multibeam`` (three gimbal-mirror trackers) the readings with angles determine every
unknown for every candidate and the placement shows only in the condition number; with
distances only the mirror offsets and the beam-length offsets leave a null space for every
candidate, and with one station fewer nothing at all is determined.  Writes
``placements.csv`` and ``placements.md`` (one row per candidate and measurement kind: rank,
n_parameters, condition number, null space dimension and directions) into ``--out``::

    python examples/compare_tracker_placements.py
    python examples/compare_tracker_placements.py my/static_log.csv --scene my/scene.toml --move T4
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import sys
from pathlib import Path

import numpy as np

import lt_graph as lt

ROOT = Path(__file__).resolve().parent.parent
NAME = Path(__file__).stem
MEASUREMENTS = ("angles-and-distance", "distance")
COLUMNS = ("candidate", "measurements", "rank", "n_parameters", "condition_number", "null_space_dim", "null_space")


def rotation(rpy_rad) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)``: tracker frame to world frame (formats spec section 2)."""
    roll, pitch, yaw = rpy_rad
    cr, sr, cp, sp, cy, sy = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def readings(log: lt.Log) -> np.ndarray:
    return np.column_stack([log.range_m, log.azimuth_rad, log.zenith_rad])


def world_points(log: lt.Log, scene: lt.Scene) -> np.ndarray:
    """Each point of the log in the world frame: the mean of where each tracker's reading puts it, at the
    scene's values (poses, offsets, alignment) -- the points the candidates are then made to read."""
    total, count = np.zeros((len(log.point_ids), 3)), np.zeros(len(log.point_ids))
    for tracker in scene.trackers:
        rows = log.of_tracker(tracker.id) & (log.point >= 0)
        rows &= np.all(np.isfinite(readings(log)), axis=1)
        if not rows.any():
            continue
        model = lt.INSTRUMENTS[tracker.model]
        local = model.point_from_reading(readings(log)[rows], model.parameter_vector(tracker.alignment),
                                         tracker.range_offset_m, log.face[rows])
        world = local @ rotation(tracker.rotation_rpy_rad).T + np.asarray(tracker.position_m)
        np.add.at(total, log.point[rows], world)
        np.add.at(count, log.point[rows], 1)
    if np.any(count == 0):
        missing = [log.point_ids[j] for j in np.flatnonzero(count == 0)]
        raise SystemExit(f"no complete reading (range and both angles) of point(s) {', '.join(missing[:5])}")
    return total / count[:, None]


def predicted_log(log: lt.Log, scene: lt.Scene, points: np.ndarray) -> lt.Log:
    """The log's rows (trackers of ``scene`` only) with the noise-free readings ``scene`` would give of ``points``
    (front face), so that a candidate is analysed at readings consistent with its own geometry."""
    keep = tuple(t for t in log.tracker_ids if t in scene.tracker_ids)
    rows = log.select(np.isin(log.tracker, [log.tracker_ids.index(t) for t in keep]))
    index = np.array([keep.index(t) if t in keep else -1 for t in log.tracker_ids])
    rows = dataclasses.replace(rows, tracker=index[rows.tracker], tracker_ids=keep)
    values = np.full((len(rows), 3), np.nan)
    for tracker in scene.trackers:
        mask = rows.of_tracker(tracker.id)
        model = lt.INSTRUMENTS[tracker.model]
        local = (points[rows.point[mask]] - np.asarray(tracker.position_m)) @ rotation(tracker.rotation_rpy_rad)
        values[mask] = model.reading_from_point(local, model.parameter_vector(tracker.alignment),
                                                tracker.range_offset_m)
    measured = np.isfinite(readings(rows))  # keep the log's pattern of empty cells
    values = np.where(measured, values, np.nan)
    return dataclasses.replace(rows, range_m=values[:, 0], azimuth_rad=values[:, 1], zenith_rad=values[:, 2],
                               face=np.ones(len(rows), np.int8))


def candidates(scene: lt.Scene, move: str, other: str | None) -> dict[str, lt.Scene]:
    """The candidate set-ups (module docstring), each a variant of ``scene``."""
    def moved(position) -> lt.Scene:
        trackers = tuple(dataclasses.replace(t, position_m=tuple(float(v) for v in position)) if t.id == move else t
                         for t in scene.trackers)
        return dataclasses.replace(scene, trackers=trackers)

    target = scene.tracker(move)
    reference = np.asarray(scene.reference.position_m)
    out = {"as-given": scene, "raised": moved(np.asarray(target.position_m) + [0.0, 0.0, 0.5])}
    if other is not None:
        out["collinear"] = moved(2 * reference - np.asarray(scene.tracker(other).position_m))
    out[f"without-{move}"] = dataclasses.replace(scene, trackers=tuple(t for t in scene.trackers if t.id != move))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("log", nargs="?", type=Path, default=ROOT / "datasets" / "multibeam" / "log.csv",
                        help="static log: readings of points (default: datasets/multibeam/log.csv)")
    parser.add_argument("--scene", type=Path, default=None, help="scene file (default: scene.toml beside the log)")
    parser.add_argument("--move", default=None, help="the tracker the candidates move (default: the last one)")
    parser.add_argument("--other", default=None,
                        help="the tracker the collinear candidate lines it up with (default: another non-reference one)")
    parser.add_argument("--measurements", nargs="+", choices=MEASUREMENTS, default=list(MEASUREMENTS))
    parser.add_argument("--out", type=Path, default=Path("out") / "examples" / NAME, help="output folder")
    args = parser.parse_args(argv)

    try:
        log, scene = lt.read(args.log, args.scene or args.log.with_name("scene.toml"))
    except lt.InputError as err:
        print(err, file=sys.stderr)
        return 2
    move = args.move or scene.trackers[-1].id
    if move not in scene.tracker_ids or scene.tracker(move).reference:
        parser.error(f"--move {move}: not a non-reference tracker of the scene ({', '.join(scene.tracker_ids)})")
    others = [t.id for t in scene.trackers if not t.reference and t.id != move]
    other = args.other or (others[0] if others else None)

    points = world_points(log, scene)
    print(f"{args.log}: {len(log.point_ids)} points read by {', '.join(scene.tracker_ids)}; moving {move}")
    rows = []
    for name, candidate in candidates(scene, move, other).items():
        positions = ", ".join(f"{t.id} ({', '.join(f'{v:+.2f}' for v in t.position_m)})" for t in candidate.trackers)
        print(f"\n{name}: {positions} m")
        candidate_log = predicted_log(log, candidate, points)
        for measurements in args.measurements:
            result = lt.observability(candidate_log, candidate, measurements=measurements)
            null_space = result.describe()
            rows.append({"candidate": name, "measurements": measurements, "rank": result.rank,
                         "n_parameters": result.n_parameters, "condition_number": result.condition_number,
                         "null_space_dim": len(result.null_space), "null_space": "; ".join(null_space)})
            print(f"  {measurements:>19}: rank {result.rank} of {result.n_parameters}, condition number "
                  f"{result.condition_number:.3g}, {len(result.null_space)} undetermined direction(s)")
            for line in null_space[:3]:
                print(f"  {'':>19}    {line}")
            if len(null_space) > 3:
                print(f"  {'':>19}    ... and {len(null_space) - 3} more (see placements.csv)")

    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "placements.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows({**row, "condition_number": f"{row['condition_number']:.6g}"} for row in rows)
    lines = ["| candidate | measurements | rank | n_parameters | condition number | null space |",
             "|---|---|---|---|---|---|"]
    for row in rows:
        shown = "; ".join(row["null_space"].split("; ")[:3]) + (" ..." if row["null_space_dim"] > 3 else "")
        lines.append(f"| {row['candidate']} | {row['measurements']} | {row['rank']} | {row['n_parameters']} | "
                     f"{row['condition_number']:.3g} | {row['null_space_dim']}{': ' + shown if shown else ''} |")
    (args.out / "placements.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"\nwrote {args.out / 'placements.csv'} and {args.out / 'placements.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
