"""Slow, plain-numpy reference of the closed loop: one trajectory, one Python loop over steps.

An independent implementation of what ``hyperjax.rollout.rollout`` computes, written from the
maths (paper, MATH.md) and not from the JAX code: it shares only the *configuration*
(``RolloutConfig``, ``Family``, the solver dataclasses as settings) and never calls a JAX
function. It serves twice:

* as the correctness reference (tests/test_reference.py compares it with
  ``hyperjax.batch.simulate`` metric by metric, and the paper solver's V sequence exactly);
* as the numpy baseline of the benchmark (``hyperjax.bench``).

Step k (t_k = k dt) follows the timing documented in ``hyperjax/rollout.py``:

1. ``y_k = x_k + n_k`` with the noise row n_k given by the caller (JAX's PRNG cannot be
   reproduced in numpy: pass ``Trace.noise`` of a ``trace_every=1`` JAX run, or draw one with
   ``band_limited_noise``);
2. at a sampling instant (k % sample_steps == 0) the V solver runs on y_k: ``exact`` is a
   bisection on s = ln l to the last bit of s inside a (normus) bracket, ``paper`` applies
   Remark 1's STEP (state (a, b) carried from one update to the next, V_i = b);
3. the control ``u(V_i, y)`` is the family's law with V held: ``lyapunov`` sampling evaluates
   it at y_k every step, ``zoh`` evaluates it at the sampling instant and holds it;
4. delay: a ring buffer of ``max_delay_steps + 1`` computed controls; the one computed
   ``delay_steps`` earlier is applied, zero before that;
5. integration: euler, rk4, exact. With ``lyapunov`` sampling and no delay line rk4 evaluates
   the law at each stage (V_i and n_k held) and exact integrates the frozen linear loop with a
   matrix exponential; with ``zoh`` or a delay line the applied input is held over the step;
6. a non-finite state or |x| > divergence_bound freezes the trajectory and flags it;
   metrics accumulate only while the trajectory is live (see ``hyperjax.rollout.Metrics``,
   including the smooth soft_tail_max_norm and time_above_eps).

The laws (MATH.md, hyperjax/controllers.py for the derivation of Corollary 1's exponent):

* linear: u = K y;
* finite time (contrmimo): u = l^(mu-1) K D(l) y with l = 1/V;
* hyperexponential (hypcon): u = l^(mu-1) K D(l) y with l = rho(V) inside y'Py < 1, u = K y
  outside;
* hyperexponential + nearly fixed time (hypcon2): inside as hypcon, outside
  u = V^(1 + n nu) K Dbar(1/V) y with p_i = 1 + (i-1) nu;

every K multiplied by ``gain_scale``. The branch (inside / outside) is decided at the sampling
instant with V. V is carried as ln V; x = 0 gives ln V = -inf and u = 0.

The exact solver here always bisects to exhaustion of float64 (no iteration budget): compare it
with ``ExactSolver`` at its default 64 iterations.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from hyperjax.ilf import Family
from hyperjax.rollout import SMOOTH_PASSAGE_WIDTH, SOFT_MAX_POWER, RolloutConfig
from hyperjax.solvers import PaperSolver

_LOG_E_MINUS_1 = math.log(math.e - 1.0)


class ReferenceGains(NamedTuple):
    """Gains as numpy / Python floats: P [n, n], K [n], mu, nu, gain_scale."""

    P: np.ndarray
    K: np.ndarray
    mu: float
    nu: float
    gain_scale: float


def as_reference_gains(gains: Any) -> ReferenceGains:
    """Return ``gains`` (a hyperjax ``Gains``, a mapping or any object with the fields) in numpy.

    Example:
        >>> g = as_reference_gains({"P": np.eye(2), "K": [-1.0, -2.0], "mu": 0.5})
        >>> g.nu, g.gain_scale
        (1.0, 1.0)
    """
    if isinstance(gains, Mapping):
        get = gains.get
    else:

        def get(name, default=None):
            return getattr(gains, name, default)

    return ReferenceGains(
        P=np.array(get("P"), dtype=np.float64),
        K=np.array(get("K"), dtype=np.float64).reshape(-1),
        mu=float(get("mu")),
        nu=float(get("nu", 1.0)),
        gain_scale=float(get("gain_scale", 1.0)),
    )


def band_limited_noise(
    rng: np.random.Generator, steps: int, n: int, power: float, hold_steps: int, dt: float
) -> np.ndarray:
    """Return [steps, n] Simulink band-limited white noise: N(0, power / t_c) held t_c = hold dt.

    Same statistics as the JAX rollout's noise (MATH.md point 7), not the same numbers.
    """
    blocks = -(-steps // hold_steps)
    std = math.sqrt(power / (hold_steps * dt))
    draws = std * rng.standard_normal((blocks, n))
    return np.repeat(draws, hold_steps, axis=0)[:steps]


# ----------------------------------------------------------------------------- ILF and V


def _weights(family: Family, outer: bool, n: int, mu: float, nu: float) -> list[float]:
    """Weights of the ILF branch: q inside (and for FT), ones (HE) or p (fixed time) outside."""
    if outer and family == Family.HYPEREXPONENTIAL:
        return [1.0] * n
    if outer and family == Family.HYPEREXPONENTIAL_FIXED_TIME:
        return [1.0 + i * nu for i in range(n)]
    return [1.0 + (n - 1 - i) * mu for i in range(n)]


def _log_form(log_abs: list[float], signs: list[float], P: list[list[float]], w, s: float):
    """Return ln(x' D_w(e^s) P D_w(e^s) x) from ln|x_i| (-inf for x_i = 0), overflow-free.

    The dilated vector is scaled by its largest entry before the form is taken.
    """
    expo = [la + wi * s for la, wi in zip(log_abs, w, strict=True)]
    top = max(expo)
    if top == -math.inf:  # x = 0: the form is 0
        return -math.inf
    z = [sg * math.exp(e - top) for sg, e in zip(signs, expo, strict=True)]
    n = len(z)
    form = 0.0
    for i in range(n):
        row = P[i]
        acc = 0.0
        for j in range(n):
            acc += row[j] * z[j]
        form += z[i] * acc
    return 2.0 * top + math.log(form)


def _log_abs_signs(x) -> tuple[list[float], list[float]]:
    log_abs = [math.log(abs(v)) if v != 0.0 else -math.inf for v in x]
    signs = [math.copysign(1.0, v) if v != 0.0 else 0.0 for v in x]
    return log_abs, signs


def _log_norm2(x) -> float:
    """ln |x|^2, scaled by max |x_i| so that tiny states do not underflow."""
    m = max(abs(v) for v in x)
    return 2.0 * math.log(m) + math.log(sum((v / m) ** 2 for v in x))


def solve_log_l(x, P: np.ndarray, w, eig: tuple[float, float] | None = None) -> float:
    """Return s = ln l solving x' D_w(l) P D_w(l) x = 1 by bisection on s, to the last bit.

    The bracket comes from (normus): lambda_min |x|^2 min_i l^(2 w_i) <= form <=
    lambda_max |x|^2 max_i l^(2 w_i), widened by one unit and checked (the form is strictly
    increasing in s for w > 0, so the root is unique).

    Args:
        x: [n] nonzero state.
        P: [n, n] symmetric positive definite.
        w: [n] positive weights.
        eig: (lambda_min, lambda_max) of P, if already known.
    Returns:
        s (a Python float).

    Example:
        >>> s = solve_log_l([2.0, 0.0], np.eye(2), [1.0, 1.0])   # |x| l = 1: l = 1/2
        >>> abs(s - math.log(0.5)) < 1e-15
        True
    """
    x = [float(v) for v in x]
    if all(v == 0.0 for v in x):
        raise ValueError("solve_log_l needs a nonzero state (x = 0 has no root: V = 0)")
    w = [float(v) for v in w]
    lam_min, lam_max = eig if eig is not None else tuple(np.linalg.eigvalsh(P)[[0, -1]])
    Pl = np.asarray(P, dtype=np.float64).tolist()
    log_abs, signs = _log_abs_signs(x)
    log_x2 = _log_norm2(x)
    w_lo, w_hi = min(w), max(w)
    c_max = -(math.log(lam_max) + log_x2)
    c_min = -(math.log(lam_min) + log_x2)
    lo = c_max / (2.0 * (w_hi if c_max >= 0.0 else w_lo)) - 1.0
    hi = c_min / (2.0 * (w_lo if c_min >= 0.0 else w_hi)) + 1.0
    while _log_form(log_abs, signs, Pl, w, lo) > 0.0:  # never taken with a valid bracket
        lo -= 2.0 * (hi - lo)
    while _log_form(log_abs, signs, Pl, w, hi) < 0.0:
        hi += 2.0 * (hi - lo)
    while True:
        mid = 0.5 * (lo + hi)
        if mid <= lo or mid >= hi:  # adjacent floats: the bracket cannot shrink further
            return mid
        if _log_form(log_abs, signs, Pl, w, mid) < 0.0:
            lo = mid
        else:
            hi = mid


def _log_expm1(l: float) -> float:
    """ln(e^l - 1) for l > 0 without overflow or cancellation."""
    if l > 30.0:
        return l + math.log1p(-math.exp(-l))
    return math.log(math.expm1(l))


def log_rho(log_v: float) -> float:
    """Return ln rho(V), rho(V) = ln((V + e - 1)/V) = softplus(ln(e-1) - ln V), from ln V."""
    t = _LOG_E_MINUS_1 - log_v
    soft = t + math.log1p(math.exp(-t)) if t > 0.0 else math.log1p(math.exp(t))
    return math.log(soft)


def _log_l_of_v(family: Family, log_v: float) -> tuple[float, bool]:
    """(s = ln l(V), outer) of the family's combined ILF (V > 1: Q2 / Qbar2 for HE families)."""
    if family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        if log_v > 0.0:
            return -log_v, True
        return log_rho(log_v), False
    return -log_v, False


class _Ilf:
    """The family's ILF for one design: exact V and Remark 1's STEP, in Python floats."""

    def __init__(self, family: Family, gains: ReferenceGains):
        self.family = family
        self.n = gains.K.shape[0]
        self.P = gains.P
        self.Pl = gains.P.tolist()
        eig = np.linalg.eigvalsh(gains.P)
        self.eig = (float(eig[0]), float(eig[-1]))
        self.mu, self.nu = gains.mu, gains.nu

    def weights(self, outer: bool) -> list[float]:
        return _weights(self.family, outer, self.n, self.mu, self.nu)

    def xpx(self, y) -> float:
        return float(y @ self.P @ y)

    def outer(self, y) -> bool:
        """The two-branch families switch at y'Py >= 1; the others have one branch."""
        two = self.family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME)
        return two and self.xpx(y) >= 1.0

    def exact_log_v(self, y) -> tuple[float, bool]:
        """Return (ln V, outer) of y by bisection on s = ln l; ln V = -inf at y = 0."""
        outer = self.outer(y)
        if not np.any(y):
            return -math.inf, outer
        if self.family == Family.LINEAR:
            return 0.5 * math.log(self.xpx(y)), False
        if self.family == Family.HYPEREXPONENTIAL and outer:
            return 0.5 * math.log(self.xpx(y)), True  # Q2: V^-2 y'Py = 1, closed form
        s = solve_log_l(y, self.P, self.weights(outer), self.eig)
        if self.family == Family.FINITE_TIME or outer:
            return -s, outer  # l = 1/V
        return _LOG_E_MINUS_1 - _log_expm1(math.exp(min(s, 700.0))), False  # l = rho(V)

    def _sign_q(self, v: float, log_abs, signs) -> float:
        """ln of x' D(l(v)) P D(l(v)) x: > 0 means the root V lies above v."""
        s, outer = _log_l_of_v(self.family, math.log(v))
        return _log_form(log_abs, signs, self.Pl, self.weights(outer), s)

    def paper_step(self, a: float, b: float, y, v_min: float) -> tuple[float, float]:
        """Apply one STEP of Remark 1 (as printed) to the bracket (a, b); return (a, b)."""
        a = max(a, v_min)
        log_abs, signs = _log_abs_signs(y)
        if self._sign_q(b, log_abs, signs) > 0.0:  # x'D(rho(b))PD(rho(b))x > 1
            return b, 2.0 * b
        if self._sign_q(a, log_abs, signs) < 0.0:  # x'D(rho(a))PD(rho(a))x < 1
            return max(0.5 * a, v_min), a
        c = 0.5 * (a + b)
        if self._sign_q(c, log_abs, signs) < 0.0:
            return a, c
        return max(v_min, c), b


# ----------------------------------------------------------------------------- control


def control(family: Family, log_v: float, outer: bool, y: np.ndarray, g: ReferenceGains):
    """Return u of ``family`` for held ln V and branch ``outer`` at measurement y [n].

    Example:
        >>> g = as_reference_gains({"P": np.eye(2), "K": [-1.0, -2.0], "mu": 0.5})
        >>> control(Family.LINEAR, 0.0, False, np.array([1.0, 1.0]), g)
        -3.0
    """
    if log_v == -math.inf:
        return 0.0  # x = 0: V = 0, u = 0
    K = g.gain_scale * g.K
    n = K.shape[0]
    with np.errstate(all="ignore"):
        if family == Family.LINEAR or (family == Family.HYPEREXPONENTIAL and outer):
            return float(K @ y)
        if family == Family.HYPEREXPONENTIAL_FIXED_TIME and outer:
            p = 1.0 + np.arange(n) * g.nu
            dbar = np.exp(-p * log_v)  # Dbar(1/V)
            return float(np.exp((1.0 + n * g.nu) * log_v) * (K @ (dbar * y)))
        q = 1.0 + (n - 1 - np.arange(n)) * g.mu
        s = -log_v if family == Family.FINITE_TIME else log_rho(log_v)  # ln l
        return float(np.exp((g.mu - 1.0) * s) * (K @ (np.exp(q * s) * y)))


def _level(family: Family, log_v: float, outer: bool, g: ReferenceGains, n: int):
    """(ln l, weights w, delta) with u = l^(delta - w_n) K D_w(l) y for the held V (frozen loop)."""
    q = 1.0 + (n - 1 - np.arange(n)) * g.mu
    if family == Family.LINEAR or (family == Family.HYPEREXPONENTIAL and outer):
        return 0.0, q, g.mu
    if family == Family.HYPEREXPONENTIAL_FIXED_TIME and outer:
        return -log_v, 1.0 + np.arange(n) * g.nu, -g.nu
    if family == Family.FINITE_TIME:
        return -log_v, q, g.mu
    return log_rho(log_v), q, g.mu


def _plant(x: np.ndarray, u: float) -> np.ndarray:
    """Chain of integrators: x_i' = x_{i+1}, x_n' = u."""
    return np.append(x[1:], u)


def _rk4(f, x: np.ndarray, dt: float) -> np.ndarray:
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def _chain(n: int) -> tuple[np.ndarray, np.ndarray]:
    A = np.eye(n, k=1)
    B = np.zeros(n)
    B[-1] = 1.0
    return A, B


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of a Taylor series (|M / 2^k| <= 1/2).

    Twenty terms at norm 1/2 leave a truncation error below 1e-24; for a nilpotent M of small
    norm (the held-input block) the series is exact after n terms.
    """
    norm = float(np.max(np.sum(np.abs(M), axis=1)))
    squarings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / 2.0**squarings
    term = np.eye(M.shape[0])
    E = term.copy()
    for k in range(1, 21):
        term = term @ X / k
        E = E + term
    for _ in range(squarings):
        E = E @ E
    return E


def _augmented_expm(M: np.ndarray, f: np.ndarray, tau: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (e^{M tau}, int_0^tau e^{M r} dr f) from one exponential of [[M, f], [0, 0]]."""
    n = M.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = M
    aug[:n, n] = f
    E = expm(aug * tau)
    return E[:n, :n], E[:n, n]


def _sigmoid(t: float) -> float:
    if t >= 0.0:
        return 1.0 / (1.0 + math.exp(-t))
    e = math.exp(t)
    return e / (1.0 + e)


def _log(v: float) -> float:
    return math.log(v) if v > 0.0 else -math.inf


def _norm(x: np.ndarray) -> float:
    """|x| scaled by max |x_i| (no overflow near 1e300); nan for a non-finite x."""
    m = float(np.max(np.abs(x)))
    if not math.isfinite(m):
        return math.nan
    if m == 0.0:
        return 0.0
    return m * math.sqrt(float(np.sum((x / m) ** 2)))


# ----------------------------------------------------------------------------- rollout


def reference_rollout(
    config: RolloutConfig,
    x0,
    gains: Any,
    *,
    noise: np.ndarray | None = None,
    delay_steps: int = 0,
    sample_steps: int = 1,
    v_min: float = 1e-12,
    trace: bool = False,
) -> dict:
    """Simulate one closed loop in plain numpy; return the same metrics as the JAX rollout.

    Args:
        config: the rollout's static settings (n, controller, solver, dt, steps, integrator,
            sampling, max_delay_steps, eps, tail_steps, divergence_bound are used).
        x0: [n] initial state.
        gains: P [n, n], K [n], mu, nu, gain_scale (hyperjax Gains, mapping or object).
        noise: [steps, n] measurement noise n_k (None: zero). Reproduce a JAX run by passing
            its ``Trace.noise`` (trace_every=1).
        delay_steps: input delay in steps, 0 <= delay_steps <= config.max_delay_steps.
        sample_steps: V (or control, for zoh) sampling period in steps, >= 1.
        v_min: Remark 1's floor Vmin (paper solver only).
        trace: also return per-step arrays under key "trace".
    Returns:
        dict with the fields of ``hyperjax.rollout.Metrics`` (Python floats / bool;
        first_hit_time a [len(eps)] array) and, if asked, "trace": dict of t [steps],
        x [steps, n], u_applied [steps], u_computed [steps], log_v [steps], noise [steps, n].

    Example:
        >>> from hyperjax.presets import PAPER_P, PAPER_K
        >>> cfg = RolloutConfig(n=3, controller="hyperexponential", steps=2000, tail_steps=10)
        >>> g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
        >>> m = reference_rollout(cfg, [0.5, 0.0, 0.0], g)
        >>> m["final_norm"] < 0.5
        True
    """
    g = as_reference_gains(gains)
    n, dt, steps, family = config.n, config.dt, config.steps, Family(config.controller)
    x = np.array(x0, dtype=np.float64).reshape(-1)
    if x.shape != (n,) or g.K.shape != (n,) or g.P.shape != (n, n):
        raise ValueError(f"x0 [n], K [n] and P [n, n] must match n = {n}")
    if not 0 <= delay_steps <= config.max_delay_steps:
        raise ValueError(f"delay_steps must lie in [0, {config.max_delay_steps}]")
    if sample_steps < 1:
        raise ValueError("sample_steps must be >= 1")
    if noise is None:
        noise = np.zeros((steps, n))
    noise = np.asarray(noise, dtype=np.float64)
    if noise.shape != (steps, n):
        raise ValueError(f"noise must have shape [steps={steps}, n={n}], got {noise.shape}")
    if not config.noise and np.any(noise):
        raise ValueError("nonzero noise needs RolloutConfig(noise=True) to match the JAX run")

    ilf = _Ilf(family, g)
    paper = isinstance(config.solver, PaperSolver)
    A, B = _chain(n)
    holds = config.sampling == "zoh" or config.max_delay_steps > 0
    if config.integrator == "exact" and holds:
        phi, gamma = _augmented_expm(A, B, dt)  # x(t+dt) = phi x + gamma u, u constant
    bk = g.gain_scale * g.K
    a_cl = A + np.outer(B, bk)
    eps = list(config.eps)
    tail_start = steps - config.tail_steps

    # solver state (Remark 1's INITIALIZATION: b = V_0 = 1, a set to Vmin on the first STEP)
    pa, pb = 0.0, 1.0
    log_v_i, outer_i = 0.0, False  # held V_i and its branch (k = 0 always samples)
    u_held = 0.0
    depth = config.max_delay_steps + 1
    ring = [0.0] * depth
    u_prev = 0.0
    diverged = False

    norm = _norm(x)
    final_norm = norm
    tail_max = tail_sum2 = integral = max_u = tv_u = 0.0
    tail_pow = []  # p ln|x| over the tail, for the power mean
    above = [0.0] * len(eps)
    first_hit = [0.0 if norm <= e else math.inf for e in eps]
    final_log_v = min_log_v = math.inf
    divergence_time = math.inf
    rec = {k: [] for k in ("t", "x", "u_applied", "u_computed", "log_v", "noise")} if trace else {}

    for k in range(steps):
        nk = noise[k]
        y = x + nk
        is_sample = k % sample_steps == 0
        if is_sample:
            if paper and family != Family.LINEAR:
                for _ in range(config.solver.steps_per_update):
                    pa, pb = ilf.paper_step(pa, pb, y, v_min)
                log_v_i = math.log(pb) if np.any(y) else -math.inf
                outer_i = ilf.outer(y)
            else:
                log_v_i, outer_i = ilf.exact_log_v(y)
        u_now = control(family, log_v_i, outer_i, y, g)
        if is_sample:
            u_held = u_now
        u_computed = u_held if config.sampling == "zoh" else u_now
        if config.max_delay_steps > 0:
            ring[k % depth] = u_computed
            u_applied = ring[(k - delay_steps) % depth] if k >= delay_steps else 0.0
        else:
            u_applied = u_computed

        with np.errstate(all="ignore"):
            if config.integrator == "euler":
                x_next = x + dt * _plant(x, u_applied)
            elif config.integrator == "rk4" and holds:
                x_next = _rk4(lambda xx, u=u_applied: _plant(xx, u), x, dt)
            elif config.integrator == "rk4":
                # the law at every stage, V_i, its branch and the noise sample held
                def law(xx, lv=log_v_i, out=outer_i, nk=nk):
                    return _plant(xx, control(family, lv, out, xx + nk, g))

                x_next = _rk4(law, x, dt)
            elif holds:
                x_next = phi @ x + gamma * u_applied
            elif log_v_i == -math.inf:  # y = 0 at the sample: u = 0 until the next one
                x_next = _augmented_expm(A, B, dt)[0] @ x
            else:
                # frozen loop in z = D_w(l) x: z' = l^delta ((A + BK) z + B K D_w(l) n)
                s, w, delta = _level(family, log_v_i, outer_i, g, n)
                dil = np.exp(w * s)
                forcing = B * float(bk @ (dil * nk))
                growth, kick = _augmented_expm(a_cl, forcing, math.exp(delta * s) * dt)
                x_next = (growth @ (dil * x) + kick) / dil

        norm_next = _norm(x_next)
        bad = not math.isfinite(norm_next) or norm_next > config.divergence_bound
        t_next = (k + 1) * dt
        if bad and not diverged:
            divergence_time = t_next
        diverged = diverged or bad
        if not diverged:
            x = x_next
            norm_prev, final_norm = final_norm, norm_next
            if k >= tail_start:
                tail_max = max(tail_max, norm_next)
                tail_sum2 += norm_next**2
                tail_pow.append(SOFT_MAX_POWER * _log(norm_next))
            for j, e in enumerate(eps):
                if norm_next <= e and first_hit[j] == math.inf:
                    first_hit[j] = t_next
            for j, e in enumerate(eps):
                above[j] += dt * _sigmoid(_log(norm_next / e) / SMOOTH_PASSAGE_WIDTH)
            integral += 0.5 * dt * (norm_prev**2 + norm_next**2)
            max_u = max(max_u, abs(u_applied))
            if k > 0:
                tv_u += abs(u_applied - u_prev)
            u_prev = u_applied
            if is_sample:
                final_log_v = log_v_i
                min_log_v = min(min_log_v, log_v_i)
        if trace:
            rec["t"].append(t_next)
            rec["x"].append(x.copy())
            rec["u_applied"].append(u_applied)
            rec["u_computed"].append(u_computed)
            rec["log_v"].append(log_v_i)
            rec["noise"].append(nk)

    out = {
        "final_norm": final_norm,
        "tail_max_norm": tail_max,
        "tail_rms_norm": math.sqrt(tail_sum2 / config.tail_steps),
        "first_hit_time": np.array(first_hit),
        "integral_norm2": integral,
        "max_abs_u": max_u,
        "total_variation_u": tv_u,
        "final_log_v": final_log_v,
        "min_log_v": min_log_v,
        "diverged": diverged,
        "divergence_time": divergence_time,
        "soft_tail_max_norm": _power_mean(tail_pow, config.tail_steps),
        "time_above_eps": np.array(above),
    }
    if trace:
        out["trace"] = {k: np.asarray(v, dtype=np.float64) for k, v in rec.items()}
    return out


def _power_mean(log_terms: list[float], count: int) -> float:
    """(sum_i e^{log_terms_i} / count)^(1/p) computed in log space (p = SOFT_MAX_POWER)."""
    top = max(log_terms, default=-math.inf)
    if top == -math.inf:
        return 0.0
    log_sum = top + math.log(math.fsum(math.exp(t - top) for t in log_terms))
    return math.exp((log_sum - math.log(count)) / SOFT_MAX_POWER)


METRIC_NAMES = (
    "final_norm",
    "tail_max_norm",
    "tail_rms_norm",
    "first_hit_time",
    "integral_norm2",
    "max_abs_u",
    "total_variation_u",
    "final_log_v",
    "min_log_v",
    "diverged",
    "divergence_time",
    "soft_tail_max_norm",
    "time_above_eps",
)

__all__ = [
    "METRIC_NAMES",
    "ReferenceGains",
    "as_reference_gains",
    "band_limited_noise",
    "control",
    "expm",
    "log_rho",
    "reference_rollout",
    "solve_log_l",
]
