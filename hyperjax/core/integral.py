"""Integral action: the homogeneous PI of HCS Toolbox 0.2 (``hpic_design`` / ``e_hpic``) in the
ILF notation of ``hyperjax.core.ilf``, and the same construction for HE, HE+FxT and linear.

The plant with a matched disturbance d is ``x' = A x + B (u + d)``. The PI law is
``u = u_P + v``, ``v' = u_i``: u_P the family's proportional law (``apply_level``) and v the
integrator state, carried by the rollout. With ``e = v + d`` the closed loop is
``x' = A x + B u_P(x) + B e``, ``e' = u_i(x)`` (d constant), and e -> 0 means v -> -d.

HCS -> ILF translation (MATH.md point 12: HCS writes d(s) = expm(s Gd), nx its canonical
homogeneous norm, mu_H < 0 for finite time):

    HCS                                   ILF (finite time, l = 1/V)
    Gd                                    H = diag(q), q_i = 1 + (n - i) mu,  mu = -mu_H
    nx                                    V                 (d(-ln nx) = D(1/V) = D(l))
    d(-ln nx) x                           z = D(l) x        (z'Pz = 1: the unit sphere)
    u_h = nx^(1 + mu_H) K d(-ln nx) x     u_P = l^(mu - 1) K z          (contrmimo, K0 = 0)
    u_i = nx^(1 + 2 mu_H) Ki d(-ln nx) x  u_i = l^(2 mu - 1) Ki z / (z' P H z)
          / (x' d(-ln nx)' P Gd d(-ln nx) x)
    Ki = -B' P                            Ki = -B_c' P  (B_c the (block) chain's B: the rows
                                                         of P at the blocks' last states)

Derivation, for any ILF branch z = D_w(l) x, z'Pz = 1, with l = lam(V) decreasing in V and
the identities ``D_w(l) A = l^delta A D_w(l)``, ``D_w(l) B = l^(w_n) B``, law
``u_P = l^(delta - w_n) K z``. Implicit differentiation of Q(V, x) = z'Pz - 1 gives

    V' = (lam / -lam') [l^delta z'P(A + BK)z + l^(w_n) z'PBe] / (z' P W z),   W = diag(w).

Take ``U = G(V) + |e|^2 / 2`` with ``G(V) = l^(2 delta - 2 w_n) / (2 w_n - 2 delta)`` (G
increasing in V, G(0) = 0 for w_n > delta). Then ``G'(V) = l^(2 delta - 2 w_n) (-lam') / lam``
and the cross term ``G'(V) (lam / -lam') l^(w_n) z'PBe / (z'PWz) + e' u_i`` vanishes for

    u_i = l^(2 delta - w_n) Ki z / (z' P W z),   Ki = -B' P,                           (PI)

leaving ``U' = l^(3 delta - 2 w_n) z'P(A + BK)z / (z'PWz)``. For FT (w = q, w_n = 1, delta =
mu) this is HCS's integrand above, term for term. The same formula on each branch gives:

==========================  ========  ==============================  =====================
family                      branch    u_i                             U' <=
==========================  ========  ==============================  =====================
finite_time                 all       l^(2mu-1) Ki z / (z'PHz), l=1/V  -(a/2) l^(3mu-2)/z'PHz
hyperexponential            inner     same, l = rho(V)                -gamma l^(3mu-2)
hyperexponential, linear    outer     Ki x (w = 1, delta = 0, l = 1/V) -gamma x'PHx
hyperexponential_fixed_time outer     l^(-2nu-w_n) Ki z/(z'P Hbar z),  -gamma l^(-3nu-2w_n)
                                      l = 1/V, w = p, w_n = 1+(n-1)nu    z'PHz / z'P Hbar z
==========================  ========  ==============================  =====================

using the LMIs (MATH.md): FT ``P(A+BK) + (A+BK)'P <= -a P``; LMIHypC ``<= -gamma (PH + HP)``;
``PH + HP > 0`` (and ``P Hbar + Hbar P > 0`` for Corollary 1) so every denominator is > 0.
G is continuous across V = 1 once the outer branch's constant is chosen (rho(1) = 1), so U is
continuous and piecewise C^1; u_i itself jumps there (by the factor 1 / x'PHx or x'PHx /
x'P Hbar x), v stays continuous.

What is proven (continuous time, exact V, no sampling, noise or saturation, d constant):
U is non-increasing along the closed loop for every family, so (x, e) stays bounded, and U'
= 0 forces x = 0, hence B e = 0 and e = 0: (x, e) -> 0 by LaSalle's invariance principle
(applied to the piecewise smooth U; for HE the integrand is discontinuous across x'Px = 1,
so solutions are understood in Filippov's sense). For FT with mu < 1/2 the augmented loop is
homogeneous of degree -mu (weights q for x, 1 - mu for e) and continuous, so it is
finite-time stable (Bhat and Bernstein); at mu = 1/2 u_i is bounded but discontinuous at
x = 0. What is *not* proven: any rate for HE / HE+FxT PI (U' -> 0 as l -> oo for mu < 2/3,
so the argument gives no hyperexponential rate for the augmented state); the sampled,
noisy, saturated loop. tests/test_integral.py measures U along simulated trajectories.

HCS 0.2's ``e_hpic.m`` returns the integrand *without* the denominator x'd'P Gd d x that its
``hpic_design.m`` documents; only the documented form cancels the cross term above, so that
is the one implemented.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from hyperjax.core.canonical import last_rows
from hyperjax.core.controllers import GainLevel
from hyperjax.core.ilf import Gains, dilate, fold_sum, weight_structure
from hyperjax.core.plant import matvec


class IntegralState(NamedTuple):
    """The integrator of the PI law, carried by the rollout.

    v: [] or [m] integrator state (added to the ILF input); outer: [] bool, the ILF branch
    of the held gain level (it selects the integrand's branch, as the level selects the law's).
    """

    v: jnp.ndarray
    outer: jnp.ndarray


def integral_gain(gains: Gains) -> jnp.ndarray:
    """Return Ki = -B_c' P: [n] for one input, [m, n] for the blocks of a canonical form."""
    structure = weight_structure(gains)
    rows = last_rows((structure,) if isinstance(structure, int) else structure)
    ki = -gains.P[jnp.asarray(rows)]
    return ki[0] if gains.K.ndim == 1 else ki


def integrand(level: GainLevel, dilated: jnp.ndarray, z: jnp.ndarray, gains: Gains):
    """Return u_i ([] or [m]) of the PI law at z [n] for the held level (formula (PI) above).

    Args:
        level: the held GainLevel of the family's law (s = ln l, weights w, delta).
        dilated: [] bool, whether l varies on this branch (``ControllerFamily.branch``); where
            it does not (linear, HE outer: u_P = K x) the integrand is the linear PI's Ki z.
        z: [n] the controller's coordinates.
        gains: the design (P, K).

    Example:
        >>> lv = gain_level(Family.FINITE_TIME, log_v, outer, g)          # doctest: +SKIP
        >>> integrand(lv, jnp.asarray(True), z, g)                        # doctest: +SKIP
    """
    ki = integral_gain(gains)
    ki = ki if ki.ndim == 2 else ki[None, :]
    zd = dilate(z, level.s, level.w)
    # z' P W z with W = diag(w): the ILF's decrease rate denominator (> 0 by PH + HP > 0)
    den = fold_sum(zd * level.w * fold_sum(gains.P * zd[None, :]))
    scale = jnp.exp((2.0 * level.delta - level.w[-1]) * level.s)
    inner = scale * matvec(ki, zd) / den
    u_i = jnp.where(dilated, inner, matvec(ki, z))
    u_i = u_i[0] if gains.K.ndim == 1 else u_i
    # x = 0: V = 0, no level, u_i = 0 (as u_P)
    return jnp.where(jnp.isneginf(level.log_v), 0.0, u_i)


def conditional_integration(u_i, u_computed, push, u_max):
    """Return u_i, or 0 while the actuator saturates in the direction integration pushes.

    The anti-windup rule (conditional integration): the integrator stops when some input j
    has |u_j| > u_max and the integrator's contribution to it, ``push_j`` (G u_i in plant
    inputs), has the sign of u_j (integrating would drive it further into saturation).
    u_max = inf never freezes.

    Args:
        u_i: [] or [m] integrand (ILF inputs); u_computed: [] or [m] the computed control
        (plant inputs, before the actuator); push: its rate of change from integration alone;
        u_max: [] the saturation level.
    """
    winding = (jnp.abs(u_computed) > u_max) & (push * u_computed > 0.0)
    return jnp.where(jnp.any(winding), jnp.zeros_like(u_i), u_i)


def integrate(state: IntegralState, level, outer, z, gains, law, u_computed, to_input, u_max, dt):
    """Return the IntegralState after one step: v + dt u_i (forward Euler at the step rate).

    Args:
        state: the integrator before the step; level, outer: the held gain level and its
        branch; z: [n] the controller's coordinates; gains; law: the ControllerFamily;
        u_computed: the computed control (plant inputs); to_input: v -> its plant inputs
        (G v of the canonical form, identity on the chain); u_max: [] saturation level
        (inf: none); dt: the step [s].
    """
    u_i = integrand(level, law.branch(outer, gains)[2], z, gains)
    u_i = conditional_integration(u_i, u_computed, to_input(u_i), u_max)
    return IntegralState(state.v + dt * u_i, outer)


__all__ = ["IntegralState", "conditional_integration", "integral_gain", "integrand", "integrate"]
