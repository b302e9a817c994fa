"""The data types every layer shares (placeholder: re-exported while they move here)."""

from .io.log import Log
from .io.parameters import ParameterEstimate, ParameterSet
from .io.path import PathEstimate
from .io.scene import MotionSpec, PlaneSpec, Scene, TrackerSpec

__all__ = ["Log", "Scene", "TrackerSpec", "PlaneSpec", "MotionSpec", "PathEstimate", "ParameterEstimate",
           "ParameterSet"]
