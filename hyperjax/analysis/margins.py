"""Robustness margins by batched bisection, and accuracy exponents with bootstrap intervals.

Margins (per controller and V solver): the largest input delay, the smallest actuator bound
u_max and the largest scale of the model-uncertainty box for which the loop still converges,
"converges" meaning tail max |x| <= a threshold and no divergence. Each round of the bisection
evaluates several interior levels of the bracket in one batched call and keeps the sub-bracket
where the verdict changes (a monotone verdict is assumed, as in any bisection).

Accuracy exponents: tail max |x_i| ~ c eps^p_i fitted per state component by least squares in
log-log over the levels of a perturbation (noise amplitude, delay, sampling period), with a
pairs-bootstrap percentile interval widened to the local slopes between neighbouring levels.

What homogeneity predicts depends on the perturbation's class, not only on its size (MATH.md
point 11). The FT loop is homogeneous of degree -mu with weights r_i = 1 + (n - i) mu: if x(t)
is a solution, so is D(l) x(l^mu t), so at amplitude l^-r_i its time scale is l^-mu that of the
unit level (here the frozen loop l^mu (A + BK) gives the time constants). Map a perturbation by
the dilation and ask for which l it becomes a unit-size one; the residual then is |x_i| ~ l^-r_i:

- **bounded noise** of amplitude eps in every component that may vary on the loop's own time
  scale (Levant 2005; Bernuau, Efimov, Perruquetti and Polyakov 2014): component i maps to
  l^r_i eps, the largest weight r_1 sets l^-r_1 = eps, so p_i = r_i / r_1. **Slow noise** (held
  for t_c much longer than the loop's slowest time constant) is a sequence of steps, each
  followed by a settled step response of amplitude eps: the same p_i = r_i / r_1, on the max.
- **white noise** (held for t_c much shorter than the loop's fastest time constant), standard
  deviation eps, intensity q = eps^2 t_c: time-scaling a white noise by l^mu multiplies its
  intensity by l^-mu, so component i maps to intensity l^(2 r_i + mu) q: the weight becomes
  r_i + mu / 2, l^-(r_1 + mu / 2) = eps sqrt(t_c) and p_i = 2 r_i / (2 r_1 + mu). The scaling
  holds in law, exactly for a stationary statistic (the tail RMS); the tail max over a fixed
  window also sees the number of loop time constants in the window change with eps (a
  sqrt(ln) factor, about -0.02 on p here).
- **delay tau, or the input held over h** (zoh): time maps by l^mu, p_i = r_i / mu.
- **V sampled only** (Proposition 1, Corollary 2) converges to the origin: no residual set to
  scale, no prediction. A loop whose gain is capped by Remark 1's floor (level l_f) is linear
  near the origin: noise gives p_i = 1, and a delay or sampling below its margin converges.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hyperjax.errors import InvalidParameterError

# local slopes of one curve that differ by at most this are one asymptotic regime (the
# reports' verdicts on fitted exponents: a larger spread makes them indeterminate)
SLOPE_SPREAD = 0.5


@dataclass(frozen=True)
class Bracket:
    """Outcome of a bisection: the last passing and first failing levels, and a status.

    status: 'found' (good passes, bad fails, |bad - good| at the tolerance), 'none' (even the
    good end fails: the margin is below the range) or 'beyond' (the bad end passes: the margin
    is at least the range's end). evaluations: rollouts used.
    """

    good: float
    bad: float
    status: str
    evaluations: int

    @property
    def margin(self) -> float:
        return self.good if self.status != "none" else math.nan


def _levels(good: float, bad: float, points: int, log: bool, integer: bool) -> np.ndarray:
    i = np.arange(1, points + 1) / (points + 1)
    if log:
        levels = good * (bad / good) ** i
    else:
        levels = good + (bad - good) * i
    if integer:
        levels = np.unique(np.round(levels))
        levels = levels[(levels != good) & (levels != bad)]
        if good > bad:
            levels = levels[::-1]
    return levels


def bisect(
    passes: Callable[[np.ndarray], np.ndarray],
    good: float,
    bad: float,
    *,
    points: int = 7,
    rounds: int = 4,
    log: bool = False,
    integer: bool = False,
    check_ends: bool = True,
) -> Bracket:
    """Locate where ``passes`` turns from True (at ``good``) to False (at ``bad``).

    Args:
        passes: levels [k] -> verdicts [k] bool, one batched evaluation per call.
        good, bad: the ends of the range (either order: good > bad searches downwards).
        points: interior levels per round (the bracket shrinks by points + 1 per round).
        rounds: number of rounds (integer levels stop once the ends are adjacent).
        log: geometric spacing (ends must be > 0).
        integer: levels are whole numbers (step counts).
        check_ends: evaluate both ends first (status 'none' / 'beyond' when they disagree).
    Returns:
        Bracket(good, bad, status, evaluations).

    Example:
        >>> bisect(lambda v: v < 0.3, 0.0, 1.0, points=9, rounds=3).good  # doctest: +ELLIPSIS
        0.29...
    """
    if log and not (good > 0 and bad > 0):
        raise InvalidParameterError(f"log bisection needs positive ends, got {good}, {bad}")
    if points < 1 or rounds < 1:
        raise InvalidParameterError("bisection needs points >= 1 and rounds >= 1")
    evaluations = 0
    if check_ends:
        ends = np.asarray(passes(np.array([good, bad], dtype=float)), dtype=bool)
        evaluations += 2
        if not ends[0]:
            return Bracket(good, bad, "none", evaluations)
        if ends[1]:
            return Bracket(bad, bad, "beyond", evaluations)
    for _ in range(rounds):
        levels = _levels(good, bad, points, log, integer)
        if levels.size == 0:
            break
        verdicts = np.asarray(passes(levels), dtype=bool)
        evaluations += levels.size
        fail = np.flatnonzero(~verdicts)
        if fail.size == 0:
            good = float(levels[-1])
        else:
            j = int(fail[0])
            bad = float(levels[j])
            if j > 0:
                good = float(levels[j - 1])
    return Bracket(float(good), float(bad), "found", evaluations)


# ---------------------------------------------------------------- the linear-loop check


@dataclass(frozen=True)
class LinearDelayMargin:
    """Delay margin of a linear loop by its phase margin: tau = phi / w_c (MATH.md point 10).

    tau [s]: the smallest delay that puts a closed-loop pole on the imaginary axis;
    phase_margin [rad] and crossover [rad/s] of the gain crossover that sets it.
    """

    tau: float
    phase_margin: float
    crossover: float


def linear_delay_margin(A, B, K) -> LinearDelayMargin:
    """Return the delay margin of u = K x on x' = A x + B u (one input) from the loop broken at
    the input, L(s) = -K (sI - A)^-1 B: at each gain crossover |L(j w)| = 1 the delay
    (pi + arg L(j w)) mod 2 pi / w closes the loop on the imaginary axis; the smallest wins.

    Example:
        >>> A, B = np.zeros((1, 1)), np.ones((1, 1))   # x' = u, u = -2 x: tau = pi / 4
        >>> round(linear_delay_margin(A, B, [[-2.0]]).tau, 6)
        0.785398
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    K = np.asarray(K, dtype=float).reshape(1, -1)
    if B.shape[1] != 1:
        raise InvalidParameterError("linear_delay_margin needs a one-input loop")
    eye = np.eye(A.shape[0])

    def loop(w: float) -> complex:
        return complex(-(K @ np.linalg.solve(1j * w * eye - A, B))[0, 0])

    grid = np.logspace(-4, 4, 4001)
    excess = np.array([abs(loop(w)) - 1.0 for w in grid])
    best = LinearDelayMargin(math.inf, math.nan, math.nan)
    for i in np.flatnonzero(np.sign(excess[:-1]) != np.sign(excess[1:])):
        lo, hi = math.log(grid[i]), math.log(grid[i + 1])
        for _ in range(100):  # bisection on ln w to the last bits
            mid = 0.5 * (lo + hi)
            if (abs(loop(math.exp(mid))) > 1.0) == (excess[i] > 0):
                lo = mid
            else:
                hi = mid
        w = math.exp(0.5 * (lo + hi))
        phi = (math.pi + np.angle(loop(w))) % (2.0 * math.pi)
        if phi / w < best.tau:
            best = LinearDelayMargin(float(phi / w), float(phi), float(w))
    return best


def linear_sampling_limit(A, B, K, h_max: float = 10.0) -> float:
    """Return the smallest sampling period h at which the explicit (zoh) linear loop loses
    stability: the spectral radius of Ad + Bd K reaches 1, Ad = e^(hA), Bd = int_0^h e^(sA) B.

    The held-input model over h is exact (the augmented matrix exponential), so the limit is
    a closed form of the discrete loop; it is located on a grid of ln h and refined by
    bisection on the first crossing.

    Example:
        >>> h = linear_sampling_limit([[0.0]], [[1.0]], [[-2.0]])  # x+ = (1 - 2h) x: h = 1
        >>> round(h, 6)
        1.0
    """
    import scipy.linalg

    A = np.asarray(A, dtype=float)
    n = A.shape[0]
    B = np.asarray(B, dtype=float).reshape(n, -1)
    K = np.asarray(K, dtype=float).reshape(B.shape[1], n)
    aug = np.zeros((n + B.shape[1], n + B.shape[1]))
    aug[:n, :n], aug[:n, n:] = A, B

    def radius(h: float) -> float:
        e = scipy.linalg.expm(aug * h)
        return float(np.max(np.abs(np.linalg.eigvals(e[:n, :n] + e[:n, n:] @ K))))

    grid = np.logspace(-6, math.log10(h_max), 2001)
    above = np.array([radius(h) >= 1.0 for h in grid])
    if not above.any():
        return math.inf
    i = int(np.argmax(above))
    if i == 0:
        return 0.0
    lo, hi = math.log(grid[i - 1]), math.log(grid[i])
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if radius(math.exp(mid)) >= 1.0 else (mid, hi)
    return math.exp(0.5 * (lo + hi))


def level_at(P, weights, x) -> float:
    """Return the ILF level l > 0 at x: the root of x' D(l) P D(l) x = 1, D(l) = diag(l^w).

    The FT and HE laws share it inside x'Px < 1 (MATH.md point 1); l = 1/V for FT and
    rho(V) for HE. Bisection on ln l (the left side increases with l).
    """
    P = np.asarray(P, dtype=float)
    w = np.asarray(weights, dtype=float)
    x = np.asarray(x, dtype=float)
    if not np.any(x):
        return math.inf

    def excess(s: float) -> float:
        z = np.exp(w * s) * x
        return float(z @ P @ z) - 1.0

    lo, hi = -1.0, 1.0
    while excess(lo) > 0:
        lo *= 2.0
    while excess(hi) < 0:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if excess(mid) < 0 else (lo, mid)
    return math.exp(0.5 * (lo + hi))


def floor_level(family: str, v_min: float) -> float:
    """Return the level Remark 1's floor Vmin caps the gain at: rho(Vmin) for HE, 1/Vmin for FT."""
    if family.startswith("hyperexponential"):
        return math.log1p((math.e - 1.0) / v_min)
    return 1.0 / v_min


# ---------------------------------------------------------------- accuracy exponents


@dataclass(frozen=True)
class Exponent:
    """A fitted power law value ~ c level^p: p, ln c, a bootstrap interval of p (low, high)
    and the local slopes between neighbouring levels (seeds averaged in log), low to high."""

    p: float
    log_c: float
    low: float
    high: float
    points: int
    local: tuple[float, ...] = ()

    @property
    def spread_low(self) -> float:
        """The bootstrap interval widened to the smallest local slope."""
        return float(min(self.low, *self.local)) if self.local else self.low

    @property
    def spread_high(self) -> float:
        """The bootstrap interval widened to the largest local slope."""
        return float(max(self.high, *self.local)) if self.local else self.high

    @property
    def slope_spread(self) -> float:
        """The range of the local slopes (0 with fewer than two): how far the fit drifts."""
        return float(np.ptp(self.local)) if len(self.local) > 1 else 0.0

    def verdict(self, predicted: float, tolerance: float) -> str:
        """Whether ``predicted`` lies in the widened interval: 'yes', 'no', or 'indeterminate'
        where the local slopes spread by more than ``tolerance`` (the fit is not in one
        asymptotic regime: the widened interval holds the drift, not an uncertainty of p) or
        there is no fit; '' without a prediction (NaN).

        Example:
            >>> Exponent(2.0, 0.0, 1.9, 2.1, 8, (1.0, 3.0)).verdict(2.0, 0.5)
            'indeterminate'
            >>> Exponent(2.0, 0.0, 1.9, 2.1, 8, (2.0, 2.0)).verdict(2.0, 0.5)
            'yes'
        """
        if math.isnan(predicted):
            return ""
        if math.isnan(self.p) or not self.slope_spread <= tolerance:
            return "indeterminate"
        return "yes" if self.spread_low <= predicted <= self.spread_high else "no"


def fit_power_law(
    levels: np.ndarray,
    values: np.ndarray,
    *,
    bootstrap: int = 1000,
    confidence: float = 0.95,
    seed: int = 0,
) -> Exponent:
    """Fit ln value = ln c + p ln level by least squares; pairs-bootstrap interval of p.

    Args:
        levels: [k] perturbation levels (> 0), one per observation (repeated for seeds).
        values: [k] observed tail max |x_i| (> 0; others are dropped).
        bootstrap: resamples of the (level, value) pairs with replacement.
        confidence: interval level (percentile interval).
        seed: numpy seed of the resampling.
    Returns:
        Exponent (NaN p when fewer than two distinct levels remain); ``local`` holds the
        slopes between neighbouring levels of the mean ln value at each level.
    """
    x = np.asarray(levels, dtype=float)
    y = np.asarray(values, dtype=float)
    ok = (x > 0) & (y > 0) & np.isfinite(x) & np.isfinite(y)
    lx, ly = np.log(x[ok]), np.log(y[ok])
    if np.unique(lx).size < 2:
        return Exponent(math.nan, math.nan, math.nan, math.nan, int(ok.sum()))
    p, c = np.polyfit(lx, ly, 1)
    rng = np.random.default_rng(seed)
    slopes = []
    for _ in range(bootstrap):
        idx = rng.integers(0, lx.size, lx.size)
        if np.unique(lx[idx]).size < 2:
            continue
        slopes.append(np.polyfit(lx[idx], ly[idx], 1)[0])
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(slopes, [alpha, 1.0 - alpha]) if slopes else (math.nan, math.nan)
    levels_in = np.unique(lx)
    means = np.array([ly[lx == v].mean() for v in levels_in])
    local = tuple(float(v) for v in np.diff(means) / np.diff(levels_in))
    return Exponent(float(p), float(c), float(low), float(high), int(lx.size), local)


def homogeneous_weights(n: int, mu: float) -> np.ndarray:
    """Return the weights r_i = 1 + (n - i) mu of the chain's dilation (MATH.md), [n]."""
    return 1.0 + (n - np.arange(1, n + 1)) * mu


# the perturbation classes predicted_exponents knows ('noise' is the bounded one)
PREDICTION_KINDS = ("bounded_noise", "slow_noise", "white_noise", "delay", "held_input", "linear")
# a level counts in a prediction's test only when its tail is this far above the unperturbed
# loop's (below it the fit reads the unperturbed transient or its numerical floor)
ABOVE_UNPERTURBED = 10.0


def predicted_exponents(kind: str, n: int, mu: float) -> np.ndarray:
    """Homogeneity prediction of the accuracy exponents p_i of the FT design, [n].

    kind 'bounded_noise' (alias 'noise') and 'slow_noise': p_i = r_i / r_1; 'white_noise':
    p_i = 2 r_i / (2 r_1 + mu); 'delay' and 'held_input' (zoh over h): p_i = r_i / mu;
    'linear' (a floored, linear loop under noise): p_i = 1. Derivations in the module docstring.

    Example:
        >>> predicted_exponents("white_noise", 3, 0.2).round(3)
        array([0.933, 0.8  , 0.667])
    """
    r = homogeneous_weights(n, mu)
    if kind in ("noise", "bounded_noise", "slow_noise"):
        return r / r[0]
    if kind == "white_noise":
        return 2.0 * r / (2.0 * r[0] + mu)
    if kind in ("delay", "held_input"):
        return r / mu
    if kind == "linear":
        return np.ones(n)
    raise InvalidParameterError(f"no prediction for {kind!r}; known: {PREDICTION_KINDS}")


@dataclass(frozen=True)
class LoopTimes:
    """Time constants of the frozen loop l^mu (A + BK) at the level of each residual [k].

    level: l at the residual (capped at the floor's level where there is one); fast / slow
    [s]: 1 / (l^mu max|eig(A + BK)|) and 1 / (l^mu min|Re eig(A + BK)|).
    """

    level: np.ndarray
    fast: np.ndarray
    slow: np.ndarray


def loop_times(P, A_cl, weights, mu: float, residuals, floor: float = math.inf) -> LoopTimes:
    """Time constants of the homogeneous loop at each residual.

    Args:
        P: [n, n] ILF matrix; A_cl: [n, n] nominal closed loop A + BK; weights: [n] r_i.
        residuals: [k, n] a typical |x_i| at each level (e.g. the tail max, seeds averaged
            in log); floor: the level Remark 1's floor caps the gain at (inf: none).
    Returns:
        LoopTimes with [k] arrays.
    """
    eig = np.abs(np.linalg.eigvals(np.asarray(A_cl, dtype=float)))
    re = np.abs(np.linalg.eigvals(np.asarray(A_cl, dtype=float)).real)
    level = np.array([min(level_at(P, weights, x), floor) for x in np.atleast_2d(residuals)])
    scale = level**mu
    return LoopTimes(level, 1.0 / (scale * eig.max()), 1.0 / (scale * re.min()))


# a hold counts as white below WHITE_BELOW x the fastest time constant, as slow above
# SLOW_ABOVE x the slowest (five time constants: the step response has settled to e^-5)
WHITE_BELOW, SLOW_ABOVE = 0.2, 5.0


def noise_regime(hold: float, times: LoopTimes) -> str:
    """'white', 'slow' or 'indeterminate': a noise held for ``hold`` [s] against the loop.

    White where hold <= WHITE_BELOW x the fastest time constant at every level, slow where
    hold >= SLOW_ABOVE x the slowest at every level; in between neither limit applies.

    Example:
        >>> t = LoopTimes(np.ones(2), np.array([0.05, 0.1]), np.array([0.2, 0.5]))
        >>> noise_regime(0.004, t), noise_regime(5.0, t), noise_regime(0.1, t)
        ('white', 'slow', 'indeterminate')
    """
    if np.all(hold <= WHITE_BELOW * times.fast):
        return "white"
    if np.all(hold >= SLOW_ABOVE * times.slow):
        return "slow"
    return "indeterminate"


__all__ = [
    "SLOPE_SPREAD",
    "Bracket",
    "Exponent",
    "LinearDelayMargin",
    "LoopTimes",
    "bisect",
    "fit_power_law",
    "homogeneous_weights",
    "floor_level",
    "level_at",
    "linear_delay_margin",
    "linear_sampling_limit",
    "loop_times",
    "noise_regime",
    "PREDICTION_KINDS",
    "predicted_exponents",
]
