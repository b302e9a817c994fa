"""lt-graph: laser-tracker metrology in a factor graph.

The public API (:mod:`lt_graph.api`)::

    import lt_graph as lt
    log, scene = lt.read("log.csv", "scene.toml")       # validated, SI; lt.InputError on bad input
    result = lt.smooth(log, scene)                       # path, parameters, covariance(), warnings, write()
    cal = lt.calibrate(log, scene)                       # the same, plus cal.observability
    obs = lt.observability(log, scene)                   # rank, condition number, named null space
    replay = lt.Replay(scene, lag_s=0.5)                 # replay.push(rows) -> epochs that left the window

Data flow: ``lt_graph.io`` reads files into the data types of ``lt_graph.types`` (SI inside);
``lt_graph.models`` holds one model per instrument and the motion models; ``lt_graph.imm`` the
IMM front end; ``factors/`` the GTSAM factors; ``lt_graph.graph`` builds and solves the graph
(marginals, observability); ``lt_graph.replay`` the fixed-lag smoother; ``lt_graph.report`` the
outputs; ``lt_graph.cli`` is the thin command-line layer over this API.
"""

from .api import ObservabilityResult, Result, calibrate, observability, read, smooth
from .errors import InputError
from .models.instruments import INSTRUMENTS, InstrumentModel
from .replay.memory import Replay
from .types import Log, ParameterEstimate, ParameterSet, PathEstimate, PlaneSpec, Scene, TrackerSpec

__version__ = "0.1.0"

__all__ = ["read", "smooth", "calibrate", "observability", "Replay", "Result", "ObservabilityResult",
           "InputError", "Log", "Scene", "TrackerSpec", "PlaneSpec", "PathEstimate", "ParameterEstimate",
           "ParameterSet", "InstrumentModel", "INSTRUMENTS", "__version__"]
