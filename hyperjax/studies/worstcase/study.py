"""``hyperjax worstcase CONFIG --out DIR``: worst-case search, margins and accuracy exponents.

For each controller and V solver of the config:

1. **search** (``hyperjax.studies.worstcase.search``): for each study (a set of perturbation
spaces: x0 on a
   sphere or ellipsoid, measurement-noise or input-disturbance sequences, the uncertainty box),
   the perturbation that maximises the objective. Exact V: projected gradient ascent with
   restarts, and random search at the same cost in forward rollouts (a gradient evaluation
   counted as its measured cost). Remark 1's solver has no derivative: random search and
   CMA-ES at that same budget, never a gradient. Every number says which search produced it.
2. **margins** (``hyperjax.analysis.margins``): delay, saturation (smallest u_max) and uncertainty
   (largest box scale whose worst case found still converges), by batched bisection.
3. **exponents**: tail max (and, for noise, tail RMS) |x_i| ~ c eps^p_i over noise amplitudes,
   delays and sampling periods (V sampled, or the control held), with bootstrap intervals
   widened to the local slopes, beside the prediction of the regime simulated (white or slow
   noise, delay, held input, floored linear loop), or why none applies.

Writes search.csv, curves.csv, margins.csv, exponents.csv, plots/*.png, report.md and
config.resolved.yaml. Each unit of work (one study x controller x solver, the margins and the
exponents of one controller x solver) is a part file in DIR/parts/ written atomically with the
config's hash. The command line stages the whole output beside DIR and swaps it in at the end
(hyperjax.studies.outputs): a folder holding anything is refused unless --resume (keep the
parts of the same config) or --overwrite (replace it), and an interrupted run leaves DIR as it
was.
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import math
import shutil
import time
from pathlib import Path
from typing import Annotated, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import yaml
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from hyperjax import __version__
from hyperjax.analysis import margins as mg
from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain_matrices, weights
from hyperjax.core.solvers import make_solver
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.engine.simulator import program, shard_batch
from hyperjax.errors import ConfigError, OutputFolderError
from hyperjax.studies.arguments import add_override_argument
from hyperjax.studies.config import (
    KINDS,
    MAX_SEED,
    MAX_STEPS,
    DesignConfig,
    Finite,
    Matrix,
    NonNegative,
    ObserverSection,
    Positive,
    SolverSpec,
    _plain_name,
    divergence_bound_problem,
    is_close_multiple,
    read_config,
    steps_of,
    validate_model,
)
from hyperjax.studies.designs import (
    DESIGNS_FILE,
    design_of,
    designs_text,
    gains_digest,
    reused_designs,
)
from hyperjax.studies.io import to_csv, write_atomic
from hyperjax.studies.outputs import Units, staged_output
from hyperjax.studies.worstcase import search as srch

# near-ties between searches: a value within this relative gap counts as reached
REACH_RTOL = 1e-3


class _Model(BaseModel):
    # strict as the sweep schema: `restarts: true` or `iterations: "20"` is refused, not coerced
    model_config = ConfigDict(extra="forbid", strict=True)


def _positive_pair(v):
    if len(v) != 2 or not v[0] < v[1]:
        raise ValueError(f"give a range [low, high] with low < high, got {v}")
    return v


Range = Annotated[list[NonNegative], AfterValidator(_positive_pair)]


class LoopSection(_Model):
    """loop: the closed loops under study (design, controllers, V solvers, time grid)."""

    design: DesignConfig = Field(default_factory=lambda: DesignConfig(preset="paper", mu=[0.2]))
    controllers: list[Literal["linear", "finite_time", "hyperexponential"]] = Field(
        ["finite_time", "hyperexponential"], min_length=1
    )
    solvers: list[SolverSpec] = Field(
        default_factory=lambda: [SolverSpec(kind="exact")], min_length=1
    )
    v_min: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 1e-6
    dt: Positive = 2e-3
    horizon: Positive = 4.0
    tail_window: Positive = 1.0
    integrator: Literal["euler", "rk4", "exact"] = "rk4"
    x0: Annotated[list[Finite], Field(min_length=2)] = [0.5, 0.0, 0.0]
    divergence_bound: Positive = 1e6
    # integral action (hyperjax.core.integral) in every loop: the worst cases of the PI law
    integral: bool = False
    # what the controller is fed: the state, or an observer of y = C x (C: ``output``); the
    # measurement noise a study searches then lives on y (p components per block)
    observer: ObserverSection = ObserverSection()
    output: Matrix | None = Field(
        None, description="the output matrix C of y = C x (rows of n entries), for an observer"
    )

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        if len(self.design.mu) != 1:
            problems.append(f"design: give one mu, got {self.design.mu}")
        if self.horizon / self.dt > MAX_STEPS:
            problems.append(f"horizon / dt = {self.horizon / self.dt:.3g} steps is too many")
        for name in ("horizon", "tail_window"):
            if not is_close_multiple(getattr(self, name), self.dt):
                problems.append(f"{name} = {getattr(self, name)!r} s is not a multiple of dt")
        if self.tail_window > self.horizon:
            problems.append("tail_window is longer than the horizon")
        for s in self.solvers:
            if s.kind == "paper" and len(s.steps_per_update) != 1:
                problems.append("a paper solver entry takes one steps_per_update here")
        problems += self.observer.output_problems(self.output, len(self.x0), "loop.output")
        if problems:
            raise ValueError("; ".join(problems))
        return self


class X0Space(_Model):
    """x0 on a sphere |x0| = radius, or on the ellipsoid with these semi-axes."""

    radius: Positive | None = None
    semi_axes: Annotated[list[Positive], Field(min_length=2)] | None = None

    @model_validator(mode="after")
    def _one(self):
        if (self.radius is None) == (self.semi_axes is None):
            raise ValueError("give exactly one of 'radius' (sphere) or 'semi_axes' (ellipsoid)")
        return self


class SignalSpace(_Model):
    """A signal piecewise constant on sample_time [s], bounded in L-inf, power or L2."""

    bound: Literal["linf", "power", "l2"]
    level: Positive
    sample_time: Positive


class UncertaintySpace(_Model):
    """dA in the box |dA_ij| <= box_ij (optionally times a scale), input gain in a range
    [lo, hi] (a scale s gives 1 + s (g - 1), g in the range: nominal at s = 0 for any range)."""

    box: Annotated[list[Annotated[list[NonNegative], Field(min_length=1)]], Field(min_length=1)]
    input_gain: Annotated[list[Positive], AfterValidator(_positive_pair)] | None = None


class Study(_Model):
    """One search problem: the spaces searched together."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,40}$")]
    x0: X0Space | None = None
    noise: SignalSpace | None = None
    disturbance: SignalSpace | None = None
    uncertainty: UncertaintySpace | None = None

    @model_validator(mode="after")
    def _some(self):
        if all(getattr(self, k) is None for k in ("x0", "noise", "disturbance", "uncertainty")):
            raise ValueError("a study searches at least one of x0, noise, disturbance, uncertainty")
        if self.noise is not None and self.noise.bound == "l2":
            raise ValueError("noise.bound must be 'linf' or 'power' ('l2' is for disturbances)")
        if self.disturbance is not None and self.disturbance.bound == "power":
            raise ValueError("disturbance.bound must be 'linf' or 'l2'")
        return self


class SearchSection(_Model):
    """search: objective, budget (restarts x iterations) and the studies."""

    objective: Literal[srch.OBJECTIVES] = "soft_tail_max_norm"  # type: ignore[valid-type]
    eps: Positive = 1e-2
    restarts: int = Field(16, ge=1, le=4096)
    iterations: int = Field(20, ge=1, le=10_000)
    learning_rate: Positive = 1.0
    optimizer: Literal["sgd", "adam"] = "sgd"
    seed: int = Field(0, ge=0, le=MAX_SEED)
    gradient_cost: Literal["measured"] | Positive = "measured"
    studies: list[Study] = Field(min_length=1)

    @model_validator(mode="after")
    def _unique(self):
        names = [s.name for s in self.studies]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"study names must be unique, repeated: {dup}")
        return self


class MarginsSection(_Model):
    """margins: convergence threshold and the ranges bisected."""

    threshold: Positive = 1e-2
    delay: Range | None = None
    u_max: Range | None = None
    uncertainty_scale: Range | None = None
    box: (
        Annotated[list[Annotated[list[NonNegative], Field(min_length=1)]], Field(min_length=1)]
        | None
    ) = None
    points: int = Field(7, ge=1, le=64)
    rounds: int = Field(3, ge=1, le=20)
    restarts: int = Field(8, ge=1, le=1024)
    iterations: int = Field(10, ge=1, le=1000)

    @model_validator(mode="after")
    def _box(self):
        if self.uncertainty_scale is not None and self.box is None:
            raise ValueError("uncertainty_scale needs 'box' (the half-widths it scales)")
        if self.u_max is not None and self.u_max[0] <= 0:
            raise ValueError("u_max range must be > 0 (it is bisected in log scale)")
        return self


class WorstNoise(_Model):
    """exponents.worst_noise: the worst L-inf noise found per amplitude (a search per level)."""

    levels: Annotated[list[Positive], Field(min_length=2)]
    sample_time: Positive
    restarts: int = Field(8, ge=1, le=1024)
    iterations: int = Field(10, ge=1, le=1000)


class ExponentsSection(_Model):
    """exponents: levels of each perturbation, seeds for the noise, bootstrap size."""

    noise: Annotated[list[Positive], Field(min_length=2)] | None = None
    noise_sample_time: Positive | None = None
    delay: Annotated[list[Positive], Field(min_length=2)] | None = None
    sampling_period: Annotated[list[Positive], Field(min_length=2)] | None = None
    # lyapunov: only V sampled (axis sampling_period, converges: no prediction); zoh: the
    # control computed and held over h (axis sampling_period_zoh, p_i = r_i / mu)
    sampling_modes: Annotated[list[Literal["lyapunov", "zoh"]], Field(min_length=1)] = ["lyapunov"]
    seeds: int = Field(4, ge=1, le=1000)
    bootstrap: int = Field(1000, ge=10, le=100_000)
    trace_every: int = Field(5, ge=1, description="steps between trace samples (tail max)")
    # the noise, delay and sampling runs may need longer than the search to leave the
    # transient from x0 behind at their smallest levels; default: loop.horizon
    horizon: Positive | None = None
    worst_noise: WorstNoise | None = None


class WorstcaseConfig(_Model):
    """The whole worst-case config (``kind: worstcase``)."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,100}$"), AfterValidator(_plain_name)] = (
        "worstcase"
    )
    description: str = ""
    loop: LoopSection = LoopSection()
    search: SearchSection
    margins: MarginsSection | None = None
    exponents: ExponentsSection | None = None


# ---------------------------------------------------------------- loading


def load_worstcase_config(path: str | Path, overrides=()) -> WorstcaseConfig:
    """Read and validate a worst-case config; ConfigError (exit 2) names the key and line."""
    data, lines = read_config(path, overrides)
    if isinstance(data, dict) and data.get("kind") not in (None, *KINDS):
        raise ConfigError(f"{path}: kind must be 'worstcase', got {data.get('kind')!r}")
    cfg = validate_model(WorstcaseConfig, data, source=str(path), lines=lines, kind="worstcase")
    _cross_check(cfg, str(path), lines)
    return cfg


def _cross_check(cfg: WorstcaseConfig, source: str, lines: dict) -> None:
    """Rules involving several sections: multiples of dt, sizes of x0 and boxes."""
    loop, dt = cfg.loop, cfg.loop.dt
    n = len(loop.x0)
    problems = []

    def add(path, msg):
        line = lines.get(tuple(path))
        where = "--set" if line == -1 else (f"line {line}" if line else "")
        key = ".".join(str(p) for p in path)
        problems.append(f"{source}: {key}{f' ({where})' if where else ''}: {msg}")

    if loop.design.preset == "paper" and n != 3:
        add(("loop", "x0"), f"the paper's design is for n = 3, x0 has {n} entries")
    msg = divergence_bound_problem(loop.divergence_bound, math.hypot(*loop.x0))
    if msg:
        add(("loop", "divergence_bound"), msg)
    for i, st in enumerate(cfg.search.studies):
        for key in ("noise", "disturbance"):
            sig = getattr(st, key)
            if sig is None:
                continue
            path = ("search", "studies", i, key, "sample_time")
            if not is_close_multiple(sig.sample_time, dt):
                add(path, f"{sig.sample_time} s is not a multiple of loop.dt = {dt} s")
            elif not is_close_multiple(loop.horizon, sig.sample_time):
                add(path, f"the horizon {loop.horizon} s is not a multiple of it")
        if st.x0 is not None and st.x0.semi_axes is not None and len(st.x0.semi_axes) != n:
            add(("search", "studies", i, "x0", "semi_axes"), f"needs {n} entries (as loop.x0)")
        if st.uncertainty is not None:
            box = st.uncertainty.box
            if len(box) != n or any(len(r) != n for r in box):
                add(("search", "studies", i, "uncertainty", "box"), f"needs an [{n}, {n}] matrix")
    m = cfg.margins
    if m is not None:
        if m.box is not None and (len(m.box) != n or any(len(r) != n for r in m.box)):
            add(("margins", "box"), f"needs an [{n}, {n}] matrix")
        if m.delay is not None:
            for j, d in enumerate(m.delay):
                if not is_close_multiple(d, dt):
                    add(("margins", "delay", j), f"{d} s is not a multiple of loop.dt = {dt} s")
            if m.delay[1] >= loop.horizon:
                add(("margins", "delay", 1), "the delay range must end before the horizon")
    e = cfg.exponents
    if e is not None:
        horizon = e.horizon or loop.horizon
        if e.horizon is not None:
            if not is_close_multiple(e.horizon, dt):
                add(("exponents", "horizon"), f"{e.horizon} s is not a multiple of loop.dt")
            elif e.horizon < loop.tail_window or e.horizon / dt > MAX_STEPS:
                add(
                    ("exponents", "horizon"),
                    f"{e.horizon} s must be at least loop.tail_window and at most "
                    f"{MAX_STEPS} steps",
                )
        for key in ("delay", "sampling_period"):
            for j, t in enumerate(getattr(e, key) or []):
                if not is_close_multiple(t, dt):
                    add(("exponents", key, j), f"{t} s is not a multiple of loop.dt = {dt} s")
                elif t >= horizon:
                    add(
                        ("exponents", key, j),
                        f"{t} s is not shorter than the exponents' horizon {horizon} s; give "
                        "levels well inside the run (the fit reads the tail window)",
                    )
        if e.noise_sample_time is not None and not is_close_multiple(e.noise_sample_time, dt):
            add(("exponents", "noise_sample_time"), "must be a multiple of loop.dt")
        elif e.noise_sample_time is not None and e.noise_sample_time >= horizon:
            add(
                ("exponents", "noise_sample_time"),
                f"{e.noise_sample_time} s is not shorter than the exponents' horizon {horizon} s",
            )
        tail_steps = steps_of(loop.tail_window, dt)
        if e.trace_every > tail_steps:
            add(
                ("exponents", "trace_every"),
                f"{e.trace_every} steps is more than the tail window's {tail_steps} steps "
                f"(loop.tail_window = {loop.tail_window} s): no trace sample would fall in it; "
                f"give at most {tail_steps}",
            )
        wn = e.worst_noise
        if wn is not None and not (
            is_close_multiple(wn.sample_time, dt)
            and is_close_multiple(loop.horizon, wn.sample_time)
        ):
            add(
                ("exponents", "worst_noise", "sample_time"),
                "must be a multiple of loop.dt and divide the horizon",
            )
    if problems:
        raise ConfigError("invalid worst-case config:\n  " + "\n  ".join(problems))


def resolved_dict(cfg: WorstcaseConfig) -> dict:
    """Return the config with defaults filled, as YAML-ready data (loop.integral only when on,
    so a config written before that key keeps its hash and its parts for --resume)."""
    data = {"kind": "worstcase", **cfg.model_dump(mode="json", exclude_none=True)}
    if not data["loop"].get("integral"):
        data["loop"].pop("integral", None)
    if cfg.loop.observer.kind == "state":  # state feedback: keys of older configs' hashes
        data["loop"].pop("observer", None)
    return data


def config_hash(cfg: WorstcaseConfig, unit: tuple = ()) -> str:
    """Hash of what changes one unit's numbers: the loop section plus the unit's own part.

    unit: ('study', name) for a search (the search settings and that study), ('margins',) or
    ('exponents',); () hashes the whole config. Names and descriptions are left out, so a
    rerun with --resume recomputes only the units whose settings changed.
    """
    data = resolved_dict(cfg)
    data.pop("name", None)
    data.pop("description", None)
    if unit:
        keep = {"loop": data["loop"]}
        if unit[0] == "study":
            search = dict(data["search"])
            studies = search.pop("studies")
            keep["search"] = search
            keep["study"] = next(s for s in studies if s["name"] == unit[1])
        else:
            keep[unit[0]] = data.get(unit[0])
        data = keep
    data["version"] = __version__
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


# ---------------------------------------------------------------- building problems


class _Loop:
    """One controller x solver: its label, RolloutConfig factory and base scenario."""

    def __init__(self, cfg: WorstcaseConfig, controller: str, spec: SolverSpec, design=None):
        loop = cfg.loop
        self.cfg, self.controller, self.spec = cfg, controller, spec
        self.solver_label = (
            "exact" if spec.kind == "exact" else f"paper(steps={spec.steps_per_update[0]})"
        )
        self.solver = (
            make_solver("exact", iterations=spec.iterations, method=spec.method)
            if spec.kind == "exact"
            else make_solver("paper", steps_per_update=spec.steps_per_update[0])
        )
        self.n = len(loop.x0)
        d = design_of(loop.design, self.n) if design is None else design
        self.mu = float(d.mu)
        self.gains = make_gains(d.P, d.K, d.mu, nu=loop.design.nu or d.nu or 1.0)
        self.steps = steps_of(loop.horizon, loop.dt)
        self.tail = steps_of(loop.tail_window, loop.dt)
        # the simulated chain (with C when an observer is fed) and the estimator, built once:
        # an observer's design is an LMI solve, and every program of the loop shares it
        self.plant = loop.observer.observed_chain(self.n, loop.output)
        self.estimator = loop.observer.estimator(self.plant)

    @property
    def key(self) -> str:
        return (
            f"{self.controller}-{self.solver_label}".replace("(", "")
            .replace(")", "")
            .replace("=", "")
        )

    def rollout_config(self, steps: int | None = None, **kw) -> RolloutConfig:
        loop = self.cfg.loop
        return RolloutConfig(
            n=self.n,
            controller=self.controller,
            solver=self.solver,
            dt=loop.dt,
            steps=steps or self.steps,
            integrator=loop.integrator,
            eps=(self.cfg.search.eps,),
            tail_steps=self.tail,
            divergence_bound=loop.divergence_bound,
            integral=loop.integral,
            plant=self.plant,
            estimator=self.estimator,
            **kw,
        )

    def scenario(self, **params):
        return make_scenario(self.cfg.loop.x0, self.gains, v_min=self.cfg.loop.v_min, **params)


def study_problem(loop: _Loop, st: Study, trace_every: int = 0):
    """Return (Problem, base scenario) of one study on one loop."""
    dt = loop.cfg.loop.dt
    spaces, channels, params, noise = [], [], {}, False
    if st.x0 is not None:
        axes = st.x0.semi_axes or [st.x0.radius] * loop.n
        spaces.append(srch.initial_state_space(axes))
    if st.noise is not None:
        hold = steps_of(st.noise.sample_time, dt)
        blocks = loop.steps // hold
        # the noise acts on what is measured: y = C x (p outputs), or the state (p = n)
        spaces.append(srch.noise_space(st.noise.bound, st.noise.level, blocks, loop.plant.p))
        params["noise_hold_steps"] = hold
        noise = True
    if st.disturbance is not None:
        hold = steps_of(st.disturbance.sample_time, dt)
        spaces.append(
            srch.disturbance_space(
                st.disturbance.bound, st.disturbance.level, loop.steps // hold, hold * dt
            )
        )
        params["input_disturbance_noise_hold_steps"] = hold
        channels.append("input_disturbance")
    if st.uncertainty is not None:
        gain = st.uncertainty.input_gain
        spaces.append(srch.uncertainty_space(st.uncertainty.box, gain))
        channels.append("uncertainty")
    rc = loop.rollout_config(noise=noise, channels=tuple(channels), trace_every=trace_every)
    problem = srch.Problem(rc, tuple(spaces), loop.cfg.search.objective)
    return problem, srch.base_scenario(loop.scenario(**params), problem)


# ---------------------------------------------------------------- parts (resumable units)


PARTS = Units("parts", "*.json")  # the resumable units, for the output guard


class _Parts:
    """Part files DIR/parts/<key>.json: written atomically, each with its unit's hash."""

    def __init__(self, out: Path, resume: bool, overwrite: bool):
        self.dir = out / "parts"
        existing = sorted(self.dir.glob("*.json")) if self.dir.exists() else []
        if existing and not (resume or overwrite):
            raise OutputFolderError(
                f"{out}: holds {len(existing)} part files of an earlier run; add --resume to "
                "keep those of the same config, or --overwrite to discard them"
            )
        if overwrite and self.dir.exists():
            shutil.rmtree(self.dir)
        self.dir.mkdir(parents=True, exist_ok=True)

    def get(self, key: str, digest: str):
        path = self.dir / f"{key}.json"
        if not path.exists():
            return None
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            return None  # a damaged part is recomputed
        if not isinstance(data, dict) or "payload" not in data:
            return None  # valid JSON but not a part (e.g. [])
        return data["payload"] if data.get("hash") == digest else None

    def put(self, key: str, digest: str, payload) -> None:
        text = json.dumps({"hash": digest, "payload": payload}, allow_nan=True)
        write_atomic(self.dir / f"{key}.json", text)


def _to_list(u: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in u.items()}


def _curve(res: srch.SearchResult, points: int = 200) -> list[list[float]]:
    """[[cost, best so far], ...] at most ``points`` rows (every change kept where it fits)."""
    best = res.best_so_far()
    idx = np.unique(np.linspace(0, len(best) - 1, min(points, len(best))).astype(int))
    return [[float(res.costs[i]), float(best[i])] for i in idx]


def _summary(res: srch.SearchResult) -> dict:
    rb = res.restart_best[np.isfinite(res.restart_best)] if res.restart_best.size else []
    return {
        "worst_value": res.best_value,
        "budget_rollouts": float(res.costs[-1]),
        "rollouts_to_worst": res.cost_to_reach(res.best_value, REACH_RTOL),
        "restart_median": float(np.median(rb)) if len(rb) else math.nan,
        "restart_min": float(np.min(rb)) if len(rb) else math.nan,
        "restart_max": float(np.max(res.restart_best)) if res.restart_best.size else math.nan,
        "restarts": int(res.restart_best.size),
    }


def _trajectories(loop: _Loop, st: Study, points: dict):
    """Return ({'t', label: |x(t)|} decimated, Metrics [len(points)]) of points {label: u}."""
    every = max(1, loop.steps // 400)
    problem, base = study_problem(loop, st, trace_every=every)
    labels = list(points)
    u = {k: jnp.stack([jnp.asarray(points[lab][k]) for lab in labels]) for k in points[labels[0]]}
    sc = jax.vmap(lambda uu: problem.scenario(base, uu))(u)
    metrics, trace = program(problem.config)(shard_batch(sc))
    t = np.asarray(trace.t[0])
    norm = np.linalg.norm(np.asarray(trace.x), axis=-1)
    curves = {"t": t.tolist(), **{lab: norm[i].tolist() for i, lab in enumerate(labels)}}
    return curves, metrics


def run_study(loop: _Loop, st: Study, budgets: dict, log=print) -> dict:
    """Search one study on one loop; return the part payload (rows, curves, trajectories)."""
    s = loop.cfg.search
    problem, base = study_problem(loop, st)
    rows, curves, best_points = [], {}, {}
    t0 = time.perf_counter()
    if problem.differentiable:
        if s.gradient_cost == "measured":
            ratio, _, _ = srch.measure_gradient_cost(problem, base, s.restarts)
        else:
            ratio = float(s.gradient_cost)
        cost = float(math.ceil(ratio))  # rounded up: random search gets at least equal cost
        grad = srch.gradient_search(
            problem,
            base,
            restarts=s.restarts,
            iterations=s.iterations,
            learning_rate=s.learning_rate,
            optimizer=s.optimizer,
            seed=s.seed,
            gradient_cost=cost,
        )
        budget = int(grad.costs[-1])
        budgets[(st.name, loop.controller)] = (budget, ratio)
        rnd = srch.random_search(problem, base, budget=budget, batch=s.restarts, seed=s.seed)
        results = [grad, rnd]
    else:
        budget, ratio = budgets.get(
            (st.name, loop.controller), (s.restarts * (s.iterations + 1), math.nan)
        )
        rnd = srch.random_search(problem, base, budget=budget, batch=s.restarts, seed=s.seed)
        cma = srch.cma_search(problem, base, budget=budget, batch=s.restarts, seed=s.seed)
        results = [rnd, cma]
    for res in results:
        row = {
            "study": st.name,
            "controller": loop.controller,
            "solver": loop.solver_label,
            "search": res.method,
            "gradient_cost": ratio if res.method == "gradient" else math.nan,
            **_summary(res),
        }
        others = [r for r in results if r is not res]
        row["rollouts_to_other_worst"] = res.cost_to_reach(others[0].best_value, REACH_RTOL)
        rows.append(row)
        curves[res.method] = _curve(res)
        best_points[res.method] = _to_list(res.best_u)
    # the worst case found by each search and a typical point (the first random draw)
    first = srch.restart_points(problem, s.seed, 1)
    typical = _to_list(jax.tree_util.tree_map(lambda a: a[0], first))
    pts = {**best_points, "typical": typical}
    traj, hard = _trajectories(loop, st, pts)
    typical_value = float(
        srch.objective_value(problem, jax.tree_util.tree_map(lambda a: a[-1], hard))
    )
    for row in rows:
        i = list(pts).index(row["search"])
        row["tail_max_norm_at_worst"] = float(hard.tail_max_norm[i])
        row["diverged_at_worst"] = bool(hard.diverged[i])
        row["typical_value"] = typical_value
    log(
        f"  {st.name} / {loop.controller} / {loop.solver_label}: "
        + ", ".join(f"{r['search']} {r['worst_value']:.4g}" for r in rows)
        + f" (budget {budget} rollouts, {time.perf_counter() - t0:.1f} s)"
    )
    return {"rows": rows, "curves": curves, "trajectories": traj}


# ---------------------------------------------------------------- margins and exponents


def _robust_config(
    loop: _Loop, max_delay: int, trace_every: int = 0, steps: int | None = None
) -> RolloutConfig:
    """One program for margins and exponents: delay line, saturation, noise (leaves neutral)."""
    return loop.rollout_config(
        steps=steps,
        noise=True,
        max_delay_steps=max_delay,
        channels=("saturation",),
        trace_every=trace_every,
    )


def _batch(loop: _Loop, rows: list[dict]):
    scs = [loop.scenario(**r) for r in rows]
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scs)


def _simulate(config: RolloutConfig, scenarios):
    return program(config)(shard_batch(scenarios))


def _max_delay_steps(cfg: WorstcaseConfig) -> int:
    dt = cfg.loop.dt
    ends = [0.0]
    if cfg.margins is not None and cfg.margins.delay is not None:
        ends.append(cfg.margins.delay[1])
    if cfg.exponents is not None and cfg.exponents.delay is not None:
        ends.append(max(cfg.exponents.delay))
    return steps_of(max(ends), dt)


def _pad(rows: list[dict], size: int) -> list[dict]:
    # a fixed batch size: every call reuses one compiled program
    return rows + [rows[-1]] * (size - len(rows))


def run_margins(loop: _Loop, log=print) -> dict:
    """Delay, saturation and uncertainty margins of one loop by batched bisection."""
    cfg, m = loop.cfg, loop.cfg.margins
    dt = cfg.loop.dt
    rc = _robust_config(loop, _max_delay_steps(cfg))
    size = max(m.points, 2)

    def converges(rows):
        out = []
        for i in range(0, len(rows), size):
            chunk = rows[i : i + size]
            metrics, _ = _simulate(rc, _batch(loop, _pad(chunk, size)))
            ok = (np.asarray(metrics.tail_max_norm) <= m.threshold) & ~np.asarray(metrics.diverged)
            out.extend(ok[: len(chunk)])
        return np.asarray(out)

    rows = []
    t0 = time.perf_counter()
    if m.delay is not None:
        lo, hi = (steps_of(v, dt) for v in m.delay)
        b = mg.bisect(
            lambda lv: converges([{"delay_steps": int(v)} for v in lv]),
            lo,
            hi,
            points=m.points,
            rounds=m.rounds + 3,
            integer=True,
        )
        rows.append(
            {
                **_margin_row(loop, "delay", "s", b, dt, "rollouts at each delay"),
                **_delay_meaning(loop),
            }
        )
    if m.u_max is not None:
        b = mg.bisect(
            lambda lv: converges([{"u_max": float(v)} for v in lv]),
            m.u_max[1],
            m.u_max[0],
            points=m.points,
            rounds=m.rounds,
            log=True,
        )
        rows.append(
            {
                **_margin_row(loop, "saturation u_max", "", b, 1.0, "rollouts at each u_max"),
                **_THRESHOLD_TEST,
            }
        )
    if m.uncertainty_scale is not None:
        rows.append({**_uncertainty_margin(loop, log), **_THRESHOLD_TEST})
    log(f"  margins / {loop.controller} / {loop.solver_label} ({time.perf_counter() - t0:.1f} s)")
    return {"rows": rows}


# what a saturation or uncertainty margin measures: the convergence test itself, its cause
# (loss of stability, a limit cycle above the threshold, a slower transient) not classified
_THRESHOLD_TEST = {
    "kind": "threshold test",
    "level_at_threshold": math.nan,
    "floor_level": math.nan,
    "linear_check_s": math.nan,
}


def _delay_meaning(loop) -> dict:
    """What the delay margin of this loop is, and the closed-form check where it applies.

    With exact V the loop is homogeneous: a delay never destabilises it, the residual set
    grows like tau^(r_i / mu) and the margin is the delay at which it reaches the threshold
    (an amplitude-threshold margin). With Remark 1's floor, once the gain level l the loop
    needs at the threshold amplitude (along x0) exceeds the floor's l_f, the loop there is the
    linear one u = l_f^(mu-1) K D(l_f) x, the time-scaled nominal loop (D(l) A = l^mu A D(l)):
    it loses stability at tau = phi / (w_c l_f^mu), phi and w_c the nominal loop's phase
    margin and crossover (MATH.md point 10), a stability margin.
    """
    cfg = loop.cfg
    P, K = np.asarray(loop.gains.P), np.asarray(loop.gains.K)
    x0 = np.asarray(cfg.loop.x0, dtype=float)
    at = mg.level_at(P, weights(loop.n, loop.mu), cfg.margins.threshold * x0 / np.linalg.norm(x0))
    if loop.spec.kind == "exact" or loop.controller == "linear":
        return {
            "kind": "amplitude threshold",
            "level_at_threshold": at,
            "floor_level": math.nan,
            "linear_check_s": math.nan,
        }
    floor = mg.floor_level(loop.controller, cfg.loop.v_min)
    if at <= floor:  # the floor is not reached above the threshold
        return {
            "kind": "amplitude threshold",
            "level_at_threshold": at,
            "floor_level": floor,
            "linear_check_s": math.nan,
        }
    A, B = chain_matrices(loop.n)
    nominal = mg.linear_delay_margin(A, B, K)
    return {
        "kind": "stability (floored linear loop)",
        "level_at_threshold": at,
        "floor_level": floor,
        "linear_check_s": nominal.tau / floor**loop.mu,
    }


def _margin_row(loop, kind, unit, b: mg.Bracket, scale, how) -> dict:
    return {
        "controller": loop.controller,
        "solver": loop.solver_label,
        "margin": kind,
        "unit": unit,
        "value": b.margin * scale,
        "bracket_low": min(b.good, b.bad) * scale,
        "bracket_high": max(b.good, b.bad) * scale,
        "status": b.status,
        "rollouts": b.evaluations,
        "search": how,
    }


def _uncertainty_margin(loop: _Loop, log=print) -> dict:
    """Largest box scale whose worst case found (a search per level) still converges."""
    cfg, m = loop.cfg, loop.cfg.margins
    st = Study(name="uncertainty_margin", uncertainty=UncertaintySpace(box=m.box))
    problem, base = study_problem(loop, st)
    # the convergence test is on the hard tail max: search the soft one, judge by the hard one
    ev = srch.evaluators(problem)
    used = [0]

    def worst_converges(level: float) -> bool:
        b = base._replace(
            params={**base.params, srch.UNCERTAINTY_SCALE: jnp.asarray(level, base.x0.dtype)}
        )
        res = _worst_of(problem, b, m.restarts, m.iterations, cfg.search.seed)
        used[0] += int(res.values.size)
        u = {k: jnp.asarray(v)[None] for k, v in res.best_u.items()}
        hard = ev.metrics(b, jax.tree_util.tree_map(lambda a: jnp.repeat(a, m.restarts, 0), u))
        return bool(hard.tail_max_norm[0] <= m.threshold and not hard.diverged[0])

    lo, hi = m.uncertainty_scale
    b = mg.bisect(
        lambda lv: np.array([worst_converges(float(v)) for v in lv]),
        lo,
        hi,
        points=min(m.points, 3),
        rounds=m.rounds,
    )
    how = "gradient search per level" if problem.differentiable else "random search per level"
    row = _margin_row(loop, "uncertainty box scale", "", b, 1.0, how)
    row["rollouts"] = used[0]
    return row


def _worst_of(problem, base, restarts: int, iterations: int, seed: int):
    """The worst case of one search: gradient ascent, or (no gradient: Remark 1's solver)
    random search at the cost of restarts x (iterations + 1) forward rollouts."""
    if problem.differentiable:
        return srch.gradient_search(
            problem, base, restarts=restarts, iterations=iterations, seed=seed
        )
    return srch.random_search(
        problem, base, budget=restarts * (iterations + 1), batch=restarts, seed=seed
    )


def convergence_threshold(cfg: WorstcaseConfig) -> float:
    """The tail max |x| below which a loop counts as converged (margins.threshold)."""
    return cfg.margins.threshold if cfg.margins is not None else MarginsSection().threshold


def unperturbed_warnings(loop: _Loop) -> list[str]:
    """Say when the loop without any perturbation misses the convergence threshold.

    Then every margin is NaN (no level converges) and the exponents and worst cases measure
    the transient, not the perturbation: the run is not to be trusted.
    """
    cfg = loop.cfg
    threshold = convergence_threshold(cfg)
    rc = _robust_config(loop, _max_delay_steps(cfg))
    metrics, _ = _simulate(rc, _batch(loop, [{}]))
    tail = float(np.asarray(metrics.tail_max_norm)[0])
    if np.asarray(metrics.diverged)[0] or not tail <= threshold:
        return [
            f"{loop.controller} / {loop.solver_label}: the unperturbed loop does not reach the "
            f"convergence threshold {threshold:g} (tail max |x| = {tail:.3g} over the last "
            f"{cfg.loop.tail_window:g} s of {cfg.loop.horizon:g} s): margins are NaN and the "
            "worst cases and exponents measure the transient; lengthen loop.horizon or raise "
            "margins.threshold"
        ]
    return []


def level_warnings(cfg: WorstcaseConfig) -> list[str]:
    """Say when a search level is far outside a physically meaningful range (above the
    divergence bound: every trajectory diverges and the search has nothing to compare)."""
    out = []
    bound = cfg.loop.divergence_bound
    for st in cfg.search.studies:
        for key in ("noise", "disturbance"):
            sig = getattr(st, key)
            if sig is not None and sig.level >= bound:
                out.append(
                    f"search.studies.{st.name}.{key}.level = {sig.level:g} is not below "
                    f"loop.divergence_bound = {bound:g}: every trajectory diverges"
                )
    return out


def _tail_stats(cfg: WorstcaseConfig, trace, horizon: float | None = None) -> dict:
    """Per-component tail max and tail RMS of |x_i|, {'max': [b, n], 'rms': [b, n]}, over the
    last loop.tail_window of a run of ``horizon`` [s] (default loop.horizon)."""
    x = np.abs(np.asarray(trace.x))  # [b, m, n]
    t = np.asarray(trace.t)[0]
    tail = x[:, t > (horizon or cfg.loop.horizon) - cfg.loop.tail_window + 1e-12, :]
    return {"max": tail.max(axis=1), "rms": np.sqrt((tail**2).mean(axis=1))}


class _Observed(NamedTuple):
    """One exponent axis as simulated: levels [k] (repeated per seed), tail statistics
    {'max', 'rms'} [k, n], not diverged [k], the noise hold time [s] (None: no noise) and
    the unperturbed loop's tail max [n] in the same runs (None: the exponents' own)."""

    axis: str
    levels: np.ndarray
    stats: dict
    ok: np.ndarray
    hold: float | None = None
    unperturbed: np.ndarray | None = None


def _worst_noise_observed(loop: _Loop) -> _Observed:
    """Search the worst L-inf noise at each amplitude; tail statistics of each worst case."""
    cfg, wn = loop.cfg, loop.cfg.exponents.worst_noise
    st = Study(
        name="worst_noise", noise=SignalSpace(bound="linf", level=1.0, sample_time=wn.sample_time)
    )
    problem, base = study_problem(loop, st)
    traced, _ = study_problem(loop, st, trace_every=cfg.exponents.trace_every)
    best = []
    for eps in wn.levels:
        b = base._replace(
            params={**base.params, srch.SIGNAL_SCALE: jnp.asarray(eps, base.x0.dtype)}
        )
        best.append(_worst_of(problem, b, wn.restarts, wn.iterations, cfg.search.seed).best_u)
    # the last row: the worst case of the last level at scale 0, the unperturbed loop
    best.append(best[-1])
    u = {k: jnp.stack([jnp.asarray(p[k]) for p in best]) for k in best[0]}
    scale = jnp.asarray([*wn.levels, 0.0], base.x0.dtype)
    sc = jax.vmap(
        lambda uu, s: traced.scenario(
            base._replace(params={**base.params, srch.SIGNAL_SCALE: s}), uu
        )
    )(u, scale)
    metrics, trace = program(traced.config)(shard_batch(sc))
    axis = "worst_noise" + ("" if problem.differentiable else " (random search)")
    tail_max = _tail_stats(cfg, trace)["max"]  # the search's objective is a tail max
    ok = ~np.asarray(metrics.diverged)
    return _Observed(
        axis,
        np.asarray(wn.levels),
        {"max": tail_max[:-1]},
        ok[:-1],
        wn.sample_time,
        tail_max[-1],
    )


# the exponent axis of each sampling mode
SAMPLING_AXES = {"lyapunov": "sampling_period", "zoh": "sampling_period_zoh"}


class _Regime(NamedTuple):
    """What applies to one axis of one loop: a label, the prediction's kind
    (mg.predicted_exponents; None: none applies), the fit it is about and why."""

    label: str
    kind: str | None
    fit: str
    why: str


def _ms(v) -> str:
    v = np.atleast_1d(v)
    lo, hi = 1e3 * float(np.min(v)), 1e3 * float(np.max(v))
    return f"{lo:.3g} ms" if math.isclose(lo, hi, rel_tol=1e-3) else f"{lo:.3g}-{hi:.3g} ms"


def _regime(loop: _Loop, obs: _Observed) -> _Regime:
    """Decide which prediction, if any, applies to one simulated axis (MATH.md point 11).

    The loop's time constants are taken at the measured residual of each level (tail max,
    seeds averaged in log): l^mu (A + BK) there, with l the ILF level, capped at Remark 1's
    floor. Sampling V only has no residual set (Corollary 2); a floored loop is linear there.
    """
    cfg, mu = loop.cfg, loop.mu
    if obs.axis == SAMPLING_AXES["lyapunov"]:
        tails = obs.stats["max"][obs.ok]
        return _Regime(
            "not applicable",
            None,
            "",
            "only V is sampled (`lyapunov`: u(V_i, x(t)) with x(t) continuous), and that loop "
            "converges to the origin for any sampling instants (Proposition 1, Corollary 2): "
            "there is no residual set for the period to scale. The tails here "
            f"({tails.min():.2g} to {tails.max():.2g}) are numerical: this program holds the "
            f"input over each step (dt = {cfg.loop.dt:g} s) for its delay line and saturation, "
            "which the frozen segments l_i^mu (A + BK) do not resolve once the level l_i held "
            "over a period is high (MATH.md point 6). r_i / mu is the prediction for a control "
            "held over h (zoh, axis sampling_period_zoh)",
        )
    noise = obs.axis == "noise" or obs.axis.startswith("worst_noise")
    observer = cfg.loop.observer
    linear_loop = loop.controller == "linear" and observer.kind in ("state", "luenberger")
    if observer.kind != "state" and not linear_loop:
        return _Regime(
            "not applicable",
            None,
            "",
            f"output feedback ({observer.label} observer): the homogeneity predictions are "
            "derived for state feedback; the loop with an observer carries the estimation "
            "error's own weights, and no prediction is derived for it",
        )
    if loop.controller == "linear":
        if noise:
            return _Regime("linear", "linear", "tail max vs eps", "a linear loop: p_i = 1")
        return _Regime(
            "not applicable", None, "", "a linear loop converges below its margin: no residual"
        )
    if cfg.loop.integral:
        return _Regime(
            "not applicable",
            None,
            "",
            "integral action: the homogeneity predictions are derived for the proportional "
            "law; the PI loop's augmented state (x, v) carries other weights, and no "
            "prediction is derived for it",
        )
    lv = np.unique(obs.levels[obs.ok])
    if lv.size == 0:
        return _Regime("not applicable", None, "", "every run diverged")
    resid = np.exp(
        np.stack([np.log(obs.stats["max"][(obs.levels == v) & obs.ok]).mean(axis=0) for v in lv])
    )  # [levels, n]
    A, B = chain_matrices(loop.n)
    a_cl = A + B @ np.asarray(loop.gains.K).reshape(1, -1)
    free = mg.loop_times(np.asarray(loop.gains.P), a_cl, weights(loop.n, mu), mu, resid)
    floor = math.inf
    if loop.spec.kind != "exact":
        floor = mg.floor_level(loop.controller, cfg.loop.v_min)
    if np.all(free.level > floor):
        if noise:
            return _Regime(
                "floored: linear",
                "linear",
                "tail max vs eps",
                f"the ILF level at the residuals ({free.level.min():.3g}-"
                f"{free.level.max():.3g}) is above the floor's ({floor:.4g}): the loop there "
                "is the linear loop of the floor, p_i = 1",
            )
        return _Regime(
            "not applicable",
            None,
            "",
            f"the ILF level at the residuals ({free.level.min():.3g}-{free.level.max():.3g}) "
            f"is above the floor's ({floor:.4g}): the loop there is linear and converges "
            "below its margin, no residual set to scale",
        )
    if np.any(free.level > floor):
        floored = ", ".join(f"{v:g}" for v in lv[free.level > floor])
        return _Regime(
            "not applicable",
            None,
            "",
            f"the ILF level at the residuals ({free.level.min():.3g}-{free.level.max():.3g}) "
            f"exceeds the floor's ({floor:.4g}) at the levels {floored} only: the loop is "
            "linear there and homogeneous at the others, neither prediction holds over the "
            "range (the local slopes show each part)",
        )
    solver_note = (
        "" if loop.spec.kind == "exact" else "; Remark 1's one-step bisection is taken to track V"
    )
    if obs.axis == "delay":
        return _Regime(
            "homogeneous",
            "delay",
            "tail max vs tau + dt/2",
            "a delay maps like time under the dilation: p_i = r_i / mu, on the lag tau + dt / 2 "
            "(the applied input is also held over each step)" + solver_note,
        )
    if obs.axis == SAMPLING_AXES["zoh"]:
        return _Regime(
            "homogeneous",
            "held_input",
            "tail max vs h",
            "the control is computed at each sampling instant and held over h (zoh), and h "
            "maps like time under the dilation: p_i = r_i / mu" + solver_note,
        )
    times = f"fastest {_ms(free.fast)}, slowest {_ms(free.slow)}"
    regime = mg.noise_regime(obs.hold, free)
    hold = f"held {_ms(obs.hold)}"
    if obs.axis.startswith("worst_noise"):
        # the class is piecewise constant on a fixed hold: it follows no dilation
        if regime == "indeterminate":
            return _Regime(
                "indeterminate",
                None,
                "",
                f"the searched noise is {hold}, against the loop's time constants at the "
                f"residuals ({times}): neither short enough to hold every signal of the "
                "loop's time scale (Levant's bounded worst case) nor slow; a class on a fixed "
                "hold does not scale with the dilation, so these exponents are not the "
                "homogeneity worst case (and the objective, a tail max of |x|, is set by its "
                "largest component)",
            )
        return _Regime(
            f"{regime} hold",
            "bounded_noise" if regime == "white" else "slow_noise",
            "tail max vs eps",
            f"the searched noise is {hold}, {regime} against the loop's time constants at "
            f"the residuals ({times}): the worst case of this class is bounded by r_i / r_1 "
            "(a search finds a lower bound; the objective, a tail max of |x|, is set by its "
            "largest component)" + solver_note,
        )
    if regime == "white":
        return _Regime(
            "white",
            "white_noise",
            "tail rms vs eps",
            f"the noise is {hold}, below {mg.WHITE_BELOW:g} x the loop's fastest time "
            f"constant at every level ({times}): white, p_i = 2 r_i / (2 r_1 + mu), exact in "
            "law for the tail RMS (the tail max adds a slowly varying window factor)" + solver_note,
        )
    if regime == "slow":
        return _Regime(
            "slow",
            "slow_noise",
            "tail max vs eps",
            f"the noise is {hold}, above {mg.SLOW_ABOVE:g} x the loop's slowest time "
            f"constant at every level ({times}): slow, p_i = r_i / r_1 on the tail max"
            + solver_note,
        )
    return _Regime(
        "indeterminate",
        None,
        "",
        f"the noise is {hold}, against the loop's time constants at the residuals ({times}): "
        f"neither below {mg.WHITE_BELOW:g} x the fastest (white) nor above {mg.SLOW_ABOVE:g} x "
        "the slowest (slow) at every level",
    )


def _fits(obs: _Observed, dt: float) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(fit label, abscissa [k], values [k, n]) of each fit of one axis."""
    var = "tau" if obs.axis == "delay" else "h" if obs.axis in SAMPLING_AXES.values() else "eps"
    fits = [(f"tail {s} vs {var}", obs.levels, v) for s, v in obs.stats.items()]
    if obs.axis == "delay":
        # the applied input is held over each step: a delay tau acts as a lag tau + dt / 2
        fits.append(("tail max vs tau + dt/2", obs.levels + 0.5 * dt, obs.stats["max"]))
    return fits


def _fit_rows(loop: _Loop, obs: _Observed, unperturbed) -> tuple[list[dict], dict]:
    """One row per fit and component, with the prediction where it applies; and the axis's
    regime (for the report)."""
    e, dt = loop.cfg.exponents, loop.cfg.loop.dt
    if obs.unperturbed is not None:
        unperturbed = obs.unperturbed
    reg = _regime(loop, obs)
    predicted = (
        mg.predicted_exponents(reg.kind, loop.n, loop.mu) if reg.kind else np.full(loop.n, np.nan)
    )
    if obs.ok.any():
        smallest = obs.ok & (obs.levels == obs.levels[obs.ok].min())
        tail = np.exp(np.log(obs.stats["max"][smallest]).mean(axis=0))  # [n]
    else:
        tail = np.full(loop.n, np.inf)  # every run diverged: the fits are NaN anyway
    # the fit reads the unperturbed transient (or its numerical floor), not the perturbation
    masked = (tail < mg.ABOVE_UNPERTURBED * np.asarray(unperturbed)) & (reg.kind is not None)
    rows = []
    for label, x, values in _fits(obs, dt):
        for i in range(loop.n):
            fit = mg.fit_power_law(x[obs.ok], values[obs.ok, i], bootstrap=e.bootstrap, seed=i)
            applies = label == reg.fit
            regime = reg.label if applies or reg.kind is None else f"{reg.label} (see {reg.fit})"
            if masked[i]:
                regime, applies = "not applicable (unperturbed tail)", False
            pred = float(predicted[i]) if applies else math.nan
            inside = fit.verdict(pred, mg.SLOPE_SPREAD)
            rows.append(
                {
                    "controller": loop.controller,
                    "solver": loop.solver_label,
                    "axis": obs.axis,
                    "fit": label,
                    "component": f"x{i + 1}",
                    "p": fit.p,
                    "p_low": fit.spread_low,
                    "p_high": fit.spread_high,
                    "local_slopes": " ".join(f"{v:.3g}" for v in fit.local),
                    "log_c": fit.log_c,
                    "points": fit.points,
                    "regime": regime,
                    "predicted": pred,
                    "inside": inside,
                    "levels": ";".join(f"{v:g}" for v in sorted(set(obs.levels))),
                }
            )
    return rows, {
        "controller": loop.controller,
        "solver": loop.solver_label,
        "axis": obs.axis,
        "regime": reg.label,
        "why": reg.why
        + (
            f"; {', '.join(f'x{i + 1}' for i in np.flatnonzero(masked))}: not applicable, the "
            f"tail at the smallest level is within {mg.ABOVE_UNPERTURBED:g}x of the unperturbed "
            "loop's"
            if masked.any()
            else ""
        ),
        "unperturbed": [float(v) for v in unperturbed],
    }


def run_exponents(loop: _Loop, log=print) -> dict:
    """Fit tail max |x_i| ~ c level^p_i over each configured axis, bootstrap intervals widened
    to the local slopes, and the prediction of the regime simulated where one applies."""
    cfg, e = loop.cfg, loop.cfg.exponents
    dt, horizon = cfg.loop.dt, e.horizon or cfg.loop.horizon
    rc = _robust_config(
        loop, _max_delay_steps(cfg), trace_every=e.trace_every, steps=steps_of(horizon, dt)
    )
    rc_zoh = dataclasses.replace(rc, sampling="zoh")
    t0 = time.perf_counter()
    hold = steps_of(e.noise_sample_time or dt, dt)
    axes = [("unperturbed", [({}, 1.0, 0)], None)]
    if e.noise is not None:
        # amplitude eps = the std of each component: power = eps^2 t_c (hyperjax.engine.channels)
        axes.append(
            (
                "noise",
                [
                    ({"noise_power": eps**2 * hold * dt, "noise_hold_steps": hold}, eps, s)
                    for eps in e.noise
                    for s in range(e.seeds)
                ],
                hold * dt,
            )
        )
    # no random input on these axes: one run per level (seeds would repeat it)
    if e.delay is not None:
        axes.append(("delay", [({"delay_steps": steps_of(d, dt)}, d, 0) for d in e.delay], None))
    for mode in e.sampling_modes if e.sampling_period is not None else ():
        axes.append(
            (
                SAMPLING_AXES[mode],
                [({"sample_steps": steps_of(h, dt)}, h, 0) for h in e.sampling_period],
                None,
            )
        )
    size = max(len(lv) for _, lv, _ in axes)
    observed = []
    for axis, levels, noise_hold in axes:
        program_of = rc_zoh if axis == SAMPLING_AXES["zoh"] else rc
        params = [dict(p) for p, _, _ in levels]
        scs = [loop.scenario(seed=s, **p) for p, (_, _, s) in zip(params, levels, strict=True)]
        scs = scs + [scs[-1]] * (size - len(scs))
        batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scs)
        metrics, trace = _simulate(program_of, batch)
        ok = ~np.asarray(metrics.diverged)[: len(levels)]
        lv = np.array([v for _, v, _ in levels])
        stats = {k: v[: len(levels)] for k, v in _tail_stats(cfg, trace, horizon).items()}
        if axis != "noise":
            stats = {"max": stats["max"]}
        # the unperturbed program holds the input over each step: it is the zoh loop at
        # h = dt, not a floor under it
        own = np.zeros(loop.n) if axis == SAMPLING_AXES["zoh"] else None
        observed.append(_Observed(axis, lv, stats, ok, noise_hold, own))
    unperturbed = observed.pop(0).stats["max"][0]
    if e.worst_noise is not None:
        observed.append(_worst_noise_observed(loop))
    rows = []
    for obs in observed:
        fit_rows, regime = _fit_rows(loop, obs, unperturbed)
        rows.extend(fit_rows)
        rows.append(
            {
                "_raw": obs.axis,
                "levels": obs.levels.tolist(),
                "tail_max": obs.stats["max"].tolist(),
                "diverged": (~obs.ok).tolist(),
                "regime": regime,
            }
        )
    log(f"  exponents / {loop.controller} / {loop.solver_label} ({time.perf_counter() - t0:.1f} s)")
    return {"rows": rows}


# ---------------------------------------------------------------- the run


def run_worstcase(
    cfg: WorstcaseConfig,
    out: Path,
    *,
    resume: bool = False,
    overwrite: bool = False,
    log=print,
    overrides: tuple[str, ...] | list[str] = (),
) -> dict[str, pd.DataFrame]:
    """Run every part (resuming those already done), then write the tables, plots and report.

    ``overrides`` (the ``--set`` values the config was loaded with) are listed in report.md.
    """
    parts = _Parts(out, resume, overwrite)
    design, designs_file = _study_design(cfg, parts.dir, resume, log)
    # every part names the gains it was computed with: a resumed run never mixes designs
    gains = "-" + gains_digest([("design", design.P, design.K, design.mu, design.nu or 0.0)])
    loops = [
        _Loop(cfg, c, spec, design)
        for c in cfg.loop.controllers
        for spec in sorted(cfg.loop.solvers, key=lambda s: s.kind != "exact")
    ]
    warnings = [w for loop in loops for w in unperturbed_warnings(loop)]
    warnings += level_warnings(cfg)
    for w in warnings:
        log(f"warning: {w}")
    search_rows, curves, trajectories, margin_rows, exp_rows, raw = [], [], {}, [], [], []
    budgets: dict = {}
    for st in cfg.search.studies:
        for loop in loops:
            key = f"search-{st.name}-{loop.key}"
            digest = config_hash(cfg, ("study", st.name)) + gains
            payload = parts.get(key, digest)
            if payload is None:
                payload = run_study(loop, st, budgets, log)
                parts.put(key, digest, payload)
            else:
                log(f"  {key}: kept from the earlier run")
                for r in payload["rows"]:
                    if r["search"] == "gradient":
                        budgets[(st.name, loop.controller)] = (
                            int(r["budget_rollouts"]),
                            r["gradient_cost"],
                        )
            search_rows.extend(payload["rows"])
            for method, pts in payload["curves"].items():
                curves.extend(
                    {
                        "study": st.name,
                        "controller": loop.controller,
                        "solver": loop.solver_label,
                        "search": method,
                        "rollouts": c,
                        "worst_so_far": v,
                    }
                    for c, v in pts
                )
            trajectories[(st.name, loop.controller, loop.solver_label)] = payload["trajectories"]
    for loop in loops:
        for what, fn, sink in (
            ("margins", run_margins, margin_rows),
            ("exponents", run_exponents, exp_rows),
        ):
            if getattr(cfg, what) is None:
                continue
            key, digest = f"{what}-{loop.key}", config_hash(cfg, (what,)) + gains
            # an exponents part stores its verdicts: one judged under another slope tolerance
            # (or before there was one) is recomputed
            digest += f"-spread{mg.SLOPE_SPREAD:g}" if what == "exponents" else ""
            payload = parts.get(key, digest)
            if payload is None:
                payload = fn(loop, log)
                parts.put(key, digest, payload)
            else:
                log(f"  {key}: kept from the earlier run")
            for r in payload["rows"]:
                if "_raw" in r:
                    raw.append({"controller": loop.controller, "solver": loop.solver_label, **r})
                else:
                    sink.append(r)
    tables = {
        "search": pd.DataFrame(search_rows),
        "curves": pd.DataFrame(curves),
        "margins": pd.DataFrame(margin_rows),
        "exponents": pd.DataFrame(exp_rows),
    }
    for name, df in tables.items():
        if not df.empty:
            write_atomic(out / f"{name}.csv", to_csv(df, float_format="%.6g"))
    from hyperjax.studies.worstcase.report import write_outputs

    write_outputs(cfg, out, tables, trajectories, raw, warnings=warnings, overrides=overrides)
    write_atomic(
        out / "config.resolved.yaml",
        yaml.safe_dump(resolved_dict(cfg), sort_keys=False, default_flow_style=None),
    )
    write_atomic(out / DESIGNS_FILE, designs_file)
    return tables


def _study_design(cfg: WorstcaseConfig, parts: Path, resume: bool, log):
    """The loop's design and its designs file: on --resume the one stored in DIR/parts (so a
    resumed search uses the gains of its finished parts), else designed here and stored.
    The file is keyed by the loop section's hash (the design is part of it): a resume after a
    change elsewhere keeps the design, and so every unit the change does not affect."""
    label = "design"  # one design per worst-case study
    n, nu, key = len(cfg.loop.x0), cfg.loop.design.nu, config_hash(cfg, ("loop",))
    stored = (
        reused_designs(parts / DESIGNS_FILE, key, [label], blocks=None, n=n, nus=[nu], log=log)
        if resume
        else None
    )
    if stored is not None:
        return stored[0][0], stored[1]
    d = design_of(cfg.loop.design, n)
    text = designs_text([(label, d)], blocks=None, config_hash=key)
    write_atomic(parts / DESIGNS_FILE, text)
    return d, text


def configure_cli(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``hyperjax worstcase``."""
    parser.add_argument(
        "config", metavar="CONFIG", help="worst-case config (configs/worstcase.yaml)"
    )
    parser.add_argument(
        "--out", metavar="DIR", default=None, help="output folder (default: results/<name>/)"
    )
    add_override_argument(
        parser,
        "override a config key, e.g. --set search.restarts=8 (value read as YAML)",
    )
    again = parser.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its finished parts (kept beside DIR), or reuse "
        "the parts in DIR/parts/ of the same config",
    )
    again.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what DIR holds once the run has finished (without --resume or "
        "--overwrite a folder holding anything is refused and left untouched)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``hyperjax worstcase``; 0 on success (ConfigError: exit 2, raised to the CLI)."""
    cfg = load_worstcase_config(args.config, args.overrides)
    out = Path(args.out) if args.out else Path("results") / cfg.name
    # written into a staging folder, swapped in whole once the report is written
    with staged_output(out, overwrite=args.overwrite, resume=args.resume, units=PARTS) as stage:
        run_worstcase(
            cfg, stage, resume=args.resume, overwrite=args.overwrite, overrides=args.overrides
        )
    print(out / "report.md")
    return 0


__all__ = [
    "WorstcaseConfig",
    "config_hash",
    "configure_cli",
    "load_worstcase_config",
    "run_cli",
    "run_worstcase",
    "study_problem",
]
