"""Built-in simulators (``lt-graph simulate SCENARIO``): log, scene and truth for known set-ups.

* ``cube`` — Ulrich section IV: a reflector carried along a cube's edges and
  semicircles on its faces, one tracker at 1 kHz (:mod:`lt_graph.sim.cube`);
* ``multibeam`` — Zhuang et al. section 4.1: three trackers, three planes
  (:mod:`lt_graph.sim.multibeam`);
* ``twotrackers`` — the cube run read by a second tracker of unknown pose and
  latency, asynchronously (:mod:`lt_graph.sim.twotrackers`);
* ``multilateration`` — range-only trackers (laser tracers, interferometers) on
  points of three planes: Zhuang's distance-only case (:mod:`lt_graph.sim.multilateration`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..io.log import Log, write_log
from ..io.parameters import ParameterSet, write_parameters
from ..io.scene import Scene, write_scene
from ..io.truth import Truth, write_truth


@dataclass(frozen=True, eq=False)
class Simulation:
    name: str
    seed: int
    log: Log
    scene: Scene
    truth: Truth
    truth_parameters: ParameterSet
    notes: tuple[str, ...] = ()
    #: the readings' true noise (:class:`lt_graph.sim.noise.ReadingNoiseTruth`, one or per tracker id) when a
    #: scenario was given one; None: the scene's own white Gaussian noise
    noise: object = None


def write_simulation(out: str | os.PathLike, simulation: Simulation) -> list[Path]:
    """Write ``log.csv``, ``scene.toml``, ``truth.csv`` and ``truth_parameters.json`` into ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    header = (f"simulated by: lt-graph simulate {simulation.name} --seed {simulation.seed}",) + simulation.notes
    paths = [out / "log.csv", out / "scene.toml", out / "truth.csv", out / "truth_parameters.json"]
    write_log(paths[0], simulation.log, comments=header)
    write_scene(paths[1], simulation.scene, comments=("lt-graph scene v1",) + header)
    write_truth(paths[2], simulation.truth)
    write_parameters(paths[3], simulation.truth_parameters)
    return paths


def simulate(name: str, seed: int = 0, **options) -> Simulation:
    """Run a built-in scenario by name."""
    from . import cube, multibeam, multilateration, twotrackers

    scenarios = {"cube": cube.simulate, "multibeam": multibeam.simulate, "twotrackers": twotrackers.simulate,
                 "multilateration": multilateration.simulate}
    return scenarios[name](seed=seed, **options)


SCENARIOS = ("cube", "multibeam", "twotrackers", "multilateration")
