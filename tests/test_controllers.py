"""Feedback laws: MATH.md point 1, Lyapunov decrease (Theorem 5 / Theorem 4 C6, C7), Corollary 1."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyperjax.core.controllers import apply_level, feedback, gain_level
from hyperjax.core.ilf import Family, dilate, ilf_value, log_rho, make_gains, quadratic_form
from hyperjax.core.plant import chain_matrices, fixed_time_weights, weights
from hyperjax.core.solvers import ExactSolver, exact_log_v
from hyperjax.design.certify import certify
from hyperjax.design.presets import PAPER_K, PAPER_P


@partial(jax.jit, static_argnums=0)
def control(fam, x, g):
    solver = ExactSolver()
    st = solver.warm_start(solver.init(), fam, x, g)
    st, log_v, outer = solver.update(st, fam, x, g, 0.0)
    return feedback(fam, log_v, outer, x, g), log_v


exact_log_v = jax.jit(exact_log_v, static_argnums=0)


def random_points(rng, P, count, lo, hi):
    """Points with x'Px uniformly in [lo, hi] (log-uniform in scale) along random directions."""
    pts = []
    for _ in range(count):
        d = rng.normal(size=3)
        d /= np.sqrt(d @ P @ d)
        r2 = np.exp(rng.uniform(np.log(lo), np.log(hi)))
        pts.append(d * np.sqrt(r2))
    return pts


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_ft_and_he_feedbacks_coincide_inside_ellipsoid(mu, rng):
    """MATH.md point 1: with exact V, FT and HE control are one function for x'Px < 1."""
    g = make_gains(PAPER_P, PAPER_K, mu)
    for x in random_points(rng, PAPER_P, 40, 1e-12, 1 - 1e-9):
        u_ft, lv_ft = control(Family.FINITE_TIME, jnp.asarray(x), g)
        u_he, lv_he = control(Family.HYPEREXPONENTIAL, jnp.asarray(x), g)
        np.testing.assert_allclose(float(u_ft), float(u_he), rtol=1e-12, atol=0)
        assert float(lv_he) < 0 and float(lv_ft) != pytest.approx(float(lv_he))
    # outside, HE is linear and the two differ
    x = jnp.asarray(random_points(rng, PAPER_P, 1, 4.0, 4.0)[0])
    u_ft, _ = control(Family.FINITE_TIME, x, g)
    u_he, _ = control(Family.HYPEREXPONENTIAL, x, g)
    np.testing.assert_allclose(float(u_he), float(jnp.dot(g.K, x)), rtol=1e-14)
    assert abs(float(u_ft) - float(u_he)) > 1e-3


@pytest.mark.parametrize("fam", [Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME])
def test_control_continuous_across_boundary(fam, rng):
    g = make_gains(PAPER_P, PAPER_K, 0.5, 0.5)
    for x in random_points(rng, PAPER_P, 10, 1.0, 1.0):
        u_in, _ = control(fam, jnp.asarray(x * (1 - 1e-10)), g)
        u_out, _ = control(fam, jnp.asarray(x * (1 + 1e-10)), g)
        assert abs(float(u_in) - float(u_out)) < 1e-8


@partial(jax.jit, static_argnums=0)
def _ilf_partials(fam, log_v, x, f, g):
    """Return (dQ/dx f, V dQ/dV) of the family's ILF at (V, x); V dQ/dV = dQ/d(ln V)."""
    dq_dx = jax.grad(lambda xx: ilf_value(fam, log_v, xx, g))(x)
    dq_dlogv = jax.grad(lambda lv: ilf_value(fam, lv, x, g))(log_v)
    return jnp.dot(dq_dx, f), dq_dlogv


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_theorem5_decrease_conditions(mu, rng):
    """C6 (inside, in the proof's form with rho^(1+mu)) and C7 (outside, c2 = FT rate / 2)."""
    g = make_gains(PAPER_P, PAPER_K, mu)
    cert = certify(PAPER_P, PAPER_K, mu)
    # outside, V = sqrt(x'Px) and x'(PA_cl + A_cl'P)x <= -a x'Px give C7 with c2 = a / 2
    gamma, c2 = cert.hyperexponential_rate, cert.finite_time_rate / 2
    A, B = chain_matrices(3)
    fam = Family.HYPEREXPONENTIAL
    for x in random_points(rng, PAPER_P, 30, 1e-8, 1 - 1e-6) + random_points(
        rng, PAPER_P, 30, 1 + 1e-6, 1e4
    ):
        x = jnp.asarray(x)
        u, log_v = control(fam, x, g)
        f = A @ np.asarray(x) + B[:, 0] * float(u)
        lhs, v_dq_dv = (float(a) for a in _ilf_partials(fam, log_v, x, jnp.asarray(f), g))
        V = float(jnp.exp(log_v))  # may underflow to 0 deep inside: only used as V + e - 1
        assert v_dq_dv < 0  # C4
        if float(log_v) < 0:
            rho = float(jnp.exp(log_rho(log_v)))
            rhs = gamma * (V + np.e - 1) / (np.e - 1) * rho ** (1 + mu) * v_dq_dv
        else:
            rhs = c2 * v_dq_dv
        assert lhs <= rhs + 1e-9 * abs(rhs), (x, lhs, rhs)


def test_finite_time_decrease(rng):
    """dV/dt <= -a V^(1-mu) / z'(HP+PH)z along contrmimo (finite differences of the exact V)."""
    mu = 0.5
    g = make_gains(PAPER_P, PAPER_K, mu)
    a = certify(PAPER_P, PAPER_K, mu).finite_time_rate
    A, B = chain_matrices(3)
    H = np.diag(weights(3, mu))
    N = H @ PAPER_P + PAPER_P @ H
    fam = Family.FINITE_TIME
    for x in random_points(rng, PAPER_P, 20, 1e-6, 1e2):
        u, log_v = control(fam, jnp.asarray(x), g)
        f = A @ x + B[:, 0] * float(u)
        h = 1e-7 / (1 + np.linalg.norm(f))
        dv = (
            float(jnp.exp(exact_log_v(fam, jnp.asarray(x + h * f), g)))
            - float(jnp.exp(exact_log_v(fam, jnp.asarray(x - h * f), g)))
        ) / (2 * h)
        V = float(jnp.exp(log_v))
        z = np.asarray(dilate(jnp.asarray(x), -log_v, jnp.asarray(weights(3, mu))))
        bound = -a * V ** (1 - mu) / (z @ N @ z)
        assert dv <= bound * (1 - 1e-5), (x, dv, bound)


@pytest.mark.parametrize("nu", [0.3, 0.5])
def test_corollary1_outer_branch_commutes_and_decreases(nu, rng):
    """u = V^(1+n nu) K Dbar(1/V) x gives Dbar(Ax+Bu) = l^-nu (A+BK) Dbar x and dV/dt < 0."""
    n, mu = 3, 0.5
    g = make_gains(PAPER_P, PAPER_K, mu, nu)
    A, B = chain_matrices(n)
    p = jnp.asarray(fixed_time_weights(n, nu))
    fam = Family.HYPEREXPONENTIAL_FIXED_TIME
    for x in random_points(rng, PAPER_P, 20, 1.5, 1e6):
        u, log_v = control(fam, jnp.asarray(x), g)
        level = gain_level(fam, log_v, jnp.asarray(True), g)
        assert float(level.delta) == pytest.approx(-nu)
        l_bar = float(jnp.exp(-log_v))
        Dbar = np.diag(l_bar ** np.asarray(p))
        lhs = Dbar @ (A @ x + B[:, 0] * float(u))
        rhs = l_bar**-nu * (A + B @ PAPER_K[None, :]) @ Dbar @ x
        np.testing.assert_allclose(lhs, rhs, rtol=1e-9, atol=1e-12 * np.abs(rhs).max())
        f = A @ x + B[:, 0] * float(u)
        h = 1e-7 * np.linalg.norm(x) / np.linalg.norm(f)
        dlogv = (
            float(exact_log_v(fam, jnp.asarray(x + h * f), g))
            - float(exact_log_v(fam, jnp.asarray(x - h * f), g))
        ) / (2 * h)
        assert dlogv < 0, (x, dlogv)


def test_zero_state_zero_control():
    g = make_gains(PAPER_P, PAPER_K, 0.5)
    for fam in Family:
        u, _ = control(fam, jnp.zeros(3), g)
        assert float(u) == 0.0


def test_linear_feedback_is_kx(rng):
    g = make_gains(PAPER_P, PAPER_K, 0.5, gain_scale=1.3)
    x = jnp.asarray(rng.normal(size=3))
    u, log_v = control(Family.LINEAR, x, g)
    np.testing.assert_allclose(float(u), 1.3 * float(jnp.dot(g.K, x)), rtol=1e-14)
    np.testing.assert_allclose(
        float(log_v), 0.5 * np.log(float(quadratic_form(x, g.P))), rtol=1e-14
    )


@pytest.mark.parametrize("fam", list(Family))
def test_gain_level_from_the_solver_root_equals_the_one_from_ln_v(fam, rng):
    """The rollout takes the gain level's s from the exact solver's root (Solve.log_l); it is
    the same level as the one recomputed from ln V: s to rounding (exactly for finite time,
    whose s is -ln V), w, delta and ln V identical, and u to 1e-12 relative."""
    g = make_gains(PAPER_P, PAPER_K, 0.5)
    solver = ExactSolver()

    @jax.jit
    def both(x):
        st = solver.warm_start(solver.init(), fam, x, g)
        solve = solver.solve(st, fam, x, g, 0.0)
        return (
            gain_level(fam, solve.log_v, solve.outer, g),
            gain_level(fam, solve.log_v, solve.outer, g, solve.log_l),
            solve.outer,
        )

    # both branches: x'Px from 1e-24 to 1e6
    outers = set()
    for x in random_points(rng, PAPER_P, 24, 1e-24, 1e6):
        x = jnp.asarray(x)
        from_v, from_root, outer = both(x)
        outers.add(bool(outer))
        np.testing.assert_array_equal(np.asarray(from_root.w), np.asarray(from_v.w))
        assert float(from_root.delta) == float(from_v.delta)
        assert float(from_root.log_v) == float(from_v.log_v)
        if fam in (Family.LINEAR, Family.FINITE_TIME):
            assert float(from_root.s) == float(from_v.s)
        else:
            assert float(from_root.s) == pytest.approx(float(from_v.s), rel=1e-14, abs=1e-15)
        u_v, u_root = (float(apply_level(lv, x, g)) for lv in (from_v, from_root))
        assert u_root == pytest.approx(u_v, rel=1e-12, abs=1e-300)
    if fam in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        assert outers == {False, True}
