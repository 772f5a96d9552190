"""The rate classifier :func:`fit_rate`: its results, window, noise level and decision rule."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperjax.analysis.rates.families import (
    _FT,
    _GROWTH,
    _POLY,
    _STRETCHED,
    _SUB,
    _TRANSIENT,
    _fit_spec,
    _nested_spec,
    _physical,
    _residuals,
    _Window,
)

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
#: An exponential fit whose asymptotic rate times the window is below this fraction of the decay
#: over the window levels off (a plateau, e.g. an undeclared noise floor): 'not_decaying'.
LEVEL_OFF = 0.05
#: Degree 2 is reported only if it beats degree 1 by this score margin (degree 2 nests degree 1).
DEGREE_MARGIN = 10.0
#: The classes a decay can be given; with 'indeterminate', 'not_decaying' and
#: 'insufficient_data' they are every ``RateFit.kind``.
CLASS_LABELS = ("exponential", "hyperexponential", "finite_time", "sub_exponential")
OUTCOMES = (*CLASS_LABELS, "indeterminate", "not_decaying", "insufficient_data")

_NOISE_REL_MIN = 1e-12  # noise floor (relative to max(1, |y|)): round-off and solver accuracy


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


# ----------------------------------------------------------------------------- fit_rate's steps


class _Curve(NamedTuple):
    """The usable window of a decay as the families see it: times scaled to [0, 1]."""

    t0: float  # first sample time (tau = 0)
    span: float  # time from t0 to the last usable sample (tau = 1)
    tau: NDArray[np.float64]  # [n] scaled times of the usable samples
    y: NDArray[np.float64]  # [n] -ln(|x| / |x|_ref)
    scale: float  # max(1, max |y|): the noise floor is relative to it
    noise: float  # noise level of y before the fits (given, or from third differences)
    censored: bool  # whether a floor hit with a level ends the window
    window: _Window


class _Scores(NamedTuple):
    """Penalised scores of the fitted families and the noise model behind them."""

    rss: dict[str, float]  # residual sum of squares of each family (with the censor residual)
    scores: dict[str, float]  # RSS / s2 + penalty, lower is better
    noise: float  # noise level of y after the fits
    s2: float  # variance the scores divide by: noise^2 times the dispersion
    n_eff: float  # effective number of independent residuals of the best family
    dispersion: float  # factor on the noise variance behind s2


def _check_arguments(t, norm_x, degrees, floor, settle_eps, noise, margin):
    """Validate fit_rate's arguments: (t, |x|, degrees, floor, settle_eps, noise, margin)."""
    tt, xx = _check_inputs(t, norm_x)
    degs = _check_degrees(degrees)
    floor_v = DEFAULT_FLOOR if floor is None else _check_positive(floor, "floor", allow_zero=True)
    settle = _check_positive(settle_eps, "settle_eps")
    noise_v = None if noise is None else _check_positive(noise, "noise", allow_zero=True)
    margin_v = _check_positive(margin, "margin")
    return tt, xx, degs, floor_v, settle, noise_v, margin_v


def _settling_time(tt, xx, finite, ref_idx: int | None, settle: float) -> float | None:
    """First t from the reference sample on with |x| <= settle |x|_ref, or None."""
    if ref_idx is None:
        return None
    settled = finite & (xx <= settle * xx[ref_idx])
    settled[:ref_idx] = False
    return float(tt[int(np.argmax(settled))]) if np.any(settled) else None


def _usable_samples(tt, xx, finite, positive, floor_v: float):
    """Indices of the usable samples, the hit time (or None) and the level the hit certifies.

    Usable: before the first floor hit, finite, above the floor, minus a final plateau.
    """
    nan = float("nan")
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
    return idx, hit_time, hit_level


def _unfitted(kind: str, **fields) -> RateFit:
    """A RateFit without fits ('insufficient_data', 'not_decaying')."""
    nan = float("nan")
    return RateFit(
        kind=kind,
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
        **fields,
    )


def _log_curve(tt, xx, idx, ref_idx: int, hit_time, hit_level: float, noise_v) -> _Curve:
    """The scaled log curve of the usable samples, its first noise level and the floor hit."""
    t0 = float(tt[0])
    span = float(tt[idx[-1]] - t0)
    if span <= 0.0:  # only possible if t0 is the sole distinct time, excluded by MIN_POINTS
        span = 1.0
    tau = (tt[idx] - t0) / span
    y = -np.log(xx[idx] / xx[ref_idx])
    scale = max(1.0, float(np.max(np.abs(y))))
    sigma_n = _noise_level(y) if noise_v is None else noise_v
    sigma_n = max(sigma_n, _NOISE_REL_MIN * scale)
    censored = hit_time is not None and hit_level >= 0.0
    window = _Window(
        tau_hit=(hit_time - t0) / span if censored else None,
        y_floor=-math.log(max(hit_level, 1e-320) / xx[ref_idx]) if censored else 0.0,
    )
    return _Curve(t0, span, tau, y, scale, sigma_n, censored, window)


def _net_decay(y) -> float:
    """Rise of y over the window: median of the last tenth minus that of the first."""
    k_end = max(3, y.size // 10)
    return float(np.median(y[-k_end:]) - np.median(y[:k_end]))


def _fit_families(degs: tuple[int, ...], c: _Curve):
    """Fit every family (the nested exponentials of the requested degrees among them).

    Returns:
        (specs, thetas, resid): the families, ``{name: theta}`` and ``{name: residuals}``
        (``[n]``, plus the censor residual when the window ends in a hit).
    """
    specs = [_nested_spec(0), _TRANSIENT, _GROWTH, _POLY, _SUB, _STRETCHED, _FT]
    specs += [_nested_spec(d) for d in degs if d >= 1]
    thetas: dict[str, NDArray[np.float64]] = {}
    resid: dict[str, NDArray[np.float64]] = {}
    for spec in specs:
        thetas[spec.name] = _fit_spec(spec, c.tau, c.y, c.window)
        resid[spec.name] = _residuals(spec, thetas[spec.name], c.tau, c.y, c.window)[0]
    return specs, thetas, resid


def _score_families(specs, resid, c: _Curve, noise_known: bool) -> _Scores:
    """BIC-type scores, with the noise inflated by what the best family leaves unexplained."""
    n = int(c.y.size)
    sigma_n = c.noise
    rss = {name: float(r @ r) for name, r in resid.items()}
    k_par = {spec.name: spec.n_params for spec in specs}
    # Inflate the noise by what the best model leaves unexplained, and count its residuals as
    # n_eff independent ones: systematic misfit must not pass for n samples' worth of evidence.
    pre = {m: rss[m] / sigma_n**2 + math.log(n) * k_par[m] for m in rss}
    best0 = min(pre, key=pre.get)
    var_best = rss[best0] / max(1, n - k_par[best0])
    if not noise_known:  # differences of a steep curve overstate the noise; a good fit does not
        sigma_n = max(min(sigma_n, math.sqrt(var_best)), _NOISE_REL_MIN * c.scale)
    excess = max(1.0, var_best / sigma_n**2)
    n_eff = float(min(n, 1 + 2 * _sign_changes(resid[best0][:n])))
    dispersion = excess * n / n_eff
    s2 = sigma_n**2 * dispersion
    pen = max(2.0, math.log(n_eff))
    scores = {m: rss[m] / s2 + pen * k_par[m] for m in rss}
    return _Scores(rss, scores, sigma_n, s2, n_eff, dispersion)


def _classify(c: _Curve, s: _Scores, resid, labels, margin_v: float):
    """The straight-line test, then the class margin (:func:`_decide`).

    Returns:
        (kind, rule, margin, runner_up, candidates, rate_change).
    """
    n = int(c.y.size)
    gains = {m: (s.rss["exp"] - s.rss[m]) / s.s2 for m in s.rss if labels[m] != "exponential"}
    rate_change = _rate_change_bound(c.tau, c.y, s.noise**2)
    line_misfit = math.sqrt(max(0.0, float(resid["exp"][:n] @ resid["exp"][:n]) / n))
    resolved = rate_change <= RATE_TOL and line_misfit <= LINE_TOL * max(float(np.ptp(c.y)), 1e-300)
    return (*_decide(s.scores, labels, gains, resolved, margin_v), rate_change)


def _rate_levels_off(c: _Curve, s: _Scores, thetas, resid, labels, net: float):
    """Whether the best exponential family's rate is shown to level off.

    Returns:
        (late_rate_change, ok): the 2-sigma bound on the rate change it leaves unexplained over
        the window's second half, and whether that is resolved to RATE_TOL (or the decay
        levels off, which has no rate to resolve).
    """
    n = int(c.y.size)
    exp_best = min((m for m in s.scores if labels[m] == "exponential"), key=s.scores.get)
    late_change = _late_rate_change(c.tau, c.y, c.y + resid[exp_best][:n], s.noise)
    levels_off = math.exp(thetas[exp_best][0]) < LEVEL_OFF * net  # rate * span, scaled time
    return late_change, late_change <= RATE_TOL or levels_off


def _model_fits(specs, thetas, resid, scores, c: _Curve, hit_time) -> dict[str, ModelFit]:
    """One :class:`ModelFit` per family, in the units of t, scores relative to the best."""
    n = int(c.y.size)
    s_min = min(scores.values())
    models = {
        spec.name: ModelFit(
            name=spec.name,
            label=spec.label,
            n_params=spec.n_params,
            params=_physical(spec.name, thetas[spec.name], c.t0, c.span),
            rmse=float(np.sqrt(np.mean(resid[spec.name][:n] ** 2))),
            censor=float(abs(resid[spec.name][n])) if c.window.tau_hit is not None else 0.0,
            score=scores[spec.name] - s_min,
        )
        for spec in specs
    }
    if c.censored:  # T <= t_hit by the fit's bounds; keep the last digit from saying otherwise
        models["finite_time"].params["T"] = min(models["finite_time"].params["T"], hit_time)
    return models


def _reported_fit(kind: str, degs, scores, labels, models):
    """The family behind the reported alpha, with every degree's nested fit.

    Returns:
        (chosen, per_degree, degree_margin): the chosen family's name; ``{r: (alpha, offset,
        rmse)}``; degree 1's score minus degree 2's (``nan`` unless both were fitted).
    """
    per_degree: dict[int, tuple[tuple[float, ...], float, float]] = {}
    for d in degs:
        m = models["exp" if d == 0 else f"hyper{d}"]
        alpha_d = tuple(m.params[f"alpha_{i}"] for i in range(d + 1))
        per_degree[d] = (alpha_d, m.params["offset"], m.rmse)
    nested = ["exp" if d == 0 else f"hyper{d}" for d in degs]
    degree_margin = (
        scores["hyper1"] - scores["hyper2"] if {"hyper1", "hyper2"} <= set(scores) else float("nan")
    )
    if kind == "hyperexponential":
        hyper = [m for m in nested if m != "exp"]
        chosen = "hyper2" if "hyper1" not in hyper or degree_margin >= DEGREE_MARGIN else "hyper1"
    elif kind == "exponential":
        chosen = min((m for m in scores if labels[m] == "exponential"), key=scores.get)
    else:
        chosen = min(nested, key=scores.get)
    return chosen, per_degree, degree_margin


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
        >>> from hyperjax.analysis.rates import comparison_solution
        >>> t = np.linspace(0.0, 2.0, 300)
        >>> fit = fit_rate(t, comparison_solution(t, 1.0, 1, (1.0, 2.0)))
        >>> fit.kind, fit.degree, [round(a, 6) for a in fit.alpha]
        ('hyperexponential', 1, [1.0, 2.0])
    """
    tt, xx, degs, floor_v, settle, noise_v, margin_v = _check_arguments(
        t, norm_x, degrees, floor, settle_eps, noise, margin
    )
    finite = np.isfinite(xx)
    positive = finite & (xx > floor_v)
    ref_idx = int(np.argmax(positive)) if np.any(positive) else None
    settling_time = _settling_time(tt, xx, finite, ref_idx, settle)
    idx, hit_time, hit_level = _usable_samples(tt, xx, finite, positive, floor_v)
    zero_event = hit_time is not None and hit_level <= DEFAULT_FLOOR
    if idx.size < MIN_POINTS or ref_idx is None:
        return _unfitted(
            "insufficient_data",
            settling_time=settling_time,
            n_used=int(idx.size),
            hit_time=hit_time,
            zero_event=zero_event,
        )

    c = _log_curve(tt, xx, idx, ref_idx, hit_time, hit_level, noise_v)
    common = dict(
        settling_time=settling_time,
        n_used=int(c.y.size),
        log_range=float(np.ptp(c.y)),
        t_start=float(tt[idx[0]]),
        t_end=float(tt[idx[-1]]),
        hit_time=hit_time,
        zero_event=zero_event,
    )
    # A curve that does not decay over the window has no rate class to speak of.
    net = _net_decay(c.y)
    if net <= 5.0 * c.noise and not c.censored:
        return _unfitted("not_decaying", noise=c.noise, **common)

    specs, thetas, resid = _fit_families(degs, c)
    labels = {spec.name: spec.label for spec in specs}
    s = _score_families(specs, resid, c, noise_known=noise_v is not None)
    kind, rule, margin_won, runner, candidates, rate_change = _classify(
        c, s, resid, labels, margin_v
    )

    # An exponential won on the class margin (a transient shape the other classes lack, e.g.
    # transient growth) must also show its rate levelling off: over the window's second half
    # the rate it leaves unexplained has to be resolved to RATE_TOL. A rate still accelerating
    # at the end (a finite-time or hyperexponential decay caught early) or an oscillation the
    # window does not average out leaves the class open. (A decay that levels off has no rate
    # to resolve: it is 'not_decaying', below.)
    late_change, rate_resolved = _rate_levels_off(c, s, thetas, resid, labels, net)
    if kind == "exponential" and rule == "class_margin" and not rate_resolved:
        kind, rule = "indeterminate", "rate_unresolved"
        candidates = ("exponential", runner) if runner is not None else ("exponential",)

    models = _model_fits(specs, thetas, resid, s.scores, c, hit_time)
    chosen, per_degree, degree_margin = _reported_fit(kind, degs, s.scores, labels, models)
    fit = models[chosen]
    # An exponential fit whose asymptotic rate is negligible describes a curve levelling off
    # (a transient into a plateau, e.g. an undeclared noise floor), not a decay to zero.
    if kind == "exponential" and fit.params["rate"] * c.span < LEVEL_OFF * net:
        kind, rule = "not_decaying", "levels_off"
    if labels[chosen] == "exponential" and kind in ("exponential", "not_decaying"):
        degree, alpha = 0, (fit.params["rate"],)
    else:
        degree = 0 if chosen == "exp" else int(chosen[-1])
        alpha = per_degree[degree][0]
    n = int(c.y.size)
    sst = float(np.sum((c.y - c.y.mean()) ** 2))
    r2 = 1.0 - float(resid[chosen][:n] @ resid[chosen][:n]) / sst if sst > 0.0 else float("nan")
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
        model=min(s.scores, key=s.scores.get),
        margin=float(margin_won),
        runner_up=runner,
        candidates=candidates,
        models=models,
        rate=fit.params["rate"] if labels[chosen] == "exponential" else float("nan"),
        degree_margin=float(degree_margin),
        rule=rule,
        rate_change=float(rate_change),
        late_rate_change=float(late_change),
        noise=s.noise,
        dispersion=float(s.dispersion),
        n_eff=s.n_eff,
        **common,
    )
