"""Planners: eq. (26)/(27) as printed, the damped inverses, the safety filter's
program, the convergence gate, and closed-loop runs (the ``safe`` planner in
the built-in obstacle scenarios and random crossings; the ``paper`` planner's
measured failure)."""

import dataclasses
import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest
from scipy.optimize import Bounds, LinearConstraint, minimize

from continuum import crossings, geometry, kinematics, planning
from continuum.params import FieldParams, ObstacleSpec, RobotParams, SafetyParams, Scenario, TargetSpec
from continuum.planning import ObstacleState, barriers
from continuum.simulation import Simulation

D = 0.0134
DT = 0.025
ROBOT = RobotParams()
FIELD = FieldParams()
SAFETY = SafetyParams()
TARGET = np.array([0.01, 0.01, 0.097])

# the built-in obstacle scenarios' obstacles (built in code, independent of the TOML files)
OBSTACLE_SCENARIOS = {
    "obstacle-tip": ((0.08, 0.01, 0.097), (-0.01, 0.0, 0.0)),
    "obstacle-mid-x": ((0.08, 0.003, 0.05), (-0.01, 0.0, 0.0)),
    "obstacle-mid-y": ((0.003, 0.08, 0.05), (0.0, -0.01, 0.0)),
}


def obstacle_scenario(name, planner="safe"):
    pos, vel = OBSTACLE_SCENARIOS[name]
    return Scenario(
        name=name,
        duration=16.0,
        planner=planner,
        target=TargetSpec(position=tuple(TARGET)),
        obstacles=(ObstacleSpec(radius=0.005, position=pos, velocity=vel),),
    )


def run_summary(scenario, seed=None):
    ticks = Simulation(scenario, seed=seed).run()
    return {
        "collisions": sum(t.collision for t in ticks),
        "min_clearance": min(t.clearance_true for t in ticks),
        "final_error": float(np.linalg.norm(ticks[-1].tip_true - ticks[-1].target)),
        "nonfinite": sum(t.nonfinite or not np.all(np.isfinite(t.u_planned)) for t in ticks),
        "ticks": ticks,
    }


# --------------------------------------------------------------------------
# eq. (26), (27)


def test_attractive_velocity_is_eq_26():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p, pd, c = rng.normal(0, 0.05, 3), rng.normal(0, 0.05, 3), rng.uniform(0.1, 5)
        np.testing.assert_allclose(
            planning.attractive_velocity(p, pd, c), [-c * (p[i] - pd[i]) for i in range(3)], rtol=1e-15, atol=0
        )


def test_repulsive_velocity_is_eq_27():
    eta, rho0 = 2e-9, 0.065
    direction = np.array([0.6, 0.0, 0.8])
    for rho in (0.001, 0.005, 0.01, 0.02, 0.064):
        expected = eta * (1.0 / rho - 1.0 / rho0) * (1.0 / rho**2) * direction
        np.testing.assert_allclose(planning.repulsive_velocity(rho, direction, eta, rho0), expected, rtol=1e-14)
    # by hand with Table I's gains: 14.8 mm/s at 5 mm, 1.7 at 10 mm, 0.17 at 20 mm
    speeds = [np.linalg.norm(planning.repulsive_velocity(r, direction, eta, rho0)) for r in (0.005, 0.01, 0.02)]
    np.testing.assert_allclose(speeds, [0.0148, 0.0017, 0.000173], rtol=0.02)
    np.testing.assert_array_equal(planning.repulsive_velocity(0.065, direction, eta, rho0), np.zeros(3))
    np.testing.assert_array_equal(planning.repulsive_velocity(0.1, direction, eta, rho0), np.zeros(3))
    with pytest.raises(ValueError, match="rho must be positive"):
        planning.repulsive_velocity(0.0, direction, eta, rho0)


def test_nominal_uses_the_surface_distance_at_the_continuous_closest_point():
    """Straight arm: the closest backbone point to c is its projection on the
    z axis; rho subtracts both radii; u = DLS(J_tip) v_att + DLS(J(xi*)) v_rep."""
    q = np.full(3, 0.1)
    c = np.array([0.03, 0.0, 0.0437])  # between the PSPs at xi 1/3 and 2/3
    obs = [ObstacleState(position=c, velocity=np.zeros(3), radius=0.005)]
    J_tip, p_tip = kinematics.jacobian(q, 1.0, D), kinematics.position(q, 1.0, D)
    lam = 0.02
    u, v_att, v_rep, rho = planning.nominal_command(
        q, TARGET, np.array([0.001, 0.0, 0.0]), obs, ROBOT, FIELD, lam, J_tip, p_tip
    )
    assert rho[0] == pytest.approx(0.03 - 0.012 - 0.005, abs=1e-12)
    expected_rep = FIELD.eta * (1 / rho[0] - 1 / FIELD.rho0) / rho[0] ** 2 * np.array([-1.0, 0.0, 0.0])
    np.testing.assert_allclose(v_rep, expected_rep, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(v_att, -FIELD.c * (p_tip - TARGET) + [0.001, 0, 0], rtol=1e-14)

    def dls(J, v):  # typed in: J^T (J J^T + lam^2 I)^-1 v
        return J.T @ np.linalg.inv(J @ J.T + lam**2 * np.eye(3)) @ v

    J_star = kinematics.jacobian(q, 0.437, D)
    np.testing.assert_allclose(u, dls(J_tip, v_att) + dls(J_star, expected_rep), rtol=1e-8)


def test_nominal_sums_every_obstacle():
    q = np.array([0.099, 0.1, 0.101])
    J_tip, p_tip = kinematics.jacobian(q, 1.0, D), kinematics.position(q, 1.0, D)
    a = ObstacleState(np.array([0.03, 0.0, 0.05]), np.zeros(3), 0.005)
    b = ObstacleState(np.array([-0.025, 0.01, 0.08]), np.zeros(3), 0.004)
    u_ab = planning.nominal_command(q, None, None, [a, b], ROBOT, FIELD, 0.02, J_tip, p_tip)[0]
    u_a = planning.nominal_command(q, None, None, [a], ROBOT, FIELD, 0.02, J_tip, p_tip)[0]
    u_b = planning.nominal_command(q, None, None, [b], ROBOT, FIELD, 0.02, J_tip, p_tip)[0]
    assert np.linalg.norm(u_a) > 0 and np.linalg.norm(u_b) > 0
    np.testing.assert_allclose(u_ab, u_a + u_b, rtol=1e-12)


# --------------------------------------------------------------------------
# damped least squares, limits


def test_dls_equals_the_plain_inverse_where_j_is_well_conditioned():
    rng = np.random.default_rng(1)
    for _ in range(10):
        q = rng.uniform(0.09, 0.11, 3)
        J = kinematics.jacobian(q, 1.0, D)
        assert np.linalg.cond(J) < 10
        v = rng.normal(0, 0.01, 3)
        np.testing.assert_allclose(planning.dls_solve(J, v, 1e-7), np.linalg.solve(J, v), rtol=1e-9, atol=1e-15)


def test_dls_is_the_damped_minimiser_near_the_base():
    """Where J is ill-conditioned (xi = 0.05) DLS solves min |J x - v|^2 + lam^2 |x|^2
    (an independent stacked least-squares problem) and stays bounded."""
    q = np.array([0.095, 0.1, 0.104])
    J = kinematics.jacobian(q, 0.05, D)
    v = np.array([0.01, -0.005, 0.002])
    lam = planning.dls_lambda(kinematics.jacobian(q, 1.0, D), SAFETY.damping)
    stacked = np.vstack([J, lam * np.eye(3)])
    ref = np.linalg.lstsq(stacked, np.concatenate([v, np.zeros(3)]), rcond=None)[0]
    x = planning.dls_solve(J, v, lam)
    np.testing.assert_allclose(x, ref, rtol=1e-9)
    assert np.linalg.norm(x) <= np.linalg.norm(v) / (2 * lam) + 1e-12
    assert np.linalg.norm(np.linalg.solve(J, v)) > 10 * np.linalg.norm(x)


def test_dls_lambda_is_damping_times_the_rms_singular_value_of_the_tip_jacobian():
    J = kinematics.jacobian(np.array([0.097, 0.1, 0.102]), 1.0, D)
    sv = np.linalg.svd(J, compute_uv=False)
    assert planning.dls_lambda(J, 0.01) == pytest.approx(0.01 * math.sqrt(np.mean(sv**2)), rel=1e-12)


def test_speed_limit_scales_the_whole_vector_keeping_its_direction():
    rng = np.random.default_rng(2)
    for _ in range(20):
        u = rng.normal(0, 0.05, 3)
        out, k = planning.speed_limited(u, 0.02)
        if np.max(np.abs(u)) > 0.02:
            assert np.max(np.abs(out)) == pytest.approx(0.02, rel=1e-12)
            assert k < 1
        else:
            np.testing.assert_array_equal(out, u)
        cos = out @ u / (np.linalg.norm(out) * np.linalg.norm(u))
        assert cos == pytest.approx(1.0, abs=1e-12)


def test_speed_bounds_combine_the_speed_and_length_limits():
    q = np.array([0.1195, 0.1, 0.0801])
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    np.testing.assert_allclose(hi, [(0.12 - 0.1195) / DT, 0.02, 0.02], rtol=1e-12)
    np.testing.assert_allclose(lo, [-0.02, -0.02, (0.08 - 0.0801) / DT], rtol=1e-12)
    assert np.all(lo <= hi)
    # outside the box (an estimate past a limit): lo never exceeds hi
    lo, hi = planning.speed_bounds(np.array([0.125, 0.1, 0.075]), ROBOT, DT)
    assert np.all(lo <= hi)


# --------------------------------------------------------------------------
# the safety filter's program


def _qp_objective(J_tip, u_nom, vmax):
    """The filter's objective typed in, in the variables y = (u, s) / vmax."""
    H = J_tip.T @ J_tip
    H = H + planning.QP_REGULARISER * np.trace(H) / 3 * np.eye(3)

    def f(y):
        du = y[:3] - u_nom / vmax
        return 0.5 * du @ H @ du + 0.5 * planning.QP_SLACK_WEIGHT * y[3] ** 2

    return f


@pytest.mark.parametrize("seed", range(6))
def test_qp_solution_satisfies_its_constraints_and_bounds(seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0.09, 0.11, 3)
    J_tip = kinematics.jacobian(q, 1.0, D)
    u_nom = rng.normal(0, 0.01, 3)
    m = int(rng.integers(1, 8))
    A = np.einsum(
        "mij,mj->mi", kinematics.jacobian(q, rng.uniform(0.2, 1.0, m), D).transpose(0, 2, 1), rng.normal(0, 1, (m, 3))
    )
    b = rng.normal(0, 0.01, m)
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    u, slack = planning.solve_safety_qp(J_tip, u_nom, A, b, lo, hi, ROBOT.speed_max)
    # residuals, checked independently of quadprog
    assert np.all(A @ u + slack >= b - 1e-9)
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    assert slack >= 0.0
    # no better feasible point: SciPy's trust-constr on the same program (scaled variables)
    vmax = ROBOT.speed_max
    f = _qp_objective(J_tip, u_nom, vmax)
    C = np.hstack([A, np.ones((m, 1))])
    H = J_tip.T @ J_tip
    G = np.zeros((4, 4))
    G[:3, :3] = H + planning.QP_REGULARISER * np.trace(H) / 3 * np.eye(3)
    G[3, 3] = planning.QP_SLACK_WEIGHT
    y_nom = np.concatenate([u_nom / vmax, [0.0]])
    ref = minimize(
        f,
        np.concatenate([np.clip(u_nom, lo, hi) / vmax, [1.0]]),
        method="trust-constr",
        jac=lambda y: G @ (y - y_nom),
        hess=lambda y: G,
        constraints=[LinearConstraint(C, b / vmax, np.inf)],
        bounds=Bounds(np.concatenate([lo / vmax, [0.0]]), np.concatenate([hi / vmax, [np.inf]])),
        options={"gtol": 1e-12, "xtol": 1e-14, "maxiter": 5000},
    )
    y_ref = ref.x
    assert np.all(C @ y_ref >= b / vmax - 1e-7)
    assert f(np.concatenate([u, [slack]]) / vmax) <= f(y_ref) * (1 + 1e-6) + 1e-9


def test_qp_returns_the_nominal_when_no_constraint_binds():
    q = np.array([0.099, 0.1, 0.1005])
    J_tip = kinematics.jacobian(q, 1.0, D)
    u_nom = np.array([0.003, -0.002, 0.001])
    A = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]])
    b = A @ u_nom - 0.001  # satisfied with room
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    u, slack = planning.solve_safety_qp(J_tip, u_nom, A, b, lo, hi, ROBOT.speed_max)
    np.testing.assert_allclose(u, u_nom, atol=1e-12)
    assert slack == pytest.approx(0.0, abs=1e-12)


def test_plan_safe_is_the_nominal_when_nothing_is_near():
    q = np.array([0.0995, 0.1002, 0.1001])
    P = 1e-10 * np.eye(3)
    far = [ObstacleState(np.array([0.3, 0.2, 0.05]), np.array([-0.01, 0.0, 0.0]), 0.005)]
    for obstacles in ([], far):
        plan = planning.plan_safe(q, P, TARGET, np.zeros(3), obstacles, ROBOT, FIELD, SAFETY, DT, True)
        J = kinematics.jacobian(q, 1.0, D)
        v = -FIELD.c * (kinematics.position(q, 1.0, D) - TARGET)
        lam = planning.dls_lambda(J, SAFETY.damping)
        expected, _ = planning.speed_limited(J.T @ np.linalg.solve(J @ J.T + lam**2 * np.eye(3), v), ROBOT.speed_max)
        np.testing.assert_allclose(plan.u, expected, rtol=1e-12)
        assert plan.status == "ok" and plan.active_constraints == 0
        assert plan.psp_points.shape == (3, 3)


def test_plan_safe_filters_an_approaching_obstacle_and_keeps_the_barrier():
    """An obstacle 3 mm from the body and coming at 10 mm/s: the command makes
    every constrained clearance rate satisfy its barrier, within the bounds."""
    q = np.full(3, 0.1)  # straight: the closest point to c is its projection on the z axis
    P = 1e-10 * np.eye(3)
    c = np.array([0.02, 0.0, 0.05])
    xi_star = [0.5]
    n = np.array([-1.0, 0.0, 0.0])
    obs = [ObstacleState(c, np.array([-0.01, 0.0, 0.0]), 0.005)]
    sphere_only = dataclasses.replace(SAFETY, lookahead=0.0)
    plan = planning.plan_safe(q, P, TARGET, np.zeros(3), obs, ROBOT, FIELD, sphere_only, DT, True)
    assert plan.status.startswith("filtered") and plan.active_constraints > 0
    assert plan.clearance_est == pytest.approx(0.003, abs=1e-6)
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    assert np.all(plan.u >= lo - 1e-12) and np.all(plan.u <= hi + 1e-12)
    # independent check of the sphere barrier at the closest point: dh/dt >= -alpha h (h with the margin)
    J = kinematics.jacobian(q, float(xi_star[0]), D)
    h = 0.003 - SAFETY.margin
    rate = n @ (J @ plan.u - obs[0].velocity)
    assert rate >= -SAFETY.alpha * h - 1e-6
    assert plan.extras["slack"] < 1e-6
    # with the look-ahead hull the point is already 9 mm inside the hull of a head-on
    # obstacle: the barrier cannot be met within the speed limit; the slack says so
    plan = planning.plan_safe(q, P, TARGET, np.zeros(3), obs, ROBOT, FIELD, SAFETY, DT, True)
    assert plan.status.startswith("filtered: barrier relaxed") and plan.extras["slack"] > 1e-3
    assert np.all(plan.u >= lo - 1e-12) and np.all(plan.u <= hi + 1e-12)
    assert n @ (J @ plan.u) > 0.0  # still moving away


def test_plan_safe_respects_the_length_limits_without_stopping():
    """At a tendon limit with the nominal pushing past it, the command stays
    inside the box and still moves (the QP without barrier rows)."""
    q = np.array([0.08, 0.1, 0.1])
    plan = planning.plan_safe(
        q,
        1e-10 * np.eye(3),
        kinematics.position(np.array([0.075, 0.1, 0.1]), 1.0, D),
        None,
        [],
        ROBOT,
        FIELD,
        SAFETY,
        DT,
        True,
    )
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    assert lo[0] == 0.0  # tendon 1 is at q_min: it may not shorten
    assert np.linalg.norm(plan.u) > 1e-3
    assert np.all(plan.u >= lo - 1e-12) and np.all(plan.u <= hi + 1e-12)
    assert plan.status == "ok: length limits"


def test_the_gate_holds_u_zero_until_the_estimate_converges():
    q = np.array([0.0956, 0.1021, 0.0974])
    near = [ObstacleState(np.array([0.03, 0.003, 0.05]), np.array([-0.01, 0.0, 0.0]), 0.005)]
    plan = planning.plan_safe(q, 1e-4 * np.eye(3), TARGET, np.zeros(3), near, ROBOT, FIELD, SAFETY, DT, False)
    np.testing.assert_array_equal(plan.u, np.zeros(3))
    assert plan.status == "hold: estimate not converged"
    # in the loop: a gate that never opens (sigma_gate 1 nm) commands nothing, every tick
    sc = dataclasses.replace(obstacle_scenario("obstacle-tip"), safety=dataclasses.replace(SAFETY, sigma_gate=1e-9))
    ticks = Simulation(sc, seed=3).run(steps=40)
    assert not any(t.converged for t in ticks)
    assert all(np.all(t.u_planned == 0.0) and t.plan.status == "hold: estimate not converged" for t in ticks)
    assert np.all(ticks[-1].q_true == np.array(ROBOT.q0))
    # with the default gate the same run moves once the estimate has converged
    ticks = Simulation(obstacle_scenario("obstacle-tip"), seed=3).run(steps=40)
    assert ticks[-1].converged and np.linalg.norm(ticks[-1].u_planned) > 1e-4


def test_a_failed_qp_falls_back_to_a_bounded_clearance_increasing_step(monkeypatch):
    q = np.full(3, 0.1)
    obs = [ObstacleState(np.array([0.02, 0.0, 0.05]), np.array([-0.01, 0.0, 0.0]), 0.005)]

    def broken(*args, **kwargs):
        raise ValueError("constraints are inconsistent, no solution")

    monkeypatch.setattr(planning.safe, "solve_safety_qp", broken)
    plan = planning.plan_safe(q, 1e-10 * np.eye(3), TARGET, None, obs, ROBOT, FIELD, SAFETY, DT, True)
    assert plan.status.startswith("fallback: QP failed")
    lo, hi = planning.speed_bounds(q, ROBOT, DT)
    assert np.all(np.isfinite(plan.u)) and np.all(plan.u >= lo - 1e-12) and np.all(plan.u <= hi + 1e-12)
    # the mid-body point (closest to the obstacle, which is on +x) moves away from it
    assert (kinematics.jacobian(q, 0.5, D) @ plan.u)[0] < -1e-3


def test_non_finite_estimate_holds_without_nan():
    plan = planning.plan_safe(np.array([np.nan, 0.1, 0.1]), np.eye(3), TARGET, None, [], ROBOT, FIELD, SAFETY, DT, True)
    np.testing.assert_array_equal(plan.u, np.zeros(3))
    assert plan.status.startswith("hold") and np.all(np.isfinite(plan.psp_points))


def test_the_look_ahead_hull_steps_a_head_on_point_sideways():
    """A point straight ahead of a moving obstacle: the hull row's gradient is
    mostly across the path; with the look-ahead off only the sphere row
    (gradient along the path) remains."""
    q = np.full(3, 0.1)
    c = np.array([0.03, 0.002, 0.1])  # level with the tip, 2 mm off its axis, coming along -x
    obs = [ObstacleState(c, np.array([-0.01, 0.0, 0.0]), 0.005)]
    xi_c = geometry.closest_points(q, c[None], D)[0]
    A_on, _, _ = planning.barrier_rows(q, np.zeros((3, 3)), obs, ROBOT, SAFETY, xi_c)
    A_off, _, _ = planning.barrier_rows(
        q, np.zeros((3, 3)), obs, ROBOT, dataclasses.replace(SAFETY, lookahead=0.0), xi_c
    )
    assert A_on.shape[0] > A_off.shape[0] > 0
    J_tip = kinematics.jacobian(q, 1.0, D)
    g_on = np.linalg.solve(J_tip.T, A_on[-1])  # the tip's hull-row gradient in task space
    g_off = np.linalg.solve(J_tip.T, A_off[np.argmax(np.abs(A_off[:, 1]))])
    assert abs(g_off[0]) > 0.99 * np.linalg.norm(g_off)  # sphere: along the path
    assert abs(g_on[0]) < 0.8 * np.linalg.norm(g_on)  # hull: mostly across it


def _hull_rows(q, c, v, safety):
    obs = [ObstacleState(np.asarray(c, dtype=float), np.asarray(v, dtype=float), 0.005)]
    xi_c = geometry.closest_points(q, np.asarray(c, dtype=float)[None], D)[0]
    A, _, _ = planning.barrier_rows(q, np.zeros((3, 3)), obs, ROBOT, safety, xi_c)
    return A


def test_the_hull_rows_credit_only_motion_across_the_path():
    """Straight arm, obstacle 50 mm away coming along +x level with the middle,
    2 mm to its -y side; activation 20 mm keeps the sphere rows off, so every
    row is a hull row. u_run = (0, 1, -1) moves every backbone point along +x
    only (ahead of the obstacle), u_side = (-2, 1, 1) along +y only (away
    from the path): with hull_lateral the rows credit u_side and not u_run;
    without it running ahead counts too."""
    q = np.full(3, 0.1)
    c, v = [-0.05, -0.002, 0.05], [0.01, 0.0, 0.0]
    safety = dataclasses.replace(SAFETY, activation=0.02)
    u_run, u_side = np.array([0.0, 1.0, -1.0]) * 1e-3, np.array([-2.0, 1.0, 1.0]) * 1e-3
    np.testing.assert_allclose(kinematics.jacobian(q, barriers._BODY_XI, D) @ u_run * [0, 1, 1], 0.0, atol=1e-15)
    A = _hull_rows(q, c, v, safety)
    assert A.shape[0] >= 5
    assert np.all(A @ u_side > 0.0)
    np.testing.assert_allclose(A @ u_run, 0.0, atol=1e-12)
    A_full = _hull_rows(q, c, v, dataclasses.replace(safety, hull_lateral=False))
    assert np.all(A_full @ u_run > 1e-6)


def test_the_hull_sends_the_whole_body_to_one_side():
    """The arm at the crossings' target pose (bent toward +x +y) and a path
    along +x level with its middle at y = 2 mm, which the slanted body straddles
    (its points below the path's height are on the -y side, those above on +y):
    the stretched hull pushes every constrained point toward the same side
    (+y, that of the level points' mean offset); the round hull pushes them
    apart (each to its own side, some up or down)."""
    q = crossings.target_tendons()
    c, v = [-0.05, 0.002, 0.05], [0.01, 0.0, 0.0]
    safety = dataclasses.replace(SAFETY, activation=0.02)
    u_side = np.array([-2.0, 1.0, 1.0]) * 1e-3  # bends toward +y
    A = _hull_rows(q, c, v, safety)
    assert A.shape[0] >= 5 and np.all(A @ u_side > 0.0)
    A_round = _hull_rows(q, c, v, dataclasses.replace(safety, hull_stretch=0.0))
    assert A_round.shape[0] > 0 and np.any(A_round @ u_side < 0.0)


@pytest.mark.slow
def test_safe_clears_a_head_on_crossing_that_the_round_hull_did_not():
    """crossing-1-35 (xi 0.51, head-on 3.9 mm off the backbone, 8.8 mm/s):
    with the round hull and full side rows the body ran ahead of the obstacle
    into the length limits and was hit (-0.71 mm, 32 ticks); the stretched
    one-sided hull takes it across, outside the margin."""
    sc = crossings.random_crossings(1, n=36, feasible_only=True)[35]
    assert sc.name == "crossing-1-35" and "offset -3.9 mm" in sc.description
    r = run_summary(sc)
    assert r["collisions"] == 0 and r["nonfinite"] == 0
    assert r["min_clearance"] > SAFETY.margin
    assert r["final_error"] < 0.002


# --------------------------------------------------------------------------
# closed loop


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(OBSTACLE_SCENARIOS))
def test_safe_has_no_collision_in_the_obstacle_scenarios(name):
    r = run_summary(obstacle_scenario(name), seed=0)
    assert r["collisions"] == 0
    assert r["min_clearance"] > 0.001
    assert r["final_error"] < 0.002  # the tip is back at the target after the obstacle passed
    assert r["nonfinite"] == 0


@pytest.mark.parametrize(
    "name, ticks_range, clearance_range",
    [
        # measured (seed 0, EKF, sigma 1e-4): eq. (27) at Table I gains is ~0.3 mm/s of push at contact
        ("obstacle-tip", (120, 180), (-0.015, -0.011)),
        ("obstacle-mid-x", (120, 160), (-0.018, -0.015)),
        ("obstacle-mid-y", (120, 160), (-0.018, -0.015)),
    ],
)
@pytest.mark.slow
def test_paper_planner_collides_in_every_obstacle_scenario(name, ticks_range, clearance_range):
    """Documents the printed planner's measured failure (the README quotes it)."""
    r = run_summary(obstacle_scenario(name, planner="paper"), seed=0)
    assert ticks_range[0] <= r["collisions"] <= ticks_range[1]
    assert clearance_range[0] <= r["min_clearance"] <= clearance_range[1]
    assert r["nonfinite"] == 0


# --------------------------------------------------------------------------
# random crossings


def test_crossings_are_reproducible_and_within_their_ranges():
    a = crossings.random_crossings(5, n=12)
    b = crossings.random_crossings(5, n=12)
    assert a == b and len(a) == 12
    assert crossings.random_crossings(6, n=12) != a
    q_t = crossings.target_tendons()
    np.testing.assert_allclose(kinematics.position(q_t, 1.0, D), crossings.CROSSING_TARGET, atol=1e-12)
    for sc in a:
        (obs,) = sc.obstacles
        v = np.array(obs.velocity)
        assert obs.radius == 0.005 and v[2] == 0.0
        assert 0.004 <= np.linalg.norm(v) <= 0.012
        # the line of travel passes the target pose's backbone at xi in [0.3, 1] within 15 mm
        e = v / np.linalg.norm(v)
        pts = kinematics.position(q_t, np.linspace(0.3, 1.0, 701), D)
        rel = pts - np.array(obs.position)
        line_dist = np.linalg.norm(rel - np.outer(rel @ e, e), axis=1)
        assert np.min(line_dist) <= 0.015 + 1e-6
        # far at the start, for both poses the arm can be in
        for q in (np.array(ROBOT.q0), q_t):
            h, _ = geometry.clearances(q, np.array([obs.position]), [obs.radius], ROBOT.radius, D)
            assert h[0] > 0.06
        assert sc.target.position == crossings.CROSSING_TARGET


@pytest.mark.slow
def test_crossing_offsets_and_feasibility():
    base = crossings.Crossing(xi=0.6, heading=0.3, offset=0.01, side=1, speed=0.008)
    sc = crossings.crossing_scenario(base)
    e = np.array([math.cos(0.3), math.sin(0.3), 0.0])
    p = kinematics.position(crossings.target_tendons(), 0.6, D)
    rel = p - np.array(sc.obstacles[0].position)
    assert np.linalg.norm(rel - (rel @ e) * e) == pytest.approx(0.01, abs=1e-12)
    assert np.cross(e, -(rel - (rel @ e) * e))[2] > 0  # side +1: left of the heading
    # a path 40 mm from the body is trivially clear; head-on at xi = 0.3 no pose can clear
    clear = crossings.crossing_scenario(dataclasses.replace(base, offset=0.06))
    assert crossings.best_static_clearance(clear) > 0.03
    low = crossings.crossing_scenario(dataclasses.replace(base, xi=0.3, offset=0.0))
    assert crossings.best_static_clearance(low) < 0.0
    assert all(
        crossings.best_static_clearance(s) >= 0.0015
        for s in crossings.random_crossings(1, n=6, xi_range=(0.3, 0.4), feasible_only=True)
    )


def _crossing_summary(scenario):
    r = run_summary(scenario)
    del r["ticks"]
    return r


@pytest.mark.slow
def test_safe_survives_random_crossings():
    """30 random crossings (heights xi 0.3-1, any heading, offsets 0-15 mm,
    4-12 mm/s) that some pose inside the tendon limits can clear: no collision,
    nothing non-finite, the tip back within 2 mm of the target at the end."""
    scenarios = crossings.random_crossings(0, n=30, feasible_only=True)
    with ProcessPoolExecutor(max_workers=2) as pool:  # the runs are independent; 2 cores halve the wall time
        results = list(pool.map(_crossing_summary, scenarios))
    assert sum(r["collisions"] for r in results) == 0
    assert sum(r["nonfinite"] for r in results) == 0
    assert max(r["final_error"] for r in results) < 0.002
    assert min(r["min_clearance"] for r in results) > 0.0
