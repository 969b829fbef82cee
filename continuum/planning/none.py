"""The ``none`` planner: u = 0 (estimation only, Fig. 5)."""

from __future__ import annotations

import numpy as np

from .. import kinematics
from ..params import FieldParams, RobotParams, SafetyParams
from .records import PlanInput, PlanResult
from .registry import register

__all__ = ["plan_none"]


def plan_none(q_hat, psp, d: float) -> PlanResult:
    """u = 0: estimation only; ``psp_points`` (for display) are the estimated
    PSPs p(q_hat, xi) of the arm with tendon offset ``d``, m."""
    z = np.zeros(3)
    return PlanResult(u=np.zeros(np.size(q_hat)), v_att=z, v_rep=z, psp_points=kinematics.position(q_hat, np.asarray(psp), d))


@register("none", description="u = 0: estimation only")
def _plan(inp: PlanInput, robot: RobotParams, fieldp: FieldParams, safety: SafetyParams) -> PlanResult:
    return plan_none(inp.q_hat, fieldp.psp, robot.ds)
