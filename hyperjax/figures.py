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

import jax
import jax.numpy as jnp
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from pydantic import BaseModel, ConfigDict, Field, model_validator  # noqa: E402

from hyperjax.batch import grid, simulate  # noqa: E402
from hyperjax.certify import certify  # noqa: E402
from hyperjax.config import is_close_multiple, read_config, steps_of, validate_model  # noqa: E402
from hyperjax.errors import ConfigError  # noqa: E402
from hyperjax.ilf import Family, make_gains  # noqa: E402
from hyperjax.io import write_atomic  # noqa: E402
from hyperjax.lyapunov import worst_margin  # noqa: E402
from hyperjax.presets import PAPER_K, PAPER_P  # noqa: E402
from hyperjax.rates import fit_rate, rho  # noqa: E402
from hyperjax.report import markdown_table, subplots  # noqa: E402
from hyperjax.rollout import RolloutConfig  # noqa: E402
from hyperjax.solvers import exact_log_v, make_solver  # noqa: E402


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class SolverChoice(_Model):
    """One real-time V computation: exact, or Remark 1's bisection with floor and STEP budget."""

    kind: str = "exact"
    v_min: float = Field(1e-6, gt=0, lt=1)
    steps_per_update: int = Field(1, ge=1)

    @model_validator(mode="after")
    def _kind(self):
        if self.kind not in ("exact", "paper"):
            raise ValueError(f"solver kind must be 'exact' or 'paper', got {self.kind!r}")
        return self

    @property
    def label(self) -> str:
        if self.kind == "exact":
            return "exact V"
        return f"paper V (Vmin={self.v_min:g}, {self.steps_per_update} STEP/update)"


class Run(_Model):
    """One simulated experiment."""

    mu: float = Field(0.2, gt=0, le=1)
    x0: list[float] = [1.0, 0.0, 0.0]
    dt: float = Field(1e-3, gt=0)
    horizon: float = Field(10.0, gt=0)
    integrator: str = "exact"
    sampling_period: float | None = None  # None: V updated every step
    noise_power: float = Field(0.0, ge=0)
    noise_sample_time: float | None = None  # None: dt
    delay: float = Field(0.0, ge=0)
    seeds: list[int] = [0]
    tail_window: float = Field(2.0, gt=0)
    trace_points: int = Field(1000, ge=10)

    def steps_of(self, seconds: float, what: str) -> int:
        if not is_close_multiple(seconds, self.dt) or steps_of(seconds, self.dt) < 1:
            raise ConfigError(f"{what} = {seconds} must be a positive multiple of dt = {self.dt}")
        return steps_of(seconds, self.dt)


class Claims(_Model):
    """The study the paper does not have: HE/FT ratios as a perturbation grows."""

    base: Run
    noise_power: list[float] = [1e-7, 1e-6, 1e-5, 1e-4]
    delay: list[float] = [0.01, 0.02, 0.05, 0.1]
    sampling_period: list[float] = [0.01, 0.05, 0.1, 0.5]


class PaperConfig(_Model):
    """configs/paper.yaml: the settings of each figure (the paper's unstated choices included)."""

    name: str = "paper"
    solvers: list[SolverChoice] = [SolverChoice(), SolverChoice(kind="paper")]
    fig1_horizon: float = 2.0
    example1: Run
    example2: Run
    fig6: Run
    fig7: Run
    fig8: Run
    claims: Claims


def load_paper_config(path: str | Path) -> PaperConfig:
    """Read and validate a figures config; ConfigError with the key path and line on bad input."""
    data, lines = read_config(path)
    return validate_model(PaperConfig, data, source=str(path), lines=lines, kind="figures")


def _scaled(run: Run, scale: float) -> Run:
    """Shorter horizon (and fewer seeds) for quick runs; the tail window shrinks with it."""
    if scale >= 1.0:
        return run
    horizon = max(run.dt * 20, round(run.horizon * scale / run.dt) * run.dt)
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
        solver=make_solver(solver.kind, steps_per_update=solver.steps_per_update),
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


def _fit_summary(t: np.ndarray, norm: np.ndarray) -> tuple[str, object]:
    fit = fit_rate(t, norm, floor=1e-300)
    return fit.summary(), fit


def _legend_axes(ax, title, ylabel):
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)


def figure1(out: Path, horizon: float) -> dict:
    """Fig. 1: e^-rho_{i,alpha}(t), i = 0, 1, 2, alpha = (1, 1, 1), and (1 - 0.8 t)^1.25."""
    t = np.linspace(0.0, horizon, 400)
    fig, ax = subplots(figsize=(5, 3.2))
    fits = {}
    for r, name in ((0, "ES, r = 0"), (1, "HES, r = 1"), (2, "HES, r = 2")):
        y = np.exp(-rho(t, r, (1.0, 1.0, 1.0)))
        ax.semilogy(t, np.maximum(y, 1e-300), label=f"e^(-rho_{r}) ({name})")
        fits[r] = fit_rate(t, y, floor=1e-300)
    ft = np.where(t < 1.25, np.clip(1 - 0.8 * t, 0, None) ** 1.25, 0.0)
    ax.semilogy(t[ft > 0], ft[ft > 0], "k--", label="(1 - 0.8t)^1.25 (FTS)")
    ax.set_ylim(1e-12, 2)
    _legend_axes(ax, "Fig. 1: rates of convergence", "bound")
    fig.savefig(out / "fig1_rates.png", dpi=110, bbox_inches="tight")
    ft_fit = fit_rate(t, np.where(ft > 0, ft, 0.0), floor=1e-300)
    return {
        "fig1_fit_degrees": {r: (f.kind, f.degree) for r, f in fits.items()},
        "fig1_ft_kind": ft_fit.kind,
    }


def example_figures(out: Path, run: Run, controller: str, tag: str, title: str) -> dict:
    """Figs. 2-3 (FT, V sampled) or 4-5 (HE): states and V(t) on a log scale; measured rates."""
    family = Family(controller)
    metrics, trace, eps = simulate_run(run, controller, SolverChoice())
    t = np.asarray(trace.t[0])
    x = np.asarray(trace.x[0])
    norm = _norms(trace)[0]
    held = np.asarray(trace.log_v[0])
    along = _exact_log_v_along(family, x, run.mu)
    fig, (ax1, ax2) = subplots(1, 2, figsize=(9, 3.2))
    for i in range(x.shape[1]):
        ax1.plot(t, x[:, i], label=f"x{i + 1}")
    _legend_axes(ax1, f"{title}: states", "x")
    ax2.plot(t, np.where(np.isfinite(along), along, np.nan) / math.log(10), label="log10 V(x(t))")
    if run.sampling_period:
        ax2.step(
            t,
            np.where(np.isfinite(held), held, np.nan) / math.log(10),
            where="post",
            label="log10 V_i (sampled)",
        )
    _legend_axes(ax2, f"{title}: Lyapunov function", "log10 V")
    fig.savefig(out / f"{tag}.png", dpi=110, bbox_inches="tight")
    summary, fit = _fit_summary(t, norm)
    result = {
        f"{tag}_fit": summary,
        f"{tag}_kind": fit.kind,
        f"{tag}_degree": fit.degree,
        f"{tag}_time_to_1e-12": float(metrics.first_hit_time[0, 3]),
        f"{tag}_min_log10_v": float(np.nanmin(np.where(np.isfinite(along), along, np.nan)))
        / math.log(10),
        f"{tag}_diverged": bool(metrics.diverged[0]),
    }
    if run.sampling_period:
        samples = held[np.isfinite(held)]
        changes = np.diff(samples)
        result[f"{tag}_v_decreases_at_every_sample"] = bool(np.all(changes[changes != 0] < 0))
    cert = certify(PAPER_P, PAPER_K, run.mu)
    gains = make_gains(PAPER_P, PAPER_K, run.mu)
    finite = x[np.linalg.norm(x, axis=1) > 0]
    if family == Family.HYPEREXPONENTIAL:
        margin, _ = worst_margin(
            family, finite, gains, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
        )
    else:
        margin, _ = worst_margin(family, finite, gains, rate=cert.finite_time_rate)
    result[f"{tag}_worst_lyapunov_margin"] = margin
    return result


def compare_figure(
    out: Path, run: Run, tag: str, title: str, solvers: list[SolverChoice]
) -> pd.DataFrame:
    """Figs. 6-8: |x| for HE (red) and FT (blue) per V solver; per-seed metrics as rows."""
    fig, axes = subplots(1, len(solvers), figsize=(4.6 * len(solvers), 3.2), squeeze=False)
    rows = []
    for ax, solver in zip(axes[0], solvers, strict=True):
        for controller, color in (("hyperexponential", "tab:red"), ("finite_time", "tab:blue")):
            metrics, trace, eps = simulate_run(run, controller, solver)
            t = np.asarray(trace.t[0])
            norms = _norms(trace)
            for s, seed in enumerate(run.seeds):
                ax.semilogy(
                    t,
                    np.maximum(norms[s], 1e-300),
                    color=color,
                    alpha=0.8 if s == 0 else 0.3,
                    lw=1.0,
                    label=("HE" if controller == "hyperexponential" else "FT") if s == 0 else None,
                )
                fit = fit_rate(t, norms[s], floor=max(1e-300, 10 * float(metrics.tail_max_norm[s])))
                rows.append(
                    {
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
                )
        ax.set_ylim(1e-16, 10)
        _legend_axes(ax, f"{title}\n{solver.label}", "|x|")
    fig.savefig(out / f"{tag}.png", dpi=110, bbox_inches="tight")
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


# HE/FT ratios within 1% of 1 are ties: with exact V the two feedbacks coincide inside the
# ellipsoid, and last-bit differences must not read as a verdict either way
TIE = 0.01


def verdict(ratios: pd.Series) -> str:
    """Verdict on "HE degrades less than FT" from per-seed HE/FT ratios of a metric."""
    r = np.asarray(ratios, dtype=float)
    if np.all(np.abs(r - 1) <= TIE):
        return f"no difference (HE/FT within {TIE:.0%} of 1 for every seed)"
    if np.all(r < 1 - TIE):
        return "holds (HE smaller for every seed)"
    if np.median(r) < 1 - TIE:
        return "holds on the median only"
    if np.all(r > 1 + TIE):
        return "fails (FT smaller for every seed)"
    if np.median(r) > 1 + TIE:
        return "fails (FT smaller on the median)"
    return f"undecided (median HE/FT within {TIE:.0%} of 1)"


def claims_study(run: Run, claims: Claims, solvers: list[SolverChoice]) -> pd.DataFrame:
    """HE/FT tail-RMS ratios across noise power, delay and sampling period, per V solver."""
    rows = []
    axes = {
        "noise_power": claims.noise_power,
        "delay": claims.delay,
        "sampling_period": claims.sampling_period,
    }
    for axis, levels in axes.items():
        for level in levels:
            trial = run.model_copy(update={axis: level})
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


def write_report(
    out: Path, cfg: PaperConfig, m: dict, comp: pd.DataFrame, claims: pd.DataFrame
) -> None:
    """REPORT.md: per figure, the claim, the measured numbers, the verdict."""
    cert5, cert2 = certify(PAPER_P, PAPER_K, 0.5), certify(PAPER_P, PAPER_K, 0.2)
    L = [
        f"# {cfg.name}: the paper's experiments, measured",
        "",
        "Generated by `hyperjax figures configs/paper.yaml --out results/paper`; every number "
        "below comes from that run. P and K are the paper's (Example 1). Their independent "
        "certificate "
        f"(hyperjax.certify): finite-time rate a = {cert5.finite_time_rate:.4g}; hyperexponential "
        f"rate gamma = {cert5.hyperexponential_rate:.4g} (mu = 0.5) and "
        f"{cert2.hyperexponential_rate:.4g} (mu = 0.2). All experiments integrate the plant "
        "exactly between steps (closed form of the frozen linear loop, or of the held input "
        "under delay), so no integrator error enters the comparisons.",
        "",
        "## Fig. 1: rates of convergence",
        "",
        "![fig1](fig1_rates.png)",
        "",
        "The rate estimator (hyperjax.rates.fit_rate) applied to the plotted curves returns "
        + ", ".join(f"r = {r}: {k} degree {d}" for r, (k, d) in m["fig1_fit_degrees"].items())
        + f", and '{m['fig1_ft_kind']}' for (1 - 0.8t)^1.25.",
        "",
    ]
    for tag, run, title, claim in (
        (
            "fig2_3",
            cfg.example1,
            "Figs. 2-3: Example 1, FT control, V sampled",
            "sampled-time FT control (contrmimo) converges hyperexponentially (Proposition 1).",
        ),
        (
            "fig4_5",
            cfg.example2,
            "Figs. 4-5: Example 2, HE control",
            "the HE control (hypcon) is hyperexponentially stable of degree 1 (Theorem 5).",
        ),
    ):
        L += _figure_head(tag, title, run, claim)
        L += [
            f"Measured: |x(t)| fitted as {m[f'{tag}_fit']}; |x| <= 1e-12 at t = "
            f"{m[f'{tag}_time_to_1e-12']:.4g} s; smallest log10 V = {m[f'{tag}_min_log10_v']:.4g}; "
            f"worst relative Lyapunov decrease margin along the trajectory "
            f"{m[f'{tag}_worst_lyapunov_margin']:.3g} (>= 0: the decrease inequality holds at "
            "every simulated state).",
        ]
        if f"{tag}_v_decreases_at_every_sample" in m:
            L.append(f"V_i decreases at every sample: {m[f'{tag}_v_decreases_at_every_sample']}.")
        holds = m[f"{tag}_kind"] in ("hyperexponential", "finite_time") and not m[f"{tag}_diverged"]
        L += [
            "",
            f"Verdict: {'holds' if holds else 'not reproduced'} "
            f"(fitted kind '{m[f'{tag}_kind']}').",
            "",
        ]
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
        L += _figure_head(tag, title, run, claim)
        L += [
            f"Measured HE/FT ratio of {metric} (paired by noise seed):",
            "",
            frame_markdown(table),
            "",
        ]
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
                L.append(
                    f"- {row.solver}: {verdict(he_over_ft(he, ft.loc[he.index]))} (median ratio "
                    f"{row.ratio_median:.3g}, range {row.ratio_min:.3g}-{row.ratio_max:.3g})."
                )
        L += [
            "",
            "Rate fits per run:",
            "",
            frame_markdown(part[["solver", "controller", "seed", "rate_fit"]].drop_duplicates()),
            "",
        ]
    L += [
        "## Beyond the paper: HE/FT as the perturbation grows",
        "",
        f"Base settings: {_run_line(cfg.claims.base)}. One axis is varied at a time; the "
        "metric is the RMS of |x| over the tail window, ratio HE/FT paired by seed (< 1: HE "
        "degrades less).",
        "",
        frame_markdown(claims),
        "",
    ]
    for solver, part in claims.groupby("solver", sort=False):
        for axis, sub in part.groupby("axis", sort=False):
            better = sub[sub.ratio_max < 1 - TIE]["level"].tolist()
            worse = sub[sub.ratio_min > 1 + TIE]["level"].tolist()
            L.append(
                f"- {solver}, {axis}: HE better by more than {TIE:.0%} at every seed for "
                f"{better or 'no level'}; FT better by more than {TIE:.0%} at every seed for "
                f"{worse or 'no level'}."
            )
    L += [
        "",
        "## What decides the verdict",
        "",
        "With V computed exactly, FT and HE are the same feedback inside x'Px < 1 (MATH.md point "
        "1; tested in tests/test_controllers.py): any difference in Figs. 6-8 inside the "
        "ellipsoid comes from how V is computed in real time. The paper solver's floor Vmin "
        "caps the HE gain at rho(Vmin) ~ ln(1/Vmin) and the FT gain at 1/Vmin, which is where "
        "the two controllers part ways under noise and delay.",
        "",
    ]
    write_atomic(out / "REPORT.md", "\n".join(L))


def run_figures(config_path: str | Path, out: str | Path, *, scale: float = 1.0, log=print) -> dict:
    """Run every figure of the config into ``out``; return the measurements dict."""
    cfg = load_paper_config(config_path)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = figure1(out, cfg.fig1_horizon)
    log("fig1 done")
    m.update(
        example_figures(
            out, _scaled(cfg.example1, scale), "finite_time", "fig2_3", "Example 1 (FT, V sampled)"
        )
    )
    log("figs 2-3 done")
    m.update(
        example_figures(
            out, _scaled(cfg.example2, scale), "hyperexponential", "fig4_5", "Example 2 (HE)"
        )
    )
    log("figs 4-5 done")
    comps = []
    for tag, run, title in (
        ("fig6", cfg.fig6, "Fig. 6: x0 = (1, 0, 0)"),
        ("fig7", cfg.fig7, "Fig. 7: noise"),
        ("fig8", cfg.fig8, "Fig. 8: delay"),
    ):
        comps.append(compare_figure(out, _scaled(run, scale), tag, title, cfg.solvers))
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
                "example1": _scaled(cfg.example1, scale),
                "example2": _scaled(cfg.example2, scale),
                "fig6": _scaled(cfg.fig6, scale),
                "fig7": _scaled(cfg.fig7, scale),
                "fig8": _scaled(cfg.fig8, scale),
                "claims": cfg.claims.model_copy(update={"base": _scaled(cfg.claims.base, scale)}),
            }
        ),
        m,
        comp,
        claims,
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
        "--scale",
        type=float,
        default=1.0,
        help="horizon scale in (0, 1] for a quick look (default 1: the full runs)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``hyperjax figures``; exit status 0, or 2 on a bad config (raised as ConfigError)."""
    if not 0 < args.scale <= 1:
        raise ConfigError(f"--scale must lie in (0, 1], got {args.scale}")
    run_figures(args.config, args.out, scale=args.scale)
    print(f"wrote {args.out}/REPORT.md")
    return 0
