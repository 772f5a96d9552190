"""Cost against work: throughput against plant order, number of inputs, horizon and batch;
Dask's overhead per chunk."""

from __future__ import annotations

import time

import jax

from hyperjax.studies.bench.cases import BATCH, CASES, DT, QUICK_BATCH, QUICK_STEPS, STEPS, Case
from hyperjax.studies.bench.measure import _measure_isolated, _rss_mb, measure_case
from hyperjax.studies.bench.precision import PRECISION_CONFIG

ORDERS = (2, 3, 4, 5, 6, 7, 8)
# n = 6 as one chain (one input, the chain path), and as 1, 2, 3 and 6 chains through the
# general-plant path (canonical coordinates, held input, K [m, n])
INPUT_BLOCKS = ((6,), (3, 3), (2, 2, 2), (1, 1, 1, 1, 1, 1))
QUICK_INPUT_BLOCKS = ((2,), (1, 1))
HORIZONS = (500, 1000, 2000, 4000, 8000)
BATCHES = (1, 64, 1024, 16384, 131072, 1048576)
BATCH_SWEEP_STEPS = 200  # the batch axis at 1e6 trajectories stays within minutes
QUICK_ORDERS, QUICK_HORIZONS, QUICK_BATCHES = (2, 3), (20, 40), (1, 16)


def dask_chunk_overhead(chunks: int, steps: int, workers: int = 2) -> dict:
    """Time a tiny sweep's chunks in this process and on a Dask LocalCluster; return a row.

    Each chunk holds 2 trajectories of ``steps`` steps, so its time is mostly overhead: the
    local per-chunk time (simulate, metrics table) and the Dask one (task submission,
    pickling, transfer, the worker's own run) are both quoted; the difference is what Dask
    adds per chunk. Both are timed on a second pass (compiled programs reused).
    """
    from hyperjax.studies.config import load_config
    from hyperjax.studies.executors import DaskExecutor, LocalExecutor
    from hyperjax.studies.plan import plan

    horizon = steps * DT
    cfg = load_config(
        PRECISION_CONFIG,
        [
            "controllers=[hyperexponential]",
            "solvers=[{kind: exact}]",
            f"simulation.horizon={horizon!r}",
            f"metrics.tail_window={horizon!r}",
            f"grid={{x0: [[0.5, 0, 0]], seeds: {2 * chunks}}}",
            "outputs.chunk_size=2",
            "outputs.traces=0",
        ],
    )
    p = plan(cfg)

    def timed(ex) -> float:
        list(ex.map_chunks(p, p.chunks, lambda _: None))  # compile / warm the workers
        t0 = time.perf_counter()
        list(ex.map_chunks(p, p.chunks, lambda _: None))
        return time.perf_counter() - t0

    local = timed(LocalExecutor())
    t0 = time.perf_counter()
    with DaskExecutor(workers=workers) as ex:
        start = time.perf_counter() - t0
        dask = timed(ex)
    n = len(p.chunks)
    return {
        "case": "dask_chunk_overhead",
        "batch": 2,
        "steps": steps,
        "dtype": "float64",
        "run_s_median": dask / n,
        "device": f"dask LocalCluster x{workers}",
        "jax_version": jax.__version__,
        "repeats": 1,
        "notes": f"{n} chunks of 2 trajectories: {1e3 * dask / n:.1f} ms per chunk on Dask "
        f"({workers} workers) vs {1e3 * local / n:.1f} ms in this process; cluster start "
        f"{start:.1f} s",
    }


def scaling_rows(quick: bool, repeats: int, budget_s: float, isolate: bool) -> list[dict]:
    """Throughput against plant order, inputs, horizon and batch, and Dask's overhead per chunk."""
    orders = QUICK_ORDERS if quick else ORDERS
    horizons = QUICK_HORIZONS if quick else HORIZONS
    batches = QUICK_BATCHES if quick else BATCHES
    steps = QUICK_STEPS if quick else STEPS
    batch = QUICK_BATCH if quick else BATCH
    base = CASES["he_exact"]

    def one(case: Case, b: int, k: int, section: str, label: str) -> dict:
        if isolate:
            row = _measure_isolated(case, b, k, repeats, budget_s)
        else:
            row = measure_case(case, b, k, repeats, budget_s, _rss_mb())
        row["section"], row["case"] = section, label
        print(f"  {label:<24} {row['traj_steps_per_s']:.3g} traj-steps/s", flush=True)
        return row

    rows = []

    def chain(n: int) -> Case:
        return Case(f"he_exact_n{n}", base.controller, base.solver, f"HE exact, chain n = {n}", n=n)

    for n in orders:
        rows.append(one(chain(n), batch, steps, "order", f"order:n={n}"))
    input_blocks = QUICK_INPUT_BLOCKS if quick else INPUT_BLOCKS
    n_in = sum(input_blocks[0])
    rows.append(one(chain(n_in), batch, steps, "inputs", f"inputs:m=1 chain n={n_in}"))
    for blocks in input_blocks:
        label = f"m={len(blocks)} blocks={'+'.join(map(str, blocks))}"
        case = Case(
            f"he_exact_blocks{'_'.join(map(str, blocks))}",
            base.controller,
            base.solver,
            f"HE exact, general plant of {len(blocks)} inputs, blocks {blocks}",
            n=sum(blocks),
            blocks=blocks,
        )
        rows.append(one(case, batch, steps, "inputs", f"inputs:{label}"))
    for k in horizons:
        rows.append(one(base, batch, k, "horizon", f"horizon:steps={k}"))
    for b in batches:
        k = QUICK_STEPS if quick else BATCH_SWEEP_STEPS
        rows.append(one(base, b, k, "batch", f"batch:{b}"))
    row = dask_chunk_overhead(chunks=2 if quick else 16, steps=10)
    row["section"] = "dask"
    print(f"  dask: {row['notes']}", flush=True)
    rows.append(row)
    return rows
