"""Checks of the theory along a measured trajectory: the exact integrator against a
continuous-V solution, Theorem 5's conditions and its guaranteed times."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax.core.controllers import feedback
from hyperjax.core.ilf import Family, make_gains, outer_region
from hyperjax.core.plant import weights
from hyperjax.core.solvers import make_solver
from hyperjax.design.certify import certify
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.studies.figures.measurements import _LOG_E_MINUS_1, level_of_v


def continuous_v_check(controller: str, mu: float, x0, t, x, times) -> pd.DataFrame:
    """Compare the exact integrator (V frozen over each step) with a continuous-V solution.

    The reference solves x' = Ax + B u(V(x), x) with V solved at every evaluation, by scipy's
    DOP853 (rtol 1e-12): a different integrator that does not freeze V.

    Args:
        controller, mu: the feedback; x0: [n] start; t: [m] trace times; x: [m, n] trace of
        the exact integrator; times: checkpoints (each must be a trace time).

    Returns:
        one row per checkpoint: t, |x| of each, relative difference |x - x_ref| / |x_ref|.
    """
    from scipy.integrate import solve_ivp  # only this check needs it

    family = Family(controller)
    gains = make_gains(PAPER_P, PAPER_K, mu)
    solver = make_solver("exact")

    @jax.jit
    def field(y):
        st = solver.warm_start(solver.init(y.dtype), family, y, gains)
        _, log_v, _ = solver.update(st, family, y, gains, 0.0)
        u = feedback(family, log_v, outer_region(family, y, gains), y, gains)
        return jnp.concatenate([y[1:], jnp.reshape(u, (1,))])

    times = [float(s) for s in times]
    sol = solve_ivp(
        lambda _, y: np.asarray(field(jnp.asarray(y))),
        (0.0, max(times)),
        np.asarray(x0, dtype=float),
        method="DOP853",
        rtol=1e-12,
        atol=1e-14,
        t_eval=times,
    )
    rows = []
    for k, when in enumerate(times):
        i = int(np.argmin(np.abs(t - when)))
        ref = sol.y[:, k]
        rows.append(
            {
                "t": when,
                "norm_exact_integrator": float(np.linalg.norm(x[i])),
                "norm_dop853": float(np.linalg.norm(ref)),
                "relative_difference": float(np.linalg.norm(x[i] - ref) / np.linalg.norm(ref)),
            }
        )
    return pd.DataFrame(rows)


def theorem5_conditions(mu: float) -> dict:
    """Theorem 5's scalar conditions for the paper's P, K at mu, evaluated on V in (0, 1].

    * alpha_1: the largest alpha_1 with rho^mu(V) >= ln((-ln V + ln(e-1))/ln(e-1)) + alpha_1
      for all V in (0, 1] (the proof needs one > 0);
    * the chain rho(V) >= (-ln V + 1)/(2.2 ln(e-1)) behind (strus), as its smallest ratio;
    * the LMI's gamma and lambda_min(HP + PH) (hyperjax.design.certify).

    Returns:
        dict alpha1, alpha1_at_log_v, chain_ratio_min, gamma, hp_min_eig, k_strus.
    """
    s = np.logspace(-8, 8, 160001)  # s = -ln V
    rho_v = np.logaddexp(0.0, _LOG_E_MINUS_1 + s)
    gap = rho_v**mu - np.log((s + _LOG_E_MINUS_1) / _LOG_E_MINUS_1)
    i = int(np.argmin(gap))
    cert = certify(PAPER_P, PAPER_K, mu)
    return {
        "alpha1": float(gap[i]),
        "alpha1_at_log_v": float(-s[i]),
        "chain_ratio_min": float(np.min(rho_v * 2.2 * _LOG_E_MINUS_1 / (s + 1.0))),
        "gamma": cert.hyperexponential_rate,
        "hp_min_eig": cert.HP_min_eig,
        "k_strus": math.sqrt(cert.P_min_eig) / 2.2,
    }


def guaranteed_time(log_v_from: float, log_v_to: float, gamma: float, mu: float) -> float:
    """Longest time Theorem 5's decrease inequality allows V to fall from one level to another.

    The proof gives d ln V/dt <= -gamma (1 + V/(e-1)) rho(V)^(1+mu) for V <= 1; the bound is
    the integral of the inverse of that rate over ln V. It is finite for ln V -> -inf, since
    rho^(1+mu) grows like |ln V|^(1+mu): the inequality itself guarantees finite time.

    Args:
        log_v_from: ln V at the start (<= 0); log_v_to: the level (< log_v_from, may be -inf).
    """
    from scipy.integrate import quad

    def inverse_rate(u):  # u = -ln V
        return 1.0 / (
            gamma
            * (1.0 + math.exp(-u) / (math.e - 1.0))
            * np.logaddexp(0.0, _LOG_E_MINUS_1 + u) ** (1.0 + mu)
        )

    value, _ = quad(inverse_rate, -log_v_from, -log_v_to, limit=200)
    return float(value)


def theorem5_along(t, x, log_v, mu: float) -> dict:
    """Check (normus), (strus) and the decrease bound of Theorem 5 along an exact-V trajectory.

    Args:
        t: [m] times; x: [m, n] states; log_v: [m] exact ln V of the HE ILF; mu.

    Returns:
        None if no state is inside x'Px < 1, else a dict: normus_lower_slack /
        normus_upper_slack / strus_slack (smallest ln-ratio over
        the states inside x'Px < 1 with x != 0; >= 0: holds), t_inside, levels (a DataFrame:
        ln V level, measured time to reach it, the guaranteed time), guaranteed_collapse (t at
        which the bound reaches V = 0).
    """
    cond = theorem5_conditions(mu)
    t, x, log_v = np.asarray(t, float), np.asarray(x, float), np.asarray(log_v, float)
    norm = np.linalg.norm(x, axis=1)
    inside = np.isfinite(log_v) & (log_v <= 0.0) & (norm > 0)
    lam = np.linalg.eigvalsh(PAPER_P)
    q1 = float(weights(x.shape[1], mu)[0])
    s = np.log(level_of_v("hyperexponential", log_v[inside]))  # ln rho(V)
    ln_x2 = 2.0 * np.log(norm[inside])
    lower = ln_x2 + math.log(lam[-1]) + np.maximum(2 * q1 * s, 2 * s)
    upper = -math.log(lam[0]) - np.minimum(2 * q1 * s, 2 * s) - ln_x2
    strus = (
        math.log(_LOG_E_MINUS_1)
        - np.log(1.0 - log_v[inside])
        - math.log(cond["k_strus"])
        - np.log(norm[inside])
    )
    if not inside.any():
        return None  # the run never enters x'Px < 1 (a short horizon)
    i0 = int(np.flatnonzero(inside)[0])
    t_in, lv_in = float(t[i0]), float(log_v[i0])
    levels = []
    for drop in (1.0, 10.0, 100.0, 1e3, 1e4, 1e5):
        target = lv_in - drop
        reach = np.flatnonzero(inside & (log_v <= target))
        levels.append(
            {
                "ln_v": target,
                "measured_time": float(t[reach[0]] - t_in) if reach.size else math.inf,
                "guaranteed_time": guaranteed_time(lv_in, target, cond["gamma"], mu),
            }
        )
    return {
        "normus_lower_slack": float(lower.min()),
        "normus_upper_slack": float(upper.min()),
        "strus_slack": float(strus.min()),
        "t_inside": t_in,
        "log_v_inside": lv_in,
        "levels": pd.DataFrame(levels),
        "guaranteed_collapse": t_in + guaranteed_time(lv_in, -math.inf, cond["gamma"], mu),
        **{f"cond_{k}": v for k, v in cond.items()},
    }
