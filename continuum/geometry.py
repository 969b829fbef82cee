"""Distances between the arm's body (a tube around the backbone arc) and spheres.

The body is the set of points within ``radius`` of the backbone p(q, xi),
xi in [0, N] for N segments (one tube through every segment); an obstacle is a
sphere. Their clearance is

    h = min over xi of |p(q, xi) - c| - r_body - r_obstacle,

negative when they intersect. The minimum over the continuous backbone is
found by sampling, then refining the best sample with a parabola through its
neighbours (the squared distance along an arc is smooth and nearly quadratic
near its minimum, and the backbone is smooth across the junctions of
segments), then re-evaluating there.
"""

from __future__ import annotations

import numpy as np

from . import kinematics
from .params import DEFAULT_D

__all__ = ["closest_points", "clearances", "first_clear_position", "ring_points", "DEFAULT_SAMPLES"]

#: Samples along each segment's backbone for the coarse search (spacing ell/32).
DEFAULT_SAMPLES = 33


def closest_points(q, centers, d=DEFAULT_D, samples: int = DEFAULT_SAMPLES):
    """For each sphere centre, the backbone parameter xi* closest to it.

    q : (3N,) tendon lengths of N segments. centers : (M, 3). ``samples``
    per segment. Returns (xi_star (M,) in [0, N], points (M, 3) =
    p(q, xi_star), distance (M,) = |p - centre|).
    """
    n = kinematics.segment_count(q)
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    if centers.shape[0] == 0:
        return np.zeros(0), np.zeros((0, 3)), np.zeros(0)
    samples = (int(samples) - 1) * n + 1
    xi = np.linspace(0.0, float(n), samples)
    pts = kinematics.position(q, xi, d)  # (N, 3)
    d2 = np.sum((pts[None, :, :] - centers[:, None, :]) ** 2, axis=-1)  # (M, N)
    k = np.argmin(d2, axis=1)
    # parabola through (k-1, k, k+1), clamped into the bracket
    km = np.clip(k, 1, samples - 2)
    rows = np.arange(centers.shape[0])
    y0, y1, y2 = d2[rows, km - 1], d2[rows, km], d2[rows, km + 1]
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom > 0.0, 0.5 * (y0 - y2) / denom, 0.0)
    h = xi[1] - xi[0]
    xi_star = np.clip(xi[km] + np.clip(offset, -1.0, 1.0) * h, 0.0, float(n))
    p_star = kinematics.position(q, xi_star, d)
    dist_star = np.linalg.norm(p_star - centers, axis=-1)
    # keep the refined point only where it is no worse than the best sample
    dist_k = np.sqrt(d2[rows, k])
    better = dist_star <= dist_k
    xi_out = np.where(better, xi_star, xi[k])
    p_out = np.where(better[:, None], p_star, pts[k])
    dist_out = np.where(better, dist_star, dist_k)
    return xi_out, p_out, dist_out


def clearances(q, centers, obstacle_radii, body_radius, d=DEFAULT_D, samples: int = DEFAULT_SAMPLES):
    """Surface-to-surface clearance h (M,) between the body tube and each sphere,
    with the closest backbone parameter xi* (M,)."""
    xi_star, _, dist = closest_points(q, centers, d, samples)
    radii = np.asarray(obstacle_radii, dtype=float).reshape(-1)
    return dist - float(body_radius) - radii, xi_star


def first_clear_position(candidates, radius, q, body_radius, d, centers, radii, body_gap, sphere_gap):
    """The first of ``candidates`` (K, 3) where a sphere of ``radius`` keeps at
    least ``body_gap`` of clearance from the body (tendon lengths ``q``) and at
    least ``sphere_gap`` between its surface and every sphere (``centers``
    (M, 3), ``radii`` (M,)); its index into ``candidates``, or None if none does."""
    candidates = np.asarray(candidates, dtype=float).reshape(-1, 3)
    if len(candidates) == 0:
        return None
    body, _ = clearances(q, candidates, np.full(len(candidates), float(radius)), body_radius, d)
    ok = body >= body_gap
    centers = np.asarray(centers, dtype=float).reshape(-1, 3)
    if len(centers):
        radii = np.asarray(radii, dtype=float).reshape(-1)
        gaps = np.linalg.norm(candidates[:, None, :] - centers[None, :, :], axis=2) - float(radius) - radii
        ok &= np.all(gaps >= sphere_gap, axis=1)
    free = np.flatnonzero(ok)
    return int(free[0]) if len(free) else None


def ring_points(distances, heights, per_ring: int):
    """Points on horizontal rings around the z axis (the straight arm's axis):
    for each distance from the axis (m), each height (m), ``per_ring`` points
    evenly spaced in angle starting at -y; (len(distances) * len(heights) *
    per_ring, 3), in that nesting order."""
    angles = -np.pi / 2 + 2 * np.pi * np.arange(int(per_ring)) / int(per_ring)
    points = [(r * np.cos(a), r * np.sin(a), z) for r in distances for z in heights for a in angles]
    return np.array(points, dtype=float).reshape(-1, 3)
