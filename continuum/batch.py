"""The batched engine: many runs of the closed loop of Fig. 4 advanced in lockstep as arrays.

:func:`run_batch` takes scenarios of one *shape* (same planner, number of
obstacles, number of PSPs and dt; see :func:`shape_key`) and returns, for
each, the metrics :func:`continuum.metrics.summarize` gives for
``Simulation(scenario)`` run for the scenario's duration. Everything else may
differ between the runs (seed, duration, gains, covariances, sensor noise,
dropout, limits, targets, obstacle paths); a run shorter than the batch's
longest stops counting at its own last tick (the batch keeps stepping it, so
batch runs of similar lengths together).

Each run follows :class:`continuum.simulation.Simulation` tick by tick, with a
batch axis B in front of every array:

- the random streams are the simulation's: ``SeedSequence(seed).spawn(4)``
  gives the initial estimate's, the tracker's, the dropout's and the process
  noise's generators; each is drawn in the same order (the tracker only on
  ticks with a measurement, the dropout only when its probability is > 0,
  the process noise only when its std is > 0), in blocks ahead of need;
- the EKF is :class:`continuum.estimation.TendonEKF` written for a batch axis:
  the same predict, the same (iterated) update as filterpy computes it, the
  same rejection of a non-finite update and the same windowed NIS;
- the convergence gate, the planners ``none`` and ``paper`` and the motors are
  vectorised; ``safe`` runs its vectorised nominal command for the runs with
  nothing in reach and calls :func:`continuum.planning.plan_safe` for the others;
- the metrics are accumulated online (no per-tick history):
  :class:`BatchMetrics`.
"""

from __future__ import annotations

import math
import time
from typing import Dict, List, Optional, Sequence

import numpy as np

from . import kinematics
from .estimation import MIN_UPDATES as _MIN_UPDATES
from .estimation import NIS_GATE as _NIS_GATE
from .estimation import as_covariance
from .metrics import STATE_SETTLE_M, TARGET_REACHED_M, TIP_SETTLE_M, json_safe
from .params import Scenario
from .planning import ObstacleState, plan_safe
from .world import OBSTACLE_SPEED_CAP as _OBSTACLE_SPEED_CAP
from .world import OBSTACLE_VELOCITY_SMOOTHING as _OBSTACLE_VELOCITY_SMOOTHING

__all__ = [
    "run_batch",
    "shape_key",
    "steps_of",
    "OnlineSummary",
    "BatchMetrics",
    "BATCH_PLANNERS",
    "NIS_WINDOW",
    "IEKF_TOL",
]

#: Planners the batched engine runs.
BATCH_PLANNERS = ("none", "paper", "safe")
#: Ticks of the windowed NIS (TendonEKF's default ``nis_window``).
NIS_WINDOW = 40
#: Step below which the iterated update stops, m (TendonEKF's default ``tol``).
IEKF_TOL = 1e-5
#: Ticks of random numbers drawn ahead per run and stream.
RANDOM_BLOCK = 128
#: Backbone samples of the truth clearance (geometry.DEFAULT_SAMPLES).
CLEARANCE_SAMPLES = 33

_SQRT3 = math.sqrt(3.0)
_EYE3 = np.eye(3)
_SAFE_SCREEN_XI = np.array([0.0, 0.25, 0.5, 0.75, 1.0])


def shape_key(scenario: Scenario):
    """What runs must share to advance in one batch: (planner, number of
    obstacles, number of PSPs, dt)."""
    return (scenario.planner, len(scenario.obstacles), len(scenario.field.psp), float(scenario.dt))


def steps_of(scenario: Scenario) -> int:
    """Ticks of a run: duration / dt, rounded (as Simulation.run counts them)."""
    return int(round(scenario.duration / scenario.dt))


# --------------------------------------------------------------------------
# kinematics with a batch axis (eq. 1, 5, 6 in the smooth coordinates of
# continuum.kinematics); d is per run, (B,)


def _bend(q, xi, d):
    """(a, b, s) of continuum.kinematics at xi: xi a float (-> (B,)), (B,) per
    run, or (N,) / (B, N) along the body (-> (B, N))."""
    l1, l2, l3 = q[:, 0], q[:, 1], q[:, 2]
    a1 = (l2 - l3) / (_SQRT3 * d)
    b1 = (l2 + l3 - 2.0 * l1) / (3.0 * d)
    s1 = (l1 + l2 + l3) / 3.0
    if np.ndim(xi) == 2 or (np.ndim(xi) == 1 and np.shape(xi)[0] != q.shape[0]):
        return a1[:, None] * xi, b1[:, None] * xi, s1[:, None] * xi
    return a1 * xi, b1 * xi, s1 * xi


def _along(q, xi, d):
    """(a, b, s) at xi (N,) or (B, N) along the body, (B, N) each."""
    l1, l2, l3 = q[:, 0], q[:, 1], q[:, 2]
    a1 = (l2 - l3) / (_SQRT3 * d)
    b1 = (l2 + l3 - 2.0 * l1) / (3.0 * d)
    s1 = (l1 + l2 + l3) / 3.0
    return a1[:, None] * xi, b1[:, None] * xi, s1[:, None] * xi


def _position_abs(a, b, s):
    """p = (a s f1, b s f1, s f2) of continuum.kinematics with f1 = (1 - cos r)/r^2
    = sinc(r/2)^2 / 2 and f2 = sin(r)/r = sinc(r), r = sqrt(a^2 + b^2): no
    cancellation, so no series branch is needed."""
    r = np.sqrt(a * a + b * b)
    r = np.where(r == 0.0, 1e-20, r)  # sinc(1e-20) is exactly 1
    half = 0.5 * r
    sinc_half = np.sin(half) / half
    f1 = 0.5 * sinc_half * sinc_half
    sf1 = s * f1
    return np.stack([a * sf1, b * sf1, s * (np.sin(r) / r)], axis=-1)


def position_b(q, xi, d):
    """p(q_b, xi_b) for each run: xi a float or (B,), result (B, 3)."""
    return _position_abs(*_bend(q, xi, d))


def positions_along(q, xi, d):
    """Backbone points at xi (N,) or (B, N) for each run, (B, N, 3)."""
    return _position_abs(*_along(q, xi, d))


def jacobian_b(q, xi, d):
    """Eq. (6), J(q_b, xi_b) = dp/dq for each run: xi a float or (B,), (B, 3, 3)."""
    a, b, s = _bend(q, xi, d)
    xi = np.broadcast_to(np.asarray(xi, dtype=float), a.shape)
    t = a * a + b * b
    f1, f2, g1, g2 = kinematics._fs(t, derivatives=True)
    D = np.empty(a.shape + (3, 3))
    D[:, 0, 0] = s * f1 + 2.0 * a * a * s * g1
    D[:, 0, 1] = 2.0 * a * b * s * g1
    D[:, 0, 2] = a * f1
    D[:, 1, 0] = D[:, 0, 1]
    D[:, 1, 1] = s * f1 + 2.0 * b * b * s * g1
    D[:, 1, 2] = b * f1
    D[:, 2, 0] = 2.0 * a * s * g2
    D[:, 2, 1] = 2.0 * b * s * g2
    D[:, 2, 2] = f2
    return (D * xi[:, None, None]) @ _tendon_map(d)


def _tendon_map(d):
    """d(a, b, s)/dq at xi = 1 for each run, (B, 3, 3) (continuum.kinematics.jacobian's M)."""
    M = np.empty((d.shape[0], 3, 3))
    M[:, 0, 0] = 0.0
    M[:, 0, 1] = 1.0 / (_SQRT3 * d)
    M[:, 0, 2] = -1.0 / (_SQRT3 * d)
    M[:, 1, 0] = -2.0 / (3.0 * d)
    M[:, 1, 1] = 1.0 / (3.0 * d)
    M[:, 1, 2] = 1.0 / (3.0 * d)
    M[:, 2, :] = 1.0 / 3.0
    return M


def uniform_points(q, n: int, d):
    """Backbone points at xi = k/(n-1), k = 0..n-1, for each run, (B, n, 3).

    On the arc, p(xi) = (a1 s1 (1 - cos xi th)/th^2, b1 s1 (1 - cos xi th)/th^2,
    s1 sin(xi th)/th) with (a1, b1, s1) the bend coordinates at xi = 1 and
    th = sqrt(a1^2 + b1^2). With h = th / (2 (n-1)), S_k = sin(k h)/th and
    C_k = cos(k h): 1 - cos(xi_k th) = 2 th^2 S_k^2 and sin(xi_k th) = 2 th S_k C_k,
    so p_k = (2 a1 s1 S_k^2, 2 b1 s1 S_k^2, 2 s1 S_k C_k); C_k + i th S_k = w^k
    with w = exp(i h), the powers by a cumulative product: two trigonometric
    calls per run instead of two per point, rounding growing like k eps. (The
    imaginary part of a product of small rotations keeps its relative
    accuracy, so S_k = Im(w^k)/th is accurate near straight; at th = 0 it is
    k / (2 (n-1)).)"""
    l1, l2, l3 = q[:, 0], q[:, 1], q[:, 2]
    a1 = (l2 - l3) / (_SQRT3 * d)
    b1 = (l2 + l3 - 2.0 * l1) / (3.0 * d)
    s1 = (l1 + l2 + l3) / 3.0
    th = np.sqrt(a1 * a1 + b1 * b1)
    m = 2 * (n - 1)
    h = th / m
    B = q.shape[0]
    powers = np.empty((B, n), dtype=complex)
    powers[:, 0] = 1.0
    powers[:, 1:] = (np.cos(h) + 1j * np.sin(h))[:, None]
    np.cumprod(powers, axis=1, out=powers)
    straight = th == 0.0
    S = powers.imag / np.where(straight, 1.0, th)[:, None]
    if straight.any():
        S[straight] = np.arange(n) / m
    C = powers.real
    lateral = 2.0 * s1[:, None] * S * S
    out = np.empty((q.shape[0], n, 3))
    out[..., 0] = a1[:, None] * lateral
    out[..., 1] = b1[:, None] * lateral
    out[..., 2] = 2.0 * s1[:, None] * S * C
    return out


def closest_points_b(q, centres, d, samples: int = CLEARANCE_SAMPLES):
    """continuum.geometry.closest_points for each run: centres (B, M, 3) ->
    (xi* (B, M), distance (B, M))."""
    B, M = centres.shape[:2]
    xi = np.linspace(0.0, 1.0, samples)
    pts = uniform_points(q, samples, d)  # (B, N, 3)
    diff = pts[:, None, :, :] - centres[:, :, None, :]
    d2 = np.einsum("bmni,bmni->bmn", diff, diff)  # (B, M, N)
    k = np.argmin(d2, axis=-1)
    km = np.clip(k, 1, samples - 2)
    y0 = np.take_along_axis(d2, (km - 1)[..., None], -1)[..., 0]
    y1 = np.take_along_axis(d2, km[..., None], -1)[..., 0]
    y2 = np.take_along_axis(d2, (km + 1)[..., None], -1)[..., 0]
    denom = y0 - 2.0 * y1 + y2
    with np.errstate(divide="ignore", invalid="ignore"):
        offset = np.where(denom > 0.0, 0.5 * (y0 - y2) / denom, 0.0)
    h = xi[1] - xi[0]
    xi_star = np.clip(xi[km] + np.clip(offset, -1.0, 1.0) * h, 0.0, 1.0)  # (B, M)
    p_star = positions_along(q, xi_star, d)  # (B, M, 3)
    dist_star = np.linalg.norm(p_star - centres, axis=-1)
    dist_k = np.sqrt(np.take_along_axis(d2, k[..., None], -1)[..., 0])
    better = dist_star <= dist_k
    return np.where(better, xi_star, xi[k]), np.where(better, dist_star, dist_k)


# --------------------------------------------------------------------------
# small batched linear algebra with the single-run fallback of a singular matrix


def _inv(A):
    """A^-1 of each 3x3 (adjugate over determinant) and the mask of the runs
    where it does not exist (determinant 0 or not finite; NaN/inf there)."""
    a, b, c = A[:, 0, 0], A[:, 0, 1], A[:, 0, 2]
    d, e, f = A[:, 1, 0], A[:, 1, 1], A[:, 1, 2]
    g, h, i = A[:, 2, 0], A[:, 2, 1], A[:, 2, 2]
    out = np.empty_like(A)
    out[:, 0, 0] = e * i - f * h
    out[:, 1, 0] = f * g - d * i
    out[:, 2, 0] = d * h - e * g
    out[:, 0, 1] = c * h - b * i
    out[:, 1, 1] = a * i - c * g
    out[:, 2, 1] = b * g - a * h
    out[:, 0, 2] = b * f - c * e
    out[:, 1, 2] = c * d - a * f
    out[:, 2, 2] = a * e - b * d
    det = a * out[:, 0, 0] + b * out[:, 1, 0] + c * out[:, 2, 0]
    singular = ~(np.isfinite(det) & (det != 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return out / det[:, None, None], singular


def _solve(A, b):
    """x with A x = b per run (A (B, 3, 3), b (B, 3)) and the (B,) mask of the
    runs where A is singular."""
    inv, singular = _inv(A)
    return np.einsum("bij,bj->bi", inv, b), singular


def _largest_eigenvalue_below(C, bound):
    """Whether every eigenvalue of the symmetric C (B, 3, 3) is < bound (B,):
    bound I - C positive definite, by its leading principal minors (Sylvester)."""
    M = bound[:, None, None] * _EYE3 - C
    m1 = M[:, 0, 0]
    m2 = M[:, 0, 0] * M[:, 1, 1] - M[:, 0, 1] * M[:, 1, 0]
    det = (
        M[:, 0, 0] * (M[:, 1, 1] * M[:, 2, 2] - M[:, 1, 2] * M[:, 2, 1])
        - M[:, 0, 1] * (M[:, 1, 0] * M[:, 2, 2] - M[:, 1, 2] * M[:, 2, 0])
        + M[:, 0, 2] * (M[:, 1, 0] * M[:, 2, 1] - M[:, 1, 1] * M[:, 2, 0])
    )
    return (m1 > 0.0) & (m2 > 0.0) & (det > 0.0)


def _T(A):
    return np.swapaxes(A, -1, -2)


def _mv(A, v):
    return (A @ v[..., None])[..., 0]


def _all_finite(a, axes):
    return np.all(np.isfinite(a), axis=axes)


# --------------------------------------------------------------------------
# the batched EKF


class BatchEKF:
    """:class:`continuum.estimation.TendonEKF` with a batch axis.

    x (B, 3), P (B, 3, 3); Q, R (B, 3, 3); dt a float; d, iterations (B,).
    :meth:`step` predicts x + dt u, P + Q and, for the runs with a measurement,
    applies filterpy's update (K = P H^T S^-1, Joseph form) linearised at the
    prediction, then re-linearised at its own result while ``iterations``
    allows and a pass moves the state by at least IEKF_TOL; an update whose
    state, covariance or S is not finite (or whose S is singular) is rejected
    and the prediction kept.
    """

    def __init__(self, x0, P0, Q, R, dt: float, d, iterations):
        self.x = np.array(x0, dtype=float)
        self.P = np.array(P0, dtype=float)
        self.Q = np.asarray(Q, dtype=float)
        self.R = np.asarray(R, dtype=float)
        self.dt = float(dt)
        self.d = np.asarray(d, dtype=float)
        self.iterations = np.asarray(iterations, dtype=int)
        B = self.x.shape[0]
        self.innovation = np.full((B, 3), np.nan)
        self.nis = np.full(B, np.nan)
        """Last NIS (NaN on a tick without an accepted update)."""
        self.updated = np.zeros(B, dtype=bool)
        """Whether this tick's update was accepted."""
        self._nis_ring = np.zeros((B, NIS_WINDOW))
        self._nis_count = np.zeros(B, dtype=int)
        self.updates = np.zeros(B, dtype=int)
        self.rejected_updates = np.zeros(B, dtype=int)

    def windowed_nis(self):
        """Mean NIS over the last NIS_WINDOW accepted updates, NaN before any, (B,)."""
        n = np.minimum(self._nis_count, NIS_WINDOW)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, np.sum(self._nis_ring, axis=1) / np.maximum(n, 1), np.nan)

    def _pass(self, x_lin, x_prior, P_prior, z, H, h_lin, R):
        """One filterpy update from the prior with the measurement linearised
        about x_lin (g(x) ~ h_lin + H (x - x_lin)); returns x, P, y, S."""
        hx = h_lin + _mv(H, x_prior - x_lin)
        PHT = P_prior @ _T(H)
        S = H @ PHT + R
        S_inv, singular = _inv(S)
        K = PHT @ S_inv
        y = z - hx
        x = x_prior + _mv(K, y)
        I_KH = _EYE3 - K @ H
        P = (I_KH @ P_prior) @ _T(I_KH) + (K @ R) @ _T(K)
        return x, P, y, S, singular

    def step(self, u, z, measured):
        """Predict with u (B, 3); update the ``measured`` runs with z (B, 3)."""
        self.x = self.x + self.dt * u
        self.P = self.P + self.Q
        self.updated = np.zeros_like(measured)
        self.nis = np.full(self.x.shape[0], np.nan)
        self.innovation = np.full(self.x.shape, np.nan)
        idx = np.flatnonzero(measured)
        if idx.size == 0:
            return
        x_prior, P_prior, zz = self.x[idx], self.P[idx], z[idx]
        d = self.d[idx]
        iters = self.iterations[idx]
        with np.errstate(all="ignore"):
            H = jacobian_b(x_prior, 1.0, d)
            h = position_b(x_prior, 1.0, d)
            R = self.R[idx]
            x, P, nu, S, bad = self._pass(x_prior, x_prior, P_prior, zz, H, h, R)
            going = iters > 1
            for i in range(int(iters.max()) - 1):
                going &= (i < iters - 1) & ~(np.max(np.abs(x - x_prior), axis=1) < IEKF_TOL)
                going &= _all_finite(x, 1)
                if not going.any():
                    break
                g = np.flatnonzero(going)
                x_i = x[g]
                H_i = jacobian_b(x_i, 1.0, d[g])
                h_i = position_b(x_i, 1.0, d[g])
                x_new, P_new, _, _, bad_g = self._pass(x_i, x_prior[g], P_prior[g], zz[g], H_i, h_i, R[g])
                x[g], P[g] = x_new, P_new
                bad[g] |= bad_g
                going[g] &= ~(np.max(np.abs(x_new - x_i), axis=1) < IEKF_TOL)
            ok = ~bad & _all_finite(x, 1) & _all_finite(P, (1, 2)) & _all_finite(S, (1, 2))
            S_ok = np.where(ok[:, None, None], S, _EYE3)
            nis, bad_nis = _solve(S_ok, nu)
            nis = np.einsum("bi,bi->b", nu, nis)
        acc = idx[ok]
        P_acc = P[ok]
        self.x[acc] = x[ok]
        self.P[acc] = 0.5 * (P_acc + _T(P_acc))
        self.rejected_updates[idx[~ok]] += 1
        self.innovation[acc] = nu[ok]
        self.nis[acc] = nis[ok]
        self.updated[acc] = True
        self._nis_ring[acc, self._nis_count[acc] % NIS_WINDOW] = nis[ok]
        self._nis_count[acc] += 1
        self.updates[acc] += 1


# --------------------------------------------------------------------------
# the random streams of Simulation.reset, drawn in blocks


class _Streams:
    """Per-run generators seeded as Simulation.reset seeds them; the tracker's
    normals, the dropout's uniforms and the process noise's normals are drawn
    RANDOM_BLOCK ticks ahead (a generator gives the same numbers one by one
    or in one call)."""

    def __init__(self, seeds, dropout, process_sigma):
        self.sensor, self.dropout, self.process, self.init = [], [], [], []
        for seed in seeds:
            init_ss, sensor_ss, dropout_ss, process_ss = np.random.SeedSequence(int(seed)).spawn(4)
            self.init.append(init_ss)
            self.sensor.append(np.random.default_rng(sensor_ss))
            self.dropout.append(np.random.default_rng(dropout_ss))
            self.process.append(np.random.default_rng(process_ss))
        B = len(seeds)
        self.use_dropout = np.flatnonzero(np.asarray(dropout) > 0.0)
        self.use_process = np.flatnonzero(np.asarray(process_sigma) > 0.0)
        self._normals = (
            np.stack([g.standard_normal((RANDOM_BLOCK, 3)) for g in self.sensor])
            if B
            else np.zeros((0, RANDOM_BLOCK, 3))
        )
        self._normal_ptr = np.zeros(B, dtype=int)
        self._uniforms = np.zeros((B, RANDOM_BLOCK))
        self._process = np.zeros((B, RANDOM_BLOCK, 3))
        self._k = 0

    def tick(self):
        """Refill the per-tick streams at the start of each block; returns the
        column of this tick."""
        col = self._k % RANDOM_BLOCK
        if col == 0:
            for i in self.use_dropout.tolist():
                self._uniforms[i] = self.dropout[i].random(RANDOM_BLOCK)
            for i in self.use_process.tolist():
                self._process[i] = self.process[i].standard_normal((RANDOM_BLOCK, 3))
        self._k += 1
        return col

    def uniforms(self, col):
        return self._uniforms[:, col]

    def process_normals(self, col):
        return self._process[:, col]

    def sensor_normals(self, measured):
        """The next tracker normals of the ``measured`` runs, (B, 3) (zeros elsewhere)."""
        out = np.zeros((measured.shape[0], 3))
        idx = np.flatnonzero(measured)
        out[idx] = self._normals[idx, self._normal_ptr[idx]]
        self._normal_ptr[idx] += 1
        for i in np.flatnonzero(self._normal_ptr >= RANDOM_BLOCK).tolist():
            self._normals[i] = self.sensor[i].standard_normal((RANDOM_BLOCK, 3))
            self._normal_ptr[i] = 0
        return out


# --------------------------------------------------------------------------
# the metrics, accumulated online


class BatchMetrics:
    """The quantities of continuum.metrics.summarize, accumulated tick by tick.

    Settle times keep the last tick outside the threshold (the settle index is
    the next one, if the last tick is inside); means "from the settle time on"
    keep sums restarted at every tick outside it.
    """

    def __init__(self, B: int, steps, dt: float, has_target, moving_target, n_obstacles: int):
        z = lambda: np.zeros(B)  # noqa: E731
        zi = lambda: np.zeros(B, dtype=int)  # noqa: E731
        self.B, self.dt, self.k = B, dt, 0
        self.steps = np.asarray(steps, dtype=int)
        """Each run's length in ticks, (B,)."""
        self.has_target = np.asarray(has_target, dtype=bool)
        self.moving = np.asarray(moving_target, dtype=bool)
        self.n_obstacles = n_obstacles
        self.collisions, self.saturated, self.hold, self.unconverged, self.dropout, self.nonfinite = (
            zi() for _ in range(6)
        )
        self.first_collision = np.full(B, -1)
        self.min_clear = np.full(B, np.inf)
        self.min_clear_xi = np.full(B, np.nan)
        self.tip_bad = np.full(B, -1)  # last tick with tip estimate error > TIP_SETTLE_M (or NaN)
        self.state_bad = np.full(B, -1)
        self.tip_sq_since, self.tip_n_since = z(), zi()
        self.nees_sum, self.nis_sum, self.nis_n = z(), z(), zi()
        self.nees_since, self.nees_n_since, self.nis_since, self.nis_n_since = z(), zi(), z(), zi()
        self.last_tip_outside = np.zeros(B, dtype=bool)
        self.last_state_outside = np.zeros(B, dtype=bool)
        self.track_sq, self.track_sq_late = z(), z()
        self.tip_err_last = np.full(B, np.nan)
        self.reached = np.full(B, -1)
        self.max_dev = np.full(B, -np.inf)

    def add(
        self,
        *,
        tip_true,
        tip_est,
        target,
        q_err_max,
        clearance,
        clearance_xi,
        nees,
        nis,
        measured,
        collision,
        saturated,
        hold,
        converged,
        nonfinite,
        dropped,
    ):
        """One tick of every run (arrays (B,) or (B, 3); clearance +inf without
        obstacles; ``measured``: an update was accepted (its NIS counts);
        ``dropped``: the tracker gave no reading)."""
        k = self.k
        tip_err_est = np.linalg.norm(tip_est - tip_true, axis=1)
        tip_out = ~(tip_err_est <= TIP_SETTLE_M)
        state_out = ~(q_err_max <= STATE_SETTLE_M)
        self.tip_bad = np.where(tip_out, k, self.tip_bad)
        self.state_bad = np.where(state_out, k, self.state_bad)
        self.last_tip_outside, self.last_state_outside = tip_out, state_out
        self.tip_sq_since = np.where(tip_out, 0.0, self.tip_sq_since + tip_err_est * tip_err_est)
        self.tip_n_since = np.where(tip_out, 0, self.tip_n_since + 1)
        self.nees_sum = self.nees_sum + nees
        nis0 = np.where(measured, nis, 0.0)
        self.nis_sum = self.nis_sum + nis0
        self.nis_n = self.nis_n + measured
        self.nees_since = np.where(state_out, 0.0, self.nees_since + nees)
        self.nees_n_since = np.where(state_out, 0, self.nees_n_since + 1)
        self.nis_since = np.where(state_out, 0.0, self.nis_since + nis0)
        self.nis_n_since = np.where(state_out, 0, self.nis_n_since + measured)
        self.collisions += collision
        self.first_collision = np.where(collision & (self.first_collision < 0), k, self.first_collision)
        better = clearance < self.min_clear
        self.min_clear = np.where(better, clearance, self.min_clear)
        self.min_clear_xi = np.where(better, clearance_xi, self.min_clear_xi)
        self.saturated += saturated
        self.hold += hold
        self.unconverged += ~converged
        self.dropout += dropped
        self.nonfinite += nonfinite
        tip_err = np.linalg.norm(tip_true - target, axis=1)
        self.tip_err_last = tip_err
        sq = tip_err * tip_err
        self.track_sq = self.track_sq + sq
        self.track_sq_late = np.where(k >= self.steps // 2, self.track_sq_late + sq, self.track_sq_late)
        newly = (self.reached < 0) & (tip_err <= TARGET_REACHED_M)
        self.reached = np.where(newly, k, self.reached)
        self.max_dev = np.where(self.reached >= 0, np.maximum(self.max_dev, tip_err), self.max_dev)
        self.k += 1

    def summary(self, b: int, sc: Scenario, per_run_wall: float = 0.0) -> dict:
        """Run b's metrics so far (call it after its last tick), with the keys
        and definitions of continuum.metrics.summarize."""
        n, dt = self.k, self.dt
        t_of = lambda i: float(i * dt)  # noqa: E731 - tick k is at t = k dt
        i_tip = None if (n == 0 or self.last_tip_outside[b]) else int(self.tip_bad[b]) + 1
        i_state = None if (n == 0 or self.last_state_outside[b]) else int(self.state_bad[b]) + 1
        tip_final = tracking = tracking_late = reached_s = max_dev = None
        if self.has_target[b] and n:
            tip_final = float(self.tip_err_last[b])
            if self.moving[b]:
                tracking = math.sqrt(self.track_sq[b] / n)
                late = n - n // 2
                tracking_late = math.sqrt(self.track_sq_late[b] / late) if late else None
            elif self.reached[b] >= 0:
                reached_s = t_of(int(self.reached[b]))
                max_dev = float(self.max_dev[b])
        has_clear = self.n_obstacles > 0 and n > 0
        s = {
            "scenario": sc.name,
            "planner": sc.planner,
            "seed": int(sc.seed),
            "steps": n,
            "dt": float(sc.dt),
            "wall_s": float(per_run_wall),
            "collisions": int(self.collisions[b]),
            "min_clearance_m": float(self.min_clear[b]) if has_clear else None,
            "tip_error_final_m": tip_final,
            "tracking_rmse_m": tracking,
            "tip_estimate_settle_s": None if i_tip is None else t_of(i_tip),
            "state_estimate_settle_s": None if i_state is None else t_of(i_state),
            "tip_estimate_rmse_m": None if i_tip is None else math.sqrt(self.tip_sq_since[b] / self.tip_n_since[b]),
            "nees_mean": _mean(self.nees_sum[b], n),
            "nis_mean": _mean(self.nis_sum[b], self.nis_n[b]),
            "nonfinite_steps": int(self.nonfinite[b]),
            "nees_mean_settled": None if i_state is None else _mean(self.nees_since[b], self.nees_n_since[b]),
            "nis_mean_settled": None if i_state is None else _mean(self.nis_since[b], self.nis_n_since[b]),
            "steps_per_s": (n / per_run_wall) if per_run_wall > 0 else None,
            "first_collision_s": t_of(int(self.first_collision[b])) if self.first_collision[b] >= 0 else None,
            "min_clearance_xi": float(self.min_clear_xi[b]) if has_clear else None,
            "tracking_rmse_settled_m": tracking_late,
            "target_reached_s": reached_s,
            "max_tip_deviation_m": max_dev,
            "saturated_steps": int(self.saturated[b]),
            "hold_steps": int(self.hold[b]),
            "unconverged_steps": int(self.unconverged[b]),
            "dropout_steps": int(self.dropout[b]),
        }
        return {key: json_safe(v) if not isinstance(v, str) else v for key, v in s.items()}


def _mean(total, count):
    if count == 0:
        return None
    m = float(total) / int(count)
    return m if math.isfinite(m) else None


# --------------------------------------------------------------------------
# per-run parameters as arrays


def _stack(scenarios, get):
    return np.array([get(sc) for sc in scenarios], dtype=float)


def _targets(scenarios, tip0):
    """Per-run target description: kind (0 = hold the start tip, 1 = fixed,
    2 = circle), fixed position (B, 3), circle centre (B, 3), radius, omega (B,)."""
    B = len(scenarios)
    kind = np.zeros(B, dtype=int)
    fixed = np.array(tip0, dtype=float)
    centre = np.zeros((B, 3))
    radius = np.zeros(B)
    omega = np.zeros(B)
    for b, sc in enumerate(scenarios):
        tg = sc.target
        if tg is None or (tg.position is None and tg.circle is None):
            continue
        if tg.circle is not None:
            kind[b] = 2
            centre[b] = tg.circle.center
            radius[b] = tg.circle.radius
            omega[b] = 2.0 * math.pi / tg.circle.period
        else:
            kind[b] = 1
            fixed[b] = tg.position
    return kind, fixed, centre, radius, omega


def _obstacle_paths(scenarios, M):
    """Per-run obstacle motion: start (B, M, 3), velocity (B, M, 3), radius
    (B, M) and padded waypoints (times (B, M, W) with +inf padding, points
    (B, M, W, 3), count (B, M)) for the obstacles that have them."""
    B = len(scenarios)
    start = np.zeros((B, M, 3))
    vel = np.zeros((B, M, 3))
    radius = np.zeros((B, M))
    W = max([len(o.waypoints) for sc in scenarios for o in sc.obstacles if o.waypoints] or [0])
    wt = np.full((B, M, max(W, 1)), np.inf)
    wp = np.zeros((B, M, max(W, 1), 3))
    wn = np.zeros((B, M), dtype=int)
    for b, sc in enumerate(scenarios):
        for m, o in enumerate(sc.obstacles):
            start[b, m] = o.position
            vel[b, m] = o.velocity
            radius[b, m] = o.radius
            if o.waypoints:
                rows = np.asarray(o.waypoints, dtype=float)
                wn[b, m] = rows.shape[0]
                wt[b, m, : rows.shape[0]] = rows[:, 0]
                wp[b, m, : rows.shape[0]] = rows[:, 1:]
    return start, vel, radius, wt, wp, wn


def _waypoint_positions(t, wt, wp, wn):
    """np.interp of each waypoint track at t (held at the ends), (B, M, 3)."""
    j = np.sum(wt <= t, axis=-1)  # waypoints at or before t
    last = np.maximum(wn - 1, 0)
    lo = np.clip(j - 1, 0, last)
    hi = np.clip(j, 0, last)
    t_lo = np.take_along_axis(wt, lo[..., None], -1)[..., 0]
    t_hi = np.take_along_axis(wt, hi[..., None], -1)[..., 0]
    p_lo = np.take_along_axis(wp, lo[..., None, None], -2)[..., 0, :]
    p_hi = np.take_along_axis(wp, hi[..., None, None], -2)[..., 0, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (p_hi - p_lo) / (t_hi - t_lo)[..., None]
        inner = (hi > lo)[..., None]
        return np.where(inner, slope * (t - t_lo)[..., None] + p_lo, np.where((j == 0)[..., None], p_lo, p_hi))


# --------------------------------------------------------------------------
# the engine


def _check_batch(scenarios: Sequence[Scenario]):
    if not scenarios:
        raise ValueError("run_batch needs at least one scenario")
    keys = {shape_key(sc) for sc in scenarios}
    if len(keys) != 1:
        raise ValueError(
            f"run_batch: the scenarios must share planner, obstacle count, PSP count and dt; "
            f"got {len(keys)} different shapes: {sorted(keys)}"
        )
    planner = scenarios[0].planner
    if planner not in BATCH_PLANNERS:
        raise ValueError(f"run_batch: planner must be one of {', '.join(BATCH_PLANNERS)}; got {planner!r}")
    return keys.pop()


class _Batch:
    """The state of B runs of one shape; :meth:`step` is Simulation.step for all of them."""

    # Runs past their last tick (k >= steps) keep being stepped (cheaper than
    # compacting the arrays) but are no longer counted nor planned per run.

    def __init__(self, scenarios: Sequence[Scenario]):
        self.planner, M, _, dt = _check_batch(scenarios)
        self.steps = np.array([steps_of(sc) for sc in scenarios], dtype=int)
        self.scenarios = list(scenarios)
        B = len(scenarios)
        self.B, self.M, self.dt = B, M, dt
        self.k = 0
        st = lambda get: _stack(scenarios, get)  # noqa: E731
        self.d = st(lambda s: s.robot.d)
        self.body_radius = st(lambda s: s.robot.radius)
        self.speed_max = st(lambda s: s.robot.speed_max)
        self.q_min = st(lambda s: s.robot.q_min)
        self.q_max = st(lambda s: s.robot.q_max)
        self.process_sigma = st(lambda s: s.robot.process_sigma)
        self.sigma = st(lambda s: s.sensor.sigma)
        self.dropout = st(lambda s: s.sensor.dropout)
        self.c = st(lambda s: s.field.c)
        self.eta = st(lambda s: s.field.eta)
        self.rho0 = st(lambda s: s.field.rho0)
        self.psp = st(lambda s: s.field.psp)  # (B, n_psp)
        self.sigma_gate = st(lambda s: s.safety.sigma_gate)
        self.q_true = st(lambda s: s.robot.q0)
        self.streams = _Streams([s.seed for s in scenarios], self.dropout, self.process_sigma)
        P0 = np.array([as_covariance(s.estimator.P0, "P0") for s in scenarios])
        x0 = np.empty((B, 3))
        for b, s in enumerate(scenarios):
            if isinstance(s.estimator.x0, str):
                x0[b] = np.random.default_rng(self.streams.init[b]).multivariate_normal(self.q_true[b], P0[b])
            else:
                x0[b] = s.estimator.x0
        self.ekf = BatchEKF(
            x0,
            P0,
            [as_covariance(s.estimator.Q, "Q") for s in scenarios],
            [as_covariance(s.estimator.R, "R") for s in scenarios],
            dt,
            self.d,
            [s.estimator.iterations for s in scenarios],
        )
        self.tip0 = position_b(self.q_true, 1.0, self.d)
        self.target_kind, self.target_fixed, self.circle_c, self.circle_r, self.circle_w = _targets(
            scenarios, self.tip0
        )
        (self.obs_start, self.obs_vel, self.obs_radius, self.wp_t, self.wp_p, self.wp_n) = _obstacle_paths(scenarios, M)
        self.has_waypoints = bool(np.any(self.wp_n > 0))
        self.obs_prev = None
        self.obs_vel_est = np.zeros((B, M, 3))
        self.u_prev = np.zeros((B, 3))
        self.metrics = BatchMetrics(
            B,
            self.steps,
            dt,
            [
                s.target is not None and (s.target.position is not None or s.target.circle is not None)
                for s in scenarios
            ],
            [s.target is not None and s.target.position is None and s.target.circle is not None for s in scenarios],
            M,
        )

    # ---- pieces of one tick ----------------------------------------------------
    def _obstacles_at(self, t):
        """Obstacle centres at t (Simulation's scripted motion) and the tracker's
        smoothed, capped velocity estimate."""
        p = self.obs_start + self.obs_vel * t
        if self.has_waypoints:
            p = np.where((self.wp_n > 0)[..., None], _waypoint_positions(t, self.wp_t, self.wp_p, self.wp_n), p)
        if self.obs_prev is not None:
            raw = (p - self.obs_prev) / self.dt
            speed = np.linalg.norm(raw, axis=-1)
            raw = np.where(
                (speed > _OBSTACLE_SPEED_CAP)[..., None],
                raw * (_OBSTACLE_SPEED_CAP / np.where(speed > 0, speed, 1.0))[..., None],
                raw,
            )
            a = _OBSTACLE_VELOCITY_SMOOTHING
            self.obs_vel_est = (1.0 - a) * self.obs_vel_est + a * raw
        self.obs_prev = p
        return p

    def _target_at(self, t):
        pos = self.target_fixed.copy()
        vel = np.zeros((self.B, 3))
        circ = self.target_kind == 2
        if circ.any():
            w = self.circle_w[circ]
            ct, st = np.cos(w * t), np.sin(w * t)
            r = self.circle_r[circ]
            pos[circ] = self.circle_c[circ] + r[:, None] * np.stack([ct, st, np.zeros_like(ct)], axis=-1)
            vel[circ] = (r * w)[:, None] * np.stack([-st, ct, np.zeros_like(ct)], axis=-1)
        return pos, vel

    def _gate(self, q_est, P):
        """Simulation's convergence gate: tip std from P under sigma_gate, at least
        _MIN_UPDATES updates, windowed NIS under _NIS_GATE. Also returns J_tip."""
        J_tip = jacobian_b(q_est, 1.0, self.d)
        tip_cov = J_tip @ P @ _T(J_tip)
        tip_ok = _largest_eigenvalue_below(tip_cov, self.sigma_gate * self.sigma_gate)
        wnis = self.ekf.windowed_nis()
        with np.errstate(invalid="ignore"):
            ok = tip_ok & (self.sigma_gate > 0.0) & (self.ekf.updates >= _MIN_UPDATES) & (wnis < _NIS_GATE)
        return ok, J_tip

    def _plan_paper(self, q, target, centres, J_tip):
        """Eq. (29) as plan_paper evaluates it; returns u (B, 3) and the mask of runs
        whose plain inverse failed."""
        d = self.d
        p_tip = position_b(q, 1.0, d)
        v_att = -self.c[:, None] * (p_tip - target)
        u, bad = _solve(J_tip, v_att)
        if self.M:
            pts = positions_along(q, self.psp, d)  # (B, n, 3)
            dist = np.linalg.norm(pts[:, :, None, :] - centres[:, None, :, :], axis=-1)  # (B, n, M)
            flat = np.argmin(dist.reshape(self.B, -1), axis=1)
            i, j = np.divmod(flat, self.M)
            rows = np.arange(self.B)
            rho = dist[rows, i, j]
            push = (rho > 0.0) & (rho < self.rho0)
            if push.any():
                r = np.where(push, rho, 1.0)
                direction = (pts[rows, i] - centres[rows, j]) / r[:, None]
                gain = self.eta * (1.0 / r - 1.0 / self.rho0) / (r * r)
                v_rep = gain[:, None] * direction
                idx = np.flatnonzero(push)
                du, bad_rep = _solve(jacobian_b(q[idx], self.psp[idx, i[idx]], d[idx]), v_rep[idx])
                u[idx] = u[idx] + du
                bad[idx] |= bad_rep
        return u, bad

    def _plan_safe(self, q, P, target, target_vel, centres, J_tip, converged):
        """The safe planner: u = 0 while not converged; the vectorised nominal
        (DLS tip servo, speed-limited) where no obstacle is within the screen's
        reach and it is inside the speed/length box; plan_safe itself elsewhere.
        Returns u, hold mask, failure mask."""
        B = self.B
        scs = self.scenarios
        u = np.zeros((B, 3))
        bad = np.zeros(B, dtype=bool)
        hold = ~converged
        if not converged.any():
            return u, hold, bad
        d = self.d
        p_tip = position_b(q, 1.0, d)
        v_att = -self.c[:, None] * (p_tip - target) + target_vel
        damping = np.array([s.safety.damping for s in scs])
        lam = damping * np.sqrt(np.sum(J_tip * J_tip, axis=(1, 2)) / 3.0)
        A = J_tip @ _T(J_tip) + (lam * lam)[:, None, None] * _EYE3
        y, _ = _solve(A, v_att)
        u_nom = np.einsum("bji,bj->bi", J_tip, y)
        peak = np.max(np.abs(u_nom), axis=1)
        scale = np.where((peak <= self.speed_max) | (peak == 0.0), 1.0, self.speed_max / np.where(peak > 0, peak, 1.0))
        u_nom = np.where((scale == 1.0)[:, None], u_nom, u_nom * scale[:, None])
        v = self.speed_max[:, None]
        lo = np.clip((self.q_min[:, None] - q) / self.dt, -v, v)
        hi = np.clip((self.q_max[:, None] - q) / self.dt, -v, v)
        lo = np.minimum(lo, hi)
        in_box = np.all((u_nom >= lo) & (u_nom <= hi), axis=1)
        near = np.zeros(B, dtype=bool)
        if self.M:
            screen = positions_along(q, _SAFE_SCREEN_XI, d)  # (B, 5, 3)
            gap = (
                np.linalg.norm(screen[:, :, None, :] - centres[:, None, :, :], axis=-1)
                - self.body_radius[:, None, None]
                - self.obs_radius[:, None, :]
            )  # (B, 5, M)
            speeds = np.sqrt(np.einsum("bmi,bmi->bm", self.obs_vel_est, self.obs_vel_est))
            k_unc = np.array([s.safety.uncertainty_k for s in scs])
            unc = k_unc * np.sqrt(np.maximum(np.einsum("bii->b", J_tip @ P @ _T(J_tip)), 0.0))
            act = np.array([s.safety.activation + s.safety.margin for s in scs])
            look = np.array([s.safety.lookahead for s in scs])
            reach = act[:, None] + unc[:, None] + speeds * look[:, None]
            near = np.any(
                np.min(gap, axis=1) - np.sum(q, axis=1)[:, None] / 24.0 < np.maximum(reach, self.rho0[:, None]), axis=1
            )
        fast = converged & ~near & in_box
        u[fast] = u_nom[fast]
        for b in np.flatnonzero(converged & ~fast & (self.k < self.steps)).tolist():
            sc = scs[b]
            obstacles = [
                ObstacleState(
                    position=centres[b, m].copy(),
                    velocity=self.obs_vel_est[b, m].copy(),
                    radius=float(self.obs_radius[b, m]),
                )
                for m in range(self.M)
            ]
            try:
                plan = plan_safe(
                    q[b].copy(),
                    P[b].copy(),
                    target[b].copy(),
                    target_vel[b].copy(),
                    obstacles,
                    sc.robot,
                    sc.field,
                    sc.safety,
                    self.dt,
                    True,
                )
                ub = np.asarray(plan.u, dtype=float)
                if not np.all(np.isfinite(ub)):
                    raise FloatingPointError("planner returned a non-finite command")
                u[b] = ub
                hold[b] = str(plan.status).startswith("hold")
            except (np.linalg.LinAlgError, FloatingPointError, ValueError):
                bad[b] = True
        return u, hold, bad

    def step(self):
        """One tick of every run (Simulation.step's order)."""
        B, dt = self.B, self.dt
        t = self.k * dt
        col = self.streams.tick()
        centres = self._obstacles_at(t) if self.M else np.zeros((B, 0, 3))
        target, target_vel = self._target_at(t)

        # 1. the tip tracker
        tip_true = position_b(self.q_true, 1.0, self.d)
        measured = ~((self.dropout > 0.0) & (self.streams.uniforms(col) < self.dropout))
        z = tip_true + self.sigma[:, None] * self.streams.sensor_normals(measured)

        # 2. the EKF
        self.ekf.step(self.u_prev, z, measured)
        q_est, P = self.ekf.x.copy(), self.ekf.P.copy()
        converged, J_tip = self._gate(q_est, P)

        # 3. the planner
        hold = np.zeros(B, dtype=bool)
        if self.planner == "none":
            u_planned, bad = np.zeros((B, 3)), np.zeros(B, dtype=bool)
        elif self.planner == "paper":
            with np.errstate(all="ignore"):
                u_planned, bad = self._plan_paper(q_est, target, centres, J_tip)
        else:
            u_planned, hold, bad = self._plan_safe(q_est, P, target, target_vel, centres, J_tip, converged)
        bad |= ~_all_finite(u_planned, 1)
        u_planned = np.where(bad[:, None], 0.0, u_planned)

        # 4. motors and the truth
        v = self.speed_max[:, None]
        u = np.clip(u_planned, -v, v)
        saturated = np.any(u != u_planned, axis=1)
        q_next = self.q_true + dt * u
        if self.streams.use_process.size:
            q_next = np.where(
                (self.process_sigma > 0.0)[:, None],
                q_next + self.process_sigma[:, None] * self.streams.process_normals(col),
                q_next,
            )
        q_next = np.clip(q_next, self.q_min[:, None], self.q_max[:, None])

        # metrics of this tick, on the truth at t
        if self.M:
            xi_c, dist = closest_points_b(self.q_true, centres, self.d)
            h = dist - self.body_radius[:, None] - self.obs_radius
            j = np.argmin(h, axis=1)
            rows = np.arange(B)
            clearance, clearance_xi = h[rows, j], xi_c[rows, j]
        else:
            clearance, clearance_xi = np.full(B, np.inf), np.full(B, np.nan)
        err = q_est - self.q_true
        w, singular = _solve(P, err)
        nees = np.where(singular, np.inf, np.einsum("bi,bi->b", err, w))
        nonfinite = bad | ~(
            _all_finite(self.q_true, 1) & _all_finite(q_est, 1) & _all_finite(P, (1, 2)) & _all_finite(u, 1)
        )
        self.metrics.add(
            tip_true=tip_true,
            tip_est=position_b(q_est, 1.0, self.d),
            target=target,
            q_err_max=np.max(np.abs(err), axis=1),
            clearance=clearance,
            clearance_xi=clearance_xi,
            nees=nees,
            nis=self.ekf.nis,
            measured=self.ekf.updated,
            collision=clearance < 0.0,
            saturated=saturated,
            hold=hold,
            converged=converged,
            nonfinite=nonfinite,
            dropped=~measured,
        )
        self.q_true = q_next
        self.u_prev = u
        self.k += 1


def run_batch(scenarios: Sequence[Scenario], progress=None) -> List[dict]:
    """Run every scenario for its duration in one batch (they must share
    :func:`shape_key`); returns one metrics dict per run, in order, with the
    keys and values of continuum.metrics.summarize (``wall_s`` is the run's
    share of the batch's stepping time, in proportion to its ticks).
    ``progress(ticks_done)`` is called after each tick if given. Raises
    ValueError for scenarios that cannot share a batch."""
    batch = _Batch(scenarios)
    results: List[dict] = [None] * batch.B  # type: ignore[list-item]
    ends: Dict[int, List[int]] = {}
    for b, n in enumerate(batch.steps.tolist()):
        ends.setdefault(n, []).append(b)
    start = time.perf_counter()
    for _ in range(int(batch.steps.max())):
        batch.step()
        for b in ends.get(batch.k, ()):
            results[b] = batch.metrics.summary(b, batch.scenarios[b])
        if progress is not None:
            progress(batch.k)
    wall = time.perf_counter() - start
    total = max(int(batch.steps.sum()), 1)
    for b, res in enumerate(results):
        share = wall * int(batch.steps[b]) / total
        res["wall_s"] = float(share)
        res["steps_per_s"] = json_safe(res["steps"] / share) if share > 0 else None
    return results


class OnlineSummary:
    """The metrics of one running :class:`~continuum.simulation.Simulation`,
    accumulated tick by tick in constant memory: :meth:`add` each Tick, then
    :meth:`summary` gives what continuum.metrics.summarize gives for the list
    of those ticks."""

    def __init__(self, scenario: Scenario, steps: int):
        tg = scenario.target
        has_target = tg is not None and (tg.position is not None or tg.circle is not None)
        moving = tg is not None and tg.position is None and tg.circle is not None
        self._metrics = BatchMetrics(
            1, [int(steps)], float(scenario.dt), [has_target], [moving], len(scenario.obstacles)
        )
        self._rank: Optional[int] = None

    def add(self, tick) -> None:
        """Count one tick."""
        row = lambda v: np.asarray(v, dtype=float).reshape(1, -1)  # noqa: E731
        one = lambda v: np.array([v])  # noqa: E731
        finite = all(np.all(np.isfinite(a)) for a in (tick.q_true, tick.q_est, tick.P, tick.u, tick.u_planned))
        self._metrics.add(
            tip_true=row(tick.tip_true),
            tip_est=row(tick.tip_est),
            target=row(tick.target),
            q_err_max=one(float(np.max(np.abs(np.asarray(tick.q_est) - np.asarray(tick.q_true))))),
            clearance=one(math.inf if tick.clearance_true is None else tick.clearance_true),
            clearance_xi=one(math.nan if tick.clearance_xi is None else tick.clearance_xi),
            nees=one(tick.nees),
            nis=one(math.nan if tick.nis is None else tick.nis),
            measured=one(tick.nis is not None),
            collision=one(bool(tick.collision)),
            saturated=one(bool(tick.saturated)),
            hold=one(str(tick.plan.status).startswith("hold")),
            converged=one(bool(tick.converged)),
            nonfinite=one(bool(tick.nonfinite or not finite)),
            dropped=one(tick.measurements is None),
        )
        rank = int(tick.observability_rank)
        self._rank = rank if self._rank is None else min(self._rank, rank)

    def summary(self, scenario: Scenario, wall_s: float) -> dict:
        """The summary of the ticks added so far (``scenario``: the one that ran)."""
        s = self._metrics.summary(0, scenario, float(wall_s))
        s["steps_per_s"] = json_safe(s["steps"] / wall_s) if wall_s > 0 else None
        s["segments"] = int(scenario.robot.n_segments)
        s["observability_rank"] = self._rank
        return s
