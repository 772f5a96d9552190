"""Worst-case search: the perturbation within a budget that maximises a degradation objective.

A search problem is a closed loop (a static ``RolloutConfig`` and a base ``Scenario``), one or
more perturbation spaces and an objective (a streaming metric of ``hyperjax.engine.metrics``). Each
space is searched in normalised coordinates ``u`` whose feasible set is a unit sphere, box or
ball, and maps ``u`` to Scenario leaves:

==============  =====================================  =========================================
space           feasible u (projection)                 perturbation
==============  =====================================  =========================================
x0              unit sphere (u / |u|)                  x0 = a * u (sphere a = r, ellipsoid a_i)
noise           box (clip) or ball (u min(1, 1/|u|))   measurement noise, piecewise constant on
                                                       its sample time: L-inf <= eps, or mean
                                                       power (1/T) int |n|^2 dt <= p
disturbance     box or ball                            matched input d(t) on its sample time:
                                                       L-inf <= delta, or int d^2 dt <= E^2
uncertainty     box (clip)                             dA = s * W * u (W the box half-widths),
                                                       input gain in [lo, hi]
==============  =====================================  =========================================

The signal spaces are per-block signals: the noise and input-disturbance channels of
``hyperjax.engine.channels`` read them from the Scenario leaves ``noise_table`` and
``input_disturbance_table`` in place of their random streams.

Searches: ``gradient_search`` (projected gradient ascent with optax, restarts batched by vmap,
deterministic from the seed), ``random_search`` (uniform on the extreme points of the budget
set: sphere, ball surface, box vertices) and ``cma_search`` (CMA-ES from the ``cma`` package,
each generation one batched forward call). Gradients need the exact V solver: on Remark 1's
solver ``gradient_search`` raises NotDifferentiableError.

Costs are counted in forward rollouts: a gradient evaluation costs its measured time relative
to a forward call of the same batch (``measure_gradient_cost``), rounded up.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from hyperjax.engine import channels as ch
from hyperjax.engine.metrics import Metrics
from hyperjax.engine.rollout import RolloutConfig, Scenario
from hyperjax.engine.simulator import program, shard_batch
from hyperjax.errors import InvalidParameterError, NotDifferentiableError

OBJECTIVES = ("soft_tail_max_norm", "time_above_eps", "integral_norm2")
SETS = ("sphere", "box", "ball")
# Scenario leaves the noise and input-disturbance channels read as block tables
NOISE_TABLE = ch.NOISE_TABLE
DISTURBANCE_TABLE = ch.INPUT_DISTURBANCE_TABLE
UNCERTAINTY_SCALE = "worstcase_uncertainty_scale"
SIGNAL_SCALE = "worstcase_signal_scale"  # multiplies the noise and disturbance bounds
# a projected iterate is inside the set up to this relative rounding
INSIDE_RTOL = 1e-12


# ---------------------------------------------------------------- perturbation spaces


def _flat_norm(u: jnp.ndarray) -> jnp.ndarray:
    return jnp.sqrt(jnp.sum(u * u))


@dataclass(frozen=True)
class Space:
    """A perturbation space in normalised coordinates u of shape ``shape``.

    Attributes:
        name: 'x0', 'noise', 'disturbance' or 'uncertainty'.
        shape: shape of u.
        set: 'sphere' (|u| = 1), 'box' (|u_i| <= 1) or 'ball' (|u| <= 1).
    """

    name: str
    shape: tuple[int, ...]
    set: str

    def project(self, u: jnp.ndarray) -> jnp.ndarray:
        """Return the Euclidean projection of u onto the feasible set."""
        if self.set == "box":
            return jnp.clip(u, -1.0, 1.0)
        r = _flat_norm(u)
        safe = jnp.where(r > 0, r, 1.0)
        if self.set == "sphere":
            # the projection of 0 is any point: take the first axis
            first = jnp.zeros_like(u).reshape(-1).at[0].set(1.0).reshape(u.shape)
            return jnp.where(r > 0, u / safe, first)
        return u * jnp.minimum(1.0, 1.0 / safe)

    def ascent_direction(self, g: jnp.ndarray) -> jnp.ndarray:
        """Return the steepest unit ascent direction in the set's own norm.

        Box (L-inf): sign(g), the projected-gradient step of Madry et al. (2018); sphere and
        ball (L2): g / |g|. Unit steps make the learning rate independent of the objective's
        scale (which spans decades between designs).
        """
        if self.set == "box":
            return jnp.sign(g)
        r = _flat_norm(g)
        return g / jnp.where(r > 0, r, 1.0)

    def sample(self, key: jax.Array) -> jnp.ndarray:
        """Return a random extreme point: uniform on the sphere / ball surface, a box vertex."""
        if self.set == "box":
            return jax.random.rademacher(key, self.shape, dtype=jnp.result_type(float))
        g = jax.random.normal(key, self.shape, dtype=jnp.result_type(float))
        return g / _flat_norm(g)

    def violation(self, u: np.ndarray) -> float:
        """Return how far u is outside the set (0 inside), for checks and tests."""
        u = np.asarray(u, dtype=float)
        if self.set == "box":
            return float(max(0.0, np.max(np.abs(u)) - 1.0))
        r = float(np.linalg.norm(u))
        return abs(r - 1.0) if self.set == "sphere" else max(0.0, r - 1.0)

    def apply(self, sc: Scenario, u: jnp.ndarray) -> Scenario:
        raise NotImplementedError


@dataclass(frozen=True)
class InitialState(Space):
    """x0 = semi_axes * u on the unit sphere: a sphere of radius r or an ellipsoid."""

    semi_axes: tuple[float, ...] = ()

    def apply(self, sc, u):
        return sc._replace(x0=jnp.asarray(self.semi_axes, dtype=u.dtype) * u)


@dataclass(frozen=True)
class _SignalTable(Space):
    """A signal given as a table of held blocks: the Scenario leaf ``table`` = scale * u, the
    scale from the bound times the base scenario's SIGNAL_SCALE."""

    table: ClassVar[str]
    scale: float = 0.0

    def apply(self, sc, u):
        scale = self.scale * sc.params[SIGNAL_SCALE]
        return sc._replace(params={**sc.params, self.table: scale * u})


@dataclass(frozen=True)
class NoiseSequence(_SignalTable):
    """Measurement noise [blocks, n], block = the noise sample time; scale from the bound."""

    table: ClassVar[str] = NOISE_TABLE


@dataclass(frozen=True)
class DisturbanceSequence(_SignalTable):
    """Matched input disturbance [blocks] (or [blocks, m]) on its sample time."""

    table: ClassVar[str] = DISTURBANCE_TABLE


@dataclass(frozen=True)
class UncertaintyBox(Space):
    """dA = s W * u[:n*n] and input gain 1 + s (mid - 1) + s half u[n*n] (s: the base
    scenario's scale): at s = 1 the gain spans [lo, hi], at s = 0 it is nominal (1) whatever
    the range, so that the scale measures the distance from the nominal plant for both."""

    box: tuple[tuple[float, ...], ...] = ()
    input_gain: tuple[float, float] | None = None

    def apply(self, sc, u):
        n = len(self.box)
        w = jnp.asarray(self.box, dtype=u.dtype)
        s = sc.params[UNCERTAINTY_SCALE]
        params = {**sc.params, "delta_A": sc.params["delta_A"] + s * w * u[: n * n].reshape(n, n)}
        if self.input_gain is not None:
            lo, hi = self.input_gain
            mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
            # about the nominal 1, not the range's middle: mid + s half u left s = 0 at mid
            gain = 1.0 + s * (mid - 1.0) + s * half * u[n * n]
            params["input_gain"] = sc.params["input_gain"] * gain
        return sc._replace(params=params)


def initial_state_space(semi_axes) -> InitialState:
    """Return the x0 space of a sphere (all semi-axes equal r) or an ellipsoid."""
    a = tuple(float(v) for v in semi_axes)
    if not a or any(not (math.isfinite(v) and v > 0) for v in a):
        raise InvalidParameterError(f"x0 semi-axes must be finite and > 0, got {semi_axes!r}")
    return InitialState("x0", (len(a),), "sphere", a)


def noise_space(bound: str, level: float, blocks: int, n: int) -> NoiseSequence:
    """Return the noise space: 'linf' (|n_i(t)| <= level) or 'power' (mean |n|^2 <= level)."""
    _check_bound("noise", bound, ("linf", "power"), level, blocks)
    if bound == "linf":
        return NoiseSequence("noise", (blocks, n), "box", float(level))
    # blocks of equal length: (1/T) int |n|^2 dt = |table|_F^2 / blocks
    return NoiseSequence("noise", (blocks, n), "ball", math.sqrt(level * blocks))


def disturbance_space(bound: str, level: float, blocks: int, block_seconds: float):
    """Return the disturbance space: 'linf' (|d(t)| <= level) or 'l2' (int d^2 dt <= level^2)."""
    _check_bound("disturbance", bound, ("linf", "l2"), level, blocks)
    if bound == "linf":
        return DisturbanceSequence("disturbance", (blocks,), "box", float(level))
    return DisturbanceSequence(
        "disturbance", (blocks,), "ball", float(level) / math.sqrt(block_seconds)
    )


def uncertainty_space(box, input_gain=None) -> UncertaintyBox:
    """Return the uncertainty box space: half-widths box [n, n], optional input gain range."""
    w = np.asarray(box, dtype=float)
    if w.ndim != 2 or w.shape[0] != w.shape[1] or np.any(~np.isfinite(w)) or np.any(w < 0):
        raise InvalidParameterError(f"the uncertainty box must be [n, n] and >= 0, got {box!r}")
    n = w.shape[0]
    gain = None if input_gain is None else (float(input_gain[0]), float(input_gain[1]))
    if gain is not None and not 0 < gain[0] <= gain[1]:
        raise InvalidParameterError(f"input_gain must be [lo, hi] with 0 < lo <= hi, got {gain}")
    size = n * n + (1 if gain is not None else 0)
    return UncertaintyBox("uncertainty", (size,), "box", tuple(map(tuple, w.tolist())), gain)


def _check_bound(what, bound, allowed, level, blocks):
    if bound not in allowed:
        raise InvalidParameterError(f"{what} bound must be one of {allowed}, got {bound!r}")
    if not (math.isfinite(level) and level > 0):
        raise InvalidParameterError(f"{what} level must be finite and > 0, got {level!r}")
    if not isinstance(blocks, int) or blocks < 1:
        raise InvalidParameterError(f"{what} needs >= 1 signal blocks, got {blocks!r}")


# ---------------------------------------------------------------- problems


@dataclass(frozen=True)
class Problem:
    """A worst-case search problem's static part (hashable: one compile per problem).

    Attributes:
        config: the rollout settings (channels switched on for the searched spaces).
        spaces: the perturbation spaces searched together.
        objective: one of OBJECTIVES (time_above_eps uses config.eps[0]).
    """

    config: RolloutConfig
    spaces: tuple[Space, ...]
    objective: str = "soft_tail_max_norm"

    def __post_init__(self):
        if self.objective not in OBJECTIVES:
            raise InvalidParameterError(
                f"objective must be one of {OBJECTIVES}, got {self.objective!r}"
            )
        names = [s.name for s in self.spaces]
        if not names or len(set(names)) != len(names):
            raise InvalidParameterError(f"give each space once, got {names}")
        if "noise" in names and not self.config.noise:
            raise InvalidParameterError("a noise search needs RolloutConfig(noise=True)")
        if "disturbance" in names and "input_disturbance" not in self.config.channels:
            raise InvalidParameterError(
                "a disturbance search needs the 'input_disturbance' channel on"
            )
        if "uncertainty" in names and "uncertainty" not in self.config.channels:
            raise InvalidParameterError("an uncertainty search needs the 'uncertainty' channel on")

    @property
    def differentiable(self) -> bool:
        return self.config.solver.differentiable

    def initial(self, key: jax.Array) -> dict[str, jnp.ndarray]:
        """Return one random extreme point u per space (the same sampler as random search)."""
        keys = jax.random.split(key, len(self.spaces))
        return {s.name: s.sample(k) for s, k in zip(self.spaces, keys, strict=True)}

    def project(self, u: dict) -> dict:
        return {s.name: s.project(u[s.name]) for s in self.spaces}

    def scenario(self, base: Scenario, u: dict) -> Scenario:
        sc = base
        for s in self.spaces:
            sc = s.apply(sc, u[s.name])
        return sc


def base_scenario(
    base: Scenario, problem: Problem, uncertainty_scale: float = 1.0, signal_scale: float = 1.0
) -> Scenario:
    """Return ``base`` with the leaves the searched spaces write (zero tables, the scales).

    The scales are dynamic leaves, so one compiled search serves every level: the box's
    (``uncertainty_scale``) and the signal bounds' (``signal_scale``, e.g. noise amplitudes).
    """
    f = base.x0.dtype
    params = dict(base.params)
    for s in problem.spaces:
        if s.name == "noise":
            params[NOISE_TABLE] = jnp.zeros(s.shape, f)
        elif s.name == "disturbance":
            params[DISTURBANCE_TABLE] = jnp.zeros(s.shape, f)
    params[UNCERTAINTY_SCALE] = jnp.asarray(uncertainty_scale, f)
    params[SIGNAL_SCALE] = jnp.asarray(signal_scale, f)
    return base._replace(params=params)


def objective_value(problem: Problem, metrics: Metrics) -> jnp.ndarray:
    """The search value of one rollout: its objective metric, +inf when it diverged."""
    value = getattr(metrics, problem.objective)
    if value.ndim == 1:
        value = value[0]
    return jnp.where(metrics.diverged, jnp.inf, value)


def _batch_metrics(problem: Problem, rollouts, base: Scenario, u: dict) -> Metrics:
    """Metrics [b] of the points u (leaves [b, ...]) through the batched rollout."""
    metrics, _ = rollouts(jax.vmap(lambda uu: problem.scenario(base, uu))(u))
    return metrics


def _batch_values(problem: Problem, rollouts, base: Scenario, u: dict) -> jnp.ndarray:
    metrics = _batch_metrics(problem, rollouts, base, u)
    return jax.vmap(lambda m: objective_value(problem, m))(metrics)


def _summed_values(problem: Problem, rollouts, u: dict, base: Scenario):
    """(sum of the values, values [b]): its gradient in u is each point's own gradient (the
    points are independent), the values come back as the auxiliary output."""
    values = _batch_values(problem, rollouts, base, u)
    return jnp.sum(values), values


@dataclass(frozen=True)
class _Bound:
    """One of the batched objectives above bound to a problem (hashable: one compile each)."""

    fn: object
    problem: Problem

    def __call__(self, rollouts, *args):
        return self.fn(self.problem, rollouts, *args)


class Evaluators(NamedTuple):
    """Compiled batched evaluators of one problem (u leaves with a leading batch axis)."""

    forward: object  # (base, u) -> values [b]
    gradient: object | None  # (base, u) -> (values [b], grads like u); None: not differentiable
    metrics: object  # (base, u) -> Metrics [b]


_EVALUATORS: dict[Problem, Evaluators] = {}


def evaluators(problem: Problem) -> Evaluators:
    """Return the compiled batched evaluators of a problem (one program each, per batch)."""
    if problem not in _EVALUATORS:
        config = problem.config
        values = program(config, _Bound(_batch_values, problem))
        batch_metrics = program(config, _Bound(_batch_metrics, problem))
        gradient = None

        # every batch of points is split over the devices (the points are independent, so a
        # point's value and gradient do not depend on the split)
        def forward(base, u, compiled=values):
            return compiled(base, shard_batch(u))

        def metrics(base, u, compiled=batch_metrics):
            return compiled(base, shard_batch(u))

        if problem.differentiable:
            summed = program(config, _Bound(_summed_values, problem), gradient=True, has_aux=True)

            def gradient(base, u, summed=summed):
                (_, values), grads = summed(shard_batch(u), base)
                return values, grads

        _EVALUATORS[problem] = Evaluators(forward, gradient, metrics)
    return _EVALUATORS[problem]


def _stack(points: list[dict]) -> dict:
    return {k: jnp.stack([p[k] for p in points]) for k in points[0]}


def restart_points(problem: Problem, seed: int, count: int, offset: int = 0) -> dict:
    """Return ``count`` random extreme points [count, ...], deterministic from (seed, index)."""
    root = jax.random.PRNGKey(seed)
    return _stack([problem.initial(jax.random.fold_in(root, offset + i)) for i in range(count)])


# ---------------------------------------------------------------- searches


@dataclass
class SearchResult:
    """Outcome of one search.

    Attributes:
        method: 'gradient', 'random' or 'cma'.
        values: [evaluations] objective at every evaluated point, in evaluation order.
        costs: [evaluations] cumulative cost in forward rollouts after each evaluation.
        restart: [evaluations] restart (gradient), batch (random) or generation (cma) index.
        best_u: the worst-case point found (u per space, no batch axis).
        best_value: its objective.
        restart_best: [restarts] best value of each restart (gradient) or batch (others).
    """

    method: str
    values: np.ndarray
    costs: np.ndarray
    restart: np.ndarray
    best_u: dict
    best_value: float
    restart_best: np.ndarray

    def best_so_far(self) -> np.ndarray:
        """[evaluations] running maximum of the values."""
        return np.maximum.accumulate(np.where(np.isnan(self.values), -np.inf, self.values))

    def cost_to_reach(self, value: float, rtol: float = 0.0) -> float:
        """Cost at which the running maximum first reaches value (1 - rtol); inf if never."""
        target = value - rtol * abs(value)
        hit = np.flatnonzero(self.best_so_far() >= target)
        return float(self.costs[hit[0]]) if hit.size else math.inf


def _sanitise(g):
    # a diverged trajectory's value is +inf (constant): its gradient, possibly NaN, carries nothing
    return jax.tree_util.tree_map(lambda a: jnp.where(jnp.isfinite(a), a, 0.0), g)


def gradient_search(
    problem: Problem,
    base: Scenario,
    *,
    restarts: int,
    iterations: int,
    learning_rate: float = 1.0,
    optimizer: str = "sgd",
    seed: int = 0,
    gradient_cost: float = 1.0,
    on_iterate=None,
) -> SearchResult:
    """Projected gradient ascent from ``restarts`` random extreme points, batched by vmap.

    Every iterate is the projection of an optax step onto the feasible set, so it lies inside
    the budget. Deterministic from the seed.

    Args:
        problem: the search problem (its solver must be the exact one).
        base: the base scenario (``base_scenario``), no batch axis.
        restarts: number of restarts (the vmapped batch).
        iterations: gradient evaluations per restart; one forward evaluation of the last iterate
            follows.
        learning_rate: initial step in normalised units (the sets have radius 1), cosine
            decay to 1% of it over the iterations.
        optimizer: 'sgd' (steps along the unit ascent direction) or 'adam' (optax).
        seed: seed of the restart points.
        gradient_cost: cost of one gradient evaluation in forward rollouts.
        on_iterate: optional callback(u batch) after each projection (tests use it).
    Returns:
        SearchResult with values [restarts * (iterations + 1)].

    Example:
        >>> res = gradient_search(problem, base, restarts=8, iterations=30)  # doctest: +SKIP
    """
    if not problem.differentiable:
        raise NotDifferentiableError(
            "gradient search needs the exact V solver: Remark 1's solver has no derivative; "
            "use random_search or cma_search on it"
        )
    if optimizer not in ("adam", "sgd"):
        raise InvalidParameterError(f"optimizer must be 'adam' or 'sgd', got {optimizer!r}")
    ev = evaluators(problem)
    # cosine decay to 1% over the run: large early steps explore, small late ones settle
    schedule = optax.cosine_decay_schedule(learning_rate, max(iterations, 1), alpha=0.01)
    opt = optax.adam(schedule) if optimizer == "adam" else optax.sgd(schedule)
    u = restart_points(problem, seed, restarts)
    state = jax.vmap(opt.init)(u)

    def direction(g):
        # optax minimises: the descent direction is minus each space's steepest ascent
        return {s.name: -s.ascent_direction(g[s.name]) for s in problem.spaces}

    @jax.jit
    def ascend(u, state, g):
        # one optax step along the ascent directions, then each restart projected onto its set
        updates, state = jax.vmap(opt.update)(jax.vmap(direction)(g), state, u)
        u = optax.apply_updates(u, updates)
        return jax.vmap(problem.project)(u), state

    values, costs, restart_ix = [], [], []
    best_value, best_u = -math.inf, None
    spent = 0.0
    for it in range(iterations + 1):
        if it < iterations:
            v, g = ev.gradient(base, u)
            spent_each = gradient_cost
        else:
            v, g = ev.forward(base, u), None
            spent_each = 1.0
        v = np.asarray(v)
        for r in range(restarts):
            spent += spent_each
            values.append(v[r])
            costs.append(spent)
            restart_ix.append(r)
        i = int(np.argmax(np.where(np.isnan(v), -np.inf, v)))
        if v[i] > best_value:
            best_value, best_u = float(v[i]), jax.tree_util.tree_map(lambda a, i=i: a[i], u)
        if g is not None:
            u, state = ascend(u, state, _sanitise(g))
            if on_iterate is not None:
                on_iterate(u)
    values = np.asarray(values)
    per = values.reshape(iterations + 1, restarts)
    return SearchResult(
        "gradient",
        values,
        np.asarray(costs),
        np.asarray(restart_ix),
        best_u,
        best_value,
        np.max(np.where(np.isnan(per), -np.inf, per), axis=0),
    )


def random_search(
    problem: Problem, base: Scenario, *, budget: int, batch: int, seed: int = 0
) -> SearchResult:
    """Evaluate ``budget`` random extreme points of the budget set, ``batch`` per call.

    The points are those ``restart_points`` draws (offset past the gradient search's restarts
    when the seeds agree), so the search is deterministic from the seed.
    """
    ev = evaluators(problem)
    calls = max(1, math.ceil(budget / batch))
    values, costs, batch_ix, best_value, best_u = [], [], [], -math.inf, None
    for c in range(calls):
        u = restart_points(problem, seed, batch, offset=(c + 1) * 1_000_003)
        v = np.asarray(ev.forward(base, u))
        take = min(batch, budget - c * batch)
        values.extend(v[:take])
        batch_ix.extend([c] * take)
        i = int(np.argmax(np.where(np.isnan(v[:take]), -np.inf, v[:take])))
        if v[i] > best_value:
            best_value, best_u = float(v[i]), jax.tree_util.tree_map(lambda a, i=i: a[i], u)
    values = np.asarray(values)
    costs = np.arange(1, len(values) + 1, dtype=float)
    batch_ix = np.asarray(batch_ix)
    restart_best = np.array([values[batch_ix == b].max() for b in np.unique(batch_ix)])
    return SearchResult("random", values, costs, batch_ix, best_u, best_value, restart_best)


def cma_search(
    problem: Problem,
    base: Scenario,
    *,
    budget: int,
    batch: int,
    seed: int = 0,
    sigma0: float = 0.3,
) -> SearchResult:
    """CMA-ES (``cma``) on the stacked coordinates u; candidates are projected before use.

    Each generation's population (a multiple of ``batch``) is one or more batched forward
    calls; CMA sees the projected point's value (a feasible repair, no penalty term).
    """
    import cma

    ev = evaluators(problem)
    sizes = [int(np.prod(s.shape)) for s in problem.spaces]
    dim = sum(sizes)
    x0 = restart_points(problem, seed, 1)
    start = np.concatenate([np.asarray(x0[s.name][0]).reshape(-1) for s in problem.spaces])
    popsize = max(batch, 4 + int(3 * math.log(dim)))
    popsize = batch * math.ceil(popsize / batch)
    es = cma.CMAEvolutionStrategy(
        start,
        sigma0,
        {"popsize": popsize, "seed": seed + 1, "verbose": -9, "maxfevals": budget},
    )

    def unflatten(x):
        out, at = {}, 0
        for s, size in zip(problem.spaces, sizes, strict=True):
            out[s.name] = jnp.asarray(x[:, at : at + size].reshape(len(x), *s.shape))
            at += size
        return out

    values, gen_ix, best_value, best_u, g = [], [], -math.inf, None, 0
    while len(values) < budget:
        xs = np.asarray(es.ask())
        u = jax.vmap(problem.project)(unflatten(xs))
        v = np.concatenate(
            [
                np.asarray(
                    ev.forward(base, jax.tree_util.tree_map(lambda a, i=i: a[i : i + batch], u))
                )
                for i in range(0, popsize, batch)
            ]
        )
        take = min(popsize, budget - len(values))
        values.extend(v[:take])
        gen_ix.extend([g] * take)
        i = int(np.argmax(np.where(np.isnan(v[:take]), -np.inf, v[:take])))
        if v[i] > best_value:
            best_value, best_u = float(v[i]), jax.tree_util.tree_map(lambda a, i=i: a[i], u)
        # cma minimises; a diverged candidate (+inf) is the best, given a large finite value
        es.tell(list(xs), list(-np.minimum(np.nan_to_num(v, nan=-1e300), 1e300)))
        g += 1
    values = np.asarray(values)
    gen_ix = np.asarray(gen_ix)
    restart_best = np.array([values[gen_ix == b].max() for b in np.unique(gen_ix)])
    costs = np.arange(1, len(values) + 1, dtype=float)
    return SearchResult("cma", values, costs, gen_ix, best_u, best_value, restart_best)


def measure_gradient_cost(
    problem: Problem, base: Scenario, batch: int, repeats: int = 7, seed: int = 0
) -> tuple[float, float, float]:
    """Return (gradient / forward time ratio, forward s, gradient s) on one batch, compiled first.

    Forward and gradient calls alternate and the ratio is the median of the pairs' ratios, so
    load from other processes that changes during the measurement affects both sides alike.
    """
    ev = evaluators(problem)
    u = restart_points(problem, seed, batch)
    jax.block_until_ready(ev.forward(base, u))
    jax.block_until_ready(ev.gradient(base, u))

    def timed(fn):
        t = time.perf_counter()
        jax.block_until_ready(fn(base, u))
        return time.perf_counter() - t

    pairs = [(timed(ev.forward), timed(ev.gradient)) for _ in range(repeats)]
    t_f = float(np.median([f for f, _ in pairs]))
    t_g = float(np.median([g for _, g in pairs]))
    return float(np.median([g / f for f, g in pairs])), t_f, t_g


__all__ = [
    "DISTURBANCE_TABLE",
    "NOISE_TABLE",
    "OBJECTIVES",
    "SIGNAL_SCALE",
    "UNCERTAINTY_SCALE",
    "DisturbanceSequence",
    "Evaluators",
    "InitialState",
    "NoiseSequence",
    "Problem",
    "SearchResult",
    "Space",
    "UncertaintyBox",
    "base_scenario",
    "cma_search",
    "disturbance_space",
    "evaluators",
    "gradient_search",
    "initial_state_space",
    "measure_gradient_cost",
    "noise_space",
    "objective_value",
    "random_search",
    "restart_points",
    "uncertainty_space",
]
