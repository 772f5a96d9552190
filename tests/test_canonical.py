"""Canonical (Brunovsky) form: indices, T, F, G reproduce the block chain to 1e-10 for random
pairs of several index patterns; closed loops in x and z agree; the block homogeneity
identities; refusals of uncontrollable pairs and dependent inputs."""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from hyperjax.core.canonical import (
    COND_T_WARNING,
    IllConditionedCanonicalFormWarning,
    _construct,
    block_chain,
    block_dilation,
    canonical_form,
    controllability_indices,
    controllability_margin,
    homogeneity_residuals,
    last_rows,
)
from hyperjax.core.plant import LinearPlant, fixed_time_weights, weights
from hyperjax.errors import InvalidParameterError

PATTERNS = [(2,), (4,), (3, 1), (2, 2), (1, 3), (2, 2, 1), (3, 2, 1)]


def pair_with_pattern(pattern, rng):
    """A random pair whose Brunovsky form has block lengths ``pattern`` (as a multiset).

    Built backwards from z' = A_c z + B_c v with x = T0 z, u = F0 z + G0 v.
    """
    n, m = sum(pattern), len(pattern)
    A_c, B_c = block_chain(pattern)
    T0 = rng.standard_normal((n, n))
    F0 = rng.standard_normal((m, n))
    G0 = rng.standard_normal((m, m))
    B = T0 @ B_c @ np.linalg.inv(G0)
    A = T0 @ A_c @ np.linalg.inv(T0) - B @ F0 @ np.linalg.inv(T0)
    return A, B


@pytest.mark.parametrize("pattern", PATTERNS)
def test_random_pairs_reproduce_the_block_chain(pattern, rng):
    for _ in range(3):
        A, B = pair_with_pattern(pattern, rng)
        cf = canonical_form(A, B)
        # the Kronecker indices are a feedback invariant: the same multiset as built
        assert sorted(cf.indices) == sorted(pattern)
        A_c, B_c = block_chain(cf.indices)
        S, T, F, G = cf.T_inv, cf.T, cf.F, cf.G
        np.testing.assert_allclose(S @ T, np.eye(cf.n), atol=1e-10)
        np.testing.assert_allclose(S @ (A @ T + B @ F), A_c, atol=1e-10)
        np.testing.assert_allclose(S @ B @ G, B_c, atol=1e-10)
        assert cf.residual < 1e-10
        assert cf.cond_T == pytest.approx(np.linalg.cond(T))


@pytest.mark.parametrize("n,m", [(3, 1), (5, 1), (4, 2), (5, 2), (6, 3)])
def test_generic_pairs_have_the_most_even_indices(n, m, rng):
    # a generic (A, B) has indices as equal as possible, larger ones first in crate order
    A, B = rng.standard_normal((n, n)), rng.standard_normal((n, m))
    cf = canonical_form(A, B)
    expected = tuple(n // m + (j < n % m) for j in range(m))
    assert cf.indices == expected
    assert cf.residual < 1e-10


def test_the_chain_is_its_own_canonical_form():
    for n in (2, 3, 5):
        A, B = np.eye(n, k=1), np.eye(n)[:, [n - 1]]
        cf = canonical_form(A, B)
        assert cf.indices == (n,) and cf.is_identity and cf.cond_T == 1.0


def test_indices_follow_the_crate_order():
    A_c, B_c = block_chain((3, 1))
    assert controllability_indices(A_c, B_c) == (3, 1)
    assert controllability_indices(LinearPlant.of(A_c, B_c[:, ::-1]), None) == (1, 3)
    # chain of 3 driven at its end and at its start: b_2 = e_1 is kept before A^2 b_1 = e_1
    assert controllability_indices(np.eye(3, k=1), np.eye(3)[:, [2, 0]]) == (2, 1)


@pytest.mark.parametrize("pattern", [(3,), (3, 1), (2, 2, 1)])
def test_closed_loops_in_x_and_z_agree(pattern, rng):
    A, B = pair_with_pattern(pattern, rng)
    cf = canonical_form(A, B)
    A_c, B_c = cf.matrices()
    n, m = cf.n, cf.m
    # a stabilising K for the block chain: each block's last row places its poles at -1..-n_j
    K = np.zeros((m, n))
    o = 0
    for j, nj in enumerate(cf.indices):
        coeffs = np.poly(-np.arange(1.0, nj + 1))  # s^nj + c_1 s^(nj-1) + .. + c_nj
        K[j, o : o + nj] = -coeffs[:0:-1]
        o += nj
    assert np.all(np.linalg.eigvals(A_c + B_c @ K).real < 0)
    z0 = rng.standard_normal(n)
    x0 = cf.from_canonical(z0)
    for t in (0.3, 1.0, 2.5):
        x_lin = scipy.linalg.expm((A + B @ cf.plant_gain(K)) * t) @ x0
        z_lin = scipy.linalg.expm((A_c + B_c @ K) * t) @ z0
        np.testing.assert_allclose(x_lin, cf.from_canonical(z_lin), rtol=1e-9, atol=1e-10)

    # a nonlinear law in z (a saturated homogeneous-like gain) integrated in x and in z
    def v_of(z):
        return K @ z / (1.0 + 0.5 * np.linalg.norm(z))

    def fx(_, x):
        z = cf.to_canonical(x)
        return A @ x + B @ (cf.F @ z + cf.G @ v_of(z))

    def fz(_, z):
        return A_c @ z + B_c @ v_of(z)

    ts = np.linspace(0.0, 3.0, 7)
    opts = {"rtol": 1e-11, "atol": 1e-13, "method": "DOP853", "t_eval": ts}
    xs = scipy.integrate.solve_ivp(fx, (0, 3.0), x0, **opts).y.T
    zs = scipy.integrate.solve_ivp(fz, (0, 3.0), z0, **opts).y.T
    np.testing.assert_allclose(xs, cf.from_canonical(zs), rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("pattern", PATTERNS)
def test_block_homogeneity_identities(pattern):
    r = homogeneity_residuals(pattern, 0.4, nu=0.7)
    assert max(r.values()) < 1e-14
    A_c, B_c = block_chain(pattern)
    q = weights(pattern, 0.4)
    for o in last_rows(pattern):  # every block ends on weight 1
        assert q[o] == 1.0
    # the same identities written with the explicit matrices, at one l
    l = 3.7
    D = block_dilation(pattern, 0.4, l)
    np.testing.assert_allclose(D @ A_c @ np.linalg.inv(D), l**0.4 * A_c, rtol=1e-14)
    np.testing.assert_allclose(D @ B_c, l * B_c, rtol=1e-14)
    p = fixed_time_weights(pattern, 0.7) if len(pattern) > 1 else fixed_time_weights(*pattern, 0.7)
    Db = np.diag(l**p)
    np.testing.assert_allclose(Db @ A_c @ np.linalg.inv(Db), l**-0.7 * A_c, rtol=1e-14)
    np.testing.assert_allclose(Db @ B_c, l ** p[-1] * B_c, rtol=1e-14)


def test_chain_weights_break_the_input_identity_of_a_block_form():
    # the chain's weights on a (3, 1) block form: A_c still commutes, but block 1 ends on
    # weight 1 + mu, so D(l) B_c = l B_c fails (the check can fail)
    A_c, B_c = block_chain((3, 1))
    l, mu = 2.0, 0.5
    d = l ** weights(4, mu)
    assert np.max(np.abs((d[:, None] * A_c) / d[None, :] - l**mu * A_c)) < 1e-15
    assert np.max(np.abs(d[:, None] * B_c - l * B_c)) > 0.5


@pytest.mark.parametrize(
    "A,B,match",
    [
        (np.diag([1.0, 2.0, 3.0]), np.array([[1.0], [1.0], [0.0]]), r"uncontrollable.*sigma_3 = 0"),
        (
            np.diag([1.0, 2.0, 3.0]),
            np.array([[1.0], [1.0], [1e-13]]),
            r"nearly uncontrollable.*sigma_3 = 5",
        ),
        (np.eye(3, k=1), np.eye(3)[:, [2, 2]], r"independent columns"),
        (np.zeros((2, 3)), np.zeros((2, 1)), r"square"),
        (np.eye(3, k=1), np.zeros((2, 1)), r"B must have shape"),
        (np.array([[0.0, np.nan], [0.0, 0.0]]), np.array([[0.0], [1.0]]), r"finite"),
    ],
)
def test_refusals_name_what_is_wrong(A, B, match):
    with pytest.raises(InvalidParameterError, match=match):
        canonical_form(A, B)


def test_controllability_margin_scales_with_the_weak_direction():
    A = np.diag([1.0, 2.0, 3.0])
    margins = [controllability_margin(A, np.array([[1.0], [1.0], [e]]))[0] for e in (1e-2, 1e-4)]
    # the weak direction is the third state: sigma_3 is proportional to its input entry
    assert margins[0] / margins[1] == pytest.approx(100.0, rel=1e-3)


def ill_ordered_pair():
    """A (3, 1) pair, sigma_n / sigma_1 = 0.0117, built from x = T0 z, u = F0 z + G0 v: its
    first input barely drives the long chain (G0[0, 0] = 0.01), so crate order from that
    input gives cond(T) = 3.1e7; from the second input, 53."""
    T0 = np.array(
        [[0.2, 0.0, 0.2, 0.6], [0.4, 0.5, 0.0, 0.0], [-0.4, -0.4, 0.7, -0.2], [0.1, 0.0, -0.5, 0.7]]
    )
    F0 = np.array([[-1.8, 1.3, -0.5, -0.4], [0.0, -0.5, 1.3, 0.4]])
    G0 = np.array([[0.01, 1.0], [1.0, 0.5]])
    A_c, B_c = block_chain((3, 1))
    return T0 @ (A_c + B_c @ F0) @ np.linalg.inv(T0), T0 @ B_c @ G0


def test_the_input_order_with_the_smallest_cond_T_is_chosen():
    A, B = ill_ordered_pair()
    assert controllability_margin(A, B)[1] == pytest.approx(0.0117, abs=5e-5)
    costs = {order: _construct(A, B, order).cond_T for order in ((0, 1), (1, 0))}
    assert costs[(0, 1)] > 1e7 and costs[(1, 0)] < 1e2, costs
    for BB, best in ((B, (1, 0)), (B[:, ::-1], (0, 1))):
        cf = canonical_form(A, BB)
        assert cf.cond_T < 1e3 and cf.input_order == best
        assert cf.cond_T == pytest.approx(min(costs.values()))
        # F, G act on the plant's inputs in their own order
        A_c, B_c = cf.matrices()
        S, T = cf.T_inv, cf.T
        np.testing.assert_allclose(S @ (A @ T + BB @ cf.F), A_c, atol=1e-10)
        np.testing.assert_allclose(S @ BB @ cf.G, B_c, atol=1e-10)


def test_an_ill_conditioned_best_form_warns():
    # one input, no order to choose: the chain in x = D z, D = diag(1, 1e-4, 1e-8), has
    # cond(T) = 1e8 (sigma_n / sigma_1 = 1e-8 passes the refusal test)
    D = np.diag([1.0, 1e-4, 1e-8])
    A, B = D @ np.eye(3, k=1) @ np.linalg.inv(D), D @ np.eye(3)[:, [2]]
    with pytest.warns(IllConditionedCanonicalFormWarning, match="cond"):
        cf = canonical_form(A, B)
    assert cf.cond_T > COND_T_WARNING
