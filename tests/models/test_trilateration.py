"""Zhuang eq. (2)-(5): closed-form trilateration, the choice of root, and section 2.2 on simulated data."""

from __future__ import annotations

import numpy as np
import pytest

from lt_graph.models import gimbal_mirror
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.io.units import to_rad
from lt_graph.models.trilateration import centres_plane, multibeam_targets, multilaterate, sphere_residuals, trilaterate
from lt_graph.sim import multibeam, simulate


def test_both_roots_lie_on_the_three_spheres_and_the_hint_picks_the_truth():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(50, 3, 3))
    target = rng.normal(size=(50, 3)) * 2
    lengths = np.linalg.norm(target[:, None, :] - centres, axis=2)
    near, far = trilaterate(centres, lengths, hint=target + 0.01)
    np.testing.assert_allclose(near, target, atol=1e-9)
    for root in (near, far):
        np.testing.assert_allclose(np.linalg.norm(root[:, None, :] - centres, axis=2), lengths, rtol=1e-10)
    # the two roots are mirror images through the centres' plane
    normal = np.cross(centres[:, 1] - centres[:, 0], centres[:, 2] - centres[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ni,ni->n", near - centres[:, 0], normal),
                               -np.einsum("ni,ni->n", far - centres[:, 0], normal), atol=1e-9)


def test_hand_example():
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.0, 2.0, 0]])
    target = np.array([0.5, 0.7, 1.2])
    lengths = np.linalg.norm(target - centres, axis=1)
    up, down = trilaterate(centres, lengths)
    np.testing.assert_allclose(up, target, atol=1e-12)
    np.testing.assert_allclose(down, [0.5, 0.7, -1.2], atol=1e-12)


def test_collinear_centres_are_refused():
    centres = np.array([[0.0, 0, 0], [1.0, 0, 0], [2.0, 0, 0]])
    with pytest.raises(ValueError, match="collinear"):
        trilaterate(centres, np.ones(3))


def test_section_2_2_on_the_multibeam_simulation():
    sim = simulate("multibeam", seed=2, points_per_plane=10)
    log = sim.log
    order = np.lexsort((log.tracker, log.point))
    shaped = lambda a: a[order].reshape(-1, 3)  # noqa: E731 - rows: points, columns: trackers T1, T2, T3
    rotations = np.stack([rotation_from_rpy(*to_rad(rpy)) for _, _, rpy in multibeam.TRACKERS])
    positions = np.stack([position for _, position, _ in multibeam.TRACKERS])
    params = np.tile(gimbal_mirror.params_from_dict(gimbal_mirror.TABLE2), (3, 1))
    targets = multibeam_targets(shaped(log.range_m), shaped(log.azimuth_rad), shaped(log.zenith_rad), rotations,
                                positions, params, np.full(3, multibeam.BEAM_LENGTH_OFFSET_M))
    truth = sim.truth.position_m[shaped(log.point)[:, 0]]
    error = np.linalg.norm(targets - truth, axis=1)
    # Table 3 puts all three trackers in the plane y = 0: the distance out of that plane is r_z of eq. (4), whose
    # error is l dl / r_z. Distances are good to +-1 um, so a target |y| from the plane is good to ~ 1 um x 1 m / |y|
    off_plane = np.abs(truth[:, 1])
    assert np.all(error < 4e-6 / np.maximum(off_plane, 1e-3) + 5e-6)
    assert np.median(error[off_plane > 0.15]) < 15e-6
    single = gimbal_mirror.target_from_reading(shaped(log.range_m)[:, 0], shaped(log.azimuth_rad)[:, 0],
                                               shaped(log.zenith_rad)[:, 0], params[0], multibeam.BEAM_LENGTH_OFFSET_M)
    assert np.median(error) < 0.5 * np.median(np.linalg.norm(single - truth, axis=1))


def test_multilaterate_three_centres_is_eq_2_to_5_with_the_roots_ordered_by_side():
    rng = np.random.default_rng(1)
    centres = np.array([[0.0, 0, 0], [2.2, 0.1, 0.15], [0.2, 2.4, 0.3]])
    targets = rng.uniform(-2, 3, size=(40, 3))
    lengths = np.linalg.norm(targets[:, None, :] - centres, axis=2)
    first, second = multilaterate(centres, lengths)
    a, b = trilaterate(np.broadcast_to(centres, (40, 3, 3)), lengths)
    mean, normal, _ = centres_plane(centres)
    assert np.all((first - mean) @ normal >= (second - mean) @ normal)
    for x, y, pa, pb in zip(first, second, a, b):  # the same two roots as eq. (2)-(5)
        assert {tuple(np.round(x, 9)), tuple(np.round(y, 9))} == {tuple(np.round(pa, 9)), tuple(np.round(pb, 9))}
    truth_is_first = (targets - mean) @ normal > 0
    np.testing.assert_allclose(np.where(truth_is_first[:, None], first, second), targets, atol=1e-9)
    assert np.abs(sphere_residuals(first, centres, lengths)).max() < 1e-9


def test_multilaterate_four_centres_not_in_a_plane_has_one_root():
    rng = np.random.default_rng(2)
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0.1], [0.0, 2.0, 0.2], [1.0, 1.0, 1.5]])
    targets = rng.uniform(-2, 3, size=(30, 3))
    lengths = np.linalg.norm(targets[:, None, :] - centres, axis=2)
    first, second = multilaterate(centres, lengths)
    np.testing.assert_allclose(first, targets, atol=1e-9)
    np.testing.assert_array_equal(first, second)
    noisy = lengths + rng.normal(0, 1e-6, lengths.shape)  # least squares: residuals at the noise
    found, _ = multilaterate(centres, noisy)
    assert np.abs(sphere_residuals(found, centres, noisy)).max() < 3e-6
    assert np.linalg.norm(found - targets, axis=1).max() < 1e-4


def test_multilaterate_five_centres_in_a_plane_gives_the_mirror_pair():
    rng = np.random.default_rng(3)
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.0, 2.0, 0], [2.0, 2.0, 0], [1.0, -1.0, 0]])
    targets = rng.uniform(-2, 3, size=(20, 3))
    targets[:, 2] = np.where(np.abs(targets[:, 2]) < 0.3, 0.5, targets[:, 2])
    lengths = np.linalg.norm(targets[:, None, :] - centres, axis=2)
    first, second = multilaterate(centres, lengths)
    np.testing.assert_allclose(first[:, 2], np.abs(targets[:, 2]), atol=1e-9)  # normal (0, 0, 1): first above
    np.testing.assert_allclose(second[:, 2], -np.abs(targets[:, 2]), atol=1e-9)
    np.testing.assert_allclose(first[:, :2], targets[:, :2], atol=1e-9)


def test_multilaterate_spheres_that_miss_give_the_nearest_point_and_collinear_centres_are_refused():
    centres = np.array([[0.0, 0, 0], [2.0, 0, 0], [0.0, 2.0, 0]])
    lengths = np.array([[0.5, 0.5, 0.5]])  # three small spheres that do not meet
    first, second = multilaterate(centres, lengths)
    np.testing.assert_allclose(first, second)
    assert np.abs(sphere_residuals(first, centres, lengths)).max() > 0.5
    with pytest.raises(ValueError, match="collinear"):
        multilaterate(np.array([[0.0, 0, 0], [1.0, 0, 0], [3.0, 0, 0], [4.0, 0, 0]]), np.ones((1, 4)))


def test_circle_points_lie_on_every_sphere_about_collinear_centres():
    from lt_graph.models.trilateration import circle_points, sphere_residuals

    rng = np.random.default_rng(4)
    direction = np.array([1.0, 0.5, 0.1]) / np.linalg.norm([1.0, 0.5, 0.1])
    centres = np.outer([0.0, 0.7, 2.0], direction) + np.array([0.3, -0.2, 0.1])
    targets = rng.uniform(-2.0, 2.0, (20, 3))
    lengths = np.linalg.norm(targets[:, None, :] - centres[None, :, :], axis=2)
    found = circle_points(centres, lengths)
    np.testing.assert_allclose(sphere_residuals(found, centres, lengths), 0.0, atol=1e-9)
    # the one with the largest z on its circle: the same distance from the line as the target, z not lower
    assert np.all(found[:, 2] >= targets[:, 2] - 1e-9)
    with pytest.raises(ValueError):
        circle_points(np.zeros((3, 3)), lengths[:, :3])
