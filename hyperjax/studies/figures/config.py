"""The figures config: the runs, the V solvers and the claims study, and how a run is scaled."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from hyperjax.core.solvers import RECURSIONS
from hyperjax.design.presets import PAPER_P
from hyperjax.errors import ConfigError
from hyperjax.studies.config import (
    MAX_SEED,
    MAX_STEPS,
    _unique,
    is_close_multiple,
    read_config,
    steps_of,
    validate_model,
)


class _Model(BaseModel):
    # strict as the sweep schema: `steps_per_update: true` or `dt: "0.01"` is refused
    model_config = ConfigDict(extra="forbid", strict=True)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
# a figure's trace is decimated to at most this many points; more only fills the PNG
MAX_TRACE_POINTS = 100_000


class SolverChoice(_Model):
    """One real-time V computation: exact, or Remark 1's bisection with floor and STEP budget."""

    kind: Literal["exact", "paper"] = "exact"
    v_min: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] = 1e-6
    steps_per_update: int = Field(1, ge=1, le=1000)
    recursion: Literal[RECURSIONS] = "combined"  # paper only: 'combined' ILF or as 'printed'

    @property
    def label(self) -> str:
        if self.kind == "exact":
            return "exact V"
        printed = ", as printed" if self.recursion == "printed" else ""
        return f"paper V (Vmin={self.v_min:g}, {self.steps_per_update} STEP/update{printed})"


class Run(_Model):
    """One simulated experiment (the paper's Example 1: n = 3)."""

    mu: Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)] = 0.2
    x0: Annotated[list[Finite], Field(min_length=3, max_length=3)] = [1.0, 0.0, 0.0]
    dt: Positive = 1e-3
    horizon: Positive = 10.0
    integrator: Literal["euler", "rk4", "exact"] = "exact"
    sampling_period: Positive | None = None  # None: V updated every step
    noise_power: NonNegative = 0.0
    noise_sample_time: Positive | None = None  # None: dt
    delay: NonNegative = 0.0
    seeds: Annotated[
        list[Annotated[int, Field(ge=0, le=MAX_SEED)]],
        Field(min_length=1, max_length=1000),
        AfterValidator(_unique),
    ] = [0]
    tail_window: Positive = 2.0
    trace_points: int = Field(1000, ge=10, le=MAX_TRACE_POINTS)

    @model_validator(mode="after")
    def _times(self):
        problems = []
        if self.horizon / self.dt > MAX_STEPS:
            problems.append(f"horizon / dt = {self.horizon / self.dt:.3g} steps is too many")
        for name in ("horizon", "tail_window", "sampling_period", "noise_sample_time", "delay"):
            value = getattr(self, name)
            if value and not is_close_multiple(value, self.dt):
                problems.append(f"{name} = {value!r} s is not a multiple of dt = {self.dt!r} s")
        for name in ("sampling_period", "noise_sample_time", "delay"):
            value = getattr(self, name)
            if value and value >= self.horizon:
                problems.append(
                    f"{name} = {value!r} s is not shorter than the horizon {self.horizon!r} s"
                )
        if self.tail_window > self.horizon * (1 + 1e-9):
            problems.append(
                f"tail_window = {self.tail_window!r} s is longer than the horizon "
                f"{self.horizon!r} s"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def steps_of(self, seconds: float, what: str) -> int:
        if not is_close_multiple(seconds, self.dt) or steps_of(seconds, self.dt) < 1:
            raise ConfigError(f"{what} = {seconds} must be a positive multiple of dt = {self.dt}")
        return steps_of(seconds, self.dt)


class Claims(_Model):
    """The study the paper does not have: HE/FT ratios as a perturbation grows.

    Every level runs from ``base.x0`` and again from ``inside_x0``, a state inside the
    ellipsoid x'Px < 1, where the HE and FT laws coincide with exact V (MATH.md point 1): a
    difference seen only from ``base.x0`` comes from the outer region x'Px >= 1.
    """

    base: Run
    inside_x0: Annotated[list[Finite], Field(min_length=1)] = [0.5, 0.0, 0.0]
    noise_power: Annotated[list[NonNegative], Field(max_length=100)] = [
        1e-7,
        1e-6,
        1e-5,
        1e-4,
    ]
    delay: Annotated[list[NonNegative], Field(max_length=100)] = [
        0.01,
        0.02,
        0.05,
        0.1,
    ]
    sampling_period: Annotated[list[Positive], Field(max_length=100)] = [
        0.01,
        0.05,
        0.1,
        0.5,
    ]

    @model_validator(mode="after")
    def _levels_inside_the_run(self):
        problems = []
        base = self.base
        for key in ("delay", "sampling_period"):
            for j, t in enumerate(getattr(self, key)):
                if not is_close_multiple(t, base.dt):
                    problems.append(f"{key}[{j}] = {t!r} s is not a multiple of base.dt")
                elif t >= base.horizon:
                    problems.append(
                        f"{key}[{j}] = {t!r} s is not shorter than base.horizon {base.horizon!r} s"
                    )
        if problems:
            raise ValueError("; ".join(problems))
        return self

    @model_validator(mode="after")
    def _inside(self):
        x = np.asarray(self.inside_x0, dtype=float)
        if x.shape != (len(self.base.x0),):
            raise ValueError(
                f"inside_x0 must have {len(self.base.x0)} entries like base.x0, got {x.size}"
            )
        form = float(x @ PAPER_P @ x)
        if not form < 1.0:
            raise ValueError(
                f"inside_x0 = {self.inside_x0} has x'Px = {form:.4g} >= 1 for the paper's P: "
                "choose a state inside the ellipsoid x'Px < 1 (e.g. scale it down)"
            )
        return self


class PaperConfig(_Model):
    """configs/paper.yaml: the settings of each figure (the paper's unstated choices included)."""

    name: str = "paper"
    solvers: Annotated[list[SolverChoice], Field(min_length=1, max_length=16)] = [
        SolverChoice(),
        SolverChoice(kind="paper"),
    ]
    fig1_horizon: Annotated[float, Field(gt=0, le=100, allow_inf_nan=False)] = 2.0
    example1: Run
    example2: Run
    fig6: Run
    fig7: Run
    fig8: Run
    claims: Claims


def load_paper_config(path: str | Path, overrides=()) -> PaperConfig:
    """Read and validate a figures config (``key=value`` overrides applied first); ConfigError
    with the key path and line on bad input."""
    data, lines = read_config(path, overrides)
    return validate_model(PaperConfig, data, source=str(path), lines=lines, kind="figures")


def _scaled(run: Run, scale: float) -> Run:
    """Shorter horizon (and fewer seeds) for quick runs; the tail window shrinks with it."""
    if scale >= 1.0:
        return run
    # never longer than the run itself (a short run is kept as it is)
    horizon = min(run.horizon, max(run.dt * 20, round(run.horizon * scale / run.dt) * run.dt))
    tail = min(run.tail_window, horizon / 4)
    tail = max(run.dt, round(tail / run.dt) * run.dt)
    period = run.sampling_period
    if period is not None and period > horizon / 4:
        period = max(run.dt, round(horizon / 8 / run.dt) * run.dt)
    return run.model_copy(
        update=dict(horizon=horizon, tail_window=tail, seeds=run.seeds[:2], sampling_period=period)
    )
