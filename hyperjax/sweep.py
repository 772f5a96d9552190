"""Sweeps: expand a config into static combinations and grids, run them in resumable chunks.

Pipeline of one sweep (``run_sweep``):

1. ``plan``: every static combination (controller x V-solver variant x sampling mode x
   integrator; a solver variant is an ``exact`` entry or one ``steps_per_update`` of a ``paper``
   entry) becomes one RolloutConfig, i.e. one compiled program. The linear controller ignores
   the V solver, so it runs once per sampling mode and integrator with solver ``none``. The
   dynamic axes (x0, seeds, noise power and sample time, delay, sampling period, Vmin) are
   crossed into one grid per combination. ``max_delay_steps`` is the largest delay in steps and
   noise is generated iff some noise power is > 0, for every combination alike.
2. chunks: each grid is cut into chunks of ``outputs.chunk_size`` trajectories (the last one
   padded, so no chunk recompiles); an executor (hyperjax.executors: this process, or Dask
   workers) computes them, and each finished chunk is written here, atomically, to
   ``DIR/chunks/cCCC-KKKKK.csv`` with the config hash on its first line. ``resume=True``
   reuses every chunk file whose hash matches and recomputes the rest.
3. assembly: ``results.csv`` (one row per trajectory) is read back from the chunk files, so a
   resumed run and an uninterrupted one give the same bytes; ``summary.csv`` and
   ``degradation.csv`` are computed from it, in the config's order.

Diverged trajectories (|x| above the bound or non-finite) are counted in every table and
excluded from the medians, percentiles and maxima.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import itertools
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax import __version__
from hyperjax.batch import grid, metrics_frame, simulate
from hyperjax.config import SweepConfig, config_hash, dump_yaml, resolved_dict
from hyperjax.errors import ConfigError, HyperjaxError
from hyperjax.ilf import Gains, make_gains
from hyperjax.rollout import RolloutConfig, Scenario
from hyperjax.solvers import ExactSolver, VSolver, make_solver

if TYPE_CHECKING:
    from hyperjax.executors import Executor

# Perturbation axes of the degradation table; the unperturbed level is the minimum, except for
# steps_per_update, where more STEPs per update is closer to the exact V (so the maximum).
PERTURBATION_AXES = ("noise_power", "delay", "sampling_period", "v_min", "steps_per_update")
BASELINE_IS_MAX = ("steps_per_update",)
DEGRADATION_METRICS = (
    "tail_rms_norm",
    "tail_max_norm",
    "max_abs_u",
    "total_variation_u",
    "integral_norm2",
)
# Settings that tell two degradation curves apart (besides the controller).
CONTEXT_KEYS = (
    "solver_spec",
    "solver",
    "iterations",
    "sampling",
    "integrator",
    "noise_sample_time",
)
COMBO_KEYS = ("controller", "solver_spec", "solver", "iterations", "steps_per_update")
AXIS_KEYS = (
    "v_min",
    "sampling",
    "integrator",
    "noise_power",
    "noise_sample_time",
    "noise_hold_steps",
    "delay",
    "delay_steps",
    "sampling_period",
    "sample_steps",
)
GRID_POINT_KEYS = COMBO_KEYS + AXIS_KEYS
_INT_COLUMNS = ("noise_hold_steps", "delay_steps", "sample_steps", "x0_index", "seed")
_NULLABLE_INT_COLUMNS = ("solver_spec", "iterations", "steps_per_update")
_STR_COLUMNS = ("controller", "solver", "sampling", "integrator")
_CHUNK_TAG = "# hyperjax-chunk"
# The linear controller ignores V; any solver serves it (it is never called for V).
_LINEAR_SOLVER = ExactSolver()
_PLACEHOLDER_V_MIN = 1e-12
# mkstemp creates 0600 files; results should get the usual permissions (0666 minus umask).
_UMASK = os.umask(0)
os.umask(_UMASK)


# ---------------------------------------------------------------- files


def write_atomic(path: str | Path, data: str | bytes) -> None:
    """Write a file so that readers see either the old or the complete new content.

    The data goes to a temporary file in the same folder, is flushed to disk, then renamed
    over ``path`` (``os.replace`` is atomic on one file system).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(raw)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_csv(source) -> pd.DataFrame:
    """Read a CSV written by hyperjax with exact floats and its column types."""
    df = pd.read_csv(source)
    for col in _NULLABLE_INT_COLUMNS:
        if col in df:
            df[col] = df[col].astype("Int64")
    for col in _STR_COLUMNS:
        if col in df:
            df[col] = df[col].astype(str)
    return df


def to_csv(df: pd.DataFrame, float_format: str | None = None) -> str:
    """Return a table as CSV text (round-trip floats unless a float_format is given)."""
    return df.to_csv(index=False, lineterminator="\n", float_format=float_format)


# ---------------------------------------------------------------- plan


@dataclass(frozen=True)
class Combo:
    """One static combination: a compiled program and the grid it runs.

    Attributes:
        index: position in the plan (chunk files are named after it).
        controller: family name.
        solver: 'exact', 'paper' or 'none' (the linear controller).
        solver_spec: index into config.solvers (None for 'none').
        iterations: exact-solver bisection steps (else None).
        steps_per_update: paper-solver STEPs per update (else None).
        sampling, integrator: static modes.
        rollout: the static RolloutConfig.
        v_min: Vmin levels crossed into the grid (paper only; else empty).
    """

    index: int
    controller: str
    solver: str
    solver_spec: int | None
    iterations: int | None
    steps_per_update: int | None
    sampling: str
    integrator: str
    rollout: RolloutConfig
    v_min: tuple[float, ...] = ()

    @property
    def label(self) -> str:
        """Short name, e.g. 'hyperexponential / paper (1 STEP) / lyapunov / euler'."""
        return (
            f"{self.controller} / {solver_label(self.solver, self.steps_per_update)} / "
            f"{self.sampling} / {self.integrator}"
        )


def solver_label(solver: str, steps_per_update=None) -> str:
    """Return 'exact', 'paper (N STEPs)' or 'none'."""
    if solver == "paper" and steps_per_update is not None and not pd.isna(steps_per_update):
        k = int(steps_per_update)
        return f"paper ({k} STEP{'s' * (k != 1)})"
    return solver


@dataclass
class Plan:
    """Everything a sweep computes, before anything runs.

    Attributes:
        config: the validated config.
        design: the gain Design (P, K, mu, ...).
        gains: Gains used by every trajectory.
        combos: static combinations, in output order.
        tables: per combo, its grid as a table (one row per trajectory, physical units).
        scenarios: per combo, the batched Scenario of its grid.
        chunk_size: trajectories per chunk.
        hash: config hash written into every chunk file.
    """

    config: SweepConfig
    design: object
    gains: Gains
    combos: list[Combo]
    tables: list[pd.DataFrame]
    scenarios: list[Scenario]
    chunk_size: int
    hash: str
    chunks: list[tuple[int, int, int, int]] = field(default_factory=list)

    @property
    def trajectories(self) -> int:
        return sum(len(t) for t in self.tables)


def build_design(cfg: SweepConfig):
    """Return the Design named by ``cfg.design`` (preset or LMI); errors become ConfigError."""
    d = cfg.design
    try:
        if d.preset == "paper":
            from hyperjax.presets import paper_design

            return paper_design(d.mu)
        from hyperjax import lmi

        bounds = {
            "rate": d.rate,
            "max_rate": d.max_rate,
            "gain_bound": d.gain_bound,
            "cond_bound": d.cond_bound,
        }
        if d.lmi == "finite_time":
            return lmi.design_finite_time(cfg.plant.n, d.mu, **bounds)
        if d.lmi == "hyperexponential":
            return lmi.design_hyperexponential(cfg.plant.n, d.mu, **bounds)
        return lmi.design_hyperexponential_fixed_time(cfg.plant.n, d.mu, d.nu, **bounds)
    except HyperjaxError as exc:
        raise ConfigError(f"design: {exc}") from None


def _cast(tree, dtype):
    """Cast every floating leaf of a pytree to ``dtype``."""
    return jax.tree_util.tree_map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


class _Variant(NamedTuple):
    """One V-solver variant of a controller (a static choice)."""

    solver: str  # 'exact' | 'paper' | 'none'
    spec: int | None  # index into config.solvers
    iterations: int | None
    steps_per_update: int | None
    v_solver: VSolver
    v_min: tuple[float, ...]  # Vmin levels (paper only)


def _variants(cfg: SweepConfig, controller: str) -> list[_Variant]:
    """Return the solver variants of a controller: one per exact entry and paper STEP count."""
    if controller == "linear":
        return [_Variant("none", None, None, None, _LINEAR_SOLVER, ())]
    out = []
    for i, spec in enumerate(cfg.solvers):
        if spec.kind == "exact":
            solver = make_solver("exact", iterations=spec.iterations, method=spec.method)
            out.append(_Variant("exact", i, spec.iterations, None, solver, ()))
        else:
            for k in spec.steps_per_update:
                solver = make_solver("paper", steps_per_update=k)
                out.append(_Variant("paper", i, None, k, solver, tuple(spec.v_min)))
    return out


def _grid(cfg: SweepConfig, gains: Gains, v_min: tuple[float, ...]):
    """Return (Scenario, axis table) of the dynamic grid, in physical units and in steps."""
    g = cfg.grid
    seconds = {  # steps -> the config's own value in seconds (no rounding noise in the CSV)
        name: {cfg.steps_of(t): t for t in getattr(g, name)}
        for name in ("noise_sample_time", "delay", "sampling_period")
    }
    scen, axes = grid(
        x0=g.x0,
        gains=gains,
        seeds=g.seeds,
        noise_power=g.noise_power,
        noise_hold_steps=list(seconds["noise_sample_time"]),
        delay_steps=list(seconds["delay"]),
        sample_steps=list(seconds["sampling_period"]),
        v_min=v_min or (_PLACEHOLDER_V_MIN,),
    )
    table = pd.DataFrame(
        {
            "v_min": axes["v_min"] if v_min else np.nan,
            "noise_power": axes["noise_power"],
            "noise_sample_time": axes["noise_hold_steps"].map(seconds["noise_sample_time"]),
            "noise_hold_steps": axes["noise_hold_steps"],
            "delay": axes["delay_steps"].map(seconds["delay"]),
            "delay_steps": axes["delay_steps"],
            "sampling_period": axes["sample_steps"].map(seconds["sampling_period"]),
            "sample_steps": axes["sample_steps"],
            "x0_index": axes["x0_index"],
            **{f"x0_{i + 1}": axes[f"x0_{i + 1}"] for i in range(cfg.plant.n)},
            "seed": axes["seed"],
        }
    )
    if cfg.simulation.precision == "float32":
        scen = _cast(scen, jnp.float32)
    return scen, table


def _table(combo: Combo, axes: pd.DataFrame) -> pd.DataFrame:
    """Prefix a grid's axis table with the combination's static settings."""
    m = len(axes)

    def ints(v):
        return pd.array([v] * m, dtype="Int64")

    static = pd.DataFrame(
        {
            "controller": [combo.controller] * m,
            "solver_spec": ints(combo.solver_spec),
            "solver": [combo.solver] * m,
            "iterations": ints(combo.iterations),
            "steps_per_update": ints(combo.steps_per_update),
        }
    )
    table = pd.concat([static, axes.iloc[:, :1]], axis=1)
    table["sampling"] = combo.sampling
    table["integrator"] = combo.integrator
    return pd.concat([table, axes.iloc[:, 1:]], axis=1)


def plan(cfg: SweepConfig, design=None) -> Plan:
    """Expand a config into static combinations, grids and chunks (nothing is simulated).

    Args:
        cfg: validated config.
        design: a Design to use instead of building ``cfg.design`` (tests, notebooks).
    Returns:
        Plan.

    Example:
        >>> p = plan(load_config("configs/default.yaml"))                    # doctest: +SKIP
        >>> len(p.combos), p.trajectories                                   # doctest: +SKIP
    """
    design = build_design(cfg) if design is None else design
    nu = cfg.design.nu if cfg.design.nu is not None else (design.nu or 1.0)
    gains = make_gains(design.P, design.K, design.mu, nu=nu)
    combos, tables, scenarios = [], [], []
    grids: dict[tuple, tuple] = {}  # one grid per distinct Vmin list
    statics = list(itertools.product(cfg.simulation.sampling, cfg.simulation.integrator))
    for controller in cfg.controllers:
        for var in _variants(cfg, controller):
            for sampling, integrator in statics:
                rollout = RolloutConfig(
                    n=cfg.plant.n,
                    controller=controller,
                    solver=var.v_solver,
                    dt=cfg.simulation.dt,
                    steps=cfg.steps,
                    integrator=integrator,
                    sampling=sampling,
                    max_delay_steps=cfg.max_delay_steps,
                    noise=cfg.has_noise,
                    eps=tuple(cfg.metrics.eps),
                    tail_steps=cfg.tail_steps,
                    divergence_bound=cfg.metrics.divergence_bound,
                )
                combo = Combo(
                    len(combos),
                    controller,
                    var.solver,
                    var.spec,
                    var.iterations,
                    var.steps_per_update,
                    sampling,
                    integrator,
                    rollout,
                    var.v_min,
                )
                if var.v_min not in grids:
                    grids[var.v_min] = _grid(cfg, gains, var.v_min)
                scen, axes = grids[var.v_min]
                combos.append(combo)
                tables.append(_table(combo, axes))
                scenarios.append(scen)
    chunks = []
    for c, table in enumerate(tables):
        size = min(cfg.outputs.chunk_size, len(table))
        for k, start in enumerate(range(0, len(table), size)):
            chunks.append((c, k, start, min(start + size, len(table))))
    return Plan(
        cfg,
        design,
        gains,
        combos,
        tables,
        scenarios,
        cfg.outputs.chunk_size,
        config_hash(cfg),
        chunks,
    )


# ---------------------------------------------------------------- chunks


def chunk_path(out_dir: Path, combo: int, chunk: int) -> Path:
    """Return DIR/chunks/cCCC-KKKKK.csv."""
    return Path(out_dir) / "chunks" / f"c{combo:03d}-{chunk:05d}.csv"


def _chunk_header(p: Plan, combo: int, chunk: int, rows: int) -> str:
    return f"{_CHUNK_TAG} hash={p.hash} combo={combo} chunk={chunk} rows={rows}\n"


def _read_chunk(path: Path, header: str) -> pd.DataFrame | None:
    """Return the chunk's rows if the file exists and its header matches, else None."""
    try:
        text = path.read_text()
    except OSError:
        return None
    first, _, body = text.partition("\n")
    if first + "\n" != header:
        return None
    try:
        df = read_csv(io.StringIO(body))
    except (ValueError, pd.errors.ParserError):
        return None  # unreadable: recompute it
    expected = int(header.rsplit("rows=", 1)[1])
    return df if len(df) == expected else None


def _run_chunk(p: Plan, c: int, start: int, stop: int) -> pd.DataFrame:
    """Simulate rows [start, stop) of combination c; return their table rows with metrics."""
    combo, scen = p.combos[c], p.scenarios[c]
    size = min(p.chunk_size, len(p.tables[c]))
    idx = np.arange(start, start + size)
    idx[idx >= stop] = start  # pad the last chunk so that its shape (and program) is shared
    part = jax.tree_util.tree_map(lambda a: a[idx], scen)
    metrics, _ = simulate(combo.rollout, part)
    frame = metrics_frame(metrics, combo.rollout.eps).iloc[: stop - start].reset_index(drop=True)
    rows = p.tables[c].iloc[start:stop].reset_index(drop=True)
    return pd.concat([rows, frame], axis=1)


class _Progress:
    """tqdm bar over trajectories on a terminal, plain log lines otherwise."""

    def __init__(self, total: int, label: str, bar: bool, log: Callable[[str], None]):
        self.total, self.done, self.computed, self.log = total, 0, 0, log
        self.t0 = time.perf_counter()
        self.bar = None
        if bar:
            from tqdm import tqdm

            # a pseudo-terminal may report a 0 x 0 size, which would hide the bar
            size = shutil.get_terminal_size((100, 20))
            self.bar = tqdm(
                total=total,
                unit="traj",
                desc=label,
                file=sys.stderr,
                ncols=size.columns or 100,
                nrows=size.lines or 20,
            )

    def advance(self, rows: int, what: str, reused: bool, index: int, count: int) -> None:
        self.done += rows
        if not reused:
            self.computed += rows
        if self.bar is not None:
            self.bar.set_postfix_str(what, refresh=False)
            self.bar.update(rows)
            return
        elapsed = time.perf_counter() - self.t0
        rate = self.computed / elapsed if elapsed > 0 else float("nan")
        left = self.total - self.done
        eta = f"{left / rate:.0f} s" if rate > 0 and math.isfinite(rate) else "?"
        state = "reused" if reused else "done"
        self.log(
            f"chunk {index}/{count} {state} ({what}): {self.done}/{self.total} trajectories, "
            f"{rate:.0f} traj/s, ETA {eta}"
        )

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


# ---------------------------------------------------------------- traces


def example_points(cfg: SweepConfig) -> list[tuple[str, dict]]:
    """Return up to ``outputs.traces`` (label, axis values) grid points to trace.

    The first is the unperturbed point (every perturbation axis at its baseline); then, for
    noise power, delay and sampling period in turn (where swept), that axis at its worst level.
    """
    g = cfg.grid
    base = {
        "noise_power": min(g.noise_power),
        "delay": min(g.delay),
        "sampling_period": min(g.sampling_period),
    }
    points = [("unperturbed", dict(base))]
    units = {"noise_power": "", "delay": " s", "sampling_period": " s"}
    for axis in ("noise_power", "delay", "sampling_period"):
        levels = getattr(g, axis)
        if len(levels) > 1:
            points.append((f"{axis} = {max(levels):g}{units[axis]}", {**base, axis: max(levels)}))
    return points[: cfg.outputs.traces]


def _trace_frame(p: Plan) -> pd.DataFrame:
    """Re-run the example points with traces for the first sampling mode and integrator."""
    cfg = p.config
    points = example_points(cfg)
    every = max(1, cfg.steps // cfg.outputs.trace_points)
    frames = []
    for combo in p.combos:
        if (combo.sampling, combo.integrator) != (
            cfg.simulation.sampling[0],
            cfg.simulation.integrator[0],
        ):
            continue
        parts = []
        for _, values in points:
            scen, _ = grid(
                x0=cfg.grid.x0[:1],
                gains=p.gains,
                seeds=cfg.grid.seeds[:1],
                noise_power=[values["noise_power"]],
                noise_hold_steps=[cfg.steps_of(cfg.grid.noise_sample_time[0])],
                delay_steps=[cfg.steps_of(values["delay"])],
                sample_steps=[cfg.steps_of(values["sampling_period"])],
                v_min=[min(combo.v_min) if combo.v_min else _PLACEHOLDER_V_MIN],
            )
            parts.append(scen)
        scen = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)
        if cfg.simulation.precision == "float32":
            scen = _cast(scen, jnp.float32)
        _, trace = simulate(replace(combo.rollout, trace_every=every), scen)
        norm = np.sqrt(np.sum(np.asarray(trace.x, dtype=np.float64) ** 2, axis=-1))
        for j, (label, _) in enumerate(points):
            m = trace.t.shape[1]
            frames.append(
                pd.DataFrame(
                    {
                        "example": j,
                        "example_label": label,
                        "controller": combo.controller,
                        "solver": combo.solver,
                        "steps_per_update": pd.array([combo.steps_per_update] * m, dtype="Int64"),
                        "v_min": min(combo.v_min) if combo.v_min else np.nan,
                        "t": np.asarray(trace.t[j], dtype=np.float64),
                        "norm_x": norm[j],
                        "log_v": np.asarray(trace.log_v[j], dtype=np.float64),
                        "u_applied": np.asarray(trace.u_applied[j], dtype=np.float64),
                    }
                )
            )
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------- tables


def metric_columns(results: pd.DataFrame) -> list[str]:
    """Return the metric columns of a results table (everything after the axis columns)."""
    start = list(results.columns).index("seed") + 1
    return list(results.columns[start:])


def _quantile(values: np.ndarray, q: float) -> float:
    """Quantile that returns a sample value (no interpolation: exact with inf entries)."""
    if values.size == 0:
        return float("nan")
    return float(np.quantile(values, q, method="inverted_cdf"))


def summarize(results: pd.DataFrame) -> pd.DataFrame:
    """Per grid point (every axis but seed and x0) and controller: median, p90, max, diverged.

    Statistics are over non-diverged trajectories; n_diverged counts the others.
    """
    metrics = [m for m in metric_columns(results) if m not in ("diverged", "divergence_time")]
    rows = []
    for key, g in results.groupby(list(GRID_POINT_KEYS), sort=False, dropna=False):
        ok = g[~g["diverged"].astype(bool)]
        row = dict(zip(GRID_POINT_KEYS, key, strict=True))
        row["n_trajectories"] = len(g)
        row["n_diverged"] = int(g["diverged"].astype(bool).sum())
        for m in metrics:
            v = ok[m].to_numpy(dtype=np.float64)
            row[f"{m}_median"] = float(np.median(v)) if v.size else float("nan")
            row[f"{m}_p90"] = _quantile(v, 0.9)
            row[f"{m}_max"] = float(v.max()) if v.size else float("nan")
        rows.append(row)
    out = pd.DataFrame(rows)
    for col in _NULLABLE_INT_COLUMNS:
        out[col] = out[col].astype("Int64")
    return out


def _baseline(values: pd.Series, axis: str):
    present = values.dropna()
    if present.empty:
        return None
    return present.max() if axis in BASELINE_IS_MAX else present.min()


def degradation(results: pd.DataFrame) -> pd.DataFrame:
    """Per perturbation axis and level: each controller's median relative to its unperturbed one.

    For every axis of PERTURBATION_AXES with more than one level, the slice holds the
    trajectories whose other perturbation axes are at their baseline (minimum; maximum for
    steps_per_update; not applicable counts as baseline), separately for each context
    (solver entry, sampling mode, integrator, noise sample time) and controller, pooling seeds
    and initial states. ``relative`` is the median over the median at the axis's baseline level;
    ``vs_finite_time`` is the median over the finite-time controller's in the same context and
    level (so HE / FT on hyperexponential rows). Diverged trajectories are excluded from the
    medians and counted in ``n_diverged``.
    """
    rows = []
    groups = results.groupby(["controller", *CONTEXT_KEYS], sort=False, dropna=False)
    for key, g in groups:
        ctx = dict(zip(["controller", *CONTEXT_KEYS], key, strict=True))
        base = {a: _baseline(g[a], a) for a in PERTURBATION_AXES}
        at_base = {a: g[a].isna() | (g[a] == base[a]) for a in PERTURBATION_AXES}
        for axis in PERTURBATION_AXES:
            if base[axis] is None:
                continue
            others = np.logical_and.reduce([at_base[a] for a in PERTURBATION_AXES if a != axis])
            sl = g[others & g[axis].notna()]
            levels = sorted(sl[axis].unique(), reverse=axis in BASELINE_IS_MAX)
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
                            **{k: ctx[k] for k in CONTEXT_KEYS},
                            "steps_per_update": at["steps_per_update"].iloc[0],
                            "v_min": at["v_min"].iloc[0],
                            "controller": ctx["controller"],
                            "metric": m,
                            "n_trajectories": len(at),
                            "n_diverged": int(len(at) - len(ok)),
                            "median": med,
                            "unperturbed_median": ref_med,
                            "relative": med / ref_med if ref_med != 0 else float("nan"),
                        }
                    )
    cols = [
        "axis",
        "level",
        *CONTEXT_KEYS,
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
    join = ["axis", "level", *CONTEXT_KEYS, "steps_per_update", "v_min", "metric"]
    ft = out[out["controller"] == "finite_time"][[*join, "median"]].rename(
        columns={"median": "_ft"}
    )
    out = out.merge(ft, on=join, how="left", sort=False)
    out["vs_finite_time"] = np.where(out["_ft"] != 0, out["median"] / out["_ft"], np.nan)
    out = out.drop(columns="_ft")
    order = {a: i for i, a in enumerate(PERTURBATION_AXES)}
    out = out.sort_values(by="axis", key=lambda s: s.map(order), kind="stable").reset_index(
        drop=True
    )
    for col in _NULLABLE_INT_COLUMNS:
        out[col] = out[col].astype("Int64")
    return out


# ---------------------------------------------------------------- run


@dataclass
class SweepResult:
    """What a sweep leaves behind: its tables and the folder they are in."""

    out_dir: Path
    plan: Plan
    results: pd.DataFrame
    summary: pd.DataFrame
    degradation: pd.DataFrame
    traces: pd.DataFrame
    computed_chunks: int
    reused_chunks: int
    wall_s: float


def provenance(cfg: SweepConfig, source: str | None = None) -> dict:
    """Return package and JAX versions, device, date and config hash (for the resolved config)."""
    dev = jax.devices()[0]
    return {
        "hyperjax_version": __version__,
        "jax_version": jax.__version__,
        "device": f"{dev.platform}: {getattr(dev, 'device_kind', str(dev))} "
        f"(x{jax.device_count()})",
        "x64": bool(jax.config.jax_enable_x64),
        "date": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "config_hash": config_hash(cfg),
        "source": source,
    }


def _default_log(msg: str) -> None:
    print(f"[hyperjax] {msg}", file=sys.stderr, flush=True)


def run_sweep(
    cfg: SweepConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    progress: bool | None = None,
    log: Callable[[str], None] | None = None,
    source: str | None = None,
    design=None,
    executor: Executor | None = None,
) -> SweepResult:
    """Run a sweep into ``out_dir``: chunks, results.csv, summary.csv, degradation.csv, traces.

    Args:
        cfg: validated config.
        out_dir: output folder (created).
        resume: reuse finished chunk files of the same config hash.
        progress: tqdm bar (True) or log lines (False); None: a bar iff stderr is a terminal.
        log: where log lines go (default: stderr).
        source: the config's path, recorded in the resolved config.
        design: a Design to use instead of building cfg.design.
        executor: computes the chunks (hyperjax.executors; default: LocalExecutor, this
            process). The chunk files are written here either way.
    Returns:
        SweepResult (the plots and report are written by hyperjax.report).

    Example:
        >>> cfg = load_config("configs/default.yaml")              # doctest: +SKIP
        >>> result = run_sweep(cfg, "results/default")              # doctest: +SKIP
    """
    t0 = time.perf_counter()
    log = log or _default_log
    if executor is None:
        from hyperjax.executors import LocalExecutor  # imported here: it imports this module

        executor = LocalExecutor()
    out = Path(out_dir)
    p = plan(cfg, design)
    chunk_dir = out / "chunks"
    chunk_dir.mkdir(parents=True, exist_ok=True)
    if not resume:
        for old in chunk_dir.glob("c*-*.csv"):
            old.unlink()
        (chunk_dir / "traces.csv").unlink(missing_ok=True)
    resolved = {**resolved_dict(cfg), "provenance": provenance(cfg, source)}
    write_atomic(out / "config.resolved.yaml", dump_yaml(resolved))
    log(
        f"{cfg.name}: {len(p.combos)} static combinations, {p.trajectories} trajectories of "
        f"{cfg.steps} steps, {len(p.chunks)} chunks -> {out}"
    )

    bar = sys.stderr.isatty() if progress is None else progress
    prog = _Progress(p.trajectories, cfg.name, bar, log)
    computed = reused = 0
    todo = []
    try:
        for c, k, start, stop in p.chunks:
            header = _chunk_header(p, c, k, stop - start)
            if resume and _read_chunk(chunk_path(out, c, k), header) is not None:
                reused += 1
                prog.advance(stop - start, p.combos[c].label, True, reused, len(p.chunks))
            else:
                todo.append((c, k, start, stop))
        # chunks may finish in any order (Dask); each is written as soon as it is back
        with contextlib.closing(executor.map_chunks(p, todo, log)) as finished:
            for (c, k, start, stop), rows in finished:
                header = _chunk_header(p, c, k, stop - start)
                write_atomic(chunk_path(out, c, k), header + to_csv(rows))
                computed += 1
                done = reused + computed
                prog.advance(stop - start, p.combos[c].label, False, done, len(p.chunks))
    finally:
        prog.close()
    results = pd.concat(
        [
            _read_chunk(chunk_path(out, c, k), _chunk_header(p, c, k, stop - start))
            for c, k, start, stop in p.chunks
        ],
        ignore_index=True,
    )
    traces = _traces(p, out, resume, log)
    summary = summarize(results)
    degr = degradation(results)
    write_atomic(out / "results.csv", to_csv(results))
    write_atomic(out / "summary.csv", to_csv(summary))
    write_atomic(out / "degradation.csv", to_csv(degr))
    if not traces.empty:
        write_atomic(out / "traces.csv", to_csv(traces, float_format="%.7g"))
    else:
        (out / "traces.csv").unlink(missing_ok=True)  # not left over from an earlier run
    wall = time.perf_counter() - t0
    n_div = int(results["diverged"].astype(bool).sum())
    log(
        f"{cfg.name}: {p.trajectories} trajectories ({n_div} diverged) in {wall:.1f} s; "
        f"{computed} chunks computed, {reused} reused"
    )
    return SweepResult(out, p, results, summary, degr, traces, computed, reused, wall)


def _traces(p: Plan, out: Path, resume: bool, log: Callable[[str], None]) -> pd.DataFrame:
    """Return the example traces, reusing DIR/chunks/traces.csv when resuming."""
    if p.config.outputs.traces == 0:
        return pd.DataFrame()
    path = out / "chunks" / "traces.csv"
    header = (
        f"{_CHUNK_TAG} hash={p.hash} traces={p.config.outputs.traces} "
        f"points={p.config.outputs.trace_points}\n"
    )
    if resume and path.exists():
        first, _, body = path.read_text().partition("\n")
        if first + "\n" == header:
            return read_csv(io.StringIO(body))
    log(f"tracing {len(example_points(p.config))} example points")
    frame = _trace_frame(p)
    # traces are for plots: 7 significant digits keep the files small
    text = to_csv(frame, float_format="%.7g")
    write_atomic(path, header + text)
    return read_csv(io.StringIO(text))


__all__ = [
    "DEGRADATION_METRICS",
    "PERTURBATION_AXES",
    "Combo",
    "Plan",
    "SweepResult",
    "build_design",
    "chunk_path",
    "degradation",
    "example_points",
    "metric_columns",
    "plan",
    "provenance",
    "read_csv",
    "run_sweep",
    "solver_label",
    "summarize",
    "to_csv",
    "write_atomic",
]
