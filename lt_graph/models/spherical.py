"""The ideal spherical tracker: reading (range d, azimuth theta, zenith phi) <-> point, Ulrich eq. (1).

``x = d cos(theta) sin(phi)``, ``y = d sin(theta) sin(phi)``, ``z = d cos(phi)``
in the tracker frame.  First-order covariance of the point is ``J S J^T`` with
``J = d(x, y, z) / d(d, theta, phi)`` and ``S`` the reading covariance; its
diagonal for a diagonal ``S`` is Ulrich eq. (19).

All functions are vectorised over leading axes.  :func:`reading_and_jacobian_into` is the
compiled copy of :func:`reading_from_point` and :func:`reading_jacobian` for one point: the
IMM's per-step kernel and the reading factor call it, where a numpy call on three numbers costs
more than the arithmetic; a test holds it equal to the numpy functions.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


def point_from_reading(range_m, azimuth_rad, zenith_rad) -> np.ndarray:
    """Eq. (1): the point (..., 3) in the tracker frame."""
    d, theta, phi = np.broadcast_arrays(*(np.asarray(v, float) for v in (range_m, azimuth_rad, zenith_rad)))
    sin_phi = np.sin(phi)
    return np.stack([d * np.cos(theta) * sin_phi, d * np.sin(theta) * sin_phi, d * np.cos(phi)], axis=-1)


def reading_from_point(point) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of eq. (1): (range, azimuth in (-pi, pi], zenith in [0, pi])."""
    point = np.asarray(point, float)
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    horizontal = np.hypot(x, y)
    return np.sqrt(horizontal**2 + z**2), np.arctan2(y, x), np.arctan2(horizontal, z)


def point_jacobian(range_m, azimuth_rad, zenith_rad) -> np.ndarray:
    """d(x, y, z) / d(d, theta, phi), shape (..., 3, 3); columns range, azimuth, zenith."""
    d, theta, phi = np.broadcast_arrays(*(np.asarray(v, float) for v in (range_m, azimuth_rad, zenith_rad)))
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    jac = np.empty(d.shape + (3, 3))
    jac[..., 0, 0], jac[..., 0, 1], jac[..., 0, 2] = ct * sp, -d * st * sp, d * ct * cp
    jac[..., 1, 0], jac[..., 1, 1], jac[..., 1, 2] = st * sp, d * ct * sp, d * st * cp
    jac[..., 2, 0], jac[..., 2, 1], jac[..., 2, 2] = cp, 0.0, -d * sp
    return jac


def reading_jacobian(point) -> np.ndarray:
    """d(d, theta, phi) / d(x, y, z), shape (..., 3, 3); rows range, azimuth, zenith."""
    point = np.asarray(point, float)
    x, y, z = point[..., 0], point[..., 1], point[..., 2]
    rho2 = x * x + y * y
    rho = np.sqrt(rho2)
    r2 = rho2 + z * z
    r = np.sqrt(r2)
    jac = np.empty(point.shape[:-1] + (3, 3))
    jac[..., 0, 0], jac[..., 0, 1], jac[..., 0, 2] = x / r, y / r, z / r
    jac[..., 1, 0], jac[..., 1, 1], jac[..., 1, 2] = -y / rho2, x / rho2, 0.0
    jac[..., 2, 0], jac[..., 2, 1], jac[..., 2, 2] = x * z / (r2 * rho), y * z / (r2 * rho), -rho / r2
    return jac


def point_covariance(range_m, azimuth_rad, zenith_rad, reading_covariance) -> np.ndarray:
    """First-order covariance ``J S J^T`` of the point (..., 3, 3).

    ``reading_covariance`` is (3, 3), (..., 3, 3), or the three sigmas (3,) of a
    diagonal reading covariance.
    """
    jac = point_jacobian(range_m, azimuth_rad, zenith_rad)
    s = np.asarray(reading_covariance, float)
    if s.shape[-1:] == (3,) and s.ndim == 1:
        s = np.diag(s**2)
    return jac @ s @ np.swapaxes(jac, -1, -2)


def eq19_variances(range_m, azimuth_rad, zenith_rad, sigma_range, sigma_azimuth, sigma_zenith) -> np.ndarray:
    """Ulrich eq. (19) as printed: the variances of x, y, z (..., 3), no correlations."""
    d, theta, phi = (np.asarray(v, float) for v in (range_m, azimuth_rad, zenith_rad))
    sx = (np.cos(theta) * np.sin(phi)) ** 2 * sigma_range**2 + (-d * np.sin(phi) * np.sin(theta)) ** 2 * sigma_azimuth**2 \
        + (d * np.cos(phi) * np.cos(theta)) ** 2 * sigma_zenith**2
    sy = (np.sin(theta) * np.sin(phi)) ** 2 * sigma_range**2 + (d * np.cos(theta) * np.sin(phi)) ** 2 * sigma_azimuth**2 \
        + (d * np.cos(phi) * np.sin(theta)) ** 2 * sigma_zenith**2
    sz = np.cos(phi) ** 2 * sigma_range**2 + (-d * np.sin(phi)) ** 2 * sigma_zenith**2
    return np.stack([sx, sy, sz], axis=-1)


def wrap_angle(angle):
    """Angle wrapped to (-pi, pi]."""
    return np.pi - np.mod(np.pi - np.asarray(angle, float), 2 * np.pi)


@njit(cache=True)
def reading_and_jacobian_into(x, y, zc, z, J):
    """Eq. (1) inverse and its Jacobian at the tracker-frame point ``(x, y, zc)`` into ``z`` (3,), ``J`` (3, 3).

    The same values as :func:`reading_from_point` and :func:`reading_jacobian`, sharing the
    intermediate terms; one compiled call instead of some twenty numpy ones for a single point.
    """
    rho2 = x * x + y * y
    r2 = rho2 + zc * zc
    rng = math.sqrt(r2)
    rho = math.sqrt(rho2)
    z[0] = rng
    z[1] = math.atan2(y, x)
    z[2] = math.atan2(rho, zc)
    J[0, 0] = x / rng
    J[0, 1] = y / rng
    J[0, 2] = zc / rng
    inv_rho2 = 1.0 / rho2
    J[1, 0] = -y * inv_rho2
    J[1, 1] = x * inv_rho2
    J[1, 2] = 0.0
    f = zc / (r2 * rho)
    J[2, 0] = x * f
    J[2, 1] = y * f
    J[2, 2] = -rho / r2


@njit(cache=True)
def _reading_rows(local, z, J):
    for k in range(local.shape[0]):
        reading_and_jacobian_into(local[k, 0], local[k, 1], local[k, 2], z[k], J[k])


def reading_and_jacobian(local) -> tuple[np.ndarray, np.ndarray]:
    """:func:`reading_and_jacobian_into` for points (r, 3) in the tracker frame: ``(z (r, 3), J (r, 3, 3))``."""
    local = np.array(local, float, order="C", ndmin=2)
    z, J = np.empty_like(local), np.empty((len(local), 3, 3))
    _reading_rows(local, z, J)
    return z, J
