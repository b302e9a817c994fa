"""The IMM's compiled reading kernel is the compiled copy of the models: observed position (Ulrich eq. 31
read backwards), the spherical reading (eq. 1 inverse) and its Jacobian, and the kinematic reading
covariance (eq. 21, 33)."""

import numpy as np
import pytest

from lt_graph.imm.measurement import TrackerReading
from lt_graph.imm.mixing import CommonLayout
from lt_graph.models.frames import rotation_from_rpy
from lt_graph.models.instruments import Spherical
from lt_graph.models.motion import MODELS
from lt_graph.models.kinematic import observed_position, reading_covariance
from lt_graph.models.spherical import reading_and_jacobian, reading_from_point, reading_jacobian

RNG = np.random.default_rng(3)


def test_compiled_reading_kernel_equals_the_numpy_model():
    local = np.column_stack([RNG.uniform(0.5, 5, 200), RNG.uniform(-5, 5, 200), RNG.uniform(-3, 3, 200)])
    z, J = reading_and_jacobian(local)
    np.testing.assert_allclose(z, np.column_stack(reading_from_point(local)), rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(J, reading_jacobian(local), rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("models", [("cv",), ("cv", "ca", "ct")])
def test_tracker_reading_kernel_equals_the_models(models):
    layout = CommonLayout.of([MODELS[m] for m in models])
    pos, vel, acc, has_acc, _ = layout.kernel_index
    rotation, position = rotation_from_rpy(0.01, -0.02, 2.3), np.array([4.0, 3.0, 0.2])
    tracker = TrackerReading(rotation, position, np.array([1e-5, 5e-6, 6e-6]), latency_s=2e-3, latency_sigma_s=4e-4)
    X = RNG.normal(size=(50, layout.dimension))
    X[:, pos] += [1.0, -1.0, 0.5]
    P = np.stack([a @ a.T * 1e-4 + np.eye(layout.dimension) * 1e-6 for a in RNG.normal(size=(50, layout.dimension,
                                                                                             layout.dimension))])
    z_hat, H, R = tracker.predict(X, P, layout)

    acceleration = X[:, acc] if has_acc else None
    seen = observed_position(X[:, pos], X[:, vel], np.full(50, 2e-3), acceleration)
    local = (seen - position) @ rotation
    np.testing.assert_allclose(z_hat, Spherical().reading_from_point(local), rtol=0, atol=1e-13)
    J = reading_jacobian(local) @ rotation.T  # d reading / d world point
    np.testing.assert_allclose(H[:, :, pos], J, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(H[:, :, vel], -2e-3 * J, rtol=1e-12, atol=1e-18)
    velocity_covariance = P[:, vel][:, :, vel]
    expected = reading_covariance(tracker.sigmas, J, X[:, vel], np.full(50, 2e-3), 4e-4, velocity_covariance,
                                  acceleration)
    np.testing.assert_allclose(R, expected, rtol=1e-12, atol=1e-24)
