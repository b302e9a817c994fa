"""Beam-steering-mirror tracker (Leica LTD/AT9xx style): geometric alignment model.

What it implements
------------------
Ulrich eq. (28) names the correction functions ``d_c = f_distance``, ``theta_c = f_yaw``,
``phi_c = f_pitch`` of Loser & Kyle (1998) without writing them out; eq. (30) (= eq. 1)
then maps the corrected reading to the point.  The functions used here are the first-order
NIST form of that model as gathered in ``shared/notes/models-reference.md`` section 1, with
the parameter names x1n ... x12b of ``catalogue.LEICA_MIRROR``; its sources are
Muralikrishnan et al., J. Res. NIST 114(1) 21-35 (2009) and, for a beam-steering-mirror
scanner, Wang, Muralikrishnan et al., Meas. Sci. Technol. 28 (2017) (eq. 4, 7, 8).

Verification: only the abstracts of those papers were reachable from this workplace, so
the equations below were NOT checked against the printed text (nor the names and sign
conventions).  Each term was instead re-derived to first order from the geometry (beam
arriving along the transit axis, a 45 degree mirror on the transit axis, axis offsets and
tilts, encoder harmonics); the derivation agrees with the gathered form term by term on
the front face.  On the back face it differs in one term: ``x12a cos 2V`` changes sign with
the face (as ``x9n cos V`` and ``x4`` do: a two-face test sees the part of a zenith-encoder
error that is even about V = 0), which the gathered form missed.  Corrections, with
measured (raw) readings R, H, V on the right:

    (R)  Rc = R + x2 sin V + x10
    (H)  Hc = H + x1n/R + x1z/(R tan V) + x3/(R sin V) + (x5z + x7)/tan V + 2 x6/sin V
              - x8x sin H + x8y cos H + x11a cos 2H + x11b sin 2H
    (V)  Vc = V + (x1n + x2) cos V/R - x1z sin V/R + x4 + (x5n + x9n) cos V
              - (x5z + x9z) sin V + x12a cos 2V + x12b sin 2V

Faces.  The equations take the *native* encoder readings of either face: a back-face
reading of the point (R, H, V) is (R, H + pi, 2 pi - V), with sin V < 0, and its corrected
reading stays in back-face form; eq. (1) maps it to the right point.  Written with
front-face-equivalent angles and k = +1 (face 1) / -1 (face 2), the same equations read

    Rc = R + k x2 sin V + x10
    Hc = H + k[x1z/(R tan V) + x3/(R sin V) + (x5z + x7)/tan V + 2 x6/sin V - x8x sin H
              + x8y cos H] + x1n/R + x11a cos 2H + x11b sin 2H
    Vc = V + k[(x1n + x2) cos V/R + x4 + (x5n + x9n) cos V + x12a cos 2V] - x1z sin V/R
              - (x5z + x9z) sin V + x12b sin 2V

so k = sign(sin V) and needs no separate input; ``face``, when given, is checked against it.

Parameters (order of ``catalogue.LEICA_MIRROR``; Ulrich's / Loser & Kyle's names after the dash)
-----------------------------------------------------------------------------------------------------
 0 beam_offset_n_m               x1n [m]  beam offset, horizontal, normal to the transit axis - O1x
 1 beam_offset_z_m               x1z [m]  beam offset along the standing axis (zenith)        - O1y
 2 transit_offset_m              x2  [m]  transit axis offset from the standing axis          - e
 3 mirror_offset_m               x3  [m]  mirror offset, as the sideways shift of the reflected
                                          beam along the transit axis (= sqrt 2 x the shift of the
                                          mirror surface along its normal; the range part of that
                                          shift is a constant and folds into x10)            - f
 4 vertical_index_offset_rad     x4  [rad] zero of the zenith encoder                        - j
 5 beam_tilt_n_rad               x5n [rad] beam tilt, horizontal, normal to the transit axis  - Ix
 6 beam_tilt_z_rad               x5z [rad] beam tilt in the zenith direction                  - Iy
 7 mirror_tilt_rad               x6  [rad] mirror tilt: the mirror-to-transit-axis angle off 45 deg
                                          (the reflected beam leaves 2 x6 off normal)         - c
 8 transit_tilt_rad              x7  [rad] transit axis not normal to the standing axis       - i
 9 horizontal_eccentricity_x_rad x8x [rad] azimuth-encoder eccentricity / radius, x           - Ex
10 horizontal_eccentricity_y_rad x8y [rad] azimuth-encoder eccentricity / radius, y           - Ey
11 vertical_eccentricity_n_rad   x9n [rad] zenith-encoder eccentricity / radius, cos V term   - Kx
12 vertical_eccentricity_z_rad   x9z [rad] zenith-encoder eccentricity / radius, sin V term   - Ky
13 range_zero_offset_m           x10 [m]  distance-meter zero ("bird-bath")                  - k
14 horizontal_scale_cos2_rad     x11a [rad] azimuth-encoder second harmonic, cos 2H  - (not in Loser & Kyle)
15 horizontal_scale_sin2_rad     x11b [rad] azimuth-encoder second harmonic, sin 2H  - (not in Loser & Kyle)
16 vertical_scale_cos2_rad       x12a [rad] zenith-encoder second harmonic, cos 2V   - (not in Loser & Kyle)
17 vertical_scale_sin2_rad       x12b [rad] zenith-encoder second harmonic, sin 2V   - (not in Loser & Kyle)

Ulrich's cover-plate offset O2x, O2y has no parameter of its own.  A plate fixed to the
head shifts the beam like the beam offset (x1n, x1z).  A plate turning with the mirror
shifts it in the beam's frame: along the transit axis like x3 (/(R sin V) in H), across
it by a constant/R in V, a term none of the 18 parameters has.  The mapping O1x/O1y -> x1n/x1z, Ix/Iy -> x5n/x5z, Kx/Ky -> x9n/x9z is by meaning; the sign
conventions of Loser & Kyle are not public.

Parameters entering only in combination
---------------------------------------
x5z and x7 both as ``/tan V`` in H; x5z and x9z both as ``sin V`` in V; x5n and x9n both as
``cos V`` in V (x5n's constant azimuth shift is dropped: a constant in H is the tracker's
orientation).  For any readings the parameter-Jacobian columns obey col(x5n) = col(x9n) and
col(x5z) = col(x7) + col(x9z), so the 18 columns have rank 16 (:func:`model_observability`).

Two-face test (:func:`two_face_observability`): it sees twice the k-terms above.  Hidden:
x9z, x10, x11a, x11b, x12b; revealed: the other 13, with x5z/x7 and x5n/x9n only as sums
(rank 11).  x1n is revealed through V although its H term is face-independent.

All functions are vectorised over leading axes; ``params`` is (18,) or broadcasts as (..., 18).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .catalogue import LEICA_MIRROR
from .spherical import wrap_angle

PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in LEICA_MIRROR)
PARAMETER_COUNT = len(PARAMETER_NAMES)

(X1N, X1Z, X2, X3, X4, X5N, X5Z, X6, X7, X8X, X8Y, X9N, X9Z, X10, X11A, X11B, X12A, X12B) = range(PARAMETER_COUNT)
assert PARAMETER_NAMES[X3] == "mirror_offset_m" and PARAMETER_NAMES[X12B] == "vertical_scale_sin2_rad"

_INVERSE_RTOL = 1e-12
_INVERSE_MAX_ITERATIONS = 20


def parameter_vector(values: Mapping[str, float] | None = None) -> np.ndarray:
    """The (18,) parameter vector from ``{name: value}``; a missing name is 0, an unknown one an error."""
    vector = np.zeros(PARAMETER_COUNT)
    for name, value in (values or {}).items():
        if name not in PARAMETER_NAMES:
            from ..errors import did_you_mean

            raise ValueError(f"unknown leica-mirror parameter '{name}'{did_you_mean(name, PARAMETER_NAMES)}")
        vector[PARAMETER_NAMES.index(name)] = float(value)
    return vector


def parameter_dict(params) -> dict[str, float]:
    """``{name: value}`` of an (18,) parameter vector."""
    params = np.asarray(params, float)
    return {name: float(v) for name, v in zip(PARAMETER_NAMES, params)}


def _params(params) -> np.ndarray:
    p = np.asarray(params, float)
    if p.shape[-1:] != (PARAMETER_COUNT,):
        raise ValueError(f"params must have last axis {PARAMETER_COUNT}, got shape {p.shape}")
    return np.moveaxis(p, -1, 0)  # (18, ...), broadcasts against the readings


def _readings(range_m, azimuth_rad, zenith_rad):
    return np.broadcast_arrays(*(np.asarray(v, float) for v in (range_m, azimuth_rad, zenith_rad)))


def _check_face(zenith_rad, face) -> None:
    """Face 1 needs sin V > 0, face 2 sin V < 0 (native back-face reading, V' = 2 pi - V)."""
    if face is None:
        return
    face = np.asarray(face)
    if not np.isin(face, (1, 2)).all():
        raise ValueError("face must be 1 (front) or 2 (back)")
    zenith = np.asarray(zenith_rad, float)
    shape = np.broadcast_shapes(face.shape, zenith.shape)
    face, zenith = np.broadcast_to(face, shape), np.broadcast_to(zenith, shape)
    sin_v = np.sin(zenith)
    wrong = np.where(face == 1, sin_v <= 0, sin_v >= 0)
    if wrong.any():
        i = np.unravel_index(np.flatnonzero(wrong)[0], shape)
        raise ValueError(
            f"reading {tuple(int(j) for j in i)}: zenith {zenith[i]:.6g} rad is not a native"
            f" face-{int(face[i])} reading (front: 0 < V < pi; back: pi < V < 2 pi, i.e. H + pi, 2 pi - V)"
        )


def corrections(range_m, azimuth_rad, zenith_rad, params) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The added terms (dR, dH, dV) of eq. (R), (H), (V) of the module docstring, at raw readings."""
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    x = _params(params)
    sv, cv, sh, ch = np.sin(v), np.cos(v), np.sin(h), np.cos(h)
    cotv = cv / sv
    d_range = x[X2] * sv + x[X10]
    d_azimuth = (x[X1N] + x[X1Z] * cotv + x[X3] / sv) / r + (x[X5Z] + x[X7]) * cotv + 2.0 * x[X6] / sv \
        - x[X8X] * sh + x[X8Y] * ch + x[X11A] * np.cos(2 * h) + x[X11B] * np.sin(2 * h)
    d_zenith = ((x[X1N] + x[X2]) * cv - x[X1Z] * sv) / r + x[X4] + (x[X5N] + x[X9N]) * cv \
        - (x[X5Z] + x[X9Z]) * sv + x[X12A] * np.cos(2 * v) + x[X12B] * np.sin(2 * v)
    shape = np.broadcast_shapes(r.shape, x.shape[1:])
    return tuple(np.broadcast_to(d, shape) for d in (d_range, d_azimuth, d_zenith))


def correct(range_m, azimuth_rad, zenith_rad, face, params):
    """Raw -> corrected reading (Rc, Hc, Vc), eq. (R), (H), (V); back face stays in back-face form."""
    _check_face(zenith_rad, face)
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    d_r, d_h, d_v = corrections(r, h, v, params)
    return r + d_r, h + d_h, v + d_v


def reading_jacobian(range_m, azimuth_rad, zenith_rad, params) -> np.ndarray:
    """d(Rc, Hc, Vc)/d(R, H, V) of eq. (R), (H), (V), shape (..., 3, 3); rows corrected, columns raw."""
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    x = _params(params)
    sv, cv = np.sin(v), np.cos(v)
    cotv, csc2v = cv / sv, 1.0 / (sv * sv)
    shape = np.broadcast_shapes(r.shape, x.shape[1:])
    jac = np.zeros(shape + (3, 3))
    jac[..., 0, 0] = 1.0
    jac[..., 0, 2] = x[X2] * cv
    jac[..., 1, 0] = -(x[X1N] + x[X1Z] * cotv + x[X3] / sv) / (r * r)
    jac[..., 1, 1] = 1.0 - x[X8X] * np.cos(h) - x[X8Y] * np.sin(h) \
        - 2.0 * x[X11A] * np.sin(2 * h) + 2.0 * x[X11B] * np.cos(2 * h)
    jac[..., 1, 2] = -(x[X1Z] + x[X3] * cv) * csc2v / r - (x[X5Z] + x[X7]) * csc2v - 2.0 * x[X6] * cv * csc2v
    jac[..., 2, 0] = -((x[X1N] + x[X2]) * cv - x[X1Z] * sv) / (r * r)
    jac[..., 2, 2] = 1.0 - ((x[X1N] + x[X2]) * sv + x[X1Z] * cv) / r - (x[X5N] + x[X9N]) * sv \
        - (x[X5Z] + x[X9Z]) * cv - 2.0 * x[X12A] * np.sin(2 * v) + 2.0 * x[X12B] * np.cos(2 * v)
    return jac


def parameter_jacobian(range_m, azimuth_rad, zenith_rad) -> np.ndarray:
    """d(Rc, Hc, Vc)/d(params) of eq. (R), (H), (V), shape (..., 3, 18); the model is linear in them."""
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    sv, cv = np.sin(v), np.cos(v)
    cotv = cv / sv
    jac = np.zeros(r.shape + (3, PARAMETER_COUNT))
    jac[..., 0, X2] = sv
    jac[..., 0, X10] = 1.0
    jac[..., 1, X1N] = 1.0 / r
    jac[..., 1, X1Z] = cotv / r
    jac[..., 1, X3] = 1.0 / (r * sv)
    jac[..., 1, X5Z] = cotv
    jac[..., 1, X7] = cotv
    jac[..., 1, X6] = 2.0 / sv
    jac[..., 1, X8X] = -np.sin(h)
    jac[..., 1, X8Y] = np.cos(h)
    jac[..., 1, X11A] = np.cos(2 * h)
    jac[..., 1, X11B] = np.sin(2 * h)
    jac[..., 2, X1N] = cv / r
    jac[..., 2, X2] = cv / r
    jac[..., 2, X1Z] = -sv / r
    jac[..., 2, X4] = 1.0
    jac[..., 2, X5N] = cv
    jac[..., 2, X9N] = cv
    jac[..., 2, X5Z] = -sv
    jac[..., 2, X9Z] = -sv
    jac[..., 2, X12A] = np.cos(2 * v)
    jac[..., 2, X12B] = np.sin(2 * v)
    return jac


def raw_from_corrected(range_m, azimuth_rad, zenith_rad, face, params, rtol: float = _INVERSE_RTOL):
    """Corrected -> raw reading: Newton on eq. (R), (H), (V), all readings at once, to ``rtol`` relative.

    The tolerance is on each component of ``correct(raw) - corrected``, relative to
    max(|corrected|, 1) (range in m, angles in rad).  Raises RuntimeError if not converged.
    """
    target = np.stack(_readings(range_m, azimuth_rad, zenith_rad), axis=-1)
    x = np.asarray(params, float)
    shape = np.broadcast_shapes(target.shape[:-1], x.shape[:-1])
    target = np.broadcast_to(target, shape + (3,))
    tol = rtol * np.maximum(np.abs(target), 1.0)
    raw = target.copy()
    for _ in range(_INVERSE_MAX_ITERATIONS):
        d = np.stack(corrections(raw[..., 0], raw[..., 1], raw[..., 2], x), axis=-1)
        residual = raw + d - target
        if (np.abs(residual) <= tol).all():
            _check_face(raw[..., 2], face)
            return raw[..., 0], raw[..., 1], raw[..., 2]
        jac = reading_jacobian(raw[..., 0], raw[..., 1], raw[..., 2], x)
        raw = raw - np.linalg.solve(jac, residual[..., None])[..., 0]
    raise RuntimeError(f"raw_from_corrected: not converged to {rtol:g} in {_INVERSE_MAX_ITERATIONS} iterations")


def back_face_reading(range_m, azimuth_rad, zenith_rad):
    """The native back-face reading (R, H + pi, 2 pi - V) of the same point as front-face (R, H, V)."""
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    return r, h + np.pi, 2.0 * np.pi - v


def _front_equivalent(r, h, v):
    return r, h - np.pi, 2.0 * np.pi - v


_FRONT_EQUIVALENT_DERIVATIVE = np.diag([1.0, 1.0, -1.0])


def two_face_difference(range_m, azimuth_rad, zenith_rad, params, compensation=None):
    """Front minus back (dR, dH, dV) of one point read on both faces by a tracker with misalignment ``params``.

    The point is given by its true front-face reading (R, H, V), 0 < V < pi.  The tracker
    reads it raw on both faces (:func:`raw_from_corrected` with ``params``), corrects both
    readings with ``compensation`` (its own, possibly wrong, parameters; default none),
    and the back reading is brought to front-face form (H - pi, 2 pi - V).  dH is wrapped
    to (-pi, pi].  To first order this is -2 x the k-terms of the module docstring
    evaluated with ``params - compensation``.
    """
    comp = np.zeros(PARAMETER_COUNT) if compensation is None else compensation
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    front = correct(*raw_from_corrected(r, h, v, 1, params), 1, comp)
    back = _front_equivalent(*correct(*raw_from_corrected(*back_face_reading(r, h, v), 2, params), 2, comp))
    return front[0] - back[0], wrap_angle(front[1] - back[1]), front[2] - back[2]


def two_face_jacobian(range_m, azimuth_rad, zenith_rad, params=None, compensation=None) -> np.ndarray:
    """d(two_face_difference)/d(params), shape (..., 3, 18), analytic (implicit derivative of the inverse)."""
    x = np.zeros(PARAMETER_COUNT) if params is None else np.asarray(params, float)
    comp = np.zeros(PARAMETER_COUNT) if compensation is None else compensation
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)

    def d_corrected_d_params(reading, face):
        raw = raw_from_corrected(*reading, face, x)
        # correct(raw(x), x) = reading  =>  d raw/dx = -(d correct/d raw)^-1 d correct/dx
        d_raw = -np.linalg.solve(reading_jacobian(*raw, x), parameter_jacobian(*raw))
        return reading_jacobian(*raw, comp) @ d_raw

    front = d_corrected_d_params((r, h, v), 1)
    back = d_corrected_d_params(back_face_reading(r, h, v), 2)
    return front - _FRONT_EQUIVALENT_DERIVATIVE @ back


@dataclass(frozen=True)
class Observability:
    """Which parameters a set of (difference) readings determines.

    ``relative_norms[name]``: norm of the parameter's column over the test's readings,
    relative to its column in plain single-face readings of the same points.
    ``combinations``: groups of revealed parameters seen only through a combination.
    """

    revealed: frozenset[str]
    hidden: frozenset[str]
    combinations: tuple[tuple[str, ...], ...]
    rank: int
    relative_norms: dict[str, float]


def _metric_rows(jac, r, v):
    """Rows of (..., 3, 18) in metres: dR, R sin V dH, R dV (the transverse displacements)."""
    scale = np.stack([np.ones_like(r), r * np.abs(np.sin(v)), r], axis=-1)
    return (jac * scale[..., :, None]).reshape(-1, PARAMETER_COUNT)


def _classify(test_rows: np.ndarray, reference_rows: np.ndarray, tol: float) -> Observability:
    test_norm = np.linalg.norm(test_rows, axis=0)
    reference_norm = np.linalg.norm(reference_rows, axis=0)
    relative = test_norm / reference_norm
    seen = relative > tol
    columns = test_rows[:, seen] / test_norm[seen]
    _, singular, vt = np.linalg.svd(columns, full_matrices=True)
    rank = int((singular > tol * singular[0]).sum()) if singular.size else 0
    null = vt[rank:].T  # (n_seen, n_seen - rank)
    seen_names = [name for name, s in zip(PARAMETER_NAMES, seen) if s]
    # groups: connected components of the projector onto the null space (basis-independent)
    projector = null @ null.T
    linked = np.abs(projector) > 1e-6
    groups: list[set[str]] = []
    for i in np.flatnonzero(np.diag(linked)):
        members = {seen_names[j] for j in np.flatnonzero(linked[i])}
        for g in [g for g in groups if g & members]:
            members |= g
            groups.remove(g)
        groups.append(members)
    order = {name: i for i, name in enumerate(PARAMETER_NAMES)}
    combinations = tuple(sorted((tuple(sorted(g, key=order.get)) for g in groups), key=lambda g: order[g[0]]))
    return Observability(
        revealed=frozenset(seen_names),
        hidden=frozenset(name for name, s in zip(PARAMETER_NAMES, seen) if not s),
        combinations=combinations,
        rank=rank,
        relative_norms={name: float(q) for name, q in zip(PARAMETER_NAMES, relative)},
    )


def two_face_observability(range_m, azimuth_rad, zenith_rad, tol: float = 1e-8) -> Observability:
    """Which parameters a two-face test at these front-face pointings reveals, and which it cannot.

    Columns of :func:`two_face_jacobian` (rows in metres) against those of a plain reading
    (:func:`parameter_jacobian`): a column below ``tol`` relative is hidden; the rank and
    the combinations come from the SVD of the unit-normalised revealed columns.
    """
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    test = _metric_rows(two_face_jacobian(r, h, v), r, v)
    reference = _metric_rows(parameter_jacobian(r, h, v), r, v)
    return _classify(test, reference, tol)


def model_observability(range_m, azimuth_rad, zenith_rad, tol: float = 1e-8) -> Observability:
    """Rank and combinations of the 18 columns of :func:`parameter_jacobian` over these readings."""
    r, h, v = _readings(range_m, azimuth_rad, zenith_rad)
    rows = _metric_rows(parameter_jacobian(r, h, v), r, v)
    return _classify(rows, rows, tol)
