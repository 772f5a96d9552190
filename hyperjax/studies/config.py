"""Sweep configuration: a typed YAML schema, ``--set`` overrides, and times converted to steps.

A config is read in three passes, each of which stops with a ``ConfigError`` that names the key
path (``grid.delay[1]``) and its YAML line, before anything is simulated:

1. YAML syntax (the error gives the line and column); duplicate keys are rejected;
2. the pydantic schema below: unknown keys, wrong types and out-of-range values;
3. cross-field rules: times that must be multiples of ``simulation.dt`` (within 1e-9
   relative), the tail window within the horizon, initial states of length ``plant.n``, ...

The schema (every section but ``design`` has defaults)::

    name: default                  # output folder results/<name>/ (default: the file's stem)
    description: "..."             # one line, copied into the report
    plant: {n: 3}                  # chain length >= 2
    design: {preset: paper, mu: 0.2}            # the paper's P, K (n = 3), or an LMI design:
    #       {lmi: hyperexponential | finite_time | hyperexponential_fixed_time,
    #        mu: 0.2, rate: 0.3 | gain_bound: 10 | cond_bound: 100, max_rate:, nu: 0.5}
    #       or the upgrade of a linear gain u = K x the user has (hyperjax.design.upgrade):
    #       {upgrade: {K: [[...]], radius: 1.0}, mu: 0.5}, mu within its admissible range
    #       or a study's stored designs, {stored: results/x/designs.yaml, entry: LABEL}
    #       (hyperjax.studies.designs; entry: one of them, default every one), or a given
    #       {P: [[...]], K: [[...]], mu: 0.5}: both certified against the plant before use
    #       a list of such sections, or mu: [0.2, 0.5], is the design axis (columns design, mu;
    #       every design runs in the same compiled program)
    controllers: [linear, finite_time, hyperexponential, hyperexponential_fixed_time]
    solvers:                       # V solvers (static: each entry, each steps_per_update compiles)
      - {kind: exact, iterations: 64}
      - {kind: paper, v_min: [1.0e-6, 1.0e-9], steps_per_update: [1, 4]}
      #  paper also takes recursion: combined (Q1 / Q2, default) | printed (D(rho(V)) always)
    simulation: {dt: 0.001, horizon: 10.0, integrator: [euler], sampling: [lyapunov, zoh],  # or
                 # semi_implicit, implicit (hyperjax.engine.implementations)
                 precision: float64}
    grid:                          # dynamic axes (one compiled program serves all of them)
      x0: [[0.5, 0, 0]]            # initial states, each of length n (default e_1)
      seeds: 3                     # a count (0, 1, 2) or a list of seeds
      noise_power: [0, 1.0e-5]     # Simulink band-limited white noise power
      noise_sample_time: [0.001]   # its sample time t_c [s] (default dt)
      delay: [0, 0.05]             # input delay [s]
      sampling_period: [0.001, 0.1]  # V (or control) update period [s] (default dt)
    metrics: {tail_window: 1.0, eps: [1.0e-2, 1.0e-4, 1.0e-6], divergence_bound: 1.0e6,
              optional: [chattering_index, tail_amplitude, tail_max_abs_u, zero_time]}
              # optional: metrics computed besides the default set (absent: none)
    outputs: {chunk_size: 512, traces: 2, trace_points: 1000}

Scalars are accepted where a list is expected (``integrator: rk4``). Numbers such as ``1e-6``
are read as floats (plain PyYAML would read them as strings). ``precision: float32`` casts every
array of the grid to float32 (hyperjax enables float64 at import; with ``HYPERJAX_X64=0`` set
before the import, float64 is unavailable and rejected).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import shlex
import stat
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import jax
from pydantic import (
    AfterValidator,
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PrivateAttr,
    create_model,
    field_validator,
    model_validator,
)
from pydantic import ValidationError as _ValidationError

from hyperjax import __version__
from hyperjax.core.canonical import CanonicalForm, canonical_form
from hyperjax.core.controllers import CONTROLLERS as CONTROLLER_REGISTRY
from hyperjax.core.plant import LinearPlant, chain
from hyperjax.core.solvers import DEFAULT_NEWTON_ITERATIONS
from hyperjax.design.observers import DEFAULT_OBSERVER_RATE, OBSERVER_KINDS, design_observer
from hyperjax.engine.axes import AXES, AXIS_LIST, AxisSpec, Scales, UncertaintyModel
from hyperjax.engine.estimators import OBSERVER_UPDATES, MeasuredState, Observer
from hyperjax.engine.implementations import IMPLEMENTATIONS
from hyperjax.engine.metrics import METRIC_NAMES, OPTIONAL_METRIC_NAMES
from hyperjax.errors import ConfigError, HyperjaxError
from hyperjax.studies.config_yaml import (
    Path_,
    apply_overrides,
    dump_yaml,
    format_path,
    parse_yaml,
)

CONTROLLERS = tuple(CONTROLLER_REGISTRY)
# the LMI designs: one per family that has a V (the linear law has no LMI of its own)
LMI_KINDS = tuple(name for name, law in CONTROLLER_REGISTRY.items() if law.uses_v)
# Times must be integer multiples of dt up to this relative error (float rounding of decimals).
MULTIPLE_RTOL = 1e-9
# PRNGKey takes int32 seeds.
MAX_SEED = 2**31 - 1
MAX_SEED_COUNT = 1_000_000
# Size guards, checked from the config arithmetic before anything is allocated; the CLI's
# --max-trajectories and --max-steps raise the first two.
MAX_TRAJECTORIES = 2_000_000
MAX_TRAJECTORY_STEPS = 10**12
MAX_STEPS = 10**9
# a V update runs its solver's iterations at every step: Newton converges in about 4, bisection
# reaches float64 resolution in about 64; more only multiplies the run time
MAX_SOLVER_ITERATIONS = 256
# |x| above the divergence bound stops a trajectory; above this its square overflows nothing,
# but no state of a study is this large and a bound beyond it is a typo
MAX_DIVERGENCE_BOUND = 1e100
# a config is a few kilobytes: a larger file is not one (and is refused before it is read)
MAX_CONFIG_BYTES = 1_000_000


# ---------------------------------------------------------------- schema


def _as_list(value: Any) -> Any:
    """Accept a scalar where a list is expected."""
    return value if isinstance(value, list) else [value]


def _unique(values: list) -> list:
    """Refuse duplicate levels (linear time: a set of hashable keys)."""
    seen = set()
    for v in values:
        key = json.dumps(v, sort_keys=True) if isinstance(v, (list, dict)) else v
        if key in seen:
            raise ValueError(f"duplicate value {v!r}; every level must appear once")
        seen.add(key)
    return values


def _plain_name(value: str) -> str:
    if set(value) == {"."}:
        raise ValueError(f"{value!r} is not a folder name: use letters, digits, _ or -")
    return value


def _seeds(value: Any) -> Any:
    """A seed count N means seeds 0 .. N-1."""
    if isinstance(value, int) and not isinstance(value, bool):
        if value < 1:
            raise ValueError(f"a seed count must be >= 1, got {value}")
        if value > MAX_SEED_COUNT:
            raise ValueError(
                f"a seed count of at most {MAX_SEED_COUNT} is accepted, got {value} "
                "(a sweep of that size needs several runs)"
            )
        return list(range(value))
    return _as_list(value)


Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


def _levels(item):
    """A list axis: scalars accepted, at least one level, no duplicates."""
    return Annotated[
        list[item], BeforeValidator(_as_list), Field(min_length=1), AfterValidator(_unique)
    ]


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


Matrix = Annotated[list[Annotated[list[Finite], Field(min_length=1)]], Field(min_length=1)]
NonNegativeMatrix = Annotated[
    list[Annotated[list[NonNegative], Field(min_length=1)]], Field(min_length=1)
]


class UncertaintySection(_Section):
    """plant.uncertainty: dA = grid.uncertainty_scale * (delta_A + U(-box, box) per trajectory)."""

    delta_A: Matrix | None = Field(None, description="fixed perturbation of A [n, n]")
    box: NonNegativeMatrix | None = Field(
        None, description="half-widths [n, n] of a box sampled uniformly per trajectory (seed)"
    )

    def model(self) -> UncertaintyModel:
        def frozen(m):
            return None if m is None else tuple(tuple(row) for row in m)

        return UncertaintyModel(frozen(self.delta_A), frozen(self.box))


class PlantConfig(_Section):
    """plant: the chain of n integrators, or x' = A x + B u (y = C x) given as matrices; its
    uncertainty model, the state disturbance direction.

    With A and B the controller works in the plant's canonical form (``hyperjax.core.canonical``):
    z = T^-1 y, v = K(V) z, u = F z + G v; a pair that is already the chain is the chain.
    """

    n: int = Field(3, ge=2, description="chain length (plant order) >= 2; with A: len(A)")
    A: Matrix | None = Field(None, description="state matrix [n, n] (with B; else the chain)")
    B: Matrix | None = Field(None, description="input matrix [n, m], independent columns")
    C: Matrix | None = Field(None, description="output matrix [p, n] (recorded, optional)")
    uncertainty: UncertaintySection = Field(default_factory=UncertaintySection)
    state_disturbance_direction: Any = Field(
        None,
        description="moved: the direction is the grid axis grid.state_disturbance_direction",
        exclude=True,
    )

    @field_validator("state_disturbance_direction")
    @classmethod
    def _moved(cls, value):
        if value is not None:
            raise ValueError(
                f"plant.state_disturbance_direction is now a grid axis: write "
                f"grid.state_disturbance_direction: [{value!r}] (a list of directions, one "
                "level each)"
            )
        return value

    @model_validator(mode="after")
    def _order_from_a(self):
        # n follows A (its shape and the pair are checked with key paths in _check_plant)
        if self.A is not None and "n" not in self.model_fields_set and len(self.A) >= 2:
            self.n = len(self.A)
        return self

    def linear_plant(self) -> LinearPlant:
        """Return the simulated nominal plant: chain(n), or LinearPlant.of(A, B)."""
        if self.A is None:
            return chain(self.n)
        return LinearPlant.of(self.A, self.B)

    def canonical(self) -> CanonicalForm | None:
        """Return the plant's canonical form, or None for the chain (its own form)."""
        plant = self.linear_plant()
        return None if plant.is_chain else canonical_form(plant)

    @property
    def blocks(self) -> tuple[int, ...] | None:
        """Controllability indices of a plant of several inputs (None: one chain)."""
        cf = self.canonical()
        return None if cf is None or cf.m == 1 else cf.indices


def _check_plant(cfg: SweepConfig, problems: _Problems) -> None:
    """Check plant.A, .B, .C: shapes, that B goes with A, controllability (key paths)."""
    pl = cfg.plant
    if pl.A is None and pl.B is None:
        if pl.C is not None and any(len(row) != pl.n for row in pl.C):
            problems.add(("plant", "C"), f"C must be a matrix [p, n] = [p, {pl.n}]")
        return
    if pl.A is None or pl.B is None:
        missing = "A" if pl.A is None else "B"
        problems.add(
            ("plant", missing), f"give both plant.A and plant.B (plant.{missing} is missing)"
        )
        return
    n = len(pl.A)
    if n < 2 or any(len(row) != n for row in pl.A):
        problems.add(
            ("plant", "A"),
            f"A must be a square matrix [n, n] with n >= 2, got {n} rows of lengths "
            f"{sorted({len(r) for r in pl.A})}",
        )
        return
    if "n" in pl.model_fields_set and pl.n != n:
        problems.add(("plant", "n"), f"n = {pl.n} but A is [{n}, {n}]; drop n or make them agree")
    widths = sorted({len(r) for r in pl.B})
    if len(pl.B) != n or len(widths) != 1:
        problems.add(
            ("plant", "B"),
            f"B must be a matrix [n, m] = [{n}, m] (one row per state), got {len(pl.B)} rows of "
            f"lengths {widths}",
        )
        return
    if pl.C is not None and any(len(row) != n for row in pl.C):
        problems.add(("plant", "C"), f"C must be a matrix [p, n] = [p, {n}]")
    try:
        canonical_form(pl.linear_plant())
    except HyperjaxError as exc:
        problems.add(("plant", "B"), str(exc))


def _as_rows(value: Any) -> Any:
    """Accept one row of numbers (a single input) where a matrix [m, n] is expected."""
    if isinstance(value, list) and value and all(not isinstance(v, list) for v in value):
        return [value]
    return value


class UpgradeSection(_Section):
    """design.upgrade: a linear gain u = K x the user has, upgraded to the FT / HE ILF laws
    (``hyperjax.design.upgrade``; the HCS Toolbox's lpc2hpc)."""

    K: Annotated[Matrix, BeforeValidator(_as_rows)] = Field(
        description="stabilising gain [m, n] of u = K x in the plant's coordinates"
    )
    radius: Positive = Field(
        1.0,
        description="P is scaled so that the ball |x| <= radius touches the level set x'Px = 1 "
        "(where the upgraded law equals K x; HE is linear outside it)",
    )


class DesignConfig(_Section):
    """design: the gains, from a preset, an LMI design, the upgrade of a linear gain, a stored
    designs file or P, K given (exactly one of ``preset``, ``lmi``, ``upgrade``, ``stored``,
    ``P`` with ``K``). A stored or given design is certified against the plant before use."""

    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.=+ -]{1,60}$")] | None = Field(
        None, description="label in the tables (default: the source and mu)"
    )
    preset: Literal["paper"] | None = Field(None, description="'paper': Example 1's P, K (n = 3)")
    lmi: Literal[LMI_KINDS] | None = None
    upgrade: UpgradeSection | None = Field(
        None, description="upgrade of a linear gain u = K x (its admissible mu range applies)"
    )
    stored: Annotated[str, Field(min_length=1)] | None = Field(
        None,
        description="a designs.yaml written by a study (path from the working directory): its "
        "designs, certified again (hyperjax.studies.designs)",
    )
    entry: str | None = Field(
        None, description="with stored: the label of the one design to use (default: every one)"
    )
    P: Matrix | None = Field(None, description="a given Lyapunov matrix [n, n] (with K)")
    K: Annotated[Matrix, BeforeValidator(_as_rows)] | None = Field(
        None, description="with P: its gain [m, n] (canonical coordinates), certified before use"
    )
    mu: _levels(Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)]) | None = Field(
        None,
        description="homogeneity degree in (0, 1]; a list is a sweep axis (one design per level);"
        " required except with stored (the file holds it)",
    )
    nu: Positive | None = Field(
        None, description="Corollary 1's nu (fixed-time weights); default 1"
    )
    rate: Positive | None = Field(None, description="LMI rate to meet; omit to maximise it")
    max_rate: Positive | None = None
    gain_bound: Positive | None = Field(None, description="LMI bound on |K|_2")
    cond_bound: Annotated[float, Field(gt=1, allow_inf_nan=False)] | None = None
    _entries: tuple = PrivateAttr(default=())

    @model_validator(mode="after")
    def _one_source(self):
        given = self.P is not None or self.K is not None
        sources = (self.preset, self.lmi, self.upgrade, self.stored, True if given else None)
        if sum(v is not None for v in sources) != 1:
            raise ValueError(
                "give exactly one of 'preset: paper', 'lmi: <kind>', 'upgrade: {K: [[...]]}', "
                "'stored: <designs.yaml>' or 'P: [[...]]' with 'K: [[...]]'"
            )
        if given and (self.P is None or self.K is None):
            raise ValueError("a given design needs both 'P' and 'K'")
        if self.entry is not None and self.stored is None:
            raise ValueError("'entry' picks a design of a stored file: give 'stored' too")
        lmi_only = [
            k
            for k in ("rate", "max_rate", "gain_bound", "cond_bound")
            if getattr(self, k) is not None
        ]
        if self.lmi is None and lmi_only:
            verb = "apply" if len(lmi_only) > 1 else "applies"
            what = {"paper": "a preset", "upgrade": "an upgrade"}.get(
                self.source, "a stored design" if self.stored else "a given design"
            )
            raise ValueError(f"{', '.join(lmi_only)} {verb} only to an LMI design, not to {what}")
        if (
            self.lmi is not None
            and self.rate is None
            and self.gain_bound is None
            and self.cond_bound is None
        ):
            raise ValueError(
                "an LMI design needs 'rate', or 'gain_bound' / 'cond_bound' to maximise it under"
            )
        if self.rate is not None and self.max_rate is not None and self.rate > self.max_rate:
            raise ValueError(
                f"rate = {self.rate!r} is above max_rate = {self.max_rate!r}: the LMI cannot meet "
                "both; lower rate or raise max_rate"
            )
        if self.lmi == "hyperexponential_fixed_time" and self.nu is None:
            raise ValueError("lmi: hyperexponential_fixed_time needs 'nu' (Corollary 1)")
        if self.stored is not None:
            self._read_stored()
        elif self.mu is None:
            raise ValueError("'mu' is missing: give the homogeneity degree in (0, 1]")
        return self

    def _read_stored(self) -> None:
        """Read the stored file's entries; mu follows them (a given mu must agree)."""
        from hyperjax.studies.designs import read_designs

        try:
            entries = read_designs(self.stored).pick(self.entry)
        except HyperjaxError as exc:
            raise ValueError(str(exc)) from None
        mus = [e.mu for e in entries]
        if self.mu is not None and self.mu != mus:
            raise ValueError(f"mu = {self.mu} but the stored designs have mu = {mus}: drop mu")
        if self.name is not None and len(entries) > 1:
            raise ValueError(
                f"'name' labels one design, but {self.stored} holds {len(entries)}: pick one "
                "with 'entry'"
            )
        self.mu = mus
        self._entries = entries

    @property
    def source(self) -> str:
        """'paper', the LMI kind, 'upgrade', 'stored' or 'given'."""
        if self.stored is not None:
            return "stored"
        return self.preset or self.lmi or ("upgrade" if self.upgrade is not None else "given")

    @property
    def entries(self) -> tuple:
        """The stored designs (hyperjax.studies.designs.StoredDesign) of a stored source."""
        return self._entries

    def choices(self) -> list[DesignChoice]:
        """One DesignChoice per level of mu, labelled ``name`` or by its source and mu (a
        stored design: by its stored label)."""
        if self.stored is not None:
            if self.name is not None:
                return [DesignChoice(self.name, self, self.mu[0], 0)]
            return [DesignChoice(e.label, self, e.mu, i) for i, e in enumerate(self._entries)]
        base = self.name if self.name is not None else self.source
        several = len(self.mu) > 1 or self.name is None
        return [
            DesignChoice(f"{base} mu={mu:g}" if several else base, self, mu, i)
            for i, mu in enumerate(self.mu)
        ]


@dataclass(frozen=True)
class DesignChoice:
    """One level of the design axis: its label, its ``design:`` entry, its mu and its position
    among that entry's levels (a stored file's entry)."""

    label: str
    section: DesignConfig
    mu: float
    index: int = 0


class SolverSpec(_Section):
    """One V-solver entry: ``exact`` (method, iterations) or ``paper`` (v_min, steps_per_update)."""

    kind: Literal["exact", "paper"]
    method: Literal["newton", "bisection"] | None = Field(
        None, description="exact: safeguarded Newton (default) or plain bisection"
    )
    iterations: int | None = Field(
        None,
        ge=1,
        description="exact: iterations per update (default 4 for newton, 64 for bisection)",
    )
    v_min: Any = Field(None, description="moved: Vmin is the grid axis grid.v_min")
    steps_per_update: _levels(Annotated[int, Field(ge=1)]) | None = Field(
        None, description="paper: STEPs per V update, a static axis (default [1])"
    )
    recursion: Literal["combined", "printed"] | None = Field(
        None,
        description="paper: compare the family's combined ILF (Q1 / Q2, default) or"
        " D(rho(V)) for every V as Remark 1 prints it",
    )

    @model_validator(mode="after")
    def _fill(self):
        if self.v_min is not None:
            raise ValueError(
                "v_min is a grid axis now: move it to grid.v_min (it applies to the paper solver)"
            )
        if self.kind == "exact":
            wrong = [k for k in ("steps_per_update", "recursion") if getattr(self, k) is not None]
            if wrong:
                verb = "apply" if len(wrong) > 1 else "applies"
                raise ValueError(f"{' and '.join(wrong)} {verb} only to kind: paper")
            self.method = self.method or "newton"
            if self.iterations is not None and self.iterations > MAX_SOLVER_ITERATIONS:
                raise ValueError(
                    f"iterations = {self.iterations} is more than {MAX_SOLVER_ITERATIONS}: every "
                    "V update runs them at every step (Newton converges in about 4, bisection "
                    f"reaches float64 resolution in about 64); give at most {MAX_SOLVER_ITERATIONS}"
                )
            if self.iterations is None:
                self.iterations = DEFAULT_NEWTON_ITERATIONS if self.method == "newton" else 64
        else:
            wrong = [k for k in ("iterations", "method") if getattr(self, k) is not None]
            if wrong:
                verb = "apply" if len(wrong) > 1 else "applies"
                raise ValueError(f"{' and '.join(wrong)} {verb} only to kind: exact")
            self.steps_per_update = [1] if self.steps_per_update is None else self.steps_per_update
            self.recursion = self.recursion or "combined"
        return self


class ObserverSection(_Section):
    """observers: one entry per level of the estimator axis (a compiled program each).

    ``state``: the controller is fed the measured state (plant.C is ignored); the others are
    observers of y = C x (``hyperjax.design.observers``, ``hyperjax.engine.estimators``).
    """

    kind: Literal[("state", *OBSERVER_KINDS)] = "state"
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.=+ -]{1,60}$")] | None = Field(
        None, description="label in tables (default: the kind, its degree and update)"
    )
    nu: Finite | None = Field(
        None,
        description="homogeneity degree (homogeneous; fixed_time and hyperexponential: near "
        "the origin, < 0)",
    )
    nu_far: Finite | None = Field(None, description="fixed_time: the degree for |e| >= 1 (> 0)")
    rate: Positive = Field(DEFAULT_OBSERVER_RATE, description="the design's decay parameter rho")
    update: Literal[OBSERVER_UPDATES] = Field(
        "explicit", description="explicit, implicit, or exact (luenberger only)"
    )

    @property
    def label(self) -> str:
        if self.name is not None:
            return self.name
        if self.kind == "state":
            return "state"
        degree = "" if self.nu is None else f" nu={self.nu:g}"
        far = "" if self.nu_far is None else f"/{self.nu_far:g}"
        return f"{self.kind}{degree}{far} {self.update}"

    def estimator(self, plant: LinearPlant):
        """Return the estimator part for the simulated plant (its nominal A and C)."""
        if self.kind == "state":
            return MeasuredState()
        design = design_observer(
            plant.A,
            plant.C,
            self.kind,
            nu=0.0 if self.nu is None else self.nu,
            nu_far=self.nu_far,
            rate=self.rate,
        )
        return Observer(design, self.update)

    def output_problems(self, output: list | None, n: int, key: str) -> list[str]:
        """Why ``output`` (C, its YAML key ``key``) does not go with this observer on a chain
        of n: an observer needs C, and every row of C has n entries."""
        problems = []
        if self.kind != "state" and output is None:
            problems.append(
                f"observer: {self.kind} observes y = C x: give {key}: [[...]] (C, rows of {n} "
                "entries, one per measured output)"
            )
        if output is not None and any(len(row) != n for row in output):
            problems.append(f"{key}: every row of C needs n = {n} entries, got {output}")
        return problems

    def observed_chain(self, n: int, output: list | None) -> LinearPlant:
        """The simulated chain of n, with its output C when an observer is fed."""
        plant = chain(n)
        if self.kind == "state":
            return plant
        return plant.with_output(output)


class SimulationConfig(_Section):
    """simulation: time step, horizon, integration and sampling (static axes), precision."""

    dt: Positive = Field(1e-3, description="integration step [s]")
    horizon: Positive = Field(10.0, description="simulated time [s], a multiple of dt")
    integrator: _levels(Literal["euler", "rk4", "exact"]) = ["euler"]
    sampling: _levels(Literal[tuple(IMPLEMENTATIONS)]) = Field(
        ["lyapunov"],
        description=(
            "implementation: lyapunov: only V is sampled; zoh: explicit, the control is held; "
            "semi_implicit / implicit: the implicit discretisations, held; consistent: HCS's "
            "consistent scheme (the chain only), held"
        ),
    )
    integral: _levels(bool) = Field(
        [False],
        description=(
            "integral action (hyperjax.core.integral): false, true or both as a static level; "
            "u = u_P + v, v' = u_i with conditional integration under saturation"
        ),
    )
    precision: Literal["float64", "float32"] = "float64"


def _axis_level_type(spec: AxisSpec):
    """The pydantic type of one level of an axis, with the spec's bounds."""
    # a lower bound of 0 reads well in pydantic's words; the hard limits of magnitude (an
    # upper bound, a negative lower one) get their reason
    hard = {"le": spec.le, "ge": spec.ge if spec.ge is not None and spec.ge < 0 else None}
    bounds = {
        k: getattr(spec, k)
        for k in ("ge", "gt", "lt")
        if getattr(spec, k) is not None and hard.get(k) is None
    }
    level = Annotated[float, Field(allow_inf_nan=spec.allow_inf, **bounds)]
    if spec.is_vector:  # one level is a vector; its bounds hold entry by entry
        for key, limit in hard.items():
            if limit is not None:
                level = Annotated[
                    level, AfterValidator(_hard_bound(limit, key == "le", spec.title))
                ]
        return Annotated[list[level], Field(min_length=1)]
    if spec.allow_inf:
        level = Annotated[level, AfterValidator(_not_nan)]
    for key, limit in hard.items():
        if limit is not None:
            level = Annotated[level, AfterValidator(_hard_bound(limit, key == "le", spec.title))]
    return level


def _hard_bound(limit: float, upper: bool, title: str):
    """An axis's hard limit of magnitude, with the reason in the message."""

    def check(v: float) -> float:
        if v > limit if upper else v < limit:
            raise ValueError(
                f"{v!r} is {'above' if upper else 'below'} {limit:g}, the "
                f"{'largest' if upper else 'most negative'} {title} a study can mean (beyond "
                "it the rollout's floats overflow or the level makes no sense)"
            )
        return v

    return check


def _not_nan(v: float) -> float:
    if v != v:
        raise ValueError("NaN is not a level")
    return v


def _grid_fields() -> dict:
    fields: dict[str, Any] = {
        "x0": (
            Annotated[list[Annotated[list[Finite], Field(min_length=1)]], Field(min_length=1)]
            | None,
            Field(None, description="initial states [m, n] (default [[1, 0, ..., 0]])"),
        ),
        "seeds": (
            Annotated[
                list[Annotated[int, Field(ge=0, le=MAX_SEED)]],
                BeforeValidator(_seeds),
                Field(min_length=1),
                AfterValidator(_unique),
            ],
            [0],
        ),
    }
    for spec in AXIS_LIST:
        kind = _vector_levels if spec.is_vector else _levels
        fields[spec.name] = (
            kind(_axis_level_type(spec)) | None,
            Field(None, description=spec.description),
        )
    return fields


def _one_vector(value: Any) -> Any:
    """A vector axis given one vector (a list of numbers) has that one level."""
    if isinstance(value, list) and value and not any(isinstance(v, list) for v in value):
        return [value]
    return value


def _vector_levels(item):
    """A vector axis: a list of vectors (one vector accepted), no duplicates."""
    return Annotated[
        list[item], BeforeValidator(_one_vector), Field(min_length=1), AfterValidator(_unique)
    ]


GridConfig = create_model(
    "GridConfig",
    __base__=_Section,
    __doc__=(
        "grid: dynamic axes (hyperjax.engine.axes), crossed into one grid per static combination."
    ),
    **_grid_fields(),
)


class MetricsConfig(_Section):
    """metrics: tail window [s], first-passage thresholds, divergence bound, and the optional
    metrics computed besides the default set (hyperjax.engine.metrics.OPTIONAL_METRICS)."""

    tail_window: Positive = 1.0
    eps: _levels(Positive) = [1e-2, 1e-4, 1e-6]
    divergence_bound: Positive = 1e6
    optional: Annotated[list[str], BeforeValidator(_as_list), AfterValidator(_unique)] = Field(
        default_factory=list,
        description="optional metrics to compute (names of OPTIONAL_METRICS; absent: none)",
    )
    sampling_margin: bool = Field(
        False,
        description=(
            "also bisect each held implementation's sampling margin (the largest h with tail "
            "max |x| <= 1e-4; needs a held sampling mode and 3+ sampling periods)"
        ),
    )


class OutputsConfig(_Section):
    """outputs: chunking and example traces."""

    chunk_size: int = Field(512, ge=1, description="trajectories per chunk (per result file)")
    traces: int = Field(2, ge=0, description="example grid points re-run with traces")
    trace_points: int = Field(1000, ge=2, description="samples per example trace")
    context_axes: Annotated[list[str], BeforeValidator(_as_list), AfterValidator(_unique)] = Field(
        default_factory=list,
        description="perturbation axes shown as separate curves instead of tables of their own",
    )


class SweepConfig(_Section):
    """A whole sweep; see the module docstring for the YAML layout."""

    name: (
        Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,100}$"), AfterValidator(_plain_name)]
        | None
    ) = Field(None, description="a plain folder name (letters, digits, _ . -; not . or ..)")
    description: str = ""
    plant: PlantConfig = Field(default_factory=PlantConfig)
    design: Annotated[list[DesignConfig], BeforeValidator(_as_list), Field(min_length=1)] = Field(
        description="one design section, or a list of them (the design axis)"
    )
    controllers: _levels(Literal[CONTROLLERS]) = ["finite_time", "hyperexponential"]
    solvers: Annotated[list[SolverSpec], BeforeValidator(_as_list), Field(min_length=1)] = Field(
        default_factory=lambda: [SolverSpec(kind="exact")]
    )
    observers: Annotated[list[ObserverSection], BeforeValidator(_as_list), Field(min_length=1)] = (
        Field(
            default_factory=lambda: [ObserverSection()],
            description="what the controller is fed: the state, or observers of y = C x (levels)",
        )
    )
    simulation: SimulationConfig = Field(default_factory=SimulationConfig)
    grid: GridConfig = Field(default_factory=GridConfig)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)
    outputs: OutputsConfig = Field(default_factory=OutputsConfig)
    provenance: dict[str, Any] | None = Field(
        None, description="written by the sweep into the resolved config; ignored on input"
    )

    kind: Literal["sweep"] | None = Field(None, description="the config's kind (optional)")
    _set_axes: frozenset = PrivateAttr(default=frozenset())

    # ---- derived quantities (valid after validate_cross_fields)

    def designs(self) -> list[DesignChoice]:
        """The levels of the design axis, in config order (each entry's mu levels in turn)."""
        return [c for d in self.design for c in d.choices()]

    def steps_of(self, seconds: float) -> int:
        """Return a time [s] in steps (it was checked to be a multiple of dt)."""
        return steps_of(seconds, self.simulation.dt)

    @property
    def steps(self) -> int:
        return self.steps_of(self.simulation.horizon)

    @property
    def tail_steps(self) -> int:
        return self.steps_of(self.metrics.tail_window)

    def levels(self, axis: str) -> list[float]:
        """Return the levels of a grid axis (defaults filled by validation)."""
        return list(getattr(self.grid, axis))

    @property
    def max_delay_steps(self) -> int:
        return max(self.steps_of(d) for d in self.grid.delay)

    @property
    def has_noise(self) -> bool:
        return any(p > 0 for p in self.grid.noise_power)

    @property
    def given_axes(self) -> list[str]:
        """Axes written to the tables: the core ones and every axis the config sets."""
        return [a.name for a in AXIS_LIST if a.always_column or a.name in self._set_axes]

    @property
    def channels(self) -> tuple[str, ...]:
        """Optional channels switched on: those with a level away from neutral on some axis."""
        dt = self.simulation.dt
        on = set()
        for spec in AXIS_LIST:
            if spec.channel in (None, "noise", "delay"):
                continue
            if any(not spec.is_neutral(v, dt) for v in self.levels(spec.name)):
                on.add(spec.channel)
        return tuple(sorted(on))

    def uncertainty(self) -> UncertaintyModel:
        return self.plant.uncertainty.model()

    @property
    def observes(self) -> bool:
        """Whether the config has an observer axis (tables then carry an observer column): an
        observer level, or several levels. Read from the values, not from which keys were
        given, so that a config rebuilt from its dump (a Dask worker's) plans the same tables."""
        return len(self.observers) > 1 or any(o.kind != "state" for o in self.observers)

    def plant_for(self, observer: ObserverSection) -> LinearPlant:
        """The simulated plant of one observer level: with plant.C for an observer."""
        plant = self.plant.linear_plant()
        return plant if observer.kind == "state" else plant.with_output(self.plant.C)


# ---------------------------------------------------------------- validation


class _Problems:
    """Collects (path, message) pairs and raises them together with YAML lines."""

    def __init__(self, source: str, lines: dict[Path_, int]):
        self.source, self.lines, self.items = source, lines, []

    def add(self, path: Path_, message: str) -> None:
        self.items.append((tuple(path), message))

    def _where(self, path: Path_) -> str:
        for cut in range(len(path), -1, -1):
            line = self.lines.get(tuple(path[:cut]))
            if line is not None and (cut > 0 or not path):
                return " (from --set)" if line < 0 else f" (line {line})"
        return ""

    def raise_if_any(self) -> None:
        if not self.items:
            return
        body = "\n".join(f"  {format_path(p)}{self._where(p)}: {m}" for p, m in self.items)
        count = len(self.items)
        raise ConfigError(f"{self.source}: {count} invalid setting{'s' * (count > 1)}:\n{body}")


def _loc_path(loc: tuple, data: Any) -> Path_:
    """Map a pydantic error location onto the data's key path (drop validator tags)."""
    path: list[str | int] = []
    node = data
    for part in loc:
        if isinstance(node, dict) and part in node:
            node = node[part]
        elif isinstance(node, list) and isinstance(part, int) and 0 <= part < len(node):
            node = node[part]
        elif isinstance(node, dict) and isinstance(part, str):
            node = None  # a key that is missing from the data
        else:
            continue  # a validator tag (unions, wrapped validators)
        path.append(part)
    return tuple(path)


def _message(err: dict) -> str:
    msg = err["msg"].removeprefix("Value error, ").removeprefix("Assertion failed, ")
    if err["type"] == "extra_forbidden":
        return "unknown key (not part of the schema; check the spelling)"
    if err["type"] == "missing":
        return "required key is missing"
    if (
        "input" in err
        and err["type"] not in ("value_error",)
        and not isinstance(err["input"], dict)
    ):
        msg += f" (got {err['input']!r})"
    return msg


def _check_multiple(
    problems: _Problems, path: Path_, seconds: float, dt: float, *, at_least_dt: bool
) -> None:
    ratio = seconds / dt
    if not is_close_multiple(seconds, dt):
        problems.add(
            path,
            f"{seconds!r} s is not a multiple of simulation.dt = {dt!r} s "
            f"({seconds!r} / {dt!r} = {ratio:.6g})",
        )
    elif at_least_dt and round(ratio) < 1:
        problems.add(path, f"{seconds!r} s must be at least simulation.dt = {dt!r} s")


@dataclass(frozen=True)
class Limits:
    """Size guards, checked from the config arithmetic alone before anything is allocated."""

    max_trajectories: int = MAX_TRAJECTORIES
    max_steps: int = MAX_STEPS
    max_trajectory_steps: int = MAX_TRAJECTORY_STEPS


def planned_size(cfg: SweepConfig) -> tuple[int, int]:
    """Return (trajectories, steps per trajectory) that ``plan`` would build, by arithmetic."""
    base = len(cfg.grid.x0) * len(cfg.grid.seeds)
    total = 0
    samplings, integrators = len(cfg.simulation.sampling), len(cfg.simulation.integrator)
    integrators *= len(cfg.simulation.integral)
    for controller in cfg.controllers:
        kinds = ["none"] if controller == "linear" else []
        for spec in cfg.solvers if controller != "linear" else []:
            kinds.extend(
                ["exact"] if spec.kind == "exact" else ["paper"] * len(spec.steps_per_update)
            )
        for kind in kinds:
            size = base
            for name in cfg.given_axes:
                applies = AXES[name].solvers is None or kind in AXES[name].solvers
                size *= len(cfg.levels(name)) if applies else 1
            total += size * samplings * integrators * len(cfg.observers)
    return total, cfg.steps


def _check_upgrade(cfg: SweepConfig, d: DesignConfig, where: Path_, problems: _Problems) -> None:
    """Check design.upgrade.K against the plant, and every mu against K's admissible range."""
    plant = cfg.plant.linear_plant()
    K, n, m = d.upgrade.K, plant.n, plant.m
    if len(K) != m or any(len(row) != n for row in K):
        problems.add(
            (*where, "upgrade", "K"),
            f"K must be a matrix [m, n] = [{m}, {n}] (u = K x, one row per input), got "
            f"{len(K)} rows of lengths {sorted({len(r) for r in K})}",
        )
        return
    from hyperjax.design.upgrade import admissible_mu

    try:
        _, mu_hi = admissible_mu(plant.A, plant.B, K)
    except HyperjaxError as exc:
        problems.add((*where, "upgrade", "K"), str(exc))
        return
    for j, mu in enumerate(d.mu):
        if mu > mu_hi:
            path = (*where, "mu", j) if len(d.mu) > 1 else (*where, "mu")
            problems.add(
                path,
                f"mu = {mu:g} is outside the admissible range (0, {mu_hi:g}] of the upgrade of "
                f"design.upgrade.K (above {mu_hi:g} no Lyapunov matrix P of A + B K was "
                "certified with HP + PH > 0)",
            )


def _check_given_design(
    cfg: SweepConfig, d: DesignConfig, where: Path_, problems: _Problems
) -> None:
    """Certify a stored or given design against the plant (its shapes and its certificate)."""
    from hyperjax.studies.designs import design_of

    blocks, key = cfg.plant.blocks, "stored" if d.stored is not None else "P"
    for choice in d.choices():
        try:
            design_of(d, cfg.plant.n, choice.mu, blocks, entry=choice.index)
        except ConfigError as exc:
            problems.add((*where, key), str(exc).removeprefix("design: "))


def _measured_sizes(cfg: SweepConfig) -> set[int]:
    """The sizes of the measured vector over the observer levels (n under state feedback,
    the rows of plant.C with an observer)."""
    rows = len(cfg.plant.C) if cfg.plant.C is not None else cfg.plant.n
    return {cfg.plant.n if o.kind == "state" else rows for o in cfg.observers}


def _axis_length(cfg: SweepConfig, spec: AxisSpec) -> int:
    """Entries of one level of a vector axis: n, or the measured outputs (n if they differ)."""
    sizes = _measured_sizes(cfg)
    return sizes.pop() if spec.shape == "output" and len(sizes) == 1 else cfg.plant.n


def _check_vector_axes(cfg: SweepConfig, problems: _Problems) -> None:
    """Each level of a vector axis has the entries its shape asks for, and is not all zeros
    where the axis is a direction."""
    for spec in AXIS_LIST:
        levels = getattr(cfg.grid, spec.name)
        if not spec.is_vector or levels is None:
            continue
        sizes = _measured_sizes(cfg) if spec.shape == "output" else {cfg.plant.n}
        if len(sizes) > 1:
            problems.add(
                ("grid", spec.name),
                f"has one entry per measured output, but the observer levels measure "
                f"{' and '.join(map(str, sorted(sizes)))} outputs; run them in separate studies",
            )
            continue
        want = sizes.pop()
        what = "plant.n" if spec.shape == "state" else "measured outputs"
        for i, level in enumerate(levels):
            if len(level) != want:
                problems.add(
                    ("grid", spec.name, i),
                    f"needs {want} entries ({what}), got {len(level)}",
                )
            elif spec.nonzero and not any(level):
                problems.add(
                    ("grid", spec.name, i),
                    "is all zeros: it would act nowhere; give a non-zero vector (or leave the "
                    "axis out for its default)",
                )


def _check_observers(cfg: SweepConfig, problems: _Problems) -> None:
    """Check the observer levels: plant.C given, distinct labels, and each design solvable."""
    labels: dict[str, int] = {}
    for i, obs in enumerate(cfg.observers):
        where = ("observers", i) if len(cfg.observers) > 1 else ("observers",)
        if obs.label in labels:
            problems.add(
                (*where, "name"),
                f"observer label {obs.label!r} is also observers[{labels[obs.label]}]'s; give "
                "each entry a distinct 'name'",
            )
        labels[obs.label] = i
        if obs.kind == "state":
            continue
        if cfg.plant.C is None:
            problems.add(
                (*where, "kind"),
                f"an observer ({obs.kind}) estimates the state from y = C x: give plant.C",
            )
            continue
        if obs.kind in ("homogeneous", "fixed_time", "hyperexponential") and obs.nu is None:
            problems.add((*where, "nu"), f"the {obs.kind} observer needs its degree nu (< 0)")
            continue
        if obs.kind == "luenberger" and (obs.nu or obs.nu_far):
            problems.add((*where, "nu"), "the luenberger observer is linear: drop nu / nu_far")
            continue
        try:
            obs.estimator(cfg.plant_for(obs))
        except HyperjaxError as exc:
            problems.add(where, str(exc))


def validate_cross_fields(
    cfg: SweepConfig, problems: _Problems, limits: Limits | None = None
) -> None:
    """Check the rules that involve several keys; fill defaults that depend on dt and n."""
    limits = limits or Limits()
    lines = problems.lines
    _check_plant(cfg, problems)
    problems.raise_if_any()  # every later check reads plant.n
    n, dt, sim, grid = cfg.plant.n, cfg.simulation.dt, cfg.simulation, cfg.grid
    labels: dict[str, int] = {}
    for i, d in enumerate(cfg.design):
        where = ("design", i) if len(cfg.design) > 1 else ("design",)
        if d.preset == "paper" and n != 3:
            problems.add((*where, "preset"), f"the paper's P, K are for n = 3, but plant.n = {n}")
        for choice in d.choices():
            if choice.label in labels:
                problems.add(
                    (*where, "name"),
                    f"design label {choice.label!r} is also design entry {labels[choice.label]}'s;"
                    " give each entry a distinct 'name'",
                )
            labels[choice.label] = i
        if d.upgrade is not None:
            _check_upgrade(cfg, d, where, problems)
        if d.stored is not None or d.P is not None:
            _check_given_design(cfg, d, where, problems)
    if grid.x0 is None:
        grid.x0 = [[1.0] + [0.0] * (n - 1)]
    for i, x0 in enumerate(grid.x0):
        if len(x0) != n:
            problems.add(
                ("grid", "x0", i), f"an initial state needs plant.n = {n} entries, got {len(x0)}"
            )
    cfg._set_axes = frozenset(a.name for a in AXIS_LIST if getattr(grid, a.name) is not None)
    _check_vector_axes(cfg, problems)
    for spec in AXIS_LIST:
        if getattr(grid, spec.name) is None:
            default = (
                [list(spec.neutral_vector(_axis_length(cfg, spec)))]
                if spec.is_vector
                else [spec.neutral_seconds(dt)]
            )
            setattr(grid, spec.name, default)
    unc = cfg.plant.uncertainty
    for key in ("delta_A", "box"):
        m = getattr(unc, key)
        if m is not None and (len(m) != n or any(len(row) != n for row in m)):
            problems.add(
                ("plant", "uncertainty", key),
                f"needs an [n, n] = [{n}, {n}] matrix, got {len(m)} rows of lengths "
                f"{sorted({len(r) for r in m})}",
            )
    if any(v > 0 for v in grid.uncertainty_scale) and unc.delta_A is None and unc.box is None:
        problems.add(
            ("grid", "uncertainty_scale"),
            "scales plant.uncertainty, which is empty: give plant.uncertainty.delta_A or .box",
        )
    for i, axis in enumerate(cfg.outputs.context_axes):
        if axis not in AXES:
            problems.add(("outputs", "context_axes", i), f"unknown axis {axis!r}")
    for i, name in enumerate(cfg.metrics.optional):
        if name not in OPTIONAL_METRIC_NAMES:
            what = (
                f"{name!r} is a default metric, always computed"
                if name in METRIC_NAMES
                else f"unknown metric {name!r}"
            )
            problems.add(
                ("metrics", "optional", i),
                f"{what}; the optional metrics are: {', '.join(OPTIONAL_METRIC_NAMES)}",
            )
    x0_norm = max((math.hypot(*x) for x in grid.x0), default=0.0)
    msg = divergence_bound_problem(cfg.metrics.divergence_bound, x0_norm)
    if msg:
        problems.add(("metrics", "divergence_bound"), msg)
    for spec in AXIS_LIST:
        if spec.name.endswith("_frequency"):
            for i, f in enumerate(getattr(grid, spec.name)):
                msg = frequency_problem(f, dt)
                if msg:
                    problems.add(("grid", spec.name, i), msg)
    if sim.horizon / dt > limits.max_steps:
        problems.add(
            ("simulation", "horizon"),
            f"{sim.horizon!r} s / dt {dt!r} s = {sim.horizon / dt:.3g} steps is more than the "
            f"limit of {limits.max_steps:.3g} steps per trajectory (raise it with --max-steps)",
        )
        problems.raise_if_any()
    _check_multiple(problems, ("simulation", "horizon"), sim.horizon, dt, at_least_dt=True)
    _check_multiple(
        problems, ("metrics", "tail_window"), cfg.metrics.tail_window, dt, at_least_dt=True
    )
    if cfg.metrics.tail_window > sim.horizon * (1 + MULTIPLE_RTOL):
        where = ("simulation", "horizon") if ("simulation", "horizon") in lines else None
        problems.add(
            where or ("metrics", "tail_window"),
            f"the horizon {sim.horizon!r} s is shorter than the tail window "
            f"metrics.tail_window = {cfg.metrics.tail_window!r} s",
        )
    for spec in AXIS_LIST:
        if spec.time:
            for i, t in enumerate(getattr(grid, spec.name)):
                _check_multiple(
                    problems, ("grid", spec.name, i), t, dt, at_least_dt=spec.at_least_dt
                )
    for i, d in enumerate(grid.delay):
        if d >= sim.horizon:
            problems.add(
                ("grid", "delay", i),
                f"delay {d!r} s is not shorter than the horizon {sim.horizon!r} s",
            )
    solves_level = [m for m in sim.sampling if IMPLEMENTATIONS[m].solves_level]
    paper = [i for i, spec in enumerate(cfg.solvers) if spec.kind != "exact"]
    if solves_level and paper and set(cfg.controllers) != {"linear"}:
        problems.add(
            ("simulation", "sampling"),
            f"{', '.join(solves_level)} solves its own level equation and takes the exact V "
            f"solver only, but solvers[{paper[0]}] is {cfg.solvers[paper[0]].kind!r}; run the "
            "paper solver in a study of its own",
        )
    for m in sim.sampling:
        impl = IMPLEMENTATIONS[m]
        if impl.needs_discrete and cfg.plant.canonical() is not None:
            problems.add(
                ("simulation", "sampling"),
                f"{m} uses the chain's held-input model (proven for SISO chains): it takes the "
                "chain of integrators only (a canonical form's pre-feedback would be held too)",
            )
        others = [c for c in cfg.controllers if impl.families and c not in impl.families]
        if others:
            problems.add(
                ("simulation", "sampling"),
                f"{m} takes the controllers {', '.join(impl.families)}, not {', '.join(others)}",
            )
    _check_observers(cfg, problems)
    seen = []
    for i, spec in enumerate(cfg.solvers):
        key = spec.model_dump(exclude_none=True)
        if key in seen:
            problems.add(("solvers", i), f"duplicates solvers[{seen.index(key)}]")
        seen.append(key)
    if sim.precision == "float64" and not jax.config.jax_enable_x64:
        problems.add(
            ("simulation", "precision"),
            "float64 needs JAX x64; unset HYPERJAX_X64=0 or use precision: float32",
        )
    if not problems.items:
        trajectories, steps = planned_size(cfg)
        if trajectories > limits.max_trajectories:
            problems.add(
                ("grid",),
                f"the sweep plans {trajectories:,} trajectories, more than the limit of "
                f"{limits.max_trajectories:,} (the grid table alone would take about "
                f"{trajectories * 600 / 1e9:.1f} GB); use fewer levels or raise the limit "
                "with --max-trajectories",
            )
        elif trajectories * steps > limits.max_trajectory_steps:
            problems.add(
                ("simulation", "horizon"),
                f"the sweep plans {trajectories:,} x {steps:,} = {trajectories * steps:.3g} "
                f"trajectory-steps, more than the limit of {limits.max_trajectory_steps:.3g}; "
                "shorten the horizon, coarsen dt or use fewer levels",
            )


def validate(
    data: Any,
    *,
    source: str = "<config>",
    lines: dict[Path_, int] | None = None,
    name: str | None = None,
    limits: Limits | None = None,
) -> SweepConfig:
    """Validate parsed YAML data into a SweepConfig; raise ConfigError listing every problem.

    Args:
        data: the parsed mapping.
        source: file name used in messages.
        lines: {key path: YAML line} from parse_yaml (-1 for --set).
        name: default for ``name`` (the file's stem).
    Returns:
        SweepConfig with every default filled in.
    """
    lines = lines or {}
    problems = _Problems(source, lines)
    check_kind(data, "sweep", source)
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: a config must be a YAML mapping of sections, got "
            f"{type(data).__name__ if data is not None else 'an empty file'}"
        )
    try:
        cfg = SweepConfig.model_validate(data)
    except _ValidationError as exc:
        for err in exc.errors():
            problems.add(_loc_path(err["loc"], data), _message(err))
        problems.raise_if_any()
        raise  # unreachable: a ValidationError has at least one error
    if cfg.name is None:
        cfg.name = name or "sweep"
    validate_cross_fields(cfg, problems, limits)
    problems.raise_if_any()
    return cfg


# Config kinds: the subcommand that runs each, and keys that only that kind has.
KINDS = {
    "sweep": ("hyperjax sweep", ("grid", "controllers", "solvers", "simulation", "design")),
    "figures": ("hyperjax figures", ("example1", "example2", "fig6", "fig7", "fig8", "claims")),
    "tune": ("hyperjax tune", ("scenarios", "objective", "optimizer", "parameters")),
    "worstcase": ("hyperjax worstcase", ("loop", "search", "margins", "exponents")),
}


def _read_config_bytes(path: Path) -> bytes:
    """Return the bytes of a config file; ConfigError for anything that is not a small file.

    Opened without blocking and checked before reading: a FIFO would wait for a writer
    forever, /dev/zero or a huge file would fill the memory.
    """
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a config file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config ({exc.strerror or exc})") from None
    try:
        info = os.fstat(fd)
        if stat.S_ISDIR(info.st_mode):
            raise ConfigError(f"{path}: is a directory, not a config file")
        if not stat.S_ISREG(info.st_mode):
            raise ConfigError(
                f"{path}: is not a regular file (a FIFO, device or socket); give the path of a "
                "YAML config file"
            )
        if info.st_size > MAX_CONFIG_BYTES:
            raise ConfigError(
                f"{path}: {info.st_size:,} bytes is too large for a config (at most "
                f"{MAX_CONFIG_BYTES:,}); give the path of a YAML config file"
            )
        with os.fdopen(os.dup(fd), "rb") as f:
            raw = f.read(MAX_CONFIG_BYTES + 1)  # the file may have grown since fstat
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read the config ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(f"{path}: more than {MAX_CONFIG_BYTES:,} bytes is too large for a config")
    return raw


def read_config(path: str | Path, overrides: Sequence[str] = ()) -> tuple[Any, dict]:
    """Read a YAML config file; return (data, {key path: line}) with overrides applied.

    The one loader of every subcommand: a file that cannot be read, is not UTF-8, or is not
    valid YAML raises ConfigError naming the file (and the line and column for YAML).
    """
    path = Path(path)
    raw = _read_config_bytes(path)
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{path}: not a UTF-8 text file (byte {exc.start}: {raw[exc.start : exc.start + 1]!r});"
            " save the config as UTF-8 YAML"
        ) from None
    data, lines = parse_yaml(text, str(path))
    if overrides:
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: a config must be a YAML mapping of sections")
        apply_overrides(data, overrides, lines)
    return data, lines


def config_kind(data: Any) -> str | None:
    """Return the kind of a parsed config: its ``kind`` key, else the kind its keys imply."""
    if not isinstance(data, dict):
        return None
    if data.get("kind") in KINDS:
        return data["kind"]
    scores = {k: sum(key in data for key in keys) for k, (_, keys) in KINDS.items()}
    best = max(scores, key=scores.get)
    return best if scores[best] > 0 else None


def check_kind(data: Any, expected: str, source: str) -> None:
    """Raise ConfigError when the config is of another kind than ``expected``."""
    kind = config_kind(data)
    if kind is not None and kind != expected:
        command = KINDS[kind][0]
        raise ConfigError(
            f"{source}: this is a {kind} config; run `{command} {source}` "
            f"(`{KINDS[expected][0]}` takes a {expected} config)"
        )


def validate_model(model, data: Any, *, source: str, lines: dict, kind: str):
    """Validate parsed YAML against a pydantic model; ConfigError lists every problem.

    Every message names the key path and its YAML line (or '--set'), as for sweep configs.
    """
    check_kind(data, kind, source)
    if not isinstance(data, dict):
        raise ConfigError(
            f"{source}: a config must be a YAML mapping of sections, got "
            f"{type(data).__name__ if data is not None else 'an empty file'}"
        )
    data = {k: v for k, v in data.items() if k != "kind"}
    problems = _Problems(source, lines)
    try:
        return model.model_validate(data)
    except _ValidationError as exc:
        for err in exc.errors():
            problems.add(_loc_path(err["loc"], data), _message(err))
        problems.raise_if_any()
        raise


def load_config(
    path: str | Path, overrides: Sequence[str] = (), limits: Limits | None = None
) -> SweepConfig:
    """Read, override and validate a sweep config file.

    Args:
        path: YAML file.
        overrides: ``key.path=value`` strings (the value is read as YAML).
    Returns:
        SweepConfig (defaults filled in; ``name`` defaults to the file's stem).
    Raises:
        ConfigError: unreadable file, YAML syntax, schema or cross-field problem.

    Example:
        >>> cfg = load_config("configs/default.yaml", ["grid.seeds=2"])   # doctest: +SKIP
    """
    path = Path(path)
    data, lines = read_config(path, overrides)
    check_kind(data, "sweep", str(path))
    return validate(data, source=str(path), lines=lines, name=path.stem, limits=limits)


def resolved_dict(cfg: SweepConfig) -> dict:
    """Return the config with defaults filled, as plain YAML-ready data (no provenance).

    Grid axes that the config leaves at their neutral default are omitted (so that a new axis
    in a later version neither changes an old config's hash nor clutters its resolved file);
    so are the keys added since at their neutral values (observers: the state; no integral
    action; no optional metrics). Loading the result gives those defaults back.
    """
    unset = {a.name for a in AXIS_LIST} - set(cfg.given_axes)
    data = cfg.model_dump(mode="json", exclude_none=True, exclude={"provenance"})
    data["design"] = [e for d in cfg.design for e in _resolved_design(d)]
    for name in unset:
        data["grid"].pop(name, None)
    if not data["outputs"].get("context_axes"):
        data["outputs"].pop("context_axes", None)
    # the measured state and no integral action are what configs before these keys ran
    if data.get("observers") == [ObserverSection().model_dump(mode="json", exclude_none=True)]:
        data.pop("observers")
    if data["simulation"].get("integral") == [False]:
        data["simulation"].pop("integral")
    if not data["metrics"].get("sampling_margin"):
        data["metrics"].pop("sampling_margin", None)
    if not data["metrics"].get("optional"):  # the default set: an old config's hash stays
        data["metrics"].pop("optional", None)
    else:  # registry order: the order written does not change what is computed, nor the hash
        data["metrics"]["optional"] = [
            n for n in OPTIONAL_METRIC_NAMES if n in data["metrics"]["optional"]
        ]
    return data


def _resolved_design(d: DesignConfig) -> list[dict]:
    """A design section as resolved data; a stored one as its P, K given explicitly, so that
    the resolved config (and its hash, and a Dask worker) does not depend on the file."""
    data = d.model_dump(mode="json", exclude_none=True)
    if d.stored is None:
        return [data]
    out = []
    for choice in d.choices():
        e = d.entries[choice.index]
        nu = d.nu if d.nu is not None else e.nu
        out.append(
            {
                "name": choice.label,
                "P": e.P.tolist(),
                "K": [e.K.tolist()] if e.K.ndim == 1 else e.K.tolist(),
                "mu": [e.mu],
                **({} if nu is None else {"nu": nu}),
            }
        )
    return out


def config_hash(cfg: SweepConfig) -> str:
    """Return a hash of everything that changes a chunk's rows (not names, traces or provenance)."""
    data = resolved_dict(cfg)
    for key in ("name", "description"):
        data.pop(key, None)
    data["outputs"] = {"chunk_size": cfg.outputs.chunk_size}
    data["hyperjax_version"] = __version__
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def level_warnings(cfg: SweepConfig) -> list[str]:
    """Say which grid levels are legal but far outside a physically meaningful range (each
    axis's ``typical`` rule, ``hyperjax.engine.axes``): results there are not to be trusted.

    The sweep logs them and heads its report with them; ``validate`` prints them.
    """
    scales = Scales(
        state=max((math.hypot(*x) for x in cfg.grid.x0), default=0.0),
        horizon=cfg.simulation.horizon,
        tail_window=cfg.metrics.tail_window,
        noise_sample_time=min(cfg.levels("noise_sample_time")),
    )
    out = []
    for spec in AXIS_LIST:
        if spec.name not in cfg.given_axes:
            continue  # left at its neutral default
        for v in cfg.levels(spec.name):
            why = None if spec.is_neutral(v, cfg.simulation.dt) else spec.warning(v, scales)
            if why is not None:
                out.append(why)
    return out


def divergence_bound_problem(bound: float, x0_norm: float) -> str | None:
    """Return why a divergence bound is unusable for initial states of norm x0_norm, or None."""
    if bound > MAX_DIVERGENCE_BOUND:
        return (
            f"{bound!r} is above {MAX_DIVERGENCE_BOUND:g}; no state of a study is that large: "
            "give a bound such as the default 1e6"
        )
    if bound <= x0_norm:
        return (
            f"{bound!r} is not above |x0| = {x0_norm:.4g}: every trajectory would be flagged "
            "diverged at its first step; give a bound well above the initial states (default 1e6)"
        )
    return None


def frequency_problem(hz: float, dt: float) -> str | None:
    """Return why a signal frequency cannot be simulated with step dt, or None (Nyquist)."""
    nyquist = 0.5 / dt
    if hz > nyquist * (1 + MULTIPLE_RTOL):
        return (
            f"{hz!r} Hz is above 1 / (2 dt) = {nyquist:.6g} Hz, the highest frequency a step of "
            f"{dt!r} s represents (it would be aliased); give at most {nyquist:.6g} Hz or a "
            "smaller dt"
        )
    return None


def command_line(
    command: str, config: str | Path, overrides: Sequence[str] = (), *extra: str
) -> str:
    """Return the command that reproduces a run, its ``--set`` overrides included (reports)."""
    words = ["hyperjax", command, str(config), *extra]
    words += [f"--set {shlex.quote(o)}" for o in overrides]
    return " ".join(words)


def steps_of(seconds: float, dt: float) -> int:
    """Return a time [s] as a whole number of steps of dt (validate with is_close_multiple)."""
    return int(round(seconds / dt))


def is_close_multiple(seconds: float, dt: float) -> bool:
    """Return whether seconds is a multiple of dt within MULTIPLE_RTOL (relative)."""
    return abs(seconds - round(seconds / dt) * dt) <= MULTIPLE_RTOL * max(abs(seconds), dt)


__all__ = [
    "CONTROLLERS",
    "ConfigError",
    "DesignChoice",
    "DesignConfig",
    "GridConfig",
    "MetricsConfig",
    "OutputsConfig",
    "PlantConfig",
    "SimulationConfig",
    "SolverSpec",
    "SweepConfig",
    "apply_overrides",
    "config_hash",
    "dump_yaml",
    "format_path",
    "load_config",
    "parse_yaml",
    "resolved_dict",
    "validate",
]
