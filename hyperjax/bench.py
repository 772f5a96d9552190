"""Benchmark harness: throughput, compile time and memory of standard rollout cases (issue 7).

Every speed figure is a ratio to baselines timed in the same run:

* **hyperjax**: ``hyperjax.batch.simulate`` (the public entry point, so sharding over local
  devices, chunking and the final device-to-host copy are included), metrics only;
* **naive JAX**: a straightforward jitted, vmapped rollout written here: Euler in a
  ``lax.scan``, V by 60 bisection steps in V-space directly on ``z @ P @ z`` with
  ``z = D(l) x`` (matrix products, no log space), V solved every step, one device. It supports
  the finite-time and hyperexponential laws without noise or delay; every case is compared
  with the naive rollout of its family at the same horizon (so for the noise, delay and
  sampled cases the naive side does less work);
* **numpy**: ``hyperjax.reference.reference_rollout`` (one Python loop per trajectory) of the
  same case, timed on a few trajectories.

Baselines that would take minutes are timed on fewer trajectories and scaled per
trajectory-step (``--naive-batch``, ``--numpy-trajectories``): the naive JAX throughput is
flat in the batch size past a few hundred trajectories on CPU, numpy's is per trajectory.

Timing: ``compile_s`` = first call - median steady call (tracing, lowering and XLA
compilation); ``run_s_median`` = median of ``--repeats`` steady calls, fewer when one case
would exceed ``--max-case-seconds`` (the ``repeats`` column says how many); throughput =
batch x steps / run_s_median. ``peak_rss_mb`` is the ``ru_maxrss`` high-water mark of the
process that ran the case: with ``--isolate`` (default for full runs) every hyperjax case runs
in a fresh process, so it is that case's peak including the Python + JAX runtime (the
``notes`` column gives the process's RSS right after importing hyperjax); without it, it is
the high-water mark of the whole benchmark so far. tracemalloc does not see XLA's buffers.

Run ``python -m hyperjax.bench`` (full, about 2.5 minutes on 2 cores; writes
``results/bench.csv``) or ``--quick`` (CI size; prints the table and writes a CSV only with an
explicit ``--out``, so the committed full-run CSV is never overwritten by a quick run).
Bad arguments (a non-positive ``--max-case-seconds``, counts below 1, an ``--out`` that is a
folder or cannot be written) exit with status 2 before anything is timed.
Known problem (jax 0.10.2, CPU): with several CPU host devices the exact-solver programs,
which call LAPACK's dsyevd (``eigvalsh(P)``) inside the scan, sometimes never finish (all XLA
threads idle); isolated workers are killed after 2 --max-case-seconds + 120 s and retried
once. ``HYPERJAX_CPU_DEVICES=1 python -m hyperjax.bench`` avoids it.

Example:
    >>> main(["--quick", "--out", "/tmp/bench.csv"])   # doctest: +SKIP
    0
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.batch import simulate
from hyperjax.ilf import Gains, make_gains
from hyperjax.presets import PAPER_K, PAPER_P
from hyperjax.reference import band_limited_noise, reference_rollout
from hyperjax.rollout import RolloutConfig, Scenario, make_scenario
from hyperjax.solvers import ExactSolver, PaperSolver

COLUMNS = (
    "case",
    "batch",
    "steps",
    "compile_s",
    "run_s_median",
    "traj_steps_per_s",
    "speedup_vs_naive_jax",
    "speedup_vs_numpy",
    "peak_rss_mb",
    "device",
    "jax_version",
    "repeats",
    "notes",
)

N = 3
DT = 1e-3
STEPS = 2000
BATCH = 4096
SWEEP = (1, 64, 1024, 4096, 16384)
MU = 0.5  # Example 1
NAIVE_ITERATIONS = 60
QUICK_STEPS = 50
QUICK_BATCH = 16
QUICK_SWEEP = (1, 16)
_RESULT_TAG = "HYPERJAX_BENCH_RESULT "
DEFAULT_OUT = "results/bench.csv"  # the full run's CSV (committed); --quick writes none by default


@dataclass(frozen=True)
class Case:
    """A standard benchmark case: static controller / solver plus its dynamic settings."""

    name: str
    controller: str
    solver: str  # 'exact' or 'paper'
    description: str
    sample_steps: int = 1
    noise_power: float = 0.0
    noise_hold_steps: int = 1
    delay_steps: int = 0

    def config(self, steps: int) -> RolloutConfig:
        return RolloutConfig(
            n=N,
            controller=self.controller,
            solver=PaperSolver() if self.solver == "paper" else ExactSolver(),
            dt=DT,
            steps=steps,
            integrator="euler",
            sampling="lyapunov",
            max_delay_steps=self.delay_steps,
            noise=self.noise_power > 0,
            tail_steps=min(100, steps),
        )


CASES = {
    c.name: c
    for c in (
        Case("he_exact", "hyperexponential", "exact", "HE control, exact V (standard case)"),
        Case("he_paper", "hyperexponential", "paper", "HE control, Remark 1's solver"),
        Case(
            "ft_sampled",
            "finite_time",
            "exact",
            "FT control, exact V sampled every 0.01 s",
            sample_steps=10,
        ),
        Case(
            "he_noise_delay",
            "hyperexponential",
            "exact",
            "HE, noise power 1e-5 (t_c = 0.01 s), delay 0.05 s",
            noise_power=1e-5,
            noise_hold_steps=10,
            delay_steps=50,
        ),
    )
}
CASE_CHOICES = (*CASES, "batch_sweep")


def _gains() -> Gains:
    return make_gains(PAPER_P, PAPER_K, MU, 0.5)


def initial_states(batch: int) -> np.ndarray:
    """[batch, n] initial states, N(0, 0.5^2) per component (inside and outside x'Px < 1)."""
    return 0.5 * np.random.default_rng(0).standard_normal((batch, N))


def scenarios(case: Case, batch: int) -> Scenario:
    """Batched Scenario of ``case``: distinct x0 and noise seed per trajectory."""
    one = make_scenario(
        np.zeros(N),
        _gains(),
        noise_power=case.noise_power,
        noise_hold_steps=case.noise_hold_steps,
        delay_steps=case.delay_steps,
        sample_steps=case.sample_steps,
        v_min=1e-12,
    )
    batched = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), one)
    return batched._replace(
        x0=jnp.asarray(initial_states(batch), dtype=jnp.float64),
        seed=jnp.arange(batch, dtype=jnp.int32),
    )


# ------------------------------------------------------------------------ the naive baseline


def _naive_rollout(x0, P, K, mu, *, family: str, dt: float, steps: int):
    """Straightforward rollout: V-space bisection on z @ P @ z every step, Euler, no log space."""
    n = x0.shape[0]
    q = 1.0 + (n - jnp.arange(1, n + 1)) * mu
    A = jnp.eye(n, k=1)
    B = jnp.zeros(n).at[-1].set(1.0)
    lam_max = jnp.linalg.eigvalsh(P)[-1]

    def l_of_v(v):
        return jnp.log(1.0 + (jnp.e - 1.0) / v) if family == "hyperexponential" else 1.0 / v

    def solve_v(x):
        # HE inside x'Px < 1: V in (0, 1]; FT: V <= max(1, sqrt(lambda_max) |x|)
        hi = 1.0 if family == "hyperexponential" else jnp.maximum(1.0, jnp.sqrt(lam_max * x @ x))

        def body(_, ab):
            a, b = ab
            c = 0.5 * (a + b)
            z = l_of_v(c) ** q * x
            above = z @ P @ z > 1.0  # the root lies above c
            return jnp.where(above, c, a), jnp.where(above, b, c)

        return jax.lax.fori_loop(0, NAIVE_ITERATIONS, body, (0.0, hi))[1]

    def step(carry, _):
        x, integral, u_max = carry
        l = l_of_v(solve_v(x))
        u = l ** (mu - 1.0) * (K @ (l**q * x))
        if family == "hyperexponential":
            u = jnp.where(x @ P @ x < 1.0, u, K @ x)
        x_next = x + dt * (A @ x + B * u)
        x_next = jnp.where(jnp.all(jnp.isfinite(x_next)), x_next, x)
        integral = integral + dt * (x_next @ x_next)
        return (x_next, integral, jnp.maximum(u_max, jnp.abs(u))), None

    (x, integral, u_max), _ = jax.lax.scan(step, (x0, 0.0, 0.0), None, length=steps)
    return jnp.linalg.norm(x), integral, u_max


@partial(jax.jit, static_argnames=("family", "steps"))
def naive_batch(x0, P, K, mu, *, family: str, steps: int):
    """The naive baseline over a batch x0 [b, n] (one device): (|x(T)|, int |x|^2, max |u|)."""
    return jax.vmap(lambda x: _naive_rollout(x, P, K, mu, family=family, dt=DT, steps=steps))(x0)


# ------------------------------------------------------------------------------- timing


def _rss_mb() -> float:
    """ru_maxrss of this process in MB (Linux reports KiB, macOS bytes)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024.0 * 1024.0) if sys.platform == "darwin" else rss / 1024.0


def _device() -> str:
    devs = jax.devices()
    return f"{devs[0].platform}:{devs[0].device_kind} x{len(devs)}"


def _time_calls(call, repeats: int, budget_s: float) -> tuple[float, float, int]:
    """Return (first call time, median steady time, steady repeats) of ``call()``.

    At least one steady call; further ones only while the case stays within budget_s.
    """
    t0 = time.perf_counter()
    call()
    first = time.perf_counter() - t0
    runs: list[float] = []
    while len(runs) < max(1, repeats):
        if runs and first + sum(runs) + runs[-1] > budget_s:
            break
        t0 = time.perf_counter()
        call()
        runs.append(time.perf_counter() - t0)
    return first, statistics.median(runs), len(runs)


def measure_case(
    case: Case, batch: int, steps: int, repeats: int, budget_s: float, rss_at_import: float
) -> dict:
    """Time ``simulate`` on one case; return a result row (speedups filled in later)."""
    config = case.config(steps)
    sc = scenarios(case, batch)
    first, median, done = _time_calls(lambda: simulate(config, sc), repeats, budget_s)
    return {
        "case": case.name,
        "batch": batch,
        "steps": steps,
        "compile_s": max(first - median, 0.0),
        "run_s_median": median,
        "traj_steps_per_s": batch * steps / median,
        "peak_rss_mb": _rss_mb(),
        "device": _device(),
        "jax_version": jax.__version__,
        "repeats": done,
        "notes": f"{case.description}; rss after import {rss_at_import:.0f} MB",
    }


def measure_naive(family: str, batch: int, steps: int, repeats: int, budget_s: float) -> dict:
    """Time the naive jitted baseline of ``family`` on ``batch`` trajectories."""
    g = _gains()
    x0 = jax.device_put(jnp.asarray(initial_states(batch)), jax.devices()[0])

    def call():
        jax.block_until_ready(naive_batch(x0, g.P, g.K, g.mu, family=family, steps=steps))

    first, median, done = _time_calls(call, repeats, budget_s)
    return {
        "case": f"naive_jax:{family}",
        "batch": batch,
        "steps": steps,
        "compile_s": max(first - median, 0.0),
        "run_s_median": median,
        "traj_steps_per_s": batch * steps / median,
        "peak_rss_mb": _rss_mb(),
        "device": f"{jax.devices()[0].platform}:{jax.devices()[0].device_kind} x1",
        "jax_version": jax.__version__,
        "repeats": done,
        "notes": f"{NAIVE_ITERATIONS}-step V-space bisection, z @ P @ z, Euler, vmap, no noise",
    }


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
        {"case": case.name, "batch": batch, "steps": steps, "repeats": repeats, "budget": budget_s}
    )
    timeout = 2.0 * budget_s + 120.0
    problems = []
    for _ in range(attempts):
        try:
            proc = subprocess.run(
                [sys.executable, "-m", "hyperjax.bench", "--worker", job],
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


# ------------------------------------------------------------------------------- command


def _count_at_least_one(text: str) -> int:
    """argparse type: an integer >= 1 (argparse prints usage and the message, exit 2)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def _positive_seconds(text: str) -> float:
    """argparse type: a finite number of seconds > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a number of seconds > 0, got {text!r}"
        ) from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds > 0, got {text}")
    return value


def check_out_path(path: Path) -> str | None:
    """Return why the CSV cannot be written to ``path`` (None if it can), creating nothing.

    Refused: a folder; a path below an existing file; a file or nearest existing parent
    folder that this process cannot write.
    """
    if path.is_dir():
        return f"--out {path} is a folder; give a file path such as {path / 'bench.csv'}"
    if path.exists():
        if not os.access(path, os.W_OK):
            return f"--out {path} exists and is not writable"
        return None
    parent = path.parent
    while not parent.exists():  # the folders write_csv would create
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create the folder of --out {path}: {parent} exists and is not a folder"
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        return f"cannot write --out {path}: folder {parent} is not writable ({exc.strerror})"
    return None


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the benchmark's options to ``parser`` (for ``hyperjax bench`` and ``main``)."""
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"CI size: batch {QUICK_BATCH}, {QUICK_STEPS} steps, sweep {QUICK_SWEEP}, 1 repeat; "
        "prints the table only and writes no CSV unless --out is given",
    )
    parser.add_argument(
        "--out",
        metavar="PATH",
        default=None,
        help=f"CSV output (default: {DEFAULT_OUT} for a full run, nothing with --quick)",
    )
    parser.add_argument(
        "--repeats",
        metavar="K",
        type=_count_at_least_one,
        default=3,
        help="steady calls per case, median quoted (>= 1; %(default)s)",
    )
    parser.add_argument(
        "--cases",
        metavar="NAME,...",
        default=",".join(CASE_CHOICES),
        help=f"comma-separated subset of {', '.join(CASE_CHOICES)} (default: all)",
    )
    parser.add_argument(
        "--naive-batch",
        metavar="B",
        type=_count_at_least_one,
        default=256,
        help="time the naive JAX baseline on at most B trajectories (%(default)s)",
    )
    parser.add_argument(
        "--numpy-trajectories",
        metavar="M",
        type=_count_at_least_one,
        default=2,
        help="trajectories the numpy reference is timed on (%(default)s)",
    )
    parser.add_argument(
        "--max-case-seconds",
        metavar="S",
        type=_positive_seconds,
        default=60.0,
        help="stop repeating a case once it has used S seconds (> 0; %(default)s)",
    )
    iso = parser.add_mutually_exclusive_group()
    iso.add_argument(
        "--isolate",
        dest="isolate",
        action="store_true",
        default=None,
        help="run every hyperjax case in a fresh process (clean peak RSS; default unless --quick)",
    )
    iso.add_argument("--no-isolate", dest="isolate", action="store_false")
    parser.add_argument("--worker", metavar="JSON", default=None, help=argparse.SUPPRESS)


def _parse_cases(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in CASE_CHOICES]
    if unknown or not names:
        raise ValueError(
            f"unknown benchmark case(s) {unknown or text!r}; choose from {', '.join(CASE_CHOICES)}"
        )
    return names


def _fmt(value, width: int, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return f"{'-':>{width}}"
    return f"{value:>{width}{spec}}"


def format_table(rows: list[dict]) -> str:
    """Return the result rows as a fixed-width text table."""
    head = (
        f"{'case':<36}{'batch':>7}{'steps':>6}{'compile_s':>10}{'run_s':>9}"
        f"{'traj-steps/s':>14}{'x naive':>9}{'x numpy':>10}{'rss_MB':>8}{'k':>3}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<36}{r['batch']:>7}{r['steps']:>6}{_fmt(r['compile_s'], 10, '.2f')}"
            f"{_fmt(r['run_s_median'], 9, '.3f')}{_fmt(r['traj_steps_per_s'], 14, '.3g')}"
            f"{_fmt(r.get('speedup_vs_naive_jax'), 9, '.1f')}"
            f"{_fmt(r.get('speedup_vs_numpy'), 10, '.0f')}"
            f"{_fmt(r['peak_rss_mb'], 8, '.0f')}{r['repeats']:>3}"
        )
    return "\n".join(lines)


def write_csv(rows: list[dict], path: Path) -> None:
    """Write rows with COLUMNS (missing values empty)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS, extrasaction="ignore")
        writer.writeheader()
        for r in rows:
            writer.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})


def _worker(job_text: str) -> int:
    job = json.loads(job_text)
    rss0 = _rss_mb()
    row = measure_case(
        CASES[job["case"]], job["batch"], job["steps"], job["repeats"], job["budget"], rss0
    )
    print(_RESULT_TAG + json.dumps(row), flush=True)
    return 0


def _usage_error(msg: str) -> int:
    print(f"hyperjax bench: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Run the benchmark described by parsed ``args``; print the table, write the CSV.

    Every argument is checked before anything is timed (exit status 2 and a message). The CSV
    goes to ``args.out``; without it, a full run writes DEFAULT_OUT and a quick run none.
    """
    if args.worker is not None:
        return _worker(args.worker)
    try:
        names = _parse_cases(args.cases)
    except ValueError as exc:
        return _usage_error(str(exc))
    # also for a Namespace built without this module's parser (argparse types check these)
    for flag, value in (
        ("--repeats", args.repeats),
        ("--naive-batch", args.naive_batch),
        ("--numpy-trajectories", args.numpy_trajectories),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            return _usage_error(f"{flag} must be an integer >= 1, got {value!r}")
    budget = args.max_case_seconds
    if not (isinstance(budget, (int, float)) and math.isfinite(budget) and budget > 0):
        return _usage_error(f"--max-case-seconds must be a finite number > 0, got {budget!r}")
    quick = args.quick
    out = Path(args.out) if args.out is not None else (None if quick else Path(DEFAULT_OUT))
    if out is not None:
        problem = check_out_path(out)
        if problem is not None:
            return _usage_error(problem)
    steps = QUICK_STEPS if quick else STEPS
    batch = QUICK_BATCH if quick else BATCH
    sweep = QUICK_SWEEP if quick else SWEEP
    repeats = 1 if quick else args.repeats
    isolate = (not quick) if args.isolate is None else args.isolate
    numpy_traj = 1 if quick else args.numpy_trajectories
    rss0 = _rss_mb()
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    print(
        f"hyperjax bench: {'quick' if quick else 'full'} run, {_device()}, jax {jax.__version__}, "
        f"load average {load0[0]:.2f}",
        flush=True,
    )

    # which (case, batch) pairs to run: the sweep is the standard case at several batch sizes
    jobs: list[tuple[Case, int]] = []
    for name in names:
        if name == "batch_sweep":
            jobs += [(CASES["he_exact"], b) for b in sweep]
        else:
            jobs.append((CASES[name], batch))
    jobs = list(dict.fromkeys(jobs))  # the sweep's standard batch is the standard case

    rows: list[dict] = []
    for case, b in jobs:
        if isolate:
            row = _measure_isolated(case, b, steps, repeats, args.max_case_seconds)
        else:
            row = measure_case(case, b, steps, repeats, args.max_case_seconds, rss0)
        rows.append(row)
        print(
            f"  {row['case']:<16} batch {b:>6}: {row['traj_steps_per_s']:.3g} traj-steps/s "
            f"(compile {row['compile_s']:.2f} s, run {row['run_s_median']:.3f} s)",
            flush=True,
        )

    naive: dict[tuple[str, int], dict] = {}
    for case, b in jobs:
        key = (case.controller, min(b, args.naive_batch))
        if key not in naive:
            naive[key] = measure_naive(key[0], key[1], steps, repeats, args.max_case_seconds)
            print(f"  naive {key[0]} batch {key[1]}: done", flush=True)
    numpy_rows: dict[str, dict] = {}
    for case, _ in jobs:
        if case.name not in numpy_rows:
            numpy_rows[case.name] = measure_numpy(case, numpy_traj, steps)

    for row, (case, b) in zip(rows, jobs, strict=True):
        ref = naive[(case.controller, min(b, args.naive_batch))]
        row["speedup_vs_naive_jax"] = row["traj_steps_per_s"] / ref["traj_steps_per_s"]
        row["speedup_vs_numpy"] = (
            row["traj_steps_per_s"] / numpy_rows[case.name]["traj_steps_per_s"]
        )
    all_rows = rows + list(naive.values()) + list(numpy_rows.values())

    print(format_table(all_rows))
    if out is not None:
        write_csv(all_rows, out)
        wrote = f"wrote {out}"
    else:
        wrote = "no CSV written (--quick without --out)"
    failed = [f"{r['case']}@{r['batch']}" for r in rows if r.get("failed")]
    total = time.perf_counter() - t_start
    load1 = os.getloadavg()
    print(
        f"{wrote}; total {total:.1f} s; load average {load0[0]:.2f} -> {load1[0]:.2f} "
        f"(other processes share these cores)",
        flush=True,
    )
    if failed:
        print(f"hyperjax bench: error: cases failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``python -m hyperjax.bench``); return the exit status."""
    from hyperjax.runtime import configure_process

    configure_process()
    parser = argparse.ArgumentParser(
        prog="hyperjax bench",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    configure_parser(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    return run(args)


# names used by hyperjax/cli.py's registration example
configure_cli = configure_parser
run_cli = run

__all__ = [
    "CASES",
    "COLUMNS",
    "DEFAULT_OUT",
    "Case",
    "check_out_path",
    "configure_parser",
    "format_table",
    "main",
    "measure_case",
    "measure_naive",
    "measure_numpy",
    "naive_batch",
    "run",
    "scenarios",
    "write_csv",
]

if __name__ == "__main__":
    sys.exit(main())
