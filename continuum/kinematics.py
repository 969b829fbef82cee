"""Constant-curvature kinematics of one tendon-driven segment (eq. 1-7, 18-21).

Conventions: SI units; the base at the origin, the
backbone leaving it along +z; tendon i at angle 90 deg + (i-1)*120 deg around
the backbone at radius ``d``. Under this convention eq. (3) holds (with atan2)
and the bending direction phi points toward the shortest tendon.

Why not evaluate eq. (2), (3), (19), (20) as printed: they divide by zero at
the straight pose l1 = l2 = l3, which is where a real arm starts, although the
tendon-to-point map p(q) itself is smooth and full rank there. Everything here
is computed in the smooth coordinates

    a = kappa * s * cos(phi) = xi (l2 - l3) / (sqrt(3) d)
    b = kappa * s * sin(phi) = xi (l2 + l3 - 2 l1) / (3 d)
    s = xi (l1 + l2 + l3) / 3                                   (eq. 4)

which are *linear* in q. With theta^2 = a^2 + b^2 (the bending angle kappa*s
squared) the position of eq. (1)/(5) is

    p = (a s f1(theta^2), b s f1(theta^2), s f2(theta^2)),
    f1(t) = (1 - cos sqrt t) / t,   f2(t) = sin(sqrt t) / sqrt t,

and both f's are entire functions of t (series below a small threshold), so
p, its Jacobian and the frames are exact and finite at and near straight.

Several segments. q (..., 3N) holds each segment's own three tendon lengths,
base segment first; d is one float (every segment) or a sequence of N. Segment
k's base frame is the twist-free end frame of segment k-1 (``transform(...,
twist_free=True)``: Rz(phi) Ry(kappa s) Rz(-phi) and the end point), and inside
its own frame each segment is the single segment above. Tendon lengths are
local to their segment: a tendon of segment 2 is not lengthened by the bending
of segment 1 (a modelling choice; routing coupling is not modelled). xi runs
over [0, N]: segment k = min(floor(xi), N - 1) at local parameter xi - k, so xi
= N is the tip and integer xi are the junctions. The twist-free end rotation
is exp([r]x) with the rotation vector r = (-b, a, 0), linear in q, which gives
the Jacobian of every point in closed form (:func:`jacobian`).

Shapes: q is (..., 3N) (typically (3N,) or (B, 3N)); xi is a float or (K,).
Outputs carry the leading axes of q, then K (when xi is an array), then the
point/matrix axes: position(q(B,3N), xi(K,)) is (B, K, 3) and
jacobian(q(B,3N), xi(K,)) is (B, K, 3, 3N). With N = 1 every function gives
exactly the single-segment results.
"""

from __future__ import annotations

import functools
import math
from typing import Tuple

import numpy as np

from .params import DEFAULT_D

__all__ = [
    "TENDON_ANGLES",
    "config_from_tendons",
    "tendons_from_config",
    "position",
    "tangent",
    "transform",
    "jacobian",
    "observability",
    "bend_coordinates",
    "segment_count",
    "segment_ends",
    "locate",
    "MAX_SEGMENTS",
]

#: Most segments a q may hold (three tendon lengths each).
MAX_SEGMENTS = 8

#: Angle of each tendon around the backbone, rad (90 deg + (i-1)*120 deg).
TENDON_ANGLES = np.deg2rad([90.0, 210.0, 330.0])

_SQRT3 = math.sqrt(3.0)
# Below this theta^2 the f's and their derivatives use their Taylor series:
# the closed forms lose digits to cancellation there (g1 loses ~eps/theta^4).
_SERIES_T = 0.05


# --------------------------------------------------------------------------
# input checks


def _as_q(q) -> np.ndarray:
    """One segment's tendon lengths, (..., 3)."""
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 3:
        raise ValueError(f"q must have shape (3,) or (B, 3) (tendon lengths l1, l2, l3); got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"q must be finite; got {q}")
    return q


def _as_q_segments(q) -> np.ndarray:
    """Tendon lengths of N segments, (..., 3N), base segment first."""
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] % 3 != 0 or not (3 <= q.shape[-1] <= 3 * MAX_SEGMENTS):
        raise ValueError(
            f"q must have shape (3,) or (B, 3) for one segment, (3N,) or (B, 3N) for N <= {MAX_SEGMENTS} "
            f"segments (three tendon lengths each, base segment first); got shape {q.shape}"
        )
    if not np.all(np.isfinite(q)):
        raise ValueError(f"q must be finite; got {q}")
    return q


def _as_xi(xi, n: int = 1) -> np.ndarray:
    xi = np.asarray(xi, dtype=float)
    if xi.ndim > 1:
        raise ValueError(f"xi must be a float or a 1-D array (K,); got shape {xi.shape}")
    # min/max are NaN for a NaN entry, and NaN fails both comparisons
    if xi.size and not (xi.min() >= 0.0 and xi.max() <= float(n)):
        if n == 1:
            raise ValueError(f"xi must lie in [0, 1] (0 = base, 1 = tip); got {xi}")
        raise ValueError(f"xi must lie in [0, {n}] (0 = base, {n} = tip of {n} segments); got {xi}")
    return xi


def _as_d(d) -> float:
    if np.ndim(d) == 1 and len(d) == 1:
        d = d[0]
    try:
        d = float(d)
    except (TypeError, ValueError):
        raise ValueError(f"d (tendon offset) must be a finite positive number of metres; got {d!r}") from None
    if not (math.isfinite(d) and d > 0.0):
        raise ValueError(f"d (tendon offset) must be a finite positive number of metres; got {d}")
    return d


def _as_ds(d, n: int) -> np.ndarray:
    """The tendon offset of each of n segments, (n,): d is one float or n of them
    (read-only when d is a tuple: those are remembered, as a scenario's are)."""
    if isinstance(d, tuple) and all(type(v) is float for v in d):
        return _checked_ds_tuple(d, n)
    return _checked_ds(d, n)


@functools.lru_cache(maxsize=64)
def _checked_ds_tuple(d: Tuple[float, ...], n: int) -> np.ndarray:
    ds = _checked_ds(d, n)
    ds.flags.writeable = False
    return ds


def _checked_ds(d, n: int) -> np.ndarray:
    if np.ndim(d) == 0:
        return np.full(n, _as_d(d))
    try:
        ds = np.asarray(d, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"d (tendon offsets) must be a float or {n} positive numbers of metres; got {d!r}") from None
    if ds.shape != (n,):
        raise ValueError(f"d must be one float or one per segment ({n}); got shape {ds.shape}")
    if not np.all(np.isfinite(ds) & (ds > 0.0)):
        raise ValueError(f"d (tendon offsets) must be finite positive numbers of metres; got {ds}")
    return ds


def segment_count(q) -> int:
    """N, the number of segments whose tendon lengths q (..., 3N) holds."""
    return _as_q_segments(q).shape[-1] // 3


def segment_ends(n: int) -> Tuple[float, ...]:
    """The xi of every segment's end, (1.0, 2.0, ..., n): the default trackers."""
    return tuple(float(k) for k in range(1, int(n) + 1))


def locate(xi, n: int):
    """Segment index k = min(floor(xi), n - 1) and local parameter xi - k of
    each backbone parameter xi in [0, n]; arrays of the shape of xi."""
    return _segment_and_local(_as_xi(xi, n), n)


def _segment_and_local(xi, n: int):
    """:func:`locate` of an already checked xi array."""
    k = np.minimum(np.floor(xi), n - 1).astype(int)
    return k, xi - k


# --------------------------------------------------------------------------
# the smooth scalar functions of theta^2


def _series(t, derivatives: bool):
    """Taylor series in t = theta^2 of f1, f2 (and f1', f2')."""
    f1 = 0.5 + t * (-1.0 / 24.0 + t * (1.0 / 720.0 + t * (-1.0 / 40320.0 + t / 3628800.0)))
    f2 = 1.0 + t * (-1.0 / 6.0 + t * (1.0 / 120.0 + t * (-1.0 / 5040.0 + t / 362880.0)))
    if not derivatives:
        return f1, f2
    g1 = -1.0 / 24.0 + t * (2.0 / 720.0 + t * (-3.0 / 40320.0 + t * (4.0 / 3628800.0 - t * 5.0 / 479001600.0)))
    g2 = -1.0 / 6.0 + t * (2.0 / 120.0 + t * (-3.0 / 5040.0 + t * (4.0 / 362880.0 - t * 5.0 / 39916800.0)))
    return f1, f2, g1, g2


def _closed(t, derivatives: bool):
    """Closed forms (t > 0): f1 = (1 - cos th)/t, f2 = sin th / th,
    f1' = (th sin th - 2 (1 - cos th)) / (2 t^2), f2' = (th cos th - sin th) / (2 t th)."""
    r = np.sqrt(t)
    c, sn = np.cos(r), np.sin(r)
    f1 = (1.0 - c) / t
    f2 = sn / r
    if not derivatives:
        return f1, f2
    return f1, f2, (r * sn - 2.0 * (1.0 - c)) / (2.0 * t * t), (r * c - sn) / (2.0 * t * r)


def _fs(t, derivatives: bool = False):
    """f1(t) = (1 - cos sqrt t)/t, f2(t) = sin(sqrt t)/sqrt t (entire in t) and,
    with ``derivatives``, f1' and f2' (d/dt); the series below _SERIES_T,
    where the closed forms lose digits to cancellation."""
    t = np.asarray(t, dtype=float)
    small = t < _SERIES_T
    if small.all():
        return _series(t, derivatives)
    if not small.any():
        return _closed(t, derivatives)
    ser = _series(np.where(small, t, 0.0), derivatives)
    clo = _closed(np.where(small, 1.0, t), derivatives)
    return tuple(np.where(small, a, b) for a, b in zip(ser, clo, strict=True))


def _scalar_fs(t: float):
    """f1, f2, f1', f2' of theta^2 = t for one float (the hot path: math, not numpy)."""
    if t < _SERIES_T:
        f1 = 0.5 + t * (-1.0 / 24.0 + t * (1.0 / 720.0 + t * (-1.0 / 40320.0 + t / 3628800.0)))
        f2 = 1.0 + t * (-1.0 / 6.0 + t * (1.0 / 120.0 + t * (-1.0 / 5040.0 + t / 362880.0)))
        g1 = -1.0 / 24.0 + t * (2.0 / 720.0 + t * (-3.0 / 40320.0 + t * (4.0 / 3628800.0 - t * 5.0 / 479001600.0)))
        g2 = -1.0 / 6.0 + t * (2.0 / 120.0 + t * (-3.0 / 5040.0 + t * (4.0 / 362880.0 - t * 5.0 / 39916800.0)))
        return f1, f2, g1, g2
    r = math.sqrt(t)
    c, s = math.cos(r), math.sin(r)
    return (1.0 - c) / t, s / r, (r * s - 2.0 * (1.0 - c)) / (2.0 * t * t), (r * c - s) / (2.0 * t * r)


def _scalar_args(q, xi, d):
    """(l1, l2, l3, xi, d) as floats when q is one configuration and xi one
    float, else None (the vectorised path handles it, with its checks)."""
    if isinstance(xi, (float, int)) and isinstance(q, np.ndarray) and q.shape == (3,) and q.dtype == np.float64:
        l1, l2, l3 = q.tolist()
    elif isinstance(xi, (float, int)) and isinstance(q, (list, tuple)) and len(q) == 3:
        try:
            l1, l2, l3 = (float(v) for v in q)
        except (TypeError, ValueError):
            return None
    else:
        return None
    xi = float(xi)
    if isinstance(d, (tuple, list, np.ndarray)):
        if np.ndim(d) != 1 or len(d) != 1:
            return None
        d = d[0]
    try:
        d = float(d)
    except (TypeError, ValueError):
        return None  # the vectorised path raises the error
    if not (math.isfinite(l1) and math.isfinite(l2) and math.isfinite(l3)):
        return None  # the vectorised path raises the error
    if not (0.0 <= xi <= 1.0) or not (math.isfinite(d) and d > 0.0):
        return None
    return l1, l2, l3, xi, d


# --------------------------------------------------------------------------
# configuration space (eq. 2-4)


def config_from_tendons(q, d=DEFAULT_D):
    """Eq. (2)-(4) at xi = 1: tendon lengths -> (kappa, phi, ell).

    kappa = 2 sqrt(l1^2 + l2^2 + l3^2 - l1 l2 - l2 l3 - l1 l3) / (d (l1 + l2 + l3))   (2)
    phi   = atan2(sqrt(3) (l2 + l3 - 2 l1), 3 (l2 - l3))                            (3)
    ell   = (l1 + l2 + l3) / 3                                                      (4)

    The radicand of (2) is evaluated as 0.5 ((l1-l2)^2 + (l2-l3)^2 + (l3-l1)^2),
    which is the same number without the catastrophic cancellation near
    straight. At the straight pose kappa = 0 and phi is undefined; it is
    returned as 0 (atan2(0, 0)).
    """
    q = _as_q(q)
    d = _as_d(d)
    l1, l2, l3 = q[..., 0], q[..., 1], q[..., 2]
    total = l1 + l2 + l3
    radicand = 0.5 * ((l1 - l2) ** 2 + (l2 - l3) ** 2 + (l3 - l1) ** 2)
    kappa = 2.0 * np.sqrt(radicand) / (d * total)
    phi = np.arctan2(_SQRT3 * (l2 + l3 - 2.0 * l1), 3.0 * (l2 - l3))
    ell = total / 3.0
    return kappa, phi, ell


def tendons_from_config(kappa, phi, ell, d=DEFAULT_D):
    """Inverse of :func:`config_from_tendons`: l_i = ell (1 - kappa d cos(theta_i - phi)).

    Arguments broadcast; the result has their broadcast shape plus a last
    axis of 3.
    """
    d = _as_d(d)
    kappa, phi, ell = (np.asarray(v, dtype=float) for v in (kappa, phi, ell))
    for name, v in (("kappa", kappa), ("phi", phi), ("ell", ell)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite; got {v}")
    ang = TENDON_ANGLES
    return ell[..., None] * (1.0 - kappa[..., None] * d * np.cos(ang - phi[..., None]))


def bend_coordinates(q, xi=1.0, d=DEFAULT_D):
    """The smooth coordinates (a, b, s) = (kappa s cos phi, kappa s sin phi, s).

    All three are linear in q (see the module docstring); shapes as for
    :func:`position` without the last axis.
    """
    q = _as_q(q)
    xi = _as_xi(xi)
    d = _as_d(d)
    return _bend(q, xi, d)


def _bend(q, xi, d):
    l1, l2, l3 = q[..., 0], q[..., 1], q[..., 2]
    a1 = (l2 - l3) / (_SQRT3 * d)
    b1 = (l2 + l3 - 2.0 * l1) / (3.0 * d)
    s1 = (l1 + l2 + l3) / 3.0
    if xi.ndim == 1:
        a1, b1, s1 = a1[..., None], b1[..., None], s1[..., None]
    return a1 * xi, b1 * xi, s1 * xi


# --------------------------------------------------------------------------
# one segment in its own frame, from its bend coordinates (a, b, s)


def _position_from_bend(a, b, s):
    """Eq. (1)/(5), position part, in the smooth form of the module docstring."""
    f1, f2 = _fs(a * a + b * b)
    sf1 = s * f1
    return np.stack([a * sf1, b * sf1, s * f2], axis=-1)


def _tangent_from_bend(a, b):
    """Third column of eq. (1)'s rotation: (cos phi sin theta, sin phi sin theta, cos theta)."""
    t = a * a + b * b
    f1, f2 = _fs(t)
    return np.stack([a * f2, b * f2, 1.0 - t * f1], axis=-1)


def _frame_from_bend(a, b, s, twist_free: bool):
    """Eq. (1)/(5): the 4x4 frame of one segment's point, (..., 4, 4)."""
    t = a * a + b * b
    f1, f2 = _fs(t)
    sin_th = np.sqrt(t) * f2
    cos_th = 1.0 - t * f1
    T = np.zeros(a.shape + (4, 4))
    if twist_free:
        T[..., 0, 0] = 1.0 - a * a * f1
        T[..., 0, 1] = -a * b * f1
        T[..., 1, 0] = -a * b * f1
        T[..., 1, 1] = 1.0 - b * b * f1
        T[..., 2, 0] = -a * f2
        T[..., 2, 1] = -b * f2
    else:
        phi = np.arctan2(b, a)
        c_phi, s_phi = np.cos(phi), np.sin(phi)
        T[..., 0, 0] = c_phi * cos_th
        T[..., 0, 1] = -s_phi
        T[..., 1, 0] = s_phi * cos_th
        T[..., 1, 1] = c_phi
        T[..., 2, 0] = -sin_th
        T[..., 2, 1] = 0.0
    T[..., 0, 2] = a * f2
    T[..., 1, 2] = b * f2
    T[..., 2, 2] = cos_th
    T[..., 0, 3] = a * s * f1
    T[..., 1, 3] = b * s * f1
    T[..., 2, 3] = s * f2
    T[..., 3, 3] = 1.0
    return T


def _bend_matrix(d):
    """M = d(a, b, s)/dq at xi = 1 for tendon offset(s) d: (3, 3), or (..., 3, 3) for an array d."""
    d = np.asarray(d, dtype=float)
    M = np.empty(d.shape + (3, 3))
    M[..., 0, 0] = 0.0
    M[..., 0, 1] = 1.0 / (_SQRT3 * d)
    M[..., 0, 2] = -1.0 / (_SQRT3 * d)
    M[..., 1, 0] = -2.0 / (3.0 * d)
    M[..., 1, 1] = 1.0 / (3.0 * d)
    M[..., 1, 2] = 1.0 / (3.0 * d)
    M[..., 2, :] = 1.0 / 3.0
    return M


def _position_derivative(a, b, s):
    """dp/d(a, b, s), (..., 3, 3) (see :func:`jacobian`)."""
    f1, f2, g1, g2 = _fs(a * a + b * b, derivatives=True)
    D = np.empty(a.shape + (3, 3))
    D[..., 0, 0] = s * f1 + 2.0 * a * a * s * g1
    D[..., 0, 1] = 2.0 * a * b * s * g1
    D[..., 0, 2] = a * f1
    D[..., 1, 0] = D[..., 0, 1]
    D[..., 1, 1] = s * f1 + 2.0 * b * b * s * g1
    D[..., 1, 2] = b * f1
    D[..., 2, 0] = 2.0 * a * s * g2
    D[..., 2, 1] = 2.0 * b * s * g2
    D[..., 2, 2] = f2
    return D


def _f3(t):
    """f3(t) = (theta - sin theta) / theta^3 = (1 - f2(t)) / t, entire in t = theta^2."""
    t = np.asarray(t, dtype=float)
    small = t < _SERIES_T
    series = 1.0 / 6.0 + t * (-1.0 / 120.0 + t * (1.0 / 5040.0 + t * (-1.0 / 362880.0 + t / 39916800.0)))
    safe_t = np.where(small, 1.0, t)
    r = np.sqrt(safe_t)
    closed = (r - np.sin(r)) / (safe_t * r)
    return np.where(small, series, closed)


def _skew(v):
    """[v]x, (..., 3, 3)."""
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2] = -v[..., 2], v[..., 1]
    S[..., 1, 0], S[..., 1, 2] = v[..., 2], -v[..., 0]
    S[..., 2, 0], S[..., 2, 1] = -v[..., 1], v[..., 0]
    return S


def _end_angular_jacobian(a, b, M):
    """d omega / dq of a segment's twist-free end frame, (..., 3, 3).

    The end rotation is exp([r]x) with r = (-b, a, 0) (rotation by theta about
    (-sin phi, cos phi, 0)), so its angular velocity is omega = J_l(r) dr/dq with
    SO(3)'s left Jacobian J_l(r) = I + f1 [r]x + f3 [r]x^2 and dr/dq the rows
    (-db/dq, da/dq, 0) of the constant M."""
    t = a * a + b * b
    f1, _ = _fs(t)
    r = np.stack([-b, a, np.zeros_like(a)], axis=-1)
    S = _skew(r)
    J_l = np.eye(3) + f1[..., None, None] * S + _f3(t)[..., None, None] * (S @ S)
    dr = np.zeros(M.shape)
    dr[..., 0, :] = -M[..., 1, :]
    dr[..., 1, :] = M[..., 0, :]
    return J_l @ dr


# --------------------------------------------------------------------------
# several segments: compose the twist-free end frames


def _split(q):
    """q (..., 3N) -> (..., N, 3)."""
    return q.reshape(q.shape[:-1] + (q.shape[-1] // 3, 3))


def _local_bend(qs, ds, k, u):
    """(a, b, s) of each point (segment k[j], local parameter u[j]); (..., K) each."""
    qk = qs[..., k, :]  # (..., K, 3)
    l1, l2, l3 = qk[..., 0], qk[..., 1], qk[..., 2]
    dk = ds[k]
    return u * (l2 - l3) / (_SQRT3 * dk), u * (l2 + l3 - 2.0 * l1) / (3.0 * dk), u * (l1 + l2 + l3) / 3.0


def _base_frames(qs, ds):
    """Rotation R (..., N+1, 3, 3) and origin o (..., N+1, 3) of each segment's
    base frame in the arm's base frame; entry N is the tip's (twist-free) frame.

    For one configuration the frames are remembered (a planner and the filter
    ask for points of the same estimate many times a tick); the cached arrays
    are read-only."""
    if qs.ndim == 2:
        return _base_frames_of_one(qs.tobytes(), ds.tobytes())
    return _compose_base_frames(qs, ds)


@functools.lru_cache(maxsize=64)
def _base_frames_of_one(q_bytes: bytes, ds_bytes: bytes):
    """:func:`_compose_base_frames` of one configuration, keyed by its exact bytes."""
    ds = np.frombuffer(ds_bytes, dtype=float)
    qs = np.frombuffer(q_bytes, dtype=float).reshape(ds.size, 3)
    R, o = _compose_base_frames(qs, ds)
    R.flags.writeable = False
    o.flags.writeable = False
    return R, o


def _compose_base_frames(qs, ds):
    """The product of the twist-free end frames, segment after segment (see :func:`_base_frames`)."""
    n = qs.shape[-2]
    ones = np.ones(n)
    a, b, s = _local_bend(qs, ds, np.arange(n), ones)  # (..., N) at each segment's end
    T_end = _frame_from_bend(a, b, s, twist_free=True)  # (..., N, 4, 4)
    R = np.empty(qs.shape[:-2] + (n + 1, 3, 3))
    o = np.empty(qs.shape[:-2] + (n + 1, 3))
    R[..., 0, :, :] = np.eye(3)
    o[..., 0, :] = 0.0
    for k in range(n):
        R[..., k + 1, :, :] = R[..., k, :, :] @ T_end[..., k, :3, :3]
        o[..., k + 1, :] = o[..., k, :] + np.einsum("...ij,...j->...i", R[..., k, :, :], T_end[..., k, :3, 3])
    return R, o


def _segments_args(q, xi, d):
    """Checked (q (..., 3N), xi (K,) or (), ds (N,), N) for the N-segment path."""
    q = _as_q_segments(q)
    n = q.shape[-1] // 3
    return q, _as_xi(xi, n), _as_ds(d, n), n


def _points_on_segments(q, xi, ds, n):
    """Everything the N-segment functions share: base frames and each point's
    segment, local bend coordinates; xi as a 1-D array."""
    qs = _split(q)
    xi1 = np.atleast_1d(xi)
    k, u = _segment_and_local(xi1, n)  # xi was checked by _segments_args
    R, o = _base_frames(qs, ds)
    a, b, s = _local_bend(qs, ds, k, u)
    return qs, xi1, k, u, R, o, (a, b, s)


def _squeeze_point_axis(x, xi, tail: int):
    """Drop the point axis K (before ``tail`` trailing axes) when xi was a float."""
    return x if np.ndim(xi) == 1 else x.reshape(x.shape[: x.ndim - tail - 1] + x.shape[x.ndim - tail :])


def _rotate(R, v):
    return np.einsum("...ij,...j->...i", R, v)


# --------------------------------------------------------------------------
# task space (eq. 1, 5, 6)


def position(q, xi=1.0, d=DEFAULT_D):
    """Eq. (1)/(5), position part: the backbone point p(q, xi) in the base frame.

    p = (cos phi (1 - cos kappa s) / kappa, sin phi (1 - cos kappa s) / kappa, sin(kappa s) / kappa)
    with s = xi * ell, computed in the smooth form of the module docstring.
    For N segments, p = o_k + R_k p_k(q_k, xi - k) with (R_k, o_k) segment k's
    base frame.
    """
    args = _scalar_args(q, xi, d)
    if args is not None:
        l1, l2, l3, xi, d = args
        a = xi * (l2 - l3) / (_SQRT3 * d)
        b = xi * (l2 + l3 - 2.0 * l1) / (3.0 * d)
        s = xi * (l1 + l2 + l3) / 3.0
        f1, f2, _, _ = _scalar_fs(a * a + b * b)
        return np.array([a * s * f1, b * s * f1, s * f2])
    q, xi, ds, n = _segments_args(q, xi, d)
    if n == 1:
        return _position_from_bend(*_bend(q, xi, float(ds[0])))
    _, _, k, _, R, o, bend = _points_on_segments(q, xi, ds, n)
    p = o[..., k, :] + _rotate(R[..., k, :, :], _position_from_bend(*bend))
    return _squeeze_point_axis(p, xi, 1)


def tangent(q, xi=1.0, d=DEFAULT_D):
    """Unit tangent of the backbone at xi (third column of eq. (1)'s rotation):
    (cos phi sin kappa s, sin phi sin kappa s, cos kappa s). dp/dxi = ell * tangent
    (ell of the segment xi lies on). Continuous across the junctions."""
    q, xi, ds, n = _segments_args(q, xi, d)
    if n == 1:
        a, b, _ = _bend(q, xi, float(ds[0]))
        return _tangent_from_bend(a, b)
    _, _, k, _, R, _, (a, b, _) = _points_on_segments(q, xi, ds, n)
    return _squeeze_point_axis(_rotate(R[..., k, :, :], _tangent_from_bend(a, b)), xi, 1)


def transform(q, xi=1.0, d=DEFAULT_D, twist_free=False):
    """Eq. (1)/(5): the 4x4 homogeneous frame of the backbone point at xi.

    With ``twist_free=False`` (default) the rotation is eq. (1) as printed,
    R = Rz(phi) Ry(kappa s), with the phi of the segment the point lies on.
    Its x and y axes turn with phi, which is undefined at the straight pose
    (taken as 0 there), so they jump as the arm passes through straight; its
    z axis (the tangent) and the position are smooth.

    With ``twist_free=True`` the rotation is Rz(phi) Ry(kappa s) Rz(-phi),
    the frame a torsion-free segment carries (its discs do not twist). It is
    smooth everywhere and equals eq. (1)'s up to a turn of -phi about the
    tangent. Segments compose these frames: a point of segment k has the frame
    T_end(segment 0) @ ... @ T_end(segment k-1) @ T(segment k, xi - k).
    """
    q, xi, ds, n = _segments_args(q, xi, d)
    if n == 1:
        a, b, s = _bend(q, xi, float(ds[0]))
        return _frame_from_bend(a, b, s, twist_free)
    _, _, k, _, R, o, (a, b, s) = _points_on_segments(q, xi, ds, n)
    T_local = _frame_from_bend(a, b, s, twist_free)
    T = np.zeros(T_local.shape)
    T[..., :3, :3] = R[..., k, :, :] @ T_local[..., :3, :3]
    T[..., :3, 3] = o[..., k, :] + _rotate(R[..., k, :, :], T_local[..., :3, 3])
    T[..., 3, 3] = 1.0
    return _squeeze_point_axis(T, xi, 2)


def jacobian(q, xi=1.0, d=DEFAULT_D):
    """Eq. (6): J(q, xi) = dp(q, xi)/dq, analytic, shape (..., 3, 3N).

    Eq. (18) writes J as the chain J_k J_q through (kappa, phi, s), whose
    factors (19)-(20) are singular at straight although J is not. Here the
    chain goes through the smooth coordinates (a, b, s), whose derivative
    with respect to q is a constant matrix M(xi):

        da/dq = xi / (sqrt(3) d) [0, 1, -1]
        db/dq = xi / (3 d)       [-2, 1, 1]
        ds/dq = xi / 3           [1, 1, 1]

    and dp/d(a, b, s), with f' = df/d(theta^2), is

        [[s f1 + 2 a^2 s f1',  2 a b s f1',         a f1],
         [2 a b s f1',         s f1 + 2 b^2 s f1',  b f1],
         [2 a s f2',           2 b s f2',           f2  ]].

    For a point p of segment k of N: its own columns are R_k J_k(q_k, xi - k);
    the columns of a segment j < k are R_j J_j(q_j, 1) + (R_j w_c) x (p - o_(j+1)),
    the end point's motion plus the rotation of everything above it, with w_c
    the angular-velocity column of segment j's end frame
    (:func:`_end_angular_jacobian`); the columns of segments above k are zero.
    """
    args = _scalar_args(q, xi, d)
    if args is not None:
        return _jacobian_scalar(*args)
    q, xi, ds, n = _segments_args(q, xi, d)
    if n == 1:
        D = _position_derivative(*_bend(q, xi, float(ds[0])))
        M = _bend_matrix(float(ds[0]))
        # M scales with xi: dp/dq = D(xi) @ (xi * M)
        return (D * xi[..., None, None]) @ M if xi.ndim == 1 else (D * float(xi)) @ M
    qs, xi1, k, u, R, o, bend = _points_on_segments(q, xi, ds, n)
    M = _bend_matrix(ds)  # (N, 3, 3)
    p = o[..., k, :] + _rotate(R[..., k, :, :], _position_from_bend(*bend))  # (..., K, 3)
    J = np.zeros(p.shape[:-1] + (3, 3 * n))
    own = R[..., k, :, :] @ (_position_derivative(*bend) * u[:, None, None]) @ M[k]  # (..., K, 3, 3)
    moves, omega = _end_motions(qs, ds, R)  # (..., N, 3, 3) each
    for j in range(n):
        on_j = k == j
        J[..., on_j, :, 3 * j : 3 * j + 3] = own[..., on_j, :, :]
        above = k > j
        if not above.any():
            continue
        lever = p[..., above, :] - o[..., j + 1 : j + 2, :]  # (..., K_above, 3)
        # column c gets w_c x lever = -[lever]x w_c
        J[..., above, :, 3 * j : 3 * j + 3] = moves[..., j : j + 1, :, :] - _skew(lever) @ omega[..., j : j + 1, :, :]
    return _squeeze_point_axis(J, xi, 2)


def _end_motions(qs, ds, R):
    """How each segment's end frame moves with that segment's tendons, in the
    arm's base frame: the end point's velocity columns R_j J_j(q_j, 1) and the
    angular-velocity columns R_j w (:func:`_end_angular_jacobian`), (..., N, 3, 3)
    each; remembered for one configuration, like :func:`_base_frames`."""
    if qs.ndim == 2:
        return _end_motions_of_one(qs.tobytes(), ds.tobytes())
    return _compute_end_motions(qs, ds, R)


@functools.lru_cache(maxsize=64)
def _end_motions_of_one(q_bytes: bytes, ds_bytes: bytes):
    ds = np.frombuffer(ds_bytes, dtype=float)
    qs = np.frombuffer(q_bytes, dtype=float).reshape(ds.size, 3)
    moves, omega = _compute_end_motions(qs, ds, _base_frames_of_one(q_bytes, ds_bytes)[0])
    moves.flags.writeable = False
    omega.flags.writeable = False
    return moves, omega


def _compute_end_motions(qs, ds, R):
    n = qs.shape[-2]
    a, b, s = _local_bend(qs, ds, np.arange(n), np.ones(n))  # (..., N) at each segment's end
    M = _bend_matrix(ds)  # (N, 3, 3)
    R_j = R[..., :n, :, :]
    return R_j @ _position_derivative(a, b, s) @ M, R_j @ _end_angular_jacobian(a, b, M)


def _jacobian_scalar(l1, l2, l3, xi, d):
    """:func:`jacobian` for one configuration and one xi, in plain floats."""
    a = xi * (l2 - l3) / (_SQRT3 * d)
    b = xi * (l2 + l3 - 2.0 * l1) / (3.0 * d)
    s = xi * (l1 + l2 + l3) / 3.0
    f1, f2, g1, g2 = _scalar_fs(a * a + b * b)
    dxa, dxb, dxs = s * f1 + 2.0 * a * a * s * g1, 2.0 * a * b * s * g1, a * f1
    dya, dyb, dys = dxb, s * f1 + 2.0 * b * b * s * g1, b * f1
    dza, dzb, dzs = 2.0 * a * s * g2, 2.0 * b * s * g2, f2
    ka = xi / (_SQRT3 * d)
    kb = xi / (3.0 * d)
    ks = xi / 3.0
    # rows of D times the columns of xi * M
    return np.array(
        [
            [-2.0 * kb * dxb + ks * dxs, ka * dxa + kb * dxb + ks * dxs, -ka * dxa + kb * dxb + ks * dxs],
            [-2.0 * kb * dyb + ks * dys, ka * dya + kb * dyb + ks * dys, -ka * dya + kb * dyb + ks * dys],
            [-2.0 * kb * dzb + ks * dzs, ka * dza + kb * dzb + ks * dzs, -ka * dza + kb * dzb + ks * dzs],
        ]
    )


def observability(q, d=DEFAULT_D, sensors=None):
    """Eq. (21): O = [H; H; H] with H the stacked Jacobians of the tracked
    points, its rank and cond(H).

    ``sensors`` are the xi of the tracked points (default: every segment's
    end, so the tip alone for one segment). F = I (eq. 16), so O stacks H
    three times and rank(O) = rank(H). H is (3M, 3N) for M sensors and N
    segments; returns (O, rank, cond) with O (..., 9M, 3N). cond is inf when
    H has fewer rows than columns (too few sensors) or is singular.
    A tip-only tracker on two segments has rank 3 of 6: the filter cannot
    tell the segments' bends apart.

    Unlike Proposition 1, the straight pose is observable: the chain factors
    (19)-(20) are singular there but their product dp/dq is not
    (cond about 5.3 at q = (0.1, 0.1, 0.1) m).
    """
    q = _as_q_segments(q)
    n = q.shape[-1] // 3
    xi = np.asarray(segment_ends(n) if sensors is None else sensors, dtype=float).reshape(-1)
    if xi.size == 0:
        raise ValueError("sensors must name at least one tracked xi")
    Js = jacobian(q, xi, d)  # (..., M, 3, 3N)
    H = Js.reshape(Js.shape[:-3] + (3 * xi.size, 3 * n))
    O = np.concatenate([H, H, H], axis=-2)  # noqa: E741 (the paper's symbol)
    sv = np.linalg.svd(H, compute_uv=False)
    tol = sv[..., :1] * max(H.shape[-2:]) * np.finfo(float).eps
    rank = np.sum(sv > tol, axis=-1)
    with np.errstate(divide="ignore"):
        cond = sv[..., 0] / sv[..., -1] if H.shape[-2] >= H.shape[-1] else np.full(sv.shape[:-1], np.inf)
    if np.ndim(rank) == 0:
        return O, int(rank), float(cond)
    return O, rank, cond
