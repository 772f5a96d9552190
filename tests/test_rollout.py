"""Rollout engine: convergence orders, exact solutions, noise statistics, delay, divergence."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from hyperjax.analysis.rates import rho
from hyperjax.core.ilf import Family, make_gains
from hyperjax.core.plant import chain_matrices
from hyperjax.core.solvers import ExactSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import compiled_programs, grid, metrics_frame, simulate
from hyperjax.engine.rollout import RolloutConfig, integrate_ode, make_scenario, rollout
from hyperjax.studies.bench.programs import hlo_ops

X0 = [[1.0, 0.0, 0.0]]


def final_state(config, gains, x0=X0, **axes):
    cfg = RolloutConfig(**{**config, "trace_every": config["steps"]})
    sc, _ = grid(x0=x0, gains=gains, **axes)
    _, tr = simulate(cfg, sc)
    return tr.x[:, -1]


@pytest.mark.parametrize("integrator,order", [("euler", 1.0), ("rk4", 4.0)])
def test_linear_control_convergence_order(integrator, order, paper_gains):
    g = paper_gains(0.5)
    A, B = chain_matrices(3)
    T = 2.0
    exact = scipy.linalg.expm((A + B @ PAPER_K[None, :]) * T) @ np.array(X0[0])
    errs = []
    for steps in (100, 200, 400):
        x = final_state(
            dict(
                controller="linear", dt=T / steps, steps=steps, integrator=integrator, tail_steps=1
            ),
            g,
        )
        errs.append(np.linalg.norm(x[0] - exact))
    observed = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(observed - order) < 0.15), observed


def test_exact_integrator_linear_control_is_exact(paper_gains):
    g = paper_gains(0.5)
    A, B = chain_matrices(3)
    exact = scipy.linalg.expm((A + B @ PAPER_K[None, :]) * 2.0) @ np.array(X0[0])
    x = final_state(
        dict(controller="linear", dt=0.05, steps=40, integrator="exact", tail_steps=1), g
    )
    np.testing.assert_allclose(x[0], exact, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("r,alpha", [(1, (1.0, 1.0)), (2, (1.0, 1.0, 1.0)), (2, (0.7, 1.3, 0.5))])
def test_comparison_equation_matches_nested_exponentials(r, alpha):
    """comlem y' = -a0 y prod sigma_i(y / y0) integrated by the engine's RK4 = y0 exp(-rho)."""
    y0, dt, steps = 2.0, 1e-3, 1500
    a = jnp.asarray(alpha)

    def sigma_prod(s):
        sig = -jnp.log(s) + a[r]
        prod = sig
        for i in range(2, r + 1):
            sig = jnp.log(sig / a[r - i + 2]) + a[r - i + 1]
            prod = prod * sig
        return prod

    errors = []
    for h in (dt, dt / 2):
        n_steps = int(round(steps * dt / h))
        ys = integrate_ode(
            lambda y: -a[0] * y * sigma_prod(y / y0), jnp.asarray(y0), h, n_steps, "rk4"
        )
        expected = y0 * np.exp(-rho(np.arange(n_steps + 1) * h, r, alpha))
        np.testing.assert_allclose(np.log(np.asarray(ys)), np.log(expected), rtol=1e-6, atol=1e-9)
        errors.append(np.max(np.abs(np.log(np.asarray(ys)[-1]) - np.log(expected[-1]))))
    assert (
        3.5 < np.log2(errors[0] / errors[1]) < 4.5
    )  # RK4's order on the hyperexponential solution


def test_vmapped_rollout_equals_single_rollout_bitwise(paper_gains):
    g = paper_gains(0.2)
    cfg = RolloutConfig(
        controller="hyperexponential",
        dt=1e-3,
        steps=300,
        noise=True,
        max_delay_steps=5,
        tail_steps=50,
    )
    sc, _ = grid(
        x0=[[0.5, 0, 0], [1.0, -0.5, 0.2]],
        gains=g,
        seeds=[0, 3],
        noise_power=[1e-5],
        delay_steps=[0, 5],
        sample_steps=[1, 7],
    )
    batched, _ = simulate(cfg, sc)
    single = jax.jit(lambda s: rollout(cfg, s)[0])
    for i in range(sc.x0.shape[0]):
        one = single(jax.tree_util.tree_map(lambda a, i=i: a[i], sc))
        for name, b, o in zip(batched._fields, batched, one, strict=True):
            np.testing.assert_array_equal(np.asarray(b)[i], np.asarray(o), err_msg=name)


def test_noise_is_band_limited_white_noise(paper_gains):
    """Held samples have variance p / t_c; seeds give reproducible, independent streams."""
    g = paper_gains(0.5)
    dt, hold, p = 1e-3, 4, 1e-5
    cfg = RolloutConfig(
        controller="linear", dt=dt, steps=40000, noise=True, trace_every=1, tail_steps=1
    )
    sc, _ = grid(
        x0=[[0.1, 0, 0]], gains=g, seeds=[1, 2, 1], noise_power=[p], noise_hold_steps=[hold]
    )
    _, tr = simulate(cfg, sc)
    noise = tr.noise  # [3, steps, n]
    np.testing.assert_array_equal(noise[0], noise[2])
    blocks = noise[0].reshape(-1, hold, 3)
    assert np.all(blocks == blocks[:, :1, :])  # held for t_c
    samples = blocks[:, 0, :].ravel()
    var = samples.var()
    se = np.sqrt(2.0 / samples.size) * p / (hold * dt)
    assert abs(var - p / (hold * dt)) < 4 * se
    assert abs(samples.mean()) < 4 * np.sqrt(p / (hold * dt) / samples.size)
    other = noise[1].reshape(-1, hold, 3)[:, 0, :].ravel()
    assert abs(np.corrcoef(samples, other)[0, 1]) < 4 / np.sqrt(samples.size)


@pytest.mark.parametrize("sampling", ["lyapunov", "zoh"])
def test_delay_shifts_applied_control(sampling, paper_gains):
    g = paper_gains(0.5)
    k = 7
    cfg = RolloutConfig(
        controller="finite_time",
        dt=1e-3,
        steps=200,
        max_delay_steps=10,
        trace_every=1,
        sampling=sampling,
        tail_steps=1,
    )
    sc, _ = grid(x0=X0, gains=g, delay_steps=[k], sample_steps=[3])
    _, tr = simulate(cfg, sc)
    np.testing.assert_array_equal(tr.u_applied[0, k:], tr.u_computed[0, :-k])
    assert np.all(tr.u_applied[0, :k] == 0.0)
    if sampling == "zoh":
        held = tr.u_computed[0].reshape(-1)[:198].reshape(-1, 3)
        assert np.all(held == held[:, :1])


@pytest.mark.parametrize("fam", ["finite_time", "hyperexponential"])
def test_no_nan_for_zero_huge_and_unstable_cases(fam, paper_gains):
    """x0 = 0, x0 = 1e300, and V held for 1 s with Euler (MATH.md point 6): flagged, never NaN."""
    g = paper_gains(0.5)
    cfg = RolloutConfig(
        controller=fam, dt=1e-2, steps=1500, integrator="euler", tail_steps=10, divergence_bound=1e6
    )
    sc, _ = grid(
        x0=[[0, 0, 0], [1e300, 0, 0], [1.0, 0, 0], [1e-200, 0, 0]], gains=g, sample_steps=[1, 100]
    )
    m, _ = simulate(cfg, sc)
    df = metrics_frame(m, cfg.eps)
    # floor_gain is NaN by definition when V never sits at Vmin (here: exact V, no floor)
    assert df["floor_gain"].isna().all() and (df["floor_fraction"] == 0).all()
    assert not df.drop(columns="floor_gain").isna().any().any()
    zero = df.iloc[:2]
    assert (
        not zero["diverged"].any()
        and (zero["final_norm"] == 0).all()
        and (zero["max_abs_u"] == 0).all()
    )
    assert df["diverged"][2] and df["diverged"][3]  # 1e300 is beyond the bound at once
    assert df["divergence_time"][2] == pytest.approx(cfg.dt)
    if fam == "finite_time":  # the held FT gain l^mu outruns Euler's stability limit
        assert df["diverged"][5] and not df["diverged"][4]
    for col in ("final_norm", "integral_norm2", "max_abs_u", "total_variation_u", "tail_max_norm"):
        assert np.all(np.isfinite(df[col])), col
    assert np.all(df["final_norm"][~df["diverged"]] <= cfg.divergence_bound)


def test_divergence_does_not_poison_other_trajectories(paper_gains):
    good = paper_gains(0.5)
    bad = make_gains(PAPER_P, -PAPER_K, 0.5)  # destabilising
    cfg = RolloutConfig(
        controller="hyperexponential", dt=1e-2, steps=500, tail_steps=10, divergence_bound=1e3
    )
    sc, _ = grid(x0=X0, gains=[good, bad])
    both, _ = simulate(cfg, sc)
    alone, _ = simulate(cfg, grid(x0=X0, gains=good)[0])
    assert bool(both.diverged[1]) and not bool(both.diverged[0])
    assert np.isfinite(both.divergence_time[1])
    for name, b, a in zip(both._fields, both, alone, strict=True):
        np.testing.assert_array_equal(np.asarray(b)[0], np.asarray(a)[0], err_msg=name)


def test_example1_sampled_ft_decreases_v_and_converges_exactly(paper_gains):
    """mu = 0.5, V sampled with period 1: V drops at every sample; exact plant reaches 1e-15."""
    g = paper_gains(0.5)
    dt, period, horizon = 1e-2, 100, 15.0
    cfg = RolloutConfig(
        controller="finite_time",
        dt=dt,
        steps=int(horizon / dt),
        integrator="exact",
        eps=(1e-15,),
        trace_every=period,
        tail_steps=1,
    )
    sc, _ = grid(x0=X0, gains=g, sample_steps=[period])
    m, tr = simulate(cfg, sc)
    log_v = tr.log_v[0]
    finite = log_v[np.isfinite(log_v)]
    assert finite.size >= 5 and np.all(np.diff(finite) < 0)
    assert np.all(np.isneginf(log_v[finite.size :]))  # then exactly 0 (V underflows honestly)
    assert m.first_hit_time[0, 0] < horizon and not m.diverged[0]


def test_exact_frozen_loop_matches_scipy_expm_with_noise(paper_gains):
    """Lyapunov-sampled FT with held noise: each step against scipy's expm of the affine loop."""
    g = paper_gains(0.5)
    dt, steps, period = 1e-2, 60, 10
    cfg = RolloutConfig(
        controller="finite_time",
        dt=dt,
        steps=steps,
        integrator="exact",
        noise=True,
        trace_every=1,
        tail_steps=1,
    )
    sc, _ = grid(
        x0=[[0.4, -0.2, 0.1]],
        gains=g,
        noise_power=[1e-4],
        noise_hold_steps=[3],
        sample_steps=[period],
    )
    _, tr = simulate(cfg, sc)
    A, B = chain_matrices(3)
    q = np.array([2.0, 1.5, 1.0])
    x = np.array([0.4, -0.2, 0.1])
    for k in range(steps):
        if k % period == 0:
            l = np.exp(-tr.log_v[0, k])
        gain = l ** (0.5 - 1) * PAPER_K * l**q  # u = l^(mu-1) K D(l) (x + n)
        M = np.zeros((4, 4))
        M[:3, :3] = A + B @ gain[None, :]
        M[:3, 3] = B[:, 0] * (gain @ tr.noise[0, k])
        x = (scipy.linalg.expm(M * dt) @ np.append(x, 1.0))[:3]
        np.testing.assert_allclose(tr.x[0, k], x, rtol=1e-9, atol=1e-13)


def test_second_call_with_new_values_does_not_recompile(paper_gains):
    cfg = RolloutConfig(controller="hyperexponential", dt=1e-3, steps=50, tail_steps=5, noise=True)
    sc1, _ = grid(x0=[[0.5, 0, 0], [0.2, 0, 0]], gains=paper_gains(0.2), noise_power=[1e-6])
    sc2, _ = grid(
        x0=[[0.1, 0.1, 0], [0.3, 0, 0.1]], gains=paper_gains(0.4), noise_power=[1e-5], seeds=[9]
    )
    simulate(cfg, sc1)
    before = compiled_programs()
    simulate(cfg, sc2)
    assert compiled_programs() == before


def test_chunked_equals_unchunked(paper_gains):
    cfg = RolloutConfig(controller="finite_time", dt=1e-3, steps=100, tail_steps=5)
    sc, _ = grid(
        x0=[[0.5, 0, 0], [0.2, 0.1, 0], [1, 1, 1]], gains=paper_gains(0.5), sample_steps=[1, 5]
    )
    whole, _ = simulate(cfg, sc)
    parts, _ = simulate(cfg, sc, chunk_size=4)
    for name, a, b in zip(whole._fields, whole, parts, strict=True):
        np.testing.assert_array_equal(a, b, err_msg=name)


def test_single_scenario_helper_and_validation(paper_gains):
    sc = make_scenario([1.0, 0, 0], paper_gains(0.5))
    m, _ = jax.jit(lambda s: rollout(RolloutConfig(steps=20, tail_steps=2), s))(sc)
    assert np.isfinite(float(m.final_norm))
    with pytest.raises(ValueError, match="max_delay_steps"):
        simulate(
            RolloutConfig(steps=20, tail_steps=2),
            grid(x0=X0, gains=paper_gains(0.5), delay_steps=[3])[0],
        )
    with pytest.raises(ValueError, match="tail_steps"):
        RolloutConfig(steps=20, tail_steps=30)
    with pytest.raises(ValueError, match="integrator"):
        RolloutConfig(integrator="rk45")
    with pytest.raises(ValueError, match="noise=True"):
        simulate(
            RolloutConfig(steps=20, tail_steps=2),
            grid(x0=X0, gains=paper_gains(0.5), noise_power=[1e-3])[0],
        )


def test_solver_is_a_rollout_setting(paper_gains):
    from hyperjax.core.solvers import PaperSolver

    g = paper_gains(0.2)
    sc, _ = grid(x0=[[0.5, 0, 0]], gains=g, v_min=[1e-3])
    exact, _ = simulate(
        RolloutConfig(controller=Family.HYPEREXPONENTIAL, solver=ExactSolver(), steps=2000), sc
    )
    paper, _ = simulate(
        RolloutConfig(controller=Family.HYPEREXPONENTIAL, solver=PaperSolver(), steps=2000), sc
    )
    assert float(paper.min_log_v[0]) >= np.log(1e-3) - 1e-12  # the floor holds
    assert float(exact.min_log_v[0]) < float(paper.min_log_v[0])


# A triple pole at -1: K = -(1, 3, 3) makes det(sI - A - BK) = (s + 1)^3, a defective loop
# (one Jordan block) whose eigenvectors are numerically parallel: eig-based exponentials fail.
TRIPLE_POLE_K = np.array([-1.0, -3.0, -3.0])


def _triple_pole_gains(mu=0.5):
    A, B = chain_matrices(3)
    a_cl = A + B @ TRIPLE_POLE_K[None, :]
    P = scipy.linalg.solve_continuous_lyapunov(a_cl.T, -np.eye(3))
    return make_gains(P, TRIPLE_POLE_K, mu), a_cl


def test_exact_integrator_is_exact_for_a_triple_pole():
    """Linear law: the whole 3 s run equals expm(A_cl T) x0; FT law, V held 5 steps, noise
    held 3: every step equals scipy's expm of the affine frozen loop, both to 1e-10."""
    g, a_cl = _triple_pole_gains()
    x0 = np.array([1.0, -0.5, 0.25])
    dt, steps = 1e-2, 300
    lin = final_state(
        dict(controller="linear", dt=dt, steps=steps, integrator="exact", tail_steps=1),
        g,
        x0=[x0],
    )
    np.testing.assert_allclose(lin[0], scipy.linalg.expm(a_cl * dt * steps) @ x0, rtol=1e-10)
    period = 5
    cfg = RolloutConfig(
        controller="finite_time",
        dt=dt,
        steps=steps,
        integrator="exact",
        noise=True,
        trace_every=1,
        tail_steps=1,
    )
    sc, _ = grid(x0=[x0], gains=g, noise_power=[1e-6], noise_hold_steps=[3], sample_steps=[period])
    _, tr = simulate(cfg, sc)
    A, B = chain_matrices(3)
    q = np.array([2.0, 1.5, 1.0])
    x = x0.copy()
    for k in range(steps):
        if k % period == 0:
            l = np.exp(-tr.log_v[0, k])
        gain = l ** (0.5 - 1) * TRIPLE_POLE_K * l**q  # u = l^(mu-1) K D(l) (x + n)
        M = np.zeros((4, 4))
        M[:3, :3] = A + B @ gain[None, :]
        M[:3, 3] = B[:, 0] * (gain @ tr.noise[0, k])
        x = (scipy.linalg.expm(M * dt) @ np.append(tr.x[0, k - 1] if k else x0, 1.0))[:3]
        np.testing.assert_allclose(tr.x[0, k], x, rtol=1e-10, atol=1e-300)
    levels = np.exp(-tr.log_v[0])
    assert levels.max() > 2.0 * levels.min()  # the level changed, so did tau = l^mu dt


def test_norm_is_exact_at_the_extremes_of_float64():
    """|x| near 1e308 (1 / max|x_i| is subnormal there) and near the smallest normals."""
    import mpmath

    from hyperjax.engine.rollout import _norm

    norm = jax.jit(_norm)
    for x in ([1e308, -1e308, 5e307], [1.7e308, 0.0, 0.0], [3e-308, -2e-308, 0.0], [3.0, 4.0, 0]):
        exact = float(mpmath.sqrt(sum(mpmath.mpf(v) ** 2 for v in x)))
        assert float(norm(jnp.asarray(x))) == pytest.approx(exact, rel=1e-15)
    assert float(norm(jnp.zeros(3))) == 0.0
    # a subnormal state: XLA's CPU arithmetic flushes subnormals to zero (and jnp.frexp reads
    # them as 0), so the plant sees 0 there; the norm must agree with that, never NaN or inf
    tiny = jnp.asarray([1e-310, 0.0, -3e-311])
    flushed = float(jax.jit(lambda a: a * 2.0)(tiny)[0]) == 0.0
    expected = 0.0 if flushed else float(np.hypot(1e-310, 3e-311))
    assert float(norm(tiny)) == pytest.approx(expected, rel=1e-12, abs=0.0)


def test_non_finite_state_is_flagged_even_below_the_bound(paper_gains):
    """A NaN state has a NaN norm, which no comparison with the bound flags: isfinite must."""
    cfg = RolloutConfig(controller="linear", dt=1e-2, steps=5, tail_steps=1)
    sc = make_scenario([np.nan, 0.0, 0.0], paper_gains(0.5))
    m, _ = jax.jit(lambda s: rollout(cfg, s))(sc)
    assert bool(m.diverged) and float(m.divergence_time) == pytest.approx(1e-2)


def test_traces_and_checkpoints_whose_period_leaves_a_remainder(paper_gains):
    """steps = 103 with a trace every 10 or a checkpoint every 25 steps: the metrics are the
    plain rollout's (to 1e-13: the padded program fuses differently, 1.3e-15 seen in the total
    variation of u, 1 ulp in x), the trace is every 10th state of the step-by-step trace, and
    the remainder adds no second copy of the step to the program (the last segment is padded
    with steps that leave the carry as it was)."""
    g = paper_gains(0.5)
    base = dict(controller="hyperexponential", dt=0.01, steps=103, tail_steps=20, noise=True)
    sc, _ = grid(x0=[[1.0, 0.0, 0.0], [0.0, -2.0, 0.5]], gains=g, noise_power=[1e-6], seeds=[3])
    plain, _ = simulate(RolloutConfig(**base), sc)
    every = simulate(RolloutConfig(**base, trace_every=1), sc)[1]
    traces = {}
    for extra in ({"trace_every": 10}, {"checkpoint_every": 25}):
        metrics, traces[tuple(extra)] = simulate(RolloutConfig(**base, **extra), sc)
        for name, value in plain._asdict().items():
            np.testing.assert_allclose(getattr(metrics, name), value, rtol=1e-13, err_msg=name)
    ten = traces[("trace_every",)]
    assert ten.x.shape[1] == 10  # 103 // 10 full segments
    np.testing.assert_allclose(ten.x, every.x[:, 9::10][:, :10], rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(ten.t, every.t[:, 9::10][:, :10])

    def ops(**extra):
        return hlo_ops(
            jax.jit(lambda s: rollout(RolloutConfig(**base, **extra), s))
            .lower(jax.tree_util.tree_map(lambda a: a[0], sc))
            .as_text()
        )

    assert ops(trace_every=10) < 1.1 * ops(trace_every=103)  # 103 = one full segment
    assert ops(checkpoint_every=25) < 1.1 * ops()
