import numpy as np
import pytest

from hyperjax.core.plant import (
    chain_matrices,
    check_finite,
    check_mu,
    dilation,
    fixed_time_weights,
    weights,
)
from hyperjax.errors import InvalidParameterError


@pytest.mark.parametrize("n", [2, 3, 5])
@pytest.mark.parametrize("mu", [0.2, 0.5, 1.0])
def test_dilation_identities(n, mu, rng):
    A, B = chain_matrices(n)
    q = weights(n, mu)
    for log_l in rng.normal(scale=3.0, size=5):
        D = np.asarray(dilation(log_l, q))
        l = np.exp(log_l)
        np.testing.assert_allclose(D @ A, l**mu * A @ D, rtol=1e-13, atol=0)
        np.testing.assert_allclose(D @ B, l * B, rtol=1e-13, atol=0)


def test_fixed_time_weights_commutation(rng):
    n, nu = 4, 0.3
    A, B = chain_matrices(n)
    p = fixed_time_weights(n, nu)
    l = 1.7
    D = np.asarray(dilation(np.log(l), p))
    np.testing.assert_allclose(D @ A, l**-nu * A @ D, rtol=1e-13)
    np.testing.assert_allclose(D @ B, l ** (1 + (n - 1) * nu) * B, rtol=1e-13)


def test_weights_values():
    np.testing.assert_allclose(weights(3, 0.5), [2.0, 1.5, 1.0])
    np.testing.assert_allclose(fixed_time_weights(3, 0.5), [1.0, 1.5, 2.0])


@pytest.mark.parametrize("n", [1, 0, -3, 2.5, "3", True])
def test_bad_order(n):
    with pytest.raises(InvalidParameterError, match="n must"):
        chain_matrices(n)


@pytest.mark.parametrize("mu", [0.0, -0.1, 1.5, float("nan"), float("inf"), "x"])
def test_bad_mu(mu):
    with pytest.raises(InvalidParameterError, match=r"mu must"):
        check_mu(mu)


def test_non_finite():
    with pytest.raises(InvalidParameterError, match="finite"):
        check_finite("x0", [1.0, np.nan])
