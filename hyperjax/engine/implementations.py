"""How a control law becomes the input of the plant: the implementation point of the step.

An implementation is a part (registered in ``IMPLEMENTATIONS``; the YAML levels of
``simulation.sampling`` are its names) with one method, ``control(level, z, gains, model,
law)``, evaluated on the controller's coordinates z at an update instant. It returns the gain
level to hold until the next update, the ILF input v and the state zeta whose pre-feedback
``F zeta`` the canonical form adds (``u = F zeta + G v``; zeta = z except for the schemes that
act on a predicted state). ``holds_input`` says whether the result is held until the next
update (a digital controller) or the law is evaluated at every step with only V held.

With K_h(x) = l^(delta - w_n) K D_w(l) the gain frozen at the level of the update, h the
sampling period and (A, B) the controller's model in its own coordinates (the chain, or the
block chain of the canonical form):

=============  ================================================================  ==========
name           input                                                             held
=============  ================================================================  ==========
lyapunov       u(t) = K_h(V_i) z(t): only V is sampled (Proposition 1)           no
zoh            explicit: u_k = K_h(z_k) z_k                                      yes
semi_implicit  u_k = K_h(z_k) (I - h (A + B K_h(z_k)))^-1 z_k  (HCS ``si_hpc``)  yes
implicit       u_k = K_h(z+) z+, z+ = (I - h (A + B K_h(z+)))^-1 z_k             yes
=============  ================================================================  ==========

Both implicit schemes are computed in the dilated coordinates, where the homogeneity
identities ``D_w(l) A D_w(l)^-1 = l^delta A`` and ``D_w(l) B K_h D_w(l)^-1 = l^delta B K``
turn the gain-dependent matrix into ``I - tau M`` with ``M = A + B K`` (fixed per trajectory)
and ``tau = h l^delta``: ``(I - h (A + B K_h))^-1 = D^-1 (I - tau M)^-1 D``. Near the origin
tau grows without bound while the matrix stays well conditioned after dividing by tau.

The implicit scheme's gain level solves one scalar equation in s = ln l,
``g(s) = ln(y(s)' P y(s)) = 0`` with ``y(s) = (I - h e^(delta s) M)^-1 D_w(e^s) z_k`` (that is,
``D_w(l) z+``): the predicted state lies on the level set of its own V. It is solved by a
fixed number of safeguarded Newton steps in log space (bracket kept, bisection or expansion
when Newton leaves it), started from the explicit root, and differentiated by the implicit
function theorem (a last Newton step whose slope is held constant). Existence: g(s) is
continuous, and implicit Euler of the frozen linear loop is a contraction in the P-norm
wherever P M + M' P <= 0, so g(s_explicit) <= 0; as s grows, ``D_w(e^s) z`` outgrows the
``1 / tau`` decay of the resolvent for mu < 1, so g changes sign. Uniqueness is what
Polyakov, Efimov and Brogliato (SIAM J. Control Optim. 2019) prove for the implicit Euler
scheme of homogeneous systems under the ILF's LMI; here it is checked on the tested states
(tests/test_implementations.py scans g for a single sign change).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from hyperjax.core.controllers import ControllerFamily, GainLevel, apply_level
from hyperjax.core.ilf import Gains, dilate, fold_max, fold_sum, outer_region
from hyperjax.core.ilf import log_v_of_log_l as _log_v_of_log_l
from hyperjax.core.plant import matvec

# Safeguarded Newton steps of the implicit scheme's level equation, from the explicit root.
# Measured against a 60-step root on 2460 states (|x| from 1e-20 to 1e20, skewed directions,
# h from 0.1 ms to 1 s, FT, HE, HE+FxT): 3 steps leave 1.5e-7, 4 leave 4.4e-15, 6 leave
# 1.7e-16 (rounding); 6 keep two steps of margin (tests/test_implementations.py checks 1e-12).
IMPLICIT_ITERATIONS = 6


class ControllerModel(NamedTuple):
    """The controller's model for the implicit schemes, fixed per trajectory.

    M: [n, n] ``A + B K`` of the (block) chain in the controller's coordinates, K with
    gain_scale; log_h: [] ln of the sampling period h [s].
    """

    M: jnp.ndarray
    log_h: jnp.ndarray


def solve_small(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Return x [n] with a x = b for a small a [n, n]: unrolled Gaussian elimination.

    Partial pivoting (the resolvent of a chain with a large tau has a zero where an unpivoted
    elimination would divide), branch-free and elementwise: no LAPACK call, so it fuses into
    the scan and shards freely (an eigvalsh custom call inside the scan hung sharded runs).
    """
    n = b.shape[0]
    idx = jnp.arange(n)
    for j in range(n):
        p = jnp.argmax(jnp.where(idx >= j, jnp.abs(a[:, j]), -1.0))
        perm = jnp.where(idx == j, p, jnp.where(idx == p, j, idx))
        a, b = a[perm], b[perm]
        f = jnp.where(idx > j, a[:, j] / a[j, j], 0.0)
        a = a - f[:, None] * a[j][None, :]
        b = b - f * b[j]
    x = jnp.zeros_like(b)
    for j in reversed(range(n)):
        # x[j] is still 0 and a[j, :j] is eliminated, so the sum runs over k > j only
        x = x.at[j].set((b[j] - fold_sum(a[j] * x)) / a[j, j])
    return x


def _resolvent(M: jnp.ndarray, sigma: jnp.ndarray, v: jnp.ndarray):
    """Return (r, c): (I - e^sigma M)^-1 v = r e^-c, overflow-free for any sigma = ln tau."""
    big = sigma > 0.0
    scale = jnp.exp(-jnp.abs(sigma))
    eye = jnp.eye(M.shape[0], dtype=M.dtype)
    # tau > 1: (I - tau M)^-1 = tau^-1 (I / tau - M)^-1
    mat = jnp.where(big, scale * eye - M, eye - scale * M)
    return solve_small(mat, v), jnp.where(big, sigma, 0.0)


def semi_implicit_point(level: GainLevel, z: jnp.ndarray, model: ControllerModel):
    """Return zeta = (I - h (A + B K_h))^-1 z [n] at the level's gain (dilated form)."""
    y = dilate(z, level.s, level.w)
    r, c = _resolvent(model.M, model.log_h + level.delta * level.s, y)
    return dilate(r * jnp.exp(-c), -level.s, level.w)


def _log_form(s, log_abs, sign, P, M, w, delta, log_h):
    """Return (g, y): g = ln(y' P y) for y = (I - h e^(delta s) M)^-1 D_w(e^s) z, y itself."""
    expo = log_abs + w * s
    top = fold_max(expo)
    r, c = _resolvent(M, log_h + delta * s, sign * jnp.exp(expo - top))
    pr = fold_sum(P * r[None, :])
    return 2.0 * (top - c) + jnp.log(fold_sum(r * pr)), r * jnp.exp(top - c)


def implicit_root(
    z: jnp.ndarray,
    P: jnp.ndarray,
    model: ControllerModel,
    w: jnp.ndarray,
    delta: jnp.ndarray,
    s0: jnp.ndarray,
    iterations: int = IMPLICIT_ITERATIONS,
) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Return (s, y): the root of the implicit scheme's level equation and y = D_w(e^s) z+.

    Args:
        z: [n] state at the update (not 0; callers mask the origin).
        P: [n, n] the ILF's matrix; model: the controller's M and ln h; w: [n] weights and
        delta: [] time-scale exponent of the branch; s0: [] starting guess (explicit root).
        iterations: static count of safeguarded Newton steps.
    Returns:
        ([] s, [n] y) with y' P y = 1 at the root.
    """
    log_abs = jnp.log(jnp.where(z == 0.0, 1.0, jnp.abs(z)))
    log_abs = jnp.where(z == 0.0, -jnp.inf, log_abs)
    sign = jnp.sign(z)
    stop = jax.lax.stop_gradient
    args = tuple(stop(a) for a in (log_abs, sign, P, model.M, w, delta, model.log_h))

    def g_and_slope(s):
        return jax.jvp(lambda ss: _log_form(ss, *args)[0], (s,), (jnp.ones_like(s),))

    def step(_, carry):
        s, lo, hi, reach = carry
        g, slope = g_and_slope(s)
        below = g < 0.0
        lo = jnp.where(below, s, lo)
        hi = jnp.where(below, hi, s)
        newton = s - g / slope
        # non-strict: at convergence the step rounds to s itself, which is a bracket end
        inside = jnp.isfinite(newton) & (newton >= lo) & (newton <= hi)
        # both ends known: bisect; one end only: step away from it, doubling each time
        both = jnp.isfinite(lo) & jnp.isfinite(hi)
        fallback = jnp.where(both, 0.5 * (lo + hi), jnp.where(below, s + reach, s - reach))
        expanded = ~inside & ~both
        return (
            jnp.where(inside, newton, fallback),
            lo,
            hi,
            jnp.where(expanded, 2.0 * reach, reach),
        )

    inf = jnp.full_like(s0, jnp.inf)
    s, _, _, _ = jax.lax.fori_loop(0, iterations, step, (stop(s0), -inf, inf, jnp.ones_like(s0)))
    s = stop(s)
    # implicit derivative: one Newton step whose slope is held, so ds = -dg / g_s at the root
    slope = g_and_slope(s)[1]
    s = s - _log_form(s, log_abs, sign, P, model.M, w, delta, model.log_h)[0] / stop(slope)
    return s, _log_form(s, log_abs, sign, P, model.M, w, delta, model.log_h)[1]


@dataclass(frozen=True)
class Implementation:
    """A way of turning the law into a sampled input (see the module table)."""

    name: ClassVar[str]
    title: ClassVar[str]
    holds_input: ClassVar[bool] = True
    needs_model: ClassVar[bool] = False
    solves_level: ClassVar[bool] = False  # returns a level of its own (else the one given)

    def control(self, level: GainLevel, z, gains: Gains, model, law: ControllerFamily):
        """Return (level to hold, v [] or [m], zeta [n]) at the update from z [n]."""
        raise NotImplementedError


@dataclass(frozen=True)
class VSampled(Implementation):
    name, title, holds_input = "lyapunov", "only V sampled: u(V_i, x(t))", False

    def control(self, level, z, gains, model, law):
        return level, apply_level(level, z, gains), z


@dataclass(frozen=True)
class Explicit(VSampled):
    """The same law at the update, held until the next one."""

    name, title, holds_input = "zoh", "explicit: u_k = u(x_k) held", True


@dataclass(frozen=True)
class SemiImplicit(Implementation):
    name, title, needs_model = "semi_implicit", "semi-implicit: K_h(x_k) (I - hA_cl)^-1 x_k", True

    def control(self, level, z, gains, model, law):
        zeta = semi_implicit_point(level, z, model)
        return level, apply_level(level, zeta, gains), zeta


@dataclass(frozen=True)
class Implicit(Implementation):
    name, title = "implicit", "implicit: K_h(x+) x+ of the implicit Euler step"
    needs_model = solves_level = True
    iterations: int = IMPLICIT_ITERATIONS

    def control(self, level, z, gains, model, law):
        at_origin = jnp.all(z == 0.0)
        z_safe = jnp.where(at_origin, jnp.ones_like(z), z)
        # the branch of the predicted state: its linear prediction (s = 0) against x'Px = 1
        r, c = _resolvent(model.M, model.log_h, z_safe)
        linear = r * jnp.exp(-c)
        outer = outer_region(law.family, linear, gains)
        w, delta, dilated = law.branch(outer, gains)
        s0 = jnp.where(dilated, level.s, 0.0)
        s, y = implicit_root(z_safe, gains.P, model, w, delta, s0, self.iterations)
        s = jnp.where(dilated, s, 0.0)
        y = jnp.where(dilated, y, linear)
        pr = matvec(gains.P, linear)
        log_v = jnp.where(
            dilated,
            _log_v_of_log_l(law.family, s, outer),
            0.5 * jnp.log(fold_sum(linear * pr)),
        )
        log_v = jnp.where(at_origin, -jnp.inf, log_v)
        new = GainLevel(s, w, delta, log_v)
        zeta = jnp.where(at_origin, z, dilate(y, -s, w))
        return new, apply_level(new, zeta, gains), zeta


IMPLEMENTATIONS: dict[str, Implementation] = {
    impl.name: impl for impl in (VSampled(), Explicit(), SemiImplicit(), Implicit())
}


def implementation(name: str) -> Implementation:
    """Return the registered implementation named ``name``; raise with the names otherwise."""
    impl = IMPLEMENTATIONS.get(name)
    if impl is None:
        raise ValueError(f"unknown implementation {name!r}; allowed: {', '.join(IMPLEMENTATIONS)}")
    return impl


__all__ = [
    "IMPLEMENTATIONS",
    "IMPLICIT_ITERATIONS",
    "ControllerModel",
    "Implementation",
    "implementation",
    "implicit_root",
    "semi_implicit_point",
    "solve_small",
]
