"""The potential field of eq. (24)-(27): the attractive and repulsive velocities."""

from __future__ import annotations

import numpy as np

__all__ = ["attractive_velocity", "repulsive_velocity"]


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
