"""The implementation parts (hyperjax.engine.implementations): closed forms, the implicit
level equation, convergence to the continuous law as h -> 0, gradients, and the numpy
reference metric by metric."""

import math
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_reference import assert_agree, run_both

from hyperjax.analysis.reference import digital_control
from hyperjax.core.canonical import block_chain
from hyperjax.core.controllers import CONTROLLERS, gain_level
from hyperjax.core.ilf import make_gains
from hyperjax.core.solvers import ExactSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import implementations as im
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig, rollout

A, B = block_chain((3,))
K = np.asarray(PAPER_K, dtype=float).reshape(1, -1)
M = A + B @ K
DIGITAL = ("semi_implicit", "implicit")
FAMILIES = tuple(CONTROLLERS)


@pytest.fixture(scope="module")
def gains():
    return make_gains(PAPER_P, PAPER_K, 0.5)


def model(h):
    return im.ControllerModel(jnp.asarray(M), jnp.log(jnp.asarray(h)))


@partial(jax.jit, static_argnums=0)
def level_at(family, x, g):
    """The exact solver's gain level at x (what a rollout's V update gives)."""
    sol = ExactSolver(method="bisection")
    res = sol.solve(sol.init(), CONTROLLERS[family].family, x, g, 0.0)
    return gain_level(family, res.log_v, res.outer, g, res.log_l)


@partial(jax.jit, static_argnums=(0, 5))
def control(kind, level, x, g, model, family):
    """One implementation's (level, v, zeta) at x, compiled once per kind and family."""
    return im.IMPLEMENTATIONS[kind].control(level, x, g, model, CONTROLLERS[family])


def test_solve_small_matches_numpy_with_pivoting(rng):
    for _ in range(20):
        a = rng.standard_normal((4, 4))
        a[0, 0] = 0.0  # needs a row exchange
        b = rng.standard_normal(4)
        np.testing.assert_allclose(
            im.solve_small(jnp.asarray(a), jnp.asarray(b)),
            np.linalg.solve(a, b),
            rtol=1e-10,
            atol=1e-12,
        )


@pytest.mark.parametrize("kind", DIGITAL)
@pytest.mark.parametrize("h", [1e-3, 0.05])
def test_linear_law_equals_the_closed_form(kind, h, gains, rng):
    """K (I - h (A + BK))^-1 x for both schemes: with l = 1 they coincide."""
    for _ in range(5):
        x = rng.standard_normal(3)
        lvl = level_at("linear", jnp.asarray(x), gains)
        _, v, zeta = control(kind, lvl, jnp.asarray(x), gains, model(h), "linear")
        want = np.linalg.solve(np.eye(3) - h * M, x)
        np.testing.assert_allclose(zeta, want, rtol=1e-13)
        np.testing.assert_allclose(v, (K @ want)[0], rtol=1e-13)


@pytest.mark.parametrize("family", ["finite_time", "hyperexponential"])
def test_semi_implicit_equals_the_plain_coordinate_formula(family, gains, rng):
    """The dilated evaluation equals K_h (I - h (A + B K_h))^-1 x written in x (moderate x)."""
    h = 0.02
    for _ in range(5):
        x = rng.standard_normal(3) * 0.3
        lvl = level_at(family, jnp.asarray(x), gains)
        l, w = math.exp(float(lvl.s)), np.asarray(lvl.w)
        kh = l ** (float(lvl.delta) - w[-1]) * K * l ** w[None, :]
        want = np.linalg.solve(np.eye(3) - h * (A + B @ kh), x)
        _, v, zeta = control("semi_implicit", lvl, jnp.asarray(x), gains, model(h), family)
        np.testing.assert_allclose(zeta, want, rtol=1e-11)
        np.testing.assert_allclose(v, (kh @ want)[0], rtol=1e-11)


@pytest.mark.parametrize(
    "family", ["finite_time", "hyperexponential", "hyperexponential_fixed_time"]
)
def test_implicit_level_equation_holds_over_30_decades(family, gains, rng):
    """y' P y = 1 at the root to 1e-12, for |x| from 1e-15 to 1e15 and h from 1 ms to 0.1 s."""
    worst = 0.0
    for exponent in np.linspace(-15, 15, 13):
        for h in (1e-3, 0.1):
            x = rng.standard_normal(3)
            x = jnp.asarray(x / np.linalg.norm(x) * 10.0**exponent)
            new, _, zeta = control(
                "implicit", level_at(family, x, gains), x, gains, model(h), family
            )
            # the level equation in the dilated coordinates: y = D_w(l) z+, y' P y = 1
            if not np.isclose(float(new.s), 0.0) or family != "hyperexponential":
                y = np.exp(np.asarray(new.w) * float(new.s)) * np.asarray(zeta)
                worst = max(worst, abs(float(y @ np.asarray(PAPER_P) @ y) - 1.0))
            # and z+ solves (I - tau M) D z+ = D x in the same coordinates
            tau = h * math.exp(float(new.delta) * float(new.s))
            d = np.exp(np.asarray(new.w) * float(new.s))
            res = (np.eye(3) - tau * M) @ (d * np.asarray(zeta)) - d * np.asarray(x)
            assert np.max(np.abs(res)) <= 1e-12 * max(1.0, tau) * np.max(np.abs(d * np.asarray(x)))
    assert worst <= 1e-12


@partial(jax.jit, static_argnums=(0, 4))
def implicit_s(family, x, g, model, iterations):
    """The implicit scheme's s = ln l at x after a static number of Newton steps."""
    impl = im.Implicit(iterations=iterations)
    return impl.control(level_at(family, x, g), x, g, model, CONTROLLERS[family])[0].s


@pytest.mark.parametrize(
    "family", ["finite_time", "hyperexponential", "hyperexponential_fixed_time"]
)
def test_the_implicit_iteration_count_reaches_the_converged_root(family, gains, rng):
    """IMPLICIT_ITERATIONS Newton steps give s within 1e-12 of a 60-step root, over 36 decades
    of |x|, skewed directions and h from 0.1 ms to 1 s (measured while choosing the count: 4
    steps leave 4.4e-15, 3 leave 1.5e-7; the count keeps two steps of margin)."""
    count, worst = im.IMPLICIT_ITERATIONS, 0.0
    for exponent in np.linspace(-18, 18, 13):
        for h in (1e-4, 1e-2, 1.0):
            x = rng.standard_normal(3) * 10.0 ** rng.uniform(-6, 6, size=3)
            x = jnp.asarray(x / np.linalg.norm(x) * 10.0**exponent)
            s_ref = float(implicit_s(family, x, gains, model(h), 60))
            s = float(implicit_s(family, x, gains, model(h), count))
            worst = max(worst, abs(s - s_ref))
    assert worst <= 1e-12, worst


@pytest.mark.parametrize("h", [1e-3, 0.02, 0.1])
def test_implicit_level_equation_has_one_root_on_the_tested_states(h, gains, rng):
    """g(s) = ln y(s)'Py(s) changes sign once on a fine grid around the root (uniqueness)."""
    P = np.asarray(PAPER_P)
    w = 1.0 + np.array([2, 1, 0]) * 0.5
    for _ in range(10):
        x = rng.standard_normal(3) * 10.0 ** rng.uniform(-8, 0)
        s_grid = np.linspace(-20, 40, 3001)
        g = []
        for s in s_grid:
            v = np.exp(w * s) * x
            r = np.linalg.solve(np.eye(3) - h * math.exp(0.5 * s) * M, v)
            g.append(math.log(r @ P @ r))
        assert np.count_nonzero(np.diff(np.sign(g)) != 0) == 1


@pytest.mark.parametrize("family", FAMILIES)
def test_reference_digital_control_matches(family, gains, rng):
    """The numpy reference (LAPACK solve, Brent's method) gives the same input."""
    from hyperjax.analysis.reference import as_reference_gains

    g_ref = as_reference_gains({"P": PAPER_P, "K": PAPER_K, "mu": 0.5})
    h = 0.01
    for kind in DIGITAL:
        for scale in (1e-4, 0.3, 3.0):
            x = rng.standard_normal(3) * scale
            lvl = level_at(family, jnp.asarray(x), gains)
            outer = bool(np.asarray(x) @ np.asarray(PAPER_P) @ np.asarray(x) >= 1.0)
            want, _, _ = digital_control(
                kind,
                CONTROLLERS[family].family,
                float(lvl.log_v),
                outer and family.startswith("hyper"),
                x,
                g_ref,
                h,
                None,
            )
            _, v, _ = control(kind, lvl, jnp.asarray(x), gains, model(h), family)
            np.testing.assert_allclose(float(v), want, rtol=1e-9)


@pytest.mark.parametrize("family", ["hyperexponential", "hyperexponential_fixed_time"])
def test_implicit_branch_is_decided_at_the_prediction_across_the_level_set(family, gains):
    """x_k just outside x'Px = 1 whose implicit prediction (I - hM)^-1 x_k lies inside: the
    implicit scheme takes the inner (dilated, s > 0) branch of x+, not the outer one of x_k,
    and its input equals the reference's."""
    from hyperjax.analysis.reference import as_reference_gains

    P = np.asarray(PAPER_P)
    e = np.array([1.0, -0.5, 0.2])
    x = 1.02 * e / math.sqrt(e @ P @ e)
    h = 0.2
    prediction = np.linalg.solve(np.eye(3) - h * M, x)
    assert x @ P @ x > 1.0 > prediction @ P @ prediction  # the case this test is about
    lvl = level_at(family, jnp.asarray(x), gains)
    new, v, _ = control("implicit", lvl, jnp.asarray(x), gains, model(h), family)
    assert float(new.s) > 0.0  # the inner branch (the outer one has s = 0, u = K x)
    g_ref = as_reference_gains({"P": PAPER_P, "K": PAPER_K, "mu": 0.5})
    want, _, _ = digital_control(
        "implicit", CONTROLLERS[family].family, float(lvl.log_v), True, x, g_ref, h, None
    )
    np.testing.assert_allclose(float(v), want, rtol=1e-9)


def _final_states(sampling, family, h, gains, steps_total=0.5):
    """x at t = 0.5 s of the exact-integrator loop with the input held over h = dt."""
    cfg = RolloutConfig(
        n=3,
        controller=family,
        sampling=sampling,
        integrator="exact",
        dt=h,
        steps=round(steps_total / h),
        trace_every=round(steps_total / h),
    )
    sc, _ = grid(x0=[[0.4, -0.3, 0.2]], gains=gains)
    _, trace = simulate(cfg, sc)
    return np.asarray(trace.x[0, -1])


def _final_states_per_period(sampling, family, periods, gains, dt=1e-3, total=0.5):
    """x at t = 0.5 s for each sampling period in ``periods`` (multiples of dt), one program.

    The periods are the batch's sample_steps (a swept leaf), so the three h share one compiled
    program instead of one each; the exact held-input propagator over dt steps under an input
    held for h is the exact propagator over h, so x_h(T) is the h = dt run's up to rounding.
    """
    steps = round(total / dt)
    cfg = RolloutConfig(
        n=3,
        controller=family,
        sampling=sampling,
        integrator="exact",
        dt=dt,
        steps=steps,
        trace_every=steps,
    )
    sample_steps = [round(h / dt) for h in periods]
    sc, _ = grid(x0=[[0.4, -0.3, 0.2]], gains=gains, sample_steps=sample_steps)
    assert np.asarray(sc.params["sample_steps"]).tolist() == sample_steps  # the grid's order
    _, trace = simulate(cfg, sc)
    return np.asarray(trace.x[:, -1])


@pytest.mark.parametrize("sampling", ("zoh", *DIGITAL))
def test_every_implementation_converges_to_the_continuous_law_first_order(sampling, gains):
    """|x_h(T) - x_0(T)| ~ h: the measured slope over h = 4, 2, 1 ms lies within 0.1 of 1."""
    family = "hyperexponential"
    fine = _final_states("lyapunov", family, 1e-4, gains)  # the continuous law, exact frozen loop
    hs = np.array([4e-3, 2e-3, 1e-3])
    finals = _final_states_per_period(sampling, family, hs, gains)
    errs = np.linalg.norm(finals - fine, axis=1)
    slope = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    assert abs(slope - 1.0) < 0.1, (errs, slope)


@pytest.mark.parametrize("sampling", DIGITAL)
def test_implicit_schemes_cut_the_chattering_of_the_explicit_one(sampling, gains):
    """FT without noise, h = 0.1 s on the exact plant: the explicit scheme's limit cycle
    (tail max |x| 0.0435, measured) is larger by a factor 100+ than the implicit schemes'
    (semi-implicit 9.0e-5, implicit 3.5e-4); both tails fall with h like h^2 (h = 0.01 s: 4.4e-4,
    9.0e-7, 3.5e-6), the dilation prediction for the x3 component, h^(r_3 / mu) = h^2."""
    tails = {}
    for s in ("zoh", sampling):
        for h in (0.1, 0.01):
            cfg = RolloutConfig(
                n=3,
                controller="finite_time",
                sampling=s,
                integrator="exact",
                dt=h,
                steps=round(20 / h),
                tail_steps=round(2 / h),
            )
            sc, _ = grid(x0=[[1.0, 0.0, 0.0]], gains=gains)
            tails[s, h] = float(simulate(cfg, sc)[0].tail_max_norm[0])
    assert tails["zoh", 0.1] > 100 * tails[sampling, 0.1]
    assert tails["zoh", 0.1] == pytest.approx(0.0435, rel=0.01)
    for s in ("zoh", sampling):
        assert math.log10(tails[s, 0.1] / tails[s, 0.01]) == pytest.approx(2.0, abs=0.1)


def test_gradient_through_the_implicit_scheme_matches_central_differences(gains):
    """d(integral |x|^2)/d gain_scale through the implicit root (implicit derivative)."""
    cfg = RolloutConfig(
        n=3, controller="finite_time", sampling="implicit", integrator="exact", dt=0.01, steps=100
    )
    sc, _ = grid(x0=[[0.5, 0.0, 0.0]], gains=gains)
    one = jax.tree_util.tree_map(lambda a: a[0], sc)

    def objective(scale):
        g = one.gains._replace(gain_scale=scale)
        return rollout(cfg, one._replace(gains=g))[0].integral_norm2

    scale = jnp.asarray(1.0)
    # jitted: run eagerly, every call traced and compiled the scan again (263 s measured)
    grad = float(jax.jit(jax.grad(objective))(scale))
    eps = 1e-5
    f = jax.jit(objective)  # one compilation for both evaluations
    fd = (float(f(scale + eps)) - float(f(scale - eps))) / (2 * eps)
    assert grad == pytest.approx(fd, rel=1e-5)


@pytest.mark.parametrize("sampling", (*DIGITAL, "consistent"))
@pytest.mark.parametrize("family", ["linear", "finite_time", "hyperexponential"])
def test_numpy_reference_agrees_metric_by_metric(sampling, family, gains):
    # the consistent scheme at h = 0.1 s: its u carries a rounding error ~ eps / h^3
    dt = 1e-2 if sampling == "consistent" else 1e-3
    results = run_both(
        dict(n=3, controller=family, sampling=sampling, integrator="exact", dt=dt, steps=300),
        gains,
        sample_steps=10,
    )
    assert_agree(results, paper=False)


def test_implicit_refuses_the_paper_solver():
    from hyperjax.core.solvers import PaperSolver
    from hyperjax.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="exact V solver"):
        RolloutConfig(n=3, controller="finite_time", sampling="implicit", solver=PaperSolver())


# ------------------------------------------------------------------- the consistent scheme


def _chain_weights(mu):
    return np.array([1 + 2 * mu, 1 + mu, 1.0])


def test_consistent_rate_and_matrix_exponential_against_scipy(rng):
    """rho is the smallest generalised eigenvalue of (-(PM + M'P), PH + HP); expm_small is
    scipy's expm within 1e-11 over norms 1e-3 to 1e3 (1.8e-12 measured at 1e3)."""
    import scipy.linalg

    P = np.asarray(PAPER_P, dtype=float)
    for mu in (0.2, 0.5):
        w = _chain_weights(mu)
        H = np.diag(w)
        want = scipy.linalg.eigh(-(P @ M + M.T @ P), P @ H + H @ P, eigvals_only=True)[0]
        got = im.consistent_rate(jnp.asarray(P), jnp.asarray(M), jnp.asarray(w))
        np.testing.assert_allclose(got, want, rtol=1e-12)
    for scale in (1e-3, 1.0, 30.0, 1e3):
        a = rng.standard_normal((3, 3)) * scale / 3
        a = a - (np.abs(a).sum() if scale > 100 else 0) * np.eye(3)  # e^a finite at 1e3
        want = scipy.linalg.expm(a)
        got = np.asarray(im.expm_small(jnp.asarray(a)))
        np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-14 * np.abs(want).max())


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_consistent_target_decreases_v_as_the_continuous_bound(mu, rng):
    """The defining property: the n-sample target Q x keeps the continuous loop's finite-time
    bound, l(Qx)^-mu <= l(x)^-mu - mu rho n h (V = 1/l decreases, FT ILF), and is 0 (dead beat)
    once l^-mu <= mu rho n h; over 30 decades of |x| and h from 1 ms to 3 s."""
    from hyperjax.analysis.reference import solve_log_l

    g = make_gains(PAPER_P, PAPER_K, mu)
    P = np.asarray(PAPER_P, dtype=float)
    w = _chain_weights(mu)
    rho = float(im.consistent_rate(jnp.asarray(P), jnp.asarray(M), jnp.asarray(w)))
    checked = dead = 0
    for _ in range(60):
        x = rng.standard_normal(3) * 10.0 ** rng.uniform(-15, 15)
        h = 10.0 ** rng.uniform(-3, math.log10(3.0))
        lvl = level_at("finite_time", jnp.asarray(x), g)
        target = np.asarray(
            im.consistent_target(lvl, jnp.asarray(x), jnp.asarray(M), rho, math.log(h), True)
        )
        bound = math.exp(-mu * float(lvl.s)) - mu * rho * 3 * h
        if bound <= 0.0:
            assert np.all(target == 0.0)
            dead += 1
            continue
        s_target = solve_log_l(target, P, w)
        assert math.exp(-mu * s_target) <= bound * (1 + 1e-9), (x, h)
        checked += 1
    assert checked > 10 and dead > 5


@pytest.mark.parametrize("family", ["finite_time", "hyperexponential"])
def test_consistent_scheme_reaches_numerical_zero_for_any_h(family):
    """The discretised chain under the consistent scheme (exact held-input plant)
    reaches |x| <= 1e-30 within the continuous bound T = l0^-mu / (mu rho) plus 3 n h, at h
    from 10 ms to 3 s, where the explicit scheme at h = 1 s never gets there (measured at
    mu = 0.5: FT holds a limit cycle of |x| 2.2 to 2.9, HE diverges); the worst overshoot of
    T is 6.2 h, at h = 3 s, and at h <= 0.1 s zero comes before T."""
    from hyperjax.analysis.reference import solve_log_l

    mu, x0 = 0.5, [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [10.0, -3.0, 2.0]]
    g = make_gains(PAPER_P, PAPER_K, mu)
    P, w = np.asarray(PAPER_P, dtype=float), _chain_weights(mu)
    rho = float(im.consistent_rate(jnp.asarray(P), jnp.asarray(M), jnp.asarray(w)))
    bound = np.array([math.exp(-mu * solve_log_l(np.array(x), P, w)) / (mu * rho) for x in x0])
    periods = (1, 10, 100, 300)  # h = 0.01, 0.1, 1 and 3 s: one program
    sc, table = grid(x0=x0, gains=g, seeds=[0], sample_steps=periods)
    cfg = RolloutConfig(
        n=3,
        controller=family,
        sampling="consistent",
        integrator="exact",
        dt=0.01,
        steps=4000,
        tail_steps=1,
        metrics=("zero_time",),
    )
    m, _ = simulate(cfg, sc)
    assert not np.any(m.diverged)
    h = 0.01 * table["sample_steps"].to_numpy()
    limit = bound[table["x0_index"].to_numpy()] + 3 * 3 * h
    assert np.all(np.asarray(m.zero_time) <= limit), (h, m.zero_time, limit)
    explicit = RolloutConfig(
        n=3,
        controller=family,
        sampling="zoh",
        integrator="exact",
        dt=0.01,
        steps=4000,
        metrics=("zero_time",),
    )
    held = table["sample_steps"].to_numpy() == 100
    m, _ = simulate(explicit, sc)
    assert np.all(np.isinf(np.asarray(m.zero_time))[held])
    assert np.all((np.asarray(m.diverged) | (np.asarray(m.tail_max_norm) >= 1.0))[held])


def test_consistent_refuses_what_it_is_not_proven_for():
    from hyperjax.core.canonical import canonical_form
    from hyperjax.core.plant import LinearPlant
    from hyperjax.errors import InvalidParameterError

    with pytest.raises(InvalidParameterError, match="takes the controllers"):
        RolloutConfig(n=3, controller="hyperexponential_fixed_time", sampling="consistent")
    A_servo, B_servo = [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]], [[0], [0], [2]]
    plant = LinearPlant.of(A_servo, B_servo)
    with pytest.raises(InvalidParameterError, match="chain of integrators only"):
        RolloutConfig(
            n=3,
            controller="finite_time",
            sampling="consistent",
            plant=plant,
            canonical=canonical_form(A_servo, B_servo),
        )
