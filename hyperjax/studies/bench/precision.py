"""The precision study: float32 against float64, the standard case's speed and a study grid's
metrics."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

import numpy as np

from hyperjax.studies.bench.cases import DTYPES

PRECISION_CONFIG = "configs/default.yaml"


def precision_study(config_path: str, overrides: Sequence[str] = ()) -> tuple[list[dict], dict]:
    """Run a study's grid in float64 and float32 (no output folder); compare the metrics.

    Args:
        config_path: sweep config whose grid is run (every combination, every chunk).
        overrides: ``key=value`` config overrides (a shorter horizon for tests).
    Returns:
        (rows: per metric column, the float32 error against float64; timing: {dtype: s}).
        Errors: max and median relative error over trajectories finite in both; ``mismatch``:
        trajectories finite in one precision and not in the other (a first-passage time
        reached in one only).
    """
    from hyperjax.engine.metrics import metric_columns
    from hyperjax.studies.config import load_config
    from hyperjax.studies.plan import plan, run_chunk

    frames, seconds = {}, {}
    for dtype in DTYPES:
        cfg = load_config(config_path, [*overrides, f"simulation.precision={dtype}"])
        p = plan(cfg)
        t0 = time.perf_counter()
        parts = [run_chunk(p, c, start, stop) for c, _, start, stop in p.chunks]
        seconds[dtype] = time.perf_counter() - t0
        frames[dtype] = pd_concat(parts)
    cols = [c for c in metric_columns(cfg.metrics.eps) if c in frames["float64"]]
    rows = []
    for col in cols:
        a = np.asarray(frames["float64"][col], dtype=np.float64)
        b = np.asarray(frames["float32"][col], dtype=np.float64)
        if a.dtype.kind == "b" or col == "diverged":
            continue
        both = np.isfinite(a) & np.isfinite(b)
        rel = np.abs(b[both] - a[both]) / np.maximum(np.abs(a[both]), np.finfo(np.float32).tiny)
        rows.append(
            {
                "metric": col,
                "trajectories": int(a.size),
                "max_rel_err": float(rel.max()) if rel.size else math.nan,
                "median_rel_err": float(np.median(rel)) if rel.size else math.nan,
                "mismatch": int(np.sum(np.isfinite(a) != np.isfinite(b))),
                "min_float64": float(np.nanmin(np.where(np.isfinite(a), a, np.nan)))
                if np.isfinite(a).any()
                else math.nan,
            }
        )
    return rows, seconds


def pd_concat(parts):
    import pandas as pd

    return pd.concat(parts, ignore_index=True)


def format_precision(rows: list[dict], seconds: dict) -> str:
    """Return the float32-vs-float64 comparison as a text table."""
    lines = [
        f"float32 against float64 over the study grid (float64 {seconds['float64']:.1f} s, "
        f"float32 {seconds['float32']:.1f} s, x{seconds['float64'] / seconds['float32']:.2f}):",
        f"  {'metric':<28}{'max rel err':>12}{'median':>10}{'mismatch':>9}{'min (f64)':>11}",
    ]
    for r in rows:
        lines.append(
            f"  {r['metric']:<28}{r['max_rel_err']:>12.2e}{r['median_rel_err']:>10.1e}"
            f"{r['mismatch']:>9d}{r['min_float64']:>11.3g}"
        )
    return "\n".join(lines)
