"""One segment against two and three on the same random mid-body crossings.

    .venv/bin/python scripts/bench_segments.py [--crossings 30] [--seed 0] [--plain] [--paper] [--ekf] [--workers 2]

Draws ``--crossings`` random crossings (continuum.crossings.random_crossings,
crossing seed ``--seed``, heights xi 0.3-0.7 of the body, every crossing kept,
feasible or not) on the single 100 mm segment, and runs the very same obstacle
paths (same start, velocity, duration, target) against

- 1 segment of 100 mm (q0 0.1 m, limits 0.08-0.12 m),
- 2 segments of 50 mm (q0 0.05 m each, limits 0.04-0.06 m),
- 3 segments of 33.3 mm (q0 0.1/3 m each, limits 0.08/3-0.12/3 m),

all with d = 13.4 mm, body radius 12 mm, speed limit 20 mm/s, the paper's PSPs
on every segment (continuum.params.default_psp). Each run is the
closed loop with the planner given the true tendon lengths
(continuum.crossings.run_known_state); the controllers are the safe planner
and doing nothing (u = 0), ``--paper`` adds the paper planner. ``--plain`` also runs the safe planner
without its null-space repulsion (continuum.planning.nominal.NULL_SPACE_REPULSION
= False) for N > 1; ``--ekf`` also runs each arm through continuum.simulation
(the EKF on a tip tracker) where the simulation supports that arm.

Prints a markdown table: per arm and controller, the crossings, those with a
collision, those cleared (no collision tick), the median and largest
"largest tip deviation" (max |tip - target| after first reaching it), and the
smallest clearance. "clearable" counts the crossings some controller cleared
on that arm, "missed" the clearable ones this controller collided on.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
from concurrent.futures import ProcessPoolExecutor

from continuum import crossings
from continuum.params import RobotParams, SegmentParams, default_psp
from continuum.planning import nominal


def arms():
    """The three arms of the comparison, by number of segments."""
    two = SegmentParams(d=0.0134, q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06)
    third = 0.1 / 3.0
    three = SegmentParams(d=0.0134, q0=(third, third, third), q_min=0.08 / 3.0, q_max=0.12 / 3.0)
    return {1: RobotParams(), 2: RobotParams(segments=(two, two)), 3: RobotParams(segments=(three, three, three))}


def run_ekf(scenario):
    """The scenario through the simulation (EKF on the tip tracker), as a
    KnownStateOutcome-like tuple, or None if the simulation refuses the arm."""
    from continuum import metrics
    from continuum.simulation import Simulation

    try:
        sim = Simulation(scenario)
        ticks = sim.run()
    except Exception as exc:  # the simulation may not take N segments yet
        return None, f"{type(exc).__name__}: {exc}"
    s = metrics.summarize(ticks, scenario, 0.0)
    return (
        crossings.KnownStateOutcome(
            collision_ticks=int(s["collisions"]),
            min_clearance=float(s["min_clearance_m"]),
            max_tip_deviation=s["max_tip_deviation_m"],
            tip_error_final=float(s["tip_error_final_m"]),
        ),
        "",
    )


def row(label, n_seg, outcomes, clearable):
    """One line of the table from a controller's outcomes on every crossing."""
    collided = [i for i, o in enumerate(outcomes) if o.collision_ticks > 0]
    devs = [o.max_tip_deviation for o in outcomes if o.max_tip_deviation is not None]
    missed = len([i for i in collided if i in clearable])
    med = f"{statistics.median(devs) * 1e3:.1f}" if devs else "-"
    mx = f"{max(devs) * 1e3:.1f}" if devs else "-"
    n = len(outcomes)
    min_clear = min(o.min_clearance for o in outcomes) * 1e3
    return (
        f"| {n_seg} | {label} | {n} | {len(collided)} | {n - len(collided)} | {len(clearable)} | {missed} "
        f"| {med} | {mx} | {min_clear:.2f} |"
    )


def run_job(job):
    """One run of the table: (segments, controller label, crossing index, seed, count, xi range)."""
    n_seg, label, index, seed, count, xi_range = job
    sc = crossings.random_crossings(seed, count, xi_range=xi_range)[index]
    sc = dataclasses.replace(sc, robot=arms()[n_seg], field=dataclasses.replace(sc.field, psp=default_psp(n_seg)))
    if label == "safe, EKF":
        return run_ekf(sc)
    nominal.NULL_SPACE_REPULSION = label != "safe, plain"
    out = crossings.run_known_state(sc, label.split(",")[0])
    print(f"{n_seg} segment(s), {label}, crossing {index}: {out}", file=sys.stderr, flush=True)
    return out, ""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--crossings", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plain", action="store_true", help="also the safe planner without null-space repulsion")
    ap.add_argument("--paper", action="store_true", help="also the paper planner")
    ap.add_argument("--ekf", action="store_true", help="also through the simulation's EKF where it supports the arm")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    xi_range = (0.3, 0.7)
    labels = {}
    for n_seg in arms():
        labels[n_seg] = ["safe", "none"]
        if args.paper:
            labels[n_seg].append("paper")
        if args.plain and n_seg > 1:
            labels[n_seg].append("safe, plain")
        if args.ekf:
            labels[n_seg].append("safe, EKF")
    jobs = [
        (n_seg, label, i, args.seed, args.crossings, xi_range)
        for n_seg, ls in labels.items()
        for label in ls
        for i in range(args.crossings)
    ]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        done = dict(zip(jobs, pool.map(run_job, jobs), strict=True))
    lines = []
    notes = []
    for n_seg, ls in labels.items():
        results = {}
        for label in ls:
            outs = [done[(n_seg, label, i, args.seed, args.crossings, xi_range)] for i in range(args.crossings)]
            if all(o is not None for o, _ in outs):
                results[label] = [o for o, _ in outs]
            else:
                notes.append(f"{n_seg} segment(s), {label}: not run ({next(m for o, m in outs if o is None)})")
        clearable = {i for outs in results.values() for i, o in enumerate(outs) if o.collision_ticks == 0}
        for label, outs in results.items():
            lines.append(row(label, n_seg, outs, clearable))
    print(
        f"crossings: seed {args.seed}, {args.crossings} drawn (xi {xi_range[0]}-{xi_range[1]}), the same paths for "
        "every arm; the state known unless the controller says EKF"
    )
    print()
    print(
        "| segments | controller | crossings | collided | cleared | clearable | missed "
        "| median largest tip deviation (mm) | max largest tip deviation (mm) | min clearance (mm) |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for line in lines:
        print(line)
    for note in notes:
        print(f"\nnote: {note}")


if __name__ == "__main__":
    main()
