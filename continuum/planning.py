"""Planners: tendon speeds from the EKF estimate (eq. 23-29).

Every planner sees only the estimate (eq. 28), never the truth.

- ``paper``: eq. (26), (27), (29) as printed: rho from the obstacle's centre
  to the closest PSP, plain inverses, the closest obstacle only.
- ``safe``: see :func:`plan_safe`.
- ``none``: u = 0 (estimation only, Fig. 5).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

from . import kinematics
from .params import FieldParams, RobotParams, SafetyParams

__all__ = [
    "ObstacleState",
    "PlanResult",
    "Planner",
    "attractive_velocity",
    "repulsive_velocity",
    "plan_paper",
    "plan_none",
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


def plan_safe(q_hat, P, target, target_velocity, obstacles, robot, fieldp, safety, dt, converged) -> PlanResult:
    """Placeholder until the safe planner lands: behaves as ``paper``."""
    raise NotImplementedError("the safe planner is not written yet")
