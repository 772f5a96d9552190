"""LinearPlant: validation, right-hand side, exact held-input propagators, expm_jax, and closed
loops of plants other than the chain (a real pole, two inputs) against scipy recursions."""

import math

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
import scipy.linalg

from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.plant import LinearPlant, chain, chain_matrices, expm_jax
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import simulate
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.errors import InvalidParameterError


def augmented_expm(A, G, dt):
    """(Phi, Gamma) from scipy expm of [[A, G], [0, 0]] dt."""
    n, r = G.shape
    M = np.zeros((n + r, n + r))
    M[:n, :n], M[:n, n:] = A, G
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def stack(scenarios):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenarios)


# --------------------------------------------------------------------------------------------
# construction


@pytest.mark.parametrize(
    "A,B",
    [
        (np.zeros((2, 3)), np.zeros((2, 1))),  # A not square
        (np.zeros(3), np.zeros((3, 1))),  # A not a matrix
        (np.zeros((3, 3, 1)), np.zeros((3, 1))),  # A of rank 3
        (np.zeros((0, 0)), np.zeros((0, 1))),  # empty
        (np.zeros((3, 3)), np.zeros((2, 1))),  # B rows != n
        (np.zeros((3, 3)), np.zeros((3, 0))),  # no input
        (np.zeros((3, 3)), np.zeros((3, 1, 1))),  # B of rank 3
        (np.zeros((3, 3)), np.zeros(2)),  # B vector of the wrong length
        (np.array([[0.0, np.nan], [0.0, 0.0]]), np.array([[0.0], [1.0]])),  # NaN in A
        (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[np.nan], [1.0]])),  # NaN in B
        (np.array([[0.0, np.inf], [0.0, 0.0]]), np.array([[0.0], [1.0]])),  # inf in A
        (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [-np.inf]])),  # inf in B
    ],
)
def test_of_rejects_bad_shapes_and_non_finite_entries(A, B):
    with pytest.raises(InvalidParameterError):
        LinearPlant.of(A, B)


def test_of_reads_a_vector_b_as_one_input_and_recognises_the_chain():
    A, B = chain_matrices(4)
    p = LinearPlant.of(A, B[:, 0])
    assert (p.n, p.m) == (4, 1) and p.is_chain and p == chain(4)
    np.testing.assert_array_equal(p.B, B)
    q = LinearPlant.of(A + np.diag([0, 0, 0, -2.0]), B)
    assert not q.is_chain and q != p
    assert not LinearPlant.of(A, np.hstack([B, B])).is_chain
    hash(q)  # a static part of a config


# --------------------------------------------------------------------------------------------
# right-hand side


@pytest.mark.parametrize("n", [2, 3, 5])
def test_chain_rhs_is_a_x_plus_b_u(n, rng):
    A, B = chain_matrices(n)
    p = chain(n)
    for _ in range(5):
        x = rng.standard_normal(n)
        u = rng.standard_normal()
        got = np.asarray(p.rhs(jnp.asarray(x), jnp.asarray(u)))
        np.testing.assert_array_equal(got, A @ x + B[:, 0] * u)  # exact: one term per row


def test_general_rhs_is_a_x_plus_b_u_for_two_inputs(rng):
    A = rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2))
    p = LinearPlant.of(A, B)
    for _ in range(5):
        x, u = rng.standard_normal(4), rng.standard_normal(2)
        got = np.asarray(p.rhs(jnp.asarray(x), jnp.asarray(u)))
        np.testing.assert_allclose(got, A @ x + B @ u, rtol=1e-14, atol=1e-15)
    one = LinearPlant.of(A, B[:, :1])
    got = np.asarray(one.rhs(jnp.asarray(x), jnp.asarray(0.7)))  # u [] for m = 1
    np.testing.assert_allclose(got, A @ x + B[:, 0] * 0.7, rtol=1e-14, atol=1e-15)


# --------------------------------------------------------------------------------------------
# held-input propagators


def test_held_input_propagator_of_a_non_nilpotent_plant_is_the_augmented_expm(rng):
    A = rng.standard_normal((4, 4))
    B = rng.standard_normal((4, 2))
    E = rng.standard_normal((4, 4))
    p = LinearPlant.of(A, B)
    assert np.any(np.linalg.matrix_power(A, 4) != 0)
    for dt in (1e-3, 0.1, 0.7):
        Phi, Gam = p.held_input_propagator(dt)
        Phi_ref, Gam_ref = augmented_expm(A, B, dt)
        np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(Gam, Gam_ref, rtol=1e-12, atol=1e-15)
        # with an additive held forcing E w: Gamma_E from the same block
        Phi2, Gam2, GamE = p.held_input_propagator(dt, E)
        Phi_ref, GG = augmented_expm(A, np.hstack([B, E]), dt)
        np.testing.assert_allclose(Phi2, Phi_ref, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(Gam2, GG[:, :2], rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(GamE, GG[:, 2:], rtol=1e-12, atol=1e-15)
        assert GamE.shape == (4, 4)


@pytest.mark.parametrize("n", [2, 3, 5])
def test_held_input_propagator_of_the_chain_is_the_exact_series(n):
    """Phi_ij = dt^(j-i) / (j-i)! (j >= i), Gamma_i = dt^(n-i) / (n-i)! (i = 1..n)."""
    p = chain(n)
    for dt in (1e-3, 0.05, 1.5):
        Phi, Gam = p.held_input_propagator(dt)
        Phi_ref = np.zeros((n, n))
        for i in range(n):
            for j in range(i, n):
                Phi_ref[i, j] = dt ** (j - i) / math.factorial(j - i)
        Gam_ref = np.array([dt ** (n - i) / math.factorial(n - i) for i in range(n)])[:, None]
        np.testing.assert_allclose(Phi, Phi_ref, rtol=1e-15, atol=0)
        np.testing.assert_allclose(Gam, Gam_ref, rtol=1e-15, atol=0)
        # and the augmented expm agrees with it
        A, B = chain_matrices(n)
        np.testing.assert_allclose(augmented_expm(A, B, dt)[1], Gam_ref, rtol=1e-13, atol=0)
        # with the identity as the forcing matrix: Gamma_E_ij = dt^(j-i+1) / (j-i+1)!
        _, Gam2, GamE = p.held_input_propagator(dt, np.eye(n))
        GamE_ref = np.zeros((n, n))
        for i in range(n):
            for j in range(i, n):
                GamE_ref[i, j] = dt ** (j - i + 1) / math.factorial(j - i + 1)
        np.testing.assert_allclose(Gam2, Gam_ref, rtol=1e-15, atol=0)
        np.testing.assert_allclose(GamE, GamE_ref, rtol=1e-15, atol=0)


# --------------------------------------------------------------------------------------------
# expm_jax


def mp_expm(M):
    mpmath.mp.dps = 40
    return np.array(mpmath.expm(mpmath.matrix(M.tolist())).tolist(), dtype=np.float64)


@pytest.mark.parametrize("k", [2, 4, 6])
def test_expm_jax_against_scipy_and_40_digit_reference(k, rng):
    """Random matrices of 1-norm 1e-3 .. 50. The oracle is mpmath's 40-digit expm (1e-13
    relative, Frobenius); scipy's Pade expm is itself off by up to ~1e-12 on such matrices
    (e.g. 9e-13 for a 2 x 2 of norm 50 with eigenvalues 48 and -2), hence 2e-12 against it."""
    norms = [1e-3, 1e-1, 1.0, 5.0, 20.0, 50.0]
    Ms = []
    for norm in norms:
        for _ in range(2):
            M = rng.standard_normal((k, k))
            Ms.append(M * norm / np.abs(M).sum(axis=1).max())
    Ms.append(np.zeros((k, k)))
    out = np.asarray(jax.jit(jax.vmap(expm_jax))(jnp.asarray(np.stack(Ms))))
    np.testing.assert_array_equal(out[-1], np.eye(k))
    for M, E in zip(Ms[:-1], out[:-1], strict=True):
        ref = mp_expm(M)
        err = np.linalg.norm(E - ref) / np.linalg.norm(ref)
        assert err <= 1e-13, (np.abs(M).sum(axis=1).max(), err)
        sp = scipy.linalg.expm(M)
        assert np.linalg.norm(E - sp) / np.linalg.norm(sp) <= 2e-12


# --------------------------------------------------------------------------------------------
# closed loops of other plants, linear controller, exact integrator


def zoh_recursion(A, B, K, x0, dt, steps):
    """x_{k+1} = (Phi + Gamma K) x_k with (Phi, Gamma) from scipy's augmented expm."""
    Phi, Gam = augmented_expm(A, B, dt)
    F = Phi + Gam @ np.atleast_2d(K)
    xs, x = [], np.asarray(x0, dtype=np.float64)
    for _ in range(steps):
        x = F @ x
        xs.append(x)
    return np.array(xs)


def test_non_chain_plant_under_linear_control_matches_the_scipy_recursion():
    """A real pole -2 in the chain's last row: x3' = -2 x3 + u (the input held over a step)."""
    A, B = chain_matrices(3)
    A[2, 2] = -2.0
    dt, steps = 1e-2, 600
    plant = LinearPlant.of(A, B)
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator="exact",
        trace_every=1,
        tail_steps=1,
        plant=plant,
    )
    assert cfg.holds_input
    g = make_gains(PAPER_P, PAPER_K, 0.5)
    x0s = [[1.0, 0.0, 0.0], [0.3, -0.4, 0.8]]
    m, tr = simulate(cfg, stack([make_scenario(x, g) for x in x0s]))
    for i, x0 in enumerate(x0s):
        ref = zoh_recursion(A, B, PAPER_K, x0, dt, steps)
        np.testing.assert_allclose(tr.x[i], ref, rtol=1e-12, atol=1e-14)
        xk = np.vstack([np.asarray(x0)[None, :], tr.x[i, :-1]])
        np.testing.assert_allclose(tr.u_applied[i], xk @ PAPER_K, rtol=1e-12, atol=1e-14)
        chain_ref = zoh_recursion(*chain_matrices(3), PAPER_K, x0, dt, steps)
        assert np.max(np.abs(tr.x[i] - chain_ref)) > 1e-2  # the plant is really used
        np.testing.assert_allclose(m.final_norm[i], np.linalg.norm(ref[-1]), rtol=1e-12)


def two_input_plant():
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.5, 0.0, -1.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    K = np.array([[-2.0, -3.0, 0.0], [-1.5, -1.0, -2.0]])
    return A, B, K


def two_input_gains(K):
    """Gains built directly: make_gains flattens K (test_make_gains_keeps_...)."""
    f = jnp.result_type(float)
    return Gains(
        P=jnp.asarray(PAPER_P, f),
        K=jnp.asarray(K, f),
        mu=jnp.asarray(0.5, f),
        nu=jnp.asarray(0.5, f),
        gain_scale=jnp.asarray(1.0, f),
    )


def test_two_input_plant_under_linear_control_matches_the_scipy_recursion():
    A, B, K = two_input_plant()
    assert np.all(np.linalg.eigvals(A + B @ K).real < -0.3)
    dt, steps = 1e-2, 800
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator="exact",
        trace_every=1,
        tail_steps=1,
        plant=LinearPlant.of(A, B),
    )
    g = two_input_gains(K)
    x0s = [[1.0, 0.0, 0.0], [-0.2, 0.5, 0.3]]
    # implicit rank promotion allowed here only: the engine relies on it for K [m, n] (see
    # test_two_input_rollout_under_strict_rank_promotion); the numbers are checked here
    with jax.numpy_rank_promotion("allow"):
        m, tr = simulate(cfg, stack([make_scenario(x, g) for x in x0s]))
    assert tr.u_applied.shape == (2, steps, 2)
    for i, x0 in enumerate(x0s):
        ref = zoh_recursion(A, B, K, x0, dt, steps)
        np.testing.assert_allclose(tr.x[i], ref, rtol=1e-12, atol=1e-14)
        xk = np.vstack([np.asarray(x0)[None, :], tr.x[i, :-1]])
        np.testing.assert_allclose(tr.u_applied[i], xk @ K.T, rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(m.max_abs_u[i], np.abs(xk @ K.T).max(), rtol=1e-12, atol=1e-14)
        assert np.max(np.abs(ref[-1])) < 1e-2 * np.max(np.abs(x0))


def test_make_gains_keeps_a_two_input_gain_matrix():
    """The rollout takes K [m, n] (u [m]); make_gains must not flatten it to [m n]."""
    _, _, K = two_input_plant()
    g = make_gains(PAPER_P, K, 0.5)
    assert g.K.shape == K.shape, (
        f"make_gains reshaped K {K.shape} to {g.K.shape}: a two-input design cannot be built "
        "with it (hyperjax/core/ilf.py make_gains: K=...reshape(-1))"
    )


def test_two_input_rollout_under_strict_rank_promotion():
    """The suite runs with jax_numpy_rank_promotion='raise' (tests/conftest.py); a two-input
    rollout must not depend on implicit rank promotion."""
    A, B, K = two_input_plant()
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=1e-2,
        steps=10,
        integrator="exact",
        tail_steps=1,
        plant=LinearPlant.of(A, B),
    )
    g = two_input_gains(K)
    try:
        m, _ = simulate(cfg, stack([make_scenario([1.0, 0.0, 0.0], g)] * 2))
    except ValueError as err:
        if "rank_promotion" not in str(err):
            raise
        pytest.fail(
            "a two-input rollout broadcasts K [m, n] against z [n] by implicit rank promotion "
            "(hyperjax/core/controllers.py apply_level: gains.K * z; z[None, :] is needed): "
            + str(err).splitlines()[0]
        )
    assert np.all(np.isfinite(m.final_norm))
