"""The world around the arm: where the target and the obstacles are at time t.

- :func:`target_at`: the target of a :class:`~continuum.params.TargetSpec`
  (fixed, on a circle, or the initial tip) and its velocity;
- :func:`obstacle_position_at`: the scripted position of an
  :class:`~continuum.params.ObstacleSpec` (waypoints or constant velocity);
- :class:`ObstacleTrack`: one obstacle in a running simulation, moving as
  scripted, at a constant velocity, or held where it was dragged, and the
  planner's view of it (position and a smoothed velocity estimate).

Pinned by tests/test_simulation.py (the velocity estimate, the motions).
"""

from __future__ import annotations

import math
from typing import Optional, Tuple

import numpy as np

from .params import ObstacleSpec, TargetSpec
from .planning import ObstacleState

__all__ = [
    "OBSTACLE_MOTIONS",
    "OBSTACLE_VELOCITY_SMOOTHING",
    "OBSTACLE_SPEED_CAP",
    "ObstacleTrack",
    "target_at",
    "obstacle_position_at",
]

#: How an obstacle moves in a running simulation.
OBSTACLE_MOTIONS = ("scripted", "velocity", "dragged")

#: Weight a of the newest finite difference in the obstacle velocity estimate
#: v_k = (1 - a) v_{k-1} + a (p_k - p_{k-1}) / dt.
OBSTACLE_VELOCITY_SMOOTHING = 0.3
#: Largest speed one finite difference may contribute, m/s: a teleport (a
#: drag jump) is not read as a bullet.
OBSTACLE_SPEED_CAP = 0.1


def target_at(spec: Optional[TargetSpec], t: float, default) -> Tuple[np.ndarray, np.ndarray]:
    """The target position and velocity at time t: fixed, on a circle
    p_d(t) = c + r (cos wt, sin wt, 0), or ``default`` when no target is set."""
    if spec is None or (spec.position is None and spec.circle is None):
        return np.array(default, dtype=float), np.zeros(3)
    if spec.circle is not None:
        c = spec.circle
        w = 2.0 * math.pi / c.period
        ct, st = math.cos(w * t), math.sin(w * t)
        pos = np.array(c.center, dtype=float) + c.radius * np.array([ct, st, 0.0])
        vel = c.radius * w * np.array([-st, ct, 0.0])
        return pos, vel
    return np.array(spec.position, dtype=float), np.zeros(3)


def obstacle_position_at(spec: ObstacleSpec, t: float) -> np.ndarray:
    """Scripted motion: piecewise-linear through waypoints (held at the ends),
    else position + velocity * t."""
    if spec.waypoints:
        wp = np.asarray(spec.waypoints, dtype=float)
        return np.array([np.interp(t, wp[:, 0], wp[:, i]) for i in (1, 2, 3)])
    return np.asarray(spec.position, dtype=float) + np.asarray(spec.velocity, dtype=float) * t


class ObstacleTrack:
    """One obstacle in a running simulation.

    Attributes (read them; change the motion with :meth:`script`,
    :meth:`move` and :meth:`hold`):

    - ``spec``: the :class:`~continuum.params.ObstacleSpec` it was made from
      (its radius is the obstacle's radius);
    - ``motion``: one of :data:`OBSTACLE_MOTIONS`;
    - ``position``: where it is after the last :meth:`advance`, (3,), m;
    - ``velocity``: the constant velocity of the ``velocity`` motion, (3,), m/s;
    - ``velocity_estimate``: what the planner is told about its velocity, the
      smoothed, capped finite differences of the positions, (3,), m/s.

    A new track follows its spec's script from time ``t``.
    """

    def __init__(self, spec: ObstacleSpec, t: float):
        self.spec = spec
        self.motion = "scripted"
        self.velocity = np.asarray(spec.velocity, dtype=float).copy()
        self.position = obstacle_position_at(spec, t)
        self.velocity_estimate = np.zeros(3)
        self._anchor = self.position.copy()
        """Where the ``velocity`` and ``dragged`` motions start from."""
        self._anchor_t = t
        """When the ``velocity`` motion started, s."""
        self._previous: Optional[np.ndarray] = None
        """The position at the previous :meth:`advance` (None before the first)."""

    @property
    def radius(self) -> float:
        """The obstacle's radius, m."""
        return float(self.spec.radius)

    # ---- changing the motion ------------------------------------------------
    def script(self) -> None:
        """Follow the spec's script (:func:`obstacle_position_at`) again."""
        self.motion = "scripted"

    def move(self, velocity, t: float) -> None:
        """Move at the constant ``velocity`` (3,) m/s from where it is, starting at time t."""
        self.velocity = np.array(velocity, dtype=float)
        self._anchor = self.position.copy()
        self._anchor_t = t
        self.motion = "velocity"

    def hold(self, position=None) -> None:
        """Hold still at ``position`` (3,) m, or where it is (a drag)."""
        self._anchor = self.position.copy() if position is None else np.array(position, dtype=float)
        self.motion = "dragged"

    def place(self, position, t: float) -> None:
        """Put it at ``position`` now (before the next :meth:`advance`) and
        keep its motion from there: ``velocity`` starts at time t, ``dragged``
        holds it there."""
        self.position = np.array(position, dtype=float)
        self._anchor = self.position.copy()
        self._anchor_t = t

    # ---- one tick ------------------------------------------------------------
    def position_at(self, t: float) -> np.ndarray:
        """Where the current motion puts the obstacle at time t, (3,), m."""
        if self.motion == "scripted":
            return obstacle_position_at(self.spec, t)
        if self.motion == "velocity":
            return self._anchor + self.velocity * (t - self._anchor_t)
        return self._anchor.copy()

    def advance(self, t: float, dt: float) -> None:
        """Move to time t and update the velocity estimate from the step
        since the previous call (dt apart)."""
        p = self.position_at(t)
        if self._previous is not None:
            self.velocity_estimate = self._smoothed_velocity(p, dt)
        self._previous = p.copy()
        self.position = p

    def _smoothed_velocity(self, p: np.ndarray, dt: float) -> np.ndarray:
        """v_k = (1 - a) v_{k-1} + a min(1, cap / |d|) d, d = (p - p_prev) / dt."""
        raw = (p - self._previous) / dt
        speed = float(np.linalg.norm(raw))
        if speed > OBSTACLE_SPEED_CAP:
            raw *= OBSTACLE_SPEED_CAP / speed
        a = OBSTACLE_VELOCITY_SMOOTHING
        return (1.0 - a) * self.velocity_estimate + a * raw

    def state(self) -> ObstacleState:
        """The planner's view: position, estimated velocity, radius (copies)."""
        return ObstacleState(position=self.position.copy(), velocity=self.velocity_estimate.copy(), radius=self.radius)
