"""The JAX baselines every speed figure is a ratio to: the naive and the honest rollout."""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from hyperjax.studies.bench.cases import DT, NAIVE_ITERATIONS


def _naive_rollout(x0, P, K, mu, *, family: str, dt: float, steps: int):
    """Straightforward rollout: V-space bisection on z @ P @ z every step, Euler, no log space."""
    n = x0.shape[0]
    q = 1.0 + (n - jnp.arange(1, n + 1)) * mu
    A = jnp.eye(n, k=1)
    B = jnp.zeros(n).at[-1].set(1.0)
    lam_max = jnp.linalg.eigvalsh(P)[-1]

    def l_of_v(v):
        return jnp.log(1.0 + (jnp.e - 1.0) / v) if family == "hyperexponential" else 1.0 / v

    def solve_v(x):
        # HE inside x'Px < 1: V in (0, 1]; FT: V <= max(1, sqrt(lambda_max) |x|)
        hi = 1.0 if family == "hyperexponential" else jnp.maximum(1.0, jnp.sqrt(lam_max * x @ x))

        def body(_, ab):
            a, b = ab
            c = 0.5 * (a + b)
            z = l_of_v(c) ** q * x
            above = z @ P @ z > 1.0  # the root lies above c
            return jnp.where(above, c, a), jnp.where(above, b, c)

        return jax.lax.fori_loop(0, NAIVE_ITERATIONS, body, (0.0, hi))[1]

    def step(carry, _):
        x, integral, u_max = carry
        l = l_of_v(solve_v(x))
        u = l ** (mu - 1.0) * (K @ (l**q * x))
        if family == "hyperexponential":
            u = jnp.where(x @ P @ x < 1.0, u, K @ x)
        x_next = x + dt * (A @ x + B * u)
        x_next = jnp.where(jnp.all(jnp.isfinite(x_next)), x_next, x)
        integral = integral + dt * (x_next @ x_next)
        return (x_next, integral, jnp.maximum(u_max, jnp.abs(u))), None

    (x, integral, u_max), _ = jax.lax.scan(step, (x0, 0.0, 0.0), None, length=steps)
    return jnp.linalg.norm(x), integral, u_max


@partial(jax.jit, static_argnames=("family", "steps"))
def naive_batch(x0, P, K, mu, *, family: str, steps: int):
    """The naive baseline over a batch x0 [b, n] (one device): (|x(T)|, int |x|^2, max |u|)."""
    return jax.vmap(lambda x: _naive_rollout(x, P, K, mu, family=family, dt=DT, steps=steps))(x0)


def _honest_rollout(x0, P, K, mu, lam, *, family: str, dt: float, steps: int):
    """Strongest straightforward rollout: 60 bisections on s = ln l, z @ P @ z, Euler.

    z = exp(q s) x. F(s) = z'Pz grows with s; F(S) >= lam_min |x|^2 e^(2 S min q) >= 1 and
    F(-S) <= lam_max |x|^2 e^(-2 S min q) <= 1 for S = (|ln lam_min| + |ln lam_max| +
    |ln |x|^2|) / (2 min q) + 1, so [-S, S] brackets the root for any x != 0.
    HE uses the root inside x'Px < 1 and u = Kx outside (hyperjax.core.controllers), FT everywhere.
    """
    n = x0.shape[0]
    q = 1.0 + (n - jnp.arange(1, n + 1)) * mu
    A = jnp.eye(n, k=1, dtype=x0.dtype)
    B = jnp.zeros(n, dtype=x0.dtype).at[-1].set(1.0)
    spread = jnp.abs(jnp.log(lam[0])) + jnp.abs(jnp.log(lam[-1]))

    def solve_s(x):
        half = (spread + jnp.abs(jnp.log(x @ x))) / (2.0 * jnp.min(q)) + 1.0

        def body(_, ab):
            lo, hi = ab
            mid = 0.5 * (lo + hi)
            z = jnp.exp(q * mid) * x
            above = z @ P @ z > 1.0  # F grows with s: the root lies below mid
            return jnp.where(above, lo, mid), jnp.where(above, mid, hi)

        lo, hi = jax.lax.fori_loop(0, NAIVE_ITERATIONS, body, (-half, half))
        return 0.5 * (lo + hi)

    def step(carry, _):
        x, norm, integral, u_max, tail_max, k = carry
        s = solve_s(x)
        u = jnp.exp((mu - 1.0) * s) * (K @ (jnp.exp(q * s) * x))
        if family == "hyperexponential":
            u = jnp.where(x @ P @ x < 1.0, u, K @ x)
        x_next = x + dt * (A @ x + B * u)
        norm_next = jnp.linalg.norm(x_next)
        integral = integral + 0.5 * dt * (norm**2 + norm_next**2)
        tail_max = jnp.where(
            k >= steps - min(100, steps), jnp.maximum(tail_max, norm_next), tail_max
        )
        carry = (x_next, norm_next, integral, jnp.maximum(u_max, jnp.abs(u)), tail_max, k + 1)
        return carry, None

    zero = jnp.zeros((), x0.dtype)
    init = (x0, jnp.linalg.norm(x0), zero, zero, zero, jnp.zeros((), jnp.int32))
    (_, norm, integral, u_max, tail_max, _), _ = jax.lax.scan(step, init, None, length=steps)
    return norm, integral, u_max, tail_max


@partial(jax.jit, static_argnames=("family", "steps"))
def honest_batch(x0, P, K, mu, *, family: str, steps: int):
    """The honest baseline over x0 [b, n] (one device): (|x(T)|, int |x|^2, max |u|, tail max).

    Tail max is over the last min(100, steps) steps, as in the bench's RolloutConfig.
    """
    lam = jnp.linalg.eigvalsh(P)
    return jax.vmap(lambda x: _honest_rollout(x, P, K, mu, lam, family=family, dt=DT, steps=steps))(
        x0
    )
