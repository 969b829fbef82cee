"""Control-barrier rows A u >= b of the ``safe`` planner's safety filter.

Every obstacle j is checked at N_BODY_POINTS backbone points on each of the
N segments (:func:`body_xi`) and at its own continuous closest point: a grid
of (N N_BODY_POINTS + 1, M) (point, obstacle) pairs, so the work, the memory
and the number of rows grow linearly with the number of obstacles M. Two
barrier families are evaluated on the grid, the inflated sphere
(:func:`sphere_family`) and, for moving obstacles, the look-ahead hull (:func:`hull_frame`, :func:`hull_side`,
:func:`hull_cross_section`, :func:`hull_family`); :func:`assemble_rows` turns
the pairs under the activation distance into rows. The derivation and the
measurements behind each choice are in docs/safe-planner.md.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from .. import kinematics
from ..params import RobotParams, SafetyParams
from .arm import offsets
from .records import ObstacleState, obstacle_arrays

__all__ = [
    "N_BODY_POINTS",
    "STATIC_SPEED",
    "ROOM_MAX_SEGMENTS",
    "BarrierFamily",
    "HullFrame",
    "body_xi",
    "body_grid",
    "sphere_family",
    "hull_frame",
    "hull_side",
    "box_vertex_points",
    "side_room",
    "reachable_side",
    "hull_cross_section",
    "hull_family",
    "assemble_rows",
    "barrier_rows",
]

#: Body points per segment constrained by the safety filter, besides each
#: obstacle's continuous closest point: 20 backbone points from xi = 0.05 to the
#: segment's end (5 mm apart on a 100 mm segment; closer than the 5 mm obstacle
#: radius).
N_BODY_POINTS = 20
#: Most segments the hull's side choice checks the arm's room for
#: (:func:`side_room` evaluates the 2^(3N) vertex poses of the tendon-length box).
ROOM_MAX_SEGMENTS = 4
#: Below this estimated speed an obstacle counts as static (no look-ahead), m/s.
STATIC_SPEED = 1e-6

_BODY_XI = np.linspace(0.05, 1.0, N_BODY_POINTS)
_BODY_XI.flags.writeable = False


def body_xi(n: int) -> np.ndarray:
    """The constrained backbone points of n segments, (n N_BODY_POINTS,): the
    same density on every segment, k + (0.05 .. 1) for segment k (each
    junction once, as the end of the segment below it)."""
    if n == 1:
        return _BODY_XI
    return np.concatenate([k + _BODY_XI for k in range(int(n))])


@dataclass(frozen=True)
class BarrierFamily:
    """One barrier (the sphere or the hull) on the (point, obstacle) grid,
    before the uncertainty margin; arrays are (K, M) or (K, M, 3) with
    K = N N_BODY_POINTS + 1."""

    g: np.ndarray
    """dh/dp, the gradient of the barrier value in the point's position."""
    h: np.ndarray
    """Barrier value (a clearance), m."""
    valid: np.ndarray
    """Where this family applies (bool)."""
    g_u: np.ndarray
    """The part of g the row credits to the control (g, or the hull side's
    across-the-path part with hull_lateral)."""


@dataclass(frozen=True)
class HullFrame:
    """Per obstacle (M,): its speed and an orthonormal frame of its path."""

    speed: np.ndarray
    """|v|, m/s."""
    v_hat: np.ndarray
    """Direction of travel, (M, 3)."""
    side: np.ndarray
    """Horizontal across the path, v_hat x z (x when v is vertical), (M, 3)."""
    up: np.ndarray
    """v_hat x side (vertical for horizontal travel), (M, 3)."""


def body_grid(per_point: np.ndarray, m: int) -> np.ndarray:
    """Per-point values (K_b + M, ...) -- the K_b backbone points, then each
    obstacle's closest point -- laid out on the (point, obstacle) grid
    (K_b + 1, M, ...): every backbone point against every obstacle, then
    obstacle j's own closest point against obstacle j."""
    k_b = per_point.shape[0] - m
    body = per_point[:k_b]
    own = per_point[k_b:]
    body = np.broadcast_to(body[:, None], (k_b, m) + body.shape[1:])
    return np.concatenate([body, own[None]], axis=0)


def sphere_family(diff, R) -> BarrierFamily:
    """The inflated sphere: h = |p - c| - R, gradient n = (p - c)/|p - c|.

    ``diff`` = p - c (K, M, 3), ``R`` (M,) = body radius + obstacle radius +
    margin. Its row n^T (J u - v) >= -alpha h demands that a point move away
    at least as fast as the obstacle approaches it."""
    dist = np.sqrt(np.einsum("kmi,kmi->km", diff, diff))
    n = diff / np.maximum(dist, 1e-12)[..., None]
    return BarrierFamily(g=n, h=dist - R[None, :], valid=np.ones(dist.shape, dtype=bool), g_u=n)


def hull_frame(vel) -> HullFrame:
    """The frame of each obstacle's path from its estimated velocity (M, 3)."""
    speed = np.sqrt(np.einsum("mi,mi->m", vel, vel))
    v_hat = vel / np.maximum(speed, STATIC_SPEED)[:, None]
    side = np.stack([v_hat[:, 1], -v_hat[:, 0], np.zeros_like(speed)], axis=-1)  # v_hat x z
    side_n = np.sqrt(side[:, 0] ** 2 + side[:, 1] ** 2)
    side = np.where(side_n[:, None] > 1e-6, side / np.maximum(side_n, 1e-6)[:, None], np.array([1.0, 0.0, 0.0]))
    up = np.cross(v_hat, side)  # (M, 3), unit
    return HullFrame(speed=speed, v_hat=v_hat, side=side, up=up)


def hull_side(a, c, d_par, beta, hull_stretch, room: Optional[np.ndarray] = None):
    """The side of the path each point is sent to, +-1 (K, M) along ``side``.

    a, c: the point's coordinates across the path along side and up; d_par
    along it; beta (M,) = hull_stretch R. With hull_stretch > 0 one side per
    obstacle: the sign of the summed a of the points level with the path
    (|c| < beta) and ahead of it, so the whole body goes one way (it spans the
    path's height from its fixed base and cannot duck); each point its own
    side when none is level, or with hull_stretch = 0.

    ``room`` (M, 2), the arm's room on the + and - side of each path
    (:func:`side_room`; barrier_rows passes it for N > 1 segments): where the
    level points' side has no room (< 0) and the other side has more, the
    obstacle's side is the other one (:func:`reachable_side`)."""
    if hull_stretch > 0.0:
        band = (np.abs(c) < beta[None, :]) & (d_par > 0.0)
        a_band = np.sum(np.where(band, a, 0.0), axis=0)
        s_side = np.where(np.any(band, axis=0), np.where(a_band >= 0.0, 1.0, -1.0), 0.0)  # (M,)
        if room is not None:
            s_side = reachable_side(s_side, room)
        return np.where(s_side[None, :] != 0.0, s_side[None, :], np.where(a >= 0.0, 1.0, -1.0))  # (K, M)
    return np.where(a >= 0.0, 1.0, -1.0)


def reachable_side(s_side, room):
    """The side of each obstacle's path the body is sent to, given its room.

    s_side (M,): the level points' side (+-1, 0 when none is level); room
    (M, 2): :func:`side_room` on the + and - side. A side with room >= 0 is
    kept; a side without room is swapped for the other when that one has more
    (the body cannot clear the path on a side its tendon-length box does not
    reach, however the filter drives it)."""
    here = np.where(s_side > 0.0, room[:, 0], room[:, 1])
    there = np.where(s_side > 0.0, room[:, 1], room[:, 0])
    swap = (s_side != 0.0) & (here < 0.0) & (there > here)
    return np.where(swap, -s_side, s_side)


@functools.lru_cache(maxsize=8)
def _vertex_points(q_min_all, q_max_all, d, n):
    """Backbone points (V, n N_BODY_POINTS, 3) of the V = 2^(3n) poses at the
    vertices of the tendon-length box (cached per box)."""
    Q = np.array(list(itertools.product(*zip(q_min_all, q_max_all, strict=True))), dtype=float)
    pts = kinematics.position(Q, body_xi(n), d)
    pts.flags.writeable = False
    return pts


def box_vertex_points(robot: RobotParams) -> np.ndarray:
    """The backbone points (body_xi) of every vertex pose of ``robot``'s
    tendon-length box (each tendon at its q_min or q_max), (2^(3N), N N_BODY_POINTS, 3):
    the arm's extreme bends, where its sideways reach is largest."""
    d = offsets(robot)
    d_key = d if isinstance(d, float) else tuple(d)
    return _vertex_points(tuple(robot.q_min_all), tuple(robot.q_max_all), d_key, robot.n_segments)


def side_room(vertex_pts, centres, frame: HullFrame, R, hull_stretch):
    """The arm's room on either side of each obstacle's path, (M, 2) for the +
    and - side (along ``frame.side``), m.

    For every pose of ``vertex_pts`` (V, K, 3) (:func:`box_vertex_points`):
    its side of the path line (centre c_j along v_hat_j) is the sign of the
    summed offset a of its points within beta = hull_stretch R of the path's
    height (the rule of :func:`hull_side`), its clearance the smallest distance
    of its points from the line minus R. The room on a side is the largest
    clearance of the poses on it (-inf when none is): negative, no pose in the
    box clears the inflated path on that side."""
    out = np.full((centres.shape[0], 2), -np.inf)
    beta = float(hull_stretch) * R
    for j in range(centres.shape[0]):
        diff = vertex_pts - centres[j]
        a = diff @ frame.side[j]  # side and up are orthogonal to v_hat: the across-path part
        c = diff @ frame.up[j]
        clear = np.min(np.sqrt(a * a + c * c), axis=1) - R[j]  # (V,)
        a_band = np.sum(np.where(np.abs(c) < beta[j], a, 0.0), axis=1)
        for col, on_side in ((0, a_band >= 0.0), (1, a_band < 0.0)):
            if np.any(on_side):
                out[j, col] = float(np.max(clear[on_side]))
    return out


def hull_cross_section(diff, frame: HullFrame, R, hull_stretch, room: Optional[np.ndarray] = None):
    """A point's coordinates in the hull's stretched cross-section.

    Returns (d_par (K, M) along the path, d_perp (K, M) across it, n_perp
    (K, M, 3) = d d_perp / d p). Across the path the point has (a, c) along
    side and up; |c| is reduced by beta = hull_stretch R (floored at 0: c_ex),
    so a point within beta of the path's height counts as level with it. On
    the chosen side s (:func:`hull_side`, a_s = s a >= 0) d_perp =
    sqrt(a_s^2 + c_ex^2); on the other side d_perp = |c_ex| - |a_s| (continuous
    at a = 0, decreasing into the wrong side, gradient toward side s).
    ``room``: passed to :func:`hull_side`."""
    v_hat, side, up = frame.v_hat, frame.side, frame.up
    d_par = np.einsum("kmi,mi->km", diff, v_hat)
    perp = diff - d_par[..., None] * v_hat[None, :, :]
    a = np.einsum("kmi,mi->km", perp, side)
    c = np.einsum("kmi,mi->km", perp, up)
    beta = float(hull_stretch) * R  # (M,)
    c_ex = np.maximum(np.abs(c) - beta[None, :], 0.0) * np.sign(c)
    s_pt = hull_side(a, c, d_par, beta, hull_stretch, room)
    a_s = s_pt * a  # >= 0 on the chosen side
    a_pos = np.maximum(a_s, 0.0)
    w_side = s_pt[..., None] * side[None, :, :]  # (K, M, 3)
    r_good = np.sqrt(a_pos * a_pos + c_ex * c_ex)
    wrong = a_s < 0.0
    d_perp = np.where(wrong, np.abs(c_ex) + a_s, r_good)
    n_good = np.where(
        r_good[..., None] > 1e-9,
        (a_pos[..., None] * w_side + c_ex[..., None] * up[None, :, :]) / np.maximum(r_good, 1e-9)[..., None],
        w_side,
    )
    n_wrong = w_side + np.sign(c_ex)[..., None] * up[None, :, :]
    n_perp = np.where(wrong[..., None], n_wrong, n_good)
    return d_par, d_perp, n_perp


def hull_family(d_par, d_perp, n_perp, frame: HullFrame, R, safety: SafetyParams) -> BarrierFamily:
    """The look-ahead hull: the convex hull of the inflated sphere and an apex
    R + |v| T ahead of the centre (T = safety.lookahead).

    On its conical side, with cos b = R / (R + |v| T):
    h = cos b d_par + sin b d_perp - R, g = cos b v_hat + sin b n_perp; beyond
    the side, at the apex: h = distance to the apex, g its direction. Valid
    for moving obstacles where the nearest hull point is on the side or at the
    apex (tau > 0; elsewhere the hull is the sphere). The hull contains the
    sphere and meets it tangentially, so h and g are continuous. With
    safety.hull_lateral the side rows' control part is sin b n_perp (the row
    credits only stepping across the path, not running ahead of the obstacle
    into the length limits, which the one-step filter cannot see)."""
    v_hat, speed = frame.v_hat, frame.speed
    apex = R + speed * float(safety.lookahead)  # (M,)
    cb = R / apex
    sb = np.sqrt(1.0 - cb * cb)
    # along the side from the tangent point R (cos b, sin b) (tau = 0) to the apex (tau = side_len)
    # (static obstacles have apex = R and side_len 0; their hull rows are masked off by valid)
    side_len = np.maximum(np.sqrt(apex * apex - R * R), 1e-12)
    tau = ((d_par - R * cb) * (apex - R * cb) - (d_perp - R * sb) * R * sb) / side_len
    beyond = tau >= side_len
    x_apex = d_par - apex[None, :]
    r_apex = np.sqrt(x_apex * x_apex + d_perp * d_perp)
    to_apex = x_apex[..., None] * v_hat[None, :, :] + d_perp[..., None] * n_perp
    g = np.where(
        beyond[..., None],
        to_apex / np.maximum(r_apex, 1e-12)[..., None],
        cb[None, :, None] * v_hat[None, :, :] + sb[None, :, None] * n_perp,
    )
    h = np.where(beyond, r_apex, cb * d_par + sb * d_perp - R)
    g_u = g
    if safety.hull_lateral:
        g_u = g - (~beyond)[..., None] * (cb[None, :, None] * v_hat[None, :, :])
    return BarrierFamily(g=g, h=h, valid=(speed > STATIC_SPEED)[None, :] & (tau > 0.0), g_u=g_u)


def assemble_rows(families: Sequence[BarrierFamily], J, JPJ, vel, safety: SafetyParams):
    """The rows of the pairs under the activation distance, family by family.

    For each pair, sigma = sqrt(g^T J P J^T g) is the first-order std of g^T p
    from the EKF covariance and h = h_geo - k sigma (k = safety.uncertainty_k:
    more room where the estimate is unsure); the pair is a row where
    h < safety.activation: (J^T g_u)^T u >= g^T v - alpha h, i.e.
    dh/dt >= -alpha h with v the obstacle's velocity. J (K, M, 3, 3N), JPJ
    (K, M, 3, 3), vel (M, 3). Returns (A (m, 3N), b (m,))."""
    k_sig, alpha, act = float(safety.uncertainty_k), float(safety.alpha), float(safety.activation)
    A_out, b_out = [], []
    for f in families:
        sig = np.sqrt(np.maximum(np.einsum("kmi,kmij,kmj->km", f.g, JPJ, f.g), 0.0))
        h = f.h - k_sig * sig
        mask = f.valid & (h < act)
        A_out.append(np.einsum("kmij,kmi->kmj", J, f.g_u)[mask])
        b_out.append((np.einsum("kmi,mi->km", f.g, vel) - alpha * h)[mask])
    return np.concatenate(A_out), np.concatenate(b_out)


def barrier_rows(
    q_hat,
    P,
    obstacles: Sequence[ObstacleState],
    robot: RobotParams,
    safety: SafetyParams,
    closest_xi,
    unc_bound=math.inf,
):
    """Control-barrier constraints A u >= b of the safety filter, for the
    (point, obstacle) pairs whose barrier value h is under ``safety.activation``.

    Points: the N_BODY_POINTS backbone points of each segment
    (:func:`body_xi`, xi = k + 0.05 .. k + 1 on segment k) against every
    obstacle and obstacle j's continuous closest point ``closest_xi[j]`` (from
    geometry.closest_points) against obstacle j, all on the estimate q_hat.
    For a point p(xi) with Jacobian J (eq. 6) and an obstacle (centre c,
    estimated velocity v, radius r), R = body radius + r + safety.margin:

    1. the sphere (:func:`sphere_family`), every obstacle;
    2. the look-ahead hull (:func:`hull_family`), moving obstacles with
       safety.lookahead > 0: a point in a moving obstacle's path steps aside
       before it arrives instead of retreating ahead of it;
    3. its cross-section stretched by safety.hull_stretch and one side per
       obstacle (:func:`hull_cross_section`, :func:`hull_side`); for
       1 < N <= ROOM_MAX_SEGMENTS the side is checked against the arm's room
       on it (:func:`side_room` over :func:`box_vertex_points`,
       :func:`reachable_side`);
    4. safety.hull_lateral: the side rows credit only motion across the path.

    Each family's rows are g^T (J u - v) >= -alpha h with the uncertainty
    margin (:func:`assemble_rows`). ``unc_bound`` bounds k sigma over the
    points (plan_safe passes twice the tip's): when no geometric h is under
    activation + unc_bound the Jacobians are not computed and no rows are
    returned. Pinned by tests/test_planning.py (the look-ahead, one-side and
    lateral-credit tests).

    q_hat (3N,), P (3N, 3N) for the N segments of ``robot``. Returns
    (A (m, 3N), b (m,), h_min = the smallest sphere h without the
    uncertainty margin).
    """
    centres, vel, radii = obstacle_arrays(obstacles)
    m = centres.shape[0]
    d = offsets(robot)
    xi = np.concatenate([body_xi(robot.n_segments), np.asarray(closest_xi, dtype=float)])
    pts = kinematics.position(q_hat, xi, d)  # (N N_BODY_POINTS + M, 3)
    R = robot.radius + radii + safety.margin  # (M,)

    # geometry first (positions only): sphere and hull values without the uncertainty margin
    diff = body_grid(pts, m) - centres[None, :, :]  # (K, M, 3)
    families = [sphere_family(diff, R)]
    frame = hull_frame(vel)
    if safety.lookahead > 0.0 and np.any(frame.speed > STATIC_SPEED):
        room = None
        if 1 < robot.n_segments <= ROOM_MAX_SEGMENTS and safety.hull_stretch > 0.0:
            room = side_room(box_vertex_points(robot), centres, frame, R, safety.hull_stretch)
        d_par, d_perp, n_perp = hull_cross_section(diff, frame, R, safety.hull_stretch, room)
        families.append(hull_family(d_par, d_perp, n_perp, frame, R, safety))
    h_min = float(np.min(families[0].h))
    # the uncertainty margin only lowers h: no row can be active without this
    act = float(safety.activation)
    if not any(np.any(f.valid & (f.h < act + unc_bound)) for f in families):
        return np.zeros((0, np.shape(q_hat)[-1])), np.zeros(0), h_min

    J = kinematics.jacobian(q_hat, xi, d)  # (N N_BODY_POINTS + M, 3, 3N)
    JPJ = J @ P @ np.swapaxes(J, -1, -2)
    A, b = assemble_rows(families, body_grid(J, m), body_grid(JPJ, m), vel, safety)
    return A, b, h_min
