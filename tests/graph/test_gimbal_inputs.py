"""A gimbal-mirror row lacking a component is an input error naming its line, whichever engine would run."""

from __future__ import annotations

import pytest

from lt_graph.cli import main
from lt_graph.sim import write_simulation
from lt_graph.sim.multibeam import simulate


@pytest.mark.parametrize("column", ["range", "azimuth"])
def test_a_gimbal_row_without_a_component_exits_2_with_its_line(tmp_path, capsys, column):
    write_simulation(tmp_path, simulate(seed=0, points_per_plane=4))
    lines = (tmp_path / "log.csv").read_text().splitlines(keepends=True)
    header = next(i for i, line in enumerate(lines) if line.startswith("time_s"))
    names = lines[header].rstrip("\n").split(",")
    at = next(i for i, name in enumerate(names) if name.startswith(column))
    row = header + 3
    cells = lines[row].rstrip("\n").split(",")
    cells[at] = ""
    lines[row] = ",".join(cells) + "\n"
    (tmp_path / "log.csv").write_text("".join(lines))
    code = main(["calibrate", str(tmp_path / "log.csv"), "--scene", str(tmp_path / "scene.toml"), "--out",
                 str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith(f"lt-graph: {tmp_path / 'log.csv'}:{row + 1}: tracker "), err
    assert "Traceback" not in err and not (tmp_path / "out").exists()
