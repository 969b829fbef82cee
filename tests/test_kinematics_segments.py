"""N-segment kinematics against an independent composition of the printed single-segment
equations, finite differences, and the single-segment functions."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from continuum import kinematics as K

D = 0.0134


def Rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def Ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def printed_segment(q, xi, d):
    """One segment by eq. (2)-(4) and (1) as printed (bent poses only): the point's position
    and the twist-free rotation Rz(phi) Ry(kappa s) Rz(-phi)."""
    l1, l2, l3 = q
    kappa = 2 * math.sqrt(l1**2 + l2**2 + l3**2 - l1 * l2 - l2 * l3 - l1 * l3) / (d * (l1 + l2 + l3))
    phi = math.atan2(math.sqrt(3) * (l2 + l3 - 2 * l1), 3 * (l2 - l3))
    s = xi * (l1 + l2 + l3) / 3
    ks = kappa * s
    r = (1 - math.cos(ks)) / kappa
    p = np.array([math.cos(phi) * r, math.sin(phi) * r, math.sin(ks) / kappa])
    return p, Rz(phi) @ Ry(ks) @ Rz(-phi)


def chained_by_hand(q, xi, ds):
    """The N-segment rule typed in directly: walk the segments base first."""
    n = len(q) // 3
    k = min(int(math.floor(xi)), n - 1)
    R, o = np.eye(3), np.zeros(3)
    for j in range(k):
        p_end, R_end = printed_segment(q[3 * j : 3 * j + 3], 1.0, ds[j])
        o, R = o + R @ p_end, R @ R_end
    p, _ = printed_segment(q[3 * k : 3 * k + 3], xi - k, ds[k])
    return o + R @ p


def bent(n, rng):
    """A bent configuration of n segments with every tendon different (no straight segment)."""
    return np.concatenate([0.1 + rng.uniform(-0.015, 0.015, 3) for _ in range(n)])


def fd_jacobian(q, xi, d, h=1e-7):
    cols = []
    for c in range(q.size):
        e = np.zeros(q.size)
        e[c] = h
        cols.append((K.position(q + e, xi, d) - K.position(q - e, xi, d)) / (2 * h))
    return np.stack(cols, axis=-1)


@pytest.mark.parametrize("n", [2, 3, 4])
def test_positions_match_chaining_the_printed_equations_by_hand(n):
    rng = np.random.default_rng(n)
    ds = [0.0134, 0.011, 0.009, 0.012][:n]
    for _ in range(5):
        q = bent(n, rng)
        xis = np.linspace(0.0, n, 4 * n + 1)
        got = K.position(q, xis, ds)
        want = np.array([chained_by_hand(q, float(x), ds) for x in xis])
        np.testing.assert_allclose(got, want, atol=1e-15)


def test_two_straight_segments_are_one_straight_line_of_their_lengths():
    q = np.array([0.05, 0.05, 0.05, 0.07, 0.07, 0.07])
    np.testing.assert_allclose(K.position(q, [1.0, 1.5, 2.0]), [[0, 0, 0.05], [0, 0, 0.085], [0, 0, 0.12]], atol=1e-17)


def test_the_same_bend_in_two_halves_is_one_arc():
    """Two segments with the same curvature and plane continue one circle (twist-free frames):
    they are one segment of twice the length, bent the same way, with the same d."""
    one = np.array([0.09, 0.1, 0.11]) * 2
    half = one / 2
    two = np.concatenate([half, half])
    want = K.position(one, [0.25, 0.5, 0.85, 1.0])
    np.testing.assert_allclose(K.position(two, [0.5, 1.0, 1.7, 2.0]), want, atol=1e-16)
    np.testing.assert_allclose(K.tangent(two, 2.0), K.tangent(one, 1.0), atol=1e-15)


@pytest.mark.parametrize("n", [2, 3])
def test_jacobian_matches_finite_differences(n):
    rng = np.random.default_rng(10 + n)
    for _ in range(4):
        q = bent(n, rng)
        xis = np.array([0.3, 1.0, 1.4, float(n) - 0.2, float(n)])
        J = K.jacobian(q, xis)
        assert J.shape == (5, 3, 3 * n)
        for i, x in enumerate(xis):
            np.testing.assert_allclose(J[i], fd_jacobian(q, float(x), D), atol=2e-8)


@pytest.mark.parametrize("offset", [0.0, 1e-9, 1e-6, 1e-3])
def test_jacobian_is_exact_and_finite_at_and_near_straight_in_every_segment(offset):
    rng = np.random.default_rng(3)
    q = np.full(9, 0.1)
    q[[1, 5, 6]] += offset  # each segment straight or nearly so
    q[:3] = bent(1, rng) if offset == 1e-3 else q[:3]
    J = K.jacobian(q, np.array([0.5, 1.5, 2.5, 3.0]))
    assert np.all(np.isfinite(J))
    for i, x in enumerate([0.5, 1.5, 2.5, 3.0]):
        np.testing.assert_allclose(J[i], fd_jacobian(q, x, D, h=1e-6), atol=1e-8)


def test_jacobian_columns_above_the_point_are_zero_and_own_columns_are_the_rotated_segment():
    rng = np.random.default_rng(4)
    q = bent(3, rng)
    J = K.jacobian(q, 1.5)
    assert np.all(J[:, 6:] == 0.0)
    R1 = K.transform(q, 1.0, twist_free=True)[:3, :3]
    np.testing.assert_allclose(J[:, 3:6], R1 @ K.jacobian(q[3:6], 0.5), atol=1e-15)
    np.testing.assert_allclose(K.jacobian(q, 0.7)[:, :3], K.jacobian(q[:3], 0.7), atol=1e-16)


def test_tangent_is_the_normalised_derivative_along_the_backbone_and_continuous_at_junctions():
    rng = np.random.default_rng(5)
    q = bent(3, rng)
    for x in [0.4, 1.3, 2.6]:
        k = int(x)
        ell = q[3 * k : 3 * k + 3].mean()
        dp = (K.position(q, x + 1e-6) - K.position(q, x - 1e-6)) / 2e-6
        np.testing.assert_allclose(K.tangent(q, x), dp / ell, atol=1e-8)
    for j in [1.0, 2.0]:
        np.testing.assert_allclose(K.tangent(q, j - 1e-9), K.tangent(q, j), atol=1e-8)
        np.testing.assert_allclose(K.position(q, j - 1e-12), K.position(q, j), atol=1e-13)


@pytest.mark.parametrize("twist_free", [False, True])
def test_transform_is_a_rigid_frame_at_the_point_with_the_tangent_as_z(twist_free):
    rng = np.random.default_rng(6)
    q = bent(2, rng)
    xis = np.array([0.0, 0.6, 1.0, 1.5, 2.0])
    T = K.transform(q, xis, twist_free=twist_free)
    assert T.shape == (5, 4, 4)
    for i in range(5):
        R = T[i, :3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)
        np.testing.assert_allclose(R[:, 2], K.tangent(q, float(xis[i])), atol=1e-15)
    np.testing.assert_allclose(T[:, :3, 3], K.position(q, xis), atol=1e-16)
    np.testing.assert_allclose(T[:, 3], np.tile([0, 0, 0, 1.0], (5, 1)))


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 3),
    batch=st.lists(st.integers(1, 3), min_size=0, max_size=2),
    seed=st.integers(0, 2**32 - 1),
)
def test_batch_shapes_and_batched_equals_one_by_one(n, batch, seed):
    rng = np.random.default_rng(seed)
    q = 0.1 + rng.uniform(-0.01, 0.01, tuple(batch) + (3 * n,))
    xi = np.linspace(0.0, n, 5)
    P, J, T = K.position(q, xi), K.jacobian(q, xi), K.transform(q, xi, twist_free=True)
    assert P.shape == tuple(batch) + (5, 3)
    assert J.shape == tuple(batch) + (5, 3, 3 * n)
    assert T.shape == tuple(batch) + (5, 4, 4)
    flat_q = q.reshape(-1, 3 * n)
    for b in range(flat_q.shape[0]):
        idx = np.unravel_index(b, tuple(batch)) if batch else ()
        np.testing.assert_allclose(P[idx], K.position(flat_q[b], xi), atol=1e-17)
        np.testing.assert_allclose(J[idx], K.jacobian(flat_q[b], xi), atol=1e-15)
        np.testing.assert_allclose(K.position(flat_q[b], 0.5 * n), K.position(flat_q[b], xi)[2], atol=1e-17)


def test_observability_needs_a_tracker_per_segment():
    q = np.array([0.1, 0.1, 0.1, 0.095, 0.1, 0.105])
    obs, rank, cond = K.observability(q, sensors=(2.0,))
    assert obs.shape == (9, 6) and rank == 3 and cond == math.inf
    obs, rank, cond = K.observability(q)  # default: both segment ends
    assert obs.shape == (18, 6) and rank == 6 and math.isfinite(cond)
    H = np.concatenate([K.jacobian(q, 1.0), K.jacobian(q, 2.0)])
    np.testing.assert_allclose(obs, np.concatenate([H, H, H]))
    assert cond == pytest.approx(np.linalg.cond(H), rel=1e-12)
    # one segment: the paper's [J; J; J], as before
    obs1, rank1, _ = K.observability(q[:3])
    assert obs1.shape == (9, 3) and rank1 == 3


def test_segment_helpers():
    assert K.segment_count(np.zeros((4, 9)) + 0.1) == 3
    assert K.segment_ends(3) == (1.0, 2.0, 3.0)
    k, u = K.locate(np.array([0.0, 0.5, 1.0, 2.25, 3.0]), 3)
    assert k.tolist() == [0, 0, 1, 2, 2]
    np.testing.assert_allclose(u, [0.0, 0.5, 0.0, 0.25, 1.0])


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: K.position(np.full(7, 0.1), 1.0), r"q must have shape .*\(7,\)"),
        (lambda: K.position(np.full(27, 0.1), 1.0), r"N <= 8"),
        (lambda: K.position(np.full(6, 0.1), 2.5), r"xi must lie in \[0, 2\]"),
        (lambda: K.jacobian(np.full(6, 0.1), -0.5), r"xi must lie in \[0, 2\]"),
        (lambda: K.position(np.full(6, 0.1), 1.0, d=[0.01] * 3), r"d must be one float or one per segment \(2\)"),
        (lambda: K.position(np.full(6, 0.1), 1.0, d=[0.01, -0.01]), r"finite positive"),
        (lambda: K.position(np.full(6, 0.1), 1.0, d="x"), r"d \(tendon offset\)"),
        (lambda: K.observability(np.full(6, 0.1), sensors=(2.5,)), r"xi must lie in \[0, 2\]"),
        (lambda: K.observability(np.full(6, 0.1), sensors=()), r"at least one"),
    ],
)
def test_bad_multi_segment_input_names_the_argument(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_one_segment_d_may_be_given_as_a_sequence_of_one():
    q = np.array([0.1, 0.103, 0.098])
    for xi in (1.0, 0.4, np.array([0.2, 1.0])):
        np.testing.assert_array_equal(K.position(q, xi, (D,)), K.position(q, xi, D))
        np.testing.assert_array_equal(K.jacobian(q, xi, [D]), K.jacobian(q, xi, D))
