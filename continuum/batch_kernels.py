"""Compiled per-run loops of the batched engine (:mod:`continuum.batch`).

Each kernel loops over the runs (the last axis of its arrays) with scalar code
that evaluates the same formulas, in the same order of operations, as the
reference it names, so a run's numbers do not depend on its batch. The
kernels are compiled by numba on first use and cached on disk
(``cache=True``); :func:`warm_up` compiles them for the engine's array types.

Kinematics: the smooth coordinates (a, b, s) of :mod:`continuum.kinematics`
with sd = sqrt(3) d and td = 3 d: a = (l2 - l3) / sd, b = (l2 + l3 - 2 l1) / td,
s = (l1 + l2 + l3) / 3, scaled by xi; theta^2 = a^2 + b^2.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from . import kinematics

#: Below this theta^2 the f's use their Taylor series (continuum.kinematics' threshold).
SERIES_T = kinematics._SERIES_T


@numba.njit(cache=True, error_model="numpy", inline="always")
def _fs(t):
    """kinematics._scalar_fs as the batched engine has always evaluated it
    (f2' closed form as (cos th - f2) / 2t: the sweep's results, pinned in
    the README, keep its rounding; the series are the same).
    f1 = (1 - cos th)/t, f2 = sin th / th, f1' = (th sin th - 2 (1 - cos th)) / (2 t^2),
    f2' = (th cos th - sin th) / (2 t th) of t = theta^2 (continuum.kinematics),
    their Taylor series below SERIES_T (NaN: the closed forms)."""
    if t < SERIES_T:
        f1 = 0.5 + t * (-1.0 / 24.0 + t * (1.0 / 720.0 + t * (-1.0 / 40320.0 + t / 3628800.0)))
        f2 = 1.0 + t * (-1.0 / 6.0 + t * (1.0 / 120.0 + t * (-1.0 / 5040.0 + t / 362880.0)))
        g1 = -1.0 / 24.0 + t * (2.0 / 720.0 + t * (-3.0 / 40320.0 + t * (4.0 / 3628800.0 - t * 5.0 / 479001600.0)))
        g2 = -1.0 / 6.0 + t * (2.0 / 120.0 + t * (-3.0 / 5040.0 + t * (4.0 / 362880.0 - t * 5.0 / 39916800.0)))
        return f1, f2, g1, g2
    r = math.sqrt(t)
    c = math.cos(r)
    sn = math.sin(r)
    one_c = 1.0 - c
    f2 = sn / r
    return one_c / t, f2, (r * sn - 2.0 * one_c) / (2.0 * t * t), (c - f2) / (2.0 * t)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _fs_position(t):
    """f1, f2 of :func:`_fs` (positions need no derivatives)."""
    if t < SERIES_T:
        f1 = 0.5 + t * (-1.0 / 24.0 + t * (1.0 / 720.0 + t * (-1.0 / 40320.0 + t / 3628800.0)))
        f2 = 1.0 + t * (-1.0 / 6.0 + t * (1.0 / 120.0 + t * (-1.0 / 5040.0 + t / 362880.0)))
        return f1, f2
    r = math.sqrt(t)
    return (1.0 - math.cos(r)) / t, math.sin(r) / r


@numba.njit(cache=True, error_model="numpy", inline="always")
def _point_one(l1, l2, l3, sd, td, xi):
    """p(q, xi) (eq. 1/5) of one run as (x, y, z): (a s f1, b s f1, s f2) at (a, b, s) xi."""
    a = (l2 - l3) / sd * xi
    b = (l2 + l3 - 2.0 * l1) / td * xi
    s = (l1 + l2 + l3) / 3.0 * xi
    f1, f2 = _fs_position(a * a + b * b)
    sf1 = s * f1
    return a * sf1, b * sf1, s * f2


@numba.njit(cache=True, error_model="numpy", inline="always")
def _point_jacobian_one(l1, l2, l3, sd, td, xi, p, J):
    """p(q, xi) into p (3,) and eq. (6) J = dp/dq into J (3, 3) for one run:
    J = D(a, b, s) xi M with D = dp/d(a, b, s) and M = d(a, b, s)/dq
    (continuum.kinematics.jacobian)."""
    a = (l2 - l3) / sd * xi
    b = (l2 + l3 - 2.0 * l1) / td * xi
    s = (l1 + l2 + l3) / 3.0 * xi
    f1, f2, g1, g2 = _fs(a * a + b * b)
    sf1 = s * f1
    p[0] = a * sf1
    p[1] = b * sf1
    p[2] = s * f2
    sg1 = 2.0 * s * g1
    sg2 = 2.0 * s * g2
    ab = a * b * sg1
    ka = xi / sd
    kb = xi / td
    ks = xi / 3.0
    for r in range(3):
        if r == 0:
            da, db, ds = sf1 + a * a * sg1, ab, a * f1
        elif r == 1:
            da, db, ds = ab, sf1 + b * b * sg1, b * f1
        else:
            da, db, ds = a * sg2, b * sg2, f2
        ua = da * ka
        ub = db * kb
        us = ds * ks
        w = ub + us
        J[r, 0] = us - 2.0 * ub
        J[r, 1] = w + ua
        J[r, 2] = w - ua


@numba.njit(cache=True, error_model="numpy")
def points(q, sd, td, xi):
    """continuum.kinematics position p(q, xi) of every run at every xi:
    q (3, B), sd, td (B,), xi (N, B) -> (3, N, B)."""
    N, B = xi.shape
    out = np.empty((3, N, B))
    for b in range(B):
        for n in range(N):
            x, y, z = _point_one(q[0, b], q[1, b], q[2, b], sd[b], td[b], xi[n, b])
            out[0, n, b] = x
            out[1, n, b] = y
            out[2, n, b] = z
    return out


@numba.njit(cache=True, error_model="numpy")
def points_and_jacobians(q, sd, td, xi):
    """continuum.kinematics position and eq. (6) Jacobian of every run at every xi:
    q (3, B), sd, td (B,), xi (N, B) -> p (3, N, B), J (3, 3, N, B)."""
    N, B = xi.shape
    p_out = np.empty((3, N, B))
    J_out = np.empty((3, 3, N, B))
    p = np.empty(3)
    J = np.empty((3, 3))
    for b in range(B):
        for n in range(N):
            _point_jacobian_one(q[0, b], q[1, b], q[2, b], sd[b], td[b], xi[n, b], p, J)
            for i in range(3):
                p_out[i, n, b] = p[i]
                for j in range(3):
                    J_out[i, j, n, b] = J[i, j]
    return p_out, J_out


# --------------------------------------------------------------------------
# the truth clearance


@numba.njit(cache=True, error_model="numpy", inline="always")
def _clip(x, lo, hi):
    """min(max(x, lo), hi) with NaN kept (np.clip's)."""
    if x < lo:
        x = lo
    if x > hi:
        x = hi
    return x


@numba.njit(cache=True, error_model="numpy", inline="always")
def _sample_d2(a1, b1, s1, th, th_safe, k, m, cx, cy, cz):
    """Squared distance from (cx, cy, cz) to backbone sample k of xi = k / m: with
    h = th / (2 m), S_k = sin(k h) / th (k / (2 m) when straight) and C_k = cos(k h),
    the sample is (2 a1 s1 S_k^2, 2 b1 s1 S_k^2, 2 s1 S_k C_k) (1 - cos(xi th) =
    2 th^2 S_k^2, sin(xi th) = 2 th S_k C_k: no cancellation near straight)."""
    angle = k * (th / (2 * m))
    if th > 0.0:
        S = math.sin(angle) / th_safe
    else:
        S = k / (2 * m)
    lateral = 2.0 * s1 * S * S
    dx = a1 * lateral - cx
    dy = b1 * lateral - cy
    dz = 2.0 * s1 * S * math.cos(angle) - cz
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True, error_model="numpy")
def closest_points(q, centres, sd, td, samples):
    """continuum.geometry.closest_points of every run and obstacle: q (3, B),
    centres (3, M, B) -> xi* (M, B), distance (M, B). The best of ``samples``
    backbone samples xi_k = k / (samples - 1) (the first smallest), refined by
    the parabola through its neighbours and kept where no worse.

    The best sample is one of the base, the tip and the two samples kf, kf + 1
    around xi_c = x* / th, x* = atan2(c_z th, s1 - a1 c_x - b1 c_y) (c_z / s1 on
    the straight arm): along the arc the squared distance is
    const - 2 R rho cos(xi th - x*)."""
    M = centres.shape[1]
    B = centres.shape[2]
    m = samples - 1
    h = 1.0 / m
    xi_out = np.empty((M, B))
    dist_out = np.empty((M, B))
    for b in range(B):
        l1, l2, l3 = q[0, b], q[1, b], q[2, b]
        a1 = (l2 - l3) / sd[b]
        b1 = (l2 + l3 - 2.0 * l1) / td[b]
        s1 = (l1 + l2 + l3) / 3.0
        th = math.sqrt(a1 * a1 + b1 * b1)
        bent = th > 0.0
        th_safe = th if bent else 1.0
        unsure = 0.0 * (s1 * th)  # NaN where the arc is not finite
        for j in range(M):
            cx, cy, cz = centres[0, j, b], centres[1, j, b], centres[2, j, b]
            if bent:
                xi_c = math.atan2(cz * th, s1 - (a1 * cx + b1 * cy)) / th_safe
            else:
                xi_c = cz / s1
            xi_c = _clip(xi_c, 0.0, 1.0)
            kf = int(math.floor((xi_c if xi_c == xi_c else 0.0) * m))
            kf = min(kf, m - 1)
            d2_0 = _sample_d2(a1, b1, s1, th, th_safe, max(kf - 1, 0), m, cx, cy, cz)
            d2_1 = _sample_d2(a1, b1, s1, th, th_safe, kf, m, cx, cy, cz)
            d2_2 = _sample_d2(a1, b1, s1, th, th_safe, kf + 1, m, cx, cy, cz)
            d2_3 = _sample_d2(a1, b1, s1, th, th_safe, min(kf + 2, m), m, cx, cy, cz)
            d2_base = (cx * cx + cy * cy + cz * cz) + unsure
            d2_tip = _sample_d2(a1, b1, s1, th, th_safe, float(m), m, cx, cy, cz)
            best, k = d2_base, 0
            if d2_1 < best:
                best, k = d2_1, kf
            if d2_2 < best:
                best, k = d2_2, kf + 1
            if d2_tip < best:
                best, k = d2_tip, m
            km = min(max(k, 1), m - 1)
            if km == kf:
                y0, y1, y2 = d2_0, d2_1, d2_2
            elif km == kf + 1:
                y0, y1, y2 = d2_1, d2_2, d2_3
            else:
                y0 = _sample_d2(a1, b1, s1, th, th_safe, km - 1, m, cx, cy, cz)
                y1 = _sample_d2(a1, b1, s1, th, th_safe, km, m, cx, cy, cz)
                y2 = _sample_d2(a1, b1, s1, th, th_safe, km + 1, m, cx, cy, cz)
            denom = y0 - 2.0 * y1 + y2
            offset = 0.5 * (y0 - y2) / denom if denom > 0.0 else 0.0
            xi_star = _clip(km * h + _clip(offset, -1.0, 1.0) * h, 0.0, 1.0)
            a, bb, s = a1 * xi_star, b1 * xi_star, s1 * xi_star
            f1, f2 = _fs_position(a * a + bb * bb)
            sf1 = s * f1
            ex, ey, ez = a * sf1 - cx, bb * sf1 - cy, s * f2 - cz
            dist_star = math.sqrt(ex * ex + ey * ey + ez * ez)
            dist_k = math.sqrt(best)
            if dist_star <= dist_k:
                xi_out[j, b] = xi_star
                dist_out[j, b] = dist_star
            else:
                xi_out[j, b] = k * h
                dist_out[j, b] = dist_k
    return xi_out, dist_out


# --------------------------------------------------------------------------
# the EKF update (continuum.estimation.TendonEKF, filterpy's update)


@numba.njit(cache=True, error_model="numpy", inline="always")
def _gain(xp, Pp, z, H, hx, R, x, K, PHT, S, S_inv):
    """One filterpy update's state from the prior xp, Pp with the measurement
    predicted as hx and Jacobian H: PHT = P H^T, S = H P H^T + R, S^-1 (adjugate
    over determinant), K = P H^T S^-1, x = xp + K (z - hx), into the given
    arrays; returns whether S is singular (determinant 0 or not finite)."""
    for i in range(3):
        for j in range(3):
            PHT[i, j] = Pp[i, 0] * H[j, 0] + Pp[i, 1] * H[j, 1] + Pp[i, 2] * H[j, 2]
    for i in range(3):
        for j in range(3):
            S[i, j] = (H[i, 0] * PHT[0, j] + H[i, 1] * PHT[1, j] + H[i, 2] * PHT[2, j]) + R[i, j]
    a, b, c = S[0, 0], S[0, 1], S[0, 2]
    d, e, f = S[1, 0], S[1, 1], S[1, 2]
    g, h, k = S[2, 0], S[2, 1], S[2, 2]
    S_inv[0, 0] = e * k - f * h
    S_inv[1, 0] = f * g - d * k
    S_inv[2, 0] = d * h - e * g
    S_inv[0, 1] = c * h - b * k
    S_inv[1, 1] = a * k - c * g
    S_inv[2, 1] = b * g - a * h
    S_inv[0, 2] = b * f - c * e
    S_inv[1, 2] = c * d - a * f
    S_inv[2, 2] = a * e - b * d
    det = a * S_inv[0, 0] + b * S_inv[1, 0] + c * S_inv[2, 0]
    singular = not (math.isfinite(det) and det != 0.0)
    for i in range(3):
        for j in range(3):
            S_inv[i, j] = S_inv[i, j] / det
    for i in range(3):
        for j in range(3):
            K[i, j] = PHT[i, 0] * S_inv[0, j] + PHT[i, 1] * S_inv[1, j] + PHT[i, 2] * S_inv[2, j]
    r0, r1, r2 = z[0] - hx[0], z[1] - hx[1], z[2] - hx[2]
    for i in range(3):
        x[i] = xp[i] + (K[i, 0] * r0 + K[i, 1] * r1 + K[i, 2] * r2)
    return singular


@numba.njit(cache=True, error_model="numpy", inline="always")
def _below(u, v, tol):
    """Whether max_i |u_i - v_i| < tol (False when a difference is NaN)."""
    return abs(u[0] - v[0]) < tol and abs(u[1] - v[1]) < tol and abs(u[2] - v[2]) < tol


@numba.njit(cache=True, error_model="numpy", inline="always")
def _all_finite(a):
    for v in a.flat:
        if not math.isfinite(v):
            return False
    return True


@numba.njit(cache=True, error_model="numpy")
def ekf_step(
    x, P, Q, R, u, z, measured, dt, sd, td, iterations, tol, nis, updated, ring, nis_sum, nis_count, updates, rejected
):
    """continuum.estimation.TendonEKF.predict and .update of every run, in place.

    Predict x + dt u, P + Q (x, u, z (3, B); P, Q, R (3, 3, B)). For the
    ``measured`` runs, filterpy's update (K = P H^T S^-1) linearised at the
    prediction, then re-linearised at its own result (the measurement h(x_i) +
    H(x_i) (x_prior - x_i) from the same prior) while fewer than
    ``iterations`` passes were made and both the last pass's start and its
    step moved the state by at least ``tol`` (max norm) and it is finite; the
    Joseph form P - K (P H^T)^T - (P H^T) K^T + K S K^T of the last pass,
    symmetrised. The update is rejected (the prediction kept,
    ``rejected`` + 1) when any pass's S is singular or the state, covariance or
    first S is not finite. An accepted update sets ``updated``, its NIS
    nu^T S^-1 nu (nu and S of the first pass) into ``nis`` and the NIS ring
    (NIS window ring.shape[0]: the slot nis_count mod window, its running
    ``nis_sum``); others leave ``nis`` NaN."""
    B = x.shape[1]
    window = ring.shape[0]
    xp = np.empty(3)
    zb = np.empty(3)
    Pp = np.empty((3, 3))
    Rb = np.empty((3, 3))
    h = np.empty(3)
    H = np.empty((3, 3))
    nu = np.empty(3)
    xn = np.empty(3)
    xi_ = np.empty(3)
    hx = np.empty(3)
    K = np.empty((3, 3))
    PHT = np.empty((3, 3))
    S = np.empty((3, 3))
    S_inv = np.empty((3, 3))
    S_first = np.empty((3, 3))
    S_inv_first = np.empty((3, 3))
    Pn = np.empty((3, 3))
    KS = np.empty((3, 3))
    for b in range(B):
        for i in range(3):
            x[i, b] = x[i, b] + dt * u[i, b]
            for j in range(3):
                P[i, j, b] = P[i, j, b] + Q[i, j, b]
        updated[b] = False
        nis[b] = math.nan
        if not measured[b]:
            continue
        for i in range(3):
            xp[i] = x[i, b]
            zb[i] = z[i, b]
            for j in range(3):
                Pp[i, j] = P[i, j, b]
                Rb[i, j] = R[i, j, b]
        _point_jacobian_one(xp[0], xp[1], xp[2], sd[b], td[b], 1.0, h, H)
        for i in range(3):
            nu[i] = zb[i] - h[i]
        bad = _gain(xp, Pp, zb, H, h, Rb, xn, K, PHT, S, S_inv)
        S_first[:, :] = S
        S_inv_first[:, :] = S_inv
        for _ in range(iterations[b] - 1):
            if _below(xn, xp, tol) or not _all_finite(xn):
                break
            xi_[:] = xn
            _point_jacobian_one(xi_[0], xi_[1], xi_[2], sd[b], td[b], 1.0, h, H)
            d0, d1, d2 = xp[0] - xi_[0], xp[1] - xi_[1], xp[2] - xi_[2]
            for i in range(3):
                hx[i] = h[i] + (H[i, 0] * d0 + H[i, 1] * d1 + H[i, 2] * d2)
            bad |= _gain(xp, Pp, zb, H, hx, Rb, xn, K, PHT, S, S_inv)
            if _below(xn, xi_, tol):
                break
        for i in range(3):
            for j in range(3):
                KS[i, j] = K[i, 0] * S[0, j] + K[i, 1] * S[1, j] + K[i, 2] * S[2, j]
        for i in range(3):
            for j in range(3):
                kph_ij = K[i, 0] * PHT[j, 0] + K[i, 1] * PHT[j, 1] + K[i, 2] * PHT[j, 2]
                kph_ji = K[j, 0] * PHT[i, 0] + K[j, 1] * PHT[i, 1] + K[j, 2] * PHT[i, 2]
                ksk = KS[i, 0] * K[j, 0] + KS[i, 1] * K[j, 1] + KS[i, 2] * K[j, 2]
                Pn[i, j] = ((Pp[i, j] - kph_ij) - kph_ji) + ksk
        if bad or not (_all_finite(xn) and _all_finite(Pn) and _all_finite(S_first)):
            rejected[b] += 1
            continue
        w0 = S_inv_first[0, 0] * nu[0] + S_inv_first[0, 1] * nu[1] + S_inv_first[0, 2] * nu[2]
        w1 = S_inv_first[1, 0] * nu[0] + S_inv_first[1, 1] * nu[1] + S_inv_first[1, 2] * nu[2]
        w2 = S_inv_first[2, 0] * nu[0] + S_inv_first[2, 1] * nu[1] + S_inv_first[2, 2] * nu[2]
        value = nu[0] * w0 + nu[1] * w1 + nu[2] * w2
        for i in range(3):
            x[i, b] = xn[i]
            for j in range(3):
                P[i, j, b] = 0.5 * (Pn[i, j] + Pn[j, i])
        nis[b] = value
        updated[b] = True
        slot = nis_count[b] % window
        nis_sum[b] += value - ring[slot, b]
        ring[slot, b] = value
        nis_count[b] += 1
        updates[b] += 1


_warm = False


def warm_up() -> None:
    """Compile (or load from the on-disk cache) every kernel for the engine's
    array types, once per process; a process forked after this call inherits
    the compiled kernels."""
    global _warm
    if _warm:
        return
    B = 1
    q = np.full((3, B), 0.1)
    sd = np.full(B, math.sqrt(3.0) * 0.01)
    td = np.full(B, 0.03)
    points(q, sd, td, np.ones((1, B)))
    points_and_jacobians(q, sd, td, np.ones((1, B)))
    closest_points(q, np.zeros((3, 1, B)), sd, td, 33)
    eye = np.ascontiguousarray(np.broadcast_to(np.eye(3)[:, :, None], (3, 3, B)))
    ekf_step(
        q.copy(),
        eye.copy(),
        eye * 0.0,
        eye.copy(),
        np.zeros((3, B)),
        np.zeros((3, B)),
        np.ones(B, dtype=bool),
        0.01,
        sd,
        td,
        np.ones(B, dtype=np.int64),
        1e-5,
        np.zeros(B),
        np.zeros(B, dtype=bool),
        np.zeros((1, B)),
        np.zeros(B),
        np.zeros(B, dtype=np.int64),
        np.zeros(B, dtype=np.int64),
        np.zeros(B, dtype=np.int64),
    )
    _warm = True
