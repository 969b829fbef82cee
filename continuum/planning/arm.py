"""What every planner needs to know about the arm's segments: the tendon
offsets in the form the kinematics takes, the tip's xi, and the checks of the
estimate and the PSPs against the number of segments N."""

from __future__ import annotations

import numpy as np

from ..params import RobotParams

__all__ = ["offsets", "tip_xi", "check_psp"]


def offsets(robot: RobotParams):
    """The tendon offset argument ``d`` of :mod:`continuum.kinematics` for
    ``robot``: one float for one segment (the kinematics' scalar fast path,
    exactly as before segments existed), else the N offsets, base first."""
    ds = robot.ds
    return ds[0] if len(ds) == 1 else ds


def tip_xi(n: int) -> float:
    """The backbone parameter of the tip of n segments: xi = n."""
    return float(n)


def check_psp(psp, n: int) -> np.ndarray:
    """The PSPs as an array (K,); ValueError unless every xi is in [0, n]."""
    xi = np.asarray(psp, dtype=float).reshape(-1)
    if xi.size and not (float(xi.min()) >= 0.0 and float(xi.max()) <= float(n)):
        raise ValueError(f"psp must lie in [0, {n}] (xi of the points subjected to potential, {n} segments); got {xi}")
    return xi
