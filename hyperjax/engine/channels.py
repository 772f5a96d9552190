"""Perturbation channels: each one small part applied at one named point of a rollout step.

A channel has a static switch (its name in ``RolloutConfig.channels``, or a field the config
already had: ``noise``, ``max_delay_steps``), dynamic leaves (``Scenario.params``, one per axis
in ``hyperjax.engine.axes``) and a pair of pure functions in the style of optax:
``init(scenario, ctx) -> state`` and ``apply(state, signal, scenario, ctx, k) -> (signal,
state)``. The rollout composes the active channels of each point in the order of ``CHANNELS``:

=============  ===============================================  ==============================
point          signal                                           channels, in order
=============  ===============================================  ==============================
measurement    Measurement(y [n], noise [n]) from y = x         noise, quantization_y
sampling       is_sample [] bool (a V / control update now)     sampling (periodic or jittered)
actuator       u [] or [m]: computed control -> applied         delay, quantization_u,
                                                                saturation, actuator_lag
plant input    PlantInput(d, w): added input [m], state [n]     input_disturbance,
                                                                state_disturbance
plant          the simulated (A, B)                             uncertainty
=============  ===============================================  ==============================

Timing conventions (the numpy reference ``hyperjax.analysis.reference`` implements the same ones):

* noise: Simulink band-limited white noise, N(0, w_i^2 power / t_c) on output i (w: the
  ``noise_weights`` axis, 1 by default), redrawn every ``noise_hold_steps`` from
  ``fold_in(PRNGKey(seed), k // hold)``;
* quantisers: ``q round(v / q)`` (q = 0: none), so the output is on the lattice q Z and the
  error is at most q / 2;
* sampling: instants every ``sample_steps``; with jitter j each interval is
  ``max(1, round(h (1 + j' U)))`` steps, U uniform in [-1, 1) from the seed (Corollary 2 allows
  arbitrary instants), j' = min(j, 1 - 0.5 / h): the interval never rounds below one step, so
  its mean stays h (clipping at one step instead gave 2.09 for h = 2, j = 0.9);
* delay: the control computed ``delay_steps`` earlier, zero before that;
* saturation: ``clip(u, -u_max, u_max)``;
* actuator lag: ``tau_a u_a' = u - u_a`` with the command u held over the step, so that
  ``u_a(t_k + s) = u + e exp(-s / tau_a)``, ``e = u_a(t_k) - u``; the applied control of the
  metrics and traces is its exact step mean ``u + e (tau_a / dt) (1 - exp(-dt / tau_a))`` and
  u_a its exact end value (tau_a = 0: u itself). The plant sees u_a(t) itself: exact and rk4
  add the closed-form response of x to e beyond the mean (plant plus lag as one augmented
  linear system, ``hyperjax.engine.integrators.lag_response``; exact to round-off, and for rk4
  on the chain), euler holds the step mean (first order, like every euler step);
* disturbances: ``c + s t + a sin(2 pi f t + phase) + noise`` evaluated at the middle of the step
  and held over it; the input disturbance d is added to the applied control (matched:
  B (u + d)), the state disturbance w enters as ``direction * w`` in x';
* uncertainty: the simulated plant is ``(A + dA, B * input_gain)``, dA a leaf [n, n] sampled
  per trajectory (``hyperjax.engine.axes.UncertaintyModel``); the controller keeps the nominal
  design.

Channels at the actuator, plant-input and plant points, and the measurement quantiser, make
the applied input piecewise constant over each step (``holds_input``; the lag's output is
its step mean plus a decaying transient whose response rk4 and exact add in closed form): rk4
and the exact integrator then see the applied input, never a private copy of the feedback law,
and the loop is sampled-data at dt (first order in dt against the continuous loop).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from hyperjax.errors import InvalidParameterError

MEASUREMENT, SAMPLING, ACTUATOR, PLANT_INPUT, PLANT = (
    "measurement",
    "sampling",
    "actuator",
    "plant_input",
    "plant",
)
POINTS = (MEASUREMENT, SAMPLING, ACTUATOR, PLANT_INPUT, PLANT)
# fold_in data of the channels' own streams: above every block index k // hold (an int32 >= 0),
# so that no stream of a channel ever equals a block of the measurement noise
_SALT_JITTER = 0xFFFFFFFF
_SALT_INPUT_DISTURBANCE = 0xFFFFFFFE
_SALT_STATE_DISTURBANCE = 0xFFFFFFFD


class Context(NamedTuple):
    """Static facts a channel may use: dt [s], state size n, input shape, float dtype, config."""

    dt: float
    n: int
    u_shape: tuple
    dtype: object
    config: object


class Measurement(NamedTuple):
    """y: [n] (or [p] outputs y = C x) what is measured; noise: the additive noise drawn this
    step (the same shape)."""

    y: jnp.ndarray
    noise: jnp.ndarray


class PlantInput(NamedTuple):
    """d: added to the applied control ([] or [m]); w: [n] additive state forcing."""

    d: jnp.ndarray
    w: jnp.ndarray


class Channel:
    """Base class: a perturbation applied at one point of the step (see the module table)."""

    name: str = ""
    point: str = ""
    holds_input: bool = False
    # plant-input channels: whether the channel adds to the input d or to the state forcing w
    forces_input: bool = False
    forces_state: bool = False
    # its state carries a transient the plant integrates in closed form beyond the step's
    # held mean (the actuator lag; ``hyperjax.engine.integrators.lag_response``)
    has_transient: bool = False

    def active(self, config) -> bool:
        return self.name in config.channels

    def init(self, sc, ctx: Context):
        return ()

    def apply(self, state, signal, sc, ctx: Context, k):
        raise NotImplementedError

    def limit(self, sc):
        """The bound |u| <= limit this channel clips the input to ([]), or None (no bound).

        Integral action reads it for its anti-windup rule (``hyperjax.core.integral``).
        """
        return None


def quantize(v: jnp.ndarray, q: jnp.ndarray) -> jnp.ndarray:
    """Uniform quantiser q round(v / q); q = 0 passes v through unchanged."""
    safe = jnp.where(q > 0, q, 1.0)
    return jnp.where(q > 0, safe * jnp.round(v / safe), v)


def block_normal(key, k, hold, shape, dtype):
    """N(0, 1) draws of shape ``shape``, constant over blocks of ``hold`` steps.

    Drawn at the widest float JAX has (float64 unless x64 is off) and rounded to ``dtype``, so
    that a float32 run sees the float64 run's realisation: precision studies then compare
    arithmetic, not two different noise signals.
    """
    block_key = jax.random.fold_in(key, k // hold)
    draw = jax.random.normal(block_key, shape, dtype=jnp.result_type(float))
    return draw.astype(dtype)


# Scenario leaves that give a signal as a table of held blocks instead of a random stream
# (what a worst-case search optimises): [blocks, n] noise, [blocks] or [blocks, m] input
# disturbance; block j holds over steps j h .. (j + 1) h - 1 (h: the channel's hold in steps),
# the last block holds to the end of the run.
NOISE_TABLE = "noise_table"
INPUT_DISTURBANCE_TABLE = "input_disturbance_table"


def table_block(table: jnp.ndarray, k: jnp.ndarray, hold_steps: jnp.ndarray) -> jnp.ndarray:
    """Return the row of a block table [blocks, ...] that holds at step k."""
    return table[jnp.minimum(k // hold_steps, table.shape[0] - 1)]


class MeasurementNoise(Channel):
    """Band-limited white noise from the seed, or the caller's table (leaf ``noise_table``)."""

    name, point = "noise", MEASUREMENT

    def active(self, config) -> bool:
        return bool(config.noise)

    def init(self, sc, ctx):
        if NOISE_TABLE in sc.params:
            return ()
        std = jnp.sqrt(sc.params["noise_power"] / (sc.params["noise_hold_steps"] * ctx.dt))
        return (jax.random.PRNGKey(sc.seed), std)

    def apply(self, state, signal, sc, ctx, k):
        if NOISE_TABLE in sc.params:
            noise = table_block(sc.params[NOISE_TABLE], k, sc.params["noise_hold_steps"])
            return Measurement(signal.y + noise, noise), state
        key, std = state
        shape = jnp.shape(signal.y)  # [n], or [p] outputs y = C x
        weights = sc.params["noise_weights"]  # [] (every output alike) or [p]
        if jnp.ndim(weights) and jnp.shape(weights) != shape:
            raise InvalidParameterError(
                f"noise_weights has {jnp.shape(weights)[0]} entries but the loop measures "
                f"{shape[0]} outputs; give one weight per measured output"
            )
        noise = (std * weights) * block_normal(
            key, k, sc.params["noise_hold_steps"], shape, ctx.dtype
        )
        return Measurement(signal.y + noise, noise), state


class MeasurementQuantizer(Channel):
    name, point, holds_input = "quantization_y", MEASUREMENT, True

    def apply(self, state, signal, sc, ctx, k):
        return signal._replace(y=quantize(signal.y, sc.params["quantization_y"])), state


class Sampling(Channel):
    """V (or control) update instants: periodic, or jittered when sampling_jitter is on."""

    name, point = "sampling", SAMPLING

    def active(self, config) -> bool:
        return True

    def jittered(self, config) -> bool:
        return "sampling_jitter" in config.channels

    def init(self, sc, ctx):
        if not self.jittered(ctx.config):
            return ()
        key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), jnp.uint32(_SALT_JITTER))
        return (key, jnp.zeros((), dtype=jnp.int32))

    def apply(self, state, signal, sc, ctx, k):
        h = sc.params["sample_steps"]
        if not self.jittered(ctx.config):
            return (k % h) == 0, state
        key, next_k = state
        is_sample = k >= next_k
        # drawn at the widest float, as block_normal: float32 runs jitter like float64 ones
        u = jax.random.uniform(
            jax.random.fold_in(key, k), (), dtype=jnp.result_type(float), minval=-1.0
        ).astype(ctx.dtype)
        # j capped at 1 - 0.5 / h, so that h (1 + j U) >= 0.5 rounds to >= 1 step: clipping at
        # one step would bias the mean (h = 2, j = 0.9: 2.09); the cap keeps it at h
        j = sc.params["sampling_jitter"]
        j = jnp.minimum(j, (1.0 - 0.5 / h).astype(j.dtype))
        interval = jnp.maximum(1, jnp.round(h * (1.0 + j * u)).astype(jnp.int32))
        return is_sample, (key, jnp.where(is_sample, k + interval, next_k))


class Delay(Channel):
    """Input delay: a ring buffer of max_delay_steps + 1 computed controls."""

    name, point, holds_input = "delay", ACTUATOR, True

    def active(self, config) -> bool:
        return config.max_delay_steps > 0

    def init(self, sc, ctx):
        return jnp.zeros((ctx.config.max_delay_steps + 1, *ctx.u_shape), dtype=ctx.dtype)

    def apply(self, state, signal, sc, ctx, k):
        depth = ctx.config.max_delay_steps + 1
        buffer = state.at[k % depth].set(signal)
        d = sc.params["delay_steps"]
        return jnp.where(k >= d, buffer[(k - d) % depth], 0.0), buffer


class ControlQuantizer(Channel):
    name, point, holds_input = "quantization_u", ACTUATOR, True

    def apply(self, state, signal, sc, ctx, k):
        return quantize(signal, sc.params["quantization_u"]), state


class Saturation(Channel):
    name, point, holds_input = "saturation", ACTUATOR, True

    def apply(self, state, signal, sc, ctx, k):
        u_max = sc.params["u_max"]
        return jnp.clip(signal, -u_max, u_max), state

    def limit(self, sc):
        return sc.params["u_max"]


class LagState(NamedTuple):
    """u_a: [] or [m] the lag's output at the end of the step; transient: [] or [m] the
    decaying part e = u_a(t_k) - u of the step just applied (u_a(t_k + s) = u + e e^(-s/tau_a))."""

    u_a: jnp.ndarray
    transient: jnp.ndarray


class ActuatorLag(Channel):
    """First-order actuator tau_a u_a' = u - u_a, exact over a step with the command u held.

    The signal handed on is the step mean of u_a (what the metrics, the trace and a held euler
    step see); the state keeps the decaying part e of the step, so that exact and rk4 add the
    plant's exact response to e beyond the mean (``hyperjax.engine.integrators.lag_response``:
    plant plus lag as one augmented linear system).
    """

    name, point, holds_input, has_transient = "actuator_lag", ACTUATOR, True, True

    def init(self, sc, ctx):
        zero = jnp.zeros(ctx.u_shape, dtype=ctx.dtype)
        return LagState(zero, zero)

    def apply(self, state, signal, sc, ctx, k):
        tau = sc.params["actuator_lag"]
        lagged = tau > 0
        safe = jnp.where(lagged, tau, 1.0)
        ratio = ctx.dt / safe
        decay = jnp.exp(-ratio)
        transient = state.u_a - signal
        # mean of u_a over the step: u + (u_a - u) (1 - e^-r) / r, with -expm1 for small r
        mean = signal + transient * (-jnp.expm1(-ratio) / ratio)
        end = signal + transient * decay
        zero = jnp.zeros_like(transient)
        return jnp.where(lagged, mean, signal), LagState(
            jnp.where(lagged, end, signal), jnp.where(lagged, transient, zero)
        )


class _Disturbance(Channel):
    """c + s t + a sin(2 pi f t + phase) + band-limited noise, at the middle of the step."""

    point, holds_input, salt = PLANT_INPUT, True, 0

    def init(self, sc, ctx):
        p, name = sc.params, self.name
        key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), jnp.uint32(self.salt))
        std = jnp.sqrt(p[f"{name}_noise_power"] / (p[f"{name}_noise_hold_steps"] * ctx.dt))
        return (key, std)

    def signal(self, state, sc, ctx, k, shape):
        p, name = sc.params, self.name
        key, std = state
        t = (k + 0.5) * ctx.dt
        wave = p[f"{name}_amplitude"] * jnp.sin(
            2.0 * jnp.pi * p[f"{name}_frequency"] * t + p[f"{name}_phase"]
        )
        noise = std * block_normal(key, k, p[f"{name}_noise_hold_steps"], shape, ctx.dtype)
        return p[name] + p[f"{name}_slope"] * t + wave + noise


class InputDisturbance(_Disturbance):
    """Matched disturbance d(t): the plant receives B (u_applied + d).

    d(t) is the parametric signal, or the caller's block table (leaf
    ``input_disturbance_table``, held for ``input_disturbance_noise_hold_steps``).
    """

    name, salt, forces_input = "input_disturbance", _SALT_INPUT_DISTURBANCE, True

    def init(self, sc, ctx):
        return () if INPUT_DISTURBANCE_TABLE in sc.params else super().init(sc, ctx)

    def apply(self, state, signal, sc, ctx, k):
        if INPUT_DISTURBANCE_TABLE in sc.params:
            hold = sc.params["input_disturbance_noise_hold_steps"]
            d = table_block(sc.params[INPUT_DISTURBANCE_TABLE], k, hold)
        else:
            d = self.signal(state, sc, ctx, k, ctx.u_shape)
        return signal._replace(d=signal.d + d), state


class StateDisturbance(_Disturbance):
    """State disturbance: x' = ... + direction * w(t)."""

    name, salt, forces_state = "state_disturbance", _SALT_STATE_DISTURBANCE, True

    def apply(self, state, signal, sc, ctx, k):
        w = self.signal(state, sc, ctx, k, ())
        return signal._replace(w=signal.w + sc.params["state_disturbance_direction"] * w), state


class ModelUncertainty(Channel):
    """The simulated plant is (A + dA, B input_gain); the controller keeps the nominal design."""

    name, point, holds_input = "uncertainty", PLANT, True

    def apply(self, state, signal, sc, ctx, k):
        """signal: the simulated (A, B); applied once per trajectory, outside the scan."""
        A, B = signal
        return (A + sc.params["delta_A"], B * sc.params["input_gain"]), state


CHANNELS: tuple[Channel, ...] = (
    MeasurementNoise(),
    MeasurementQuantizer(),
    Sampling(),
    Delay(),
    ControlQuantizer(),
    Saturation(),
    ActuatorLag(),
    InputDisturbance(),
    StateDisturbance(),
    ModelUncertainty(),
)
CHANNEL_BY_NAME: dict[str, Channel] = {c.name: c for c in CHANNELS}
# names that go into RolloutConfig.channels (noise and delay have fields of their own)
OPTIONAL_CHANNELS = tuple(
    c.name for c in CHANNELS if c.name not in ("noise", "delay", "sampling")
) + ("sampling_jitter",)


def active(config, point: str) -> list[Channel]:
    """Return the active channels of one point, in composition order."""
    return [c for c in CHANNELS if c.point == point and c.active(config)]


def input_limit(channels, sc) -> jnp.ndarray:
    """Return the tightest bound on |u| of the given (active) channels ([]; inf: none)."""
    bounds = [b for b in (c.limit(sc) for c in channels) if b is not None]
    out = jnp.asarray(jnp.inf)
    for b in bounds:
        out = jnp.minimum(out, b)
    return out


def holds_input(config) -> bool:
    """Whether an active channel holds the applied input constant over each step."""
    return any(c.holds_input and c.active(config) for c in CHANNELS)


__all__ = [
    "CHANNELS",
    "CHANNEL_BY_NAME",
    "OPTIONAL_CHANNELS",
    "POINTS",
    "Channel",
    "Context",
    "LagState",
    "Measurement",
    "PlantInput",
    "active",
    "holds_input",
    "input_limit",
    "quantize",
]
