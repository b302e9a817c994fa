"""How a factor reads the target's position from a ``Values``: a ``Point3`` key, or a
kinematic state vector (``lt_graph.models.motion`` layout) seen with a latency.

A reading stamped ``t`` sees the target where it was at ``t - L`` (Ulrich eq. 20, 31): from
the state at the stamp the observed position is ``p - v L + a L^2 / 2`` (the acceleration
term only where the model has an acceleration), with derivative ``-(v - a L)`` in ``L``:
:func:`lt_graph.models.kinematic.observed_position` and ``observed_position_rate``.  ``L`` is
a scalar key (``double``) or a constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lt_graph.models.kinematic import observed_position, observed_position_rate
from lt_graph.models.motion import MODELS

__all__ = ["TargetReader", "resolve_model"]


def resolve_model(state_model):
    """A motion model from a name ('cv', 'ca', 'ct') or a model object; None stays None."""
    if state_model is None:
        return None
    if isinstance(state_model, str):
        try:
            return MODELS[state_model]
        except KeyError:
            raise ValueError(f"unknown motion model {state_model!r}; expected one of {sorted(MODELS)}") from None
    return state_model


def _as_slice(index) -> slice | None:
    index = np.asarray(index, dtype=np.intp)
    if index.size == 0:
        return None
    step = int(index[1] - index[0]) if index.size > 1 else 1
    if not np.array_equal(index, np.arange(index[0], index[0] + step * index.size, step)):
        raise ValueError("state components must be evenly spaced")
    return slice(int(index[0]), int(index[-1]) + 1, step)


@dataclass(frozen=True)
class TargetReader:
    """The target of a reading: ``key`` and, for a state target, the model's layout and latency."""

    key: int
    model: object = None  # None: a Point3 key
    latency_key: int | None = None
    latency: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "model", resolve_model(self.model))
        if self.model is None and (self.latency_key is not None or self.latency != 0.0):
            raise ValueError("a latency needs a state target (it acts through the velocity): pass state_model")

    @property
    def is_state(self) -> bool:
        return self.model is not None

    @property
    def dimension(self) -> int:
        return 3 if self.model is None else int(self.model.dimension)

    @property
    def has_latency(self) -> bool:
        return self.model is not None and (self.latency_key is not None or self.latency != 0.0)

    def keys(self) -> list[int]:
        return [self.key] + ([self.latency_key] if self.latency_key is not None else [])

    def reader(self):
        """``read(values, jac) -> (p, dp_dx (3, n) or None, dp_dL (3,) or None)``, a closure with the layout bound."""
        key, model, latency_key, latency0 = self.key, self.model, self.latency_key, float(self.latency)
        if model is None:
            eye = np.eye(3)

            def read_point(values, jac):
                p = values.atPoint3(key)
                return p, (eye if jac else None), None

            return read_point
        n = int(model.dimension)
        ps = _as_slice(model.position_index)
        vs = _as_slice(model.velocity_index)
        acs = _as_slice(model.acceleration_index)
        has_latency = self.has_latency
        selection = np.zeros((3, n))
        selection[np.arange(3), np.asarray(model.position_index)] = 1.0
        pos_cols = np.asarray(model.position_index)
        vel_cols = np.asarray(model.velocity_index)
        acc_cols = np.asarray(model.acceleration_index)

        if not has_latency:
            def read_state(values, jac):
                x = values.atVector(key)
                return x[ps], (selection if jac else None), None

            return read_state

        def read_state_latency(values, jac):
            x = values.atVector(key)
            lat = values.atDouble(latency_key) if latency_key is not None else latency0
            a = x[acs] if acs is not None else None
            p = observed_position(x[ps], x[vs], lat, a)
            if not jac:
                return p, None, None
            d = np.zeros((3, n))
            d[np.arange(3), pos_cols] = 1.0
            d[np.arange(3), vel_cols] = -lat
            if acs is not None:
                d[np.arange(3), acc_cols] = 0.5 * lat * lat
            return p, d, observed_position_rate(x[vs], lat, a)

        return read_state_latency
