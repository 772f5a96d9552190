"""The plan of a sweep: static combinations, their grids and chunks, before anything runs.

``plan(cfg)`` expands a validated config: every static combination (controller x V-solver
variant x sampling mode x integrator; a solver variant is an ``exact`` entry or one
``steps_per_update`` of a ``paper`` entry) becomes one RolloutConfig, i.e. one compiled
program. The linear controller ignores the V solver, so it runs once per sampling mode and
integrator with solver ``none``. The dynamic axes (``hyperjax.engine.axes``: x0, seeds, and every
grid axis of the config) are crossed into one grid per combination; axes that apply to some
solvers only (Vmin: the paper solver) get one level and NaN in the table elsewhere. The static
switches are the same for every combination: the delay line is as long as the largest delay,
noise is generated iff some noise power is > 0, and each optional channel is on iff one of its
axes has a level away from neutral (``SweepConfig.channels``).

Executors and the sweep run chunks of the plan with ``run_chunk``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.solvers import ExactSolver, VSolver, make_solver
from hyperjax.engine.axes import AXES, axis_column_names
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.metrics import metrics_frame
from hyperjax.engine.rollout import RolloutConfig, Scenario
from hyperjax.errors import InvalidParameterError
from hyperjax.studies.config import SweepConfig, config_hash
from hyperjax.studies.designs import design_of, gains_digest

# The linear controller ignores V; any solver serves it (it is never called for V).
_LINEAR_SOLVER = ExactSolver()


@dataclass(frozen=True)
class Combo:
    """One static combination: a compiled program and the grid it runs.

    Attributes:
        index: position in the plan (chunk files are named after it).
        controller: family name.
        solver: 'exact', 'paper' or 'none' (the linear controller).
        solver_spec: index into config.solvers (None for 'none').
        iterations: exact-solver bisection steps (else None).
        steps_per_update: paper-solver STEPs per update (else None).
        sampling, integrator: static modes.
        rollout: the static RolloutConfig.
        observer: the observer level's label (None when the config has no observer axis: its
            tables then have no observer column).
        integral: integral action on (``simulation.integral``).
    """

    index: int
    controller: str
    solver: str
    solver_spec: int | None
    iterations: int | None
    steps_per_update: int | None
    sampling: str
    integrator: str
    rollout: RolloutConfig
    observer: str | None = None
    integral: bool = False

    @property
    def label(self) -> str:
        """Short name, e.g. 'hyperexponential / paper (1 STEP) / lyapunov / euler'."""
        return (
            f"{self.controller} / {solver_label(self.solver, self.steps_per_update)} / "
            f"{self.sampling} / {self.integrator}" + (" / PI" if self.integral else "")
        )


def solver_label(solver: str, steps_per_update=None) -> str:
    """Return 'exact', 'paper (N STEPs)' or 'none'."""
    if solver == "paper" and steps_per_update is not None and not pd.isna(steps_per_update):
        k = int(steps_per_update)
        return f"paper ({k} STEP{'s' * (k != 1)})"
    return solver


@dataclass
class Plan:
    """Everything a sweep computes, before anything runs.

    Attributes:
        config: the validated config.
        designs: (label, Design) per level of the design axis, in config order.
        gains: Gains of each design, in the same order.
        combos: static combinations, in output order.
        tables: per combo, its grid as a table (one row per trajectory, physical units).
        scenarios: per combo, the batched Scenario of its grid.
        chunk_size: trajectories per chunk.
        hash: config hash written into every chunk file.
    """

    config: SweepConfig
    designs: list[tuple[str, object]]
    gains: list[Gains]
    combos: list[Combo]
    tables: list[pd.DataFrame]
    scenarios: list[Scenario]
    chunk_size: int
    hash: str
    chunks: list[tuple[int, int, int, int]] = field(default_factory=list)

    @property
    def trajectories(self) -> int:
        return sum(len(t) for t in self.tables)

    @property
    def design_digest(self) -> str:
        """Digest of the gains the chunks are computed with (every chunk file names it, so a
        resumed run never reuses a chunk of other gains)."""

        pairs = zip(self.designs, self.gains, strict=True)
        return gains_digest([(label, g.P, g.K, g.mu, g.nu) for (label, _), g in pairs])

    @property
    def design_objects(self) -> list:
        """The Designs alone (what a worker needs to rebuild this plan)."""
        return [d for _, d in self.designs]


def build_designs(cfg: SweepConfig) -> list[tuple[str, object]]:
    """Return (label, Design) per level of the design axis; errors become ConfigError."""
    blocks, plant = cfg.plant.blocks, cfg.plant.linear_plant()
    return [
        (c.label, design_of(c.section, cfg.plant.n, c.mu, blocks, plant=plant, entry=c.index))
        for c in cfg.designs()
    ]


def _cast(tree, dtype):
    """Cast every floating leaf of a pytree to ``dtype``."""
    return jax.tree_util.tree_map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


class _Variant(NamedTuple):
    """One V-solver variant of a controller (a static choice)."""

    solver: str  # 'exact' | 'paper' | 'none'
    spec: int | None  # index into config.solvers
    iterations: int | None
    steps_per_update: int | None
    v_solver: VSolver


def _variants(cfg: SweepConfig, controller: str) -> list[_Variant]:
    """Return the solver variants of a controller: one per exact entry and paper STEP count."""
    if controller == "linear":
        return [_Variant("none", None, None, None, _LINEAR_SOLVER)]
    out = []
    for i, spec in enumerate(cfg.solvers):
        if spec.kind == "exact":
            solver = make_solver("exact", iterations=spec.iterations, method=spec.method)
            out.append(_Variant("exact", i, spec.iterations, None, solver))
        else:
            for k in spec.steps_per_update:
                solver = make_solver("paper", steps_per_update=k, recursion=spec.recursion)
                out.append(_Variant("paper", i, None, k, solver))
    return out


def applies(axis: str, solver: str) -> bool:
    """Whether a grid axis applies to a solver kind (Vmin: the paper solver only)."""
    kinds = AXES[axis].solvers
    return kinds is None or solver in kinds


def _grid(cfg: SweepConfig, gains: list[Gains], labels: list[str], solver: str):
    """Return (Scenario, axis table) of the dynamic grid for one solver kind.

    The design axis (one Gains per label) is the outermost dynamic axis: every design runs in
    the same compiled program.

    Every axis of the config is crossed in; an axis that does not apply to this solver kind
    (Vmin outside the paper solver) is held at one level and written as NaN.
    """
    dt, n = cfg.simulation.dt, cfg.plant.n
    levels = {}
    for name in cfg.given_axes:
        spec = AXES[name]
        values = cfg.levels(name) if applies(name, solver) else [spec.neutral_seconds(dt)]
        levels[name] = values
    lengths = {a: len(v[0]) for a, v in levels.items() if AXES[a].is_vector}
    # leaves (steps for times) keyed by leaf name; the table maps them back to the config's
    # own values in seconds (no rounding noise in the CSV)
    leaf_levels = {
        AXES[a].leaf: [AXES[a].leaf_value(v, dt) for v in vals]
        for a, vals in levels.items()
        if AXES[a].leaf != "delta_A"
    }
    extra = (
        {"uncertainty_scale": levels["uncertainty_scale"]} if "uncertainty_scale" in levels else {}
    )
    model = cfg.uncertainty()
    scen, axes = grid(
        x0=cfg.grid.x0,
        gains=list(gains),
        seeds=cfg.grid.seeds,
        table_axes=extra,
        delta_A=(lambda row: model.sample(n, row.uncertainty_scale, row.seed)) if extra else None,
        **leaf_levels,
    )
    table = {}
    for name in levels:
        spec = AXES[name]
        if spec.is_vector:  # its components, as the grid wrote them
            table.update({c: axes[c] for c in spec.components(lengths[name])})
            continue
        col = axes[spec.leaf] if spec.leaf in axes else axes[name]
        if not applies(name, solver):
            table[name] = np.nan
        elif spec.time:
            table[name] = col.map({spec.leaf_value(v, dt): v for v in levels[name]})
        else:
            table[name] = col
        if spec.steps_column:
            table[spec.steps_column] = col
    d_index = axes["design"].to_numpy()
    table = pd.DataFrame(
        {
            "design": np.asarray(labels, dtype=object)[d_index],
            "mu": np.asarray([float(g.mu) for g in gains])[d_index],
            **{c: table[c] for c in axis_column_names(levels, lengths)},
            "x0_index": axes["x0_index"],
            **{f"x0_{i + 1}": axes[f"x0_{i + 1}"] for i in range(n)},
            "seed": axes["seed"],
        }
    )
    if cfg.simulation.precision == "float32":
        scen = _cast(scen, jnp.float32)
    return scen, table


def _table(combo: Combo, axes: pd.DataFrame, integral_column: bool = False) -> pd.DataFrame:
    """Prefix a grid's axis table with the combination's static settings.

    ``integral_column``: write the integral switch (only studies that set it have the column).
    """
    m = len(axes)

    def ints(v):
        return pd.array([v] * m, dtype="Int64")

    static = pd.DataFrame(
        {
            "controller": [combo.controller] * m,
            "solver_spec": ints(combo.solver_spec),
            "solver": [combo.solver] * m,
            "iterations": ints(combo.iterations),
            "steps_per_update": ints(combo.steps_per_update),
            "sampling": [combo.sampling] * m,
            "integrator": [combo.integrator] * m,
            **({} if combo.observer is None else {"observer": [combo.observer] * m}),
            **({"integral": [combo.integral] * m} if integral_column else {}),
        }
    )
    return pd.concat([static, axes], axis=1)


def plan(cfg: SweepConfig, design=None) -> Plan:
    """Expand a config into static combinations, grids and chunks (nothing is simulated).

    Args:
        cfg: validated config.
        design: a Design, or a list of Designs (one per level of the config's design axis),
            to use instead of building ``cfg.design`` (tests, notebooks, workers).
    Returns:
        Plan.

    Example:
        >>> p = plan(load_config("configs/default.yaml"))                    # doctest: +SKIP
        >>> len(p.combos), p.trajectories                                   # doctest: +SKIP
    """
    choices = cfg.designs()
    if design is None:
        designs = build_designs(cfg)
    else:
        given = list(design) if isinstance(design, list | tuple) else [design]
        if len(given) == len(choices):
            designs = [(c.label, d) for c, d in zip(choices, given, strict=True)]
        elif len(given) == 1:
            designs = [(getattr(given[0], "name", "given"), given[0])]
            choices = choices[:1]
        else:
            raise InvalidParameterError(
                f"plan: {len(given)} designs given for a config with {len(choices)} design levels"
            )
    gains = []
    for c, (_, d) in zip(choices, designs, strict=True):
        nu = c.section.nu if c.section.nu is not None else (d.nu or 1.0)
        gains.append(make_gains(d.P, d.K, d.mu, nu=nu))
    combos, tables, scenarios = [], [], []
    grids: dict[str, tuple] = {}  # one grid per solver kind (axes that apply differ)
    statics = list(
        itertools.product(
            cfg.simulation.sampling, cfg.simulation.integrator, cfg.simulation.integral
        )
    )
    integral_column = cfg.simulation.integral != [False]
    # the observer axis: one estimator (and its plant, with C for an observer) per level
    observers = [(o.label, o.estimator(cfg.plant_for(o)), cfg.plant_for(o)) for o in cfg.observers]
    levels = itertools.product(
        ((c, v) for c in cfg.controllers for v in _variants(cfg, c)), statics, observers
    )
    for (controller, var), (sampling, integrator, integral), (observer, estimator, plant) in levels:
        rollout = RolloutConfig(
            n=cfg.plant.n,
            controller=controller,
            solver=var.v_solver,
            dt=cfg.simulation.dt,
            steps=cfg.steps,
            integrator=integrator,
            sampling=sampling,
            max_delay_steps=cfg.max_delay_steps,
            noise=cfg.has_noise,
            eps=tuple(cfg.metrics.eps),
            tail_steps=cfg.tail_steps,
            divergence_bound=cfg.metrics.divergence_bound,
            channels=cfg.channels,
            plant=plant,
            canonical=cfg.plant.canonical(),
            estimator=estimator,
            integral=integral,
            metrics=tuple(cfg.metrics.optional),
        )
        combo = Combo(
            len(combos),
            controller,
            var.solver,
            var.spec,
            var.iterations,
            var.steps_per_update,
            sampling,
            integrator,
            rollout,
            observer=observer if cfg.observes else None,
            integral=integral,
        )
        if var.solver not in grids:
            grids[var.solver] = _grid(cfg, gains, [lab for lab, _ in designs], var.solver)
        scen, axes = grids[var.solver]
        combos.append(combo)
        tables.append(_table(combo, axes, integral_column))
        scenarios.append(scen)
    chunks = []
    for c, table in enumerate(tables):
        size = min(cfg.outputs.chunk_size, len(table))
        for k, start in enumerate(range(0, len(table), size)):
            chunks.append((c, k, start, min(start + size, len(table))))
    return Plan(
        cfg,
        designs,
        gains,
        combos,
        tables,
        scenarios,
        cfg.outputs.chunk_size,
        config_hash(cfg),
        chunks,
    )


def run_chunk(p: Plan, c: int, start: int, stop: int) -> pd.DataFrame:
    """Simulate rows [start, stop) of combination c; return their table rows with metrics."""
    combo, scen = p.combos[c], p.scenarios[c]
    size = min(p.chunk_size, len(p.tables[c]))
    idx = np.arange(start, start + size)
    idx[idx >= stop] = start  # pad the last chunk so that its shape (and program) is shared
    part = jax.tree_util.tree_map(lambda a: a[idx], scen)
    metrics, _ = simulate(combo.rollout, part)
    frame = metrics_frame(metrics, combo.rollout.eps).iloc[: stop - start].reset_index(drop=True)
    rows = p.tables[c].iloc[start:stop].reset_index(drop=True)
    return pd.concat([rows, frame], axis=1)


__all__ = ["Combo", "Plan", "build_designs", "plan", "run_chunk", "solver_label"]
