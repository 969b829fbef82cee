"""The records a planner reads and returns: one tick's inputs and its plan."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np

__all__ = ["ObstacleState", "PlanInput", "PlanResult", "obstacle_arrays"]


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
class PlanInput:
    """Everything a planner may read at one tick: the estimate (eq. 28) and
    what the trackers report, never the truth."""

    q_hat: np.ndarray
    """Estimated tendon lengths, (3N,) for N segments (base segment first), m."""
    P: np.ndarray
    """Covariance of the estimate, (3N, 3N), m^2."""
    target: Optional[np.ndarray]
    """Where the tip is sent, (3,), m (None: no attraction)."""
    target_velocity: Optional[np.ndarray]
    """The target's velocity, (3,), m/s (None: static)."""
    obstacles: Sequence[ObstacleState]
    """The tracked obstacles."""
    dt: float
    """Tick length, s."""
    converged: bool
    """Whether the estimate passed the convergence gate this tick."""


@dataclass(frozen=True)
class PlanResult:
    """One tick's plan."""

    u: np.ndarray
    """Commanded tendon speeds, (3N,), m/s."""
    v_att: np.ndarray
    """Attractive tip velocity, eq. (26), (3,), m/s."""
    v_rep: np.ndarray
    """Repulsive velocity at the active point, eq. (27), (3,), m/s."""
    psp_points: np.ndarray
    """Estimated PSP positions, eq. (28), (n, 3), m."""
    active_psp: Optional[int] = None
    """Index into ``FieldParams.psp`` of the PSP closest to an obstacle."""
    active_xi: Optional[float] = None
    """Backbone parameter (in [0, N]) where the repulsion acts (a PSP in ``paper``, the
    continuous closest point in ``safe``)."""
    clearance_est: Optional[float] = None
    """Clearance the planner believes in (its own distance measure), m."""
    status: str = "ok"
    """``ok``, ``hold: ...`` (safe planner waiting for the estimate), ..."""
    active_constraints: int = 0
    """Barrier constraints in force (safe planner)."""
    extras: dict = field(default_factory=dict)
    """Planner-specific diagnostics (numbers only)."""


def obstacle_arrays(obstacles: Sequence[ObstacleState]):
    """(centres (M, 3), velocities (M, 3), radii (M,)) of the tracked obstacles."""
    centres = np.array([o.position for o in obstacles], dtype=float).reshape(-1, 3)
    vel = np.array([o.velocity for o in obstacles], dtype=float).reshape(-1, 3)
    radii = np.array([o.radius for o in obstacles], dtype=float).reshape(-1)
    return centres, vel, radii
