"""The EKF on N segments: state 3N, M trackers (measurement 3M), against
typed-in references, consistency for two segments, and every bad input."""

import numpy as np
import pytest
from scipy.stats import chi2

from continuum import kinematics as K
from continuum.estimation import MIN_UPDATES, NIS_GATE, TendonEKF

D = 0.0134
DT = 0.025
Q2 = np.array([0.05, 0.05, 0.05, 0.05, 0.05, 0.05])  # two straight 50 mm segments
ENDS = (1.0, 2.0)


def stacked(q, sensors, d=D):
    """h(q) and H(q) built one tracker at a time (the single-point calls), stacked."""
    h = np.concatenate([K.position(q, xi, d) for xi in sensors])
    H = np.vstack([K.jacobian(q, xi, d) for xi in sensors])
    return h, H


def eq22_reference(x, P, u, y, Q, R, sensors, dt=DT, d=D):
    """Eq. (22) typed in with the stacked measurement: predict with A = I,
    update linearised at the prediction."""
    x_pred = x + dt * u
    P_pred = P + Q
    h, C = stacked(x_pred, sensors, d)
    S = C @ P_pred @ C.T + R
    Kg = P_pred @ C.T @ np.linalg.inv(S)
    return x_pred + Kg @ (y - h), (np.eye(x.size) - Kg @ C) @ P_pred


def bent(seed=0):
    """A bent two-segment configuration near Q2."""
    return Q2 + np.random.default_rng(seed).uniform(-0.004, 0.004, 6)


def test_sizes_follow_x0_and_sensors():
    ekf = TendonEKF(Q2, 1e-6, 1e-10, 1e-8, DT, D)
    assert ekf.n_segments == 2 and ekf.sensors == ENDS  # default: every segment's end
    assert ekf.x.shape == (6,) and ekf.P.shape == (6, 6) and ekf.Q.shape == (6, 6) and ekf.R.shape == (6, 6)
    three = TendonEKF(np.full(9, 0.04), 1e-6, 1e-10, 1e-8, DT, [0.014, 0.012, 0.01], sensors=[3.0, 1.5])
    assert three.n_segments == 3 and three.sensors == (3.0, 1.5) and three.R.shape == (6, 6)
    one = TendonEKF([0.1, 0.1, 0.1], 1e-6, 1e-10, 1e-8, DT, D)
    assert one.n_segments == 1 and one.sensors == (1.0,) and one.R.shape == (3, 3)


def test_one_tick_equals_eq_22_with_stacked_trackers():
    rng = np.random.default_rng(0)
    x0 = bent(1)
    P0 = np.diag(rng.uniform(1e-7, 2e-6, 6))
    Q, R = 1e-10 * np.eye(6), np.diag([1e-8, 2e-8, 1e-8, 3e-8, 1e-8, 2e-8])
    ekf = TendonEKF(x0, P0, Q, R, DT, D)
    x_ref, P_ref = x0.copy(), P0.copy()
    q_true = bent(2)
    for _ in range(5):
        u = rng.normal(0, 0.003, 6)
        y = stacked(q_true, ENDS)[0] + rng.normal(0, 1e-4, 6)
        ekf.step(u, y)
        x_ref, P_ref = eq22_reference(x_ref, P_ref, u, y, Q, R, ENDS)
        q_true = q_true + DT * u
    np.testing.assert_allclose(ekf.x, x_ref, rtol=0, atol=1e-13)
    np.testing.assert_allclose(ekf.P, P_ref, rtol=1e-6, atol=1e-20)


def test_innovation_and_nis_use_the_stacked_measurement():
    sensors = (2.0, 0.5, 1.0)
    ekf = TendonEKF(bent(3), 1e-6, 1e-10, 1e-8, DT, D, sensors=sensors)
    y = stacked(bent(4), sensors)[0]
    h, C = stacked(ekf.x, sensors)
    S = C @ (ekf.P + 1e-10 * np.eye(6)) @ C.T + 1e-8 * np.eye(9)
    ekf.step(np.zeros(6), y)
    np.testing.assert_allclose(ekf.innovation, y - h, atol=1e-15)
    assert ekf.nis == pytest.approx((y - h) @ np.linalg.solve(S, y - h), rel=1e-9)


def test_sensor_order_is_the_order_of_z():
    """Swapping the trackers and the halves of z (and R's blocks) is the same filter."""
    R = np.diag([1e-8, 1e-8, 1e-8, 4e-8, 4e-8, 4e-8])
    swap = np.r_[3:6, 0:3]
    a = TendonEKF(bent(5), 1e-6, 1e-10, R, DT, D, sensors=(1.0, 2.0))
    b = TendonEKF(bent(5), 1e-6, 1e-10, R[np.ix_(swap, swap)], DT, D, sensors=(2.0, 1.0))
    z = stacked(bent(6), ENDS)[0]
    a.step(np.zeros(6), z)
    b.step(np.zeros(6), z[swap])
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-15)
    np.testing.assert_allclose(a.P, b.P, rtol=1e-9, atol=1e-22)


def test_iterated_update_is_gauss_newton_on_two_segments():
    """iterations > 1: the IEKF fixed point x = x_pred + K(x)(y - h(x) - C(x)(x_pred - x)) with the stacked h, C."""
    x0 = bent(7)
    P0, Q, R = 1e-5 * np.eye(6), 1e-10 * np.eye(6), 1e-8 * np.eye(6)
    q_true = bent(8)
    y = stacked(q_true, ENDS)[0]
    ekf = TendonEKF(x0, P0, Q, R, DT, D, iterations=30, tol=1e-13)
    ekf.step(np.zeros(6), y)
    x = ekf.x
    Pp = P0 + Q
    h, C = stacked(x, ENDS)
    Kg = Pp @ C.T @ np.linalg.inv(C @ Pp @ C.T + R)
    np.testing.assert_allclose(x, x0 + Kg @ (y - h - C @ (x0 - x)), atol=1e-12)
    np.testing.assert_allclose(ekf.P, (np.eye(6) - Kg @ C) @ Pp, rtol=1e-6, atol=1e-22)
    single = TendonEKF(x0, P0, Q, R, DT, D, iterations=1)
    single.step(np.zeros(6), y)
    assert np.abs(x - q_true).max() < 0.5 * np.abs(single.x - q_true).max()
    assert ekf.nis == pytest.approx(single.nis, rel=1e-12)


def test_dropout_tick_only_predicts_every_tendon():
    ekf = TendonEKF(Q2, 1e-6, 1e-10, 1e-8, DT, D)
    P_before = ekf.P
    u = np.array([0.01, 0.0, -0.01, 0.002, -0.004, 0.0])
    ekf.step(u, None)
    np.testing.assert_allclose(ekf.x, Q2 + DT * u, atol=1e-15)
    np.testing.assert_allclose(ekf.P, P_before + 1e-10 * np.eye(6), atol=1e-20)
    assert ekf.nis is None and ekf.innovation is None and ekf.updates == 0


def test_points_their_covariance_and_the_tip_sigma():
    P0 = np.diag([1e-6, 2e-6, 3e-6, 1e-6, 4e-6, 2e-6])
    ekf = TendonEKF(bent(9), P0, 1e-10, 1e-8, DT, [0.014, 0.012])
    d = (0.014, 0.012)
    np.testing.assert_allclose(ekf.point(), K.position(ekf.x, 2.0, d))  # default: the tip xi = N
    np.testing.assert_allclose(ekf.point(1.5), K.position(ekf.x, 1.5, d))
    J = K.jacobian(ekf.x, 1.5, d)
    np.testing.assert_allclose(ekf.point_covariance(1.5), J @ P0 @ J.T)
    Jt = K.jacobian(ekf.x, 2.0, d)
    assert ekf.tip_sigma() == pytest.approx(np.sqrt(np.linalg.eigvalsh(Jt @ P0 @ Jt.T).max()), rel=1e-12)
    assert ekf.point_covariance([0.5, 2.0]).shape == (2, 3, 3)


def test_nees_is_the_error_over_p():
    P0 = np.diag([1e-6, 2e-6, 3e-6, 1e-6, 4e-6, 2e-6])
    ekf = TendonEKF(Q2, P0, 1e-10, 1e-8, DT, D)
    err = np.array([1e-3, -1e-3, 0.0, 2e-3, 0.0, -1e-3])
    assert ekf.nees(Q2 + err) == pytest.approx(np.sum(err**2 / np.diag(P0)), rel=1e-12)
    with pytest.raises(ValueError, match="q_true must have 6 finite entries"):
        ekf.nees(np.zeros(3))


def test_observability_rank_of_the_trackers():
    assert TendonEKF(bent(0), 1e-6, 1e-10, 1e-8, DT, D).observability_rank() == 6
    assert TendonEKF(bent(0), 1e-6, 1e-10, 1e-8, DT, D, sensors=[2.0]).observability_rank() == 3
    assert TendonEKF(Q2, 1e-6, 1e-10, 1e-8, DT, D, sensors=[2.0]).observability_rank() == 3  # straight too
    assert TendonEKF(np.full(9, 0.04), 1e-6, 1e-10, 1e-8, DT, D).observability_rank() == 9
    assert TendonEKF([0.1, 0.1, 0.1], 1e-6, 1e-10, 1e-8, DT, D).observability_rank() == 3


def test_tip_only_tracker_on_two_segments_runs_and_finds_the_tip():
    """Rank 3 of 6: the split of the bend between the segments is not
    observable, but the filter stays finite and the tip estimate converges."""
    rng = np.random.default_rng(11)
    q_true = bent(12)
    ekf = TendonEKF(Q2, 1e-5, 1e-10, 1e-8, DT, D, iterations=5, sensors=[2.0])
    assert ekf.observability_rank() == 3
    for _ in range(40):
        ekf.step(np.zeros(6), K.position(q_true, 2.0, D) + rng.normal(0, 1e-4, 3))
        assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))
    assert ekf.rejected_updates == 0 and ekf.updates == 40
    assert np.linalg.norm(ekf.point() - K.position(q_true, 2.0, D)) < 1e-4
    # what cannot be seen is not learned: P keeps a large share of its prior in some direction
    assert np.linalg.eigvalsh(ekf.P).max() > 0.1 * 1e-5


def test_convergence_gate_on_two_segments():
    q = bent(13)
    ekf = TendonEKF(q, 1e-6, 1e-10, 1e-8, DT, D)
    z_true = stacked(q, ENDS)[0]
    rng = np.random.default_rng(14)
    for k in range(MIN_UPDATES):
        assert not ekf.convergence(sigma_gate=1.0).converged, k
        ekf.step(np.zeros(6), z_true + 1e-4 * rng.standard_normal(6))
    gate = ekf.convergence(sigma_gate=1.0)
    assert gate.windowed_nis < NIS_GATE and gate.converged and gate.tip_sigma == pytest.approx(ekf.tip_sigma())
    tight = TendonEKF(q, 1e-12, 1e-14, 1e-14, DT, D)
    for _ in range(MIN_UPDATES):
        tight.step(np.zeros(6), z_true + 1e-3 * rng.standard_normal(6))
    gate = tight.convergence(sigma_gate=1.0)
    assert gate.windowed_nis > NIS_GATE and not gate.converged


@pytest.mark.parametrize("P0, R", [(1e300, 1e-8), (1e-4, 1e-300), (1e-300, 1e-300)])
def test_absurd_covariances_never_put_nan_in_the_state(P0, R):
    ekf = TendonEKF(Q2, P0, 1e-10, R, DT, D, iterations=5)
    for _ in range(5):
        ekf.step(np.full(6, 0.001), stacked(bent(15), ENDS)[0])
        assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))


def test_an_overflowing_update_is_counted_and_skipped():
    ekf = TendonEKF(Q2, 1e308, 1e-10, 1e-8, DT, D)  # C P C^T overflows
    ekf.step(np.zeros(6), stacked(bent(16), ENDS)[0])
    assert ekf.rejected_updates == 1 and ekf.updates == 0 and ekf.nis is None
    np.testing.assert_array_equal(ekf.x, Q2)  # the prediction is kept


# ---- consistency: NEES/NIS against the chi-square band ---------------------------


def chi2_band(runs, dof, p=0.95):
    """Bar-Shalom: the band of a mean over ``runs`` runs of a chi2(dof) statistic."""
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * runs)
    return lo / runs, hi / runs


SIGMA = 1e-4  # tracker noise std, m
PROCESS = 1e-5  # process noise std per tick, m
P0_TRUE = 1e-6  # the initial error's covariance, m^2 (1 mm per tendon)


def truth_speeds(t):
    """A slow, smooth motion of the six tendons (at most 3 mm from the start, 3 mm/s)."""
    phase = np.arange(6) * 2.0 * np.pi / 6.0
    return 0.003 * np.cos(t + phase)


def mean_nees_nis_two_segments(times, runs, R_filter=SIGMA**2):
    """Monte-Carlo means over ``runs`` seeds of NEES and NIS at each time in
    ``times`` for two segments tracked at both ends: truth q_{k+1} = q_k + dt u_k
    + N(0, PROCESS^2 I), z = kinematics.position at the sensors + N(0, SIGMA^2 I),
    x0 ~ N(q0, P0_TRUE I); the filter knows Q, P0 and is given ``R_filter``."""
    steps = int(round(max(times) / DT))
    at = {int(round(tm / DT)): j for j, tm in enumerate(times)}
    nees = np.zeros((runs, len(times)))
    nis = np.zeros((runs, len(times)))
    for seed in range(runs):
        rng = np.random.default_rng(1000 + seed)
        q = Q2.copy()
        ekf = TendonEKF(q + rng.normal(0, np.sqrt(P0_TRUE), 6), P0_TRUE, PROCESS**2, R_filter, DT, D, iterations=5)
        for k in range(1, steps + 1):
            u = truth_speeds((k - 1) * DT)
            q = q + DT * u + rng.normal(0, PROCESS, 6)
            z = K.position(q, np.array(ENDS), D).ravel() + rng.normal(0, SIGMA, 6)
            ekf.step(u, z)
            if k in at:
                nees[seed, at[k]] = ekf.nees(q)
                nis[seed, at[k]] = ekf.nis
    return nees.mean(axis=0), nis.mean(axis=0)


TIMES = [0.05, 0.5, 1.0, 2.0]
RUNS = 25


@pytest.mark.slow
def test_two_segment_filter_is_consistent_with_matched_noise():
    lo, hi = chi2_band(RUNS, dof=6)
    nees, nis = mean_nees_nis_two_segments(TIMES, RUNS)
    assert np.all((nees > lo) & (nees < hi)), (nees, (lo, hi))
    assert np.all((nis > lo) & (nis < hi)), (nis, (lo, hi))


@pytest.mark.slow
def test_same_check_flags_a_two_segment_filter_whose_r_is_100x_too_small():
    lo, hi = chi2_band(RUNS, dof=6)
    nees, nis = mean_nees_nis_two_segments(TIMES[1:], RUNS, R_filter=SIGMA**2 / 100)
    assert np.all(nees > hi), (nees, hi)
    assert np.all(nis > hi), (nis, hi)


# ---- bad inputs --------------------------------------------------------------------


def make(**changes):
    args = dict(x0=Q2, P0=1e-6, Q=1e-10, R=1e-8, dt=DT, d=D)
    args.update(changes)
    return TendonEKF(**args)


@pytest.mark.parametrize(
    "changes, match",
    [
        (dict(x0=np.zeros(4)), r"x0 must be 3N tendon lengths .*got shape \(4,\)"),
        (dict(x0=np.full(27, 0.05)), r"x0 must be 3N tendon lengths \(three per segment, N = 1..8"),
        (dict(x0=np.zeros((2, 3))), r"x0 must be 3N .*got shape \(2, 3\)"),
        (dict(x0=[0.05, 0.05, np.nan, 0.05, 0.05, 0.05]), "x0 must be finite"),
        (dict(P0=1e-6 * np.eye(3)), r"P0 must be a scalar or a 6x6 matrix \(3 per segment, 2 segments\); got shape"),
        (dict(Q=np.ones(6)), r"Q must be a scalar or a 6x6 matrix .*got shape \(6,\)"),
        (dict(R=1e-8 * np.eye(3)), r"R must be a scalar or a 6x6 matrix \(3 per tracked point, 2 points\)"),
        (dict(R=1e-8 * np.eye(6), sensors=[2.0]), r"R must be a scalar or a 3x3 matrix \(3 per tracked point, 1 point"),
        (dict(Q=np.diag([1.0, 1, 1, 1, 1, 0])), "Q must be positive definite"),
        (dict(P0=np.triu(np.ones((6, 6)))), "P0 must be symmetric"),
        (dict(R=-1e-8), "R must be positive definite"),
        (dict(R=np.nan), "R must be finite"),
        (dict(sensors=[1.0, 2.5]), r"sensors must lie in \[0, 2\]"),
        (dict(sensors=[-0.1]), r"sensors must lie in \[0, 2\]"),
        (dict(sensors=[np.nan]), r"sensors must lie in \[0, 2\]"),
        (dict(sensors=[]), "sensors must be a non-empty sequence"),
        (dict(sensors=[[1.0, 2.0]]), "sensors must be a non-empty sequence"),
        (dict(sensors=["tip"]), "sensors must be a sequence of backbone parameters"),
        (dict(d=[0.01, 0.01, 0.01]), r"d must be one float or one per segment \(2\)"),
        (dict(d=[0.01, -0.01]), "d .* must be finite positive"),
        (dict(d=np.nan), "d .* must be a finite positive"),
    ],
)
def test_bad_construction_is_named(changes, match):
    with pytest.raises(ValueError, match=match):
        make(**changes)


def test_bad_live_covariance_is_named_and_changes_nothing():
    ekf = make(sensors=[2.0])
    Q, R = ekf.Q, ekf.R
    with pytest.raises(ValueError, match=r"Q must be a scalar or a 6x6 matrix"):
        ekf.Q = 1e-10 * np.eye(3)
    with pytest.raises(ValueError, match=r"R must be a scalar or a 3x3 matrix"):
        ekf.R = 1e-8 * np.eye(6)
    with pytest.raises(ValueError, match="R must be positive definite"):
        ekf.R = np.diag([1e-8, 0.0, 1e-8])
    np.testing.assert_array_equal(ekf.Q, Q)
    np.testing.assert_array_equal(ekf.R, R)
    ekf.Q = 2e-10  # a good one is taken
    np.testing.assert_array_equal(ekf.Q, 2e-10 * np.eye(6))


@pytest.mark.parametrize(
    "u, z, match",
    [
        (np.zeros(6), np.zeros(3), r"z must be the 6 coordinates of the position of the points at xi = \(1.0, 2.0\)"),
        (np.zeros(6), np.zeros(9), r"z must be the 6 coordinates .*got \(9,\)"),
        (np.zeros(6), [0, 0, 0.1, 0, np.nan, 0.1], r"z must be a finite position of the points at xi"),
        (np.zeros(6), [0, 0, 0.1, 0, np.inf, 0.1], r"z must be a finite"),
        (np.zeros(3), None, r"u must be 6 tendon speeds \(3 per segment\)"),
        ([0, 0, 0, np.nan, 0, 0], None, "u must be finite"),
    ],
)
def test_bad_step_is_named_and_changes_nothing(u, z, match):
    ekf = make()
    ekf.step(np.zeros(6), stacked(Q2, ENDS)[0])
    before = (ekf.x, ekf.P, ekf.nis, ekf.updates, ekf.rejected_updates, ekf.windowed_nis())
    with pytest.raises(ValueError, match=match):
        ekf.step(u, z)
    after = (ekf.x, ekf.P, ekf.nis, ekf.updates, ekf.rejected_updates, ekf.windowed_nis())
    np.testing.assert_array_equal(after[0], before[0])
    np.testing.assert_array_equal(after[1], before[1])
    assert after[2:] == before[2:]


def test_tip_only_z_error_names_the_tip():
    with pytest.raises(ValueError, match=r"z must be the 3 coordinates of the tip position"):
        make(R=1e-8, sensors=[2.0]).step(np.zeros(6), np.zeros(6))
