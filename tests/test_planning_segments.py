"""The planners on arms of N > 1 segments: eq. (29) with pseudo-inverses, the
tip task's null space, the safe planner's per-tendon bounds and barrier rows
over every segment, the PSP checks, the crossings on N segments, and
closed-loop crossings of a two-segment arm with the state known."""

import dataclasses

import numpy as np
import pytest

from continuum import crossings, geometry, kinematics, planning
from continuum.params import FieldParams, RobotParams, SafetyParams, SegmentParams
from continuum.planning import ObstacleState, PlanInput, Planner, barriers, nominal

D = 0.0134
DT = 0.025
SEG = SegmentParams(d=D, q0=(0.05, 0.05, 0.05), q_min=0.04, q_max=0.06)
TWO = RobotParams(segments=(SEG, SEG))
FIELD2 = FieldParams(psp=(2.0, 5.0 / 3.0, 4.0 / 3.0, 1.0, 2.0 / 3.0, 1.0 / 3.0))
SAFETY = SafetyParams()
TARGET = np.array([0.01, 0.01, 0.097])
# a bent two-segment pose: segment 0 bends one way, segment 1 another
Q2 = np.array([0.048, 0.052, 0.05, 0.051, 0.049, 0.0505])


def obstacle(pos, vel=(0.0, 0.0, 0.0), radius=0.005):
    return ObstacleState(position=np.array(pos, dtype=float), velocity=np.array(vel, dtype=float), radius=radius)


def plan_input(q, obstacles, target=TARGET, P=None):
    P = np.zeros((q.size, q.size)) if P is None else P
    return PlanInput(q, P, target, np.zeros(3), obstacles, DT, True)


# --------------------------------------------------------------------------
# paper: eq. (29) with pseudo-inverses


def test_paper_on_two_segments_is_eq_29_with_pseudo_inverses():
    fieldp = dataclasses.replace(FIELD2, eta=2e-7)
    psp = np.array(fieldp.psp)
    centre = np.array([0.02, 0.0, 0.05])
    plan = planning.plan_paper(Q2, TARGET, [obstacle(centre)], TWO, fieldp)
    # eq. (26), (27), (29) typed in
    pts = np.array([kinematics.position(Q2, float(x), D) for x in psp])
    i = int(np.argmin(np.linalg.norm(pts - centre, axis=1)))
    rho = float(np.linalg.norm(pts[i] - centre))
    assert rho < fieldp.rho0
    v_att = -fieldp.c * (kinematics.position(Q2, 2.0, D) - TARGET)
    v_rep = fieldp.eta * (1.0 / rho - 1.0 / fieldp.rho0) / rho**2 * (pts[i] - centre) / rho
    u = np.linalg.pinv(kinematics.jacobian(Q2, 2.0, D)) @ v_att
    u = u + np.linalg.pinv(kinematics.jacobian(Q2, float(psp[i]), D)) @ v_rep
    assert plan.u.shape == (6,)
    np.testing.assert_allclose(plan.u, u, rtol=1e-10, atol=1e-15)
    np.testing.assert_allclose(plan.v_rep, v_rep, rtol=1e-12)
    assert plan.active_psp == i and plan.active_xi == pytest.approx(psp[i])
    assert np.linalg.norm(v_rep) > 0.0


def test_paper_on_one_segment_still_solves_the_square_system():
    q = np.array([0.098, 0.102, 0.1])
    plan = planning.plan_paper(q, TARGET, [], RobotParams(), FieldParams())
    v_att = -2.0 * (kinematics.position(q, 1.0, D) - TARGET)
    np.testing.assert_array_equal(plan.u, np.linalg.solve(kinematics.jacobian(q, 1.0, D), v_att))


def test_default_psp_of_two_segments_is_accepted_and_reported():
    plan = planning.plan_none(Q2, FIELD2.psp, TWO.ds)
    assert plan.u.shape == (6,) and not plan.u.any()
    np.testing.assert_allclose(plan.psp_points[0], kinematics.position(Q2, 2.0, D), rtol=1e-14)


@pytest.mark.parametrize("psp", [(2.5,), (-0.1, 1.0), (float("nan"),)])
def test_a_psp_outside_zero_to_n_is_a_value_error_in_every_planner(psp):
    fieldp = dataclasses.replace(FIELD2, psp=psp)
    planner = Planner(TWO, fieldp, SAFETY)
    for mode in ("paper", "none", "safe"):
        with pytest.raises(ValueError, match=r"psp must lie in \[0, 2\]"):
            planner.plan(mode, plan_input(Q2, [obstacle((0.02, 0.0, 0.05))]))


def test_a_psp_beyond_the_tip_of_one_segment_is_a_value_error():
    planner = Planner(RobotParams(), FieldParams(psp=(1.5,)), SAFETY)
    with pytest.raises(ValueError, match=r"psp must lie in \[0, 1\]"):
        planner.plan("paper", plan_input(np.full(3, 0.1), []))


# --------------------------------------------------------------------------
# the tip task's null space


def test_null_space_motion_does_not_move_the_tip_to_first_order():
    J = kinematics.jacobian(Q2, 2.0, D)
    N = planning.null_space_projector(J)
    rng = np.random.default_rng(3)
    for _ in range(10):
        u = N @ rng.normal(0.0, 0.01, 6)
        assert np.linalg.norm(J @ u) < 1e-12 * np.linalg.norm(u)
        # first order: a step of length h along u moves the tip by O(h^2) only (halving h quarters it)
        e = u / np.linalg.norm(u)
        tip = kinematics.position(Q2, 2.0, D)
        dp = [np.linalg.norm(kinematics.position(Q2 + h * e, 2.0, D) - tip) for h in (1e-4, 5e-5)]
        assert dp[0] < 1e-2 * 1e-4
        assert dp[0] / dp[1] == pytest.approx(4.0, rel=0.05)
    assert np.linalg.matrix_rank(N, tol=1e-9) == 3
    np.testing.assert_allclose(N @ N, N, atol=1e-14)  # a projector
    np.testing.assert_allclose(
        planning.null_space_projector(kinematics.jacobian(np.full(3, 0.1), 1.0, D)), 0, atol=1e-13
    )


def test_the_nominal_repulsion_of_two_segments_is_in_the_null_space():
    J_tip = kinematics.jacobian(Q2, 2.0, D)
    fieldp = dataclasses.replace(FIELD2, eta=2e-8)
    obs = [obstacle((0.02, 0.0, 0.05))]
    u, _, v_rep, rho = planning.nominal_command(Q2, None, None, obs, TWO, fieldp, 0.0, J_tip, None)
    assert np.linalg.norm(v_rep) > 0 and rho[0] < fieldp.rho0
    assert np.linalg.norm(u) > 1e-5  # the body moves ...
    assert np.linalg.norm(J_tip @ u) < 1e-10 * np.linalg.norm(u)  # ... the tip does not (J_tip's gains are ~1-5)
    # the closest body point moves away from the obstacle
    xi_c, p_c, _ = geometry.closest_points(Q2, [obs[0].position], TWO.ds)
    n = (p_c[0] - obs[0].position) / np.linalg.norm(p_c[0] - obs[0].position)
    assert float(n @ kinematics.jacobian(Q2, float(xi_c[0]), D) @ u) > 0.0


def test_without_null_space_repulsion_the_tip_moves_too(monkeypatch):
    monkeypatch.setattr(nominal, "NULL_SPACE_REPULSION", False)
    J_tip = kinematics.jacobian(Q2, 2.0, D)
    fieldp = dataclasses.replace(FIELD2, eta=2e-8)
    u, _, _, _ = planning.nominal_command(Q2, None, None, [obstacle((0.02, 0.0, 0.05))], TWO, fieldp, 0.0, J_tip, None)
    assert np.linalg.norm(J_tip @ u) > 1e-4


# --------------------------------------------------------------------------
# safe: bounds and barrier rows over every segment


def test_speed_bounds_are_per_tendon_with_each_segments_limits():
    seg1 = SegmentParams(d=D, q0=(0.03, 0.03, 0.03), q_min=0.025, q_max=0.035)
    robot = RobotParams(segments=(SEG, seg1))
    q = np.array([0.0401, 0.05, 0.0599, 0.0251, 0.03, 0.0349])
    lo, hi = planning.speed_bounds(q, robot, DT)
    expect_lo = np.clip((np.array([0.04] * 3 + [0.025] * 3) - q) / DT, -0.02, 0.02)
    expect_hi = np.clip((np.array([0.06] * 3 + [0.035] * 3) - q) / DT, -0.02, 0.02)
    np.testing.assert_allclose(lo, expect_lo, rtol=1e-12)
    np.testing.assert_allclose(hi, expect_hi, rtol=1e-12)
    assert lo[0] == pytest.approx(-0.004) and hi[5] == pytest.approx(0.004)


def test_body_points_have_the_same_density_on_every_segment():
    xi = barriers.body_xi(3)
    assert xi.shape == (3 * planning.N_BODY_POINTS,)
    np.testing.assert_allclose(xi[:20], barriers.body_xi(1), rtol=0, atol=0)
    np.testing.assert_allclose(xi[20:40], 1.0 + barriers.body_xi(1), rtol=0, atol=1e-15)
    assert xi[-1] == 3.0 and len(np.unique(np.round(xi, 12))) == xi.size


def test_barrier_rows_of_a_low_obstacle_use_only_the_base_segments_tendons():
    # an obstacle beside the lower segment: every row is of a point at or below it, or the
    # point closest to it; rows of points on segment 0 have zero columns for segment 1
    obs = [obstacle((0.0, 0.02, 0.02))]
    xi_c, _, _ = geometry.closest_points(Q2, [obs[0].position], TWO.ds)
    A, b, h_min = planning.barrier_rows(Q2, np.zeros((6, 6)), obs, TWO, SAFETY, xi_c)
    assert A.shape[1] == 6 and A.shape[0] > 0 and h_min > 0
    assert xi_c[0] < 1.0
    pts_rows = np.abs(A[:, 3:]).max(axis=1)
    assert np.any(pts_rows == 0.0)  # points of segment 0
    assert np.any(pts_rows > 0.0)  # points of segment 1 (within the activation distance too)


def test_safe_on_two_segments_keeps_every_row_and_bound():
    obs = [obstacle((0.03, 0.02, 0.06), vel=(-0.01, 0.0, 0.0))]
    q = Q2.copy()
    plan = planning.plan_safe(q, np.zeros((6, 6)), TARGET, np.zeros(3), obs, TWO, FIELD2, SAFETY, DT, True)
    assert plan.u.shape == (6,) and np.all(np.isfinite(plan.u))
    assert plan.active_constraints > 0 and plan.status.startswith("filtered")
    lo, hi = planning.speed_bounds(q, TWO, DT)
    assert np.all(plan.u >= lo - 1e-12) and np.all(plan.u <= hi + 1e-12)
    xi_c, _, _ = geometry.closest_points(q, [obs[0].position], TWO.ds)
    A, b, _ = planning.barrier_rows(q, np.zeros((6, 6)), obs, TWO, SAFETY, xi_c)
    assert np.all(A @ plan.u >= b - plan.extras["slack"] - 1e-9)


def test_safe_holds_a_wrong_sized_or_non_finite_estimate_without_nan():
    plan = planning.plan_safe(np.full(3, 0.1), np.zeros((3, 3)), TARGET, None, [], TWO, FIELD2, SAFETY, DT, True)
    assert plan.status == "hold: estimate not finite or not of the arm's 6 tendons (q_hat (3,), P (3, 3))"
    assert plan.u.shape == (6,) and not plan.u.any()
    bad = Q2.copy()
    bad[4] = np.nan
    plan = planning.plan_safe(bad, np.zeros((6, 6)), TARGET, None, [], TWO, FIELD2, SAFETY, DT, True)
    assert plan.status == "hold: estimate not finite" and np.all(np.isfinite(plan.u))


# --------------------------------------------------------------------------
# crossings of N segments


def test_target_tendons_of_two_segments_reach_the_target_inside_the_limits():
    q = crossings.target_tendons(TARGET, TWO)
    assert q.shape == (6,)
    np.testing.assert_allclose(kinematics.position(q, 2.0, D), TARGET, atol=1e-9)
    assert np.all(q >= 0.04) and np.all(q <= 0.06)


def test_best_static_clearance_of_several_segments_is_a_clearance_some_pose_keeps():
    """The search finds at least what the arm at rest keeps (q0 is one pose of
    the box) and no more than the path's clearance from the base, which no
    pose moves."""
    sc = dataclasses.replace(crossings.random_crossings(0, 1)[0], robot=TWO)
    best = crossings.best_static_clearance(sc)
    obs = sc.obstacles[0]
    a = np.asarray(obs.position)
    b = a + np.asarray(obs.velocity) * sc.duration
    xi = np.linspace(0.0, 2.0, 65)
    rest = kinematics.position(np.asarray(TWO.q0_all), xi, D)
    t = np.clip((rest - a) @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0)
    rest_clear = float(np.min(np.linalg.norm(rest - (a + t[:, None] * (b - a)), axis=-1))) - TWO.radius - obs.radius
    base_t = np.clip(-a @ (b - a) / float((b - a) @ (b - a)), 0.0, 1.0)
    base_clear = float(np.linalg.norm(a + base_t * (b - a))) - TWO.radius - obs.radius
    assert rest_clear <= best + 1e-12
    assert best <= base_clear + 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 1, 2])
def test_safe_keeps_clearance_on_two_segment_crossings_with_the_state_known(index):
    sc = crossings.random_crossings(0, 3, xi_range=(0.3, 0.7))[index]
    out = crossings.run_known_state(dataclasses.replace(sc, robot=TWO), "safe")
    assert out.collision_ticks == 0 and out.min_clearance > 0.0
    assert out.tip_error_final < 1e-3
    assert out.max_tip_deviation is not None


# --------------------------------------------------------------------------
# the hull's side when the tendon-length box has no room on one side


def test_reachable_side_swaps_only_a_side_without_room_for_one_with_more():
    s_side = np.array([1.0, 1.0, -1.0, -1.0, 0.0])
    room = np.array(
        [
            [-0.001, 0.004],  # + has no room, - has: swap to -
            [0.0005, 0.004],  # + has room: kept
            [0.003, -0.002],  # - has no room, + has: swap to +
            [-0.003, -0.002],  # neither has room, - has more: kept
            [-0.001, 0.004],  # no level point: stays 0 (each point its own side)
        ]
    )
    assert barriers.reachable_side(s_side, room).tolist() == [-1.0, 1.0, 1.0, -1.0, 0.0]


def test_side_room_of_a_straight_pose_is_its_distance_from_the_path_minus_r():
    # one pose: a vertical backbone on the z axis; the path runs along -x at height 0.05, offset y0
    y0, R = 0.006, np.array([0.0185])
    pts = np.stack([np.zeros(21), np.zeros(21), np.linspace(0.0, 0.1, 21)], axis=-1)[None]
    frame = barriers.hull_frame(np.array([[-0.01, 0.0, 0.0]]))
    room = barriers.side_room(pts, np.array([[0.08, y0, 0.05]]), frame, R, 1.0)
    # side = v_hat x z = +y, so the backbone (y = 0 < y0) is on the - side; nearest point (0, 0, 0.05)
    assert room[0, 0] == -np.inf
    assert room[0, 1] == pytest.approx(y0 - R[0], abs=1e-12)


def test_box_vertex_points_are_the_backbones_of_the_box_corners():
    pts = barriers.box_vertex_points(TWO)
    assert pts.shape == (2**6, 2 * barriers.N_BODY_POINTS, 3)
    q_corner = np.array([0.04, 0.06, 0.04, 0.06, 0.06, 0.04])
    # itertools.product order: tendon 0 varies slowest, (q_min, q_max) -> bit 0, 1
    index = int("".join("0" if v == 0.04 else "1" for v in q_corner), 2)
    expected = kinematics.position(q_corner, barriers.body_xi(2), (D, D))
    np.testing.assert_allclose(pts[index], expected, atol=1e-15)


@pytest.mark.slow
def test_three_segment_mid_x_at_the_offset_where_the_body_leaned_into_the_short_side_clears():
    # the obstacle 3 mm off the straight backbone: the tip task leans the body past the path
    # to +y, where no pose of the box clears it; before the room check 30 collision ticks
    from continuum import scenarios

    sc = scenarios.load_scenario("three-segment-mid-x")
    obs = dataclasses.replace(sc.obstacles[0], position=(0.08, 0.003, 0.05))
    out = crossings.run_known_state(dataclasses.replace(sc, obstacles=(obs,)))
    assert out.collision_ticks == 0 and out.min_clearance > 0.0
    assert out.tip_error_final < 1e-3
