"""HE against FT: the ratio and floor tables of Figs. 6-8, their verdicts, and the claims study
(one perturbation axis at a time)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from hyperjax.design.presets import PAPER_P
from hyperjax.studies.figures.config import Claims, Run, SolverChoice
from hyperjax.studies.figures.measurements import simulate_run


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
