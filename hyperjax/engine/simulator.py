"""The one compiled entry point of the engine: batched rollouts and objectives built on them.

Every module that runs rollouts (batch, the worst-case searches and study, the paper's
figures, gradients, tune) asks ``program`` for its compiled function; nothing else builds a
``jit(vmap(rollout))``. A program is compiled once per static key:

- ``program(config)``: scenarios [b, ...] -> (Metrics, Trace | None), vmapped rollouts;
- ``program(config, objective)``: ``objective(rollouts, *args)`` jitted, where
  ``rollouts(scenarios)`` is the vmapped rollout of ``config`` (pure, traceable);
- ``program(config, objective, gradient=True)``: ``jax.value_and_grad`` of it with respect to
  its first argument (``has_aux`` for objectives that return (value, aux)).

``objective`` is part of the key, so it must hash by content: a module-level function, or a
bound method or ``__call__`` of a frozen dataclass / NamedTuple (a fresh lambda per call would
compile anew every time). Like diffrax's ``diffeqsolve`` and optax's transformations, the
compiled functions are pure, and jit follows the input's sharding: ``shard_batch`` splits a
batch over ``jax.devices()`` (``batch.simulate`` does it for every chunk; the worst-case
evaluators and the gradients for their batches), so that every program runs on every core.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields

import jax
import numpy as np

from hyperjax.engine.rollout import RolloutConfig, Scenario, rollout

_PROGRAMS: dict[tuple, Callable] = {}


def rollouts(config: RolloutConfig, scenarios: Scenario):
    """Return vmap(rollout) of ``config`` over scenarios with a leading batch axis (un-jitted)."""
    return jax.vmap(lambda sc: rollout(config, sc))(scenarios)


class _Batched:
    """``rollouts`` of one config as a callable that objectives receive."""

    __slots__ = ("config", "__weakref__")

    def __init__(self, config: RolloutConfig):
        self.config = config

    def __call__(self, scenarios: Scenario):
        return rollouts(self.config, scenarios)


def program(
    config: RolloutConfig,
    objective: Callable | None = None,
    *,
    gradient: bool = False,
    has_aux: bool = False,
) -> Callable:
    """Return the compiled program of ``config`` (and ``objective``), built once per key.

    Args:
        config: static rollout settings (hashable).
        objective: None (the batched rollout itself) or ``objective(rollouts, *args)``.
        gradient: return ``value_and_grad`` of the objective w.r.t. its first argument.
        has_aux: the objective returns (value, aux) (with ``gradient``).
    Returns:
        the jitted function.

    Example:
        >>> metrics, trace = program(cfg)(scenarios)                          # doctest: +SKIP
    """
    if not isinstance(config, RolloutConfig):
        raise TypeError(f"program needs a RolloutConfig, got {type(config).__name__}")
    if gradient and objective is None:
        raise ValueError("a gradient needs an objective (a scalar function of the rollouts)")
    key = (config, objective, gradient, has_aux)
    compiled = _PROGRAMS.get(key)
    if compiled is None:
        batched = _Batched(config)
        if objective is None:
            fn = batched
        else:

            def fn(*args):
                return objective(batched, *args)

            if gradient:
                fn = jax.value_and_grad(fn, has_aux=has_aux)
        compiled = _PROGRAMS[key] = jax.jit(fn)
    return compiled


def batch_sharding(devices=None):
    """The sharding that splits a leading batch axis over ``devices`` (default: all local
    ones); None on a single device."""
    devices = jax.devices() if devices is None else list(devices)
    if len(devices) < 2:
        return None
    mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def shard_batch(tree):
    """Place ``tree`` (leaves with one common leading batch axis) split over the local devices.

    A batch the device count does not divide, or leaves without a common leading axis, stay
    where they are (one device runs them). Each trajectory's values are the same either way;
    a reduction over the batch (a mean objective) may differ in its last bits, its sum being
    taken in another order.
    """
    sharding = batch_sharding()
    leaves = jax.tree_util.tree_leaves(tree)
    if sharding is None or not leaves:
        return tree
    sizes = {np.shape(a)[0] if np.ndim(a) else None for a in leaves}
    if len(sizes) != 1 or None in sizes or sizes.pop() % len(jax.devices()):
        return tree
    return jax.device_put(tree, sharding)


@dataclass(eq=False)  # identity: an open block is removed by identity, not by equal times
class CompileTimes:
    """Seconds JAX spent making executables while a ``compile_times()`` block was open.

    Attributes:
        trace_s: tracing the Python functions to jaxprs.
        lower_s: lowering the jaxprs to StableHLO modules.
        compile_s: XLA's backend compile, or loading from the persistent compilation cache.
        executables: executables made (every jit program, small ones such as a gather
            included).
        loaded: of those, the ones loaded from the persistent compilation cache (only
            programs that took at least its minimum compile time to compile are stored).
    """

    trace_s: float = 0.0
    lower_s: float = 0.0
    compile_s: float = 0.0
    executables: int = 0
    loaded: int = 0

    @property
    def total_s(self) -> float:
        """Tracing, lowering and compiling (or loading) together."""
        return self.trace_s + self.lower_s + self.compile_s

    def add(self, other: CompileTimes) -> CompileTimes:
        """Add ``other``'s seconds and counts to these; return self."""
        for f in fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))
        return self

    def drain(self) -> CompileTimes:
        """Return what was added up so far and start again from zero (an open block keeps
        adding)."""
        taken = CompileTimes().add(self)
        for f in fields(self):
            setattr(self, f.name, f.default)
        return taken


_TRACE_EVENT = "/jax/core/compile/jaxpr_trace_duration"
_LOWER_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
_COMPILE_EVENT = "/jax/core/compile/backend_compile_duration"
_CACHE_HIT_EVENT = "/jax/compilation_cache/cache_hits"
_OPEN: list[CompileTimes] = []  # the open compile_times() blocks, innermost last
_LISTENING = threading.Lock()
_listening = False  # the two listeners are registered (once per process)


def _on_duration(event: str, seconds: float, **_kw) -> None:
    field = {_TRACE_EVENT: "trace_s", _LOWER_EVENT: "lower_s", _COMPILE_EVENT: "compile_s"}.get(
        event
    )
    if field is None:
        return
    for times in _OPEN:
        setattr(times, field, getattr(times, field) + seconds)
        times.executables += event == _COMPILE_EVENT


def _on_event(event: str, **_kw) -> None:
    if event == _CACHE_HIT_EVENT:
        for times in _OPEN:
            times.loaded += 1


@contextlib.contextmanager
def compile_times() -> Iterator[CompileTimes]:
    """Measure what this process spends making executables inside the block (nestable).

    JAX reports each trace, lowering and backend compile through ``jax.monitoring``; every open
    block adds them up. Work done in other processes (Dask workers) is not seen.

    Example:
        >>> with compile_times() as times:                                   # doctest: +SKIP
        ...     program(cfg)(scenarios)
        >>> times.compile_s, times.loaded                                    # doctest: +SKIP
    """
    global _listening
    with _LISTENING:
        if not _listening:
            jax.monitoring.register_event_duration_secs_listener(_on_duration)
            jax.monitoring.register_event_listener(_on_event)
            _listening = True
    times = CompileTimes()
    _OPEN.append(times)
    try:
        yield times
    finally:
        _OPEN.remove(times)


def compiled_programs() -> int:
    """Return how many compiled executables the entry point holds (to check reuse)."""
    return sum(p._cache_size() for p in _PROGRAMS.values())


__all__ = [
    "CompileTimes",
    "batch_sharding",
    "compile_times",
    "compiled_programs",
    "program",
    "rollouts",
    "shard_batch",
]
