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

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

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


@dataclass(frozen=True)
class ControllerFamily:
    """One feedback family: what a V update fixes (its GainLevel) and what the family needs.

    A family is a part: the rollout, the reference, the schema and the reports read it from
    ``CONTROLLERS`` and never branch on its name. Subclasses set the class attributes and
    implement ``level``.

    Attributes:
        name: the YAML / CSV name (``Family`` value: which ILF V refers to).
        short: the label of plots and tables ("FT", "HE", ...).
        title: one line for reports.
        color: its colour in every plot (matplotlib colour name).
        uses_v: whether the law depends on V at all (linear: no, so V solvers and Vmin do not
            apply to it and a sweep runs it once per solver-independent context).
    """

    name: ClassVar[str]
    short: ClassVar[str]
    title: ClassVar[str]
    color: ClassVar[str]
    uses_v: ClassVar[bool] = True

    @property
    def family(self) -> Family:
        """The ILF family (``hyperjax.core.ilf.Family``) this law is built on."""
        return Family(self.name)

    def level(self, log_v, outer, gains: Gains, log_l) -> GainLevel:
        """Return the GainLevel for ln V [] on branch ``outer`` [] (bool); see ``gain_level``."""
        raise NotImplementedError

    def branch(self, outer, gains: Gains):
        """Return (w [n], delta [], dilated [] bool) of the branch ``outer``: its weights, its
        time-scale exponent, and whether l varies there (False: l = 1, the law is u = Kx)."""
        raise NotImplementedError


def _finite(log_v):
    return jnp.where(jnp.isfinite(log_v), log_v, 0.0)


def _chain_weights(gains: Gains):
    return jnp_weights(weight_structure(gains), gains.mu)


@dataclass(frozen=True)
class LinearLaw(ControllerFamily):
    """u = K x: l = 1 on every branch."""

    name, short, title, color = "linear", "linear", "linear state feedback u = Kx", "0.45"
    uses_v = False

    def level(self, log_v, outer, gains, log_l):
        return GainLevel(jnp.zeros_like(log_v), _chain_weights(gains), gains.mu, log_v)

    def branch(self, outer, gains):
        return _chain_weights(gains), gains.mu, jnp.zeros_like(outer)


@dataclass(frozen=True)
class FiniteTimeLaw(ControllerFamily):
    """contrmimo: u = V^(1-mu) K D(1/V) x, l = 1/V everywhere."""

    name, short, title = "finite_time", "FT", "finite-time ILF control (l = 1/V)"
    color = "tab:blue"

    def level(self, log_v, outer, gains, log_l):
        s = -_finite(log_v) if log_l is None else log_l
        return GainLevel(s, _chain_weights(gains), gains.mu, log_v)

    def branch(self, outer, gains):
        return _chain_weights(gains), gains.mu, jnp.ones_like(outer)


@dataclass(frozen=True)
class HyperexponentialLaw(ControllerFamily):
    """hypcon (Theorem 5): l = rho(V) inside x'Px < 1, u = Kx outside."""

    name, short, title = "hyperexponential", "HE", "hyperexponential ILF control (Theorem 5)"
    color = "tab:red"

    def level(self, log_v, outer, gains, log_l):
        inner_s = log_rho(jnp.where(outer, 0.0, _finite(log_v))) if log_l is None else log_l
        return GainLevel(jnp.where(outer, 0.0, inner_s), _chain_weights(gains), gains.mu, log_v)

    def branch(self, outer, gains):
        return _chain_weights(gains), gains.mu, ~outer


@dataclass(frozen=True)
class HyperexponentialFixedTimeLaw(ControllerFamily):
    """hypcon2 (Corollary 1): rho(V) inside, the fixed-time law with weights p outside."""

    name, short, title = (
        "hyperexponential_fixed_time",
        "HE fixed-time",
        "nearly fixed-time + hyperexponential ILF control (Corollary 1)",
    )
    color = "tab:orange"

    def level(self, log_v, outer, gains, log_l):
        structure = weight_structure(gains)
        if log_l is None:
            inner_s = log_rho(jnp.where(outer, 0.0, _finite(log_v)))
            outer_s = -_finite(log_v)
        else:
            inner_s = outer_s = log_l
        return GainLevel(
            jnp.where(outer, outer_s, inner_s),
            jnp.where(outer, jnp_fixed_time_weights(structure, gains.nu), _chain_weights(gains)),
            jnp.where(outer, -gains.nu, gains.mu),
            log_v,
        )

    def branch(self, outer, gains):
        p = jnp_fixed_time_weights(weight_structure(gains), gains.nu)
        w = jnp.where(outer, p, _chain_weights(gains))
        return w, jnp.where(outer, -gains.nu, gains.mu), jnp.ones_like(outer)


# The registry of feedback families, in the order reports list them.
CONTROLLERS: dict[str, ControllerFamily] = {
    law.name: law
    for law in (LinearLaw(), FiniteTimeLaw(), HyperexponentialLaw(), HyperexponentialFixedTimeLaw())
}


def controller(name) -> ControllerFamily:
    """Return the registered family named ``name`` (a str or Family); raise with the names."""
    law = CONTROLLERS.get(str(name.value if isinstance(name, Family) else name))
    if law is None:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")
    return law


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
    return controller(family).level(log_v, outer, gains, log_l)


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
    return controller(name).family
