"""Nested-exponential convergence rates (rhodef), the comparison equation (comlem), rate fits.

Plain numpy/scipy, no JAX. Three groups of tools:

* :func:`rho` is the nested exponential ``rho_{r,alpha}`` of (rhodef),
  ``rho_0(t) = alpha_0 t`` and ``rho_i(t) = alpha_i (exp(rho_{i-1}(t)) - exp(rho_{i-1}(0)))``.
  Since ``rho_i(0) = 0`` for every ``i`` this is ``alpha_i * expm1(rho_{i-1}(t))``.
* :func:`sigma`, :func:`comparison_rhs` and :func:`comparison_solution` are the right side of
  the comparison equation (comlem) ``y' = -alpha_0 y prod_i sigma_i(y / y0)`` and its exact
  solution ``y0 exp(-rho_{r,alpha}(t))``, so that an integrator can be checked against it.
* :func:`fit_rate` fits a measured decay ``||x(t)||`` by ``C exp(-rho_{r,alpha}(t))``
  (Definition 5) for several degrees ``r`` and by the finite-time profile
  ``C (1 - t/T)^p`` (Fig. 1), and classifies it as exponential, hyperexponential or finite-time.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import least_squares

from hyperjax.errors import InvalidParameterError

__all__ = [
    "RateFit",
    "comparison_rhs",
    "comparison_solution",
    "fit_rate",
    "rho",
    "sigma",
]

#: Smallest number of usable samples :func:`fit_rate` fits (fewer gives 'insufficient_data').
MIN_POINTS = 5
#: Default floor: samples at or below it count as "the state reached zero".
DEFAULT_FLOOR = 1e-300
#: A higher degree (or the finite-time model) must beat the rmse by this factor to be chosen.
SELECT_FACTOR = 1.5
#: Relative tolerance (times max(1, range of -ln|x|)) under which two rmse values count as equal.
RMSE_ATOL = 1e-8
#: Largest degree :func:`fit_rate` accepts (degree-3 fits are too ill-conditioned to be useful).
MAX_DEGREE = 2
#: Trailing samples whose ln-value stays within this of the last one form a plateau.
PLATEAU_TOL = 1e-9

_BIG = 1e8  # model values are clipped here during the fit so residuals stay finite
_GRID_POINTS = 400  # samples used in the grid stage of the fit
_LEVEL_MAX = 700.0  # largest rho_i(t_end) the grid tries (exp(700) is still finite)
_MAX_NFEV = 200  # function evaluations per least-squares start
_FIT_POINTS = 5000  # at most this many evenly spaced samples enter the least-squares stage


# --------------------------------------------------------------------------------------------
# rho, sigma and the comparison equation
# --------------------------------------------------------------------------------------------


def _bounded_least_squares(fun, jac, x0, lo, hi):
    """Trust-region reflective least squares within bounds, to the last digits."""
    return least_squares(
        fun,
        x0,
        jac=jac,
        bounds=(lo, hi),
        method="trf",
        x_scale="jac",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
        max_nfev=_MAX_NFEV,
    )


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
        >>> float(rho(1.0, 1, (1.0, 1.0)))  # e - 1
        1.7182818284590453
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
        >>> float(comparison_solution(2.0, 3.0, 0, (0.5,)))  # 3 e^{-1}
        1.103638323514327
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
# Rate estimation
# --------------------------------------------------------------------------------------------


def _fmt_tuple(values: Iterable[float]) -> str:
    return "(" + ", ".join(f"{v:.3g}" for v in values) + ")"


@dataclass(frozen=True)
class RateFit:
    """Result of :func:`fit_rate`: the selected nested-exponential fit and the classification.

    Attributes:
        kind: ``'exponential'``, ``'hyperexponential'``, ``'finite_time'`` or
            ``'insufficient_data'``.
        degree: selected degree ``r`` of the nested-exponential fit (``None`` if no fit).
        alpha: its rates ``(alpha_0, ..., alpha_r)``, ``alpha_0`` in 1/time units.
        offset: its offset ``c = -ln C`` in ``-ln(|x| / |x|_ref) = rho_{r,alpha}(t - t0) + c``.
        rmse: root-mean-square residual of that fit on the log curve ``-ln |x|``.
        r2: coefficient of determination of that fit on the log curve (``nan`` if flat).
        per_degree: ``{r: (alpha, offset, rmse)}`` for every fitted degree.
        settling_time: first ``t`` with ``|x(t)| <= settle_eps |x|_ref``, or ``None``.
        ft_T: absolute time at which the fitted finite-time profile reaches zero (``nan`` if
            not fitted).
        ft_p: exponent ``p`` of that profile (``nan`` if not fitted).
        ft_rmse: rmse of the finite-time fit on the log curve (``nan`` if not fitted).
        ft_offset: offset ``c`` of the finite-time fit (``nan`` if not fitted).
        n_used: number of samples the fits used.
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

    def summary(self) -> str:
        """Return a one-line human-readable description of the fit.

        Returns:
            e.g. ``"hyperexponential of degree 1, alpha = (1.02, 0.98), rmse 0.003"``.

        Example:
            >>> import numpy as np
            >>> t = np.linspace(0.0, 3.0, 200)
            >>> fit_rate(t, np.exp(-2.0 * t)).summary()  # doctest: +ELLIPSIS
            'exponential of degree 0, alpha = (2), rmse ...'
        """
        if self.kind == "insufficient_data":
            return f"insufficient data ({self.n_used} usable points, need at least {MIN_POINTS})"
        nested = f"degree {self.degree}, alpha = {_fmt_tuple(self.alpha)}, rmse {self.rmse:.3g}"
        if self.kind == "finite_time":
            text = (
                f"finite_time with T = {self.ft_T:.4g}, p = {self.ft_p:.3g}, "
                f"rmse {self.ft_rmse:.3g} (best nested-exponential fit: {nested})"
            )
        else:
            text = f"{self.kind} of {nested}"
        if self.settling_time is not None:
            text += f", settling time {self.settling_time:.4g}"
        return text


@dataclass(frozen=True)
class _Fit:
    params: NDArray[np.float64]  # log-parameters and the offset, in scaled time
    rmse: float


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


def _fit_nested(tau: NDArray[np.float64], y: NDArray[np.float64], r: int) -> _Fit:
    """Fit y ~ rho_{r,a}(tau) + c over tau in [0, 1]: grid start, then least squares."""
    sub = _even_subset(tau.size, _GRID_POINTS)
    ts, ys = tau[sub], y[sub]
    if r == 0:
        a, c, _ = _linear_a_c(ts[None, :], ys)
        starts = [np.array([math.log(a[0]), c[0]])]
    else:
        levels = _level_grid(r)  # rho_0(1), ..., rho_{r-1}(1)
        inner = np.empty((levels.shape[0], r))  # a_0 .. a_{r-1}
        inner[:, 0] = levels[:, 0]
        for i in range(1, r):
            inner[:, i] = levels[:, i] / np.expm1(levels[:, i - 1])
        with np.errstate(over="ignore", invalid="ignore"):
            phi = inner[:, 0:1] * ts[None, :]
            for i in range(1, r):
                phi = inner[:, i : i + 1] * np.expm1(phi)
            phi = np.expm1(phi)
        a, c, sse = _linear_a_c(phi, ys)
        order = np.argsort(sse)[:4]
        starts = [np.concatenate([np.log(inner[k]), [math.log(a[k]), c[k]]]) for k in order]

    def fun(theta):
        return _nested_model(theta, tau, r)[0] - y

    def jac(theta):
        return _nested_model(theta, tau, r)[1]

    lo = np.r_[np.full(r + 1, -60.0), -np.inf]
    hi = np.r_[np.full(r + 1, 60.0), np.inf]
    best: _Fit | None = None
    for x0 in starts:
        x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)
        res = _bounded_least_squares(fun, jac, x0, lo, hi)
        rmse = float(np.sqrt(np.mean(res.fun**2)))
        if best is None or rmse < best.rmse:
            best = _Fit(res.x, rmse)
    assert best is not None
    return best


def _ft_model(theta: NDArray[np.float64], tau: NDArray[np.float64], tau_last: float):
    """Return -p ln(1 - tau / T) + c and its Jacobian w.r.t. (u, log p, c), T = tau_last + e^u."""
    g = math.exp(theta[0])
    p = math.exp(theta[1])
    big_t = tau_last + g
    gap = (tau_last - tau) + g  # T - tau without cancellation
    phi = math.log(big_t) - np.log(gap)
    jac = np.empty((tau.size, 3))
    jac[:, 0] = p * g * (1.0 / big_t - 1.0 / gap)
    jac[:, 1] = p * phi
    jac[:, 2] = 1.0
    return p * phi + theta[2], jac


def _fit_ft(tau: NDArray[np.float64], y: NDArray[np.float64]) -> _Fit:
    """Fit y ~ -p ln(1 - tau / T) + c with T > tau_last: grid over the gap, then least squares."""
    tau_last = float(tau[-1])
    sub = _even_subset(tau.size, _GRID_POINTS)
    ts, ys = tau[sub], y[sub]
    gaps = np.logspace(-12.0, 3.0, 91)
    phi = np.log(tau_last + gaps)[:, None] - np.log((tau_last - ts)[None, :] + gaps[:, None])
    a, c, sse = _linear_a_c(phi, ys)
    lo = np.array([math.log(1e-15), -60.0, -np.inf])
    hi = np.array([math.log(1e6), 60.0, np.inf])

    def fun(theta):
        return _ft_model(theta, tau, tau_last)[0] - y

    def jac(theta):
        return _ft_model(theta, tau, tau_last)[1]

    best: _Fit | None = None
    for k in np.argsort(sse)[:3]:
        x0 = np.clip(np.array([math.log(gaps[k]), math.log(a[k]), c[k]]), lo + 1e-9, hi - 1e-9)
        res = _bounded_least_squares(fun, jac, x0, lo, hi)
        rmse = float(np.sqrt(np.mean(res.fun**2)))
        if best is None or rmse < best.rmse:
            best = _Fit(res.x, rmse)
    assert best is not None
    return best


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


def fit_rate(
    t: ArrayLike,
    norm_x: ArrayLike,
    *,
    degrees: Iterable[int] = (0, 1, 2),
    floor: float | None = None,
    settle_eps: float = 1e-10,
) -> RateFit:
    """Estimate the convergence rate of a decaying norm: exponential, hyperexponential or FT.

    The log curve ``y(t) = -ln(|x(t)| / |x|_ref)`` (``|x|_ref``: first usable sample) is fit by
    ``rho_{r,alpha}(t - t0) + c`` (Definition 5, ``c = -ln C``, ``t0 = t[0]``) for each degree
    in ``degrees``, with ``alpha > 0`` fit in log-space by least squares (grid start, then
    ``scipy.optimize.least_squares`` with the analytic Jacobian). The finite-time profile of
    Fig. 1, ``y = -p ln((T - t) / (T - t0)) + c`` (``(1 - t/T)^p`` for ``t0 = 0``), is fit too.

    Usable samples: finite, ``> floor`` and before the first finite sample ``<= floor`` (the
    state has hit zero/the noise floor, which includes 0 and negative entries; everything after
    it is ignored). NaN/inf samples are skipped. A trailing exact plateau reached after some
    decay (at least two final samples whose ``ln|x|`` stays within ``PLATEAU_TOL = 1e-9`` of the
    last one, e.g. a curve clipped at 1e-12 or stalled at round-off) counts as a floor hit at its
    first sample and is dropped too. A noisy noise floor is not detected: pass ``floor``.

    Selection rule: with ``best`` the smallest rmse over the fitted degrees and
    ``atol = 1e-8 max(1, range(y))``, the selected degree is the lowest ``r`` with
    ``rmse_r <= 1.5 best + atol``. Degree ``r`` contains degree ``r - 1`` as a limit, so a
    higher degree is taken only if it lowers the rmse by more than a factor 1.5.
    ``kind`` is ``'finite_time'`` if (i) the samples ended with a floor hit (or plateau) at
    ``t_hit``, (ii) the finite-time fit has ``1.5 ft_rmse + atol < rmse_r`` for every fitted
    degree, and (iii) its ``T <= t_hit + 0.25 (t_hit - t0)``; otherwise ``'hyperexponential'`` if
    the selected degree is ``>= 1``, else ``'exponential'``. The ``degree``/``alpha``/``rmse``
    fields always describe the selected nested-exponential fit (finite-time stable systems are
    also hyperexponentially stable). Fewer than 5 usable samples give ``'insufficient_data'``.
    A curve that does not decay gives ``alpha_0`` near 0 and a poor ``r2``. At most 5000 evenly
    spaced usable samples enter the least-squares stage; ``rmse`` and ``r2`` use all of them.

    Args:
        t: sample times, shape ``(n,)``, finite and strictly increasing.
        norm_x: ``|x(t)|`` (or ``V(x(t))``), shape ``(n,)``; may contain NaN/inf.
        degrees: degrees ``r`` to fit, integers in ``[0, 2]``.
        floor: level at or below which the state counts as zero (a noise floor); ``None`` means
            ``1e-300`` (the numerical floor).
        settle_eps: ``settling_time`` is the first ``t`` with ``|x| <= settle_eps |x|_ref``.

    Returns:
        A :class:`RateFit`.

    Raises:
        ValueError: if the shapes differ or are not 1-D, ``t`` is not finite and strictly
            increasing, or ``degrees``, ``floor`` or ``settle_eps`` are invalid.

    Example:
        >>> import numpy as np
        >>> t = np.linspace(0.0, 2.0, 300)
        >>> fit = fit_rate(t, comparison_solution(t, 1.0, 1, (1.0, 2.0)))
        >>> fit.kind, fit.degree, [round(a, 6) for a in fit.alpha]
        ('hyperexponential', 1, [1.0, 2.0])
    """
    tt, xx = _check_inputs(t, norm_x)
    degs = _check_degrees(degrees)
    if floor is None:
        floor_v = DEFAULT_FLOOR
    else:
        floor_v = float(floor)
        if not math.isfinite(floor_v) or floor_v < 0.0:
            raise ValueError(f"floor must be finite and >= 0, got {floor!r}")
    settle = float(settle_eps)
    if not math.isfinite(settle) or settle <= 0.0:
        raise ValueError(f"settle_eps must be finite and > 0, got {settle_eps!r}")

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
    idx = np.flatnonzero(positive[:end])
    if idx.size >= 2:
        logs = np.log(xx[idx])
        near = np.abs(logs - logs[-1]) <= PLATEAU_TOL
        run = idx.size if np.all(near) else int(np.argmin(near[::-1]))  # trailing run length
        decayed = logs[-1] < float(np.max(logs[: idx.size - run + 1])) - 1e3 * PLATEAU_TOL
        if run >= 2 and decayed:
            start = idx.size - run
            hit_time = float(tt[idx[start]])
            idx = idx[:start]

    nan = float("nan")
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
        )

    t0 = float(tt[0])
    span = float(tt[idx[-1]] - t0)
    if span <= 0.0:  # only possible if t0 is the sole distinct time, excluded by MIN_POINTS
        span = 1.0
    tau = (tt[idx] - t0) / span
    y = -np.log(xx[idx] / xx[ref_idx])
    atol = RMSE_ATOL * max(1.0, float(np.ptp(y)))
    sst = float(np.sum((y - y.mean()) ** 2))

    sub = _even_subset(tau.size, _FIT_POINTS)
    per_degree: dict[int, tuple[tuple[float, ...], float, float]] = {}
    fits: dict[int, _Fit] = {}
    for d in degs:
        params = _fit_nested(tau[sub], y[sub], d).params
        res = _nested_model(params, tau, d)[0] - y
        f = _Fit(params, float(np.sqrt(np.mean(res**2))))
        fits[d] = f
        a = np.exp(f.params[: d + 1])
        a[0] /= span
        per_degree[d] = (tuple(float(v) for v in a), float(f.params[d + 1]), f.rmse)
    best_rmse = min(f.rmse for f in fits.values())
    degree = next(d for d in degs if fits[d].rmse <= SELECT_FACTOR * best_rmse + atol)
    alpha, offset, rmse = per_degree[degree]
    resid = _nested_model(fits[degree].params, tau, degree)[0] - y
    r2 = 1.0 - float(resid @ resid) / sst if sst > 0.0 else nan

    ft_params = _fit_ft(tau[sub], y[sub]).params
    ft_res = _ft_model(ft_params, tau, float(tau[-1]))[0] - y
    ft = _Fit(ft_params, float(np.sqrt(np.mean(ft_res**2))))
    ft_T = t0 + span * (tau[-1] + math.exp(ft.params[0]))
    ft_p = math.exp(ft.params[1])
    is_ft = (
        hit_time is not None
        and SELECT_FACTOR * ft.rmse + atol < best_rmse
        and ft_T <= hit_time + 0.25 * (hit_time - t0)
    )
    if is_ft:
        kind = "finite_time"
    elif degree >= 1:
        kind = "hyperexponential"
    else:
        kind = "exponential"
    return RateFit(
        kind=kind,
        degree=degree,
        alpha=alpha,
        offset=offset,
        rmse=rmse,
        r2=r2,
        per_degree=per_degree,
        settling_time=settling_time,
        ft_T=float(ft_T),
        ft_p=float(ft_p),
        ft_rmse=ft.rmse,
        ft_offset=float(ft.params[2]),
        n_used=int(idx.size),
    )
