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

Shapes: q is (..., 3) (typically (3,) or (B, 3)); xi is a float or (N,).
Outputs carry the leading axes of q, then N (when xi is an array), then the
point/matrix axes: position(q(B,3), xi(N,)) is (B, N, 3).
"""

from __future__ import annotations

import math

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
]

#: Angle of each tendon around the backbone, rad (90 deg + (i-1)*120 deg).
TENDON_ANGLES = np.deg2rad([90.0, 210.0, 330.0])

_SQRT3 = math.sqrt(3.0)
# Below this theta^2 the f's and their derivatives use their Taylor series:
# the closed forms lose digits to cancellation there (g1 loses ~eps/theta^4).
_SERIES_T = 0.05


# --------------------------------------------------------------------------
# input checks


def _as_q(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim < 1 or q.shape[-1] != 3:
        raise ValueError(f"q must have shape (3,) or (B, 3) (tendon lengths l1, l2, l3); got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise ValueError(f"q must be finite; got {q}")
    return q


def _as_xi(xi) -> np.ndarray:
    xi = np.asarray(xi, dtype=float)
    if xi.ndim > 1:
        raise ValueError(f"xi must be a float or a 1-D array (N,); got shape {xi.shape}")
    # min/max are NaN for a NaN entry, and NaN fails both comparisons
    if xi.size and not (xi.min() >= 0.0 and xi.max() <= 1.0):
        raise ValueError(f"xi must lie in [0, 1] (0 = base, 1 = tip); got {xi}")
    return xi


def _as_d(d) -> float:
    d = float(d)
    if not (math.isfinite(d) and d > 0.0):
        raise ValueError(f"d (tendon offset) must be a finite positive number of metres; got {d}")
    return d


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
    d = float(d)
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
# task space (eq. 1, 5, 6)


def position(q, xi=1.0, d=DEFAULT_D):
    """Eq. (1)/(5), position part: the backbone point p(q, xi) in the base frame.

    p = (cos phi (1 - cos kappa s) / kappa, sin phi (1 - cos kappa s) / kappa, sin(kappa s) / kappa)
    with s = xi * ell, computed in the smooth form of the module docstring.
    """
    args = _scalar_args(q, xi, d)
    if args is not None:
        l1, l2, l3, xi, d = args
        a = xi * (l2 - l3) / (_SQRT3 * d)
        b = xi * (l2 + l3 - 2.0 * l1) / (3.0 * d)
        s = xi * (l1 + l2 + l3) / 3.0
        f1, f2, _, _ = _scalar_fs(a * a + b * b)
        return np.array([a * s * f1, b * s * f1, s * f2])
    q = _as_q(q)
    xi = _as_xi(xi)
    d = _as_d(d)
    a, b, s = _bend(q, xi, d)
    f1, f2 = _fs(a * a + b * b)
    sf1 = s * f1
    return np.stack([a * sf1, b * sf1, s * f2], axis=-1)


def tangent(q, xi=1.0, d=DEFAULT_D):
    """Unit tangent of the backbone at xi (third column of eq. (1)'s rotation):
    (cos phi sin kappa s, sin phi sin kappa s, cos kappa s). dp/dxi = ell * tangent."""
    q = _as_q(q)
    xi = _as_xi(xi)
    d = _as_d(d)
    a, b, s = _bend(q, xi, d)
    t = a * a + b * b
    f1, f2 = _fs(t)
    return np.stack([a * f2, b * f2, 1.0 - t * f1], axis=-1)


def transform(q, xi=1.0, d=DEFAULT_D, twist_free=False):
    """Eq. (1)/(5): the 4x4 homogeneous frame of the backbone point at xi.

    With ``twist_free=False`` (default) the rotation is eq. (1) as printed,
    R = Rz(phi) Ry(kappa s). Its x and y axes turn with phi, which is
    undefined at the straight pose (taken as 0 there), so they jump as the
    arm passes through straight; its z axis (the tangent) and the position
    are smooth.

    With ``twist_free=True`` the rotation is Rz(phi) Ry(kappa s) Rz(-phi),
    the frame a torsion-free segment carries (its discs do not twist). It is
    smooth everywhere and equals eq. (1)'s up to a turn of -phi about the
    tangent. Chains of segments compose these frames:
    T_base_point = T_base_tip(segment 1) @ T(segment 2, xi) @ ...
    """
    q = _as_q(q)
    xi = _as_xi(xi)
    d = _as_d(d)
    a, b, s = _bend(q, xi, d)
    t = a * a + b * b
    f1, f2 = _fs(t)
    sin_th = np.sqrt(t) * f2
    cos_th = 1.0 - t * f1
    shape = a.shape
    T = np.zeros(shape + (4, 4))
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


def jacobian(q, xi=1.0, d=DEFAULT_D):
    """Eq. (6): J(q, xi) = dp(q, xi)/dq, analytic, shape (..., 3, 3).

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
    """
    args = _scalar_args(q, xi, d)
    if args is not None:
        return _jacobian_scalar(*args)
    q = _as_q(q)
    xi = _as_xi(xi)
    d = _as_d(d)
    a, b, s = _bend(q, xi, d)
    t = a * a + b * b
    f1, f2, g1, g2 = _fs(t, derivatives=True)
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
    M = np.array(
        [
            [0.0, 1.0 / (_SQRT3 * d), -1.0 / (_SQRT3 * d)],
            [-2.0 / (3.0 * d), 1.0 / (3.0 * d), 1.0 / (3.0 * d)],
            [1.0 / 3.0, 1.0 / 3.0, 1.0 / 3.0],
        ]
    )
    # M scales with xi: dp/dq = D(xi) @ (xi * M)
    return (D * xi[..., None, None]) @ M if xi.ndim == 1 else (D * float(xi)) @ M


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


def observability(q, d=DEFAULT_D):
    """Eq. (21): O = [J; J; J] (9x3) with J = J(q, xi=1), its rank and cond(J).

    F = I (eq. 16), so O stacks the tip Jacobian three times and
    rank(O) = rank(J). Returns (O, rank, cond); for a batch q (B, 3) the
    shapes are (B, 9, 3), (B,), (B,).

    Unlike Proposition 1, the straight pose is observable: the chain factors
    (19)-(20) are singular there but their product dp/dq is not
    (cond about 5.3 at q = (0.1, 0.1, 0.1) m).
    """
    J = jacobian(q, 1.0, d)
    O = np.concatenate([J, J, J], axis=-2)  # noqa: E741 (the paper's symbol)
    sv = np.linalg.svd(J, compute_uv=False)
    tol = sv[..., :1] * 3.0 * np.finfo(float).eps
    rank = np.sum(sv > tol, axis=-1)
    with np.errstate(divide="ignore"):
        cond = sv[..., 0] / sv[..., -1]
    if np.ndim(rank) == 0:
        return O, int(rank), float(cond)
    return O, rank, cond
