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
consistent     the first input of the n samples that take z_k to Q(z_k) z_k      yes
               (HCS ``c_hpc``; chain of integrators only, see below)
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

The consistent scheme (HCS Toolbox 0.2, ``c_hpc``; Polyakov, Efimov and Brogliato, SIAM J.
Control Optim. 2019) in the paper's notation (MATH.md point 12: n_HCS = 1/l, d(s) = D_w(e^s),
mu_HCS = -delta). In z = D_w(l) x and the time s with ds = l^delta dt the closed loop of the
branch is linear, dz/ds = F0 z with F0 = M + rho H, H = diag(w), where rho > 0 is any rate with
P F0 + F0' P <= 0 (then the P-unit sphere flows inward and l grows at least as fast as
l^-delta = l0^-delta - delta rho t, the finite-time bound). The scheme targets, n samples
ahead, the point the continuous loop's bound reaches: with c = delta rho n h l^delta,

    Q x = D_w(e^-(S + rho s)) e^(F0 s) D_w(e^S) x,   s = -ln(1 - c) / (rho delta),  S = ln l,

and Q = 0 (dead beat) once c >= 1, i.e. when the continuous bound settles within n h. The input
is the first of the n held inputs that take x_k there on the exact held-input model of the
chain, (Ad, Bd) over h: U = W^-1 (Q - Ad^n) x_k with W = [Bd, Ad Bd, .., Ad^(n-1) Bd], u_k the
entry that multiplies Ad^(n-1) Bd (receding horizon: recomputed at every sample). Every step is
exact to rounding: Ad, Bd are finite Taylor sums (A nilpotent), e^(F0 s) is a scaled-and-squared
Taylor series of degree 12 (truncation below 3e-18 after scaling to norm 1/4), and rho is the
largest rate with P F0 + F0' P <= 0, bisected on an unrolled Cholesky test (branch-free, no
LAPACK call in the scan). The linear branch (the linear law, HE outside x'Px < 1) takes rho = 0
and Q = e^(n h M): its exact n-step flow. What is proven there holds for SISO chains only: the
scheme is restricted to the chain plant (no canonical form: its pre-feedback F z would be held
too, so the chain's (Ad, Bd) would not be the model of the held loop) and to the families
whose dilated branch has the chain's weights and delta = mu (linear, FT, HE; HE+FxT's outer
branch would need a second rate for its weights p_i). Its conditioning: row i of W scales
like h^(n-i+1), so the target difference (Q - Ad^n) x_k, two O(|x|) terms, must cancel to
O(h^n |u|) in its first component: u carries a relative rounding error of about eps / h^n
(2e-7 at h = 1 ms, n = 3), the scheme's own conditioning, not this implementation's.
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


class DiscreteModel(NamedTuple):
    """What the consistent scheme fixes per trajectory (see the module docstring).

    rho: [] the rate of the dilated branch (largest with P F0 + F0' P <= 0); row: [n] last
    row of W^-1; row_ad: [n] (Ad^n)' row, so u_k = row . Q x_k - row_ad . x_k.
    """

    rho: jnp.ndarray
    row: jnp.ndarray
    row_ad: jnp.ndarray


class ControllerModel(NamedTuple):
    """The controller's model for the implicit schemes, fixed per trajectory.

    M: [n, n] ``A + B K`` of the (block) chain in the controller's coordinates, K with
    gain_scale; log_h: [] ln of the sampling period h [s]; discrete: the consistent scheme's
    DiscreteModel (None for the other schemes).
    """

    M: jnp.ndarray
    log_h: jnp.ndarray
    discrete: DiscreteModel | None = None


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


# Taylor degree of expm_small after scaling to norm <= 1/4: truncation below
# 4^-13 / 13! ~ 2.4e-18 relative
_EXPM_DEGREE = 12
# bisection steps of the consistent scheme's rate rho (to the last bits of a double)
RATE_ITERATIONS = 60


def _matmul(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """a @ b for small static sizes, elementwise (fuses into the scan)."""
    return fold_sum(a[:, None, :] * jnp.swapaxes(b, 0, 1)[None, :, :])


def expm_small(a: jnp.ndarray) -> jnp.ndarray:
    """Return e^a [n, n] for a small a: Taylor series after scaling by 2^-j, squared j times.

    j = ceil(log2 |a|_inf) + 2 (norm <= 1/4 after scaling); the squarings run as a loop of
    j iterations (a while loop: under vmap the batch's largest j), so the cost follows the
    norm, not a worst case.
    """
    norm = fold_max(fold_sum(jnp.abs(a)))
    j = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300))) + 2.0, 0.0, 1023.0)
    x = a * jnp.exp2(-j)
    eye = jnp.eye(a.shape[0], dtype=a.dtype)
    # Horner: I + x (I + x/2 (I + x/3 (...)))
    total = eye
    for k in range(_EXPM_DEGREE, 0, -1):
        total = eye + _matmul(x, total) / k
    return jax.lax.fori_loop(0, j.astype(jnp.int32), lambda _, e: _matmul(e, e), total)


def _positive_definite(a: jnp.ndarray) -> jnp.ndarray:
    """Whether a symmetric small a is positive definite: unrolled Cholesky, every pivot > 0."""
    n = a.shape[0]
    L = jnp.zeros_like(a)
    ok = jnp.ones((), bool)
    for j in range(n):
        d = a[j, j] - fold_sum(L[j] * L[j])
        ok = ok & (d > 0.0)
        root = jnp.sqrt(jnp.maximum(d, jnp.finfo(a.dtype).tiny))
        col = (a[:, j] - fold_sum(L * L[j][None, :])) / root
        L = L.at[:, j].set(
            jnp.where(jnp.arange(n) > j, col, jnp.where(jnp.arange(n) == j, root, 0.0))
        )
    return ok


def consistent_rate(P: jnp.ndarray, M: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """Return the largest rho with P (M + rho H) + (M + rho H)' P <= 0, H = diag(w), by
    bisection on the positive definiteness of -(P M + M' P) - rho (P H + H P); 0 if none."""
    N = -(P @ M + M.T @ P)
    G = P * w[None, :] + w[:, None] * P
    hi = jnp.min(jnp.diagonal(N) / jnp.diagonal(G))  # above it a diagonal entry is negative
    lo = jnp.zeros_like(hi)
    hi = jnp.maximum(hi, 0.0)

    def step(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        ok = _positive_definite(N - mid * G)
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    lo, _ = jax.lax.fori_loop(0, RATE_ITERATIONS, step, (lo, hi))
    return lo


def discrete_model(
    A: jnp.ndarray, B: jnp.ndarray, M: jnp.ndarray, P: jnp.ndarray, w: jnp.ndarray, log_h
) -> DiscreteModel:
    """Return the consistent scheme's DiscreteModel of the chain (A [n, n] nilpotent, B [n, 1])
    over h = e^log_h, for the dilated branch's weights w [n]."""
    n = A.shape[0]
    h = jnp.exp(log_h)
    aug = jnp.zeros((n + 1, n + 1), A.dtype).at[:n, :n].set(A).at[:n, n].set(B[:, 0]) * h
    # e^aug is a finite sum: aug is nilpotent of order n + 1
    e = jnp.eye(n + 1, dtype=A.dtype)
    term = e
    for k in range(1, n + 1):
        term = _matmul(term, aug) / k
        e = e + term
    ad, bd = e[:n, :n], e[:n, n]
    cols, col = [], bd
    for _ in range(n):
        cols.append(col)
        col = matvec(ad, col)
    W = jnp.stack(cols, axis=1)
    row = solve_small(W.T, jnp.zeros(n, A.dtype).at[-1].set(1.0))
    ad_n = e[:n, :n]
    for _ in range(n - 1):
        ad_n = _matmul(ad_n, ad)
    return DiscreteModel(consistent_rate(P, M, w), row, matvec(ad_n.T, row))


def consistent_target(
    level: GainLevel, z: jnp.ndarray, M: jnp.ndarray, rho, log_h, dilated
) -> jnp.ndarray:
    """Return Q z [n]: the consistent scheme's n-sample target from z (module docstring)."""
    n = z.shape[0]
    rho = jnp.where(dilated, rho, 0.0)
    S = jnp.where(dilated, level.s, 0.0)
    delta = level.delta
    log_nh = jnp.log(jnp.asarray(n, z.dtype)) + log_h
    log_c = jnp.log(jnp.maximum(delta * rho, jnp.finfo(z.dtype).tiny)) + log_nh + delta * S
    dead_beat = dilated & (log_c >= 0.0)
    c = jnp.exp(jnp.minimum(log_c, 0.0))
    rate = jnp.maximum(rho * delta, jnp.finfo(z.dtype).tiny)
    s = jnp.where(dilated, -jnp.log1p(-jnp.where(dead_beat, 0.5, c)) / rate, jnp.exp(log_nh))
    y = matvec(expm_small((M + rho * jnp.diag(level.w)) * s), dilate(z, S, level.w))
    target = dilate(y, -(S + rho * s), level.w)
    return jnp.where(dead_beat, 0.0, target)


@dataclass(frozen=True)
class Implementation:
    """A way of turning the law into a sampled input (see the module table)."""

    name: ClassVar[str]
    title: ClassVar[str]
    holds_input: ClassVar[bool] = True
    needs_model: ClassVar[bool] = False
    solves_level: ClassVar[bool] = False  # returns a level of its own (else the one given)
    # the scheme's model includes the chain's held-input model (the consistent scheme): the
    # chain plant only, and only the families listed
    needs_discrete: ClassVar[bool] = False
    families: ClassVar[tuple[str, ...] | None] = None  # None: every family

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


@dataclass(frozen=True)
class Consistent(Implementation):
    name, title = "consistent", "consistent: first input toward Q(x_k) x_k (HCS c_hpc)"
    needs_model = needs_discrete = True
    families = ("linear", "finite_time", "hyperexponential")

    def control(self, level, z, gains, model, law):
        outer = outer_region(law.family, z, gains)
        _, _, dilated = law.branch(outer, gains)
        d = model.discrete
        target = consistent_target(level, z, model.M, d.rho, model.log_h, dilated)
        v = fold_sum(d.row * target) - fold_sum(d.row_ad * z)
        v = jnp.where(jnp.all(z == 0.0), 0.0, v)
        return level, v, z


IMPLEMENTATIONS: dict[str, Implementation] = {
    impl.name: impl for impl in (VSampled(), Explicit(), SemiImplicit(), Implicit(), Consistent())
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
    "DiscreteModel",
    "Implementation",
    "consistent_rate",
    "consistent_target",
    "discrete_model",
    "expm_small",
    "implementation",
    "implicit_root",
    "semi_implicit_point",
    "solve_small",
]
