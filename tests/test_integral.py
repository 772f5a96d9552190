"""Integral action (hyperjax.core.integral): the HCS translation, the Lyapunov decrease of the
augmented state, disturbance rejection in the rollout, the linear PI's closed form, the
untouched default path and the numpy reference.

Programs are compiled once per module (module-scoped fixtures) and run on a few states.
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
from test_reference import assert_agree, run_both

from hyperjax.analysis import reference as ref
from hyperjax.core.controllers import apply_level, controller, gain_level
from hyperjax.core.ilf import Family, make_gains
from hyperjax.core.integral import conditional_integration, integral_gain, integrand
from hyperjax.core.solvers import ExactSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig

A3, B3 = np.eye(3, k=1), np.array([0.0, 0.0, 1.0])
INSIDE, OUTSIDE = [0.3, -0.2, 0.1], [1.0, 0.5, -0.5]  # x'Px < 1 and > 1
D = 0.3  # the constant matched disturbance
ILF_FAMILIES = ["finite_time", "hyperexponential", "hyperexponential_fixed_time"]


def gains(mu, nu=0.5):
    return make_gains(PAPER_P, PAPER_K, mu, nu)


def solve(family, x, g):
    """(GainLevel, outer) of the exact V at x."""
    solver = ExactSolver()
    _, log_v, outer, log_l = solver.solve(solver.init(), family, jnp.asarray(x), g, 1e-6)
    return gain_level(family, log_v, outer, g, log_l), outer


# ------------------------------------------------------------------ the HCS translation


def hcs_pi(x, mu, P, K):
    """HCS 0.2's u_h and u_i (hpic_design.m's documented form) for the chain, in its notation.

    Gd = diag(1 - mu_H (n - i)) with mu_H = -mu, nx the canonical homogeneous norm
    (|d(-ln nx) x|_P = 1), d(s) = expm(s Gd), Ki = -B'P, K0 = 0.
    """
    mu_h = -mu
    gd = np.diag(1.0 - mu_h * np.arange(2, -1, -1))

    def proj(nx):
        return scipy.linalg.expm(-math.log(nx) * gd) @ x

    nx = scipy.optimize.brentq(lambda r: proj(r) @ P @ proj(r) - 1.0, 1e-8, 1e8, xtol=1e-15)
    px = proj(nx)
    ki = -B3 @ P
    u_h = nx ** (1 + mu_h) * K @ px
    u_i = nx ** (1 + 2 * mu_h) * ki @ px / (px @ P @ gd @ px)
    return u_h, u_i


@pytest.mark.parametrize("x", [INSIDE, OUTSIDE, [1e-3, 2e-2, -0.4]])
@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_ft_pi_is_hcs_hpic(x, mu):
    """u_P = V^(1-mu) K D(1/V) x and u_i = l^(2mu-1) Ki z / z'PHz equal HCS's u_h and u_i."""
    g = gains(mu)
    level, outer = solve(Family.FINITE_TIME, x, g)
    u_h, u_i = hcs_pi(np.asarray(x), mu, PAPER_P, PAPER_K)
    np.testing.assert_allclose(float(apply_level(level, jnp.asarray(x), g)), u_h, rtol=1e-10)
    got = integrand(level, controller("finite_time").branch(outer, g)[2], jnp.asarray(x), g)
    np.testing.assert_allclose(float(got), u_i, rtol=1e-10)


def test_integral_gain_is_minus_b_transpose_p():
    np.testing.assert_array_equal(np.asarray(integral_gain(gains(0.5))), -B3 @ PAPER_P)
    blocks = make_gains(np.diag([1.0, 2.0, 3.0]), np.ones((2, 3)), 0.5)
    from hyperjax.core.ilf import with_blocks

    ki = np.asarray(integral_gain(with_blocks(blocks, (2, 1))))
    np.testing.assert_array_equal(ki, -np.array([[0.0, 2.0, 0.0], [0.0, 0.0, 3.0]]))


def test_integrand_agrees_with_the_reference_on_every_branch():
    for family in Family:
        for mu, x in ((0.2, INSIDE), (0.5, OUTSIDE), (0.5, [1e-6, -1e-4, 3e-3])):
            g = gains(mu)
            level, outer = solve(family, x, g)
            dilated = controller(family).branch(outer, g)[2]
            got = float(integrand(level, dilated, jnp.asarray(x), g))
            want = ref.integrand(
                family, float(level.log_v), bool(outer), np.asarray(x), ref.as_reference_gains(g)
            )
            np.testing.assert_allclose(got, want, rtol=1e-12, err_msg=f"{family} {x}")


def test_conditional_integration_rule():
    u_max = jnp.asarray(1.0)
    # saturated high and integration pushes up: frozen; pushes down: integrates
    assert float(conditional_integration(0.5, 2.0, 0.5, u_max)) == 0.0
    assert float(conditional_integration(-0.5, 2.0, -0.5, u_max)) == -0.5
    assert float(conditional_integration(-0.5, -2.0, -0.5, u_max)) == 0.0
    # inside the limits, and without saturation (u_max = inf), always integrates
    assert float(conditional_integration(0.5, 0.9, 0.5, u_max)) == 0.5
    assert float(conditional_integration(0.5, 1e300, 0.5, jnp.inf)) == 0.5


# -------------------------------------------- the Lyapunov decrease of the augmented state


def lyapunov_g(family, level, outer, x, g):
    """G(V) of U = G(V) + |e|^2 / 2 (hyperjax.core.integral's derivation), per branch."""
    mu, n = g.mu, 3
    inner = jnp.exp((2.0 * mu - 2.0) * level.s) / (2.0 - 2.0 * mu)
    if family == Family.FINITE_TIME:
        return inner
    if family == Family.HYPEREXPONENTIAL:
        outer_g = 0.5 * (x @ np.asarray(PAPER_P) @ x - 1.0) + 1.0 / (2.0 - 2.0 * mu)
    else:
        c = 1.0 + n * g.nu
        outer_g = jnp.exp(-2.0 * c * level.s) / (2.0 * c) + 1.0 / (2.0 - 2.0 * mu) - 0.5 / c
    return jnp.where(outer, outer_g, inner)


def augmented_run(family, g, x0, steps=3000, dt=1e-3):
    """RK4 of x' = Ax + B(u_P + v + d), v' = u_i with exact V at every stage; U per step."""
    law = controller(family)

    def f(state):
        x, v = state[:3], state[3]
        level, outer = solve(family, x, g)
        u = apply_level(level, x, g) + v
        dv = integrand(level, law.branch(outer, g)[2], x, g)
        return jnp.concatenate([A3 @ x + B3 * (u + D), dv[None]])

    def lyap(state):
        x, v = state[:3], state[3]
        level, outer = solve(family, x, g)
        return lyapunov_g(family, level, outer, x, g) + 0.5 * (v + D) ** 2

    def step(state, _):
        k1 = f(state)
        k2 = f(state + 0.5 * dt * k1)
        k3 = f(state + 0.5 * dt * k2)
        k4 = f(state + dt * k3)
        nxt = state + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return nxt, lyap(nxt)

    s0 = jnp.concatenate([jnp.asarray(x0), jnp.zeros(1)])
    _, us = jax.jit(lambda s: jax.lax.scan(step, s, None, length=steps))(s0)
    return float(lyap(s0)), np.asarray(us)


@pytest.mark.parametrize(
    "family,mu",
    [("finite_time", 0.2), ("hyperexponential", 0.5), ("hyperexponential_fixed_time", 0.2)],
)
def test_augmented_lyapunov_function_decreases_along_trajectories(family, mu):
    """U = G(V) + |v + d|^2 / 2 is non-increasing along the PI loop (measured, RK4 at 1 ms).

    Proven in continuous time for every family (hyperjax.core.integral); here measured, from
    a state inside and one outside x'Px = 1 (HE and HE+FxT cross their branch boundary).
    """
    g = gains(mu)
    for x0 in (INSIDE, OUTSIDE):
        u0, us = augmented_run(Family(family), g, x0)
        trace = np.concatenate([[u0], us])
        assert np.all(np.isfinite(trace))
        # RK4's local error is ~1e-13 here; a rise beyond that would contradict U' <= 0
        assert np.max(np.diff(trace)) <= 1e-10 * u0, (family, x0, np.max(np.diff(trace)))
        assert trace[-1] < 0.5 * u0


# ----------------------------------------------------------------- the rollout, chain


@pytest.fixture(scope="module")
def rejection():
    """Per family, metrics and traces with and without integral action, constant d = 0.3."""
    out = {}
    g = gains(0.2)
    sc, _ = grid(x0=[[1.0, 0.0, 0.0]], gains=g, input_disturbance=[D])
    for family in ("finite_time", "hyperexponential", "hyperexponential_fixed_time"):
        for on in (False, True):
            cfg = RolloutConfig(
                n=3,
                controller=family,
                steps=20000,
                tail_steps=100,
                channels=("input_disturbance",),
                integral=on,
                trace_every=100,
            )
            out[family, on] = simulate(cfg, sc)
    return out


@pytest.mark.parametrize(
    "family", ["finite_time", "hyperexponential", "hyperexponential_fixed_time"]
)
def test_integral_action_rejects_a_constant_matched_disturbance(rejection, family):
    """|x| -> 0 (below 1e-8 by t = 20 s) and v -> -d (u = u_P + v with u_P -> 0 at x -> 0)."""
    m, tr = rejection[family, True]
    assert float(m.tail_max_norm[0]) < 1e-8
    np.testing.assert_allclose(float(tr.u_computed[0, -1]), -D, atol=1e-6)


@pytest.mark.parametrize(
    "family", ["finite_time", "hyperexponential", "hyperexponential_fixed_time"]
)
def test_without_integral_the_steady_state_is_the_proportional_laws(rejection, family):
    """Without v: x settles where A x + B (u_P(x) + d) = 0, i.e. x = (x1, 0, 0), u_P(x) = -d."""
    m, tr = rejection[family, False]
    g = ref.as_reference_gains(gains(0.2))
    fam = Family(family)
    ilf = ref._Ilf(fam, g)

    def residual(x1):
        x = np.array([x1, 0.0, 0.0])
        log_v, outer = ilf.exact_log_v(x)
        return ref.control(fam, log_v, outer, x, g) + D

    x1 = scipy.optimize.brentq(residual, 1e-6, 1.0, xtol=1e-15)
    # settled to 1e-5 relative by t = 20 s (x2, x3 ~ 1e-7: the last of the transient)
    np.testing.assert_allclose(np.asarray(tr.x[0, -1]), [x1, 0.0, 0.0], rtol=1e-4, atol=1e-6)
    assert float(m.final_norm[0]) > 1e-3


def test_linear_pi_closed_form():
    """The linear PI loop is [x; v]' = M [x; v] + [B d; 0], M = [[A + BK, B], [Ki, 0]]: its
    steady state is (0, -d), M is Hurwitz, and the Euler rollout is (I + dt M)^k exactly."""
    g = gains(0.5)
    ki = -B3 @ PAPER_P
    M = np.zeros((4, 4))
    M[:3, :3] = A3 + np.outer(B3, PAPER_K)
    M[:3, 3] = B3
    M[3, :3] = ki
    forcing = np.concatenate([B3 * D, [0.0]])
    steady = np.linalg.solve(M, -forcing)
    np.testing.assert_allclose(steady, [0.0, 0.0, 0.0, -D], atol=1e-14)
    assert np.max(np.linalg.eigvals(M).real) < 0.0

    steps, dt = 3000, 1e-3
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        steps=steps,
        channels=("input_disturbance",),
        integral=True,
        trace_every=1,
    )
    sc, _ = grid(x0=[[1.0, 0.0, 0.0]], gains=g, input_disturbance=[D])
    _, tr = simulate(cfg, sc)
    state = np.array([1.0, 0.0, 0.0, 0.0])
    step = np.eye(4) + dt * M
    xs, us = [], []
    for _ in range(steps):
        us.append(np.concatenate([PAPER_K, [1.0]]) @ state)
        state = step @ state + dt * forcing
        xs.append(state[:3].copy())
    np.testing.assert_allclose(np.asarray(tr.x[0]), np.array(xs), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(np.asarray(tr.u_computed[0]), np.array(us), rtol=1e-10, atol=1e-13)


# ------------------------------------------------------------------ the numpy reference

NOISE = {"noise_power": 1e-8}


@pytest.mark.parametrize(
    "family,extra,axes",
    [
        # saturation at 1.5 with d = 0.3 from outside: the anti-windup rule acts
        ("finite_time", {}, {"u_max": 1.5}),
        ("hyperexponential", {"sampling": "zoh"}, {"u_max": 1.5}),
        (
            "hyperexponential_fixed_time",
            {"integrator": "rk4", "noise": True},
            {"noise_power": 1e-8},
        ),
        ("linear", {"integrator": "exact"}, {}),
        # a ramp on top of the constant: the slope leaf in both implementations
        ("hyperexponential", {}, {"input_disturbance_slope": 0.5}),
    ],
)
def test_reference_agrees_with_integral_action(family, extra, axes):
    channels = ("input_disturbance",) + (("saturation",) if "u_max" in axes else ())
    cfg = dict(n=3, controller=family, steps=600, tail_steps=50, channels=channels, integral=True)
    results = run_both(
        {**cfg, **extra}, gains(0.5), x0=[INSIDE, OUTSIDE], input_disturbance=D, **axes
    )
    assert_agree(results, paper=False)
    if "u_max" in axes:  # the run saturates, so the rule was exercised
        assert any(np.max(np.abs(jt["u_applied"])) >= axes["u_max"] for _, jt, _ in results)


def test_linear_pi_under_a_ramp_settles_at_the_closed_form_offset():
    """d = s t: a PI loop is type 1, so a ramp leaves a constant state. Its closed form:
    (A + BK) x + B c = 0 with c = v + d constant, and v' = Ki x = -s; Euler's fixed point is the
    same point. The P loop instead drifts with the ramp."""
    s, T, dt = 0.01, 80.0, 0.01
    K, P = np.asarray(PAPER_K, dtype=float), np.asarray(PAPER_P, dtype=float)
    F = np.zeros((4, 4))
    F[:3, :3], F[:3, 3], F[3, :3] = A3 + np.outer(B3, K), B3, -B3 @ P
    x_ss = np.linalg.solve(F, [0.0, 0.0, 0.0, -s])[:3]
    sc, _ = grid(x0=[[0.5, 0.0, 0.0]], gains=gains(0.2), input_disturbance_slope=[s])
    finals = {}
    for on in (False, True):
        cfg = RolloutConfig(
            n=3,
            controller="linear",
            dt=dt,
            steps=round(T / dt),
            tail_steps=10,
            channels=("input_disturbance",),
            integral=on,
            trace_every=round(T / dt),
        )
        finals[on] = np.asarray(simulate(cfg, sc)[1].x[0, -1])
    # measured 1.2e-7 relative at 80 s: the slowest mode (-0.23 per s) has not quite died out
    np.testing.assert_allclose(finals[True], x_ss, rtol=0, atol=1e-6 * abs(x_ss[0]))
    # x' = M x + B s t has the particular solution a t + b, a = -M^-1 B s, b = M^-1 a (measured
    # 6.4e-5 relative off at T: Euler's O(dt) offset of b)
    M = A3 + np.outer(B3, K)
    a = -np.linalg.solve(M, B3) * s
    drift = a * T + np.linalg.solve(M, a)
    assert finals[False][0] == pytest.approx(drift[0], rel=1e-3)


def test_integral_section_reports_per_level_medians_and_first_passage():
    """The sweep report's integral-action section: first passage named for what it is, and
    under noise one median tail RMS per disturbance level (two seeds per level whose spread
    differs from the medians), not the extremes over trajectories called a noise floor."""
    import pandas as pd

    from hyperjax.studies.report import _integral_section

    rows = []
    for ctrl in ("linear", "finite_time"):
        for integral in (False, True):
            for d in (0.0, 0.5):
                for noise in (0.0, 1e-8):
                    for seed, spread in enumerate((0.5, 1.5)):
                        rms = (1e-3 if ctrl == "linear" else 2e-3) * (1 + 10 * d) * spread
                        rows.append(
                            {
                                "controller": ctrl,
                                "integral": integral,
                                "input_disturbance": d,
                                "noise_power": noise,
                                "seed": seed,
                                "diverged": False,
                                "tail_max_norm": 2 * rms,
                                "tail_rms_norm": rms,
                                "first_hit_time_0.0001": 1.5 + seed,
                            }
                        )
    text = "\n".join(_integral_section(pd.DataFrame(rows)))
    assert "First-passage time [s] to |x| <= 0.0001:" in text and "ettling" not in text
    # medians over the two seeds at each level: 1e-3 and 6e-3 for the linear law
    assert "linear 0.001 (d = 0), 0.006 (d = 0.5); FT 0.002 (d = 0), 0.012 (d = 0.5)" in text
    assert "noise floor" not in text
