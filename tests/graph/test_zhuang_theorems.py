"""Zhuang et al., section 3 (Theorems 1-4, eq. 20-39), reproduced with ``observability_of``.

Every set-up (``_zhuang_setups``) is evaluated exactly at the truth: the scenes state the
true poses, offsets, mirror parameters and planes as their guesses, the points get their
true positions and the readings are noise-free (every measurement residual is ~1e-10 sigma).
The geometry is Zhuang's section 4.1: the planes of Table 1, the tracker poses of Table 3,
the gimbal-mirror parameters of Table 2.

Two facts about the numbers, measured here and used throughout:

* ``analyse`` takes the singular values as ``sqrt(eig(S))`` of the Schur complement ``S``;
  ``eig`` is exact to ~eps * |S|, so a true zero singular value comes out anywhere in
  [0, ~3e-8] s_max (measured: 0 or 0.6e-8 .. 2.3e-8 s_max), above the spec's 1e-9 threshold
  about half the time.  The physics below is therefore asserted on the *numerical* rank
  (``NOISE_FLOOR`` = 1e-7 of the largest; every true non-zero singular value here is >= 8e-5
  of the largest, so the gap is three decades), on nonlinear symmetry checks that do not
  use the library (the measurement residuals stay zero under the predicted motion), and on
  the directions the library does report lying inside the predicted null space.  Where
  ``Observability.rank`` itself misses null directions the test fails (it was an ``xfail``
  until ``analyse`` took the SVD of the reduced Jacobian instead of the Schur complement's eigenvalues).
* "distance only" for a gimbal-mirror tracker means Zhuang's eq. (21): the interferometer
  reading is the measurement and the *measured* joint angles place the incidence point
  c_k(theta) (eq. 14).  A log row with empty angle cells cannot give that (it is an input
  error, ``test_gimbal_rows_without_angles_are_refused``), so the Theorem 2 tests build the
  log with the angles and the graph with distance spheres only (``build(angles=False)``).
"""

from __future__ import annotations

from dataclasses import replace
from functools import cache
from pathlib import Path

import _zhuang_setups as Z
import gtsam
import numpy as np
import pytest

from lt_graph.errors import InputError
from lt_graph.graph.build import build
from lt_graph.graph.model_observability import GAUGE_NAMES, observability_of, rigid_motion
from lt_graph.graph.initial_points import initial_points
from lt_graph.io.inputs import read_inputs
from lt_graph.io.parameters import read_parameters
from lt_graph.io.scene import Scene
from lt_graph.io.truth import read_truth
from lt_graph.io.units import to_rad
from lt_graph.models import gimbal_mirror

POSITIONS = tuple(f"{t}.position_m[{i}]" for t in ("T2", "T3") for i in range(3))
ROTATIONS = tuple(f"{t}.rotation_rpy_deg[{i}]" for t in ("T2", "T3") for i in range(3))
OFFSETS = tuple(f"{t}.range_offset_m" for t in ("T1", "T2", "T3"))
NORMALS = tuple(f"{p}.normal[t{i}]" for p in ("P1", "P2", "P3") for i in (1, 2))

# Zhuang Table 3 has T2 = (-0.35, 0, -0.5) m; the collinear variant puts T3 at -T2, on the line T2-T1
COLLINEAR = ((0.0, 0.0, 0.0), (-0.35, 0.0, -0.5), (0.35, 0.0, 0.5))
ZERO_OFFSET = dict(gimbal_mirror.TABLE2, mirror_center_x_m=0.0, mirror_center_y_m=0.0,
                   axis_offset_a1_m=0.0, axis_offset_e2_m=0.0)
EQ40_OFFSET = dict(gimbal_mirror.TABLE2, mirror_center_x_m=2e-3, mirror_center_y_m=2e-3)
TRUTH_TOLERANCE = 1e-8  # whitened: the set-ups are at the truth


@cache
def _points(planes: tuple[int, ...] = (0, 1, 2), per_plane: int = 10):
    return Z.points_on_planes(tuple(Z.TABLE1_PLANES[k] for k in planes), per_plane)


@cache
def _case(name: str):
    """(model, scene, observability) of a named set-up, all at the truth."""
    points, index = _points()
    if name == "theorem1-table3":
        scene = Z.spherical_scene()
    elif name == "theorem1-collinear":
        scene = Z.spherical_scene(COLLINEAR)
    elif name in ("theorem1-table3-free-points", "theorem1-collinear-free-points"):
        scene = Z.spherical_scene(COLLINEAR if "collinear" in name else None, planes=())
        index = None
    elif name.startswith("theorem2-"):
        alignment = {"zero": ZERO_OFFSET, "table2": gimbal_mirror.TABLE2, "eq40": EQ40_OFFSET}[name.split("-")[1]]
        scene = Z.gimbal_scene(alignment)
        model, _ = Z.build_at_truth(scene, points, index, angles=True, fit_angles=False)
        return model, scene, Z.analyse_at_truth(model, scene)
    elif name == "theorem4-three-planes":
        scene = Z.spherical_scene(relative=True)
    elif name in ("theorem4-plane-P1", "theorem4-plane-P2"):
        k = int(name[-1]) - 1
        scene = Z.spherical_scene(planes=(Z.TABLE1_PLANES[k],), relative=True)
        points, index = _points((k,), 30)
    elif name == "free-planes":
        scene = Z.spherical_scene(relative=True, free_planes=True)
    elif name == "free-planes-rotations":
        scene = Z.spherical_scene(relative=True, free_planes=True, rotations=True)
    else:
        raise KeyError(name)
    model, _ = Z.build_at_truth(scene, points, index)
    return model, scene, Z.analyse_at_truth(model, scene)


def _support(result) -> set[str]:
    return {name for direction in result.directions for name in direction}


@pytest.mark.parametrize("name", ["theorem1-table3", "theorem1-collinear", "theorem2-table2", "theorem4-plane-P2",
                                  "free-planes"])
def test_the_set_ups_are_at_the_truth(name):
    """Precondition of every test here: the Jacobian is taken at the true values (noise-free readings)."""
    model, _, _ = _case(name)
    assert Z.max_whitened_error(model) < TRUTH_TOLERANCE


# --------------------------------------------------------------------------- Theorem 1


def test_theorem1_table3_tracker_positions_are_observable():
    """Theorem 1, eq. (26)-(27) with eq. (28)-(29): range-only readings of points on the three known planes
    of Table 1 by trackers at the Table 3 positions (not collinear) determine T2's and T3's positions.

    Measured: rank 6 of 6, singular values 0.665 .. 0.00886, condition number 75.1.
    """
    _, _, result = _case("theorem1-table3")
    assert result.names == POSITIONS
    assert result.rank == 6 and result.n_parameters == 6
    assert result.directions == () and result.notes == ()
    assert result.condition_number == pytest.approx(75.1, rel=0.02)
    assert result.to_json()["unobservable"] == []


def test_theorem1_collinear_trackers_let_their_line_swing_about_the_reference():
    """Theorem 1: with T1, T2, T3 on one line the vectors v_k from the trackers to any target lie in the plane
    of the line and the target, so H (eq. 26) is singular for every point: a point can slide along
    e x r (e the line's direction) without changing its three distances.  With the planes known
    that freedom absorbs any tilt of the line about T1: dt_k = s_k (w x e) for w perpendicular to e
    (s_k the tracker's abscissa on the line) is unobservable, a two-dimensional null space.  (It is
    not a rotation *about* the line: that moves no tracker.)  Here T3 = -T2, so dt3 = -dt2, dt2 . e = 0.

    Measured: singular values 0.893, 0.622, 0.173, 0.0116, then two at the noise floor (1.1e-8, 0;
    a dense SVD of the reduced Jacobian gives 1.4e-15, 1.3e-15): numerical rank 4 of 6, against
    rank 6 with the Table 3 positions.
    """
    _, _, result = _case("theorem1-collinear")
    s = result.singular_values / result.singular_values[0]
    assert Z.numerical_rank(result) == 4
    assert np.all(s[4:] < Z.NOISE_FLOOR) and s[3] == pytest.approx(0.0129, rel=0.05)
    assert 4 <= result.rank <= 5  # the library sees at least one of the two (see the rank xfail)
    assert _support(result) <= set(POSITIONS) and result.notes == ()
    e = np.array(COLLINEAR[2]) / np.linalg.norm(COLLINEAR[2])
    for k in range(result.null_space.shape[1]):
        v = Z.unscaled_null_space(result)[:, k]
        dt2, dt3 = v[:3], v[3:]
        np.testing.assert_allclose(dt3, -dt2, atol=1e-6)
        assert abs(dt2 @ e) < 1e-6


def test_theorem1_collinear_trackers_cannot_fix_a_free_point():
    """Theorem 1 proper: the Jacobian takes the form (27) iff H = [v_1 v_2 v_3]^T is invertible, i.e. the
    three distances fix a target point iff the trackers are not collinear.  With free points (no
    planes) and collinear trackers every point is undetermined even with every parameter known:
    the analysis reports it as a note; with the Table 3 positions it does not.
    """
    *_, collinear = _case("theorem1-collinear-free-points")
    *_, table3 = _case("theorem1-table3-free-points")
    undetermined = "the states or points are not all determined by the data even with every parameter known"
    assert undetermined in collinear.notes
    assert {"direction": {}, "note": undetermined} in collinear.to_json()["unobservable"]
    assert table3.notes == ()


# --------------------------------------------------------------------------- Theorem 2


def test_theorem2_zero_mirror_centre_offset_hides_the_orientation():
    """Theorem 2, eq. (23)-(25): with the mirror-centre offset zero, Omega(c_k) = 0 and the orientation
    columns of the Jacobian vanish.  In the reconstructed gimbal-mirror model the incidence point is
    Q = c_r + l_s b_I (eq. 14) and is identically 0 only when c = a1 = e2 = 0 (with c = 0 alone the
    axis offsets a1, e2 still move Q), so that is the zero-offset case.  Distance-only readings
    (eq. 21) at the measured joint angles, T2/T3 poses estimated, Table 1 planes known.

    Measured: the six rotation columns are exactly zero; numerical rank 6 of 12, the library reporting
    six null directions, one rotation component each; the positions behave exactly as Theorem 1's spherical trackers (same singular values,
    condition number 75.1).
    """
    _, _, result = _case("theorem2-zero")
    norms = dict(zip(result.names, result.column_norms))
    assert all(norms[name] == 0.0 for name in ROTATIONS)
    assert all(norms[name] > 1e5 for name in POSITIONS)
    assert result.n_parameters == 12 and Z.numerical_rank(result) == 6
    assert np.all(result.singular_values[6:] < Z.NOISE_FLOOR * result.singular_values[0])
    # what is reported is one rotation component per direction, by name (measured: all six, rank 6 --
    # the seventh singular value came out 4e-10, just under the 1e-9 threshold; see the rank xfail)
    assert result.directions and all(len(d) == 1 and list(d.values()) == [1.0] for d in result.directions)
    assert set(result.undetermined()) <= set(ROTATIONS)
    *_, spherical = _case("theorem1-table3")
    np.testing.assert_allclose(result.singular_values[:6], spherical.singular_values, rtol=1e-6)


def test_theorem2_table2_offset_makes_the_orientation_weakly_observable():
    """Theorem 2, the other way round: with the Table 2 offsets (c = 0.1 mm, a1 = e2 = 0.01 mm) the
    orientation columns are no longer zero but tiny, and all but one orientation per tracker become
    observable, weakly.  The one that stays free: Q always lies on the incoming beam (the line through
    c_r along b_I), so turning a tracker about that line moves no incidence point, exactly (not only
    to first order) -- Zhuang's proof shows only the "zero offset => unobservable" half.

    Measured: rotation column norms 190-790 against position column norms 0.7e6-5.3e6 (a radian of
    rotation moves the ranges as much as ~0.15 mm of translation); singular values 0.920 .. 1.82e-3,
    1.42e-3, then two at the noise floor: numerical rank 10 of 12; the condition number of the
    observable part 650, against 75 for the positions alone.
    """
    model, scene, result = _case("theorem2-table2")
    norms = dict(zip(result.names, result.column_norms))
    for tracker in ("T2", "T3"):
        rotation = max(norms[f"{tracker}.rotation_rpy_deg[{i}]"] for i in range(3))
        position = max(norms[f"{tracker}.position_m[{i}]"] for i in range(3))
        assert 0.0 < rotation / position < 3e-4
    s = result.singular_values / result.singular_values[0]
    assert Z.numerical_rank(result) == 10
    assert np.all(s[10:] < Z.NOISE_FLOOR)
    assert 300.0 < 1.0 / s[9] < 1000.0  # 650
    assert result.rank >= 10
    # the predicted null space: each tracker turned about its incoming beam line ...
    predicted = []
    for tracker in ("T2", "T3"):
        xi, named = Z.beam_line_rotation(model, model.initial, scene, tracker)
        predicted.append(Z.scaled_direction(result, named))
        moved = gtsam.Values(model.initial)
        key = next(u.key for u in model.unknowns if u.owner == tracker and u.kind == "pose")
        moved.update(key, model.initial.atPose3(key).compose(gtsam.Pose3.Expmap(0.05 * xi)))
        # ... leaves every residual zero for a finite turn of 0.05 rad (2.9 deg): an exact symmetry
        assert Z.max_whitened_error(model, moved) < TRUTH_TOLERANCE
        moved.update(key, model.initial.atPose3(key).compose(gtsam.Pose3.Expmap(0.05 * np.roll(xi, 1))))
        assert Z.max_whitened_error(model, moved) > 1.0  # another turn does not
    # ... and what the library reports lies in it
    assert Z.distance_from_span(result.null_space, np.column_stack(predicted)) < 1e-4


def test_theorem2_orientation_sensitivity_grows_with_the_offset():
    """Theorem 2 in degree: the orientation columns are ``v^T R Omega(c)`` (eq. 25), proportional to the
    offset.  At Zhuang's practical limit c = 2 mm (eq. 40) against Table 2's 0.1 mm (a1, e2 kept at
    0.01 mm) they grow 12-25 times (measured 12.1 .. 24.8); the same two beam-line turns stay free.
    """
    *_, small = _case("theorem2-table2")
    *_, large = _case("theorem2-eq40")
    ratio = np.array([large.column_norms[small.names.index(n)] / small.column_norms[small.names.index(n)]
                      for n in ROTATIONS])
    assert np.all((ratio > 10.0) & (ratio < 30.0))
    assert Z.numerical_rank(large) == 10


# --------------------------------------------------------------------------- Theorem 4


def test_theorem4_three_planes_calibrate_translations_and_offsets():
    """Theorem 4, eq. (31)-(38): range-only (interferometer) trackers, unknowns 1t_2, 1t_3 and the three
    beam-length offsets Delta l_k (9 parameters, Zhuang's second stage), the three known planes of
    Table 1 with independent normals: the identification Jacobian is non-singular.

    Measured: rank 9 of 9, condition number 2.50e3 -- inside the 1e3-1e4 Zhuang reports in section 4.1.
    """
    _, _, result = _case("theorem4-three-planes")
    assert set(result.names) == set(POSITIONS) | set(OFFSETS)
    assert result.rank == 9 and result.directions == ()
    assert 1e3 < result.condition_number < 1e4
    assert result.condition_number == pytest.approx(2.50e3, rel=0.03)


@pytest.mark.parametrize("plane, expected_rank", [("P2", 8), ("P1", 5)])
def test_theorem4_a_single_plane_cannot_calibrate(plane, expected_rank):
    """Theorem 4's conclusion: "using a single-plane constraint, one cannot calibrate a multiple-tracker
    system".  Same unknowns as with three planes, 30 points on one plane: singular.  What always
    remains free: turning T2, T3 and every point about the plane's normal through T1 keeps every
    point on the plane and every distance (range-only: T1's own orientation does not matter), an
    exact symmetry; no range offset takes part.  P1 (normal along T1's x axis, the plane x = -1
    perpendicular to the plane y = 0 that holds all three trackers) loses three more directions,
    combinations of T1's range offset and T2's, T3's positions (T2's and T3's offsets take no part).

    Measured: P2 -- singular values 1.04 .. 3.80e-4, then one at the noise floor: numerical rank 8;
    P1 -- 0.626 .. 1.35e-4, then four: numerical rank 5.
    """
    model, _, result = _case(f"theorem4-plane-{plane}")
    s = result.singular_values / result.singular_values[0]
    assert Z.numerical_rank(result) == expected_rank
    assert np.all(s[expected_rank:] < Z.NOISE_FLOOR) and s[expected_rank - 1] > 1e-4
    assert result.rank >= expected_rank
    normal = {p: n for p, n, _ in Z.TABLE1_PLANES}[plane]
    turn = gtsam.Pose3(gtsam.Rot3.Rodrigues(0.05 * normal), np.zeros(3))
    assert Z.max_whitened_error(model, rigid_motion(model, model.initial, turn)) < TRUTH_TOLERANCE
    if plane == "P2":
        omega = normal
        predicted = {f"T{k}.position_m[{i}]": v for k, t in ((2, Z.TABLE3_POSES[1][1]), (3, Z.TABLE3_POSES[2][1]))
                     for i, v in enumerate(np.cross(omega, t))}
        assert Z.distance_from_span(result.null_space, Z.scaled_direction(result, predicted)[:, None]) < 1e-4
        assert not _support(result) & set(OFFSETS)


# --------------------------------------------------------------------------- free planes: the gauge


def test_free_planes_leave_a_rotation_about_the_reference_tracker():
    """Zhuang's second strategy (plane parameters unknown) with range-only readings: a rigid rotation of
    everything but T1 about T1's origin changes no distance and keeps every point on its (moved)
    plane, so three directions are unobservable whatever the geometry.  Unknowns: T2/T3 positions,
    the three range offsets, the three planes' normals and offsets (18).

    Measured: singular values 1.385 .. 1.12e-4, then three at the noise floor: numerical rank 15 of 18;
    finite turns of 0.05 rad about T1's x, y, z leave every residual zero; whatever null directions
    the library reports involve T2/T3 positions and plane normals only (a rotation about T1 moves no
    plane offset and no range offset).
    """
    model, _, result = _case("free-planes")
    s = result.singular_values / result.singular_values[0]
    assert result.n_parameters == 18 and Z.numerical_rank(result) == 15
    assert np.all(s[15:] < Z.NOISE_FLOOR) and s[14] > 5e-5
    for axis in np.eye(3):
        turn = gtsam.Pose3(gtsam.Rot3.Rodrigues(0.05 * axis), np.zeros(3))
        assert Z.max_whitened_error(model, rigid_motion(model, model.initial, turn)) < TRUTH_TOLERANCE
    shift = gtsam.Pose3(gtsam.Rot3(), np.array([1e-3, 0.0, 0.0]))  # a translation is not a gauge: T1 reads ranges
    assert Z.max_whitened_error(model, rigid_motion(model, model.initial, shift)) > 1.0
    assert _support(result) <= set(POSITIONS) | set(NORMALS)


def test_free_planes_report_the_three_rotation_gauges():
    """The same set-up as above, as ``observability.json`` must say it (formats spec section 3, Theorem 4's
    setting): exactly three null directions, each carrying its note "rotation of the whole set-up
    about the reference tracker's x/y/z axis"; ``undetermined()`` describes the T2/T3 position
    components and the plane normals by them.  (With ``ZERO_RELATIVE`` raised to 1e-7 the library
    does exactly this: directions {T2.y 0.88, T3.y 0.47} (x), {T3.x 0.72, T2.x 0.65, T2.z -0.21,
    T3.z 0.12} (y), {T2.y 0.82, T3.y -0.43, P2.n[t1] 0.28, P1.n[t2] -0.19, P3.n[t2] -0.14} (z).)
    """
    _, _, result = _case("free-planes")
    assert result.rank == 15
    assert result.direction_notes == GAUGE_NAMES[:3]
    report = result.to_json()
    assert [entry.get("note") for entry in report["unobservable"]] == list(GAUGE_NAMES[:3])
    assert all(entry["direction"] for entry in report["unobservable"])
    undetermined = result.undetermined()
    assert set(POSITIONS) <= set(undetermined)
    assert {name for name in undetermined if ".normal[" in name}
    assert set(undetermined) <= set(POSITIONS) | set(NORMALS)
    assert set(undetermined.values()) <= set(GAUGE_NAMES[:3])


# --------------------------------------------------------------------------- section 4.1: the multibeam data set


def _true_scene(scene: Scene, truth) -> Scene:
    names = truth.names()
    trackers = []
    for t in scene.trackers:
        changes = {"range_offset_m": float(truth[f"{t.id}.range_offset_m"].value),
                   "alignment": {n: float(truth[f"{t.id}.alignment.{n}"].value) for n in gimbal_mirror.PARAMETER_NAMES}}
        if f"{t.id}.position_m" in names:
            changes["position_m"] = tuple(float(v) for v in truth[f"{t.id}.position_m"].value)
            changes["rotation_rpy_rad"] = tuple(float(v) for v in to_rad(np.asarray(truth[f"{t.id}.rotation_rpy_deg"].value)))
        trackers.append(replace(t, **changes))
    planes = tuple(replace(p, normal=tuple(float(v) for v in truth[f"{p.id}.normal"].value),
                           offset_m=float(truth[f"{p.id}.offset_m"].value)) for p in scene.planes)
    return replace(scene, trackers=tuple(trackers), planes=planes)


def test_multibeam_angle_and_distance_is_full_rank_with_zhuangs_condition_number():
    """Zhuang section 4.1: three gimbal-mirror trackers, three planes, angles and distances; every
    parameter estimated (T2/T3 poses, 3 beam-length offsets, 3 x 9 mirror parameters, 3 planes: 51).
    The paper reports condition numbers "between 10^3 and 10^4"; at the data set's truth
    (truth_parameters.json, truth.csv) the Jacobian is full rank with a condition number of 1.33e4,
    at the scene's initial guess 1.32e4 -- the order of magnitude of the paper's upper end.
    """
    folder = Path(__file__).resolve().parents[2] / "datasets" / "multibeam"
    inputs = read_inputs(folder / "log.csv", folder / "scene.toml")
    log, scene = inputs.log, inputs.scene
    truth = read_parameters(folder / "truth_parameters.json")
    points = read_truth(folder / "truth.csv").position_m  # row k is point k (the simulator's order)
    expected_ids = tuple(f"{p}-{i:02d}" for p in ("P1", "P2", "P3") for i in range(1, 31))
    assert log.point_ids == expected_ids
    true_scene = _true_scene(scene, truth)
    model = build(log, true_scene, initial_points={j: points[j] for j in range(len(points))})
    result = observability_of(model, model.initial, true_scene)
    assert result.n_parameters == 51 and result.rank == 51 and result.directions == ()
    assert 1e3 < result.condition_number < 5e4
    assert result.condition_number == pytest.approx(1.33e4, rel=0.1)
    guess = build(log, scene, initial_points=initial_points(log, scene))
    at_guess = observability_of(guess, guess.initial, scene)
    assert at_guess.rank == 51
    assert at_guess.condition_number == pytest.approx(result.condition_number, rel=0.1)


# --------------------------------------------------------------------------- naming and column scaling


def _untouched_case():
    """Table 3 positions on the three known planes, plus T2's latency and T3's (Leica) vertical index offset."""
    points, index = _points()
    base = Z.spherical_scene()
    trackers = (base.trackers[0], replace(base.trackers[1], latency_sigma_s=1e-5),
                replace(base.trackers[2], model="leica-mirror", alignment_sigma={"vertical_index_offset_rad": 1e-4}))
    scene = replace(base, trackers=trackers)
    model, _ = Z.build_at_truth(scene, points, index)
    return Z.analyse_at_truth(model, scene)


UNTOUCHED = ("T2.latency_s", "T3.alignment.vertical_index_offset_rad")


def test_untouched_parameters_have_zero_columns_and_single_named_directions():
    """Column naming and scaling (formats spec section 3): a parameter no measurement touches has a zero
    column and must be a null direction of its own, named by its one component.  In a static log the
    latency of T2 enters no factor; with range-only readings a Leica alignment parameter of the
    angles only (T3's vertical index offset) gets an exactly zero column.  Everything else is
    Theorem 1's Table 3 set-up, and stays as it was (the same six singular values).

    Measured: both columns exactly 0; singular values 0.665 .. 0.00886, then 2.2e-9 (!) and 0:
    numerical rank 6 of 8; the library reports {T3.alignment.vertical_index_offset_rad: 1.0} but
    counts the latency's 2.2e-9 as non-zero (see the xfail below).
    """
    result = _untouched_case()
    norms = dict(zip(result.names, result.column_norms))
    assert all(norms[name] == 0.0 for name in UNTOUCHED)
    assert result.n_parameters == 8 and Z.numerical_rank(result) == 6
    assert result.directions
    for direction in result.directions:  # whatever is reported is one untouched component, by name
        ((name, value),) = direction.items()
        assert name in UNTOUCHED and value == 1.0
        assert result.undetermined()[name] == f"1.00 {name}"
        assert {"direction": {name: 1.0}} in result.to_json()["unobservable"]
    *_, plain = _case("theorem1-table3")
    np.testing.assert_allclose(result.singular_values[:6], plain.singular_values, rtol=1e-9)


def test_untouched_latency_is_reported_as_a_null_direction():
    """As above, on ``Observability.rank`` and ``directions`` themselves: rank 6, two single-component
    directions, one of them ``{"T2.latency_s": 1.0}``.  Measured now: rank 7, the latency missing."""
    result = _untouched_case()
    assert result.rank == 6
    assert sorted(tuple(d.items()) for d in result.directions) == [((name, 1.0),) for name in UNTOUCHED]
    assert result.undetermined()["T2.latency_s"] == "1.00 T2.latency_s"


def test_singular_values_do_not_depend_on_the_noise_scale():
    """Columns are scaled to unit norm, so whitening every row by a sigma ten times larger (the ranges' and
    the planes' roughness alike: a common factor of every column) changes no singular value and divides
    every column norm by ten (Theorem 4's three-plane set-up)."""
    points, index = _points()
    scene = Z.spherical_scene(relative=True)
    noisy = replace(scene, trackers=tuple(replace(t, sigma_range_m=10 * t.sigma_range_m) for t in scene.trackers),
                    planes=tuple(replace(p, roughness_m=10 * p.roughness_m) for p in scene.planes))
    model, _ = Z.build_at_truth(noisy, points, index)
    result = Z.analyse_at_truth(model, noisy)
    *_, reference = _case("theorem4-three-planes")
    np.testing.assert_allclose(result.singular_values, reference.singular_values, rtol=1e-9)
    np.testing.assert_allclose(result.column_norms, reference.column_norms / 10, rtol=1e-12)


# --------------------------------------------------------------------------- library bugs, as expected failures


@pytest.mark.parametrize("name, expected_rank", [
    ("theorem1-table3-free-points", 0),  # 3 ranges per free point, 3 unknowns: nothing is left for the parameters
    ("theorem1-collinear", 4),
    ("theorem2-table2", 10),
    ("theorem4-plane-P2", 8),
    ("theorem4-plane-P1", 5),
])
def test_rank_counts_every_null_direction(name, expected_rank):
    """``Observability.rank`` must equal the numerical rank (the dense SVD of the reduced Jacobian agrees:
    its null singular values are ~1e-15).  Measured now: ranks 2, 5, 11, 9, 7."""
    *_, result = _case(name)
    assert result.rank == expected_rank


def test_range_only_tracker_rotation_is_untouched():
    """A spherical tracker's range |R^T (p - t)| does not depend on its rotation R: with range-only readings
    the T2/T3 rotation components must be null directions of their own (so with range-only spherical
    trackers no rotation component can show in the gauge directions of the free-plane set-up).  Measured now: rotation column
    norms 4e-11 .. 2e-10; rank 23 of 24 (should be 15: 3 gauges + 6 rotations)."""
    *_, result = _case("free-planes-rotations")
    norms = dict(zip(result.names, result.column_norms))
    assert all(norms[name] < 1e-6 * norms["T2.position_m[0]"] for name in ROTATIONS)
    assert set(ROTATIONS) <= set(result.undetermined())


def test_gimbal_rows_without_angles_are_refused():
    """Zhuang eq. (21): the distance sphere ``|R c_k(theta) + t - r| = l_m + l_r - l_s(theta)`` needs the
    joint angles that pointed the mirror at the target.  A gimbal-mirror row with empty angle cells
    cannot place the beam on the mirror: it is an input error naming the row (it used to be built at
    theta = (0, 0), 249 sigma off at the true values)."""
    points, index = _points()
    scene = Z.gimbal_scene(gimbal_mirror.TABLE2)
    with pytest.raises(InputError, match="joint angles"):
        Z.build_at_truth(scene, points, index, angles=False)
