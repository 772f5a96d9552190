"""The model families :func:`~hyperjax.analysis.rates.fit_rate` fits to ``y = -ln(|x| / |x|_ref)``.

Each family is a :class:`_Spec` (model with Jacobian, grid starts, bounds); :func:`_fit_spec`
fits one by grid starts and bounded Levenberg-Marquardt, :func:`_physical` turns its parameters
back into the units of ``t``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import leastsq

from hyperjax.analysis.rates.nested import _rho_levels

#: The exponential models with a rising rate ('exp_growth', 'exp_poly') describe a rate that
#: levels off inside the window: its distance from the asymptotic rate shrinks by at least this
#: factor across the window (``lam >= ln 10`` per window, ``s <= window / 9``). A rate that
#: keeps rising to the end of the window (hyperexponential, finite-time, ``e^{-t^2}``) is then
#: no exponential model's shape.
SATURATION = 10.0

_BIG = 1e8  # model values are clipped here during the fit so residuals stay finite
_GRID_POINTS = 400  # samples used in the grid stage of the fit
_LEVEL_MAX = 700.0  # largest rho_i(t_end) the grid tries (exp(700) is still finite)
_MAX_NFEV = 100  # function evaluations per least-squares start
_TOL = 1e-10  # least-squares tolerances (x, f and gradient)
_FIT_POINTS = 2000  # at most this many evenly spaced samples enter the least-squares stage
_N_STARTS = 3  # least-squares starts per model, the best grid points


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
