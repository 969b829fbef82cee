"""The ``safe`` planner of :mod:`continuum.planning.safe` for a batch of one-segment runs.

Each function is one step of :func:`continuum.planning.safe.plan_safe` written
for the layout of :mod:`continuum.batch` (the run axis last: a vector of B
runs is (3, B), a matrix (3, 3, B); the barrier's (point, obstacle) grid is
(K, M, B) with K = N_BODY_POINTS + 1), with products as fixed-order sums of
elementwise products, so a run's numbers do not depend on which runs share
its batch. One segment only (the runs of several segments go through the
simulation one by one).

What is vectorised: the screen and the closest points (:func:`screen`,
:func:`closest`), the nominal command with its repulsion, speed limit and
bounds (:func:`dls_command`, :func:`repulsion`, :func:`speed_limited`,
:func:`speed_bounds`), the barrier rows (:func:`barrier_rows` and its
families) and the test whether the nominal already satisfies them
(:func:`nominal_is_safe`): then the QP's optimum is the nominal itself (its
objective's unconstrained minimum, with slack 0), and no QP is solved. The
runs whose nominal violates a row or the bounds get the program of
:func:`continuum.planning.qp.solve_safety_qp` on their rows, its objective
built for the batch and quadprog called per run (:func:`qp_command`); a
failed QP is left to the caller (plan_safe's fallback).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from . import batch as _b
from .params import Scenario
from .planning.barriers import N_BODY_POINTS, STATIC_SPEED
from .planning.nominal import RHO_FLOOR
from .planning.qp import QP_REGULARISER, QP_SLACK_WEIGHT

__all__ = [
    "SCREEN_XI",
    "BODY_XI",
    "SafeParams",
    "screen",
    "barrier_reach",
    "closest",
    "dls_command",
    "repulsion",
    "speed_limited",
    "speed_bounds",
    "grid",
    "Family",
    "Frame",
    "sphere_family",
    "hull_frame",
    "hull_side",
    "hull_cross_section",
    "hull_family",
    "Rows",
    "assemble_rows",
    "barrier_rows",
    "nominal_is_safe",
    "qp_objective",
    "qp_command",
]

#: The screen's backbone samples of one segment, the tip last (planning.safe.screen_xi(1)).
SCREEN_XI = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
SCREEN_XI.flags.writeable = False
#: The barrier's body points of one segment (planning.barriers.body_xi(1)), (N_BODY_POINTS, 1).
BODY_XI = np.linspace(0.05, 1.0, N_BODY_POINTS)[:, None]
BODY_XI.flags.writeable = False


class SafeParams:
    """The safety settings of each run the batched filter reads besides those
    :class:`continuum.batch._Batch` holds, (B,) each."""

    PER_RUN = ("alpha", "activation", "margin", "hull_stretch", "hull_lateral")

    def __init__(self, scenarios: Sequence[Scenario]):
        get = lambda f: np.array([f(sc.safety) for sc in scenarios], dtype=float)  # noqa: E731
        self.alpha = get(lambda s: s.alpha)
        """Class-K gain, 1/s."""
        self.activation = get(lambda s: s.activation)
        """Rows are built under this barrier value, m."""
        self.margin = get(lambda s: s.margin)
        """Clearance kept beyond the two radii, m."""
        self.hull_stretch = get(lambda s: s.hull_stretch)
        self.hull_lateral = np.array([bool(sc.safety.hull_lateral) for sc in scenarios], dtype=bool)

    def keep(self, rows):
        """Keep only the runs ``rows`` (an index array), in that order."""
        for name in self.PER_RUN:
            setattr(self, name, getattr(self, name)[rows])


# --------------------------------------------------------------------------
# proximity


def screen(q, sd, td, centres, body_radius, obs_radius, reach, rho0):
    """The cheap screen of :func:`continuum.planning.safe.proximity`: whether
    some obstacle is nearer than max(reach, rho0) to one of the SCREEN_XI
    backbone samples, less the samples' longest gap ell/8 = sum(q)/24, (B,).

    q (3, B); centres (3, M, B); obs_radius, reach (M, B); the others (B,)."""
    pts = _b.point(q, sd, td, SCREEN_XI[:, None])  # (3, 5, B)
    gap = _b._norm(pts[:, :, None, :] - centres[:, None, :, :]) - body_radius - obs_radius[None]  # (5, M, B)
    longest_gap = (q[0] + q[1] + q[2]) / 24.0
    return np.any(np.min(gap, axis=0) - longest_gap < np.maximum(reach, rho0), axis=0)


def barrier_reach(tip_cov, obs_vel, k_unc, reach_base, lookahead):
    """The distance within which an obstacle can give a barrier row, as
    :func:`continuum.planning.safe.proximity` bounds it: activation + margin
    (``reach_base``) + unc + |v| lookahead, (M, B); and unc = k sqrt(trace(J_tip P
    J_tip^T)), (B,). tip_cov (3, 3, B) = J_tip P J_tip^T, obs_vel (3, M, B)."""
    unc = k_unc * np.sqrt(np.maximum(tip_cov[0, 0] + tip_cov[1, 1] + tip_cov[2, 2], 0.0))
    return reach_base + unc + _b._norm(obs_vel) * lookahead, unc


def closest(q, sd, td, centres, body_radius, obs_radius, reach):
    """The continuous closest points of :func:`continuum.planning.safe.proximity`
    (geometry.closest_points, as :func:`continuum.batch.closest_points`
    evaluates it): xi (M, B), centre distance (M, B), surface distance rho
    (M, B), and whether some obstacle's rho is under its ``reach`` (B,)
    (``in_reach``: the filter has rows to build)."""
    xi_c, dist_c = _b.closest_points(q, centres, sd, td)
    rho = dist_c - body_radius - obs_radius
    return xi_c, dist_c, rho, np.any(rho < reach, axis=0)


# --------------------------------------------------------------------------
# the nominal command


def dls_command(J, v, lam):
    """:func:`continuum.planning.nominal.dls_solve`: J^T (J J^T + lam^2 I)^-1 v
    for J (3, 3, ...), v (3, ...), lam (B,); and the mask of the singular systems."""
    A = _b._mmT(J, J)
    lam2 = lam * lam
    for i in range(3):
        A[i, i] += lam2
    y, singular = _b._solve(A, v)
    return J[0] * y[0] + J[1] * y[1] + J[2] * y[2], singular


def repulsion(p_c, J_c, centres, dist_c, rho, eta, rho0, lam):
    """The obstacles' part of :func:`continuum.planning.nominal.nominal_command`
    (one segment: added whole): sum over the obstacles j with rho_j < rho0 of
    DLS(J(xi_j)) v_rep_j, v_rep_j = eq. (27) at max(rho_j, RHO_FLOOR) along
    (p_j - c_j)/|p_j - c_j| (:func:`continuum.planning.field.repulsive_velocity`),
    in the obstacles' order; (3, B), and the mask of the runs where a DLS
    system was singular.

    p_c (3, M, B), J_c (3, 3, M, B): the closest points and their Jacobians;
    dist_c, rho (M, B); eta, rho0, lam (B,)."""
    r = np.maximum(rho, RHO_FLOOR)
    push = (rho < rho0) & (r < rho0)  # repulsive_velocity is 0 from rho0 on
    gain = eta * (1.0 / r - 1.0 / rho0) / (r * r)
    v_rep = gain * (p_c - centres) / np.maximum(dist_c, 1e-12)
    du, singular = dls_command(J_c, v_rep, lam)
    u = np.zeros((3, du.shape[-1]))
    for j in range(rho.shape[0]):
        u = u + np.where(push[j], du[:, j], 0.0)
    return u, np.any(push & singular, axis=0)


def speed_limited(u, speed_max):
    """:func:`continuum.planning.qp.speed_limited`: u scaled so that no tendon
    exceeds speed_max, direction kept, (3, B)."""
    peak = _b._max_abs(u)
    scale = np.where((peak <= speed_max) | (peak == 0.0), 1.0, speed_max / np.where(peak > 0, peak, 1.0))
    return np.where(scale == 1.0, u, u * scale)


def speed_bounds(q, q_min, q_max, speed_max, dt):
    """:func:`continuum.planning.qp.speed_bounds`: per-tendon (lo, hi) (3, B)."""
    lo = np.clip((q_min - q) / dt, -speed_max, speed_max)
    hi = np.clip((q_max - q) / dt, -speed_max, speed_max)
    return np.minimum(lo, hi), hi


# --------------------------------------------------------------------------
# the barrier rows (continuum.planning.barriers, one segment)


def grid(body, own):
    """:func:`continuum.planning.barriers.body_grid`: per-point values -- body
    (..., K_b, B) at the body points, own (..., M, B) at each obstacle's
    closest point -- on the (point, obstacle) grid (..., K_b + 1, M, B): every
    body point against every obstacle, then obstacle j's own closest point
    against obstacle j."""
    m = own.shape[-2]
    body = np.broadcast_to(body[..., None, :], body.shape[:-1] + (m, body.shape[-1]))
    return np.concatenate([body, own[..., None, :, :]], axis=-3)


@dataclass(frozen=True)
class Family:
    """:class:`continuum.planning.barriers.BarrierFamily` on the grid: g, g_u
    (3, K, M, B), h and valid (K, M, B)."""

    g: np.ndarray
    h: np.ndarray
    valid: np.ndarray
    g_u: np.ndarray


@dataclass(frozen=True)
class Frame:
    """:class:`continuum.planning.barriers.HullFrame`: speed (M, B), v_hat,
    side, up (3, M, B)."""

    speed: np.ndarray
    v_hat: np.ndarray
    side: np.ndarray
    up: np.ndarray


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def sphere_family(diff, R) -> Family:
    """:func:`continuum.planning.barriers.sphere_family`: h = |p - c| - R along
    n = (p - c)/|p - c|; diff (3, K, M, B), R (M, B)."""
    dist = np.sqrt(_dot(diff, diff))
    n = diff / np.maximum(dist, 1e-12)
    return Family(g=n, h=dist - R, valid=np.ones(dist.shape, dtype=bool), g_u=n)


def hull_frame(vel) -> Frame:
    """:func:`continuum.planning.barriers.hull_frame` of the velocities (3, M, B)."""
    speed = np.sqrt(_dot(vel, vel))
    v_hat = vel / np.maximum(speed, STATIC_SPEED)
    side = np.stack([v_hat[1], -v_hat[0], np.zeros_like(speed)])  # v_hat x z
    side_n = np.sqrt(side[0] ** 2 + side[1] ** 2)
    x_axis = np.array([1.0, 0.0, 0.0]).reshape(3, 1, 1)
    side = np.where(side_n > 1e-6, side / np.maximum(side_n, 1e-6), x_axis)
    up = np.stack(
        [
            v_hat[1] * side[2] - v_hat[2] * side[1],
            v_hat[2] * side[0] - v_hat[0] * side[2],
            v_hat[0] * side[1] - v_hat[1] * side[0],
        ]
    )
    return Frame(speed=speed, v_hat=v_hat, side=side, up=up)


def hull_side(a, c, d_par, beta, hull_stretch):
    """:func:`continuum.planning.barriers.hull_side` without the room check (one
    segment): +-1 (K, M, B). With hull_stretch > 0 (per run, (B,)) the sign of
    the summed a of the points level with the path (|c| < beta) and ahead of
    it, for every point of the obstacle; each point its own side when none is
    level or with hull_stretch = 0."""
    band = (np.abs(c) < beta) & (d_par > 0.0)
    # summed in the points' order (an accumulation is sequential; np.sum's order depends on the layout)
    a_band = np.cumsum(np.where(band, a, 0.0), axis=0)[-1]
    level = np.any(band, axis=0) & (hull_stretch > 0.0)
    s_side = np.where(level, np.where(a_band >= 0.0, 1.0, -1.0), 0.0)  # (M, B)
    return np.where(s_side != 0.0, s_side, np.where(a >= 0.0, 1.0, -1.0))


def hull_cross_section(diff, frame: Frame, R, hull_stretch):
    """:func:`continuum.planning.barriers.hull_cross_section` (no room):
    d_par, d_perp (K, M, B) and n_perp (3, K, M, B)."""
    v_hat, side, up = frame.v_hat, frame.side, frame.up
    d_par = _dot(diff, v_hat)
    perp = diff - d_par * v_hat[:, None]
    a = _dot(perp, side)
    c = _dot(perp, up)
    beta = hull_stretch * R  # (M, B)
    c_ex = np.maximum(np.abs(c) - beta, 0.0) * np.sign(c)
    s_pt = hull_side(a, c, d_par, beta, hull_stretch)
    a_s = s_pt * a
    a_pos = np.maximum(a_s, 0.0)
    w_side = s_pt * side[:, None]  # (3, K, M, B)
    r_good = np.sqrt(a_pos * a_pos + c_ex * c_ex)
    wrong = a_s < 0.0
    d_perp = np.where(wrong, np.abs(c_ex) + a_s, r_good)
    n_good = np.where(
        r_good > 1e-9,
        (a_pos * w_side + c_ex * up[:, None]) / np.maximum(r_good, 1e-9),
        w_side,
    )
    n_wrong = w_side + np.sign(c_ex) * up[:, None]
    n_perp = np.where(wrong, n_wrong, n_good)
    return d_par, d_perp, n_perp


def hull_family(d_par, d_perp, n_perp, frame: Frame, R, lookahead, hull_lateral) -> Family:
    """:func:`continuum.planning.barriers.hull_family`: the look-ahead hull's
    side (cos b d_par + sin b d_perp - R) or apex distance; lookahead and
    hull_lateral per run (B,)."""
    v_hat, speed = frame.v_hat, frame.speed
    apex = R + speed * lookahead  # (M, B)
    cb = R / apex
    sb = np.sqrt(1.0 - cb * cb)
    side_len = np.maximum(np.sqrt(apex * apex - R * R), 1e-12)
    tau = ((d_par - R * cb) * (apex - R * cb) - (d_perp - R * sb) * R * sb) / side_len
    beyond = tau >= side_len
    x_apex = d_par - apex
    r_apex = np.sqrt(x_apex * x_apex + d_perp * d_perp)
    v_k = v_hat[:, None]  # (3, 1, M, B)
    to_apex = x_apex * v_k + d_perp * n_perp
    g = np.where(beyond, to_apex / np.maximum(r_apex, 1e-12), cb * v_k + sb * n_perp)
    h = np.where(beyond, r_apex, cb * d_par + sb * d_perp - R)
    g_u = np.where(hull_lateral & ~beyond, g - cb * v_k, g)
    return Family(g=g, h=h, valid=(speed > STATIC_SPEED) & (tau > 0.0), g_u=g_u)


@dataclass(frozen=True)
class Rows:
    """The candidate rows A u >= b of every family on the grid, stacked
    family first: A (3, F, K, M, B), b (F, K, M, B), and ``active`` (F, K, M,
    B): the rows :func:`continuum.planning.barriers.barrier_rows` returns
    (in its order: family, point, obstacle)."""

    A: np.ndarray
    b: np.ndarray
    active: np.ndarray

    def of_run(self, i: int):
        """Run i's rows (A (m, 3), b (m,)), in barrier_rows' order."""
        mask = self.active[..., i].reshape(-1)
        return self.A[..., i].reshape(3, -1)[:, mask].T, self.b[..., i].reshape(-1)[mask]


def assemble_rows(families: Sequence[Family], J, P, vel, k_unc, alpha, activation) -> Rows:
    """:func:`continuum.planning.barriers.assemble_rows`: per family, sigma =
    sqrt(w^T P w) with w = J^T g (= g^T J P J^T g), h = h_geo - k sigma; the
    pair is a row where valid and h < activation: (J^T g_u)^T u >= g^T v -
    alpha h. J (3, 3, K, M, B), P (3, 3, B), vel (3, M, B)."""
    P_grid = P[:, :, None, None, :]
    A_out, b_out, act_out = [], [], []
    for f in families:
        w = J[0] * f.g[0, None] + J[1] * f.g[1, None] + J[2] * f.g[2, None]  # J^T g, (3, K, M, B)
        sig = np.sqrt(np.maximum(_dot(w, _b._mv(P_grid, w)), 0.0))
        h = f.h - k_unc * sig
        if f.g_u is f.g:
            A_out.append(w)
        else:
            A_out.append(J[0] * f.g_u[0, None] + J[1] * f.g_u[1, None] + J[2] * f.g_u[2, None])
        b_out.append(_dot(f.g, vel[:, None]) - alpha * h)
        act_out.append(f.valid & (h < activation))
    return Rows(A=np.stack(A_out, axis=1), b=np.stack(b_out), active=np.stack(act_out))


def barrier_rows(
    p_body,
    J_body,
    p_c,
    J_c,
    P,
    centres,
    vel,
    R,
    unc_bound,
    lookahead,
    k_unc,
    alpha,
    activation,
    hull_stretch,
    hull_lateral,
    in_reach,
) -> Rows:
    """:func:`continuum.planning.barriers.barrier_rows` for one segment: the
    sphere and, for moving obstacles with lookahead > 0, the look-ahead hull on
    the grid of the body points (p_body (3, K_b, B), J_body (3, 3, K_b, B)) and
    each obstacle's closest point (p_c (3, M, B), J_c (3, 3, M, B)); R (M, B) =
    body radius + obstacle radius + margin. Only the ``in_reach`` runs (B,)
    have rows (plan_safe builds none for the others), and only when some valid
    geometric h is under activation + unc_bound (B,) (barrier_rows' early exit)."""
    diff = grid(p_body, p_c) - centres[:, None]  # (3, K, M, B)
    families = [sphere_family(diff, R)]
    frame = hull_frame(vel)
    hull_on = (lookahead > 0.0) & np.any(frame.speed > STATIC_SPEED, axis=0)  # (B,)
    if hull_on.any():
        d_par, d_perp, n_perp = hull_cross_section(diff, frame, R, hull_stretch)
        hull = hull_family(d_par, d_perp, n_perp, frame, R, lookahead, hull_lateral)
        families.append(Family(g=hull.g, h=hull.h, valid=hull.valid & hull_on, g_u=hull.g_u))
    near = np.zeros(in_reach.shape, dtype=bool)
    for f in families:
        near |= np.any(f.valid & (f.h < activation + unc_bound), axis=(0, 1))
    rows = assemble_rows(families, grid(J_body, J_c), P, vel, k_unc, alpha, activation)
    return Rows(A=rows.A, b=rows.b, active=rows.active & (near & in_reach))


# --------------------------------------------------------------------------
# the filter


def nominal_is_safe(rows: Optional[Rows], u_nom, lo, hi):
    """Whether u_nom satisfies every active row (A u_nom >= b) and the bounds
    lo <= u_nom <= hi, (B,): then it is the safety QP's optimum (the
    objective's unconstrained minimum, slack 0) and
    :func:`continuum.planning.safe.plan_safe` returns it (to the QP's round-off)."""
    ok = np.all((u_nom >= lo) & (u_nom <= hi), axis=0)
    if rows is None:
        return ok
    lhs = rows.A[0] * u_nom[0] + rows.A[1] * u_nom[1] + rows.A[2] * u_nom[2]  # (F, K, M, B)
    return ok & ~np.any(rows.active & (lhs < rows.b), axis=(0, 1, 2))


def qp_objective(J_tip, u_nom, speed_max):
    """The objective of :func:`continuum.planning.qp.solve_safety_qp` in its
    scaled variables x = (u, s) / speed_max, as quadprog takes it (minimise
    x^T G x / 2 - a^T x): G (B, 4, 4) = diag(H, QP_SLACK_WEIGHT) and a (B, 4) =
    (H u_nom / speed_max, 0), H = J_tip^T J_tip + QP_REGULARISER trace(.)/3 I."""
    Jt = J_tip.swapaxes(0, 1)
    H = _b._mm(Jt, J_tip)  # J^T J, (3, 3, B)
    eps = QP_REGULARISER * ((H[0, 0] + H[1, 1] + H[2, 2]) / 3.0)
    for i in range(3):
        H[i, i] = H[i, i] + eps
    B = J_tip.shape[-1]
    G = np.zeros((B, 4, 4))
    G[:, :3, :3] = np.moveaxis(H, -1, 0)
    G[:, 3, 3] = QP_SLACK_WEIGHT
    a = np.zeros((B, 4))
    a[:, :3] = _b._mv(H, u_nom / speed_max).T
    return G, a


def qp_command(runs, rows: Optional[Rows], J_tip, u_nom, lo, hi, speed_max):
    """:func:`continuum.planning.qp.solve_safety_qp` for each of ``runs`` (an
    index list) with its rows (none where ``rows`` is None): the same program
    (:func:`qp_objective`; constraints A x_u + x_s >= b / speed_max, x_s >= 0,
    lo <= speed_max x_u <= hi) given to quadprog, the command clipped into
    [lo, hi]. Every run is given all the grid's candidate rows, the inactive
    ones as 0 >= -1 (never violated, so never in the active set of quadprog's
    dual method: the program and its optimum are unchanged). Returns the
    commands (3, len(runs)) and the list of the runs whose QP failed or gave a
    non-finite command (plan_safe's fallback is theirs)."""
    import quadprog  # local import, as in solve_safety_qp

    idx = np.asarray(runs, dtype=int)
    n = idx.size
    vmax = speed_max[idx]
    G, a = qp_objective(J_tip[..., idx], u_nom[:, idx], vmax)
    lo_i, hi_i = lo[:, idx], hi[:, idx]
    n_rows = 0 if rows is None else rows.b[..., 0].size
    C = np.zeros((n, 4, n_rows + 7))
    bb = np.zeros((n, n_rows + 7))
    if rows is not None:
        on = rows.active[..., idx].reshape(n_rows, n).T  # (n, rows)
        A_run = np.moveaxis(rows.A[..., idx].reshape(3, n_rows, n), -1, 0)  # (n, 3, rows)
        C[:, :3, :n_rows] = np.where(on[:, None, :], A_run, 0.0)
        C[:, 3, :n_rows] = on
        bb[:, :n_rows] = np.where(on, (rows.b[..., idx].reshape(n_rows, n) / vmax).T, -1.0)
    C[:, 3, n_rows] = 1.0  # s >= 0
    for i in range(3):
        C[:, i, n_rows + 1 + i] = 1.0
        C[:, i, n_rows + 4 + i] = -1.0
    bb[:, n_rows + 1 : n_rows + 4] = (lo_i / vmax).T
    bb[:, n_rows + 4 :] = (-hi_i / vmax).T
    x = np.zeros((3, n))
    solved = np.ones(n, dtype=bool)
    for k in range(n):
        try:
            x[:, k] = quadprog.solve_qp(G[k], a[k], C[k], bb[k], 0)[0][:3]
        except ValueError:
            solved[k] = False
    u = np.clip(x * vmax, lo_i, hi_i)
    solved &= np.all(np.isfinite(u), axis=0)
    return np.where(solved, u, 0.0), idx[~solved].tolist()
