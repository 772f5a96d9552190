"""Exact gradients of batch robustness metrics with respect to design parameters.

A robustness objective is the mean (or another reduction) over a batch of rollouts of one
streaming metric, seen as a function of the parameters that a designer can move: the gain row
K, the homogeneity degree mu, Corollary 1's nu, a scalar gain scaling, the Lyapunov matrix P,
and the initial states x0. Derivatives go through the scan by JAX's autodiff and through the
exact V solver by its implicit-function rule; the paper solver refuses (NotDifferentiableError).

Metrics with kinks: ``max_abs_u``, ``tail_max_norm`` and ``min_log_v`` are maxima (a gradient is
a subgradient of the active step), ``total_variation_u`` has |.|; ``first_hit_time`` is
piecewise constant on the time grid, so it is refused in favour of its smooth variant
``time_above_eps``; use ``soft_tail_max_norm`` instead of ``tail_max_norm`` when tuning.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import partial

import jax.numpy as jnp

from hyperjax.engine.metrics import KINKED_METRICS as _KINKED
from hyperjax.engine.metrics import SMOOTH_METRICS as _SMOOTH
from hyperjax.engine.metrics import Metrics
from hyperjax.engine.rollout import RolloutConfig, Scenario
from hyperjax.engine.simulator import program, rollouts, shard_batch
from hyperjax.errors import InvalidParameterError, NotDifferentiableError

PARAMETERS = ("K", "mu", "nu", "gain_scale", "P", "x0")
# the gradient whitelist comes from the metric registry (MetricSpec.gradient)
SMOOTH_METRICS = _SMOOTH
KINKED_METRICS = _KINKED
REDUCTIONS = ("mean", "max", "log_mean")


def _check(config: RolloutConfig, metric: str, reduce: str, params: Mapping[str, object]) -> None:
    if not config.solver.differentiable:
        raise NotDifferentiableError(
            "gradients need the exact V solver: the paper solver (Remark 1) has no derivative; "
            "set the V solver to 'exact'"
        )
    if metric == "first_hit_time":
        raise NotDifferentiableError(
            "first_hit_time is piecewise constant on the time grid (zero gradient almost "
            "everywhere); use its smooth variant 'time_above_eps'"
        )
    if metric not in SMOOTH_METRICS + KINKED_METRICS:
        raise InvalidParameterError(
            f"metric {metric!r} cannot be differentiated; choose one of "
            f"{', '.join(SMOOTH_METRICS + KINKED_METRICS)}"
        )
    if reduce not in REDUCTIONS:
        raise InvalidParameterError(f"reduce must be one of {REDUCTIONS}, got {reduce!r}")
    unknown = sorted(set(params) - set(PARAMETERS))
    if unknown:
        raise InvalidParameterError(
            f"unknown parameters {unknown}; differentiable parameters are {', '.join(PARAMETERS)}"
        )


def with_parameters(scenarios: Scenario, params: Mapping[str, jnp.ndarray]) -> Scenario:
    """Return scenarios whose gains / x0 are replaced by ``params`` (broadcast over the batch).

    Args:
        scenarios: batched Scenario [b, ...].
        params: subset of {'K': [n], 'mu': [], 'nu': [], 'gain_scale': [], 'P': [n, n],
            'x0': [b, n] or [n]}; a leaf given without the batch axis is shared by all.
    """

    def batched(value, like):
        value = jnp.asarray(value, dtype=like.dtype)
        return value if value.shape == like.shape else jnp.broadcast_to(value, like.shape)

    gains = scenarios.gains._replace(
        **{k: batched(v, getattr(scenarios.gains, k)) for k, v in params.items() if k != "x0"}
    )
    x0 = batched(params["x0"], scenarios.x0) if "x0" in params else scenarios.x0
    return scenarios._replace(x0=x0, gains=gains)


def _reduce(values: jnp.ndarray, reduce: str) -> jnp.ndarray:
    if reduce == "mean":
        return jnp.mean(values)
    if reduce == "max":
        return jnp.max(values)
    return jnp.log(jnp.mean(values))


def robustness_objective(
    config: RolloutConfig,
    scenarios: Scenario,
    metric: str = "integral_norm2",
    *,
    reduce: str = "mean",
    eps_index: int = 0,
) -> Callable[[Mapping[str, jnp.ndarray]], jnp.ndarray]:
    """Return f(params) = reduce over the batch of ``metric``: a pure, differentiable function.

    Args:
        config: static rollout settings (set checkpoint_every for long horizons in reverse mode).
        scenarios: batched Scenario (the scenario set: x0, seeds, delays, noise, periods).
        metric: a Metrics field (see SMOOTH_METRICS and KINKED_METRICS).
        reduce: 'mean', 'max' or 'log_mean' over the batch.
        eps_index: which eps threshold, for the per-eps metric time_above_eps.
    Returns:
        f: dict of parameters (see with_parameters) -> [] objective.

    Example:
        >>> f = robustness_objective(cfg, scenarios, "integral_norm2")       # doctest: +SKIP
        >>> value, grads = jax.value_and_grad(f)({"K": K, "mu": 0.2})         # doctest: +SKIP
    """
    f = _objective_with_divergence(config, scenarios, metric, reduce, eps_index)
    return lambda params: f(params)[0]


@dataclass(frozen=True)
class _Objective:
    """objective(rollouts, params, scenarios) -> (value [], number diverged []): the reduced
    metric of the scenarios with ``params`` substituted (hashable: one compile per key)."""

    config: RolloutConfig
    metric: str
    reduce: str
    eps_index: int

    def __call__(self, rollouts, params, scenarios):
        _check(self.config, self.metric, self.reduce, params)
        metrics, _ = rollouts(with_parameters(scenarios, params))
        values = metrics[Metrics._fields.index(self.metric)]
        if values.ndim == 2:
            values = values[:, self.eps_index]
        return _reduce(values, self.reduce), jnp.sum(metrics.diverged)


def _objective_with_divergence(config, scenarios, metric, reduce, eps_index):
    """f(params) -> (objective, number of diverged trajectories), pure (for jax transforms)."""
    _check(config, metric, reduce, {})
    objective = _Objective(config, metric, reduce, eps_index)
    return lambda params: objective(partial(rollouts, config), params, scenarios)


def objective_value(
    config: RolloutConfig,
    scenarios: Scenario,
    params: Mapping[str, jnp.ndarray],
    metric: str = "integral_norm2",
    *,
    reduce: str = "mean",
    eps_index: int = 0,
) -> tuple[float, int]:
    """Return (objective, number of diverged trajectories) without a gradient (line searches)."""
    _check(config, metric, reduce, params)
    params = {k: jnp.asarray(v, dtype=jnp.result_type(float)) for k, v in params.items()}
    objective = _Objective(config, metric, reduce, eps_index)
    value, diverged = program(config, objective)(params, shard_batch(scenarios))
    return float(value), int(diverged)


def value_and_grad(
    config: RolloutConfig,
    scenarios: Scenario,
    params: Mapping[str, jnp.ndarray],
    metric: str = "integral_norm2",
    *,
    reduce: str = "mean",
    eps_index: int = 0,
) -> tuple[float, dict[str, jnp.ndarray], int]:
    """Return (objective, gradient dict, number of diverged trajectories), jitted once per shape.

    Example:
        >>> params = {"gain_scale": 1.0}
        >>> value, grads, n_div = value_and_grad(cfg, scenarios, params)  # doctest: +SKIP
    """
    _check(config, metric, reduce, params)
    params = {k: jnp.asarray(v, dtype=jnp.result_type(float)) for k, v in params.items()}
    objective = _Objective(config, metric, reduce, eps_index)
    compiled = program(config, objective, gradient=True, has_aux=True)
    (value, diverged), grads = compiled(params, shard_batch(scenarios))
    return float(value), dict(grads), int(diverged)


__all__ = [
    "KINKED_METRICS",
    "PARAMETERS",
    "objective_value",
    "SMOOTH_METRICS",
    "robustness_objective",
    "value_and_grad",
    "with_parameters",
]
