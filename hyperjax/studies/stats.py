"""Statistics of a results table: per-grid-point summaries and degradation tables.

Which columns are metrics, axes, perturbations or contexts comes from the registries
(``hyperjax.engine.metrics.METRICS``, ``hyperjax.engine.axes``), never from column positions.
Diverged
trajectories are counted in every table and excluded from medians, percentiles and maxima.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from hyperjax.engine.axes import (
    AXES,
    axis_column_names,
    axis_spec,
    context_axes,
    own_columns,
    perturbation_axes,
    vector_columns,
)
from hyperjax.engine.metrics import (
    DEGRADATION_METRICS,
    ESTIMATION_METRICS,
    METRICS,
    OPTIONAL_METRICS,
    STATE_NORM_METRICS,
    ZERO_THRESHOLD,
)
from hyperjax.studies.io import NULLABLE_INT_COLUMNS

# Static settings of a combination (one compiled program each).
COMBO_KEYS = ("controller", "solver_spec", "solver", "iterations", "steps_per_update")
# Static settings that tell two degradation curves apart (besides the controller).
STATIC_CONTEXT_KEYS = ("solver_spec", "solver", "iterations", "sampling", "integrator")
# Static switches written as a column only by the studies that vary them (integral action).
OPTIONAL_STATIC_KEYS = ("integral",)
# Columns that identify a trajectory within a grid point (pooled by the statistics).
TRAJECTORY_KEYS = ("x0_index", "seed")
# The design axis: its label and mu (set together, so mu never splits a group further).
DESIGN_KEYS = ("design", "mu")


def _design_keys(table: pd.DataFrame) -> list[str]:
    """The design-axis columns a table carries (tables written before the axis have none),
    and the observer column of a study with an observer axis."""
    return [k for k in (*DESIGN_KEYS, "observer") if k in table.columns]


def _optional_static(table: pd.DataFrame) -> list[str]:
    """The optional static columns a table carries (other studies' tables have none)."""
    return [k for k in OPTIONAL_STATIC_KEYS if k in table.columns]


def metric_columns(results: pd.DataFrame) -> list[str]:
    """Return the metric columns of a results table, in registry order (the optional ones
    where the table has them)."""
    out = []
    for s in METRICS + OPTIONAL_METRICS + ESTIMATION_METRICS:
        if s.per_eps or s.per_state:
            out.extend(c for c in results.columns if c.startswith(f"{s.name}_"))
        elif s.name in results.columns:
            out.append(s.name)
    return out


def _present_axes(results: pd.DataFrame) -> list[str]:
    """The axes a results table has columns of (a vector axis: its components)."""
    return [a for a in AXES if own_columns(a, results.columns)]


def _columns_of(axes, results: pd.DataFrame) -> list[str]:
    lengths = {a: len(vector_columns(a, results.columns)) for a in axes if AXES[a].is_vector}
    return axis_column_names(axes, lengths)


def axis_columns(results: pd.DataFrame) -> list[str]:
    """Return the grid-point columns of a results table: static settings and axes present."""
    return [
        *COMBO_KEYS,
        "sampling",
        "integrator",
        *_optional_static(results),
        *_design_keys(results),
        *_columns_of(_present_axes(results), results),
    ]


def context_keys(results: pd.DataFrame, extra=()) -> list[str]:
    """Columns of a results table that separate degradation curves.

    The static contexts, the context axes present (sample times, frequencies, ...) and the
    ``extra`` perturbation axes a study asks to see as separate curves (outputs.context_axes).
    """
    axes = [a for a in _present_axes(results) if a in context_axes() or a in extra]
    cols = [c for a in axes for c in own_columns(a, results.columns)]
    return [*STATIC_CONTEXT_KEYS, *_optional_static(results), *_design_keys(results), *cols]


def curve_context(degr: pd.DataFrame) -> list[str]:
    """Context columns of a degradation table (the axis columns it carries besides Vmin)."""
    axes = [a for a in AXES if a in degr.columns and a != "v_min"]
    return [*STATIC_CONTEXT_KEYS, *_optional_static(degr), *_design_keys(degr), *axes]


def _quantile(values: np.ndarray, q: float) -> float:
    """Quantile that returns a sample value (no interpolation: exact with inf entries)."""
    if values.size == 0:
        return float("nan")
    return float(np.quantile(values, q, method="inverted_cdf"))


def summarize(results: pd.DataFrame) -> pd.DataFrame:
    """Per grid point (every axis but seed and x0) and controller: median, p90, max, diverged.

    Statistics are over non-diverged trajectories; n_diverged counts the others.
    """
    skip = {s.name for s in METRICS if not s.statistic}
    metrics = [m for m in metric_columns(results) if m not in skip]
    keys = axis_columns(results)
    rows = []
    for key, g in results.groupby(keys, sort=False, dropna=False):
        ok = g[~g["diverged"].astype(bool)]
        row = dict(zip(keys, key, strict=True))
        row["n_trajectories"] = len(g)
        row["n_diverged"] = int(g["diverged"].astype(bool).sum())
        for m in metrics:
            v = ok[m].to_numpy(dtype=np.float64)
            row[f"{m}_median"] = float(np.median(v)) if v.size else float("nan")
            row[f"{m}_p90"] = _quantile(v, 0.9)
            row[f"{m}_max"] = float(v.max()) if v.size else float("nan")
        rows.append(row)
    out = pd.DataFrame(rows)
    for col in NULLABLE_INT_COLUMNS:
        out[col] = out[col].astype("Int64")
    return out


def at_numerical_zero(metric: str, value: float) -> bool:
    """Whether a median of a state norm is numerical zero (|x| <= ZERO_THRESHOLD)."""
    return metric in STATE_NORM_METRICS and value <= ZERO_THRESHOLD


def _ratio_to(metric: str, median: float, reference: float) -> float:
    """median / reference; NaN for a zero reference or two numerical zeros (two medians of |x|
    at 1e-80 and 1e-83 differ by rounding, not one controller doing better)."""
    if reference == 0 or (
        at_numerical_zero(metric, median) and at_numerical_zero(metric, reference)
    ):
        return float("nan")
    return median / reference


def degradation(results: pd.DataFrame, context_axes_extra=()) -> pd.DataFrame:
    """Per perturbation axis and level: each controller's median relative to its unperturbed one.

    For every perturbation axis (``hyperjax.engine.axes.perturbation_axes``) with more than one
    level,
    the slice holds the trajectories whose other perturbation axes are at their baseline (the
    axis spec's rule: the minimum, the maximum for u_max and steps_per_update, the neutral level
    for gains; not applicable counts as baseline), separately for each context (solver entry,
    sampling mode, integrator, context axes such as the noise sample time) and controller,
    pooling seeds and initial states. ``relative`` is the median over the median at the axis's
    baseline level; ``vs_finite_time`` is the median over the finite-time controller's in the
    same context and level (so HE / FT on hyperexponential rows); both are NaN for two medians
    of a state norm at numerical zero (<= ZERO_THRESHOLD). Diverged trajectories are
    excluded from the medians and counted in ``n_diverged``. Axes in ``context_axes_extra``
    get no table of their own: their levels separate curves instead.
    """
    context = context_keys(results, context_axes_extra)
    axes = [a for a in perturbation_axes() if a in results.columns and a not in context]
    rows = []
    groups = results.groupby(["controller", *context], sort=False, dropna=False)
    for key, g in groups:
        ctx = dict(zip(["controller", *context], key, strict=True))
        base = {a: axis_spec(a).baseline_of(g[a].dropna().unique()) for a in axes}
        at_base = {a: g[a].isna() | (g[a] == base[a]) for a in axes}
        for axis in axes:
            if base[axis] is None:
                continue
            others = [at_base[a] for a in axes if a != axis]
            mask = np.logical_and.reduce(others) if others else np.ones(len(g), dtype=bool)
            sl = g[mask & g[axis].notna()]
            levels = _ordered(sl[axis].unique(), axis)
            if len(levels) < 2:
                continue
            ref = sl[(sl[axis] == base[axis]) & ~sl["diverged"].astype(bool)]
            for level in levels:
                at = sl[sl[axis] == level]
                ok = at[~at["diverged"].astype(bool)]
                for m in DEGRADATION_METRICS:
                    med = float(np.median(ok[m])) if len(ok) else float("nan")
                    ref_med = float(np.median(ref[m])) if len(ref) else float("nan")
                    rows.append(
                        {
                            "axis": axis,
                            "level": float(level),
                            **{k: ctx[k] for k in context},
                            "steps_per_update": at["steps_per_update"].iloc[0],
                            "v_min": at["v_min"].iloc[0],
                            "controller": ctx["controller"],
                            "metric": m,
                            "n_trajectories": len(at),
                            "n_diverged": int(len(at) - len(ok)),
                            "median": med,
                            "unperturbed_median": ref_med,
                            "relative": _ratio_to(m, med, ref_med),
                        }
                    )
    cols = [
        "axis",
        "level",
        *context,
        "steps_per_update",
        "v_min",
        "controller",
        "metric",
        "n_trajectories",
        "n_diverged",
        "median",
        "unperturbed_median",
        "relative",
    ]
    out = pd.DataFrame(rows, columns=cols)
    # same axis, level, context and metric: the finite-time median as reference
    join = ["axis", "level", *context, "steps_per_update", "v_min", "metric"]
    ft = out[out["controller"] == "finite_time"][[*join, "median"]].rename(
        columns={"median": "_ft"}
    )
    out = out.merge(ft, on=join, how="left", sort=False)
    out["vs_finite_time"] = [
        _ratio_to(m, a, b) for m, a, b in zip(out["metric"], out["median"], out["_ft"], strict=True)
    ]
    out = out.drop(columns="_ft")
    order = {a: i for i, a in enumerate(perturbation_axes())}
    out = out.sort_values(by="axis", key=lambda s: s.map(order), kind="stable").reset_index(
        drop=True
    )
    for col in NULLABLE_INT_COLUMNS:
        out[col] = out[col].astype("Int64")
    return out


def _ordered(levels, axis: str) -> list:
    """Levels from the baseline outwards: descending where the baseline is the maximum."""
    spec = axis_spec(axis)
    if getattr(spec, "baseline", "min") == "max":
        return sorted(levels, reverse=True)
    if getattr(spec, "baseline", "min") == "neutral":
        ref = spec.neutral if spec.neutral is not None else 0.0
        return sorted(levels, key=lambda v: (abs(v - ref), v))
    return sorted(levels)


__all__ = [
    "COMBO_KEYS",
    "DESIGN_KEYS",
    "at_numerical_zero",
    "axis_columns",
    "context_keys",
    "curve_context",
    "degradation",
    "metric_columns",
    "summarize",
]
