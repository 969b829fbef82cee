"""Random obstacle crossings: a reusable test bed for the planners.

A *crossing* is one spherical obstacle (radius 5 mm) moving at constant
velocity on a horizontal straight line past the arm while the tip holds a
fixed, reachable target. Its parameters (all drawn uniformly by
:func:`random_crossings`):

- ``xi`` in [0.3, 1]: the height of the crossing, as the backbone point
  p(q_target, N xi) of the arm of N segments resting at the target (q_target
  from :func:`target_tendons`): a fraction of the whole backbone;
- ``heading`` in [0, 2 pi): the horizontal direction of travel
  e = (cos heading, sin heading, 0);
- ``offset`` in [0, 15] mm: the perpendicular distance from that backbone
  point to the line of travel (0 = head-on through the backbone; 17 mm = the
  two surfaces just touch), on a random side;
- ``speed`` in [4, 12] mm/s.

The obstacle starts on its line far enough back that its surface is more than
``start_clearance`` (60 mm) from the body both in the arm's initial straight
pose and at the target pose, so the EKF has converged (about 1 s) before it
comes near; the run lasts until it is ``pass_distance`` beyond the crossing
point plus ``settle`` seconds for the tip to come back.

Everything else is the default :class:`~continuum.params.Scenario`: the EKF's
initial estimate drawn from N(q0, P0) ("random"), sensor sigma 1e-4 m,
planner ``safe``.

Not every crossing can be avoided by a 3-tendon arm: near the base the body
barely moves sideways (the lateral reach shrinks like xi^2), so a head-on
crossing at xi = 0.3 needs a curvature beyond the tendon-length limits.
:func:`best_static_clearance` measures what the best single pose inside the
tendon-length box could keep from the whole path (a grid of poses for one
segment, a quasi-random sample refined by Nelder-Mead for several: the grid
would grow like steps^(3N)); ``feasible_only=True`` draws again until it is at
least ``margin``, at most :data:`MAX_DRAWS_PER_CROSSING` draws per crossing.

:func:`run_known_state` runs a crossing's closed loop with the planner given
the true tendon lengths (no estimator), for any number of segments: what a
planner can do when the state is known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import List, Optional, Sequence

import numpy as np

from . import kinematics
from .params import ObstacleSpec, RobotParams, Scenario, TargetSpec, Vec3

__all__ = [
    "CROSSING_TARGET",
    "MAX_CROSSINGS",
    "MAX_DRAWS_PER_CROSSING",
    "Crossing",
    "target_tendons",
    "crossing_scenario",
    "random_crossings",
    "best_static_clearance",
    "clears_by",
    "KnownStateOutcome",
    "run_known_state",
]

#: The fixed target of the crossings (the built-in obstacle scenarios' target), m.
CROSSING_TARGET = (0.01, 0.01, 0.097)
#: Most crossings one call draws (one segment, ``feasible_only``: about 7 ms each on an idle core).
MAX_CROSSINGS = 10_000
#: With ``feasible_only``, random_crossings gives up after this many draws per
#: crossing asked for (the default arm keeps about 9 in 10).
MAX_DRAWS_PER_CROSSING = 20
#: Poses of the quasi-random sample of :func:`best_static_clearance` for several segments.
STATIC_SAMPLES = 4096


@dataclass(frozen=True)
class Crossing:
    """The parameters of one crossing (see the module docstring)."""

    xi: float
    heading: float
    """rad."""
    offset: float
    """m, >= 0."""
    side: int
    """+1: the line passes on the z x e side of the backbone point (left of the
    heading, seen from above); -1: on the right."""
    speed: float
    """m/s."""
    radius: float = 0.005
    """Obstacle radius, m."""


def _vec3(v) -> Vec3:
    """Three floats from a length-3 array."""
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def _offsets(robot: RobotParams):
    """The kinematics' ``d`` for ``robot``: a float for one segment, else one per segment."""
    return robot.ds[0] if robot.n_segments == 1 else robot.ds


def target_tendons(target=CROSSING_TARGET, robot: Optional[RobotParams] = None, iterations: int = 30):
    """Tendon lengths (3N,) whose tip is at ``target``: Newton on eq. (5) from
    q0, each step J^-1 err for one segment and the least-norm step J^+ err
    (pseudo-inverse) for N > 1, so the bend is shared between the segments.

    Raises ValueError if the target is not reached to 1e-9 m inside the
    tendon-length limits."""
    robot = robot or RobotParams()
    d, tip = _offsets(robot), float(robot.n_segments)
    target = np.asarray(target, dtype=float)
    q = np.array(robot.q0_all, dtype=float)
    for _ in range(iterations):
        err = kinematics.position(q, tip, d) - target
        if float(np.linalg.norm(err)) < 1e-12:
            break
        J = kinematics.jacobian(q, tip, d)
        q = q - (np.linalg.solve(J, err) if robot.n_segments == 1 else np.linalg.pinv(J) @ err)
    err = float(np.linalg.norm(kinematics.position(q, tip, d) - target))
    if err > 1e-9 or np.any(q < np.asarray(robot.q_min_all)) or np.any(q > np.asarray(robot.q_max_all)):
        raise ValueError(f"target {target.tolist()} is not reachable inside the tendon limits (residual {err:.3g} m)")
    return q


def _segment_distance(points, a, b):
    """Distance from points (..., 3) to the segment a-b."""
    ab = b - a
    t = np.clip(np.einsum("...i,i->...", points - a, ab) / float(ab @ ab), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[..., None] * ab), axis=-1)


def crossing_scenario(
    crossing: Crossing,
    seed: int = 0,
    name: Optional[str] = None,
    target=CROSSING_TARGET,
    robot: Optional[RobotParams] = None,
    start_clearance: float = 0.06,
    pass_distance: float = 0.06,
    settle: float = 5.0,
    planner: str = "safe",
) -> Scenario:
    """The :class:`Scenario` of one crossing.

    The line of travel passes through p(q_target, xi) + side * offset * n with
    n = z x e (horizontal, perpendicular to the heading e). The obstacle starts
    a distance D back along the line, D the smallest multiple of 5 mm from
    60 mm up for which its surface is more than ``start_clearance`` from the
    body in the straight initial pose and at the target pose. Duration: until
    it is ``pass_distance`` past the crossing point, plus ``settle`` s.
    """
    robot = robot or RobotParams()
    q_t = target_tendons(target, robot)
    d, n_seg = _offsets(robot), robot.n_segments
    e = np.array([math.cos(crossing.heading), math.sin(crossing.heading), 0.0])
    n = np.cross([0.0, 0.0, 1.0], e)
    p_cross = kinematics.position(q_t, float(crossing.xi) * n_seg, d) + crossing.side * crossing.offset * n
    xi = np.linspace(0.0, float(n_seg), 100 * n_seg + 1)
    bodies = np.concatenate(
        [kinematics.position(np.array(robot.q0_all, dtype=float), xi, d), kinematics.position(q_t, xi, d)]
    )
    D = 0.06
    while True:
        start = p_cross - D * e
        clear = float(np.min(np.linalg.norm(bodies - start, axis=-1))) - robot.radius - crossing.radius
        if clear > start_clearance:
            break
        D += 0.005
    duration = (D + pass_distance) / crossing.speed + settle
    desc = (
        f"crossing: xi {crossing.xi:.3f}, heading {math.degrees(crossing.heading):.1f} deg, "
        f"offset {crossing.side * crossing.offset * 1e3:+.1f} mm, speed {crossing.speed * 1e3:.1f} mm/s"
    )
    return Scenario(
        name=name or "crossing",
        description=desc,
        duration=round(duration, 3),
        seed=int(seed),
        planner=planner,
        robot=robot,
        target=TargetSpec(position=_vec3(target)),
        obstacles=(
            ObstacleSpec(
                radius=crossing.radius,
                position=_vec3(start),
                velocity=_vec3(crossing.speed * e),
            ),
        ),
    )


def _path_clearance(q, xi, d, a, b, robot: RobotParams, obstacle: ObstacleSpec):
    """Clearance of the poses q (..., 3N) from the obstacle's path a-b: the
    smallest over the backbone points at xi, m (...)."""
    return np.min(_segment_distance(kinematics.position(q, xi, d), a, b), axis=-1) - robot.radius - obstacle.radius


def best_static_clearance(scenario: Scenario, steps: int = 17) -> float:
    """The largest clearance a single pose in the tendon-length box keeps from
    the obstacle's whole path (its segment from the start to the end of the
    run), m, as found by a search: a lower bound of the best (some pose clears
    the path by it).

    One segment: a grid of ``steps``^3 tendon lengths (2.5 mm apart for 17),
    33 backbone points each (a Nelder-Mead refinement of the best grid poses
    changed none of 200 verdicts, so it is not done). N segments: the grid
    would have steps^(3N) poses, so :data:`STATIC_SAMPLES` scrambled Sobol
    poses (fixed seed: the same answer every call), 32N + 1 backbone points,
    then Nelder-Mead inside the box from the best of them.

    Negative: no pose found clears the path, so the crossing can only be
    survived, if at all, by getting out of the way and back in time. Obstacles
    with constant velocity only (the crossings' kind)."""
    robot = scenario.robot
    obs = scenario.obstacles[0]
    a = np.asarray(obs.position, dtype=float)
    b = a + np.asarray(obs.velocity, dtype=float) * scenario.duration
    if robot.n_segments == 1:
        g = np.linspace(robot.q_min, robot.q_max, steps)
        Q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
        return float(np.max(_path_clearance(Q, np.linspace(0.0, 1.0, 33), robot.d, a, b, robot, obs)))
    from scipy.optimize import minimize
    from scipy.stats import qmc

    n, d = robot.n_segments, robot.ds
    lo, hi = np.asarray(robot.q_min_all, dtype=float), np.asarray(robot.q_max_all, dtype=float)
    xi = np.linspace(0.0, float(n), 32 * n + 1)
    Q = qmc.scale(qmc.Sobol(3 * n, scramble=True, seed=0).random(STATIC_SAMPLES), lo, hi)
    clear = _path_clearance(Q, xi, d, a, b, robot, obs)
    best = int(np.argmax(clear))
    res = minimize(
        lambda q: -float(_path_clearance(np.clip(q, lo, hi), xi, d, a, b, robot, obs)),
        Q[best],
        method="Nelder-Mead",
        bounds=list(zip(lo, hi, strict=True)),
        options={"xatol": 1e-5, "fatol": 1e-6, "maxfev": 600},
    )
    refined = float(_path_clearance(np.clip(res.x, lo, hi), xi, d, a, b, robot, obs))
    return max(float(clear[best]), refined)


def clears_by(scenario: Scenario, margin: float, steps: int = 17) -> bool:
    """Whether ``best_static_clearance(scenario, steps) >= margin``, cheaper:
    for one segment the coarse grid of (steps + 1) / 2 lengths per tendon
    (every other value of the full grid, the same numbers) is tried first,
    and its best is a lower bound of the full grid's, so a coarse pass that
    clears decides; only the others take the full grid."""
    robot = scenario.robot
    if robot.n_segments == 1 and steps % 2 == 1:
        obs = scenario.obstacles[0]
        a = np.asarray(obs.position, dtype=float)
        b = a + np.asarray(obs.velocity, dtype=float) * scenario.duration
        g = np.linspace(robot.q_min, robot.q_max, steps)[::2]
        Q = np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)
        if float(np.max(_path_clearance(Q, np.linspace(0.0, 1.0, 33), robot.d, a, b, robot, obs))) >= margin:
            return True
    return best_static_clearance(scenario, steps) >= margin


def random_crossings(
    seed: int,
    n: int = 32,
    *,
    xi_range: Sequence[float] = (0.3, 1.0),
    offset_range: Sequence[float] = (0.0, 0.015),
    speed_range: Sequence[float] = (0.004, 0.012),
    radius: float = 0.005,
    feasible_only: bool = False,
    margin: float = 0.0015,
    robot: Optional[RobotParams] = None,
    planner: str = "safe",
) -> List[Scenario]:
    """``n`` random crossings (module docstring), reproducible from ``seed``.

    Each scenario's own ``seed`` (the EKF's initial estimate, the sensor noise)
    is drawn from the same generator. With ``feasible_only`` a crossing whose
    :func:`best_static_clearance` is below ``margin`` is drawn again (each
    draw is independent); ValueError after :data:`MAX_DRAWS_PER_CROSSING`
    draws per crossing, and for n outside [0, :data:`MAX_CROSSINGS`].
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 0 <= n <= MAX_CROSSINGS:
        raise ValueError(f"the number of crossings must be a whole number in [0, {MAX_CROSSINGS}]; got {n!r}")
    rng = np.random.default_rng(seed)
    out: List[Scenario] = []
    draws = 0
    while len(out) < n:
        if feasible_only and draws >= MAX_DRAWS_PER_CROSSING * n:
            raise ValueError(
                f"only {len(out)} of {draws} random crossings leave a pose that clears the obstacle's path by "
                f"{margin * 1e3:g} mm ({n} asked for): this arm has too little room; draw them all "
                "(feasible_only=False, --all-crossings) or give the arm more"
            )
        draws += 1
        c = Crossing(
            xi=float(rng.uniform(xi_range[0], xi_range[1])),
            heading=float(rng.uniform(0.0, 2.0 * math.pi)),
            offset=float(rng.uniform(offset_range[0], offset_range[1])),
            side=int(rng.choice([-1, 1])),
            speed=float(rng.uniform(speed_range[0], speed_range[1])),
            radius=radius,
        )
        run_seed = int(rng.integers(0, 2**31 - 1))
        sc = crossing_scenario(c, seed=run_seed, name=f"crossing-{seed}-{len(out)}", robot=robot, planner=planner)
        if feasible_only and not clears_by(sc, margin):
            continue
        out.append(sc)
    return out


@dataclass(frozen=True)
class KnownStateOutcome:
    """What one known-state run (:func:`run_known_state`) measured on the truth."""

    collision_ticks: int
    """Ticks with a negative clearance."""
    min_clearance: float
    """Smallest clearance between the body and any obstacle, m."""
    max_tip_deviation: Optional[float]
    """Largest |tip - target| after the tip first came within 2 mm of the
    target (``max_tip_deviation_m`` of continuum.metrics), m; None if it never did."""
    tip_error_final: float
    """|tip - target| at the last tick, m."""


def run_known_state(scenario: Scenario, planner: Optional[str] = None) -> KnownStateOutcome:
    """The closed loop of ``scenario`` (fixed target, any number of segments)
    with the planner given the true tendon lengths: q_hat = q, P = 0,
    converged from the first tick, no tracker and no process noise. Each tick,
    as in :class:`continuum.simulation.Simulation`: the obstacles advance
    (their velocity estimates as the simulation's trackers make them), the
    planner (``planner``, default the scenario's) plans, u is clipped to
    +-speed_max, the clearance is taken, then q += dt u, clipped to each
    tendon's length limits. ValueError without a fixed target."""
    from . import geometry, metrics
    from .planning import PlanInput, Planner
    from .world import ObstacleTrack

    robot = scenario.robot
    d = _offsets(robot)
    tip = float(robot.n_segments)
    mode = scenario.planner if planner is None else planner
    plan = Planner(robot, scenario.field, scenario.safety)
    tracks = [ObstacleTrack(o, 0.0) for o in scenario.obstacles]
    if scenario.target is None or scenario.target.position is None:
        raise ValueError(f"run_known_state needs a fixed target; scenario {scenario.name!r} has none")
    target = np.asarray(scenario.target.position, dtype=float)
    q = np.array(robot.q0_all, dtype=float)
    lo, hi = np.asarray(robot.q_min_all), np.asarray(robot.q_max_all)
    P = np.zeros((q.size, q.size))
    steps = int(round(scenario.duration / scenario.dt))
    tip_err = np.zeros(steps)
    clear = np.full(steps, np.inf)
    for k in range(steps):
        t = k * scenario.dt
        for tr in tracks:
            tr.advance(t, scenario.dt)
        obstacles = [tr.state() for tr in tracks]
        inp = PlanInput(q.copy(), P, target, np.zeros(3), obstacles, scenario.dt, True)
        u = np.clip(np.asarray(plan.plan(mode, inp).u, dtype=float), -robot.speed_max, robot.speed_max)
        tip_err[k] = float(np.linalg.norm(kinematics.position(q, tip, d) - target))
        if obstacles:
            centres = np.array([o.position for o in obstacles])
            radii = np.array([o.radius for o in obstacles])
            clear[k] = float(np.min(geometry.clearances(q, centres, radii, robot.radius, d)[0]))
        q = np.clip(q + scenario.dt * u, lo, hi)
    i_reach = metrics.first_time_within(np.arange(steps), tip_err, metrics.TARGET_REACHED_M)
    return KnownStateOutcome(
        collision_ticks=int(np.sum(clear < 0.0)),
        min_clearance=float(np.min(clear)),
        max_tip_deviation=None if i_reach is None else float(np.max(tip_err[i_reach:])),
        tip_error_final=float(tip_err[-1]),
    )
