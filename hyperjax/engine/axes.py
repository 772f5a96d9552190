"""Swept axes: one registry entry per axis, from which everything else is derived.

An ``AxisSpec`` names an axis of the grid (its YAML key under ``grid:`` and its CSV column, in
physical units), the ``Scenario`` leaf it becomes (in steps for times), the channel it feeds,
its unit, validation bounds, its neutral value (no perturbation) and its baseline rule (which
level is "unperturbed" in the degradation tables), and its title in reports. From the registry
come the YAML schema of ``grid:`` (``hyperjax.studies.config``), the leaves of
``make_scenario`` and of grids (``hyperjax.engine.rollout``, ``hyperjax.engine.batch``), the
CSV columns and the degradation tables (``hyperjax.studies.stats``) and the report labels
(``hyperjax.studies.report``).

Adding an axis is one entry here plus the channel that reads its leaf
(``hyperjax.engine.channels``).

An axis may have a shape (``AxisSpec.shape``): each level is then a vector, one entry per
state ('state', n entries) or per measured output ('output', the entries of y = C x, or of the
state when the loop measures it). Its YAML levels are lists (``[[0, 1, 0], [0, 0, 1]]``), its
leaf is [batch, length], and its CSV columns are ``<name>_1 .. <name>_length``. A vector axis
is a context axis: its levels separate curves (a direction has no "larger").

Example:
    >>> AXES["delay"].leaf, AXES["delay"].unit
    ('delay_steps', 's')
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

INF = math.inf
# Hard bounds: no study means a level beyond these, and the floats of its rollout overflow.
MAX_GAIN_FACTOR = 1e6  # gain_scale, input_gain: K or B times a million
MAX_SIGNAL = 1e100  # a noise power, disturbance or quantum (|x|^2 overflows near 1e154)


@dataclass(frozen=True)
class Scales:
    """What a level is compared with to judge whether it is physically meaningful.

    Attributes:
        state: the largest |x0| of the grid (the state scale).
        horizon: simulation horizon [s].
        tail_window: the metrics' tail window [s].
        noise_sample_time: the shortest noise sample time t_c [s] (the largest variance P/t_c).
    """

    state: float
    horizon: float
    tail_window: float
    noise_sample_time: float


# a typical-range rule: (level, scales) -> why the level is far outside it, or None
Rule = Callable[[float, Scales], "str | None"]


def within(lo: float, hi: float) -> Rule:
    """A level far outside [lo, hi] (an absolute range) is to be distrusted."""

    def rule(level: float, scales: Scales) -> str | None:
        if lo <= level <= hi:
            return None
        return f"is outside the range [{lo:g}, {hi:g}] in which the design is meaningful"

    return rule


def noise_below_state(level: float, scales: Scales) -> str | None:
    """Measurement noise whose standard deviation sqrt(P / t_c) exceeds the state scale."""
    std = math.sqrt(level / scales.noise_sample_time)
    if std <= scales.state or scales.state <= 0:  # x0 = 0: no state scale to compare with
        return None
    return (
        f"gives a noise standard deviation sqrt(P / t_c) = {std:.3g} above the state scale "
        f"max |x0| = {scales.state:g}: the measurement is mostly noise"
    )


def quantum_below_state(level: float, scales: Scales) -> str | None:
    """A measurement quantum above the state scale reads every initial state as zero."""
    if level <= scales.state or scales.state <= 0:
        return None
    return f"is above the state scale max |x0| = {scales.state:g}: the measurement reads 0"


def before_tail(level: float, scales: Scales) -> str | None:
    """A delay that reaches into the tail window: the tail metrics see the open loop."""
    start = scales.horizon - scales.tail_window
    if level < start:
        return None
    return (
        f"reaches the tail window (it starts at {start:g} s): no delayed control acts before "
        "the tail metrics are taken"
    )


def within_tail(level: float, scales: Scales) -> str | None:
    """A period longer than the tail window: the tail metrics see at most one update."""
    if level <= scales.tail_window:
        return None
    return f"is longer than the tail window {scales.tail_window:g} s: the tail sees one update"


def settles(level: float, scales: Scales) -> str | None:
    """An actuator lag whose 5 time constants exceed the horizon has not settled in the run."""
    if 5 * level <= scales.horizon:
        return None
    return f"does not settle within the horizon {scales.horizon:g} s (5 tau > horizon)"


@dataclass(frozen=True)
class AxisSpec:
    """One swept axis.

    Attributes:
        name: YAML key under ``grid:`` and CSV column (physical units).
        leaf: the Scenario parameter it becomes (steps for times).
        title: short label for tables and plots.
        unit: 's' for times, '' otherwise, or a unit string for the report.
        time: seconds in YAML, a multiple of ``simulation.dt``; the leaf is an int32 step count.
        integer: the leaf is an int32 (every time axis is).
        neutral: leaf value of "no perturbation" (for times: in seconds; None means dt).
        ge, gt, le, lt: bounds on the YAML values (None: no bound); a level beyond them is
            refused (exit status 2): it makes no sense or overflows.
        typical: a level that is legal but far outside a physically meaningful range is
            flagged by this rule (a warning, also written in the report); None: no such range.
        allow_inf: +inf is a valid level (u_max = inf: no saturation).
        at_least_dt: a time that must be at least one step.
        baseline: the unperturbed level in degradation tables: 'min', 'max' or 'neutral'.
        perturbation: whether the axis gets a degradation table (else it is a context axis that
            separates curves, like the noise sample time).
        channel: the channel switched on (a static switch) when a level differs from neutral.
        always_column: written to results.csv even when the config leaves it at its default.
        steps_column: CSV column of the leaf in steps (times only).
        solvers: solver kinds the axis applies to (None: every one); others get NaN.
        description: one line for the schema.
        shape: None for a scalar axis; 'state' (a vector of n entries per level) or 'output'
            (one entry per measured output). Bounds then hold entry by entry.
        vector_neutral: the neutral level of a 'state' axis as a function of n; an 'output'
            axis's neutral leaf is the scalar ``neutral`` (the same for every output).
        nonzero: a vector level of all zeros is refused (a direction that points nowhere).
    """

    name: str
    leaf: str
    title: str
    unit: str = ""
    time: bool = False
    integer: bool = False
    neutral: float | None = 0.0
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    allow_inf: bool = False
    typical: Rule | None = None
    at_least_dt: bool = False
    baseline: str = "min"
    perturbation: bool = True
    channel: str | None = None
    always_column: bool = False
    steps_column: str | None = None
    solvers: tuple[str, ...] | None = None
    description: str = ""
    shape: str | None = None
    vector_neutral: Callable[[int], np.ndarray] | None = None
    nonzero: bool = False

    def __post_init__(self):
        if self.shape not in (None, "state", "output"):
            raise ValueError(f"axis {self.name}: shape must be None, 'state' or 'output'")
        if self.shape is not None and (self.time or self.integer or self.perturbation):
            raise ValueError(
                f"axis {self.name}: a vector axis is a real context axis (perturbation=False)"
            )
        if self.shape == "state" and self.vector_neutral is None:
            raise ValueError(f"axis {self.name}: a 'state' axis needs its vector_neutral(n)")

    @property
    def is_vector(self) -> bool:
        return self.shape is not None

    def neutral_vector(self, length: int) -> tuple[float, ...]:
        """The neutral level of a vector axis with ``length`` entries."""
        if self.vector_neutral is not None:
            return tuple(float(v) for v in self.vector_neutral(length))
        return (float(self.neutral),) * length

    def components(self, length: int) -> list[str]:
        """CSV columns of a vector axis: ``<name>_1 .. <name>_length``."""
        return [f"{self.name}_{i + 1}" for i in range(length)]

    def neutral_seconds(self, dt: float) -> float:
        """Return the neutral level in YAML units (times: None means dt)."""
        return dt if self.neutral is None else float(self.neutral)

    def leaf_value(self, level, dt: float):
        """Return the Scenario leaf value of one YAML level (times in steps; a vector level as
        a tuple of floats)."""
        if self.is_vector:
            return tuple(float(v) for v in level)
        if self.time:
            return int(round(level / dt))
        return int(level) if self.integer else float(level)

    def neutral_leaf(self, dt: float = 1.0):
        """Return the leaf value of no perturbation (times: None means one step)."""
        if self.time:
            return 1 if self.neutral is None else int(round(self.neutral / dt))
        if self.is_vector:  # a scalar for every entry ('output'); 'state': neutral_vector(n)
            return float(self.neutral)
        return self.leaf_value(self.neutral, dt)

    def leaf_dtype(self) -> str:
        return "int32" if (self.time or self.integer) else "float"

    def is_neutral(self, level, dt: float) -> bool:
        if self.is_vector:
            return self.leaf_value(level, dt) == self.neutral_vector(len(level))
        return self.leaf_value(level, dt) == self.neutral_leaf(dt)

    def baseline_of(self, levels) -> float | tuple | None:
        """Return the unperturbed level among ``levels`` (NaN entries ignored; a vector
        axis's first level, as a tuple)."""
        if self.is_vector:
            vals = [tuple(v) for v in levels if v is not None and not _isnan(v)]
            return vals[0] if vals else None
        vals = [float(v) for v in levels if v is not None and not _isnan(v)]
        if not vals:
            return None
        if self.baseline == "max":
            return max(vals)
        if self.baseline == "neutral":
            ref = 0.0 if self.neutral is None else float(self.neutral)
            return min(vals, key=lambda v: (abs(v - ref), v))
        return min(vals)

    def label(self) -> str:
        return f"{self.title} [{self.unit}]" if self.unit else self.title

    def warning(self, level: float, scales: Scales) -> str | None:
        """Why ``level`` is far outside the axis's meaningful range, or None."""
        if self.typical is None:
            return None
        why = self.typical(float(level), scales)
        unit = f" {self.unit}" if self.unit else ""
        return None if why is None else f"grid.{self.name} = {level:g}{unit} {why}"


def _isnan(v) -> bool:
    if isinstance(v, (tuple, list, np.ndarray)):
        return False
    try:
        return math.isnan(float(v))
    except (TypeError, ValueError):
        return False


def _signal_axes(prefix: str, what: str, channel: str, unit: str) -> list[AxisSpec]:
    """The signal kinds of a disturbance: constant, ramp, sinusoid, band-limited noise."""
    return [
        AxisSpec(
            prefix,
            prefix,
            f"{what} constant",
            unit,
            ge=-MAX_SIGNAL,
            le=MAX_SIGNAL,
            channel=channel,
            description=f"constant part of the {what} [{unit or '-'}]",
        ),
        AxisSpec(
            f"{prefix}_slope",
            f"{prefix}_slope",
            f"{what} ramp slope",
            f"{unit}/s" if unit else "1/s",
            ge=-MAX_SIGNAL,
            le=MAX_SIGNAL,
            channel=channel,
            description=f"slope of the {what}'s ramp, s t from t = 0 [{unit or '-'} per s]",
        ),
        AxisSpec(
            f"{prefix}_amplitude",
            f"{prefix}_amplitude",
            f"{what} sinusoid amplitude",
            unit,
            ge=0,
            le=MAX_SIGNAL,
            channel=channel,
            description=f"amplitude of the {what}'s sinusoid",
        ),
        AxisSpec(
            f"{prefix}_frequency",
            f"{prefix}_frequency",
            f"{what} frequency",
            "Hz",
            ge=0,
            neutral=1.0,
            baseline="neutral",
            perturbation=False,
            description=f"frequency of the {what}'s sinusoid [Hz]",
        ),
        AxisSpec(
            f"{prefix}_phase",
            f"{prefix}_phase",
            f"{what} phase",
            "rad",
            perturbation=False,
            description=f"phase of the {what}'s sinusoid [rad]",
        ),
        AxisSpec(
            f"{prefix}_noise_power",
            f"{prefix}_noise_power",
            f"{what} noise power",
            ge=0,
            le=MAX_SIGNAL,
            channel=channel,
            description=f"band-limited white noise power of the {what}",
        ),
        AxisSpec(
            f"{prefix}_noise_sample_time",
            f"{prefix}_noise_hold_steps",
            f"{what} noise sample time",
            "s",
            time=True,
            integer=True,
            neutral=None,
            gt=0,
            at_least_dt=True,
            perturbation=False,
            steps_column=f"{prefix}_noise_hold_steps",
            description=f"sample time of the {what}'s noise [s] (default dt)",
        ),
    ]


AXIS_LIST: tuple[AxisSpec, ...] = (
    AxisSpec(
        "noise_power",
        "noise_power",
        "noise power",
        ge=0,
        le=MAX_SIGNAL,
        typical=noise_below_state,
        channel="noise",
        always_column=True,
        description="measurement noise power (Simulink band-limited white noise)",
    ),
    AxisSpec(
        "noise_weights",
        "noise_weights",
        "noise weight per output",
        neutral=1.0,
        ge=0,
        le=MAX_GAIN_FACTOR,
        perturbation=False,
        shape="output",
        channel="noise",
        description="per-output factor on the measurement noise's standard deviation, one "
        "entry per measured output (the state's n entries under state feedback; default 1)",
    ),
    AxisSpec(
        "noise_sample_time",
        "noise_hold_steps",
        "noise sample time",
        "s",
        time=True,
        integer=True,
        neutral=None,
        gt=0,
        at_least_dt=True,
        perturbation=False,
        always_column=True,
        steps_column="noise_hold_steps",
        description="the noise's sample time t_c [s] (default dt)",
    ),
    AxisSpec(
        "delay",
        "delay_steps",
        "input delay",
        "s",
        time=True,
        integer=True,
        ge=0,
        typical=before_tail,
        channel="delay",
        always_column=True,
        steps_column="delay_steps",
        description="input delay [s]",
    ),
    AxisSpec(
        "sampling_period",
        "sample_steps",
        "sampling period",
        "s",
        time=True,
        integer=True,
        neutral=None,
        gt=0,
        typical=within_tail,
        at_least_dt=True,
        always_column=True,
        steps_column="sample_steps",
        description="V (or control) update period [s] (default dt)",
    ),
    AxisSpec(
        "v_min",
        "v_min",
        "paper solver floor Vmin",
        neutral=1e-6,
        gt=0,
        lt=1,
        always_column=True,
        solvers=("paper",),
        description="Remark 1's floor Vmin (paper solver only; default [1e-6])",
    ),
    AxisSpec(
        "sampling_jitter",
        "sampling_jitter",
        "sampling jitter",
        ge=0,
        lt=1,
        channel="sampling_jitter",
        description="jitter fraction j in [0, 1): intervals uniform in h (1 - j, 1 + j)",
    ),
    AxisSpec(
        "gain_scale",
        "gain_scale",
        "gain scale",
        neutral=1.0,
        gt=0,
        le=MAX_GAIN_FACTOR,
        typical=within(1e-2, 1e2),
        baseline="neutral",
        description="scalar multiplying the designed K",
    ),
    *_signal_axes("input_disturbance", "input disturbance", "input_disturbance", ""),
    *_signal_axes("state_disturbance", "state disturbance", "state_disturbance", ""),
    AxisSpec(
        "state_disturbance_direction",
        "state_disturbance_direction",
        "state disturbance direction",
        ge=-MAX_SIGNAL,
        le=MAX_SIGNAL,
        perturbation=False,
        shape="state",
        vector_neutral=lambda n: np.eye(n)[-1],
        nonzero=True,
        description="direction of the state disturbance w in x' = ... + direction w, "
        "n entries per level (default e_n)",
    ),
    AxisSpec(
        "uncertainty_scale",
        "delta_A",
        "model uncertainty scale",
        ge=0,
        le=MAX_SIGNAL,
        channel="uncertainty",
        description="scale of plant.uncertainty (delta_A and the sampled box) in A + dA",
    ),
    AxisSpec(
        "input_gain",
        "input_gain",
        "input gain",
        neutral=1.0,
        gt=0,
        le=MAX_GAIN_FACTOR,
        typical=within(1e-2, 1e2),
        baseline="neutral",
        channel="uncertainty",
        description="input-gain uncertainty: the plant's B is multiplied by this",
    ),
    AxisSpec(
        "u_max",
        "u_max",
        "saturation u_max",
        neutral=INF,
        gt=0,
        allow_inf=True,
        baseline="max",
        channel="saturation",
        description="actuator saturation |u| <= u_max (.inf: none)",
    ),
    AxisSpec(
        "quantization_y",
        "quantization_y",
        "measurement quantum q_y",
        ge=0,
        le=MAX_SIGNAL,
        typical=quantum_below_state,
        channel="quantization_y",
        description="uniform quantiser step of the measurement (0: none)",
    ),
    AxisSpec(
        "quantization_u",
        "quantization_u",
        "control quantum q_u",
        ge=0,
        le=MAX_SIGNAL,
        channel="quantization_u",
        description="uniform quantiser step of the control (0: none)",
    ),
    AxisSpec(
        "actuator_lag",
        "actuator_lag",
        "actuator time constant",
        "s",
        ge=0,
        le=MAX_SIGNAL,
        typical=settles,
        channel="actuator_lag",
        description="first-order actuator tau_a u_a' = u - u_a [s] (0: none)",
    ),
    AxisSpec(
        "estimate_fraction",
        "estimate_fraction",
        "initial estimate z0 / x0",
        ge=-1e3,
        le=1e3,
        typical=within(-1e1, 1e1),
        perturbation=False,
        description="an observer's initial estimate z0 = estimate_fraction * x0 (0: zero)",
    ),
)

AXES: dict[str, AxisSpec] = {a.name: a for a in AXIS_LIST}
AXES_BY_LEAF: dict[str, AxisSpec] = {a.leaf: a for a in AXIS_LIST}


@dataclass(frozen=True)
class StaticAxis:
    """An axis that is a static choice (a compiled program each), not a Scenario leaf."""

    name: str
    title: str
    baseline: str = "max"
    unit: str = ""

    def baseline_of(self, levels) -> float | None:
        vals = [float(v) for v in levels if v is not None and not _isnan(v)]
        if not vals:
            return None
        return max(vals) if self.baseline == "max" else min(vals)

    def label(self) -> str:
        return self.title


# more STEPs per update is closer to the exact V, so the unperturbed level is the maximum
STATIC_AXES: dict[str, StaticAxis] = {
    "steps_per_update": StaticAxis("steps_per_update", "paper solver STEPs per update", "max"),
}


def worst_level(axis: str, levels) -> float:
    """The level farthest from the axis's baseline (its spec's rule: min, max or neutral)."""
    spec, vals = axis_spec(axis), [float(v) for v in levels]
    if spec.baseline == "max":
        return min(vals)
    if spec.baseline == "neutral":
        return max(vals, key=lambda v: (abs(v - spec.neutral), v))
    return max(vals)


def perturbation_axes() -> tuple[str, ...]:
    """Axes with degradation tables, in report order (grid axes, then static ones)."""
    return (*(a.name for a in AXIS_LIST if a.perturbation), *STATIC_AXES)


def context_axes() -> tuple[str, ...]:
    """Grid axes that separate curves without being perturbations (sample times, ...)."""
    return tuple(a.name for a in AXIS_LIST if not a.perturbation)


def axis_spec(name: str) -> AxisSpec | StaticAxis:
    """Return the spec of a grid or static axis; KeyError names the known ones."""
    if name in AXES:
        return AXES[name]
    if name in STATIC_AXES:
        return STATIC_AXES[name]
    raise KeyError(f"unknown axis {name!r}; known: {', '.join([*AXES, *STATIC_AXES])}")


def axis_title(name: str) -> tuple[str, str]:
    """Return (title, unit) of an axis for reports (the name itself if unknown)."""
    try:
        spec = axis_spec(name)
    except KeyError:
        return name, ""
    return spec.title, getattr(spec, "unit", "")


@dataclass(frozen=True)
class UncertaintyModel:
    """plant.uncertainty: dA = scale * (delta_A + U(-box, box)), sampled per trajectory.

    The box sample is drawn from the trajectory's seed (numpy, so the numpy reference and the
    JAX rollout see the same matrix), independently of every noise stream.
    """

    delta_A: tuple[tuple[float, ...], ...] | None = None
    box: tuple[tuple[float, ...], ...] | None = None
    salt: int = field(default=0x0DA, repr=False)

    def sample(self, n: int, scale: float, seed: int) -> np.ndarray:
        """Return dA [n, n] for one trajectory."""
        dA = np.zeros((n, n))
        if self.delta_A is not None:
            dA += np.asarray(self.delta_A, dtype=np.float64)
        if self.box is not None:
            rng = np.random.default_rng([int(seed), self.salt])
            dA += np.asarray(self.box, dtype=np.float64) * rng.uniform(-1.0, 1.0, (n, n))
        return scale * dA


def leaf_defaults(n: int, dt: float = 1.0) -> dict[str, object]:
    """Return every Scenario parameter at its neutral value (a scenario with no perturbation)."""
    out: dict[str, object] = {}
    for a in AXIS_LIST:
        if a.leaf in ("gain_scale", "delta_A"):
            continue
        # an 'output' axis's neutral leaf is one scalar for every output (y's size is the
        # estimator's, not known here); a 'state' one is its vector of n entries
        out[a.leaf] = np.asarray(a.neutral_vector(n)) if a.shape == "state" else a.neutral_leaf(dt)
    out["delta_A"] = np.zeros((n, n))  # from uncertainty_scale and plant.uncertainty
    return out


def leaf_shapes(n: int, outputs: int | None = None) -> dict[str, tuple[tuple[int, ...], ...]]:
    """The shapes a single scenario's leaf may have: () for scalars, (n,) for 'state' axes,
    () or (outputs,) for 'output' axes (any length when ``outputs`` is None)."""
    out: dict[str, tuple] = {}
    for a in AXIS_LIST:
        if a.shape == "state":
            out[a.leaf] = ((n,),)
        elif a.shape == "output":
            out[a.leaf] = ((), (outputs if outputs is not None else -1,))
        else:
            out[a.leaf] = ((),)
    out["delta_A"] = ((n, n),)
    return out


def shape_matches(shape: tuple[int, ...], allowed) -> bool:
    """Whether ``shape`` is one of ``allowed`` (-1: any length)."""
    return any(
        len(shape) == len(a) and all(w in (-1, g) for g, w in zip(shape, a, strict=True))
        for a in allowed
    )


def shapes_text(allowed) -> str:
    """``allowed`` (from ``leaf_shapes``) for an error message: '[3] or [outputs]'."""
    return " or ".join(str(list(a)).replace("-1", "outputs") for a in allowed)


def vector_columns(name: str, columns) -> list[str]:
    """The component columns ``<name>_1 ..`` of a vector axis present in ``columns``."""
    out, i = [], 1
    while f"{name}_{i}" in columns:
        out.append(f"{name}_{i}")
        i += 1
    return out


def own_columns(name: str, columns) -> list[str]:
    """The columns of one axis present in ``columns``: a vector axis's components, a scalar
    axis's own column (without its steps column), or none."""
    if AXES[name].is_vector:
        return vector_columns(name, columns)
    return [name] if name in columns else []


def axis_column_names(names, lengths: dict[str, int] | None = None) -> list[str]:
    """CSV columns of the given axes: each axis, followed by its steps column for times; a
    vector axis is its components ``<name>_1 .. <name>_k`` (k from ``lengths``)."""
    cols = []
    for name in names:
        spec = AXES[name]
        if spec.is_vector:
            cols.extend(spec.components((lengths or {})[name]))
            continue
        cols.append(name)
        if spec.steps_column:
            cols.append(spec.steps_column)
    return cols


__all__ = [
    "MAX_GAIN_FACTOR",
    "MAX_SIGNAL",
    "Scales",
    "AXES",
    "AXES_BY_LEAF",
    "AXIS_LIST",
    "STATIC_AXES",
    "AxisSpec",
    "StaticAxis",
    "UncertaintyModel",
    "axis_column_names",
    "axis_spec",
    "axis_title",
    "context_axes",
    "leaf_defaults",
    "leaf_shapes",
    "own_columns",
    "perturbation_axes",
    "shape_matches",
    "shapes_text",
    "vector_columns",
    "worst_level",
]
