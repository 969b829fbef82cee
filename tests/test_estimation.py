"""The EKF: eq. (22) step by step, convergence in zero-input, NEES/NIS consistency."""

import dataclasses

import numpy as np
import pytest
from scipy.stats import chi2

from continuum import kinematics as K
from continuum.estimation import MIN_UPDATES, NIS_GATE, TendonEKF, as_covariance
from continuum.params import EstimatorParams, RobotParams, Scenario, SensorParams
from continuum.simulation import Simulation

D = 0.0134
DT = 0.025


def eq22_reference(x, P, u, y, Q, R, dt=DT):
    """Eq. (22) typed in: predict with A = I, update linearised at the prediction."""
    x_pred = x + dt * u
    P_pred = P + Q
    C = K.jacobian(x_pred, 1.0, D)
    S = C @ P_pred @ C.T + R
    Kg = P_pred @ C.T @ np.linalg.inv(S)
    x_new = x_pred + Kg @ (y - K.position(x_pred, 1.0, D))
    P_new = (np.eye(3) - Kg @ C) @ P_pred
    return x_new, P_new


def test_one_tick_equals_eq_22():
    rng = np.random.default_rng(0)
    x0 = np.array([0.098, 0.103, 0.1])
    P0 = np.diag([1e-6, 2e-6, 1.5e-6])
    Q, R = 1e-10 * np.eye(3), 1e-8 * np.eye(3)
    ekf = TendonEKF(x0, P0, Q, R, DT, D)
    x_ref, P_ref = x0.copy(), P0.copy()
    q_true = np.array([0.1, 0.1, 0.1])
    for _ in range(5):
        u = rng.normal(0, 0.005, 3)
        y = K.position(q_true, 1.0, D) + rng.normal(0, 1e-4, 3)
        ekf.step(u, y)
        x_ref, P_ref = eq22_reference(x_ref, P_ref, u, y, Q, R)
        q_true = q_true + DT * u
    np.testing.assert_allclose(ekf.x, x_ref, rtol=0, atol=1e-13)
    # filterpy uses the Joseph form: equal to (I - KC)P up to round-off
    np.testing.assert_allclose(ekf.P, P_ref, rtol=1e-6, atol=1e-20)


# x, diag(P) and the NIS after six ticks (the third a dropout) of the single-segment
# filter as it was before N segments, recorded as hex floats
GOLDEN_ONE_SEGMENT = {
    1: (
        ["0x1.9814e6f0db602p-4", "0x1.9922585975069p-4", "0x1.987662d828715p-4"],
        ["0x1.359232e52e935p-29", "0x1.375bf480ba92ep-29", "0x1.366510885283dp-29"],
        "0x1.5c0f9bba3431ap+3",
    ),
    5: (
        ["0x1.99548745b764dp-4", "0x1.9a5924ff3bea4p-4", "0x1.99b21e5c57424p-4"],
        ["0x1.35b61bff0c60bp-29", "0x1.35cfebdee45dfp-29", "0x1.35ca2cced77dap-29"],
        "0x1.8f88a784b9a67p+1",
    ),
}


@pytest.mark.parametrize("iterations", [1, 5])
def test_one_segment_matches_its_golden_values(iterations):
    rng = np.random.default_rng(42)
    ekf = TendonEKF([0.097, 0.104, 0.1], np.diag([4e-6, 1e-6, 2e-6]), 1e-10, 1e-8, DT, D, iterations=iterations)
    q = np.array([0.1, 0.1, 0.1])
    for k in range(6):
        u = rng.normal(0, 0.004, 3)
        q = q + DT * u
        z = None if k == 2 else K.position(q, 1.0, D) + rng.normal(0, 1e-4, 3)
        ekf.step(u, z)
    x, p_diag, nis = GOLDEN_ONE_SEGMENT[iterations]
    np.testing.assert_allclose(ekf.x, [float.fromhex(v) for v in x], rtol=1e-13, atol=0)
    np.testing.assert_allclose(np.diag(ekf.P), [float.fromhex(v) for v in p_diag], rtol=1e-10, atol=0)
    assert ekf.nis == pytest.approx(float.fromhex(nis), rel=1e-10)
    assert (ekf.n_segments, ekf.sensors, ekf.updates) == (1, (1.0,), 5)


def test_iterated_update_is_gauss_newton_on_the_map_problem():
    """iterations > 1: the result x satisfies the IEKF fixed point
    x = x_pred + K(x) (y - g(x) - C(x) (x_pred - x)), checked independently."""
    x0 = np.array([0.092, 0.108, 0.1])
    P0, Q, R = 1e-4 * np.eye(3), 1e-10 * np.eye(3), 1e-8 * np.eye(3)
    q_true = np.array([0.1, 0.1, 0.1])
    y = K.position(q_true, 1.0, D)
    ekf = TendonEKF(x0, P0, Q, R, DT, D, iterations=20, tol=1e-13)
    ekf.step(np.zeros(3), y)
    x = ekf.x
    Pp = P0 + Q
    C = K.jacobian(x, 1.0, D)
    Kg = Pp @ C.T @ np.linalg.inv(C @ Pp @ C.T + R)
    np.testing.assert_allclose(x, x0 + Kg @ (y - K.position(x, 1.0, D) - C @ (x0 - x)), atol=1e-12)
    np.testing.assert_allclose(ekf.P, (np.eye(3) - Kg @ C) @ Pp, rtol=1e-6, atol=1e-22)
    # a single pass (eq. 22) leaves far more error from this 11 mm prior
    single = TendonEKF(x0, P0, Q, R, DT, D, iterations=1)
    single.step(np.zeros(3), y)
    assert np.abs(x - q_true).max() < 0.2 * np.abs(single.x - q_true).max()
    # NIS is reported against the prediction in both cases
    assert ekf.nis == pytest.approx(single.nis, rel=1e-12)


def test_dropout_tick_only_predicts():
    ekf = TendonEKF([0.1, 0.1, 0.1], 1e-6, 1e-10, 1e-8, DT, D)
    P_before = ekf.P
    ekf.step([0.01, 0.0, -0.01], None)
    np.testing.assert_allclose(ekf.x, [0.1 + DT * 0.01, 0.1, 0.1 - DT * 0.01], atol=1e-15)
    np.testing.assert_allclose(ekf.P, P_before + 1e-10 * np.eye(3), atol=1e-20)
    assert ekf.nis is None and ekf.innovation is None


def test_nis_is_innovation_over_its_covariance():
    ekf = TendonEKF([0.101, 0.099, 0.1], 1e-6, 1e-10, 1e-8, DT, D)
    y = np.array([0.001, 0.0005, 0.0995])
    x_pred = ekf.x
    C = K.jacobian(x_pred, 1.0, D)
    S = C @ (ekf.P + 1e-10 * np.eye(3)) @ C.T + 1e-8 * np.eye(3)
    nu = y - K.position(x_pred, 1.0, D)
    ekf.step(np.zeros(3), y)
    np.testing.assert_allclose(ekf.innovation, nu, atol=1e-15)
    assert ekf.nis == pytest.approx(nu @ np.linalg.solve(S, nu), rel=1e-9)


def test_point_and_its_covariance():
    ekf = TendonEKF([0.095, 0.1, 0.104], np.diag([1e-6, 2e-6, 3e-6]), 1e-10, 1e-8, DT, D)
    np.testing.assert_allclose(ekf.point(0.5), K.position(ekf.x, 0.5, D))
    J = K.jacobian(ekf.x, 0.5, D)
    np.testing.assert_allclose(ekf.point_covariance(0.5), J @ ekf.P @ J.T)


@pytest.mark.parametrize(
    "value, match",
    [
        (-1e-8, "positive definite"),
        (np.ones((2, 2)), r"shape \(2, 2\)"),
        ([[1, 2, 0], [0, 1, 0], [0, 0, 1]], "symmetric"),
        (np.nan, "finite"),
        (np.diag([1.0, 1.0, 0.0]), "positive definite"),
    ],
)
def test_bad_covariances_are_named(value, match):
    with pytest.raises(ValueError, match="R must be .*" + match if match != "finite" else "R must be finite"):
        as_covariance(value, "R")


def test_bad_measurement_or_input_is_rejected_and_state_unchanged():
    ekf = TendonEKF([0.1, 0.1, 0.1], 1e-6, 1e-10, 1e-8, DT, D)
    x, P = ekf.x, ekf.P
    with pytest.raises(ValueError, match="z must be a finite"):
        ekf.step(np.zeros(3), [0.0, np.nan, 0.1])
    with pytest.raises(ValueError, match="u must be finite"):
        ekf.step([np.inf, 0, 0], None)
    # both are checked before the predict: neither left anything behind
    assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))
    np.testing.assert_array_equal(ekf.x, x)
    np.testing.assert_array_equal(ekf.P, P)
    assert (ekf.updates, ekf.nis) == (0, None)


def test_convergence_gate_follows_its_definition():
    q = np.array([0.1, 0.1, 0.1])
    P0 = np.diag([4e-6, 1e-6, 2.5e-7])
    ekf = TendonEKF(q, P0, 1e-10, 1e-8, DT, D)
    J = K.jacobian(q, 1.0, D)
    sigma_ref = np.sqrt(np.max(np.linalg.eigvalsh(J @ P0 @ J.T)))
    gate = ekf.convergence(sigma_gate=1.0)
    assert gate.tip_sigma == pytest.approx(sigma_ref, rel=1e-12)
    assert (gate.windowed_nis, gate.converged) == (None, False)  # no measurement yet
    tip = K.position(q, 1.0, D)
    rng = np.random.default_rng(3)
    for k in range(MIN_UPDATES):
        assert not ekf.convergence(sigma_gate=1.0).converged, k  # fewer than MIN_UPDATES updates
        ekf.step(np.zeros(3), tip + 1e-4 * rng.standard_normal(3))
    gate = ekf.convergence(sigma_gate=1.0)
    assert ekf.updates == MIN_UPDATES and gate.windowed_nis < NIS_GATE and gate.converged
    assert not ekf.convergence(sigma_gate=0.5 * gate.tip_sigma).converged
    # a filter whose R is far too small for the data fails the NIS part
    tight = TendonEKF(q, 1e-12, 1e-14, 1e-14, DT, D)
    for _ in range(MIN_UPDATES):
        tight.step(np.zeros(3), tip + 1e-3 * rng.standard_normal(3))
    gate = tight.convergence(sigma_gate=1.0)
    assert gate.windowed_nis > NIS_GATE and not gate.converged


# ---- closed loop ----------------------------------------------------------------------


def zero_input(seed=0, **estimator):
    return Scenario(
        name="zero-input",
        duration=5.0,
        planner="none",
        seed=seed,
        estimator=dataclasses.replace(EstimatorParams(), **estimator),
    )


def settle_time(t, err, tol):
    """First time after which err stays <= tol (None if never)."""
    bad = np.nonzero(err > tol)[0]
    if bad.size == 0:
        return float(t[0])
    if bad[-1] == len(t) - 1:
        return None
    return float(t[bad[-1] + 1])


def zero_input_settle_times(seeds, **estimator):
    tip_settle, state_settle = [], []
    for seed in seeds:
        ticks = Simulation(zero_input(seed, **estimator)).run()
        t = np.array([k.t for k in ticks])
        tip_err = np.array([np.linalg.norm(k.tip_est - k.tip_true) for k in ticks])
        state_err = np.array([np.max(np.abs(k.q_est - k.q_true)) for k in ticks])
        tip_settle.append(settle_time(t, tip_err, 1e-3))
        state_settle.append(settle_time(t, state_err, 5e-4))
    assert all(s is not None for s in tip_settle + state_settle)
    return np.array(tip_settle), np.array(state_settle)


@pytest.mark.slow
def test_zero_input_settles_around_one_second():
    """Fig. 5: the paper reports the state and tip estimates reach the truth
    'around t = 1 s' from a random initial estimate (x0 ~ N(q0, P0 = 1e-4 I)).
    The paper's filter (eq. 22 single pass, Table I's R) does that here; the
    default iterated filter with R = sigma^2 settles within the first ticks."""
    tip, state = zero_input_settle_times(range(10), iterations=1, R=2.5e-7)
    assert np.median(tip) <= 1.0 and tip.max() <= 2.0, tip
    assert np.median(state) <= 1.5 and state.max() <= 3.0, state
    assert np.median(tip) >= 0.1  # it does take a while: not settled at the first update
    tip, state = zero_input_settle_times(range(10))
    assert tip.max() <= 0.1 and state.max() <= 0.1, (tip, state)


def mean_nees_nis_at(times, runs, **scenario_changes):
    """Monte-Carlo means over ``runs`` seeds of NEES and NIS at each time in ``times``."""
    nees = np.zeros((runs, len(times)))
    nis = np.zeros((runs, len(times)))
    for seed in range(runs):
        sc = dataclasses.replace(zero_input(seed), **scenario_changes)
        sim = Simulation(sc)
        ticks = sim.run(steps=int(round(max(times) / sc.dt)) + 1)
        for j, tm in enumerate(times):
            k = ticks[int(round(tm / sc.dt))]
            nees[seed, j] = k.nees
            nis[seed, j] = k.nis
    return nees.mean(axis=0), nis.mean(axis=0)


def chi2_band(runs, dof=3, p=0.95):
    """Bar-Shalom: the band of a mean over N runs of a chi2(dof) statistic."""
    lo, hi = chi2.ppf([(1 - p) / 2, (1 + p) / 2], dof * runs)
    return lo / runs, hi / runs


def test_chi2_band_matches_guide():
    np.testing.assert_allclose(chi2_band(25), (2.118, 4.034), atol=2e-3)
    np.testing.assert_allclose(chi2_band(50), (2.360, 3.716), atol=2e-3)


MATCHED = dict(
    robot=RobotParams(process_sigma=1e-5),  # Q = 1e-10 = process_sigma^2
    sensor=SensorParams(sigma=1e-4),  # R = 1e-8 = sigma^2
)


@pytest.mark.slow
def test_filter_is_consistent_when_q_and_r_match_the_noise():
    """The default (iterated) filter: mean NEES and NIS over 50 runs inside the
    95 % band at every checked time, from the first ticks on."""
    runs = 50
    times = [0.05, 0.5, 2.0, 4.0]
    lo, hi = chi2_band(runs)
    nees, nis = mean_nees_nis_at(times, runs, **MATCHED)
    assert np.all((nees > lo) & (nees < hi)), (nees, (lo, hi))
    assert np.all((nis > lo) & (nis < hi)), (nis, (lo, hi))


@pytest.mark.slow
def test_single_pass_eq_22_is_overconfident_in_the_transient_only():
    """Eq. (22) as printed (iterations = 1): the first update from a 10 mm
    prior against a 0.1 mm sensor is one large linearised step that leaves
    ~1 mm of error while P shrinks to ~0.1 mm, so the mean NEES is far above
    the band at 0.5 s; from about 2 s on it is inside."""
    runs = 50
    times = [0.5, 2.0, 3.0, 4.0]
    lo, hi = chi2_band(runs)
    nees, nis = mean_nees_nis_at(times, runs, estimator=EstimatorParams(iterations=1), **MATCHED)
    assert nees[0] > 10 * hi, nees
    assert np.all((nees[1:] > lo) & (nees[1:] < hi)), (nees, (lo, hi))
    assert np.all((nis[1:] > lo) & (nis[1:] < hi)), (nis, (lo, hi))


@pytest.mark.slow
def test_same_check_flags_a_filter_whose_r_is_100x_too_small():
    runs = 50
    times = [2.0, 3.0, 4.0]
    lo, hi = chi2_band(runs)
    est = EstimatorParams(R=1e-10)
    nees, nis = mean_nees_nis_at(times, runs, estimator=est, **MATCHED)
    assert np.all(nees > hi), nees
    assert np.all(nis > hi), nis


def test_paper_r_with_paper_noise_gives_small_nis():
    """Table I's R = 2.5e-7 against sigma = 1e-4 (variance 1e-8): mean NIS near
    3 * 1e-8 / 2.5e-7 = 0.12 rather than 3."""
    ticks = Simulation(zero_input(1, R=2.5e-7)).run()
    nis = np.array([k.nis for k in ticks[80:]])
    assert 0.06 < nis.mean() < 0.25


@pytest.mark.parametrize("P0, R", [(1e300, 1e-8), (1e-4, 1e-300), (1e-300, 1e-300)])
def test_absurd_covariances_never_put_nan_in_the_state(P0, R):
    ekf = TendonEKF([0.1, 0.1, 0.1], P0, 1e-10, R, DT, D, iterations=5)
    for _ in range(5):
        ekf.step([0.001, 0.0, -0.001], [0.001, 0.002, 0.099])
        assert np.all(np.isfinite(ekf.x)) and np.all(np.isfinite(ekf.P))
