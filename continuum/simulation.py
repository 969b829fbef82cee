"""The closed loop of Fig. 4: truth plant, tip tracker, EKF, planner, obstacles.

One :meth:`Simulation.step` advances one tick; the headless runner and the
browser app both call it. Within tick k (time t_k = k dt):

1. the tracker measures the true tip p(q_k, 1) with Gaussian noise (or drops out);
2. the EKF predicts with the speeds applied in the previous tick and updates
   with that measurement (eq. 22);
3. the planner computes u_k from the estimate only (eq. 28-29);
4. the motors apply u_k, saturated at the robot's speed limit, and the truth
   moves: q_{k+1} = q_k + dt u_k (+ optional tendon-length noise, eq. 12),
   stopped at the mechanism's length limits.

Metrics of tick k (clearance, collision, errors) are taken on the truth at t_k.
The planner never reads the truth. Given a seed, a run is deterministic.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from . import geometry, kinematics, planning, validation
from .estimation import TendonEKF, as_covariance
from .params import ObstacleSpec, Scenario, TargetSpec
from .planning import ObstacleState, PlanInput, Planner, PlanResult
from .validation import MAX_OBSTACLES, MAX_STEPS, ParameterError

__all__ = ["Simulation", "Tick", "OBSTACLE_MOTIONS", "target_at", "obstacle_position_at"]

#: How an obstacle moves in a running simulation.
OBSTACLE_MOTIONS = ("scripted", "velocity", "dragged")

# Obstacle velocity estimate: exponential smoothing of finite differences of
# the tracked positions, capped so a teleport (a drag jump) is not read as a
# bullet.
_OBSTACLE_VELOCITY_SMOOTHING = 0.3
_OBSTACLE_SPEED_CAP = 0.1  # m/s


@dataclass(frozen=True)
class Tick:
    """Everything one tick produced. Arrays are fresh copies."""

    k: int
    t: float
    q_true: np.ndarray
    """True tendon lengths at t, (3,)."""
    q_prior: np.ndarray
    """EKF prediction before this tick's update, (3,) (at tick 0: the initial
    estimate x0 advanced by nothing, i.e. x0 itself)."""
    q_est: np.ndarray
    """EKF estimate after this tick's update, (3,)."""
    P: np.ndarray
    """Estimate covariance, (3, 3)."""
    tip_true: np.ndarray
    tip_est: np.ndarray
    tip_meas: Optional[np.ndarray]
    """The noisy tracker reading (None on dropout)."""
    innovation: Optional[np.ndarray]
    nis: Optional[float]
    nees: float
    """(q_est - q_true)^T P^-1 (q_est - q_true)."""
    u: np.ndarray
    """Tendon speeds applied this tick (after motor saturation), (3,)."""
    u_planned: np.ndarray
    """What the planner asked for, (3,)."""
    plan: PlanResult
    target: Optional[np.ndarray]
    target_velocity: Optional[np.ndarray]
    obstacle_positions: np.ndarray
    """(M, 3)."""
    obstacle_radii: np.ndarray
    """(M,)."""
    clearance_true: Optional[float]
    """Smallest surface-to-surface distance between the true body and any
    obstacle over the continuous backbone, m (None without obstacles)."""
    clearance_xi: Optional[float]
    """Where on the true backbone that distance is reached."""
    obstacle_clearances: np.ndarray
    """Each obstacle's clearance to the true body, (M,), m."""
    collision: bool
    converged: bool
    """Whether the estimate passed the convergence gate this tick."""
    tip_sigma: float
    """Std of the estimated tip from P (sqrt of the largest eigenvalue of J P J^T), m."""
    windowed_nis: Optional[float]
    observability_cond: float
    saturated: bool
    """The motors clipped the planned speeds."""
    nonfinite: bool
    """Something non-finite was caught (and replaced) this tick."""


def target_at(spec: Optional[TargetSpec], t: float, default: np.ndarray):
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


class _ObstacleTrack:
    """A running obstacle: its spec, how it moves now, and the planner's view."""

    def __init__(self, spec: ObstacleSpec, t: float):
        self.spec = spec
        self.motion = "scripted"
        self.held = obstacle_position_at(spec, t)
        self.anchor_t = t
        self.velocity = np.asarray(spec.velocity, dtype=float).copy()
        self.position = self.held.copy()
        self.prev_position: Optional[np.ndarray] = None
        self.velocity_est = np.zeros(3)

    def advance(self, t: float, dt: float) -> None:
        if self.motion == "scripted":
            p = obstacle_position_at(self.spec, t)
        elif self.motion == "velocity":
            p = self.held + self.velocity * (t - self.anchor_t)
        else:
            p = self.held
        if self.prev_position is not None:
            raw = (p - self.prev_position) / dt
            speed = float(np.linalg.norm(raw))
            if speed > _OBSTACLE_SPEED_CAP:
                raw *= _OBSTACLE_SPEED_CAP / speed
            a = _OBSTACLE_VELOCITY_SMOOTHING
            self.velocity_est = (1.0 - a) * self.velocity_est + a * raw
        self.prev_position = p.copy()
        self.position = p

    def state(self) -> ObstacleState:
        return ObstacleState(position=self.position.copy(), velocity=self.velocity_est.copy(), radius=float(self.spec.radius))


class Simulation:
    """The closed loop. Construct from a :class:`Scenario`.

    The scenario and every live change (the app's sliders and drags, through
    the ``set_*`` methods, ``add_obstacle`` and ``reset`` between ticks) are
    checked by the rules of :mod:`continuum.validation`: a refused value
    raises ValueError (:class:`~continuum.validation.ParameterError`) naming
    the key and the problem, and leaves the simulation unchanged.
    """

    def __init__(self, scenario: Scenario, seed: Optional[int] = None):
        self._scenario = validation.check_scenario(scenario)
        self.reset(seed)

    # ---- set-up --------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        """The scenario with every live change applied so far."""
        return self._scenario

    @property
    def t(self) -> float:
        return self.k * self._scenario.dt

    @property
    def planner_mode(self) -> str:
        return self._scenario.planner

    def reset(self, seed: Optional[int] = None, scenario: Optional[Scenario] = None) -> None:
        """Restart at t = 0 (with a new initial estimate if x0 is random).

        ``seed`` None keeps the scenario's seed; a new ``scenario`` replaces
        the current one. Both are checked first: a refused one changes nothing.
        """
        sc = self._scenario if scenario is None else validation.check_scenario(scenario)
        seed = sc.seed if seed is None else validation.check_seed(seed)
        self._scenario = sc
        self.seed = seed
        ss = np.random.SeedSequence(self.seed)
        init_ss, sensor_ss, dropout_ss, process_ss = ss.spawn(4)
        self._rng_sensor = np.random.default_rng(sensor_ss)
        self._rng_dropout = np.random.default_rng(dropout_ss)
        self._rng_process = np.random.default_rng(process_ss)
        robot = sc.robot
        self.k = 0
        self.q_true = np.array(robot.q0, dtype=float)
        P0 = as_covariance(sc.estimator.P0, "P0")
        if isinstance(sc.estimator.x0, str):
            x0 = np.random.default_rng(init_ss).multivariate_normal(self.q_true, P0)
        else:
            x0 = np.array(sc.estimator.x0, dtype=float)
        self.ekf = TendonEKF(x0, P0, sc.estimator.Q, sc.estimator.R, sc.dt, robot.d, iterations=sc.estimator.iterations)
        self.planner = Planner(robot, sc.field, sc.safety)
        self._tip0 = kinematics.position(self.q_true, 1.0, robot.d)
        self._target_override: Optional[np.ndarray] = None
        self.obstacles: List[_ObstacleTrack] = [_ObstacleTrack(o, 0.0) for o in sc.obstacles]
        self._u_prev = np.zeros(3)

    # ---- live changes ----------------------------------------------------------
    def _replace(self, **changes) -> None:
        self._scenario = dataclasses.replace(self._scenario, **changes)

    def _changed(self, table: str, changes) -> object:
        """The scenario's record ``table`` with ``changes``, checked (nothing is applied)."""
        return validation.check_changes(table, getattr(self._scenario, table), changes)

    def set_planner(self, mode: str) -> None:
        """Switch the planner (one of the registered ``continuum.planning.names()``)."""
        self._replace(planner=validation.check_value("planner", mode))

    def set_field(self, **changes) -> None:
        """Change c, eta, rho0 or psp (e.g. ``set_field(eta=1e-8)``)."""
        field = self._changed("field", changes)
        self._replace(field=field)
        self.planner.field = field

    def set_safety(self, **changes) -> None:
        """Change the safe planner's settings (see :class:`SafetyParams`)."""
        safety = self._changed("safety", changes)
        self._replace(safety=safety)
        self.planner.safety = safety

    def set_estimator(self, Q=None, R=None, iterations=None) -> None:
        """Change the filter's Q and/or R (scalar times I, or 3x3) and/or the
        passes of its measurement update (``iterations``, 1 = eq. (22)), live."""
        given = (("Q", Q), ("R", R), ("iterations", iterations))
        changes = {name: value for name, value in given if value is not None}
        estimator = self._changed("estimator", changes)
        matrices = {name: as_covariance(getattr(estimator, name), name) for name in changes if name != "iterations"}
        for name, matrix in matrices.items():
            setattr(self.ekf, name, matrix)
        if "iterations" in changes:
            self.ekf.iterations = int(changes["iterations"])  # checked above: a whole number in range
        self._replace(estimator=estimator)

    def set_sensor(self, sigma=None, dropout=None) -> None:
        """Change the simulated tracker's noise std and dropout probability."""
        changes = {name: value for name, value in (("sigma", sigma), ("dropout", dropout)) if value is not None}
        self._replace(sensor=self._changed("sensor", changes))

    def set_target(self, position) -> None:
        """Send the tip to a fixed point (a dragged target); replaces a circle."""
        self._target_override = np.array(validation.check_value("target.position", position))

    def _track(self, index: int) -> _ObstacleTrack:
        return self.obstacles[validation.check_index(index, len(self.obstacles))]

    def set_obstacle_position(self, index: int, position) -> None:
        """Hold obstacle ``index`` at ``position`` (it becomes 'dragged')."""
        track = self._track(index)
        track.held = np.array(validation.check_value(f"obstacles[{index}].position", position))
        track.motion = "dragged"

    def set_obstacle_motion(self, index: int, motion: str, velocity=None) -> None:
        """'scripted' (as in the scenario), 'velocity' (constant ``velocity``
        from where it is now) or 'dragged' (held where it is now)."""
        track = self._track(index)
        if not isinstance(motion, str) or motion not in OBSTACLE_MOTIONS:
            raise ParameterError("obstacle motion", f"must be one of {', '.join(OBSTACLE_MOTIONS)}; got {validation.show(motion)}")
        if motion == "velocity":
            v = track.spec.velocity if velocity is None else velocity
            track.velocity = np.array(validation.check_value(f"obstacles[{index}].velocity", v))
        track.held = track.position.copy()
        track.anchor_t = self.t
        track.motion = motion

    def add_obstacle(self, spec: ObstacleSpec) -> int:
        """Add an obstacle (moving as its spec says); returns its index.

        At most MAX_OBSTACLES; the spec is checked like a file's obstacle."""
        n = len(self.obstacles)
        if n >= MAX_OBSTACLES:
            raise ParameterError("obstacles", f"at most {MAX_OBSTACLES} obstacles are allowed; there are {n}")
        spec = validation.check_record(f"obstacles[{n}]", spec)
        track = _ObstacleTrack(spec, self.t)
        # a spec's scripted motion is defined from t = 0; start it where it is now
        track.motion = "velocity" if any(spec.velocity) else "dragged"
        track.held = np.asarray(spec.position, dtype=float).copy()
        track.anchor_t = self.t
        track.position = track.held.copy()
        self._replace(obstacles=self._scenario.obstacles + (spec,))
        self.obstacles.append(track)
        return n

    def obstacle_info(self):
        """Each running obstacle as (position (3,), radius, motion), motion one
        of OBSTACLE_MOTIONS; positions are copies."""
        return [(tr.position.copy(), float(tr.spec.radius), tr.motion) for tr in self.obstacles]

    def remove_obstacle(self, index: int) -> None:
        self._track(index)
        del self.obstacles[index]
        obs = list(self._scenario.obstacles)
        del obs[index]
        self._replace(obstacles=tuple(obs))

    # ---- one tick ------------------------------------------------------------
    def current_target(self):
        """Target position and velocity at the current time."""
        if self._target_override is not None:
            return self._target_override.copy(), np.zeros(3)
        return target_at(self._scenario.target, self.t, self._tip0)

    def step(self) -> Tick:
        """Advance one tick (see the module docstring) and report it."""
        sc = self._scenario
        robot, dt = sc.robot, sc.dt
        t = self.t
        nonfinite = False

        for track in self.obstacles:
            track.advance(t, dt)
        obstacles = [track.state() for track in self.obstacles]
        target, target_velocity = self.current_target()

        # 1. the tip tracker
        tip_true = kinematics.position(self.q_true, 1.0, robot.d)
        z = None
        if not (sc.sensor.dropout > 0.0 and self._rng_dropout.random() < sc.sensor.dropout):
            z = tip_true + sc.sensor.sigma * self._rng_sensor.standard_normal(3)

        # 2. the EKF
        q_prior = self.ekf.x + dt * self._u_prev
        self.ekf.step(self._u_prev, z)
        q_est = self.ekf.x
        P = self.ekf.P

        # convergence gate: the tip std from P, and a plausible windowed NIS
        J_tip = kinematics.jacobian(q_est, 1.0, robot.d)
        tip_cov = J_tip @ P @ J_tip.T
        tip_sigma = float(math.sqrt(max(np.linalg.eigvalsh(tip_cov)[-1], 0.0)))
        wnis = self.ekf.windowed_nis()
        converged = (
            tip_sigma < sc.safety.sigma_gate
            and self.ekf.updates >= _MIN_UPDATES
            and wnis is not None
            and wnis < _NIS_GATE
        )

        # 3. the planner (estimate only)
        try:
            plan = self.planner.plan(sc.planner, PlanInput(q_hat=q_est, P=P, target=target, target_velocity=target_velocity,
                                                           obstacles=obstacles, dt=dt, converged=converged))
            u_planned = np.asarray(plan.u, dtype=float)
            if not np.all(np.isfinite(u_planned)):
                raise FloatingPointError("planner returned a non-finite command")
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            nonfinite = True
            u_planned = np.zeros(3)
            plan = PlanResult(u=u_planned, v_att=np.zeros(3), v_rep=np.zeros(3),
                              psp_points=kinematics.position(q_est, np.asarray(sc.field.psp), robot.d),
                              status="stopped: planner failed")

        # 4. motors and the truth
        u = np.clip(u_planned, -robot.speed_max, robot.speed_max)
        saturated = bool(np.any(u != u_planned))
        q_next = self.q_true + dt * u
        if robot.process_sigma > 0.0:
            q_next = q_next + robot.process_sigma * self._rng_process.standard_normal(3)
        q_next = np.clip(q_next, robot.q_min, robot.q_max)

        # metrics of this tick, on the truth at t
        if obstacles:
            centres = np.array([o.position for o in obstacles])
            radii = np.array([o.radius for o in obstacles])
            h, xi_star = geometry.clearances(self.q_true, centres, radii, robot.radius, robot.d)
            j = int(np.argmin(h))
            clearance, clearance_xi = float(h[j]), float(xi_star[j])
        else:
            centres, radii, h = np.zeros((0, 3)), np.zeros(0), np.zeros(0)
            clearance = clearance_xi = None
        err = q_est - self.q_true
        try:
            nees = float(err @ np.linalg.solve(P, err))
        except np.linalg.LinAlgError:
            nees = math.inf
        sv = np.linalg.svd(J_tip, compute_uv=False)

        tick = Tick(
            k=self.k, t=t,
            q_true=self.q_true.copy(), q_prior=q_prior, q_est=q_est, P=P,
            tip_true=tip_true, tip_est=kinematics.position(q_est, 1.0, robot.d),
            tip_meas=None if z is None else z.copy(),
            innovation=self.ekf.innovation, nis=self.ekf.nis, nees=nees,
            u=u, u_planned=u_planned, plan=plan,
            target=target, target_velocity=target_velocity,
            obstacle_positions=centres, obstacle_radii=radii,
            clearance_true=clearance, clearance_xi=clearance_xi, obstacle_clearances=h,
            collision=bool(clearance is not None and clearance < 0.0),
            converged=bool(converged), tip_sigma=tip_sigma, windowed_nis=wnis,
            observability_cond=float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf,
            saturated=saturated, nonfinite=nonfinite,
        )
        self.q_true = q_next
        self._u_prev = u
        self.k += 1
        return tick

    def run(self, steps: Optional[int] = None, callback=None) -> List[Tick]:
        """Step ``steps`` times (default: the scenario's duration / dt)."""
        if steps is None:
            n = int(round(self._scenario.duration / self._scenario.dt))
        else:
            n = validation.check_count("steps", steps, MAX_STEPS)
        ticks = []
        for _ in range(n):
            tick = self.step()
            ticks.append(tick)
            if callback is not None:
                callback(tick)
        return ticks


# Windowed mean NIS above this means the filter's model disagrees with the
# data (R far too small, a jump): the estimate is not trusted. The 99.9 %
# point of the mean of 40 chi2(3) draws is about 4.6; a factor 3 above it
# leaves room for a mistuned-but-usable R.
_NIS_GATE = 15.0
# ... and at least this many measurements must have confirmed the estimate
# (0.25 s at 40 Hz): one tracker reading says little about three lengths.
_MIN_UPDATES = 10
