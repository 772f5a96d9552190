"""Streaming metrics of a rollout: one ``MetricSpec`` per metric, the single definition.

Each spec holds the metric's initial value, its per-step update (from a ``StepView`` of the
step just taken), its finalisation after the scan, whether and how it can be differentiated,
and its title and unit. The scan carry (``Metrics``), ``batch.metrics_frame``, the CSV columns,
the report labels, the degradation tables' metric list and the gradient whitelist are all
derived from ``METRICS``: adding a metric is one entry here (plus its numpy reference
counterpart in ``hyperjax.analysis.reference``).

``OPTIONAL_METRICS`` are computed only when a run asks for them by name
(``RolloutConfig.metrics``, a study's ``metrics.optional`` list): a metric not asked for is
not in the carry, so the default program and its CSV columns stay what they are without them.

Updates happen only while the trajectory is live (not diverged); ``StepView.live`` is that
flag, and each update decides with ``jnp.where`` so that the batch stays branch-free.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.errors import InvalidParameterError

# soft max of |x| over the tail: power mean of order 32 (within 2% of the max for a decay
# of e^-1 over the tail window); smooth first passage: logistic width 0.25 in ln |x|, i.e.
# sigmoid(4 ln(|x| / eps)) = r^4 / (1 + r^4) with r = |x| / eps
SOFT_MAX_POWER = 32.0
SMOOTH_PASSAGE_POWER = 4
SMOOTH_PASSAGE_WIDTH = 1.0 / SMOOTH_PASSAGE_POWER
# r^4 / (1 + r^4) is 1 to the last bit beyond r = 1e4 in float64 (1e2 in float32); capping r
# at 1e8 keeps r^4 finite in both (no inf / inf) and its derivative 0 there
_PASSAGE_RATIO_CAP = 1e8
# |x| at or below this is numerical zero (zero_time): far below any eps a study sets, far above
# float64's smallest normal (2.2e-308), so only a collapse to the origin passes it
ZERO_THRESHOLD = 1e-30


class InitView(NamedTuple):
    """What the initial values may depend on: |x0|, the eps thresholds, the dtype's zero, x0."""

    norm0: jnp.ndarray
    eps: jnp.ndarray
    zero: jnp.ndarray
    x0: jnp.ndarray | None = None


class StepView(NamedTuple):
    """The step just taken, as the metric updates see it.

    k: step index; t_next: time at its end; dt; live: not diverged (after this step);
    newly: diverged in this step; diverged: flag after it; in_tail: the step ends in the tail
    window; norm_prev / norm_next: |x| at the start / end (norm_next held at the last live
    value); u: applied control [] or [m]; u_prev: the previous live applied control;
    is_sample: a V update happened; log_v: ln V computed at this update; eps: thresholds;
    at_floor: the held V is at its solver's floor Vmin after this step (always False for a
    solver without a floor); log_gain: ln l of the held gain level; estimate_error: x_hat - x
    [n] at the start of the step (an observer's error; None under state feedback).
    """

    k: jnp.ndarray
    t_next: jnp.ndarray
    dt: float
    live: jnp.ndarray
    newly: jnp.ndarray
    diverged: jnp.ndarray
    in_tail: jnp.ndarray
    norm_prev: jnp.ndarray
    norm_next: jnp.ndarray
    u: jnp.ndarray
    u_prev: jnp.ndarray
    is_sample: jnp.ndarray
    log_v: jnp.ndarray
    eps: jnp.ndarray
    at_floor: jnp.ndarray
    log_gain: jnp.ndarray
    estimate_error: jnp.ndarray | None = None
    x_next: jnp.ndarray | None = None


class FinalView(NamedTuple):
    """What finalisation may use: the tail window's and the run's lengths in steps, dt [s]."""

    tail_steps: int
    steps: int
    dt: float


@dataclass(frozen=True)
class MetricSpec:
    """One streaming metric.

    Attributes:
        name: field of Metrics and CSV column (per-eps metrics get one column per threshold).
        title: label in reports; unit: its unit ('' for none).
        init: InitView -> initial carry value.
        update: (value, StepView) -> value after the step.
        finalize: (value, FinalView) -> reported value (default: as carried).
        per_eps: one entry per eps threshold ([len(eps)]).
        gradient: 'smooth', 'kinked' (subgradient of the active step) or None (refused).
        degradation: position in the degradation tables and HE/FT ratios (1 first; 0: not
            part of them).
        statistic: summarised (median, p90, max) in summary.csv.
        per_state: one entry per state component ([n]; columns name_x1 .. name_xn).
        state_norm: a norm of the state, numerical zero at or below ZERO_THRESHOLD (two such
            medians have no meaningful ratio).
    """

    name: str
    title: str
    unit: str
    init: Callable[[InitView], jnp.ndarray]
    update: Callable[[jnp.ndarray, StepView], jnp.ndarray]
    finalize: Callable[[jnp.ndarray, FinalView], jnp.ndarray] | None = None
    per_eps: bool = False
    gradient: str | None = None
    degradation: int = 0
    statistic: bool = True
    per_state: bool = False
    state_norm: bool = False


def _u_max_abs(u):
    return jnp.max(jnp.abs(u))


def _u_abs_sum(du):
    return jnp.sum(jnp.abs(du))


def _above_eps(norm, eps):
    """Return sigmoid(ln(norm / eps) / SMOOTH_PASSAGE_WIDTH) as r^p / (1 + r^p), r = norm / eps.

    The same logistic without a log or an exp (p is an integer: multiplications), finite with
    a finite derivative for norm = 0 and for any norm / eps.
    """
    r_p = jnp.minimum(norm / eps, _PASSAGE_RATIO_CAP) ** SMOOTH_PASSAGE_POWER
    return r_p / (1.0 + r_p)


def _live_tail(v: StepView):
    return v.live & v.in_tail


def _only_in_tail(update):
    """Return ``update`` run only in the tail window, the value carried unchanged before it.

    in_tail depends on the step index alone, which a batch shares, so under vmap this stays
    a branch (not a select of both sides) and the other steps skip the update's log and exp.
    """

    def gated(m, v: StepView):
        return jax.lax.cond(v.in_tail, lambda mm: update(mm, v), lambda mm: mm, m)

    return gated


METRICS: tuple[MetricSpec, ...] = (
    MetricSpec(
        "final_norm",
        "final |x|",
        "",
        lambda i: i.norm0,
        lambda m, v: v.norm_next,
        gradient="smooth",
        state_norm=True,
    ),
    MetricSpec(
        "tail_max_norm",
        "tail max |x|",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(_live_tail(v), jnp.maximum(m, v.norm_next), m),
        gradient="kinked",
        degradation=2,
        state_norm=True,
    ),
    MetricSpec(
        "tail_rms_norm",
        "tail RMS |x|",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(_live_tail(v), m + v.norm_next**2, m),
        finalize=lambda m, f: jnp.sqrt(m / f.tail_steps),
        gradient="smooth",
        degradation=1,
        state_norm=True,
    ),
    MetricSpec(
        "first_hit_time",
        "first t with |x| <= eps",
        "s",
        lambda i: jnp.where(i.norm0 <= i.eps, 0.0, jnp.inf).astype(i.zero.dtype),
        lambda m, v: jnp.where(v.live & (v.norm_next <= v.eps) & jnp.isinf(m), v.t_next, m),
        per_eps=True,
    ),
    MetricSpec(
        "integral_norm2",
        "integral of |x|^2 dt",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(v.live, m + 0.5 * v.dt * (v.norm_prev**2 + v.norm_next**2), m),
        gradient="smooth",
        degradation=5,
    ),
    MetricSpec(
        "max_abs_u",
        "max |u|",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(v.live, jnp.maximum(m, _u_max_abs(v.u)), m),
        gradient="kinked",
        degradation=3,
    ),
    MetricSpec(
        "total_variation_u",
        "total variation of u",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(v.live & (v.k > 0), m + _u_abs_sum(v.u - v.u_prev), m),
        gradient="kinked",
        degradation=4,
    ),
    MetricSpec(
        "final_log_v",
        "final ln V",
        "",
        lambda i: jnp.full((), jnp.inf, dtype=i.zero.dtype),
        lambda m, v: jnp.where(v.live & v.is_sample, v.log_v, m),
        gradient="smooth",
    ),
    MetricSpec(
        "min_log_v",
        "min ln V",
        "",
        lambda i: jnp.full((), jnp.inf, dtype=i.zero.dtype),
        lambda m, v: jnp.minimum(m, jnp.where(v.live & v.is_sample, v.log_v, m)),
        gradient="kinked",
    ),
    MetricSpec(
        "diverged",
        "diverged",
        "",
        lambda i: jnp.zeros((), dtype=bool),
        lambda m, v: v.diverged,
        statistic=False,
    ),
    MetricSpec(
        "divergence_time",
        "divergence time",
        "s",
        lambda i: jnp.full((), jnp.inf, dtype=i.zero.dtype),
        lambda m, v: jnp.where(v.newly, v.t_next, m),
        statistic=False,
    ),
    MetricSpec(
        "soft_tail_max_norm",
        "soft tail max |x|",
        "",
        # running log-sum-exp of p ln|x| over the tail, turned into the power mean at the end
        lambda i: jnp.full((), -jnp.inf, dtype=i.zero.dtype),
        _only_in_tail(
            lambda m, v: jnp.where(
                _live_tail(v), jnp.logaddexp(m, SOFT_MAX_POWER * jnp.log(v.norm_next)), m
            )
        ),
        finalize=lambda m, f: jnp.exp((m - jnp.log(float(f.tail_steps))) / SOFT_MAX_POWER),
        gradient="smooth",
    ),
    MetricSpec(
        "time_above_eps",
        "smooth time with |x| > eps",
        "s",
        lambda i: jnp.zeros_like(i.eps),
        lambda m, v: jnp.where(
            v.live,
            m + v.dt * _above_eps(v.norm_next, v.eps),
            m,
        ),
        per_eps=True,
        gradient="smooth",
    ),
    # Remark 1's floor: when the held V first sits at Vmin, the gain l it leaves the controller
    # with, and the share of the run spent there (the regime in which an ILF controller is a
    # fixed-gain linear loop); inf / NaN / 0 for runs that never reach it and for exact V.
    MetricSpec(
        "floor_time",
        "time V reaches Vmin",
        "s",
        lambda i: jnp.full((), jnp.inf, dtype=i.zero.dtype),
        lambda m, v: jnp.where(v.live & v.at_floor & jnp.isinf(m), v.t_next, m),
    ),
    MetricSpec(
        "floor_gain",
        "gain l at Vmin",
        "",
        lambda i: jnp.full((), jnp.nan, dtype=i.zero.dtype),
        lambda m, v: jnp.where(v.live & v.at_floor & jnp.isnan(m), jnp.exp(v.log_gain), m),
    ),
    MetricSpec(
        "floor_fraction",
        "fraction of the run at Vmin",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(v.live & v.at_floor, m + 1.0, m),
        finalize=lambda m, f: m / f.steps,
    ),
)


# An observer's error x_hat - x per component, in the tail window (runs whose estimator
# observes only: a state-feedback run's CSV has no such columns).
ESTIMATION_METRICS: tuple[MetricSpec, ...] = (
    MetricSpec(
        "estimation_tail_max",
        "tail max |x_hat_i - x_i|",
        "",
        lambda i: jnp.zeros_like(i.x0),
        lambda m, v: jnp.where(_live_tail(v), jnp.maximum(m, jnp.abs(v.estimate_error)), m),
        per_state=True,
    ),
    MetricSpec(
        "estimation_tail_rms",
        "tail RMS of x_hat_i - x_i",
        "",
        lambda i: jnp.zeros_like(i.x0),
        lambda m, v: jnp.where(_live_tail(v), m + v.estimate_error**2, m),
        finalize=lambda m, f: jnp.sqrt(m / f.tail_steps),
        per_state=True,
    ),
)

# Computed only when asked for by name (a digital implementation's chattering and residual
# set); not differentiated (gradient None: the gradient whitelists hold the default metrics).
OPTIONAL_METRICS: tuple[MetricSpec, ...] = (
    MetricSpec(
        "chattering_index",
        "tail total variation of u per second",
        "1/s",
        lambda i: i.zero,
        # the first tail step counts the jump from the control before the window
        lambda m, v: jnp.where(_live_tail(v), m + _u_abs_sum(v.u - v.u_prev), m),
        finalize=lambda m, f: m / (f.tail_steps * f.dt),
    ),
    MetricSpec(
        "tail_amplitude",
        "tail max |x_i|",
        "",
        lambda i: jnp.zeros_like(i.x0),
        lambda m, v: jnp.where(_live_tail(v), jnp.maximum(m, jnp.abs(v.x_next)), m),
        per_state=True,
    ),
    MetricSpec(
        "tail_max_abs_u",
        "tail max |u|",
        "",
        lambda i: i.zero,
        lambda m, v: jnp.where(_live_tail(v), jnp.maximum(m, _u_max_abs(v.u)), m),
    ),
    MetricSpec(
        "zero_time",
        f"first t with |x| <= {ZERO_THRESHOLD:g}",
        "s",
        lambda i: jnp.where(i.norm0 <= ZERO_THRESHOLD, 0.0, jnp.inf).astype(i.zero.dtype),
        lambda m, v: jnp.where(
            v.live & (v.norm_next <= ZERO_THRESHOLD) & jnp.isinf(m), v.t_next, m
        ),
    ),
)
OPTIONAL_METRIC_NAMES = tuple(s.name for s in OPTIONAL_METRICS)

METRIC_SPECS: dict[str, MetricSpec] = {
    s.name: s for s in METRICS + OPTIONAL_METRICS + ESTIMATION_METRICS
}


def check_optional(names) -> tuple[str, ...]:
    """Return optional metric names in registry order; refuse unknown ones, naming the valid.

    Example:
        >>> check_optional(["zero_time", "chattering_index"])
        ('chattering_index', 'zero_time')
    """
    if isinstance(names, str):  # a string would be read letter by letter
        raise InvalidParameterError(
            f"metrics must be a tuple of metric names, e.g. ({names!r},), got the string {names!r}"
        )
    names = tuple(names)
    unknown = [n for n in names if n not in OPTIONAL_METRIC_NAMES]
    if unknown:
        raise InvalidParameterError(
            f"unknown optional metrics {unknown}; the optional metrics are: "
            f"{', '.join(OPTIONAL_METRIC_NAMES)}"
        )
    return tuple(n for n in OPTIONAL_METRIC_NAMES if n in names)


def _metrics_type(specs: tuple[MetricSpec, ...]):
    cls = NamedTuple("Metrics", [(s.name, jnp.ndarray) for s in specs])
    cls.__doc__ = "Streaming metrics of one rollout (a leading batch axis for batches).\n\n" + (
        "\n".join(
            f"{s.name}: {s.title}{' [len(eps)]' if s.per_eps else ' [n]' if s.per_state else ''}"
            for s in specs
        )
    )
    return cls


Metrics = _metrics_type(METRICS)
ObservedMetrics = _metrics_type(METRICS + ESTIMATION_METRICS)
ObservedMetrics.__name__ = ObservedMetrics.__qualname__ = "ObservedMetrics"


# one carry type per set of metrics (the default two named above; others built once)
_TYPES = {
    tuple(s.name for s in METRICS): Metrics,
    tuple(s.name for s in METRICS + ESTIMATION_METRICS): ObservedMetrics,
}


def specs_for(observes: bool, optional: Sequence[str] = ()) -> tuple[MetricSpec, ...]:
    """Return the metrics of a run: METRICS, the optional ones asked for (registry order),
    and ESTIMATION_METRICS when an observer runs."""
    asked = check_optional(optional)
    extra = tuple(s for s in OPTIONAL_METRICS if s.name in asked)
    return METRICS + extra + (ESTIMATION_METRICS if observes else ())


def _type_for(specs: tuple[MetricSpec, ...]):
    names = tuple(s.name for s in specs)
    if names not in _TYPES:
        _TYPES[names] = _metrics_type(specs)
    return _TYPES[names]


METRIC_NAMES = tuple(s.name for s in METRICS)
SMOOTH_METRICS = tuple(s.name for s in METRICS if s.gradient == "smooth")
KINKED_METRICS = tuple(s.name for s in METRICS if s.gradient == "kinked")
DEGRADATION_METRICS = tuple(
    s.name for s in sorted((s for s in METRICS if s.degradation), key=lambda s: s.degradation)
)
STATE_NORM_METRICS = tuple(s.name for s in METRICS if s.state_norm)
METRIC_TITLES = {s.name: s.title for s in METRIC_SPECS.values()}


def initial(view: InitView, specs: tuple[MetricSpec, ...] = METRICS) -> Metrics:
    """Return the carry's initial metrics (``specs``: the run's, ``specs_for``)."""
    return _type_for(specs)(*(s.init(view) for s in specs))


def update(metrics: Metrics, view: StepView) -> Metrics:
    """Return the metrics after one step."""
    specs = [METRIC_SPECS[name] for name in metrics._fields]
    return type(metrics)(*(s.update(m, view) for s, m in zip(specs, metrics, strict=True)))


def finalize(metrics: Metrics, view: FinalView) -> Metrics:
    """Return the reported metrics from the carry's."""
    specs = [METRIC_SPECS[name] for name in metrics._fields]
    return type(metrics)(
        *(
            m if s.finalize is None else s.finalize(m, view)
            for s, m in zip(specs, metrics, strict=True)
        )
    )


def _spec_columns(s: MetricSpec, eps: Sequence[float], n: int) -> list[str]:
    if s.per_eps:
        return [f"{s.name}_{e:g}" for e in eps]
    if s.per_state:
        return [f"{s.name}_x{i + 1}" for i in range(n)]
    return [s.name]


def metric_columns(
    eps: Sequence[float],
    n: int = 0,
    *,
    observes: bool | None = None,
    optional: Sequence[str] = (),
) -> list[str]:
    """Return the CSV columns of the metrics, in order (per-eps metrics once per threshold,
    per-state ones once per component of the n states); ``observes`` (default n > 0) adds an
    observer's estimation metrics, ``optional`` the optional metrics asked for."""
    cols = []
    for s in specs_for(n > 0 if observes is None else observes, optional):
        cols.extend(_spec_columns(s, eps, n))
    return cols


def metrics_frame(metrics: Metrics, eps: Sequence[float]):
    """Return batched Metrics as a DataFrame, one column per metric (per-eps ones per eps,
    per-state ones per component)."""
    import pandas as pd

    cols = {}
    for name, values in zip(metrics._fields, metrics, strict=True):
        s = METRIC_SPECS[name]
        values = np.asarray(values)
        names = _spec_columns(s, eps, values.shape[-1] if s.per_state else 0)
        if s.per_eps or s.per_state:
            for j, c in enumerate(names):
                cols[c] = values[:, j]
        else:
            cols[s.name] = values
    return pd.DataFrame(cols)


__all__ = [
    "DEGRADATION_METRICS",
    "ESTIMATION_METRICS",
    "KINKED_METRICS",
    "METRICS",
    "METRIC_NAMES",
    "METRIC_SPECS",
    "METRIC_TITLES",
    "OPTIONAL_METRICS",
    "OPTIONAL_METRIC_NAMES",
    "SMOOTH_METRICS",
    "SMOOTH_PASSAGE_POWER",
    "SMOOTH_PASSAGE_WIDTH",
    "SOFT_MAX_POWER",
    "FinalView",
    "InitView",
    "MetricSpec",
    "Metrics",
    "ObservedMetrics",
    "StepView",
    "STATE_NORM_METRICS",
    "ZERO_THRESHOLD",
    "check_optional",
    "finalize",
    "initial",
    "metric_columns",
    "metrics_frame",
    "specs_for",
    "update",
]
