"""The compiled kernels of continuum.batch_kernels against the reference modules
(continuum.kinematics, continuum.geometry, continuum.estimation.TendonEKF)."""

import math

import numpy as np
import pytest

from continuum import batch_kernels as kern
from continuum import geometry, kinematics
from continuum.batch import IEKF_TOL
from continuum.estimation import TendonEKF
from continuum.params import DEFAULT_D

TOL = 1e-12
D = DEFAULT_D


def arms(B, seed=0):
    """Tendon lengths (3, B): bent, nearly straight (theta ~ 1e-6), straight, and
    around the series threshold theta^2 = SERIES_T."""
    rng = np.random.default_rng(seed)
    q = 0.1 + rng.uniform(-0.03, 0.03, (3, B))
    q[:, :10] = 0.1 + rng.uniform(-1e-8, 1e-8, (3, 10))
    q[:, 10:13] = 0.1
    # a = (l2 - l3) / (sqrt(3) d), th = |a| for l1 = (l2 + l3) / 2: l2 - l3 = sqrt(3) d th
    for i, t in enumerate((0.999 * kern.SERIES_T, kern.SERIES_T, 1.001 * kern.SERIES_T)):
        delta = math.sqrt(3.0) * D * math.sqrt(t)
        q[:, 13 + i] = (0.1, 0.1 + delta / 2, 0.1 - delta / 2)
    return q


def offsets(B):
    return np.full(B, math.sqrt(3.0) * D), np.full(B, 3.0 * D)


def test_points_and_jacobians_equal_the_kinematics_module():
    B = 40
    q = arms(B)
    sd, td = offsets(B)
    xi = np.vstack([np.ones(B), np.full(B, 0.5), np.linspace(0.0, 1.0, B)])
    p = kern.points(q, sd, td, xi)
    p2, J = kern.points_and_jacobians(q, sd, td, xi)
    assert np.array_equal(p, p2)
    for b in range(B):
        for n in range(xi.shape[0]):
            want_p = kinematics.position(q[:, b], xi[n, b], D)
            want_J = kinematics.jacobian(q[:, b], xi[n, b], D)
            np.testing.assert_allclose(p[:, n, b], want_p, rtol=0.0, atol=TOL)
            np.testing.assert_allclose(J[:, :, n, b], want_J, rtol=0.0, atol=TOL)


def test_straight_arm_is_a_vertical_segment():
    q = np.full((3, 1), 0.1)
    sd, td = offsets(1)
    p, J = kern.points_and_jacobians(q, sd, td, np.ones((1, 1)))
    np.testing.assert_allclose(p[:, 0, 0], [0.0, 0.0, 0.1], rtol=0.0, atol=TOL)
    assert p[0, 0, 0] == 0.0 and p[1, 0, 0] == 0.0
    np.testing.assert_allclose(J[2, :, 0, 0], [1.0 / 3.0] * 3, rtol=0.0, atol=TOL)


def test_closest_points_equal_the_geometry_module():
    B = 300
    q = arms(B, seed=2)
    sd, td = offsets(B)
    rng = np.random.default_rng(3)
    centres = rng.uniform(-0.15, 0.15, (3, 3, B))
    centres[2] += 0.05
    centres[:, 0, 20] = (0.0, 0.0, -0.05)  # below the base: the base is nearest
    centres[:, 1, 20] = (0.0, 0.0, 0.3)  # above the straight-ish arm: the tip
    xi, dist = kern.closest_points(q, centres, sd, td, geometry.DEFAULT_SAMPLES)
    for b in range(B):
        want_xi, _, want_dist = geometry.closest_points(q[:, b], centres[:, :, b].T, D)
        np.testing.assert_allclose(dist[:, b], want_dist, rtol=0.0, atol=TOL)
        np.testing.assert_allclose(xi[:, b], want_xi, rtol=0.0, atol=TOL)


class Batch:
    """The arrays of kern.ekf_step for B runs."""

    def __init__(self, x0, P0, Q, R, iterations, window=40):
        B = x0.shape[1]
        self.x, self.P = x0.copy(), np.ascontiguousarray(np.repeat(P0[:, :, None], B, axis=2))
        self.Q = np.ascontiguousarray(np.repeat(Q[:, :, None], B, axis=2))
        self.R = np.ascontiguousarray(np.repeat(R[:, :, None], B, axis=2))
        self.sd, self.td = offsets(B)
        self.iterations = np.asarray(iterations, dtype=np.int64)
        self.nis, self.updated = np.zeros(B), np.zeros(B, dtype=bool)
        self.ring, self.nis_sum = np.zeros((window, B)), np.zeros(B)
        self.count, self.updates, self.rejected = (np.zeros(B, dtype=np.int64) for _ in range(3))

    def step(self, u, z, measured, dt):
        kern.ekf_step(
            self.x, self.P, self.Q, self.R, u, z, measured, dt, self.sd, self.td, self.iterations, IEKF_TOL,
            self.nis, self.updated, self.ring, self.nis_sum, self.count, self.updates, self.rejected,
        )  # fmt: skip


@pytest.mark.parametrize("iterations", [1, 3])
def test_ekf_step_equals_tendon_ekf_with_dropout(iterations):
    B, dt, window = 6, 0.025, 5
    rng = np.random.default_rng(4)
    q0 = arms(16, seed=5)[:, 10:16]  # nearly straight, straight, around the series threshold
    q0[:, 0] = (0.09, 0.105, 0.11)  # bent
    x0 = q0 + rng.normal(0.0, 1e-3, (3, B))
    P0, Q, R = np.eye(3) * 1e-6, np.eye(3) * 1e-10, np.eye(3) * 1e-8
    refs = [TendonEKF(x0[:, b], P0, Q, R, dt, D, nis_window=window, iterations=iterations) for b in range(B)]
    got = Batch(x0, P0, Q, R, [iterations] * B, window)
    for _ in range(12):
        u = rng.normal(0.0, 1e-3, (3, B))
        z = np.vstack([kinematics.position(q0[:, b], 1.0, D) for b in range(B)]).T + rng.normal(0, 1e-4, (3, B))
        measured = rng.uniform(size=B) > 0.3
        got.step(u, z, measured, dt)
        for b, ref in enumerate(refs):
            ref.step(u[:, b], z[:, b] if measured[b] else None)
            np.testing.assert_allclose(got.x[:, b], ref.x, rtol=0.0, atol=TOL)
            np.testing.assert_allclose(got.P[:, :, b], ref.P, rtol=0.0, atol=1e-15)
            assert got.updated[b] == measured[b]
            if measured[b]:
                assert got.nis[b] == pytest.approx(ref.nis, rel=1e-9)
            else:
                assert math.isnan(got.nis[b])
    for b, ref in enumerate(refs):
        assert got.updates[b] == ref.updates and got.rejected[b] == 0
        n = min(int(got.count[b]), window)
        assert got.nis_sum[b] / n == pytest.approx(ref.windowed_nis(), rel=1e-9)


def test_ekf_step_rejects_a_singular_or_non_finite_update():
    """S = H P H^T + R = 0 (run 0) and a NaN measurement (run 1): the prediction
    is kept, the rejection counted, no NIS; run 2 is updated."""
    B, dt = 3, 0.01
    x0 = np.full((3, B), 0.1)
    x0[:, 2] = (0.09, 0.105, 0.11)
    got = Batch(x0, np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), [3] * B)
    got.P[:, :, 1:] = np.eye(3)[:, :, None] * 1e-6
    got.R[:, :, 1:] = np.eye(3)[:, :, None] * 1e-8
    u = np.full((3, B), 1e-3)
    z = np.vstack([kinematics.position(x0[:, b], 1.0, D) for b in range(B)]).T
    z[0, 1] = np.nan
    prior_P = got.P + got.Q
    got.step(u, z, np.ones(B, dtype=bool), dt)
    np.testing.assert_array_equal(got.x[:, :2], x0[:, :2] + dt * u[:, :2])
    np.testing.assert_array_equal(got.P[:, :, :2], prior_P[:, :, :2])
    assert got.rejected.tolist() == [1, 1, 0] and got.updates.tolist() == [0, 0, 1]
    assert got.updated.tolist() == [False, False, True]
    assert math.isnan(got.nis[0]) and math.isnan(got.nis[1]) and got.nis[2] >= 0.0


def test_warm_up_compiles_every_kernel():
    kern.warm_up()
    kern.warm_up()  # a second call does nothing
    assert kern._warm
    for kernel in (kern.points, kern.points_and_jacobians, kern.closest_points, kern.ekf_step):
        assert kernel.signatures, kernel
