"""Simulating one run and what is measured on it: rate verdicts, collapse times, the floor,
per-interval rates."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax.core.ilf import Family, make_gains
from hyperjax.core.plant import closed_loop_matrix
from hyperjax.core.solvers import exact_log_v, make_solver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig
from hyperjax.studies.figures.config import Run, SolverChoice


def simulate_run(run: Run, controller: str, solver: SolverChoice, *, max_delay: float = 0.0):
    """Simulate one experiment for every seed; return (metrics, trace, eps).

    ``max_delay`` sizes the delay line (at least run.delay), so that runs of several delays share
    one compiled program.
    """
    steps = run.steps_of(run.horizon, "horizon")
    sample_steps = (
        run.steps_of(run.sampling_period, "sampling_period") if run.sampling_period else 1
    )
    hold = run.steps_of(run.noise_sample_time or run.dt, "noise_sample_time")
    delay = run.steps_of(run.delay, "delay") if run.delay > 0 else 0
    eps = (1e-3, 1e-6, 1e-9, 1e-12)
    cfg = RolloutConfig(
        n=len(run.x0),
        controller=controller,
        solver=make_solver(
            solver.kind, steps_per_update=solver.steps_per_update, recursion=solver.recursion
        ),
        dt=run.dt,
        steps=steps,
        integrator=run.integrator,
        max_delay_steps=max(delay, run.steps_of(max_delay, "delay") if max_delay > 0 else 0),
        noise=run.noise_power > 0,
        eps=eps,
        tail_steps=run.steps_of(run.tail_window, "tail_window"),
        trace_every=max(1, steps // run.trace_points),
    )
    gains = make_gains(PAPER_P, PAPER_K, run.mu)
    sc, _ = grid(
        x0=[run.x0],
        gains=gains,
        seeds=run.seeds,
        noise_power=[run.noise_power],
        noise_hold_steps=[hold],
        delay_steps=[delay],
        sample_steps=[sample_steps],
        v_min=[solver.v_min],
    )
    metrics, trace = simulate(cfg, sc)
    return metrics, trace, eps


def _norms(trace) -> np.ndarray:
    return np.linalg.norm(np.asarray(trace.x), axis=-1)


def _exact_log_v_along(family: Family, xs: np.ndarray, mu: float) -> np.ndarray:
    gains = make_gains(PAPER_P, PAPER_K, mu)
    f = jax.jit(jax.vmap(lambda x: exact_log_v(family, x, gains)))
    return np.asarray(f(jnp.asarray(xs.reshape(-1, xs.shape[-1])))).reshape(xs.shape[:-1])


# ----------------------------------------------------------------------------- measurements

#: |x| level of the "collapse" time (the other one is the first exact zero).
COLLAPSE_EPS = 1e-12
_LOG_E_MINUS_1 = math.log(math.e - 1.0)


def rate_verdict(kind: str, degree: int | None, *, diverged: bool = False) -> tuple[str, bool]:
    """Verdict on "converges hyperexponentially" from a rate fit's class (hyperjax.analysis.rates).

    Only ``'hyperexponential'`` holds. A ``'finite_time'`` decay reaches 0, so it satisfies
    every hyperexponential bound trivially, but it cannot show what the paper claims beyond
    finite time (a hyperexponential decay that is not finite-time): it does not count as holds.

    Args:
        kind: ``RateFit.kind`` (one of hyperjax.analysis.rates.OUTCOMES).
        degree: ``RateFit.degree`` (the nested-exponential degree, or None).
        diverged: whether the run diverged (then nothing holds).

    Returns:
        (sentence, holds): the verdict in words and whether the claim is reproduced.

    Example:
        >>> rate_verdict("finite_time", 2)[1]
        False
    """
    if diverged:
        return "not reproduced: the run diverged", False
    if kind == "hyperexponential":
        return f"holds: hyperexponential of degree {degree}, not finite-time", True
    if kind == "finite_time":
        return (
            "not shown: the decay is finite-time (it reaches 0), hyperexponential only "
            "trivially; the window cannot show a hyperexponential decay that is not "
            "finite-time",
            False,
        )
    if kind in ("exponential", "sub_exponential"):
        return f"fails: the decay is {kind.replace('_', '-')}, slower than hyperexponential", False
    if kind == "indeterminate":
        return "undecided: the window cannot tell the rate classes apart", False
    return f"not reproduced ({kind.replace('_', ' ')})", False


def collapse_times(
    t: np.ndarray, norm: np.ndarray, eps: float = COLLAPSE_EPS
) -> tuple[float, float]:
    """Return (first t with |x| <= eps, first t with |x| == 0 exactly); inf where never.

    Args:
        t: [m] sample times; norm: [m] |x| at those times.
    """
    t, norm = np.asarray(t, dtype=float), np.asarray(norm, dtype=float)
    below, zero = np.flatnonzero(norm <= eps), np.flatnonzero(norm == 0.0)
    return (
        float(t[below[0]]) if below.size else math.inf,
        float(t[zero[0]]) if zero.size else math.inf,
    )


def _loop_abscissa() -> float:
    """-max Re eig(A + BK) of the paper's K: decay rate of the loop at gain l = 1."""
    return float(-np.max(np.linalg.eigvals(closed_loop_matrix(PAPER_K)).real))


def level_of_v(controller: str, log_v: np.ndarray) -> np.ndarray:
    """Return the gain level l(V) [m] from ln V [m]: 1/V (FT) or rho(V) = ln(1 + (e-1)/V) (HE).

    For HE this is the inner branch (V <= 1); it is 1 at V = 1 like the outer one.
    """
    log_v = np.asarray(log_v, dtype=float)
    if controller == "finite_time":
        return np.exp(-log_v)
    return np.logaddexp(0.0, _LOG_E_MINUS_1 - log_v)


def floor_stats(t, log_v, v_min: float, controller: str, mu: float, tol: float = 1e-9) -> dict:
    """Return when Remark 1's V reached its floor Vmin, the gain left there, the time at it.

    At the floor V_i = Vmin, the feedback is the linear loop y' = l^mu (A + BK) y (y = D(l) x)
    with l = l(Vmin): the loop then decays exponentially at ``floor_rate``.

    Args:
        t: [m] sample times (evenly spaced); log_v: [m] held ln V_i at those times.
        v_min: the floor; controller: 'hyperexponential' or 'finite_time'; mu: the design's.
        tol: relative tolerance on ln Vmin of "at the floor".

    Returns:
        dict: t_floor (first sample at the floor, inf if never), floor_gain l(Vmin),
        floor_rate l(Vmin)^mu * (-max Re eig(A + BK)), floor_fraction (share of the samples
        at the floor: of the run, for evenly spaced samples).

    Example:
        >>> floor_stats([1.0, 2.0], [-1.0, math.log(1e-6)], 1e-6, "finite_time", 0.5)["t_floor"]
        2.0
    """
    t, log_v = np.asarray(t, dtype=float), np.asarray(log_v, dtype=float)
    level = math.log(v_min)
    at = log_v <= level + tol * abs(level)
    idx = np.flatnonzero(at)
    gain = float(level_of_v(controller, np.asarray(level)))
    return {
        "t_floor": float(t[idx[0]]) if idx.size else math.inf,
        "floor_gain": gain,
        "floor_rate": gain**mu * _loop_abscissa(),
        "floor_fraction": float(np.mean(at)),
    }


def interval_rates(t, norm, log_v, period: float, mu: float) -> pd.DataFrame:
    """Per sampling interval of V: V_i, the decay rate of |x| measured there and the loop's.

    Between samples the loop is linear, y' = l_i^mu (A + BK) y with l_i = 1/V_i (FT): |x|
    decays exponentially inside each interval, at a rate that grows from one interval to the
    next. The measured rate is -d ln|x|/dt over the interval's second half.

    Args:
        t: [m] times; norm: [m] |x|; log_v: [m] held ln V_i; period: sampling period; mu.

    Returns:
        one row per interval up to the first that holds an exact zero: t_i, ln_v_i,
        measured_rate, loop_rate (l_i^mu times the abscissa of A + BK), zero_at (first exact
        zero inside the interval, else nan).
    """
    t, norm, log_v = (np.asarray(a, dtype=float) for a in (t, norm, log_v))
    rows = []
    for k in range(int(math.floor(t[-1] / period + 1e-9))):
        t0, t1 = k * period, (k + 1) * period
        inside = (t > t0 + 1e-12) & (t <= t1 + 1e-12)
        if not inside.any():
            continue
        tt, nn, lv = t[inside], norm[inside], log_v[inside]
        half = tt >= t0 + period / 2
        good = half & (nn > 0) & np.isfinite(nn)
        rate = math.nan
        if good.sum() >= 2:
            a, b = np.flatnonzero(good)[[0, -1]]
            rate = float(-(math.log(nn[b]) - math.log(nn[a])) / (tt[b] - tt[a]))
        zeros = tt[nn == 0]
        lvi = float(lv[0])
        if rows and not np.isnan(rows[-1]["zero_at"]):
            break  # |x| is 0 from here on: nothing more to measure
        rows.append(
            {
                "t_i": t0,
                "ln_v_i": lvi,
                "measured_rate": rate,
                "loop_rate": math.exp(-mu * lvi) * _loop_abscissa()
                if np.isfinite(lvi)
                else math.nan,
                "zero_at": float(zeros[0]) if zeros.size else math.nan,
            }
        )
    return pd.DataFrame(rows)
