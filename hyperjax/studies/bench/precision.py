"""The precision study: float32 against float64, the standard case's speed and a study grid's
metrics."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from hyperjax.studies.bench.cases import DTYPES

PRECISION_CONFIG = "configs/default.yaml"
PERTURBED = "float64, x0 (1 + 2^-24)"  # the conditioning run's name
PERTURBATION = 2.0**-24  # float32's unit roundoff


def precision_study(config_path: str, overrides: Sequence[str] = ()) -> tuple[list[dict], dict]:
    """Run a study's grid in float64 and float32 (no output folder); compare the metrics.

    Beside float32, the grid runs a second time in float64 with every initial state moved by
    one float32 rounding (x0 (1 + 2^-24), ``PERTURBATION``): how far each metric moves when
    only its input carries float32's resolution. A metric that moves as much there as in the
    float32 run is ill-conditioned at that resolution (noise-driven residuals near the
    origin), which no float32 formulation of the step can repair; one that moves in float32
    alone is lost to the step's float32 arithmetic (V-level quantities such as ln V).

    Args:
        config_path: sweep config whose grid is run (every combination, every chunk).
        overrides: ``key=value`` config overrides (a shorter horizon for tests).
    Returns:
        (rows: per metric column, the float32 error against float64 and the perturbed float64
        run's; timing: {dtype: s}). Errors: max and median relative error over trajectories
        finite in both; ``mismatch``: trajectories finite in one precision and not in the
        other (a first-passage time reached in one only).
    """
    from hyperjax.engine.metrics import metric_columns
    from hyperjax.studies.config import load_config
    from hyperjax.studies.plan import plan, run_chunk

    frames, seconds = {}, {}
    for run in (*DTYPES, PERTURBED):
        dtype = "float64" if run == PERTURBED else run
        cfg = load_config(config_path, [*overrides, f"simulation.precision={dtype}"])
        p = plan(cfg)
        if run == PERTURBED:
            p.scenarios = [sc._replace(x0=sc.x0 * (1 + PERTURBATION)) for sc in p.scenarios]
        t0 = time.perf_counter()
        parts = [run_chunk(p, c, start, stop) for c, _, start, stop in p.chunks]
        seconds[run] = time.perf_counter() - t0
        frames[run] = pd_concat(parts)
    cols = [c for c in metric_columns(cfg.metrics.eps) if c in frames["float64"]]
    rows = []
    for col in cols:
        a = np.asarray(frames["float64"][col], dtype=np.float64)
        if a.dtype.kind == "b" or col == "diverged":
            continue
        b = np.asarray(frames["float32"][col], dtype=np.float64)
        rel, mismatch = _relative(a, b)
        rel64, mismatch64 = _relative(a, np.asarray(frames[PERTURBED][col], dtype=np.float64))
        rows.append(
            {
                "metric": col,
                "trajectories": int(a.size),
                "max_rel_err": float(rel.max()) if rel.size else math.nan,
                "median_rel_err": float(np.median(rel)) if rel.size else math.nan,
                "mismatch": mismatch,
                "perturbed_max_rel_err": float(rel64.max()) if rel64.size else math.nan,
                "perturbed_mismatch": mismatch64,
                "min_float64": float(np.nanmin(np.where(np.isfinite(a), a, np.nan)))
                if np.isfinite(a).any()
                else math.nan,
            }
        )
    return rows, seconds


def _relative(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, int]:
    """Relative differences where both are finite; how many are finite in one only."""
    both = np.isfinite(a) & np.isfinite(b)
    rel = np.abs(b[both] - a[both]) / np.maximum(np.abs(a[both]), np.finfo(np.float32).tiny)
    return rel, int(np.sum(np.isfinite(a) != np.isfinite(b)))


def pd_concat(parts):
    import pandas as pd

    return pd.concat(parts, ignore_index=True)


def format_precision(rows: list[dict], seconds: dict) -> str:
    """Return the float32-vs-float64 comparison as a text table."""
    lines = [
        f"float32 against float64 over the study grid (float64 {seconds['float64']:.1f} s, "
        f"float32 {seconds['float32']:.1f} s, x{seconds['float64'] / seconds['float32']:.2f}):",
        f"  {'metric':<28}{'max rel err':>12}{'median':>10}{'mismatch':>9}{'min (f64)':>11}"
        f"{'f64, x0 moved 2^-24':>21}",
    ]
    for r in rows:
        lines.append(
            f"  {r['metric']:<28}{r['max_rel_err']:>12.2e}{r['median_rel_err']:>10.1e}"
            f"{r['mismatch']:>9d}{r['min_float64']:>11.3g}{r['perturbed_max_rel_err']:>21.2e}"
        )
    return "\n".join(lines)
