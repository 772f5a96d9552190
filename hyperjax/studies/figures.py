"""The paper's experiments (Figs. 1-8), measured, and a report on its claims.

``hyperjax figures configs/paper.yaml --out results/paper`` runs every experiment of the paper
with the settings in the config (the paper leaves several unstated; each choice is a config
key and is restated in the report), writes one PNG per figure, ``measurements.csv`` and
``REPORT.md``. The report states, for each figure, the paper's claim, what was measured and
whether the claim holds under each V solver. The verdicts are computed from the measurements.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Annotated, Literal

import jax
import jax.numpy as jnp
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator  # noqa: E402

from hyperjax.analysis.rates import confusion_matrix, fit_rate, rho  # noqa: E402
from hyperjax.core.controllers import CONTROLLERS, feedback  # noqa: E402
from hyperjax.core.ilf import Family, make_gains, outer_region  # noqa: E402
from hyperjax.core.plant import closed_loop_matrix, weights  # noqa: E402
from hyperjax.core.solvers import RECURSIONS, exact_log_v, make_solver  # noqa: E402
from hyperjax.design.certify import certify  # noqa: E402
from hyperjax.design.lyapunov import worst_margin  # noqa: E402
from hyperjax.design.presets import PAPER_K, PAPER_P  # noqa: E402
from hyperjax.engine.batch import grid, simulate  # noqa: E402
from hyperjax.engine.rollout import RolloutConfig  # noqa: E402
from hyperjax.errors import ConfigError  # noqa: E402
from hyperjax.studies.arguments import add_override_argument  # noqa: E402
from hyperjax.studies.config import (  # noqa: E402
    MAX_SEED,
    MAX_STEPS,
    _unique,
    command_line,
    is_close_multiple,
    read_config,
    steps_of,
    validate_model,
)
from hyperjax.studies.io import write_atomic  # noqa: E402
from hyperjax.studies.outputs import staged_output  # noqa: E402
from hyperjax.studies.report import markdown_table, subplots  # noqa: E402


class _Model(BaseModel):
    # strict as the sweep schema: `steps_per_update: true` or `dt: "0.01"` is refused
    model_config = ConfigDict(extra="forbid", strict=True)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
# a figure's trace is decimated to at most this many points; more only fills the PNG
MAX_TRACE_POINTS = 100_000


class SolverChoice(_Model):
    """One real-time V computation: exact, or Remark 1's bisection with floor and STEP budget."""

    kind: Literal["exact", "paper"] = "exact"
    v_min: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 1e-6
    steps_per_update: int = Field(1, ge=1, le=1000)
    recursion: Literal[RECURSIONS] = "combined"  # paper only: 'combined' ILF or as 'printed'

    @property
    def label(self) -> str:
        if self.kind == "exact":
            return "exact V"
        printed = ", as printed" if self.recursion == "printed" else ""
        return f"paper V (Vmin={self.v_min:g}, {self.steps_per_update} STEP/update{printed})"


class Run(_Model):
    """One simulated experiment (the paper's Example 1: n = 3)."""

    mu: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.2
    x0: Annotated[list[Finite], Field(min_length=3, max_length=3)] = [1.0, 0.0, 0.0]
    dt: Positive = 1e-3
    horizon: Positive = 10.0
    integrator: Literal["euler", "rk4", "exact"] = "exact"
    sampling_period: Positive | None = None  # None: V updated every step
    noise_power: NonNegative = 0.0
    noise_sample_time: Positive | None = None  # None: dt
    delay: NonNegative = 0.0
    seeds: Annotated[
        list[Annotated[int, Field(ge=0, le=MAX_SEED)]],
        Field(min_length=1, max_length=1000),
        AfterValidator(_unique),
    ] = [0]
    tail_window: Positive = 2.0
    trace_points: int = Field(1000, ge=10, le=MAX_TRACE_POINTS)

    @model_validator(mode="after")
    def _times(self):
        problems = []
        if self.horizon / self.dt > MAX_STEPS:
            problems.append(f"horizon / dt = {self.horizon / self.dt:.3g} steps is too many")
        for name in ("horizon", "tail_window", "sampling_period", "noise_sample_time", "delay"):
            value = getattr(self, name)
            if value and not is_close_multiple(value, self.dt):
                problems.append(f"{name} = {value!r} s is not a multiple of dt = {self.dt!r} s")
        for name in ("sampling_period", "noise_sample_time", "delay"):
            value = getattr(self, name)
            if value and value >= self.horizon:
                problems.append(
                    f"{name} = {value!r} s is not shorter than the horizon {self.horizon!r} s"
                )
        if self.tail_window > self.horizon * (1 + 1e-9):
            problems.append(
                f"tail_window = {self.tail_window!r} s is longer than the horizon "
                f"{self.horizon!r} s"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def steps_of(self, seconds: float, what: str) -> int:
        if not is_close_multiple(seconds, self.dt) or steps_of(seconds, self.dt) < 1:
            raise ConfigError(f"{what} = {seconds} must be a positive multiple of dt = {self.dt}")
        return steps_of(seconds, self.dt)


class Claims(_Model):
    """The study the paper does not have: HE/FT ratios as a perturbation grows.

    Every level runs from ``base.x0`` and again from ``inside_x0``, a state inside the
    ellipsoid x'Px < 1, where the HE and FT laws coincide with exact V (MATH.md point 1): a
    difference seen only from ``base.x0`` comes from the outer region x'Px >= 1.
    """

    base: Run
    inside_x0: Annotated[list[Finite], Field(min_length=1)] = [0.5, 0.0, 0.0]
    noise_power: Annotated[list[NonNegative], Field(max_length=100)] = [
        1e-7,
        1e-6,
        1e-5,
        1e-4,
    ]
    delay: Annotated[list[NonNegative], Field(max_length=100)] = [
        0.01,
        0.02,
        0.05,
        0.1,
    ]
    sampling_period: Annotated[list[Positive], Field(max_length=100)] = [
        0.01,
        0.05,
        0.1,
        0.5,
    ]

    @model_validator(mode="after")
    def _levels_inside_the_run(self):
        problems = []
        base = self.base
        for key in ("delay", "sampling_period"):
            for j, t in enumerate(getattr(self, key)):
                if not is_close_multiple(t, base.dt):
                    problems.append(f"{key}[{j}] = {t!r} s is not a multiple of base.dt")
                elif t >= base.horizon:
                    problems.append(
                        f"{key}[{j}] = {t!r} s is not shorter than base.horizon {base.horizon!r} s"
                    )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @model_validator(mode="after")
    def _inside(self):
        x = np.asarray(self.inside_x0, dtype=float)
        if x.shape != (len(self.base.x0),):
            raise ValueError(
                f"inside_x0 must have {len(self.base.x0)} entries like base.x0, got {x.size}"
            )
        form = float(x @ PAPER_P @ x)
        if not form < 1.0:
            raise ValueError(
                f"inside_x0 = {self.inside_x0} has x'Px = {form:.4g} >= 1 for the paper's P: "
                "choose a state inside the ellipsoid x'Px < 1 (e.g. scale it down)"
            )
        return self


class PaperConfig(_Model):
    """configs/paper.yaml: the settings of each figure (the paper's unstated choices included)."""

    name: str = "paper"
    solvers: Annotated[list[SolverChoice], Field(min_length=1, max_length=16)] = [
        SolverChoice(),
        SolverChoice(kind="paper"),
    ]
    fig1_horizon: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    example1: Run
    example2: Run
    fig6: Run
    fig7: Run
    fig8: Run
    claims: Claims


def load_paper_config(path: str | Path, overrides=()) -> PaperConfig:
    """Read and validate a figures config (``key=value`` overrides applied first); ConfigError
    with the key path and line on bad input."""
    data, lines = read_config(path, overrides)
    return validate_model(PaperConfig, data, source=str(path), lines=lines, kind="figures")


def _scaled(run: Run, scale: float) -> Run:
    """Shorter horizon (and fewer seeds) for quick runs; the tail window shrinks with it."""
    if scale >= 1.0:
        return run
    # never longer than the run itself (a short run is kept as it is)
    horizon = min(run.horizon, max(run.dt * 20, round(run.horizon * scale / run.dt) * run.dt))
    tail = min(run.tail_window, horizon / 4)
    tail = max(run.dt, round(tail / run.dt) * run.dt)
    period = run.sampling_period
    if period is not None and period > horizon / 4:
        period = max(run.dt, round(horizon / 8 / run.dt) * run.dt)
    return run.model_copy(
        update=dict(horizon=horizon, tail_window=tail, seeds=run.seeds[:2], sampling_period=period)
    )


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


def _legend_axes(ax, title, ylabel):
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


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


# ----------------------------------------------------------------------------- figures


def figure1(out: Path, horizon: float) -> dict:
    """Fig. 1: e^-rho_{i,alpha}(t), i = 0, 1, 2, alpha = (1, 1, 1), and (1 - 0.8 t)^1.25."""
    t = np.linspace(0.0, horizon, 400)
    fig, ax = subplots(figsize=(5, 3.2), layout="constrained")
    fits = {}
    for r, name in ((0, "ES, r = 0"), (1, "HES, r = 1"), (2, "HES, r = 2")):
        y = np.exp(-rho(t, r, (1.0, 1.0, 1.0)))
        ax.semilogy(t, np.maximum(y, 1e-300), label=f"e^(-rho_{r}) ({name})")
        fits[r] = fit_rate(t, y, floor=1e-300)
    ft = np.where(t < 1.25, np.clip(1 - 0.8 * t, 0, None) ** 1.25, 0.0)
    ax.semilogy(t[ft > 0], ft[ft > 0], "k--", label="(1 - 0.8t)^1.25 (FTS)")
    ax.set_ylim(1e-12, 2)
    _legend_axes(ax, "Fig. 1: rates of convergence", "bound")
    fig.savefig(out / "fig1_rates.png", dpi=110)
    ft_fit = fit_rate(t, np.where(ft > 0, ft, 0.0), floor=1e-300)
    return {
        "fig1_fit_degrees": {r: (f.kind, f.degree) for r, f in fits.items()},
        "fig1_ft_kind": ft_fit.kind,
    }


def _full_trace(run: Run) -> Run:
    """The run with one trace sample per step (collapse times to the step)."""
    return run.model_copy(update={"trace_points": run.steps_of(run.horizon, "horizon")})


def example_figures(
    out: Path, run: Run, controller: str, tag: str, title: str
) -> tuple[dict, dict]:
    """Figs. 2-3 (FT, V sampled) or 4-5 (HE): states, |x| and V(t) on log scales; rates.

    With V updated every step the other controller is run from the same x0 with exact V too,
    for its collapse times. Returns (measurements, data): data holds the full trace (t [m],
    x [m, n], exact ln V [m]) for the checks that follow.
    """
    family = Family(controller)
    full = _full_trace(run)
    metrics, trace, eps = simulate_run(full, controller, SolverChoice())
    t = np.asarray(trace.t[0])
    x = np.asarray(trace.x[0])
    norm = _norms(trace)[0]
    held = np.asarray(trace.log_v[0])
    along = _exact_log_v_along(family, x, run.mu)
    hit, zero = collapse_times(t, norm)
    result = {
        f"{tag}_time_to_1e-12": hit,
        f"{tag}_time_to_0": zero,
        f"{tag}_diverged": bool(metrics.diverged[0]),
    }
    other = "finite_time" if controller == "hyperexponential" else "hyperexponential"
    companion = None
    if not run.sampling_period:
        _, trace_o, _ = simulate_run(full, other, SolverChoice())
        companion = (np.asarray(trace_o.t[0]), _norms(trace_o)[0])
        result[f"{tag}_other_time_to_1e-12"], result[f"{tag}_other_time_to_0"] = collapse_times(
            *companion
        )

    fig, (ax1, ax2, ax3) = subplots(1, 3, figsize=(13, 3.6), layout="constrained")
    for i in range(x.shape[1]):
        ax1.plot(t, x[:, i], label=f"x{i + 1}")
    _legend_axes(ax1, f"{title}: states", "x")
    short = {name: law.short for name, law in CONTROLLERS.items()}
    pos = norm > 0
    ax2.semilogy(
        t[pos],
        norm[pos],
        color=CONTROLLERS[controller].color,
        label=f"{short[controller]}, exact V" + (" sampled" if run.sampling_period else ""),
    )
    if companion is not None:
        tc, nc = companion
        ax2.semilogy(
            tc[nc > 0], nc[nc > 0], color="tab:blue", ls="--", label=f"{short[other]}, exact V"
        )
    for when, style, what in ((hit, ":", "|x| <= 1e-12"), (zero, "-.", "|x| = 0")):
        if np.isfinite(when):
            ax2.axvline(
                when,
                color="k",
                ls=style,
                lw=0.8,
                label=f"{short[controller]}: {what} at {when:.4g} s",
            )
    _legend_axes(ax2, f"{title}: |x| (drawn until it is exactly 0)", "|x|")
    finite = np.isfinite(along)
    if run.sampling_period:
        ax3.plot(t[finite], along[finite] / math.log(10), label="log10 V(x(t))")
        ok = np.isfinite(held)
        ax3.step(t[ok], held[ok] / math.log(10), where="post", label="log10 V_i (sampled)")
        _legend_axes(ax3, f"{title}: Lyapunov function", "log10 V")
    else:
        small = finite & (along < 0)
        ax3.semilogy(t[small], -along[small] / math.log(10), label="-log10 V(x(t)) (V < 1)")
        _legend_axes(ax3, f"{title}: Lyapunov function (log scale)", "-log10 V")
    fig.savefig(out / f"{tag}.png", dpi=110)

    fit = fit_rate(t, norm, floor=1e-300)
    result[f"{tag}_fit"] = fit.summary()
    result[f"{tag}_kind"] = fit.kind
    result[f"{tag}_degree"] = fit.degree
    result[f"{tag}_min_log10_v"] = float(np.nanmin(np.where(finite, along, np.nan))) / math.log(10)
    if run.sampling_period:
        samples = held[np.isfinite(held)]
        changes = np.diff(samples)
        result[f"{tag}_v_decreases_at_every_sample"] = bool(np.all(changes[changes != 0] < 0))
        rates = interval_rates(t, norm, held, run.sampling_period, run.mu)
        result[f"{tag}_intervals"] = rates
        result[f"{tag}_smallest_positive_norm"] = float(norm[pos].min()) if pos.any() else math.nan
        # the window before the interval in which |x| underflows: no zero event in it
        before = t <= (
            math.floor(zero / run.sampling_period) * run.sampling_period
            if np.isfinite(zero)
            else t[-1]
        )
        pre = fit_rate(t[before], norm[before], floor=1e-300)
        result[f"{tag}_pre_fit"] = pre.summary()
        result[f"{tag}_pre_kind"], result[f"{tag}_pre_degree"] = pre.kind, pre.degree
        result[f"{tag}_pre_end"] = float(t[before][-1])
    cert = certify(PAPER_P, PAPER_K, run.mu)
    gains = make_gains(PAPER_P, PAPER_K, run.mu)
    nonzero = x[np.linalg.norm(x, axis=1) > 0]
    if family == Family.HYPEREXPONENTIAL:
        margin, _ = worst_margin(
            family, nonzero, gains, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
        )
    else:
        margin, _ = worst_margin(family, nonzero, gains, rate=cert.finite_time_rate)
    result[f"{tag}_worst_lyapunov_margin"] = margin
    return result, {"t": t, "x": x, "log_v": along, "dt": run.dt}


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


def compare_figure(
    out: Path, run: Run, tag: str, title: str, solvers: list[SolverChoice], *, phases: bool = False
) -> pd.DataFrame:
    """Figs. 6-8: |x| for HE (red) and FT (blue) per V solver; per-seed metrics as rows.

    Rows of paper-solver runs carry the floor statistics (:func:`floor_stats`); with
    ``phases`` each run's |x| is also fitted before and after its floor time.
    """
    fig, axes = subplots(
        1, len(solvers), figsize=(4.6 * len(solvers), 3.4), squeeze=False, layout="constrained"
    )
    rows = []
    for ax, solver in zip(axes[0], solvers, strict=True):
        smallest = math.inf
        for controller, color in (("hyperexponential", "tab:red"), ("finite_time", "tab:blue")):
            metrics, trace, eps = simulate_run(run, controller, solver)
            t = np.asarray(trace.t[0])
            norms = _norms(trace)
            for s, seed in enumerate(run.seeds):
                pos = norms[s] > 0
                smallest = min(smallest, float(norms[s][pos].min()) if pos.any() else smallest)
                ax.semilogy(
                    t[pos],
                    norms[s][pos],
                    color=color,
                    alpha=0.8 if s == 0 else 0.3,
                    lw=1.0,
                    label=CONTROLLERS[controller].short if s == 0 else None,
                )
                fit = fit_rate(t, norms[s], floor=max(1e-300, 10 * float(metrics.tail_max_norm[s])))
                row = {
                    "figure": tag,
                    "solver": solver.label,
                    "controller": controller,
                    "seed": seed,
                    "tail_max_norm": float(metrics.tail_max_norm[s]),
                    "tail_rms_norm": float(metrics.tail_rms_norm[s]),
                    "final_norm": float(metrics.final_norm[s]),
                    "time_to_1e-3": float(metrics.first_hit_time[s, 0]),
                    "time_to_1e-6": float(metrics.first_hit_time[s, 1]),
                    "max_abs_u": float(metrics.max_abs_u[s]),
                    "total_variation_u": float(metrics.total_variation_u[s]),
                    "diverged": bool(metrics.diverged[s]),
                    "rate_fit": fit.summary(),
                }
                nan = {
                    "t_floor": math.nan,
                    "floor_gain": math.nan,
                    "floor_rate": math.nan,
                    "floor_fraction": math.nan,
                }
                fl = (
                    floor_stats(t, np.asarray(trace.log_v[s]), solver.v_min, controller, run.mu)
                    if solver.kind == "paper"
                    else nan
                )
                row.update(fl)
                if phases:
                    row["fit_before_floor"] = row["fit_after_floor"] = ""
                    if np.isfinite(fl["t_floor"]):
                        before, after = t <= fl["t_floor"], t >= fl["t_floor"]
                        row["fit_before_floor"] = fit_rate(t[before], norms[s][before]).summary()
                        row["fit_after_floor"] = fit_rate(t[after], norms[s][after]).summary()
                rows.append(row)
        # the lowest |x| drawn sets the range: no empty decades below it
        ax.set_ylim(max(1e-16, smallest / 3) if np.isfinite(smallest) else 1e-16, 10)
        _legend_axes(ax, f"{title}\n{solver.label}", "|x|")
    fig.savefig(out / f"{tag}.png", dpi=110)
    return pd.DataFrame(rows)


def he_over_ft(he, ft) -> np.ndarray:
    """HE/FT ratios; both exactly zero (both converged to 0 in float64) counts as a tie (1)."""
    he, ft = np.asarray(he, dtype=float), np.asarray(ft, dtype=float)
    both_zero = (he == 0) & (ft == 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(both_zero, 1.0, he / ft)


def ratio_table(df: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Per solver: median and spread over seeds of HE/FT ratios of a metric (paired by seed)."""
    out = []
    for solver, part in df.groupby("solver", sort=False):
        he = part[part.controller == "hyperexponential"].set_index("seed")[metric]
        ft = part[part.controller == "finite_time"].set_index("seed")[metric]
        r = he_over_ft(he.to_numpy(), ft.loc[he.index].to_numpy())
        out.append(
            {
                "solver": solver,
                "metric": metric,
                "he_median": he.median(),
                "ft_median": ft.median(),
                "ratio_median": float(np.median(r)),
                "ratio_min": float(np.min(r)),
                "ratio_max": float(np.max(r)),
                "seeds": len(r),
            }
        )
    return pd.DataFrame(out)


def floor_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per paper solver and controller: medians over seeds of the floor statistics."""
    paper = df[df["t_floor"].notna() | df["floor_gain"].notna()]
    if paper.empty:
        return pd.DataFrame()
    cols = ["t_floor", "floor_gain", "floor_rate", "floor_fraction"]
    return paper.groupby(["solver", "controller"], sort=False)[cols].median().reset_index()


# HE/FT ratios within 1% of 1 are ties: with exact V the two feedbacks coincide inside the
# ellipsoid, and last-bit differences must not read as a verdict either way
TIE = 0.01


def verdict(ratios: pd.Series) -> str:
    """Verdict on "HE degrades less than FT" from per-run HE/FT ratios of a metric.

    With one run (a deterministic experiment) the words say "in the run", not "every seed".
    """
    r = np.asarray(ratios, dtype=float)
    every = "in the single (deterministic) run" if r.size == 1 else "for every seed"
    if np.all(np.abs(r - 1) <= TIE):
        return f"no difference (HE/FT within {TIE:.0%} of 1 {every})"
    if np.all(r < 1 - TIE):
        return f"holds (HE smaller {every})"
    if np.median(r) < 1 - TIE:
        return "holds on the median only"
    if np.all(r > 1 + TIE):
        return f"fails (FT smaller {every})"
    if np.median(r) > 1 + TIE:
        return "fails (FT smaller on the median)"
    return f"undecided (median HE/FT within {TIE:.0%} of 1)"


def claims_study(run: Run, claims: Claims, solvers: list[SolverChoice]) -> pd.DataFrame:
    """HE/FT tail-RMS ratios across noise power, delay and sampling period, per V solver.

    Each level runs from ``run.x0`` (start 'outside' or 'inside' as x0'Px0 >= 1 or < 1) and from
    ``claims.inside_x0``.
    """
    rows = []
    axes = {
        "noise_power": claims.noise_power,
        "delay": claims.delay,
        "sampling_period": claims.sampling_period,
    }
    for x0 in (run.x0, claims.inside_x0):
        form = float(np.asarray(x0) @ PAPER_P @ np.asarray(x0))
        start = f"{'outside' if form >= 1 else 'inside'} (x0 = {tuple(x0)}, x0'Px0 = {form:.3g})"
        for axis, levels in axes.items():
            for level in levels:
                trial = run.model_copy(update={axis: level, "x0": list(x0)})
                for solver in solvers:
                    res = {}
                    for controller in ("hyperexponential", "finite_time"):
                        longest = max(claims.delay) if axis == "delay" else 0.0
                        metrics, _, _ = simulate_run(trial, controller, solver, max_delay=longest)
                        res[controller] = metrics
                    he, ft = res["hyperexponential"], res["finite_time"]
                    ratio = he_over_ft(he.tail_rms_norm, ft.tail_rms_norm)
                    rows.append(
                        {
                            "start": start,
                            "axis": axis,
                            "level": level,
                            "solver": solver.label,
                            "he_tail_rms_median": float(np.median(he.tail_rms_norm)),
                            "ft_tail_rms_median": float(np.median(ft.tail_rms_norm)),
                            "ratio_median": float(np.median(ratio)),
                            "ratio_min": float(ratio.min()),
                            "ratio_max": float(ratio.max()),
                            "he_diverged": int(np.sum(he.diverged)),
                            "ft_diverged": int(np.sum(ft.diverged)),
                            "seeds": len(ratio),
                        }
                    )
    return pd.DataFrame(rows)


def _side(row) -> str:
    """'HE' / 'FT' / 'tie' of a claims row (every seed beyond the tie band, else 'mixed')."""
    if row.ratio_max < 1 - TIE:
        return "HE"
    if row.ratio_min > 1 + TIE:
        return "FT"
    if row.ratio_min >= 1 - TIE and row.ratio_max <= 1 + TIE:
        return "tie"
    return "mixed"


def outer_region_rows(claims: pd.DataFrame) -> pd.DataFrame:
    """Rows where the side that wins from the outside start differs from the inside start's."""
    starts = list(dict.fromkeys(claims["start"]))
    outside = [s for s in starts if s.startswith("outside")]
    inside = [s for s in starts if s.startswith("inside")]
    if not outside or not inside:
        return pd.DataFrame()
    key = ["axis", "level", "solver"]
    a = claims[claims.start == outside[0]].set_index(key)
    b = claims[claims.start == inside[0]].set_index(key)
    sa = a.apply(_side, axis=1)
    sb = b.apply(_side, axis=1).reindex(sa.index)
    diff = sa != sb
    return pd.DataFrame(
        {
            "outside": sa[diff],
            "outside_ratio": a.ratio_median[diff],
            "inside": sb[diff],
            "inside_ratio": b.ratio_median.reindex(sa.index)[diff],
        }
    ).reset_index()


def _when(t: float) -> str:
    return f"at t = {t:.4g} s" if np.isfinite(t) else "not within the horizon"


def frame_markdown(df: pd.DataFrame, floatfmt: str = ".3g") -> str:
    """Return a DataFrame as a Markdown table (floats formatted with ``floatfmt``)."""
    rows = [
        [format(v, floatfmt) if isinstance(v, float) else str(v) for v in row]
        for row in df.itertuples(index=False)
    ]
    return markdown_table(list(map(str, df.columns)), rows)


def _figure_head(tag: str, title: str, run: Run, claim: str) -> list[str]:
    """Report lines shared by every figure section: heading, settings, image, the claim."""
    return [
        f"## {title}",
        "",
        f"Settings: {_run_line(run)}.",
        "",
        f"![{tag}]({tag}.png)",
        "",
        f"Paper: {claim}",
        "",
    ]


def _run_line(run: Run) -> str:
    parts = [
        f"mu = {run.mu}",
        f"x0 = {tuple(run.x0)}",
        f"dt = {run.dt}",
        f"horizon {run.horizon} s",
        f"integrator {run.integrator}",
    ]
    if run.sampling_period:
        parts.append(f"V sampled every {run.sampling_period} s (x continuous)")
    if run.noise_power:
        parts.append(
            f"noise power {run.noise_power:g}, sample time {run.noise_sample_time or run.dt} s,"
            f" seeds {run.seeds}"
        )
    if run.delay:
        parts.append(f"delay {run.delay} s (zero control before it elapses)")
    parts.append(f"tail window {run.tail_window} s")
    return "; ".join(parts)


def _interval_sentence(iv: pd.DataFrame, dt: float, smallest: float) -> str:
    """What the per-interval rates of Figs. 2-3 show, in measured numbers."""
    finite = np.isfinite(iv.measured_rate.to_numpy())
    r = iv.measured_rate.to_numpy()[finite]
    t = iv.t_i.to_numpy()[finite]
    if r.size < 2:
        return "Too few intervals with a measurable rate to compare them."
    grows = bool(np.all(np.diff(r[r.size // 2 :]) > 0))
    # every fall between neighbouring intervals is named: "grow" must not hide one
    falls = np.flatnonzero(np.diff(r) <= 0)
    if falls.size == 0:
        trend = "they grow at every sample"
    else:
        named = ", ".join(
            f"{r[i]:.3g} -> {r[i + 1]:.3g} from t = {t[i]:g} to {t[i + 1]:g} s" for i in falls[:3]
        )
        more = f" and {falls.size - 3} more" if falls.size > 3 else ""
        since = int(falls[-1]) + 1
        trend = f"they do not grow at every sample (they fall {named}{more})"
        if since < r.size - 1:
            trend += f"; they grow at every sample from t = {t[since]:g} s on"
    text = f"Measured rates from {r[0]:.3g} to {r[-1]:.3g} per s; {trend}" + (
        " (over the second half of the intervals faster than any fixed exponential, never "
        "0 in exact arithmetic: the hyperexponential, not finite-time, decay of "
        "Proposition 1)."
        if grows
        else "."
    )
    zero = iv[iv.zero_at.notna()]
    if len(zero):
        row = zero.iloc[0]
        decades = row.loop_rate * dt / math.log(10)
        text += (
            f" |x| is exactly 0 from t = {row.zero_at:.4g} s, inside the interval from "
            f"{row.t_i:g} s whose held gain gives the linear loop the rate {row.loop_rate:.3g} "
            f"per s: over one step of {dt:g} s a factor 10^{-decades:.3g}"
            + (
                f", which takes |x| = {smallest:.3g} below the smallest float64 (4.9e-324): "
                "the exponential underflows to 0; it is not a finite-time settling."
                if math.log10(smallest) - decades < -323.3
                else "; the step maps x to 0 although the factor is representable: "
                "look at the integrator before reading this zero as finite time."
            )
        )
    return text


def _theorem5_lines(m: dict) -> list[str]:
    """The Theorem 5 section: its conditions for the shipped designs, and the measured decay."""
    L = [
        "## Theorem 5: its conditions, evaluated",
        "",
        "For the paper's P, K at each mu the figures use (the shipped designs): the LMI rate "
        "gamma and lambda_min(HP + PH) (hyperjax.design.certify); the largest alpha_1 with "
        "rho^mu(V) >= ln((-ln V + ln(e-1))/ln(e-1)) + alpha_1 on V in (0, 1] (the proof needs "
        "alpha_1 > 0 for its rate alpha = (gamma, alpha_1, ln(e-1))); the smallest ratio of "
        "rho(V) to (-ln V + 1)/(2.2 ln(e-1)) (>= 1: the chain behind (strus) holds); k = "
        "sqrt(lambda_min(P))/2.2 of (strus).",
        "",
    ]
    rows = []
    for mu in (0.5, 0.2):
        c = m[f"theorem5_mu{mu}"]
        rows.append(
            [
                f"{mu:g}",
                f"{c['gamma']:.4g}",
                f"{c['hp_min_eig']:.4g}",
                f"{c['alpha1']:.3g} (at ln V = {c['alpha1_at_log_v']:.3g})",
                f"{c['chain_ratio_min']:.4g}",
                f"{c['k_strus']:.4g}",
            ]
        )
    L += [
        markdown_table(
            ["mu", "gamma", "lambda_min(HP+PH)", "largest alpha_1", "rho chain ratio", "k"], rows
        ),
        "",
    ]
    for mu in (0.5, 0.2):
        a1 = m[f"theorem5_mu{mu}"]["alpha1"]
        L.append(
            f"- mu = {mu:g}: "
            + (
                f"alpha_1 = {a1:.3g} > 0 exists (barely): the rate (gamma, alpha_1, ln(e-1)) is "
                "available."
                if a1 > 0
                else f"no alpha_1 > 0 exists (the best is {a1:.3g}): the step of the proof that "
                "turns the decrease inequality into the nested-exponential rate alpha does not "
                "hold for this mu; the decrease inequality itself is checked below."
            )
        )
    t5 = m["theorem5_along"]
    if t5 is None:
        return [*L, "", "The Figs. 4-5 run never enters x'Px < 1: no trajectory check.", ""]
    L += [
        "",
        f"Along the exact-V trajectory of Figs. 4-5 (mu = 0.2), at the states inside x'Px < 1 "
        f"(from t = {t5['t_inside']:.4g} s, ln V = {t5['log_v_inside']:.3g}): smallest ln-slack "
        f"of (normus) {t5['normus_lower_slack']:.3g} (lower bound) and "
        f"{t5['normus_upper_slack']:.3g} (upper bound), of (strus) {t5['strus_slack']:.3g} "
        "(>= 0: holds). The proof's decrease inequality d ln V/dt <= -gamma (1 + V/(e-1)) "
        "rho(V)^(1+mu) bounds the time to reach each level of ln V; the bound stays finite "
        "as ln V -> -inf, so the inequality itself guarantees convergence in finite time, "
        f"by t = {t5['guaranteed_collapse']:.4g} s (measured: |x| = 0 exactly at "
        f"{m['fig4_5_time_to_0']:.4g} s):",
        "",
        frame_markdown(t5["levels"]),
        "",
        "Measured times at or below the guaranteed ones: "
        f"{bool(np.all(t5['levels'].measured_time <= t5['levels'].guaranteed_time))}. The "
        "relative decrease margin along the same trajectory is in the Figs. 4-5 section.",
        "",
    ]
    return L


def _classifier_lines() -> list[str]:
    """The rate classifier's confusion matrix on its labelled calibration set, as Markdown."""
    cm = confusion_matrix()
    cases = int(cm.to_numpy().sum())
    undecided = int(cm["indeterminate"].sum()) if "indeterminate" in cm else 0
    right = sum(int(cm.loc[t, t]) for t in cm.index if t in cm.columns)
    wrong = cases - right - undecided  # any other answer, not_decaying included
    rows = [[t, *(str(int(v)) for v in cm.loc[t])] for t in cm.index]
    return [
        "The classifier was calibrated on a labelled set of closed forms with noise "
        "(hyperjax.analysis.rates.calibration_set: exponentials of linear systems with "
        "real, repeated "
        "and complex poles, nested exponentials of degrees 1 and 2, (T - t)^p, (1 + t)^-p, "
        "truncated windows, and accelerating rates that must not be called exponential: "
        "e^(-t^2), (T - t)^p and nested exponentials cut early, alone and after the transient "
        "growth of a non-normal linear system, the shape of the exact-V runs below). On its "
        f"{cases} curves it gives {wrong} wrong definite labels and "
        f"answers 'indeterminate' {undecided} times (rows: true class, columns: answer):",
        "",
        markdown_table(["true \\ answer", *cm.columns], rows),
        "",
    ]


def write_report(
    out: Path,
    cfg: PaperConfig,
    m: dict,
    comp: pd.DataFrame,
    claims: pd.DataFrame,
    *,
    command: str = "hyperjax figures configs/paper.yaml --out results/paper",
    scale: float = 1.0,
) -> None:
    """REPORT.md: per figure, the claim, the measured numbers, the verdict.

    ``command`` is the command line that made the run; with ``scale`` < 1 the report says at
    its top and at every verdict that the horizons were shortened (a verdict may differ there).
    """
    cert5, cert2 = certify(PAPER_P, PAPER_K, 0.5), certify(PAPER_P, PAPER_K, 0.2)
    icheck = m["integrator_check"]
    # every verdict of a shortened run says so where it is read
    reduced = f" (at reduced scale --scale {scale:g}, not the full runs)" if scale < 1 else ""
    L = [
        f"# {cfg.name}: the paper's experiments, measured",
        "",
        *_reduced_scale_lines(scale),
        f"Generated by `{command}`; every number "
        "below comes from that run. P and K are the paper's (Example 1). Their independent "
        "certificate "
        f"(hyperjax.design.certify): finite-time rate a = {cert5.finite_time_rate:.4g}; "
        "hyperexponential "
        f"rate gamma = {cert5.hyperexponential_rate:.4g} (mu = 0.5) and "
        f"{cert2.hyperexponential_rate:.4g} (mu = 0.2). All experiments use the exact "
        "integrator: the closed form of the linear loop frozen over each step (V, and so the "
        "gain, held for the step of dt), or of the held input under delay. Freezing V is an "
        "error of its own; against a continuous-V solution (scipy DOP853, rtol 1e-12, V solved "
        "at every evaluation) from the Figs. 4-5 start (HE, exact V, dt = "
        f"{m['fig4_5_dt']:g}) the relative difference of x is "
        + ", ".join(f"{r.relative_difference:.2g} at t = {r.t:g} s" for r in icheck.itertuples())
        + ".",
        "",
        "The paper-V rows use Remark 1's bisection with the recursion "
        + ", ".join(
            sorted({f"'{s.recursion}'" for s in cfg.solvers if s.kind == "paper"}) or ["(none)"]
        )
        + " ('combined': each comparison evaluates the family's combined ILF, Q1 for V <= 1 and "
        "Q2 for V > 1; 'printed': x' D(rho(V)) P D(rho(V)) x for every V, as printed; the two "
        "differ only for HE and only while the bracket lies above V = 1, as it does from the "
        "start x0 = (1, 0, 0) outside x'Px < 1 of Fig. 6 and of the claims study).",
        "",
        "Verdicts on a rate (Figs. 2-5) come from hyperjax.analysis.rates.fit_rate's class "
        "of |x(t)|: "
        "only 'hyperexponential' counts as the claim reproduced. 'finite_time' does not: a "
        "decay that reaches 0 satisfies every hyperexponential bound trivially but cannot show "
        "the paper's point, a hyperexponential decay that is not finite-time.",
        "",
        *_classifier_lines(),
        "## Fig. 1: rates of convergence",
        "",
        "![fig1](fig1_rates.png)",
        "",
        "The rate estimator (hyperjax.analysis.rates.fit_rate) applied to the plotted "
        "curves returns "
        + ", ".join(f"r = {r}: {k} degree {d}" for r, (k, d) in m["fig1_fit_degrees"].items())
        + f", and '{m['fig1_ft_kind']}' for (1 - 0.8t)^1.25.",
        "",
    ]
    # ---- Figs. 2-3
    tag, run = "fig2_3", cfg.example1
    L += _figure_head(
        tag,
        "Figs. 2-3: Example 1, FT control, V sampled",
        run,
        "sampled-time FT control (contrmimo) converges hyperexponentially (Proposition 1).",
    )
    iv = m[f"{tag}_intervals"]
    L += [
        f"Measured over the whole horizon: |x(t)| fitted as {m[f'{tag}_fit']}; |x| <= 1e-12 "
        f"{_when(m[f'{tag}_time_to_1e-12'])}, |x| = 0 exactly {_when(m[f'{tag}_time_to_0'])} "
        f"(smallest positive |x| before it {m[f'{tag}_smallest_positive_norm']:.3g}); worst "
        "relative Lyapunov decrease margin along the trajectory "
        f"{m[f'{tag}_worst_lyapunov_margin']:.3g} (>= 0: the decrease inequality holds at every "
        f"simulated state). V_i decreases at every sample: "
        f"{m[f'{tag}_v_decreases_at_every_sample']}.",
        "",
        "Between two samples V_i is held, the loop is linear (y' = l_i^mu (A + BK) y, y = "
        "D(l_i) x, l_i = 1/V_i) and |x| decays exponentially: x(t) is never 0 in exact "
        "arithmetic. Per interval, the held ln V_i, the decay rate of |x| measured over the "
        "interval's second half and the linear loop's rate l_i^mu * (-max Re eig(A + BK)):",
        "",
        frame_markdown(iv),
        "",
        _interval_sentence(iv, run.dt, m[f"{tag}_smallest_positive_norm"]),
        "",
        f"Fitted before that interval (t <= {m[f'{tag}_pre_end']:.4g} s, no zero in the window):"
        f" {m[f'{tag}_pre_fit']}.",
        "",
    ]
    text, _ = rate_verdict(
        m[f"{tag}_pre_kind"], m[f"{tag}_pre_degree"], diverged=m[f"{tag}_diverged"]
    )
    text_all, _ = rate_verdict(m[f"{tag}_kind"], m[f"{tag}_degree"], diverged=m[f"{tag}_diverged"])
    L += [
        f"Verdict{reduced} (window before the underflow): {text} "
        f"(fitted kind '{m[f'{tag}_pre_kind']}'). "
        f"Whole horizon: {text_all} (fitted kind '{m[f'{tag}_kind']}'; the zero there is the "
        "underflow).",
        "",
    ]
    # ---- Figs. 4-5
    tag, run = "fig4_5", cfg.example2
    L += _figure_head(
        tag,
        "Figs. 4-5: Example 2, HE control",
        run,
        "the HE control (hypcon) is hyperexponentially stable of degree 1 (Theorem 5).",
    )
    text, _ = rate_verdict(m[f"{tag}_kind"], m[f"{tag}_degree"], diverged=m[f"{tag}_diverged"])
    L += [
        f"Measured: |x(t)| fitted as {m[f'{tag}_fit']}; smallest log10 V = "
        f"{m[f'{tag}_min_log10_v']:.4g}; worst relative Lyapunov decrease margin along the "
        f"trajectory {m[f'{tag}_worst_lyapunov_margin']:.3g} (>= 0: the decrease inequality "
        "holds at every simulated state).",
        "",
        (
            "With V computed exactly the HE law converges in finite time"
            if np.isfinite(m[f"{tag}_time_to_0"])
            else "With V computed exactly the HE law does not reach 0 within the horizon"
        )
        + "; inside x'Px < 1 it is the FT law (MATH.md point 1). Collapse times from x0, "
        f"same settings, exact V: HE reaches |x| <= 1e-12 {_when(m[f'{tag}_time_to_1e-12'])} "
        f"and |x| = 0 exactly {_when(m[f'{tag}_time_to_0'])}; FT "
        f"{_when(m[f'{tag}_other_time_to_1e-12'])} and {_when(m[f'{tag}_other_time_to_0'])}.",
        "",
        f"Verdict{reduced}: {text} (fitted kind '{m[f'{tag}_kind']}'). The HE law with exact V is "
        "hyperexponential only in the trivial sense of a finite-time law; a hyperexponential "
        "decay that is not finite-time appears with V sampled (Figs. 2-3); the paper solver's "
        "runs are classified in Fig. 6, before and after their floor time.",
        "",
    ]
    # ---- Figs. 6-8
    for tag, run, title, metric, claim in (
        (
            "fig6",
            cfg.fig6,
            "Fig. 6: HE vs FT, no perturbation",
            "time_to_1e-6",
            "HE (red) and FT (blue) both converge; the figure compares their transients.",
        ),
        (
            "fig7",
            cfg.fig7,
            "Fig. 7: measurement noise",
            "tail_max_norm",
            "HE is less sensitive to measurement noise than FT (smaller residual |x|).",
        ),
        (
            "fig8",
            cfg.fig8,
            "Fig. 8: delay in the control channel",
            "tail_max_norm",
            "HE does better than FT with a delay in the control channel.",
        ),
    ):
        part = comp[comp.figure == tag]
        table = ratio_table(part, metric)
        paired = (
            "paired by noise seed"
            if len(run.seeds) > 1 and run.noise_power
            else ("one deterministic run per controller")
        )
        L += _figure_head(tag, title, run, claim)
        L += [f"Measured HE/FT ratio of {metric} ({paired}):", "", frame_markdown(table), ""]
        for _, row in table.iterrows():
            sub = part[part.solver == row.solver]
            he = sub[sub.controller == "hyperexponential"].set_index("seed")[metric]
            ft = sub[sub.controller == "finite_time"].set_index("seed")[metric]
            if tag == "fig6":
                L.append(
                    f"- {row.solver}: HE reaches |x| <= 1e-6 {_when(row.he_median)}, FT "
                    f"{_when(row.ft_median)}."
                )
            else:
                spread = (
                    f"median ratio {row.ratio_median:.3g}, range {row.ratio_min:.3g}-"
                    f"{row.ratio_max:.3g}"
                    if row.seeds > 1
                    else f"ratio {row.ratio_median:.3g}"
                )
                L.append(
                    f"- {row.solver}: {verdict(he_over_ft(he, ft.loc[he.index]))} ({spread})"
                    f"{reduced}."
                )
        floors = floor_table(part)
        if not floors.empty:
            L += [
                "",
                "The paper solver's floor (from the simulated traces; medians over seeds): the "
                "time V_i first equals Vmin, the gain l(Vmin) left (HE: rho(Vmin) = "
                "ln(1 + (e-1)/Vmin); FT: 1/Vmin), the decay rate l^mu * (-max Re eig(A + BK)) "
                "of the linear loop it leaves, and the fraction of the run at the floor:",
                "",
                frame_markdown(floors),
            ]
        if tag == "fig6" and "fit_before_floor" in part:
            ph = part[part.fit_before_floor.fillna("") != ""]
            L += ["", "Rate of |x| before and after the floor time (paper solver):", ""]
            L += [
                f"- {r.solver}, {r.controller}: before {r.t_floor:.4g} s: {r.fit_before_floor}; "
                f"after: {r.fit_after_floor} (the floored loop's rate: {r.floor_rate:.3g})."
                for r in ph.itertuples()
            ]
        L += [
            "",
            "Rate fits per run:",
            "",
            frame_markdown(part[["solver", "controller", "seed", "rate_fit"]].drop_duplicates()),
            "",
        ]
    # ---- claims
    L += [
        "## Beyond the paper: HE/FT as the perturbation grows",
        "",
        f"Base settings: {_run_line(cfg.claims.base)}. One axis is varied at a time; the "
        "metric is the RMS of |x| over the tail window, ratio HE/FT paired by seed (< 1: HE "
        "degrades less; the axes without noise are deterministic, so their seeds repeat one "
        f"run). Each level runs from x0 = {tuple(cfg.claims.base.x0)} and from "
        f"{tuple(cfg.claims.inside_x0)} inside x'Px < 1, where HE and FT are one feedback "
        "with exact V.",
        "",
        frame_markdown(claims),
        "",
    ]
    for (start, solver), part in claims.groupby(["start", "solver"], sort=False):
        for axis, sub in part.groupby("axis", sort=False):
            better = sub[sub.ratio_max < 1 - TIE]["level"].tolist()
            worse = sub[sub.ratio_min > 1 + TIE]["level"].tolist()
            L.append(
                f"- {start.split(' (')[0]}, {solver}, {axis}: HE better by more than {TIE:.0%} "
                f"at every seed for {better or 'no level'}; FT better for {worse or 'no level'}."
            )
    outer = outer_region_rows(claims)
    L += [
        "",
        "Where the outside start changes the answer (the outer region x'Px >= 1 decides):",
        "",
    ]
    L += [frame_markdown(outer) if not outer.empty else "no level: both starts agree.", ""]
    L += _theorem5_lines(m)
    L += [
        "## What decides the verdict",
        "",
        "With V computed exactly, FT and HE are the same feedback inside x'Px < 1 (MATH.md point "
        "1; tested in tests/test_controllers.py): any difference in Figs. 6-8 inside the "
        "ellipsoid comes from how V is computed in real time. The paper solver's floor Vmin "
        "caps the HE gain at rho(Vmin) ~ ln(1/Vmin) and the FT gain at 1/Vmin; the floor "
        "tables above give when each controller reaches it and for how much of the run it "
        "stays there. Where neither reaches it (t_floor = inf in a figure's floor table), a "
        "difference between the two under Remark 1's solver comes from the bisection itself "
        "(V_i = b after a fixed number of STEPs per update), not from the floor.",
        "",
    ]
    write_atomic(out / "REPORT.md", "\n".join(L))


def _reduced_scale_lines(scale: float) -> list[str]:
    if scale >= 1.0:
        return []
    return [
        f"**Reduced scale: --scale {scale:g}.** Every horizon was multiplied by {scale:g} (the "
        "tail windows and sample periods shortened with it, at most two seeds): the numbers "
        "and verdicts below are of these shortened runs, not of the paper's experiments, and a "
        "verdict may differ from the full run's. Run without --scale for the verdicts of record.",
        "",
    ]


def run_figures(
    config_path: str | Path,
    out: str | Path,
    *,
    scale: float = 1.0,
    log=print,
    command: str | None = None,
    overrides=(),
) -> dict:
    """Run every figure of the config into ``out``; return the measurements dict.

    ``command`` is the command line restated in REPORT.md (default: this config into ``out``,
    with ``--scale`` when it is not 1).
    """
    if command is None:
        extra = ("--out", str(out), *(("--scale", f"{scale:g}") if scale != 1.0 else ()))
        command = command_line("figures", config_path, overrides, *extra)
    cfg = load_paper_config(config_path, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = figure1(out, cfg.fig1_horizon)
    log("fig1 done")
    ex1, ex2 = _scaled(cfg.example1, scale), _scaled(cfg.example2, scale)
    m.update(example_figures(out, ex1, "finite_time", "fig2_3", "Example 1 (FT, V sampled)")[0])
    log("figs 2-3 done")
    res, data = example_figures(out, ex2, "hyperexponential", "fig4_5", "Example 2 (HE)")
    m.update(res)
    m["fig4_5_dt"] = ex2.dt
    checkpoints = [c for c in (2.0, 4.0, 6.0) if c <= 0.6 * ex2.horizon] or [
        round(0.5 * ex2.horizon / ex2.dt) * ex2.dt
    ]
    m["integrator_check"] = continuous_v_check(
        "hyperexponential", ex2.mu, ex2.x0, data["t"], data["x"], checkpoints
    )
    for mu in (0.5, 0.2):
        m[f"theorem5_mu{mu}"] = theorem5_conditions(mu)
    m["theorem5_along"] = theorem5_along(data["t"], data["x"], data["log_v"], ex2.mu)
    log("figs 4-5 and checks done")
    comps = []
    for tag, run, title in (
        ("fig6", cfg.fig6, "Fig. 6: x0 = (1, 0, 0)"),
        ("fig7", cfg.fig7, "Fig. 7: noise"),
        ("fig8", cfg.fig8, "Fig. 8: delay"),
    ):
        comps.append(
            compare_figure(out, _scaled(run, scale), tag, title, cfg.solvers, phases=tag == "fig6")
        )
        log(f"{tag} done")
    comp = pd.concat(comps, ignore_index=True)
    claims = claims_study(_scaled(cfg.claims.base, scale), cfg.claims, cfg.solvers)
    log("claims study done")
    write_atomic(out / "measurements.csv", comp.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "claims.csv", claims.to_csv(index=False, float_format="%.6g"))
    write_report(
        out,
        cfg.model_copy(
            update={
                "example1": ex1,
                "example2": ex2,
                "fig6": _scaled(cfg.fig6, scale),
                "fig7": _scaled(cfg.fig7, scale),
                "fig8": _scaled(cfg.fig8, scale),
                "claims": cfg.claims.model_copy(update={"base": _scaled(cfg.claims.base, scale)}),
            }
        ),
        m,
        comp,
        claims,
        command=command,
        scale=scale,
    )
    return m


def configure_cli(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``hyperjax figures``."""
    parser.add_argument(
        "config",
        nargs="?",
        default="configs/paper.yaml",
        help="figures config (default: configs/paper.yaml)",
    )
    parser.add_argument(
        "--out", default="results/paper", help="output folder (default: results/paper)"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what --out holds once every figure is done (without it a folder "
        "holding anything is refused and left untouched)",
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="horizon scale in (0, 1] for a quick look (default 1: the full runs); REPORT.md "
        "says so at every verdict",
    )
    add_override_argument(
        parser,
        "override a config key, e.g. --set fig8.delay=0.02 (value read as YAML; "
        "repeatable; restated in REPORT.md)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``hyperjax figures``; exit status 0, or 2 on a bad config (raised as ConfigError)."""
    if not 0 < args.scale <= 1:  # NaN fails this too
        raise ConfigError(f"--scale must lie in (0, 1], got {args.scale}; give e.g. --scale 0.1")
    # a bad config exits 2 before the output is touched
    load_paper_config(args.config, args.overrides)
    # written into a staging folder, swapped in whole once REPORT.md is written
    extra = ("--out", str(args.out), *(("--scale", f"{args.scale:g}") if args.scale != 1 else ()))
    command = command_line("figures", args.config, args.overrides, *extra)
    with staged_output(args.out, overwrite=args.overwrite) as stage:
        run_figures(args.config, stage, scale=args.scale, command=command, overrides=args.overrides)
    print(f"wrote {args.out}/REPORT.md")
    return 0
