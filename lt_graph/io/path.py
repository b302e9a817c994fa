"""``path.csv``: the smoothed or filtered 4D path with its marginal position covariance.

Formats spec section 3.  One row per estimated epoch, world frame; optional
``mode_<name>`` columns hold the motion-model probabilities.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import InputError
from .table import read_table, write_table

POSITION = ("x_m", "y_m", "z_m")
VELOCITY = ("vx_m_s", "vy_m_s", "vz_m_s")
COVARIANCE = ("cov_xx_m2", "cov_xy_m2", "cov_xz_m2", "cov_yy_m2", "cov_yz_m2", "cov_zz_m2")
_UPPER = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
HEADER = ("time_s",) + POSITION + VELOCITY + COVARIANCE


from ..types import PathEstimate  # noqa: E402 (the data type, re-exported)


def write_path(path: str | os.PathLike, estimate: PathEstimate) -> None:
    columns: dict[str, np.ndarray] = {"time_s": estimate.time_s}
    for i, name in enumerate(POSITION):
        columns[name] = estimate.position_m[:, i]
    for i, name in enumerate(VELOCITY):
        columns[name] = estimate.velocity_m_s[:, i]
    for (i, j), name in zip(_UPPER, COVARIANCE):
        columns[name] = estimate.covariance_m2[:, i, j]
    for mode, probability in estimate.modes.items():
        columns[f"mode_{mode}"] = np.asarray(probability, float)
    formats = {"time_s": "%.7f", **{n: "%.10f" for n in POSITION}, **{n: "%.9f" for n in VELOCITY},
               **{n: "%.6e" for n in COVARIANCE}, **{f"mode_{m}": "%.6g" for m in estimate.modes}}
    write_table(path, columns, formats)


def read_path(path: str | os.PathLike) -> PathEstimate:
    data = read_table(path, HEADER, optional_prefixes=("mode_",))
    source = str(path)
    for name in ("time_s",) + POSITION + COVARIANCE:
        if np.isnan(data[name]).any():
            row = int(np.flatnonzero(np.isnan(data[name]))[0])
            raise InputError(source, f"column '{name}' has an empty cell", row + 2)
    n = len(data["time_s"])
    covariance = np.empty((n, 3, 3))
    for (i, j), name in zip(_UPPER, COVARIANCE):
        covariance[:, i, j] = covariance[:, j, i] = data[name]
    modes = {name[5:]: data[name] for name in data if name.startswith("mode_")}
    return PathEstimate(
        data["time_s"],
        np.column_stack([data[n] for n in POSITION]),
        np.column_stack([data[n] for n in VELOCITY]),
        covariance,
        modes,
    )
