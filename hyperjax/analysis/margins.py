"""Robustness margins by batched bisection, and accuracy exponents with bootstrap intervals.

Margins (per controller and V solver): the largest input delay, the smallest actuator bound
u_max and the largest scale of the model-uncertainty box for which the loop still converges,
"converges" meaning tail max |x| <= a threshold and no divergence. Each round of the bisection
evaluates several interior levels of the bracket in one batched call and keeps the sub-bracket
where the verdict changes (a monotone verdict is assumed, as in any bisection).

Accuracy exponents: tail max |x_i| ~ c eps^p_i fitted per state component by least squares in
log-log over the levels of a perturbation (noise amplitude, delay, sampling period), with a
pairs-bootstrap percentile interval. For a homogeneous finite-time loop of degree -mu with
weights r_i (here r_i = q_i = 1 + (n - i) mu, MATH.md), the homogeneity argument of Levant
(2005) and Bernuau, Efimov, Perruquetti and Polyakov (2014) predicts p_i = r_i / r_1 for a
measurement noise of amplitude eps in every component (the dilation that maps the noise into a
unit ball is set by the largest weight r_1) and p_i = r_i / mu for a delay or a sampling period
(time scales by l^mu under the dilation).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hyperjax.errors import InvalidParameterError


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
    """A fitted power law value ~ c level^p: p, ln c and a bootstrap interval of p."""

    p: float
    log_c: float
    low: float
    high: float
    points: int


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
        Exponent (NaN p when fewer than two distinct levels remain).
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
    return Exponent(float(p), float(c), float(low), float(high), int(lx.size))


def homogeneous_weights(n: int, mu: float) -> np.ndarray:
    """Return the weights r_i = 1 + (n - i) mu of the chain's dilation (MATH.md), [n]."""
    return 1.0 + (n - np.arange(1, n + 1)) * mu


def predicted_exponents(axis: str, n: int, mu: float) -> np.ndarray:
    """Homogeneity prediction of the accuracy exponents p_i for the FT design, [n].

    axis 'noise': p_i = r_i / r_1 (noise amplitude in every component); 'delay' and
    'sampling_period': p_i = r_i / mu (time scales by l^mu under the dilation).
    """
    r = homogeneous_weights(n, mu)
    if axis == "noise":
        return r / r[0]
    if axis in ("delay", "sampling_period"):
        return r / mu
    raise InvalidParameterError(f"no prediction for axis {axis!r}")


__all__ = [
    "Bracket",
    "Exponent",
    "LinearDelayMargin",
    "bisect",
    "fit_power_law",
    "homogeneous_weights",
    "floor_level",
    "level_at",
    "linear_delay_margin",
    "predicted_exponents",
]
