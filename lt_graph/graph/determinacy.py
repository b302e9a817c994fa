"""What the data determine, applied to the estimates: unbounded sigmas, and sigmas that are the prior's.

Where the measurement Jacobian has a null space
(:func:`lt_graph.graph.model_observability.observability_of`), the components it moves
are not determined by the data; their posterior sigma is whatever the scene's prior
said, a confident-looking number that is not a measurement result.  Such a component's
sigma is reported as unbounded (``null`` in ``parameters.json``) with the reason, and a
warning names the direction.  A component that is determined in the rank sense but whose
posterior sigma is still at least ``PRIOR_DOMINATED`` of its prior sigma (the data add
less than about 10 % of the information) gets a warning too: its sigma is honest, but it
is the prior's, not the data's.
"""

from __future__ import annotations

import math
import re
from dataclasses import replace

import numpy as np

from ..io.parameters import ParameterEstimate, ParameterSet
from ..io.scene import Scene
from .observability import Observability

__all__ = ["apply_observability", "prior_sigmas", "PRIOR_DOMINATED"]

PRIOR_DOMINATED = 0.95
_COMPONENT = re.compile(r"^(?P<name>.+?)\[(?P<index>[^\]]+)\]$")


def _split(component: str) -> tuple[str, int | None]:
    """``T2.position_m[1]`` -> (``T2.position_m``, 1); ``P1.normal[t1]`` -> (``P1.normal``, None: all of it)."""
    match = _COMPONENT.match(component)
    if not match:
        return component, 0
    index = match.group("index")
    return match.group("name"), int(index) if index.isdigit() else None


def prior_sigmas(scene: Scene) -> dict[str, float | np.ndarray]:
    """The scene's prior sigma of every named quantity it estimates (SI, degrees for rotations' rpy: omitted)."""
    out: dict[str, float | np.ndarray] = {}
    for tracker in scene.trackers:
        if not tracker.reference and tracker.position_sigma_m is not None:
            out[f"{tracker.id}.position_m"] = np.full(3, tracker.position_sigma_m)
        if tracker.latency_sigma_s is not None:
            out[f"{tracker.id}.latency_s"] = tracker.latency_sigma_s
        if tracker.range_offset_sigma_m is not None:
            out[f"{tracker.id}.range_offset_m"] = tracker.range_offset_sigma_m
        for name, sigma in (tracker.alignment_sigma or {}).items():
            out[f"{tracker.id}.alignment.{name}"] = sigma
    for plane in scene.planes:
        if plane.offset_sigma_m is not None:
            out[f"{plane.id}.offset_m"] = plane.offset_sigma_m
    return out


def apply_observability(parameters: ParameterSet, observability: Observability | None,
                        scene: Scene) -> tuple[ParameterSet, list[str]]:
    """Unbounded components' sigmas to NaN (null in JSON) with the reason; warnings for the null space and priors."""
    warnings: list[str] = []
    unbounded: dict[str, dict[int | None, str]] = {}
    if observability is not None:
        for component, description in observability.undetermined().items():
            name, index = _split(component)
            unbounded.setdefault(name, {})[index] = description
        for i, direction in enumerate(observability.directions):
            note = observability.direction_notes[i] if i < len(observability.direction_notes) else None
            text = note or " + ".join(f"{v:.2f} {k}" for k, v in direction.items())
            warnings.append(f"not determined by the data: {text}")
    priors = prior_sigmas(scene)
    out = []
    for p in parameters.parameters:
        if p.name in unbounded and p.sigma is not None:
            p = _unbounded(p, unbounded[p.name])
        elif p.sigma is not None and p.name in priors:
            ratio = np.asarray(p.sigma, float) / np.asarray(priors[p.name], float)
            if np.all(np.isfinite(ratio)) and np.any(ratio >= PRIOR_DOMINATED):
                warnings.append(f"{p.name}: determined by its prior (posterior sigma {_ratio_text(ratio)} of the "
                                "prior's): the data add little")
        out.append(p)
    extra = dict(parameters.extra)
    if warnings:
        extra["warnings"] = warnings
    return ParameterSet(tuple(out), parameters.rms_whitened, parameters.residual_count, extra), warnings


def _ratio_text(ratio: np.ndarray) -> str:
    return f"{float(np.max(ratio)):.0%}"


def _unbounded(p: ParameterEstimate, components: dict[int | None, str]) -> ParameterEstimate:
    reasons = sorted(set(components.values()))
    reason = "not determined by the data (a null direction of the measurement Jacobian): " + "; ".join(reasons)
    if not p.is_vector:
        return replace(p, sigma=math.nan, covariance=None, reason=reason)
    sigma = np.array(p.sigma, float, copy=True)
    if None in components:
        sigma[:] = np.nan
    for index in components:
        if index is not None and index < len(sigma):
            sigma[index] = np.nan
    return replace(p, sigma=sigma, covariance=None, reason=reason)
