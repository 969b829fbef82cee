"""Kinematics against the paper's printed equations, closed forms and finite differences."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from continuum import kinematics as K

D = 0.0134
STRAIGHT = np.array([0.1, 0.1, 0.1])


# ---- the paper's equations, typed in as printed ---------------------------------


def eq2_kappa(q, d=D):
    l1, l2, l3 = q
    return 2 * math.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3) / (d * (l1 + l2 + l3))


def eq3_phi(q):
    l1, l2, l3 = q
    return math.atan2(math.sqrt(3) * (l2 + l3 - 2 * l1), 3 * (l2 - l3))


def eq4_s(q, xi=1.0):
    return xi * sum(q) / 3


def eq1_T(kappa, phi, s):
    ks = kappa * s
    c, sn = math.cos, math.sin
    return np.array(
        [
            [c(phi) * c(ks), -sn(phi), c(phi) * sn(ks), c(phi) * (1 - c(ks)) / kappa],
            [sn(phi) * c(ks), c(phi), sn(phi) * sn(ks), sn(phi) * (1 - c(ks)) / kappa],
            [-sn(ks), 0, c(ks), sn(ks) / kappa],
            [0, 0, 0, 1],
        ]
    )


def eq19_Jk(kappa, phi, s):
    """dp/d(kappa, phi, s), eq. (19)."""
    ks = kappa * s
    c, sn = math.cos, math.sin
    return np.array(
        [
            [c(phi) * (ks * sn(ks) + c(ks) - 1) / kappa**2, -sn(phi) * (1 - c(ks)) / kappa, c(phi) * sn(ks)],
            [sn(phi) * (ks * sn(ks) + c(ks) - 1) / kappa**2, c(phi) * (1 - c(ks)) / kappa, sn(phi) * sn(ks)],
            [(ks * c(ks) - sn(ks)) / kappa**2, 0, c(ks)],
        ]
    )


def eq20_Jq(q, d=D, xi=1.0):
    """d(kappa, phi, s)/dq, eq. (20). The extracted text of the paper garbles the
    first row's denominator; d l_+^2 l_s is the one that makes it d kappa/d q."""
    l1, l2, l3 = q
    lp = l1 + l2 + l3
    ls = math.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l1 * l3 - l2 * l3)
    den = d * lp**2 * ls
    r3 = math.sqrt(3)
    return np.array(
        [
            [
                3 * (l1 * l2 + l1 * l3 - l2**2 - l3**2) / den,
                3 * (l2 * l1 + l2 * l3 - l1**2 - l3**2) / den,
                3 * (l3 * l1 + l3 * l2 - l1**2 - l2**2) / den,
            ],
            [r3 * (l3 - l2) / (2 * ls**2), r3 * (l1 - l3) / (2 * ls**2), r3 * (l2 - l1) / (2 * ls**2)],
            [xi / 3, xi / 3, xi / 3],
        ]
    )


def bent_configs(n, seed=0, min_spread=2e-3):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        q = rng.uniform(0.08, 0.12, 3)
        if np.ptp(q) > min_spread:
            out.append(q)
    return out


def fd_jacobian(q, xi, h=1e-7):
    cols = [(K.position(q + h * e, xi) - K.position(q - h * e, xi)) / (2 * h) for e in np.eye(3)]
    return np.stack(cols, axis=-1)


# ---- eq. (1)-(4) as printed, away from straight ------------------------------------


@pytest.mark.parametrize("q", bent_configs(20))
def test_config_matches_eq_2_3_4(q):
    kappa, phi, ell = K.config_from_tendons(q, D)
    assert kappa == pytest.approx(eq2_kappa(q), rel=1e-12)
    assert phi == pytest.approx(eq3_phi(q), abs=1e-12)
    assert ell == pytest.approx(eq4_s(q), rel=1e-12)


@pytest.mark.parametrize("q", bent_configs(20, seed=1))
@pytest.mark.parametrize("xi", [1.0, 0.5, 1 / 3])
def test_transform_and_position_match_eq_1(q, xi):
    kappa, phi = eq2_kappa(q), eq3_phi(q)
    T_ref = eq1_T(kappa, phi, eq4_s(q, xi))
    np.testing.assert_allclose(K.transform(q, xi, D), T_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(K.position(q, xi, D), T_ref[:3, 3], rtol=0, atol=1e-12)
    np.testing.assert_allclose(K.tangent(q, xi, D), T_ref[:3, 2], rtol=0, atol=1e-12)


@pytest.mark.parametrize("q", bent_configs(10, seed=2, min_spread=5e-3))
@pytest.mark.parametrize("xi", [1.0, 0.6])
def test_jacobian_equals_printed_chain_rule_away_from_straight(q, xi):
    """Eq. (18)-(20): J = J_k J_q where both factors are well defined."""
    kappa, phi = eq2_kappa(q), eq3_phi(q)
    Jk = eq19_Jk(kappa, phi, eq4_s(q, xi))
    # kappa and phi do not depend on xi; s does (ds/dq = xi/3)
    Jq = eq20_Jq(q, D, xi)
    np.testing.assert_allclose(K.jacobian(q, xi, D), Jk @ Jq, rtol=1e-9, atol=1e-12)


# ---- at and near the straight pose ----------------------------------------------------


def test_straight_pose_closed_form():
    """At l1 = l2 = l3 = L: p = (0, 0, xi L) and, from the first-order terms of the
    smooth form (f1 = 1/2, f2 = 1), J has rows s/2 * da/dq, s/2 * db/dq, ds/dq."""
    L = 0.1
    for xi in (1.0, 0.5, 0.25):
        s = xi * L
        J_ref = np.array(
            [
                [0, s / 2 * xi / (math.sqrt(3) * D), -s / 2 * xi / (math.sqrt(3) * D)],
                [-2 * s / 2 * xi / (3 * D), s / 2 * xi / (3 * D), s / 2 * xi / (3 * D)],
                [xi / 3, xi / 3, xi / 3],
            ]
        )
        np.testing.assert_allclose(K.position(STRAIGHT, xi, D), [0, 0, s], atol=1e-15)
        np.testing.assert_allclose(K.jacobian(STRAIGHT, xi, D), J_ref, rtol=1e-12, atol=1e-15)
    # the straight arm's tip Jacobian, worked by hand
    np.testing.assert_allclose(
        K.jacobian(STRAIGHT, 1.0, D),
        [[0, 2.154, -2.154], [-2.488, 1.244, 1.244], [1 / 3, 1 / 3, 1 / 3]],
        atol=1e-3,
    )
    np.testing.assert_allclose(
        K.transform(STRAIGHT, 1.0, D), np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]]), atol=1e-15
    )


@pytest.mark.parametrize("delta", np.logspace(-13, -3, 11))
@pytest.mark.parametrize("direction", [(0, 0, 1), (1, -1, 0), (0.3, -0.9, 0.5), (-2, 1, 1)])
def test_near_straight_is_finite_continuous_and_differentiable(delta, direction):
    u = np.array(direction, dtype=float)
    u /= np.linalg.norm(u)
    q = STRAIGHT + delta * u
    for xi in (1.0, 2 / 3, 1 / 3):
        p = K.position(q, xi, D)
        J = K.jacobian(q, xi, D)
        T = K.transform(q, xi, D, twist_free=True)
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(J)) and np.all(np.isfinite(T))
        # continuity: moving delta in q moves p by about ||J||_2 delta (||J||_2 = 3.05 here)
        p0 = K.position(STRAIGHT, xi, D)
        assert np.linalg.norm(p - p0) <= 3.2 * delta + 1e-15
        np.testing.assert_allclose(J, fd_jacobian(q, xi), rtol=0, atol=2e-7)
        # the twist-free frame is continuous through straight
        np.testing.assert_allclose(T[:3, :3], np.eye(3), atol=500 * delta + 1e-15)
        np.testing.assert_allclose(K.jacobian(q, xi, D), K.jacobian(STRAIGHT, xi, D), atol=500 * delta + 1e-13)


def test_naive_radicand_would_cancel_but_ours_does_not():
    """Tendons 1e-9 m apart: eq. (2)'s radicand as printed loses all digits;
    config_from_tendons keeps kappa exact (closed form 2 |dl| / (sqrt(3) d sum) for q = (L, L, L + dl)... )."""
    dl = 1e-9
    q = np.array([0.1, 0.1, 0.1 + dl])
    kappa, phi, ell = K.config_from_tendons(q, D)
    # radicand = dl^2 exactly for this q
    kappa_exact = 2 * dl / (D * (0.3 + dl))
    assert kappa == pytest.approx(kappa_exact, rel=1e-6)


@pytest.mark.parametrize("q", bent_configs(15, seed=3, min_spread=0.0) + [STRAIGHT, STRAIGHT + [0, 0, 1e-10]])
@pytest.mark.parametrize("xi", [1.0, 0.7, 0.2, 0.0])
def test_jacobian_matches_finite_differences(q, xi):
    np.testing.assert_allclose(K.jacobian(q, xi, D), fd_jacobian(q, xi), rtol=0, atol=3e-7)


def test_tangent_is_the_xi_derivative_over_ell():
    for q in bent_configs(5, seed=4) + [STRAIGHT]:
        ell = q.sum() / 3
        for xi in (0.2, 0.5, 0.9):
            h = 1e-6
            dp = (K.position(q, xi + h, D) - K.position(q, xi - h, D)) / (2 * h)
            np.testing.assert_allclose(dp / ell, K.tangent(q, xi, D), atol=1e-8)
            assert np.linalg.norm(K.tangent(q, xi, D)) == pytest.approx(1.0, abs=1e-14)


# ---- round trips and frames -----------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(0.08, 0.12), min_size=3, max_size=3))
def test_round_trip_tendons_config_tendons(q):
    q = np.array(q)
    np.testing.assert_allclose(K.tendons_from_config(*K.config_from_tendons(q, D), d=D), q, atol=1e-15)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.5, 20.0), st.floats(-math.pi + 1e-6, math.pi), st.floats(0.08, 0.12))
def test_round_trip_config_tendons_config(kappa, phi, ell):
    q = K.tendons_from_config(kappa, phi, ell, D)
    k2, p2, e2 = K.config_from_tendons(q, D)
    assert k2 == pytest.approx(kappa, rel=1e-9)
    assert math.remainder(p2 - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert e2 == pytest.approx(ell, rel=1e-12)


def test_bending_points_toward_the_shortest_tendon():
    for i, theta in enumerate(K.TENDON_ANGLES):
        q = np.full(3, 0.1)
        q[i] -= 0.004
        p = K.position(q, 1.0, D)
        assert math.atan2(p[1], p[0]) == pytest.approx(math.remainder(theta, 2 * math.pi), abs=1e-12)


@pytest.mark.parametrize("twist_free", [False, True])
def test_frames_are_rigid_and_agree_with_position(twist_free):
    for q in bent_configs(10, seed=5) + [STRAIGHT]:
        T = K.transform(q, np.linspace(0, 1, 7), D, twist_free=twist_free)
        R = T[..., :3, :3]
        np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
        np.testing.assert_allclose(T[..., :3, 3], K.position(q, np.linspace(0, 1, 7), D), atol=1e-15)


def test_twist_free_frame_is_paper_frame_turned_about_the_tangent():
    for q in bent_configs(10, seed=6):
        _, phi, _ = K.config_from_tendons(q, D)
        c, s = math.cos(-phi), math.sin(-phi)
        Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        np.testing.assert_allclose(
            K.transform(q, 0.8, D, twist_free=True)[:3, :3], K.transform(q, 0.8, D)[:3, :3] @ Rz, atol=1e-14
        )


def test_segments_compose_by_transforms():
    """Two equal segments of curvature kappa in one plane chained with twist-free
    frames are one segment of the same curvature and twice the length."""
    for kappa, phi in ((4.0, 0.3), (9.0, -2.0), (1e-9, 1.0)):
        q = K.tendons_from_config(kappa, phi, 0.05, D)
        q_long = K.tendons_from_config(kappa, phi, 0.1, D)
        T_chain = K.transform(q, 1.0, D, twist_free=True) @ K.transform(q, 1.0, D, twist_free=True)
        np.testing.assert_allclose(T_chain, K.transform(q_long, 1.0, D, twist_free=True), atol=1e-14)


# ---- observability (eq. 21) ------------------------------------------------------------


def test_observability_matrix_and_straight_pose():
    O, rank, cond = K.observability(STRAIGHT, D)  # noqa: E741 (the paper's symbol)
    J = K.jacobian(STRAIGHT, 1.0, D)
    np.testing.assert_array_equal(O, np.vstack([J, J, J]))
    assert rank == 3  # Proposition 1 says this pose is unobservable; it is not
    sv = np.linalg.svd(np.array([[0, 2.154, -2.154], [-2.488, 1.244, 1.244], [1 / 3, 1 / 3, 1 / 3]]), compute_uv=False)
    assert cond == pytest.approx(sv[0] / sv[-1], rel=2e-3)
    assert cond == pytest.approx(5.3, abs=0.05)


def test_observability_batch():
    qs = np.array(bent_configs(4, seed=7))
    O, rank, cond = K.observability(qs, D)  # noqa: E741 (the paper's symbol)
    assert O.shape == (4, 9, 3) and rank.shape == (4,) and cond.shape == (4,)
    assert np.all(rank == 3)
    np.testing.assert_allclose(cond, [np.linalg.cond(K.jacobian(q, 1.0, D)) for q in qs], rtol=1e-10)


# ---- shapes and bad input ----------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 5), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_batch_shapes_match_single_evaluations(B, N, seed):
    rng = np.random.default_rng(seed)
    q = rng.uniform(0.08, 0.12, (B, 3))
    q[0] = 0.1  # include the straight pose
    xi = rng.uniform(0, 1, N)
    P = K.position(q, xi, D)
    J = K.jacobian(q, xi, D)
    T = K.transform(q, xi, D)
    assert P.shape == (B, N, 3) and J.shape == (B, N, 3, 3) and T.shape == (B, N, 4, 4)
    assert K.position(q, 0.5, D).shape == (B, 3) and K.jacobian(q, 0.5, D).shape == (B, 3, 3)
    for b in range(B):
        for n in range(N):
            np.testing.assert_allclose(P[b, n], K.position(q[b], float(xi[n]), D), atol=1e-16)
            np.testing.assert_allclose(J[b, n], K.jacobian(q[b], float(xi[n]), D), atol=1e-13)
            np.testing.assert_allclose(T[b, n], K.transform(q[b], float(xi[n]), D), atol=1e-15)
    assert P.dtype == np.float64


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: K.position([0.1, 0.1], 1.0), r"q must have shape \(3,\)"),
        (lambda: K.jacobian(np.zeros((2, 4)), 1.0), r"q must have shape.*\(2, 4\)"),
        (lambda: K.position(0.1, 1.0), r"q must have shape"),
        (lambda: K.position([0.1, np.nan, 0.1], 1.0), r"q must be finite"),
        (lambda: K.position(STRAIGHT, [[0.5]]), r"xi must be a float or a 1-D array"),
        (lambda: K.position(STRAIGHT, 1.5), r"xi must lie in \[0, 1\]"),
        (lambda: K.jacobian(STRAIGHT, -0.1), r"xi must lie in \[0, 1\]"),
        (lambda: K.position(STRAIGHT, 1.0, d=0.0), r"d \(tendon offset\) must be"),
        (lambda: K.transform(STRAIGHT, 1.0, d=-1), r"d \(tendon offset\) must be"),
        (lambda: K.config_from_tendons([1, 2]), r"q must have shape"),
        (lambda: K.tendons_from_config(np.inf, 0.0, 0.1), r"kappa must be finite"),
        (lambda: K.observability([0.1, 0.1, 0.1, 0.1]), r"q must have shape"),
    ],
)
def test_bad_input_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()
