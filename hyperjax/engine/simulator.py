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

from collections.abc import Callable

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


def compiled_programs() -> int:
    """Return how many compiled executables the entry point holds (to check reuse)."""
    return sum(p._cache_size() for p in _PROGRAMS.values())


__all__ = ["batch_sharding", "compiled_programs", "program", "rollouts", "shard_batch"]
