"""The numpy reference against the JAX rollout, step by step, and its own maths.

Every comparison runs ``hyperjax.engine.batch.simulate`` with ``trace_every=1`` and feeds the
reference the scenario's leaves and the noise the JAX run drew (``Trace.noise``): metrics must
agree to 1e-9 relative, the paper solver's V sequence bit for bit, the exact solver's to 1e-12.
The perturbation channels (quantisers, saturation, lag, disturbances, uncertainty, jitter,
other plants) are compared in tests/test_reference_channels.py with the same tolerances.
"""

import dataclasses
import math
import os

import numpy as np
import pytest

from hyperjax.analysis.reference import (
    METRIC_NAMES,
    as_reference_gains,
    band_limited_noise,
    control,
    expm,
    jittered_sample_mask,
    reference_rollout,
    solve_log_l,
)
from hyperjax.core.ilf import Family
from hyperjax.core.plant import chain_matrices
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.axes import leaf_defaults
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.metrics import METRIC_NAMES as ROLLOUT_METRIC_NAMES
from hyperjax.engine.metrics import Metrics
from hyperjax.engine.rollout import RolloutConfig

# one state inside x'Px < 1, one outside (both branches of the two-branch laws)
X0 = [[0.3, -0.2, 0.1], [1.0, 0.5, -0.5]]
FAMILIES = [f.value for f in Family]
RTOL = 1e-9


def scenario_row(sc, i):
    """Return (x0 [n], gains, params) of row i of a batched Scenario, as numpy."""
    gains = {name: np.asarray(v[i]) for name, v in sc.gains._asdict().items()}
    params = {name: np.asarray(v[i]) for name, v in sc.params.items()}
    return np.asarray(sc.x0[i]), gains, params


def run_both(cfg_kwargs, gains, x0=X0, **axes):
    """Return [(jax metrics dict, jax trace dict, reference dict)] per initial state.

    The reference gets every leaf of the JAX scenario's row (so it sees the same v_min,
    sample_steps, ... including the defaults) and the noise the JAX run drew.
    """
    cfg = RolloutConfig(trace_every=1, **cfg_kwargs)
    sc, _ = grid(x0=x0, gains=gains, **{k: [v] for k, v in axes.items()})
    metrics, trace = simulate(cfg, sc)
    out = []
    for i in range(len(x0)):
        x, g, params = scenario_row(sc, i)
        ref = reference_rollout(cfg, x, g, noise=np.asarray(trace.noise[i]), trace=True, **params)
        jm = {name: np.asarray(getattr(metrics, name)[i]) for name in metrics._fields}
        jt = {name: np.asarray(getattr(trace, name)[i]) for name in trace._fields}
        out.append((jm, jt, ref))
    return out


def assert_agree(results, *, paper: bool, v_ulps: int = 0, log_v_rtol: float = 1e-12):
    for jm, jt, ref in results:
        assert set(Metrics._fields) <= set(jm) <= set(ref), "reference misses a metric"
        for name in jm:
            got, want = np.asarray(ref[name], dtype=float), jm[name].astype(float)
            np.testing.assert_allclose(got, want, rtol=RTOL, atol=0, err_msg=name)
        assert bool(ref["diverged"]) == bool(jm["diverged"])
        if paper and v_ulps == 0:  # Remark 1's bracket is dyadic: the V sequence matches exactly
            np.testing.assert_array_equal(ref["trace"]["log_v"], jt["log_v"])
        elif paper:
            # a bracket bisected down to adjacent floats: which end the midpoint rounds to
            # depends on the sign of Q within an ulp of its root, i.e. on rounding in ln F
            v_ref, v_jax = np.exp(ref["trace"]["log_v"]), np.exp(jt["log_v"])
            np.testing.assert_allclose(v_ref, v_jax, rtol=v_ulps * np.finfo(float).eps, atol=0)
        else:
            # ln V to 1e-12 absolute is V to 1e-12 relative: near x'Px = 1 (ln V ~ 0) a relative
            # bound on ln V would ask for more than the states' own agreement (~1e-14)
            np.testing.assert_allclose(
                ref["trace"]["log_v"], jt["log_v"], rtol=log_v_rtol, atol=1e-12
            )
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


if os.environ.get("HYPERJAX_REFERENCE_FULL", "0") == "1":
    # HYPERJAX_REFERENCE_FULL=1: the full product, linear once per triple without the paper
    # solver (it ignores V's solver): 28 XLA compilations
    MATRIX = [(f, *t) for f in FAMILIES for t in TRIPLES if not (f == "linear" and t[2] == "paper")]
else:
    # default (17 compilations, to keep the suite within its time): hyperexponential (the
    # paper's law) on all 8 (integrator, sampling, solver) triples, finite time and fixed time
    # on complementary half fractions (each still sees every pair of levels), linear once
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


@pytest.mark.parametrize(
    "family,solver",
    [("hyperexponential", "exact"), ("finite_time", "paper")],
)
def test_past_the_collapse_first_passage_and_tiny_v_match_jax(family, solver, paper_gains):
    """Horizon past the finite-time collapse (exact integrator, V updated every step): both
    reach every threshold down to 1e-12 at the same step and then x = 0 exactly. The exact
    solver's ln V falls to about -4e17 (V far below float64) before the collapse; Remark 1's
    sits on its floor Vmin = 1e-6 while the law, capped there, still drives x to 0."""
    v_min = 1e-6 if solver == "paper" else 1e-12
    cfg = dict(
        controller=family,
        integrator="exact",
        solver=PaperSolver() if solver == "paper" else ExactSolver(),
        steps=350,
        dt=2e-2,
        tail_steps=20,
        eps=(1e-3, 1e-6, 1e-9, 1e-12),
    )
    # near the collapse ln V = -l amplifies the states' ~1e-11 relative agreement: ln V to 1e-9
    results = run_both(cfg, paper_gains(0.5, 0.5), x0=[[0.3, -0.2, 0.1]], v_min=v_min)
    assert_agree(results, paper=solver == "paper", log_v_rtol=1e-9)
    jm, jt, ref = results[0]
    assert np.all(np.isfinite(jm["first_hit_time"])) and jm["first_hit_time"][-1] < 7.0
    assert jm["final_norm"] == 0.0 and ref["final_norm"] == 0.0
    finite = jt["log_v"][np.isfinite(jt["log_v"])]
    if solver == "exact":
        assert finite.min() < -1e15  # the tiny-V regime: V = e^(-l), l ~ 1e17
    else:
        assert finite.min() == pytest.approx(math.log(v_min), rel=1e-15)  # the floor
        assert np.isfinite(jm["floor_time"]) and jm["floor_fraction"] > 0.1
        assert jm["floor_gain"] == pytest.approx(1.0 / v_min, rel=1e-12)  # FT: l = 1 / Vmin


@pytest.mark.parametrize(
    "family,solver,max_delay",
    [
        ("finite_time", "exact", 0),  # exact / zoh: a second case beside the paper-solver one
        ("hyperexponential", "exact", 15),  # delay + exact
        ("hyperexponential_fixed_time", "paper", 15),
    ],
)
def test_exact_integrator_held_input_cases_match_jax(family, solver, max_delay, paper_gains):
    """exact with the input held over the step: zoh sampling, and a delay line with noise."""
    cfg = dict(
        controller=family,
        integrator="exact",
        sampling="zoh" if max_delay == 0 else "lyapunov",
        solver=PaperSolver(steps_per_update=2) if solver == "paper" else ExactSolver(),
        steps=200,
        dt=5e-3,
        tail_steps=20,
        noise=True,
        max_delay_steps=max_delay,
    )
    gains = paper_gains(0.5, 0.5)._replace(gain_scale=np.float64(0.9))
    axes = dict(noise_power=1e-6, noise_hold_steps=2, seeds=5, sample_steps=3)
    if max_delay:
        axes["delay_steps"] = 9
    results = run_both(cfg, gains, **axes)
    assert_agree(results, paper=solver == "paper")


def test_paper_solver_printed_recursion_matches_jax(paper_gains):
    """Remark 1 as printed (D(rho(V)) for every V): the outside state x'Px > 1 exercises it."""
    cfg = dict(
        controller="hyperexponential",
        solver=PaperSolver(recursion="printed"),
        steps=150,
        dt=4e-3,
        tail_steps=10,
    )
    results = run_both(cfg, paper_gains(0.5, 0.5), x0=[[2.0, 0.0, 0.0]], sample_steps=2)
    assert_agree(results, paper=True)


def test_divergence_flag_and_freeze_match_jax(paper_gains):
    """A destabilising gain: both flag the same step and freeze the same metrics."""
    gains = paper_gains(0.5)
    gains = gains._replace(K=-gains.K)  # gain_scale must be > 0; the sign goes into K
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
    assert set(Metrics._fields) == set(METRIC_NAMES) == set(ROLLOUT_METRIC_NAMES)


def test_reference_defaults_follow_leaf_defaults():
    """v_min, sample_steps, delay_steps, ... default to hyperjax.engine.axes.leaf_defaults.

    A paper-solver run with v_min left out must equal one with v_min = leaf_defaults' value
    (1e-6) and differ from the old default 1e-12 (FT under the paper solver hits the floor).
    """
    cfg = RolloutConfig(controller="finite_time", solver=PaperSolver(), steps=400, tail_steps=5)
    g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
    x0 = [0.3, -0.2, 0.1]
    default = reference_rollout(cfg, x0, g, trace=True)
    same = reference_rollout(cfg, x0, g, trace=True, v_min=leaf_defaults(3)["v_min"])
    old = reference_rollout(cfg, x0, g, trace=True, v_min=1e-12)
    np.testing.assert_array_equal(default["trace"]["log_v"], same["trace"]["log_v"])
    assert leaf_defaults(3)["v_min"] == 1e-6
    # a state disturbance enters along the input by default (matched, e_n = the chain's B)
    np.testing.assert_array_equal(
        leaf_defaults(3)["state_disturbance_direction"], chain_matrices(3)[1][:, 0]
    )
    assert not np.array_equal(default["trace"]["log_v"], old["trace"]["log_v"])


def test_reference_checks_leaves_and_switches():
    cfg = RolloutConfig(steps=10, tail_steps=5)
    g = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
    with pytest.raises(ValueError, match="unknown scenario parameters"):
        reference_rollout(cfg, [1.0, 0, 0], g, no_such_leaf=1.0)
    with pytest.raises(ValueError, match="saturation"):  # channel off: JAX refuses it too
        reference_rollout(cfg, [1.0, 0, 0], g, u_max=1.0)
    with pytest.raises(ValueError, match="uncertainty"):
        reference_rollout(cfg, [1.0, 0, 0], g, delta_A=np.ones((3, 3)))
    jit = dataclasses.replace(cfg, channels=("sampling_jitter",))
    with pytest.raises(ValueError, match="sample_mask"):
        reference_rollout(jit, [1.0, 0, 0], g, sampling_jitter=0.3)
    dist = dataclasses.replace(cfg, channels=("input_disturbance",))
    with pytest.raises(ValueError, match="input_disturbance_noise"):
        reference_rollout(dist, [1.0, 0, 0], g, input_disturbance_noise_power=1e-3)


def test_jittered_sample_mask_statistics():
    """The reference's own jitter rule: intervals max(1, round(h (1 + j U))), mean about h."""
    rng = np.random.default_rng(3)
    mask = jittered_sample_mask(rng, steps=60000, sample_steps=10, jitter=0.5)
    gaps = np.diff(np.flatnonzero(mask))
    assert mask[0] and gaps.min() >= 5 and gaps.max() <= 15
    assert set(np.unique(gaps)) == set(range(5, 16))
    assert gaps.mean() == pytest.approx(10.0, rel=0.02)
    tiny = jittered_sample_mask(rng, steps=1000, sample_steps=1, jitter=0.9)
    # at h = 1 step the cap j' = 1 - 0.5 / h = 0.5 leaves round(1 + 0.5 U) = 1: one-step
    # sampling cannot jitter without biasing the mean (which clipping at one step did)
    assert set(np.unique(np.diff(np.flatnonzero(tiny)))) == {1}
    two = jittered_sample_mask(rng, steps=40000, sample_steps=2, jitter=0.9)
    gaps2 = np.diff(np.flatnonzero(two))
    assert set(np.unique(gaps2)) == {1, 2, 3}
    assert gaps2.mean() == pytest.approx(2.0, rel=0.02)


def test_reference_expm_matches_scipy():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    rng = np.random.default_rng(5)
    for scale in (1e-3, 0.4, 3.0, 40.0):
        M = scale * rng.normal(size=(5, 5))
        np.testing.assert_allclose(expm(M), scipy_linalg.expm(M), rtol=1e-11, atol=1e-13)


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
