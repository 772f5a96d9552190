"""Benchmark harness: throughput, compile time and memory of standard rollout cases (issue 7).

Every speed figure is a ratio to baselines timed in the same run:

* **hyperjax**: ``hyperjax.engine.batch.simulate`` (the public entry point, so sharding over local
  devices, chunking and the final device-to-host copy are included), metrics only;
* **honest JAX** (``honest_batch``): the strongest straightforward jitted, vmapped rollout:
  60 bisection steps on s = ln l (``z = exp(q s) x``, ``z @ P @ z``), Euler, float64, one
  device; it agrees with the engine to 1e-10 (tests/test_bench.py);
* **naive JAX**: a straightforward jitted, vmapped rollout written here: Euler in a
  ``lax.scan``, V by 60 bisection steps in V-space directly on ``z @ P @ z`` with
  ``z = D(l) x`` (matrix products, no log space), V solved every step, one device. It supports
  the finite-time and hyperexponential laws without noise or delay; every case is compared
  with the naive rollout of its family at the same horizon (so for the noise, delay and
  sampled cases the naive side does less work);
* **numpy**: ``hyperjax.analysis.reference.reference_rollout`` (one Python loop per trajectory) of
the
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

``ns_per_step_core`` is the process's CPU time per trajectory-step (median steady call),
which other processes' load on a shared machine does not inflate as it does wall time. The
standard run also prints a **cost model** of the standard case: the ops per trajectory of
one step and of one Newton iteration, counted in the optimised HLO of the compiled scan
(``hlo_loop_counts``), priced at op costs measured in a vectorised loop here
(``measure_op_costs``), and the kernels and bytes per step that stand between the floor and
the measured time (``floor_ns`` column). Other modes, each replacing only its own
``section`` rows of the CSV: ``--precision-study [CONFIG]`` (float32 against float64: the
standard case's speed, a study grid's metrics), ``--device-check`` (the standard case at
``--device-batch``: throughput, compile time, peak device memory or process RSS),
``--scaling`` (throughput against plant order, number of inputs, horizon, batch; Dask's overhead
per chunk), ``--programs [CONFIG ...]`` (per sweep study and static combination: the seconds
to trace, lower and compile its program with the persistent cache off, and its StableHLO op
count; default every sweep study of configs/).

Run ``python -m hyperjax.studies.bench`` (full, about 2.5 minutes on 2 cores; writes
``results/bench.csv``) or ``--quick`` (CI size; prints the table and writes a CSV only with an
explicit ``--out``, so the committed full-run CSV is never overwritten by a quick run).
Bad arguments (a non-positive ``--max-case-seconds``, counts below 1, an ``--out`` that is a
folder or cannot be written) exit with status 2 before anything is timed.
Known problem (jax 0.10.2, CPU): with several CPU host devices the exact-solver programs,
which call LAPACK's dsyevd (``eigvalsh(P)``) inside the scan, sometimes never finish (all XLA
threads idle); isolated workers are killed after 2 --max-case-seconds + 120 s and retried
once. ``HYPERJAX_CPU_DEVICES=1 python -m hyperjax.studies.bench`` avoids it.

Example:
    >>> main(["--quick", "--out", "/tmp/bench.csv"])   # doctest: +SKIP
    0

Modules: ``cases`` (the columns, sizes and rollout cases), ``baselines`` (naive and honest
JAX), ``cost_model`` (HLO counts priced at measured op costs), ``measure`` (timing and memory
of one case, the baselines, numpy, isolated workers), ``device`` (the device check),
``precision`` (float32 against float64), ``programs`` (the programs per study), ``scaling``
(cost against work) and ``cli`` (the arguments, the runs of each mode, the table and the
CSV).
"""

# The public names, re-exported: hyperjax.studies.bench.NAME keeps working.
from hyperjax.studies.bench.baselines import (  # noqa: F401
    honest_batch,
    naive_batch,
)
from hyperjax.studies.bench.cases import (  # noqa: F401
    BATCH,
    CASE_CHOICES,
    CASES,
    COLUMNS,
    DEFAULT_OUT,
    DT,
    DTYPES,
    MU,
    NAIVE_ITERATIONS,
    QUICK_BATCH,
    QUICK_STEPS,
    QUICK_SWEEP,
    STEPS,
    SWEEP,
    Case,
    N,
    chain_design,
    initial_states,
    scenarios,
)
from hyperjax.studies.bench.cli import (  # noqa: F401
    check_out_path,
    configure_cli,
    configure_parser,
    format_table,
    main,
    run,
    run_cli,
    write_csv,
)
from hyperjax.studies.bench.cost_model import (  # noqa: F401
    COST_CLASS,
    OP_CHAIN,
    SHOWN_CLASSES,
    HloCounts,
    LoopCounts,
    cost_model,
    floor_ns,
    format_cost_model,
    hlo_loop_counts,
    measure_op_costs,
)
from hyperjax.studies.bench.device import (  # noqa: F401
    device_check,
    peak_device_memory,
)
from hyperjax.studies.bench.measure import (  # noqa: F401
    measure_case,
    measure_honest,
    measure_naive,
    measure_numpy,
)
from hyperjax.studies.bench.precision import (  # noqa: F401
    PERTURBATION,
    PERTURBED,
    PRECISION_CONFIG,
    format_precision,
    pd_concat,
    precision_study,
)
from hyperjax.studies.bench.programs import (  # noqa: F401
    OTHER_COMMANDS,
    STANDARD_PARTS,
    format_programs,
    hlo_ops,
    program_rows,
    shipped_studies,
    standard_case_rows,
)
from hyperjax.studies.bench.scaling import (  # noqa: F401
    BATCH_SWEEP_STEPS,
    BATCHES,
    HORIZONS,
    INPUT_BLOCKS,
    ORDERS,
    QUICK_BATCHES,
    QUICK_HORIZONS,
    QUICK_INPUT_BLOCKS,
    QUICK_ORDERS,
    dask_chunk_overhead,
    scaling_rows,
)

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
