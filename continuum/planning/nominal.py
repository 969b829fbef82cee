"""The ``safe`` planner's nominal command: the paper's field with surface
distances, continuous closest points, damped inverses and every obstacle."""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from .. import geometry, kinematics
from ..params import FieldParams, RobotParams
from .arm import offsets
from .field import attractive_velocity, repulsive_velocity
from .records import ObstacleState, obstacle_arrays

__all__ = ["RHO_FLOOR", "NULL_SPACE_REPULSION", "dls_solve", "dls_lambda", "null_space_projector", "nominal_command"]

#: Smallest surface distance eq. (27) is evaluated at, m: the printed formula
#: is singular at contact and undefined inside it.
RHO_FLOOR = 1e-4
#: For N > 1 segments: the repulsion's tendon speeds are projected into the
#: null space of the tip task (:func:`null_space_projector`), so the body steps
#: aside without moving the tip (to first order). False: they are added whole,
#: as for one segment (measured against each other in docs/safe-planner.md).
NULL_SPACE_REPULSION = True


def dls_solve(J, v, lam):
    """Damped least squares: J^T (J J^T + lam^2 I)^-1 v.

    J (..., 3, 3N), v (..., 3); lam >= 0 (lam = 0 and an invertible J give
    J^-1 v; lam = 0 and a J (3, 3N) of rank 3 give the pseudo-inverse J^+ v).
    Equals the minimiser of |J x - v|^2 + lam^2 |x|^2: near a
    singular direction of J (a point near the base, whose lateral singular
    values shrink like xi^2) the gain sigma/(sigma^2 + lam^2) stays below
    1/(2 lam) instead of growing like 1/sigma. Pinned by
    tests/test_planning.py::test_dls_is_the_damped_minimiser_near_the_base.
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


def null_space_projector(J_tip):
    """I - J^+ J for the tip Jacobian J (3, 3N): the tendon speeds that do not
    move the tip to first order (J (I - J^+ J) = 0). Zero for one segment
    (J invertible)."""
    J_tip = np.asarray(J_tip, dtype=float)
    return np.eye(J_tip.shape[-1]) - np.linalg.pinv(J_tip) @ J_tip


def nominal_command(
    q_hat,
    target,
    target_velocity,
    obstacles: Sequence[ObstacleState],
    robot: RobotParams,
    fieldp: FieldParams,
    lam,
    J_tip,
    p_tip,
    closest=None,
):
    """The ``safe`` planner's nominal command: the paper's field, as an engineer would evaluate it.

    v_att = -c (p_tip - p_d) + dp_d/dt: eq. (26) at the estimated tip plus the
    target's velocity as feed-forward (so a moving target, Fig. 6, is tracked
    without lag). For each obstacle j: eq. (27) with rho_j the surface-to-surface
    distance (centre distance minus body and obstacle radii, floored at
    RHO_FLOOR) at its continuous closest backbone point xi_j, direction from the
    obstacle's centre to that point. u = DLS(J_tip) v_att + sum_j DLS(J(xi_j)) v_rep_j
    (eq. 29 with damped inverses, every obstacle counted). For N > 1 segments
    (and NULL_SPACE_REPULSION) the repulsion's part is projected into the tip
    task's null space: u = DLS(J_tip) v_att + (I - J_tip^+ J_tip) sum_j DLS(J(xi_j)) v_rep_j.

    ``closest`` is (xi (M,), points (M, 3), distance (M,)) from
    :func:`continuum.geometry.closest_points` (computed here when None).
    q_hat (3N,), J_tip (3, 3N) for N segments. Returns (u_nom (3N,), v_att (3,), v_rep (3,) = the sum of the repulsive
    velocities, rho (M,) surface distances).
    """
    v_att = np.zeros(3)
    if target is not None:
        v_att = attractive_velocity(p_tip, target, fieldp.c)
        if target_velocity is not None:
            v_att = v_att + np.asarray(target_velocity, dtype=float)
    u = dls_solve(J_tip, v_att, lam)
    v_rep_sum = np.zeros(3)
    project = len(u) > 3 and NULL_SPACE_REPULSION
    u_rep = np.zeros(len(u))
    rho = np.zeros(0)
    if obstacles:
        centres, _, radii = obstacle_arrays(obstacles)
        if closest is None:
            closest = geometry.closest_points(q_hat, centres, offsets(robot))
        xi_c, p_c, dist = closest
        rho = dist - robot.radius - radii
        for j in np.nonzero(rho < fieldp.rho0)[0].tolist():  # obstacles, not body points: a handful
            direction = (p_c[j] - centres[j]) / max(float(dist[j]), 1e-12)
            v_rep = repulsive_velocity(max(float(rho[j]), RHO_FLOOR), direction, fieldp.eta, fieldp.rho0)
            u_j = dls_solve(kinematics.jacobian(q_hat, float(xi_c[j]), offsets(robot)), v_rep, lam)
            if project:
                u_rep = u_rep + u_j
            else:
                u = u + u_j
            v_rep_sum = v_rep_sum + v_rep
    if project:
        u = u + null_space_projector(J_tip) @ u_rep
    return u, v_att, v_rep_sum, rho
