"""Nested-exponential convergence rates (rhodef), the comparison equation (comlem), rate fits.

Plain numpy/scipy, no JAX (pandas only for the calibration tables). Three groups of tools:

* :func:`rho` is the nested exponential ``rho_{r,alpha}`` of (rhodef),
  ``rho_0(t) = alpha_0 t`` and ``rho_i(t) = alpha_i (exp(rho_{i-1}(t)) - exp(rho_{i-1}(0)))``.
  Since ``rho_i(0) = 0`` for every ``i`` this is ``alpha_i * expm1(rho_{i-1}(t))``.
* :func:`sigma`, :func:`comparison_rhs` and :func:`comparison_solution` are the right side of
  the comparison equation (comlem) ``y' = -alpha_0 y prod_i sigma_i(y / y0)`` and its exact
  solution ``y0 exp(-rho_{r,alpha}(t))``, so that an integrator can be checked against it.
* :func:`fit_rate` classifies a measured decay ``||x(t)||`` on its time window as exponential,
  hyperexponential of degree 1 or 2 (Definition 5), finite-time (``(T - t)^p``, Fig. 1),
  sub-exponential (``(1 + t/s)^-p``), or ``'indeterminate'`` when the window cannot tell these
  apart, by a penalised (BIC-type) comparison of model families fitted to ``-ln ||x||``.
  :func:`calibration_set`, :func:`classify_cases` and :func:`confusion_matrix` measure how
  often it is right on labelled closed forms.
"""

from __future__ import annotations

import functools
import math
import zlib
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import leastsq

from hyperjax.errors import InvalidParameterError

if TYPE_CHECKING:  # pandas is imported lazily: only the calibration tables need it
    import pandas as pd

__all__ = [
    "CLASS_LABELS",
    "CalibrationCase",
    "ModelFit",
    "OUTCOMES",
    "RateFit",
    "calibration_set",
    "classify_cases",
    "comparison_rhs",
    "comparison_solution",
    "confusion_matrix",
    "fit_rate",
    "rho",
    "sigma",
]

#: Smallest number of usable samples :func:`fit_rate` fits (fewer gives 'insufficient_data').
MIN_POINTS = 5
#: Default floor: samples at or below it count as "the state reached zero".
DEFAULT_FLOOR = 1e-300
#: Largest degree :func:`fit_rate` accepts (degree-3 fits are too ill-conditioned to be useful).
MAX_DEGREE = 2
#: Trailing samples whose ln-value stays within this of the last one form a plateau.
PLATEAU_TOL = 1e-9
#: Score margin (BIC units, i.e. twice a log-likelihood ratio) by which the best model class
#: must beat every other class for a definite label; below it the answer is 'indeterminate'.
DECISION_MARGIN = 10.0
#: A curved model (of another class) must lower chi^2 of the straight line ``-ln|x| = c + a t``
#: by at least this much to challenge 'exponential' (a 3-sigma one-parameter detection).
NULL_GAIN = 9.0
#: 'exponential' by the straight-line test needs the window to pin the rate down: the 2-sigma
#: bound on its relative change across the window (from a quadratic trend) must be below this.
RATE_TOL = 0.1
#: ... and the straight line to describe the window: its rms misfit at most this fraction of
#: the range of -ln|x| (an oscillating rate passes, a curve that merely wobbles does not).
LINE_TOL = 0.05
#: The exponential models with a rising rate ('exp_growth', 'exp_poly') describe a rate that
#: levels off inside the window: its distance from the asymptotic rate shrinks by at least this
#: factor across the window (``lam >= ln 10`` per window, ``s <= window / 9``). A rate that
#: keeps rising to the end of the window (hyperexponential, finite-time, ``e^{-t^2}``) is then
#: no exponential model's shape.
SATURATION = 10.0
#: An exponential fit whose asymptotic rate times the window is below this fraction of the decay
#: over the window levels off (a plateau, e.g. an undeclared noise floor): 'not_decaying'.
LEVEL_OFF = 0.05
#: Degree 2 is reported only if it beats degree 1 by this score margin (degree 2 nests degree 1).
DEGREE_MARGIN = 10.0
#: The classes a decay can be given; with 'indeterminate', 'not_decaying' and
#: 'insufficient_data' they are every ``RateFit.kind``.
CLASS_LABELS = ("exponential", "hyperexponential", "finite_time", "sub_exponential")
OUTCOMES = (*CLASS_LABELS, "indeterminate", "not_decaying", "insufficient_data")

_BIG = 1e8  # model values are clipped here during the fit so residuals stay finite
_GRID_POINTS = 400  # samples used in the grid stage of the fit
_LEVEL_MAX = 700.0  # largest rho_i(t_end) the grid tries (exp(700) is still finite)
_MAX_NFEV = 100  # function evaluations per least-squares start
_TOL = 1e-10  # least-squares tolerances (x, f and gradient)
_FIT_POINTS = 2000  # at most this many evenly spaced samples enter the least-squares stage
_N_STARTS = 3  # least-squares starts per model, the best grid points
_NOISE_REL_MIN = 1e-12  # noise floor (relative to max(1, |y|)): round-off and solver accuracy

# --------------------------------------------------------------------------------------------
# rho, sigma and the comparison equation
# --------------------------------------------------------------------------------------------


def _check_degree(r: int) -> int:
    if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
        raise InvalidParameterError(f"r must be an integer >= 0 (degree), got {r!r}")
    return int(r)


def _check_alpha(alpha: ArrayLike, need: int) -> NDArray[np.float64]:
    try:
        a = np.asarray(alpha, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"alpha must be a sequence of reals, got {alpha!r}") from None
    if a.size < need:
        raise InvalidParameterError(
            f"alpha must have at least {need} entries (alpha_0..alpha_{need - 1}), got {a.size}"
        )
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise InvalidParameterError(f"alpha entries must be finite and > 0, got {a.tolist()}")
    return a


def _rho_levels(t: NDArray[np.float64], a: Sequence[float], r: int) -> list[NDArray[np.float64]]:
    """Return [rho_0(t), ..., rho_r(t)] (no validation, warnings suppressed by the caller)."""
    levels = [a[0] * t]
    for i in range(1, r + 1):
        levels.append(a[i] * np.expm1(levels[-1]))
    return levels


def rho(t: ArrayLike, r: int, alpha: ArrayLike) -> NDArray[np.float64]:
    """Evaluate the nested exponential rho_{r,alpha}(t) of (rhodef), elementwise in t.

    ``rho_0(t) = alpha_0 t`` and ``rho_i(t) = alpha_i (exp(rho_{i-1}(t)) - 1)`` for
    ``i = 1..r`` (``exp(rho_{i-1}(0)) = 1``). Values that overflow are returned as ``+inf``
    without a floating-point warning.

    Args:
        t: times, any shape.
        r: degree ``r >= 0``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, all > 0, shape ``(>= r + 1,)``; only the
            first ``r + 1`` entries are used, so one vector serves every ``rho_i``, ``i <= r``.

    Returns:
        float64 array of ``t``'s shape (0-d for a scalar ``t``).

    Raises:
        InvalidParameterError: (a ValueError) for a bad ``r`` or ``alpha``.

    Example:
        >>> round(float(rho(1.0, 1, (1.0, 1.0))), 12)  # e - 1
        1.718281828459
    """
    r = _check_degree(r)
    a = _check_alpha(alpha, r + 1)
    tt = np.asarray(t, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return _rho_levels(tt, a, r)[-1]


def comparison_solution(
    t: ArrayLike, y0: ArrayLike, r: int, alpha: ArrayLike
) -> NDArray[np.float64]:
    """Return the exact solution y0 exp(-rho_{r,alpha}(t)) of the comparison equation (comlem).

    Args:
        t: times, any shape.
        y0: initial value(s) ``> 0``, broadcast against ``t``.
        r: degree ``r >= 0``.
        alpha: rates, shape ``(>= r + 1,)``, all > 0.

    Returns:
        float64 array of the broadcast shape of ``t`` and ``y0``; ``0`` where ``rho`` overflows.

    Raises:
        InvalidParameterError: (a ValueError) for bad ``y0``, ``r`` or ``alpha``.

    Example:
        >>> round(float(comparison_solution(2.0, 3.0, 0, (0.5,))), 12)  # 3 e^{-1}
        1.103638323514
    """
    y0a = np.asarray(y0, dtype=np.float64)
    if not np.all(np.isfinite(y0a)) or np.any(y0a <= 0.0):
        raise InvalidParameterError(f"y0 must be finite and > 0, got {y0!r}")
    return y0a * np.exp(-rho(t, r, alpha))


def sigma(s: ArrayLike, i: int, alpha: ArrayLike) -> NDArray[np.float64]:
    """Evaluate sigma_i^alpha(s) of the ILF method (Theorem 4), elementwise in s.

    With ``r = len(alpha) - 1``: ``sigma_1(s) = -ln s + alpha_r`` and
    ``sigma_i(s) = ln(sigma_{i-1}(s) / alpha_{r-i+2}) + alpha_{r-i+1}`` for ``i = 2..r``.
    Along the comparison solution ``sigma_i(exp(-rho_r)) = rho_{r-i+1} + alpha_{r-i+1}``.
    The paper's domain is ``s in (0, 1]`` where ``sigma_i > 0``; ``s = 0`` gives ``+inf``; outside
    the domain the formula is evaluated as is (it can be ``nan``) without warnings.

    Args:
        s: arguments, any shape (normally in ``(0, 1]``).
        i: index ``1 <= i <= r``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, shape ``(r + 1,)``, ``r >= 1``, all > 0.

    Returns:
        float64 array of ``s``'s shape.

    Raises:
        InvalidParameterError: (a ValueError) for a bad ``i`` or ``alpha``.

    Example:
        >>> float(sigma(1.0, 1, (1.0, 2.0)))  # sigma_i(1) = alpha_{r-i+1}
        2.0
    """
    a = _check_alpha(alpha, 2)
    r = a.size - 1
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 1 <= i <= r:
        raise InvalidParameterError(f"i must be an integer in [1, r] = [1, {r}], got {i!r}")
    ss = np.asarray(s, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = -np.log(ss) + a[r]
        for k in range(2, int(i) + 1):
            out = np.log(out / a[r - k + 2]) + a[r - k + 1]
    return out


def comparison_rhs(y: ArrayLike, y0: ArrayLike, alpha: ArrayLike) -> NDArray[np.float64]:
    """Return the right side -alpha_0 y prod_{i=1}^r sigma_i^alpha(y / y0) of (comlem).

    The degree is ``r = len(alpha) - 1``; ``r = 0`` gives ``-alpha_0 y``. At ``y = 0`` the
    value is its limit ``0``.

    Args:
        y: states, any shape (normally ``0 <= y <= y0``).
        y0: initial value(s) ``> 0``, broadcast against ``y``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, shape ``(r + 1,)``, all > 0.

    Returns:
        float64 array of the broadcast shape of ``y`` and ``y0``.

    Raises:
        InvalidParameterError: (a ValueError) for bad ``y0`` or ``alpha``.

    Example:
        >>> float(comparison_rhs(1.0, 1.0, (2.0, 1.0)))  # -alpha_0 * 1 * sigma_1(1)
        -2.0
    """
    a = _check_alpha(alpha, 1)
    r = a.size - 1
    yy = np.asarray(y, dtype=np.float64)
    y0a = np.asarray(y0, dtype=np.float64)
    if not np.all(np.isfinite(y0a)) or np.any(y0a <= 0.0):
        raise InvalidParameterError(f"y0 must be finite and > 0, got {y0!r}")
    s = yy / y0a
    prod = np.ones_like(s)
    for i in range(1, r + 1):
        prod = prod * sigma(s, i, a)
    with np.errstate(invalid="ignore"):
        out = -a[0] * yy * prod
    return np.where(yy == 0.0, 0.0, out)


# --------------------------------------------------------------------------------------------
# Rate classification: model families for y(t) = -ln(|x(t)| / |x|_ref)
# --------------------------------------------------------------------------------------------


def _fmt_tuple(values: Iterable[float]) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in values) + ")"


@dataclass(frozen=True)
class ModelFit:
    """One model family fitted by :func:`fit_rate` to the log curve ``y = -ln(|x| / |x|_ref)``.

    Attributes:
        name: ``'exp'`` (``c + a t``), ``'exp_transient'`` (``c + a t + b (1 - e^{-lam t})``,
            ``b > 0``), ``'exp_growth'`` (the same with ``b < 0``, ``lam >= ln 10`` per
            window), ``'exp_poly'`` (``c + a t - m ln(1 + t/s)``, repeated poles,
            ``s <= window / 9``), ``'sub'`` (``c + p ln(1 + t/s)``), ``'stretched'``
            (``c + b t^beta``, ``beta <= 1``),
            ``'hyper1'``/``'hyper2'`` (``rho_{r,alpha}(t) + c``) or ``'finite_time'``
            (``c - p ln((T - t)/T)``), ``t`` counted from ``t[0]``.
        label: the class it stands for, one of :data:`CLASS_LABELS`.
        n_params: number of fitted parameters (the BIC penalty counts them).
        params: fitted parameters in the time units of ``t`` (rates in 1/time, ``s`` and the
            absolute settling time ``T`` in time), plus ``'offset'`` ``c``.
        rmse: root-mean-square residual on the log curve over the usable samples.
        censor: shortfall of the model below the floor level at the floor-hit time
            (``0`` if it reaches the floor there, or if there was no hit).
        score: penalised score minus the best model's (``0`` for the best, larger is worse).
    """

    name: str
    label: str
    n_params: int
    params: dict[str, float]
    rmse: float
    censor: float
    score: float


@dataclass(frozen=True)
class RateFit:
    """Result of :func:`fit_rate`: the class of the decay, the deciding margin, the fits.

    Attributes:
        kind: one of :data:`OUTCOMES`: ``'exponential'``, ``'hyperexponential'``,
            ``'finite_time'``, ``'sub_exponential'``, ``'indeterminate'`` (the window cannot
            tell the classes in ``candidates`` apart), ``'not_decaying'`` (no net decay over
            the window, or, ``rule == 'levels_off'``, a decay that levels off inside it) or
            ``'insufficient_data'``.
        degree: ``r`` for ``'hyperexponential'``, ``0`` for ``'exponential'``; otherwise the
            degree (among ``degrees``) of the best-scoring nested-exponential fit; ``None`` if
            nothing was fitted.
        alpha: rates ``(alpha_0, ..., alpha_r)`` of that fit, ``alpha_0`` in 1/time units; for
            ``'exponential'`` the asymptotic rate ``(a,)`` of the best exponential model.
        offset: its offset ``c = -ln C`` in ``-ln(|x| / |x|_ref) = rho_{r,alpha}(t - t0) + c``.
        rmse: root-mean-square residual of that fit on the log curve ``-ln |x|``.
        r2: coefficient of determination of that fit on the log curve (``nan`` if flat).
        per_degree: ``{r: (alpha, offset, rmse)}`` for every degree in ``degrees``.
        settling_time: first ``t`` with ``|x(t)| <= settle_eps |x|_ref``, or ``None``.
        ft_T: estimated settling time: absolute time at which the fitted finite-time profile
            reaches zero (``nan`` if not fitted).
        ft_p: exponent ``p`` of that profile (``nan`` if not fitted).
        ft_rmse: rmse of the finite-time fit on the log curve (``nan`` if not fitted).
        ft_offset: offset ``c`` of the finite-time fit (``nan`` if not fitted).
        n_used: number of samples the fits used.
        model: name of the best-scoring :class:`ModelFit` (``''`` if nothing was fitted).
        margin: the margin that decided: for ``rule == 'class_margin'`` (and
            ``'rate_unresolved'``, where it did not suffice) the runner-up class's score minus
            the best class's (BIC units; a definite label needs ``margin``, by
            default :data:`DECISION_MARGIN`); for ``rule == 'straight_line'``
            :data:`NULL_GAIN` minus the largest chi^2 gain of another class over the line.
        runner_up: the runner-up class (for ``'straight_line'``: the class of the family with
            that largest gain), or ``None``.
        candidates: the classes within :data:`DECISION_MARGIN` of the best (just the label for
            a definite answer).
        models: ``{name: ModelFit}`` for every fitted model family.
        rate: asymptotic rate ``a`` (1/time) of the exponential model behind ``alpha`` for
            ``'exponential'`` and ``'not_decaying'``/``'levels_off'``, else ``nan``.
        degree_margin: score of degree 1 minus that of degree 2 (``nan`` unless both fitted).
        rule: ``'straight_line'`` (the line was not beaten and the rate is resolved),
            ``'class_margin'`` (penalised scores of the classes), ``'rate_unresolved'``
            (``'indeterminate'``: an exponential model won the class margin but its rate does
            not level off, see ``late_rate_change``), ``'levels_off'``, or ``''``.
        rate_change: resolution of the rate: 2-sigma bound on the relative change of the
            local rate across the window (quadratic trend of ``-ln |x|``, measurement noise);
            ``'straight_line'`` needs it below :data:`RATE_TOL`.
        late_rate_change: 2-sigma bound on the relative change of the rate over the window's
            second half left unexplained by the best exponential model (quadratic trend of its
            residuals there); an exponential label by ``'class_margin'`` needs it below
            :data:`RATE_TOL` (else ``rule == 'rate_unresolved'``).
        log_range: range of ``-ln |x|`` covered by the usable samples (nats; /ln 10 = decades).
        noise: noise level of ``ln |x|``: the ``noise`` argument, else the smaller of a robust
            estimate from third differences and the best model's residual standard deviation.
        dispersion: factor by which the noise variance was inflated for the scores: the best
            model's residual variance over the noise variance, times ``n_used / n_eff``.
        n_eff: effective number of independent residuals of the best model (from its sign
            changes; ``n_used`` for white residuals).
        t_start: first usable sample time.
        t_end: last usable sample time.
        hit_time: time of the first floor hit (or final plateau), ``None`` if none.
        zero_event: ``True`` if that hit is an exact zero or an underflow (``0 <= |x| <=
            1e-300``): direct evidence of finite time, scored as the censored datum
            ``|x(t_hit)| <= 1e-300`` (only a model that gets there by ``t_hit`` explains it).
    """

    kind: str
    degree: int | None
    alpha: tuple[float, ...]
    offset: float
    rmse: float
    r2: float
    per_degree: dict[int, tuple[tuple[float, ...], float, float]]
    settling_time: float | None
    ft_T: float
    ft_p: float
    ft_rmse: float
    ft_offset: float
    n_used: int
    model: str = ""
    margin: float = float("nan")
    runner_up: str | None = None
    candidates: tuple[str, ...] = ()
    models: dict[str, ModelFit] = field(default_factory=dict)
    rate: float = float("nan")
    degree_margin: float = float("nan")
    rule: str = ""
    rate_change: float = float("nan")
    late_rate_change: float = float("nan")
    log_range: float = float("nan")
    noise: float = float("nan")
    dispersion: float = float("nan")
    n_eff: float = float("nan")
    t_start: float = float("nan")
    t_end: float = float("nan")
    hit_time: float | None = None
    zero_event: bool = False

    @property
    def decades(self) -> float:
        """Decades of decay covered by the usable samples (``log_range / ln 10``)."""
        return self.log_range / math.log(10.0)

    @property
    def definite(self) -> bool:
        """Whether ``kind`` is one of the classes :data:`CLASS_LABELS` (not a refusal)."""
        return self.kind in CLASS_LABELS

    def summary(self) -> str:
        """Return a one-line human-readable description of the fit.

        Returns:
            e.g. ``"hyperexponential of degree 1, alpha = (1.02, 0.98), rmse 0.003; margin 85
            over finite_time; 400 points, 3.1 decades, noise 0.001"``.

        Example:
            >>> import numpy as np
            >>> t = np.linspace(0.0, 3.0, 200)
            >>> fit_rate(t, np.exp(-2.0 * t)).summary()  # doctest: +ELLIPSIS
            'exponential of degree 0, alpha = (2), rmse ...'
        """
        if self.kind == "insufficient_data":
            return f"insufficient data ({self.n_used} usable points, need at least {MIN_POINTS})"
        window = f"{self.n_used} points, {self.decades:.3g} decades, noise {self.noise:.2g}"
        if self.kind == "not_decaying" and self.rule == "levels_off":
            return (
                f"not_decaying: the decay levels off inside the window (asymptotic rate "
                f"{self.rate:.3g}, model {self.model}; pass floor= for a noise floor; {window})"
            )
        if self.kind == "not_decaying":
            return f"not_decaying: -ln|x| does not increase over the window ({window})"
        nested = f"degree {self.degree}, alpha = {_fmt_tuple(self.alpha)}, rmse {self.rmse:.3g}"
        if self.kind == "finite_time":
            text = (
                f"finite_time with T = {self.ft_T:.4g}, p = {self.ft_p:.3g}, "
                f"rmse {self.ft_rmse:.3g} (best nested-exponential fit: {nested})"
            )
        elif self.kind == "sub_exponential":
            sub = min(("sub", "stretched"), key=lambda m: self.models[m].score)
            pars = self.models[sub].params
            shape = (
                f"(1 + (t - t0)/s)^-p with p = {pars['p']:.3g}, s = {pars['s']:.3g}"
                if sub == "sub"
                else f"exp(-b (t - t0)^beta) with b = {pars['b']:.3g}, beta = {pars['beta']:.3g}"
            )
            text = f"sub_exponential {shape}, rmse {self.models[sub].rmse:.3g}"
        elif self.kind == "indeterminate" and self.rule == "rate_unresolved":
            exp_best = min(
                (m for m in self.models.values() if m.label == "exponential"),
                key=lambda m: m.score,
            )
            over = f" over {self.runner_up}" if self.runner_up is not None else ""
            text = (
                f"indeterminate between {', '.join(self.candidates)}: exponential fits best "
                f"(model {exp_best.name}, margin {self.margin:.3g}{over}) but its rate is not "
                f"shown to level off: over the window's second half the rate departs from the "
                f"model's by up to {self.late_rate_change:.2g} of it (2-sigma; exponential needs "
                f"<= {RATE_TOL:g}); best nested-exponential fit: {nested}"
            )
        elif self.kind == "indeterminate":
            text = (
                f"indeterminate between {', '.join(self.candidates)} (margin {self.margin:.3g}; "
                f"best nested-exponential fit: {nested})"
            )
        else:
            text = f"{self.kind} of {nested}"
            if self.kind == "exponential" and self.model != "exp":
                text += f" (model {self.model})"
        if self.rule == "straight_line" and self.runner_up is not None:
            text += (
                f"; straight line unbeaten (best chi^2 gain {NULL_GAIN - self.margin:.3g} < "
                f"{NULL_GAIN:g}, {self.runner_up}), rate resolved to {self.rate_change:.2g}"
            )
        elif self.kind != "indeterminate" and self.runner_up is not None:
            text += f"; margin {self.margin:.3g} over {self.runner_up}"
        text += f"; {window}"
        if self.settling_time is not None:
            text += f", settling time {self.settling_time:.4g}"
        return text


# ----------------------------------------------------------------------------- model families


@dataclass(frozen=True)
class _Window:
    """What the model families need to know about the window (times scaled to [0, 1])."""

    tau_hit: float | None  # scaled time of the floor hit after the last usable sample
    y_floor: float  # -ln(floor / |x|_ref): the level the curve had reached at the hit


@dataclass(frozen=True)
class _Spec:
    """A model family: y(tau) as a function of parameters theta, with starts and bounds."""

    name: str
    label: str
    n_params: int
    evaluate: Callable  # (theta, tau) -> (values, Jacobian)
    starts: Callable  # (tau, y, window) -> list of theta
    bounds: Callable  # window -> (lo, hi)


def _even_subset(n: int, m: int) -> NDArray[np.intp]:
    """Return at most m evenly spaced indices into range(n), including the first and last."""
    return np.unique(np.linspace(0, n - 1, min(n, m)).round().astype(np.intp))


def _linear_a_c(phi: NDArray[np.float64], y: NDArray[np.float64]):
    """Least squares of y ~ a phi + c for each row of phi; return a, c, sse (a > 0 enforced)."""
    ym = y.mean()
    yc = y - ym
    syy = float(yc @ yc)
    with np.errstate(all="ignore"):
        pm = phi.mean(axis=1)
        pc = phi - pm[:, None]
        spp = np.einsum("kn,kn->k", pc, pc)
        spy = pc @ yc
        a = spy / spp
        sse = syy - spy * a
        bad = ~(np.isfinite(a) & np.isfinite(pm) & (a > 0.0) & (spp > 0.0) & np.isfinite(sse))
        a = np.where(bad, 1e-12, a)
        sse = np.where(bad, np.inf, np.maximum(sse, 0.0))
        c = np.where(bad, ym, ym - a * pm)
    return a, c, sse


def _grid_lstsq(phi: NDArray[np.float64], y: NDArray[np.float64]):
    """Least squares of y ~ phi[k].T @ b + c for each k; phi (K, q, n). Return b (K, q), c, sse."""
    ym = y.mean()
    yc = y - ym
    with np.errstate(all="ignore"):
        pm = phi.mean(axis=2)
        pc = phi - pm[:, :, None]
        gram = np.einsum("kin,kjn->kij", pc, pc)
        rhs = pc @ yc
        scale = np.einsum("kii->k", gram)[:, None, None] * 1e-12 + 1e-300
        ok = np.all(np.isfinite(gram), axis=(1, 2)) & np.all(np.isfinite(rhs), axis=1)
        gram = np.where(ok[:, None, None], gram, 0.0) + scale * np.eye(phi.shape[1])
        b = np.linalg.solve(gram, np.where(ok[:, None], rhs, 0.0)[:, :, None])[:, :, 0]
        res = yc[None, :] - np.einsum("ki,kin->kn", b, pc)
        sse = np.einsum("kn,kn->k", res, res)
        c = ym - np.einsum("ki,ki->k", b, pm)
    sse = np.where(ok & np.isfinite(sse), sse, np.inf)
    return b, c, sse


def _best_rows(sse: NDArray[np.float64], k: int | None = None) -> NDArray[np.intp]:
    """Indices of the k (default _N_STARTS) smallest finite sse, at least one index."""
    order = np.argsort(sse, kind="stable")[: _N_STARTS if k is None else k]
    return order[np.isfinite(sse[order])] if np.any(np.isfinite(sse[order])) else order[:1]


def _log_pos(v: float, tiny: float = 1e-10) -> float:
    """log(max(v, tiny)), and log(tiny) for a non-finite v: starts for log-parameters."""
    return math.log(max(float(v), tiny)) if math.isfinite(float(v)) else math.log(tiny)


# Nested exponentials rho_{r,alpha}(tau) + c (degree 0 is the straight line), theta =
# (log a_0, ..., log a_r, c) in scaled time.


def _level_grid(r: int) -> NDArray[np.float64]:
    """Candidate values of rho_i(t_end), i < r, as rows of an array of shape (K, r)."""
    k = {1: 64, 2: 36}[r]
    axis = np.logspace(-3.0, math.log10(_LEVEL_MAX), k)
    mesh = np.meshgrid(*([axis] * r), indexing="ij")
    return np.stack([m.reshape(-1) for m in mesh], axis=1)


def _nested_model(theta: NDArray[np.float64], tau: NDArray[np.float64], r: int):
    """Return the model rho_r(tau) + c and its Jacobian w.r.t. (log a_0..log a_r, c)."""
    a = np.exp(theta[: r + 1])
    c = theta[r + 1]
    with np.errstate(over="ignore", invalid="ignore"):
        levels = _rho_levels(tau, a, r)
        jac = np.zeros((tau.size, r + 2))
        jac[:, 0] = levels[0]
        for i in range(1, r + 1):
            jac[:, :i] *= (levels[i] + a[i])[:, None]
            jac[:, i] = levels[i]
    top = levels[-1]
    clipped = ~np.isfinite(top) | (top > _BIG)
    jac[:, r + 1] = 1.0
    if np.any(clipped):
        top = np.where(clipped, _BIG, top)
        jac[clipped, : r + 1] = 0.0
    jac = np.where(np.isfinite(jac), jac, 0.0)
    return top + c, jac


def _nested_starts(tau, y, window, r: int) -> list[NDArray[np.float64]]:
    """Grid over rho_0(1), ..., rho_{r-1}(1); the outer rate and c by linear least squares."""
    if r == 0:
        a, c, _ = _linear_a_c(tau[None, :], y)
        return [np.array([math.log(a[0]), c[0]])]
    levels = _level_grid(r)  # rho_0(1), ..., rho_{r-1}(1)
    inner = np.empty((levels.shape[0], r))  # a_0 .. a_{r-1}
    inner[:, 0] = levels[:, 0]
    for i in range(1, r):
        inner[:, i] = levels[:, i] / np.expm1(levels[:, i - 1])
    with np.errstate(over="ignore", invalid="ignore"):
        phi = inner[:, 0:1] * tau[None, :]
        for i in range(1, r):
            phi = inner[:, i : i + 1] * np.expm1(phi)
        phi = np.expm1(phi)
    a, c, sse = _linear_a_c(phi, y)
    return [np.concatenate([np.log(inner[k]), [math.log(a[k]), c[k]]]) for k in _best_rows(sse)]


def _nested_spec(r: int) -> _Spec:
    """The nested exponential of degree r as a model family ('exp' for r = 0)."""
    return _Spec(
        name="exp" if r == 0 else f"hyper{r}",
        label="exponential" if r == 0 else "hyperexponential",
        n_params=r + 2,
        evaluate=lambda theta, tau: _nested_model(theta, tau, r),
        starts=lambda tau, y, window: _nested_starts(tau, y, window, r),
        bounds=lambda window: (
            np.r_[np.full(r + 1, -60.0), -np.inf],
            np.r_[np.full(r + 1, 60.0), np.inf],
        ),
    )


# Exponential with a transient in the rate (two distinct modes): y = c + a tau +
# b (1 - e^{-lam tau}), rate a + b lam e^{-lam tau} -> a; theta = (log a, log|b|, log lam, c),
# the sign of b fixed per family. 'exp_transient' (b > 0): a rate falling to its asymptote.
# 'exp_growth' (b < 0): a rate rising to it, e.g. the transient growth of a non-normal system;
# its lam >= ln(SATURATION) per window, so that the transient dies out inside the window: with
# a small lam it would be any convex quadratic, i.e. a rate rising steadily to the end.

_LAM_RANGE = (0.05, 1e3)  # transient rates, in 1/window: from barely curved to a kink
_GROWTH_LAM_RANGE = (math.log(SATURATION), 1e3)  # a rising rate levels off inside the window


def _transient_model(theta, tau, sign: float):
    a, b, lam = math.exp(theta[0]), sign * math.exp(theta[1]), math.exp(theta[2])
    with np.errstate(over="ignore", under="ignore"):
        decay = np.exp(-lam * tau)
    jac = np.empty((tau.size, 4))
    rise = -np.expm1(-lam * tau)
    jac[:, 0] = a * tau
    jac[:, 1] = b * rise
    jac[:, 2] = b * lam * tau * decay
    jac[:, 3] = 1.0
    return theta[3] + a * tau + b * rise, jac


def _transient_starts(tau, y, window, sign: float, lam_range):
    lams = np.geomspace(*lam_range, 25)
    phi = np.stack(
        [np.broadcast_to(tau, (lams.size, tau.size)), -np.expm1(-np.outer(lams, tau))], 1
    )
    b, c, sse = _grid_lstsq(phi, y)
    sse = np.where(sign * b[:, 1] > 0.0, sse, np.inf)  # starts with b of the family's sign
    return [
        np.array([_log_pos(b[k, 0]), _log_pos(sign * b[k, 1]), math.log(lams[k]), c[k]])
        for k in _best_rows(sse)
    ]


def _transient_spec(name: str, sign: float, lam_range) -> _Spec:
    return _Spec(
        name=name,
        label="exponential",
        n_params=4,
        evaluate=lambda theta, tau: _transient_model(theta, tau, sign),
        starts=lambda tau, y, window: _transient_starts(tau, y, window, sign, lam_range),
        bounds=lambda window: (
            np.array([-40.0, -40.0, math.log(lam_range[0]), -np.inf]),
            np.array([40.0, 40.0, math.log(lam_range[1]), np.inf]),
        ),
    )


_TRANSIENT = _transient_spec("exp_transient", 1.0, _LAM_RANGE)
_GROWTH = _transient_spec("exp_growth", -1.0, _GROWTH_LAM_RANGE)


# Exponential with a growing polynomial prefactor (repeated poles): |x| ~ e^{-a t} (1 + t/s)^m,
# y = c + a tau - m ln(1 + tau/s), m >= 0; theta = (log a, log m, log s, c). Its rate
# a - m / (s + tau) rises to a; s <= window / (SATURATION - 1) makes the deficit m / (s + tau)
# shrink by SATURATION across the window (a large s would let it rise linearly to the end).

_S_RANGE = (1e-3, 1.0 / (SATURATION - 1.0))  # polynomial time scales, in windows


def _poly_model(theta, tau):
    a, m, s = math.exp(theta[0]), math.exp(theta[1]), math.exp(theta[2])
    u = tau / s
    lg = np.log1p(u)
    jac = np.empty((tau.size, 4))
    jac[:, 0] = a * tau
    jac[:, 1] = -m * lg
    jac[:, 2] = m * u / (1.0 + u)
    jac[:, 3] = 1.0
    return theta[3] + a * tau - m * lg, jac


def _poly_starts(tau, y, window):
    ss = np.geomspace(*_S_RANGE, 25)
    phi = np.stack(
        [np.broadcast_to(tau, (ss.size, tau.size)), -np.log1p(tau[None, :] / ss[:, None])], 1
    )
    b, c, sse = _grid_lstsq(phi, y)
    return [
        np.array([_log_pos(b[k, 0]), _log_pos(b[k, 1]), math.log(ss[k]), c[k]])
        for k in _best_rows(sse)
    ]


_POLY = _Spec(
    name="exp_poly",
    label="exponential",
    n_params=4,
    evaluate=_poly_model,
    starts=_poly_starts,
    bounds=lambda window: (
        np.array([-40.0, -40.0, math.log(_S_RANGE[0]), -np.inf]),
        np.array([40.0, 10.0, math.log(_S_RANGE[1]), np.inf]),
    ),
)


# Sub-exponential (polynomial) decay |x| ~ (1 + t/s)^-p: y = c + p ln(1 + tau/s);
# theta = (log p, log s, c).

_SUB_S_RANGE = (1e-4, 1e4)


def _sub_model(theta, tau):
    p, s = math.exp(theta[0]), math.exp(theta[1])
    u = tau / s
    lg = np.log1p(u)
    jac = np.empty((tau.size, 3))
    jac[:, 0] = p * lg
    jac[:, 1] = -p * u / (1.0 + u)
    jac[:, 2] = 1.0
    return theta[2] + p * lg, jac


def _sub_starts(tau, y, window):
    ss = np.geomspace(*_SUB_S_RANGE, 33)
    a, c, sse = _linear_a_c(np.log1p(tau[None, :] / ss[:, None]), y)
    return [np.array([math.log(a[k]), math.log(ss[k]), c[k]]) for k in _best_rows(sse)]


_SUB = _Spec(
    name="sub",
    label="sub_exponential",
    n_params=3,
    evaluate=_sub_model,
    starts=_sub_starts,
    bounds=lambda window: (
        np.array([-40.0, math.log(_SUB_S_RANGE[0]), -np.inf]),
        np.array([10.0, math.log(_SUB_S_RANGE[1]), np.inf]),
    ),
)


# Stretched exponential |x| ~ exp(-b t^beta), 0 < beta <= 1 (beta = 1 is the straight line):
# y = c + b tau^beta; theta = (log b, beta, c).

_BETA_RANGE = (0.02, 1.0)


def _stretched_model(theta, tau):
    b, beta = math.exp(theta[0]), theta[1]
    with np.errstate(divide="ignore", invalid="ignore"):
        pw = tau**beta
        lg = np.where(tau > 0.0, np.log(np.where(tau > 0.0, tau, 1.0)), 0.0)
    jac = np.empty((tau.size, 3))
    jac[:, 0] = b * pw
    jac[:, 1] = b * pw * lg
    jac[:, 2] = 1.0
    return theta[2] + b * pw, jac


def _stretched_starts(tau, y, window):
    betas = np.linspace(_BETA_RANGE[0], _BETA_RANGE[1], 33)
    a, c, sse = _linear_a_c(tau[None, :] ** betas[:, None], y)
    return [np.array([math.log(a[k]), betas[k], c[k]]) for k in _best_rows(sse)]


_STRETCHED = _Spec(
    name="stretched",
    label="sub_exponential",
    n_params=3,
    evaluate=_stretched_model,
    starts=_stretched_starts,
    bounds=lambda window: (
        np.array([-40.0, _BETA_RANGE[0], -np.inf]),
        np.array([10.0, _BETA_RANGE[1], np.inf]),
    ),
)


# Finite time |x| ~ (T - t)^p: y = c - p ln(1 - tau/T') with T' = 1 + e^u > 1 (after the last
# usable sample) and, after a floor hit, T' <= tau_hit; theta = (u, log p, c).


def _ft_model(theta, tau):
    """Return -p ln(1 - tau / T') + c and its Jacobian w.r.t. (u, log p, c), T' = 1 + e^u."""
    g = math.exp(theta[0])
    p = math.exp(theta[1])
    big_t = 1.0 + g
    gap = (1.0 - tau) + g  # T' - tau without cancellation
    jac = np.zeros((tau.size, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = math.log(big_t) - np.log(gap)
        inside = gap > 0.0
        jac[:, 0] = np.where(inside, p * g * (1.0 / big_t - 1.0 / gap), 0.0)
        jac[:, 1] = np.where(inside, p * phi, 0.0)
    jac[:, 2] = 1.0
    return np.where(inside, p * phi + theta[2], np.inf), jac


def _ft_gap_max(window: _Window) -> float:
    """Largest T' - 1: unbounded in practice, or up to the floor hit (|x| is 0 from T on)."""
    return 1e6 if window.tau_hit is None else max(window.tau_hit - 1.0, 2e-15)


def _ft_starts(tau, y, window):
    gaps = np.geomspace(1e-12, _ft_gap_max(window), 91)
    phi = np.log(1.0 + gaps)[:, None] - np.log((1.0 - tau)[None, :] + gaps[:, None])
    a, c, sse = _linear_a_c(phi, y)
    return [np.array([math.log(gaps[k]), math.log(a[k]), c[k]]) for k in _best_rows(sse)]


_FT = _Spec(
    name="finite_time",
    label="finite_time",
    n_params=3,
    evaluate=_ft_model,
    starts=_ft_starts,
    bounds=lambda window: (
        np.array([math.log(1e-15), -60.0, -np.inf]),
        np.array([math.log(_ft_gap_max(window)), 60.0, np.inf]),
    ),
)


def _residuals(spec: _Spec, theta, tau, y, window: _Window):
    """Residuals on the samples plus the censored floor hit, and their Jacobian."""
    f, jac = spec.evaluate(theta, tau)
    res = f - y
    if window.tau_hit is None:
        return res, jac
    fh, jh = spec.evaluate(theta, np.array([window.tau_hit]))
    short = window.y_floor - float(fh[0])
    # A model above the floor level at the hit time explains the hit; one below it pays its gap.
    if math.isfinite(short) and short > 0.0:
        return np.r_[res, short], np.vstack([jac, -jh])
    return np.r_[res, 0.0], np.vstack([jac, np.zeros_like(jh)])


def _fit_spec(spec: _Spec, tau, y, window: _Window) -> NDArray[np.float64]:
    """Fit one family: grid starts, then Levenberg-Marquardt from the best few.

    Finite bounds ``lo < theta < hi`` are imposed by ``theta = mid + half tanh(phi)`` so that the
    unconstrained (and much cheaper per iteration) MINPACK solver can be used.
    """
    sub = _even_subset(tau.size, _GRID_POINTS)
    starts = spec.starts(tau[sub], y[sub], window)
    fsub = _even_subset(tau.size, _FIT_POINTS)
    ts, ys = tau[fsub], y[fsub]
    lo, hi = spec.bounds(window)
    box = np.isfinite(lo) & np.isfinite(hi)
    mid = 0.5 * (np.where(box, lo, 0.0) + np.where(box, hi, 0.0))
    half = np.where(box, 0.5 * (np.where(box, hi, 1.0) - np.where(box, lo, -1.0)), 1.0)
    cache: dict[bytes, tuple] = {}

    def to_theta(phi):
        return np.where(box, mid + half * np.tanh(np.where(box, phi, 0.0)), phi)

    def both(phi):
        key = phi.tobytes()
        if key not in cache:
            res, jac = _residuals(spec, to_theta(phi), ts, ys, window)
            chain = np.where(box, half * (1.0 - np.tanh(np.where(box, phi, 0.0)) ** 2), 1.0)
            cache.clear()
            cache[key] = (res, jac * chain)
        return cache[key]

    best, best_cost = None, math.inf
    for x0 in starts:
        x0 = np.clip(np.where(np.isfinite(x0), x0, 0.0), lo + 1e-9 * half, hi - 1e-9 * half)
        phi0 = np.where(box, np.arctanh(np.clip((x0 - mid) / half, -0.999999, 0.999999)), x0)
        with np.errstate(all="ignore"):  # full_output: no maxfev warning; cov_x may overflow
            phi, *_ = leastsq(
                lambda ph: both(ph)[0],
                phi0,
                Dfun=lambda ph: both(ph)[1],
                full_output=True,
                xtol=_TOL,
                ftol=_TOL,
                gtol=_TOL,
                maxfev=_MAX_NFEV,
            )
        res = both(phi)[0]
        cost = float(res @ res)
        if best is None or cost < best_cost:
            best, best_cost = to_theta(phi), cost
    assert best is not None
    return best


def _physical(name: str, theta, t0: float, span: float) -> dict[str, float]:
    """Parameters of a fitted family in the units of t (rates in 1/time, scales in time)."""
    e = np.exp(theta)
    if name in ("exp", "hyper1", "hyper2"):
        r = len(theta) - 2
        out = {f"alpha_{i}": float(e[i]) for i in range(r + 1)}
        out["alpha_0"] /= span
        if r == 0:
            out["rate"] = out["alpha_0"]
    elif name in ("exp_transient", "exp_growth"):
        sign = 1.0 if name == "exp_transient" else -1.0
        out = {"rate": e[0] / span, "b": sign * float(e[1]), "lam": e[2] / span}
    elif name == "exp_poly":
        out = {"rate": e[0] / span, "m": float(e[1]), "s": e[2] * span}
    elif name == "sub":
        out = {"p": float(e[0]), "s": e[1] * span}
    elif name == "stretched":
        out = {"b": e[0] / span ** theta[1], "beta": float(theta[1])}
    else:
        out = {"T": t0 + span * (1.0 + e[0]), "p": float(e[1])}
    out["offset"] = float(theta[-1])
    return {k: float(v) for k, v in out.items()}


# ----------------------------------------------------------------------------- window, noise


def _noise_level(y: NDArray[np.float64]) -> float:
    """Robust noise level of y: MAD of third differences (white noise: var 20 sigma^2)."""
    if y.size < 8:
        return 0.0
    d = np.diff(y, 3)
    mad = float(np.median(np.abs(d - np.median(d))))
    return 1.4826 * mad / math.sqrt(20.0)


def _sign_changes(res: NDArray[np.float64]) -> int:
    s = np.sign(res[res != 0.0])
    return int(np.count_nonzero(s[1:] != s[:-1])) if s.size > 1 else 0


def _check_inputs(t: ArrayLike, norm_x: ArrayLike):
    try:
        tt = np.asarray(t, dtype=np.float64)
        xx = np.asarray(norm_x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("t and norm_x must be real one-dimensional arrays") from None
    if tt.ndim != 1 or xx.ndim != 1:
        raise ValueError(
            f"t and norm_x must be one-dimensional, got shapes {tt.shape} and {xx.shape}"
        )
    if tt.shape != xx.shape:
        raise ValueError(f"t and norm_x must have the same shape, got {tt.shape} and {xx.shape}")
    if not np.all(np.isfinite(tt)):
        raise ValueError("t must be finite (no NaN or inf entries)")
    if tt.size > 1 and not np.all(np.diff(tt) > 0.0):
        bad = int(np.argmax(~(np.diff(tt) > 0.0)))
        raise ValueError(
            f"t must be strictly increasing; t[{bad}] = {float(tt[bad])} >= "
            f"t[{bad + 1}] = {float(tt[bad + 1])}"
        )
    return tt, xx


def _check_degrees(degrees: Iterable[int]) -> tuple[int, ...]:
    try:
        degs = tuple(degrees)
    except TypeError:
        raise ValueError(f"degrees must be an iterable of integers, got {degrees!r}") from None
    if not degs:
        raise ValueError("degrees must not be empty")
    for d in degs:
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d <= MAX_DEGREE:
            raise ValueError(f"degrees must be integers in [0, {MAX_DEGREE}], got {degs!r}")
    return tuple(sorted({int(d) for d in degs}))


def _check_positive(value, name: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ValueError(
            f"{name} must be finite and {'>=' if allow_zero else '>'} 0, got {value!r}"
        )
    return v


# ----------------------------------------------------------------------------- decision


def _decide(
    scores: dict[str, float],
    labels: dict[str, str],
    gains: dict[str, float],
    constant_rate: bool,
    margin_needed: float,
) -> tuple[str, str, float, str | None, tuple[str, ...]]:
    """Turn model scores into (kind, rule, margin, runner_up, candidates).

    Args:
        scores: penalised score of each model (lower is better).
        labels: class of each model.
        gains: chi^2 improvement of each model of another class over the straight line.
        constant_rate: whether the window pins the rate down to :data:`RATE_TOL`.
        margin_needed: class margin for a definite label.

    Returns:
        kind (a class or 'indeterminate'); the rule that decided, ``'straight_line'`` or
        ``'class_margin'``; the margin (``NULL_GAIN`` minus the largest gain for the first,
        the runner-up class's score minus the best class's for the second); the runner-up
        class; the classes within ``margin_needed`` of the best.
    """
    by_class: dict[str, float] = {}
    for name, s in scores.items():
        by_class[labels[name]] = min(by_class.get(labels[name], math.inf), s)
    order = sorted(by_class, key=lambda c: (by_class[c], CLASS_LABELS.index(c)))
    # The straight line is the null model every other family contains as a limit: if none
    # lowers its chi^2 by NULL_GAIN and the window resolves the rate, the rate is constant.
    top = max(gains, key=gains.get) if gains else None
    if constant_rate and (top is None or gains[top] < NULL_GAIN):
        margin = NULL_GAIN - gains[top] if top is not None else math.inf
        runner = labels[top] if top is not None else None
        return "exponential", "straight_line", margin, runner, ("exponential",)
    best = order[0]
    runner = order[1] if len(order) > 1 else None
    margin = by_class[runner] - by_class[best] if runner else math.inf
    close = tuple(c for c in order if by_class[c] - by_class[best] < margin_needed)
    if margin >= margin_needed:
        return best, "class_margin", margin, runner, (best,)
    return "indeterminate", "class_margin", margin, runner, close


def _rate_change_bound(tau, y, s2: float) -> float:
    """Upper (2-sigma) bound on the relative change of the rate across the window.

    From the quadratic trend ``y ~ c + a tau + q tau^2``: the rate changes by ``2 q w`` over
    the window of width ``w``, relative to the mean rate ``(y(1) - y(tau_0)) / w``.
    """
    x = np.stack([np.ones_like(tau), tau, tau * tau], axis=1)
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    try:
        se_q = math.sqrt(s2 * float(np.linalg.inv(x.T @ x)[2, 2]))
    except np.linalg.LinAlgError:
        return math.inf
    w = float(tau[-1] - tau[0])
    mean_rate = float(coef[1] + coef[2] * (tau[-1] + tau[0]))
    if not (w > 0.0 and mean_rate > 0.0 and math.isfinite(se_q)):
        return math.inf
    return 2.0 * (abs(float(coef[2])) + 2.0 * se_q) * w / mean_rate


def _late_rate_change(tau, y, fitted, noise: float) -> float:
    """Upper (2-sigma) bound on the relative change of the rate over the window's second half
    that the exponential model ``fitted`` leaves unexplained.

    The residuals ``y - fitted`` on ``tau >= 1/2`` get a quadratic trend ``c + a tau + q tau^2``:
    the data's rate then changes by ``2 q w`` more than the model's over that half of width
    ``w``, relative to the model's mean rate there. The variance behind the standard error of
    ``q`` is the trend's residual variance (at least ``noise^2``) times ``m / m_eff``
    (``m`` samples, ``m_eff`` from the sign changes, as for the scores): an oscillation that
    the half window does not average out leaves the rate unresolved. ``inf`` when the half has
    fewer than 6 samples or the model does not decay over it.
    """
    late = tau >= 0.5
    m = int(np.count_nonzero(late))
    if m < 6:
        return math.inf
    tl, rl, fl = tau[late], (y - fitted)[late], fitted[late]
    w = float(tl[-1] - tl[0])
    mean_rate = float(fl[-1] - fl[0]) / w if w > 0.0 else 0.0
    if not (mean_rate > 0.0 and math.isfinite(mean_rate)):
        return math.inf
    x = np.stack([np.ones_like(tl), tl, tl * tl], axis=1)
    coef, *_ = np.linalg.lstsq(x, rl, rcond=None)
    rest = rl - x @ coef
    var = max(noise**2, float(rest @ rest) / (m - 3))
    m_eff = min(m, 1 + 2 * _sign_changes(rest))
    try:
        se_q = math.sqrt(var * m / m_eff * float(np.linalg.inv(x.T @ x)[2, 2]))
    except np.linalg.LinAlgError:
        return math.inf
    bound = 2.0 * (abs(float(coef[2])) + 2.0 * se_q) * w / mean_rate
    return bound if math.isfinite(bound) else math.inf


def fit_rate(
    t: ArrayLike,
    norm_x: ArrayLike,
    *,
    degrees: Iterable[int] = (0, 1, 2),
    floor: float | None = None,
    settle_eps: float = 1e-10,
    noise: float | None = None,
    margin: float = DECISION_MARGIN,
) -> RateFit:
    """Classify a decaying norm on its window: exponential, hyperexponential, FT, polynomial.

    The log curve ``y(t) = -ln(|x(t)| / |x|_ref)`` (``|x|_ref``: first usable sample,
    ``t0 = t[0]``) is fitted by least squares (grid starts, then MINPACK Levenberg-Marquardt
    with analytic Jacobians, bounds by a tanh change of variables) by families of each class:

    * exponential: ``c + a (t - t0)`` (``'exp'``, the nested exponential of degree 0, the null
      model), with a decaying transient in the rate ``+ b (1 - e^{-lam (t - t0)})``
      (distinct poles: ``'exp_transient'``, ``b > 0``, a rate falling to ``a``;
      ``'exp_growth'``, ``b < 0``, a rate rising to ``a``, e.g. transient growth), or with a
      growing polynomial prefactor ``- m ln(1 + (t - t0)/s)``, ``m >= 0`` (``'exp_poly'``,
      repeated poles, a rising rate). The rising rates level off inside the window: their
      distance from ``a`` shrinks by ``SATURATION = 10`` across it (``lam >= ln 10``,
      ``s <= window / 9``), so a rate that keeps rising (hyperexponential, finite-time,
      ``e^{-t^2}``) is not an exponential shape;
    * hyperexponential of degree ``r`` in ``degrees`` (1, 2): ``rho_{r,alpha}(t - t0) + c``
      (rhodef, Definition 5), i.e. ``-ln|x| ~ c e^{a t}`` or ``c exp(b e^{a t})``;
    * finite_time: ``c - p ln((T - t)/(T - t0))`` with ``T`` after the last usable sample (and
      not after a floor hit), i.e. ``|x| ~ (T - t)^p``; ``ft_T`` is the settling-time estimate;
    * sub_exponential: ``c + p ln(1 + (t - t0)/s)`` (``'sub'``, ``|x| ~ (1 + t/s)^-p``) and
      ``c + b (t - t0)^beta``, ``beta <= 1`` (``'stretched'``).

    Usable samples: finite, ``> floor`` and before the first finite sample ``<= floor`` (the
    state has hit zero/the noise floor, which includes 0 and negative entries; everything after
    it is ignored). NaN/inf samples are skipped. A trailing exact plateau reached after some
    decay (at least two final samples whose ``ln|x|`` stays within ``PLATEAU_TOL = 1e-9`` of the
    last one, e.g. a curve clipped at 1e-12 or stalled at round-off) counts as a floor hit at its
    first sample and is dropped too. A noisy noise floor is not detected: pass ``floor``.
    The hit is a censored datum ``y(t_hit) >= y_floor``, ``y_floor = -ln(level / |x|_ref)``
    with ``level = 1e-300`` for an exact zero or underflow (``zero_event``), the floor or the
    plateau value otherwise (a negative entry certifies nothing): every family is fitted and
    scored with the shortfall ``max(0, y_floor - model(t_hit))`` as one more residual. So an
    exact zero is direct evidence of finite time: a smooth exponential or hyperexponential fit
    explains it only if it really reaches ``1e-300`` by ``t_hit``.

    Scores: ``S = RSS / s2 + k ln(n_eff)`` (BIC; ``k`` parameters, at least 2 per parameter).
    ``s2`` is the noise variance of ``y`` (``noise``, or the smaller of a robust third-difference
    estimate and the best model's residual variance), inflated by the best model's excess
    residual variance and by ``n / n_eff``, ``n_eff = 1 + 2 x`` (sign changes of its
    residuals): a misfit no family removes (oscillating rates, norms of linear systems) weighs
    as a few independent errors, not as ``n``. A class scores its best family. Decision:

    1. ``'exponential'`` (``rule = 'straight_line'``) if no family of another class lowers the
       straight line's chi^2 by ``NULL_GAIN = 9`` and the window resolves the rate: the
       2-sigma bound ``rate_change`` on its relative change across the window is below
       ``RATE_TOL = 0.1``. Every family contains the line as a limit, so this is the only way
       a window shows exponential decay without a shape to compare;
    2. else the best class if its score beats every other class by ``margin`` (default
       ``DECISION_MARGIN = 10``; ``rule = 'class_margin'``), else ``'indeterminate'``, with
       ``candidates`` the classes within ``margin`` of the best. Degree 2 is chosen over 1
       only if it scores ``DEGREE_MARGIN = 10`` better (degree 2 contains degree 1).
       'exponential' won this way (by a transient shape, e.g. transient growth, that the other
       classes lack) also needs its rate to level off: over the window's second half the rate
       change the best exponential model leaves unexplained (2-sigma bound
       ``late_rate_change``, quadratic trend of its residuals there) must be below
       ``RATE_TOL``; else ``'indeterminate'`` (``rule = 'rate_unresolved'``, candidates
       exponential and the runner-up): a rate still accelerating at the end of the window (a
       finite-time or hyperexponential decay caught early) or an oscillation the window does
       not average out leaves the class open.

    An 'exponential' whose asymptotic rate accounts for less than ``LEVEL_OFF = 5%`` of the
    decay over the window levels off (``'not_decaying'``, ``rule = 'levels_off'``); a curve
    whose ``y`` does not rise by 5 noise levels over the window (median of the last tenth
    minus the first) is ``'not_decaying'``; fewer than 5 usable samples give
    ``'insufficient_data'``. At most 2000 evenly spaced usable samples enter the fits; scores
    use all of them. :func:`confusion_matrix` measures this rule on labelled closed forms.

    Args:
        t: sample times, shape ``(n,)``, finite and strictly increasing.
        norm_x: ``|x(t)|`` (or ``V(x(t))``), shape ``(n,)``; may contain NaN/inf.
        degrees: nested-exponential degrees ``r`` to fit and report in ``per_degree``, integers
            in ``[0, 2]``; 1 and 2 are the hyperexponential candidates (degree 0 is fitted
            anyway, as the exponential null model).
        floor: level at or below which the state counts as zero (a noise floor); ``None`` means
            ``1e-300`` (the numerical floor).
        settle_eps: ``settling_time`` is the first ``t`` with ``|x| <= settle_eps |x|_ref``.
        noise: known standard deviation of ``ln|x|`` (relative noise); ``None`` estimates it.
        margin: class margin for a definite label (BIC units, > 0).

    Returns:
        A :class:`RateFit`.

    Raises:
        ValueError: if the shapes differ or are not 1-D, ``t`` is not finite and strictly
            increasing, or ``degrees``, ``floor``, ``settle_eps``, ``noise`` or ``margin`` are
            invalid.

    Example:
        >>> import numpy as np
        >>> t = np.linspace(0.0, 2.0, 300)
        >>> fit = fit_rate(t, comparison_solution(t, 1.0, 1, (1.0, 2.0)))
        >>> fit.kind, fit.degree, [round(a, 6) for a in fit.alpha]
        ('hyperexponential', 1, [1.0, 2.0])
    """
    nan = float("nan")
    tt, xx = _check_inputs(t, norm_x)
    degs = _check_degrees(degrees)
    floor_v = DEFAULT_FLOOR if floor is None else _check_positive(floor, "floor", allow_zero=True)
    settle = _check_positive(settle_eps, "settle_eps")
    noise_v = None if noise is None else _check_positive(noise, "noise", allow_zero=True)
    margin_v = _check_positive(margin, "margin")

    finite = np.isfinite(xx)
    positive = finite & (xx > floor_v)
    ref_idx = int(np.argmax(positive)) if np.any(positive) else None

    settling_time: float | None = None
    if ref_idx is not None:
        settled = finite & (xx <= settle * xx[ref_idx])
        settled[:ref_idx] = False
        if np.any(settled):
            settling_time = float(tt[int(np.argmax(settled))])

    # Usable samples: before the first floor hit, finite, above the floor, minus a final plateau.
    hits = np.flatnonzero(finite & (xx <= floor_v))
    end = int(hits[0]) if hits.size else xx.size
    hit_time: float | None = float(tt[end]) if hits.size else None
    # An exact zero or underflow certifies |x| <= 1e-300 at the hit, a floor hit |x| <= floor;
    # a negative entry is no valid norm and certifies nothing (the window just ends there).
    hit_level = nan
    if hits.size and xx[end] >= 0.0:
        hit_level = DEFAULT_FLOOR if xx[end] <= DEFAULT_FLOOR else floor_v
    idx = np.flatnonzero(positive[:end])
    if idx.size >= 2:
        logs = np.log(xx[idx])
        near = np.abs(logs - logs[-1]) <= PLATEAU_TOL
        run = idx.size if np.all(near) else int(np.argmin(near[::-1]))  # trailing run length
        decayed = logs[-1] < float(np.max(logs[: idx.size - run + 1])) - 1e3 * PLATEAU_TOL
        if run >= 2 and decayed:
            start = idx.size - run
            hit_time = float(tt[idx[start]])
            hit_level = float(xx[idx[start]])
            idx = idx[:start]
    zero_event = hit_time is not None and hit_level <= DEFAULT_FLOOR
    if idx.size < MIN_POINTS or ref_idx is None:
        return RateFit(
            kind="insufficient_data",
            degree=None,
            alpha=(),
            offset=nan,
            rmse=nan,
            r2=nan,
            per_degree={},
            settling_time=settling_time,
            ft_T=nan,
            ft_p=nan,
            ft_rmse=nan,
            ft_offset=nan,
            n_used=int(idx.size),
            hit_time=hit_time,
            zero_event=zero_event,
        )

    t0 = float(tt[0])
    span = float(tt[idx[-1]] - t0)
    if span <= 0.0:  # only possible if t0 is the sole distinct time, excluded by MIN_POINTS
        span = 1.0
    tau = (tt[idx] - t0) / span
    y = -np.log(xx[idx] / xx[ref_idx])
    n = int(y.size)
    scale = max(1.0, float(np.max(np.abs(y))))
    sigma_n = _noise_level(y) if noise_v is None else noise_v
    sigma_n = max(sigma_n, _NOISE_REL_MIN * scale)
    censored = hit_time is not None and hit_level >= 0.0
    window = _Window(
        tau_hit=(hit_time - t0) / span if censored else None,
        y_floor=-math.log(max(hit_level, 1e-320) / xx[ref_idx]) if censored else 0.0,
    )
    common = dict(
        settling_time=settling_time,
        n_used=n,
        log_range=float(np.ptp(y)),
        t_start=float(tt[idx[0]]),
        t_end=float(tt[idx[-1]]),
        hit_time=hit_time,
        zero_event=zero_event,
    )

    # A curve that does not decay over the window has no rate class to speak of.
    k_end = max(3, n // 10)
    net = float(np.median(y[-k_end:]) - np.median(y[:k_end]))
    if net <= 5.0 * sigma_n and not censored:
        return RateFit(
            kind="not_decaying",
            noise=sigma_n,
            degree=None,
            alpha=(),
            offset=nan,
            rmse=nan,
            r2=nan,
            per_degree={},
            ft_T=nan,
            ft_p=nan,
            ft_rmse=nan,
            ft_offset=nan,
            **common,
        )

    specs = [_nested_spec(0), _TRANSIENT, _GROWTH, _POLY, _SUB, _STRETCHED, _FT]
    specs += [_nested_spec(d) for d in degs if d >= 1]
    thetas: dict[str, NDArray[np.float64]] = {}
    resid: dict[str, NDArray[np.float64]] = {}
    for spec in specs:
        thetas[spec.name] = _fit_spec(spec, tau, y, window)
        resid[spec.name] = _residuals(spec, thetas[spec.name], tau, y, window)[0]
    rss = {name: float(r @ r) for name, r in resid.items()}
    k_par = {spec.name: spec.n_params for spec in specs}
    labels = {spec.name: spec.label for spec in specs}

    # Inflate the noise by what the best model leaves unexplained, and count its residuals as
    # n_eff independent ones: systematic misfit must not pass for n samples' worth of evidence.
    pre = {m: rss[m] / sigma_n**2 + math.log(n) * k_par[m] for m in rss}
    best0 = min(pre, key=pre.get)
    var_best = rss[best0] / max(1, n - k_par[best0])
    if noise_v is None:  # differences of a steep curve overstate the noise; a good fit does not
        sigma_n = max(min(sigma_n, math.sqrt(var_best)), _NOISE_REL_MIN * scale)
    excess = max(1.0, var_best / sigma_n**2)
    n_eff = float(min(n, 1 + 2 * _sign_changes(resid[best0][:n])))
    dispersion = excess * n / n_eff
    s2 = sigma_n**2 * dispersion
    pen = max(2.0, math.log(n_eff))
    scores = {m: rss[m] / s2 + pen * k_par[m] for m in rss}
    gains = {m: (rss["exp"] - rss[m]) / s2 for m in rss if labels[m] != "exponential"}
    rate_change = _rate_change_bound(tau, y, sigma_n**2)
    line_misfit = math.sqrt(max(0.0, float(resid["exp"][:n] @ resid["exp"][:n]) / n))
    resolved = rate_change <= RATE_TOL and line_misfit <= LINE_TOL * max(float(np.ptp(y)), 1e-300)
    kind, rule, margin_won, runner, candidates = _decide(scores, labels, gains, resolved, margin_v)

    # An exponential won on the class margin (a transient shape the other classes lack, e.g.
    # transient growth) must also show its rate levelling off: over the window's second half
    # the rate it leaves unexplained has to be resolved to RATE_TOL. A rate still accelerating
    # at the end (a finite-time or hyperexponential decay caught early) or an oscillation the
    # window does not average out leaves the class open. (A decay that levels off has no rate
    # to resolve: it is 'not_decaying', below.)
    exp_best = min((m for m in scores if labels[m] == "exponential"), key=scores.get)
    late_change = _late_rate_change(tau, y, y + resid[exp_best][:n], sigma_n)
    levels_off = math.exp(thetas[exp_best][0]) < LEVEL_OFF * net  # rate * span, scaled time
    unresolved = not late_change <= RATE_TOL and not levels_off
    if kind == "exponential" and rule == "class_margin" and unresolved:
        kind, rule = "indeterminate", "rate_unresolved"
        candidates = ("exponential", runner) if runner is not None else ("exponential",)

    best_model = min(scores, key=scores.get)
    s_min = scores[best_model]
    models = {
        spec.name: ModelFit(
            name=spec.name,
            label=spec.label,
            n_params=spec.n_params,
            params=_physical(spec.name, thetas[spec.name], t0, span),
            rmse=float(np.sqrt(np.mean(resid[spec.name][:n] ** 2))),
            censor=float(abs(resid[spec.name][n])) if window.tau_hit is not None else 0.0,
            score=scores[spec.name] - s_min,
        )
        for spec in specs
    }
    if censored:  # T <= t_hit by the fit's bounds; keep the last digit from saying otherwise
        models["finite_time"].params["T"] = min(models["finite_time"].params["T"], hit_time)

    per_degree: dict[int, tuple[tuple[float, ...], float, float]] = {}
    for d in degs:
        m = models["exp" if d == 0 else f"hyper{d}"]
        alpha_d = tuple(m.params[f"alpha_{i}"] for i in range(d + 1))
        per_degree[d] = (alpha_d, m.params["offset"], m.rmse)
    nested = ["exp" if d == 0 else f"hyper{d}" for d in degs]
    degree_margin = (
        scores["hyper1"] - scores["hyper2"] if {"hyper1", "hyper2"} <= set(scores) else nan
    )
    if kind == "hyperexponential":
        hyper = [m for m in nested if m != "exp"]
        chosen = "hyper2" if "hyper1" not in hyper or degree_margin >= DEGREE_MARGIN else "hyper1"
    elif kind == "exponential":
        chosen = min((m for m in scores if labels[m] == "exponential"), key=scores.get)
    else:
        chosen = min(nested, key=scores.get)
    fit = models[chosen]
    # An exponential fit whose asymptotic rate is negligible describes a curve levelling off
    # (a transient into a plateau, e.g. an undeclared noise floor), not a decay to zero.
    if kind == "exponential" and fit.params["rate"] * span < LEVEL_OFF * net:
        kind, rule = "not_decaying", "levels_off"
    if labels[chosen] == "exponential" and kind in ("exponential", "not_decaying"):
        degree, alpha = 0, (fit.params["rate"],)
    else:
        degree = 0 if chosen == "exp" else int(chosen[-1])
        alpha = per_degree[degree][0]
    sst = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(resid[chosen][:n] @ resid[chosen][:n]) / sst if sst > 0.0 else nan
    ft = models["finite_time"]
    return RateFit(
        kind=kind,
        degree=degree,
        alpha=alpha,
        offset=fit.params["offset"],
        rmse=fit.rmse,
        r2=r2,
        per_degree=per_degree,
        ft_T=ft.params["T"],
        ft_p=ft.params["p"],
        ft_rmse=ft.rmse,
        ft_offset=ft.params["offset"],
        model=best_model,
        margin=float(margin_won),
        runner_up=runner,
        candidates=candidates,
        models=models,
        rate=fit.params["rate"] if labels[chosen] == "exponential" else nan,
        degree_margin=float(degree_margin),
        rule=rule,
        rate_change=float(rate_change),
        late_rate_change=float(late_change),
        noise=sigma_n,
        dispersion=float(dispersion),
        n_eff=n_eff,
        **common,
    )


# --------------------------------------------------------------------------------------------
# Calibration on labelled closed forms
# --------------------------------------------------------------------------------------------


class CalibrationCase(NamedTuple):
    """A labelled decay curve for calibrating :func:`fit_rate`.

    Attributes:
        name: short identifier, e.g. ``'lin_poles_0.3_0.9_nonnormal'``.
        t: sample times, shape ``(n,)``.
        norm: ``|x(t)|`` with multiplicative noise, shape ``(n,)`` (exact zeros stay zero).
        label: the true class, one of :data:`CLASS_LABELS`.
        degree: true degree ``r`` for a nested exponential, else ``None``.
        settling_time: true settling time ``T`` for a finite-time curve, else ``None``.
        truncated: ``True`` if the window stops before the class shows (an FT curve cut
            before ``T``, a transient that has not died out) or the curve is of no class
            exactly (``e^{-t^2}``, an accelerating rate labelled hyperexponential, the nearest
            class); ``'indeterminate'`` is then an honest answer and the degree or ``T`` is
            not checked.
    """

    name: str
    t: NDArray[np.float64]
    norm: NDArray[np.float64]
    label: str
    degree: int | None = None
    settling_time: float | None = None
    truncated: bool = False


def _linear_norm(a: Sequence[Sequence[float]], x0: Sequence[float], t) -> NDArray[np.float64]:
    """|e^{A t} x0| for each t, by the eigendecomposition of a diagonalizable A."""
    lam, vec = np.linalg.eig(np.asarray(a, dtype=np.float64))
    coef = np.linalg.solve(vec, np.asarray(x0, dtype=np.float64))
    x = (vec[None, :, :] * (np.exp(np.outer(t, lam)) * coef)[:, None, :]).sum(axis=2)
    return np.linalg.norm(x.real, axis=1)


def _ft_curve(t, big_t: float, p: float, t0: float = 0.0):
    """((T - t)/(T - t0))^p before T and exactly 0 from T on."""
    gap = np.clip((big_t - t) / (big_t - t0), 0.0, None)
    return np.where(gap > 0.0, gap**p, 0.0)


def _growth(t) -> NDArray[np.float64]:
    """Transient growth without a rate of its own: |e^{A t} (0, 1)| e^{0.3 t}, A = (-0.3, 2;
    0, -0.9): from 1 it dips to 0.96 (t = 0.14), grows to 3.3 and levels off (the rate of
    -ln of it is 0.6 at t = 0, -0.74 at t = 0.57, then goes to 0)."""
    return _linear_norm(((-0.3, 2.0), (0.0, -0.9)), (0.0, 1.0), t) * np.exp(0.3 * np.asarray(t))


def calibration_set(noise: float = 1e-3, seed: int = 0) -> list[CalibrationCase]:
    """Return the labelled closed forms :func:`fit_rate` is calibrated on (deterministic).

    Exponential: pure ``e^{-a t}``; norms of 2-D linear systems with poles -0.3 and -0.9
    (non-normal with transient growth, fast mode first, mixed); repeated poles
    ``e^{-t}(1 + t + t^2 + t^3)`` and ``e^{-t/2}(1 + 2t)``; complex poles
    ``e^{-t} sqrt(1 + 0.5 sin 2t)`` and ``e^{-0.4 t} sqrt(1 + 0.3 cos 1.5t)`` (positive), a
    non-normal 2-D system with poles ``-0.3 +- 0.95i``; a 3-D chain with poles -0.2, -0.5, -1.
    Hyperexponential: ``exp(-rho_{r,alpha}(t))`` for r = 1, 2, one underflowing to exact zeros.
    Finite time: ``(1 - t/T)^p`` for p in 0.5..3 with T inside the window (exact zeros after T),
    one with a time offset. Sub-exponential: ``(1 + t/s)^-p`` and ``e^{-sqrt t}``. Truncated
    windows (``truncated=True``): FT curves cut at 0.2-0.9 T, short windows of the transients,
    of the nested exponentials and of a polynomial decay, one period of a slow oscillation.
    Accelerating rates, none of which may be called exponential (all ``truncated``):
    ``(1 - t/10)^5`` cut at 0.45 T and 0.65 T, alone and times the transient growth of a
    non-normal linear system (:func:`_growth`, the shape of the exact-V runs of the paper's
    Figs. 6-8); nested exponentials cut early (``rho_{1,(0.3, 5)}`` on [0, 2],
    ``rho_{2,(0.5, 2, 0.3)}`` on [0, 1.2], ``rho_{1,(0.3, 2)}`` times that transient growth
    on [0, 5]); ``e^{-t^2}`` on [0, 5] and [0, 2], labelled hyperexponential (its rate grows
    without bound, slower than any nested exponential's: no class fits it exactly).
    Each curve gets multiplicative log-normal noise ``exp(noise N(0, 1))`` (``10 noise`` for
    the cases named ``*_noisy``) from a generator seeded by ``seed`` and the case name.

    Args:
        noise: standard deviation of ``ln|x|``, >= 0.
        seed: base seed of the noise.

    Returns:
        A list of :class:`CalibrationCase`.

    Raises:
        ValueError: for a negative or non-finite ``noise``.

    Example:
        >>> cases = calibration_set()
        >>> sorted({c.label for c in cases}) == sorted(CLASS_LABELS)
        True
    """
    sigma_ = _check_positive(noise, "noise", allow_zero=True)
    lin = np.linspace
    nonnormal = ((-0.3, 2.0), (0.0, -0.9))
    table: list[tuple] = [  # name, t, label, degree, T, truncated
        ("exp_rate0.5", lin(0, 20, 400), "exponential", None, None, False),
        ("exp_rate2_noisy", lin(0, 5, 300), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_nonnormal", lin(0, 30, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_fastfirst", lin(0, 30, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_mixed", lin(0, 25, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_trunc", lin(0, 8, 300), "exponential", None, None, True),
        ("lin_poles_0.3_0.9_cancel", lin(0, 4, 300), "exponential", None, None, True),
        ("repeated_poles_cubic", lin(0, 30, 400), "exponential", None, None, False),
        ("repeated_poles_cubic_trunc", lin(0, 10, 300), "exponential", None, None, True),
        ("repeated_poles_linear", lin(0, 40, 400), "exponential", None, None, False),
        ("complex_poles", lin(0, 15, 400), "exponential", None, None, False),
        ("complex_poles_slow", lin(0, 25, 400), "exponential", None, None, False),
        ("complex_poles_one_period", lin(0, 15, 400), "exponential", None, None, True),
        ("complex_poles_nonnormal", lin(0, 40, 400), "exponential", None, None, False),
        ("lin_poles_three_modes", lin(0, 30, 400), "exponential", None, None, False),
        ("hyper1_1_1", lin(0, 4, 400), "hyperexponential", 1, None, False),
        ("hyper1_0.3_5", lin(0, 8, 400), "hyperexponential", 1, None, False),
        ("hyper1_3_0.2", lin(0, 2, 400), "hyperexponential", 1, None, False),
        ("hyper1_1_1_noisy", lin(0, 4, 400), "hyperexponential", 1, None, False),
        ("hyper1_1_1_trunc", lin(0, 1, 300), "hyperexponential", 1, None, True),
        ("hyper1_1_1_cut0.25", lin(0, 0.25, 300), "hyperexponential", 1, None, True),
        ("hyper2_1_1_1", lin(0, 2.5, 400), "hyperexponential", 2, None, False),
        ("hyper2_0.5_2_0.3", lin(0, 3, 400), "hyperexponential", 2, None, False),
        ("hyper2_underflow", lin(0, 3, 300), "hyperexponential", 2, None, False),
        ("hyper2_1_1_1_trunc", lin(0, 1.2, 300), "hyperexponential", 2, None, True),
        ("hyper1_0.3_5_cut0.25", lin(0, 2, 300), "hyperexponential", 1, None, True),
        ("hyper2_0.5_2_0.3_cut0.4", lin(0, 1.2, 300), "hyperexponential", 2, None, True),
        ("hyper1_growth_cut", lin(0, 5, 400), "hyperexponential", 1, None, True),
        ("gauss_0_5", lin(0, 5, 400), "hyperexponential", None, None, True),
        ("gauss_0_2", lin(0, 2, 300), "hyperexponential", None, None, True),
        ("ft_p1.25_T1.25", lin(0, 2, 401), "finite_time", None, 1.25, False),
        ("ft_p0.5_T3", lin(0, 5, 400), "finite_time", None, 3.0, False),
        ("ft_p1_T2", lin(0, 4, 400), "finite_time", None, 2.0, False),
        ("ft_p2_T1.5", lin(0, 2, 400), "finite_time", None, 1.5, False),
        ("ft_p3_T5_offset", lin(1, 7, 400), "finite_time", None, 5.0, False),
        ("ft_p1.25_T1.25_noisy", lin(0, 2, 401), "finite_time", None, 1.25, False),
        ("ft_p1.25_cut0.9", lin(0, 0.9 * 1.25, 300), "finite_time", None, 1.25, True),
        ("ft_p1.25_cut0.7", lin(0, 0.7 * 1.25, 300), "finite_time", None, 1.25, True),
        ("ft_p2_cut0.5", lin(0, 0.5 * 2.0, 300), "finite_time", None, 2.0, True),
        ("ft_p0.5_cut0.8", lin(0, 0.8 * 3.0, 300), "finite_time", None, 3.0, True),
        ("ft_p1.25_cut0.2", lin(0, 0.2 * 2.0, 300), "finite_time", None, 2.0, True),
        ("ft_p5_T10_cut0.45", lin(0, 4.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_cut0.65", lin(0, 6.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_growth_cut0.45", lin(0, 4.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_growth_cut0.65", lin(0, 6.5, 400), "finite_time", None, 10.0, True),
        ("poly_p3", lin(0, 50, 400), "sub_exponential", None, None, False),
        ("poly_p1", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("poly_p0.5_s5", lin(0, 200, 400), "sub_exponential", None, None, False),
        ("poly_p2_noisy", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("stretched_sqrt", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("poly_p3_trunc", lin(0, 3, 300), "sub_exponential", None, None, True),
        ("poly_p2_short", lin(0, 1, 300), "sub_exponential", None, None, True),
    ]
    curves: dict[str, Callable] = {
        "exp_rate0.5": lambda t: np.exp(-0.5 * t),
        "exp_rate2_noisy": lambda t: 3.0 * np.exp(-2.0 * t),
        "lin_poles_0.3_0.9_nonnormal": lambda t: _linear_norm(nonnormal, (0.0, 1.0), t),
        "lin_poles_0.3_0.9_fastfirst": lambda t: _linear_norm(
            ((-0.3, 0.0), (0.0, -0.9)), (0.05, 1.0), t
        ),
        "lin_poles_0.3_0.9_mixed": lambda t: _linear_norm(
            ((-0.3, 1.0), (0.0, -0.9)), (1.0, 1.0), t
        ),
        "lin_poles_0.3_0.9_trunc": lambda t: _linear_norm(nonnormal, (0.0, 1.0), t),
        "lin_poles_0.3_0.9_cancel": lambda t: _linear_norm(nonnormal, (1.0, -1.0), t),
        "repeated_poles_cubic": lambda t: np.exp(-t) * (1 + t + t**2 + t**3),
        "repeated_poles_cubic_trunc": lambda t: np.exp(-t) * (1 + t + t**2 + t**3),
        "repeated_poles_linear": lambda t: np.exp(-0.5 * t) * (1 + 2 * t),
        "complex_poles": lambda t: np.exp(-t) * np.sqrt(1 + 0.5 * np.sin(2 * t)),
        "complex_poles_slow": lambda t: np.exp(-0.4 * t) * np.sqrt(1 + 0.3 * np.cos(1.5 * t)),
        "complex_poles_one_period": lambda t: np.exp(-t) * np.sqrt(1 + 0.5 * np.sin(0.5 * t)),
        "complex_poles_nonnormal": lambda t: _linear_norm(((-0.3, 1.5), (-0.6, -0.3)), (0, 1), t),
        "lin_poles_three_modes": lambda t: _linear_norm(
            ((-0.2, 1.0, 0.0), (0.0, -0.5, 1.0), (0.0, 0.0, -1.0)), (0.0, 0.0, 1.0), t
        ),
        "hyper1_1_1": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_0.3_5": lambda t: comparison_solution(t, 1.0, 1, (0.3, 5.0)),
        "hyper1_3_0.2": lambda t: comparison_solution(t, 1.0, 1, (3.0, 0.2)),
        "hyper1_1_1_noisy": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_1_1_trunc": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_1_1_cut0.25": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper2_1_1_1": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper2_0.5_2_0.3": lambda t: comparison_solution(t, 1.0, 2, (0.5, 2.0, 0.3)),
        "hyper2_underflow": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper2_1_1_1_trunc": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper1_0.3_5_cut0.25": lambda t: comparison_solution(t, 1.0, 1, (0.3, 5.0)),
        "hyper2_0.5_2_0.3_cut0.4": lambda t: comparison_solution(t, 1.0, 2, (0.5, 2.0, 0.3)),
        "hyper1_growth_cut": lambda t: _growth(t) * comparison_solution(t, 1.0, 1, (0.3, 2.0)),
        "gauss_0_5": lambda t: np.exp(-(t**2)),
        "gauss_0_2": lambda t: np.exp(-(t**2)),
        "ft_p1.25_T1.25": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p0.5_T3": lambda t: _ft_curve(t, 3.0, 0.5),
        "ft_p1_T2": lambda t: _ft_curve(t, 2.0, 1.0),
        "ft_p2_T1.5": lambda t: _ft_curve(t, 1.5, 2.0),
        "ft_p3_T5_offset": lambda t: _ft_curve(t, 5.0, 3.0, t0=1.0),
        "ft_p1.25_T1.25_noisy": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p1.25_cut0.9": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p1.25_cut0.7": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p2_cut0.5": lambda t: _ft_curve(t, 2.0, 2.0),
        "ft_p0.5_cut0.8": lambda t: _ft_curve(t, 3.0, 0.5),
        "ft_p1.25_cut0.2": lambda t: _ft_curve(t, 2.0, 1.25),
        "ft_p5_T10_cut0.45": lambda t: _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_cut0.65": lambda t: _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_growth_cut0.45": lambda t: _growth(t) * _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_growth_cut0.65": lambda t: _growth(t) * _ft_curve(t, 10.0, 5.0),
        "poly_p3": lambda t: (1 + t) ** -3.0,
        "poly_p1": lambda t: (1 + t) ** -1.0,
        "poly_p0.5_s5": lambda t: (1 + t / 5.0) ** -0.5,
        "poly_p2_noisy": lambda t: (1 + t) ** -2.0,
        "stretched_sqrt": lambda t: np.exp(-np.sqrt(t)),
        "poly_p3_trunc": lambda t: (1 + t) ** -3.0,
        "poly_p2_short": lambda t: (1 + t) ** -2.0,
    }
    cases = []
    for name, t, label, degree, big_t, truncated in table:
        x = np.asarray(curves[name](t), dtype=np.float64)
        level = 10.0 * sigma_ if name.endswith("_noisy") else sigma_
        rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
        noisy = x * np.exp(level * rng.standard_normal(t.size))
        cases.append(CalibrationCase(name, t, noisy, label, degree, big_t, truncated))
    return cases


def classify_cases(cases: Iterable[CalibrationCase] | None = None, **fit_kwargs) -> pd.DataFrame:
    """Run :func:`fit_rate` on labelled cases; one row per case.

    Args:
        cases: the cases; ``None`` means :func:`calibration_set` ``()``.
        **fit_kwargs: passed to :func:`fit_rate`.

    Returns:
        DataFrame with columns ``name, label, predicted, correct, definite, truncated, degree,
        predicted_degree, settling_time, ft_T, margin, runner_up, candidates, model, n_used,
        decades, noise, summary`` (``correct``: predicted == label; ``definite``: predicted is a
        class, not a refusal).
    """
    import pandas as pd

    rows = []
    for case in calibration_set() if cases is None else cases:
        fit = fit_rate(case.t, case.norm, **fit_kwargs)
        rows.append(
            {
                "name": case.name,
                "label": case.label,
                "predicted": fit.kind,
                "correct": fit.kind == case.label,
                "definite": fit.definite,
                "truncated": case.truncated,
                "degree": case.degree,
                "predicted_degree": fit.degree if fit.kind == "hyperexponential" else None,
                "settling_time": case.settling_time,
                "ft_T": fit.ft_T,
                "margin": fit.margin,
                "runner_up": fit.runner_up,
                "candidates": ",".join(fit.candidates),
                "model": fit.model,
                "n_used": fit.n_used,
                "decades": fit.decades,
                "noise": fit.noise,
                "summary": fit.summary(),
            }
        )
    return pd.DataFrame(rows)


@functools.cache
def _default_confusion_matrix() -> pd.DataFrame:
    """The matrix of the default calibration set (seeded, so a constant of the code): computed
    once per process, as the paper report and its tests each ask for it."""
    return confusion_matrix(classify_cases())


def confusion_matrix(
    table: pd.DataFrame | Iterable[CalibrationCase] | None = None, **fit_kwargs
) -> pd.DataFrame:
    """Return the confusion matrix of :func:`fit_rate`: true label x predicted label.

    Args:
        table: a :func:`classify_cases` table, or cases to classify, or ``None`` for
            :func:`calibration_set` ``()``.
        **fit_kwargs: passed to :func:`fit_rate` when cases are classified here.

    Returns:
        DataFrame of counts, index ``true`` (the :data:`CLASS_LABELS`), columns ``predicted``
        (:data:`OUTCOMES`, the refusals last); off-diagonal entries in the class columns are
        wrong definite labels.

    Example:
        >>> m = confusion_matrix(calibration_set()[:2])
        >>> int(m.loc["exponential", "exponential"])
        2
    """
    import pandas as pd

    if table is None and not fit_kwargs:
        return _default_confusion_matrix().copy()
    if table is None or not isinstance(table, pd.DataFrame):
        table = classify_cases(table, **fit_kwargs)
    counts = pd.crosstab(table["label"], table["predicted"])
    counts = counts.reindex(index=list(CLASS_LABELS), columns=list(OUTCOMES), fill_value=0)
    counts.index.name, counts.columns.name = "true", "predicted"
    return counts.astype(int)
