"""Motion factors of a switching path: CV, CA and CT intervals between states of one common layout.

A path whose motion model changes from interval to interval (Ulrich section
III.A: the hybrid system, eq. 4-5) needs one state layout for every epoch.  The
common state is the CT model's 10-vector ``[x, vx, ax, y, vy, ay, z, vz, az, omega]``
(:mod:`lt_graph.models.motion`); each interval ``k -> k+1`` gets the factor of its mode:

* ``cv`` (eq. 22-23): position and velocity propagate as CV with ``Q_cv(dt)``; the
  acceleration and turn rate, which CV does not have, are tied to zero at ``k+1``
  with ``sigma_idle`` (they act on nothing while the mode lasts);
* ``rest``: a target standing still: CV's factor with a density of its own, ``psd["rest"]``
  (the smoother's :func:`lt_graph.graph.smoother.rest_modes` chooses it);
* ``ca`` (eq. 24-25): position, velocity and acceleration as CA with ``Q_ca(dt)``;
  the turn rate tied to zero;
* ``ct`` (eq. 26-27): the full 10-state coordinated turn (nonlinear, a ``CustomFactor``
  from :func:`factors.motion.motion_factor`);
* ``switch``: the first interval of a CA or CT stretch entered from another mode.  Its
  acceleration (and turn rate) start afresh, as the IMM's mixing fills a component
  the previous model lacks: position and velocity propagate as CV with the process
  noise of an acceleration of scale ``sigma_switch`` held over the step,
  ``sigma_switch^2 [[dt^4/4, dt^3/2], [dt^3/2, dt^2]]`` per axis added to ``Q_cv``; the
  new acceleration and turn rate get only weak ties to zero (``sigma_switch``,
  ``sigma_turn_switch``), so that the following intervals determine them and a stretch
  of a single interval still leaves no variable free.

The linear ones are C++ ``LinearContainerFactor``s (no Python callback).
"""

from __future__ import annotations

import numpy as np
import gtsam

from lt_graph.models.motion import MODELS

from .motion import motion_factor
from .noise import sqrt_information

__all__ = ["COMMON", "DIMENSION", "interval_factor", "interval_covariance", "interval_log_normaliser",
           "interval_residuals", "interval_costs", "modes_with_switches"]

COMMON = MODELS["ct"]
DIMENSION = int(COMMON.dimension)
_POSITION = np.asarray(COMMON.position_index)
_VELOCITY = np.asarray(COMMON.velocity_index)
_ACCELERATION = np.asarray(COMMON.acceleration_index)
_TURN = int(COMMON.turn_rate_index)


def _select(indices) -> np.ndarray:
    rows = np.zeros((len(indices), DIMENSION))
    rows[np.arange(len(indices)), indices] = 1.0
    return rows


def _model_selection(model) -> np.ndarray:
    """Rows picking a model's own state (in its layout) out of the common state."""
    common = np.empty(model.dimension, int)
    common[np.asarray(model.position_index)] = _POSITION
    common[np.asarray(model.velocity_index)] = _VELOCITY
    if len(model.acceleration_index):
        common[np.asarray(model.acceleration_index)] = _ACCELERATION
    return _select(common)


_CV_ROWS = _model_selection(MODELS["cv"])
_CA_ROWS = _model_selection(MODELS["ca"])
_IDLE_CV = _select(np.concatenate([_ACCELERATION, [_TURN]]))
_IDLE_CA = _select([_TURN])


def _linear(key_k: int, key_next: int, a_k: np.ndarray, a_next: np.ndarray, covariance: np.ndarray):
    """``a_next x_{k+1} + a_k x_k = 0`` with the given covariance, as a C++ linear factor."""
    w = sqrt_information(covariance)
    m = covariance.shape[0]
    factor = gtsam.JacobianFactor(key_k, w @ a_k, key_next, w @ a_next, np.zeros(m), gtsam.noiseModel.Unit.Create(m))
    point = gtsam.Values()
    point.insert(key_k, np.zeros(DIMENSION))
    point.insert(key_next, np.zeros(DIMENSION))
    return gtsam.LinearContainerFactor(factor, point)


def _switch_noise(dt: float, psd_cv: float, sigma_switch: float) -> np.ndarray:
    q = MODELS["cv"].process_noise(dt, psd_cv)
    kernel = sigma_switch**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
    for axis in range(3):
        block = slice(2 * axis, 2 * axis + 2)
        q[block, block] += kernel
    return q


def interval_covariance(mode: str, dt: float, psd: dict, *, turn_rate_psd: float, sigma_idle: float = 1.0,
                        sigma_switch: float = 5.0, sigma_turn_switch: float = 10.0) -> np.ndarray:
    """The 10 x 10 covariance of an interval's residual rows (see the module docstring for their order)."""
    dt = float(dt)
    covariance = np.zeros((DIMENSION, DIMENSION))
    if mode == "ct":
        return MODELS["ct"].process_noise(dt, psd["ct"], turn_rate=0.0, turn_rate_psd=turn_rate_psd)
    if mode == "switch":
        covariance[:6, :6] = _switch_noise(dt, psd["cv"], sigma_switch)
        covariance[6:9, 6:9] = np.eye(3) * sigma_switch**2
        covariance[9, 9] = sigma_turn_switch**2
    elif mode in ("cv", "rest"):  # rest: CV's kinematics with a density of its own (a target standing still)
        covariance[:6, :6] = MODELS["cv"].process_noise(dt, psd[mode])
        covariance[6:, 6:] = np.eye(4) * sigma_idle**2
    elif mode == "ca":
        covariance[:9, :9] = MODELS["ca"].process_noise(dt, psd["ca"])
        covariance[9, 9] = sigma_idle**2
    else:
        raise ValueError(f"unknown interval mode {mode!r}")
    return covariance


def _linear_rows(mode: str, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(a_k, a_next)`` of a linear interval: its residual is ``a_k x_k + a_next x_{k+1}``."""
    if mode in ("switch", "cv", "rest"):
        f, rows, idle = MODELS["cv"].transition(dt), _CV_ROWS, _IDLE_CV
    elif mode == "ca":
        f, rows, idle = MODELS["ca"].transition(dt), _CA_ROWS, _IDLE_CA
    else:
        raise ValueError(f"{mode!r} is not a linear interval mode")
    return np.vstack([-f @ rows, np.zeros((idle.shape[0], DIMENSION))]), np.vstack([rows, idle])


def interval_factor(mode: str, key_k: int, key_next: int, dt: float, psd: dict, *, turn_rate_psd: float,
                    sigma_idle: float = 1.0, sigma_switch: float = 5.0, sigma_turn_switch: float = 10.0):
    """The factor of one interval in ``mode`` ('cv', 'rest', 'ca', 'ct' or 'switch'); ``psd`` by model name."""
    dt = float(dt)
    if mode == "ct":
        return motion_factor("ct", key_k, key_next, dt, psd["ct"], turn_rate_psd=turn_rate_psd)
    covariance = interval_covariance(mode, dt, psd, turn_rate_psd=turn_rate_psd, sigma_idle=sigma_idle,
                                     sigma_switch=sigma_switch, sigma_turn_switch=sigma_turn_switch)
    a_k, a_next = _linear_rows(mode, dt)
    return _linear(key_k, key_next, a_k, a_next, covariance)


def interval_residuals(mode: str, x_k: np.ndarray, x_next: np.ndarray, dt: float) -> np.ndarray:
    """Residuals (n, 10) of n intervals of one step ``dt`` in ``mode``, as the interval factor computes them."""
    if mode == "ct":
        return x_next - MODELS["ct"].propagate(x_k, dt)
    a_k, a_next = _linear_rows(mode, dt)
    return x_k @ a_k.T + x_next @ a_next.T


def interval_costs(modes, states: np.ndarray, times: np.ndarray, psd: dict, *, turn_rate_psd: float,
                   sigma_idle: float = 1.0, sigma_switch: float = 5.0, sigma_turn_switch: float = 10.0) -> np.ndarray:
    """(n_intervals, len(modes)): each interval's negative log-likelihood under each mode,
    ``1/2 r^T S^-1 r + 1/2 log det 2 pi S`` (the factor's error plus its normaliser), vectorised over the
    intervals that share a step."""
    states = np.asarray(states, float)
    steps = np.diff(np.asarray(times, float))
    rounded = np.round(steps, 12)
    costs = np.empty((len(steps), len(modes)))
    for dt in np.unique(rounded):
        rows = np.flatnonzero(rounded == dt)
        step = float(steps[rows[0]])
        for j, mode in enumerate(modes):
            covariance = interval_covariance(mode, step, psd, turn_rate_psd=turn_rate_psd, sigma_idle=sigma_idle,
                                             sigma_switch=sigma_switch, sigma_turn_switch=sigma_turn_switch)
            root = sqrt_information(covariance)
            whitened = interval_residuals(mode, states[rows], states[rows + 1], step) @ root.T
            costs[rows, j] = 0.5 * np.sum(whitened**2, axis=1) + interval_log_normaliser(covariance)
    return costs


def interval_log_normaliser(covariance: np.ndarray) -> float:
    """``1/2 log det(2 pi covariance)``: what a mode's likelihood adds beyond its whitened error."""
    sign, logdet = np.linalg.slogdet(2 * np.pi * covariance)
    return 0.5 * float(logdet)


def modes_with_switches(modes) -> list[str]:
    """Interval modes with 'switch' on the first interval of each CA or CT stretch entered from another mode."""
    out = []
    previous = None
    for mode in modes:
        if mode in ("ca", "ct") and previous is not None and mode != previous:
            out.append("switch")
        else:
            out.append(mode)
        previous = mode
    return out
