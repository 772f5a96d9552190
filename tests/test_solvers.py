"""Exact and paper V solvers: accuracy against a 50-digit reference, derivatives, Remark 1."""

import jax
import jax.numpy as jnp
import mpmath as mp
import numpy as np
import pytest

from hyperjax.core.controllers import feedback, gain_level
from hyperjax.core.ilf import Family, ilf_value, make_gains, quadratic_form
from hyperjax.core.plant import fixed_time_weights, weights
from hyperjax.core.solvers import (
    ExactSolver,
    PaperSolver,
    exact_log_v,
    log_dilation_root,
    make_solver,
)
from hyperjax.design.presets import PAPER_K, PAPER_P

EPS = np.finfo(np.float64).eps


def mp_root(x, P, w):
    """50-digit bisection for s = ln l with x' D_w(e^s) P D_w(e^s) x = 1 (slow reference)."""
    mp.mp.dps = 50
    xs = [mp.mpf(float(v)) for v in x]

    def F(s):
        z = [xs[i] * mp.e ** (s * mp.mpf(float(w[i]))) for i in range(len(xs))]
        return (
            sum(
                mp.mpf(float(P[i, j])) * z[i] * z[j] for i in range(len(xs)) for j in range(len(xs))
            )
            - 1
        )

    lo, hi = mp.mpf(-2000), mp.mpf(2000)
    for _ in range(200):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if F(mid) < 0 else (lo, mid)
    return lo


@pytest.mark.parametrize("scale", [1e-300, 1e-100, 1e-12, 1e-3, 1.0, 1e3, 1e100])
@pytest.mark.parametrize("mu", [0.2, 0.5, 1.0])
def test_exact_root_matches_50_digit_reference(scale, mu, rng):
    w = weights(3, mu)
    root = jax.jit(lambda x: log_dilation_root(x, jnp.asarray(PAPER_P), jnp.asarray(w), 64))
    for _ in range(3):
        x = rng.normal(size=3) * scale
        s = float(root(jnp.asarray(x)))
        ref = mp_root(x, PAPER_P, w)
        # relative error of l = e^s is |ds|: a few ulp of s (s itself is stored in float64)
        assert abs(float(mp.mpf(s) - ref)) <= 4 * EPS * max(1.0, abs(s)), (x, s, ref)


def test_exact_root_n4_random_spd(rng):
    n = 4
    M = rng.normal(size=(n, n))
    P = M @ M.T + n * np.eye(n)
    w = weights(n, 0.3)
    for scale in (1e-8, 1.0, 1e8):
        x = rng.normal(size=n) * scale
        s = float(log_dilation_root(jnp.asarray(x), jnp.asarray(P), jnp.asarray(w), 64))
        assert abs(float(mp.mpf(s) - mp_root(x, P, w))) <= 4 * EPS * max(1.0, abs(s))


def test_zero_state_gives_minus_inf_and_no_nan(paper_gains):
    g = paper_gains(0.5)
    for fam in Family:
        log_v = exact_log_v(fam, jnp.zeros(3), g)
        assert np.isneginf(log_v) or fam == Family.LINEAR
    grad = jax.grad(lambda x: log_dilation_root(x, g.P, jnp.asarray(weights(3, 0.5)), 64))(
        jnp.zeros(3)
    )
    assert np.all(np.isfinite(grad))


def _central(f, x, h):
    x = np.asarray(x, dtype=float)
    out = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        e = np.zeros_like(x)
        e[idx] = h
        out[idx] = (f(x + e) - f(x - e)) / (2 * h)
    return out


@pytest.mark.parametrize(
    "fam", [Family.FINITE_TIME, Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME]
)
def test_log_v_derivatives_match_central_differences(fam, rng):
    x0 = (
        np.array([0.3, -0.2, 0.1])
        if fam != Family.HYPEREXPONENTIAL_FIXED_TIME
        else np.array([1.2, -0.4, 0.3])
    )

    def lv(x, P, mu, nu):
        return exact_log_v(fam, x, make_gains(P, PAPER_K, mu, nu))

    grads = jax.grad(lv, argnums=(0, 1, 2, 3))(jnp.asarray(x0), jnp.asarray(PAPER_P), 0.4, 0.5)
    fd_x = _central(lambda x: float(lv(jnp.asarray(x), PAPER_P, 0.4, 0.5)), x0, 1e-6)
    np.testing.assert_allclose(grads[0], fd_x, rtol=1e-6, atol=1e-9)
    # P perturbed symmetrically: compare directional derivatives
    E = rng.normal(size=(3, 3))
    E = E + E.T
    fd_P = (
        float(lv(x0, PAPER_P + 1e-6 * E, 0.4, 0.5)) - float(lv(x0, PAPER_P - 1e-6 * E, 0.4, 0.5))
    ) / 2e-6
    np.testing.assert_allclose(np.sum(np.asarray(grads[1]) * E), fd_P, rtol=1e-6)
    fd_mu = (
        float(lv(x0, PAPER_P, 0.4 + 1e-6, 0.5)) - float(lv(x0, PAPER_P, 0.4 - 1e-6, 0.5))
    ) / 2e-6
    np.testing.assert_allclose(grads[2], fd_mu, rtol=1e-6, atol=1e-10)
    fd_nu = (
        float(lv(x0, PAPER_P, 0.4, 0.5 + 1e-6)) - float(lv(x0, PAPER_P, 0.4, 0.5 - 1e-6))
    ) / 2e-6
    np.testing.assert_allclose(grads[3], fd_nu, rtol=1e-6, atol=1e-10)


def test_root_solves_ilf(paper_gains, rng):
    g = paper_gains(0.2)
    for fam in (Family.FINITE_TIME, Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME):
        for scale in (1e-6, 0.3, 5.0):
            x = jnp.asarray(rng.normal(size=3) * scale)
            log_v = exact_log_v(fam, x, g)
            assert abs(float(ilf_value(fam, log_v, x, g))) < 1e-12


@pytest.mark.parametrize("fam", [Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME])
def test_log_v_continuous_across_unit_ellipsoid(fam, paper_gains, rng):
    g = paper_gains(0.5)
    for _ in range(5):
        d = rng.normal(size=3)
        d /= np.sqrt(float(quadratic_form(jnp.asarray(d), g.P)))  # on x'Px = 1
        inside = exact_log_v(fam, jnp.asarray(d * (1 - 1e-9)), g)
        outside = exact_log_v(fam, jnp.asarray(d * (1 + 1e-9)), g)
        assert float(inside) < 0.0 <= float(outside)
        assert abs(float(inside)) < 1e-8 and abs(float(outside)) < 1e-8


@pytest.mark.parametrize(
    "fam", [Family.FINITE_TIME, Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME]
)
def test_paper_solver_converges_to_exact_v(fam, paper_gains):
    g = paper_gains(0.5)
    solver = PaperSolver(steps_per_update=1)
    for x in ([0.3, -0.1, 0.05], [1e-4, 0.0, 0.0], [2.0, 1.0, -1.0]):
        x = jnp.asarray(x)
        state = solver.init()
        step = jax.jit(lambda st, x=x: solver.step(st, fam, x, g, 1e-300))
        for _ in range(200):
            state = step(state)
        exact = float(exact_log_v(fam, x, g))
        assert abs(float(jnp.log(state.b)) - exact) < 1e-12
        # the bracket (a, b) collapses onto the root
        assert float(state.a) <= float(state.b)
        assert abs(float(jnp.log(state.a)) - exact) < 1e-12


def test_paper_solver_combined_recursion_hand_traced(paper_gains):
    """Default (combined Q1 / Q2) recursion, hand-traced: grow from b = 1, bisect; Vmin floor."""
    g = paper_gains(0.5)
    fam = Family.HYPEREXPONENTIAL
    x = jnp.asarray([2.0, 0.0, 0.0])  # x'Px = 13.2: V > 1, so b doubles first
    solver = PaperSolver()
    st = solver.init()
    st = solver.step(st, fam, x, g, 1e-3)
    assert (float(st.a), float(st.b)) == (1.0, 2.0)
    st = solver.step(st, fam, x, g, 1e-3)
    assert (float(st.a), float(st.b)) == (2.0, 4.0)
    # V(x) = sqrt(13.2476) = 3.64 lies in (2, 4): bisection c = 3 -> a = 3
    st = solver.step(st, fam, x, g, 1e-3)
    assert (float(st.a), float(st.b)) == (3.0, 4.0)
    # a small state drives b down by halving a, never below Vmin
    tiny = jnp.asarray([1e-9, 0.0, 0.0])
    for _ in range(60):
        st = solver.step(st, fam, tiny, g, 1e-3)
    assert float(st.a) == 1e-3 and float(st.b) == 1e-3


def test_paper_solver_caps_gain_by_vmin(paper_gains):
    """Vmin caps the HE gain at l = rho(Vmin) ~ ln(1/Vmin) but the FT gain at 1/Vmin."""
    g = paper_gains(0.5)
    v_min = 1e-6
    tiny = jnp.asarray([1e-30, 0.0, 0.0])
    solver = PaperSolver(steps_per_update=200)
    level = {}
    for fam in (Family.FINITE_TIME, Family.HYPEREXPONENTIAL):

        @jax.jit
        def capped(x, g, fam=fam):
            _, log_v, outer = solver.update(solver.init(), fam, x, g, v_min)
            return (
                log_v,
                outer,
                gain_level(fam, log_v, outer, g).s,
                feedback(fam, log_v, outer, x, g),
            )

        log_v, outer, s, u = capped(tiny, g)
        assert abs(float(log_v) - np.log(v_min)) < 1e-12  # V_i = b sticks at the floor
        assert not bool(outer)
        level[fam] = float(np.exp(s))
        # the law is l^(mu-1) K D(l) x = K_1 x_1 l^(mu - 1 + q_1), q_1 = 1 + 2 mu: 3 mu here
        assert float(u) == pytest.approx(PAPER_K[0] * 1e-30 * level[fam] ** 1.5, rel=1e-12)
    assert level[Family.FINITE_TIME] == pytest.approx(1.0 / v_min, rel=1e-12)
    # rho(Vmin) = ln(1 + (e - 1)/Vmin) = 14.357 ~ ln(1/Vmin) = 13.8
    assert level[Family.HYPEREXPONENTIAL] == pytest.approx(np.log1p((np.e - 1) / v_min), rel=1e-12)
    # the cap is active: with V exact, l solves P_11 x_1^2 l^(2 q_1) = 1, l ~ 7e14 here
    exact = (PAPER_P[0, 0] * 1e-60) ** (-1.0 / (2.0 * 2.0))
    assert exact > 1e3 * level[Family.HYPEREXPONENTIAL]


def test_make_solver_rejects_unknown():
    with pytest.raises(ValueError, match="one of 'exact', 'paper'"):
        make_solver("newton")
    with pytest.raises(ValueError, match="iterations"):
        ExactSolver(iterations=0)
    with pytest.raises(ValueError, match="steps_per_update"):
        PaperSolver(steps_per_update=0)


@pytest.mark.parametrize("mu", [0.1, 0.2, 0.5, 1.0])
def test_newton_matches_bisection_to_1e12_over_all_scales(mu, rng):
    """Safeguarded Newton (8 steps, cold start) equals 64 bisections to 1e-12 relative in l."""
    w = jnp.asarray(weights(3, mu))
    P = jnp.asarray(PAPER_P)
    X = jnp.asarray(rng.normal(size=(600, 3)) * 10.0 ** rng.uniform(-300, 300, size=(600, 1)))
    bis = jax.vmap(lambda x: log_dilation_root(x, P, w, 64))(X)
    newton = jax.vmap(lambda x: log_dilation_root(x, P, w, 8, "newton"))(X)
    assert float(jnp.max(jnp.abs(jnp.expm1(newton - bis)))) < 1e-12


def test_newton_warm_start_and_derivative(paper_gains):
    g = paper_gains(0.5)
    w = jnp.asarray(weights(3, 0.5))
    x = jnp.asarray([0.3, -0.2, 0.1])
    exact = log_dilation_root(x, g.P, w, 64)
    # a warm start next to the root converges in 2 steps; one outside the bracket is ignored
    assert abs(float(log_dilation_root(x, g.P, w, 2, "newton", exact + 1e-3) - exact)) < 1e-13
    assert abs(float(log_dilation_root(x, g.P, w, 8, "newton", 1e6) - exact)) < 1e-13
    grad_n = jax.grad(lambda xx: log_dilation_root(xx, g.P, w, 8, "newton"))(x)
    grad_b = jax.grad(lambda xx: log_dilation_root(xx, g.P, w, 64))(x)
    np.testing.assert_allclose(grad_n, grad_b, rtol=1e-12)


def test_newton_solver_in_rollouts_matches_bisection(paper_gains):
    from hyperjax.engine.batch import grid, simulate
    from hyperjax.engine.rollout import RolloutConfig

    sc, _ = grid(
        x0=[[0.5, 0, 0], [2.0, 1.0, -1.0], [1e-8, 0, 0]],
        gains=paper_gains(0.2),
        sample_steps=[1, 10],
    )
    runs = {}
    for method in ("newton", "bisection"):
        cfg = RolloutConfig(
            controller="hyperexponential",
            steps=400,
            tail_steps=10,
            solver=ExactSolver(method=method),
        )
        runs[method], _ = simulate(cfg, sc)
    for name in ("final_norm", "integral_norm2", "final_log_v", "max_abs_u"):
        np.testing.assert_allclose(
            getattr(runs["newton"], name), getattr(runs["bisection"], name), rtol=1e-12
        )


@pytest.mark.parametrize("fam", [Family.FINITE_TIME, Family.HYPEREXPONENTIAL])
def test_warm_newton_every_update_matches_bisection(fam, paper_gains):
    """4 warm Newton steps per update give each update's l to 1e-12 of 64 bisection steps.

    Noisy measurements, V sampled every step and every 25 steps, a start outside x'Px < 1
    (HE crosses the branch boundary), 3 s of Euler.
    """
    from hyperjax.core.ilf import log_rho
    from hyperjax.engine.batch import grid, simulate
    from hyperjax.engine.rollout import RolloutConfig

    sc, _ = grid(
        x0=[[1.5, 0.0, 0.0], [0.2, -0.1, 0.05]],
        gains=paper_gains(0.2),
        noise_power=[1e-6],
        sample_steps=[1, 25],
    )
    traces = {}
    for method in ("newton", "bisection"):
        cfg = RolloutConfig(
            controller=fam,
            steps=3000,
            tail_steps=10,
            noise=True,
            trace_every=1,
            solver=ExactSolver(method=method),
        )
        traces[method] = simulate(cfg, sc)[1].log_v

    def log_l(log_v):
        log_v = jnp.asarray(log_v)
        if fam == Family.FINITE_TIME:
            return -log_v
        return jnp.where(log_v > 0, -log_v, log_rho(jnp.minimum(log_v, 0.0)))

    ds = np.abs(np.asarray(log_l(traces["newton"]) - log_l(traces["bisection"])))
    assert ds.max() < 1e-12, ds.max()


def test_newton_count_after_measurement_jumps_is_documented():
    """The stated accuracy of the default count, where it ends: with noise held over 10 steps
    (the benchmark's noise-and-delay case, power 1e-5, delay 50 ms) the measurement jumps and s
    with it (by up to 1.8 between updates on these 2 trajectories x 2000 steps); 4 warm Newton
    steps then leave 2.5e-9 in s against 64 bisection steps, in 8.6 % of the updates, and 5
    steps stay within 1e-12 (ExactSolver's docstring, README: 256 trajectories)."""
    from dataclasses import replace

    from hyperjax.core.ilf import log_rho
    from hyperjax.engine.batch import simulate
    from hyperjax.studies.bench import CASES, scenarios

    case = CASES["he_noise_delay"]
    base = replace(case.config(2000), trace_every=1)
    two = jax.tree_util.tree_map(lambda a: a[:2], scenarios(case, 256))

    def log_l(solver):
        log_v = simulate(replace(base, solver=solver), two)[1].log_v
        return np.asarray(jnp.where(log_v > 0, -log_v, log_rho(jnp.minimum(log_v, 0.0))))

    root = log_l(ExactSolver(method="bisection"))
    four = np.abs(log_l(ExactSolver()) - root)
    five = np.abs(log_l(ExactSolver(iterations=5)) - root)
    assert ExactSolver().iterations == 4
    assert 1e-10 < four.max() < 1e-8 and 0.01 < np.mean(four > 1e-12) < 0.2
    assert five.max() < 1e-12


def test_paper_solver_printed_recursion_uses_rho_for_every_v(paper_gains):
    """recursion='printed' compares x' D(rho(V)) P D(rho(V)) x with 1 for every V (Remark 1 as
    printed). x = (2, 0, 0), x'Px = 13.2: by hand, rho(2) = 0.620 gives 1.95 > 1 (grow) and
    rho(3) = 0.453 gives 0.56 < 1, so STEP 3 sets b = c = 3 where the combined recursion (Q2 at
    V > 1: 13.2 / 9 > 1) sets a = 3. Iterated, each converges to its own ILF's root."""
    g = paper_gains(0.5)
    fam = Family.HYPEREXPONENTIAL
    x = jnp.asarray([2.0, 0.0, 0.0])
    brackets = {}
    for recursion in ("combined", "printed"):
        solver = PaperSolver(recursion=recursion)
        st = solver.init()
        trace = []
        for _ in range(3):
            st = solver.step(st, fam, x, g, 1e-3)
            trace.append((float(st.a), float(st.b)))
        brackets[recursion] = trace
        step = jax.jit(lambda st, solver=solver: solver.step(st, fam, x, g, 1e-300))
        for _ in range(200):
            st = step(st)
        if recursion == "combined":
            expected = float(mp.log(mp.sqrt(mp.mpf(4.0) * mp.mpf(float(PAPER_P[0, 0])))))
        else:
            # root of Q1 continued past V = 1: s = ln rho(V) from the 50-digit bisection
            rho = mp.e ** mp_root(np.asarray(x), PAPER_P, weights(3, 0.5))
            expected = float(mp.log((mp.e - 1) / (mp.e**rho - 1)))
        assert float(jnp.log(st.b)) == pytest.approx(expected, rel=1e-12)
    assert brackets["combined"] == [(1.0, 2.0), (2.0, 4.0), (3.0, 4.0)]
    assert brackets["printed"] == [(1.0, 2.0), (2.0, 4.0), (2.0, 3.0)]
    # finite time has one branch: the two recursions are the same state machine
    ft = Family.FINITE_TIME
    a, b = PaperSolver(), PaperSolver(recursion="printed")
    sa, sb = a.init(), b.init()
    for _ in range(20):
        sa, sb = a.step(sa, ft, x, g, 1e-3), b.step(sb, ft, x, g, 1e-3)
    assert (float(sa.a), float(sa.b)) == (float(sb.a), float(sb.b))


def test_paper_recursion_is_a_config_switch(tmp_path):
    """solvers: [{kind: paper, recursion: printed}] reaches the rollout's PaperSolver."""
    from hyperjax.studies.config import load_config
    from hyperjax.studies.plan import plan

    path = tmp_path / "r.yaml"
    path.write_text(
        "name: r\ndesign: {preset: paper, mu: 0.5}\ncontrollers: [hyperexponential]\n"
        "solvers: [{kind: paper}, {kind: paper, recursion: printed}]\n"
        "simulation: {dt: 0.001, horizon: 0.01}\nmetrics: {tail_window: 0.005}\n"
    )
    cfg = load_config(path)
    assert [s.recursion for s in cfg.solvers] == ["combined", "printed"]
    assert [c.rollout.solver.recursion for c in plan(cfg).combos] == ["combined", "printed"]
    with pytest.raises(ValueError, match="recursion"):
        PaperSolver(recursion="as printed")


@pytest.mark.parametrize("fam", [Family.HYPEREXPONENTIAL, Family.HYPEREXPONENTIAL_FIXED_TIME])
def test_outer_branch_and_log_v_at_1e200(fam, paper_gains):
    """|x| = 1e200: x'Px overflows (inf - inf = NaN read as inner); the outer branch must be
    taken and ln V equal the 50-digit root of Q2 (weights 1) or Qbar2 (weights p) to 1e-12."""
    from hyperjax.core.ilf import outer_region

    g = paper_gains(0.5, nu=0.5)
    x = jnp.asarray([1e200, -3e199, 2e199])  # mixed signs: cross terms of both signs overflow
    assert bool(jax.jit(lambda x: outer_region(fam, x, g))(x))
    w = np.ones(3) if fam == Family.HYPEREXPONENTIAL else fixed_time_weights(3, 0.5)
    expected = -float(mp_root(np.asarray(x), PAPER_P, w))  # l = 1 / V on the outer branch
    for solver in (ExactSolver(), ExactSolver(method="bisection")):
        state = solver.warm_start(solver.init(), fam, x, g)
        _, log_v, outer = jax.jit(lambda st, s=solver: s.update(st, fam, x, g, 0.0))(state)
        assert bool(outer)
        assert float(log_v) == pytest.approx(expected, rel=1e-12)
    if fam == Family.HYPEREXPONENTIAL:
        x_mp = [mp.mpf(float(v)) for v in x]
        form = sum(
            mp.mpf(float(PAPER_P[i, j])) * x_mp[i] * x_mp[j] for i in range(3) for j in range(3)
        )
        assert expected == pytest.approx(float(mp.log(form) / 2), rel=1e-15)  # V = sqrt(x'Px)


def test_newton_ignores_a_warm_start_outside_the_bracket_bit_for_bit(rng):
    """A warm start outside the (normus) bracket is the cold start: the same bits at any count."""
    w = jnp.asarray(weights(3, 0.5))
    P = jnp.asarray(PAPER_P)
    X = jnp.asarray(rng.normal(size=(64, 3)) * 10.0 ** rng.uniform(-200, 200, size=(64, 1)))
    warms = jnp.asarray([jnp.nan, -1e4, 1e4, jnp.inf])
    for iterations in (1, 3):
        roots = jax.jit(
            jax.vmap(
                jax.vmap(
                    lambda x, v, it=iterations: log_dilation_root(x, P, w, it, "newton", v),
                    (0, None),
                ),
                (None, 0),
            )
        )(X, warms)
        for out in roots[1:]:
            np.testing.assert_array_equal(out, roots[0])


def test_cold_start_reaches_the_root_from_any_scale(paper_gains):
    """warm_start's cold solve (12 Newton steps) is the 64-step bisection root to 1e-12 in l."""
    g = paper_gains(0.5)
    newton = make_solver("exact", method="newton")
    bisection = make_solver("exact", method="bisection")
    scales = jnp.asarray([1e-250, 1e-40, 1e-3, 0.5, 1e30, 1e250])
    X = scales[:, None] * jnp.asarray([0.3, -0.2, 0.1])[None, :]
    for fam in (Family.FINITE_TIME, Family.HYPEREXPONENTIAL):

        def both(x, fam=fam):
            s = newton.warm_start(newton.init(), fam, x, g).a
            return s, bisection.solve(bisection.init(), fam, x, g, 0.0)[3]

        s, ref = jax.jit(jax.vmap(both))(X)
        assert float(jnp.max(jnp.abs(jnp.expm1(s - ref)))) < 1e-12, fam
