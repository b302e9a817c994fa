"""Speed-scheduled motion densities: a target's process noise that grows with its speed.

A white-noise motion model gives a mode one density ``q`` at every speed.  A robot's tool is not so
tidy: standing still it only vibrates, creeping it follows its path within micrometres, at speed its
servo errors and the structure's flexing grow; a density fitted to the whole log is then too large
slow and too small fast (the held-out NIS of a real stream falls from the fast band to the slow one,
docs/noise.md).  Here each interval's densities are multiplied by the scale of its speed class,

    Q_k = s_c(k) Q(q_mode),   c(k) = the class of the interval's mean smoothed speed,

with the classes the decades of :data:`SPEED_EDGES_M_S` (below 1 mm/s, 1-10 mm/s, 10-100 mm/s, above)
and each class's ``s_c`` matched to its own held-out readings (:func:`lt_graph.graph.noise_estimation.
matched_density_scales`: innovation covariance matching, Mehra 1972, per class instead of per log).
Decades, not the validation's bands: the classes are the product's, not its test's.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np

from .motion import MODELS

__all__ = ["SPEED_EDGES_M_S", "CLASS_NAMES", "CLASS_LABELS", "speed_class", "class_scales", "interval_speed_scales"]

#: the speed classes' edges [m/s]: class c holds speeds in [edge[c-1], edge[c])
SPEED_EDGES_M_S = (1e-3, 1e-2, 1e-1)
#: the classes' names (parameter names ``motion.speed_scale.<name>``)
CLASS_NAMES = ("below_1mm_s", "1_10mm_s", "10_100mm_s", "above_100mm_s")
#: and in words (notes, the report's figure)
CLASS_LABELS = ("below 1 mm/s", "1-10 mm/s", "10-100 mm/s", "above 100 mm/s")
_VELOCITY = MODELS["ct"].velocity_index  # the velocity rows of the common 10-state layout


def speed_class(speed_m_s: np.ndarray) -> np.ndarray:
    """Each speed's class index (0 .. len(SPEED_EDGES_M_S))."""
    return np.searchsorted(np.asarray(SPEED_EDGES_M_S), np.asarray(speed_m_s, float), side="right")


def interval_speed_scales(states: np.ndarray, speed_scales: Mapping[int, float]) -> np.ndarray:
    """(n_epochs - 1,) each interval's density scale: its class's (1 for a class not in ``speed_scales``),
    the class of the mean of its two epochs' smoothed speeds (``states`` (n_epochs, 10))."""
    speed = np.linalg.norm(np.asarray(states, float)[:, _VELOCITY], axis=1)
    return class_scales(0.5 * (speed[:-1] + speed[1:]), speed_scales)


def class_scales(speed_m_s: np.ndarray, speed_scales: Mapping[int, float]) -> np.ndarray:
    """Each speed's class's density scale (1 for a class not in ``speed_scales``)."""
    table = np.ones(len(SPEED_EDGES_M_S) + 1)
    for c, s in speed_scales.items():
        table[int(c)] = float(s)
    return table[speed_class(speed_m_s)]
