"""Solvers for the implicit Lyapunov function V(x): exact (in log space) and Remark 1's.

Both share one interface so a rollout switches between them by configuration:

    state = solver.init(dtype)                      # SolverState(a, b)
    state = solver.warm_start(state, family, x0, gains)   # exact: a cold solve at x0
    state, log_v, outer = solver.update(state, family, y, gains, v_min)
    state, log_v, outer, log_l = solver.solve(state, family, y, gains, v_min)  # + ln l

``solve`` also returns ln l of the active ILF branch where the solver has it (the exact
solver's root), so that the feedback law need not recompute it from ln V
(``controllers.gain_level(..., log_l=log_l)``); the paper solver returns None there.

``exact`` solves ``x' D_w(l) P D_w(l) x = 1`` for ``s = ln l`` by a fixed number of branch-free
steps inside the (normus) bracket: safeguarded Newton warm-started from the previous update
(default), or bisection polished by one Newton step. It is differentiated by the implicit
function theorem. ``paper`` is Remark 1's recurrent bisection: a state machine in V-space
whose bracket (a, b) persists between control updates, comparing either the family's combined
ILF (default) or, with ``recursion='printed'``, D(rho(V)) for every V exactly as printed.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from hyperjax.core.ilf import (
    Family,
    Gains,
    branch_weights,
    dilate,
    fold_max,
    fold_min,
    fold_sum,
    log_l_of_log_v,
    log_v_of_log_l,
    outer_region,
    quadratic_form,
)
from hyperjax.errors import InvalidParameterError, NotDifferentiableError

# Bisection steps of the exact solver: the (normus) bracket in s is at most ~ln(cond P) wide
# for moderate |x| and a few hundred wide at |x| ~ 1e-300; 2^-64 of that is below ulp(s).
DEFAULT_EXACT_ITERATIONS = 64
# Safeguarded Newton: ln F is nearly linear in s; 6 steps reached the root from the middle of
# the widest bracket (|x| from 1e-300 to 1e300) to 1e-14 in l, so a cold start gets 12. In a
# rollout every update is warm-started from the previous one (quadratic convergence from a
# nearby s; at x'Px = 1 both HE branches have s = 0), and 4 steps per update suffice.
COLD_NEWTON_ITERATIONS = 12
DEFAULT_NEWTON_ITERATIONS = 4
# Relative margin on the (normus) bracket so that rounding never excludes the root.
_BRACKET_MARGIN = 1e-6


class SolverState(NamedTuple):
    """Persistent V-solver state (Remark 1's bracket in V-space; unused by the exact solver).

    a: [] lower end of the bracket, floored at Vmin; b: [] upper end, the reported V.
    """

    a: jnp.ndarray
    b: jnp.ndarray


class Solve(NamedTuple):
    """One V update: the new state, ln V [], the branch ``outer`` [] (bool), and ln l [] of the
    active ILF branch at that V (the exact solver's root; None where a solver has none)."""

    state: SolverState
    log_v: jnp.ndarray
    outer: jnp.ndarray
    log_l: jnp.ndarray | None


def spectral_bounds(P: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Return (lower bound of lambda_min, upper bound of lambda_max) of an SPD P [n, n].

    trace(P) >= lambda_max and det(P) = prod lambda_i <= lambda_min lambda_max^(n-1) give
    lambda_min >= det(P) / trace(P)^(n-1); det(P) comes from an unrolled Cholesky. No LAPACK
    call: an eigvalsh custom call inside the scan hung sharded CPU runs (2 host devices), and
    these elementwise bounds fuse into the loop.
    """
    n = P.shape[0]
    L = [[None] * n for _ in range(n)]
    log_det = jnp.zeros((), dtype=P.dtype)
    for j in range(n):
        d = P[j, j] - sum((L[j][k] * L[j][k] for k in range(j)), jnp.zeros((), dtype=P.dtype))
        d = jnp.maximum(d, jnp.finfo(P.dtype).tiny)  # P > 0 is a precondition (certified)
        L[j][j] = jnp.sqrt(d)
        log_det = log_det + jnp.log(d)
        for i in range(j + 1, n):
            acc = P[i, j] - sum((L[i][k] * L[j][k] for k in range(j)), jnp.zeros((), dtype=P.dtype))
            L[i][j] = acc / L[j][j]
    trace = fold_sum(jnp.diagonal(P))
    return jnp.exp(log_det - (n - 1) * jnp.log(trace)), trace


def _bracket(x: jnp.ndarray, P: jnp.ndarray, w: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Return (s_lo, s_hi) enclosing the root of x' D_w(e^s) P D_w(e^s) x = 1 (from normus)."""
    eig = jax.lax.stop_gradient(jnp.stack(spectral_bounds(P)))
    # ln |x|^2 by scaling with max|x_i|: x_i^2 underflows already at |x| ~ 1e-160
    x_max = fold_max(jnp.abs(x))
    log_x2 = 2.0 * jnp.log(x_max) + jnp.log(fold_sum((x / x_max) ** 2))
    c_max = -(jnp.log(eig[-1]) + log_x2)  # from lambda_max |x|^2 max_i l^(2 w_i) >= 1
    c_min = -(jnp.log(eig[0]) + log_x2)  # from lambda_min |x|^2 min_i l^(2 w_i) <= 1
    # c / (2 w) as c times 0.5 / w: the reciprocals are loop invariants of a rollout (the
    # weights are), and the bracket is snapped outward below, so the rounding never matters
    half_lo, half_hi = 0.5 / fold_min(w), 0.5 / fold_max(w)
    s_lo = c_max * jnp.where(c_max >= 0.0, half_hi, half_lo)
    s_hi = c_min * jnp.where(c_min >= 0.0, half_lo, half_hi)
    pad = _BRACKET_MARGIN * (1.0 + jnp.abs(s_lo) + jnp.abs(s_hi))
    # snap outward to a 1/16 grid: the last-bit noise of log() (which differs between fused
    # and unfused XLA kernels) then never changes the bisection sequence, so a vmapped solve
    # equals the single solve bit for bit
    return jnp.floor(16.0 * (s_lo - pad)) / 16.0, jnp.ceil(16.0 * (s_hi + pad)) / 16.0


def _residual(s, x, P, w):
    z = dilate(x, s, w)
    return quadratic_form(z, P) - 1.0


class _LogState(NamedTuple):
    """Loop invariants of a root solve: ln|x_i| (-inf where x_i = 0) and sign(x_i)."""

    log_abs: jnp.ndarray
    sign: jnp.ndarray


def _log_state(x) -> _LogState:
    log_abs = jnp.log(jnp.where(x == 0.0, 1.0, jnp.abs(x)))
    return _LogState(jnp.where(x == 0.0, -jnp.inf, log_abs), jnp.sign(x))


def _log_form(s, x, P, w):
    """Return (ln F, d ln F / ds) of F(s) = x' D_w(e^s) P D_w(e^s) x, overflow-free.

    z is scaled by its largest entry before the form is taken: far from the root z_i l^w_i
    overflows, and terms of both signs would give inf - inf. ``x`` may be given as its
    _LogState, computed once per solve.
    """
    ls = x if isinstance(x, _LogState) else _log_state(x)
    expo = ls.log_abs + w * s
    top = fold_max(expo)
    z_hat = ls.sign * jnp.exp(expo - top)
    # F = z'Pz = sum_i z_i (Pz)_i and dF/ds = sum_ij P_ij z_i z_j (w_i + w_j) = 2 sum_i w_i z_i
    # (Pz)_i for symmetric P: one matrix-vector product instead of two n x n forms
    pz = fold_sum(P * z_hat[None, :])
    form = fold_sum(z_hat * pz)
    slope = 2.0 * fold_sum(w * z_hat * pz) / form
    return 2.0 * top + jnp.log(form), slope


METHODS = ("bisection", "newton")
# Remark 1's comparisons: the family's combined ILF, or D(rho(V)) for every V as printed
RECURSIONS = ("combined", "printed")


def _bisection(x, P, w, lo, hi, iterations):
    def step(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        below = _log_form(mid, x, P, w)[0] < 0.0
        return jnp.where(below, mid, lo), jnp.where(below, hi, mid)

    lo, hi = jax.lax.fori_loop(0, iterations, step, (lo, hi))
    s = 0.5 * (lo + hi)
    # one Newton step on ln F(s) = 0, kept only if it stays inside the final bracket
    log_f, slope = _log_form(s, x, P, w)
    newton = s - log_f / slope
    return jnp.where((newton >= lo) & (newton <= hi), newton, s)


def _safeguarded_newton(x, P, w, lo, hi, iterations, warm):
    """Newton on ln F(s) = 0 inside a shrinking bracket; a bisection step whenever Newton leaves it.

    ln F is a log-sum-exp of lines in s with slopes 2 w_i, so Newton converges in a few steps
    from anywhere in the bracket, quadratically near the root; a warm start inside the bracket
    (the previous update's s) saves most of them.
    """
    start = jnp.where(jnp.isfinite(warm) & (warm > lo) & (warm < hi), warm, 0.5 * (lo + hi))

    def step(_, carry):
        s, lo, hi, clipped = carry
        log_f, slope = _log_form(s, x, P, w)
        below = log_f < 0.0
        lo = jnp.where(below, s, lo)
        hi = jnp.where(below, hi, s)
        newton = s - log_f / slope
        # non-strict: at convergence the step rounds to s itself, which is a bracket end
        inside = (newton >= lo) & (newton <= hi)
        # far from the root ln F has the slope of one branch of weights, so Newton lands just
        # past the (normus) end on the other side of the root: the first time, try that end
        # (it is next to the root); after that, bisect (two ends tried in turn could cycle)
        fallback = jnp.where(clipped, 0.5 * (lo + hi), jnp.clip(newton, lo, hi))
        return jnp.where(inside, newton, fallback), lo, hi, clipped | ~inside

    no = jnp.zeros((), dtype=bool)
    s, _, _, _ = jax.lax.fori_loop(0, iterations, step, (start, lo, hi, no))
    return s


@partial(jax.custom_jvp, nondiff_argnums=(3, 4))
def log_dilation_root(
    x: jnp.ndarray,
    P: jnp.ndarray,
    w: jnp.ndarray,
    iterations: int,
    method: str = "bisection",
    warm: jnp.ndarray | float = jnp.nan,
) -> jnp.ndarray:
    """Return s = ln l solving x' D_w(l) P D_w(l) x = 1; 0 for x = 0 (callers mask that case).

    Fixed-count, branch-free iterations (vmap friendly) inside the (normus) bracket: plain
    bisection followed by one Newton step (``method='bisection'``), or safeguarded Newton from
    an optional warm start (``method='newton'``). The derivative is the implicit-function one,
    exact at the root, whatever the method.

    Args:
        x: [n] state.
        P: [n, n] symmetric positive definite.
        w: [n] positive weights.
        iterations: static iteration count.
        method: 'bisection' or 'newton' (static).
        warm: [] starting guess for s (newton only; ignored when NaN or outside the bracket).
    Returns:
        [] s.

    Example:
        >>> s = log_dilation_root(jnp.array([1e-6, 0.0, 0.0]), P, q, 64)   # doctest: +SKIP
    """
    is_zero = jnp.all(x == 0.0)
    x_safe = jnp.where(is_zero, jnp.ones_like(x), x)
    lo, hi = _bracket(x_safe, P, w)
    # _log_state(x_safe) written from x itself: the same ln|x_i| as dilate(x, ...) takes,
    # which XLA then computes once per step for the solver and the feedback law
    logs = _log_state(x)
    logs = _LogState(jnp.where(is_zero, 0.0, logs.log_abs), jnp.where(is_zero, 1.0, logs.sign))
    if method == "bisection":
        s = _bisection(logs, P, w, lo, hi, iterations)
    elif method == "newton":
        s = _safeguarded_newton(logs, P, w, lo, hi, iterations, jax.lax.stop_gradient(warm))
    else:
        raise InvalidParameterError(f"root method must be one of {METHODS}, got {method!r}")
    return jnp.where(is_zero, 0.0, s)


@log_dilation_root.defjvp
def _log_dilation_root_jvp(iterations, method, primals, tangents):
    x, P, w, warm = primals
    dx, dP, dw, _ = tangents
    s = log_dilation_root(x, P, w, iterations, method, warm)
    # implicit function theorem on F(s; x, P, w) = 1: ds = -dF / (dF/ds)
    _, dF = jax.jvp(lambda xx, PP, ww: _residual(s, xx, PP, ww), (x, P, w), (dx, dP, dw))
    z = dilate(x, s, w)
    dF_ds = fold_sum(fold_sum(P * z[:, None] * z[None, :] * (w[:, None] + w[None, :])))
    is_zero = jnp.all(x == 0.0)
    ds = jnp.where(is_zero, 0.0, -dF / jnp.where(is_zero, 1.0, dF_ds))
    return s, ds


@dataclass(frozen=True)
class VSolver:
    """The interface of a V solver (a part of the step; registered in ``SOLVERS``).

    A solver is a small immutable object whose static fields (iteration counts, methods) fix
    the compiled program; its persistent state is a ``SolverState`` in the rollout's carry:

    - ``init(dtype) -> SolverState``; ``warm_start(state, family, x0, gains) -> SolverState``;
    - ``solve(state, family, y, gains, v_min) -> Solve`` (new state, ln V, branch, ln l or
      None); ``update`` returns the first three.

    Class attributes: ``has_floor`` (V is clamped at Vmin, so floor metrics apply) and, as
    fields of each subclass, ``name`` (its YAML name) and ``differentiable``.
    """

    has_floor: ClassVar[bool] = False

    def init(self, dtype=None) -> SolverState:
        raise NotImplementedError

    def warm_start(self, state: SolverState, family: Family, x: jnp.ndarray, gains: Gains):
        raise NotImplementedError

    def solve(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        raise NotImplementedError

    def update(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Return (state, ln V [], outer []) for measurement y [n]."""
        return self.solve(state, family, y, gains, v_min)[:3]


@dataclass(frozen=True)
class ExactSolver(VSolver):
    """Exact V: s = ln l solved by a fixed count of steps per update.

    method: 'bisection' (a fixed count of halvings of the (normus) bracket, then one Newton
        step; 64 resolve s over any float64 state) or 'newton' (safeguarded Newton inside the
        same bracket, warm-started from the previous update's s).
    iterations: static iteration count per update (default: 64 for bisection, 4 for newton;
        ``warm_start`` primes the first update with a 12-step cold solve). The 4 Newton steps
        keep s within 1e-12 of the 64-bisection root (3e-15 measured) where the measurement
        moves little between updates: the standard benchmark case, noise redrawn every step,
        V sampled every 25 steps (3 steps leave 4e-8 there). Where the measurement jumps (noise
        held over 10 steps at power 1e-5, the benchmark's noise-and-delay case: s moves by up
        to 2.5 between updates over 256 trajectories x 2000 steps), 4 steps leave up to 2.7e-9
        in 0.27 % of the updates and 5 steps stay within 1e-12; give ``iterations=5`` there.
    The state carries the previous s in ``a`` (the warm start) and V in ``b``.
    """

    iterations: int | None = None
    method: str = "newton"
    name: str = "exact"
    differentiable: bool = True
    has_floor: ClassVar[bool] = False  # V is solved, never clamped (Vmin does not apply)

    def __post_init__(self):
        if self.method not in METHODS:
            raise InvalidParameterError(
                f"exact solver method must be one of {METHODS}, got {self.method!r}"
            )
        if self.iterations is None:
            default = (
                DEFAULT_EXACT_ITERATIONS
                if self.method == "bisection"
                else DEFAULT_NEWTON_ITERATIONS
            )
            object.__setattr__(self, "iterations", default)
        if not isinstance(self.iterations, int) or self.iterations < 1:
            raise InvalidParameterError(
                f"exact solver iterations must be an integer >= 1, got {self.iterations!r}"
            )

    def init(self, dtype=None) -> SolverState:
        """Return SolverState(a=NaN: no warm start yet, b=1)."""
        one = jnp.ones((), dtype=dtype or jnp.result_type(float))
        return SolverState(jnp.full_like(one, jnp.nan), one)

    def warm_start(self, state: SolverState, family: Family, x: jnp.ndarray, gains: Gains):
        """Return ``state`` primed with a cold solve at x (rollouts call it once, on x0)."""
        if family == Family.LINEAR or self.method != "newton":
            return state
        outer = outer_region(family, x, gains)
        w = branch_weights(family, outer, gains)
        s = log_dilation_root(x, gains.P, w, COLD_NEWTON_ITERATIONS, "newton", state.a)
        return state._replace(a=jax.lax.stop_gradient(s))

    def update(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Return (state, ln V [], outer []) for measurement y [n]; ln V = -inf at y = 0."""
        return self.solve(state, family, y, gains, v_min)[:3]

    def solve(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Return the Solve of measurement y [n]: ``update``'s values and the root s = ln l."""
        del v_min
        if family == Family.LINEAR:
            log_v = 0.5 * jnp.log(quadratic_form(y, gains.P))
            return Solve(state, log_v, jnp.zeros((), dtype=bool), jnp.zeros_like(log_v))
        outer = outer_region(family, y, gains)
        w = branch_weights(family, outer, gains)
        s = log_dilation_root(y, gains.P, w, self.iterations, self.method, state.a)
        log_v = log_v_of_log_l(family, s, outer)
        log_v = jnp.where(jnp.all(y == 0.0), -jnp.inf, log_v)
        v = jnp.exp(jnp.minimum(log_v, 700.0))
        return Solve(SolverState(jax.lax.stop_gradient(s), v), log_v, outer, s)


@dataclass(frozen=True)
class PaperSolver(VSolver):
    """Remark 1's recurrent bisection in V-space; a state machine, not a root finder.

    One update applies ``steps_per_update`` STEPs to the bracket (a, b) carried from the last
    update and reports V_i = b. ``a`` is floored at ``v_min`` (dynamic, per trajectory), so a
    V-space floor caps the HE gain at l ~ ln(1/Vmin) and the FT gain at 1/Vmin (MATH.md
    point 3). ``recursion`` chooses the ILF each comparison evaluates:

    - ``'combined'`` (default): the family's combined ILF, Q1 for V <= 1 and Q2 or Qbar2 for
      V > 1, whose root is the V the controller's branches are built on;
    - ``'printed'``: Remark 1 exactly as printed, ``x' D(rho(V)) P D(rho(V)) x`` for every V
      (Q1 continued past V = 1). For x'Px > 1 its root is not Q2's, and the brackets differ:
      x = (2, 0, 0) gives (a, b) = (3, 4) after three STEPs combined and (2, 3) printed.

    Finite time has one branch (Q with l = 1/V), so for it the two recursions are the same.
    """

    has_floor: ClassVar[bool] = True  # V never goes below Vmin (the floor on a)

    steps_per_update: int = 1
    recursion: str = "combined"
    name: str = "paper"
    differentiable: bool = False

    def __post_init__(self):
        if not isinstance(self.steps_per_update, int) or self.steps_per_update < 1:
            raise InvalidParameterError(
                "paper solver steps_per_update must be an integer >= 1, "
                f"got {self.steps_per_update!r}"
            )
        if self.recursion not in RECURSIONS:
            raise InvalidParameterError(
                f"paper solver recursion must be one of {RECURSIONS}, got {self.recursion!r}"
            )

    def init(self, dtype=None) -> SolverState:
        """Return Remark 1's INITIALIZATION: b = V_0 = 1 (a is set to Vmin on the first STEP)."""
        one = jnp.ones((), dtype=dtype or jnp.result_type(float))
        return SolverState(jnp.zeros_like(one), one)

    def warm_start(self, state: SolverState, family: Family, x: jnp.ndarray, gains: Gains):
        """Return ``state`` unchanged: Remark 1 starts from V_0 = 1 as printed."""
        del family, x, gains
        return state

    def step(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Apply one STEP of Remark 1 to the bracket for the measurement y [n]."""
        a = jnp.maximum(state.a, v_min)
        b = state.b
        y = jax.lax.stop_gradient(y)
        gains = jax.tree_util.tree_map(jax.lax.stop_gradient, gains)

        at_origin = jnp.all(y == 0.0)

        def q(v):
            # sign of Q(V, y) = F - 1 as the sign of ln F (overflow-free far from the root);
            # y = 0 gives F = 0 < 1 for every V (ln F = -inf, not the NaN of 0 * exp(nan))
            log_v = jnp.log(v)
            # printed: Q1's D(rho(V)) for every V (the inner branch of every family)
            outer = (log_v > 0.0) if self.recursion == "combined" else jnp.zeros((), bool)
            s = log_l_of_log_v(family, log_v, outer)
            log_f = _log_form(s, y, gains.P, branch_weights(family, outer, gains))[0]
            return jnp.where(at_origin, -jnp.inf, log_f)

        grow = q(b) > 0.0  # x' D(rho(b)) P D(rho(b)) x > 1: V is above b
        shrink = ~grow & (q(a) < 0.0)  # x' D(rho(a)) P D(rho(a)) x < 1: V is below a
        c = 0.5 * (a + b)
        c_high = q(c) < 0.0
        new_a = jnp.where(
            grow,
            b,
            jnp.where(
                shrink, jnp.maximum(0.5 * a, v_min), jnp.where(c_high, a, jnp.maximum(v_min, c))
            ),
        )
        new_b = jnp.where(grow, 2.0 * b, jnp.where(shrink, a, jnp.where(c_high, c, b)))
        return SolverState(new_a, new_b)

    def update(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Return (state, ln V_i = ln b, outer) after ``steps_per_update`` STEPs on y [n]."""
        if family == Family.LINEAR:
            log_v = 0.5 * jnp.log(quadratic_form(y, gains.P))
            return state, log_v, jnp.zeros((), dtype=bool)
        state = _paper_update(self, family, state, y, gains, v_min)
        log_v = jnp.where(jnp.all(y == 0.0), -jnp.inf, jnp.log(state.b))
        return state, log_v, outer_region(family, y, gains)

    def solve(self, state: SolverState, family: Family, y: jnp.ndarray, gains: Gains, v_min):
        """Return the Solve of ``update``: ln l is None (the feedback law takes it from ln V)."""
        return Solve(*self.update(state, family, y, gains, v_min), None)


@partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _paper_update(solver: PaperSolver, family: Family, state, y, gains, v_min):
    """``steps_per_update`` STEPs of Remark 1; differentiating through it raises."""
    return jax.lax.fori_loop(
        0, solver.steps_per_update, lambda _, st: solver.step(st, family, y, gains, v_min), state
    )


@_paper_update.defjvp
def _paper_update_jvp(solver, family, primals, tangents):
    raise NotDifferentiableError(
        "the paper V solver (Remark 1's bisection) is a state machine of comparisons: its V is "
        "piecewise constant in x, P and mu and has no useful derivative. Differentiate rollouts "
        "that use solver=ExactSolver() (V solver 'exact'), whose derivative is the implicit one."
    )


# The registry of V solvers by YAML name; ``make_solver`` builds one from its options.
SOLVERS: dict[str, type[VSolver]] = {"exact": ExactSolver, "paper": PaperSolver}


def make_solver(
    kind: str,
    *,
    iterations: int | None = None,
    steps_per_update: int = 1,
    method: str = "newton",
    recursion: str = "combined",
) -> VSolver:
    """Return the V solver named ``kind`` ('exact' or 'paper').

    method and iterations: exact's; steps_per_update and recursion: paper's.
    """
    options = {
        "exact": {"iterations": iterations, "method": method},
        "paper": {"steps_per_update": steps_per_update, "recursion": recursion},
    }
    if kind not in SOLVERS:
        raise InvalidParameterError(
            f"V solver must be one of {', '.join(repr(k) for k in SOLVERS)}, got {kind!r}"
        )
    return SOLVERS[kind](**options[kind])


def exact_log_v(
    family: Family, x: jnp.ndarray, gains: Gains, iterations: int = DEFAULT_EXACT_ITERATIONS
):
    """Return ln V(x) [] of the family's ILF by bisection (-inf at x = 0): the reference solve.

    Example:
        >>> exact_log_v(Family.FINITE_TIME, jnp.array([1.0, 0.0, 0.0]), gains)  # doctest: +SKIP
    """
    solver = ExactSolver(iterations=iterations, method="bisection")
    _, log_v, _ = solver.update(solver.init(x.dtype), family, x, gains, 0.0)
    return log_v


__all__ = [
    "DEFAULT_EXACT_ITERATIONS",
    "ExactSolver",
    "PaperSolver",
    "RECURSIONS",
    "SOLVERS",
    "Solve",
    "SolverState",
    "VSolver",
    "exact_log_v",
    "log_dilation_root",
    "log_l_of_log_v",
    "make_solver",
]
