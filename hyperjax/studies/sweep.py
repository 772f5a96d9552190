"""Sweeps: run a plan in resumable chunks and assemble its tables.

Pipeline of one sweep (``run_sweep``):

1. ``hyperjax.studies.plan.plan``: the static combinations, their grids and chunks;
2. chunks: each grid is cut into chunks of ``outputs.chunk_size`` trajectories (the last one
   padded, so no chunk recompiles); an executor (hyperjax.studies.executors: this process, or Dask
   workers) computes them, and each finished chunk is written here, atomically, to
   ``DIR/chunks/cCCC-KKKKK.csv`` with the config hash and the digest of the designs' gains on
   its first line. ``resume=True`` reuses every chunk file whose hashes match and recomputes
   the rest, with the designs stored in ``DIR/chunks/designs.yaml`` (certified again, never
   solved anew: a resumed study does not mix designs);
3. assembly: ``results.csv`` (one row per trajectory) is read back from the chunk files, so a
   resumed run and an uninterrupted one give the same bytes; ``summary.csv`` and
   ``degradation.csv`` are computed from it (``hyperjax.studies.stats``), in the config's order;
   ``designs.yaml`` (``hyperjax.studies.designs``) records the P, K, mu of every design used,
   exactly, for a later config's ``design: {stored: DIR/designs.yaml}``.
4. a study of held implementations against the sampling period (``simulation.sampling`` with
   zoh / semi_implicit / implicit and 3+ levels of ``sampling_period``) that sets
   ``metrics.sampling_margin`` also bisects each implementation's sampling margin
   (``sampling_margins.csv``, ``sampling_margins``).

Diverged trajectories (|x| above the bound or non-finite) are counted in every table and
excluded from the medians, percentiles and maxima.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import io
import math
import shutil
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax import __version__
from hyperjax.analysis import margins as mg
from hyperjax.engine.axes import AXES, perturbation_axes, worst_level
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.implementations import IMPLEMENTATIONS
from hyperjax.engine.simulator import CompileTimes, compile_times
from hyperjax.errors import IncompleteResultsError, OutputFolderError
from hyperjax.studies.config import (
    SweepConfig,
    config_hash,
    dump_yaml,
    level_warnings,
    resolved_dict,
)
from hyperjax.studies.designs import DESIGNS_FILE, designs_text, reused_designs
from hyperjax.studies.interrupts import raise_if_interrupted
from hyperjax.studies.io import (
    FolderLock,
    checksum,
    prepare_output_folder,
    read_csv,
    to_csv,
    write_atomic,
)
from hyperjax.studies.outputs import Units
from hyperjax.studies.plan import Plan, _cast, applies, plan, solver_label
from hyperjax.studies.stats import degradation, summarize

if TYPE_CHECKING:
    from hyperjax.engine.rollout import RolloutConfig
    from hyperjax.studies.executors import Executor

_CHUNK_TAG = "# hyperjax-chunk"
# the sweep's resumable units, for the output guard (hyperjax.studies.outputs)
CHUNKS = Units("chunks", "c*-*.csv")


# ---------------------------------------------------------------- chunks


def chunk_path(out_dir: Path, combo: int, chunk: int) -> Path:
    """Return DIR/chunks/cCCC-KKKKK.csv."""
    return Path(out_dir) / "chunks" / f"c{combo:03d}-{chunk:05d}.csv"


def _chunk_header(p: Plan, combo: int, chunk: int, rows: int) -> str:
    return (
        f"{_CHUNK_TAG} hash={p.hash} designs={p.design_digest} combo={combo} chunk={chunk} "
        f"rows={rows}\n"
    )


def _read_chunk(path: Path, header: str) -> pd.DataFrame | None:
    """Return the chunk's rows if the file exists, its header matches and its checksum holds."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError):
        return None
    first, _, body = text.partition("\n")
    stem, _, digest = first.rpartition(" sha256=")
    if stem + "\n" != header or digest != checksum(body):
        return None
    try:
        df = read_csv(io.StringIO(body))
    except (ValueError, pd.errors.ParserError):
        return None  # unreadable: recompute it
    expected = int(header.rsplit("rows=", 1)[1])
    return df if len(df) == expected else None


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

    The first is the unperturbed point (every axis at its baseline); then, for each swept
    perturbation axis in registry order (noise power, delay, sampling period, ...), that axis
    at its level farthest from the baseline.
    """
    given = cfg.given_axes
    base = {a: AXES[a].baseline_of(cfg.levels(a)) for a in given}
    points = [("unperturbed", dict(base))]
    for axis in perturbation_axes():
        if axis not in AXES or axis not in given or len(cfg.levels(axis)) < 2:
            continue
        spec = AXES[axis]
        worst = worst_level(axis, cfg.levels(axis))
        unit = f" {spec.unit}" if spec.unit else ""
        points.append((f"{axis} = {worst:g}{unit}", {**base, axis: worst}))
    return points[: cfg.outputs.traces]


def _trace_frame(p: Plan) -> pd.DataFrame:
    """Re-run the example points with traces for the first sampling mode, integrator, integral
    level and design."""
    cfg = p.config
    dt, n = cfg.simulation.dt, cfg.plant.n
    points = example_points(cfg)
    every = max(1, cfg.steps // cfg.outputs.trace_points)
    model = cfg.uncertainty()
    seed = cfg.grid.seeds[0]
    frames = []
    for combo in p.combos:
        if (combo.sampling, combo.integrator, combo.integral) != (
            cfg.simulation.sampling[0],
            cfg.simulation.integrator[0],
            cfg.simulation.integral[0],
        ):
            continue
        parts, v_mins = [], []
        for _, values in points:
            values = {a: v if applies(a, combo.solver) else None for a, v in values.items()}
            leaves = {
                AXES[a].leaf: [AXES[a].leaf_value(v, dt)]
                for a, v in values.items()
                if AXES[a].leaf != "delta_A" and v is not None
            }
            scale = values.get("uncertainty_scale", 0.0)
            scen, _ = grid(
                x0=cfg.grid.x0[:1],
                gains=p.gains[0],
                seeds=[seed],
                delta_A=(lambda row, s=scale: model.sample(n, s, seed)) if scale else None,
                **leaves,
            )
            parts.append(scen)
            v_min = values.get("v_min")
            v_mins.append(np.nan if v_min is None else v_min)
        scen = jax.tree_util.tree_map(lambda *a: jnp.concatenate(a), *parts)
        if cfg.simulation.precision == "float32":
            scen = _cast(scen, jnp.float32)
        _, trace = simulate(replace(combo.rollout, trace_every=every), scen)
        norm = np.sqrt(np.sum(np.asarray(trace.x, dtype=np.float64) ** 2, axis=-1))
        for j, (label, _) in enumerate(points):
            m = trace.t.shape[1]
            u = np.asarray(trace.u_applied[j], dtype=np.float64)
            frames.append(
                pd.DataFrame(
                    {
                        "example": j,
                        "example_label": label,
                        "controller": combo.controller,
                        "solver": combo.solver,
                        "steps_per_update": pd.array([combo.steps_per_update] * m, dtype="Int64"),
                        "v_min": v_mins[j],
                        "t": np.asarray(trace.t[j], dtype=np.float64),
                        "norm_x": norm[j],
                        "log_v": np.asarray(trace.log_v[j], dtype=np.float64),
                        # one column per input when m > 1: the largest |u_i| is plotted
                        "u_applied": u if u.ndim == 1 else np.max(np.abs(u), axis=-1),
                    }
                )
            )
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True)


# ---------------------------------------------------------------- sampling margins

# the sampling margin's convergence test: tail max |x| below this, no divergence
SAMPLING_THRESHOLD = 1e-4
# interior levels per round and rounds: the bracket shrinks by (points + 1)^rounds
SAMPLING_POINTS, SAMPLING_ROUNDS = 3, 3


def sampling_margin(
    config: RolloutConfig,
    gains,
    x0,
    low_steps: int,
    high_steps: int,
    *,
    threshold: float = SAMPLING_THRESHOLD,
    points: int = SAMPLING_POINTS,
    rounds: int = SAMPLING_ROUNDS,
) -> mg.Bracket:
    """Bisect the largest sampling period (in steps of dt) at which one loop still converges.

    "Converges" is the amplitude-threshold test of the delay margins
    (hyperjax.analysis.margins): tail max |x| <= threshold and no divergence, from every x0,
    without noise or delay. Each round simulates ``points`` periods x len(x0) trajectories in
    one batch of a fixed size (one compiled program per loop); the levels are geometric whole
    steps, so 3 rounds of 3 shrink a bracket of ratio R to about R^(1/64).

    Args:
        config: the loop's RolloutConfig (a held implementation).
        gains: its Gains; x0: [m, n] initial states.
        low_steps, high_steps: the bracket's ends, sample_steps (h = steps * dt).
        threshold, points, rounds: the convergence test and the bisection's effort.
    Returns:
        Bracket in steps (status 'none': even low_steps fails; 'beyond': high_steps passes).

    Example:
        >>> sampling_margin(cfg, gains, [[1.0, 0, 0]], 1, 100).margin * cfg.dt  # doctest: +SKIP
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    size = max(points, 2)

    def passes(levels: np.ndarray) -> np.ndarray:
        steps = [int(v) for v in levels]
        padded = steps + [steps[-1]] * (size - len(steps))
        scen, table = grid(x0=x0, gains=gains, seeds=[0], sample_steps=padded)
        metrics, _ = simulate(config, scen)
        ok = (np.asarray(metrics.tail_max_norm) <= threshold) & ~np.asarray(metrics.diverged)
        verdict = pd.Series(ok).groupby(table["sample_steps"].to_numpy()).all()
        return np.array([bool(verdict[s]) for s in steps])

    # geometric levels: the bracket spans decades of h
    return mg.bisect(
        passes, low_steps, high_steps, points=points, rounds=rounds, log=True, integer=True
    )


def _held_study(cfg: SweepConfig) -> bool:
    held = [m for m in cfg.simulation.sampling if IMPLEMENTATIONS[m].holds_input]
    asked = cfg.metrics.sampling_margin
    return asked and bool(held) and len(cfg.levels("sampling_period")) >= 3


def sampling_margins(p: Plan, log: Callable[[str], None] | None = None) -> pd.DataFrame:
    """Return the sampling margin of every held implementation, controller and design.

    The bracket runs from the smallest to 4x the largest tested sampling period, without
    noise or delay, from the config's initial states (one row per combination and design).
    """
    cfg, log = p.config, log or _default_log
    if not _held_study(cfg):
        return pd.DataFrame()
    dt = cfg.simulation.dt
    periods = cfg.levels("sampling_period")
    low = max(1, round(min(periods) / dt))
    high = max(low + 1, round(4 * max(periods) / dt))
    rows = []
    t0 = time.perf_counter()
    for combo in p.combos:
        if not IMPLEMENTATIONS[combo.sampling].holds_input or combo.integral:
            continue
        for (label, _), gains in zip(p.designs, p.gains, strict=True):
            b = sampling_margin(combo.rollout, gains, cfg.grid.x0, low, high)
            rows.append(
                {
                    "controller": combo.controller,
                    "solver": solver_label(combo.solver, combo.steps_per_update),
                    "sampling": combo.sampling,
                    "design": label,
                    "mu": float(gains.mu),
                    "kind": "amplitude threshold",
                    "threshold": SAMPLING_THRESHOLD,
                    "margin_s": b.margin * dt,
                    "bracket_low_s": min(b.good, b.bad) * dt,
                    "bracket_high_s": max(b.good, b.bad) * dt,
                    "status": b.status,
                    "rollouts": b.evaluations * len(cfg.grid.x0),
                }
            )
    log(f"{cfg.name}: sampling margins of {len(rows)} loops in {time.perf_counter() - t0:.1f} s")
    return pd.DataFrame(rows)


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
    warnings: list[str] = field(default_factory=list)  # levels not to be trusted (the report)
    # the held implementations' sampling margins (empty unless the study varies h)
    margins: pd.DataFrame = field(default_factory=pd.DataFrame)
    # per computed static combination, what making and running its program took here
    programs: list[dict] = field(default_factory=list)


def provenance(cfg: SweepConfig, source: str | None = None) -> dict:
    """Return package and JAX versions, device kind and config hash (for the resolved config).

    Only what a rerun of the same config on the same kind of device reproduces, so that a
    committed config.resolved.yaml does not change on a rerun: no date, no host or device
    count, and the source path relative to the working directory when it lies below it. The
    run's date is in :func:`run_environment` (``chunks/environment.yaml``, not committed).
    """
    dev = jax.devices()[0]
    if source is not None:
        path = Path(source).resolve()
        with contextlib.suppress(ValueError):  # outside the working directory: kept as given
            source = path.relative_to(Path.cwd().resolve()).as_posix()
    return {
        "hyperjax_version": __version__,
        "jax_version": jax.__version__,
        "device": f"{dev.platform}: {getattr(dev, 'device_kind', str(dev))}",
        "x64": bool(jax.config.jax_enable_x64),
        "config_hash": config_hash(cfg),
        "source": source,
        **_canonical_provenance(cfg),
    }


def _canonical_provenance(cfg: SweepConfig) -> dict:
    """The canonical form's conditioning, for a plant other than the chain ({} for the chain)."""
    cf = cfg.plant.canonical()
    if cf is None:
        return {}
    return {
        "canonical_form": {
            "indices": list(cf.indices),
            "input_order": [j + 1 for j in cf.input_order],  # 1-based, as the report
            "cond_T": float(f"{cf.cond_T:.6g}"),
        }
    }


def _program_rows(p: Plan, times: dict[int, CompileTimes], wall: dict[int, float]) -> list[dict]:
    """Per static combination computed in this process: its compile and run seconds."""
    rows = []
    for c in sorted(times):
        t = times[c]
        rows.append(
            {
                "combination": p.combos[c].label,
                "trajectories": len(p.tables[c]),
                "trace_s": round(t.trace_s, 3),
                "lower_s": round(t.lower_s, 3),
                "compile_s": round(t.compile_s, 3),
                "loaded_from_cache": t.loaded > 0,
                "run_s": round(max(wall[c] - t.total_s, 0.0), 3),
            }
        )
    return rows


def _programs_line(rows: list[dict]) -> str:
    """One log line summing ``_program_rows``."""
    if not rows:
        return "every chunk was reused, no program ran"
    total = {k: sum(r[k] for r in rows) for k in ("trace_s", "lower_s", "compile_s", "run_s")}
    loaded = sum(r["loaded_from_cache"] for r in rows)
    slowest = max(rows, key=lambda r: r["compile_s"])
    return (
        f"{len(rows)} programs: tracing {total['trace_s']:.1f} s, lowering "
        f"{total['lower_s']:.1f} s, compiling {total['compile_s']:.1f} s ({loaded} loaded from "
        f"the compilation cache; slowest {slowest['compile_s']:.2f} s, "
        f"{slowest['combination']}), running {total['run_s']:.1f} s"
    )


def run_environment(programs: list[dict] | None = None, traces: dict | None = None) -> dict:
    """Return what changes from run to run or machine to machine: date, device count, Python;
    after a run, what its programs (``_program_rows``) and example traces took."""
    env = {
        "date": _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat(),
        "devices": jax.device_count(),
        "python": sys.version.split()[0],
    }
    if programs is not None:
        env["programs"] = programs
    if traces is not None:
        env["example_traces"] = traces
    return env


def _default_log(msg: str) -> None:
    print(f"[hyperjax] {msg}", file=sys.stderr, flush=True)


def run_sweep(
    cfg: SweepConfig,
    out_dir: str | Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    locked: bool = False,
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
        overwrite: discard the chunk files in ``out_dir`` first. Without resume or overwrite a
            folder that holds chunk files is refused (OutputFolderError): nothing is deleted
            unless asked. Earlier results.csv etc. are replaced only once every chunk is in.
        locked: the caller already holds the lock (the CLI: ``out_dir`` is then the staging
            folder of hyperjax.studies.outputs.staged_output, which the CLI swaps in after the
            report is written); otherwise the run locks ``out_dir`` itself.
        progress: tqdm bar (True) or log lines (False); None: a bar iff stderr is a terminal.
        log: where log lines go (default: stderr).
        source: the config's path, recorded in the resolved config.
        design: a Design to use instead of building cfg.design.
        executor: computes the chunks (hyperjax.studies.executors; default: LocalExecutor, this
            process). The chunk files are written here either way.
    Returns:
        SweepResult (the plots and report are written by hyperjax.studies.report).

    Example:
        >>> cfg = load_config("configs/default.yaml")              # doctest: +SKIP
        >>> result = run_sweep(cfg, "results/default")              # doctest: +SKIP
    """
    t0 = time.perf_counter()
    log = log or _default_log
    if executor is None:
        from hyperjax.studies.executors import LocalExecutor

        executor = LocalExecutor()
    out = prepare_output_folder(out_dir)
    with contextlib.nullcontext() if locked else FolderLock(out):
        return _run_locked(cfg, out, t0, resume, overwrite, progress, log, source, design, executor)


def _existing_chunks(out: Path, p: Plan) -> tuple[list[Path], int]:
    """Return (chunk files in DIR/chunks, how many of them belong to this plan and are valid)."""
    files = sorted((out / "chunks").glob("c*-*.csv"))
    valid = sum(
        _read_chunk(chunk_path(out, c, k), _chunk_header(p, c, k, stop - start)) is not None
        for c, k, start, stop in p.chunks
        if chunk_path(out, c, k).exists()
    )
    return files, valid


def _stored_designs(out: Path, cfg: SweepConfig, log: Callable[[str], None]):
    """The designs of the run being resumed (DIR/chunks/designs.yaml), certified again."""
    choices = cfg.designs()
    return reused_designs(
        out / "chunks" / DESIGNS_FILE,
        config_hash(cfg),
        [c.label for c in choices],
        blocks=cfg.plant.blocks,
        n=cfg.plant.n,
        nus=[c.section.nu for c in choices],
        log=log,
    )


def _run_locked(cfg, out, t0, resume, overwrite, progress, log, source, design, executor):
    stored = _stored_designs(out, cfg, log) if resume and design is None else None
    p = plan(cfg, design if stored is None else stored[0])
    designs_file = (
        stored[1]
        if stored is not None
        else designs_text(p.designs, blocks=cfg.plant.blocks, config_hash=p.hash)
    )
    chunk_dir = out / "chunks"
    files, valid = _existing_chunks(out, p)
    if files and not resume and not overwrite:
        raise OutputFolderError(
            f"{out} already holds {len(files)} chunk files ({valid} of them finished chunks of "
            "this very config); nothing was changed. Rerun with --resume to keep them and "
            "compute the rest, with --overwrite to discard them, or choose another --out"
        )
    if overwrite:
        for old in files:
            old.unlink()
        (chunk_dir / "traces.csv").unlink(missing_ok=True)
    elif resume and files:
        other = len(files) - valid
        log(
            f"resume: reusing {valid} of {len(p.chunks)} planned chunks"
            + (
                f"; {other} chunk files in {chunk_dir} belong to another config or are corrupt "
                "and will be recomputed"
                if other
                else ""
            )
            + ("; the config changed, so nothing can be reused" if valid == 0 else "")
        )
    chunk_dir.mkdir(exist_ok=True)
    warnings = level_warnings(cfg)
    for w in warnings:
        log(f"warning: {w}")
    resolved = {**resolved_dict(cfg), "provenance": provenance(cfg, source)}
    resolved_text = dump_yaml(resolved)
    # the config of the run in progress; config.resolved.yaml is replaced only at the end
    write_atomic(chunk_dir / "config.resolved.yaml", resolved_text)
    write_atomic(chunk_dir / "environment.yaml", dump_yaml(run_environment()))
    # the designs every chunk is computed with: --resume reuses them instead of solving again
    write_atomic(chunk_dir / DESIGNS_FILE, designs_file)
    log(
        f"{cfg.name}: {len(p.combos)} static combinations, {p.trajectories} trajectories of "
        f"{cfg.steps} steps, {len(p.chunks)} chunks -> {out}"
    )

    bar = sys.stderr.isatty() if progress is None else progress
    prog = _Progress(p.trajectories, cfg.name, bar, log)
    computed = reused = 0
    todo = []
    times: dict[int, CompileTimes] = {}  # per combination computed here
    wall: dict[int, float] = {}
    try:
        for c, k, start, stop in p.chunks:
            header = _chunk_header(p, c, k, stop - start)
            if resume and _read_chunk(chunk_path(out, c, k), header) is not None:
                reused += 1
                prog.advance(stop - start, p.combos[c].label, True, reused, len(p.chunks))
            else:
                todo.append((c, k, start, stop))
        # chunks may finish in any order (Dask); each is written as soon as it is back. What
        # this process compiled and ran since the last chunk came back is that chunk's (a
        # local executor computes one chunk per step; Dask workers compile out of sight)
        with (
            contextlib.closing(executor.map_chunks(p, todo, log)) as finished,
            compile_times() as since,
        ):
            tick = time.perf_counter()
            for (c, k, start, stop), rows in finished:
                now = time.perf_counter()
                times.setdefault(c, CompileTimes()).add(since.drain())
                wall[c] = wall.get(c, 0.0) + now - tick
                header = _chunk_header(p, c, k, stop - start)
                body = to_csv(rows)
                write_atomic(
                    chunk_path(out, c, k), f"{header[:-1]} sha256={checksum(body)}\n{body}"
                )
                computed += 1
                done = reused + computed
                prog.advance(stop - start, p.combos[c].label, False, done, len(p.chunks))
                raise_if_interrupted()
                tick = time.perf_counter()
    finally:
        prog.close()
    parts, missing = [], []
    for c, k, start, stop in p.chunks:
        rows = _read_chunk(chunk_path(out, c, k), _chunk_header(p, c, k, stop - start))
        (missing.append(chunk_path(out, c, k).name) if rows is None else parts.append(rows))
    if missing:
        raise IncompleteResultsError(
            f"{out}: {len(missing)} of {len(p.chunks)} planned chunks are missing or corrupt "
            f"after the run ({', '.join(missing[:5])}{', ...' if len(missing) > 5 else ''}); "
            "the previous results were left in place. Rerun with --resume to recompute them"
        )
    results = pd.concat(parts, ignore_index=True)
    if len(results) != p.trajectories:
        raise IncompleteResultsError(
            f"{out}: assembled {len(results)} rows but {p.trajectories} trajectories were planned"
        )
    tick = time.perf_counter()
    with compile_times() as traced:  # the example traces compile programs of their own
        traces = _traces(p, out, resume, log)
    traced_s = time.perf_counter() - tick
    margins = sampling_margins(p, log)
    summary = summarize(results)
    degr = degradation(results, cfg.outputs.context_axes)
    write_atomic(out / "results.csv", to_csv(results))
    write_atomic(out / "summary.csv", to_csv(summary))
    write_atomic(out / "degradation.csv", to_csv(degr))
    write_atomic(out / "config.resolved.yaml", resolved_text)
    write_atomic(out / DESIGNS_FILE, designs_file)
    if not traces.empty:
        write_atomic(out / "traces.csv", to_csv(traces, float_format="%.7g"))
    else:
        (out / "traces.csv").unlink(missing_ok=True)  # not left over from an earlier run
    if not margins.empty:
        write_atomic(out / "sampling_margins.csv", to_csv(margins))
    else:
        (out / "sampling_margins.csv").unlink(missing_ok=True)
    # a Dask executor's workers compile and run out of this process's sight
    local = executor.name == "local"
    programs = _program_rows(p, times, wall) if local else []
    traces_took = {
        "seconds": round(traced_s, 3),
        "making_programs_s": round(traced.total_s, 3),
        "loaded_from_cache": traced.loaded,
    }
    write_atomic(chunk_dir / "environment.yaml", dump_yaml(run_environment(programs, traces_took)))
    elapsed = time.perf_counter() - t0
    n_div = int(results["diverged"].astype(bool).sum())
    log(
        f"{cfg.name}: {p.trajectories} trajectories ({n_div} diverged) in {elapsed:.1f} s; "
        f"{computed} chunks computed, {reused} reused"
        + (f"; {_programs_line(programs)}" if local else "")
        + (
            f"; example traces {traced_s:.1f} s, {traced.total_s:.1f} s of it making their programs"
            if cfg.outputs.traces
            else ""
        )
    )
    return SweepResult(
        out,
        p,
        results,
        summary,
        degr,
        traces,
        computed,
        reused,
        elapsed,
        warnings,
        margins,
        programs,
    )


def _traces(p: Plan, out: Path, resume: bool, log: Callable[[str], None]) -> pd.DataFrame:
    """Return the example traces, reusing DIR/chunks/traces.csv when resuming."""
    if p.config.outputs.traces == 0:
        return pd.DataFrame()
    path = out / "chunks" / "traces.csv"
    header = (
        f"{_CHUNK_TAG} hash={p.hash} traces={p.config.outputs.traces} "
        f"points={p.config.outputs.trace_points}\n"
    )
    if resume:
        try:
            first, _, body = path.read_text().partition("\n")
            stem, _, digest = first.rpartition(" sha256=")
            if stem + "\n" == header and digest == checksum(body):
                return read_csv(io.StringIO(body))
        except (OSError, UnicodeDecodeError, ValueError, pd.errors.ParserError):
            pass  # missing, damaged or not a file: traced again
    log(f"tracing {len(example_points(p.config))} example points")
    frame = _trace_frame(p)
    # traces are for plots: 7 significant digits keep the files small
    text = to_csv(frame, float_format="%.7g")
    write_atomic(path, f"{header[:-1]} sha256={checksum(text)}\n{text}")
    return read_csv(io.StringIO(text))


__all__ = [
    "CHUNKS",
    "SweepResult",
    "chunk_path",
    "example_points",
    "provenance",
    "run_environment",
    "run_sweep",
]
