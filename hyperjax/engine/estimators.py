"""The estimation point of the step: what the controller is given in place of the state.

An estimator is a part with

- ``init(scenario, ctx) -> state``;
- ``estimate(state, y, u, scenario, ctx, k) -> (x_hat [n], state)``: at t_k, from the
  measurement y_k after the measurement channels (y = C x plus noise and quantisation; u the
  input computed at the previous step);
- ``advance(state, y, u, scenario, ctx, k) -> state``: over [t_k, t_k+1], once the input u_k
  the controller commands is known (an observer's model input; y_k held over the step).

Registered in ``ESTIMATORS`` by name (the kinds; an observer carries its design).

``state``: the controller is fed the measured state itself (y = x plus the measurement
channels' noise and quantisation), the loop every study simulated before observers.

``observer``: z' = A z + B u + S(e) e, e = C z - y, S(e) = L0 + |e|^(nu - 1) d(ln |e|) L
(``hyperjax.design.observers``: Luenberger for nu = 0, homogeneous finite time for nu < 0,
nearly fixed time with two degrees), on the nominal model (A, B, C) of the rollout's plant (so
model uncertainty reaches it), updated every integration step h = dt with u_k and y_k held:

- ``explicit``: z+ = z + h (A z + B u + S(e) e) (the HCS Toolbox's ``e_ho``);
- ``implicit``: z+ = (I - h (A + S C))^-1 (z + h B u - h S y), S at the current error (``si_ho``),
  solved by Woodbury's identity around I - h A (S C has rank p);
- ``exact`` (linear observer only): the exact response of the linear observer to the held
  u_k, y_k (the matrix exponential of the augmented block).

The initial estimate is z0 = estimate_fraction * x0 (axis ``estimate_fraction``, default 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax.numpy as jnp
import numpy as np

from hyperjax.core.ilf import fold_sum
from hyperjax.core.plant import held_propagator, input_vector, matvec
from hyperjax.design.observers import ObserverDesign
from hyperjax.engine.implementations import solve_small
from hyperjax.errors import InvalidParameterError

OBSERVER_UPDATES = ("explicit", "implicit", "exact")
# |e| below this is read as this in the gain S(e) (the HCS Toolbox's tolerance): S(e) e is
# still exactly 0 at e = 0, and the gain's powers |e|^(nu - 1 + q) stay finite
ERROR_FLOOR = 1e-20


@dataclass(frozen=True)
class Estimator:
    """Base class: the map from measurements to the state the controller uses."""

    name: ClassVar[str]
    # whether the estimate differs from the measurement (estimation-error metrics apply)
    observes: ClassVar[bool] = False

    def init(self, sc, ctx):
        return ()

    def estimate(self, state, y, u, sc, ctx, k):
        raise NotImplementedError

    def advance(self, state, y, u, sc, ctx, k):
        return state

    def check(self, plant) -> None:
        """Raise InvalidParameterError when this estimator cannot run on ``plant``."""


@dataclass(frozen=True)
class MeasuredState(Estimator):
    """The measured state, unchanged (full-state feedback)."""

    name = "state"

    def estimate(self, state, y, u, sc, ctx, k):
        return y, state

    def check(self, plant) -> None:
        if not plant.measures_state:
            raise InvalidParameterError(
                f"the plant measures y = C x ({plant.p} outputs of {plant.n} states): "
                "state feedback needs the whole state; use an observer (estimator=Observer(...))"
            )


@dataclass(frozen=True)
class Observer(Estimator):
    """The output-injection observer of ``design`` (module docstring), updated by ``update``."""

    design: ObserverDesign
    update: str = "explicit"

    name = "observer"
    observes = True

    def __post_init__(self):
        if not isinstance(self.design, ObserverDesign):
            raise InvalidParameterError(
                f"design must be a hyperjax.design.observers.ObserverDesign, got {self.design!r}"
            )
        if self.update not in OBSERVER_UPDATES:
            raise InvalidParameterError(
                f"the observer update must be one of {OBSERVER_UPDATES}, got {self.update!r}"
            )
        if self.update == "exact" and self.design.kind != "luenberger":
            raise InvalidParameterError(
                "the exact update is the linear observer's (a matrix exponential); the "
                f"{self.design.kind} observer takes 'explicit' or 'implicit'"
            )

    def check(self, plant) -> None:
        if (plant.n, plant.p) != (self.design.n, self.design.p):
            raise InvalidParameterError(
                f"the observer is designed for n = {self.design.n}, p = {self.design.p} but the "
                f"plant has n = {plant.n}, p = {plant.p}; design it for this plant's (A, C)"
            )

    def init(self, sc, ctx):
        return sc.params["estimate_fraction"] * sc.x0

    def estimate(self, state, y, u, sc, ctx, k):
        return state, state

    def _model(self, ctx):
        plant, f = ctx.config.plant, ctx.dtype
        return tuple(jnp.asarray(a, dtype=f) for a in (plant.A, plant.B, plant.C))

    def _scaled_gain(self, e_norm, f):
        """Return s [n] = |e|^(nu - 1 + q), the canonical rows' scales in S(e) (the near or the
        far degree by |e| for the fixed-time observer)."""
        d = self.design
        safe = jnp.maximum(e_norm, ERROR_FLOOR)
        near = d.nu - 1.0 + d.weights(d.nu)
        if d.nu_far is None:
            return safe ** jnp.asarray(near, dtype=f)
        far = d.nu_far - 1.0 + d.weights(d.nu_far)
        return safe ** jnp.where(safe <= 1.0, jnp.asarray(near, f), jnp.asarray(far, f))

    def _gain(self, e_norm, f) -> jnp.ndarray:
        """Return S(e) [n, p]."""
        d = self.design
        if d.kind == "luenberger":
            return jnp.asarray(d.linear_gain(), dtype=f)
        scale = self._scaled_gain(e_norm, f)
        left = jnp.asarray(d.T_inv.T, dtype=f)
        right = jnp.asarray(d.T.T @ d.L, dtype=f)
        return jnp.asarray(d.L0, dtype=f) + left @ (scale[:, None] * right)

    def advance(self, state, y, u, sc, ctx, k):
        A, B, C = self._model(ctx)
        f, h = ctx.dtype, ctx.dt
        z = state
        if self.update == "exact":
            S = self.design.linear_gain()
            plant = ctx.config.plant
            Phi, Gu, Gy = held_propagator(
                plant.A + S @ plant.C, np.hstack([plant.B, -S]), h, plant.m
            )
            return (
                matvec(jnp.asarray(Phi, f), z)
                + input_vector(jnp.asarray(Gu, f), u)
                + matvec(jnp.asarray(Gy, f), y)
            )
        e = matvec(C, z) - y
        e_norm = jnp.sqrt(fold_sum(e * e))
        S = self._gain(e_norm, f)
        drift = matvec(A, z) + input_vector(B, u)
        if self.update == "explicit":
            return z + h * (drift + matvec(S, e))
        # (N - h S C)^-1 r with N = I - h A, by Woodbury: N^-1 r + N^-1 h S q with
        # (I_p - h C N^-1 S) q = C N^-1 r. S grows without bound as |e| -> 0 (nu < 0), and this
        # form stays well conditioned there where the n x n solve does not
        plant = ctx.config.plant
        n_inv = jnp.asarray(np.linalg.inv(np.eye(plant.n) - h * plant.A), dtype=f)
        w = matvec(n_inv, z + h * input_vector(B, u) - h * matvec(S, y))
        ns = h * (n_inv @ S)
        q = solve_small(jnp.eye(C.shape[0], dtype=f) - C @ ns, matvec(C, w))
        return w + matvec(ns, q)


ESTIMATORS: dict[str, type[Estimator]] = {e.name: e for e in (MeasuredState, Observer)}

__all__ = [
    "ERROR_FLOOR",
    "ESTIMATORS",
    "OBSERVER_UPDATES",
    "Estimator",
    "MeasuredState",
    "Observer",
]
