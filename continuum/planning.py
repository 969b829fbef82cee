"""Planners: tendon speeds from the EKF estimate (eq. 23-29).

Every planner sees only the estimate (eq. 28), never the truth.

- ``paper``: eq. (26), (27), (29) as printed: rho from the obstacle's centre
  to the closest PSP, plain inverses, the closest obstacle only.
- ``safe``: the paper's field (surface distances, continuous closest points,
  damped inverses, every obstacle) as the nominal command, then a
  control-barrier QP safety filter with a look-ahead for moving obstacles and
  the tendon speed/length bounds; u = 0 until the estimate has converged.
  See :func:`plan_safe`.
- ``none``: u = 0 (estimation only, Fig. 5).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from . import geometry, kinematics
from .params import FieldParams, RobotParams, SafetyParams

__all__ = [
    "ObstacleState",
    "PlanResult",
    "Planner",
    "attractive_velocity",
    "repulsive_velocity",
    "plan_paper",
    "plan_none",
    "plan_safe",
    "nominal_command",
    "barrier_rows",
    "solve_safety_qp",
    "dls_solve",
    "dls_lambda",
    "speed_limited",
    "speed_bounds",
    "scale_into_box",
]


@dataclass(frozen=True)
class ObstacleState:
    """What the planner knows of one obstacle at this tick (from the tracker)."""

    position: np.ndarray
    """Centre, (3,), m."""
    velocity: np.ndarray
    """Estimated velocity, (3,), m/s."""
    radius: float
    """m."""


@dataclass(frozen=True)
class PlanResult:
    """One tick's plan."""

    u: np.ndarray
    """Commanded tendon speeds, (3,), m/s."""
    v_att: np.ndarray
    """Attractive tip velocity, eq. (26), (3,), m/s."""
    v_rep: np.ndarray
    """Repulsive velocity at the active point, eq. (27), (3,), m/s."""
    psp_points: np.ndarray
    """Estimated PSP positions, eq. (28), (n, 3), m."""
    active_psp: Optional[int] = None
    """Index into ``FieldParams.psp`` of the PSP closest to an obstacle."""
    active_xi: Optional[float] = None
    """Backbone parameter where the repulsion acts (a PSP in ``paper``, the
    continuous closest point in ``safe``)."""
    clearance_est: Optional[float] = None
    """Clearance the planner believes in (its own distance measure), m."""
    status: str = "ok"
    """``ok``, ``hold: ...`` (safe planner waiting for the estimate), ..."""
    active_constraints: int = 0
    """Barrier constraints in force (safe planner)."""
    extras: dict = field(default_factory=dict)
    """Planner-specific diagnostics (numbers only)."""


def attractive_velocity(p_tip, p_target, c):
    """Eq. (26): v = -c (p - p_d)."""
    return -float(c) * (np.asarray(p_tip, dtype=float) - np.asarray(p_target, dtype=float))


def repulsive_velocity(rho, direction, eta, rho0):
    """Eq. (27): v = eta (1/rho - 1/rho0) (1/rho^2) d rho/d p inside rho0, else 0.

    ``direction`` is d rho / d p, the unit vector from the obstacle to the
    point. ``rho`` must be positive (the caller decides what rho measures).
    """
    rho = float(rho)
    if rho >= rho0:
        return np.zeros(3)
    if rho <= 0.0:
        raise ValueError(f"rho must be positive inside the influence distance; got {rho}")
    return float(eta) * (1.0 / rho - 1.0 / float(rho0)) / (rho * rho) * np.asarray(direction, dtype=float)


def plan_none(q_hat, psp) -> PlanResult:
    """u = 0: estimation only."""
    z = np.zeros(3)
    return PlanResult(u=z, v_att=z, v_rep=z, psp_points=kinematics.position(q_hat, np.asarray(psp)))


def plan_paper(q_hat, target, obstacles: Sequence[ObstacleState], robot: RobotParams, fieldp: FieldParams) -> PlanResult:
    """Eq. (29) as printed: u = J_e^-1 v_att + J_a^-1 v_rep.

    v_att from eq. (26) at the estimated tip toward ``target`` (zero when
    there is no target); v_rep from eq. (27) with rho the distance from the
    *centre* of the closest obstacle to the closest PSP; J_e and J_a the
    Jacobians (eq. 6) at the tip and at that PSP, inverted plainly.
    """
    psp = np.asarray(fieldp.psp, dtype=float)
    pts = kinematics.position(q_hat, psp, robot.d)
    p_tip = kinematics.position(q_hat, 1.0, robot.d)
    v_att = np.zeros(3) if target is None else attractive_velocity(p_tip, target, fieldp.c)
    u = np.linalg.solve(kinematics.jacobian(q_hat, 1.0, robot.d), v_att)
    v_rep = np.zeros(3)
    active = None
    rho_min = None
    if obstacles:
        centres = np.array([o.position for o in obstacles])
        dist = np.linalg.norm(pts[:, None, :] - centres[None, :, :], axis=-1)  # (n_psp, M)
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        rho_min = float(dist[i, j])
        active = int(i)
        if 0.0 < rho_min < fieldp.rho0:
            direction = (pts[i] - centres[j]) / rho_min
            v_rep = repulsive_velocity(rho_min, direction, fieldp.eta, fieldp.rho0)
            u = u + np.linalg.solve(kinematics.jacobian(q_hat, psp[i], robot.d), v_rep)
    return PlanResult(
        u=u,
        v_att=v_att,
        v_rep=v_rep,
        psp_points=pts,
        active_psp=active,
        active_xi=None if active is None else float(psp[active]),
        clearance_est=rho_min,
    )


class Planner:
    """Holds the planner's settings and any state it keeps between ticks.

    ``plan`` is called once per tick by the simulation with the estimate and
    what the trackers report; it returns a :class:`PlanResult`.
    """

    def __init__(self, robot: RobotParams, fieldp: FieldParams, safety: SafetyParams):
        self.robot = robot
        self.field = fieldp
        self.safety = safety

    def plan(
        self,
        mode: str,
        q_hat,
        P,
        target,
        target_velocity,
        obstacles: Sequence[ObstacleState],
        dt: float,
        converged: bool,
    ) -> PlanResult:
        if mode == "none":
            return plan_none(q_hat, self.field.psp)
        if mode == "paper":
            return plan_paper(q_hat, target, obstacles, self.robot, self.field)
        if mode == "safe":
            return plan_safe(q_hat, P, target, target_velocity, obstacles, self.robot, self.field, self.safety, dt, converged)
        raise ValueError(f"planner must be one of 'safe', 'paper', 'none'; got {mode!r}")


# --------------------------------------------------------------------------
# the ``safe`` planner: building blocks

#: Body points constrained by the safety filter, besides each obstacle's
#: continuous closest point: 20 backbone points from xi = 0.05 to the tip (5 mm
#: apart on a 100 mm segment; closer than the 5 mm obstacle radius).
N_BODY_POINTS = 20
#: Smallest surface distance eq. (27) is evaluated at, m: the printed formula
#: is singular at contact and undefined inside it.
RHO_FLOOR = 1e-4
#: Tikhonov weight on ||u - u_nom||^2 in the filter's objective, relative to
#: ||J_tip (u - u_nom)||^2 (J_tip's singular values are about 0.6 .. 3).
QP_REGULARISER = 1e-3
#: Weight of the slack's square in the filter's objective (the slack is in
#: units of the speed limit, the tip term in (speed limit)^2): large enough that
#: the slack is used only when the barrier constraints cannot all be met.
QP_SLACK_WEIGHT = 1e5
#: Below this estimated speed an obstacle counts as static (no look-ahead), m/s.
STATIC_SPEED = 1e-6

_BODY_XI = np.linspace(0.05, 1.0, N_BODY_POINTS)
_BODY_XI.flags.writeable = False
#: Backbone samples of the cheap screen (plus the tip): any backbone point is
#: within arc length L/8 of one of them.
_SCREEN_XI = (0.0, 0.25, 0.5, 0.75)


def dls_solve(J, v, lam):
    """Damped least squares: J^T (J J^T + lam^2 I)^-1 v.

    J (..., 3, 3), v (..., 3); lam >= 0 (lam = 0 and an invertible J give
    J^-1 v). Equals the minimiser of |J x - v|^2 + lam^2 |x|^2: near a
    singular direction of J (a point near the base, whose lateral singular
    values shrink like xi^2) the gain sigma/(sigma^2 + lam^2) stays below
    1/(2 lam) instead of growing like 1/sigma.
    """
    J = np.asarray(J, dtype=float)
    v = np.asarray(v, dtype=float)
    A = J @ np.swapaxes(J, -1, -2) + (float(lam) ** 2) * np.eye(3)
    y = np.linalg.solve(A, v[..., None])[..., 0]
    return np.einsum("...ji,...j->...i", J, y)


def dls_lambda(J_tip, damping):
    """The damping lambda of :func:`dls_solve` for a relative ``damping``.

    J = dp/dq is dimensionless (m of point motion per m of tendon), but its
    size depends on the arm (d, length) and on xi. lambda is therefore
    ``damping`` times the RMS singular value of the tip Jacobian,
    sqrt(trace(J J^T) / 3) (about 2.5 at the straight 100 mm pose), so the
    damping is a fraction of the tip's own gain: with damping 0.01 the tip
    servo is changed by < 0.3 %, a point at xi = 0.05 is damped hard.
    """
    J_tip = np.asarray(J_tip, dtype=float)
    return float(damping) * math.sqrt(float(np.sum(J_tip * J_tip)) / 3.0)


def speed_limited(u, speed_max):
    """Scale the whole command so that no tendon exceeds ``speed_max``
    (infinity norm), keeping its direction; returns (u, scale <= 1)."""
    u = np.asarray(u, dtype=float)
    peak = float(np.max(np.abs(u)))
    if peak <= speed_max or peak == 0.0:
        return u.copy(), 1.0
    k = float(speed_max) / peak
    return u * k, k


def speed_bounds(q_hat, robot: RobotParams, dt):
    """Per-tendon bounds (lo, hi) on u, m/s: the speed limit and the length
    limits one tick ahead, (q_min - q_hat)/dt <= u <= (q_max - q_hat)/dt,
    clipped to +-speed_max; lo is clamped so it never exceeds hi."""
    q_hat = np.asarray(q_hat, dtype=float)
    v = float(robot.speed_max)
    lo = np.clip((robot.q_min - q_hat) / dt, -v, v)
    hi = np.clip((robot.q_max - q_hat) / dt, -v, v)
    return np.minimum(lo, hi), hi


def _in_box(u, lo, hi, tol=0.0):
    return bool(np.all(u >= lo - tol) and np.all(u <= hi + tol))


def scale_into_box(u, lo, hi):
    """The largest t u (t in [0, 1]) inside [lo, hi] when 0 is inside the box
    (direction kept); otherwise u clipped into the box."""
    u = np.asarray(u, dtype=float)
    if not (np.all(lo <= 0.0) and np.all(hi >= 0.0)):
        return np.clip(u, lo, hi)
    t = 1.0
    for ui, l, h in zip(u.tolist(), lo.tolist(), hi.tolist()):
        if ui > h:
            t = min(t, h / ui)
        elif ui < l:
            t = min(t, l / ui)
    return u * max(t, 0.0)


def _points(q, xis, d):
    """Backbone points at a few xi, (n, 3) (scalar fast path: for 1-5 points
    a Python loop of kinematics.position is cheaper than the array path)."""
    return np.array([kinematics.position(q, float(x), d) for x in xis]).reshape(-1, 3)


def _obstacle_arrays(obstacles: Sequence[ObstacleState]):
    """(centres (M, 3), velocities (M, 3), radii (M,)) of the tracked obstacles."""
    centres = np.array([o.position for o in obstacles], dtype=float).reshape(-1, 3)
    vel = np.array([o.velocity for o in obstacles], dtype=float).reshape(-1, 3)
    radii = np.array([o.radius for o in obstacles], dtype=float).reshape(-1)
    return centres, vel, radii


def nominal_command(q_hat, target, target_velocity, obstacles: Sequence[ObstacleState], robot: RobotParams,
                    fieldp: FieldParams, lam, J_tip, p_tip, closest=None):
    """The ``safe`` planner's nominal command: the paper's field, as an engineer would evaluate it.

    v_att = -c (p_tip - p_d) + dp_d/dt: eq. (26) at the estimated tip plus the
    target's velocity as feed-forward (so a moving target, Fig. 6, is tracked
    without lag). For each obstacle j: eq. (27) with rho_j the surface-to-surface
    distance (centre distance minus body and obstacle radii, floored at
    RHO_FLOOR) at its continuous closest backbone point xi_j, direction from the
    obstacle's centre to that point. u = DLS(J_tip) v_att + sum_j DLS(J(xi_j)) v_rep_j
    (eq. 29 with damped inverses, every obstacle counted).

    ``closest`` is (xi (M,), points (M, 3), distance (M,)) from
    :func:`continuum.geometry.closest_points` (computed here when None).
    Returns (u_nom (3,), v_att (3,), v_rep (3,) = the sum of the repulsive
    velocities, rho (M,) surface distances).
    """
    v_att = np.zeros(3)
    if target is not None:
        v_att = attractive_velocity(p_tip, target, fieldp.c)
        if target_velocity is not None:
            v_att = v_att + np.asarray(target_velocity, dtype=float)
    u = dls_solve(J_tip, v_att, lam)
    v_rep_sum = np.zeros(3)
    rho = np.zeros(0)
    if obstacles:
        centres, _, radii = _obstacle_arrays(obstacles)
        if closest is None:
            closest = geometry.closest_points(q_hat, centres, robot.d)
        xi_c, p_c, dist = closest
        rho = dist - robot.radius - radii
        for j in np.nonzero(rho < fieldp.rho0)[0].tolist():  # obstacles, not body points: a handful
            direction = (p_c[j] - centres[j]) / max(float(dist[j]), 1e-12)
            v_rep = repulsive_velocity(max(float(rho[j]), RHO_FLOOR), direction, fieldp.eta, fieldp.rho0)
            u = u + dls_solve(kinematics.jacobian(q_hat, float(xi_c[j]), robot.d), v_rep, lam)
            v_rep_sum = v_rep_sum + v_rep
    return u, v_att, v_rep_sum, rho


def barrier_rows(q_hat, P, obstacles: Sequence[ObstacleState], robot: RobotParams, safety: SafetyParams, closest_xi,
                 unc_bound=math.inf):
    """Control-barrier constraints A u >= b of the safety filter, for the body
    points whose barrier value h is under ``safety.activation``.

    Body points: N_BODY_POINTS backbone points (xi = 0.05 .. 1) plus each
    obstacle's continuous closest point (``closest_xi``, from
    geometry.closest_points), all on the estimate q_hat. For a point p(xi) with
    Jacobian J (eq. 6) and an obstacle (centre c, estimated velocity v, radius r),
    R = body radius + r + safety.margin and

    1. sphere: h = |p - c| - R - k sigma, n = (p - c)/|p - c|; the constraint
       dh/dt >= -alpha h reads n^T (J u - v) >= -alpha h (velocity-aware: an
       approaching obstacle demands that the point moves away at least as fast);
    2. look-ahead hull, for a moving obstacle: h = distance to the convex hull
       of the inflated sphere and an apex point R + |v| T ahead of the centre
       (T = safety.lookahead), for the points whose nearest hull point is on
       its conical side or at the apex (elsewhere it is the sphere, row 1).
       On the side, with cos b = R / (R + |v| T) and d_par, d_perp the point's
       coordinates along and across the line of travel,
       h = cos b d_par + sin b d_perp - R, gradient g = cos b v_hat + sin b n_perp,
       and the constraint g^T (J u - v) >= -alpha h reads
       g^T J u >= cos b |v| - alpha h. Why: with the sphere alone a point in
       the obstacle's path keeps h >= 0 only by retreating at the obstacle's
       speed (n is along the path) and slides off sideways at the exponential
       rate |v| / R, so a head-on crossing pushes the arm into its length
       limits and the obstacle catches it (measured: collisions in
       obstacle-mid-x and -mid-y). The hull's side is steep (its gradient
       mostly across the path), so the point steps aside by R - d_perp during
       the T + R/|v| seconds before the obstacle arrives. The hull contains
       the sphere and meets it tangentially, so h is continuous with a
       continuous gradient; for a static obstacle it is the sphere. A point
       exactly on the line (d_perp < 1e-9 m) steps to the side v_hat x z.
    3. the hull's cross-section, with safety.hull_stretch > 0 (the default):
       d_perp is measured in coordinates (a, c) across the path, a along the
       horizontal side = v_hat x z, c along up = v_hat x side (vertical for
       horizontal travel), with |c| reduced by beta = hull_stretch R (floored
       at 0), so a point within beta of the path's height counts as level
       with it; and the obstacle picks one side s for the whole body: the
       sign of the summed a of the body points level with the path (|c| <
       beta) and ahead of it (each point its own side when there are none).
       On side s, d_perp = sqrt(a_s^2 + c_ex^2) (a_s = s a >= 0); on the other
       side d_perp = |c_ex| - |a_s| (continuous at a = 0, decreasing into the
       wrong side, gradient toward side s), and n_perp its gradient. Why: the
       round hull sends each point to its own side of the path, including
       up or down, but the body spans the path's height from its fixed base,
       so a point just below the path cannot duck under it (its neighbours
       are in the way) and the points of a head-on crossing split between
       the sides; measured: random_crossings(1, 40, feasible_only=True)'s
       crossing-1-35, head-on 3.9 mm off the backbone at xi 0.51, collided
       (-0.71 mm) although a pose 4 mm clear exists on either side.
    4. with safety.hull_lateral (the default) the side rows' control part is
       sin b n_perp^T J u, without the along-path term cos b v_hat^T J u
       (the constraint still demands cos b |v| - alpha h, from the obstacle's
       motion): running ahead of the obstacle would satisfy the full row,
       but only until the tendon-length limits stop the body, which the
       one-step filter does not see; the row now credits only stepping
       across. (The apex region keeps its full gradient.)

    sigma = sqrt(g^T J P J^T g) is the std of g^T p from the EKF covariance
    (first order), k = safety.uncertainty_k: the barrier keeps k sigma more
    room where the estimate is unsure.

    ``unc_bound`` bounds k sigma over the body points (plan_safe passes twice
    the tip's): when no geometric h is under activation + unc_bound the
    Jacobians are not computed and no rows are returned.

    Returns (A (m, 3), b (m,), h_min = the smallest sphere h without the
    uncertainty margin).
    """
    centres, vel, radii = _obstacle_arrays(obstacles)
    xi = np.concatenate([_BODY_XI, np.asarray(closest_xi, dtype=float)])
    pts = kinematics.position(q_hat, xi, robot.d)  # (K, 3)
    R = robot.radius + radii + safety.margin  # (M,)
    k_sig, alpha, act = float(safety.uncertainty_k), float(safety.alpha), float(safety.activation)

    # geometry first (positions only): sphere and hull values without the uncertainty margin
    diff = pts[:, None, :] - centres[None, :, :]  # (K, M, 3)
    dist = np.sqrt(np.einsum("kmi,kmi->km", diff, diff))
    n = diff / np.maximum(dist, 1e-12)[..., None]
    geo = [(n, dist - R[None, :], np.ones(dist.shape, dtype=bool), n)]
    speed = np.sqrt(np.einsum("mi,mi->m", vel, vel))
    if safety.lookahead > 0.0 and np.any(speed > STATIC_SPEED):
        v_hat = vel / np.maximum(speed, STATIC_SPEED)[:, None]
        side = np.stack([v_hat[:, 1], -v_hat[:, 0], np.zeros_like(speed)], axis=-1)  # v_hat x z
        side_n = np.sqrt(side[:, 0] ** 2 + side[:, 1] ** 2)
        side = np.where(side_n[:, None] > 1e-6, side / np.maximum(side_n, 1e-6)[:, None], np.array([1.0, 0.0, 0.0]))
        d_par = np.einsum("kmi,mi->km", diff, v_hat)
        perp = diff - d_par[..., None] * v_hat[None, :, :]
        # cross-section coordinates: a along side (horizontal), c along up = v_hat x side; the
        # cross-section is stretched along up by beta = hull_stretch R (a point within beta of the
        # path's height counts as level with it: the body spans the height, it cannot duck)
        up = np.cross(v_hat, side)  # (M, 3), unit
        a = np.einsum("kmi,mi->km", perp, side)
        c = np.einsum("kmi,mi->km", perp, up)
        beta = float(safety.hull_stretch) * R  # (M,)
        c_ex = np.maximum(np.abs(c) - beta[None, :], 0.0) * np.sign(c)
        if safety.hull_stretch > 0.0:
            # one side per obstacle: the side of the mean offset of the body points level with the
            # path and ahead of it (none: each point keeps its own side)
            band = (np.abs(c) < beta[None, :]) & (d_par > 0.0)
            a_band = np.sum(np.where(band, a, 0.0), axis=0)
            s_side = np.where(np.any(band, axis=0), np.where(a_band >= 0.0, 1.0, -1.0), 0.0)  # (M,)
            s_pt = np.where(s_side[None, :] != 0.0, s_side[None, :], np.where(a >= 0.0, 1.0, -1.0))  # (K, M)
        else:
            s_pt = np.where(a >= 0.0, 1.0, -1.0)
        a_s = s_pt * a  # >= 0 on the chosen side
        a_pos = np.maximum(a_s, 0.0)
        w_side = s_pt[..., None] * side[None, :, :]  # (K, M, 3)
        r_good = np.sqrt(a_pos * a_pos + c_ex * c_ex)
        wrong = a_s < 0.0
        # chosen side: distance in the stretched cross-section; wrong side: |c_ex| - |a| (continuous at
        # a = 0, decreasing into the wrong side, gradient toward the chosen side)
        d_perp = np.where(wrong, np.abs(c_ex) + a_s, r_good)
        n_good = np.where(r_good[..., None] > 1e-9,
                          (a_pos[..., None] * w_side + c_ex[..., None] * up[None, :, :]) / np.maximum(r_good, 1e-9)[..., None],
                          w_side)
        n_wrong = w_side + np.sign(c_ex)[..., None] * up[None, :, :]
        n_perp = np.where(wrong[..., None], n_wrong, n_good)
        apex = R + speed * float(safety.lookahead)  # (M,)
        cb = R / apex
        sb = np.sqrt(1.0 - cb * cb)
        # along the side from the tangent point R (cos b, sin b) (tau = 0) to the apex (tau = side_len)
        # (static obstacles have apex = R and side_len 0; their hull rows are masked off below)
        side_len = np.maximum(np.sqrt(apex * apex - R * R), 1e-12)
        tau = ((d_par - R * cb) * (apex - R * cb) - (d_perp - R * sb) * R * sb) / side_len
        beyond = tau >= side_len
        x_apex = d_par - apex[None, :]
        r_apex = np.sqrt(x_apex * x_apex + d_perp * d_perp)
        to_apex = x_apex[..., None] * v_hat[None, :, :] + d_perp[..., None] * n_perp
        g = np.where(beyond[..., None], to_apex / np.maximum(r_apex, 1e-12)[..., None],
                     cb[None, :, None] * v_hat[None, :, :] + sb[None, :, None] * n_perp)
        h_hull = np.where(beyond, r_apex, cb * d_par + sb * d_perp - R)
        g_u = g
        if safety.hull_lateral:  # the side rows' control part without the along-path term
            g_u = g - (~beyond)[..., None] * (cb[None, :, None] * v_hat[None, :, :])
        geo.append((g, h_hull, (speed > STATIC_SPEED)[None, :] & (tau > 0.0), g_u))
    h_min = float(np.min(geo[0][1]))
    # the uncertainty margin only lowers h: no row can be active without this
    if not any(np.any(valid & (h < act + unc_bound)) for _, h, valid, _ in geo):
        return np.zeros((0, 3)), np.zeros(0), h_min

    J = kinematics.jacobian(q_hat, xi, robot.d)  # (K, 3, 3)
    JPJ = J @ P @ np.swapaxes(J, -1, -2)  # (K, 3, 3)
    A_out, b_out = [], []
    for g, h_geo, valid, g_u in geo:
        sig = np.sqrt(np.maximum(np.einsum("kmi,kij,kmj->km", g, JPJ, g), 0.0))
        h = h_geo - k_sig * sig
        mask = valid & (h < act)
        A_out.append(np.einsum("kij,kmi->kmj", J, g_u)[mask])  # J^T g (g_u: see hull_lateral)
        b_out.append((np.einsum("kmi,mi->km", g, vel) - alpha * h)[mask])
    return np.concatenate(A_out), np.concatenate(b_out), h_min



def solve_safety_qp(J_tip, u_nom, A, b, lo, hi, speed_max):
    """The safety filter: min ||J_tip (u - u_nom)||^2 + eps ||u - u_nom||^2 + w s^2
    subject to A u + s >= b, s >= 0, lo <= u <= hi (quadprog, Goldfarb-Idnani).

    One slack s, shared by the barrier rows and heavily penalised (w =
    QP_SLACK_WEIGHT), keeps the program feasible when the barriers cannot all
    be met within the bounds (an obstacle low on the body, where the arm cannot
    move sideways): it then returns the bounded command that violates them
    least. The variables are scaled by the speed limit (u = speed_max x) so the
    program is well conditioned. Returns (u (3,), slack in m/s).
    Raises ValueError (from quadprog) if it fails.
    """
    import quadprog  # local import: only the filter needs it

    vmax = float(speed_max)
    H = J_tip.T @ J_tip
    H = H + QP_REGULARISER * (np.trace(H) / 3.0) * np.eye(3)
    G = np.zeros((4, 4))
    G[:3, :3] = H
    G[3, 3] = QP_SLACK_WEIGHT
    a = np.zeros(4)
    a[:3] = H @ (u_nom / vmax)
    m = A.shape[0]
    C = np.zeros((4, m + 7))
    bb = np.zeros(m + 7)
    C[:3, :m] = A.T
    C[3, :m] = 1.0
    bb[:m] = b / vmax
    C[3, m] = 1.0  # s >= 0
    C[:3, m + 1:m + 4] = np.eye(3)
    bb[m + 1:m + 4] = lo / vmax
    C[:3, m + 4:m + 7] = -np.eye(3)
    bb[m + 4:m + 7] = -hi / vmax
    x = quadprog.solve_qp(G, a, C, bb, 0)[0]
    u = np.clip(x[:3] * vmax, lo, hi)  # remove round-off outside the box
    return u, max(float(x[3]), 0.0) * vmax


def _fallback_command(A, b, lo, hi, u_nom):
    """When the QP fails: move along the gradient of the most violated barrier
    row (its a_i = J^T n increases that clearance fastest per unit u) as fast as
    the bounds allow; with no rows, the nominal scaled into the box."""
    if A.shape[0] == 0:
        return scale_into_box(u_nom, lo, hi)
    i = int(np.argmax(b - A @ np.clip(u_nom, lo, hi)))
    a = A[i]
    norm = float(np.max(np.abs(a)))
    if not np.isfinite(norm) or norm == 0.0:
        return np.zeros(3) if (np.all(lo <= 0) and np.all(hi >= 0)) else np.clip(np.zeros(3), lo, hi)
    return scale_into_box(a / norm * float(np.max(np.abs(np.concatenate([lo, hi])))), lo, hi)


def plan_safe(q_hat, P, target, target_velocity, obstacles, robot, fieldp, safety, dt, converged) -> PlanResult:
    """The ``safe`` planner: the paper's field as a nominal command, then a
    control-barrier safety filter, all on the EKF estimate (eq. 28).

    Choices, in the order they are applied (the README cites this list):

    1. Convergence gate (section IV.C: the paper assumes the obstacle is far
       while the EKF settles, because a repulsion computed from a wrong
       estimate "does not correspond to a real avoid-the-obstacle behavior").
       While ``converged`` is False (the simulation's test on the tip std from
       P and the windowed NIS) the command is u = 0, status
       ``hold: estimate not converged``. A non-finite estimate also holds.
    2. Nominal command (:func:`nominal_command`): eq. (26) at the estimated tip
       plus the target velocity as feed-forward; eq. (27) with rho the
       surface-to-surface distance at each obstacle's continuous closest
       backbone point (continuum.geometry), summed over every obstacle; both
       mapped through damped least squares J^T (J J^T + lambda^2 I)^-1 with
       lambda = safety.damping x the tip Jacobian's RMS singular value
       (:func:`dls_lambda`). The PSPs stay the configured points: they are
       reported (``psp_points``, ``active_psp`` = the PSP closest to any
       obstacle's surface) but the repulsion acts at the continuous closest
       point (``active_xi``), which the listed PSPs miss between them.
    3. Speed limit on the nominal: the whole vector is scaled so that no tendon
       exceeds robot.speed_max (:func:`speed_limited`), keeping its direction.
    4. Safety filter (:func:`barrier_rows`, :func:`solve_safety_qp`): when a body
       point's barrier value is under safety.activation, a 4-variable QP
       (u and one slack) finds the command whose tip velocity is closest to
       the nominal's, subject to n^T (J(xi) u - v_obs) >= -alpha h at ~20 body
       points plus the closest points (h = clearance - margin - k sigma from P;
       v_obs the obstacle's estimated velocity), the look-ahead hull rows for
       moving obstacles (the scenarios showed them necessary: with the sphere
       rows alone a head-on obstacle pushes the body ahead of it into the
       tendon limits and catches it; the hull's cross-section is stretched
       vertically, sends the whole body to one side and credits only motion
       across the path: see :func:`barrier_rows`, items 3 and 4), and the
       per-tendon bounds from the speed limit and the length limits one tick
       ahead (:func:`speed_bounds`). The field alone
       cannot guarantee anything (measured: Table I gains collide in every
       built-in obstacle scenario; with 3 tendons and a 3-D tip target the
       attraction and the repulsion fight); the barrier keeps the estimated
       clearance above the margin whenever the bounds allow it, and the
       nominal still decides everything the constraints leave free.
    5. Nothing near (no barrier active) and the nominal within the bounds: no
       QP, u = the nominal. The nominal outside the length bounds: the same QP
       without barrier rows (the tip motion closest to the nominal's that the
       length limits allow, instead of stopping all tendons).
    6. The QP fails (quadprog ValueError) or returns something non-finite:
       :func:`_fallback_command` (move along the most violated barrier's
       gradient within the bounds; the full gradient, also with
       safety.hull_lateral), status ``fallback: ...``. Never NaN.

    Cost: an obstacle farther than the field's rho0 and the filter's reach
    (activation + margin + uncertainty + |v| lookahead) from a 5-sample
    screen of the backbone (every backbone point is within L/8 of a sample)
    skips the closest-point search, the barrier and the QP; ``clearance_est``
    and ``active_xi`` are then the screen's (over-estimating the clearance by
    at most L/8), otherwise the continuous closest point's.

    Only the estimate (q_hat, P) and the trackers' obstacle states are read,
    never the truth.
    """
    psp = fieldp.psp
    q_hat = np.asarray(q_hat, dtype=float)
    P = np.asarray(P, dtype=float)
    zero = np.zeros(3)
    if not (q_hat.shape == (3,) and np.all(np.isfinite(q_hat)) and P.shape == (3, 3) and np.all(np.isfinite(P))):
        return PlanResult(u=zero, v_att=zero, v_rep=zero, psp_points=np.zeros((len(psp), 3)),
                          status="hold: estimate not finite")
    d = robot.d
    psp_points = _points(q_hat, psp, d)
    if not converged:
        return PlanResult(u=zero, v_att=zero, v_rep=zero, psp_points=psp_points, status="hold: estimate not converged")

    p_tip = kinematics.position(q_hat, 1.0, d)
    J_tip = kinematics.jacobian(q_hat, 1.0, d)
    lam = dls_lambda(J_tip, safety.damping)
    closest = None
    active_psp = active_xi = clearance_est = None
    in_reach = False
    if obstacles:
        centres, vel, radii = _obstacle_arrays(obstacles)
        # cheap screen: 5 backbone samples; every backbone point is within L/8 of one
        screen = np.vstack([_points(q_hat, _SCREEN_XI, d), p_tip[None, :]])
        gap = np.linalg.norm(screen[:, None, :] - centres[None, :, :], axis=-1) - robot.radius - radii[None, :]
        speeds = np.sqrt(np.einsum("mi,mi->m", vel, vel))
        # the filter's rows can be active only this close (sphere: activation + margin + the
        # uncertainty margin, bounded with the tip's sensitivity; hull: + |v| T)
        unc = float(safety.uncertainty_k) * math.sqrt(max(float(np.trace(J_tip @ P @ J_tip.T)), 0.0))
        barrier_reach = safety.activation + safety.margin + unc + speeds * safety.lookahead
        psp_gap = np.linalg.norm(psp_points[:, None, :] - centres[None, :, :], axis=-1) - robot.radius - radii[None, :]
        active_psp = int(np.unravel_index(np.argmin(psp_gap), psp_gap.shape)[0])
        if np.any(np.min(gap, axis=0) - float(np.sum(q_hat)) / 24.0 < np.maximum(barrier_reach, fieldp.rho0)):
            closest = geometry.closest_points(q_hat, centres, d)
            xi_c, _, dist_c = closest
            surf = dist_c - robot.radius - radii
            j = int(np.argmin(surf))
            clearance_est, active_xi = float(surf[j]), float(xi_c[j])
            in_reach = bool(np.any(surf < barrier_reach))
        else:
            i_s, j_s = np.unravel_index(np.argmin(gap), gap.shape)
            clearance_est = float(gap[i_s, j_s])
            active_xi = (_SCREEN_XI + (1.0,))[int(i_s)]

    u_nom, v_att, v_rep, _ = nominal_command(q_hat, target, target_velocity, obstacles if closest is not None else (),
                                             robot, fieldp, lam, J_tip, p_tip, closest)
    u_nom, _ = speed_limited(u_nom, robot.speed_max)
    lo, hi = speed_bounds(q_hat, robot, dt)

    A = np.zeros((0, 3))
    b = np.zeros(0)
    extras = {"slack": 0.0, "qp": 0.0, "lambda": lam}
    if in_reach:
        A, b, extras["h_min"] = barrier_rows(q_hat, P, obstacles, robot, safety, closest[0], 2.0 * unc)
    common = dict(v_att=v_att, v_rep=v_rep, psp_points=psp_points, active_psp=active_psp, active_xi=active_xi,
                  clearance_est=clearance_est, active_constraints=int(A.shape[0]))
    if A.shape[0] == 0 and _in_box(u_nom, lo, hi):
        return PlanResult(u=u_nom, status="ok", extras=extras, **common)
    try:
        u, slack = solve_safety_qp(J_tip, u_nom, A, b, lo, hi, robot.speed_max)
        if not np.all(np.isfinite(u)):
            raise ValueError("non-finite solution")
    except ValueError as exc:
        if safety.hull_lateral and A.shape[0] > 0:
            # the fallback steps along the clearances' full gradients (their own rate of increase),
            # not the hull rows' across-the-path control part
            A, b, _ = barrier_rows(q_hat, P, obstacles, robot, dataclasses.replace(safety, hull_lateral=False),
                                   closest[0], 2.0 * unc)
        u = _fallback_command(A, b, lo, hi, u_nom)
        extras["qp"] = -1.0
        return PlanResult(u=u, status=f"fallback: QP failed ({exc}); stepping along the worst barrier's gradient",
                          extras=extras, **common)
    extras["qp"] = 1.0
    extras["slack"] = slack
    if A.shape[0] == 0:
        status = "ok: length limits"
    elif slack > 1e-5:
        status = f"filtered: barrier relaxed by {slack * 1e3:.2f} mm/s"
    else:
        status = "filtered"
    return PlanResult(u=u, status=status, extras=extras, **common)
