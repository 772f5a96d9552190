"""Lyapunov decrease inequalities evaluated on states (simulated or sampled), as margins.

For the hyperexponential control (Theorem 5 / Theorem 4):

- C6 inside x'Px < 1, in the proof's form:
  ``dQ1/dx f <= gamma V ((V + e - 1)/(e - 1)) rho(V)^(1+mu) dQ1/dV``;
- C7 outside: ``dQ2/dx f <= c2 V dQ2/dV`` with c2 = a / 2 (V = sqrt(x'Px) decays at a / 2 when
  x'(P A_cl + A_cl' P)x <= -a x'Px).

For the finite-time control (contrmimo): ``dQ/dx f <= -a l^mu`` with l = 1/V (the LMI with rate
a in P coordinates, at the root z'Pz = 1).

Each is returned as a relative margin ``(rhs - lhs) / |rhs|``: >= 0 where the inequality
holds, negative where it fails, NaN where it cannot be evaluated (a non-finite value anywhere,
e.g. NaN gains), +inf only at x = 0. The right-hand sides' factor V dQ/dV is evaluated as
dQ/d ln V, so states whose V underflows are still evaluated.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.controllers import feedback
from hyperjax.ilf import Family, Gains, ilf_value, log_rho
from hyperjax.solvers import ExactSolver


def _closed_loop_field(family: Family, x: jnp.ndarray, gains: Gains):
    solver = ExactSolver()
    state = solver.warm_start(solver.init(x.dtype), family, x, gains)
    _, log_v, outer = solver.update(state, family, x, gains, 0.0)
    u = feedback(family, log_v, outer, x, gains)
    return jnp.concatenate([x[1:], u[None]]), log_v


def _partials(family: Family, log_v, x, f, gains: Gains):
    """Return (dQ/dx f, dQ/d ln V) of the family's ILF at (V, x)."""
    dq_dx = jax.grad(lambda xx: ilf_value(family, log_v, xx, gains))(x)
    dq_dlogv = jax.grad(lambda lv: ilf_value(family, lv, x, gains))(log_v)
    return jnp.dot(dq_dx, f), dq_dlogv


@partial(jax.jit, static_argnums=0)
def _margins(family: Family, xs: jnp.ndarray, gains: Gains, rate: jnp.ndarray, c2: jnp.ndarray):
    def one(x):
        f, log_v = _closed_loop_field(family, x, gains)
        lhs, v_dq_dv = _partials(family, log_v, x, f, gains)
        if family == Family.FINITE_TIME:
            rhs = -rate * jnp.exp(-gains.mu * log_v)
        else:
            v = jnp.exp(jnp.minimum(log_v, 0.0))
            rho = jnp.exp(log_rho(jnp.minimum(log_v, 0.0)))
            inner = rate * (v + math.e - 1.0) / (math.e - 1.0) * rho ** (1.0 + gains.mu) * v_dq_dv
            rhs = jnp.where(log_v < 0.0, inner, c2 * v_dq_dv)
        margin = (rhs - lhs) / jnp.abs(rhs)
        # a margin that cannot be evaluated (NaN/inf from non-finite gains or an overflow) is
        # reported as NaN, never as +inf: it must not pass a ">= 0" check
        margin = jnp.where(jnp.isfinite(margin), margin, jnp.nan)
        return jnp.where(jnp.all(x == 0.0), jnp.inf, margin)

    return jax.vmap(one)(xs)


def decrease_margins(
    family: str | Family, xs, gains: Gains, *, rate: float, c2: float | None = None
):
    """Return the relative margin [m] of the family's decrease inequality at each state xs [m, n].

    Args:
        family: 'finite_time' or 'hyperexponential'.
        xs: [m, n] states (x = 0 gives +inf: nothing to decrease).
        gains: the design (P, K, mu).
        rate: a (finite time) or gamma (hyperexponential), e.g. from hyperjax.certify.
        c2: C7's constant outside the ellipsoid (hyperexponential only; required there):
            certificate.finite_time_rate / 2.
    Returns:
        [m] margins (>= 0: holds; NaN: not evaluable, which fails every ">= 0" check).

    Example:
        >>> cert = certify(P, K, 0.2)                                          # doctest: +SKIP
        >>> m = decrease_margins("hyperexponential", xs, gains, rate=cert.hyperexponential_rate,
        ...                      c2=cert.finite_time_rate / 2)               # doctest: +SKIP
    """
    family = Family(family)
    if family not in (Family.FINITE_TIME, Family.HYPEREXPONENTIAL):
        raise ValueError(f"decrease_margins covers finite_time and hyperexponential, not {family}")
    if family == Family.HYPEREXPONENTIAL and c2 is None:
        raise ValueError("hyperexponential margins need c2 (C7's constant: finite_time_rate / 2)")
    xs = jnp.asarray(np.asarray(xs, dtype=np.float64).reshape(-1, gains.K.shape[0]))
    return np.asarray(_margins(family, xs, gains, jnp.asarray(rate), jnp.asarray(c2 or 0.0)))


def worst_margin(family: str | Family, xs, gains: Gains, *, rate: float, c2: float | None = None):
    """Return (smallest margin, index of that state) over xs [m, n]; NaN (and the index of the
    first NaN) if any margin is NaN, so that a state that cannot be evaluated is never hidden."""
    margins = decrease_margins(family, xs, gains, rate=rate, c2=c2)
    i = int(np.argmin(margins))
    return float(margins[i]), i
