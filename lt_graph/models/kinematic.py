"""The kinematic reading: latency between the target's motion and the reading's time stamp.

Ulrich eq. (20), (21) and (31).  A reading stamped ``t`` measures the target
where it was at ``t - t_s`` (``t_s`` = latency, formats spec section 2), so the
target at the stamp is

    x_k = x + v t_s + 1/2 a t_s^2                       (eq. 31; eq. 20 without a)

with ``x`` the point of the reading (eq. 30).  To first order its covariance is

    P_k = P + t_s^2 S_v + (v + a t_s)(v + a t_s)^T s_ts^2 + 1/4 t_s^4 S_a

(``S_v``, ``S_a`` the velocity and acceleration covariances, ``s_ts`` the
latency sigma, all independent).  The velocity term is taken exactly for
independent Gaussian v and t_s, ``(t_s^2 + s_ts^2) S_v``: the product's variance
has the extra ``s_v^2 s_ts^2``, which matters when a velocity component is near
zero.  Its diagonal without that and the acceleration terms is eq. (21):
``s_xk^2 = s_x^2 + t_s^2 s_vx^2 + v_x^2 s_ts^2``.

Read backwards, eq. (31) is what a reading stamped ``t`` sees of a target whose state at the
stamp is known: ``p(t - L) = p - v L + 1/2 a L^2`` (:func:`observed_position`), the form the
filters and the factors need; its derivative in ``L`` is ``-(v - a L)``.  In reading space the
latency's uncertainty adds ``sigma_L^2 J ((v - L a)(v - L a)^T + Sigma_v) J^T`` to the reading
covariance (eq. 21 carried through the reading Jacobian ``J``, eq. 33 per model:
:func:`reading_covariance`).
"""

from __future__ import annotations

import numpy as np


def kinematic_point(point, velocity, latency_s, acceleration=None) -> np.ndarray:
    """Eq. (31): the target at the stamp from the point measured ``latency_s`` earlier (..., 3)."""
    point = np.asarray(point, float)
    latency = np.asarray(latency_s, float)[..., None]
    out = point + np.asarray(velocity, float) * latency
    if acceleration is not None:
        out = out + 0.5 * np.asarray(acceleration, float) * latency**2
    return out


def kinematic_covariance(point_covariance, velocity, latency_s, latency_sigma_s, velocity_covariance=None,
                         acceleration=None, acceleration_covariance=None) -> np.ndarray:
    """First-order covariance of eq. (31) (..., 3, 3): the full-matrix form of eq. (21)."""
    velocity = np.asarray(velocity, float)
    latency = np.asarray(latency_s, float)[..., None, None]
    rate = velocity if acceleration is None else velocity + np.asarray(acceleration, float) * latency[..., 0]
    out = np.asarray(point_covariance, float) + np.asarray(latency_sigma_s, float)[..., None, None] ** 2 \
        * rate[..., :, None] * rate[..., None, :]
    if velocity_covariance is not None:
        sigma2 = np.asarray(latency_sigma_s, float)[..., None, None] ** 2
        out = out + (latency**2 + sigma2) * np.asarray(velocity_covariance, float)
    if acceleration_covariance is not None:
        out = out + 0.25 * latency**4 * np.asarray(acceleration_covariance, float)
    return out


def eq21_variances(point_variances, velocity, velocity_variances, latency_s, latency_sigma_s) -> np.ndarray:
    """Ulrich eq. (21) as printed: ``s_x^2 + t_s^2 s_vx^2 + v_x^2 s_ts^2`` per axis (..., 3)."""
    latency = np.asarray(latency_s, float)[..., None]
    sigma = np.asarray(latency_sigma_s, float)[..., None]
    return (np.asarray(point_variances, float) + latency**2 * np.asarray(velocity_variances, float)
            + np.asarray(velocity, float) ** 2 * sigma**2)


def observed_position(position, velocity, latency_s, acceleration=None) -> np.ndarray:
    """Eq. (31) read backwards: the target a reading stamped ``t`` sees, ``p - v L + 1/2 a L^2`` (..., 3),
    from the state at the stamp."""
    return kinematic_point(position, velocity, -np.asarray(latency_s, float), acceleration)


def observed_position_rate(velocity, latency_s, acceleration=None) -> np.ndarray:
    """d :func:`observed_position` / dL = ``-(v - a L)`` (..., 3)."""
    rate = -np.asarray(velocity, float)
    if acceleration is not None:
        rate = rate + np.asarray(latency_s, float)[..., None] * np.asarray(acceleration, float)
    return rate


def reading_covariance(reading_sigmas, reading_jacobian, velocity, latency_s, latency_sigma_s,
                       velocity_covariance=None, acceleration=None) -> np.ndarray:
    """The kinematic reading covariance (..., m, m), eq. (21) in reading space (eq. 33 for one model):

    ``diag(s^2) + sigma_L^2 J ((v - L a)(v - L a)^T + Sigma_v) J^T`` with ``J = d reading / d point``
    (..., m, 3) of the instrument model and ``s`` the reading sigmas (..., m).  The ``L^2 Sigma_v``
    term is not here: it enters through the state's own covariance when ``J`` is applied to it.
    """
    jac = np.asarray(reading_jacobian, float)
    rate = -observed_position_rate(velocity, latency_s, acceleration)
    inner = rate[..., :, None] * rate[..., None, :]
    if velocity_covariance is not None:
        inner = inner + np.asarray(velocity_covariance, float)
    sigma = np.asarray(reading_sigmas, float)
    out = np.asarray(latency_sigma_s, float)[..., None, None] ** 2 * (jac @ inner @ np.swapaxes(jac, -1, -2))
    return out + sigma[..., :, None] ** 2 * np.eye(sigma.shape[-1])
