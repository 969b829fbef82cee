"""Clearance over the continuous backbone against closed forms and dense sampling."""

import math

import numpy as np
import pytest

from continuum import geometry, kinematics

D = 0.0134


def test_straight_arm_is_a_segment():
    """Straight arm of length L: the closest point to c is its projection onto
    [0, L] along z, clamped; the distance is the point-to-segment distance."""
    q = np.full(3, 0.1)
    rng = np.random.default_rng(0)
    centres = rng.uniform([-0.05, -0.05, -0.05], [0.05, 0.05, 0.15], (200, 3))
    xi, pts, dist = geometry.closest_points(q, centres, D)
    z = np.clip(centres[:, 2], 0.0, 0.1)
    ref = np.linalg.norm(centres - np.stack([0 * z, 0 * z, z], axis=1), axis=1)
    np.testing.assert_allclose(dist, ref, atol=1e-12)
    np.testing.assert_allclose(xi, z / 0.1, atol=1e-9)


def test_bent_arm_point_on_the_circle_axis_side():
    """A point in the bending plane at the arc's centre of curvature is at
    distance 1/kappa from every backbone point."""
    kappa, phi, ell = 8.0, 0.7, 0.1
    q = kinematics.tendons_from_config(kappa, phi, ell, D)
    centre = np.array([math.cos(phi) / kappa, math.sin(phi) / kappa, 0.0])
    _, _, dist = geometry.closest_points(q, centre[None], D)
    assert dist[0] == pytest.approx(1.0 / kappa, rel=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_matches_dense_sampling(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0.085, 0.115, 3)
    centres = rng.uniform([-0.06, -0.06, 0.0], [0.06, 0.06, 0.12], (50, 3))
    xi, pts, dist = geometry.closest_points(q, centres, D)
    dense = kinematics.position(q, np.linspace(0, 1, 20001), D)
    ref = np.min(np.linalg.norm(dense[None] - centres[:, None], axis=-1), axis=1)
    # never worse than the dense reference by more than its own resolution
    assert np.all(dist <= ref + 1e-9)
    np.testing.assert_allclose(dist, ref, atol=2e-6)
    np.testing.assert_allclose(pts, kinematics.position(q, xi, D), atol=1e-15)


def test_clearances_subtract_both_radii():
    q = np.full(3, 0.1)
    h, xi = geometry.clearances(q, [[0.03, 0.0, 0.05]], [0.005], 0.012, D)
    assert h[0] == pytest.approx(0.03 - 0.005 - 0.012, abs=1e-12)
    assert xi[0] == pytest.approx(0.5, abs=1e-9)


def test_no_obstacles():
    xi, pts, dist = geometry.closest_points(np.full(3, 0.1), np.zeros((0, 3)), D)
    assert xi.shape == (0,) and pts.shape == (0, 3) and dist.shape == (0,)


def test_clearance_covers_every_segment_against_a_dense_search():
    """Two and three segments: the closest point is found on whichever segment holds it, to
    within what a dense brute-force search over [0, N] gives."""
    rng = np.random.default_rng(21)
    for n in (2, 3):
        q = np.concatenate([0.05 + rng.uniform(-0.008, 0.008, 3) for _ in range(n)])
        dense = np.linspace(0.0, n, 20001)
        pts = kinematics.position(q, dense)
        centres = pts[rng.integers(0, dense.size, 6)] + rng.normal(0.0, 0.02, (6, 3))
        xi_star, _, dist = geometry.closest_points(q, centres)
        brute = np.min(np.linalg.norm(pts[None] - centres[:, None], axis=-1), axis=1)
        assert np.all(xi_star >= 0.0) and np.all(xi_star <= n)
        np.testing.assert_allclose(dist, brute, atol=2e-7)
        assert np.any(xi_star > 1.0)
