"""Peak memory of one ``safe`` planner tick against many obstacles near the arm.

    .venv/bin/python scripts/planner_memory.py [--counts 100,200,400]

For each count M: M obstacles (radius 5 mm, moving at 10 mm/s in random
horizontal directions) scattered 0-30 mm from the body of the straight arm,
every one within the filter's reach; prints the tracemalloc peak of one
``plan_safe`` call, the number of barrier rows and the peak per obstacle
(constant when the memory is linear in M).
"""

import argparse
import tracemalloc

import numpy as np

from continuum import kinematics, planning
from continuum.params import FieldParams, RobotParams, SafetyParams
from continuum.planning import ObstacleState


def obstacles_near_the_arm(m, robot, seed=0):
    rng = np.random.default_rng(seed)
    q = np.array(robot.q0, dtype=float)
    xi = rng.uniform(0.1, 1.0, m)
    heading = rng.uniform(0.0, 2.0 * np.pi, m)
    out = np.stack([np.cos(heading), np.sin(heading), np.zeros(m)], axis=-1)
    gap = robot.radius + 0.005 + rng.uniform(0.0, 0.03, m)
    centres = kinematics.position(q, xi, robot.d) + gap[:, None] * out
    velocity = -0.01 * out
    return q, [ObstacleState(c, v, 0.005) for c, v in zip(centres, velocity)]


def peak(m):
    robot, fieldp, safety = RobotParams(), FieldParams(), SafetyParams()
    q, obstacles = obstacles_near_the_arm(m, robot)
    target = kinematics.position(q, 1.0, robot.d)
    tracemalloc.start()
    plan = planning.plan_safe(q, 1e-8 * np.eye(3), target, np.zeros(3), obstacles, robot, fieldp, safety, 0.025, True)
    _, top = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return top, plan


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--counts", default="100,200,400")
    a = p.parse_args()
    print("| obstacles | peak (MB) | barrier rows | peak per obstacle (kB) | status |")
    print("|---|---|---|---|---|")
    for m in (int(x) for x in a.counts.split(",")):
        top, plan = peak(m)
        print(f"| {m} | {top / 1e6:.1f} | {plan.active_constraints} | {top / m / 1e3:.1f} | {plan.status} |")


if __name__ == "__main__":
    main()
