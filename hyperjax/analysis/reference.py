"""Slow, plain-numpy reference of the closed loop: one trajectory, one Python loop over steps.

An independent implementation of what ``hyperjax.engine.rollout.rollout`` computes, written from the
maths (paper, MATH.md) and the channel semantics of ``hyperjax/engine/channels.py``'s docstring, not
from the JAX code: it shares only the *configuration* (``RolloutConfig``, ``LinearPlant``,
``Family``, the solver dataclasses as settings, the leaf names and neutral values of
``hyperjax.engine.axes``, the metric constants) and never calls a JAX function. It serves twice:

* as the correctness reference (tests/test_reference.py and tests/test_reference_channels.py
  compare it with ``hyperjax.engine.batch.simulate`` metric by metric, and the paper solver's V
  sequence exactly);
* as the numpy baseline of the benchmark (``hyperjax.studies.bench``).

Step k (t_k = k dt):

1. measurement: ``y_k = C x_k + n_k`` (C the plant's output matrix, I by default) with the
   noise row n_k given by the caller (JAX's PRNG cannot be reproduced in numpy: pass
   ``Trace.noise`` of a ``trace_every=1`` JAX run, or draw one with ``band_limited_noise``),
   then the quantiser ``y -> q_y round(y / q_y)`` (q_y > 0; numpy's round is round-half-even);
   with an observer (``config.estimator``) the controller is fed its estimate z_k, and z is
   advanced over the step with the computed input u_k and y_k held (explicit, implicit or
   exact, as ``hyperjax.engine.estimators``);
2. sampling: an update instant is ``k % sample_steps == 0``, or the caller's ``sample_mask``
   (jittered sampling: the JAX instants come from a PRNG stream, so pass them, e.g. recovered
   from a JAX run, or draw statistically equivalent ones with ``jittered_sample_mask``). At an
   update the V solver runs on y_k: ``exact`` is a bisection on s = ln l to the last bit of s
   inside a (normus) bracket, ``paper`` applies Remark 1's STEP (state (a, b) carried from one
   update to the next, V_i = b);
3. control: the family's law with V held: ``lyapunov`` sampling evaluates it at y_k every
   step, ``zoh`` evaluates it at the update instant and holds it. K [n] gives a scalar u, K
   [m, n] (an m-input plant) a vector u [m], every row with the same level l;
   with ``config.canonical`` (a plant's canonical form) the V solver and the law run on
   z = T^-1 y with the block weights q_{j,i} = 1 + (n_j - i) mu (p_{j,i} = 1 + (N - n_j + i
   - 1) nu, N the longest block), and the computed control is u = F z + G v;
4. actuator, in this order: delay (a ring buffer of ``max_delay_steps + 1`` computed controls;
   the one computed ``delay_steps`` earlier is applied, zero before that), quantiser
   ``q_u round(u / q_u)``, saturation ``clip(u, -u_max, u_max)``, first-order lag
   ``tau_a u_a' = u - u_a`` with u held over the step: u_applied is the exact mean
   ``u + (u_a - u)(tau_a / dt)(1 - e^(-dt / tau_a))`` and u_a becomes
   ``u + (u_a - u) e^(-dt / tau_a)`` (tau_a = 0: u itself). u_applied is the applied
   control of the metrics (max_abs_u, total_variation_u) and of the trace; the plant sees
   u_a(t) itself (step 7);
5. plant input: input disturbance ``d = c + s t_mid + a sin(2 pi f t_mid + phase) + noise_d``,
   state disturbance w of the same form (own leaves), at t_mid = (k + 0.5) dt, held over the step;
   their noises are given by the caller like the measurement noise;
6. plant: ``x' = (A + delta_A) x + input_gain B (u_applied + d) + direction w``, (A, B) the
   config's plant (default the chain), delta_A / input_gain from the uncertainty leaves (the
   controller keeps the nominal design);
7. integration: euler, rk4, exact. On the pure chain with ``lyapunov`` sampling, no delay line
   and none of the holding channels (quantization_y, quantization_u, saturation, actuator_lag,
   input_disturbance, state_disturbance, uncertainty), rk4 evaluates the law at each stage
   (V_i and n_k held) and exact integrates the frozen linear loop with a matrix exponential.
   Otherwise the applied input (and d, w) is held over the step: euler ``x + dt f(x)``, rk4
   with the held input, exact the exponential of the augmented block
   ``[[A_sim, B_sim, direction], [0, 0, 0]] dt``. With the actuator lag (tau_a > 0), exact
   advances (x, u_a) as one linear system, the exponential of
   ``[[A_sim, B_sim, 0, B_sim, direction], [0, -I/tau_a, I/tau_a, 0, 0], [0, ..., 0]] dt`` with
   the command u, d and w held, and rk4 adds to its held-mean step the exact response of x
   to the lag's transient beyond that mean (from the same exponential); euler holds the mean;
8. a non-finite state or |x| > divergence_bound freezes the trajectory and flags it;
   metrics accumulate only while the trajectory is live (see ``hyperjax.engine.metrics``,
   including the smooth soft_tail_max_norm and time_above_eps); the optional metrics
   ``config.metrics`` names (chattering index, tail amplitude per component, tail max |u|,
   time to numerical zero) are returned only when asked for, as in the JAX rollout.

The laws (MATH.md, hyperjax/core/controllers.py for the derivation of Corollary 1's exponent):

* linear: u = K y;
* finite time (contrmimo): u = l^(mu-1) K D(l) y with l = 1/V;
* hyperexponential (hypcon): u = l^(mu-1) K D(l) y with l = rho(V) inside y'Py < 1, u = K y
  outside;
* hyperexponential + nearly fixed time (hypcon2): inside as hypcon, outside
  u = V^(1 + n nu) K Dbar(1/V) y with p_i = 1 + (i-1) nu;

every K multiplied by ``gain_scale``. The branch (inside / outside) is decided at the sampling
instant with V. V is carried as ln V; x = 0 gives ln V = -inf and u = 0.

The exact solver here always bisects to exhaustion of float64 (no iteration budget): compare it
with ``ExactSolver`` at its defaults.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np
import scipy.optimize

from hyperjax.core.ilf import Family
from hyperjax.core.solvers import PaperSolver
from hyperjax.engine.axes import (
    AXES_BY_LEAF,
    leaf_defaults,
    leaf_shapes,
    shape_matches,
    shapes_text,
)
from hyperjax.engine.channels import CHANNELS, OPTIONAL_CHANNELS
from hyperjax.engine.estimators import ERROR_FLOOR
from hyperjax.engine.metrics import (
    METRIC_NAMES,
    SMOOTH_PASSAGE_WIDTH,
    SOFT_MAX_POWER,
    ZERO_THRESHOLD,
)
from hyperjax.engine.rollout import RolloutConfig

_LOG_E_MINUS_1 = math.log(math.e - 1.0)


class ReferenceGains(NamedTuple):
    """Gains as numpy / Python floats: P [n, n], K [n] (or [m, n]), mu, nu, gain_scale."""

    P: np.ndarray
    K: np.ndarray
    mu: float
    nu: float
    gain_scale: float


_TINY = np.finfo(np.float64).tiny  # the smallest normal float64


def as_reference_gains(gains: Any) -> ReferenceGains:
    """Return ``gains`` (a hyperjax ``Gains``, a mapping or any object with the fields) in numpy.

    K keeps a second dimension if it has one (K [m, n] for an m-input plant); otherwise it is
    read as one row [n].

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

    K = np.array(get("K"), dtype=np.float64)
    return ReferenceGains(
        P=np.array(get("P"), dtype=np.float64),
        K=K if K.ndim == 2 else K.reshape(-1),
        mu=float(get("mu")),
        nu=float(get("nu", 1.0)),
        gain_scale=float(get("gain_scale", 1.0)),
    )


def band_limited_noise(
    rng: np.random.Generator,
    steps: int,
    n: int,
    power: float,
    hold_steps: int,
    dt: float,
    weights=1.0,
) -> np.ndarray:
    """Return [steps, n] Simulink band-limited white noise: N(0, w_i^2 power / t_c) on
    component i, held t_c = hold dt (``weights``: the ``noise_weights`` leaf, [] or [n]).

    Same statistics as the JAX rollout's noise (MATH.md point 7), not the same numbers.
    """
    blocks = -(-steps // hold_steps)
    std = math.sqrt(power / (hold_steps * dt)) * np.asarray(weights, dtype=np.float64)
    draws = std * rng.standard_normal((blocks, n))
    return np.repeat(draws, hold_steps, axis=0)[:steps]


def jittered_sample_mask(
    rng: np.random.Generator, steps: int, sample_steps: int, jitter: float
) -> np.ndarray:
    """Return a [steps] bool mask of jittered update instants (statistics of the JAX rule).

    The first instant is k = 0; each next one is ``k + max(1, round(h (1 + j' U)))`` steps later,
    U uniform in [-1, 1), h = sample_steps, j' = min(jitter, 1 - 0.5 / h) (so that no interval
    rounds below one step and the mean stays h; numpy round: half to even).

    Example:
        >>> m = jittered_sample_mask(np.random.default_rng(0), 10, 2, 0.0)
        >>> np.flatnonzero(m).tolist()
        [0, 2, 4, 6, 8]
    """
    mask = np.zeros(steps, dtype=bool)
    k = 0
    while k < steps:
        mask[k] = True
        u = rng.uniform(-1.0, 1.0)
        j = min(jitter, 1.0 - 0.5 / sample_steps)
        k += max(1, int(np.round(sample_steps * (1.0 + j * u))))
    return mask


# ----------------------------------------------------------------------------- ILF and V


def _degrees(n: int, blocks) -> tuple[list[int], list[int], int]:
    """Per coordinate: (steps to its block's end, steps from the longest block's start, N).

    q = 1 + d mu and p = 1 + e nu; the chain is one block of length n (d = n - i, e = i - 1).
    """
    lengths = [n] if blocks is None else [int(b) for b in blocks]
    top = max(lengths)
    d, e = [], []
    for nj in lengths:
        for i in range(nj):
            d.append(nj - 1 - i)
            e.append(top - nj + i)
    return d, e, top


def _weights(family: Family, outer: bool, n: int, mu: float, nu: float, blocks=None):
    """Weights of the ILF branch: q inside (and for FT), ones (HE) or p (fixed time) outside."""
    d, e, _ = _degrees(n, blocks)
    if outer and family == Family.HYPEREXPONENTIAL:
        return [1.0] * n
    if outer and family == Family.HYPEREXPONENTIAL_FIXED_TIME:
        return [1.0 + i * nu for i in e]
    return [1.0 + i * mu for i in d]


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
        >>> abs(s - math.log(0.5)) < 1e-12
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

    def __init__(self, family: Family, gains: ReferenceGains, blocks=None, printed=False):
        self.family = family
        self.printed = printed  # Remark 1's STEP with D(rho(V)) for every V, as printed
        self.blocks = blocks
        self.n = gains.K.shape[-1]
        self.P = gains.P
        self.Pl = gains.P.tolist()
        eig = np.linalg.eigvalsh(gains.P)
        self.eig = (float(eig[0]), float(eig[-1]))
        self.mu, self.nu = gains.mu, gains.nu

    def weights(self, outer: bool) -> list[float]:
        return _weights(self.family, outer, self.n, self.mu, self.nu, self.blocks)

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
        if self.printed and outer:
            s, outer = log_rho(math.log(v)), False  # Q1 continued past V = 1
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


def _as_u(v):
    """A scalar control as a Python float, a vector one ([m]) as a float array."""
    return float(v) if np.ndim(v) == 0 else np.asarray(v, dtype=np.float64)


def control(
    family: Family, log_v: float, outer: bool, y: np.ndarray, g: ReferenceGains, blocks=None
):
    """Return u of ``family`` for held ln V and branch ``outer`` at measurement y [n].

    A float for K [n]; an array [m] for K [m, n] (each row of K with the same level l).
    ``blocks``: the block lengths of a canonical form (weights per block), None: the chain.

    Example:
        >>> g = as_reference_gains({"P": np.eye(2), "K": [-1.0, -2.0], "mu": 0.5})
        >>> control(Family.LINEAR, 0.0, False, np.array([1.0, 1.0]), g)
        -3.0
    """
    K = g.gain_scale * g.K
    if log_v == -math.inf:
        return _as_u(np.zeros(K.shape[:-1]))  # x = 0: V = 0, u = 0
    n = K.shape[-1]
    d, e, top = _degrees(n, blocks)
    with np.errstate(all="ignore"):
        if family == Family.LINEAR or (family == Family.HYPEREXPONENTIAL and outer):
            return _as_u(K @ y)
        if family == Family.HYPEREXPONENTIAL_FIXED_TIME and outer:
            p = 1.0 + np.array(e) * g.nu
            dbar = np.exp(-p * log_v)  # Dbar(1/V)
            # every block ends on p = 1 + (N - 1) nu, so the exponent is 1 + N nu
            return _as_u(np.exp((1.0 + top * g.nu) * log_v) * (K @ (dbar * y)))
        q = 1.0 + np.array(d) * g.mu
        s = -log_v if family == Family.FINITE_TIME else log_rho(log_v)  # ln l
        return _as_u(np.exp((g.mu - 1.0) * s) * (K @ (np.exp(q * s) * y)))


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


# ------------------------------------------------------------- digital implementations


def _block_chain(n: int, blocks) -> tuple[np.ndarray, np.ndarray]:
    """(A_c, B_c) of the chain (blocks None) or of the block chain of lengths ``blocks``."""
    lengths = [n] if blocks is None else [int(b) for b in blocks]
    A, B = np.zeros((n, n)), np.zeros((n, len(lengths)))
    start = 0
    for j, nj in enumerate(lengths):
        for i in range(nj - 1):
            A[start + i, start + i + 1] = 1.0
        B[start + nj - 1, j] = 1.0
        start += nj
    return A, B


def _branch(family: Family, outer: bool, g: ReferenceGains, n: int, blocks):
    """(weights w, delta, dilated): the ILF branch's weights and time-scale exponent, and
    whether l varies on it (False: the linear law u = Kx)."""
    w = np.array(_weights(family, outer, n, g.mu, g.nu, blocks))
    if family == Family.LINEAR or (family == Family.HYPEREXPONENTIAL and outer):
        return w, g.mu, False
    return w, (-g.nu if outer and family == Family.HYPEREXPONENTIAL_FIXED_TIME else g.mu), True


def integrand(
    family: Family, log_v: float, outer: bool, z: np.ndarray, g: ReferenceGains, blocks=None
):
    """Return u_i of the PI law (u = u_P + v, v' = u_i) for the held ln V and branch at z [n].

    Written from the table of ``hyperjax.core.integral``: Ki = -B_c' P; on a dilated branch
    (z_l = D_w(l) z, weights w, exponent delta) ``u_i = l^(2 delta - w_n) Ki z_l / (z_l' P W
    z_l)``, W = diag(w); on a linear one (linear, HE outside x'Px < 1) the linear PI Ki z.

    Example:
        >>> g = as_reference_gains({"P": np.eye(2), "K": [-1.0, -2.0], "mu": 0.5})
        >>> integrand(Family.LINEAR, 0.0, False, np.array([1.0, 3.0]), g)
        -3.0
    """
    n = z.shape[0]
    ki = -(_block_chain(n, blocks)[1].T @ g.P)  # [m, n]
    if log_v == -math.inf:
        return _as_u(np.zeros(ki.shape[0]) if g.K.ndim == 2 else 0.0)
    w, delta, dilated = _branch(family, outer, g, n, blocks)
    if not dilated:
        u = ki @ z
    else:
        s = _held_log_l(family, log_v, outer)
        with np.errstate(divide="ignore"):
            zl = np.sign(z) * np.exp(np.log(np.abs(z)) + w * s)  # D_w(l) z without overflow
        u = math.exp((2.0 * delta - w[-1]) * s) * (ki @ zl) / float(zl @ g.P @ (w * zl))
    return _as_u(u if g.K.ndim == 2 else u[0])


def _held_log_l(family: Family, log_v: float, outer: bool) -> float:
    """ln l of the law for the held ln V (0 on the linear branches)."""
    if family == Family.LINEAR or (family == Family.HYPEREXPONENTIAL and outer):
        return 0.0
    if family == Family.FINITE_TIME or outer:
        return -log_v
    return log_rho(log_v)


def _predicted_form(s: float, z, P, M, w, delta: float, h: float):
    """(ln y'Py, y) for y = (I - h e^(delta s) M)^-1 D_w(e^s) z (numpy's LAPACK solve)."""
    nz = z != 0.0
    expo = np.where(nz, w * s + np.log(np.where(nz, np.abs(z), 1.0)), -np.inf)
    top = float(np.max(expo))
    v = np.sign(z) * np.exp(expo - top)
    r = np.linalg.solve(np.eye(len(z)) - h * math.exp(delta * s) * M, v)
    return 2.0 * top + math.log(float(r @ P @ r)), r * math.exp(top)


def digital_control(
    kind: str, family: Family, log_v: float, outer: bool, z, g: ReferenceGains, h: float, blocks
):
    """Return (v, zeta, ln V of the level) of the ``semi_implicit`` or ``implicit`` scheme at z.

    semi_implicit: zeta = (I - h (A + B K_h))^-1 z at the held V's gain K_h, v = K_h zeta;
    implicit: zeta = z+ solving z+ = (I - h (A + B K_h(z+)))^-1 z with the gain at z+ (the
    level equation solved by Brent's method), v = K_h(z+) z+. (A, B) is the (block) chain.
    """
    n = len(z)
    A, B = _block_chain(n, blocks)
    K = g.gain_scale * (g.K.reshape(1, -1) if g.K.ndim == 1 else g.K)
    M = A + B @ K
    if log_v == -math.inf or not np.any(z):
        return control(family, -math.inf, outer, z, g, blocks), z, -math.inf
    if kind == "semi_implicit":
        w, delta, _ = _branch(family, outer, g, n, blocks)
        s = _held_log_l(family, log_v, outer)
        dil = np.exp(w * s)
        zeta = np.linalg.solve(np.eye(n) - h * math.exp(delta * s) * M, dil * z) / dil
        return control(family, log_v, outer, zeta, g, blocks), zeta, log_v
    linear = np.linalg.solve(np.eye(n) - h * M, z)
    out = family in (Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME) and bool(
        linear @ g.P @ linear >= 1.0
    )
    w, delta, dilated = _branch(family, out, g, n, blocks)
    if not dilated:
        log_v_linear = 0.5 * math.log(float(linear @ g.P @ linear))
        return control(family, log_v_linear, out, linear, g, blocks), linear, log_v_linear

    def form(s):
        return _predicted_form(s, z, g.P, M, w, delta, h)[0]

    lo = hi = _held_log_l(family, log_v, outer)
    step = 1.0
    while form(lo) > 0.0:
        lo -= step
        step *= 2.0
    step = 1.0
    while form(hi) < 0.0:
        hi += step
        step *= 2.0
    s = scipy.optimize.brentq(form, lo, hi, xtol=1e-15, rtol=4.0 * np.finfo(float).eps)
    zeta = _predicted_form(s, z, g.P, M, w, delta, h)[1] / np.exp(w * s)
    if family == Family.FINITE_TIME or out:
        new_log_v = -s
    else:
        new_log_v = _LOG_E_MINUS_1 - _log_expm1(math.exp(min(s, 700.0)))
    return control(family, new_log_v, out, zeta, g, blocks), zeta, new_log_v


def consistent_control(
    family: Family, log_v: float, outer: bool, z, g: ReferenceGains, h: float
) -> float:
    """Return u_k of the ``consistent`` scheme (HCS ``c_hpc``) at z on the chain of n.

    The target Q z = D(1/l) D(e^(-rho s)) e^((M + rho H) s) D(l) z, s = -ln(1 - c) / (rho mu),
    c = mu rho n h l^mu (Q = 0 once c >= 1), rho the smallest generalised eigenvalue of
    (-(P M + M' P), P H + H P) (scipy.linalg.eigh); the linear branch: Q = e^(n h M). u_k is
    the last entry of W^-1 (Q - Ad^n) z, W = [Bd, Ad Bd, ..., Ad^(n-1) Bd] (numpy solve),
    Ad, Bd from scipy's matrix exponential of the augmented chain.
    """
    import scipy.linalg

    n = len(z)
    A, B = _block_chain(n, None)
    K = g.gain_scale * g.K.reshape(1, -1)
    M = A + B @ K
    if log_v == -math.inf or not np.any(z):
        return 0.0
    w, delta, dilated = _branch(family, outer, g, n, None)
    if dilated:
        H = np.diag(w)
        rho = float(
            scipy.linalg.eigh(-(g.P @ M + M.T @ g.P), g.P @ H + H @ g.P, eigvals_only=True)[0]
        )
        big_s = _held_log_l(family, log_v, outer)
        c = delta * rho * n * h * math.exp(delta * big_s)
        if c >= 1.0:
            target = np.zeros(n)
        else:
            s = -math.log1p(-c) / (rho * delta)
            y = scipy.linalg.expm((M + rho * H) * s) @ (np.exp(w * big_s) * z)
            target = np.exp(-w * (big_s + rho * s)) * y
    else:
        target = scipy.linalg.expm(M * n * h) @ z
    e = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * h)
    ad, bd = e[:n, :n], e[:n, n]
    W = np.column_stack([np.linalg.matrix_power(ad, i) @ bd for i in range(n)])
    return float(np.linalg.solve(W, target - np.linalg.matrix_power(ad, n) @ z)[-1])


# ----------------------------------------------------------------------------- plant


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


def _is_chain(A: np.ndarray, B: np.ndarray) -> bool:
    """Whether (A [n, n], B [n, m]) is the chain of n integrators (m = 1)."""
    n = A.shape[0]
    A_c, B_c = _chain(n)
    return B.shape == (n, 1) and np.array_equal(A, A_c) and np.array_equal(B[:, 0], B_c)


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
    """Return (e^{M tau}, int_0^tau e^{M r} dr f) from one exponential of [[M, f], [0, 0]].

    f may be a vector [n] (result [n]) or a matrix [n, r] (result [n, r]).
    """
    n = M.shape[0]
    F = f.reshape(n, -1)
    r = F.shape[1]
    aug = np.zeros((n + r, n + r))
    aug[:n, :n] = M
    aug[:n, n:] = F
    E = expm(aug * tau)
    return E[:n, :n], E[:n, n:].reshape(f.shape)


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


def _quantize(v, q: float):
    """Uniform quantiser q round(v / q) (round half to even); q = 0 leaves v unchanged."""
    if q > 0.0:
        return q * np.round(np.asarray(v) / q)
    return v


# ----------------------------------------------------------------------------- rollout

# channels that make the applied input piecewise constant over a step, read from the channels
# themselves (their ``holds_input`` flags); the delay line, a held implementation and a plant
# other than the chain do as well
HOLDING_CHANNELS = tuple(c.name for c in CHANNELS if c.holds_input and c.name in OPTIONAL_CHANNELS)


def _scenario_params(config: RolloutConfig, params: Mapping[str, Any]) -> dict[str, Any]:
    """Merge the caller's leaves over ``leaf_defaults``; check names, shapes and switches."""
    n = config.n
    shapes = leaf_shapes(n, config.plant.p)
    values = leaf_defaults(n)
    neutral = dict(values)
    unknown = sorted(set(params) - set(values))
    if unknown:
        raise ValueError(
            f"unknown scenario parameters {unknown}; known: {', '.join(sorted(values))}"
        )
    values.update({k: v for k, v in params.items() if v is not None})
    out: dict[str, Any] = {}
    for name, value in values.items():
        arr = np.asarray(value, dtype=np.float64)
        if name == "delta_A" or AXES_BY_LEAF[name].is_vector:
            if not shape_matches(arr.shape, shapes[name]):
                raise ValueError(
                    f"{name} must have shape {shapes_text(shapes[name])}, got {list(arr.shape)}"
                )
            out[name] = arr
        else:
            if arr.shape != ():
                raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
            spec = AXES_BY_LEAF.get(name)
            integer = spec is not None and spec.leaf_dtype() == "int32"
            if integer and float(arr) != math.floor(float(arr)):
                raise ValueError(f"{name} is a step count (an integer), got {float(arr)!r}")
            out[name] = int(arr) if integer else float(arr)

    channels = set(config.channels)

    def switched(channel: str) -> bool:
        if channel == "noise":
            return bool(config.noise)
        if channel == "delay":
            return config.max_delay_steps > 0
        return channel in channels

    for name, value in out.items():
        spec = AXES_BY_LEAF.get(name)
        channel = "uncertainty" if name == "delta_A" else (spec.channel if spec else None)
        if channel is None or switched(channel):
            continue
        if np.any(np.asarray(value) != np.asarray(neutral[name])):
            where = "noise=True" if channel == "noise" else f"channels=('{channel}',)"
            raise ValueError(
                f"{name} = {value!r} differs from its neutral value but the channel {channel!r} "
                f"is off; the JAX run would refuse it (switch it on: {where})"
            )
    p = out
    if not 0 <= p["delay_steps"] <= config.max_delay_steps:
        raise ValueError(f"delay_steps must lie in [0, {config.max_delay_steps}]")
    for name in ("sample_steps", "noise_hold_steps"):
        if p[name] < 1:
            raise ValueError(f"{name} must be >= 1")
    for prefix in ("input_disturbance", "state_disturbance"):
        if p[f"{prefix}_noise_hold_steps"] < 1:
            raise ValueError(f"{prefix}_noise_hold_steps must be >= 1")
    if not 0.0 <= p["sampling_jitter"] < 1.0:
        raise ValueError("sampling_jitter must lie in [0, 1)")
    if not p["u_max"] > 0.0:
        raise ValueError("u_max must be > 0 (inf: no saturation)")
    for name in ("quantization_y", "quantization_u", "actuator_lag"):
        if not p[name] >= 0.0:
            raise ValueError(f"{name} must be >= 0")
    if not p["v_min"] > 0.0:
        raise ValueError("v_min must be > 0")
    return p


def _sequence(name: str, value, steps: int, shape: tuple, power: float, on: bool) -> np.ndarray:
    """A caller-given per-step sample sequence [steps, *shape] (None: zero, if power allows)."""
    if value is None:
        if on and power > 0.0:
            raise ValueError(
                f"{name}: the noise power is > 0 but no sample sequence was given (JAX's PRNG "
                "cannot be reproduced in numpy; pass the samples, or draw some with "
                "band_limited_noise)"
            )
        return np.zeros((steps, *shape))
    arr = np.asarray(value, dtype=np.float64)
    # a stream of one component may come as [steps] or [steps, 1]
    accepted = {(steps, *shape)} | ({(steps,), (steps, 1)} if math.prod(shape) == 1 else set())
    if arr.shape not in accepted:
        raise ValueError(f"{name} must have shape [steps={steps}, *{shape}], got {arr.shape}")
    arr = arr.reshape((steps, *shape))
    if not on and np.any(arr):
        raise ValueError(
            f"nonzero {name} needs its channel switched on in RolloutConfig (noise=True for "
            "the measurement noise) to match the JAX run"
        )
    return arr


def _sample_instants(config: RolloutConfig, p: dict, sample_mask) -> np.ndarray:
    """The [steps] bool mask of V (or control) updates: periodic, or the caller's."""
    steps = config.steps
    if sample_mask is None:
        if "sampling_jitter" in config.channels and p["sampling_jitter"] > 0.0:
            raise ValueError(
                "sampling_jitter > 0: the JAX update instants come from a PRNG stream; pass "
                "sample_mask (from a JAX run, or jittered_sample_mask for statistics)"
            )
        return np.arange(steps) % p["sample_steps"] == 0
    mask = np.asarray(sample_mask)
    if mask.dtype == bool:
        if mask.shape != (steps,):
            raise ValueError(f"a bool sample_mask must have shape [steps={steps}]")
        return mask.copy()
    idx = mask.astype(np.int64).reshape(-1)
    if np.any(idx < 0) or np.any(idx >= steps) or np.any(idx != mask.reshape(-1)):
        raise ValueError(f"sample_mask indices must be integers in [0, steps={steps})")
    out = np.zeros(steps, dtype=bool)
    out[idx] = True
    return out


def _signal(p: dict, prefix: str, t: float, noise) -> Any:
    """c + s t + a sin(2 pi f t + phase) + noise of the disturbance ``prefix`` at time t."""
    wave = p[f"{prefix}_amplitude"] * math.sin(
        2.0 * math.pi * p[f"{prefix}_frequency"] * t + p[f"{prefix}_phase"]
    )
    return p[prefix] + p[f"{prefix}_slope"] * t + wave + noise


def reference_rollout(
    config: RolloutConfig,
    x0,
    gains: Any,
    *,
    noise: np.ndarray | None = None,
    sample_mask=None,
    input_disturbance_noise: np.ndarray | None = None,
    state_disturbance_noise: np.ndarray | None = None,
    trace: bool = False,
    **params: Any,
) -> dict:
    """Simulate one closed loop in plain numpy; return the same metrics as the JAX rollout.

    Args:
        config: the rollout's static settings (n, controller, solver, dt, steps, integrator,
            sampling, max_delay_steps, noise, eps, tail_steps, divergence_bound, plant,
            channels are used).
        x0: [n] initial state.
        gains: P [n, n], K [n] (or [m, n] for an m-input plant), mu, nu, gain_scale (hyperjax
            Gains, mapping or object).
        noise: [steps, n] measurement noise n_k (None: zero), the per-output weights of
            ``noise_weights`` included. Reproduce a JAX run by passing its ``Trace.noise``
            (trace_every=1), or draw one with ``band_limited_noise(..., weights=...)``.
        sample_mask: update instants, a [steps] bool mask or a list of step indices (None:
            every ``sample_steps`` from k = 0). Needed for ``sampling_jitter`` > 0.
        input_disturbance_noise: [steps] (or [steps, m]) noise part of the input disturbance
            (None: zero; required when input_disturbance_noise_power > 0).
        state_disturbance_noise: [steps] noise part of the state disturbance (likewise).
        trace: also return per-step arrays under key "trace".
        **params: Scenario leaves by name, as for ``hyperjax.engine.rollout.make_scenario`` (default
            ``hyperjax.engine.axes.leaf_defaults(n)``): delay_steps, sample_steps, v_min (paper
            solver
            floor), sampling_jitter, quantization_y, quantization_u, u_max, actuator_lag [s],
            input_disturbance (constant), input_disturbance_slope [per s], _amplitude,
            _frequency [Hz], _phase [rad], the same for state_disturbance,
            state_disturbance_direction [n],
            input_gain, delta_A [n, n]; the noise powers and hold steps are only checked
            (the samples are passed in). A leaf away from neutral needs its channel on.
    Returns:
        dict with the fields of ``hyperjax.engine.metrics.Metrics`` (Python floats / bool;
        first_hit_time and time_above_eps [len(eps)] arrays) and, if asked, "trace": dict of
        t [steps], x [steps, n], u_applied, u_computed [steps] (or [steps, m]), log_v [steps],
        noise [steps, n], and the reference's own y [steps, n] (measurement after the
        quantiser), sample [steps] (bool), d [steps] (or [steps, m]) and w [steps].

    Example:
        >>> from hyperjax.design.presets import PAPER_P, PAPER_K
        >>> cfg = RolloutConfig(n=3, controller="hyperexponential", steps=2000, tail_steps=10)
        >>> g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
        >>> m = reference_rollout(cfg, [0.5, 0.0, 0.0], g)
        >>> m["final_norm"] < 0.5
        True
    """
    g = as_reference_gains(gains)
    n, dt, steps, family = config.n, config.dt, config.steps, Family(config.controller)
    x = np.array(x0, dtype=np.float64).reshape(-1)
    if x.shape != (n,) or g.K.shape[-1] != n or g.P.shape != (n, n):
        raise ValueError(f"x0 [n], K [n] (or [m, n]) and P [n, n] must match n = {n}")
    A_nom = np.asarray(config.plant.A, dtype=np.float64)
    B_nom = np.asarray(config.plant.B, dtype=np.float64).reshape(n, -1)
    m = B_nom.shape[1]
    u_shape = () if g.K.ndim == 1 else (g.K.shape[0],)
    if (g.K.ndim == 1 and m != 1) or (g.K.ndim == 2 and g.K.shape[0] != m):
        raise ValueError(f"K must have one row per plant input (m = {m}), got {g.K.shape}")
    p = _scenario_params(config, params)
    on = set(config.channels).__contains__
    C_out = None if config.plant.measures_state else np.asarray(config.plant.C, dtype=np.float64)
    n_out = n if C_out is None else C_out.shape[0]
    noise = _sequence("noise", noise, steps, (n_out,), p["noise_power"], bool(config.noise))
    observer = _ReferenceObserver(config, A_nom, B_nom, dt) if config.estimator.observes else None
    z_obs = p["estimate_fraction"] * x if observer is not None else None
    est_max = np.zeros(n)
    est_sum2 = np.zeros(n)
    noise_d = _sequence(
        "input_disturbance_noise",
        input_disturbance_noise,
        steps,
        u_shape,
        p["input_disturbance_noise_power"],
        on("input_disturbance"),
    )
    noise_w = _sequence(
        "state_disturbance_noise",
        state_disturbance_noise,
        steps,
        (),
        p["state_disturbance_noise_power"],
        on("state_disturbance"),
    )
    samples = _sample_instants(config, p, sample_mask)
    delay_steps, v_min = p["delay_steps"], p["v_min"]
    q_y, q_u, u_max, tau_a = p["quantization_y"], p["quantization_u"], p["u_max"], p["actuator_lag"]
    h_model = int(p["sample_steps"]) * dt  # the implicit schemes' sampling period

    cf = config.canonical
    # with a canonical form the controller works in z = T^-1 y and applies u = F z + G v
    blocks = None if cf is None or len(cf.indices) == 1 else cf.indices
    if cf is not None:
        t_inv, f_pre, g_pre = cf.T_inv, cf.F, cf.G
    ilf = _Ilf(family, g, blocks, getattr(config.solver, "recursion", "") == "printed")
    paper = isinstance(config.solver, PaperSolver)
    chain = _is_chain(A_nom, B_nom)
    holds = (
        config.sampling != "lyapunov"
        or config.max_delay_steps > 0
        or any(on(c) for c in HOLDING_CHANNELS)
        or not chain
        or cf is not None
        or observer is not None
        or config.integral
    )
    # the simulated plant: nominal A, B perturbed by the uncertainty leaves (neutral: 0 and 1)
    A_sim = A_nom + p["delta_A"]
    B_sim = B_nom * p["input_gain"]
    direction = p["state_disturbance_direction"]
    if holds and config.integrator == "exact":
        # x(t+dt) = phi x + gamma_u (u + d) + gamma_w w, with u, d, w held over the step
        phi, gam = _augmented_expm(A_sim, np.column_stack([B_sim, direction]), dt)
        gamma_u, gamma_w = gam[:, :m], gam[:, m]
    lagged = holds and tau_a > 0.0 and config.integrator != "euler"
    if lagged:
        # plant plus lag is one linear system in (x, u_a) driven by the held (u, d, w):
        # [[A, B], [0, -I / tau_a]] with inputs [[0, B, direction], [I / tau_a, 0, 0]]
        m_s = np.zeros((n + m, n + m))
        m_s[:n, :n], m_s[:n, n:], m_s[n:, n:] = A_sim, B_sim, -np.eye(m) / tau_a
        f_s = np.zeros((n + m, 2 * m + 1))
        f_s[:n, m : 2 * m], f_s[:n, 2 * m], f_s[n:, :m] = B_sim, direction, np.eye(m) / tau_a
        phi_s, gam_s = _augmented_expm(m_s, f_s, dt)
        if config.integrator == "rk4":
            gamma_held = _augmented_expm(A_sim, B_sim, dt)[1]
    if not holds:  # the chain (m = 1): the frozen-loop closed form and the per-stage law
        A, B = _chain(n)
        bk = g.gain_scale * g.K.reshape(-1)
        a_cl = A + np.outer(B, bk)
    lag_ratio = dt / tau_a if tau_a > 0.0 else 0.0
    lag_mean = -math.expm1(-lag_ratio) / lag_ratio if tau_a > 0.0 else 1.0
    lag_decay = math.exp(-lag_ratio) if tau_a > 0.0 else 0.0
    eps = list(config.eps)
    tail_start = steps - config.tail_steps

    def held_rhs(v, w):
        def f(xx):
            return A_sim @ xx + B_sim @ v + direction * w

        return f

    # solver state (Remark 1's INITIALIZATION: b = V_0 = 1, a set to Vmin on the first STEP)
    pa, pb = 0.0, 1.0
    log_v_i, outer_i = 0.0, False  # held V_i and its branch (before the first update)
    log_v_held = 0.0  # the level an implicit scheme holds (its V at the predicted state)
    zero_u = _as_u(np.zeros(u_shape))
    u_held = zero_u
    u_lag = np.zeros(u_shape)  # actuator lag state u_a
    depth = config.max_delay_steps + 1
    ring = [zero_u] * depth
    u_prev = zero_u
    v_int = np.zeros(u_shape)  # the PI integrator (config.integral)
    diverged = False

    norm = _norm(x)
    final_norm = norm
    tail_max = tail_sum2 = integral = max_u = tv_u = 0.0
    tail_pow = []  # p ln|x| over the tail, for the power mean
    above = [0.0] * len(eps)
    first_hit = [0.0 if norm <= e else math.inf for e in eps]
    final_log_v = min_log_v = math.inf
    divergence_time = math.inf
    floor_time, floor_gain, floor_steps = math.inf, math.nan, 0  # Remark 1's Vmin floor
    # the optional metrics: tail variation of u, tail |x_i|, tail |u|, time to numerical zero
    tail_tv_u = tail_max_u = 0.0
    tail_amp = np.zeros(n)
    zero_time = 0.0 if norm <= ZERO_THRESHOLD else math.inf
    has_floor = paper and family != Family.LINEAR
    names = ("t", "x", "u_applied", "u_computed", "log_v", "noise", "y", "sample", "d", "w")
    rec = {k: [] for k in names} if trace else {}

    for k in range(steps):
        # 1. measurement
        nk = noise[k]
        y = _quantize((x if C_out is None else C_out @ x) + nk, q_y)
        x_hat = y if observer is None else z_obs
        z = x_hat if cf is None else t_inv @ x_hat
        # 2. sampling and the V solver
        is_sample = bool(samples[k])
        if is_sample:
            if paper and family != Family.LINEAR:
                for _ in range(config.solver.steps_per_update):
                    pa, pb = ilf.paper_step(pa, pb, z, v_min)
                log_v_i = math.log(pb) if np.any(z) else -math.inf
                outer_i = ilf.outer(z)
            else:
                log_v_i, outer_i = ilf.exact_log_v(z)
        # 3. control
        zeta = z
        if config.sampling == "consistent":
            u_now = consistent_control(family, log_v_i, outer_i, z, g, h_model)
        elif config.sampling in ("semi_implicit", "implicit"):
            u_now, zeta, log_v_level = digital_control(
                config.sampling, family, log_v_i, outer_i, z, g, h_model, blocks
            )
            if is_sample:
                log_v_held = log_v_level  # the implicit scheme holds the level of z+
        else:
            u_now = control(family, log_v_i, outer_i, z, g, blocks)
        if config.integral:
            u_now = _as_u(np.asarray(u_now) + v_int)
        if cf is not None:
            u_now = _as_u(f_pre @ zeta + g_pre @ np.reshape(u_now, (m,)))
            u_now = float(u_now[0]) if u_shape == () else u_now
        if is_sample:
            u_held = u_now
        u_computed = u_now if config.sampling == "lyapunov" else u_held
        if observer is not None:
            estimate_error = x_hat - x
            z_obs = observer.advance(z_obs, y, u_computed)
        if config.integral:
            # conditional integration: frozen while an input saturates the way u_i pushes it
            u_i = np.asarray(integrand(family, log_v_i, outer_i, z, g, blocks))
            push = u_i if cf is None else g_pre @ np.reshape(u_i, (m,))
            cap = u_max if on("saturation") else math.inf
            uc = np.reshape(u_computed, np.shape(push))
            if np.any((np.abs(uc) > cap) & (push * uc > 0.0)):
                u_i = np.zeros_like(u_i)
            v_int = v_int + dt * np.reshape(u_i, u_shape)
        # 4. actuator: delay, quantiser, saturation, lag
        if config.max_delay_steps > 0:
            ring[k % depth] = u_computed
            u = ring[(k - delay_steps) % depth] if k >= delay_steps else zero_u
        else:
            u = u_computed
        u = np.clip(_quantize(u, q_u), -u_max, u_max)
        u_lag_start = u_lag  # u_a(t_k), the lag's state entering the step
        if tau_a > 0.0:
            u_applied = _as_u(u + (u_lag - u) * lag_mean)
            u_lag = u + (u_lag - u) * lag_decay
        else:
            u_applied = _as_u(u)
            u_lag = np.asarray(u, dtype=np.float64)
        # 5. plant input, held over the step
        t_mid = (k + 0.5) * dt
        d = _signal(p, "input_disturbance", t_mid, noise_d[k])
        w = float(_signal(p, "state_disturbance", t_mid, noise_w[k]))

        # 6.-7. plant and integration
        with np.errstate(all="ignore"):
            if holds:
                v = np.reshape(np.asarray(u_applied) + d, (m,))
                if config.integrator == "euler":  # the lag's step mean held
                    x_next = x + dt * held_rhs(v, w)(x)
                elif lagged and config.integrator == "exact":
                    drive = np.concatenate([np.reshape(u, (m,)), np.reshape(d, (m,)), [w]])
                    x_next = (phi_s @ np.concatenate([x, np.reshape(u_lag_start, (m,))]))[:n]
                    x_next = x_next + (gam_s @ drive)[:n]
                elif config.integrator == "rk4":
                    x_next = _rk4(held_rhs(v, w), x, dt)
                    if lagged:  # u_a(t) = u + e e^(-s/tau_a): its exact part beyond the mean
                        e = np.reshape(u_lag_start - np.asarray(u), (m,))
                        x_next = x_next + (phi_s[:n, n:] - lag_mean * gamma_held) @ e
                else:
                    x_next = phi @ x + gamma_u @ v + gamma_w * w
            elif config.integrator == "euler":
                x_next = x + dt * _plant(x, u_applied)
            elif config.integrator == "rk4":
                # the law at every stage, V_i, its branch and the noise sample held
                def law(xx, lv=log_v_i, out=outer_i, nk=nk):
                    return _plant(xx, control(family, lv, out, xx + nk, g))

                x_next = _rk4(law, x, dt)
            elif log_v_i == -math.inf:  # y = 0 at the sample: u = 0 until the next one
                x_next = _augmented_expm(A, B, dt)[0] @ x
            else:
                # frozen loop in z = D_w(l) x: z' = l^delta ((A + BK) z + B K D_w(l) n)
                s, wts, delta = _level(family, log_v_i, outer_i, g, n)
                dil = np.exp(wts * s)
                forcing = B * float(bk @ (dil * nk))
                growth, kick = _augmented_expm(a_cl, forcing, math.exp(delta * s) * dt)
                x_next = (growth @ (dil * x) + kick) / dil

        # XLA on CPU flushes subnormal results to zero: so does the reference, so that a
        # finite-time collapse reaches x = 0 at the same step in both
        x_next = np.where(np.abs(x_next) < _TINY, 0.0, x_next)
        # 8. divergence and metrics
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
                tail_tv_u += float(np.sum(np.abs(np.asarray(u_applied) - u_prev)))
                tail_max_u = max(tail_max_u, float(np.max(np.abs(u_applied))))
                tail_amp = np.maximum(tail_amp, np.abs(x))
                if observer is not None:
                    est_max = np.maximum(est_max, np.abs(estimate_error))
                    est_sum2 = est_sum2 + estimate_error**2
            for j, e in enumerate(eps):
                if norm_next <= e and first_hit[j] == math.inf:
                    first_hit[j] = t_next
            if norm_next <= ZERO_THRESHOLD and zero_time == math.inf:
                zero_time = t_next
            for j, e in enumerate(eps):
                above[j] += dt * _sigmoid(_log(norm_next / e) / SMOOTH_PASSAGE_WIDTH)
            integral += 0.5 * dt * (norm_prev**2 + norm_next**2)
            max_u = max(max_u, float(np.max(np.abs(u_applied))))
            if k > 0:
                tv_u += float(np.sum(np.abs(np.asarray(u_applied) - u_prev)))
            u_prev = u_applied
            if is_sample:
                final_log_v = log_v_i
                min_log_v = min(min_log_v, log_v_i)
            if has_floor and math.isfinite(log_v_i) and log_v_i <= math.log(v_min):
                floor_steps += 1
                if floor_time == math.inf:
                    floor_time = t_next
                    floor_gain = math.exp(_level(family, log_v_i, outer_i, g, n)[0])
        if trace:
            rec["t"].append(t_next)
            rec["x"].append(x.copy())
            rec["u_applied"].append(u_applied)
            rec["u_computed"].append(u_computed)
            rec["log_v"].append(log_v_i if config.sampling != "implicit" else log_v_held)
            rec["noise"].append(nk)
            rec["y"].append(np.array(y, dtype=np.float64))
            rec["sample"].append(is_sample)
            rec["d"].append(d)
            rec["w"].append(w)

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
        "floor_time": floor_time,
        "floor_gain": floor_gain,
        "floor_fraction": floor_steps / steps,
    }
    optional = {
        "chattering_index": tail_tv_u / (config.tail_steps * dt),
        "tail_amplitude": tail_amp,
        "tail_max_abs_u": tail_max_u,
        "zero_time": zero_time,
    }
    out.update((name, optional[name]) for name in config.metrics)
    if observer is not None:
        out["estimation_tail_max"] = est_max
        out["estimation_tail_rms"] = np.sqrt(est_sum2 / config.tail_steps)
    if trace:
        out["trace"] = {
            k: np.asarray(v, dtype=bool if k == "sample" else np.float64) for k, v in rec.items()
        }
    return out


class _ReferenceObserver:
    """The observer z' = A z + B u + S(e) e of ``config.estimator`` on the nominal model, in
    numpy: S(e) from ``ObserverDesign.gain`` (|e| floored as the rollout does), the implicit
    update by LAPACK's solves, the exact one by this module's own matrix exponential."""

    def __init__(self, config: RolloutConfig, A: np.ndarray, B: np.ndarray, dt: float):
        est = config.estimator
        self.design, self.update, self.dt = est.design, est.update, dt
        self.A, self.B, self.C = A, B, np.asarray(config.plant.C, dtype=np.float64)
        if self.update == "exact":
            S = self.design.linear_gain()
            self.phi, gam = _augmented_expm(A + S @ self.C, np.column_stack([B, -S]), dt)
            self.gamma_u, self.gamma_y = gam[:, : B.shape[1]], gam[:, B.shape[1] :]

    def advance(self, z: np.ndarray, y, u) -> np.ndarray:
        y = np.reshape(np.asarray(y, dtype=np.float64), (-1,))
        bu = self.B @ np.reshape(np.asarray(u, dtype=np.float64), (-1,))
        if self.update == "exact":
            return self.phi @ z + self.gamma_u @ np.reshape(u, (-1,)) + self.gamma_y @ y
        e = self.C @ z - y
        S = self.design.gain(max(float(np.sqrt(np.sum(e * e))), ERROR_FLOOR))
        h = self.dt
        if self.update == "explicit":
            return z + h * (self.A @ z + bu + S @ e)
        # Woodbury around N = I - h A, as the rollout (S C has rank p; S is unbounded as
        # |e| -> 0, where a solve with the whole I - h (A + S C) loses digits)
        N = np.eye(z.shape[0]) - h * self.A
        w = np.linalg.solve(N, z + h * bu - h * S @ y)
        ns = np.linalg.solve(N, h * S)
        return w + ns @ np.linalg.solve(np.eye(self.C.shape[0]) - self.C @ ns, self.C @ w)


def _power_mean(log_terms: list[float], count: int) -> float:
    """(sum_i e^{log_terms_i} / count)^(1/p) computed in log space (p = SOFT_MAX_POWER)."""
    top = max(log_terms, default=-math.inf)
    if top == -math.inf:
        return 0.0
    log_sum = top + math.log(math.fsum(math.exp(t - top) for t in log_terms))
    return math.exp((log_sum - math.log(count)) / SOFT_MAX_POWER)


__all__ = [
    "HOLDING_CHANNELS",
    "METRIC_NAMES",
    "ReferenceGains",
    "as_reference_gains",
    "band_limited_noise",
    "control",
    "expm",
    "integrand",
    "jittered_sample_mask",
    "log_rho",
    "reference_rollout",
    "solve_log_l",
]
