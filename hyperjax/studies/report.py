"""Reports of a sweep: PNG plots (matplotlib, Agg canvas) and a Markdown report.

Figures are drawn on ``matplotlib.figure.Figure`` with the Agg canvas directly, so importing
this module never changes pyplot's global backend. Every file is written atomically.

Files written into the sweep folder:

- ``plots/axis_<axis>.png``: each degradation metric (and the diverged fraction) against one
  perturbation axis, other axes at baseline, one line per controller and solver;
- ``plots/he_over_ft.png``: hyperexponential over finite-time medians against each axis;
- ``plots/trace_<j>.png``: example |x|(t) and ln V(t);
- ``plots/implementations.png``: tail |x_i| and the chattering index against the sampling
  period per held implementation, log-log, with the explicit scheme's prediction;
- ``report.md``: the setup, tables and figures, one sentence each.
"""

from __future__ import annotations

import io
import math
import zlib
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from hyperjax.analysis.margins import SLOPE_SPREAD
from hyperjax.core.canonical import COND_T_WARNING
from hyperjax.core.controllers import CONTROLLERS
from hyperjax.engine.axes import (
    AXES,
    axis_spec,
    axis_title,
    own_columns,
    perturbation_axes,
    vector_columns,
    worst_level,
)
from hyperjax.engine.metrics import DEGRADATION_METRICS, METRIC_TITLES, ZERO_THRESHOLD
from hyperjax.studies.io import to_csv, write_atomic
from hyperjax.studies.plan import solver_label
from hyperjax.studies.stats import at_numerical_zero, curve_context
from hyperjax.studies.sweep import SweepResult

PERTURBATION_AXES = perturbation_axes()
CONTROLLER_COLORS = {name: law.color for name, law in CONTROLLERS.items()}
CONTROLLER_SHORT = {name: law.short for name, law in CONTROLLERS.items()}
_LINESTYLES = ("-", "--", ":", "-.", (0, (5, 1)), (0, (1, 3)))
_MARKERS = ("o", "s", "^", "v", "D", "x")


# ---------------------------------------------------------------- helpers


def subplots(*args, figsize, **kwargs):
    """Return (Figure, axes) like pyplot.subplots, without pyplot (no global backend state)."""
    fig = Figure(figsize=figsize, layout=kwargs.pop("layout", None))
    return fig, fig.subplots(*args, **kwargs)


def _save(fig: Figure, path: Path) -> None:
    """Render a figure to PNG bytes and write them atomically."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, metadata={"Software": None})
    write_atomic(path, buf.getvalue())


def _fmt(v) -> str:
    """Format a number for a table: 3 significant digits, '-' for missing."""
    if v is None or (isinstance(v, float) and math.isnan(v)) or v is pd.NA:
        return "-"
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return f"{float(v):.3g}"


def _level(axis: str, v) -> str:
    unit = axis_title(axis)[1]
    return f"{float(v):g}{' ' + unit if unit else ''}"


def _stream(*key) -> np.random.Generator:
    """The bootstrap stream of one row of a table, seeded by the row's own key: a row's
    interval does not move when another row (a new level, observer or scheme) is added."""
    return np.random.default_rng(zlib.crc32(repr(key).encode()))


def _ratio(v) -> str:
    """Format a ratio with 3 significant digits, keeping zeros (1.00x, 0.989x)."""
    if v is None or v is pd.NA or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{float(v):#.3g}".rstrip(".") + "x"


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """Return a GitHub Markdown table (cells may contain '|', which is escaped)."""

    def cell(c) -> str:
        return str(c).replace("|", "\\|")

    lines = [
        "| " + " | ".join(cell(c) for c in header) + " |",
        "|" + "|".join("---" for _ in header) + "|",
    ]
    lines += ["| " + " | ".join(cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _context_label(row, multi: dict[str, bool]) -> str:
    """Label a degradation context: solver, plus sampling / integrator / t_c when they vary."""
    along_spu = row.get("axis") == "steps_per_update"  # the STEP count is the x axis there
    parts = [solver_label(row["solver"], None if along_spu else row.get("steps_per_update"))]
    if multi.get("solver_spec") and row["solver"] != "none":
        parts[0] += f" #{int(row['solver_spec'])}"
    if multi.get("design"):
        parts.insert(0, str(row["design"]))
    if multi.get("observer"):
        parts.append(f"estimator {row['observer']}")
    if multi.get("integral"):
        parts.append("integral action" if bool(row["integral"]) else "proportional")
    if multi.get("sampling"):
        parts.append(str(row["sampling"]))
    if multi.get("integrator"):
        parts.append(str(row["integrator"]))
    for k in AXES:
        if k != "v_min" and multi.get(k):
            if AXES[k].is_vector:
                vec = ", ".join(f"{float(row[c]):g}" for c in vector_columns(k, row.index))
                parts.append(f"{AXES[k].title} = [{vec}]")
                continue
            unit = f" {AXES[k].unit}" if AXES[k].unit else ""
            parts.append(f"{AXES[k].title} = {float(row[k]):g}{unit}")
    return ", ".join(parts)


def _multi(df: pd.DataFrame) -> dict[str, bool]:
    """Which context keys take several values (and so must appear in labels)."""
    out = {}
    for k in ("sampling", "integrator", "design", "observer", "integral"):
        out[k] = df[k].nunique(dropna=True) > 1 if k in df else False
    for k in AXES:
        if k == "v_min":
            continue
        cols = own_columns(k, df.columns)
        if AXES[k].is_vector:
            out[k] = bool(cols) and len(df[cols].dropna().drop_duplicates()) > 1
        else:
            out[k] = bool(cols) and df[k].nunique(dropna=True) > 1
    paper = df[df["solver"] == "paper"] if "solver" in df else df.iloc[:0]
    exact = df[df["solver"] == "exact"] if "solver" in df else df.iloc[:0]
    out["solver_spec"] = paper["solver_spec"].nunique() > 1 or exact["solver_spec"].nunique() > 1
    return out


def _join_key(df: pd.DataFrame, cols: Sequence[str]) -> pd.Series:
    """Return one string per row joining the given columns (NA-safe)."""
    keys = ["|".join(str(v) for v in row) for row in df[list(cols)].itertuples(index=False)]
    return pd.Series(keys, index=df.index, dtype=object)


def _curve_key(df: pd.DataFrame) -> pd.Series:
    """Identify a degradation curve: controller + context (spu varies along its own axis)."""
    return _join_key(df, ["controller", *curve_context(df)])


def _plot_x(levels) -> np.ndarray:
    """Plot positions of axis levels: +inf (u_max: no saturation) drawn at 4x the largest."""
    x = np.asarray(levels, dtype=float)
    finite = x[np.isfinite(x)]
    stand_in = 4.0 * finite.max() if finite.size and finite.max() > 0 else 1.0
    return np.where(np.isposinf(x), stand_in, x)


def _set_xscale(ax, levels: np.ndarray) -> None:
    raw = np.asarray(levels, dtype=float)
    levels = _plot_x(raw)
    if np.isposinf(raw).any():  # label where the +inf level is drawn
        ax.set_xticks([levels[np.isposinf(raw)][0]], labels=["inf"], minor=True)
    pos = levels[levels > 0]
    if pos.size >= 2 and pos.max() / pos.min() >= 10:
        if (levels <= 0).any():
            ax.set_xscale("symlog", linthresh=pos.min(), linscale=0.5)
            ax.set_xlim(-0.3 * pos.min(), pos.max() * 1.6)  # no empty negative half
        else:
            ax.set_xscale("log")


def _set_yscale(ax, values: np.ndarray) -> None:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size and (v > 0).all() and v.max() / v.min() >= 10:  # spans a decade or more
        ax.set_yscale("log")


def _styles(keys: Sequence[str]) -> dict[str, int]:
    """Give each distinct context (ignoring the controller) a line-style index."""
    contexts = []
    for k in keys:
        ctx = k.split("|", 1)[1]
        if ctx not in contexts:
            contexts.append(ctx)
    return {k: contexts.index(k.split("|", 1)[1]) for k in keys}


# ---------------------------------------------------------------- figures


def plot_axis(degr: pd.DataFrame, axis: str, path: Path) -> None:
    """Plot each degradation metric and the diverged fraction against one axis."""
    d = degr[degr["axis"] == axis].copy()
    d["_curve"] = _curve_key(d)
    multi = _multi(d)
    curves = list(dict.fromkeys(d["_curve"]))
    style = _styles(curves)
    panels = [*DEGRADATION_METRICS, "diverged"]
    fig = Figure(figsize=(13, 8.0), layout="constrained")
    axes = fig.subplots(2, 3).ravel()
    title, unit = axis_title(axis)
    for ax, metric in zip(axes, panels, strict=True):
        m = d[d["metric"] == (DEGRADATION_METRICS[0] if metric == "diverged" else metric)]
        for curve in curves:
            c = m[m["_curve"] == curve].sort_values("level")
            if c.empty:
                continue
            first = c.iloc[0]
            y = (c["n_diverged"] / c["n_trajectories"]) if metric == "diverged" else c["median"]
            label = (
                f"{CONTROLLER_SHORT.get(first['controller'], first['controller'])}, "
                f"{_context_label(first, multi)}"
            )
            ax.plot(
                _plot_x(c["level"]),
                y,
                label=label,
                color=CONTROLLER_COLORS.get(first["controller"]),
                linestyle=_LINESTYLES[style[curve] % len(_LINESTYLES)],
                marker=_MARKERS[style[curve] % len(_MARKERS)],
                markersize=4,
            )
        _set_xscale(ax, d["level"].to_numpy())
        if metric == "diverged":
            ax.set_ylabel("fraction diverged")
            ax.set_ylim(-0.05, 1.05)
        else:
            _set_yscale(ax, m["median"].to_numpy())
            ax.set_ylabel(f"median {METRIC_TITLES[metric]}")
        ax.set_xlabel(f"{title}{f' [{unit}]' if unit else ''}")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncol=min(4, max(1, len(labels))),
        fontsize=8,
    )
    fig.suptitle(f"Degradation against {title} (other axes at baseline; medians over seeds and x0)")
    _save(fig, path)


def seen_estimate(d: pd.DataFrame, metrics: Sequence[str]) -> list[str]:
    """Return the distinct (study, context) x metric legend entries (to size the figure)."""
    keys = _join_key(d, ["study", *curve_context(d)]) if len(d) else pd.Series(dtype=object)
    n = len(set(keys)) * (1 if len(metrics) == 1 else len(metrics))
    return [""] * ((n + 2) // 3)


def plot_he_over_ft(
    degr: pd.DataFrame,
    path: Path,
    title_prefix: str = "",
    metrics: Sequence[str] = DEGRADATION_METRICS,
) -> bool:
    """Plot HE / FT median ratios against each axis; return False when there is nothing to plot.

    With several metrics each metric gets a row of panels (one column per axis) and each solver
    context a colour and line style, so the legend lists the contexts only; with one metric
    (the combined report) there is one row and each study gets a colour instead.
    """
    d = degr[(degr["controller"] == "hyperexponential") & degr["vs_finite_time"].notna()]
    d = d[d["metric"].isin(metrics)].copy()
    if "study" not in d:
        d["study"] = ""
    axes_present = [a for a in PERTURBATION_AXES if (d["axis"] == a).any()]
    if not axes_present:
        return False
    studies = list(dict.fromkeys(d["study"]))
    d["_solver_ctx"] = _join_key(d, curve_context(d))
    contexts = {st: list(dict.fromkeys(d.loc[d["study"] == st, "_solver_ctx"])) for st in studies}
    by_study = len(metrics) == 1
    rows = [m for m in metrics if (d["metric"] == m).any()] if not by_study else list(metrics)
    n_entries = len(seen_estimate(d, metrics[:1]))
    fig = Figure(
        figsize=(4.2 * len(axes_present), 0.4 + 2.6 * len(rows) + 0.13 * n_entries),
        layout="constrained",
    )
    axs = np.asarray(fig.subplots(len(rows), len(axes_present), squeeze=False))
    multi = _multi(d)
    seen: dict[str, object] = {}
    for ri, metric in enumerate(rows):
        for ax, axis in zip(axs[ri], axes_present, strict=True):
            a = d[(d["axis"] == axis) & (d["metric"] == metric)]
            a = a.assign(_ctx=_join_key(a, ["study", *curve_context(a)]))
            for ctx in dict.fromkeys(a["_ctx"]):
                c = a[a["_ctx"] == ctx].sort_values("level")
                first = c.iloc[0]
                study = f"{first['study']}: " if first["study"] else ""
                label = f"{study}{_context_label(first, multi)}"
                # one colour and line style per context within its study, stable across panels
                ci = contexts[first["study"]].index(c["_solver_ctx"].iloc[0])
                colour = f"C{studies.index(first['study']) if by_study else ci}"
                (line,) = ax.plot(
                    _plot_x(c["level"]),
                    c["vs_finite_time"],
                    label=label,
                    color=colour,
                    linestyle=_LINESTYLES[ci % len(_LINESTYLES)],
                    marker=_MARKERS[ci % len(_MARKERS)],
                    markersize=4,
                )
                seen.setdefault(label, line)
            ax.axhline(1.0, color="k", linewidth=0.8)
            _set_xscale(ax, d.loc[d["axis"] == axis, "level"].to_numpy())
            _set_yscale(ax, a["vs_finite_time"].to_numpy())
            title, unit = axis_title(axis)
            ax.set_xlabel(f"{title}{f' [{unit}]' if unit else ''}")
            ax.set_ylabel("HE / FT")
            ax.set_title(METRIC_TITLES[metric], fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
    fig.legend(
        list(seen.values()),
        list(seen),
        loc="outside lower center",
        ncol=min(3, len(seen)),
        fontsize=8,
    )
    fig.suptitle(f"{title_prefix}Hyperexponential median / finite-time median (below 1: HE better)")
    _save(fig, path)
    return True


def plot_trace(traces: pd.DataFrame, example: int, path: Path) -> None:
    """Plot |x|(t) and -ln V(t) (both on log scales) of one example point.

    The linear controller has no V: it appears in the |x| panel only. -ln V is drawn where
    V < 1 (ln V < 0), which is where the controllers part ways.
    """
    t = traces[traces["example"] == example]
    fig = Figure(figsize=(12, 4.2), layout="constrained")
    ax_x, ax_v = fig.subplots(1, 2)
    keys = _join_key(t, ["controller", "solver", "steps_per_update"])
    curves = list(dict.fromkeys(keys))
    style = _styles(curves)
    for curve in curves:
        c = t[keys == curve]
        first = c.iloc[0]
        label = (
            f"{CONTROLLER_SHORT.get(first['controller'], first['controller'])}, "
            f"{solver_label(first['solver'], first['steps_per_update'])}"
        )
        kw = dict(
            color=CONTROLLER_COLORS.get(first["controller"]),
            label=label,
            linewidth=1.2,
            linestyle=_LINESTYLES[style[curve] % len(_LINESTYLES)],
        )
        ax_x.plot(c["t"], np.maximum(c["norm_x"], 1e-300), **kw)
        if first["controller"] != "linear":
            minus = -c["log_v"]
            ax_v.plot(c["t"], minus.where(np.isfinite(minus) & (minus > 0)), **kw)
    ax_x.set_yscale("log")
    ax_x.set_ylabel("|x(t)|")
    ax_v.set_yscale("log")
    ax_v.set_ylabel("-ln V(t) (held sample; where V < 1)")
    for ax in (ax_x, ax_v):
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both", alpha=0.3)
    ax_x.legend(fontsize=8)
    ax_v.legend(fontsize=8)
    fig.suptitle(f"Example trajectory: {t['example_label'].iloc[0]}")
    _save(fig, path)


# ---------------------------------------------------------------- text


def _growth(row, what: str = " its unperturbed value") -> str:
    """'1.02x its unperturbed value' of a degradation row, or why there is no such figure."""
    if not math.isnan(row["relative"]):
        return f"{_ratio(row['relative'])}{what}"
    if math.isnan(row["median"]):
        return "- (every run at this level diverged)"
    if math.isnan(row["unperturbed_median"]):
        return "- (every unperturbed run diverged)"
    if row["unperturbed_median"] == 0:
        return "- (its unperturbed median is 0)"
    return "- (both at numerical zero)"


def _he_ft_sentence(degr: pd.DataFrame, axis: str, multi: dict) -> str:
    """One sentence: HE / FT and each one's growth at the axis's worst level."""
    d = degr[(degr["axis"] == axis) & (degr["metric"] == "tail_rms_norm")]
    he = d[d["controller"] == "hyperexponential"]
    ft = d[d["controller"] == "finite_time"]
    title = axis_title(axis)[0]
    if he.empty or ft.empty:
        return f"The table gives each controller's median tail RMS |x| against the {title}."
    worst = worst_level(axis, he["level"])
    # the FT curve of the same context (solver, design, sampling, integrator, context axes)
    keys = [*curve_context(d), "steps_per_update"]
    ft_at = ft[ft["level"] == worst]
    ft_row_of = {k: r for k, (_, r) in zip(_join_key(ft_at, keys), ft_at.iterrows(), strict=True)}
    he_at = he[he["level"] == worst]
    parts = []
    for key, (_, row) in zip(_join_key(he_at, keys), he_at.iterrows(), strict=True):
        ft_row = ft_row_of.get(key)
        where = _context_label(row, multi)
        if ft_row is None:
            parts.append(f"{_ratio(row['vs_finite_time'])} with {where} (no FT curve there)")
            continue
        if at_numerical_zero("tail_rms_norm", row["median"]) and at_numerical_zero(
            "tail_rms_norm", ft_row["median"]
        ):
            parts.append(
                f"no ratio with {where}: both at numerical zero (HE {_fmt(row['median'])}, "
                f"FT {_fmt(ft_row['median'])}, at most {ZERO_THRESHOLD:g})"
            )
            continue
        growth = f"FT at {_growth(ft_row)}, HE at {_growth(row, '')}"
        parts.append(f"{_ratio(row['vs_finite_time'])} with {where} ({growth})")
    return (
        f"At {title} {_level(axis, worst)}, the hyperexponential controller's median tail "
        f"RMS |x| is, relative to the finite-time one's, {'; '.join(parts)}."
    )


def _axis_table(degr: pd.DataFrame, axis: str, multi: dict) -> str:
    """Level x (controller, context) table of median tail RMS |x| with relative growth."""
    d = degr[(degr["axis"] == axis) & (degr["metric"] == "tail_rms_norm")].copy()
    d["_curve"] = _curve_key(d)
    curves = list(dict.fromkeys(d["_curve"]))
    header = [axis_title(axis)[0]]
    for curve in curves:
        first = d[d["_curve"] == curve].iloc[0]
        header.append(
            f"{CONTROLLER_SHORT.get(first['controller'], first['controller'])}, "
            f"{_context_label(first, multi)}"
        )
    rows = []
    levels = list(dict.fromkeys(d["level"]))
    for level in levels:
        row = [_level(axis, level)]
        for curve in curves:
            c = d[(d["_curve"] == curve) & (d["level"] == level)]
            if c.empty:
                row.append("-")
                continue
            r = c.iloc[0]
            div = (
                f", {int(r['n_diverged'])}/{int(r['n_trajectories'])} div."
                if r["n_diverged"]
                else ""
            )
            row.append(f"{_fmt(r['median'])} ({_ratio(r['relative'])}{div})")
        rows.append(row)
    return markdown_table(header, rows)


def he_ft_table(degr: pd.DataFrame, multi: dict | None = None, study: str | None = None) -> str:
    """Table of HE / FT median ratios for every degradation metric at every axis level."""
    he = degr[degr["controller"] == "hyperexponential"]
    # a ratio, or none because both medians are numerical zero (FT's too: the ratio is NaN)
    zero = he["vs_finite_time"].isna() & np.array(
        [at_numerical_zero(m, v) for m, v in zip(he["metric"], he["median"], strict=True)]
    )
    d = he[he["vs_finite_time"].notna() | zero]
    if d.empty:
        return "(no finite-time / hyperexponential pair in this sweep)"
    multi = multi if multi is not None else _multi(degr)
    # the label holds more than the solver where the study varies design, sampling, ...
    more = any(v for k, v in multi.items() if k != "solver_spec")
    header = (
        (["study"] if study else [])
        + ["axis", "level", "context" if more else "solver"]
        + [METRIC_TITLES[m] for m in DEGRADATION_METRICS]
    )
    rows = []
    keys = ["axis", "level", *curve_context(d), "steps_per_update"]
    for _, g in d.groupby(keys, sort=False, dropna=False):
        first = g.iloc[0]
        cells = {
            r["metric"]: "n/a: both at 0" if zero[i] else _ratio(r["vs_finite_time"])
            for i, r in g.iterrows()
        }
        row = ([study] if study else []) + [
            axis_title(first["axis"])[0],
            _level(first["axis"], first["level"]),
            _context_label(first, multi),
        ]
        rows.append(row + [cells.get(m, "-") for m in DEGRADATION_METRICS])
    return markdown_table(header, rows)


def _setup(result: SweepResult) -> str:
    cfg, p = result.plan.config, result.plan
    sim, g, m = cfg.simulation, cfg.grid, cfg.metrics
    solvers = []
    for spec in cfg.solvers:
        if spec.kind == "exact":
            what = "safeguarded Newton" if spec.method == "newton" else "bisection"
            solvers.append(f"exact ({spec.iterations} {what} steps on ln l, every update)")
        else:
            solvers.append(
                f"paper (Remark 1's recurrent bisection; Vmin in "
                f"{{{', '.join(f'{v:g}' for v in g.v_min)}}}, STEPs per update in "
                f"{{{', '.join(str(k) for k in spec.steps_per_update)}}})"
            )
    n_div = int(result.results["diverged"].astype(bool).sum())

    def levels(values, unit=""):
        def one(v):
            return "[" + ", ".join(f"{c:g}" for c in v) + "]" if isinstance(v, list) else f"{v:g}"

        return "{" + ", ".join(one(v) for v in values) + "}" + (f" {unit}" if unit else "")

    design_lines = []
    for _, d in p.designs:
        P = np.array2string(np.asarray(d.P), precision=4, separator=", ").replace("\n", "")
        K = np.array2string(np.asarray(d.K), precision=4, separator=", ")
        design_lines.append(f"{d.name}; mu = {d.mu:g}; P = {P}; K = {K}")
    if len(design_lines) == 1:
        design_text = f"- **Design**: {design_lines[0]}."
    else:
        design_text = (
            f"- **Designs** (the design axis, {len(design_lines)} levels; curves per design): "
            + "; ".join(
                f"**{label}**: {line}"
                for (label, _), line in zip(p.designs, design_lines, strict=True)
            )
            + "."
        )
    lines = [
        _plant_line(cfg),
        design_text,
        f"- **Controllers**: {', '.join(cfg.controllers)}.",
        f"- **V solvers**: {'; '.join(solvers)}. "
        "The linear controller does not use V (solver 'none').",
        f"- **Simulation**: dt = {sim.dt:g} s, horizon {sim.horizon:g} s ({cfg.steps} steps), "
        f"integrator {', '.join(sim.integrator)}, sampling {', '.join(sim.sampling)} "
        f"(lyapunov: only V is sampled, u(V_i, x(t)); zoh: u is computed at the sample and held"
        + (
            "; semi_implicit / implicit: the implicit discretisations, computed at the sample "
            "and held"
            if {"semi_implicit", "implicit"} & set(sim.sampling)
            else ""
        )
        + (
            "; consistent: HCS c_hpc, the first of the n held inputs toward the homogeneous "
            "flow's n-sample target"
            if "consistent" in sim.sampling
            else ""
        )
        + "), "
        f"{sim.precision}.",
        f"- **Grid**: x0 in {g.x0}; seeds {g.seeds}; noise power {levels(g.noise_power)} "
        f"(band-limited white noise, sample time {levels(g.noise_sample_time, 's')}); "
        f"delay {levels(g.delay, 's')} (zero input before the delay has elapsed); "
        f"sampling period {levels(g.sampling_period, 's')}"
        + "".join(
            f"; {AXES[a].title} {levels(cfg.levels(a), AXES[a].unit)}"
            for a in cfg.given_axes
            if not AXES[a].always_column
        )
        + ".",
        *_channel_lines(cfg),
        f"- **Metrics**: tail window {m.tail_window:g} s ({cfg.tail_steps} steps); "
        f"first-passage thresholds {levels(m.eps)}; divergence when |x| > {m.divergence_bound:g} "
        f"or non-finite"
        + (f"; optional metrics {', '.join(m.optional)}" if m.optional else "")
        + ".",
        f"- **Size**: {len(p.combos)} static combinations (one compiled program each), "
        f"{p.trajectories} trajectories, {n_div} diverged.",
    ]
    return "\n".join(lines)


def _plant_line(cfg) -> str:
    """Setup line for the plant: the chain, or the user's (A, B) and its canonical form."""
    canon = cfg.plant.canonical()
    if canon is None:
        return f"- **Plant**: chain of {cfg.plant.n} integrators, x' = Ax + Bu."

    def mat(M) -> str:
        return np.array2string(np.asarray(M), precision=4, separator=", ").replace("\n", "")

    plant = cfg.plant.linear_plant()
    order = ""
    if canon.input_order and canon.input_order != tuple(range(canon.m)):
        # the input order with the smallest cond(T) (hyperjax.core.canonical)
        order = f", inputs scanned in the order {', '.join(str(j + 1) for j in canon.input_order)}"
    warn = ""
    if canon.cond_T > COND_T_WARNING:
        warn = (
            f" **Warning**: cond(T) is above {COND_T_WARNING:g}; z = T^-1 y loses about "
            f"{math.log10(canon.cond_T):.0f} of float64's 16 digits."
        )
    return (
        f"- **Plant**: x' = Ax + Bu with A = {mat(plant.A)}, B = {mat(plant.B)} (n = {plant.n}, "
        f"m = {plant.m}); the controller works in its canonical form (controllability indices "
        f"{', '.join(str(i) for i in canon.indices)}, cond(T) = {canon.cond_T:.3g}{order}): "
        "z = T^-1 y, v = K(V) z, u = F z + G v applied to the real plant." + warn
    )


def _channel_lines(cfg) -> list[str]:
    """Setup lines for the optional perturbation channels a sweep switches on."""
    on = cfg.channels
    if not on:
        return []
    lines = [
        f"- **Perturbation channels on**: {', '.join(on)} (hyperjax.engine.channels; with "
        "any of them "
        "on, the applied input is held over each integration step)."
    ]
    unc = cfg.plant.uncertainty
    if "uncertainty" in on:
        lines.append(
            f"- **Model uncertainty**: simulated plant (A + dA, B x input gain), "
            f"dA = uncertainty_scale x (delta_A = {unc.delta_A} + U(-box, box) per trajectory, "
            f"box = {unc.box}); the controller keeps the nominal design."
        )
    if "state_disturbance" in on and "state_disturbance_direction" not in cfg.given_axes:
        d = cfg.levels("state_disturbance_direction")[0]
        lines.append(f"- **State disturbance direction**: {d} (e_n, the default).")
    return lines


def _floor_section(results: pd.DataFrame) -> list[str]:
    """Markdown lines on Remark 1's Vmin floor: who reaches it, when, with which gain."""
    if "floor_time" not in results or not (results["solver"] == "paper").any():
        return []
    ok = results[(results["solver"] == "paper") & ~results["diverged"].astype(bool)]
    keys = ["controller", *(["design"] if ok["design"].nunique() > 1 else []), "v_min"]
    keys += ["steps_per_update"]
    rows = []
    for key, g in ok.groupby(keys, sort=False, dropna=False):
        k = dict(zip(keys, key, strict=True))
        hit = g[np.isfinite(g["floor_time"])]
        rows.append(
            [
                CONTROLLER_SHORT.get(k["controller"], k["controller"]),
                *([str(k["design"])] if "design" in k else []),
                f"{k['v_min']:g}",
                solver_label("paper", k["steps_per_update"]),
                f"{len(hit)}/{len(g)}",
                _fmt(float(np.median(hit["floor_time"]))) if len(hit) else "-",
                _fmt(float(np.median(hit["floor_gain"]))) if len(hit) else "-",
                _fmt(float(np.median(hit["floor_fraction"]))) if len(hit) else "-",
            ]
        )
    header = [
        "controller",
        *(["design"] if "design" in keys else []),
        "Vmin",
        "solver",
        "reach the floor",
        "median time [s]",
        "gain l there",
        "median fraction of the run",
    ]
    return [
        "## Remark 1's floor",
        "",
        "With the paper solver V cannot go below Vmin: from the first time the held V sits "
        "there (`floor_time`) the ILF controller is a fixed-gain linear loop with the gain "
        "`floor_gain` (rho(Vmin) for HE, 1/Vmin for FT) for the `floor_fraction` of the run. Over "
        "every grid point (non-diverged trajectories; time, gain and fraction over those that "
        "reach it):",
        "",
        markdown_table(header, rows),
        "",
    ]


def _slope_fit(h: np.ndarray, groups: list[np.ndarray], rng) -> tuple[float, float, float]:
    """Least-squares slope of ln(median) on ln h and a 95% bootstrap interval (trajectories
    resampled within each level, 200 resamples)."""
    x = np.log(h)
    y = np.log([np.median(g) for g in groups])
    slope = float(np.polyfit(x, y, 1)[0])
    boot = []
    for _ in range(200):
        yy = np.log([np.median(rng.choice(g, size=len(g))) for g in groups])
        boot.append(np.polyfit(x, yy, 1)[0])
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return slope, float(lo), float(hi)


def _implementation_header(extra) -> list[str]:
    """The leading columns of an implementation table, matching ``_implementation_cells``."""
    return [
        "controller",
        "V solver",
        "implementation",
        "mu",
        "noise power",
        "delay [s]",
        *(AXES[a].title for a in extra),
    ]


def _implementation_cells(k, mu, extra) -> list[str]:
    """The leading cells of an implementation table's row: the loop and its context levels."""
    return [
        CONTROLLER_SHORT.get(k["controller"], k["controller"]),
        solver_label(k["solver"], k["steps_per_update"]),
        k["sampling"],
        f"{mu:g}",
        f"{k['noise_power']:g}",
        f"{k['delay']:g}",
        *(f"{k[a]:g}" for a in extra),
    ]


def _implementation_section(
    results: pd.DataFrame, margins: pd.DataFrame | None = None, plots: Path | None = None
) -> tuple[list[str], list[Path]]:
    """Markdown lines (and the figure written into ``plots``): tail |x| against the sampling
    period per implementation (held inputs), the chattering table, the log-log figure and the
    bisected sampling margins."""
    held = results[results["sampling"].isin(HELD)]
    # the predictions are the proportional laws': rows with integral action are left out
    with_integral = "integral" in held.columns and held["integral"].astype(bool).any()
    if with_integral:
        held = held[~held["integral"].astype(bool)]
    if held.empty or held["sampling_period"].nunique() < 3:
        return [], []
    ok = held[~held["diverged"].astype(bool)]
    # every other swept axis is a key of its own: a curve in h never pools its levels
    fixed = ["noise_power", "delay"]
    extra = [
        a
        for a in AXES
        if a in ok.columns and a not in (*fixed, "sampling_period") and ok[a].nunique() > 1
    ]
    keys = ["controller", "solver", "steps_per_update", "sampling", "mu", *fixed, *extra]
    rows = []
    for key, g in ok.groupby(keys, sort=False, dropna=False):
        k = dict(zip(keys, key, strict=True))
        rng = _stream("tail", key)
        by_h = sorted(g.groupby("sampling_period"), key=lambda kv: kv[0])
        h = np.array([v for v, _ in by_h])
        tails = [np.asarray(d["tail_max_norm"], dtype=float) for _, d in by_h]
        if len(h) < 3 or any(np.any(t <= 0) for t in tails):
            continue
        med = np.array([np.median(t) for t in tails])
        slope, lo, hi = _slope_fit(h, tails, rng)
        local = np.diff(np.log(med)) / np.diff(np.log(h))
        homogeneous = CONTROLLERS[k["controller"]].uses_v
        if not homogeneous and k["sampling"] != "zoh":
            continue  # the linear law: one row (zoh) shows its tail against h
        one_regime = np.ptp(local) <= SLOPE_SPREAD
        if k["sampling"] == "zoh" and homogeneous:
            pred = 1.0 / k["mu"]
            if k["noise_power"] > 0 or k["delay"] > 0:
                # the prediction is for the noise-free, undelayed residual set
                prediction = f"{pred:.3g}: n/a (noise or delay in the loop)"
            elif not one_regime:
                prediction = f"{pred:.3g}: indeterminate (mixed regimes)"
            elif lo - 0.05 <= pred <= hi + 0.05:
                prediction = f"{pred:.3g}: matches"
            else:
                prediction = f"{pred:.3g}: differs (not the residual set)"
        elif homogeneous:
            prediction = "none derived" + ("" if one_regime else " (mixed regimes)")
        else:
            prediction = "n/a (linear law)"
        rows.append(
            [
                *_implementation_cells(k, k["mu"], extra),
                _fmt(med[0]),
                _fmt(med[-1]),
                f"{slope:.3g} [{lo:.3g}, {hi:.3g}]",
                ", ".join(f"{v:.2g}" for v in local),
                prediction,
            ]
        )
    if not rows:
        return [], []
    chattering = _chattering_lines(ok, keys, extra) if "chattering_index" in ok.columns else []
    header = [
        *_implementation_header(extra),
        f"tail max |x| at h = {h[0]:g} s",
        f"at h = {h[-1]:g} s",
        "slope in h [95% CI]",
        "local slopes",
        "explicit prediction 1/mu: verdict",
    ]
    written, figure = [], []
    if plots is not None and "tail_amplitude_x1" in ok.columns:
        path = plots / "implementations.png"
        if plot_implementations(ok, path):
            written.append(path)
            figure = _figure_lines(ok)
    lines = [
        "## Implementations against the sampling period",
        "",
        "Median tail max |x| over the tail window for each held implementation (zoh: explicit, "
        "u_k = u(x_k); semi_implicit, implicit, consistent: hyperjax.engine.implementations) "
        "against the "
        "sampling period h, with the least-squares slope of ln(median) on ln h, its bootstrap "
        "interval, and the local slopes between neighbouring levels. For the explicit scheme the "
        "homogeneity of degree -mu predicts a residual set that scales with the dilation, "
        "|x_i| ~ h^(r_i / mu) with r_i = 1 + (n - i) mu, so |x| (dominated by x_n, r_n = 1) "
        "~ h^(1/mu); it applies only where the tail is that residual set, i.e. the loop has "
        "settled within the horizon and no noise or delay dominates it. The verdict is 'matches' "
        f"when the local slopes differ by at most {SLOPE_SPREAD:g} (one regime) and the "
        "prediction lies within "
        "0.05 of the interval; 'indeterminate' when the levels straddle a change of regime; "
        "'differs' when one regime holds another slope without noise or delay in the loop (a "
        "transient that has not settled within the horizon, about 0); 'n/a' where noise or "
        "delay is in the loop (a noise floor holds a slope of about 0.5). No prediction is derived "
        "here for the implicit schemes; the linear law is shown once (zoh)."
        + (
            " Rows with integral action are left out (the predictions are the proportional "
            "laws'; the integral section has them)."
            if with_integral
            else ""
        ),
        "",
        markdown_table(header, rows),
        "",
        *chattering,
        *figure,
        *_margin_lines(margins),
    ]
    return lines, written


# the held implementations, in the order of their columns in the figure
HELD = ("zoh", "semi_implicit", "implicit", "consistent")


def _explicit_prediction(mu: float, n: int) -> list[float]:
    """The explicit scheme's exponents r_i / mu of tail |x_i| against h (MATH.md point 11)."""
    return [(1 + (n - i) * mu) / mu for i in range(1, n + 1)]


def _figure_curves(ok: pd.DataFrame):
    """Yield (implementation, controller, mu, column, h [k], medians [k], curve) of the
    noise-free, undelayed trajectories: tail |x_i| per component and the chattering index."""
    clean = ok[(ok["noise_power"] == 0) & (ok["delay"] == 0)]
    columns = sorted(c for c in ok.columns if c.startswith("tail_amplitude_x"))
    columns.append("chattering_index")
    for impl in HELD:
        for (ctrl, mu), g in clean[clean["sampling"] == impl].groupby(["controller", "mu"]):
            if not CONTROLLERS[ctrl].uses_v:
                continue
            by_h = sorted(g.groupby("sampling_period"), key=lambda kv: kv[0])
            if len(by_h) < 3:
                continue
            h = np.array([v for v, _ in by_h])
            for col in columns:
                c = _curve(by_h, col, _stream("figure", impl, ctrl, mu, col))
                if c is not None:
                    yield impl, ctrl, float(mu), col, h, c


def _visible_range(h: np.ndarray, local: np.ndarray, pred: float, tol: float = 0.25) -> str:
    """The h interval over which neighbouring-level slopes lie within tol of pred."""
    good = np.abs(local - pred) <= tol
    if not good.any():
        return "at none of the tested levels"
    # the longest run of consecutive intervals that agree
    best, start = (0, 0), None
    for i, ok_i in enumerate([*good, False]):
        if ok_i and start is None:
            start = i
        elif not ok_i and start is not None:
            best = max(best, (i - start, start))
            start = None
    length, first = best
    return f"over h = {h[first]:g} to {h[first + length]:g} s"


def plot_implementations(ok: pd.DataFrame, path: Path) -> bool:
    """Plot tail max |x_i| and the chattering index against h, log-log, one column per held
    implementation, without noise or delay; fitted slopes [95% CI] in the legends and the
    explicit scheme's homogeneity prediction h^(r_i / mu) as dotted lines."""
    curves = list(_figure_curves(ok))
    if not curves:
        return False
    rows = list(dict.fromkeys(col for *_, col, _, _ in curves))
    impls = [i for i in HELD if any(c[0] == i for c in curves)]
    n = sum(r.startswith("tail_amplitude_x") for r in rows)
    fig, axes = subplots(
        len(rows),
        len(impls),
        figsize=(4.6 * len(impls), 2.9 * len(rows)),
        squeeze=False,
        layout="constrained",
    )
    lines = {key: j for j, key in enumerate(dict.fromkeys((c[1], c[2]) for c in curves))}
    for impl, ctrl, mu, col, h, c in curves:
        ax = axes[rows.index(col), impls.index(impl)]
        j = lines[(ctrl, mu)]
        label = (
            f"{CONTROLLER_SHORT.get(ctrl, ctrl)} mu={mu:g}: {_slope(c['slope'])} "
            f"[{_slope(c['lo'])}, {_slope(c['hi'])}]"
        )
        ax.plot(
            h,
            c["med"],
            color=CONTROLLER_COLORS.get(ctrl),
            linestyle=_LINESTYLES[j % len(_LINESTYLES)],
            marker=_MARKERS[j % len(_MARKERS)],
            markersize=4,
            label=label,
        )
        if impl == "zoh" and col.startswith("tail_amplitude_x") and ctrl == "finite_time":
            i = int(col.removeprefix("tail_amplitude_x"))
            pred = _explicit_prediction(mu, n)[i - 1]
            # anchored at the largest h, where the residual set is largest
            ax.plot(
                h,
                c["med"][-1] * (h / h[-1]) ** pred,
                color="0.4",
                linestyle=":",
                label=f"h^{pred:.3g} (r_{i}/mu, mu={mu:g})",
            )
    for r, col in enumerate(rows):
        for k, impl in enumerate(impls):
            ax = axes[r, k]
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=6, loc="best")
            if r == 0:
                ax.set_title(impl)
            if r == len(rows) - 1:
                ax.set_xlabel("sampling period h [s]")
            if k == 0:
                ax.set_ylabel(
                    "chattering index [1/s]"
                    if col == "chattering_index"
                    else f"tail max |x_{col.removeprefix('tail_amplitude_x')}|"
                )
    _save(fig, path)
    return True


def _figure_lines(ok: pd.DataFrame) -> list[str]:
    """The figure, the derivation of its dotted lines and where each one is seen."""
    n = sum(c.startswith("tail_amplitude_x") for c in ok.columns)
    seen = []
    for impl, ctrl, mu, col, h, c in _figure_curves(ok):
        if impl != "zoh" or not col.startswith("tail_amplitude_x"):
            continue
        i = int(col.removeprefix("tail_amplitude_x"))
        pred = _explicit_prediction(mu, n)[i - 1]
        seen.append(
            f"{CONTROLLER_SHORT.get(ctrl, ctrl)} mu = {mu:g} x_{i}: slope "
            f"{_slope(c['slope'])} [{_slope(c['lo'])}, {_slope(c['hi'])}] against {pred:.3g}, "
            f"local slopes {', '.join(f'{v:.2g}' for v in c['local'])}; within 0.25 of it "
            f"{_visible_range(h, c['local'], pred)}"
        )
    return [
        "### Tail amplitude and chattering against h, log-log",
        "",
        "![implementations](plots/implementations.png)",
        "",
        "Medians without noise or delay (FT and HE, every mu), one column per implementation: "
        "tail max |x_i| per component and the chattering index against h; the legends give "
        "the fitted slope and its 95% bootstrap interval; a curve with a tail at exactly 0 (a "
        "trajectory at numerical zero) has no log-log line and is left out. The dotted lines "
        "are the explicit "
        "scheme's homogeneity prediction |x_i| ~ h^(r_i / mu), r_i = 1 + (n - i) mu, anchored "
        "at the largest h. Derivation: the FT loop is homogeneous of degree -mu, so if x(t) is "
        "a solution under an input held over h, D(l) x(l^-mu t) is a solution under the input "
        "held over l^mu h (D(l) A = l^mu A D(l), D(l) B u(x) = l^mu B u(D(l) x)); the "
        "explicit scheme's residual set at h is therefore D(h^(1/mu)) applied to its set at "
        "h = 1, |x_i| = c_i h^(r_i / mu). It is seen only where the tail window "
        "is that residual set: the transient has reached it within the horizon (the time to "
        "reach it from x0 is bounded, so h must be large enough for the set to lie above "
        "where the transient is at the tail) and no noise or delay sets the tail instead. "
        "Where the explicit curves follow it (local slopes between neighbouring levels within "
        "0.25 of r_i / mu):",
        "",
        *(f"- {line}." for line in seen),
        "",
    ]


def _margin_lines(margins: pd.DataFrame | None) -> list[str]:
    """The bisected sampling margins (hyperjax.studies.sweep.sampling_margins) as a table."""
    if margins is None or margins.empty:
        return []
    rows = [
        [
            CONTROLLER_SHORT.get(r.controller, r.controller),
            r.solver,
            r.sampling,
            f"{r.mu:g}",
            {"found": _fmt(r.margin_s), "beyond": f">= {r.margin_s:g}"}.get(r.status, "none"),
            f"[{r.bracket_low_s:g}, {r.bracket_high_s:g}]",
            r.status,
            str(int(r.rollouts)),
        ]
        for r in margins.itertuples(index=False)
    ]
    header = [
        "controller",
        "V solver",
        "implementation",
        "mu",
        "sampling margin h [s]",
        "bracket [s]",
        "status",
        "rollouts",
    ]
    threshold = float(margins["threshold"].iloc[0])
    return [
        "### Sampling margins by bisection",
        "",
        "The largest sampling period at which each implementation still converges, by the "
        "batched bisection of the delay margins (hyperjax.analysis.margins.bisect, on whole "
        "steps of dt, 3 geometric levels per round, 3 rounds after both ends) from the "
        "smallest tested h to 4x the largest, without noise or delay, from every x0 of the "
        "grid. It is an amplitude-threshold margin: converged means tail max |x| <= "
        f"{threshold:g} and no divergence within the horizon, so for the homogeneous loops it "
        "is the h at which the residual set (or the slower transient) reaches the threshold, "
        "not a loss of stability; status 'beyond': even 4x the largest h converges, 'none': "
        "the smallest fails. For the linear law it approaches the held loop's stability limit"
        " (the spectral radius of its discrete loop reaching 1) from below as the horizon "
        "grows (tests/test_sweep.py).",
        "",
        markdown_table(header, rows),
        "",
    ]


def _curve(by_h: list, column: str, rng) -> dict | None:
    """Medians of one metric against h, the fitted slope, its interval and the local slopes;
    None where a median is not positive and finite (no log-log slope)."""
    h = np.array([v for v, _ in by_h])
    groups = [np.asarray(d[column], dtype=float) for _, d in by_h]
    if any(np.any(~np.isfinite(g) | (g <= 0)) for g in groups):
        return None
    med = np.array([np.median(g) for g in groups])
    slope, lo, hi = _slope_fit(h, groups, rng)
    local = np.diff(np.log(med)) / np.diff(np.log(h))
    return {"med": med, "slope": slope, "lo": lo, "hi": hi, "local": local}


def _verdict(c: dict | None, pred: float | None) -> str:
    """The homogeneity prediction against a fitted slope, as the tail |x| table decides it."""
    if c is None:
        return "-"
    one_regime = np.ptp(c["local"]) <= SLOPE_SPREAD
    if pred is None:
        return "none derived" + ("" if one_regime else " (mixed regimes)")
    if not one_regime:
        return f"{pred:.3g}: indeterminate"
    if c["lo"] - 0.05 <= pred <= c["hi"] + 0.05:
        return f"{pred:.3g}: matches"
    return f"{pred:.3g}: differs"


def _slope(x: float) -> str:
    """A slope to 3 decimals at most (a flat curve's 1e-16 of rounding reads 0)."""
    return f"{round(x, 3) + 0.0:.3g}"


def _slope_text(c: dict | None) -> str:
    if c is None:
        return "-"
    return f"{_slope(c['slope'])} [{_slope(c['lo'])}, {_slope(c['hi'])}]"


def _chattering_lines(ok: pd.DataFrame, keys: list[str], extra: list[str]) -> list[str]:
    """Markdown lines: chattering index, tail max |u| and tail |x_i| against h per held
    implementation (the optional metrics chattering_index, tail_max_abs_u, tail_amplitude),
    with fitted slopes beside the explicit scheme's homogeneity predictions."""
    states = [c for c in ok.columns if c.startswith("tail_amplitude_x")]
    rows, curves = [], {}
    for key, g in ok.groupby(keys, sort=False, dropna=False):
        k = dict(zip(keys, key, strict=True))
        rng = _stream("implementation", key)
        homogeneous = CONTROLLERS[k["controller"]].uses_v
        if not homogeneous and k["sampling"] != "zoh":
            continue  # the linear law: one row (zoh), as in the tail |x| table
        by_h = sorted(g.groupby("sampling_period"), key=lambda kv: kv[0])
        if len(by_h) < 3:
            continue
        h = np.array([v for v, _ in by_h])
        mu = k["mu"]
        explicit = k["sampling"] == "zoh" and homogeneous
        chat = _curve(by_h, "chattering_index", rng)
        umax = _curve(by_h, "tail_max_abs_u", rng)
        comps = [_curve(by_h, c, rng) for c in states]
        n = len(states)
        # u has weight r_n - mu = 1 - mu; one switch of size |u| per sample: variation / s ~ |u| / h
        pred_u, pred_c = ((1 - mu) / mu, (1 - 2 * mu) / mu) if explicit else (None, None)
        # the predictions hold in the residual set only: where tail |x| scales as h^(1/mu)
        settled = explicit and _verdict(_curve(by_h, "tail_max_norm", rng), 1 / mu).endswith(
            "matches"
        )
        pred_x = [(1 + (n - i) * mu) / mu for i in range(1, n + 1)]
        curves[tuple(key)] = (k, h, chat, umax)

        def verdict(c, pred, homogeneous=homogeneous, explicit=explicit, settled=settled):
            if not homogeneous:
                return "n/a (linear law)"
            if not explicit:
                return _verdict(c, None)
            return _verdict(c, pred) if settled else "n/a: the tail is not the residual set"

        rows.append(
            [
                *_implementation_cells(k, mu, extra),
                _fmt(chat["med"][0]) if chat else "-",
                _fmt(chat["med"][-1]) if chat else "-",
                _slope_text(chat),
                verdict(chat, pred_c),
                _fmt(umax["med"][0]) if umax else "-",
                _fmt(umax["med"][-1]) if umax else "-",
                _slope_text(umax),
                verdict(umax, pred_u),
                ", ".join("-" if c is None else _slope(c["slope"]) for c in comps),
                ", ".join(f"{p:.2g}" for p in pred_x) if settled else "-",
            ]
        )
    if not rows:
        return []
    header = [
        *_implementation_header(extra),
        f"chattering index [1/s] at h = {h[0]:g} s",
        f"at h = {h[-1]:g} s",
        "slope in h [95% CI]",
        "prediction (1 - 2 mu)/mu: verdict",
        f"tail max |u| at h = {h[0]:g} s",
        f"at h = {h[-1]:g} s",
        "slope in h [95% CI]",
        "prediction (1 - mu)/mu: verdict",
        "slopes of tail max |x_i| (i = 1..n)",
        "prediction r_i / mu",
    ]
    return [
        "### Chattering and the input against the sampling period",
        "",
        "The chattering index is the total variation of the applied u per second over the tail "
        "window (`chattering_index`), beside the tail max |u| (`tail_max_abs_u`) and the slopes "
        "of the tail max of each state component (`tail_amplitude_x<i>`); medians over the "
        "trajectories, slopes fitted as in the table above (bootstrap intervals, verdicts by "
        "the same rule). For the explicit scheme the residual set scales with the dilation: u "
        "has the weight r_n - mu = 1 - mu, so tail |u| ~ h^((1 - mu)/mu), and a limit cycle "
        "that switches u by about |u| at every sample varies it by |u| / h per second, so the "
        "index ~ h^((1 - 2 mu)/mu) (0 at mu = 0.5, 3 at mu = 0.2); tail |x_i| ~ h^(r_i / mu). "
        "They hold where the tail is that residual set (no noise or delay dominating it, the "
        "transient settled within the horizon).",
        "",
        markdown_table(header, rows),
        "",
        *_chattering_sentences(curves, keys),
        *_zero_lines(ok),
    ]


def _zero_lines(ok: pd.DataFrame) -> list[str]:
    """One line: how many noise-free, undelayed trajectories reach numerical zero (zero_time)
    per controller and implementation, and their median time."""
    if "zero_time" not in ok.columns:
        return []
    clean = ok[(ok["noise_power"] == 0) & (ok["delay"] == 0)]
    parts = []
    for (ctrl, impl), g in clean.groupby(["controller", "sampling"], sort=False):
        hit = g["zero_time"][np.isfinite(g["zero_time"])]
        when = f", median {_fmt(float(np.median(hit)))} s" if len(hit) else ""
        parts.append(f"{CONTROLLER_SHORT.get(ctrl, ctrl)} {impl} {len(hit)}/{len(g)}{when}")
    if not parts:
        return []
    return [
        f"Numerical zero (|x| <= {ZERO_THRESHOLD:g}, `zero_time`) without noise or delay, "
        "trajectories that reach it over every h and mu: " + "; ".join(parts) + ".",
        "",
    ]


def _chattering_sentences(curves: dict, keys: list[str]) -> list[str]:
    """One line per mu, noise level and implementation (no delay, the first solver): FT
    against HE, the chattering index and tail max |u| at the smallest and largest h."""
    lines = []
    pairs = {}
    for key, (k, h, chat, umax) in curves.items():
        if k["delay"] != 0 or k["controller"] not in ("finite_time", "hyperexponential"):
            continue
        # NaN (steps_per_update of exact V) is not equal to itself: None pairs the keys
        rest = tuple(
            None if pd.isna(v) else v
            for name, v in zip(keys, key, strict=True)
            if name != "controller"
        )
        pairs.setdefault(rest, {})[k["controller"]] = (k, h, chat, umax)
    for pair in pairs.values():
        if len(pair) < 2:
            continue
        (k, h, ft_c, ft_u), (_, _, he_c, he_u) = pair["finite_time"], pair["hyperexponential"]
        if None in (ft_c, he_c, ft_u, he_u):
            continue

        def ends(c):
            return f"{_fmt(c['med'][0])} -> {_fmt(c['med'][-1])} (slope {_slope(c['slope'])})"

        lines.append(
            f"- mu = {k['mu']:g}, noise power {k['noise_power']:g}, {k['sampling']}: chattering "
            f"index from h = {h[0]:g} s to {h[-1]:g} s FT {ends(ft_c)}, HE {ends(he_c)} 1/s "
            f"(HE/FT {he_c['med'][0] / ft_c['med'][0]:.3g} and "
            f"{he_c['med'][-1] / ft_c['med'][-1]:.3g}); tail max |u| FT {ends(ft_u)}, "
            f"HE {ends(he_u)}."
        )
    if not lines:
        return []
    return ["FT against HE without delay (medians; the first -> last tested h):", "", *lines, ""]


# an estimation error counts toward an exponent fit only this far above its noise-free floor
FLOOR_FACTOR = 10.0


def _noise_std(df: pd.DataFrame) -> pd.Series:
    """Per-sample standard deviation of the measurement noise: sqrt(power / t_c)."""
    return np.sqrt(df["noise_power"] / df["noise_sample_time"])


def _output_feedback_section(results: pd.DataFrame, cfg) -> list[str]:
    """Markdown lines: state against output feedback per controller and observer, noise
    amplification exponents of each observer's estimate, the best pairing per noise level."""
    if "observer" not in results.columns or results["observer"].nunique() < 2:
        return []
    df = results.copy()
    df["noise_std"] = _noise_std(df)
    observers = {o.label: o for o in cfg.observers}
    n = cfg.plant.n
    nominal = np.ones(len(df), dtype=bool)
    for axis in ("delay", "sampling_period", "estimate_fraction"):
        if axis in df.columns:
            nominal &= df[axis] == df[axis].min()
    nom = df[nominal]
    stds = sorted(nom["noise_std"].unique())
    lines = ["## Output feedback", ""]
    # 1. what each controller loses going from state to output feedback
    rows = []
    for (ctrl, obs), g in nom.groupby(["controller", "observer"], sort=False):
        med = g.groupby("noise_std")["tail_max_norm"].median()
        div = int(g["diverged"].astype(bool).sum())
        rows.append(
            [CONTROLLER_SHORT.get(ctrl, ctrl), obs, *(_fmt(med.get(e)) for e in stds), f"{div}"]
        )
    lines += [
        "Median tail max |x| per controller and estimator at the nominal delay, sampling period "
        "and initial estimate (their smallest levels), against the noise std eta = "
        "sqrt(power / t_c) of the measured output; 'state' is state feedback with noise on every "
        "state (the output matrix does not apply to it). Diverged runs are counted, not pooled.",
        "",
        markdown_table(
            ["controller", "estimator", *(f"eta = {e:.3g}" for e in stds), "diverged"], rows
        ),
        "",
    ]
    # 2. noise amplification exponents of the estimate, per component
    rows = []
    for (ctrl, obs), g in nom.groupby(["controller", "observer"], sort=False):
        o = observers.get(obs)
        if o is None or o.kind == "state":
            continue
        nu = 0.0 if o.kind == "luenberger" else float(o.nu)
        for i in range(n):
            col = f"estimation_tail_max_x{i + 1}"
            if col not in g.columns:
                continue
            live = g[~g["diverged"].astype(bool)]
            floor = (
                live[live["noise_std"] == 0][col].median()
                if (live["noise_std"] == 0).any()
                else 0.0
            )
            levels = []
            for e, d in sorted(
                live[live["noise_std"] > 0].groupby("noise_std"), key=lambda kv: kv[0]
            ):
                vals = np.asarray(d[col], dtype=float)
                if np.median(vals) > FLOOR_FACTOR * floor and np.all(vals > 0):
                    levels.append((e, vals))
            g_i = 1.0 + i * nu  # chain observed from x1 (the study's plants)
            bounded, white = g_i, 2.0 * g_i / (2.0 - nu)
            if len(levels) < 3:
                fit, local, verdict = "too few levels above the floor", "", "indeterminate"
            else:
                eta = np.array([e for e, _ in levels])
                rng = _stream("estimate", ctrl, obs, i)
                slope, lo, hi = _slope_fit(eta, [v for _, v in levels], rng)
                med = np.array([np.median(v) for _, v in levels])
                loc = np.diff(np.log(med)) / np.diff(np.log(eta))
                fit, local = f"{slope:.3g} [{lo:.3g}, {hi:.3g}]", ", ".join(f"{v:.2g}" for v in loc)
                near_b = lo - 0.03 <= bounded <= hi + 0.03
                near_w = lo - 0.03 <= white <= hi + 0.03
                if np.ptp(loc) > SLOPE_SPREAD:
                    verdict = "indeterminate (mixed regimes)"
                elif near_b and bounded == white:
                    # nu = 0 (a linear observer): the two regimes predict the same exponent
                    verdict = f"matches {bounded:.3g} (both regimes predict it)"
                elif near_b and near_w:
                    verdict = "indeterminate (both within the interval)"
                elif near_b:
                    verdict = "bounded-noise regime"
                elif near_w:
                    verdict = "white-noise regime"
                else:
                    verdict = "neither"
            rows.append(
                [
                    CONTROLLER_SHORT.get(ctrl, ctrl),
                    obs,
                    f"x{i + 1}",
                    _fmt(floor),
                    fit,
                    local,
                    f"{bounded:.3g}",
                    f"{white:.3g}",
                    verdict,
                ]
            )
    if rows:
        lines += [
            "Noise amplification of the estimate: the slope of ln(median tail max |x_hat_i - "
            "x_i|) on ln eta with a 95 % bootstrap interval, over the noise levels whose median "
            f"lies {FLOOR_FACTOR:g}x above the noise-free floor (the discretisation's own "
            "residual), and the local slopes between them. Predictions for a homogeneous "
            "observer of degree nu with weights g_i = 1 + (i - 1) nu (y = x1; nu = 0 for the "
            "linear observer): bounded noise varying on the observer's time scale gives "
            "|x_hat_i - x_i| ~ eta^(g_i) (Levant's accuracy); noise white relative to it (held "
            "t_c, intensity eta^2 t_c) gives eta^(2 g_i / (2 - nu)). The verdict names the "
            "regime whose prediction lies within 0.03 of the interval, 'indeterminate' when "
            "both do or the local slopes differ by more than 0.5.",
            "",
            markdown_table(
                [
                    "controller",
                    "observer",
                    "component",
                    "noise-free floor",
                    "slope [95% CI]",
                    "local slopes",
                    "bounded eta^g_i",
                    "white eta^(2 g_i/(2 - nu))",
                    "verdict",
                ],
                rows,
            ),
            "",
        ]
    # 3. the best pairing at each noise level
    rows = []
    for e in stds:
        at = nom[nom["noise_std"] == e]
        med = at.groupby(["controller", "observer"])["tail_max_norm"].median()
        out = at[at["observer"] != "state"].groupby(["controller", "observer"])
        med_out = out["tail_max_norm"].median()
        if med_out.empty:
            continue
        (ctrl, obs), best = med_out.idxmin(), med_out.min()
        rows.append(
            [f"{e:.3g}", f"{CONTROLLER_SHORT.get(ctrl, ctrl)} + {obs}", _fmt(best), _fmt(med.min())]
        )
    if rows:
        lines += [
            "Best output-feedback pairing per noise level (smallest median tail max |x| at the "
            "nominal levels), beside the best of all rows including state feedback:",
            "",
            markdown_table(
                ["eta", "best controller + observer", "its tail max |x|", "best overall"], rows
            ),
            "",
        ]
    return lines


# the first-passage threshold whose time the integral-action section reports
SETTLING_EPS = 1e-4


def _integral_section(results: pd.DataFrame) -> list[str]:
    """Markdown lines on integral action: tail |x| and first passage against the disturbance.

    Only for a study with the integral column (``simulation.integral``). One table per
    condition present in the grid: the clean constant disturbance, then each perturbation
    (ramp, slow sinusoid, noise, saturation) switched on alone; rows controller x integral, columns
    the constant disturbance's levels, entries the median tail max |x| over seeds and x0.
    """
    if "integral" not in results.columns or "input_disturbance" not in results.columns:
        return []
    ok = results[~results["diverged"].astype(bool)]
    others = {
        "input_disturbance_slope": ("a ramp on (slope {v:g} per s)", "max"),
        "input_disturbance_amplitude": ("the slow sinusoid on (amplitude {v:g})", "max"),
        "noise_power": ("measurement noise on (power {v:g})", "max"),
        "u_max": ("saturation on (|u| <= {v:g})", "min"),
    }
    present = {a: spec for a, spec in others.items() if a in ok.columns}
    neutral = {a: (np.inf if a == "u_max" else 0.0) for a in present}
    settle = f"first_hit_time_{SETTLING_EPS:g}"
    levels = sorted(ok["input_disturbance"].unique())

    def table(rows_df, metric):
        rows = []
        for (ctrl, on), g in rows_df.groupby(["controller", "integral"], sort=False):
            label = f"{CONTROLLER_SHORT.get(ctrl, ctrl)} {'PI' if on else 'P'}"
            cells = [
                _fmt(float(np.median(g[g["input_disturbance"] == d][metric])))
                if (g["input_disturbance"] == d).any()
                else "-"
                for d in levels
            ]
            rows.append([label, *cells])
        return markdown_table(["controller", *(f"d = {d:g}" for d in levels)], rows)

    def only(axis=None):
        mask = np.ones(len(ok), dtype=bool)
        for a in present:
            if a != axis:
                mask &= ok[a].to_numpy(dtype=float) == neutral[a]
        return ok[mask]

    clean = only()
    lines = [
        "## Integral action",
        "",
        "PI: u = u_P + v, v' = u_i (hyperjax.core.integral; Ki = -B'P, conditional integration "
        "while the actuator saturates the way u_i pushes); P: the proportional law alone. "
        "Steady-state error is the median max |x| over the tail window, the first-passage time "
        f"the first time |x| <= {SETTLING_EPS:g} (inf: never; a loop may leave that ball again, "
        "as its tail max shows). Constant disturbance d alone:",
        "",
        table(clean, "tail_max_norm"),
        "",
    ]
    if settle in clean.columns:
        lines += [f"First-passage time [s] to |x| <= {SETTLING_EPS:g}:", "", table(clean, settle)]
        lines += [""]
    for axis, (title, pick) in present.items():
        values = ok[axis].to_numpy(dtype=float)
        away = values[values != neutral[axis]]
        if not away.size:
            continue
        level = float(away.max() if pick == "max" else away.min())
        part = only(axis)
        part = part[part[axis].to_numpy(dtype=float) == level]
        lines += [f"With {title.format(v=level)}:", "", table(part, "tail_max_norm"), ""]
        if axis == "noise_power":
            pi = part[part["integral"].astype(bool)]
            per_d = pi.groupby(["controller", "input_disturbance"], sort=False)["tail_rms_norm"]
            spread = [
                f"{CONTROLLER_SHORT.get(c, c)} "
                + ", ".join(f"{_fmt(float(v))} (d = {d:g})" for (_, d), v in m.items())
                for c, m in per_d.median().groupby(level=0, sort=False)
            ]
            lines += [
                "Median tail RMS |x| with integral action (PI) under this noise, per "
                f"disturbance level: {'; '.join(spread)}. Where it grows with d the "
                "disturbance, not the noise, sets the tail.",
                "",
            ]
    return lines


# the levels of V at which the upgrade section compares the ILF law's gain with the user's K
UPGRADE_GAIN_LEVELS = (1.0, 1e-2, 1e-4, 1e-6, 1e-8)


def _upgrade_gain_ratio(family: str, gains, v: float) -> float:
    """Return |l^(delta - w_n) K D_w(l)|_2 / |K|_2 of ``family`` on the level set V = v <= 1."""
    import jax.numpy as jnp

    from hyperjax.core.controllers import apply_level, gain_level

    level = gain_level(CONTROLLERS[family].family, jnp.log(v), jnp.asarray(False), gains)
    n = gains.P.shape[0]
    cols = [np.atleast_1d(np.asarray(apply_level(level, jnp.eye(n)[j], gains))) for j in range(n)]
    K = np.atleast_2d(np.asarray(gains.K) * float(gains.gain_scale))
    return float(np.linalg.norm(np.stack(cols, axis=-1), 2) / np.linalg.norm(K, 2))


def _upgrade_section(result: SweepResult) -> list[str]:
    """Markdown lines for studies that upgrade a user's linear gain (design.upgrade): the
    unperturbed response of each upgraded law beside the user's linear one, and how much the
    ILF law's gain grows below the nominal level set V = 1, where it equals K x."""
    plan, results = result.plan, result.results
    upgrades = [
        (label, g)
        for (label, d), g in zip(plan.designs, plan.gains, strict=True)
        if d.rate_kind == "upgrade"
    ]
    if not upgrades or "design" not in results.columns:
        return []
    ok = results[~results["diverged"].astype(bool)]
    axes = [a for a in PERTURBATION_AXES if a in ok.columns]
    first = [c for c in ok.columns if c.startswith("first_hit_time_")]
    first.sort(key=lambda c: -float(c.rsplit("_", 1)[1]))  # the loosest threshold first
    metrics = [*first, "integral_norm2", "max_abs_u", "tail_rms_norm"]
    labels = [label for label, _ in upgrades]
    rows = []
    for (label, ctrl, solver), g in ok.groupby(["design", "controller", "solver"], sort=False):
        if label not in labels:
            continue
        mask = np.ones(len(g), dtype=bool)
        for a in axes:  # the stats' rule: each axis at its baseline, not applicable counts
            base = axis_spec(a).baseline_of(g[a].dropna().unique())
            mask &= (g[a].isna() | (g[a] == base)).to_numpy()
        name = CONTROLLER_SHORT.get(ctrl, ctrl) + ("" if solver == "none" else f", {solver}")
        rows.append([label, name, *(_fmt(float(np.median(g[mask][m]))) for m in metrics)])
    families = [f for f in plan.config.controllers if f != "linear"]
    gain_rows = [
        [
            label,
            CONTROLLER_SHORT.get(f, f),
            *(_fmt(_upgrade_gain_ratio(f, g, v)) for v in UPGRADE_GAIN_LEVELS),
        ]
        for label, g in upgrades
        for f in families
    ]
    return [
        "## The upgraded laws against the linear one",
        "",
        "Unperturbed runs (every perturbation axis at its baseline), medians over seeds and x0: "
        "the upgraded FT / HE laws beside the user's linear u = K x they were built from "
        "(`linear` uses that K). first_hit_time_eps is the first time |x| <= eps (inf: not "
        "within the horizon).",
        "",
        markdown_table(["design", "controller", *metrics], rows),
        "",
        "The ILF law's gain |l^(delta - w_n) K D_w(l)| relative to |K| on the level set V = v "
        "(in the controller's canonical coordinates): 1 at V = 1, where the upgraded law is "
        "u = K x, and growing as V falls (FT: l = 1/V; HE: l = rho(V)):",
        "",
        markdown_table(
            ["design", "controller", *(f"V = {v:g}" for v in UPGRADE_GAIN_LEVELS)], gain_rows
        ),
        "",
    ]


def _divergence_section(summary: pd.DataFrame) -> list[str]:
    """Markdown lines listing where trajectories diverged (empty when none did)."""
    bad = summary[summary["n_diverged"] > 0]
    if bad.empty:
        return []
    axes = [a for a in AXES if a in summary.columns]
    # the context columns that tell the grid points apart where the study varies them
    varied = [k for k in ("design", "observer", "integral") if _multi(summary).get(k)]
    rows = []
    for _, r in bad.sort_values("n_diverged", ascending=False, kind="stable").head(20).iterrows():
        rows.append(
            [
                CONTROLLER_SHORT.get(r["controller"], r["controller"]),
                solver_label(r["solver"], r["steps_per_update"]),
                r["sampling"],
                r["integrator"],
                *[("PI" if r[k] else "P") if k == "integral" else str(r[k]) for k in varied],
                *[_fmt(r[a]) for a in axes],
                f"{int(r['n_diverged'])}/{int(r['n_trajectories'])}",
            ]
        )
    header = [
        "controller",
        "solver",
        "sampling",
        "integrator",
        *[{"observer": "estimator"}.get(k, k) for k in varied],
        *[AXES[a].label() for a in axes],
        "diverged",
    ]
    total = int(summary["n_diverged"].sum())
    return [
        "## Divergence",
        "",
        f"{total} trajectories diverged (|x| above metrics.divergence_bound or non-finite); "
        "they are excluded from every median above. The grid points with the most "
        f"divergences{' (first 20)' if len(bad) > 20 else ''}:",
        "",
        markdown_table(header, rows),
        "",
    ]


_READING = (
    "How to read this report: *unperturbed* means every perturbation axis at its baseline "
    "(no noise, no delay, the shortest sampling period, the smallest Vmin, the most STEPs per "
    "update). Medians pool seeds and initial states; diverged trajectories are counted and "
    "excluded from medians. `(r x)` after a median is its ratio to the same controller's "
    "unperturbed median. With the exact V solver and only V sampled, the finite-time and "
    "hyperexponential feedbacks are the same function inside x'Px < 1 (hyperjax MATH.md, "
    "point 1), so HE / FT = 1 there is expected: the two differ through the region x'Px >= 1 "
    "and through how V is computed in real time (the paper solver's floor and STEP budget)."
)


def write_report(result: SweepResult, overrides: Sequence[str] = ()) -> list[Path]:
    """Write the plots and report.md of a finished sweep; return the files written.

    ``overrides``: the ``--set`` values the config was loaded with, listed under the title.

    Example:
        >>> write_report(run_sweep(cfg, "results/default"))                  # doctest: +SKIP
    """
    out = Path(result.out_dir)
    cfg = result.plan.config
    degr = result.degradation
    plots = out / "plots"
    # figures of earlier runs
    for pattern in ("axis_*.png", "trace_*.png", "he_over_ft.png", "implementations.png"):
        for stale in plots.glob(pattern):
            stale.unlink()
    written: list[Path] = []
    multi = _multi(degr) if not degr.empty else {}
    axes = [a for a in PERTURBATION_AXES if (degr["axis"] == a).any()] if not degr.empty else []

    sections = [f"# {cfg.name}: finite-time vs hyperexponential degradation", ""]
    if cfg.description:
        sections += [cfg.description.strip(), ""]
    if overrides:
        sections += [f"Config overrides (--set): {', '.join(f'`{o}`' for o in overrides)}.", ""]
    # levels far outside a meaningful range (hyperjax.engine.axes): results not to be trusted
    sections += [line for w in result.warnings for line in (f"**Warning: {w}.**", "")]
    sections += ["## Setup", "", _setup(result), "", _READING, ""]

    if axes:
        sections += [
            "## Hyperexponential relative to finite time",
            "",
            "Each entry is the hyperexponential controller's median divided by the "
            "finite-time controller's at the same level and in the same context (below 1: HE's "
            f"median is the smaller one); n/a where both medians of |x| are numerical zero (<= "
            f"{ZERO_THRESHOLD:g}).",
            "",
            he_ft_table(degr, multi),
            "",
        ]
        if plot_he_over_ft(degr, plots / "he_over_ft.png"):
            written.append(plots / "he_over_ft.png")
            sections += [
                "![HE over FT](plots/he_over_ft.png)",
                "",
                "The figure plots the same ratios against each perturbation axis: one row "
                "of panels per metric, one line per solver context.",
                "",
            ]
    for axis in axes:
        title, _ = axis_title(axis)
        path = plots / f"axis_{axis}.png"
        plot_axis(degr, axis, path)
        written.append(path)
        sections += [
            f"## Against the {title}",
            "",
            _he_ft_sentence(degr, axis, multi),
            "",
            f"Median tail RMS |x| (last {cfg.metrics.tail_window:g} s) per level, other axes at "
            "baseline:",
            "",
            _axis_table(degr, axis, multi),
            "",
            f"![{title}](plots/axis_{axis}.png)",
            "",
            f"The figure shows every degradation metric and the diverged fraction against the "
            f"{title}, one colour per controller and one line style per solver.",
            "",
        ]
    if not axes:
        sections += [
            "## Degradation",
            "",
            "No perturbation axis has more than one level, so "
            "there is no degradation to tabulate; see summary.csv.",
            "",
        ]

    lines, figures = _implementation_section(result.results, result.margins, plots)
    sections += lines
    written += figures
    sections += _integral_section(result.results)
    sections += _upgrade_section(result)
    sections += _output_feedback_section(result.results, cfg)
    sections += _floor_section(result.results)
    sections += _divergence_section(result.summary)
    if not result.traces.empty:
        sections += ["## Example traces", ""]
        labels = result.traces.groupby("example", sort=True)["example_label"].first()
        for j, label in labels.items():
            path = plots / f"trace_{j}.png"
            plot_trace(result.traces, j, path)
            written.append(path)
            sections += [
                f"![trace {j}](plots/trace_{j}.png)",
                "",
                f"Example {j} ({label}; x0 = {cfg.grid.x0[0]}, seed {cfg.grid.seeds[0]}): "
                "|x|(t) on a log scale (left) and -ln V(t) as held by each "
                "controller's V solver (right, log scale, drawn where V < 1), one colour per "
                "controller and one line style per solver.",
                "",
            ]

    n_div = result.summary["n_diverged"].sum()
    sections += [
        "## Files",
        "",
        "- [results.csv](results.csv): one row per trajectory: every axis value (seconds and "
        "steps), controller, solver settings and every metric.",
        "- [summary.csv](summary.csv): per grid point and controller, the median, 90th "
        f"percentile and maximum of each metric over seeds and x0 ({int(n_div)} diverged "
        "trajectories counted in n_diverged, excluded from the statistics).",
        "- [degradation.csv](degradation.csv): per perturbation axis and level, each "
        "controller's median relative to its unperturbed value and to finite time.",
    ]
    if not result.traces.empty:
        sections.append("- [traces.csv](traces.csv): the example traces (t, |x|, ln V, u).")
    sections += [
        "- [config.resolved.yaml](config.resolved.yaml): the config with every "
        "default filled in, package versions, device and date; rerun it with "
        "`hyperjax sweep config.resolved.yaml`.",
        "",
    ]
    write_atomic(out / "report.md", "\n".join(sections))
    written.append(out / "report.md")
    return written


def write_combined_report(
    out_dir: str | Path, studies: Sequence[tuple[str, pd.DataFrame, Path]]
) -> Path:
    """Write one report and CSV of FT vs HE degradation over several sweeps.

    Args:
        out_dir: folder for report.md, degradation.csv and he_over_ft.png.
        studies: (name, degradation table, path of that study's report.md).
    Returns:
        the combined report's path.
    """
    out = Path(out_dir)
    frames = [df.assign(study=name) for name, df, _ in studies if not df.empty]
    combined = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()
    if not combined.empty:
        combined = combined[["study", *[c for c in combined.columns if c != "study"]]]
    write_atomic(out / "degradation.csv", to_csv(combined))
    lines = [
        "# Finite-time vs hyperexponential: combined degradation report",
        "",
        "Each study varies one family of perturbations (see its own report for the setup). "
        "Entries are the hyperexponential controller's median divided by the finite-time "
        "controller's at the same level and V solver (below 1: HE's median is the smaller "
        "one at that level; how each controller's median moves from its unperturbed value is "
        "in each study's report); medians exclude diverged trajectories.",
        "",
    ]
    figure = out / "he_over_ft.png"
    if not combined.empty and plot_he_over_ft(
        combined, figure, "All studies: ", metrics=("tail_rms_norm",)
    ):
        lines += [
            "![HE over FT, all studies](he_over_ft.png)",
            "",
            "The figure overlays, for the tail RMS |x|, the HE / FT ratio of every study "
            "(one colour per study, one line style per solver) against each perturbation axis.",
            "",
        ]
    for name, df, report in studies:
        rel = Path(report).resolve()
        try:
            link = rel.relative_to(out.resolve().parent)
            link = f"../{link.as_posix()}"
        except ValueError:
            link = rel.as_posix()
        lines += [f"## {name}", "", f"Full report: [{name}/report.md]({link}).", ""]
        lines += [he_ft_table(df) if not df.empty else "(no degradation axes)", ""]
    lines += [
        "## Files",
        "",
        "- [degradation.csv](degradation.csv): every study's degradation "
        "table, with a `study` column.",
        "",
    ]
    write_atomic(out / "report.md", "\n".join(lines))
    return out / "report.md"


__all__ = [
    "markdown_table",
    "plot_axis",
    "plot_he_over_ft",
    "plot_trace",
    "write_combined_report",
    "write_report",
]
