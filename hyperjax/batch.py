"""Batches of rollouts: a grid of scenarios, one ``jit(vmap(rollout))`` per static config.

The static RolloutConfig is the only thing that triggers compilation: arrays of new values with
the same shapes reuse the compiled program, and grids are cut into equal chunks (the last one
padded) so that memory stays bounded and no chunk recompiles.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Sequence
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax.errors import InvalidParameterError
from hyperjax.ilf import Gains
from hyperjax.rollout import Metrics, RolloutConfig, Scenario, Trace, rollout


@partial(jax.jit, static_argnums=0)
def _simulate_jit(config: RolloutConfig, scenarios: Scenario) -> tuple[Metrics, Trace | None]:
    return jax.vmap(lambda sc: rollout(config, sc))(scenarios)


def batch_size(scenarios: Scenario) -> int:
    """Return the leading (batch) dimension shared by every leaf of ``scenarios``."""
    return int(scenarios.x0.shape[0])


def _validate(config: RolloutConfig, scenarios: Scenario) -> None:
    if scenarios.x0.ndim != 2 or scenarios.x0.shape[1] != config.n:
        raise InvalidParameterError(
            f"x0 must have shape [batch, n={config.n}], got {tuple(scenarios.x0.shape)}"
        )
    b = scenarios.x0.shape[0]
    for name, leaf in zip(Scenario._fields, scenarios, strict=True):
        leaves = jax.tree_util.tree_leaves(leaf)
        for arr in leaves:
            if arr.shape[:1] != (b,):
                raise InvalidParameterError(
                    f"scenario field {name} must have leading dimension {b}, got {arr.shape}"
                )
    delays = np.asarray(scenarios.delay_steps)
    if delays.min(initial=0) < 0 or delays.max(initial=0) > config.max_delay_steps:
        raise InvalidParameterError(
            f"delay_steps must lie in [0, max_delay_steps={config.max_delay_steps}], got "
            f"[{delays.min()}, {delays.max()}]; raise max_delay_steps in the config"
        )
    for name in ("sample_steps", "noise_hold_steps"):
        vals = np.asarray(getattr(scenarios, name))
        if vals.min(initial=1) < 1:
            raise InvalidParameterError(f"{name} must be >= 1 step, got min {vals.min()}")
    if np.asarray(scenarios.noise_power).min(initial=0.0) < 0:
        raise InvalidParameterError("noise_power must be >= 0")
    if np.any(np.asarray(scenarios.noise_power) > 0) and not config.noise:
        raise InvalidParameterError("noise_power > 0 needs RolloutConfig(noise=True)")
    if not np.all(np.isfinite(np.asarray(scenarios.x0))):
        raise InvalidParameterError("x0 must be finite")


def simulate(
    config: RolloutConfig, scenarios: Scenario, *, chunk_size: int | None = None, on_chunk=None
) -> tuple[Metrics, Trace | None]:
    """Run every scenario of a batch under one compiled program; return batched Metrics (numpy).

    Each chunk is sharded over all local devices (``jax.devices()``): on a CPU, hyperjax asks XLA
    for one host device per core at import (see hyperjax/__init__.py), so all cores work.

    Args:
        config: static settings (hashable; one compilation per distinct config and chunk shape).
        scenarios: Scenario whose leaves carry a leading batch axis [b, ...].
        chunk_size: run at most this many trajectories at once (memory bound); the last chunk is
            padded with copies of the first trajectory, so every chunk has the same shape.
        on_chunk: optional callback(done, total) after each chunk (progress reporting).
    Returns:
        (Metrics with [b]-leading numpy leaves, Trace or None).

    Example:
        >>> scenarios, table = grid(x0=[[1, 0, 0]], gains=g)  # doctest: +SKIP
        >>> metrics, _ = simulate(RolloutConfig(steps=500), scenarios)  # doctest: +SKIP
    """
    _validate(config, scenarios)
    b = batch_size(scenarios)
    chunk = b if chunk_size is None else max(1, min(int(chunk_size), b))
    devices = jax.devices()
    # every chunk is split evenly over the local devices (CPU host devices or GPUs)
    chunk = -(-chunk // len(devices)) * len(devices)
    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.asarray(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    outs = []
    for start in range(0, b, chunk):
        stop = min(start + chunk, b)
        idx = np.arange(start, start + chunk)
        idx[idx >= b] = 0  # pad the last chunk to the common shape
        part = jax.tree_util.tree_map(lambda a, idx=idx: a[idx], scenarios)
        if sharding is not None:
            part = jax.device_put(part, sharding)
        result = jax.device_get(_simulate_jit(config, part))
        outs.append(jax.tree_util.tree_map(lambda a, n=stop - start: np.asarray(a)[:n], result))
        if on_chunk is not None:
            on_chunk(stop, b)
    return jax.tree_util.tree_map(lambda *parts: np.concatenate(parts), *outs)


def compiled_programs() -> int:
    """Return how many programs the batch entry point has compiled (to check reuse)."""
    return _simulate_jit._cache_size()


def grid(
    *,
    x0: Sequence[Sequence[float]],
    gains: Gains | Sequence[Gains],
    seeds: Iterable[int] = (0,),
    noise_power: Iterable[float] = (0.0,),
    noise_hold_steps: Iterable[int] = (1,),
    delay_steps: Iterable[int] = (0,),
    sample_steps: Iterable[int] = (1,),
    v_min: Iterable[float] = (1e-12,),
) -> tuple[Scenario, pd.DataFrame]:
    """Return the Cartesian product of the axes as a batched Scenario and a table of its axes.

    Args:
        x0: initial states, [m, n].
        gains: one Gains or a list of Gains (a swept design axis, index column 'design').
        seeds, noise_power, noise_hold_steps, delay_steps, sample_steps, v_min: axis values.
    Returns:
        (Scenario with leading axis m * |seeds| * ..., DataFrame with one row per trajectory).
    """
    designs = [gains] if isinstance(gains, Gains) else list(gains)
    x0 = np.asarray(x0, dtype=np.float64)
    if x0.ndim != 2:
        raise InvalidParameterError(f"x0 must be a list of states [m, n], got shape {x0.shape}")
    axes = {
        "design": list(range(len(designs))),
        "x0_index": list(range(x0.shape[0])),
        "seed": [int(s) for s in seeds],
        "noise_power": [float(p) for p in noise_power],
        "noise_hold_steps": [int(h) for h in noise_hold_steps],
        "delay_steps": [int(d) for d in delay_steps],
        "sample_steps": [int(h) for h in sample_steps],
        "v_min": [float(v) for v in v_min],
    }
    rows = list(itertools.product(*axes.values()))
    table = pd.DataFrame(rows, columns=list(axes))
    f = jnp.result_type(float)
    d_idx = table["design"].to_numpy()
    stacked = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *designs)
    scen = Scenario(
        x0=jnp.asarray(x0[table["x0_index"].to_numpy()], dtype=f),
        seed=jnp.asarray(table["seed"].to_numpy(), dtype=jnp.int32),
        noise_power=jnp.asarray(table["noise_power"].to_numpy(), dtype=f),
        noise_hold_steps=jnp.asarray(table["noise_hold_steps"].to_numpy(), dtype=jnp.int32),
        delay_steps=jnp.asarray(table["delay_steps"].to_numpy(), dtype=jnp.int32),
        sample_steps=jnp.asarray(table["sample_steps"].to_numpy(), dtype=jnp.int32),
        v_min=jnp.asarray(table["v_min"].to_numpy(), dtype=f),
        gains=jax.tree_util.tree_map(lambda a: a[d_idx], stacked),
    )
    for i in range(x0.shape[1]):
        table[f"x0_{i + 1}"] = x0[table["x0_index"].to_numpy(), i]
    return scen, table


def metrics_frame(metrics: Metrics, eps: Sequence[float]) -> pd.DataFrame:
    """Return batched Metrics as a DataFrame, one column per metric (first_hit_time per eps)."""
    cols = {}
    for name, values in zip(Metrics._fields, metrics, strict=True):
        values = np.asarray(values)
        if values.ndim == 2:  # one column per eps threshold
            for j, e in enumerate(eps):
                cols[f"{name}_{e:g}"] = values[:, j]
        else:
            cols[name] = values
    return pd.DataFrame(cols)
