"""Timing: one case's compile and steady-call times and memory, the baselines, the numpy
reference, and a case run in a fresh process."""

from __future__ import annotations

import json
import math
import resource
import statistics
import subprocess
import sys
import time
from dataclasses import asdict

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.analysis.reference import band_limited_noise, reference_rollout
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import simulate
from hyperjax.studies.bench.baselines import honest_batch, naive_batch
from hyperjax.studies.bench.cases import (
    _RESULT_TAG,
    DT,
    MU,
    NAIVE_ITERATIONS,
    Case,
    N,
    _gains,
    initial_states,
    scenarios,
)


def _rss_mb() -> float:
    """ru_maxrss of this process in MB (Linux reports KiB, macOS bytes)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def _device() -> str:
    devs = jax.devices()
    return f"{devs[0].platform}:{devs[0].device_kind} x{len(devs)}"


def _time_calls(call, repeats: int, budget_s: float) -> tuple[float, float, int, float]:
    """Return (first call time, median steady time, steady repeats, median CPU time) of call().

    At least one steady call; further ones only while the case stays within budget_s. The
    CPU time is this process's (all its threads): on a shared machine it is the cost that
    other processes' load does not inflate.
    """
    t0 = time.perf_counter()
    call()
    first = time.perf_counter() - t0
    runs: list[float] = []
    cpus: list[float] = []
    while len(runs) < max(1, repeats):
        if runs and first + sum(runs) + runs[-1] > budget_s:
            break
        t0, c0 = time.perf_counter(), time.process_time()
        call()
        runs.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return first, statistics.median(runs), len(runs), statistics.median(cpus)


def _row(case: str, batch: int, steps: int, dtype: str, timed, device: str, notes: str) -> dict:
    """A result row from _time_calls' (first, median, repeats, cpu)."""
    first, median, done, cpu = timed
    return {
        "case": case,
        "batch": batch,
        "steps": steps,
        "dtype": dtype,
        "compile_s": max(first - median, 0.0),
        "run_s_median": median,
        "traj_steps_per_s": batch * steps / median,
        "ns_per_step_core": 1e9 * cpu / (batch * steps),
        "peak_rss_mb": _rss_mb(),
        "device": device,
        "jax_version": jax.__version__,
        "repeats": done,
        "notes": notes,
    }


def measure_case(
    case: Case, batch: int, steps: int, repeats: int, budget_s: float, rss_at_import: float
) -> dict:
    """Time ``simulate`` on one case; return a result row (speedups filled in later)."""
    config = case.config(steps)
    sc = scenarios(case, batch)
    timed = _time_calls(lambda: simulate(config, sc), repeats, budget_s)
    notes = f"{case.description}; rss after import {rss_at_import:.0f} MB"
    return _row(case.name, batch, steps, case.dtype, timed, _device(), notes)


def _one_device(batch: int, n: int = N, dtype: str = "float64"):
    return jax.device_put(jnp.asarray(initial_states(batch, n), dtype=dtype), jax.devices()[0])


def _measure_baseline(
    baseline, label: str, notes: str, family: str, batch: int, steps: int, repeats, budget_s
) -> dict:
    """Time a jitted single-device baseline ``baseline(x0, P, K, mu, family=, steps=)``."""
    g = _gains()
    x0 = _one_device(batch)

    def call():
        jax.block_until_ready(baseline(x0, g.P, g.K, g.mu, family=family, steps=steps))

    timed = _time_calls(call, repeats, budget_s)
    device = f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind} x1"
    return _row(f"{label}:{family}", batch, steps, "float64", timed, device, notes)


def measure_naive(family: str, batch: int, steps: int, repeats: int, budget_s: float) -> dict:
    """Time the naive jitted baseline of ``family`` on ``batch`` trajectories."""
    notes = f"{NAIVE_ITERATIONS}-step V-space bisection, z @ P @ z, Euler, vmap, no noise"
    return _measure_baseline(
        naive_batch, "naive_jax", notes, family, batch, steps, repeats, budget_s
    )


def measure_honest(family: str, batch: int, steps: int, repeats: int, budget_s: float) -> dict:
    """Time the honest jitted baseline (bisection on ln l) of ``family`` on one device."""
    notes = f"{NAIVE_ITERATIONS}-step bisection on ln l, z @ P @ z, Euler, vmap, one device"
    return _measure_baseline(
        honest_batch, "honest_jax", notes, family, batch, steps, repeats, budget_s
    )


def measure_numpy(case: Case, trajectories: int, steps: int) -> dict:
    """Time the numpy reference on ``trajectories`` trajectories of ``case`` (one core)."""
    config = case.config(steps)
    g = {"P": PAPER_P, "K": PAPER_K, "mu": MU, "nu": 0.5}
    x0 = initial_states(trajectories)
    rng = np.random.default_rng(1)
    t0 = time.perf_counter()
    for i in range(trajectories):
        noise = None
        if case.noise_power > 0:
            noise = band_limited_noise(rng, steps, N, case.noise_power, case.noise_hold_steps, DT)
        reference_rollout(
            config,
            x0[i],
            g,
            noise=noise,
            delay_steps=case.delay_steps,
            sample_steps=case.sample_steps,
        )
    elapsed = time.perf_counter() - t0
    return {
        "case": f"numpy_reference:{case.name}",
        "batch": trajectories,
        "steps": steps,
        "dtype": "float64",
        "ns_per_step_core": 1e9 * elapsed / (trajectories * steps),
        "compile_s": 0.0,
        "run_s_median": elapsed,
        "traj_steps_per_s": trajectories * steps / elapsed,
        "peak_rss_mb": _rss_mb(),
        "device": "numpy (1 core)",
        "jax_version": jax.__version__,
        "repeats": 1,
        "notes": "per-trajectory Python loop; noise drawn in numpy (same statistics)",
    }


def _measure_isolated(
    case: Case, batch: int, steps: int, repeats: int, budget_s: float, attempts: int = 2
) -> dict:
    """Run measure_case in a fresh Python process (clean ru_maxrss); return its row.

    A worker that has not answered within 2 budget_s + 120 s is killed and retried once (a
    stuck XLA run must not hang the whole benchmark); a row of NaNs is returned if all fail.
    """
    job = json.dumps(
        {
            "case": asdict(case),
            "batch": batch,
            "steps": steps,
            "repeats": repeats,
            "budget": budget_s,
        }
    )
    timeout = 2.0 * budget_s + 120.0
    problems = []
    for _ in range(attempts):
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "hyperjax.studies.bench", "--worker", job],
                capture_output=True,
                text=True,
                check=False,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            problems.append(f"worker timed out after {timeout:.0f} s")
            continue
        for line in proc.stdout.splitlines():
            if line.startswith(_RESULT_TAG):
                return json.loads(line[len(_RESULT_TAG) :])
        problems.append(f"worker exited with status {proc.returncode}: {proc.stderr[-500:]}")
    print(f"  {case.name} batch {batch} FAILED: {'; '.join(problems)}", file=sys.stderr)
    nan = math.nan
    return {
        "case": case.name,
        "batch": batch,
        "steps": steps,
        "compile_s": nan,
        "run_s_median": nan,
        "traj_steps_per_s": nan,
        "peak_rss_mb": nan,
        "device": _device(),
        "jax_version": jax.__version__,
        "repeats": 0,
        "notes": "FAILED: " + "; ".join(p.replace("\n", " ") for p in problems),
        "failed": True,
    }
