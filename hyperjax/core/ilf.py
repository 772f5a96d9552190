"""Implicit Lyapunov functions of the paper, written in log space.

Every ILF here has the form ``Q(V, x) = x' D_w(l) P D_w(l) x - 1`` for a weight vector w and a
scalar l that depends on V and on the branch:

=========================  ============  ==========================  ===================
family                     branch        weights w                   l(V)
=========================  ============  ==========================  ===================
finite_time (Q)            everywhere    q = 1 + (n - i) mu          1 / V
hyperexponential (Q1)      V <= 1        q                           rho(V)
hyperexponential (Q2)      V > 1         1 (all ones)                1 / V
fixed-time outer (Qbar2)   V > 1         p = 1 + (i - 1) nu          1 / V
=========================  ============  ==========================  ===================

with ``rho(V) = ln((V + e - 1) / V)``. We carry ``s = ln l`` and ``ln V``, never V itself:
under hyperexponential control V reaches 1e-(10^12) (MATH.md point 2).
"""

from __future__ import annotations

import functools
import math
from enum import StrEnum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from hyperjax.core.plant import jnp_fixed_time_weights, jnp_weights

LOG_E_MINUS_1 = math.log(math.e - 1.0)
# exp() overflows past 709; derivatives of a dilation beyond this are reported as inf-free caps
_EXP_CAP = 700.0


class Family(StrEnum):
    """Which controller / ILF family a computation refers to."""

    LINEAR = "linear"
    FINITE_TIME = "finite_time"
    HYPEREXPONENTIAL = "hyperexponential"
    HYPEREXPONENTIAL_FIXED_TIME = "hyperexponential_fixed_time"


class Gains(NamedTuple):
    """Dynamic (sweepable, differentiable) parameters of a design.

    P: [n, n] Lyapunov matrix; K: [n] gain row (one input) or [m, n] gain matrix;
    mu: [] homogeneity degree in (0, 1]; nu: [] Corollary 1's fixed-time weight increment
    (> 0, used only by that family); gain_scale: [] scalar multiplying K (1: the design).
    """

    P: jnp.ndarray
    K: jnp.ndarray
    mu: jnp.ndarray
    nu: jnp.ndarray
    gain_scale: jnp.ndarray

    # block lengths of the canonical form the design is for (None: one chain of length n).
    # Not a field: a class attribute of the type ``with_blocks`` returns, so it is static
    # under jit and vmap (the pytree keeps the type), like a static field of an equinox Module.
    blocks = None


@functools.cache
def _block_gains_type(blocks: tuple[int, ...]) -> type:
    return type(
        "BlockGains",
        (Gains,),
        {
            "__slots__": (),
            "__doc__": f"Gains of a design for the block chain of lengths {blocks}.",
            "blocks": blocks,
            "__reduce__": lambda self: (with_blocks, (Gains(*self), self.blocks)),
        },
    )


def with_blocks(gains: Gains, blocks) -> Gains:
    """Return ``gains`` marked with the block lengths (n_1..n_m) of its weights (static).

    One block (or None) is the chain: plain Gains, whose weights come from n alone.

    Example:
        >>> g = with_blocks(make_gains(P, K, 0.5), (3, 1))   # doctest: +SKIP
        >>> g.blocks                                         # doctest: +SKIP
        (3, 1)
    """
    if blocks is None or len(blocks) == 1:
        return Gains(*gains)
    return _block_gains_type(tuple(int(b) for b in blocks))(*gains)


def weight_structure(gains: Gains) -> int | tuple[int, ...]:
    """Return the static weight structure of a design: n (the chain) or its block lengths."""
    return gains.blocks if gains.blocks is not None else gains.K.shape[-1]


def make_gains(P, K, mu, nu=1.0, gain_scale=1.0) -> Gains:
    """Build Gains as float arrays (no validation; validate at the boundary with plant.check_*)."""
    dtype = jnp.result_type(float)
    return Gains(
        P=jnp.asarray(P, dtype=dtype),
        K=_gain_matrix(jnp.asarray(K, dtype=dtype)),
        mu=jnp.asarray(mu, dtype=dtype),
        nu=jnp.asarray(nu, dtype=dtype),
        gain_scale=jnp.asarray(gain_scale, dtype=dtype),
    )


def _gain_matrix(K: jnp.ndarray) -> jnp.ndarray:
    """K as [n] for one input (a row or a [1, n] matrix) or [m, n] for m > 1 inputs."""
    if K.ndim == 2 and K.shape[0] > 1:
        return K
    return K.reshape(-1)


def fold_sum(terms: jnp.ndarray) -> jnp.ndarray:
    """Sum the last axis left to right, element by element.

    A fixed summation order makes a vmapped rollout equal its single rollout bit for bit (a
    reduction op may be reordered when XLA vectorises it), and fuses into the loop body.
    """
    total = terms[..., 0]
    for i in range(1, terms.shape[-1]):
        total = total + terms[..., i]
    return total


def fold_max(terms: jnp.ndarray) -> jnp.ndarray:
    """Return the max over the last axis element by element (NaN if any entry is NaN).

    The same value as jnp.max, written as a chain of jnp.maximum so that XLA fuses it into
    its consumers instead of emitting a separate reduction kernel (inner loops of the step).
    """
    top = terms[..., 0]
    for i in range(1, terms.shape[-1]):
        top = jnp.maximum(top, terms[..., i])
    return top


def fold_min(terms: jnp.ndarray) -> jnp.ndarray:
    """Return the min over the last axis element by element (the fusable jnp.min)."""
    low = terms[..., 0]
    for i in range(1, terms.shape[-1]):
        low = jnp.minimum(low, terms[..., i])
    return low


def quadratic_form(z: jnp.ndarray, P: jnp.ndarray) -> jnp.ndarray:
    """Return z' P z = sum_i z_i (P z)_i as a fused elementwise expression.

    No matmul (XLA fuses elementwise folds into the loop body) and no n x n product array:
    the matrix-vector product first, n^2 + n multiplications instead of 2 n^2.
    """
    return fold_sum(z * fold_sum(P * z[None, :]))


@jax.custom_jvp
def dilate(x: jnp.ndarray, s: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """Return z = D_w(e^s) x, i.e. z_i = x_i l^{w_i}, without overflow for tiny x and huge l.

    Args:
        x: [n] state.
        s: [] ln l.
        w: [n] weights.
    Returns:
        [n] dilated state; x_i = 0 gives z_i = 0 for any finite s.
    """
    log_abs = jnp.log(jnp.where(x == 0.0, 1.0, jnp.abs(x)))
    return jnp.where(x == 0.0, 0.0, jnp.sign(x) * jnp.exp(log_abs + w * s))


@dilate.defjvp
def _dilate_jvp(primals, tangents):
    x, s, w = primals
    dx, ds, dw = tangents
    z = dilate(x, s, w)
    scale = jnp.exp(jnp.minimum(w * s, _EXP_CAP))
    return z, scale * dx + z * (w * ds + s * dw)


def log_rho(log_v: jnp.ndarray) -> jnp.ndarray:
    """Return ln rho(V), rho(V) = ln(1 + (e - 1)/V), from ln V (stable for ln V -> -inf)."""
    return jnp.log(jax.nn.softplus(LOG_E_MINUS_1 - log_v))


def log_expm1(l: jnp.ndarray) -> jnp.ndarray:
    """Return ln(e^l - 1) for l > 0 without overflow (large l) or cancellation (small l).

    ln(e^l - 1) = l + ln(1 - e^-l) with 1 - e^-l = -expm1(-l) taken without cancellation: one
    formula for every l > 0 (2 transcendental calls; a select of two branches took 4).
    """
    return l + jnp.log(-jnp.expm1(-l))


def log_v_of_rho(log_l: jnp.ndarray) -> jnp.ndarray:
    """Inverse of log_rho: ln V = ln(e - 1) - ln(e^l - 1) for l = e^{log_l}."""
    return LOG_E_MINUS_1 - log_expm1(jnp.exp(log_l))


def branch_weights(family: Family, outer: jnp.ndarray, gains: Gains) -> jnp.ndarray:
    """Return the ILF weights [n] of the active branch (outer: the V > 1 branch)."""
    n = weight_structure(gains)
    q = jnp_weights(n, gains.mu)
    if family == Family.HYPEREXPONENTIAL:
        return jnp.where(outer, jnp.ones_like(q), q)
    if family == Family.HYPEREXPONENTIAL_FIXED_TIME:
        return jnp.where(outer, jnp_fixed_time_weights(n, gains.nu), q)
    return q


def log_l_of_log_v(family: Family, log_v: jnp.ndarray, outer: jnp.ndarray) -> jnp.ndarray:
    """Return s = ln l(V) of the ILF branch selected by ``outer``."""
    if family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        return jnp.where(outer, -log_v, log_rho(jnp.where(outer, 0.0, log_v)))
    return -log_v


def log_v_of_log_l(family: Family, log_l: jnp.ndarray, outer: jnp.ndarray) -> jnp.ndarray:
    """Return ln V from s = ln l on the branch selected by ``outer`` (inverse of log_l_of_log_v)."""
    if family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        return jnp.where(outer, -log_l, log_v_of_rho(jnp.where(outer, 0.0, log_l)))
    return -log_l


def ilf_value(family: Family, log_v: jnp.ndarray, x: jnp.ndarray, gains: Gains) -> jnp.ndarray:
    """Return Q(V, x) = x' D_w(l(V)) P D_w(l(V)) x - 1 of the family's combined ILF.

    For the hyperexponential families the branch is V <= 1 (Q1) or V > 1 (Q2 or Qbar2), which
    is continuous across V = 1 because rho(1) = 1 (condition C5 of Theorem 4).

    Args:
        family: ILF family (linear has none; it is treated as finite_time).
        log_v: [] ln V.
        x: [n] state.
        gains: design parameters.
    Returns:
        [] Q, negative when V is larger than the root, positive when smaller.

    Example:
        >>> g = make_gains(PAPER_P, PAPER_K, 0.5)           # doctest: +SKIP
        >>> ilf_value(Family.HYPEREXPONENTIAL, 0.0, x, g)   # = x'Px - 1   # doctest: +SKIP
    """
    outer = log_v > 0.0
    s = log_l_of_log_v(family, log_v, outer)
    z = dilate(x, s, branch_weights(family, outer, gains))
    return quadratic_form(z, gains.P) - 1.0


def _pow2(k: jnp.ndarray, dtype) -> jnp.ndarray:
    """Return 2^k exactly for an int k in the normal exponent range of ``dtype``.

    Written as the bits of 2^k (biased exponent, zero mantissa): jnp.ldexp lowers to a
    ``power`` op, which cost ~10 ns per call in the rollout step (8 calls per step).
    """
    info = jnp.finfo(dtype)
    bits = jnp.int64 if info.bits == 64 else jnp.int32
    biased = jnp.asarray(k).astype(bits) + (info.maxexp - 1)
    return jax.lax.bitcast_convert_type(biased << info.nmant, dtype)


def pow2_normalize(x: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Return (x_hat, e) with x = x_hat 2^e exactly and max|x_hat| in [0.5, 1) (x_hat = 0 at 0).

    Scaling by a power of two is exact, so forms of x_hat equal those of x times 4^-e to the
    last bit (no overflow at 1e300, no underflow at 1e-300). jnp.frexp and jnp.ldexp return
    wrong results for subnormal numbers, so a subnormal max|x| is first lifted by
    2^(nmant + 2) (exact) and the scaling is two multiplications by normal powers of two.

    Args:
        x: [n] vector.
    Returns:
        ([n] x_hat, [] int32 e).
    """
    info = jnp.finfo(x.dtype)
    lift = info.nmant + 2
    m = fold_max(jnp.abs(x))
    sub = m < info.tiny
    _, e = jnp.frexp(jnp.where(sub, m * _pow2(lift, x.dtype), m))
    e = jnp.where(sub, e - lift, e)
    half = -e // 2
    x_hat = x * _pow2(half, x.dtype) * _pow2(-e - half, x.dtype)
    return x_hat, e


def pow2_scale(v: jnp.ndarray, e: jnp.ndarray) -> jnp.ndarray:
    """Return v 2^e by two multiplications by normal powers of two (exact unless v 2^e is not)."""
    half = e // 2
    return v * _pow2(half, v.dtype) * _pow2(e - half, v.dtype)


def outer_region(family: Family, x: jnp.ndarray, gains: Gains) -> jnp.ndarray:
    """Return True where x' P x >= 1 for the two-branch families, False otherwise.

    The form is taken of x scaled by a power of two and compared with the scaled threshold
    4^-e: x' P x itself overflows for |x| above ~1e154 (inf - inf gives NaN, read as inner).
    """
    if family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        x_hat, e = pow2_normalize(x)
        two_e = pow2_scale(jnp.ones((), x.dtype), e)
        # x'P x = form(x_hat) 2^e 2^e bit for bit; an overflow or underflow there is >= 1 or < 1
        return quadratic_form(x_hat, gains.P) * two_e * two_e >= 1.0
    return jnp.zeros((), dtype=bool)
