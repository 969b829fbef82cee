"""The closed loop of Fig. 4: truth plant, tip tracker, EKF, planner, obstacles.

One :meth:`Simulation.step` advances one tick; the headless runner and the
browser app both call it. Within tick k (time t_k = k dt):

1. the trackers measure the true backbone points p(q_k, xi_j) at their xi_j
   (the tip alone for one segment) with Gaussian noise (or all drop out);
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
from typing import Any, List, Optional, Sequence, Tuple

import numpy as np

from . import geometry, kinematics, validation
from .estimation import Convergence, TendonEKF, as_covariance
from .params import ObstacleSpec, Scenario, sensor_points
from .planning import ObstacleState, PlanInput, Planner, PlanResult
from .validation import MAX_OBSTACLES, MAX_STEPS, ParameterError
from .world import OBSTACLE_MOTIONS, ObstacleTrack, obstacle_position_at, target_at

# target_at, obstacle_position_at and OBSTACLE_MOTIONS live in continuum.world
# and are re-exported here for existing callers.
__all__ = ["Simulation", "Tick", "ObstacleTrack", "OBSTACLE_MOTIONS", "target_at", "obstacle_position_at"]


@dataclass(frozen=True)
class Tick:
    """Everything one tick produced. Arrays are fresh copies."""

    k: int
    t: float
    q_true: np.ndarray
    """True tendon lengths at t, (3N,) for N segments, base segment first."""
    q_prior: np.ndarray
    """EKF prediction before this tick's update, (3,) (at tick 0: the initial
    estimate x0 advanced by nothing, i.e. x0 itself), (3N,)."""
    q_est: np.ndarray
    """EKF estimate after this tick's update, (3N,)."""
    P: np.ndarray
    """Estimate covariance, (3N, 3N)."""
    tip_true: np.ndarray
    tip_est: np.ndarray
    tip_meas: Optional[np.ndarray]
    """The noisy reading of the tracker at the tip (None on dropout, or when
    no tracker is at the tip)."""
    innovation: Optional[np.ndarray]
    nis: Optional[float]
    nees: float
    """(q_est - q_true)^T P^-1 (q_est - q_true)."""
    u: np.ndarray
    """Tendon speeds applied this tick (after motor saturation), (3N,)."""
    u_planned: np.ndarray
    """What the planner asked for, (3N,)."""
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
    """cond of the stacked trackers' Jacobian at the estimate (inf when rank-deficient)."""
    saturated: bool
    """The motors clipped the planned speeds."""
    nonfinite: bool
    """Something non-finite was caught (and replaced) this tick."""
    measurements: Optional[np.ndarray] = None
    """Every tracker's noisy reading, (M, 3) in sensor order (None on dropout)."""
    observability_rank: int = 3
    """Rank of the stacked trackers' Jacobian at the estimate (3N: observable)."""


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
        self.q_true = np.array(robot.q0_all, dtype=float)
        self.sensor_points = sensor_points(sc)
        P0 = as_covariance(sc.estimator.P0, "P0", size=self.q_true.size)
        if isinstance(sc.estimator.x0, str):
            x0 = np.random.default_rng(init_ss).multivariate_normal(self.q_true, P0)
        else:
            x0 = np.array(sc.estimator.x0, dtype=float)
        self.ekf = TendonEKF(
            x0,
            P0,
            sc.estimator.Q,
            sc.estimator.R,
            sc.dt,
            robot.ds,
            iterations=sc.estimator.iterations,
            sensors=self.sensor_points,
        )
        self.planner = Planner(robot, sc.field, sc.safety)
        self._tip0 = kinematics.position(self.q_true, float(robot.n_segments), robot.ds)
        self._target_override: Optional[np.ndarray] = None
        self.obstacles: List[ObstacleTrack] = [ObstacleTrack(o, 0.0) for o in sc.obstacles]
        self._u_prev = np.zeros(self.q_true.size)

    # ---- live changes ----------------------------------------------------------
    def _replace(self, **changes) -> None:
        self._scenario = dataclasses.replace(self._scenario, **changes)

    def _changed(self, table: str, changes) -> Any:
        """The scenario's record ``table`` with ``changes``, checked (nothing is applied)."""
        return validation.check_changes(table, getattr(self._scenario, table), changes, self._scenario)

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
        sizes = {"Q": self.q_true.size, "R": 3 * len(self.sensor_points)}
        matrices = {
            name: as_covariance(getattr(estimator, name), name, size=sizes[name])
            for name in changes
            if name != "iterations"
        }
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

    def _track(self, index: int) -> ObstacleTrack:
        return self.obstacles[validation.check_index(index, len(self.obstacles))]

    def set_obstacle_position(self, index: int, position) -> None:
        """Hold obstacle ``index`` at ``position`` (it becomes 'dragged')."""
        track = self._track(index)
        track.hold(validation.check_value(f"obstacles[{index}].position", position))

    def set_obstacle_motion(self, index: int, motion: str, velocity=None) -> None:
        """'scripted' (as in the scenario), 'velocity' (constant ``velocity``
        from where it is now) or 'dragged' (held where it is now)."""
        track = self._track(index)
        if not isinstance(motion, str) or motion not in OBSTACLE_MOTIONS:
            raise ParameterError(
                "obstacle motion", f"must be one of {', '.join(OBSTACLE_MOTIONS)}; got {validation.show(motion)}"
            )
        if motion == "velocity":
            v = track.spec.velocity if velocity is None else velocity
            track.move(validation.check_value(f"obstacles[{index}].velocity", v), self.t)
        elif motion == "dragged":
            track.hold()
        else:
            track.script()

    def add_obstacle(self, spec: ObstacleSpec) -> int:
        """Add an obstacle (moving as its spec says); returns its index.

        At most MAX_OBSTACLES; the spec is checked like a file's obstacle."""
        n = len(self.obstacles)
        if n >= MAX_OBSTACLES:
            raise ParameterError("obstacles", f"at most {MAX_OBSTACLES} obstacles are allowed; there are {n}")
        spec = validation.check_record(f"obstacles[{n}]", spec)
        track = ObstacleTrack(spec, self.t)
        # a spec's scripted motion is defined from t = 0; start it where it is now
        track.place(spec.position, self.t)
        if any(spec.velocity):
            track.move(spec.velocity, self.t)
        else:
            track.hold()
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
        obstacles = self._advance_obstacles()
        target, target_velocity = self.current_target()
        tip_true, z = self._sense()
        q_prior, gate = self._estimate(z)
        inp = PlanInput(
            q_hat=self.ekf.x,
            P=self.ekf.P,
            target=target,
            target_velocity=target_velocity,
            obstacles=obstacles,
            dt=sc.dt,
            converged=gate.converged,
        )
        plan, u_planned, nonfinite = self._plan(inp)
        u = np.clip(u_planned, -sc.robot.speed_max, sc.robot.speed_max)
        tick = self._measure_truth(inp, q_prior, gate, tip_true, z, plan, u, u_planned, nonfinite)
        self.q_true = self._actuate(u)
        self._u_prev = u
        self.k += 1
        return tick

    def _advance_obstacles(self) -> List[ObstacleState]:
        """Move every obstacle to t; the planner's view of them."""
        for track in self.obstacles:
            track.advance(self.t, self._scenario.dt)
        return [track.state() for track in self.obstacles]

    def _sense(self) -> Tuple[np.ndarray, Optional[np.ndarray]]:
        """1. The trackers: the true tip and the noisy readings of every
        tracked point, stacked (3M,) in sensor order (None on dropout)."""
        sc = self._scenario
        robot = sc.robot
        tip_true = kinematics.position(self.q_true, float(robot.n_segments), robot.ds)
        if sc.sensor.dropout > 0.0 and self._rng_dropout.random() < sc.sensor.dropout:
            return tip_true, None
        if self.sensor_points == (float(robot.n_segments),):
            truth = tip_true  # the tip tracker alone
        else:
            truth = kinematics.position(self.q_true, np.asarray(self.sensor_points), robot.ds).reshape(-1)
        return tip_true, truth + sc.sensor.sigma * self._rng_sensor.standard_normal(truth.size)

    def _estimate(self, z: Optional[np.ndarray]) -> Tuple[np.ndarray, Convergence]:
        """2. The EKF: predict with the previous speeds, update with ``z``;
        the prediction and the convergence gate."""
        q_prior = self.ekf.x + self._scenario.dt * self._u_prev
        self.ekf.step(self._u_prev, z)
        return q_prior, self.ekf.convergence(self._scenario.safety.sigma_gate)

    def _plan(self, inp: PlanInput) -> Tuple[PlanResult, np.ndarray, bool]:
        """3. The planner, from the estimate only: the plan, the planned
        speeds and whether it failed (then u = 0 and the status says so)."""
        sc = self._scenario
        try:
            plan = self.planner.plan(sc.planner, inp)
            u_planned = np.asarray(plan.u, dtype=float)
            if not np.all(np.isfinite(u_planned)):
                raise FloatingPointError("planner returned a non-finite command")
            return plan, u_planned, False
        except (np.linalg.LinAlgError, FloatingPointError, ValueError):
            zero = np.zeros(self.q_true.size)
            psp_points = kinematics.position(inp.q_hat, np.asarray(sc.field.psp), sc.robot.ds)
            return (
                PlanResult(u=zero, v_att=zero, v_rep=zero, psp_points=psp_points, status="stopped: planner failed"),
                zero,
                True,
            )

    def _actuate(self, u: np.ndarray) -> np.ndarray:
        """4. The truth moves: q_{k+1} = q_k + dt u (+ tendon-length noise),
        stopped at the length limits."""
        robot = self._scenario.robot
        q_next = self.q_true + self._scenario.dt * u
        if robot.process_sigma > 0.0:
            q_next = q_next + robot.process_sigma * self._rng_process.standard_normal(q_next.size)
        return np.clip(q_next, robot.q_min_all, robot.q_max_all)

    def _measure_truth(
        self,
        inp: PlanInput,
        q_prior,
        gate: Convergence,
        tip_true,
        z,
        plan: PlanResult,
        u: np.ndarray,
        u_planned: np.ndarray,
        nonfinite: bool,
    ) -> Tick:
        """The tick's record, its metrics taken on the truth at t."""
        robot = self._scenario.robot
        q_est, P = inp.q_hat, inp.P
        centres, radii, h, clearance, clearance_xi = self._clearances(inp.obstacles)
        readings = None if z is None else z.reshape(-1, 3)
        _, obs_rank, obs_cond = kinematics.observability(q_est, robot.ds, self.sensor_points)
        return Tick(
            k=self.k,
            t=self.t,
            q_true=self.q_true.copy(),
            q_prior=q_prior,
            q_est=q_est,
            P=P,
            tip_true=tip_true,
            tip_est=kinematics.position(q_est, float(robot.n_segments), robot.ds),
            tip_meas=self._tip_reading(readings),
            innovation=self.ekf.innovation,
            nis=self.ekf.nis,
            nees=_nees(q_est - self.q_true, P),
            u=u,
            u_planned=u_planned,
            plan=plan,
            target=inp.target,
            target_velocity=inp.target_velocity,
            obstacle_positions=centres,
            obstacle_radii=radii,
            clearance_true=clearance,
            clearance_xi=clearance_xi,
            obstacle_clearances=h,
            collision=bool(clearance is not None and clearance < 0.0),
            converged=gate.converged,
            tip_sigma=gate.tip_sigma,
            windowed_nis=gate.windowed_nis,
            observability_cond=obs_cond,
            saturated=bool(np.any(u != u_planned)),
            nonfinite=nonfinite,
            measurements=None if readings is None else readings.copy(),
            observability_rank=obs_rank,
        )

    def _tip_reading(self, readings: Optional[np.ndarray]) -> Optional[np.ndarray]:
        """The reading of the tracker at the tip (xi = N), if there is one."""
        tip = float(self._scenario.robot.n_segments)
        if readings is None or tip not in self.sensor_points:
            return None
        return readings[self.sensor_points.index(tip)].copy()

    def _clearances(self, obstacles: Sequence[ObstacleState]):
        """Centres (M, 3), radii (M,), each obstacle's clearance to the true
        body (M,), and the smallest clearance and where it is (None, None
        without obstacles)."""
        if not obstacles:
            return np.zeros((0, 3)), np.zeros(0), np.zeros(0), None, None
        robot = self._scenario.robot
        centres = np.array([o.position for o in obstacles])
        radii = np.array([o.radius for o in obstacles])
        h, xi_star = geometry.clearances(self.q_true, centres, radii, robot.radius, robot.ds)
        j = int(np.argmin(h))
        return centres, radii, h, float(h[j]), float(xi_star[j])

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


def _nees(err: np.ndarray, P: np.ndarray) -> float:
    """err^T P^-1 err (inf when P is singular)."""
    try:
        return float(err @ np.linalg.solve(P, err))
    except np.linalg.LinAlgError:
        return math.inf
