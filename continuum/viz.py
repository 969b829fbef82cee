"""Geometry the browser app draws with: pure numpy, no viser.

- :func:`parallel_transport_frames`: rotation-minimising frames along a
  polyline (the normal is carried from point to point by the smallest rotation
  that takes one tangent to the next, so a tube built on them does not twist).
- :func:`tube_vertices` / :func:`tube_faces` / :func:`tube_mesh`: a closed
  tube of a given radius around a polyline. The faces depend only on the
  number of points and sides, so a deforming tube can update its vertices
  alone.
- :func:`arrow_segments`: start/end points of velocity arrows, scaled to be
  visible, with a mask for the ones too short to draw.
- :func:`backbone_points`, :func:`tendon_polylines`: the arm's backbone and
  its three tendons (the convention of :mod:`continuum.kinematics`) from the tendon lengths.
- :func:`sphere_wireframe`: latitude/longitude circles of a sphere, as line
  segments (an influence shell that does not hide what is inside).
- :func:`rings`: circles around a curve at given points, as line segments
  (collars that mark the PSPs outside the tube that would hide them).
- :func:`tip_error`, :func:`repulsion_point`: display values from a tick.

Shapes follow the library: points are (N, 3) float64, faces (F, 3) uint32.
"""

from __future__ import annotations

import math

import numpy as np

from . import kinematics
from .params import DEFAULT_D

__all__ = [
    "polyline_tangents",
    "parallel_transport_frames",
    "tube_vertices",
    "tube_faces",
    "tube_mesh",
    "arrow_segments",
    "backbone_points",
    "tendon_polylines",
    "sphere_wireframe",
    "rings",
    "tip_error",
    "repulsion_point",
    "colliding_obstacles",
    "flatten_alpha",
]

_EPS = 1e-12


def _as_polyline(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 2:
        raise ValueError(f"points must have shape (N, 3) with N >= 2; got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points must be finite")
    return pts


def _unit_perpendicular(t: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the unit vector t (x projected, or y)."""
    ref = np.array([1.0, 0.0, 0.0]) if abs(t[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    n = ref - np.dot(ref, t) * t
    return n / np.linalg.norm(n)


def polyline_tangents(points) -> np.ndarray:
    """Unit tangents at the points of a polyline, (N, 3): central differences
    inside, second-order one-sided ones at the ends. Repeated points reuse the
    neighbour's tangent."""
    pts = _as_polyline(points)
    d = np.empty_like(pts)
    d[1:-1] = pts[2:] - pts[:-2]
    if len(pts) >= 3:
        # second-order one-sided differences (exact direction on a uniformly
        # sampled circle's end to O(h^2), like the central ones inside)
        d[0] = -3.0 * pts[0] + 4.0 * pts[1] - pts[2]
        d[-1] = 3.0 * pts[-1] - 4.0 * pts[-2] + pts[-3]
    else:
        d[0] = d[-1] = pts[1] - pts[0]
    norm = np.linalg.norm(d, axis=1)
    if not np.any(norm > _EPS):
        raise ValueError("points must not all coincide")
    # fill degenerate tangents from the nearest valid one
    good = np.flatnonzero(norm > _EPS)
    idx = good[np.clip(np.searchsorted(good, np.arange(len(pts))), 0, len(good) - 1)]
    d = d[idx]
    return d / np.linalg.norm(d, axis=1)[:, None]


def parallel_transport_frames(points, normal0=None):
    """Rotation-minimising frames (T, N, B) along a polyline, each (N, 3).

    T are the unit tangents; N0 is ``normal0`` made perpendicular to T0 (by
    default x or y projected); each following normal is the previous one
    rotated by the smallest rotation taking T[i-1] to T[i] (Rodrigues), so the
    frame does not spin about the curve. B = T x N.
    """
    T = polyline_tangents(points)
    n = len(T)
    N = np.empty_like(T)
    if normal0 is None:
        N[0] = _unit_perpendicular(T[0])
    else:
        v = np.asarray(normal0, dtype=float).reshape(3)
        v = v - np.dot(v, T[0]) * T[0]
        nv = np.linalg.norm(v)
        if not np.isfinite(nv) or nv < 1e-9:
            raise ValueError(f"normal0 must not be parallel to the first tangent; got {normal0!r}")
        N[0] = v / nv
    # The recursion is sequential and works on 3-vectors, where plain floats
    # are much faster than numpy calls.
    Tl = T.tolist()
    vx, vy, vz = (float(x) for x in N[0])
    out = [(vx, vy, vz)]
    for i in range(1, n):
        ax, ay, az = Tl[i - 1]
        bx, by, bz = Tl[i]
        kx, ky, kz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
        s = math.sqrt(kx * kx + ky * ky + kz * kz)
        c = ax * bx + ay * by + az * bz
        if s > 1e-12:
            kx, ky, kz = kx / s, ky / s, kz / s
            # Rodrigues: v cos + (k x v) sin + k (k . v)(1 - cos)
            kv = (kx * vx + ky * vy + kz * vz) * (1.0 - c)
            cx, cy, cz = ky * vz - kz * vy, kz * vx - kx * vz, kx * vy - ky * vx
            vx, vy, vz = vx * c + cx * s + kx * kv, vy * c + cy * s + ky * kv, vz * c + cz * s + kz * kv
        # re-orthogonalise against round-off
        vb = vx * bx + vy * by + vz * bz
        vx, vy, vz = vx - vb * bx, vy - vb * by, vz - vb * bz
        norm_v = math.sqrt(vx * vx + vy * vy + vz * vz)
        vx, vy, vz = vx / norm_v, vy / norm_v, vz / norm_v
        out.append((vx, vy, vz))
    N = np.array(out)
    B = np.cross(T, N)
    return T, N, B


def tube_faces(n_points: int, n_sides: int = 16, caps: bool = True) -> np.ndarray:
    """Triangles of a tube with ``n_points`` rings of ``n_sides`` vertices
    (ring i holds vertices i*n_sides ... ), outward-facing (counter-clockwise
    seen from outside); with ``caps`` two more vertices (the end centres, last
    two) close the ends. Shape (F, 3), uint32."""
    if n_points < 2 or n_sides < 3:
        raise ValueError(f"a tube needs n_points >= 2 and n_sides >= 3; got {n_points}, {n_sides}")
    i = np.arange(n_points - 1)[:, None]
    j = np.arange(n_sides)[None, :]
    a = i * n_sides + j
    b = i * n_sides + (j + 1) % n_sides
    c = (i + 1) * n_sides + j
    d = (i + 1) * n_sides + (j + 1) % n_sides
    quads = np.stack([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], axis=2).reshape(-1, 3)
    faces = [quads]
    if caps:
        start = n_points * n_sides
        end = start + 1
        jj = np.arange(n_sides)
        faces.append(np.stack([np.full(n_sides, start), (jj + 1) % n_sides, jj], -1))
        last = (n_points - 1) * n_sides
        faces.append(np.stack([np.full(n_sides, end), last + jj, last + (jj + 1) % n_sides], -1))
    return np.concatenate(faces).astype(np.uint32)


def tube_vertices(points, radius: float, n_sides: int = 16, caps: bool = True, normal0=None) -> np.ndarray:
    """Vertices of a tube of ``radius`` around a polyline, matching
    :func:`tube_faces` (rings on parallel-transport frames). Shape
    (N * n_sides + 2 * caps, 3)."""
    r = float(radius)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"radius must be a finite positive number; got {radius!r}")
    if n_sides < 3:
        raise ValueError(f"n_sides must be at least 3; got {n_sides}")
    pts = _as_polyline(points)
    T, N, B = parallel_transport_frames(pts, normal0)
    ang = 2.0 * np.pi * np.arange(n_sides) / n_sides
    ring = np.cos(ang)[None, :, None] * N[:, None, :] + np.sin(ang)[None, :, None] * B[:, None, :]
    verts = (pts[:, None, :] + r * ring).reshape(-1, 3)
    if caps:
        verts = np.concatenate([verts, pts[[0, -1]]])
    return verts


def tube_mesh(points, radius: float, n_sides: int = 16, caps: bool = True, normal0=None):
    """(vertices, faces) of a closed tube around a polyline; see
    :func:`tube_vertices` and :func:`tube_faces`."""
    verts = tube_vertices(points, radius, n_sides, caps, normal0)
    return verts, tube_faces(len(np.asarray(points)), n_sides, caps)


def arrow_segments(origins, vectors, scale: float = 1.0, min_length: float = 1e-4, max_length=None):
    """Arrows from ``origins`` along ``vectors * scale``: returns (points
    (N, 2, 3), visible (N,) bool). An arrow shorter than ``min_length`` is
    marked invisible (and drawn with its end nudged so it is never zero
    length); one longer than ``max_length`` is shortened to it, keeping its
    direction."""
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    v = np.atleast_2d(np.asarray(vectors, dtype=float)) * float(scale)
    if o.shape[-1] != 3 or v.shape != o.shape:
        raise ValueError(f"origins and vectors must both have shape (N, 3); got {o.shape} and {v.shape}")
    v = np.where(np.isfinite(v), v, 0.0)
    length = np.linalg.norm(v, axis=1)
    if max_length is not None:
        f = np.where(length > max_length, max_length / np.maximum(length, _EPS), 1.0)
        v = v * f[:, None]
        length = length * f
    visible = length >= min_length
    v = np.where(visible[:, None], v, np.array([0.0, 0.0, max(min_length, 1e-9)]))
    return np.stack([o, o + v], axis=1), visible


def backbone_points(q, d=DEFAULT_D, n: int = 24) -> np.ndarray:
    """``n`` points per segment of the backbone from base to tip (eq. 5),
    ((n - 1) N + 1, 3) for N segments (n for one)."""
    segments = kinematics.segment_count(q)
    return kinematics.position(q, np.linspace(0.0, float(segments), (n - 1) * segments + 1), d)


def tendon_polylines(q, d=DEFAULT_D, n: int = 24) -> np.ndarray:
    """Every segment's three tendons as polylines along that segment,
    (3N, n, 3), segment by segment: tendon i of segment k sits at angle
    ``kinematics.TENDON_ANGLES[i]`` and radius d_k in the cross-section,
    which the torsion-free frame carries along the backbone."""
    segments = kinematics.segment_count(q)
    ds = np.broadcast_to(np.asarray(d, dtype=float), (segments,))
    ang = np.asarray(kinematics.TENDON_ANGLES)
    ring = np.stack([np.cos(ang), np.sin(ang), np.zeros(3)], axis=-1)  # (3, 3)
    lines = []
    for k in range(segments):
        T = kinematics.transform(q, np.linspace(float(k), k + 1.0, n), d, twist_free=True)  # (n, 4, 4)
        lines.append(T[None, :, :3, 3] + np.einsum("nij,kj->kni", T[:, :3, :3], ds[k] * ring))
    return np.concatenate(lines, axis=0)


def sphere_wireframe(radius: float, n_lat: int = 5, n_lon: int = 6, n_seg: int = 48) -> np.ndarray:
    """Circles on a sphere of ``radius`` about the origin as line segments
    (S, 2, 3): ``n_lat`` latitude circles (poles excluded) and ``n_lon``
    meridians (great circles through the z axis)."""
    r = float(radius)
    if not (np.isfinite(r) and r > 0):
        raise ValueError(f"radius must be a finite positive number; got {radius!r}")
    t = np.linspace(0.0, 2.0 * np.pi, n_seg + 1)
    circles = []
    for lat in np.linspace(-np.pi / 2, np.pi / 2, n_lat + 2)[1:-1]:
        circles.append(
            np.stack([r * np.cos(lat) * np.cos(t), r * np.cos(lat) * np.sin(t), np.full_like(t, r * np.sin(lat))], -1)
        )
    for lon in np.arange(n_lon) * np.pi / n_lon:
        circles.append(np.stack([r * np.cos(t) * np.cos(lon), r * np.cos(t) * np.sin(lon), r * np.sin(t)], -1))
    return np.concatenate([np.stack([c[:-1], c[1:]], axis=1) for c in circles])


def rings(centers, normals, radius: float, n_seg: int = 32) -> np.ndarray:
    """Circles of ``radius`` around ``centers`` (K, 3) in the planes with the
    given ``normals`` (K, 3) (the curve's tangents), as line segments
    (K * n_seg, 2, 3), ring k's segments first."""
    c = np.atleast_2d(np.asarray(centers, dtype=float))
    n = np.atleast_2d(np.asarray(normals, dtype=float))
    if c.shape[-1] != 3 or n.shape != c.shape:
        raise ValueError(f"centers and normals must both have shape (K, 3); got {c.shape} and {n.shape}")
    out = np.empty((len(c), n_seg, 2, 3))
    t = 2.0 * np.pi * np.arange(n_seg + 1) / n_seg
    for k in range(len(c)):
        nk = n[k] / np.linalg.norm(n[k])
        u = _unit_perpendicular(nk)
        v = np.cross(nk, u)
        pts = c[k] + float(radius) * (np.cos(t)[:, None] * u + np.sin(t)[:, None] * v)
        out[k, :, 0] = pts[:-1]
        out[k, :, 1] = pts[1:]
    return out.reshape(-1, 2, 3)


def tip_error(tick) -> float:
    """Distance between the estimated and the true tip of a tick, m."""
    return float(np.linalg.norm(np.asarray(tick.tip_est) - np.asarray(tick.tip_true)))


def repulsion_point(tick, d: float = DEFAULT_D) -> np.ndarray:
    """Where the repulsive velocity of a tick's plan acts: the estimated
    backbone point at the plan's ``active_xi`` (the estimated tip if none)."""
    xi = tick.plan.active_xi
    if xi is None:
        return np.asarray(tick.tip_est, dtype=float).copy()
    return kinematics.position(tick.q_est, float(xi), d)


def colliding_obstacles(tick, robot) -> np.ndarray:
    """Which of a tick's obstacles overlap the true body, (M,) bool."""
    return np.asarray(tick.obstacle_clearances, dtype=float) < 0.0


def flatten_alpha(image, background=(255, 255, 255)) -> np.ndarray:
    """An RGB uint8 image: an RGBA one composited over ``background`` (a
    browser's render has a transparent background); RGB passes through."""
    im = np.asarray(image)
    if im.ndim != 3 or im.shape[-1] not in (3, 4):
        raise ValueError(f"image must have shape (H, W, 3) or (H, W, 4); got {im.shape}")
    if im.shape[-1] == 3:
        return im.astype(np.uint8, copy=False)
    a = im[..., 3:4].astype(float) / 255.0
    out = im[..., :3].astype(float) * a + np.asarray(background, dtype=float) * (1.0 - a)
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)
