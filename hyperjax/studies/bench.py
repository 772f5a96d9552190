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
per chunk).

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
"""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import json
import math
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.analysis.reference import band_limited_noise, reference_rollout
from hyperjax.core.canonical import block_chain, canonical_form
from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.plant import LinearPlant
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import simulate
from hyperjax.engine.rollout import RolloutConfig, Scenario, make_scenario
from hyperjax.errors import OutputFolderError
from hyperjax.studies.arguments import positive_int, positive_seconds
from hyperjax.studies.io import write_atomic
from hyperjax.studies.outputs import staged_output

COLUMNS = (
    "section",
    "case",
    "batch",
    "steps",
    "dtype",
    "compile_s",
    "run_s_median",
    "traj_steps_per_s",
    "ns_per_step_core",
    "floor_ns",
    "speedup_vs_honest_jax",
    "speedup_vs_naive_jax",
    "speedup_vs_numpy",
    "peak_rss_mb",
    "device",
    "jax_version",
    "repeats",
    "date",
    "machine",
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
    n: int = N
    dtype: str = "float64"
    # m > 1 inputs: the plant is m chains of these lengths (sum = n), controlled through its
    # canonical form like any general plant (None: the chain of n, the standard path)
    blocks: tuple[int, ...] | None = None

    def __post_init__(self):
        # a worker rebuilds its Case from JSON, where the tuple arrives as a list
        if self.blocks is not None:
            object.__setattr__(self, "blocks", tuple(int(b) for b in self.blocks))

    def config(self, steps: int) -> RolloutConfig:
        general = {}
        if self.blocks is not None:
            A, B = block_chain(self.blocks)
            general = {"plant": LinearPlant.of(A, B), "canonical": canonical_form(A, B)}
        return RolloutConfig(
            n=self.n,
            controller=self.controller,
            solver=PaperSolver() if self.solver == "paper" else ExactSolver(),
            dt=DT,
            steps=steps,
            integrator="euler",
            sampling="lyapunov",
            max_delay_steps=self.delay_steps,
            noise=self.noise_power > 0,
            tail_steps=min(100, steps),
            **general,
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


DTYPES = ("float64", "float32")


def chain_design(n: int, blocks: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (P, K) for the chain of order n: the paper's for n = 3, else an HE LMI design.

    Other orders use LMIHypC (Theorem 5) at rate gamma = 0.05, which is feasible for n = 2..8;
    ``blocks`` (several chains, one input each) gives the LMI design of that block form.
    """
    if n == N and blocks is None:
        return PAPER_P, PAPER_K
    from hyperjax.design.lmi import design_hyperexponential

    # a modest rate keeps |K| moderate up to n = 8 (|K| ~ 80 there, ~ 2 at n = 2)
    d = design_hyperexponential(n, MU, 0.05, blocks=blocks)
    return d.P, d.K


def _gains(n: int = N, blocks: tuple[int, ...] | None = None) -> Gains:
    P, K = chain_design(n, blocks)
    return make_gains(P, K, MU, 0.5)


def initial_states(batch: int, n: int = N) -> np.ndarray:
    """[batch, n] initial states, N(0, 0.5^2) per component (inside and outside x'Px < 1)."""
    return 0.5 * np.random.default_rng(0).standard_normal((batch, n))


def _cast(tree, dtype: str):
    """Cast every floating leaf of a pytree to ``dtype`` (as a float32 study does)."""
    return jax.tree_util.tree_map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def scenarios(case: Case, batch: int) -> Scenario:
    """Batched Scenario of ``case`` in its dtype: distinct x0 and noise seed per trajectory."""
    n = case.n
    one = make_scenario(
        np.zeros(n),
        _gains(n, case.blocks),
        noise_power=case.noise_power,
        noise_hold_steps=case.noise_hold_steps,
        delay_steps=case.delay_steps,
        sample_steps=case.sample_steps,
        v_min=1e-12,
    )
    batched = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), one)
    batched = batched._replace(
        x0=jnp.asarray(initial_states(batch, n), dtype=jnp.float64),
        seed=jnp.arange(batch, dtype=jnp.int32),
    )
    return batched if case.dtype == "float64" else _cast(batched, case.dtype)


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


def _honest_rollout(x0, P, K, mu, lam, *, family: str, dt: float, steps: int):
    """Strongest straightforward rollout: 60 bisections on s = ln l, z @ P @ z, Euler.

    z = exp(q s) x. F(s) = z'Pz grows with s; F(S) >= lam_min |x|^2 e^(2 S min q) >= 1 and
    F(-S) <= lam_max |x|^2 e^(-2 S min q) <= 1 for S = (|ln lam_min| + |ln lam_max| +
    |ln |x|^2|) / (2 min q) + 1, so [-S, S] brackets the root for any x != 0.
    HE uses the root inside x'Px < 1 and u = Kx outside (hyperjax.core.controllers), FT everywhere.
    """
    n = x0.shape[0]
    q = 1.0 + (n - jnp.arange(1, n + 1)) * mu
    A = jnp.eye(n, k=1, dtype=x0.dtype)
    B = jnp.zeros(n, dtype=x0.dtype).at[-1].set(1.0)
    spread = jnp.abs(jnp.log(lam[0])) + jnp.abs(jnp.log(lam[-1]))

    def solve_s(x):
        half = (spread + jnp.abs(jnp.log(x @ x))) / (2.0 * jnp.min(q)) + 1.0

        def body(_, ab):
            lo, hi = ab
            mid = 0.5 * (lo + hi)
            z = jnp.exp(q * mid) * x
            above = z @ P @ z > 1.0  # F grows with s: the root lies below mid
            return jnp.where(above, lo, mid), jnp.where(above, mid, hi)

        lo, hi = jax.lax.fori_loop(0, NAIVE_ITERATIONS, body, (-half, half))
        return 0.5 * (lo + hi)

    def step(carry, _):
        x, norm, integral, u_max, tail_max, k = carry
        s = solve_s(x)
        u = jnp.exp((mu - 1.0) * s) * (K @ (jnp.exp(q * s) * x))
        if family == "hyperexponential":
            u = jnp.where(x @ P @ x < 1.0, u, K @ x)
        x_next = x + dt * (A @ x + B * u)
        norm_next = jnp.linalg.norm(x_next)
        integral = integral + 0.5 * dt * (norm**2 + norm_next**2)
        tail_max = jnp.where(
            k >= steps - min(100, steps), jnp.maximum(tail_max, norm_next), tail_max
        )
        carry = (x_next, norm_next, integral, jnp.maximum(u_max, jnp.abs(u)), tail_max, k + 1)
        return carry, None

    zero = jnp.zeros((), x0.dtype)
    init = (x0, jnp.linalg.norm(x0), zero, zero, zero, jnp.zeros((), jnp.int32))
    (_, norm, integral, u_max, tail_max, _), _ = jax.lax.scan(step, init, None, length=steps)
    return norm, integral, u_max, tail_max


@partial(jax.jit, static_argnames=("family", "steps"))
def honest_batch(x0, P, K, mu, *, family: str, steps: int):
    """The honest baseline over x0 [b, n] (one device): (|x(T)|, int |x|^2, max |u|, tail max).

    Tail max is over the last min(100, steps) steps, as in the bench's RolloutConfig.
    """
    lam = jnp.linalg.eigvalsh(P)
    return jax.vmap(lambda x: _honest_rollout(x, P, K, mu, lam, family=family, dt=DT, steps=steps))(
        x0
    )


# ------------------------------------------------------------- the cost model: HLO counts

# opcode -> the class whose measured cost the floor charges it (movement and bookkeeping: 0)
COST_CLASS = {
    "exponential": "exp",
    "log": "log",
    "log-plus-one": "log1p",
    "exponential-minus-one": "expm1",
    "divide": "divide",
    "sqrt": "sqrt",
    "rsqrt": "sqrt",
    "power": "power",
    "select": "select",
    **{
        op: "arith"
        for op in (
            "add", "subtract", "multiply", "negate", "maximum", "minimum", "compare", "and",
            "or", "not", "xor", "abs", "sign", "floor", "ceil", "convert", "clamp", "is-finite",
            "round-nearest-even", "round-nearest-afz", "shift-left", "shift-right-logical",
        )
    },
}  # fmt: skip
# no kernel of their own and no arithmetic
_BOOKKEEPING = {"parameter", "constant", "tuple", "get-tuple-element", "bitcast", "after-all"}
_COMPUTATION = re.compile(r"^(?:ENTRY )?%([\w.\-]+) \(.*\) -> .*\{\s*$")
_INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%([\w.\-]+) = (.+?) ([a-z][\w\-]*)\((.*)$")
_ARRAY = re.compile(r"^(pred|[a-z]+\d+)\[([\d,]*)\]")
_TRIP = re.compile(r'"known_trip_count":\{"n":"(\d+)"\}')
_BYTES = {"pred": 1, "s8": 1, "u8": 1, "s16": 2, "u16": 2, "f16": 2, "bf16": 2, "s32": 4,
          "u32": 4, "f32": 4, "s64": 8, "u64": 8, "f64": 8, "c64": 8, "c128": 16}  # fmt: skip


@dataclass(frozen=True)
class _Inst:
    name: str
    opcode: str
    elements: int  # of the result (0 for a tuple)
    nbytes: int
    operands: tuple[str, ...]
    attrs: dict


def _parse_hlo(text: str) -> tuple[dict[str, list[_Inst]], str]:
    """Return ({computation: instructions}, entry name) of an HLO module's text."""
    comps: dict[str, list[_Inst]] = {}
    entry, current = "", None
    for line in text.splitlines():
        head = _COMPUTATION.match(line)
        if head:
            current = comps.setdefault(head.group(1), [])
            entry = head.group(1) if line.startswith("ENTRY") else entry
            continue
        m = _INSTRUCTION.match(line) if current is not None else None
        if not m:
            continue
        name, typ, opcode, rest = m.groups()
        arr = _ARRAY.match(typ)
        elements = math.prod(int(d) for d in arr.group(2).split(",") if d) if arr else 0
        nbytes = elements * _BYTES.get(arr.group(1), 8) if arr else 0
        depth, cut = 1, len(rest)
        for i, ch in enumerate(rest):  # the operand list ends at the matching parenthesis
            depth += {"(": 1, ")": -1}.get(ch, 0)
            if depth == 0:
                cut = i
                break
        operands = tuple(re.findall(r"%([\w.\-]+)", rest[:cut]))
        attrs = dict(re.findall(r"\b(calls|body|condition|to_apply)=%([\w.\-]+)", rest[cut:]))
        trip = _TRIP.search(rest[cut:])
        if trip:
            attrs["trip"] = int(trip.group(1))
        current.append(_Inst(name, opcode, elements, nbytes, operands, attrs))
    return comps, entry


@dataclass
class HloCounts:
    """Work of one pass through an HLO computation, per trajectory (the batch divided out).

    ops: {opcode: elementwise operations per trajectory}, fusions expanded, loops multiplied
    by their trip counts; kernels: fusions and unfused ops launched (per pass, not divided
    by the batch); bytes: bytes the kernels read and write per trajectory (operands + result).
    """

    ops: Counter = field(default_factory=Counter)
    kernels: float = 0.0
    bytes: float = 0.0

    def by_class(self) -> dict[str, float]:
        """Return {cost class: operations per trajectory} (unclassified: 'movement')."""
        out: Counter = Counter()
        for op, count in self.ops.items():
            out[COST_CLASS.get(op, "movement")] += count
        return dict(out)


@dataclass(frozen=True)
class LoopCounts:
    """Per-iteration work of the module's longest loop (the rollout's scan) and its inner loop.

    step: one iteration of the longest while loop, inner loops included; steps: its trip
    count; inner: one iteration of the longest loop nested in it (the Newton iterations) or
    None; inner_trips: its trip count (0 without one); total: the whole module.
    """

    step: HloCounts
    steps: int
    inner: HloCounts | None
    inner_trips: int
    total: HloCounts


def _count(comps, name: str, batch: int, mult: float, top: bool, into: HloCounts) -> HloCounts:
    shapes = {i.name: i for i in comps.get(name, ())}
    for inst in comps.get(name, ()):
        op = inst.opcode
        if op in _BOOKKEEPING:
            continue
        if op == "while":
            trip = inst.attrs.get("trip", 1)
            _count(comps, inst.attrs["body"], batch, mult * trip, True, into)
            _count(comps, inst.attrs["condition"], batch, mult * trip, True, into)
            continue
        if op in ("call", "conditional", "async-start"):
            for key in ("to_apply", "calls"):
                if key in inst.attrs:
                    _count(comps, inst.attrs[key], batch, mult, top, into)
            continue
        if top:
            into.kernels += mult
            moved = inst.nbytes + sum(shapes[o].nbytes for o in inst.operands if o in shapes)
            into.bytes += mult * moved / batch
        if op == "fusion":
            _count(comps, inst.attrs["calls"], batch, mult, False, into)
            continue
        into.ops[op] += mult * inst.elements / batch
        if op in ("reduce", "reduce-window") and "to_apply" in inst.attrs:
            # the reducer runs (operand elements - result elements) times, on scalars
            src = shapes.get(inst.operands[0]) if inst.operands else None
            runs = (src.elements if src else inst.elements) - inst.elements
            _count(comps, inst.attrs["to_apply"], 1, mult * runs / batch, False, into)
    return into


def _whiles(comps, name: str, seen=None) -> list[_Inst]:
    """Every while instruction reachable from computation ``name`` (through calls/fusions)."""
    seen = set() if seen is None else seen
    found = []
    for inst in comps.get(name, ()):
        for key in ("body", "calls", "to_apply"):
            sub = inst.attrs.get(key)
            if sub and sub not in seen:
                seen.add(sub)
                found += _whiles(comps, sub, seen)
        if inst.opcode == "while":
            found.append(inst)
    return found


def hlo_loop_counts(hlo_text: str, batch: int) -> LoopCounts:
    """Count the work of an optimised HLO module, per trajectory, per iteration of its loops.

    Args:
        hlo_text: ``jax.jit(f).lower(*args).compile().as_text()`` of a batched function.
        batch: trajectories per device in that module (leading dimension of its arrays);
            every op's element count is divided by it.
    Returns:
        LoopCounts: the longest while loop's body (one rollout step) and its longest nested
        loop's body (one Newton iteration), plus the whole module.

    Example:
        >>> text = jax.jit(f).lower(x).compile().as_text()          # doctest: +SKIP
        >>> hlo_loop_counts(text, batch=x.shape[0]).step.ops["exponential"]   # doctest: +SKIP
    """
    comps, entry = _parse_hlo(hlo_text)
    total = _count(comps, entry, batch, 1.0, True, HloCounts())
    loops = _whiles(comps, entry)
    if not loops:
        return LoopCounts(total, 1, None, 0, total)
    main = max(loops, key=lambda w: w.attrs.get("trip", 1))
    step = _count(comps, main.attrs["body"], batch, 1.0, True, HloCounts())
    nested = _whiles(comps, main.attrs["body"])
    if not nested:
        return LoopCounts(step, main.attrs.get("trip", 1), None, 0, total)
    inner = max(nested, key=lambda w: w.attrs.get("trip", 1))
    inner_counts = _count(comps, inner.attrs["body"], batch, 1.0, True, HloCounts())
    return LoopCounts(
        step, main.attrs.get("trip", 1), inner_counts, inner.attrs.get("trip", 1), total
    )


# ----------------------------------------------------- the cost model: measured op costs

# x -> next x of a contracting map: one class's op plus the base map's multiply-add
_OP_MAPS: dict[str, Callable] = {
    "base": lambda x: 0.5 * x + 0.5,
    "exp": lambda x: -0.25 * jnp.exp(x) + 1.0,
    "log": lambda x: 0.5 * jnp.log(x) + 1.0,
    "log1p": lambda x: 0.5 * jnp.log1p(x) + 1.0,
    "expm1": lambda x: -0.25 * jnp.expm1(x) + 1.0,
    "divide": lambda x: 0.5 / x + 0.5,
    "sqrt": lambda x: 0.5 * jnp.sqrt(x) + 0.5,
    "power": lambda x: 0.5 * x**0.75 + 0.5,
    "select": lambda x: 0.5 * jnp.where(x > 0.75, x, 1.0 - x) + 0.5,  # + compare, subtract
}
OP_CHAIN = 8  # maps per loop iteration in the chained variant (loads, stores amortised)


def measure_op_costs(
    dtype=jnp.float64, size: int = 4096, iterations: int = 100, repeats: int = 5
) -> dict[str, float]:
    """Measure ns per element of each op class in a vectorised, fused loop on one device.

    Each class runs ``iterations`` times a contracting map x -> a op(x) + b over ``size``
    elements (one fused kernel per iteration), once as one map per iteration (independent
    elements: throughput) and once as a chain of OP_CHAIN maps (loads, stores and loop
    overhead amortised, but each element's maps in series: latency). A class costs the
    cheaper of the two, median CPU time minus the base map's (x -> a x + b) in the same
    variant, per element and map; ``arith`` (a multiply or an add) is half the chained base
    map, load and store included (an upper bound); ``select`` also takes off the compare and
    subtract of its map at that cost. Costs are clipped at 0: a floor, not a prediction.

    Returns:
        {class: ns per element}: arith, exp, log, log1p, expm1, divide, sqrt, power, select.
    """
    x0 = jax.device_put(
        jnp.asarray(np.random.default_rng(0).uniform(0.6, 0.9, size), dtype=dtype),
        jax.devices()[0],
    )

    def chain(fn, length):
        def body(_, y):
            for _ in range(length):
                y = fn(y)
            return y

        return jax.jit(lambda x: jax.lax.fori_loop(0, iterations, body, x))

    per: dict[str, float] = {}
    arith = math.inf
    for length in (1, OP_CHAIN):
        seconds = {}
        for name, fn in _OP_MAPS.items():
            run = chain(fn, length)
            jax.block_until_ready(run(x0))
            times = []
            for _ in range(repeats):
                t0 = time.process_time()
                jax.block_until_ready(run(x0))
                times.append(time.process_time() - t0)
            seconds[name] = statistics.median(times)
        scale = 1e9 / (size * iterations * length)
        for k, v in seconds.items():
            if k != "base":
                per[k] = min(per.get(k, math.inf), scale * (v - seconds["base"]))
        arith = min(arith, 0.5 * scale * seconds["base"])
    per["arith"] = arith
    per["select"] -= 2.0 * arith
    return {k: max(v, 0.0) for k, v in per.items()}


def floor_ns(counts: HloCounts, costs: dict[str, float]) -> float:
    """Predicted ns of ``counts``' arithmetic at the measured ``costs`` (movement free)."""
    return sum(costs.get(cls, 0.0) * n for cls, n in counts.by_class().items())


# ------------------------------------------------------------------------------- timing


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


def cost_model(case: Case, batch: int, steps: int, quick: bool = False) -> dict:
    """Count the compiled step of ``case`` and price it at measured op costs.

    The program is the one ``simulate`` runs (same shapes and sharding, so the compile is
    the cached one after a measure_case of the same size in this process).

    Returns:
        {'counts': LoopCounts, 'costs': {class: ns}, 'floor_ns': ns per trajectory-step of
        arithmetic, 'newton_floor_ns': of one Newton iteration, 'batch_per_device': int}.
    """
    from hyperjax.engine.simulator import program

    config = case.config(steps)
    sc = scenarios(case, batch)
    devices = jax.devices()
    b = -(-batch // len(devices)) * len(devices)
    idx = np.arange(b) % batch
    part = jax.tree_util.tree_map(lambda a: a[idx], sc)
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        part = jax.device_put(
            part, jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
        )
    text = program(config).lower(part).compile().as_text()
    counts = hlo_loop_counts(text, b // len(devices))
    dtype = jnp.float32 if case.dtype == "float32" else jnp.float64
    costs = measure_op_costs(dtype, iterations=20 if quick else 100, repeats=3 if quick else 5)
    return {
        "counts": counts,
        "costs": costs,
        "floor_ns": floor_ns(counts.step, costs),
        "newton_floor_ns": floor_ns(counts.inner, costs) if counts.inner else 0.0,
        "batch_per_device": b // len(devices),
    }


SHOWN_CLASSES = ("exp", "log", "log1p", "expm1", "divide", "sqrt", "power", "select", "arith")


def format_cost_model(model: dict, measured_ns: float | None) -> str:
    """Return the cost model as text: counts per step and Newton iteration, floor, kernels."""
    c: LoopCounts = model["counts"]
    step, inner = c.step.by_class(), (c.inner.by_class() if c.inner else {})
    lines = [
        f"cost model (optimised HLO of the scan body, {model['batch_per_device']} trajectories "
        "per device; ops per trajectory):",
        f"  {'class':<9}{'ns/op':>7}{'per step':>10}{'per Newton it':>15}"
        f"{'Newton x' + str(c.inner_trips):>11}{'rest':>8}",
    ]
    for cls in (*SHOWN_CLASSES, "movement"):
        cost = model["costs"].get(cls)
        per_step, per_it = step.get(cls, 0.0), inner.get(cls, 0.0)
        if per_step == 0 and per_it == 0:
            continue
        in_newton = per_it * c.inner_trips
        lines.append(
            f"  {cls:<9}{'-' if cost is None else f'{cost:.2f}':>7}{per_step:>10.1f}"
            f"{per_it:>15.1f}{in_newton:>11.1f}{per_step - in_newton:>8.1f}"
        )
    kernels_in = c.inner.kernels * c.inner_trips if c.inner else 0.0
    lines.append(
        f"  kernels (fusions + unfused ops) per step: {c.step.kernels:.0f} ({kernels_in:.0f} in "
        f"{c.inner_trips} Newton iterations); bytes read + written per trajectory-step: "
        f"{c.step.bytes:.0f}"
    )
    floor = model["floor_ns"]
    meas = "-" if measured_ns is None else f"{measured_ns:.0f}"
    ratio = "" if measured_ns is None else f" (measured / floor = {measured_ns / floor:.1f})"
    lines.append(
        f"  ns per trajectory-step per core: measured {meas}, arithmetic floor {floor:.0f}"
        f"{ratio}; one Newton iteration's floor {model['newton_floor_ns']:.0f}"
    )
    return "\n".join(lines)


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


# ------------------------------------------------------------------- device check


def peak_device_memory() -> tuple[float, str]:
    """Return (peak MB, what it is): the device's peak bytes in use where JAX reports it
    (GPU, TPU), else this process's peak RSS (CPU), labelled as such."""
    stats = jax.devices()[0].memory_stats() or {}
    peak = stats.get("peak_bytes_in_use")
    if peak is not None:
        return peak / 2**20, "device peak_bytes_in_use (device 0)"
    return _rss_mb(), "process peak RSS (no device memory stats on this platform)"


def device_check(batch: int, steps: int, repeats: int, budget_s: float) -> dict:
    """Run the standard case at an accelerator-filling batch; return its row.

    The row's notes give the peak memory and what kind it is (device or process RSS).
    """
    case = CASES["he_exact"]
    row = measure_case(case, batch, steps, repeats, budget_s, _rss_mb())
    peak, kind = peak_device_memory()
    row["case"] = "device_check:he_exact"
    row["peak_rss_mb"] = _rss_mb()
    row["notes"] = f"peak memory {peak:.0f} MB ({kind}); {case.description}"
    return row


# ------------------------------------------------------------------ float32 study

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


# ----------------------------------------------------------------- cost against work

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


# ------------------------------------------------------------------------------- command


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
        "--overwrite",
        action="store_true",
        help="replace an existing --out file (the sections this run measures; its other "
        "sections are kept); without it an existing file is refused and left untouched",
    )
    parser.add_argument(
        "--repeats",
        metavar="K",
        type=positive_int,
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
        type=positive_int,
        default=256,
        help="time the naive JAX baseline on at most B trajectories (%(default)s)",
    )
    parser.add_argument(
        "--numpy-trajectories",
        metavar="M",
        type=positive_int,
        default=2,
        help="trajectories the numpy reference is timed on (%(default)s)",
    )
    parser.add_argument(
        "--max-case-seconds",
        metavar="S",
        type=positive_seconds,
        default=60.0,
        help="stop repeating a case once it has used S seconds (> 0; %(default)s)",
    )
    parser.add_argument(
        "--dtype",
        choices=DTYPES,
        default="float64",
        help="precision of the hyperjax cases (%(default)s; the baselines stay float64)",
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--device-check",
        action="store_true",
        help="only the standard case at an accelerator-filling --device-batch: throughput, "
        "compile time, peak device memory (process RSS where the device reports none)",
    )
    mode.add_argument(
        "--precision-study",
        metavar="CONFIG",
        nargs="?",
        const=PRECISION_CONFIG,
        default=None,
        help="only float32 against float64: the standard case's speed and a study grid's "
        f"metrics (default grid {PRECISION_CONFIG})",
    )
    mode.add_argument(
        "--scaling",
        action="store_true",
        help=f"only cost against the work: plant order n = {ORDERS[0]}..{ORDERS[-1]}, "
        f"1 to {len(INPUT_BLOCKS[-1])} inputs at n = {sum(INPUT_BLOCKS[0])}, horizon, "
        f"batch up to {BATCHES[-1]:.0e}, Dask's overhead per chunk",
    )
    parser.add_argument(
        "--device-batch",
        metavar="B",
        type=positive_int,
        default=2**18,
        help="trajectories of --device-check (%(default)s; 1e5 to 1e6 fill a GPU)",
    )
    parser.add_argument(
        "--device-steps",
        metavar="K",
        type=positive_int,
        default=STEPS,
        help="steps of --device-check (%(default)s)",
    )
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="config override for --precision-study (repeatable)",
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
        f"{'case':<34}{'batch':>8}{'steps':>6}{'dtype':>8}{'compile_s':>10}{'run_s':>9}"
        f"{'traj-steps/s':>13}{'ns/step/core':>13}{'floor':>6}{'x honest':>9}{'x naive':>8}"
        f"{'x numpy':>8}{'rss_MB':>7}{'k':>3}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<34}{r.get('batch', ''):>8}{r.get('steps', ''):>6}"
            f"{r.get('dtype') or '':>8}{_fmt(r.get('compile_s'), 10, '.2f')}"
            f"{_fmt(r.get('run_s_median'), 9, '.3f')}"
            f"{_fmt(r.get('traj_steps_per_s'), 13, '.3g')}"
            f"{_fmt(r.get('ns_per_step_core'), 13, '.0f')}{_fmt(r.get('floor_ns'), 6, '.0f')}"
            f"{_fmt(r.get('speedup_vs_honest_jax'), 9, '.2f')}"
            f"{_fmt(r.get('speedup_vs_naive_jax'), 8, '.1f')}"
            f"{_fmt(r.get('speedup_vs_numpy'), 8, '.0f')}"
            f"{_fmt(r.get('peak_rss_mb'), 7, '.0f')}{r.get('repeats', ''):>3}"
        )
    return "\n".join(lines)


def write_csv(rows: list[dict], path: Path) -> None:
    """Write rows with COLUMNS (missing values empty), keeping the file's other sections.

    Rows of ``path`` whose ``section`` this run did not produce stay (a --scaling run keeps
    the standard run's rows and the other way round); a file without a section column (the
    format before it) is replaced.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    mine = {r.get("section") for r in rows}
    kept: list[dict] = []
    if path.is_file():
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames and "section" in reader.fieldnames:
                kept = [r for r in reader if r.get("section") not in mine]
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for r in [*kept, *rows]:
        writer.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    write_atomic(path, text.getvalue())


def _worker(job_text: str) -> int:
    job = json.loads(job_text)
    rss0 = _rss_mb()
    row = measure_case(
        Case(**job["case"]), job["batch"], job["steps"], job["repeats"], job["budget"], rss0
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
    if out is None:
        return _measure(args, names, None, None)
    try:
        # the CSV is written beside --out and renamed over it at the end: an interrupted run
        # leaves the old file as it was; an existing file only with --overwrite
        with staged_output(out, overwrite=getattr(args, "overwrite", False), is_file=True) as stage:
            return _measure(args, names, out, stage)
    except OutputFolderError as exc:
        return _usage_error(str(exc))


def _measure(args: argparse.Namespace, names, out: Path | None, stage: Path | None) -> int:
    """Time the cases, print the table, write the CSV to ``stage`` (for ``out``)."""
    quick, budget = args.quick, args.max_case_seconds
    steps = QUICK_STEPS if quick else STEPS
    batch = QUICK_BATCH if quick else BATCH
    sweep = QUICK_SWEEP if quick else SWEEP
    repeats = 1 if quick else args.repeats
    isolate = (not quick) if args.isolate is None else args.isolate
    rss0 = _rss_mb()
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    print(
        f"hyperjax bench: {'quick' if quick else 'full'} run, {_device()}, jax {jax.__version__}, "
        f"load average {load0[0]:.2f}",
        flush=True,
    )

    if args.device_check:
        rows = [device_check(args.device_batch, args.device_steps, repeats, budget)]
        for r in rows:
            r["section"] = "device_check"
        print(f"  {rows[0]['notes']}", flush=True)
    elif args.precision_study is not None:
        rows = _precision_rows(args, quick, batch, steps, repeats, budget)
    elif args.scaling:
        rows = scaling_rows(quick, repeats, budget, isolate)
    else:
        rows = _standard_rows(args, names, quick, batch, steps, sweep, repeats, isolate, rss0)

    print(format_table(rows))
    date = datetime.date.today().isoformat()
    machine = f"{os.cpu_count()} cores, load {load0[0]:.2f}"
    for r in rows:
        r.setdefault("date", date)
        r.setdefault("machine", machine)
    if out is not None:
        write_csv(rows, stage)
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


def _standard_rows(args, names, quick, batch, steps, sweep, repeats, isolate, rss0):
    """The standard run: every case, its two JAX baselines and numpy, the cost model."""
    numpy_traj = 1 if quick else args.numpy_trajectories
    jobs: list[tuple[Case, int]] = []
    for name in names:
        base = CASES["he_exact"] if name == "batch_sweep" else CASES[name]
        case = base if args.dtype == "float64" else replace(base, dtype=args.dtype)
        if name == "batch_sweep":
            jobs += [(case, b) for b in sweep]
        else:
            jobs.append((case, batch))
    jobs = list(dict.fromkeys(jobs))  # the sweep's standard batch is the standard case

    rows: list[dict] = []
    for case, b in jobs:
        if isolate:
            row = _measure_isolated(case, b, steps, repeats, args.max_case_seconds)
        else:
            row = measure_case(case, b, steps, repeats, args.max_case_seconds, rss0)
        row["section"] = "case"
        rows.append(row)
        print(
            f"  {row['case']:<16} batch {b:>6}: {row['traj_steps_per_s']:.3g} traj-steps/s "
            f"(compile {row['compile_s']:.2f} s, run {row['run_s_median']:.3f} s)",
            flush=True,
        )

    baselines: dict[tuple[str, str, int], dict] = {}
    for case, b in jobs:
        key = (case.controller, min(b, args.naive_batch))
        for kind, measure in (("honest", measure_honest), ("naive", measure_naive)):
            if (kind, *key) not in baselines:
                row = measure(key[0], key[1], steps, repeats, args.max_case_seconds)
                row["section"] = "baseline"
                baselines[(kind, *key)] = row
                print(f"  {row['case']} batch {key[1]}: done", flush=True)
    numpy_rows: dict[str, dict] = {}
    for case, _ in jobs:
        if case.name not in numpy_rows:
            numpy_rows[case.name] = measure_numpy(case, numpy_traj, steps)
            numpy_rows[case.name]["section"] = "baseline"

    for row, (case, b) in zip(rows, jobs, strict=True):
        key = (case.controller, min(b, args.naive_batch))
        tps = row["traj_steps_per_s"]
        row["speedup_vs_honest_jax"] = tps / baselines[("honest", *key)]["traj_steps_per_s"]
        row["speedup_vs_naive_jax"] = tps / baselines[("naive", *key)]["traj_steps_per_s"]
        row["speedup_vs_numpy"] = tps / numpy_rows[case.name]["traj_steps_per_s"]

    standard = [(r, c) for r, (c, b) in zip(rows, jobs, strict=True) if c.name == "he_exact"]
    if standard:
        row, case = max(standard, key=lambda rc: rc[0]["batch"])
        model = cost_model(case, row["batch"], steps, quick=quick)
        row["floor_ns"] = model["floor_ns"]
        print(format_cost_model(model, row["ns_per_step_core"]), flush=True)
    return rows + list(baselines.values()) + list(numpy_rows.values())


def _precision_rows(args, quick, batch, steps, repeats, budget) -> list[dict]:
    """float32 against float64: the standard case's speed in one run, a study's accuracy."""
    rows = []
    for dtype in DTYPES:
        case = replace(CASES["he_exact"], dtype=dtype)
        row = measure_case(case, batch, steps, repeats, budget, _rss_mb())
        row["section"], row["case"] = "float32", f"precision:he_exact:{dtype}"
        rows.append(row)
    speedup = rows[1]["traj_steps_per_s"] / rows[0]["traj_steps_per_s"]
    rows[1]["notes"] = f"float32 / float64 throughput x{speedup:.2f} in this run"
    errors, seconds = precision_study(args.precision_study, args.set)
    print(format_precision(errors, seconds), flush=True)
    for e in errors:
        rows.append(
            {
                "section": "float32",
                "case": f"float32_error:{e['metric']}",
                "batch": e["trajectories"],
                "dtype": "float32",
                "run_s_median": seconds["float32"],
                "notes": f"{args.precision_study}: max rel err {e['max_rel_err']:.3g}, median "
                f"{e['median_rel_err']:.3g}, finite in one precision only {e['mismatch']}; "
                f"grid float64 {seconds['float64']:.1f} s, float32 {seconds['float32']:.1f} s",
            }
        )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``python -m hyperjax.studies.bench``); return the exit status."""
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
