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

A general plant (A, B) is evaluated through its canonical form (``hyperjax.core.canonical``): the
states x are mapped to z = T^-1 x, the law is v = K(V) z with the block weights and
u = F z + G v, and the field is z' = T^-1 (A x + B u), the real plant's, so the margins check
T, F, G as well as the design.
"""

from __future__ import annotations

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.core.canonical import CanonicalForm, canonical_form
from hyperjax.core.controllers import feedback
from hyperjax.core.ilf import Family, Gains, ilf_value, log_rho, with_blocks
from hyperjax.core.plant import LinearPlant, input_vector, matvec
from hyperjax.core.solvers import ExactSolver


def _closed_loop_field(family: Family, x: jnp.ndarray, gains: Gains):
    solver = ExactSolver()
    state = solver.warm_start(solver.init(x.dtype), family, x, gains)
    _, log_v, outer = solver.update(state, family, x, gains, 0.0)
    u = feedback(family, log_v, outer, x, gains)
    return jnp.concatenate([x[1:], u[None]]), log_v


def _canonical_field(family: Family, x, gains: Gains, plant: LinearPlant, cf: CanonicalForm):
    """Return (z, z' = T^-1 (A x + B u), ln V) with u = F z + G K(V) z, z = T^-1 x."""
    t_inv = jnp.asarray(cf.T_inv, dtype=x.dtype)
    z = matvec(t_inv, x)
    solver = ExactSolver()
    state = solver.warm_start(solver.init(x.dtype), family, z, gains)
    _, log_v, outer = solver.update(state, family, z, gains, 0.0)
    v = jnp.reshape(feedback(family, log_v, outer, z, gains), (cf.m,))
    u = matvec(jnp.asarray(cf.F, x.dtype), z) + matvec(jnp.asarray(cf.G, x.dtype), v)
    u = u[0] if plant.m == 1 else u
    f_x = matvec(jnp.asarray(plant.A, x.dtype), x) + input_vector(jnp.asarray(plant.B, x.dtype), u)
    return z, matvec(t_inv, f_x), log_v


def _partials(family: Family, log_v, x, f, gains: Gains):
    """Return (dQ/dx f, dQ/d ln V) of the family's ILF at (V, x)."""
    dq_dx = jax.grad(lambda xx: ilf_value(family, log_v, xx, gains))(x)
    dq_dlogv = jax.grad(lambda lv: ilf_value(family, lv, x, gains))(log_v)
    return jnp.dot(dq_dx, f), dq_dlogv


@partial(jax.jit, static_argnums=(0, 5))
def _margins(
    family: Family,
    xs: jnp.ndarray,
    gains: Gains,
    rate: jnp.ndarray,
    c2: jnp.ndarray,
    coords: tuple[LinearPlant, CanonicalForm] | None,
):
    def one(x):
        if coords is None:
            f, log_v = _closed_loop_field(family, x, gains)
            z = x
        else:
            z, f, log_v = _canonical_field(family, x, gains, *coords)
        lhs, v_dq_dv = _partials(family, log_v, z, f, gains)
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
    family: str | Family,
    xs,
    gains: Gains,
    *,
    rate: float,
    c2: float | None = None,
    plant: LinearPlant | None = None,
    canonical: CanonicalForm | None = None,
):
    """Return the relative margin [m] of the family's decrease inequality at each state xs [m, n].

    Args:
        family: 'finite_time' or 'hyperexponential'.
        xs: [m, n] states (x = 0 gives +inf: nothing to decrease), in the plant's coordinates.
        gains: the design (P, K, mu); for a general plant, the canonical-form design (K [m, n]
            over z, as from ``hyperjax.design.lmi`` with ``blocks``).
        rate: a (finite time) or gamma (hyperexponential), e.g. from hyperjax.design.certify.
        c2: C7's constant outside the ellipsoid (hyperexponential only; required there):
            certificate.finite_time_rate / 2.
        plant: the plant (A, B) the states belong to; None: the chain of n integrators.
        canonical: its canonical form (default: ``canonical_form(plant)`` for a plant other
            than the chain); the ILF is evaluated at z = T^-1 x.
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
    coords = None
    if canonical is not None or (plant is not None and not plant.is_chain):
        if plant is None:
            raise ValueError("a canonical form needs its plant (plant=LinearPlant.of(A, B))")
        canonical = canonical_form(plant) if canonical is None else canonical
        if canonical.residuals(plant.A, plant.B) > 1e-8:
            raise ValueError("canonical is not the canonical form of plant (residual > 1e-8)")
        coords = (plant, canonical)
        gains = with_blocks(gains, canonical.indices)
    n = gains.K.shape[-1]
    xs = jnp.asarray(np.asarray(xs, dtype=np.float64).reshape(-1, n))
    return np.asarray(
        _margins(family, xs, gains, jnp.asarray(rate), jnp.asarray(c2 or 0.0), coords)
    )


def worst_margin(
    family: str | Family,
    xs,
    gains: Gains,
    *,
    rate: float,
    c2: float | None = None,
    plant: LinearPlant | None = None,
    canonical: CanonicalForm | None = None,
):
    """Return (smallest margin, index of that state) over xs [m, n]; NaN (and the index of the
    first NaN) if any margin is NaN, so that a state that cannot be evaluated is never hidden."""
    margins = decrease_margins(
        family, xs, gains, rate=rate, c2=c2, plant=plant, canonical=canonical
    )
    i = int(np.argmin(margins))
    return float(margins[i]), i
