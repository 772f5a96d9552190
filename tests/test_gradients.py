"""Gradients through rollouts: central finite differences, checkpointing, refusals."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyperjax.analysis.gradients import robustness_objective, value_and_grad
from hyperjax.core.solvers import PaperSolver
from hyperjax.design.presets import PAPER_K
from hyperjax.engine.batch import grid
from hyperjax.engine.rollout import RolloutConfig, rollout
from hyperjax.errors import NotDifferentiableError


def scenario_set(paper_gains, mu=0.2):
    sc, _ = grid(
        x0=[[0.5, 0, 0], [1.2, -0.3, 0.1]],
        gains=paper_gains(mu),
        seeds=[0, 1],
        noise_power=[1e-6],
        delay_steps=[3],
        sample_steps=[1, 5],
    )
    return sc


def central(f, params, name, h):
    """Central differences of f with respect to params[name] (every entry).

    Every leaf is passed as a float64 array: a weakly typed leaf beside the perturbed (strong)
    one would make jit compile f once per perturbed name (three programs of about 15 s each per
    case, measured) instead of once.
    """
    params = {k: jnp.asarray(v, dtype=jnp.float64) for k, v in params.items()}
    base = np.asarray(params[name], dtype=float)
    out = np.zeros_like(base)
    for idx in np.ndindex(base.shape):
        e = np.zeros_like(base)
        e[idx] = h
        plus = dict(params, **{name: jnp.asarray(base + e)})
        minus = dict(params, **{name: jnp.asarray(base - e)})
        out[idx] = (float(f(plus)) - float(f(minus))) / (2 * h)
    return out


@pytest.mark.parametrize(
    "controller,metric,integrator",
    [
        # RK4 evaluates the law four times per step (four times the program to differentiate):
        # once here, Euler for the other laws and metrics
        ("finite_time", "integral_norm2", "euler"),
        ("hyperexponential", "integral_norm2", "rk4"),
        ("hyperexponential", "final_log_v", "euler"),
        ("hyperexponential_fixed_time", "integral_norm2", "euler"),
    ],
)
def test_gradients_match_central_differences(controller, metric, integrator, paper_gains):
    cfg = RolloutConfig(
        controller=controller,
        dt=2e-3,
        steps=200,
        integrator=integrator,
        noise=True,
        max_delay_steps=3,
        tail_steps=20,
    )
    sc = scenario_set(paper_gains)
    f = jax.jit(robustness_objective(cfg, sc, metric))
    params = {
        "K": jnp.asarray(PAPER_K),
        "mu": jnp.asarray(0.2),
        "gain_scale": jnp.asarray(1.0),
        "x0": jnp.asarray([0.4, 0.1, -0.1]),
    }
    value, grads, n_div = value_and_grad(cfg, sc, params, metric)
    assert n_div == 0 and np.isfinite(value)
    for name, h in (("K", 1e-6), ("mu", 1e-6), ("gain_scale", 1e-6), ("x0", 1e-6)):
        fd = central(f, params, name, h)
        np.testing.assert_allclose(
            np.asarray(grads[name]),
            fd,
            rtol=1e-5,
            atol=1e-9 * abs(value),
            err_msg=f"{controller} {metric} {integrator} d/d{name}",
        )


def test_smooth_metric_gradients(paper_gains):
    cfg = RolloutConfig(
        controller="hyperexponential",
        dt=5e-3,
        steps=200,
        integrator="euler",
        tail_steps=50,
        eps=(0.2,),
    )
    sc, _ = grid(x0=[[0.5, 0, 0]], gains=paper_gains(0.2))
    params = {"gain_scale": jnp.asarray(1.0), "mu": jnp.asarray(0.2)}
    for metric in ("soft_tail_max_norm", "time_above_eps"):
        f = jax.jit(robustness_objective(cfg, sc, metric))
        _, grads, _ = value_and_grad(cfg, sc, params, metric)
        for name in params:
            np.testing.assert_allclose(grads[name], central(f, params, name, 1e-6), rtol=1e-5)


def test_checkpointed_gradient_equals_plain(paper_gains):
    sc = scenario_set(paper_gains)
    params = {"K": jnp.asarray(PAPER_K), "mu": jnp.asarray(0.2)}
    kwargs = dict(
        controller="hyperexponential",
        dt=2e-3,
        steps=200,
        noise=True,
        max_delay_steps=3,
        tail_steps=20,
    )
    plain = value_and_grad(RolloutConfig(**kwargs), sc, params)
    ckpt = value_and_grad(RolloutConfig(**kwargs, checkpoint_every=32), sc, params)
    assert plain[0] == ckpt[0]
    for name in params:
        np.testing.assert_allclose(plain[1][name], ckpt[1][name], rtol=1e-12)


def test_paper_solver_gradient_is_refused(paper_gains):
    cfg = RolloutConfig(controller="hyperexponential", solver=PaperSolver(), steps=20, tail_steps=2)
    sc, _ = grid(x0=[[0.5, 0, 0]], gains=paper_gains(0.2))
    with pytest.raises(NotDifferentiableError, match="exact"):
        value_and_grad(cfg, sc, {"gain_scale": 1.0})
    # also through plain jax.grad of the rollout: a clear error, not a silent zero
    one = jax.tree_util.tree_map(lambda a: a[0], sc)

    def integral(scale):
        gains = one.gains._replace(gain_scale=scale)
        return rollout(cfg, one._replace(gains=gains))[0].integral_norm2

    assert np.isfinite(float(integral(1.0)))
    with pytest.raises(NotDifferentiableError, match="Remark 1"):
        jax.grad(integral)(1.0)


def test_first_hit_time_is_refused_with_smooth_alternative(paper_gains):
    cfg = RolloutConfig(steps=20, tail_steps=2)
    sc, _ = grid(x0=[[0.5, 0, 0]], gains=paper_gains(0.2))
    with pytest.raises(NotDifferentiableError, match="time_above_eps"):
        value_and_grad(cfg, sc, {"mu": 0.2}, "first_hit_time")
    with pytest.raises(ValueError, match="unknown parameters"):
        value_and_grad(cfg, sc, {"gamma": 0.2})


def test_reverse_mode_through_the_exact_integrator_matches_finite_differences():
    """The exact frozen-loop step (scaling and squaring) has a reverse-mode derivative."""
    from hyperjax.core.ilf import make_gains
    from hyperjax.design.presets import PAPER_P
    from hyperjax.engine.rollout import make_scenario

    cfg = RolloutConfig(
        n=3, controller="hyperexponential", dt=1e-2, steps=30, integrator="exact", tail_steps=5
    )

    def f(scale):
        g = make_gains(PAPER_P, PAPER_K, 0.5)._replace(gain_scale=scale)
        return rollout(cfg, make_scenario(jnp.array([0.5, 0.0, 0.0]), g))[0].integral_norm2

    grad = float(jax.jit(jax.grad(f))(1.0))
    h = 1e-5
    jf = jax.jit(f)  # one compilation for both evaluations
    fd = (float(jf(1.0 + h)) - float(jf(1.0 - h))) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-6)
