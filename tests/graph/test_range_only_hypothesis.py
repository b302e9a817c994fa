"""Random range-only geometries through ``calibrate`` and ``observability``: exit 0 or 2, never 1.

Hypothesis draws the trackers (3 to 5, anywhere, degenerate on purpose: on a line, in a plane, two in one
place), the planes (known, free or none; one to three of them), the points (1 to 6 per plane, free points),
absolute or relative ranges, and damages the log: readings dropped (a point read by fewer trackers than it
needs), ranges made too short to meet the others.  Exit 2 must name ``FILE:LINE`` and write nothing; exit 0
must write the outputs, with a sigma of null and a reason for what the data do not determine.
"""

from __future__ import annotations

import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lt_graph.cli import main
from lt_graph.sim import write_simulation
from lt_graph.sim.multilateration import simulate


@st.composite
def geometries(draw):
    n = draw(st.integers(3, 5))
    kind = draw(st.sampled_from(["random", "line", "plane", "twin", "near-line"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    centres = rng.uniform(-1.0, 2.5, (n, 3))
    centres[0] = 0.0
    if kind == "line":
        centres = np.outer(np.linspace(0.0, 1.0, n), rng.normal(size=3))
    elif kind == "near-line":
        centres = np.outer(np.linspace(0.0, 1.0, n), rng.normal(size=3)) + rng.normal(0.0, 1e-3, (n, 3))
        centres[0] = 0.0
    elif kind == "plane":
        centres[:, 2] = 0.0
    elif kind == "twin":
        centres[1] = centres[2]
    planes = draw(st.sampled_from(["known", "free", "none"]))
    subset = draw(st.sampled_from([("P1", "P2", "P3"), ("P3",), ("P1", "P3")]))
    return dict(seed=draw(st.integers(0, 10_000)), centres=centres, planes=planes, plane_ids=subset,
                points_per_plane=draw(st.integers(1, 6)), free_points=draw(st.integers(0, 4)) or None,
                ranges=draw(st.sampled_from(["relative", "absolute"]))), \
        draw(st.integers(0, 3)), draw(st.integers(0, 2)), draw(st.booleans())


def _damage(log_path, rng, drops: int, shorten: int) -> None:
    lines = log_path.read_text().splitlines(keepends=True)
    data = [i for i, line in enumerate(lines) if line and not line.startswith(("#", "time_s"))]
    header = next(line for line in lines if line.startswith("time_s")).rstrip("\n").split(",")
    column = header.index(next(c for c in header if c.startswith("range")))
    for i in rng.choice(data, size=min(shorten, len(data)), replace=False):
        cells = lines[i].rstrip("\n").split(",")
        cells[column] = repr(float(rng.uniform(-3.0, 0.01)))  # far shorter than the others allow
        lines[i] = ",".join(cells) + "\n"
    for i in sorted(rng.choice(data, size=min(drops, len(data) - 1), replace=False), reverse=True):
        del lines[i]
    log_path.write_text("".join(lines))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                HealthCheck.too_slow])
@given(geometries())
def test_random_geometries_never_exit_1(tmp_path_factory, case):
    options, drops, shorten, observability = case
    folder = tmp_path_factory.mktemp("geometry")
    try:
        sim = simulate(**options)
    except ValueError:  # the simulator's own refusal (no point to simulate): nothing to test
        return
    write_simulation(folder, sim)
    _damage(folder / "log.csv", np.random.default_rng(options["seed"]), drops, shorten)
    out = folder / "out"
    import contextlib
    import io

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["observability" if observability else "calibrate", str(folder / "log.csv"), "--scene",
                     str(folder / "scene.toml"), "--out", str(out)])
    message = err.getvalue()
    assert code in (0, 2), message
    assert "internal error" not in message and "Traceback" not in message, message
    if code == 2:
        last = message.strip().splitlines()[-1]
        assert last.startswith(f"lt-graph: {folder}"), last  # FILE:LINE: (the log's or the scene's)
        assert not out.exists() or not any(out.iterdir())
        return
    assert (out / "observability.json").is_file()
    if not observability:
        for p in json.loads((out / "parameters.json").read_text())["parameters"]:
            sigma = np.array(p["sigma"], dtype=object).ravel() if p["sigma"] is not None else [None]
            if any(s is None for s in sigma):
                assert p.get("reason"), p
