"""The cost model of a compiled step: op counts in its optimised HLO, priced at op costs
measured here, and the floor they give."""

from __future__ import annotations

import math
import re
import statistics
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.studies.bench.cases import Case, scenarios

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
