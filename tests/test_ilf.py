"""ILF building blocks: exact powers of two, fusable max / min, power-of-two normalisation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyperjax.ilf import _pow2, fold_max, fold_min, pow2_normalize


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
