"""Feedback laws: linear Kx, finite time (contrmimo), hyperexponential (hypcon, Theorem 5) and
nearly fixed-time + hyperexponential (hypcon2, Corollary 1).

Every law is ``u = l^(delta - w_n) K D_w(l) y`` for a *gain level* (s = ln l, weights w, delta)
fixed by ln V and the branch, so that between V updates the closed loop is linear:
``z' = l^delta ((A + B K) z + B K D_w(l) noise)`` with ``z = D_w(l) x`` (MATH.md point 4).

=============================  ========  ============  ==========  ==========================
family                         branch    s = ln l      w           delta
=============================  ========  ============  ==========  ==========================
linear                         all       0             q           mu (irrelevant at l = 1)
finite_time                    all       -ln V         q           mu
hyperexponential               inner     ln rho(V)     q           mu
hyperexponential               outer     0 (u = Kx)    q           mu
hyperexponential_fixed_time    inner     ln rho(V)     q           mu
hyperexponential_fixed_time    outer     -ln V         p           -nu
=============================  ========  ============  ==========  ==========================

Corollary 1 as printed omits rho^(mu-1) on the inner branch and uses V^(1+nu) on the outer one.
The inner factor is restored (its proof follows Theorem 5, which needs it). For the outer one,
``Dbar(l) A = l^-nu A Dbar(l)`` and ``Dbar(l) B = l^(1+(n-1)nu) B`` with p_i = 1 + (i-1) nu, so
``Dbar(l)(Ax + Bu) = l^-nu (A + BK) Dbar(l) x`` needs ``u = V^(1 + n nu) K Dbar(1/V) x``: the
exponent is 1 + n nu, not 1 + nu (MATH.md point 5). tests/test_controllers.py checks the
Lyapunov decrease of Qbar2 along this law.

With V exact, finite_time and hyperexponential are the same function inside x'Px < 1
(MATH.md point 1): both are l^(mu-1) K D(l) x with the same root l.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from hyperjax.core.ilf import Family, Gains, dilate, fold_sum, log_rho, weight_structure
from hyperjax.core.plant import jnp_fixed_time_weights, jnp_weights


class GainLevel(NamedTuple):
    """What a V update fixes until the next one (the held "V" of a sampled controller).

    s: [] ln l; w: [n] dilation weights; delta: [] closed-loop time scale exponent (l^delta);
    log_v: [] ln V reported for metrics.
    """

    s: jnp.ndarray
    w: jnp.ndarray
    delta: jnp.ndarray
    log_v: jnp.ndarray


def gain_level(
    family: Family,
    log_v: jnp.ndarray,
    outer: jnp.ndarray,
    gains: Gains,
    log_l: jnp.ndarray | None = None,
) -> GainLevel:
    """Return the GainLevel of ``family`` for ln V [] on the branch ``outer`` [] (bool).

    ``log_l``: ln l [] of the active ILF branch at this V, where the V solver has it (the exact
    solver's root, ``Solve.log_l``). Every gain level's s is that ln l (0 on the HE outer
    branch, where u = Kx), so it saves recomputing ln rho(V) from ln V; the two agree to
    rounding (ln V is itself computed from that root).
    """
    n = weight_structure(gains)
    q = jnp_weights(n, gains.mu)
    zero = jnp.zeros_like(log_v)
    finite_log_v = jnp.where(jnp.isfinite(log_v), log_v, 0.0)
    if family == Family.LINEAR:
        return GainLevel(zero, q, gains.mu, log_v)
    if family == Family.FINITE_TIME:
        return GainLevel(-finite_log_v if log_l is None else log_l, q, gains.mu, log_v)
    if log_l is None:
        inner_s = log_rho(jnp.where(outer, 0.0, finite_log_v))
        outer_s = -finite_log_v
    else:
        inner_s = outer_s = log_l
    if family == Family.HYPEREXPONENTIAL:
        return GainLevel(jnp.where(outer, 0.0, inner_s), q, gains.mu, log_v)
    if family == Family.HYPEREXPONENTIAL_FIXED_TIME:
        p = jnp_fixed_time_weights(n, gains.nu)
        return GainLevel(
            jnp.where(outer, outer_s, inner_s),
            jnp.where(outer, p, q),
            jnp.where(outer, -gains.nu, gains.mu),
            log_v,
        )
    raise ValueError(f"unknown controller family {family!r}")


def apply_level(level: GainLevel, y: jnp.ndarray, gains: Gains) -> jnp.ndarray:
    """Return u = l^(delta - w_n) K D_w(l) y ([] for K [n], [m] for K [m, n]) at y [n]."""
    z = dilate(y, level.s, level.w)
    # K: [n] (one input, u scalar) or [m, n] (u [m])
    z = z if gains.K.ndim == 1 else z[None, :]
    u = jnp.exp((level.delta - level.w[-1]) * level.s) * fold_sum(gains.gain_scale * gains.K * z)
    # x = 0 gives V = 0 and u = 0 exactly (ln V = -inf carries no usable level)
    return jnp.where(jnp.isneginf(level.log_v), 0.0, u)


def feedback(
    family: Family, log_v: jnp.ndarray, outer: jnp.ndarray, y: jnp.ndarray, gains: Gains
) -> jnp.ndarray:
    """Return the control u [] of ``family`` at measurement y [n] for ln V and branch ``outer``.

    Example:
        >>> from hyperjax.core.solvers import ExactSolver
        >>> fam = Family.HYPEREXPONENTIAL
        >>> solver = ExactSolver()
        >>> st0 = solver.warm_start(solver.init(), fam, y, g)  # doctest: +SKIP
        >>> st, log_v, outer = solver.update(st0, fam, y, g, 0.0)  # doctest: +SKIP
        >>> u = feedback(Family.HYPEREXPONENTIAL, log_v, outer, y, g)  # doctest: +SKIP
    """
    return apply_level(gain_level(family, log_v, outer, gains), y, gains)


def parse_family(name: str) -> Family:
    """Return the Family named ``name``; raise with the allowed names otherwise."""
    try:
        return Family(name)
    except ValueError:
        allowed = ", ".join(f.value for f in Family)
        raise ValueError(f"unknown controller {name!r}; allowed: {allowed}") from None
