"""``hyperjax bench --programs``: the compiled programs of each shipped study and their cost.

A sweep compiles one program per static combination (``hyperjax.studies.plan``), for its chunk
shape. For each study this section plans the config, builds each combination's first chunk as
the sweep does (padded to the chunk size, split over the local devices) and times, with the
persistent compilation cache off, the three stages of making its program:

- ``trace_s``: Python to jaxpr (``jit(...).trace``);
- ``lower_s``: jaxpr to a StableHLO module (``.lower()``);
- ``compile_s``: XLA's optimisation and code generation (``.compile()``);

and counts the module's operations (``hlo_ops``: StableHLO ops in the lowered text, loops'
bodies once), the size that compile time grows with. Nothing is run. First, the benchmark's
standard case and variants with one part changed (``STANDARD_PARTS``): what the V solver,
the family and the noise channel add to a program.
"""

from __future__ import annotations

import contextlib
import re
import time
from dataclasses import replace
from pathlib import Path

import jax
from jax.experimental.compilation_cache import compilation_cache

from hyperjax.core.ilf import Family
from hyperjax.engine import simulator
from hyperjax.engine.batch import chunk_of, device_chunk
from hyperjax.studies.bench.cases import BATCH, CASES, STEPS, scenarios
from hyperjax.studies.plan import plan

# configs/ holds the shipped sweep studies and three configs of other commands
OTHER_COMMANDS = ("paper", "tune_delay_noise", "worstcase")


def shipped_studies(folder: str | Path = "configs") -> list[Path]:
    """The sweep configs of ``folder`` (run from the repository root), by name."""
    return [p for p in sorted(Path(folder).glob("*.yaml")) if p.stem not in OTHER_COMMANDS]


_OP = re.compile(r"\b(?:stablehlo|chlo|mhlo|func)\.[a-z_]+")


def hlo_ops(text: str) -> int:
    """Count the operations of a lowered module's text (``stablehlo.add`` and the like)."""
    return sum(1 for line in text.splitlines() if _OP.search(line))


def _first_chunk(p, c: int):
    """Combination c's first chunk as ``run_chunk`` and ``simulate`` build it."""
    size = min(p.chunk_size, len(p.tables[c]))
    first = jax.tree_util.tree_map(lambda a: a[:size], p.scenarios[c])  # run_chunk's rows
    return chunk_of(first, 0, device_chunk(size), simulator.batch_sharding())


@contextlib.contextmanager
def persistent_cache_off():
    """Turn JAX's persistent compilation cache off inside the block, and on again after.

    Setting ``jax_enable_compilation_cache`` is not enough once the process has compiled
    something: JAX decides whether it uses the cache at its first compile and keeps that
    answer until ``reset_cache`` (seen here: a run after the cache folder had been filled
    loaded the default study's programs in 0.1-0.2 s instead of compiling them in 2-3 s).
    """
    before = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    compilation_cache.reset_cache()
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", before)
        compilation_cache.reset_cache()


def _make(fn, *args) -> dict:
    """Trace, lower and compile the jitted ``fn`` for ``args``; the seconds and op count.

    Raises if the persistent cache answered (the seconds would be a load, not a compile).
    Where nothing was compiled, the process held an identical program already (the notes
    say so)."""
    with simulator.compile_times() as made:
        t0 = time.perf_counter()
        traced = fn.trace(*args)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        lowered.compile()
        t3 = time.perf_counter()
    if made.loaded:
        raise RuntimeError(
            "bench --programs: the persistent compilation cache answered although it was "
            "turned off; its seconds would be a load, not a compile"
        )
    return {
        "section": "programs",
        "trace_s": round(t1 - t0, 3),
        "lower_s": round(t2 - t1, 3),
        "compile_s": round(t3 - t2, 3),
        "hlo_ops": hlo_ops(lowered.as_text()),
        "shared": made.executables == 0,
    }


def _notes(made: dict, text: str) -> str:
    shared = "; the executable of an identical program made earlier in this run"
    return text + (shared if made.pop("shared") else "")


# what the parts of the standard case's program cost: the case, then one part changed
STANDARD_PARTS = (
    ("hyperexponential, exact V (the standard case)", {}),
    ("finite_time, exact V", {"controller": Family.FINITE_TIME}),
    ("linear (no V solver)", {"controller": Family.LINEAR}),
    ("hyperexponential, exact V, noise channel on", {"noise": True}),
)


def standard_case_rows(batch: int = BATCH, steps: int = STEPS) -> list[dict]:
    """The benchmark's standard case and variants with one part changed: what each part adds
    to the program's size and compile time (persistent cache off, every program new)."""
    case = CASES["he_exact"]
    base = case.config(steps)
    sc = simulator.shard_batch(scenarios(case, batch))
    rows = []
    with persistent_cache_off():
        for label, change in STANDARD_PARTS:
            # not simulator.program: the benchmark's own runs in this process may hold the
            # standard case's program there already, and it would not be compiled again
            fn = jax.jit(simulator.rollouts, static_argnums=0)
            made = _make(fn, replace(base, **change), sc)
            what = case.description if not change else f"{case.description}, one part changed"
            notes = _notes(made, what)
            rows.append(
                {
                    "case": f"standard case: {label}",
                    "batch": batch,
                    "steps": steps,
                    "dtype": case.dtype,
                    **made,
                    "notes": notes,
                }
            )
    return rows


def program_rows(configs, log=print) -> list[dict]:
    """Per shipped study and static combination: trace, lower and compile seconds, ops.

    Args:
        configs: (path, SweepConfig) pairs, every one loaded before any work (``load_config``).
        log: where a line per study goes.
    Returns:
        rows for the bench CSV (section ``programs``).
    """
    rows = []
    with persistent_cache_off():
        for path, cfg in configs:
            p = plan(cfg)
            study = []
            for c, combo in enumerate(p.combos):
                part = _first_chunk(p, c)
                made = _make(simulator.program(combo.rollout), part)  # the sweep's own program
                notes = _notes(made, f"{len(p.combos)} programs in {Path(path).name}")
                study.append(
                    {
                        "case": f"{p.config.name}: {combo.label}",
                        "batch": int(part.x0.shape[0]),
                        "steps": p.config.steps,
                        "dtype": p.config.simulation.precision,
                        **made,
                        "notes": notes,
                    }
                )
            rows += study
            total = sum(r["trace_s"] + r["lower_s"] + r["compile_s"] for r in study)
            worst = max(study, key=lambda r: r["compile_s"])
            log(
                f"  {p.config.name}: {len(study)} programs, {total:.1f} s to make them "
                f"(slowest compile {worst['compile_s']:.2f} s, {worst['hlo_ops']} ops)"
            )
    return rows


def format_programs(rows: list[dict]) -> str:
    """The programs section as a table: per study, its programs and their seconds."""
    head = f"{'program':<72}{'trace_s':>8}{'lower_s':>8}{'compile_s':>10}{'hlo_ops':>8}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case'][:72]:<72}{r['trace_s']:>8.2f}{r['lower_s']:>8.2f}"
            f"{r['compile_s']:>10.2f}{r['hlo_ops']:>8}"
        )
    return "\n".join(lines)


__all__ = [
    "OTHER_COMMANDS",
    "STANDARD_PARTS",
    "format_programs",
    "hlo_ops",
    "program_rows",
    "shipped_studies",
    "standard_case_rows",
]
