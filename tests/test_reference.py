"""The numpy reference against the JAX rollout, step by step, and its own maths.

Every comparison runs ``hyperjax.batch.simulate`` with ``trace_every=1`` and feeds the
reference the noise the JAX run drew (``Trace.noise``): metrics must agree to 1e-9 relative,
the paper solver's V sequence bit for bit, the exact solver's to 1e-12.
"""

import dataclasses
import math
import os

import numpy as np
import pytest

from hyperjax.batch import grid, simulate
from hyperjax.ilf import Family
from hyperjax.presets import PAPER_K, PAPER_P
from hyperjax.reference import (
    METRIC_NAMES,
    as_reference_gains,
    band_limited_noise,
    control,
    reference_rollout,
    solve_log_l,
)
from hyperjax.rollout import Metrics, RolloutConfig
from hyperjax.solvers import ExactSolver, PaperSolver

# one state inside x'Px < 1, one outside (both branches of the two-branch laws)
X0 = [[0.3, -0.2, 0.1], [1.0, 0.5, -0.5]]
FAMILIES = [f.value for f in Family]
RTOL = 1e-9


def run_both(cfg_kwargs, gains, x0=X0, **axes):
    """Return [(jax metrics dict, jax trace dict, reference dict)] per initial state."""
    cfg = RolloutConfig(trace_every=1, **cfg_kwargs)
    sc, _ = grid(x0=x0, gains=gains, **{k: [v] for k, v in axes.items()})
    metrics, trace = simulate(cfg, sc)
    out = []
    for i, x in enumerate(x0):
        ref = reference_rollout(
            cfg,
            x,
            gains,
            noise=np.asarray(trace.noise[i]),
            delay_steps=axes.get("delay_steps", 0),
            sample_steps=axes.get("sample_steps", 1),
            v_min=axes.get("v_min", 1e-12),
            trace=True,
        )
        jm = {name: np.asarray(getattr(metrics, name)[i]) for name in Metrics._fields}
        jt = {name: np.asarray(getattr(trace, name)[i]) for name in trace._fields}
        out.append((jm, jt, ref))
    return out


def assert_agree(results, *, paper: bool):
    for jm, jt, ref in results:
        assert set(Metrics._fields) <= set(ref), "reference misses a metric"
        for name in Metrics._fields:
            got, want = np.asarray(ref[name], dtype=float), jm[name].astype(float)
            np.testing.assert_allclose(got, want, rtol=RTOL, atol=0, err_msg=name)
        assert bool(ref["diverged"]) == bool(jm["diverged"])
        if paper:  # Remark 1's bracket is dyadic: the V sequence matches exactly
            np.testing.assert_array_equal(ref["trace"]["log_v"], jt["log_v"])
        else:
            np.testing.assert_allclose(ref["trace"]["log_v"], jt["log_v"], rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(ref["trace"]["x"], jt["x"], rtol=1e-9, atol=1e-15)
        np.testing.assert_allclose(
            ref["trace"]["u_applied"], jt["u_applied"], rtol=1e-9, atol=1e-13
        )


TRIPLES = [
    (integrator, sampling, solver)
    for integrator in ("euler", "rk4")
    for sampling in ("lyapunov", "zoh")
    for solver in ("exact", "paper")
]


def _parity(triple) -> int:
    integrator, sampling, solver = triple
    return (integrator == "rk4") + (sampling == "zoh") + (solver == "paper")


if os.environ.get("HYPERJAX_REFERENCE_QUICK", "0") != "1":
    # the full product, linear once per triple without the paper solver (it ignores V's
    # solver): 28 XLA compilations, about 30 s on 2 idle cores
    MATRIX = [(f, *t) for f in FAMILIES for t in TRIPLES if not (f == "linear" and t[2] == "paper")]
else:
    # HYPERJAX_REFERENCE_QUICK=1: hyperexponential (the paper's law) on all 8 (integrator,
    # sampling, solver) triples, finite time and fixed time on complementary half fractions
    # (each still sees every pair of levels), linear once
    MATRIX = (
        [("hyperexponential", *t) for t in TRIPLES]
        + [("finite_time", *t) for t in TRIPLES if _parity(t) % 2 == 0]
        + [("hyperexponential_fixed_time", *t) for t in TRIPLES if _parity(t) % 2 == 1]
        + [("linear", "rk4", "lyapunov", "exact")]
    )


@pytest.mark.parametrize("family,integrator,sampling,solver", MATRIX)
def test_matrix_matches_jax(family, integrator, sampling, solver, paper_gains):
    """family x {euler, rk4} x {lyapunov, zoh} x {exact, paper} against the JAX rollout.

    rk4 with lyapunov sampling runs with noise (held over the stages); the other noisy paths
    are covered by the exact-integrator and delay tests below (noise costs compile time).
    """
    noisy = integrator == "rk4" and sampling == "lyapunov"
    cfg = dict(
        controller=family,
        integrator=integrator,
        sampling=sampling,
        solver=PaperSolver() if solver == "paper" else ExactSolver(),
        steps=250,
        dt=4e-3,
        tail_steps=50,
        noise=noisy,
    )
    axes = dict(noise_power=1e-6, noise_hold_steps=3, seeds=7) if noisy else {}
    results = run_both(
        cfg, paper_gains(0.5, 0.5), sample_steps=3 if sampling == "zoh" else 2, **axes
    )
    assert_agree(results, paper=solver == "paper")


@pytest.mark.parametrize(
    "family,sampling,solver",
    [
        ("finite_time", "lyapunov", "exact"),
        ("hyperexponential_fixed_time", "lyapunov", "paper"),
        ("hyperexponential", "zoh", "paper"),
    ],
)
def test_exact_integrator_matches_jax(family, sampling, solver, paper_gains):
    """exact: frozen linear loop (lyapunov, matrix exponential) and held input (zoh)."""
    cfg = dict(
        controller=family,
        integrator="exact",
        sampling=sampling,
        solver=PaperSolver() if solver == "paper" else ExactSolver(),
        steps=200,
        dt=5e-3,
        tail_steps=20,
        noise=True,
    )
    results = run_both(
        cfg, paper_gains(0.2, 0.3), noise_power=1e-6, noise_hold_steps=2, seeds=3, sample_steps=2
    )
    assert_agree(results, paper=solver == "paper")


@pytest.mark.parametrize(
    "family,integrator,solver",
    [
        ("hyperexponential", "euler", "exact"),
        ("finite_time", "rk4", "paper"),
    ],
)
def test_delayed_noisy_case_matches_jax(family, integrator, solver, paper_gains):
    """Delay line (held input), noise, sampled V, Remark 1 with several STEPs per update."""
    cfg = dict(
        controller=family,
        integrator=integrator,
        solver=PaperSolver(steps_per_update=3) if solver == "paper" else ExactSolver(),
        steps=300,
        dt=2e-3,
        tail_steps=30,
        noise=True,
        max_delay_steps=25,
    )
    gains = paper_gains(0.5, 0.5)._replace(gain_scale=np.float64(1.2))
    results = run_both(
        cfg,
        gains,
        noise_power=1e-5,
        noise_hold_steps=5,
        seeds=11,
        delay_steps=12,
        sample_steps=2,
        v_min=1e-9,
    )
    assert_agree(results, paper=solver == "paper")


def test_divergence_flag_and_freeze_match_jax(paper_gains):
    """A destabilising gain: both flag the same step and freeze the same metrics."""
    gains = paper_gains(0.5)._replace(gain_scale=np.float64(-1.0))
    cfg = dict(
        controller="hyperexponential", steps=400, dt=1e-2, tail_steps=50, divergence_bound=10.0
    )
    results = run_both(cfg, gains)
    for _, _, ref in results:
        assert ref["diverged"] and math.isfinite(ref["divergence_time"])
    assert_agree(results, paper=False)


# ----------------------------------------------------------------- the reference's own maths


def test_solve_log_l_closed_form_and_extremes():
    P = np.asarray(PAPER_P)
    x = np.array([0.3, -0.2, 0.1])
    s = solve_log_l(x, P, [1.0, 1.0, 1.0])  # l^2 x'Px = 1
    assert s == pytest.approx(-0.5 * math.log(x @ P @ x), abs=1e-15)
    q = [2.0, 1.5, 1.0]
    for scale in (1e-200, 1e-12, 1.0, 1e12, 1e200):  # no under- or overflow
        s = solve_log_l(scale * x, P, q)
        z = (scale * x) * np.exp(np.array(q) * s) if abs(s) < 300 else None
        assert math.isfinite(s)
        if z is not None:
            assert z @ P @ z == pytest.approx(1.0, rel=1e-14)


def test_ft_and_he_laws_coincide_inside_the_ellipsoid():
    """MATH.md point 1: with V exact, FT and HE give the same u inside x'Px < 1."""
    g = as_reference_gains({"P": PAPER_P, "K": PAPER_K, "mu": 0.5})
    rng = np.random.default_rng(0)
    for _ in range(20):
        y = rng.normal(size=3)
        y *= 0.9 * rng.uniform() / math.sqrt(y @ g.P @ y)
        s = solve_log_l(y, g.P, 1.0 + (2 - np.arange(3)) * g.mu)
        log_v_ft = -s
        l = math.exp(s)
        log_v_he = math.log(math.e - 1.0) - math.log(math.expm1(l))
        u_ft = control(Family.FINITE_TIME, log_v_ft, False, y, g)
        u_he = control(Family.HYPEREXPONENTIAL, log_v_he, False, y, g)
        assert u_he == pytest.approx(u_ft, rel=1e-12)


def test_origin_gives_zero_control_and_no_nan():
    cfg = RolloutConfig(controller="finite_time", steps=20, tail_steps=5)
    g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
    for solver in (ExactSolver(), PaperSolver()):
        out = reference_rollout(dataclasses.replace(cfg, solver=solver), [0, 0, 0], g)
        assert out["final_norm"] == 0.0 and out["max_abs_u"] == 0.0
        assert out["final_log_v"] == -math.inf and not out["diverged"]


def test_metric_names_cover_rollout_metrics():
    assert set(Metrics._fields) == set(METRIC_NAMES)


def test_band_limited_noise_statistics():
    rng = np.random.default_rng(1)
    n = band_limited_noise(rng, steps=40000, n=3, power=1e-4, hold_steps=4, dt=1e-3)
    assert n.shape == (40000, 3)
    blocks = n.reshape(-1, 4, 3)
    assert np.all(blocks == blocks[:, :1, :])  # held over the sample time
    assert np.var(blocks[:, 0, :]) == pytest.approx(1e-4 / 4e-3, rel=0.05)


def test_reference_rejects_noise_without_noise_config():
    cfg = RolloutConfig(steps=10, tail_steps=5)
    g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
    with pytest.raises(ValueError, match="noise"):
        reference_rollout(cfg, [1.0, 0, 0], g, noise=np.ones((10, 3)))
