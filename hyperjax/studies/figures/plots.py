"""The paper's figures drawn: Fig. 1, Figs. 2-5 (one example each) and Figs. 6-8 (HE vs FT)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from hyperjax.analysis.rates import fit_rate, rho
from hyperjax.core.controllers import CONTROLLERS
from hyperjax.core.ilf import Family, make_gains
from hyperjax.design.certify import certify
from hyperjax.design.lyapunov import worst_margin
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.studies.figures.config import Run, SolverChoice
from hyperjax.studies.figures.measurements import (
    _exact_log_v_along,
    _norms,
    collapse_times,
    floor_stats,
    interval_rates,
    simulate_run,
)
from hyperjax.studies.report import subplots


def _legend_axes(ax, title, ylabel):
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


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
