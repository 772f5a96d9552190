"""One closed-loop rollout as a single ``lax.scan``: the plant, the V solver, the feedback law
and the perturbation channels of ``hyperjax.engine.channels`` composed at named points of the step.

Timing of one step k (t_k = k dt), every branch written with ``jnp.where`` (vmap friendly):

1. measurement: ``y_k`` from x_k through the measurement channels (band-limited noise,
   quantiser);
2. sampling: at an update instant (periodic every ``sample_steps``, or jittered) the V solver
   updates from y_k and fixes the gain level (the sampled "V_i");
3. control: ``lyapunov`` sampling evaluates ``u(V_i, y(t))`` at the current measurement
   (only V is sampled, Proposition 1 / Corollary 2); ``zoh`` computes ``u(V_i, y(t_i))`` at the
   sampling instant and holds it (a digital controller);
4. actuator: the computed control passes the actuator channels (delay, quantiser, saturation,
   first-order lag) and becomes the applied control;
5. plant input and plant: disturbances are added (matched d to the input, w to the state) and
   the simulated plant (nominal, or perturbed per trajectory by the uncertainty channel) is
   integrated over [t_k, t_k+1] by ``euler`` (the input at t_k, Simulink ode1), ``rk4`` or
   ``exact``. Without a holding channel, with ``lyapunov`` sampling, on the chain, rk4 evaluates
   the feedback law at each stage (V and the noise sample held) and ``exact`` integrates the
   frozen linear loop ``z' = l^delta ((A + BK) z + BK D(l) n)`` in closed form. Otherwise
   (``zoh``, a delay line, or any channel that holds the input) the applied input is held over
   the step and rk4 / exact integrate ``x' = A x + B (u + d) + w`` with it (exact: the matrix
   exponential of the augmented block, ``hyperjax.core.plant``; the actuator lag's output
   u_a(t) is not constant over the step, and rk4 / exact add the closed-form response to its
   part beyond the held step mean, ``integrators.lag_response``). The loop is then
   sampled-data at dt, first order in dt against the continuous loop whatever the integrator;
6. divergence: a non-finite state or |x| > divergence_bound freezes the trajectory at its last
   finite state; its metrics stop accumulating there and it is flagged.

Metrics (``hyperjax.engine.metrics``) are streamed in the carry, so memory does not grow with the
horizon; traces are recorded every ``trace_every`` steps only when asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.core import integral as pi
from hyperjax.core.canonical import CanonicalForm, block_chain
from hyperjax.core.controllers import GainLevel, apply_level, controller, gain_level
from hyperjax.core.ilf import (
    Family,
    Gains,
    fold_sum,
    pow2_normalize,
    pow2_scale,
    with_blocks,
)
from hyperjax.core.plant import (
    LinearPlant,
    as_integer_array,
    as_real_array,
    chain,
    check_order,
    matvec,
)
from hyperjax.core.solvers import SOLVERS, ExactSolver, SolverState, VSolver
from hyperjax.engine import channels as ch
from hyperjax.engine import integrators as integ
from hyperjax.engine import metrics as mt
from hyperjax.engine.axes import (
    AXES_BY_LEAF,
    leaf_defaults,
    leaf_shapes,
    shape_matches,
    shapes_text,
)
from hyperjax.engine.estimators import ESTIMATORS, Estimator, MeasuredState
from hyperjax.engine.implementations import (
    IMPLEMENTATIONS,
    ControllerModel,
    discrete_model,
    implementation,
)
from hyperjax.engine.integrators import integrate_ode
from hyperjax.engine.metrics import Metrics
from hyperjax.errors import InvalidParameterError

INTEGRATORS = ("euler", "rk4", "exact")
# a canonical form whose residual on the config's plant exceeds this belongs to another plant
_CANONICAL_RTOL = 1e-8
SAMPLING_MODES = tuple(IMPLEMENTATIONS)


@dataclass(frozen=True)
class RolloutConfig:
    """Static settings of a rollout: everything that fixes a shape or a code path.

    Attributes:
        n: chain length (plant order).
        controller: feedback family.
        solver: V solver (ExactSolver or PaperSolver; static iteration counts).
        dt: integration step [s].
        steps: number of steps (horizon = steps * dt).
        integrator: 'euler', 'rk4' or 'exact'.
        sampling: the implementation (``hyperjax.engine.implementations``): 'lyapunov' (only
            V sampled), 'zoh' (explicit: control computed and held), 'semi_implicit' or
            'implicit' (the implicit discretisations, held), 'consistent' (HCS c_hpc, held;
            the chain only).
        max_delay_steps: size of the delay line; 0 disables it.
        noise: whether measurement noise is generated at all (False skips the PRNG).
        eps: thresholds for first-passage times of |x|.
        tail_steps: length of the tail window (last steps) for tail max / RMS of |x|.
        divergence_bound: |x| above this flags divergence.
        trace_every: record t, x, u, ln V every this many steps; 0 records nothing.
        checkpoint_every: for reverse-mode gradients, rematerialise the scan in segments of
            this many steps (memory ~ steps / segment + segment instead of steps); 0: off.
        plant: the simulated nominal plant (default: the chain of n integrators).
        canonical: None (the controller acts on the measurement y itself), or the plant's
            canonical form (``hyperjax.core.canonical``): the controller computes z = T^-1 y, the
            ILF law v = K(V) z with the block weights, and applies u = F z + G v to the plant.
        channels: the optional perturbation channels switched on (names from
            ``hyperjax.engine.channels.OPTIONAL_CHANNELS``; noise and delay have their own fields).
        estimator: what the controller is fed (``hyperjax.engine.estimators``; default the
            measured state).
        integral: integral action (``hyperjax.core.integral``): u = u_P + v, v' = u_i with
            conditional integration under saturation; the applied input is then held over
            each step (v enters like a matched input). False: the proportional law alone.
        metrics: the optional metrics computed besides the default ones (names from
            ``hyperjax.engine.metrics.OPTIONAL_METRICS``, kept in registry order); () computes
            the default set only.
    """

    n: int = 3
    controller: Family = Family.HYPEREXPONENTIAL
    solver: VSolver = field(default_factory=ExactSolver)
    dt: float = 1e-3
    steps: int = 2000
    integrator: str = "euler"
    sampling: str = "lyapunov"
    max_delay_steps: int = 0
    noise: bool = False
    eps: tuple[float, ...] = (1e-2, 1e-4, 1e-6)
    tail_steps: int = 100
    divergence_bound: float = 1e6
    trace_every: int = 0
    checkpoint_every: int = 0
    plant: LinearPlant | None = None
    channels: tuple[str, ...] = ()
    canonical: CanonicalForm | None = None
    estimator: Estimator = field(default_factory=MeasuredState)
    integral: bool = False
    metrics: tuple[str, ...] = ()

    def __post_init__(self):
        check_order(self.n)
        object.__setattr__(self, "metrics", mt.check_optional(self.metrics))
        if not isinstance(self.integral, bool):
            raise InvalidParameterError(f"integral must be True or False, got {self.integral!r}")
        if self.plant is None:
            object.__setattr__(self, "plant", chain(self.n))
        if not isinstance(self.plant, LinearPlant):
            raise InvalidParameterError(f"plant must be a LinearPlant, got {self.plant!r}")
        if self.plant.n != self.n:
            raise InvalidParameterError(
                f"the plant has order {self.plant.n} but n = {self.n}; make them agree"
            )
        if self.canonical is not None:
            cf = self.canonical
            if not isinstance(cf, CanonicalForm):
                raise InvalidParameterError(
                    f"canonical must be a hyperjax.core.canonical.CanonicalForm, got {cf!r}"
                )
            if cf.n != self.n or cf.m != self.plant.m:
                raise InvalidParameterError(
                    f"canonical is for n = {cf.n}, m = {cf.m}, but the plant has n = "
                    f"{self.n}, m = {self.plant.m}; build it with canonical_form(plant)"
                )
            if cf.residuals(self.plant.A, self.plant.B) > _CANONICAL_RTOL:
                raise InvalidParameterError(
                    "canonical is not the canonical form of this plant (residual "
                    f"{cf.residuals(self.plant.A, self.plant.B):.3g}); build it with "
                    "canonical_form(plant)"
                )
        if isinstance(self.channels, str):  # a string would be read letter by letter
            raise InvalidParameterError(
                f"channels must be a tuple of channel names, e.g. channels=({self.channels!r},),"
                f" got the string {self.channels!r}"
            )
        names = tuple(sorted(set(self.channels)))
        unknown = [c for c in names if c not in ch.OPTIONAL_CHANNELS]
        if unknown:
            raise InvalidParameterError(
                f"unknown channels {unknown}; known: {', '.join(ch.OPTIONAL_CHANNELS)}"
            )
        object.__setattr__(self, "channels", names)
        object.__setattr__(self, "controller", Family(self.controller))
        if not isinstance(self.solver, VSolver):
            raise InvalidParameterError(
                f"solver must be a V solver ({', '.join(s.__name__ for s in SOLVERS.values())}),"
                f" got {self.solver!r}"
            )
        if (
            isinstance(self.dt, bool)
            or not isinstance(self.dt, (int, float, np.floating, np.integer))
            or not (math.isfinite(self.dt) and self.dt > 0)
        ):
            raise InvalidParameterError(f"dt must be a finite step > 0 [s], got {self.dt!r}")
        for name in ("steps", "tail_steps", "max_delay_steps", "trace_every", "checkpoint_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InvalidParameterError(
                    f"{name} must be a whole number of steps (an int), got {value!r}"
                )
            object.__setattr__(self, name, int(value))
        if not isinstance(self.steps, int) or self.steps < 1:
            raise InvalidParameterError(f"steps must be an integer >= 1, got {self.steps!r}")
        if self.integrator not in INTEGRATORS:
            raise InvalidParameterError(
                f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}"
            )
        if self.sampling not in SAMPLING_MODES:
            raise InvalidParameterError(
                f"sampling must be one of {SAMPLING_MODES}, got {self.sampling!r}"
            )
        if implementation(self.sampling).solves_level and self.solver.has_floor:
            raise InvalidParameterError(
                f"the {self.sampling} implementation solves its own level equation at the "
                "predicted state, so it takes the exact V solver only; set the solver to "
                "ExactSolver()"
            )
        impl = implementation(self.sampling)
        if impl.needs_discrete and (self.canonical is not None or not self.plant.is_chain):
            raise InvalidParameterError(
                f"the {self.sampling} implementation uses the chain's held-input model (proven "
                "for SISO chains): it takes the chain of integrators only"
            )
        if impl.families is not None and self.controller not in impl.families:
            raise InvalidParameterError(
                f"the {self.sampling} implementation takes the controllers "
                f"{', '.join(impl.families)}, not {self.controller}"
            )
        if implementation(self.sampling).needs_model and (
            self.canonical is None and not self.plant.is_chain
        ):
            raise InvalidParameterError(
                f"the {self.sampling} implementation uses the controller's model, the chain or "
                "the plant's canonical form: pass canonical=canonical_form(plant)"
            )
        if not isinstance(self.estimator, Estimator):
            raise InvalidParameterError(
                f"estimator must be one of {', '.join(ESTIMATORS)} (a hyperjax Estimator), "
                f"got {self.estimator!r}"
            )
        self.estimator.check(self.plant)
        if not isinstance(self.max_delay_steps, int) or self.max_delay_steps < 0:
            raise InvalidParameterError(
                f"max_delay_steps must be an integer >= 0, got {self.max_delay_steps!r}"
            )
        if not 1 <= self.tail_steps <= self.steps:
            raise InvalidParameterError(
                f"tail_steps must lie in [1, steps={self.steps}] (tail window within the horizon), "
                f"got {self.tail_steps!r}"
            )
        if not isinstance(self.checkpoint_every, int) or self.checkpoint_every < 0:
            raise InvalidParameterError(
                f"checkpoint_every must be an integer >= 0, got {self.checkpoint_every!r}"
            )
        if self.checkpoint_every and self.trace_every:
            raise InvalidParameterError("checkpoint_every and trace_every cannot both be set")
        if not isinstance(self.trace_every, int) or self.trace_every < 0:
            raise InvalidParameterError(
                f"trace_every must be an integer >= 0, got {self.trace_every!r}"
            )
        eps = tuple(float(e) for e in self.eps)
        if not eps or any(not (math.isfinite(e) and e > 0) for e in eps):
            raise InvalidParameterError(
                f"eps must be a non-empty list of finite thresholds > 0, got {self.eps!r}"
            )
        object.__setattr__(self, "eps", eps)
        if isinstance(self.divergence_bound, bool) or not self.divergence_bound > 0:
            raise InvalidParameterError(
                f"divergence_bound must be > 0, got {self.divergence_bound!r}"
            )

    @property
    def horizon(self) -> float:
        """Simulated time steps * dt [s]."""
        return self.steps * self.dt

    @property
    def holds_input(self) -> bool:
        """Whether the applied input is held constant over each integration step.

        So it is under a held implementation (zoh, semi-implicit, implicit), with a delay line
        or any other holding channel, on a plant other than the chain (the frozen-loop
        closed form needs the chain's homogeneity), and with an observer (its estimate is
        updated once per step).
        """
        return (
            implementation(self.sampling).holds_input
            or self.estimator.observes
            or ch.holds_input(self)
            or not self.plant.is_chain
            or self.canonical is not None
            or self.integral
        )


class Scenario(NamedTuple):
    """Dynamic per-trajectory settings (array leaves; batch them with a leading axis).

    x0: [n] initial state; seed: [] int seed of every random stream of the trajectory;
    gains: Gains (P, K, mu, nu, gain_scale); params: {leaf name: array}, one leaf per axis of
    ``hyperjax.engine.axes`` (``noise_power``, ``delay_steps``, ``sample_steps``, ``v_min``,
    ``u_max``, ...; a vector axis's leaf is [n] or [outputs]) plus ``delta_A`` [n, n]. Every leaf
    is present (neutral when unused), so a scenario's structure does not depend on which
    channels are on. ``scenario.noise_power`` reads ``scenario.params["noise_power"]``.
    """

    x0: jnp.ndarray
    seed: jnp.ndarray
    gains: Gains
    params: dict

    def __getattr__(self, name):
        try:
            return self.params[name]
        except KeyError:
            raise AttributeError(f"Scenario has no field or parameter {name!r}") from None

    def replace_params(self, **values) -> Scenario:
        """Return a copy with some parameters replaced."""
        unknown = sorted(set(values) - set(self.params))
        if unknown:
            raise InvalidParameterError(f"unknown scenario parameters {unknown}")
        return self._replace(params={**self.params, **values})


def make_scenario(x0, gains: Gains, *, seed=0, **params) -> Scenario:
    """Build one Scenario from Python / numpy values (float64 under hyperjax's default).

    Args:
        x0: [n] initial state.
        gains: the design.
        seed: seed of the noise, jitter, disturbance and uncertainty streams.
        **params: leaf values by name (steps for times: ``delay_steps``, ``sample_steps``,
            ``noise_hold_steps``, ...); the others stay neutral (``hyperjax.engine.axes``).

    Example:
        >>> sc = make_scenario([1.0, 0, 0], gains, delay_steps=50, u_max=2.0)  # doctest: +SKIP
    """
    if not _traced(x0):
        x0 = as_real_array("x0", x0)
        if x0.ndim != 1 or x0.shape[0] < 2:
            raise InvalidParameterError(
                f"x0 must be one state [n] with n >= 2 entries, got shape {list(x0.shape)}"
            )
    x0 = jnp.asarray(x0, dtype=jnp.result_type(float))
    values = leaf_defaults(int(x0.shape[-1]))
    unknown = sorted(set(params) - set(values))
    if unknown:
        raise InvalidParameterError(
            f"unknown scenario parameters {unknown}; known: {', '.join(sorted(values))}"
        )
    if not _traced(seed):
        seed = as_integer_array("seed", seed, INT32_MIN, INT32_MAX)
        if seed.ndim != 0:
            raise InvalidParameterError(f"seed must be one whole number, got shape {seed.shape}")
    shapes = leaf_shapes(int(x0.shape[-1]))
    for name, value in params.items():
        got = tuple(np.shape(value))
        if not shape_matches(got, shapes[name]):
            raise InvalidParameterError(
                f"{name} must have shape {shapes_text(shapes[name])} for n = {x0.shape[-1]}, "
                f"got {list(got)}"
            )
    values.update(params)
    return Scenario(
        x0=x0,
        seed=jnp.asarray(seed, dtype=jnp.int32),
        gains=gains,
        params={k: as_leaf(k, v) for k, v in values.items()},
    )


# the range of the int32 leaves (seeds, step counts): beyond it a value would wrap or overflow
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def _traced(value) -> bool:
    # values inside jit / grad are checked where they were made, not here
    return isinstance(value, jax.core.Tracer)


def as_leaf(name: str, value) -> jnp.ndarray:
    """Return a parameter value as an array of its leaf dtype (int32 for step counts).

    Raises InvalidParameterError for text, complex numbers or ragged lists, and for a step
    count that is not a whole number in the int32 range (never truncated).
    """
    spec = AXES_BY_LEAF.get(name)
    integer = spec is not None and spec.leaf_dtype() == "int32"
    if not _traced(value):
        value = (
            as_integer_array(name, value, INT32_MIN, INT32_MAX)
            if integer
            else as_real_array(name, value)
        )
    if integer:
        return jnp.asarray(value, dtype=jnp.int32)
    return jnp.asarray(value, dtype=jnp.result_type(float))


class Trace(NamedTuple):
    """Decimated trace, sampled every trace_every steps.

    t: [m] time at the end of the step; x: [m, n] state there; u_applied / u_computed: [m]
    control applied during the step and computed at its start; log_v: [m] held ln V;
    noise: [m, n] measurement noise used during the step.
    """

    t: jnp.ndarray
    x: jnp.ndarray
    u_applied: jnp.ndarray
    u_computed: jnp.ndarray
    log_v: jnp.ndarray
    noise: jnp.ndarray


class _Carry(NamedTuple):
    x: jnp.ndarray
    solver: SolverState
    level: GainLevel
    u_held: jnp.ndarray
    u_prev: jnp.ndarray
    diverged: jnp.ndarray
    metrics: Metrics
    channels: tuple
    estimator: tuple
    integral: pi.IntegralState | tuple  # () without integral action


def _norm(x: jnp.ndarray) -> jnp.ndarray:
    """Return the Euclidean norm [] of x [n], scaled exactly by a power of two near max|x_i|."""
    # a reciprocal 1 / max|x_i| is subnormal above ~4.5e307 and read |x| there as 0
    x_hat, e = pow2_normalize(x)
    return pow2_scale(jnp.sqrt(fold_sum(x_hat * x_hat)), e)


def _controller_coordinates(config: RolloutConfig, f):
    """Return (to_z, plant_input): y -> z = T^-1 y and (z, v) -> u = F z + G v (or identities).

    Without a canonical form the controller's coordinates are the plant's: z = y, u = v.
    """
    cf = config.canonical
    if cf is None:
        return (lambda y: y), (lambda z, v: v)
    t_inv, F, G = (jnp.asarray(a, dtype=f) for a in (cf.T_inv, cf.F, cf.G))

    def plant_input(z, v):
        u = matvec(F, z) + matvec(G, jnp.reshape(v, (cf.m,)))
        return u[0] if jnp.ndim(v) == 0 else u

    return (lambda y: matvec(t_inv, y)), plant_input


def _controller_model(config: RolloutConfig, gains: Gains, sc: Scenario, f) -> ControllerModel:
    """Return the controller's model (M = A + B K of its (block) chain, ln h) for the implicit
    schemes; the nominal design model, whatever the simulated plant (uncertainty included)."""
    blocks = (config.n,) if config.canonical is None else config.canonical.indices
    A_c, B_c = (jnp.asarray(a, dtype=f) for a in block_chain(blocks))
    bk = gains.gain_scale * (gains.K[None, :] if gains.K.ndim == 1 else gains.K)
    log_h = jnp.log(sc.params["sample_steps"].astype(f) * config.dt)
    M = A_c + B_c @ bk
    discrete = None
    if implementation(config.sampling).needs_discrete:
        # the inner branch's weights: the chain's, for every family the scheme takes
        w = controller(config.controller).branch(jnp.zeros((), bool), gains)[0]
        discrete = discrete_model(A_c, B_c, M, gains.P, w, log_h)
    return ControllerModel(M, log_h, discrete)


def rollout(config: RolloutConfig, scenario: Scenario) -> tuple[Metrics, Trace | None]:
    """Simulate one closed loop; return its streaming Metrics and (if asked) a decimated Trace.

    Pure and un-jitted: batch it with ``hyperjax.engine.batch.simulate`` (one jit(vmap) boundary).

    Args:
        config: static settings.
        scenario: one trajectory's dynamic settings (x0: [n], scalars, gains, parameters).
    Returns:
        (Metrics with scalar leaves and first_hit_time [len(eps)], Trace or None).

    Example:
        >>> cfg = RolloutConfig(n=3, controller="hyperexponential", steps=1000)   # doctest: +SKIP
        >>> metrics, _ = rollout(cfg, make_scenario([1.0, 0, 0], gains))           # doctest: +SKIP
    """
    n, dt, family, solver = config.n, config.dt, config.controller, config.solver
    law, impl, estimator = controller(family), implementation(config.sampling), config.estimator
    gains = scenario.gains
    f = scenario.x0.dtype
    u_shape = () if gains.K.ndim == 1 else (gains.K.shape[0],)
    to_z, plant_input = _controller_coordinates(config, f)
    if config.canonical is not None:
        gains = with_blocks(gains, config.canonical.indices)  # the block form's weights
    ctx = ch.Context(dt, n, u_shape, f, config)
    eps = jnp.asarray(config.eps, dtype=f)
    tail_start = config.steps - config.tail_steps
    holds = config.holds_input
    has_floor = solver.has_floor and law.uses_v
    log_v_min = jnp.log(jnp.asarray(scenario.v_min, dtype=f))
    point = {p: ch.active(config, p) for p in ch.POINTS}
    # a channel whose state holds a transient the plant step integrates (the actuator lag)
    lag = next((c for c in point[ch.ACTUATOR] if c.has_transient), None)
    lagged = lag is not None
    sim = integ.simulated_plant(
        config,
        scenario,
        ctx,
        point[ch.PLANT],
        any(c.forces_state for c in point[ch.PLANT_INPUT]),
        lagged,
    )
    forced_input = any(c.forces_input for c in point[ch.PLANT_INPUT])
    model = _controller_model(config, gains, scenario, f) if impl.needs_model else None
    exact_frozen = config.integrator == "exact" and not holds
    if exact_frozen:
        loop = integ.frozen_loop(config, gains, f)
    order = [c for p in ch.POINTS[:-1] for c in point[p]]  # the plant point acts once, above
    index = {c.name: i for i, c in enumerate(order)}

    def through(channels, signal, states, new_states, k):
        for c in channels:
            signal, new_states[index[c.name]] = c.apply(
                states[index[c.name]], signal, scenario, ctx, k
            )
        return signal

    def hold(is_sample, new, old):
        return jax.tree_util.tree_map(lambda a, b: jnp.where(is_sample, a, b), new, old)

    C = None if config.plant.measures_state else jnp.asarray(config.plant.C, dtype=f)
    specs = mt.specs_for(estimator.observes, config.metrics)

    def step(carry: _Carry, k):
        states, new = carry.channels, list(carry.channels)
        output = carry.x if C is None else matvec(C, carry.x)
        meas = through(
            point[ch.MEASUREMENT],
            ch.Measurement(output, jnp.zeros(output.shape, f)),
            states,
            new,
            k,
        )
        y, noise = meas.y, meas.noise
        is_sample = through(point[ch.SAMPLING], jnp.zeros((), bool), states, new, k)
        x_hat, estimator_state = estimator.estimate(
            carry.estimator, y, carry.u_prev, scenario, ctx, k
        )
        z = to_z(x_hat)
        new_solver, log_v, outer, log_l = solver.solve(
            carry.solver, family, z, gains, scenario.v_min
        )
        new_level = gain_level(family, log_v, outer, gains, log_l)
        level = hold(is_sample, new_level, carry.level)
        solver_state = hold(is_sample, new_solver, carry.solver)
        # the law on the current z with the level held (at an update: the new level)
        impl_level, v, zeta = impl.control(level, z, gains, model, law)
        if config.integral:
            held_outer = jnp.where(is_sample, outer, carry.integral.outer)
            v = v + carry.integral.v
        u_now = plant_input(zeta, v)
        u_held = jnp.where(is_sample, u_now, carry.u_held)
        # held: computed at the update, kept until the next one (a digital controller)
        u_computed = u_held if impl.holds_input else u_now
        if impl.solves_level:
            # a scheme that solves for its own level (implicit) holds that one
            level = hold(is_sample, impl_level, carry.level)
        estimator_next = estimator.advance(estimator_state, y, u_computed, scenario, ctx, k)
        u_applied = through(point[ch.ACTUATOR], u_computed, states, new, k)
        integral = carry.integral
        if config.integral:
            integral = pi.integrate(
                carry.integral,
                level,
                held_outer,
                z,
                gains,
                law,
                u_computed,
                lambda u_i: plant_input(jnp.zeros_like(z), u_i),
                ch.input_limit(point[ch.ACTUATOR], scenario),
                dt,
            )
        forcing = through(
            point[ch.PLANT_INPUT],
            ch.PlantInput(jnp.zeros(u_shape, f), jnp.zeros((n,), f)),
            states,
            new,
            k,
        )

        x = carry.x
        if holds:
            u_plant = u_applied + forcing.d if forced_input else u_applied
            w = forcing.w if sim.gamma_w is not None else None
            # the lag's decaying part of this step (the plant sees u_a(t), not its mean)
            transient = new[index[lag.name]].transient if lagged else None
            x_next = integ.plant_step(config, sim, x, u_plant, w, transient)
        elif config.integrator == "euler":
            x_next = x + dt * config.plant.rhs(x, u_applied)
        elif config.integrator == "rk4":
            x_next = integ.rk4(
                lambda xx: config.plant.rhs(xx, apply_level(level, xx + noise, gains)), x, dt
            )
        else:
            # ln V = -inf (measured y = 0) means u = 0: the plant alone, as in apply_level
            x_next = jnp.where(
                jnp.isneginf(level.log_v),
                sim.phi @ x,
                integ.frozen_loop_step(x, noise, level, gains, loop, dt),
            )

        norm_next = _norm(x_next)
        bad = ~jnp.all(jnp.isfinite(x_next)) | (norm_next > config.divergence_bound)
        newly = bad & ~carry.diverged
        diverged = carry.diverged | bad
        live = ~diverged
        x_next = jnp.where(live, x_next, carry.x)
        norm_next = jnp.where(live, norm_next, carry.metrics.final_norm)
        t_next = (k + 1) * dt
        view = mt.StepView(
            k=k,
            t_next=t_next,
            dt=dt,
            live=live,
            newly=newly,
            diverged=diverged,
            in_tail=k >= tail_start,
            norm_prev=carry.metrics.final_norm,
            norm_next=norm_next,
            u=u_applied,
            u_prev=carry.u_prev,
            is_sample=is_sample,
            log_v=log_v,
            eps=eps,
            # finite: V = 0 (y = 0 exactly) is the origin, not the floor
            at_floor=(jnp.isfinite(level.log_v) & (level.log_v <= log_v_min))
            if has_floor
            else jnp.zeros((), bool),
            log_gain=level.s,
            estimate_error=(x_hat - carry.x) if estimator.observes else None,
            x_next=x_next,
        )
        u_ok = jnp.where(live, u_applied, carry.u_prev)
        new_carry = _Carry(
            x_next,
            solver_state,
            level,
            u_held,
            u_ok,
            diverged,
            mt.update(carry.metrics, view),
            tuple(new),
            estimator_next,
            integral,
        )
        return new_carry, (t_next, x_next, u_applied, u_computed, level.log_v, noise)

    x0 = scenario.x0
    zero = jnp.zeros((), dtype=f)
    init_state = solver.warm_start(solver.init(f), family, to_z(scenario.x0), gains)
    init_level = gain_level(family, zero, jnp.zeros((), dtype=bool), gains)
    carry = _Carry(
        x0,
        init_state,
        init_level,
        jnp.zeros(u_shape, dtype=f),
        jnp.zeros(u_shape, dtype=f),
        jnp.zeros((), dtype=bool),
        mt.initial(mt.InitView(_norm(x0), eps, zero, x0), specs),
        tuple(c.init(scenario, ctx) for c in order),
        estimator.init(scenario, ctx),
        pi.IntegralState(jnp.zeros(u_shape, dtype=f), jnp.zeros((), dtype=bool))
        if config.integral
        else (),
    )

    def segments(every: int):
        """The step indices in segments of ``every`` steps, the last one padded past the
        horizon, and the step to scan them with: a padded step leaves the carry as it was. One
        copy of the step in the program, where a separate scan of the remainder made two (a
        trace program compiled about twice as long as the study's own)."""
        count = -(-config.steps // every)
        ks = jnp.arange(count * every, dtype=jnp.int32).reshape(count, every)
        if count * every == config.steps:
            return ks, step

        def padded(c, k):
            new, out = step(c, k)
            inside = k < config.steps
            return jax.tree_util.tree_map(lambda a, b: jnp.where(inside, a, b), new, c), out

        return ks, padded

    if config.trace_every > 0:
        ks, body = segments(config.trace_every)

        def segment(c, ks_seg):
            c, outs = jax.lax.scan(body, c, ks_seg)
            return c, jax.tree_util.tree_map(lambda a: a[-1], outs)

        carry, outs = jax.lax.scan(segment, carry, ks)
        # the full segments' last steps (a padded segment ends past the horizon)
        m_out = config.steps // config.trace_every
        trace = Trace(*jax.tree_util.tree_map(lambda a: a[:m_out], outs))
    elif config.checkpoint_every > 0:
        ks, body = segments(config.checkpoint_every)

        @jax.checkpoint
        def segment(c, ks_seg):
            return jax.lax.scan(lambda c, k: (body(c, k)[0], None), c, ks_seg)[0], None

        carry, _ = jax.lax.scan(segment, carry, ks)
        trace = None
    else:
        ks = jnp.arange(config.steps, dtype=jnp.int32)
        carry, _ = jax.lax.scan(lambda c, k: (step(c, k)[0], None), carry, ks)
        trace = None

    final = mt.FinalView(config.tail_steps, config.steps, config.dt)
    return mt.finalize(carry.metrics, final), trace


__all__ = [
    "INTEGRATORS",
    "SAMPLING_MODES",
    "Metrics",
    "RolloutConfig",
    "Scenario",
    "Trace",
    "integrate_ode",
    "make_scenario",
    "rollout",
]
