"""Fixed-step integration of one step of the loop: rk4, the exact closed form of the frozen
linear loop (``z' = l^delta ((A + BK) z + B c)`` over ``tau = l^delta dt``, by scaling and
squaring), and the plant under a held input (euler, rk4, or the exact held-input propagator
of the nominal or perturbed plant).

Pure JAX, un-jitted; ``hyperjax.engine.rollout`` composes them in its scan step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.core.controllers import GainLevel, controller
from hyperjax.core.ilf import Gains, dilate, fold_sum
from hyperjax.core.plant import expm_jax, held_propagator_jax, input_vector, matvec
from hyperjax.errors import InvalidParameterError


def rk4(f, x, dt):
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
        y_next = y + dt * f(y) if integrator == "euler" else rk4(f, y, dt)
        return y_next, y_next

    _, ys = jax.lax.scan(step, y0, None, length=steps)
    return jnp.concatenate([y0[None], ys])


# Squarings of the frozen-loop exponential: |A + BK| tau up to 2^63 (9e18) is resolved; past
# that every mode of a Hurwitz closed loop has decayed below float64 and tau is capped there.
_MAX_SQUARINGS = 64


class FrozenLoop(NamedTuple):
    """The closed loop of the frozen step, computed once per trajectory outside the scan.

    M: [n + m, n + m] augmented matrix [[A + B K, B], [0, 0]] (K with gain_scale);
    norm: [] max row sum of |M|; E: exp(M dt) when the gain level never changes (the linear
    law), else None (the level's time scale l^delta changes at every update).
    """

    M: jnp.ndarray
    norm: jnp.ndarray
    E: jnp.ndarray | None


def _matmul(a: jnp.ndarray, b: jnp.ndarray) -> jnp.ndarray:
    """Return a b [k, k] for small a, b [k, k] as a fused elementwise sum (3x faster in loops)."""
    return fold_sum(jnp.swapaxes(a[:, :, None] * b[None, :, :], 1, 2))


# 1 / j! for the degree-15 Taylor series of exp: 0.5^16 / 16! = 7e-19 truncation at |X| <= 1/2
_INV_FACTORIALS = tuple(1.0 / math.factorial(j) for j in range(16))


def _expm_tau(M: jnp.ndarray, norm: jnp.ndarray, tau: jnp.ndarray) -> jnp.ndarray:
    """Return exp(M tau) [k, k] for M [k, k] (norm: [] its max row sum) and a scalar tau >= 0.

    Scaling and squaring, exact for any M (no eigenvectors, so a defective closed loop is as
    accurate as a normal one): the degree-15 Taylor series of X = M tau 2^-j, |X| <= 1/2, by
    Paterson-Stockmeyer (6 products), then j squarings, as many as this tau needs (a fixed
    count of masked squarings, so that the step has a reverse-mode derivative).
    """
    cap = 0.5 * 2.0**_MAX_SQUARINGS / jnp.maximum(norm, jnp.finfo(M.dtype).tiny)
    tau = jnp.minimum(tau, cap)
    t = jnp.maximum(norm * tau, jnp.finfo(M.dtype).tiny)
    j = jnp.clip(jnp.ceil(jnp.log2(t / 0.5)), 0, _MAX_SQUARINGS).astype(jnp.int32)
    X = M * (tau * jnp.ldexp(jnp.ones((), M.dtype), -j))  # exact power-of-two scaling
    eye = jnp.eye(M.shape[0], dtype=M.dtype)
    X2 = _matmul(X, X)
    X3 = _matmul(X2, X)
    X4 = _matmul(X3, X)
    c = _INV_FACTORIALS

    def block(i):
        return c[4 * i] * eye + c[4 * i + 1] * X + c[4 * i + 2] * X2 + c[4 * i + 3] * X3

    E = block(3)
    for i in (2, 1, 0):
        E = block(i) + _matmul(X4, E)
    # a fixed trip count with the squarings past j masked: a while_loop of j steps would be
    # cheaper but has no reverse-mode derivative (tune and worst-case searches need one)
    return jax.lax.fori_loop(0, _MAX_SQUARINGS, lambda i, E: jnp.where(i < j, _matmul(E, E), E), E)


def frozen_loop(config, gains: Gains, f) -> FrozenLoop:
    """Return the FrozenLoop of the nominal plant closed by gain_scale K."""
    A = jnp.asarray(config.plant.A, dtype=f)
    B = jnp.asarray(config.plant.B, dtype=f)
    n, m = B.shape
    bk = gains.gain_scale * (gains.K[None, :] if gains.K.ndim == 1 else gains.K)
    M = jnp.zeros((n + m, n + m), dtype=f).at[:n, :n].set(A + B @ bk).at[:n, n:].set(B)
    norm = jnp.max(jnp.sum(jnp.abs(M), axis=1))
    fixed = not controller(config.controller).uses_v
    return FrozenLoop(M, norm, _expm_tau(M, norm, jnp.asarray(config.dt, f)) if fixed else None)


def frozen_loop_step(x, noise, level: GainLevel, gains: Gains, loop: FrozenLoop, dt):
    """Exact step of x' = Ax + B l^(delta-w_n) K D_w(l)(x + noise) with the level held.

    In z = D_w(l) x the loop is z' = l^delta ((A + BK) z + B c) with c = K D_w(l) noise held
    (MATH.md point 4), so z advances by the exponential of the augmented matrix over
    tau = l^delta dt.
    """
    z = dilate(x, level.s, level.w)
    bk = gains.gain_scale * (gains.K[None, :] if gains.K.ndim == 1 else gains.K)
    c = fold_sum(bk * dilate(noise, level.s, level.w)[None, :])
    E = loop.E
    if E is None:
        E = _expm_tau(loop.M, loop.norm, jnp.exp(level.delta * level.s) * dt)
    z_new = matvec(E[: z.shape[0]], jnp.concatenate([z, c]))
    return dilate(z_new, -level.s, level.w)


def lag_response(A: jnp.ndarray, B: jnp.ndarray, tau: jnp.ndarray, dt: float) -> jnp.ndarray:
    """Return [n, m] the response of x over a step to the actuator lag's transient beyond its
    held step mean, for x' = A x + B u_a, tau u_a' = u - u_a, the command u held over dt.

    Over a step the lag outputs ``u_a(t_k + s) = u + e exp(-s / tau)``; the plant is handed
    the step mean ``u + c e`` held (c = (1 - e^-r) / r, r = dt / tau), and the rest is
    ``(Gamma_e - c Gamma) e`` with Gamma_e = int_0^dt e^(A (dt - s)) B e^(-s / tau) ds and
    Gamma the held-input propagator: plant plus lag is one linear system, and both blocks come
    from one exponential of ``[[A, B, B], [0, -I / tau, 0], [0, 0, 0]] dt`` (per trajectory,
    outside the scan; tau = 0 gives 0).

    Args:
        A: [n, n], B: [n, m] the simulated plant; tau: [] the time constant (0: no lag).
    """
    n, m = B.shape
    lagged = tau > 0
    rate = jnp.where(lagged, 1.0 / jnp.where(lagged, tau, 1.0), 0.0)
    r = rate * dt
    eye = jnp.eye(m, dtype=A.dtype)
    M = jnp.zeros((n + 2 * m, n + 2 * m), dtype=A.dtype)
    M = M.at[:n, :n].set(A * dt).at[:n, n : n + m].set(B * dt).at[:n, n + m :].set(B * dt)
    E = expm_jax(M.at[n : n + m, n : n + m].set(-r * eye))
    mean = jnp.where(lagged, -jnp.expm1(-r) / jnp.where(lagged, r, 1.0), 1.0)
    return jnp.where(lagged, E[:n, n : n + m] - mean * E[:n, n + m :], 0.0)


class SimulatedPlant(NamedTuple):
    """The plant a trajectory integrates: rhs and exact held-input propagator (Phi, Gamma)."""

    A: jnp.ndarray | None  # None: the nominal plant (its own rhs)
    B: jnp.ndarray | None
    phi: jnp.ndarray
    gamma: jnp.ndarray
    gamma_w: jnp.ndarray | None  # propagator of an additive state forcing (state disturbance)
    gamma_lag: jnp.ndarray | None = None  # lag_response (None: no lag, or euler)


def simulated_plant(config, sc, ctx, plant_channels, forced: bool, lagged: bool = False):
    """Nominal (numpy, computed once) or perturbed per trajectory (JAX, outside the scan).

    plant_channels: the active channels of the plant point, applied in order to (A, B);
    forced: whether a state forcing w enters (its propagator is then computed too);
    lagged: whether the actuator lag is on (its ``lag_response`` is then computed, per
    trajectory: tau_a is a leaf).
    """
    plant, dt, f = config.plant, config.dt, ctx.dtype
    if plant_channels:
        A, B = jnp.asarray(plant.A, f), jnp.asarray(plant.B, f)
        for c in plant_channels:
            (A, B), _ = c.apply(c.init(sc, ctx), (A, B), sc, ctx, None)
        G = jnp.concatenate([B, jnp.eye(config.n, dtype=f)], axis=1) if forced else B
        phi, gamma = held_propagator_jax(A, G, dt)
        gamma_w = gamma[:, plant.m :] if forced else None
        sim = SimulatedPlant(A, B, phi, gamma[:, : plant.m], gamma_w)
    else:
        parts = plant.held_input_propagator(dt, np.eye(config.n) if forced else None)
        phi, gamma = (jnp.asarray(a, dtype=f) for a in parts[:2])
        gamma_w = jnp.asarray(parts[2], dtype=f) if forced else None
        sim = SimulatedPlant(None, None, phi, gamma, gamma_w)
    if not lagged or config.integrator == "euler":  # euler holds the step mean
        return sim
    A = jnp.asarray(plant.A, f) if sim.A is None else sim.A
    B = jnp.asarray(plant.B, f) if sim.B is None else sim.B
    tau = jnp.asarray(sc.params["actuator_lag"], f)
    return sim._replace(gamma_lag=lag_response(A, B, tau, dt))


def plant_step(config, sim: SimulatedPlant, x, u, w, transient=None):
    """Advance x over one step with the input u (and state forcing w) held.

    transient: [] or [m] the actuator lag's e of the step (``channels.LagState``; u is then
    its step mean), or None. rk4 and exact add its closed-form response ``sim.gamma_lag e``
    (plant plus lag is then exact to round-off for exact, and for rk4 on a nilpotent plant such
    as the chain); euler keeps the held mean (first order, as every euler step).
    """
    dt = config.dt

    def rhs(xx):
        if sim.A is None:
            dx = config.plant.rhs(xx, u)
        else:
            dx = matvec(sim.A, xx) + input_vector(sim.B, u)
        return dx if w is None else dx + w

    if config.integrator == "euler":
        return x + dt * rhs(x)
    if config.integrator == "rk4":
        x_next = rk4(rhs, x, dt)
    else:
        gamma_u = sim.gamma[:, 0] * u if jnp.ndim(u) == 0 else sim.gamma @ u
        x_next = sim.phi @ x + gamma_u
        x_next = x_next if w is None else x_next + sim.gamma_w @ w
    if transient is not None and sim.gamma_lag is not None:
        g = sim.gamma_lag
        x_next = x_next + (g[:, 0] * transient if jnp.ndim(transient) == 0 else g @ transient)
    return x_next
