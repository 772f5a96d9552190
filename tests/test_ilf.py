"""ILF building blocks: exact powers of two, fusable max / min, power-of-two normalisation,
ln(e^l - 1) and the quadratic form."""

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

from hyperjax.core.ilf import (
    _pow2,
    fold_max,
    fold_min,
    log_expm1,
    log_rho,
    log_v_of_rho,
    pow2_normalize,
    quadratic_form,
)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_pow2_is_exact_over_the_normal_range_without_a_power_op(dtype):
    info = np.finfo(dtype)
    k = np.arange(info.minexp, info.maxexp, dtype=np.int32)
    got = np.asarray(jax.jit(lambda k: _pow2(k, dtype))(k))
    assert got.dtype == dtype
    np.testing.assert_array_equal(got, np.ldexp(np.ones((), dtype), k))
    # the point of writing the bits: no ``power`` op (~10 ns each) in the compiled step
    hlo = jax.jit(lambda k: _pow2(k, dtype)).lower(k).compile().as_text()
    assert " power(" not in hlo


def test_fold_max_and_fold_min_equal_the_reductions(rng):
    x = rng.standard_normal((64, 3))
    x[0] = [-np.inf, -np.inf, -np.inf]
    x[1] = [2.0, 2.0, -1.0]  # ties
    x[2] = [np.inf, 0.0, -np.inf]
    x[3] = [1.0, np.nan, 0.0]  # NaN propagates like jnp.max / jnp.min
    for fold, ref in ((fold_max, np.max), (fold_min, np.min)):
        got = np.asarray(fold(jnp.asarray(x)))
        np.testing.assert_array_equal(got, ref(x, axis=-1))
    assert fold_max(jnp.asarray([5.0])) == 5.0  # a single entry is itself


@pytest.mark.parametrize(
    "x",
    [
        [3e-300, -1e-305, 0.0],  # near underflow (XLA on CPU flushes subnormals to zero)
        [1e300, -2.5e307, 7.0],  # near overflow
        [0.75, -0.5, 0.125],  # already in [0.5, 1)
        [1e-200, 0.0, 3e-201],
    ],
)
def test_pow2_normalize_is_exact(x):
    x = np.asarray(x)
    x_hat, e = pow2_normalize(jnp.asarray(x))
    x_hat, e = np.asarray(x_hat), int(e)
    assert 0.5 <= np.max(np.abs(x_hat)) < 1.0
    np.testing.assert_array_equal(np.ldexp(x_hat, e), x)


def test_log_expm1_is_correctly_rounded_to_a_few_ulp_from_1e_300_to_1e_300():
    """One formula, l + ln(-expm1(-l)), against a 50-digit ln(e^l - 1) over 600 decades."""
    mpmath.mp.dps = 50
    ls = np.concatenate(
        [np.logspace(-300, -1, 120), np.linspace(0.05, 60.0, 240), np.logspace(1.8, 300, 120)]
    )
    got = np.asarray(jax.jit(log_expm1)(jnp.asarray(ls)))
    want = np.array([float(mpmath.log(mpmath.expm1(mpmath.mpf(v)))) for v in ls])
    assert np.all(np.isfinite(got))
    # ln(e^l - 1) crosses 0 at l = ln 2: an absolute floor of one ulp of ln 2 there
    err = np.abs(got - want) / np.maximum(np.abs(want), 1e-16)
    assert err.max() < 2e-15


def test_log_rho_and_its_inverse_round_trip_over_the_inner_branch():
    """ln V -> ln rho(V) -> ln V to 1e-14 absolute (relative for |ln V| > 1), 0 >= ln V >= -1e16."""
    log_v = -np.concatenate([[0.0], np.logspace(-12, 16, 200)])
    back = np.asarray(jax.jit(lambda v: log_v_of_rho(log_rho(v)))(jnp.asarray(log_v)))
    assert np.all(np.abs(back - log_v) <= 1e-14 * np.maximum(1.0, np.abs(log_v)))


def test_quadratic_form_equals_the_matrix_product(rng):
    for _ in range(20):
        n = int(rng.integers(2, 9))
        A = rng.normal(size=(n, n))
        P = A @ A.T + n * np.eye(n)
        z = rng.normal(size=n) * np.exp(rng.uniform(-5, 5))
        got = float(quadratic_form(jnp.asarray(z), jnp.asarray(P)))
        assert got == pytest.approx(float(z @ P @ z), rel=1e-14)
