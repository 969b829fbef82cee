"""The ``paper`` planner: eq. (26), (27), (29) as printed."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from .. import kinematics
from ..params import FieldParams, RobotParams, SafetyParams
from .field import attractive_velocity, repulsive_velocity
from .records import ObstacleState, PlanInput, PlanResult
from .registry import register

__all__ = ["plan_paper"]


def plan_paper(
    q_hat, target, obstacles: Sequence[ObstacleState], robot: RobotParams, fieldp: FieldParams
) -> PlanResult:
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


@register(
    "paper",
    parameters=("field",),
    description="eq. (26), (27), (29) as printed: closest PSP to the closest obstacle, plain inverses",
)
def _plan(inp: PlanInput, robot: RobotParams, fieldp: FieldParams, safety: SafetyParams) -> PlanResult:
    return plan_paper(inp.q_hat, inp.target, inp.obstacles, robot, fieldp)
