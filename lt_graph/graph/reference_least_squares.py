"""The static gimbal-mirror calibration solved by ``scipy.optimize.least_squares``: a peer for the graph.

A peer cross-check.  The problem :func:`lt_graph.graph.build.build` poses for a
static log (every row reads a point) of gimbal-mirror trackers (Zhuang et al. section 4.1:
trackers reading points on planes) is written here once more as one residual vector, in plain
numpy from the instrument models (:mod:`lt_graph.models.gimbal_mirror`,
:mod:`lt_graph.models.frames`), with an analytic sparse Jacobian, and solved by scipy's
trust-region reflective method.  Nothing here uses ``factors`` or the graph code: agreeing with
the graph checks the factors, their Jacobians, the Levenberg-Marquardt loop and the marginals.

**Unknowns** (the chart, one flat vector in this order):

* every point p_j (m, world frame);
* each estimated tracker pose: the rotation vector w (rad) of ``R = R0 Exp(w)`` about the
  scene's guess R0, then the position t (m), ``p_world = R p_tracker + t`` (Zhuang eq. 1);
* each estimated beam-length offset l_r (m, Zhuang eq. 10);
* each estimated gimbal-mirror vector, the 9 parameters of ``gimbal_mirror.PARAMETER_NAMES``;
* each estimated plane ``n . p = s``: the coordinates alpha of ``n = (n0 + B0 alpha) / |.|``
  (n0 the scene's unit normal, B0 = :func:`unit3_basis` of n0), then s (m).

**Residuals**, whitened (the cost ``1/2 sum r^2`` is GTSAM's graph error):

* a reading (l_m, theta1, theta2) of point j by tracker i: ``L^-1 (R^T (p_j - t) - P)``, with
  ``P = Q + (l_m + l_r - l_s) b_R`` (Zhuang eq. 10, 14: :func:`gimbal_mirror.target_from_reading`)
  and ``L L^T = J S J^T``: the reading noise ``S = diag(s_lm, s_theta1, s_theta2)^2`` carried to
  the tracker frame by ``J = dP/d(l_m, theta1, theta2)`` at the scene's mirror parameters and
  offset, a constant weight (as the graph's reading factor takes it);
* a point on a plane: ``(n . p - s) / roughness``;
* priors with the scene's sigmas: a pose ``Log(T0^-1 T)`` (the SE(3) logarithm, rotation then
  translation, which is GTSAM's ``Pose3`` prior), an offset or mirror vector ``x - x0``, a plane
  ``(B(n)^T n0, s - s0)`` (GTSAM's ``OrientedPlane3.errorVector``: B(n) is the ``Unit3`` tangent
  basis at the current normal; the prior's sign is immaterial).

A pose, offset, mirror vector or plane is estimated when the scene gives all of its sigmas and
held at the scene's value when it gives none; a partial set (which the graph would hold with a
1e-9 prior) is refused.  The reference tracker's pose is held.

:meth:`ReferenceProblem.chart_from_tangent` maps a covariance in GTSAM's tangent spaces at the
solution to this chart: ``Pose3`` retracts as ``T Exp([omega, v])`` (rotation ``R Exp(omega)``,
translation ``t + R v`` to first order), ``OrientedPlane3`` as ``(n retracted by B(n) xi, d + xi_d)``,
d = -s (all checked against gtsam 4.3).  :func:`solve` runs scipy's TRF, then a Gauss-Newton polish
(TRF stops where its cost ratios are rounding, see there).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse
from scipy.optimize import OptimizeResult, least_squares
from scipy.sparse.linalg import lsmr
from scipy.spatial.transform import Rotation

from ..models import gimbal_mirror
from ..models.instruments import GimbalMirror
from ..models.readings import instrument_of
from ..types import Log, Scene
from ..models.frames import rotation_from_rpy, rpy_from_rotation

__all__ = ["Block", "Calibration", "ReferenceProblem", "covariance", "se3_log_translation", "so3_right_jacobian",
           "solve", "unit3_basis"]

N_MIRROR = gimbal_mirror.N_PARAMS
_SERIES_ANGLE = 0.1  # below this rotation angle (rad) the SO(3) coefficients are taken from their series


@dataclass(frozen=True)
class Block:
    """One unknown of the chart: ``kind`` in point | pose | offset | mirror | plane, its owner's position
    (point id index, or the tracker's / plane's index in the scene) and its columns of x."""

    kind: str
    index: int
    columns: slice


@dataclass(frozen=True)
class Calibration:
    """An x read back: points (n, 3) and, per tracker / plane id, the values (held ones included)."""

    points: np.ndarray
    rotations: dict[str, np.ndarray]
    positions: dict[str, np.ndarray]
    offsets: dict[str, float]
    mirrors: dict[str, np.ndarray]
    normals: dict[str, np.ndarray]
    plane_offsets: dict[str, float]

    def rpy(self, tracker_id: str) -> np.ndarray:
        return np.array(rpy_from_rotation(self.rotations[tracker_id]))


# ---------------------------------------------------------------- SO(3), SE(3), Unit3 helpers

def _skew(v: np.ndarray) -> np.ndarray:
    """``[v]x`` (..., 3, 3)."""
    v = np.asarray(v, float)
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2], out[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    out[..., 1, 0], out[..., 2, 0], out[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return out


def so3_right_jacobian(w: np.ndarray) -> np.ndarray:
    """``Jr(w)``: ``Exp(w + d) = Exp(w) Exp(Jr(w) d)`` to first order in d."""
    theta = float(np.linalg.norm(w))
    t2 = theta * theta
    if theta < _SERIES_ANGLE:
        a = 0.5 - t2 / 24.0 + t2 * t2 / 720.0 - t2 ** 3 / 40320.0
        b = 1.0 / 6.0 - t2 / 120.0 + t2 * t2 / 5040.0 - t2 ** 3 / 362880.0
    else:
        a = 2.0 * np.sin(0.5 * theta) ** 2 / t2
        b = (theta - np.sin(theta)) / (t2 * theta)
    k = _skew(w)
    return np.eye(3) - a * k + b * (k @ k)


def _inverse_left_jacobian_coefficient(theta: float) -> tuple[float, float]:
    """c(theta) of ``Jl(w)^-1 = I - [w]x / 2 + c [w]x^2`` and ``c'(theta) / theta``."""
    t2 = theta * theta
    if theta < _SERIES_ANGLE:  # (theta/2) cot(theta/2) = 1 - t2/12 - t2^2/720 - t2^3/30240 - t2^4/1209600 ...
        c = 1.0 / 12.0 + t2 / 720.0 + t2 * t2 / 30240.0 + t2 ** 3 / 1209600.0
        dc = 1.0 / 360.0 + t2 / 7560.0 + t2 * t2 / 201600.0 + t2 ** 3 / 5987520.0
        return c, dc
    half = 0.5 * theta
    cot, csc2 = np.cos(half) / np.sin(half), 1.0 / np.sin(half) ** 2
    c = 1.0 / t2 - cot / (2.0 * theta)
    dc = -2.0 / (t2 * theta) + cot / (2.0 * t2) + csc2 / (4.0 * theta)
    return c, dc / theta


def se3_log_translation(w: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The translation part ``rho = Jl(w)^-1 u`` of ``Log((Exp(w), u))`` and its derivatives
    d rho / d w (3, 3) and d rho / d u = Jl(w)^-1 (3, 3)."""
    w, u = np.asarray(w, float), np.asarray(u, float)
    c, dc_over_theta = _inverse_left_jacobian_coefficient(float(np.linalg.norm(w)))
    k = _skew(w)
    inverse = np.eye(3) - 0.5 * k + c * (k @ k)
    wwu = np.cross(w, np.cross(w, u))
    d_w = 0.5 * _skew(u) + c * (float(w @ u) * np.eye(3) + np.outer(w, u) - 2.0 * np.outer(u, w)) \
        + dc_over_theta * np.outer(wwu, w)
    return inverse @ u, d_w, inverse


def unit3_basis(n: np.ndarray) -> np.ndarray:
    """GTSAM's ``Unit3.basis()`` (3, 2) of a unit vector: b1 = n x e / |n x e| with e the axis of
    n's smallest absolute component (the first such), b2 = n x b1."""
    return _unit3_basis_and_derivative(n)[0]


def _unit3_basis_and_derivative(n: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B (3, 2), d b1 / d n, d b2 / d n), n treated as a free 3-vector (the axis choice held)."""
    n = np.asarray(n, float)
    mag = np.abs(n)
    axis = np.zeros(3)
    axis[0 if mag[0] <= mag[1] and mag[0] <= mag[2] else (1 if mag[1] <= mag[2] else 2)] = 1.0
    c = np.cross(n, axis)
    norm = float(np.linalg.norm(c))
    b1 = c / norm
    b2 = np.cross(n, b1)
    db1 = (np.eye(3) - np.outer(b1, b1)) / norm @ -_skew(axis)
    db2 = -_skew(b1) + _skew(n) @ db1
    return np.column_stack([b1, b2]), db1, db2


# ---------------------------------------------------------------- the problem

class ReferenceProblem:
    """Residuals and sparse Jacobian of the static calibration of ``log`` and ``scene`` (see the module doc)."""

    def __init__(self, log: Log, scene: Scene, initial_points: dict[int, np.ndarray]):
        if len(log) == 0 or np.any(log.kinematic):
            raise ValueError("the reference solves static logs: every row must read a point")
        if np.any(np.isnan(log.range_m) | np.isnan(log.azimuth_rad) | np.isnan(log.zenith_rad)):
            raise ValueError("the reference needs complete readings (range and both angles)")
        blocks: list[Block] = []
        width = 0

        def add(kind: str, index: int, size: int) -> slice:
            nonlocal width
            columns = slice(width, width + size)
            blocks.append(Block(kind, index, columns))
            width += size
            return columns

        point_ids = np.unique(log.point)
        self._point_column = {int(j): add("point", int(j), 3).start for j in point_ids}
        x0 = [np.asarray(initial_points[int(j)], float) for j in point_ids]

        self.scene = scene
        self._trackers = []
        for i, tracker in enumerate(scene.trackers):
            if not isinstance(instrument_of(tracker), GimbalMirror):
                raise ValueError(f"tracker {tracker.id}: the reference handles gimbal-mirror trackers only")
            state = {"id": tracker.id, "R0": rotation_from_rpy(*tracker.rotation_rpy_rad),
                     "t0": np.asarray(tracker.position_m, float), "pose": None, "offset": None, "mirror": None,
                     "l_r0": float(tracker.range_offset_m), "rho0": gimbal_mirror.params_from_dict(tracker.alignment)}
            pose_sigmas = (tracker.rotation_sigma_rad, tracker.position_sigma_m)
            if not tracker.reference and any(s is not None for s in pose_sigmas):
                if None in pose_sigmas:
                    raise ValueError(f"tracker {tracker.id}: give both pose sigmas or neither")
                state["pose"] = add("pose", i, 6)
                state["pose_sigma"] = np.array([tracker.rotation_sigma_rad] * 3 + [tracker.position_sigma_m] * 3)
                x0 += [np.zeros(3), state["t0"]]
            if tracker.range_kind == "relative" and tracker.range_offset_sigma_m is not None:
                state["offset"] = add("offset", i, 1)
                state["offset_sigma"] = float(tracker.range_offset_sigma_m)
                x0.append(np.array([state["l_r0"]]))
            if tracker.alignment_sigma:
                missing = set(gimbal_mirror.PARAMETER_NAMES) - set(tracker.alignment_sigma)
                if missing:
                    raise ValueError(f"tracker {tracker.id}: no sigma for {sorted(missing)} (partial sets unsupported)")
                state["mirror"] = add("mirror", i, N_MIRROR)
                state["mirror_sigma"] = np.array([tracker.alignment_sigma[n] for n in gimbal_mirror.PARAMETER_NAMES])
                x0.append(state["rho0"])
            self._trackers.append(state)

        self._planes = []
        for j, plane in enumerate(scene.planes):
            norm = float(np.linalg.norm(plane.normal))
            state = {"id": plane.id, "n0": np.asarray(plane.normal, float) / norm, "s0": plane.offset_m / norm,
                     "roughness": float(plane.roughness_m), "columns": None}
            state["B0"] = unit3_basis(state["n0"])
            sigmas = (plane.normal_sigma_rad, plane.offset_sigma_m)
            if any(s is not None for s in sigmas):
                if None in sigmas:
                    raise ValueError(f"plane {plane.id}: give both sigmas or neither")
                state["columns"] = add("plane", j, 3)
                state["sigma"] = np.array([plane.normal_sigma_rad, plane.offset_sigma_m])
                x0 += [np.zeros(2), np.array([state["s0"]])]
            self._planes.append(state)

        self.blocks = tuple(blocks)
        self.width = width
        self.x0 = np.concatenate(x0)

        # readings: the rows in log order, each with its tracker (scene index) and point column
        scene_index = [scene.tracker_ids.index(t) for t in log.tracker_ids]
        self._row_tracker = np.array([scene_index[k] for k in log.tracker], int)
        self._row_point = np.array([self._point_column[int(j)] for j in log.point], int)
        self._reading = np.column_stack([log.range_m, log.azimuth_rad, log.zenith_rad])
        rho0 = np.array([self._trackers[i]["rho0"] for i in self._row_tracker])
        l_r0 = np.array([self._trackers[i]["l_r0"] for i in self._row_tracker])
        sigmas = np.array([scene.trackers[i].measurement_sigmas for i in self._row_tracker])
        j_read, _ = gimbal_mirror.target_jacobians(self._reading[:, 0], self._reading[:, 1], self._reading[:, 2],
                                                   rho0, l_r0)
        cov = j_read @ (sigmas[:, :, None] ** 2 * np.swapaxes(j_read, -1, -2))
        self._whiten = np.linalg.inv(np.linalg.cholesky(cov))  # L^-1 (n, 3, 3)

        # points on planes: one row per point (its first reading's plane), scene plane index
        on_plane = {}
        for j, k in zip(log.point.tolist(), log.plane.tolist()):
            if k >= 0 and j not in on_plane:
                on_plane[j] = scene.plane_ids.index(log.plane_ids[k])
        self._plane_rows = sorted(on_plane.items())
        self.n_residuals = 3 * len(log) + len(self._plane_rows) + sum(
            6 * (t["pose"] is not None) + (t["offset"] is not None) + N_MIRROR * (t["mirror"] is not None)
            for t in self._trackers) + sum(3 * (p["columns"] is not None) for p in self._planes)

    # ------------------------------------------------------------ reading x

    def _tracker_values(self, x: np.ndarray, state: dict):
        if state["pose"] is None:
            w, rotation, position = None, state["R0"], state["t0"]
        else:
            c = state["pose"].start
            w = x[c:c + 3]
            rotation = state["R0"] @ Rotation.from_rotvec(w).as_matrix()
            position = x[c + 3:c + 6]
        l_r = x[state["offset"].start] if state["offset"] is not None else state["l_r0"]
        rho = x[state["mirror"]] if state["mirror"] is not None else state["rho0"]
        return w, rotation, position, float(l_r), rho

    def _plane_values(self, x: np.ndarray, state: dict):
        """(unit normal, offset s, dn/dalpha (3, 2) or None)."""
        if state["columns"] is None:
            return state["n0"], state["s0"], None
        c = state["columns"].start
        m = state["n0"] + state["B0"] @ x[c:c + 2]
        norm = float(np.linalg.norm(m))
        n = m / norm
        return n, float(x[c + 2]), (np.eye(3) - np.outer(n, n)) @ state["B0"] / norm

    def unpack(self, x: np.ndarray) -> Calibration:
        """The calibration x stands for, held quantities included."""
        x = np.asarray(x, float)
        points = np.array([x[c:c + 3] for c in self._point_column.values()])
        rotations, positions, offsets, mirrors = {}, {}, {}, {}
        for state in self._trackers:
            _, rotation, position, l_r, rho = self._tracker_values(x, state)
            rotations[state["id"]], positions[state["id"]] = rotation, np.array(position)
            offsets[state["id"]], mirrors[state["id"]] = l_r, np.array(rho)
        normals, plane_offsets = {}, {}
        for state in self._planes:
            n, s, _ = self._plane_values(x, state)
            normals[state["id"]], plane_offsets[state["id"]] = n, s
        return Calibration(points, rotations, positions, offsets, mirrors, normals, plane_offsets)

    def pack(self, calibration: Calibration) -> np.ndarray:
        """Inverse of :meth:`unpack` for the estimated quantities (rotations within pi of the scene's)."""
        x = np.empty(self.width)
        for k, c in enumerate(self._point_column.values()):
            x[c:c + 3] = calibration.points[k]
        for state in self._trackers:
            tid = state["id"]
            if state["pose"] is not None:
                c = state["pose"].start
                x[c:c + 3] = Rotation.from_matrix(state["R0"].T @ calibration.rotations[tid]).as_rotvec()
                x[c + 3:c + 6] = calibration.positions[tid]
            if state["offset"] is not None:
                x[state["offset"].start] = calibration.offsets[tid]
            if state["mirror"] is not None:
                x[state["mirror"]] = calibration.mirrors[tid]
        for state in self._planes:
            if state["columns"] is not None:
                c, n = state["columns"].start, calibration.normals[state["id"]]
                x[c:c + 2] = state["B0"].T @ n / float(state["n0"] @ n)  # n0 + B0 alpha is parallel to n
                x[c + 2] = calibration.plane_offsets[state["id"]]
        return x

    # ------------------------------------------------------------ residuals and Jacobian

    def residuals(self, x: np.ndarray) -> np.ndarray:
        return self._evaluate(np.asarray(x, float), False)[0]

    def jacobian(self, x: np.ndarray) -> scipy.sparse.csr_matrix:
        return self._evaluate(np.asarray(x, float), True)[1]

    def cost(self, x: np.ndarray) -> float:
        """``1/2 |r|^2``: scipy's cost, GTSAM's graph error."""
        r = self.residuals(x)
        return 0.5 * float(r @ r)

    def _evaluate(self, x: np.ndarray, jac: bool):
        res: list[np.ndarray] = []
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []

        def put(row0: int, block: np.ndarray, col0: int) -> None:
            """A dense block (k, m) at rows row0.. and columns col0.."""
            k, m = block.shape
            rows.append(np.repeat(row0 + np.arange(k), m))
            cols.append(np.tile(col0 + np.arange(m), k))
            vals.append(block.ravel())

        # readings, tracker by tracker: L^-1 (R^T (p - t) - P)
        n_read = len(self._row_tracker)
        reading_res = np.empty((n_read, 3))
        for i, state in enumerate(self._trackers):
            rows_i = np.flatnonzero(self._row_tracker == i)
            if not len(rows_i):
                continue
            w, rotation, position, l_r, rho = self._tracker_values(x, state)
            p = x[self._row_point[rows_i][:, None] + np.arange(3)]
            z = self._reading[rows_i]
            y = (p - position) @ rotation  # R^T (p - t)
            target = gimbal_mirror.target_from_reading(z[:, 0], z[:, 1], z[:, 2], rho, l_r)
            whiten = self._whiten[rows_i]
            reading_res[rows_i] = np.einsum("nij,nj->ni", whiten, y - target)
            if not jac:
                continue
            row0 = 3 * rows_i[:, None, None] + np.arange(3)[None, :, None]  # (n, 3, 1)
            wr = whiten @ rotation.T  # L^-1 R^T
            self._put_rows(rows, cols, vals, row0, wr, self._row_point[rows_i])
            if state["pose"] is not None:
                c = state["pose"].start
                d_w = whiten @ (_skew(y) @ so3_right_jacobian(w))
                self._put_rows(rows, cols, vals, row0, d_w, np.full(len(rows_i), c))
                self._put_rows(rows, cols, vals, row0, -wr, np.full(len(rows_i), c + 3))
            if state["offset"] is not None or state["mirror"] is not None:
                _, j_par = gimbal_mirror.target_jacobians(z[:, 0], z[:, 1], z[:, 2], rho, l_r)
                d_par = -whiten @ j_par  # (n, 3, 10): mirror parameters then l_r
                if state["mirror"] is not None:
                    self._put_rows(rows, cols, vals, row0, d_par[:, :, :N_MIRROR],
                                   np.full(len(rows_i), state["mirror"].start))
                if state["offset"] is not None:
                    self._put_rows(rows, cols, vals, row0, d_par[:, :, N_MIRROR:],
                                   np.full(len(rows_i), state["offset"].start))
        res.append(reading_res.ravel())
        n_row = 3 * n_read

        # points on planes: (n . p - s) / roughness
        plane_res = np.empty(len(self._plane_rows))
        geometry = [self._plane_values(x, state) for state in self._planes]
        for k, (j, plane_index) in enumerate(self._plane_rows):
            state = self._planes[plane_index]
            n, s, dn = geometry[plane_index]
            c_p = self._point_column[j]
            p = x[c_p:c_p + 3]
            inv = 1.0 / state["roughness"]
            plane_res[k] = (float(n @ p) - s) * inv
            if jac:
                put(n_row + k, (n * inv)[None, :], c_p)
                if dn is not None:
                    put(n_row + k, np.append(p @ dn, -1.0)[None, :] * inv, state["columns"].start)
        res.append(plane_res)
        n_row += len(self._plane_rows)

        # priors
        for state in self._trackers:
            w, rotation, position, l_r, rho = self._tracker_values(x, state)
            if state["pose"] is not None:
                c = state["pose"].start
                inv = 1.0 / state["pose_sigma"]
                rho_t, d_w, d_u = se3_log_translation(w, state["R0"].T @ (position - state["t0"]))
                res.append(np.concatenate([w, rho_t]) * inv)
                if jac:
                    put(n_row, np.eye(3) * inv[:3, None], c)
                    put(n_row + 3, d_w * inv[3:, None], c)
                    put(n_row + 3, (d_u @ state["R0"].T) * inv[3:, None], c + 3)
                n_row += 6
            if state["offset"] is not None:
                res.append(np.array([(l_r - state["l_r0"]) / state["offset_sigma"]]))
                if jac:
                    put(n_row, np.array([[1.0 / state["offset_sigma"]]]), state["offset"].start)
                n_row += 1
            if state["mirror"] is not None:
                res.append((rho - state["rho0"]) / state["mirror_sigma"])
                if jac:
                    put(n_row, np.diag(1.0 / state["mirror_sigma"]), state["mirror"].start)
                n_row += N_MIRROR
        for state, (n, s, dn) in zip(self._planes, geometry):
            if state["columns"] is None:
                continue
            basis, db1, db2 = _unit3_basis_and_derivative(n)
            inv = 1.0 / state["sigma"]
            res.append(np.array([basis[:, 0] @ state["n0"] * inv[0], basis[:, 1] @ state["n0"] * inv[0],
                                 (s - state["s0"]) * inv[1]]))
            if jac:
                block = np.zeros((3, 3))
                block[0, :2] = state["n0"] @ db1 @ dn * inv[0]
                block[1, :2] = state["n0"] @ db2 @ dn * inv[0]
                block[2, 2] = inv[1]
                put(n_row, block, state["columns"].start)
            n_row += 3

        r = np.concatenate(res)
        if not jac:
            return r, None
        matrix = scipy.sparse.coo_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                                         shape=(n_row, self.width)).tocsr()  # duplicates are summed
        return r, matrix

    @staticmethod
    def _put_rows(rows, cols, vals, row0, blocks, col0) -> None:
        """Per-reading blocks (n, 3, m) at rows row0 (n, 3, 1) and columns col0[k] + (0..m-1)."""
        n, k, m = blocks.shape
        rows.append(np.broadcast_to(row0, (n, k, m)).ravel())
        cols.append(np.broadcast_to(col0[:, None, None] + np.arange(m)[None, None, :], (n, k, m)).ravel())
        vals.append(blocks.ravel())

    # ------------------------------------------------------------ tangent spaces

    def chart_from_tangent(self, x: np.ndarray, plane_bases: dict[int, np.ndarray] | None = None) -> np.ndarray:
        """A (width, width): chart steps ``dx = A xi`` from GTSAM tangent steps xi at the calibration x.

        xi holds, block by block as :attr:`blocks`, a ``Point3`` / ``double`` / vector step, a
        ``Pose3`` step (omega, v) (rotation ``R Exp(omega)``, translation ``t + R Jl(omega) v``,
        ``t + R v`` to first order: w moves by ``Jr(w)^-1 omega``, t by ``R v``) or an
        ``OrientedPlane3`` step (xi_1, xi_2, xi_d) (normal ``n + B(n) xi_12``, ``d + xi_d``, d = -s).
        ``plane_bases[j]`` is the ``Unit3`` basis B(n) of plane j in the solution the covariance
        belongs to (default: :func:`unit3_basis` of n).
        """
        x = np.asarray(x, float)
        a = np.eye(self.width)
        for state in self._trackers:
            if state["pose"] is not None:
                c = state["pose"].start
                w, rotation, _, _, _ = self._tracker_values(x, state)
                a[c:c + 3, c:c + 3] = np.linalg.inv(so3_right_jacobian(w))
                a[c + 3:c + 6, c + 3:c + 6] = rotation
        for j, state in enumerate(self._planes):
            if state["columns"] is not None:
                c = state["columns"].start
                n, _, dn = self._plane_values(x, state)
                basis = unit3_basis(n) if plane_bases is None or j not in plane_bases else plane_bases[j]
                a[c:c + 2, c:c + 2] = np.linalg.pinv(dn) @ basis
                a[c + 2, c + 2] = -1.0
        return a


def solve(problem: ReferenceProblem, x0: np.ndarray | None = None, *, tol: float = 1e-15, max_nfev: int = 200,
          polish: int = 4, lsmr_tol: float = 1e-15) -> OptimizeResult:
    """``least_squares(method="trf")`` with the analytic sparse Jacobian, ``x_scale="jac"`` and
    ftol = xtol = gtol = tol, then at most ``polish`` plain Gauss-Newton steps.

    The trust-region subproblem is solved by LSMR (scipy's choice for sparse Jacobians) to its
    tolerance limits and without TRF's extra regularisation, so that the last steps are full
    Gauss-Newton steps, not LSMR's default 1e-6 approximations.  TRF still stops where its
    cost-decrease ratio drowns in the cost's rounding: near the minimum a step's decrease of the
    cost is second order in the step, so steps of a small fraction of a posterior sigma change
    the cost by less than its rounding and cannot be judged by it, and TRF stops that far short
    of the minimum.  The Gauss-Newton steps (the same Jacobian, LSMR on its column-scaled form,
    no cost test) finish the job to the gradient's rounding, far below that (figures on the
    multibeam problem: ``docs/history.md``).  The result is scipy's, with ``x``, ``fun``, ``jac``,
    ``cost``, ``grad`` at the polished solution, TRF's own point as ``trf_x`` and the Gauss-Newton step
    lengths ``|J dx|`` (the step in the posterior's metric, i.e. in sigmas) as ``gauss_newton_steps``.
    """
    start = problem.x0 if x0 is None else np.asarray(x0, float)
    options = {"atol": lsmr_tol, "btol": lsmr_tol, "conlim": 0.0, "maxiter": 20 * problem.width, "regularize": False}
    result = least_squares(problem.residuals, start, jac=problem.jacobian, method="trf", x_scale="jac", ftol=tol,
                           xtol=tol, gtol=tol, max_nfev=max_nfev, tr_solver="lsmr", tr_options=options)
    result.trf_x = result.x.copy()
    x, fun, jac = result.x, result.fun, result.jac
    steps: list[float] = []
    for _ in range(polish):
        norms = np.sqrt(np.asarray(jac.multiply(jac).sum(axis=0))).ravel()
        scaled = jac @ scipy.sparse.diags(1.0 / norms)
        step = lsmr(scaled, -fun, atol=lsmr_tol, btol=lsmr_tol, conlim=0.0, maxiter=20 * problem.width)[0]
        x = x + step / norms
        steps.append(float(np.linalg.norm(scaled @ step)))  # |J dx|
        fun, jac = problem.residuals(x), problem.jacobian(x)
        if steps[-1] < 1e-8:
            break
    result.x, result.fun, result.jac = x, fun, jac
    result.cost, result.grad = 0.5 * float(fun @ fun), jac.T @ fun
    result.gauss_newton_steps = steps
    return result


def covariance(jacobian) -> np.ndarray:
    """``(J^T J)^-1`` by QR of the column-scaled J (no squared condition number)."""
    j = jacobian.toarray() if scipy.sparse.issparse(jacobian) else np.asarray(jacobian, float)
    scale = 1.0 / np.linalg.norm(j, axis=0)
    r = np.linalg.qr(j * scale, mode="r")
    r_inv = np.linalg.solve(r, np.eye(r.shape[0]))
    return (r_inv @ r_inv.T) * np.outer(scale, scale)
