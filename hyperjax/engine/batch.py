"""Batches of rollouts: a grid of scenarios run by the compiled entry point, one program per
static config (``hyperjax.engine.simulator``).

The static RolloutConfig is the only thing that triggers compilation: arrays of new values with
the same shapes reuse the compiled program, and grids are cut into equal chunks (the last one
padded) so that memory stays bounded and no chunk recompiles.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax.core.ilf import Gains
from hyperjax.core.plant import as_integer_array, as_real_array
from hyperjax.design.certify import SYMMETRY_RTOL
from hyperjax.engine import simulator
from hyperjax.engine.axes import AXES, AXES_BY_LEAF, leaf_defaults
from hyperjax.engine.metrics import Metrics, metrics_frame
from hyperjax.engine.rollout import INT32_MAX, INT32_MIN, RolloutConfig, Scenario, Trace, as_leaf
from hyperjax.engine.simulator import program
from hyperjax.errors import InvalidParameterError


def _run_chunk(config: RolloutConfig, scenarios: Scenario) -> tuple[Metrics, Trace | None]:
    """One chunk through the compiled program of ``config`` (device arrays)."""
    return program(config)(scenarios)


def batch_size(scenarios: Scenario) -> int:
    """Return the leading (batch) dimension shared by every leaf of ``scenarios``."""
    return int(scenarios.x0.shape[0])


def _validate(config: RolloutConfig, scenarios: Scenario) -> None:
    if scenarios.x0.ndim != 2 or scenarios.x0.shape[1] != config.n:
        raise InvalidParameterError(
            f"x0 must have shape [batch, n={config.n}], got {tuple(scenarios.x0.shape)}"
        )
    b = scenarios.x0.shape[0]
    if b == 0:
        raise InvalidParameterError("the batch is empty (0 trajectories): nothing to simulate")
    if not isinstance(scenarios.gains, Gains):
        raise InvalidParameterError(
            f"scenario gains must be a hyperjax.core.ilf.Gains (build it with make_gains), got "
            f"{type(scenarios.gains).__name__}"
        )
    fields = {"x0": scenarios.x0, "seed": scenarios.seed, "gains": scenarios.gains}
    fields.update(scenarios.params)
    for name, leaf in fields.items():
        for arr in jax.tree_util.tree_leaves(leaf):
            if arr.shape[:1] != (b,):
                raise InvalidParameterError(
                    f"scenario field {name} must have leading dimension {b}, got {arr.shape}"
                )
    x0 = np.asarray(scenarios.x0, dtype=np.float64)
    bad = ~np.all(np.isfinite(x0), axis=1)
    if np.any(bad):
        i = _first(bad)
        raise InvalidParameterError(
            f"x0 must be finite; trajectory {i} has x0 = {_show(x0[i])}{_count(bad, b)}"
        )
    _validate_gains(config, scenarios.gains, b)
    p = {k: np.asarray(v) for k, v in scenarios.params.items()}
    delays = p["delay_steps"]
    if delays.min(initial=0) < 0 or delays.max(initial=0) > config.max_delay_steps:
        raise InvalidParameterError(
            f"delay_steps must lie in [0, max_delay_steps={config.max_delay_steps}], got "
            f"[{delays.min()}, {delays.max()}]; raise max_delay_steps in the config"
        )
    for leaf, spec in AXES_BY_LEAF.items():
        if leaf not in p or leaf == "delta_A":
            continue
        vals = p[leaf]
        if spec.at_least_dt and vals.min(initial=1) < 1:
            raise InvalidParameterError(f"{leaf} must be >= 1 step, got min {vals.min()}")
        bad = ~np.isfinite(vals) if not spec.allow_inf else np.isnan(vals)
        for bound, ok in (
            (spec.ge, lambda v, b_: v >= b_),
            (spec.gt, lambda v, b_: v > b_),
            (spec.le, lambda v, b_: v <= b_),
            (spec.lt, lambda v, b_: v < b_),
        ):
            if bound is not None and not spec.time:  # in float64: 1e100 overflows a float32
                bad = bad | ~ok(vals.astype(np.float64), bound)
        if np.any(bad):
            i = _first(bad.reshape(b, -1).any(axis=1))
            raise InvalidParameterError(
                f"{leaf} has invalid values {np.unique(vals[bad])[:5]} (first at trajectory {i}); "
                f"it must be {_valid_range(spec)} ({spec.description})"
            )
        if spec.nonzero and vals.ndim == 2 and np.any(zero := ~np.any(vals != 0, axis=1)):
            raise InvalidParameterError(
                f"{leaf} is all zeros at trajectory {_first(zero)}{_count(zero, b)}: it would "
                "act nowhere; give a non-zero vector"
            )
        if spec.channel and np.any(vals != spec.neutral_leaf()) and not _switched(config, spec):
            raise InvalidParameterError(
                f"{leaf} differs from its neutral value {spec.neutral_leaf()} but the channel "
                f"{spec.channel!r} is off; switch it on in RolloutConfig"
                + (
                    " (noise=True)"
                    if spec.channel == "noise"
                    else f" (channels=('{spec.channel}',))"
                )
            )
    if np.any(p["delta_A"] != 0) and "uncertainty" not in config.channels:
        raise InvalidParameterError(
            "delta_A is nonzero but the 'uncertainty' channel is off; add it to channels"
        )


# symmetry of P: max|P - P'| <= _SYM_RTOL max(1, max|P|), the rule of hyperjax.design.certify
_SYM_RTOL = SYMMETRY_RTOL
_P_HINT = (
    "P must be a symmetric positive definite [n, n] Lyapunov matrix (e.g. "
    "hyperjax.design.presets.PAPER_P or a design from hyperjax.design.lmi)"
)


def _first(mask: np.ndarray) -> int:
    """Index of the first True entry of a [b] mask (the first offending trajectory)."""
    return int(np.flatnonzero(mask)[0])


def _show(value) -> str:
    """A short, one-line rendering of an offending value."""
    arr = np.asarray(value)
    if arr.ndim == 0:
        return repr(float(arr))
    return np.array2string(arr, precision=6, separator=", ", threshold=20).replace("\n", "")


def _count(bad: np.ndarray, b: int) -> str:
    k = int(np.count_nonzero(bad))
    return "" if b == 1 else f" ({k} of {b} trajectories)"


def _valid_range(spec) -> str:
    """The allowed values of a leaf in words, from its axis bounds ('finite, > 0 and < 1')."""
    parts = [
        f"{op} {bound:g}"
        for op, bound in ((">=", spec.ge), (">", spec.gt), ("<=", spec.le), ("<", spec.lt))
        if bound is not None and not spec.time
    ]
    head = "not NaN" if spec.allow_inf else "finite"
    return ", ".join([head, *parts[:-1]]) + (f" and {parts[-1]}" if parts else "")


def _validate_gains(config: RolloutConfig, gains: Gains, b: int) -> None:
    """Refuse a batch of designs the rollout would silently run wrong (vectorised numpy).

    Shapes (P [n, n]; K [n] for one input or [m, n] with m = config.plant.m; scalar mu, nu,
    gain_scale), finiteness, mu in (0, 1], nu > 0, gain_scale > 0, P symmetric (as
    hyperjax.design.certify demands) and positive definite (one Cholesky per distinct P).
    """
    n, m = config.n, config.plant.m
    arrays = {name: np.asarray(getattr(gains, name), dtype=np.float64) for name in Gains._fields}
    P, K = arrays["P"], arrays["K"]
    if P.shape[1:] != (n, n):
        raise InvalidParameterError(
            f"gains.P must have shape [n, n] = [{n}, {n}] per trajectory (batched [b, n, n]), "
            f"got {list(P.shape[1:])} (batched {list(P.shape)}); {_P_HINT}"
        )
    allowed = [(n,), (m, n)] if m == 1 else [(m, n)]
    if K.shape[1:] not in allowed:
        want = f"[n] = [{n}] or [m, n] = [{m}, {n}]" if m == 1 else f"[m, n] = [{m}, {n}]"
        raise InvalidParameterError(
            f"gains.K must have shape {want} per trajectory for this plant (n = {n} states, "
            f"m = {m} input{'s' if m > 1 else ''}), got {list(K.shape[1:])} (batched "
            f"{list(K.shape)}); give one gain entry per state"
            + (" and one row per input" if m > 1 else "")
        )
    for name in ("mu", "nu", "gain_scale"):
        if arrays[name].shape[1:] != ():
            raise InvalidParameterError(
                f"gains.{name} must be a scalar per trajectory (batched [b] = [{b}]), got "
                f"batched shape {list(arrays[name].shape)}"
            )
    if b == 0:
        return
    for name, arr in arrays.items():
        bad = ~np.all(np.isfinite(arr.reshape(b, -1)), axis=1)
        if np.any(bad):
            i = _first(bad)
            raise InvalidParameterError(
                f"gains.{name} must be finite; trajectory {i} has {name} = {_show(arr[i])}"
                f"{_count(bad, b)}"
            )
    for name, ok, valid in (
        ("mu", lambda v: (v > 0.0) & (v <= 1.0), "lie in (0, 1] (homogeneity degree)"),
        ("nu", lambda v: v > 0.0, "be > 0 (Corollary 1's fixed-time weight increment)"),
        (
            "gain_scale",
            lambda v: v > 0.0,
            "be > 0 (a factor on the designed K; flip the sign of K itself to study a "
            "destabilising gain)",
        ),
    ):
        bad = ~ok(arrays[name])
        if np.any(bad):
            i = _first(bad)
            raise InvalidParameterError(
                f"gains.{name} must {valid}; trajectory {i} has {name} = "
                f"{_show(arrays[name][i])}{_count(bad, b)}"
            )
    scale = np.maximum(1.0, np.max(np.abs(P), axis=(1, 2)))
    asym = np.max(np.abs(P - np.swapaxes(P, 1, 2)), axis=(1, 2))
    bad = asym > _SYM_RTOL * scale
    if np.any(bad):
        i = _first(bad)
        raise InvalidParameterError(
            f"gains.P must be symmetric (max|P - P'| <= {_SYM_RTOL:g} max(1, max|P|)); "
            f"trajectory {i} has max|P - P'| = {asym[i]:.3g} with P = {_show(P[i])}"
            f"{_count(bad, b)}; {_P_HINT}"
        )
    # positive definiteness: one Cholesky per distinct P (batches repeat a few designs)
    flat = P.reshape(b, -1)
    if np.all(flat == flat[0]):
        firsts = np.zeros(1, dtype=np.int64)
    else:
        firsts = np.sort(np.unique(flat, axis=0, return_index=True)[1])
    try:
        np.linalg.cholesky(P[firsts])
    except np.linalg.LinAlgError:
        for i in firsts:
            try:
                np.linalg.cholesky(P[i])
            except np.linalg.LinAlgError:
                eig = np.linalg.eigvalsh(P[i])
                raise InvalidParameterError(
                    f"gains.P must be positive definite; trajectory {int(i)} has P = "
                    f"{_show(P[i])} (Cholesky fails, smallest eigenvalue {eig[0]:.3g}); "
                    f"{_P_HINT}"
                ) from None


def _switched(config: RolloutConfig, spec) -> bool:
    if spec.channel == "noise":
        return bool(config.noise)
    if spec.channel == "delay":
        return config.max_delay_steps > 0
    return spec.channel in config.channels


def device_chunk(size: int) -> int:
    """The chunk ``simulate`` runs for at most ``size`` trajectories at once: rounded up to a
    multiple of the local devices, so that every chunk splits evenly over them."""
    devices = len(jax.devices())
    return -(-size // devices) * devices


def chunk_of(scenarios: Scenario, start: int, chunk: int, sharding=None) -> Scenario:
    """Trajectories [start, start + chunk) of ``scenarios``, the ones past the batch padded
    with the first trajectory (every chunk has one shape, so one program), placed with
    ``sharding`` (``simulator.batch_sharding()``; None: where they are)."""
    idx = np.arange(start, start + chunk)
    idx[idx >= batch_size(scenarios)] = 0
    part = jax.tree_util.tree_map(lambda a: a[idx], scenarios)
    return part if sharding is None else jax.device_put(part, sharding)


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
    chunk = device_chunk(b if chunk_size is None else max(1, min(int(chunk_size), b)))
    sharding = simulator.batch_sharding()
    outs = []
    for start in range(0, b, chunk):
        stop = min(start + chunk, b)
        part = chunk_of(scenarios, start, chunk, sharding)
        result = jax.device_get(_run_chunk(config, part))
        outs.append(jax.tree_util.tree_map(lambda a, n=stop - start: np.asarray(a)[:n], result))
        if on_chunk is not None:
            on_chunk(stop, b)
    return jax.tree_util.tree_map(lambda *parts: np.concatenate(parts), *outs)


def compiled_programs() -> int:
    """Return how many programs the compiled entry point holds (to check reuse)."""
    return simulator.compiled_programs()


# the most combinations grid() builds: its table takes about 600 bytes a row, and the batch
# of scenarios as much again (2,000,000 rows: about 2.4 GB), as a sweep's --max-trajectories
MAX_GRID_SIZE = 2_000_000


def _vector_levels(name: str, levels) -> list[tuple[float, ...]]:
    """The levels of a vector axis: [k] (one level) or [levels, k], as tuples of floats."""
    arr = as_real_array(name, levels)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise InvalidParameterError(
            f"{name} is a vector axis: give one vector [k] or a list of them [levels, k], got "
            f"shape {list(arr.shape)}"
        )
    return [tuple(float(v) for v in row) for row in arr]


def _levels(name: str, levels, integer: bool) -> list:
    """The levels of one grid axis as a flat, non-empty list of Python numbers."""
    if integer:
        arr = as_integer_array(name, levels, INT32_MIN, INT32_MAX)
    else:
        arr = as_real_array(name, levels)
    if arr.ndim != 1:
        raise InvalidParameterError(
            f"{name} must be a flat list of levels, got shape {list(arr.shape)}"
        )
    if arr.size == 0:
        raise InvalidParameterError(f"{name} has no levels: the grid (and its batch) is empty")
    return [int(v) for v in arr] if integer else [float(v) for v in arr]


def grid(
    *,
    x0: Sequence[Sequence[float]],
    gains: Gains | Sequence[Gains],
    seeds: Iterable[int] = (0,),
    table_axes: dict[str, Sequence[float]] | None = None,
    delta_A=None,
    **axes_in: Iterable,
) -> tuple[Scenario, pd.DataFrame]:
    """Return the Cartesian product of the axes as a batched Scenario and a table of its axes.

    Args:
        x0: initial states, [m, n].
        gains: one Gains or a list of Gains (a swept design axis, index column 'design').
        seeds: seed axis.
        table_axes: axes crossed into the grid that are no leaf themselves (the uncertainty
            scale, from which ``delta_A`` builds the leaf), {name: levels}.
        delta_A: optional function (row of the table) -> dA [n, n] (model uncertainty).
        **axes_in: levels of any Scenario leaf, by leaf name, in leaf units (steps for
            times): ``noise_power``, ``noise_hold_steps``, ``delay_steps``, ``sample_steps``,
            ``v_min``, ``u_max``, ``gain_scale``, ...; the rest stay neutral. A vector axis
            (``state_disturbance_direction`` [n], ``noise_weights`` [outputs]) takes one vector
            or a list of them.
    Returns:
        (Scenario with leading axis m * |seeds| * ..., DataFrame with one row per trajectory;
        a vector axis is its columns ``<name>_1 ..``).
    """
    designs = [gains] if isinstance(gains, Gains) else list(gains)
    if not designs or not all(isinstance(g, Gains) for g in designs):
        raise InvalidParameterError(
            "gains must be a Gains (make_gains) or a non-empty list of them"
        )
    x0 = as_real_array("x0", x0)
    if x0.ndim != 2 or x0.shape[0] < 1 or x0.shape[1] < 2:
        raise InvalidParameterError(
            f"x0 must be a non-empty list of states [m, n] with n >= 2, got shape {list(x0.shape)}"
        )
    n = x0.shape[1]
    defaults = leaf_defaults(n)
    known = {a.leaf for a in AXES.values()} - {"delta_A"}
    unknown = sorted(set(axes_in) - known)
    if unknown:
        raise InvalidParameterError(
            f"unknown grid axes {unknown}; known: {', '.join(sorted(known))}"
        )
    axes = {"design": list(range(len(designs))), "x0_index": list(range(x0.shape[0]))}
    axes["seed"] = _levels("seeds", list(seeds) if not np.isscalar(seeds) else seeds, True)
    for leaf, levels in axes_in.items():
        spec = AXES_BY_LEAF[leaf]
        if spec.is_vector:
            axes[leaf] = _vector_levels(leaf, levels)
            if spec.shape == "state" and len(axes[leaf][0]) != n:
                raise InvalidParameterError(
                    f"{leaf} needs n = {n} entries per level, got {len(axes[leaf][0])}"
                )
        else:
            axes[leaf] = _levels(leaf, levels, spec.leaf_dtype() == "int32")
    for name, levels in (table_axes or {}).items():
        axes[name] = _levels(name, levels, False)
    size = math.prod(len(v) for v in axes.values())
    if size > MAX_GRID_SIZE:
        counts = " x ".join(f"{len(v)} {k}" for k, v in axes.items() if len(v) > 1)
        raise InvalidParameterError(
            f"the grid has {counts} = {size:,} combinations, more than MAX_GRID_SIZE = "
            f"{MAX_GRID_SIZE:,} (its table alone would take about {size * 600 / 1e9:.1f} GB); "
            "use fewer levels, or build and simulate the grid in parts"
        )
    rows = list(itertools.product(*axes.values()))
    table = pd.DataFrame(rows, columns=list(axes))
    d_idx = table["design"].to_numpy()
    stacked = jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *designs)
    designs_of_rows = jax.tree_util.tree_map(lambda a: a[d_idx], stacked)
    if "gain_scale" in axes_in:
        designs_of_rows = designs_of_rows._replace(
            gain_scale=designs_of_rows.gain_scale * jnp.asarray(table["gain_scale"].to_numpy())
        )
    m = len(table)
    params = {}
    vectors = [leaf for leaf in axes_in if AXES_BY_LEAF[leaf].is_vector]
    for leaf, value in defaults.items():
        if leaf in vectors:
            params[leaf] = as_leaf(leaf, np.array(table[leaf].tolist(), dtype=np.float64))
        elif leaf in axes_in:
            params[leaf] = as_leaf(leaf, table[leaf].to_numpy())
        else:
            arr = np.asarray(value)
            params[leaf] = as_leaf(leaf, np.broadcast_to(arr, (m, *arr.shape)))
    if delta_A is not None:
        dA = as_real_array("delta_A", [delta_A(row) for row in table.itertuples(index=False)])
        if dA.shape != (m, n, n):
            raise InvalidParameterError(
                f"delta_A(row) must return an [n, n] = [{n}, {n}] matrix, got {list(dA.shape[1:])}"
            )
        params["delta_A"] = as_leaf("delta_A", dA)
    scen = Scenario(
        x0=jnp.asarray(x0[table["x0_index"].to_numpy()], dtype=jnp.result_type(float)),
        seed=jnp.asarray(table["seed"].to_numpy(), dtype=jnp.int32),
        gains=designs_of_rows,
        params=params,
    )
    for i in range(n):
        table[f"x0_{i + 1}"] = x0[table["x0_index"].to_numpy(), i]
    for leaf in vectors:
        spec, values = AXES_BY_LEAF[leaf], np.asarray(params[leaf])
        for i, col in enumerate(spec.components(values.shape[1])):
            table[col] = values[:, i]
        del table[leaf]
    return scen, table


__all__ = [
    "MAX_GRID_SIZE",
    "batch_size",
    "chunk_of",
    "compiled_programs",
    "device_chunk",
    "grid",
    "metrics_frame",
    "simulate",
]
