"""Tick-cost benchmark (not a test: timings depend on the machine and its load).

    .venv/bin/python scripts/bench.py

Runs each built-in obstacle scenario with each planner and reports the median
and 95th-percentile cost of one Simulation.step() and of the planner call alone.
"""

import dataclasses
import statistics
import time

from continuum.scenarios import load_scenario
from continuum.simulation import Simulation


def bench(name, planner):
    sc = dataclasses.replace(load_scenario(name), planner=planner)
    sim = Simulation(sc)
    plan_times = []
    original = sim.planner.plan

    def timed(*args, **kwargs):
        t0 = time.perf_counter()
        out = original(*args, **kwargs)
        plan_times.append(time.perf_counter() - t0)
        return out

    sim.planner.plan = timed
    step_times = []
    for _ in range(int(round(sc.duration / sc.dt))):
        t0 = time.perf_counter()
        sim.step()
        step_times.append(time.perf_counter() - t0)
    q = lambda xs, p: sorted(xs)[int(p * (len(xs) - 1))] * 1e6
    return statistics.median(step_times) * 1e6, q(step_times, 0.95), statistics.median(plan_times) * 1e6, q(plan_times, 0.95), len(step_times) / sum(step_times)


def main():
    print("| scenario | planner | step median (us) | step p95 (us) | planner median (us) | planner p95 (us) | steps/s |")
    print("|---|---|---|---|---|---|---|")
    for name in ("zero-input", "circle", "obstacle-tip", "obstacle-mid-x", "obstacle-mid-y"):
        for planner in ("safe", "paper", "none"):
            m, p95, pm, pp95, rate = bench(name, planner)
            print(f"| {name} | {planner} | {m:.0f} | {p95:.0f} | {pm:.0f} | {pp95:.0f} | {rate:.0f} |")


if __name__ == "__main__":
    main()
