"""The ``safe`` planner's safety filter: the quadratic program over the
barrier rows, the per-tendon bounds it respects, and its fallback."""

from __future__ import annotations

import numpy as np

from ..params import RobotParams

__all__ = [
    "QP_REGULARISER",
    "QP_SLACK_WEIGHT",
    "speed_limited",
    "speed_bounds",
    "in_box",
    "scale_into_box",
    "solve_safety_qp",
    "fallback_command",
]

#: Tikhonov weight on ||u - u_nom||^2 in the filter's objective, relative to
#: ||J_tip (u - u_nom)||^2 (J_tip's singular values are about 0.6 .. 3 for one
#: 100 mm segment).
QP_REGULARISER = 1e-3
#: Weight of the slack's square in the filter's objective (the slack is in
#: units of the speed limit, the tip term in (speed limit)^2): large enough that
#: the slack is used only when the barrier constraints cannot all be met.
QP_SLACK_WEIGHT = 1e5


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
    """Per-tendon bounds (lo, hi) on u (3N,), m/s: the speed limit and each
    tendon's length limits one tick ahead, (q_min_i - q_hat_i)/dt <= u_i <=
    (q_max_i - q_hat_i)/dt (``robot.q_min_all``, ``q_max_all``), clipped to
    +-speed_max; lo is clamped so it never exceeds hi."""
    q_hat = np.asarray(q_hat, dtype=float)
    v = float(robot.speed_max)
    lo = np.clip((np.asarray(robot.q_min_all) - q_hat) / dt, -v, v)
    hi = np.clip((np.asarray(robot.q_max_all) - q_hat) / dt, -v, v)
    return np.minimum(lo, hi), hi


def in_box(u, lo, hi, tol=0.0):
    """Whether lo - tol <= u <= hi + tol in every component."""
    return bool(np.all(u >= lo - tol) and np.all(u <= hi + tol))


def scale_into_box(u, lo, hi):
    """The largest t u (t in [0, 1]) inside [lo, hi] when 0 is inside the box
    (direction kept); otherwise u clipped into the box."""
    u = np.asarray(u, dtype=float)
    if not (np.all(lo <= 0.0) and np.all(hi >= 0.0)):
        return np.clip(u, lo, hi)
    t = 1.0
    for ui, lo_i, hi_i in zip(u.tolist(), lo.tolist(), hi.tolist(), strict=True):
        if ui > hi_i:
            t = min(t, hi_i / ui)
        elif ui < lo_i:
            t = min(t, lo_i / ui)
    return u * max(t, 0.0)


def solve_safety_qp(J_tip, u_nom, A, b, lo, hi, speed_max):
    """The safety filter: min ||J_tip (u - u_nom)||^2 + eps ||u - u_nom||^2 + w s^2
    subject to A u + s >= b, s >= 0, lo <= u <= hi (quadprog, Goldfarb-Idnani).

    u has n = 3N components (J_tip (3, n), A (m, n)). One slack s, shared by
    the barrier rows and heavily penalised (w = QP_SLACK_WEIGHT), keeps the
    program feasible when the barriers cannot all be met within the bounds (an
    obstacle low on the body, where the arm cannot move sideways): it then
    returns the bounded command that violates them least. eps = QP_REGULARISER
    times trace(J_tip^T J_tip)/3 (the mean squared singular value of the tip
    task); for N > 1 it is also the only cost of motion in the tip task's null
    space, so there the command stays as close as the rows allow to the
    nominal's. The variables are scaled by the speed limit (u = speed_max x)
    so the program is well conditioned. Returns (u (n,), slack in m/s).
    Raises ValueError (from quadprog) if it fails. Pinned against SciPy's
    trust-constr by tests/test_planning.py::test_qp_solution_satisfies_its_constraints_and_bounds.
    """
    import quadprog  # local import: only the filter needs it

    vmax = float(speed_max)
    nu = J_tip.shape[-1]
    H = J_tip.T @ J_tip
    H = H + QP_REGULARISER * (np.trace(H) / 3.0) * np.eye(nu)
    G = np.zeros((nu + 1, nu + 1))
    G[:nu, :nu] = H
    G[nu, nu] = QP_SLACK_WEIGHT
    a = np.zeros(nu + 1)
    a[:nu] = H @ (u_nom / vmax)
    m = A.shape[0]
    C = np.zeros((nu + 1, m + 1 + 2 * nu))
    bb = np.zeros(m + 1 + 2 * nu)
    C[:nu, :m] = A.T
    C[nu, :m] = 1.0
    bb[:m] = b / vmax
    C[nu, m] = 1.0  # s >= 0
    C[:nu, m + 1 : m + 1 + nu] = np.eye(nu)
    bb[m + 1 : m + 1 + nu] = lo / vmax
    C[:nu, m + 1 + nu :] = -np.eye(nu)
    bb[m + 1 + nu :] = -hi / vmax
    x = quadprog.solve_qp(G, a, C, bb, 0)[0]
    u = np.clip(x[:nu] * vmax, lo, hi)  # remove round-off outside the box
    return u, max(float(x[nu]), 0.0) * vmax


def fallback_command(A, b, lo, hi, u_nom):
    """When the QP fails: move along the gradient of the most violated barrier
    row (its a_i = J^T n increases that clearance fastest per unit u) as fast as
    the bounds allow; with no rows, the nominal scaled into the box."""
    if A.shape[0] == 0:
        return scale_into_box(u_nom, lo, hi)
    i = int(np.argmax(b - A @ np.clip(u_nom, lo, hi)))
    a = A[i]
    norm = float(np.max(np.abs(a)))
    if not np.isfinite(norm) or norm == 0.0:
        zero = np.zeros(len(lo))
        return zero if (np.all(lo <= 0) and np.all(hi >= 0)) else np.clip(zero, lo, hi)
    return scale_into_box(a / norm * float(np.max(np.abs(np.concatenate([lo, hi])))), lo, hi)
