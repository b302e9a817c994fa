"""Simulated reading noise beyond the scene's white Gaussian: the truth an estimator of the noise is tested on.

A :class:`ReadingNoiseTruth` describes how one tracker's readings really scatter, against the *nominal*
sigmas its scene states (what a user believes, and what the written ``scene.toml`` keeps).  Per reading
component ``c`` (range, azimuth, zenith; SI throughout: m, rad, s) and true range ``d`` (m):

* **level**: ``a_c = scale_c * nominal_c`` (``scale`` per component, 0.3x .. 3x in the campaigns of
  issue 17);
* **range-proportional term**: ``sigma_c(d) = a_c + b_c * d`` with ``b_c = per_metre[c]`` in the
  component's unit per metre (m/m for range, rad/m for the angles), the manufacturer's "a + b L" form of
  :mod:`lt_graph.models.noise`;
* **heavy tails** (``dof``): a multivariate Student-t over the three components with scale ``sigma_c(d)``,
  drawn as a Gaussian scale mixture, ``e = sigma * z / sqrt(w)``, ``z ~ N(0, I_3)``, one mixing weight
  ``w ~ Gamma(dof/2, rate dof/2)`` (mean 1) per reading shared by its three components (Lange, Little &
  Taylor 1989, JASA 84: 881, section 2).  Each component is then univariate-t with ``dof`` degrees of
  freedom: standard deviation ``sigma * sqrt(dof / (dof - 2))`` for dof > 2, excess kurtosis
  ``6 / (dof - 4)`` for dof > 4.  ``sigma`` is the *scale*, not the standard deviation;
* **time-stamp jitter** (``sigma_time_s``): a reading stamped ``t`` is taken at ``t + t_s`` (besides the
  tracker's latency), ``t_s ~ N(0, sigma_time_s)`` independent per reading, and stays stamped ``t``.  This
  is Ulrich's synchronisation error: to first order the measured point is ``x_k = x + V t_s`` (Ulrich,
  Kinematic laser tracker uncertainty, eq. 20), so a point's kinematic variance gains
  ``V^2 sigma_ts^2`` per axis (eq. 21, whose ``t_s^2 sigma_V^2`` term vanishes for zero-mean ``t_s``).
  The simulator samples the path at the jittered time exactly (no first-order approximation), so the
  error lies along the track and grows with the speed; at rest it vanishes.

The identity truth ``ReadingNoiseTruth()`` draws exactly what the plain Gaussian simulator draws (same
generator calls in the same order), so ``noise=ReadingNoiseTruth()`` reproduces ``noise=None`` bit for bit.

Parameter names of the truth (``truth_parameters.json``), per tracker ``T``: ``T.sigma_range_m``,
``T.sigma_azimuth_rad``, ``T.sigma_zenith_rad`` (the a_c), ``T.sigma_range_m_per_m``,
``T.sigma_azimuth_rad_per_m``, ``T.sigma_zenith_rad_per_m`` (the b_c, only when non-zero),
``T.sigma_time_s`` and ``T.noise_dof`` (only for Student-t noise).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..io.parameters import ParameterEstimate

__all__ = ["COMPONENT_NAMES", "ReadingNoiseTruth", "noise_parameters", "truth_for"]

#: the spherical reading components, as in the parameter names ``T1.sigma_<name>``
COMPONENT_NAMES = ("range_m", "azimuth_rad", "zenith_rad")


def _triple(value) -> tuple[float, float, float]:
    array = np.broadcast_to(np.asarray(value, float), (3,))
    return tuple(float(v) for v in array)


@dataclass(frozen=True)
class ReadingNoiseTruth:
    """One tracker's true reading noise (module docstring).  ``scale`` (3,) or a scalar: a_c over the
    scene's nominal sigma; ``per_metre`` (3,) or a scalar: b_c in SI per metre; ``dof``: Student-t degrees
    of freedom (None: Gaussian); ``sigma_time_s``: time-stamp jitter, 1 sigma, s."""

    scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    per_metre: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dof: float | None = None
    sigma_time_s: float = 0.0

    def __post_init__(self):
        scale, per_metre = _triple(self.scale), _triple(self.per_metre)
        if not all(math.isfinite(s) and s > 0.0 for s in scale):
            raise ValueError(f"scale must be finite and > 0, got {scale!r}")
        if not all(math.isfinite(b) and b >= 0.0 for b in per_metre):
            raise ValueError(f"per_metre must be finite and >= 0, got {per_metre!r}")
        if self.dof is not None and not (math.isfinite(self.dof) and self.dof > 0.0):
            raise ValueError(f"dof must be finite and > 0 (None: Gaussian), got {self.dof!r}")
        if not (math.isfinite(self.sigma_time_s) and self.sigma_time_s >= 0.0):
            raise ValueError(f"sigma_time_s must be finite and >= 0, got {self.sigma_time_s!r}")
        object.__setattr__(self, "scale", scale)
        object.__setattr__(self, "per_metre", per_metre)
        object.__setattr__(self, "dof", None if self.dof is None else float(self.dof))
        object.__setattr__(self, "sigma_time_s", float(self.sigma_time_s))

    @classmethod
    def drawn(cls, rng: np.random.Generator, low: float = 0.3, high: float = 3.0, **others) -> ReadingNoiseTruth:
        """A truth whose three scales are drawn log-uniformly from [low, high] (the other fields as given)."""
        scale = np.exp(rng.uniform(np.log(low), np.log(high), 3))
        return cls(scale=tuple(scale), **others)

    @property
    def is_identity(self) -> bool:
        """True when the readings are the scene's white Gaussian noise at the nominal sigmas."""
        return self.scale == (1.0, 1.0, 1.0) and self.per_metre == (0.0, 0.0, 0.0) and self.dof is None \
            and self.sigma_time_s == 0.0

    def floor(self, nominal: np.ndarray) -> np.ndarray:
        """(3,) the a_c: ``scale * nominal``."""
        return np.asarray(self.scale, float) * np.asarray(nominal, float)

    def sigmas(self, nominal: np.ndarray, distance_m: np.ndarray) -> np.ndarray:
        """(n, 3) the scale ``sigma_c(d) = a_c + b_c d`` of each reading at true range ``distance_m``."""
        d = np.asarray(distance_m, float)[:, None]
        return self.floor(nominal)[None, :] + np.asarray(self.per_metre, float)[None, :] * d

    @property
    def variance_factor(self) -> float:
        """Variance of a component over sigma^2: ``dof / (dof - 2)`` (inf for dof <= 2), 1 for Gaussian."""
        if self.dof is None:
            return 1.0
        return self.dof / (self.dof - 2.0) if self.dof > 2.0 else math.inf

    def draw_time_offsets(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """(count,) ``t_s``: each reading is taken at its stamp plus this (zeros, drawing nothing, without jitter)."""
        if self.sigma_time_s == 0.0:
            return np.zeros(count)
        return rng.normal(0.0, self.sigma_time_s, count)

    def draw_errors(self, nominal: np.ndarray, distance_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, 3) reading errors at true ranges ``distance_m``: per component ``N(0, sigma_c(d))`` in the order
        range, azimuth, zenith (the plain simulator's calls), divided by ``sqrt(w)`` of one ``Gamma(dof/2, rate
        dof/2)`` draw per reading when ``dof`` is set."""
        sigma = self.sigmas(nominal, distance_m)
        count = len(sigma)
        if self.per_metre == (0.0, 0.0, 0.0):  # scalar scales: the very calls of readings.spherical_readings
            errors = np.column_stack([rng.normal(0.0, sigma[0, c] if count else 0.0, count) for c in range(3)])
        else:
            errors = np.column_stack([rng.normal(0.0, sigma[:, c]) for c in range(3)])
        if self.dof is not None:
            w = rng.gamma(self.dof / 2.0, 2.0 / self.dof, count)
            errors = errors / np.sqrt(w)[:, None]
        return errors

    def parameters(self, tracker_id: str, nominal: np.ndarray) -> tuple[ParameterEstimate, ...]:
        """The truth as named parameters (module docstring) for ``truth_parameters.json``."""
        out = [ParameterEstimate(f"{tracker_id}.sigma_{name}", float(a))
               for name, a in zip(COMPONENT_NAMES, self.floor(nominal))]
        out += [ParameterEstimate(f"{tracker_id}.sigma_{name}_per_m", b)
                for name, b in zip(COMPONENT_NAMES, self.per_metre) if b != 0.0]
        out.append(ParameterEstimate(f"{tracker_id}.sigma_time_s", self.sigma_time_s))
        if self.dof is not None:
            out.append(ParameterEstimate(f"{tracker_id}.noise_dof", self.dof))
        return tuple(out)

    def describe(self) -> str:
        parts = [f"scale {list(self.scale)}"]
        if self.per_metre != (0.0, 0.0, 0.0):
            parts.append(f"per metre {list(self.per_metre)}")
        if self.dof is not None:
            parts.append(f"Student-t dof {self.dof:g}")
        if self.sigma_time_s:
            parts.append(f"time jitter {self.sigma_time_s:g} s")
        return ", ".join(parts)


def truth_for(noise: ReadingNoiseTruth | Mapping[str, ReadingNoiseTruth] | None,
              tracker_id: str) -> ReadingNoiseTruth | None:
    """The truth of ``tracker_id``: ``noise`` itself (one truth for every tracker) or its entry in a mapping
    (a tracker it does not name: None, the plain noise)."""
    if noise is None or isinstance(noise, ReadingNoiseTruth):
        return noise
    if not isinstance(noise, Mapping) or not all(isinstance(v, ReadingNoiseTruth) for v in noise.values()):
        raise TypeError("noise must be a ReadingNoiseTruth, a mapping tracker id -> ReadingNoiseTruth, or None")
    return noise.get(tracker_id)


def noise_parameters(noise, trackers) -> tuple[ParameterEstimate, ...]:
    """The true noise parameters of every tracker (``trackers``: their scene specs, nominal sigmas) that
    ``noise`` names; empty when ``noise`` is None, so the default truth files are unchanged."""
    out: list[ParameterEstimate] = []
    for tracker in trackers:
        truth = truth_for(noise, tracker.id)
        if truth is None:
            continue
        out += truth.parameters(tracker.id, tracker.measurement_sigmas)
    return tuple(out)


def known_trackers(noise, tracker_ids) -> None:
    """Raise ValueError when a mapping ``noise`` names a tracker the scenario does not have."""
    if isinstance(noise, Mapping):
        unknown = sorted(set(noise) - set(tracker_ids))
        if unknown:
            raise ValueError(f"noise names unknown trackers {unknown}; the scenario has {list(tracker_ids)}")
