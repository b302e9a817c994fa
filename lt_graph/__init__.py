"""lt-graph: laser-tracker metrology in a factor graph.

The public API (:mod:`lt_graph.api`)::

    import lt_graph as lt
    log, scene = lt.read("log.csv", "scene.toml")       # validated, SI; lt.InputError on bad input
    imported = lt.import_file("export.txt")              # SA / emScon / T-Mac / delimited -> .to_log(), .write()
    text = lt.starter_scene(imported.to_log())           # a scene to start from, guesses commented
    result = lt.smooth(log, scene)                       # path, parameters, covariance(), warnings, write()
    cal = lt.calibrate(log, scene)                       # the same, plus cal.observability
    obs = lt.observability(log, scene)                   # rank, condition number, named null space
    val = lt.validate(log, scene, folds=5)                # held-out NIS against chi-square: validation.json
    result = lt.smooth(log, scene, noise="estimate")      # the noise estimated from the log, each with its sigma
    replay = lt.Replay(scene, lag_s=0.5)                 # replay.push(rows) -> epochs that left the window

Data flow: ``lt_graph.io`` reads files into the data types of ``lt_graph.types`` (SI inside);
``lt_graph.models`` holds one model per instrument and the motion models; ``lt_graph.imm`` the
IMM front end; ``factors/`` the GTSAM factors; ``lt_graph.graph`` builds and solves the graph
(marginals, observability); ``lt_graph.replay`` the fixed-lag smoother; ``lt_graph.report`` the
outputs; ``lt_graph.cli`` is the thin command-line layer over this API.
"""

__version__ = "0.1.0"

from . import memory as _memory

_memory.configure()  # before any large array: see lt_graph.memory

# name -> module: the API is imported on first use, so that importing a low layer (``lt_graph.models``, as
# ``factors/`` does) does not pull in the graph layer that builds on ``factors/`` (no import cycle), and
# ``lt-graph --help`` does not load GTSAM
_EXPORTS = {
    "read": "api", "import_file": "api", "starter_scene": "api", "smooth": "api", "calibrate": "api", "observability": "api", "validate": "api", "Result": "api",
    "ObservabilityResult": "api", "Replay": "replay.memory", "InputError": "errors",
    "Log": "types", "Scene": "types", "TrackerSpec": "types", "PlaneSpec": "types", "PathEstimate": "types",
    "ParameterEstimate": "types", "ParameterSet": "types",
    "InstrumentModel": "models.instruments", "INSTRUMENTS": "models.instruments",
}

__all__ = list(_EXPORTS) + ["__version__"]


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'lt_graph' has no attribute {name!r}")
    from importlib import import_module

    value = getattr(import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
