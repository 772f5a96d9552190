"""Chain of integrators (mimosys2), homogeneity weights and the dilation D(l).

Everything here is plain numpy (design time) or un-jitted pure JAX (run time).
Two identities drive every proof of the paper and are tested:
``D(l) A = l^mu A D(l)`` and ``D(l) B = l B``.
"""

from __future__ import annotations

import math

import jax.numpy as jnp
import numpy as np

from hyperjax.errors import InvalidParameterError


def check_order(n: int) -> int:
    """Return n if it is a valid chain length (an int >= 2), else raise."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise InvalidParameterError(f"n must be an integer >= 2 (chain length), got {n!r}")
    if n < 2:
        raise InvalidParameterError(
            f"n must be >= 2 (a chain of at least two integrators), got {n}"
        )
    return int(n)


def check_mu(mu: float) -> float:
    """Return mu as float if it lies in (0, 1], else raise."""
    try:
        value = float(mu)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"mu must be a real number in (0, 1], got {mu!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= 1.0:
        raise InvalidParameterError(f"mu must lie in (0, 1] (homogeneity degree), got {mu!r}")
    return value


def check_nu(nu: float) -> float:
    """Return nu as float if it is finite and > 0 (Corollary 1's weights), else raise."""
    try:
        value = float(nu)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"nu must be a real number > 0, got {nu!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise InvalidParameterError(f"nu must be finite and > 0 (fixed-time weights), got {nu!r}")
    return value


def check_finite(name: str, value: np.ndarray) -> np.ndarray:
    """Return value as a float64 array if every entry is finite, else raise."""
    arr = np.asarray(value, dtype=np.float64)
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must contain only finite numbers, got {arr!r}")
    return arr


def chain_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of the chain of n integrators: A the upper shift [n, n], B = e_n [n, 1].

    Example:
        >>> A, B = chain_matrices(3)
        >>> A[0, 1], B[2, 0]
        (1.0, 1.0)
    """
    n = check_order(n)
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def weights(n: int, mu: float) -> np.ndarray:
    """Return the homogeneity weights q_i = 1 + (n - i) mu, i = 1..n, as a [n] array."""
    n = check_order(n)
    mu = check_mu(mu)
    return 1.0 + (n - np.arange(1, n + 1)) * mu


def fixed_time_weights(n: int, nu: float) -> np.ndarray:
    """Return Corollary 1's weights p_i = 1 + (i - 1) nu, i = 1..n, as a [n] array."""
    n = check_order(n)
    nu = check_nu(nu)
    return 1.0 + np.arange(n) * nu


def weight_matrix(n: int, mu: float) -> np.ndarray:
    """Return H = diag(q) [n, n]."""
    return np.diag(weights(n, mu))


def jnp_weights(n: int, mu: jnp.ndarray) -> jnp.ndarray:
    """Traceable q(mu) for a dynamic mu: [n] array (no validation, for use under jit)."""
    return 1.0 + (n - jnp.arange(1, n + 1)) * mu


def jnp_fixed_time_weights(n: int, nu: jnp.ndarray) -> jnp.ndarray:
    """Traceable p(nu) for a dynamic nu: [n] array (no validation, for use under jit)."""
    return 1.0 + jnp.arange(n) * nu


def dilation(log_l: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """Return D(l) = diag(l^w) [n, n] from s = ln l, computed as exp(w s) (log space).

    Args:
        log_l: [] natural log of the dilation parameter l > 0.
        w: [n] weights (q for the ILF dilation, p for Corollary 1's).
    """
    return jnp.diag(jnp.exp(w * log_l))


def closed_loop_matrix(K: np.ndarray) -> np.ndarray:
    """Return A + B K [n, n] for a gain row K [n]."""
    K = np.asarray(K, dtype=np.float64).reshape(-1)
    A, B = chain_matrices(K.shape[0])
    return A + B @ K[None, :]
