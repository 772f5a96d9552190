"""One closed-loop rollout as a single ``lax.scan``: plant, noise, V updates, delay, integration.

Timing of one step k (t_k = k dt), every branch written with ``jnp.where`` (vmap friendly):

1. measurement ``y_k = x_k + n_k``; the noise n is Simulink band-limited white noise: each
   component N(0, power / t_c), redrawn every ``noise_hold_steps`` (t_c = noise_hold_steps dt)
   from ``fold_in(PRNGKey(seed), k // noise_hold_steps)``, so a stream depends only on its seed;
2. at a sampling instant (k % sample_steps == 0) the V solver updates from y_k and fixes the
   gain level (the sampled "V_i");
3. the control: ``lyapunov`` sampling evaluates ``u(V_i, y(t))`` at the current measurement
   (only V is sampled, Proposition 1 / Corollary 2); ``zoh`` computes ``u(V_i, y(t_i))`` at the
   sampling instant and holds it (a digital controller);
4. delay: the computed control enters a ring buffer; the applied control is the one computed
   ``delay_steps`` steps earlier, and zero before the delay has elapsed (a modelling choice);
5. integration over [t_k, t_k+1] by ``euler`` (the control at t_k, Simulink ode1), ``rk4``, or
   ``exact``. With ``lyapunov`` sampling and no delay line, rk4 evaluates the feedback law at
   each stage (V and the noise sample held) and ``exact`` integrates the frozen linear loop
   ``z' = l^delta ((A + BK) z + BK D(l) n)`` in closed form. With ``zoh`` sampling, or whenever
   the configuration has a delay line (max_delay_steps > 0), the applied input is held over the
   step and rk4 / exact integrate ``x' = Ax + Bu`` with u constant (exact: the nilpotent series
   of the augmented [[A, B], [0, 0]] block).
6. divergence: a non-finite state or |x| > divergence_bound freezes the trajectory at its last
   finite state; its metrics stop accumulating there and it is flagged.

Metrics are streamed in the carry, so memory does not grow with the horizon; traces are
recorded every ``trace_every`` steps only when asked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.controllers import GainLevel, apply_level, gain_level
from hyperjax.errors import InvalidParameterError
from hyperjax.ilf import Family, Gains, dilate, fold_sum
from hyperjax.plant import chain_matrices, check_order
from hyperjax.solvers import ExactSolver, PaperSolver, SolverState, VSolver

INTEGRATORS = ("euler", "rk4", "exact")
SAMPLING_MODES = ("lyapunov", "zoh")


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
        sampling: 'lyapunov' (only V sampled) or 'zoh' (control computed and held).
        max_delay_steps: size of the delay line; 0 disables it.
        noise: whether measurement noise is generated at all (False skips the PRNG).
        eps: thresholds for first-passage times of |x|.
        tail_steps: length of the tail window (last steps) for tail max / RMS of |x|.
        divergence_bound: |x| above this flags divergence.
        trace_every: record t, x, u, ln V every this many steps; 0 records nothing.
        checkpoint_every: for reverse-mode gradients, rematerialise the scan in segments of
            this many steps (memory ~ steps / segment + segment instead of steps); 0: off.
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

    def __post_init__(self):
        check_order(self.n)
        object.__setattr__(self, "controller", Family(self.controller))
        if not isinstance(self.solver, (ExactSolver, PaperSolver)):
            raise InvalidParameterError(
                f"solver must be ExactSolver or PaperSolver, got {self.solver!r}"
            )
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise InvalidParameterError(f"dt must be a finite step > 0, got {self.dt!r}")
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
        if not self.divergence_bound > 0:
            raise InvalidParameterError(
                f"divergence_bound must be > 0, got {self.divergence_bound!r}"
            )

    @property
    def horizon(self) -> float:
        """Simulated time steps * dt [s]."""
        return self.steps * self.dt

    @property
    def holds_input(self) -> bool:
        """Whether the applied control is held constant over each integration step."""
        return self.sampling == "zoh" or self.max_delay_steps > 0


class Scenario(NamedTuple):
    """Dynamic per-trajectory settings (array leaves; batch them with a leading axis).

    x0: [n] initial state; seed: [] int noise seed; noise_power: [] Simulink noise power p;
    noise_hold_steps: [] int noise sample time in steps; delay_steps: [] int input delay in
    steps (<= max_delay_steps); sample_steps: [] int V (or control) sampling period in steps;
    v_min: [] Remark 1's floor Vmin; gains: Gains (P, K, mu, nu, gain_scale).
    """

    x0: jnp.ndarray
    seed: jnp.ndarray
    noise_power: jnp.ndarray
    noise_hold_steps: jnp.ndarray
    delay_steps: jnp.ndarray
    sample_steps: jnp.ndarray
    v_min: jnp.ndarray
    gains: Gains


def make_scenario(
    x0,
    gains: Gains,
    *,
    seed=0,
    noise_power=0.0,
    noise_hold_steps=1,
    delay_steps=0,
    sample_steps=1,
    v_min=1e-12,
) -> Scenario:
    """Build one Scenario from Python / numpy values (float64 under hyperjax's default)."""
    f = jnp.result_type(float)
    return Scenario(
        x0=jnp.asarray(x0, dtype=f),
        seed=jnp.asarray(seed, dtype=jnp.int32),
        noise_power=jnp.asarray(noise_power, dtype=f),
        noise_hold_steps=jnp.asarray(noise_hold_steps, dtype=jnp.int32),
        delay_steps=jnp.asarray(delay_steps, dtype=jnp.int32),
        sample_steps=jnp.asarray(sample_steps, dtype=jnp.int32),
        v_min=jnp.asarray(v_min, dtype=f),
        gains=gains,
    )


class Metrics(NamedTuple):
    """Streaming metrics of one rollout (add a leading batch axis for batches).

    final_norm: |x(T)|; tail_max_norm / tail_rms_norm: max and RMS of |x| over the tail window;
    first_hit_time: [len(eps)] first t with |x| <= eps (inf if never); integral_norm2: integral
    of |x|^2 dt (trapezoid); max_abs_u: max |applied u|; total_variation_u: sum |u_k - u_k-1| of
    the applied control; final_log_v / min_log_v: last and smallest ln V computed by the
    solver; diverged: flag; divergence_time: t at which it diverged (inf if never).

    Smooth variants for gradients (max and first passage have kinks): soft_tail_max_norm is
    the power mean (mean over the tail of |x|^p)^(1/p), p = SOFT_MAX_POWER, which tends to the
    max as p grows; time_above_eps: [len(eps)] integral of sigmoid(ln(|x| / eps) / w) dt,
    w = SMOOTH_PASSAGE_WIDTH, which equals the first-passage time for a monotone |x| as w -> 0.
    """

    final_norm: jnp.ndarray
    tail_max_norm: jnp.ndarray
    tail_rms_norm: jnp.ndarray
    first_hit_time: jnp.ndarray
    integral_norm2: jnp.ndarray
    max_abs_u: jnp.ndarray
    total_variation_u: jnp.ndarray
    final_log_v: jnp.ndarray
    min_log_v: jnp.ndarray
    diverged: jnp.ndarray
    divergence_time: jnp.ndarray
    soft_tail_max_norm: jnp.ndarray
    time_above_eps: jnp.ndarray


# soft max of |x| over the tail: power mean of order 32 (within 2% of the max for a decay
# of e^-1 over the tail window); smooth first passage: logistic width 0.25 in ln |x|
SOFT_MAX_POWER = 32.0
SMOOTH_PASSAGE_WIDTH = 0.25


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
    buffer: jnp.ndarray
    u_prev: jnp.ndarray
    diverged: jnp.ndarray
    metrics: Metrics


def _held_input_propagator(n: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Return (Phi, Gamma) with x(t+dt) = Phi x + Gamma u for constant u (A nilpotent: exact)."""
    A, B = chain_matrices(n)
    Phi = np.zeros((n, n))
    Gamma = np.zeros((n, 1))
    Ak = np.eye(n)
    for k in range(n):
        Phi += Ak * dt**k / math.factorial(k)
        Gamma += Ak @ B * dt ** (k + 1) / math.factorial(k + 1)
        Ak = Ak @ A
    return Phi, Gamma[:, 0]


def _norm(x: jnp.ndarray) -> jnp.ndarray:
    """Euclidean norm scaled by max|x_i| (no overflow at 1e300, no underflow at 1e-300)."""
    m = jnp.max(jnp.abs(x))
    safe = jnp.where(m > 0, m, 1.0)
    scaled = x * (
        1.0 / safe
    )  # one reciprocal: XLA rewrites x / broadcast(m) differently under vmap
    return jnp.where(m > 0, safe * jnp.sqrt(fold_sum(scaled * scaled)), 0.0)


def _plant_rhs(x: jnp.ndarray, u: jnp.ndarray) -> jnp.ndarray:
    """Chain of integrators: x_i' = x_{i+1}, x_n' = u."""
    return jnp.concatenate([x[1:], u[None]])


def _rk4(f, x, dt):
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def integrate_ode(
    f, y0: jnp.ndarray, dt: float, steps: int, integrator: str = "rk4"
) -> jnp.ndarray:
    """Integrate y' = f(y) by the rollout's fixed-step euler or rk4 stepper; [steps + 1, ...].

    The same steppers as the closed loop, exposed so that they can be checked against exact
    solutions (e.g. the comparison equation of Theorem 4).
    """
    if integrator not in ("euler", "rk4"):
        raise InvalidParameterError(
            f"integrate_ode integrator must be 'euler' or 'rk4', got {integrator!r}"
        )

    def step(y, _):
        y_next = y + dt * f(y) if integrator == "euler" else _rk4(f, y, dt)
        return y_next, y_next

    _, ys = jax.lax.scan(step, y0, None, length=steps)
    return jnp.concatenate([y0[None], ys])


class _Eigen(NamedTuple):
    """Eigendecomposition of A + BK (complex), computed once per trajectory."""

    vals: jnp.ndarray
    vecs: jnp.ndarray
    vecs_inv: jnp.ndarray


def _frozen_loop_step(x, noise, level: GainLevel, gains: Gains, eig: _Eigen, dt):
    """Exact step of x' = Ax + B l^(delta-w_n) K D_w(l)(x + noise) with the level held."""
    z = dilate(x, level.s, level.w)
    bk = gains.gain_scale * gains.K
    forcing = jnp.zeros_like(z).at[-1].set(fold_sum(bk * dilate(noise, level.s, level.w)))
    tau = jnp.exp(level.delta * level.s) * dt
    lam_tau = eig.vals * tau
    growth = jnp.exp(lam_tau)
    # (e^{lam tau} - 1) / lam, written with expm1 for small |lam tau|
    phi = jnp.expm1(lam_tau) / eig.vals
    zc = eig.vecs_inv @ z.astype(eig.vecs.dtype)
    fc = eig.vecs_inv @ forcing.astype(eig.vecs.dtype)
    z_new = jnp.real(eig.vecs @ (growth * zc + phi * fc))
    return dilate(z_new, -level.s, level.w)


def rollout(config: RolloutConfig, scenario: Scenario) -> tuple[Metrics, Trace | None]:
    """Simulate one closed loop; return its streaming Metrics and (if asked) a decimated Trace.

    Pure and un-jitted: batch it with ``hyperjax.batch.simulate`` (one jit(vmap) boundary).

    Args:
        config: static settings.
        scenario: one trajectory's dynamic settings (x0: [n], scalars, gains).
    Returns:
        (Metrics with scalar leaves and first_hit_time [len(eps)], Trace or None).

    Example:
        >>> cfg = RolloutConfig(n=3, controller="hyperexponential", steps=1000)   # doctest: +SKIP
        >>> metrics, _ = rollout(cfg, make_scenario([1.0, 0, 0], gains))           # doctest: +SKIP
    """
    n, dt, family, solver = config.n, config.dt, config.controller, config.solver
    gains = scenario.gains
    f = scenario.x0.dtype
    phi_held, gamma_held = (jnp.asarray(a, dtype=f) for a in _held_input_propagator(n, dt))
    eps = jnp.asarray(config.eps, dtype=f)
    tail_start = config.steps - config.tail_steps
    key = jax.random.PRNGKey(scenario.seed)
    noise_std = jnp.sqrt(scenario.noise_power / (scenario.noise_hold_steps * dt))
    depth = config.max_delay_steps + 1
    exact_frozen = config.integrator == "exact" and not config.holds_input
    if exact_frozen:
        A, B = chain_matrices(n)
        a_cl = (
            jnp.asarray(A, dtype=f)
            + jnp.asarray(B, dtype=f) @ (gains.gain_scale * gains.K)[None, :]
        )
        vals, vecs = jnp.linalg.eig(a_cl)
        eig = _Eigen(vals, vecs, jnp.linalg.inv(vecs))

    def measure(k):
        if not config.noise:
            return jnp.zeros((n,), dtype=f)
        sample_key = jax.random.fold_in(key, k // scenario.noise_hold_steps)
        return noise_std * jax.random.normal(sample_key, (n,), dtype=f)

    def step(carry: _Carry, k):
        noise = measure(k)
        y = carry.x + noise
        is_sample = (k % scenario.sample_steps) == 0
        new_solver, log_v, outer = solver.update(carry.solver, family, y, gains, scenario.v_min)
        new_level = gain_level(family, log_v, outer, gains)
        level = jax.tree_util.tree_map(
            lambda a, b: jnp.where(is_sample, a, b), new_level, carry.level
        )
        solver_state = jax.tree_util.tree_map(
            lambda a, b: jnp.where(is_sample, a, b), new_solver, carry.solver
        )
        u_now = apply_level(level, y, gains)
        u_held = jnp.where(is_sample, u_now, carry.u_held)
        u_computed = u_held if config.sampling == "zoh" else u_now
        if config.max_delay_steps > 0:
            buffer = carry.buffer.at[k % depth].set(u_computed)
            d = scenario.delay_steps
            u_applied = jnp.where(k >= d, buffer[(k - d) % depth], 0.0)
        else:
            buffer = carry.buffer
            u_applied = u_computed

        x = carry.x
        if config.holds_input:
            if config.integrator == "euler":
                x_next = x + dt * _plant_rhs(x, u_applied)
            elif config.integrator == "rk4":
                x_next = _rk4(lambda xx: _plant_rhs(xx, u_applied), x, dt)
            else:
                x_next = phi_held @ x + gamma_held * u_applied
        elif config.integrator == "euler":
            x_next = x + dt * _plant_rhs(x, u_applied)
        elif config.integrator == "rk4":
            x_next = _rk4(lambda xx: _plant_rhs(xx, apply_level(level, xx + noise, gains)), x, dt)
        else:
            # ln V = -inf (measured y = 0) means u = 0: the plant alone, as in apply_level
            x_next = jnp.where(
                jnp.isneginf(level.log_v),
                phi_held @ x,
                _frozen_loop_step(x, noise, level, gains, eig, dt),
            )

        norm_next = _norm(x_next)
        bad = ~jnp.all(jnp.isfinite(x_next)) | (norm_next > config.divergence_bound)
        newly = bad & ~carry.diverged
        diverged = carry.diverged | bad
        live = ~diverged
        x_next = jnp.where(live, x_next, carry.x)
        norm_next = jnp.where(live, norm_next, carry.metrics.final_norm)
        t_next = (k + 1) * dt
        m = carry.metrics
        norm_prev = m.final_norm
        in_tail = k >= tail_start
        u_ok = jnp.where(live, u_applied, carry.u_prev)
        log_v_ok = jnp.where(live & is_sample, log_v, m.final_log_v)
        metrics = Metrics(
            final_norm=norm_next,
            tail_max_norm=jnp.where(
                live & in_tail, jnp.maximum(m.tail_max_norm, norm_next), m.tail_max_norm
            ),
            tail_rms_norm=jnp.where(
                live & in_tail, m.tail_rms_norm + norm_next**2, m.tail_rms_norm
            ),
            first_hit_time=jnp.where(
                live & (norm_next <= eps) & jnp.isinf(m.first_hit_time), t_next, m.first_hit_time
            ),
            integral_norm2=jnp.where(
                live, m.integral_norm2 + 0.5 * dt * (norm_prev**2 + norm_next**2), m.integral_norm2
            ),
            max_abs_u=jnp.where(live, jnp.maximum(m.max_abs_u, jnp.abs(u_applied)), m.max_abs_u),
            total_variation_u=jnp.where(
                live & (k > 0),
                m.total_variation_u + jnp.abs(u_applied - carry.u_prev),
                m.total_variation_u,
            ),
            final_log_v=log_v_ok,
            min_log_v=jnp.minimum(m.min_log_v, log_v_ok),
            diverged=diverged,
            divergence_time=jnp.where(newly, t_next, m.divergence_time),
            soft_tail_max_norm=jnp.where(
                live & in_tail,
                jnp.logaddexp(m.soft_tail_max_norm, SOFT_MAX_POWER * jnp.log(norm_next)),
                m.soft_tail_max_norm,
            ),
            time_above_eps=jnp.where(
                live,
                m.time_above_eps
                + dt * jax.nn.sigmoid(jnp.log(norm_next / eps) / SMOOTH_PASSAGE_WIDTH),
                m.time_above_eps,
            ),
        )
        new_carry = _Carry(x_next, solver_state, level, u_held, buffer, u_ok, diverged, metrics)
        return new_carry, (t_next, x_next, u_applied, u_computed, level.log_v, noise)

    x0 = scenario.x0
    norm0 = _norm(x0)
    zero = jnp.zeros((), dtype=f)
    inf = jnp.full((), jnp.inf, dtype=f)
    init_state = solver.warm_start(solver.init(f), family, scenario.x0, gains)
    init_level = gain_level(family, zero, jnp.zeros((), dtype=bool), gains)
    metrics0 = Metrics(
        final_norm=norm0,
        tail_max_norm=zero,
        tail_rms_norm=zero,
        first_hit_time=jnp.where(norm0 <= eps, 0.0, jnp.inf).astype(f),
        integral_norm2=zero,
        max_abs_u=zero,
        total_variation_u=zero,
        final_log_v=inf,
        min_log_v=inf,
        diverged=jnp.zeros((), dtype=bool),
        divergence_time=inf,
        soft_tail_max_norm=-inf,  # running log-sum-exp of p ln|x| over the tail
        time_above_eps=jnp.zeros_like(eps),
    )
    carry = _Carry(
        x0,
        init_state,
        init_level,
        zero,
        jnp.zeros((depth,), dtype=f),
        zero,
        jnp.zeros((), dtype=bool),
        metrics0,
    )

    ks = jnp.arange(config.steps, dtype=jnp.int32)
    if config.trace_every > 0:
        m_out = config.steps // config.trace_every
        head = m_out * config.trace_every

        def segment(c, ks_seg):
            c, outs = jax.lax.scan(step, c, ks_seg)
            return c, jax.tree_util.tree_map(lambda a: a[-1], outs)

        carry, outs = jax.lax.scan(segment, carry, ks[:head].reshape(m_out, config.trace_every))
        if head < config.steps:
            carry, _ = jax.lax.scan(step, carry, ks[head:])
        trace = Trace(*outs)
    elif config.checkpoint_every > 0:
        seg = config.checkpoint_every
        m_seg = config.steps // seg
        head = m_seg * seg

        @jax.checkpoint
        def segment(c, ks_seg):
            return jax.lax.scan(lambda c, k: (step(c, k)[0], None), c, ks_seg)[0], None

        carry, _ = jax.lax.scan(segment, carry, ks[:head].reshape(m_seg, seg))
        if head < config.steps:
            carry, _ = jax.lax.scan(lambda c, k: (step(c, k)[0], None), carry, ks[head:])
        trace = None
    else:
        carry, _ = jax.lax.scan(lambda c, k: (step(c, k)[0], None), carry, ks)
        trace = None

    m = carry.metrics
    log_mean = m.soft_tail_max_norm - jnp.log(float(config.tail_steps))
    metrics = m._replace(
        tail_rms_norm=jnp.sqrt(m.tail_rms_norm / config.tail_steps),
        soft_tail_max_norm=jnp.exp(log_mean / SOFT_MAX_POWER),
    )
    return metrics, trace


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
