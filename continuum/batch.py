"""The batched engine: many runs of the closed loop of Fig. 4 advanced in lockstep as arrays.

:func:`run_batch` takes scenarios of one *shape* (same planner, number of
obstacles, number of PSPs and dt; see :func:`shape_key`) and returns, for
each, the metrics :func:`continuum.metrics.summarize` gives for
``Simulation(scenario)`` run for the scenario's duration. Everything else may
differ between the runs (seed, duration, gains, covariances, sensor noise,
dropout, limits, targets, obstacle paths); a run shorter than the batch's
longest stops at its own last tick, and finished runs are dropped from the
arrays as they accumulate.

Layout: the run axis is the *last* axis of every array (a vector of B runs is
(3, B), a matrix (3, 3, B)), so each component is one contiguous (B,) array
and the 3x3 algebra is written in closed form on components (adjugate inverses,
products as fixed-order sums of elementwise products) instead of stacks of tiny matrices.

Each run follows :class:`continuum.simulation.Simulation` tick by tick:

- the random streams are the simulation's: ``SeedSequence(seed).spawn(4)``
  gives the initial estimate's, the tracker's, the dropout's and the process
  noise's generators; each is drawn in the same order (the tracker only on
  ticks with a measurement, the dropout only when its probability is > 0,
  the process noise only when its std is > 0), in blocks ahead of need;
- the EKF is :class:`continuum.estimation.TendonEKF` written for a batch axis:
  the same predict, the same (iterated) update as filterpy computes it
  (K = P H^T S^-1, Joseph form), the same rejection of a non-finite update
  and the same windowed NIS;
- the convergence gate, the planners ``none`` and ``paper`` and the motors are
  vectorised; so is ``safe`` (:mod:`continuum.batch_safe`: the screen, the
  closest points, the nominal command, the barrier rows and the test of the
  nominal against them), with quadprog per run where the nominal violates a
  row or a bound and :func:`continuum.planning.plan_safe` itself where that QP
  fails;
- the metrics are accumulated online (no per-tick history):
  :class:`BatchMetrics`.

The kinematics (eq. 1, 5, 6 in the smooth coordinates (a, b, s) of
:mod:`continuum.kinematics`), the truth clearance and the EKF update are
compiled per-run loops (:mod:`continuum.batch_kernels`, numba), so the engine
does not depend on that module's private helpers and a tick costs few calls
whatever the batch size.
"""

from __future__ import annotations

import math
import time
from typing import List, Sequence

import numpy as np

from . import batch_kernels as _k
from . import batch_safe, validation
from .estimation import MIN_UPDATES as _MIN_UPDATES
from .estimation import NIS_GATE as _NIS_GATE
from .estimation import as_covariance
from .metrics import json_safe
from .online import BatchMetrics, OnlineSummary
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
#: Finished runs are dropped from the arrays once they are this share of the rows.
COMPACT_SHARE = 0.125

_SQRT3 = math.sqrt(3.0)


def shape_key(scenario: Scenario):
    """What runs must share to advance in one batch: (planner, number of
    obstacles, number of PSPs, dt, number of segments)."""
    return (
        scenario.planner,
        len(scenario.obstacles),
        len(scenario.field.psp),
        float(scenario.dt),
        scenario.robot.n_segments,
    )


def steps_of(scenario: Scenario) -> int:
    """Ticks of a run: duration / dt, rounded (as Simulation.run counts them)."""
    return int(round(scenario.duration / scenario.dt))


# --------------------------------------------------------------------------
# kinematics with the run axis last: q (3, B); sd = sqrt(3) d, td = 3 d (B,)
# (the per-run loops of continuum.batch_kernels)


def _xi_grid(xi, B: int):
    """xi (None: the tip; a float, (B,), (N, B) or anything that broadcasts
    against (B,)) as a contiguous (N, B) grid and the trailing shape of the
    result ((B,) or (N, B))."""
    if xi is None:
        return np.ones((1, B)), (B,)
    x = np.asarray(xi, dtype=float)
    shape = np.broadcast_shapes(x.shape, (B,))
    # a writable copy: one compiled kernel for every xi (a read-only view would make another)
    return np.array(np.broadcast_to(x, shape).reshape(-1, B), order="C"), shape


def point(q, sd, td, xi=None):
    """p(q, xi) (eq. 1/5) for each run, (3,) + the shape of xi against (B,)
    (xi None: the tip, (3, B))."""
    q = np.ascontiguousarray(q, dtype=float)
    grid, shape = _xi_grid(xi, q.shape[-1])
    p = _k.points(q, np.ascontiguousarray(sd, dtype=float), np.ascontiguousarray(td, dtype=float), grid)
    return p.reshape((3,) + shape)


def point_and_jacobian(q, sd, td, xi=None):
    """p(q, xi) (3, ...) and eq. (6) J = dp/dq (3, 3, ...) for each run (xi as
    for :func:`point`): J = D(a, b, s) xi M with D = dp/d(a, b, s) and M the
    constant d(a, b, s)/dq of continuum.kinematics.jacobian."""
    q = np.ascontiguousarray(q, dtype=float)
    grid, shape = _xi_grid(xi, q.shape[-1])
    p, J = _k.points_and_jacobians(
        q, np.ascontiguousarray(sd, dtype=float), np.ascontiguousarray(td, dtype=float), grid
    )
    return p.reshape((3,) + shape), J.reshape((3, 3) + shape)


def closest_points(q, centres, sd, td, samples: int = CLEARANCE_SAMPLES):
    """continuum.geometry.closest_points for each run: centres (3, M, B) ->
    (xi* (M, B), distance (M, B)): the best of ``samples`` backbone samples
    xi_k = k / (samples - 1), refined by a parabola through its neighbours and
    kept where no worse (continuum.batch_kernels.closest_points)."""
    return _k.closest_points(
        np.ascontiguousarray(q, dtype=float),
        np.ascontiguousarray(centres, dtype=float),
        np.ascontiguousarray(sd, dtype=float),
        np.ascontiguousarray(td, dtype=float),
        int(samples),
    )


# --------------------------------------------------------------------------
# 3x3 algebra on components, the run axis last


# Products are written as sums of elementwise products in a fixed order (not
# einsum, whose rounding depends on the batch size): a run's numbers do not
# depend on which runs share its batch.


def _mm(A, C):
    """A C per run, (3, 3, B)."""
    out = A[:, 0, None] * C[0]
    out += A[:, 1, None] * C[1]
    out += A[:, 2, None] * C[2]
    return out


def _mmT(A, C):
    """A C^T per run, (3, 3, B)."""
    return _mm(A, C.swapaxes(0, 1))


def _mv(A, v):
    """A v per run, (3, B)."""
    return A[:, 0] * v[0] + A[:, 1] * v[1] + A[:, 2] * v[2]


def _dot(u, v):
    """u . v per run, (B,)."""
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _rank3(J):
    """The rank of each run's 3x3 tip Jacobian (3, 3, B) by the rule of
    continuum.kinematics.observability (singular values above sigma_max 3 eps):
    3 wherever |det J| > 3 eps |J|_F^3 proves it (sigma_min >= |det| /
    sigma_max^2 and sigma_max <= |J|_F), the SVD for the others, 0 where J is
    not finite."""
    a, b, c = J[0]
    d, e, f = J[1]
    g, h, i = J[2]
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    fro = np.sqrt(np.sum(J * J, axis=(0, 1)))
    rank = np.full(J.shape[-1], 3)
    unsure = ~(np.abs(det) > 3.0 * np.finfo(float).eps * fro**3)
    if unsure.any():
        finite = np.all(np.isfinite(J), axis=(0, 1))
        rank[unsure & ~finite] = 0
        check = np.flatnonzero(unsure & finite)
        if check.size:
            sv = np.linalg.svd(np.moveaxis(J[:, :, check], -1, 0), compute_uv=False)
            rank[check] = np.sum(sv > sv[:, :1] * 3.0 * np.finfo(float).eps, axis=-1)
    return rank


def _inv(A):
    """A^-1 of each 3x3 (adjugate over determinant) and the mask of the runs
    where it does not exist (determinant 0 or not finite; NaN/inf there)."""
    a, b, c = A[0]
    d, e, f = A[1]
    g, h, i = A[2]
    out = np.empty_like(A)
    out[0, 0] = e * i - f * h
    out[1, 0] = f * g - d * i
    out[2, 0] = d * h - e * g
    out[0, 1] = c * h - b * i
    out[1, 1] = a * i - c * g
    out[2, 1] = b * g - a * h
    out[0, 2] = b * f - c * e
    out[1, 2] = c * d - a * f
    out[2, 2] = a * e - b * d
    det = a * out[0, 0] + b * out[1, 0] + c * out[2, 0]
    singular = ~(np.isfinite(det) & (det != 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        out /= det
    return out, singular


def _solve(A, v):
    """x with A x = v per run (A (3, 3, B), v (3, B)) and the (B,) mask of the
    runs where A is singular."""
    inv, singular = _inv(A)
    return _mv(inv, v), singular


def _all_below(C, bound):
    """Whether every eigenvalue of the symmetric C (3, 3, B) is < bound (B,):
    bound I - C positive definite, by its leading principal minors (Sylvester)."""
    m00, m11, m22 = bound - C[0, 0], bound - C[1, 1], bound - C[2, 2]
    m01, m02, m10, m12, m20, m21 = -C[0, 1], -C[0, 2], -C[1, 0], -C[1, 2], -C[2, 0], -C[2, 1]
    m2 = m00 * m11 - m01 * m10
    det = m00 * (m11 * m22 - m12 * m21) - m01 * (m10 * m22 - m12 * m20) + m02 * (m10 * m21 - m11 * m20)
    return (m00 > 0.0) & (m2 > 0.0) & (det > 0.0)


def _first_min(values):
    """Smallest of values (K, B) (an array or a sequence of K (B,) arrays) per
    run and its first index (np.argmin's), (B,) each."""
    best = values[0]
    where = np.zeros(best.shape, dtype=int)
    for k in range(1, len(values)):
        closer = values[k] < best
        best = np.where(closer, values[k], best)
        where = np.where(closer, k, where)
    return best, where


def _clip(x, lo, hi):
    """np.clip(x, lo, hi) as np.clip defines it, min(max(x, lo), hi), without its
    Python-level wrapper."""
    return np.minimum(np.maximum(x, lo), hi)


def _max_abs(v):
    """max_i |v_i| per run for v (3, B)."""
    return np.maximum(np.maximum(np.abs(v[0]), np.abs(v[1])), np.abs(v[2]))


def _finite(a):
    """Whether every component of each run is finite, (B,)."""
    return np.isfinite(a.reshape(-1, a.shape[-1])).all(axis=0)


# --------------------------------------------------------------------------
# the batched EKF


class BatchEKF:
    """:class:`continuum.estimation.TendonEKF` with a batch axis (last).

    x (3, B), P (3, 3, B); Q, R (3, 3, B); dt a float; sd = sqrt(3) d, td = 3 d
    and iterations (B,). :meth:`step` predicts x + dt u, P + Q and, for the
    runs with a measurement, applies filterpy's update (K = P H^T S^-1, Joseph
    form) linearised at the prediction, then re-linearised at its own result
    while ``iterations`` allows and a pass moves the state by at least
    IEKF_TOL; an update whose state, covariance or S is not finite (or whose S
    is singular) is rejected and the prediction kept.
    """

    PER_RUN = (
        "x",
        "P",
        "Q",
        "R",
        "sd",
        "td",
        "iterations",
        "nis",
        "updated",
        "_nis_ring",
        "_nis_sum",
        "_nis_count",
        "updates",
        "rejected_updates",
    )

    def __init__(self, x0, P0, Q, R, dt: float, sd, td, iterations):
        self.x = np.array(x0, dtype=float, order="C")
        self.P = np.array(P0, dtype=float, order="C")
        self.Q = np.ascontiguousarray(Q, dtype=float)
        self.R = np.ascontiguousarray(R, dtype=float)
        self.dt = float(dt)
        self.sd = np.asarray(sd, dtype=float)
        self.td = np.asarray(td, dtype=float)
        self.iterations = np.asarray(iterations, dtype=int)
        B = self.x.shape[-1]
        self.nis = np.full(B, np.nan)
        """Last NIS (NaN on a tick without an accepted update)."""
        self.updated = np.zeros(B, dtype=bool)
        """Whether this tick's update was accepted."""
        self._nis_ring = np.zeros((NIS_WINDOW, B))
        self._nis_sum = np.zeros(B)
        self._nis_count = np.zeros(B, dtype=int)
        self.updates = np.zeros(B, dtype=int)
        self.rejected_updates = np.zeros(B, dtype=int)

    def keep(self, rows):
        """Keep only the runs ``rows`` (an index array), in that order (C-ordered
        arrays: the kernel's in-place update needs them so)."""
        for name in self.PER_RUN:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[..., rows]))

    def windowed_nis(self):
        """Mean NIS over the last NIS_WINDOW accepted updates, NaN before any, (B,)."""
        n = np.minimum(self._nis_count, NIS_WINDOW)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, self._nis_sum / np.maximum(n, 1), np.nan)

    def step(self, u, z, measured):
        """Predict with u (3, B); update the ``measured`` runs with z (3, B)
        (continuum.batch_kernels.ekf_step)."""
        _k.ekf_step(
            self.x,
            self.P,
            self.Q,
            self.R,
            np.ascontiguousarray(u, dtype=float),
            np.ascontiguousarray(z, dtype=float),
            np.ascontiguousarray(measured, dtype=bool),
            self.dt,
            self.sd,
            self.td,
            self.iterations,
            IEKF_TOL,
            self.nis,
            self.updated,
            self._nis_ring,
            self._nis_sum,
            self._nis_count,
            self.updates,
            self.rejected_updates,
        )


# --------------------------------------------------------------------------
# the random streams of Simulation.reset, drawn in blocks


class _Streams:
    """Per-run generators seeded as Simulation.reset seeds them; the tracker's
    normals, the dropout's uniforms and the process noise's normals are drawn
    RANDOM_BLOCK ticks ahead (a generator gives the same numbers one by one
    or in one call). Buffers keep the run axis last."""

    PER_RUN = ("use_dropout", "use_process", "_normals", "_normal_ptr", "_uniforms", "_process")

    def __init__(self, seeds, dropout, process_sigma):
        self.use_dropout = np.asarray(dropout) > 0.0
        self.use_process = np.asarray(process_sigma) > 0.0
        use_dropout, use_process = self.use_dropout.tolist(), self.use_process.tolist()
        self.sensor, self.dropout, self.process, self.init = [], [], [], []
        for i, seed in enumerate(seeds):
            init_ss, sensor_ss, dropout_ss, process_ss = np.random.SeedSequence(int(seed)).spawn(4)
            self.init.append(init_ss)
            self.sensor.append(np.random.default_rng(sensor_ss))
            # a stream the run never draws from needs no generator
            self.dropout.append(np.random.default_rng(dropout_ss) if use_dropout[i] else None)
            self.process.append(np.random.default_rng(process_ss) if use_process[i] else None)
        B = len(seeds)
        self._normals = np.empty((RANDOM_BLOCK, 3, B))
        for i, g in enumerate(self.sensor):
            self._normals[:, :, i] = g.standard_normal((RANDOM_BLOCK, 3))
        self._normal_ptr = np.zeros(B, dtype=int)
        self._uniforms = np.zeros((RANDOM_BLOCK, B))
        self._process = np.zeros((RANDOM_BLOCK, 3, B))
        self._k = 0

    def keep(self, rows):
        """Keep only the runs ``rows`` (an index array), in that order."""
        for name in self.PER_RUN:
            setattr(self, name, getattr(self, name)[..., rows])
        rows = rows.tolist()
        for name in ("sensor", "dropout", "process", "init"):
            gens = getattr(self, name)
            setattr(self, name, [gens[i] for i in rows])

    def tick(self):
        """Refill the per-tick streams at the start of each block; returns the
        column of this tick."""
        col = self._k % RANDOM_BLOCK
        if col == 0:
            for i in np.flatnonzero(self.use_dropout).tolist():
                self._uniforms[:, i] = self.dropout[i].random(RANDOM_BLOCK)
            for i in np.flatnonzero(self.use_process).tolist():
                self._process[:, :, i] = self.process[i].standard_normal((RANDOM_BLOCK, 3))
        self._k += 1
        return col

    def uniforms(self, col):
        return self._uniforms[col]

    def process_normals(self, col):
        return self._process[col]

    def sensor_normals(self, measured, every: bool):
        """The next tracker normals of the ``measured`` runs, (3, B) (zeros
        elsewhere); ``every``: all runs are measured."""
        B = measured.shape[0]
        ptr = self._normal_ptr
        if every and B and ptr[0] == ptr[-1] and np.all(ptr == ptr[0]):
            out = self._normals[int(ptr[0])].copy()
            ptr += 1
        else:
            out = np.zeros((3, B))
            idx = np.flatnonzero(measured)
            out[:, idx] = self._normals[ptr[idx], :, idx].T
            ptr[idx] += 1
        for i in np.flatnonzero(ptr >= RANDOM_BLOCK).tolist():
            self._normals[:, :, i] = self.sensor[i].standard_normal((RANDOM_BLOCK, 3))
            ptr[i] = 0
        return out


# --------------------------------------------------------------------------
# per-run parameters as arrays, the run axis last


def _stack(scenarios, get):
    """One number (or tuple) per run: (B,) or (n, B)."""
    return np.ascontiguousarray(np.array([get(sc) for sc in scenarios], dtype=float).T)


def _covariances(scenarios, name: str):
    """as_covariance of each run's estimator.<name>, (B, 3, 3), checked once per
    distinct value."""
    seen: dict = {}
    out = []
    for sc in scenarios:
        value = getattr(sc.estimator, name)
        try:
            key = (type(value), value)
            hash(key)
        except TypeError:  # an unhashable value (an array): no caching
            out.append(as_covariance(value, name))
            continue
        if key not in seen:
            seen[key] = as_covariance(value, name)
        out.append(seen[key])
    return np.array(out, dtype=float).reshape(len(out), 3, 3)


def _targets(scenarios, tip0):
    """Per-run target description: kind (0 = hold the start tip, 1 = fixed,
    2 = circle), fixed position (3, B), circle centre (3, B), radius, omega (B,)."""
    B = len(scenarios)
    kind = np.zeros(B, dtype=int)
    fixed = np.array(tip0, dtype=float)
    centre = np.zeros((3, B))
    radius = np.zeros(B)
    omega = np.zeros(B)
    for b, sc in enumerate(scenarios):
        tg = sc.target
        if tg is None or (tg.position is None and tg.circle is None):
            continue
        if tg.circle is not None:
            kind[b] = 2
            centre[:, b] = tg.circle.center
            radius[b] = tg.circle.radius
            omega[b] = 2.0 * math.pi / tg.circle.period
        else:
            kind[b] = 1
            fixed[:, b] = tg.position
    return kind, fixed, centre, radius, omega


def _obstacle_paths(scenarios, M):
    """Per-run obstacle motion: start (3, M, B), velocity (3, M, B), radius
    (M, B) and padded waypoints (times (M, W, B) with +inf padding, points
    (M, W, 3, B), count (M, B)) for the obstacles that have them."""
    B = len(scenarios)
    start = np.zeros((3, M, B))
    vel = np.zeros((3, M, B))
    radius = np.zeros((M, B))
    W = max([len(o.waypoints) for sc in scenarios for o in sc.obstacles if o.waypoints] or [0])
    wt = np.full((M, max(W, 1), B), np.inf)
    wp = np.zeros((M, max(W, 1), 3, B))
    wn = np.zeros((M, B), dtype=int)
    for b, sc in enumerate(scenarios):
        for m, o in enumerate(sc.obstacles):
            start[:, m, b] = o.position
            vel[:, m, b] = o.velocity
            radius[m, b] = o.radius
            if o.waypoints:
                rows = np.asarray(o.waypoints, dtype=float)
                wn[m, b] = rows.shape[0]
                wt[m, : rows.shape[0], b] = rows[:, 0]
                wp[m, : rows.shape[0], :, b] = rows[:, 1:]
    return start, vel, radius, wt, wp, wn


def _waypoint_positions(t, wt, wp, wn):
    """np.interp of each waypoint track at t (held at the ends), (3, M, B)."""
    j = np.sum(wt <= t, axis=1)  # waypoints at or before t, (M, B)
    last = np.maximum(wn - 1, 0)
    lo = np.clip(j - 1, 0, last)
    hi = np.clip(j, 0, last)
    t_lo = np.take_along_axis(wt, lo[:, None, :], 1)[:, 0]
    t_hi = np.take_along_axis(wt, hi[:, None, :], 1)[:, 0]
    p_lo = np.take_along_axis(wp, lo[:, None, None, :], 1)[:, 0]  # (M, 3, B)
    p_hi = np.take_along_axis(wp, hi[:, None, None, :], 1)[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        slope = (p_hi - p_lo) / (t_hi - t_lo)[:, None, :]
        inner = (hi > lo)[:, None, :]
        p = np.where(inner, slope * (t - t_lo)[:, None, :] + p_lo, np.where((j == 0)[:, None, :], p_lo, p_hi))
    return p.transpose(1, 0, 2)


def _initial_estimate(seed_sequence, mean, cov, factors: dict):
    """default_rng(seed_sequence).multivariate_normal(mean, cov) (Simulation's
    random initial estimate), the SVD of each distinct cov computed once: the
    first run with a cov draws through multivariate_normal itself (its checks
    and warnings), the others as it draws, mean + z (u sqrt(s))^T with z the
    generator's three standard normals. ``factors`` caches u sqrt(s) by cov."""
    rng = np.random.default_rng(seed_sequence)
    key = cov.tobytes()
    factor = factors.get(key)
    if factor is None:
        u, s, _ = np.linalg.svd(cov)
        factors[key] = u * np.sqrt(s)
        return rng.multivariate_normal(mean, cov)
    return mean + rng.standard_normal(3) @ factor.T


def _norm(v):
    """|v| over the first axis."""
    return np.sqrt(np.sum(v * v, axis=0))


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
    """The state of B runs of one shape; :meth:`step` is Simulation.step for all
    of them; :meth:`keep` drops finished runs from every array."""

    # Runs past their last tick (k >= steps) keep being stepped until they are
    # dropped, but are no longer counted nor planned per run.
    PER_RUN = (
        "steps",
        "ids",
        "d",
        "sd",
        "td",
        "body_radius",
        "speed_max",
        "q_min",
        "q_max",
        "process_sigma",
        "sigma",
        "dropout",
        "c",
        "eta",
        "rho0",
        "psp",
        "sigma_gate",
        "damping",
        "k_unc",
        "reach_base",
        "lookahead",
        "q_true",
        "target_kind",
        "target_fixed",
        "circle_c",
        "circle_r",
        "circle_w",
        "obs_start",
        "obs_vel",
        "obs_radius",
        "wp_t",
        "wp_p",
        "wp_n",
        "obs_vel_est",
        "u_prev",
    )

    def __init__(self, scenarios: Sequence[Scenario]):
        self.planner, M, _, dt, _ = _check_batch(scenarios)
        self.steps = np.array([steps_of(sc) for sc in scenarios], dtype=int)
        self.scenarios = list(scenarios)
        B = len(scenarios)
        self.ids = np.arange(B)
        """Each row's index into the scenarios given."""
        self.B, self.M, self.dt = B, M, dt
        self.k = 0
        st = lambda get: _stack(scenarios, get)  # noqa: E731
        self.d = st(lambda s: s.robot.d)
        self.sd = _SQRT3 * self.d
        self.td = 3.0 * self.d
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
        self.psp = st(lambda s: s.field.psp).reshape(-1, B)  # (n_psp, B)
        self.sigma_gate = st(lambda s: s.safety.sigma_gate)
        self.damping = st(lambda s: s.safety.damping)
        self.k_unc = st(lambda s: s.safety.uncertainty_k)
        self.reach_base = st(lambda s: s.safety.activation + s.safety.margin)
        self.lookahead = st(lambda s: s.safety.lookahead)
        self.q_true = st(lambda s: s.robot.q0)
        self.any_dropout = bool(np.any(self.dropout > 0.0))
        self.any_process = bool(np.any(self.process_sigma > 0.0))
        self.streams = _Streams([s.seed for s in scenarios], self.dropout, self.process_sigma)
        P0 = _covariances(scenarios, "P0")  # (B, 3, 3)
        x0 = np.empty((3, B))
        factors: dict = {}
        for b, s in enumerate(scenarios):
            if isinstance(s.estimator.x0, str):
                x0[:, b] = _initial_estimate(self.streams.init[b], self.q_true[:, b], P0[b], factors)
            else:
                x0[:, b] = s.estimator.x0
        cov = lambda name: _covariances(scenarios, name).transpose(1, 2, 0)  # noqa: E731
        self.ekf = BatchEKF(
            x0,
            P0.transpose(1, 2, 0),
            cov("Q"),
            cov("R"),
            dt,
            self.sd,
            self.td,
            [s.estimator.iterations for s in scenarios],
        )
        tip0 = point(self.q_true, self.sd, self.td)
        self.target_kind, self.target_fixed, self.circle_c, self.circle_r, self.circle_w = _targets(scenarios, tip0)
        (self.obs_start, self.obs_vel, self.obs_radius, self.wp_t, self.wp_p, self.wp_n) = _obstacle_paths(scenarios, M)
        self.has_waypoints = bool(np.any(self.wp_n > 0))
        self.safe = batch_safe.SafeParams(scenarios) if self.planner == "safe" else None
        self.obs_prev = None
        self.obs_vel_est = np.zeros((3, M, B))
        self.u_prev = np.zeros((3, B))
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

    @property
    def rows(self) -> int:
        return self.q_true.shape[-1]

    def keep(self, rows):
        """Keep only the runs ``rows`` (an index array into the current rows), in that order."""
        for name in self.PER_RUN:
            setattr(self, name, np.ascontiguousarray(getattr(self, name)[..., rows]))
        if self.obs_prev is not None:
            self.obs_prev = self.obs_prev[..., rows]
        self.scenarios = [self.scenarios[i] for i in rows.tolist()]
        if self.safe is not None:
            self.safe.keep(rows)
        self.ekf.keep(rows)
        self.streams.keep(rows)
        self.metrics.keep(rows)

    # ---- pieces of one tick ----------------------------------------------------
    def _obstacles_at(self, t):
        """Obstacle centres at t (Simulation's scripted motion), (3, M, B); for
        ``safe``, also the tracker's smoothed, capped velocity estimate."""
        p = self.obs_start + self.obs_vel * t
        if self.has_waypoints:
            p = np.where(self.wp_n > 0, _waypoint_positions(t, self.wp_t, self.wp_p, self.wp_n), p)
        if self.planner == "safe" and self.obs_prev is not None:
            raw = (p - self.obs_prev) / self.dt
            speed = _norm(raw)
            raw = np.where(
                speed > _OBSTACLE_SPEED_CAP,
                raw * (_OBSTACLE_SPEED_CAP / np.where(speed > 0, speed, 1.0)),
                raw,
            )
            a = _OBSTACLE_VELOCITY_SMOOTHING
            self.obs_vel_est = (1.0 - a) * self.obs_vel_est + a * raw
        self.obs_prev = p
        return p

    def _target_at(self, t):
        """Target position and velocity (3, B) at t."""
        circ = self.target_kind == 2
        if not circ.any():
            return self.target_fixed, np.zeros_like(self.target_fixed)
        pos = self.target_fixed.copy()
        vel = np.zeros_like(pos)
        w = self.circle_w[circ]
        ct, st = np.cos(w * t), np.sin(w * t)
        r = self.circle_r[circ]
        pos[:, circ] = self.circle_c[:, circ] + r * np.stack([ct, st, np.zeros_like(ct)])
        vel[:, circ] = (r * w) * np.stack([-st, ct, np.zeros_like(ct)])
        return pos, vel

    def _gate(self, J_tip, P):
        """Simulation's convergence gate: tip std from P under sigma_gate, at least
        _MIN_UPDATES updates, windowed NIS under _NIS_GATE. Also returns J P J^T."""
        tip_cov = _mmT(_mm(J_tip, P), J_tip)
        tip_ok = _all_below(tip_cov, self.sigma_gate * self.sigma_gate)
        wnis = self.ekf.windowed_nis()
        with np.errstate(invalid="ignore"):
            ok = tip_ok & (self.sigma_gate > 0.0) & (self.ekf.updates >= _MIN_UPDATES) & (wnis < _NIS_GATE)
        return ok, tip_cov

    def _plan_paper(self, q, p_tip, target, centres, J_tip):
        """Eq. (29) as plan_paper evaluates it; returns u (3, B) and the mask of runs
        whose plain inverse failed."""
        sd, td = self.sd, self.td
        v_att = -self.c * (p_tip - target)
        u, bad = _solve(J_tip, v_att)
        if self.M:
            pts = point(q, sd, td, self.psp)  # (3, n, B)
            dist = _norm(pts[:, :, None, :] - centres[:, None, :, :])  # (n, M, B)
            # the first smallest, in plan_paper's (PSP, obstacle) order
            rho, flat = _first_min(dist.reshape(-1, dist.shape[-1]))
            best_i, best_j = np.divmod(flat, self.M)
            push = (rho > 0.0) & (rho < self.rho0)
            if push.any():
                idx = np.flatnonzero(push)
                i, j, r = best_i[idx], best_j[idx], rho[idx]
                direction = (pts[:, i, idx] - centres[:, j, idx]) / r
                gain = self.eta[idx] * (1.0 / r - 1.0 / self.rho0[idx]) / (r * r)
                _, J_a = point_and_jacobian(q[:, idx], sd[idx], td[idx], self.psp[i, idx])
                du, bad_rep = _solve(J_a, gain * direction)
                u[:, idx] += du
                bad[idx] |= bad_rep
        return u, bad

    def _plan_safe(self, q, P, p_tip, target, target_vel, centres, J_tip, tip_cov, converged):
        """The safe planner (continuum.planning.plan_safe) of every run, through
        continuum.batch_safe: u = 0 while not converged; the screen, the closest
        points, the nominal with its repulsion and speed limit, the barrier rows
        and the test of the nominal against them and the bounds vectorised (a
        nominal that passes is the QP's optimum); the QP (solve_safety_qp) for the
        runs whose nominal fails it; plan_safe itself for the runs whose QP fails
        (its fallback) and those whose estimate or damped inverses are not usable.
        Returns u, hold mask, failure mask."""
        B = self.rows
        u = np.zeros((3, B))
        bad = np.zeros(B, dtype=bool)
        hold = ~converged
        live = converged & (self.k < self.steps)
        if not live.any():
            return u, hold, bad
        sd, td, sp = self.sd, self.td, self.safe
        assert sp is not None  # made for the planner safe
        rows = None
        with np.errstate(all="ignore"):
            v_att = -self.c * (p_tip - target) + target_vel
            lam = self.damping * np.sqrt(np.sum(J_tip * J_tip, axis=(0, 1)) / 3.0)
            u_nom, singular = batch_safe.dls_command(J_tip, v_att, lam)
            if self.M:
                reach, unc = batch_safe.barrier_reach(
                    tip_cov, self.obs_vel_est, self.k_unc, self.reach_base, self.lookahead
                )
                near = live & batch_safe.screen(q, sd, td, centres, self.body_radius, self.obs_radius, reach, self.rho0)
                if near.any():
                    xi_c, dist_c, rho, in_reach = batch_safe.closest(
                        q, sd, td, centres, self.body_radius, self.obs_radius, reach
                    )
                    p_c, J_c = point_and_jacobian(q, sd, td, xi_c)
                    du, singular_rep = batch_safe.repulsion(p_c, J_c, centres, dist_c, rho, self.eta, self.rho0, lam)
                    u_nom = np.where(near, u_nom + du, u_nom)
                    singular |= near & singular_rep
                    in_reach &= near
                    if in_reach.any():
                        p_body, J_body = point_and_jacobian(q, sd, td, batch_safe.BODY_XI)
                        rows = batch_safe.barrier_rows(
                            p_body,
                            J_body,
                            p_c,
                            J_c,
                            P,
                            centres,
                            self.obs_vel_est,
                            self.body_radius + self.obs_radius + sp.margin,
                            2.0 * unc,
                            self.lookahead,
                            self.k_unc,
                            sp.alpha,
                            sp.activation,
                            sp.hull_stretch,
                            sp.hull_lateral,
                            in_reach,
                        )
            u_nom = batch_safe.speed_limited(u_nom, self.speed_max)
            lo, hi = batch_safe.speed_bounds(q, self.q_min, self.q_max, self.speed_max, self.dt)
            nominal_ok = batch_safe.nominal_is_safe(rows, u_nom, lo, hi)
        one_by_one = live & (singular | ~(_finite(q) & _finite(P) & _finite(u_nom)))
        direct = live & ~one_by_one & nominal_ok
        u[:, direct] = u_nom[:, direct]
        qp_runs = np.flatnonzero(live & ~one_by_one & ~nominal_ok).tolist()
        if qp_runs:
            u_qp, failed = batch_safe.qp_command(qp_runs, rows, J_tip, u_nom, lo, hi, self.speed_max)
            u[:, qp_runs] = u_qp
            one_by_one[failed] = True
        for b in np.flatnonzero(one_by_one).tolist():
            u[:, b], hold[b], bad[b] = self._plan_safe_one(b, q, P, target, target_vel, centres)
        return u, hold, bad

    def _plan_safe_one(self, b, q, P, target, target_vel, centres):
        """plan_safe for run b alone: its command (3,), whether it holds, whether it failed."""
        sc = self.scenarios[b]
        obstacles = [
            ObstacleState(
                position=centres[:, m, b].copy(),
                velocity=self.obs_vel_est[:, m, b].copy(),
                radius=float(self.obs_radius[m, b]),
            )
            for m in range(self.M)
        ]
        try:
            plan = plan_safe(
                q[:, b].copy(),
                P[:, :, b].copy(),
                target[:, b].copy(),
                target_vel[:, b].copy(),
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
            return ub, str(plan.status).startswith("hold"), False
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            return np.zeros(3), False, True

    def _clearance(self, centres):
        """The truth clearance of every run (smallest over the obstacles) and where
        on the backbone it is, (B,) each."""
        xi_c, dist = closest_points(self.q_true, centres, self.sd, self.td)
        h = dist - self.body_radius - self.obs_radius  # (M, B)
        clearance, j = _first_min(h)
        xi = xi_c[0] if self.M == 1 else np.take_along_axis(xi_c, j[None], 0)[0]
        return clearance, xi

    def step(self):
        """One tick of every run (Simulation.step's order)."""
        B, dt = self.rows, self.dt
        sd, td = self.sd, self.td
        t = self.k * dt
        col = self.streams.tick()
        centres = self._obstacles_at(t) if self.M else None
        target, target_vel = self._target_at(t)

        # 1. the tip tracker
        tip_true = point(self.q_true, sd, td)
        if self.any_dropout:
            measured = ~(self.streams.use_dropout & (self.streams.uniforms(col) < self.dropout))
            every = bool(measured.all())
        else:
            measured, every = np.ones(B, dtype=bool), True
        z = tip_true + self.sigma * self.streams.sensor_normals(measured, every)

        # 2. the EKF
        self.ekf.step(self.u_prev, z, measured)
        q_est, P = self.ekf.x, self.ekf.P
        p_est, J_tip = point_and_jacobian(q_est, sd, td)
        converged, tip_cov = self._gate(J_tip, P)

        # 3. the planner
        hold = np.zeros(B, dtype=bool)
        if self.planner == "none":
            u_planned, bad = np.zeros((3, B)), np.zeros(B, dtype=bool)
        elif self.planner == "paper":
            with np.errstate(all="ignore"):
                u_planned, bad = self._plan_paper(q_est, p_est, target, centres, J_tip)
        else:
            u_planned, hold, bad = self._plan_safe(
                q_est, P, p_est, target, target_vel, centres, J_tip, tip_cov, converged
            )
        if self.planner != "none":
            bad |= ~_finite(u_planned)
            u_planned = np.where(bad, 0.0, u_planned)

        # 4. motors and the truth
        if self.planner == "none":
            u, saturated = u_planned, np.zeros(B, dtype=bool)
        else:
            v = self.speed_max
            u = _clip(u_planned, -v, v)
            saturated = np.any(u != u_planned, axis=0)
        q_next = self.q_true + dt * u
        if self.any_process:
            q_next = np.where(
                self.process_sigma > 0.0,
                q_next + self.process_sigma * self.streams.process_normals(col),
                q_next,
            )
        q_next = _clip(q_next, self.q_min, self.q_max)

        # metrics of this tick, on the truth at t
        if self.M:
            clearance, clearance_xi = self._clearance(centres)
        else:
            clearance, clearance_xi = np.full(B, np.inf), np.full(B, np.nan)
        err = q_est - self.q_true
        w, singular = _solve(P, err)
        nees = np.where(singular, np.inf, _dot(err, w))
        nonfinite = bad | ~(_finite(self.q_true) & _finite(q_est) & _finite(P) & _finite(u))
        self.metrics.add(
            tip_est_error=_norm(p_est - tip_true),
            tip_error=_norm(tip_true - target),
            q_err_max=_max_abs(err),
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
            rank=_rank3(J_tip),
        )
        self.q_true = q_next
        self.u_prev = u
        self.k += 1


def run_batch(scenarios: Sequence[Scenario], progress=None) -> List[dict]:
    """Run every scenario for its duration in one batch (they must share
    :func:`shape_key`); returns one metrics dict per run, in order, with the
    keys and values of continuum.metrics.summarize (``wall_s`` is the run's
    share of the batch's stepping time, in proportion to its ticks).
    ``progress(ticks_done)`` is called after each tick if given. Every
    scenario is checked first as :class:`~continuum.simulation.Simulation`
    checks it (:func:`continuum.validation.check_scenario`; ValueError
    naming the run and the value); ValueError too for scenarios that cannot
    share a batch.

    The arrays hold one segment: runs of an arm of several segments go
    through :class:`~continuum.simulation.Simulation`, one after the other
    (:func:`run_one_by_one`), with the same results."""
    checked = []
    for i, sc in enumerate(scenarios):
        try:
            checked.append(validation.check_scenario(sc))
        except validation.ParameterError as exc:
            raise ValueError(f"run_batch: scenario {i}: {exc}") from None
    return run_checked_batch(checked, progress)


def run_checked_batch(scenarios: Sequence[Scenario], progress=None) -> List[dict]:
    """:func:`run_batch` for scenarios already checked by
    :func:`continuum.validation.check_scenario` (the sweep's, validated as
    scenario files are before anything runs): nothing is checked again."""
    if scenarios and scenarios[0].robot.n_segments > 1:
        return run_one_by_one(scenarios, progress)
    _k.warm_up()
    batch = _Batch(scenarios)
    results: List[dict] = [None] * batch.B  # type: ignore[list-item]
    all_steps = batch.steps.copy()
    finished = 0  # finished runs still in the arrays
    start = time.perf_counter()
    for _ in range(int(all_steps.max())):
        batch.step()
        ending = np.flatnonzero(batch.steps == batch.k)
        for row in ending.tolist():
            results[int(batch.ids[row])] = batch.metrics.summary(row, batch.scenarios[row])
        finished += ending.size
        if finished and finished >= COMPACT_SHARE * batch.rows and finished < batch.rows:
            batch.keep(np.flatnonzero(batch.steps > batch.k))
            finished = 0
        if progress is not None:
            progress(batch.k)
    wall = time.perf_counter() - start
    total = max(int(all_steps.sum()), 1)
    for b, res in enumerate(results):
        share = wall * int(all_steps[b]) / total
        res["wall_s"] = float(share)
        res["steps_per_s"] = json_safe(res["steps"] / share) if share > 0 else None
    return results


def run_one_by_one(scenarios: Sequence[Scenario], progress=None) -> List[dict]:
    """Each scenario through Simulation.step() for its duration, its metrics
    kept online (:class:`OnlineSummary`), as ``continuum-sim run`` computes
    them; ``progress(ticks_done)`` after each tick of each run."""
    from .simulation import Simulation

    results = []
    for scenario in scenarios:
        sim = Simulation(scenario)
        steps = steps_of(scenario)
        online = OnlineSummary(scenario, steps)
        start = time.perf_counter()
        for k in range(steps):
            online.add(sim.step())
            if progress is not None:
                progress(k + 1)
        results.append(online.summary(sim.scenario, time.perf_counter() - start))
    return results
