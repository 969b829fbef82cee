"""The batched ``safe`` planner (continuum.batch_safe) against the single-run
planner it batches: each piece against its function in continuum.planning, and
whole runs against Simulation + metrics.summarize."""

import dataclasses
import math

import numpy as np
import pytest
from test_batch import TIMING_KEYS, check_batch, several_obstacles, variant

from continuum import batch, batch_safe, crossings, geometry, kinematics
from continuum.params import FieldParams, ObstacleSpec, RobotParams, SafetyParams
from continuum.planning import ObstacleState
from continuum.planning.barriers import barrier_rows, body_xi
from continuum.planning.nominal import dls_lambda, nominal_command
from continuum.planning.qp import solve_safety_qp, speed_bounds, speed_limited
from continuum.planning.safe import proximity, screen_xi

ROBOT = RobotParams()
SAFETY = SafetyParams()
FIELD = FieldParams()
SD, TD = math.sqrt(3.0) * ROBOT.d, 3.0 * ROBOT.d


def states(B, M, seed, static=()):
    """B random one-segment estimates (q (3, B), P (3, 3, B)) bent up to ~40
    deg, with M obstacles (centres (3, M, B), velocities (3, M, B), radii (M, B))
    each 1-25 mm from a random backbone point; obstacles listed in ``static``
    do not move."""
    rng = np.random.default_rng(seed)
    q = 0.1 + rng.uniform(-0.008, 0.008, (3, B))
    L = rng.normal(0.0, 3e-4, (3, 3, B))
    P = np.einsum("ikb,jkb->ijb", L, L) + 1e-9 * np.eye(3)[..., None]
    radii = rng.uniform(0.003, 0.008, (M, B))
    centres = np.empty((3, M, B))
    for b in range(B):
        for j in range(M):
            p = kinematics.position(q[:, b], float(rng.uniform(0.1, 1.0)), ROBOT.d)
            direction = rng.normal(size=3)
            gap = rng.uniform(0.001, 0.025)
            centres[:, j, b] = p + direction / np.linalg.norm(direction) * (ROBOT.radius + radii[j, b] + gap)
    vel = rng.normal(0.0, 0.008, (3, M, B))
    vel[2] *= 0.2
    for j in static:
        vel[:, j] = 0.0
    return q, P, centres, vel, radii


def obstacles_of(centres, vel, radii, b):
    return [
        ObstacleState(position=centres[:, j, b].copy(), velocity=vel[:, j, b].copy(), radius=float(radii[j, b]))
        for j in range(centres.shape[1])
    ]


def batched_rows(q, P, centres, vel, radii, safety, unc_bound):
    """batch_safe.barrier_rows for every run (all in reach), one safety for all."""
    B, M = q.shape[1], centres.shape[1]
    full = lambda v: np.full(B, float(v))  # noqa: E731
    xi_c, _, _, _ = batch_safe.closest(q, full(SD), full(TD), centres, full(ROBOT.radius), radii, np.full((M, B), 1.0))
    p_c, J_c = batch.point_and_jacobian(q, full(SD), full(TD), xi_c)
    p_body, J_body = batch.point_and_jacobian(q, full(SD), full(TD), batch_safe.BODY_XI)
    rows = batch_safe.barrier_rows(
        p_body,
        J_body,
        p_c,
        J_c,
        P,
        centres,
        vel,
        ROBOT.radius + radii + safety.margin,
        unc_bound,
        full(safety.lookahead),
        full(safety.uncertainty_k),
        full(safety.alpha),
        full(safety.activation),
        full(safety.hull_stretch),
        np.full(B, bool(safety.hull_lateral)),
        np.ones(B, dtype=bool),
    )
    return rows, xi_c


def near_crossings(n, duration):
    """The first n feasible crossings of seed 0, each obstacle's start moved 6 s
    along its path (so it comes near within a few seconds), lasting ``duration``."""
    out = []
    for sc in crossings.random_crossings(0, n=n, feasible_only=True):
        (obs,) = sc.obstacles
        start = np.asarray(obs.position) + 6.0 * np.asarray(obs.velocity)
        out.append(
            dataclasses.replace(sc, duration=duration, obstacles=(dataclasses.replace(obs, position=tuple(start)),))
        )
    return out


def test_the_batched_samples_are_the_planners():
    assert batch_safe.SCREEN_XI.tolist() == list(screen_xi(1))
    assert batch_safe.BODY_XI[:, 0].tolist() == body_xi(1).tolist()


@pytest.mark.parametrize(
    "M, static, safety",
    [
        (1, (), SAFETY),
        (1, (0,), SAFETY),
        (2, (1,), SAFETY),
        (2, (), dataclasses.replace(SAFETY, hull_stretch=0.0, hull_lateral=False)),
        (1, (), dataclasses.replace(SAFETY, lookahead=0.0)),
    ],
)
def test_barrier_rows_equal_the_single_run_rows(M, static, safety):
    """The batched rows are barriers.barrier_rows' (the same rows in the same
    order, A and b to 1e-12) for random states near moving and static obstacles."""
    B = 40
    q, P, centres, vel, radii = states(B, M, seed=M + 7 * len(static), static=static)
    rows, xi_c = batched_rows(q, P, centres, vel, radii, safety, np.full(B, np.inf))
    counts = []
    for b in range(B):
        A_ref, b_ref, _ = barrier_rows(
            q[:, b], P[:, :, b], obstacles_of(centres, vel, radii, b), ROBOT, safety, xi_c[:, b], math.inf
        )
        A_got, b_got = rows.of_run(b)
        assert A_got.shape == A_ref.shape
        np.testing.assert_allclose(A_got, A_ref, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(b_got, b_ref, rtol=0.0, atol=1e-12)
        counts.append(A_ref.shape[0])
    assert max(counts) > 0  # the states do give rows
    if safety.lookahead > 0.0 and len(static) < M:
        assert max(counts) > 21 * M  # and hull rows besides the sphere's


def test_barrier_rows_gate_on_the_uncertainty_bound_like_the_single_run():
    """With a finite unc_bound, a run none of whose geometric h is under
    activation + unc_bound has no rows, in both (barrier_rows' early exit)."""
    B = 30
    q, P, centres, vel, radii = states(B, 1, seed=3)
    far = np.arange(B) % 2 == 0
    centres[0, 0, far] += 0.05  # these obstacles are 40-75 mm farther away
    unc_bound = np.full(B, 1e-3)
    rows, xi_c = batched_rows(q, P, centres, vel, radii, SAFETY, unc_bound)
    empty = 0
    for b in range(B):
        A_ref, b_ref, _ = barrier_rows(
            q[:, b], P[:, :, b], obstacles_of(centres, vel, radii, b), ROBOT, SAFETY, xi_c[:, b], 1e-3
        )
        A_got, b_got = rows.of_run(b)
        assert A_got.shape == A_ref.shape
        np.testing.assert_allclose(b_got, b_ref, rtol=0.0, atol=1e-12)
        empty += A_ref.shape[0] == 0
    assert 0 < empty < B


def test_closest_points_and_screen_equal_proximity():
    """batch_safe.screen and closest give planning.safe.proximity's verdicts
    (an obstacle near the screen; one in the barrier's reach) and its closest
    points (geometry.closest_points, xi and distance to 1e-12)."""
    B = 60
    q, P, centres, vel, radii = states(B, 2, seed=5)
    centres[:, 1] += np.array([0.0, 0.06, 0.0])[:, None]  # the second obstacle farther out
    centres[:, :, ::3] += np.array([0.1, 0.0, 0.0])[:, None, None]  # every third run: both far
    full = lambda v: np.full(B, float(v))  # noqa: E731
    _, J_tip = batch.point_and_jacobian(q, full(SD), full(TD))
    tip_cov = batch._mmT(batch._mm(J_tip, P), J_tip)
    reach, unc = batch_safe.barrier_reach(
        tip_cov, vel, full(SAFETY.uncertainty_k), full(SAFETY.activation + SAFETY.margin), full(SAFETY.lookahead)
    )
    near = batch_safe.screen(q, full(SD), full(TD), centres, full(ROBOT.radius), radii, reach, full(FIELD.rho0))
    xi_c, dist_c, _, in_reach = batch_safe.closest(q, full(SD), full(TD), centres, full(ROBOT.radius), radii, reach)
    verdicts = set()
    for b in range(B):
        obs = obstacles_of(centres, vel, radii, b)
        Jb = kinematics.jacobian(q[:, b], 1.0, ROBOT.d)
        pb = kinematics.position(q[:, b], 1.0, ROBOT.d)
        ref = proximity(q[:, b], P[:, :, b], obs, np.zeros((3, 3)), pb, Jb, ROBOT, FIELD, SAFETY)
        assert abs(unc[b] - ref.unc) <= 1e-15
        assert bool(near[b]) == (ref.closest is not None)
        if near[b]:
            assert bool(in_reach[b]) == ref.in_reach
            np.testing.assert_allclose(xi_c[:, b], ref.closest[0], rtol=0.0, atol=1e-12)
            np.testing.assert_allclose(dist_c[:, b], ref.closest[2], rtol=0.0, atol=1e-12)
        ref_xi, _, ref_dist = geometry.closest_points(q[:, b], centres[:, :, b].T, ROBOT.d)
        np.testing.assert_allclose(dist_c[:, b], ref_dist, rtol=0.0, atol=1e-12)
        verdicts.add((bool(near[b]), bool(in_reach[b] and near[b])))
    assert {(False, False), (True, True)} <= verdicts


def test_nominal_command_equals_the_single_run_nominal():
    """The DLS tip servo plus the repulsion of every obstacle within rho0,
    speed-limited, and the speed bounds: nominal.nominal_command, qp.speed_limited
    and qp.speed_bounds to 1e-12 m/s."""
    B, M, dt = 40, 2, 0.025
    q, P, centres, vel, radii = states(B, M, seed=11)
    rng = np.random.default_rng(12)
    target = np.array([0.01, 0.01, 0.097])[:, None] + rng.uniform(-0.01, 0.01, (3, B))
    target_vel = rng.normal(0.0, 0.005, (3, B))
    full = lambda v: np.full(B, float(v))  # noqa: E731
    p_tip, J_tip = batch.point_and_jacobian(q, full(SD), full(TD))
    lam = SAFETY.damping * np.sqrt(np.sum(J_tip * J_tip, axis=(0, 1)) / 3.0)
    u_att, singular = batch_safe.dls_command(J_tip, -FIELD.c * (p_tip - target) + target_vel, lam)
    xi_c, dist_c, rho, _ = batch_safe.closest(
        q, full(SD), full(TD), centres, full(ROBOT.radius), radii, np.ones((M, B))
    )
    p_c, J_c = batch.point_and_jacobian(q, full(SD), full(TD), xi_c)
    du, singular_rep = batch_safe.repulsion(p_c, J_c, centres, dist_c, rho, full(FIELD.eta), full(FIELD.rho0), lam)
    assert not singular.any() and not singular_rep.any()
    vmax = full(ROBOT.speed_max)
    u_nom = batch_safe.speed_limited(u_att + du, vmax)
    lo, hi = batch_safe.speed_bounds(q, full(ROBOT.q_min), full(ROBOT.q_max), vmax, dt)
    limited = 0
    for b in range(B):
        Jb = kinematics.jacobian(q[:, b], 1.0, ROBOT.d)
        pb = kinematics.position(q[:, b], 1.0, ROBOT.d)
        lam_b = dls_lambda(Jb, SAFETY.damping)
        assert abs(lam[b] - lam_b) <= 1e-15
        closest = geometry.closest_points(q[:, b], centres[:, :, b].T, ROBOT.d)
        u_ref, _, _, _ = nominal_command(
            q[:, b],
            target[:, b],
            target_vel[:, b],
            obstacles_of(centres, vel, radii, b),
            ROBOT,
            FIELD,
            lam_b,
            Jb,
            pb,
            closest,
        )
        u_lim, scale = speed_limited(u_ref, ROBOT.speed_max)
        limited += scale < 1.0
        np.testing.assert_allclose(u_nom[:, b], u_lim, rtol=0.0, atol=1e-12)
        lo_b, hi_b = speed_bounds(q[:, b], ROBOT, dt)
        np.testing.assert_allclose(lo[:, b], lo_b, rtol=0.0, atol=1e-12)
        np.testing.assert_allclose(hi[:, b], hi_b, rtol=0.0, atol=1e-12)
    assert np.any(rho < FIELD.rho0)  # the repulsion was in play
    assert 0 < limited < B


def test_qp_and_its_shortcut_equal_solve_safety_qp():
    """qp_command solves solve_safety_qp's program (to 1e-12 m/s); and where
    nominal_is_safe holds, solve_safety_qp returns the nominal itself."""
    B, dt = 60, 0.025
    q, P, centres, vel, radii = states(B, 1, seed=21)
    rows, _ = batched_rows(q, P, centres, vel, radii, SAFETY, np.full(B, np.inf))
    full = lambda v: np.full(B, float(v))  # noqa: E731
    _, J_tip = batch.point_and_jacobian(q, full(SD), full(TD))
    rng = np.random.default_rng(22)
    u_nom = rng.uniform(-1.0, 1.0, (3, B)) * ROBOT.speed_max
    vmax = full(ROBOT.speed_max)
    lo, hi = batch_safe.speed_bounds(q, full(ROBOT.q_min), full(ROBOT.q_max), vmax, dt)
    safe = batch_safe.nominal_is_safe(rows, u_nom, lo, hi)
    u_qp, failed = batch_safe.qp_command(list(range(B)), rows, J_tip, u_nom, lo, hi, vmax)
    assert failed == []
    moved = 0
    for b in range(B):
        A_b, b_b = rows.of_run(b)
        u_ref, _ = solve_safety_qp(J_tip[:, :, b], u_nom[:, b], A_b, b_b, lo[:, b], hi[:, b], ROBOT.speed_max)
        np.testing.assert_allclose(u_qp[:, b], u_ref, rtol=0.0, atol=1e-12)
        inside = np.all(u_nom[:, b] >= lo[:, b]) and np.all(u_nom[:, b] <= hi[:, b])
        assert bool(safe[b]) == (inside and bool(np.all(A_b @ u_nom[:, b] >= b_b)))
        if safe[b]:
            np.testing.assert_allclose(u_ref, u_nom[:, b], rtol=0.0, atol=1e-12)
        moved += np.max(np.abs(u_ref - u_nom[:, b])) > 1e-6
    assert 0 < np.count_nonzero(safe) and moved > 0
    u_box, failed = batch_safe.qp_command([0, 1], None, J_tip, u_nom, lo, hi, vmax)
    for n in (0, 1):
        u_ref, _ = solve_safety_qp(J_tip[:, :, n], u_nom[:, n], np.zeros((0, 3)), np.zeros(0), lo[:, n], hi[:, n], 0.02)
        np.testing.assert_allclose(u_box[:, n], u_ref, rtol=0.0, atol=1e-12)


def test_safe_on_one_crossing_equals_simulation(monkeypatch):
    """One crossing, cut to the first seconds of the obstacle's approach (its
    start moved in): the batched safe planner's metrics are the simulation's,
    with the filter's QP in play on some ticks and the nominal passing it on others."""
    (sc,) = near_crossings(1, 5.0)
    qp_runs = []
    qp_command = batch_safe.qp_command

    def counted(runs, *args):
        qp_runs.extend(runs)
        return qp_command(runs, *args)

    monkeypatch.setattr(batch_safe, "qp_command", counted)
    got, refs = check_batch(sc, seeds=(0, 1))
    assert all(r["min_clearance_m"] < 0.02 for r in refs)
    assert 10 < len(qp_runs) < 2 * got[0]["steps"] - 10


def test_a_safe_run_does_not_depend_on_its_batch():
    """A safe run's metrics are the same bits alone and in a batch of runs of
    other crossings, lengths and dropout (finished runs dropped as it goes on)."""
    pool = near_crossings(3, 4.0)
    runs = [
        dataclasses.replace(
            pool[i % len(pool)],
            seed=i,
            duration=2.5 + 0.5 * i,
            sensor=dataclasses.replace(pool[0].sensor, dropout=0.2 * (i % 2)),
        )
        for i in range(5)
    ]
    together = batch.run_batch(runs)
    assert [g["steps"] for g in together] == [100 + 20 * i for i in range(5)]
    for g, sc in zip(together, runs, strict=True):
        (alone,) = batch.run_batch([sc])
        assert {k: v for k, v in g.items() if k not in TIMING_KEYS} == {
            k: v for k, v in alone.items() if k not in TIMING_KEYS
        }
    assert min(g["min_clearance_m"] for g in together) < 0.02


@pytest.mark.slow
def test_safe_on_feasible_crossings_equals_simulation():
    """Whole feasible random crossings: every run's metrics are continuum-sim run's."""
    pool = crossings.random_crossings(0, n=5, feasible_only=True)
    runs = [dataclasses.replace(sc, planner="safe", seed=i) for i, sc in enumerate(pool)]
    got = batch.run_batch(runs)
    from test_batch import assert_same_metrics, reference

    for g, sc in zip(got, runs, strict=True):
        assert_same_metrics(g, reference(sc))
    assert all(g["collisions"] == 0 for g in got)


@pytest.mark.slow
def test_safe_crossing_with_dropout_equals_simulation():
    (sc,) = crossings.random_crossings(1, n=1, feasible_only=True)
    sc = dataclasses.replace(sc, sensor=dataclasses.replace(sc.sensor, dropout=0.2))
    got, _ = check_batch(sc, seeds=(3, 4))
    assert all(g["dropout_steps"] > 0 for g in got)


@pytest.mark.slow
def test_safe_crossing_with_several_obstacles_equals_simulation():
    """A crossing with a second, static obstacle near its path and a third on waypoints."""
    (sc,) = crossings.random_crossings(2, n=1, feasible_only=True)
    extra = several_obstacles("safe", 1.0).obstacles[1:]
    sc = dataclasses.replace(
        sc, obstacles=sc.obstacles + extra + (ObstacleSpec(radius=0.004, position=(0.0, -0.03, 0.06)),)
    )
    check_batch(sc, seeds=(5, 6))


def test_qp_command_reports_the_runs_it_cannot_solve():
    """A run whose program is not usable (a non-finite objective) is reported
    for plan_safe's fallback, the others solved."""
    B = 3
    q = np.full((3, B), 0.1) + np.array([0.0, 0.002, -0.001])[:, None]
    full = lambda v: np.full(B, float(v))  # noqa: E731
    _, J_tip = batch.point_and_jacobian(q, full(SD), full(TD))
    J_tip[0, 0, 1] = np.nan
    u_nom = np.full((3, B), 0.05)  # outside the speed bounds: a QP is needed
    lo, hi = batch_safe.speed_bounds(q, full(ROBOT.q_min), full(ROBOT.q_max), full(ROBOT.speed_max), 0.025)
    u, failed = batch_safe.qp_command([0, 1, 2], None, J_tip, u_nom, lo, hi, full(ROBOT.speed_max))
    assert failed == [1]
    assert np.all(np.isfinite(u)) and np.all(u[:, [0, 2]] <= hi[:, [0, 2]] + 1e-15)


def test_safe_without_obstacles_equals_simulation():
    """No obstacle: the nominal, or the QP of the speed and length bounds alone."""
    got, _ = check_batch(variant("circle", "safe", 3.0, dropout=0.1), seeds=(0, 1))
    assert all(g["dropout_steps"] > 0 for g in got)
