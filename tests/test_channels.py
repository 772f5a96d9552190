"""Perturbation channels (hyperjax.engine.channels): identities and closed forms.

Every test compares the engine with something computed independently (numpy / scipy closed
forms, or the same engine with the channel switched off where the channel is neutral). Each
shared config is always called with the same batch size, so that one compiled program serves
several tests (the file stays fast).
"""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain_matrices
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.axes import UncertaintyModel, leaf_defaults
from hyperjax.engine.batch import compiled_programs, simulate
from hyperjax.engine.channels import OPTIONAL_CHANNELS
from hyperjax.engine.metrics import METRIC_NAMES
from hyperjax.engine.rollout import RolloutConfig, make_scenario

A3, B3 = chain_matrices(3)
ACL = A3 + B3 @ PAPER_K[None, :]  # the paper's closed loop (poles -0.715, -1.274 +- 2.082j)
E1 = np.eye(3)[0]


def gains(mu=0.5, gain_scale=1.0):
    return make_gains(PAPER_P, PAPER_K, mu, 0.5, gain_scale)


def stack(scenarios):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenarios)


def run(cfg, scenarios):
    return simulate(cfg, stack(scenarios))


def zoh(A, B, dt):
    """(Phi, Gamma) of x' = A x + B v with v held over dt: scipy expm of the augmented block."""
    n, r = B.shape
    M = np.zeros((n + r, n + r))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def states_at_step_start(tr, i, x0):
    """x_k, k = 0..steps-1 (the state each step's control is computed from)."""
    return np.vstack([np.asarray(x0)[None, :], tr.x[i, :-1]])


def assert_runs_equal(a, b, ia=0, ib=0, what=""):
    """Metrics and traces of trajectory ia of run a and ib of run b are equal bit for bit."""
    (ma, ta), (mb, tb) = a, b
    for name in METRIC_NAMES:
        np.testing.assert_array_equal(
            getattr(ma, name)[ia], getattr(mb, name)[ib], err_msg=f"{what} metric {name}"
        )
    if ta is not None or tb is not None:
        for name in ta._fields:
            np.testing.assert_array_equal(
                getattr(ta, name)[ia], getattr(tb, name)[ib], err_msg=f"{what} trace {name}"
            )


# --------------------------------------------------------------------------------------------
# disturbances (tests 1-3): one linear, exact-integrator config with both disturbance channels


DIST_DT, DIST_STEPS = 1e-2, 5000  # 50 s: the slowest pole -0.715 leaves e^-36 of the transient
DIST_CFG = RolloutConfig(
    n=3,
    controller="linear",
    dt=DIST_DT,
    steps=DIST_STEPS,
    integrator="exact",
    trace_every=1,
    tail_steps=1,
    channels=("input_disturbance", "state_disturbance"),
)
SINE_A, SINE_F, SINE_PHASE = 0.7, 0.2, 0.3
DIRECTION = np.array([0.3, -0.5, 1.0])


@pytest.fixture(scope="module")
def disturbance_runs():
    g = gains()
    cases = [
        make_scenario([1.0, 0.0, 0.0], g, input_disturbance=0.3),
        make_scenario([0.0, -0.5, 0.2], g, input_disturbance=-1.7),
        make_scenario(
            [0.0, 0.0, 0.0],
            g,
            input_disturbance_amplitude=SINE_A,
            input_disturbance_frequency=SINE_F,
            input_disturbance_phase=SINE_PHASE,
        ),
        make_scenario(
            [0.5, 0.0, 0.0], g, state_disturbance=0.8, state_disturbance_direction=DIRECTION
        ),
        make_scenario([0.0, 0.3, 0.0], g, state_disturbance=-0.4, state_disturbance_direction=E1),
        make_scenario(
            [0.2, 0.0, -0.1],
            g,
            input_disturbance=0.5,
            state_disturbance=0.8,
            state_disturbance_direction=DIRECTION,
        ),
    ]
    return run(DIST_CFG, cases)


def test_constant_matched_disturbance_settles_at_closed_form(disturbance_runs):
    """x' = (A + BK) x + B d: x -> -(A + BK)^-1 B d (also the zoh loop's fixed point, exactly:
    (Phi - I + Gamma K) = Psi (A + BK) and Gamma = Psi B with Psi = int_0^dt e^{As} ds)."""
    _, tr = disturbance_runs
    for i, d in ((0, 0.3), (1, -1.7)):
        expected = -np.linalg.solve(ACL, B3[:, 0] * d)
        np.testing.assert_allclose(tr.x[i, -1], expected, rtol=0, atol=1e-8)
        assert abs(expected[0]) > 0.05  # not a vacuous (zero) target


def test_sinusoidal_disturbance_steady_state_amplitude(disturbance_runs):
    """d = a sin(2 pi f t + phase), sampled at mid-step and held; the feedback u = K x_k is held
    as well (a holding channel is on). Three closed forms, from numpy / scipy only:

    1. the exact sampled-data steady state: x_k = Im(X e^{j w t_k}) with
       X = (e^{j w dt} I - Phi - Gamma K)^-1 Gamma a e^{j phase} e^{j w dt / 2} (Phi, Gamma
       from scipy expm): to 1e-9 of the amplitude (only rounding and e^-36 of transient left);
    2. the continuous transfer function with the hold modelled: u held from t_k is, at the
       frequency w, K x delayed by dt/2 and scaled by sinc(w dt / 2), and the mid-step held d
       is d scaled by sinc(w dt / 2) with no delay, so
       G_h = C (jw I - A - B K s e^{-jw dt/2})^-1 B s, s = sinc(w dt / 2); what is neglected
       is O((w dt)^2) (aliases near 2 pi / dt are filtered by |G| ~ (dt / 2 pi)^3): the whole
       waveform of x_1 within (w dt)^2 a |G_h| (a disturbance sampled at the start of the step
       instead of the middle is off by w dt / 2, 40x this tolerance);
    3. the plain G(s) = C (sI - A - BK)^-1 B: the half-step delay of the held feedback makes
       the amplitude differ by O(dt) (|G_h| / |G| - 1 = 1.8e-4 here): within dt relative.
    """
    _, tr = disturbance_runs
    i, dt = 2, DIST_DT
    w = 2 * np.pi * SINE_F
    window = slice(DIST_STEPS - 1000, DIST_STEPS)  # the last 10 s = 2 periods, from t = 40 s
    t = tr.t[i, window]
    x = tr.x[i, window]
    np.testing.assert_allclose(t, (np.arange(DIST_STEPS)[window] + 1) * dt, rtol=1e-14)

    # 1. exact sampled-data steady state
    Phi, Gam = zoh(A3, B3, dt)
    X = np.linalg.solve(
        np.exp(1j * w * dt) * np.eye(3) - Phi - Gam @ PAPER_K[None, :],
        Gam[:, 0] * SINE_A * np.exp(1j * (SINE_PHASE + w * dt / 2)),
    )
    exact = np.imag(X[None, :] * np.exp(1j * w * t)[:, None])
    np.testing.assert_allclose(x, exact, rtol=0, atol=1e-9 * np.abs(X).max())

    # 2. continuous transfer function with the hold modelled
    s = np.sinc(w * dt / (2 * np.pi))  # numpy's sinc is sin(pi x) / (pi x)
    G = E1 @ np.linalg.solve(1j * w * np.eye(3) - ACL, B3[:, 0])
    Gh = (
        E1
        @ np.linalg.solve(
            1j * w * np.eye(3) - A3 - B3 @ PAPER_K[None, :] * s * np.exp(-1j * w * dt / 2),
            B3[:, 0],
        )
        * s
    )
    wave = np.imag(SINE_A * Gh * np.exp(1j * (w * t + SINE_PHASE)))
    tol = (w * dt) ** 2 * SINE_A * abs(Gh)
    assert np.max(np.abs(x[:, 0] - wave)) <= tol, (np.max(np.abs(x[:, 0] - wave)), tol)

    # fitted amplitude of x_1 (least squares on sin, cos, 1 over whole periods)
    basis = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    coef, *_ = np.linalg.lstsq(basis, x[:, 0], rcond=None)
    amplitude = np.hypot(coef[0], coef[1])
    assert abs(amplitude / (SINE_A * abs(Gh)) - 1) <= (w * dt) ** 2
    # 3. the plain continuous transfer function
    assert abs(amplitude / (SINE_A * abs(G)) - 1) <= dt, amplitude / (SINE_A * abs(G))
    assert abs(coef[2]) < 1e-9  # no offset from a zero-mean disturbance


def test_state_disturbance_with_direction_settles_at_closed_form(disturbance_runs):
    """x' = (A + BK) x + direction w: x -> -(A + BK)^-1 direction w; superposition with d."""
    _, tr = disturbance_runs
    for i, direction, wc in ((3, DIRECTION, 0.8), (4, E1, -0.4)):
        expected = -np.linalg.solve(ACL, direction * wc)
        np.testing.assert_allclose(tr.x[i, -1], expected, rtol=0, atol=1e-8)
    both = -np.linalg.solve(ACL, DIRECTION * 0.8 + B3[:, 0] * 0.5)
    np.testing.assert_allclose(tr.x[5, -1], both, rtol=0, atol=1e-8)
    # a direction other than e_n really moves the equilibrium off the default one
    default = -np.linalg.solve(ACL, np.eye(3)[-1] * 0.8)
    assert np.max(np.abs(tr.x[3, -1] - default)) > 0.1


# --------------------------------------------------------------------------------------------
# neutral baselines (tests 4, 9, 10): FT / HE, exact / paper solvers, euler, short horizon

NEUTRAL_STEPS = 300
SOLVERS = {"exact": ExactSolver(), "paper": PaperSolver()}


def base_cfg(controller, solver, **kw):
    return RolloutConfig(
        n=3,
        controller=controller,
        solver=SOLVERS[solver],
        dt=1e-3,
        steps=NEUTRAL_STEPS,
        integrator="euler",
        trace_every=1,
        tail_steps=10,
        **kw,
    )


def all_on_cfg(controller, solver):
    """Every optional (new) channel on, and the delay line (delay_steps = 0 is neutral)."""
    return base_cfg(controller, solver, channels=OPTIONAL_CHANNELS, max_delay_steps=3)


def neutral_batch(mu=0.5, **params):
    g = gains(mu)
    return [
        make_scenario([1.0, 0.0, 0.0], g, sample_steps=1, v_min=1e-6, **params),
        make_scenario([0.2, -0.3, 0.1], g, sample_steps=5, v_min=1e-3, seed=5, **params),
    ]


# --------------------------------------------------------------------------------------------
# test 9: every new channel on at neutral values == no channel


# a half fraction of controller x solver (each level once), to keep the suite within its time
@pytest.mark.parametrize(
    "controller,solver", [("finite_time", "exact"), ("hyperexponential", "paper")]
)
def test_every_channel_at_neutral_values_is_bit_identical(controller, solver):
    mu = 0.5 if controller == "finite_time" else 0.2
    batch = neutral_batch(mu)
    # the scenarios are at the neutral values of every leaf (hyperjax.engine.axes.leaf_defaults)
    defaults = leaf_defaults(3)
    for sc in batch:
        for name, value in defaults.items():
            if name not in ("sample_steps", "v_min"):
                np.testing.assert_array_equal(np.asarray(sc.params[name]), value, err_msg=name)
    base = run(base_cfg(controller, solver), batch)
    on = run(all_on_cfg(controller, solver), batch)
    for i in range(len(batch)):
        assert_runs_equal(on, base, i, i, f"{controller}/{solver} trajectory {i}")
    assert np.all(np.isfinite(base[1].x))


# --------------------------------------------------------------------------------------------
# test 4: saturation (in the all-on FT config of test 9, every other leaf neutral)


def test_saturation_bounds_applied_control_and_is_neutral_above_max():
    base = run(base_cfg("finite_time", "exact"), neutral_batch())
    u_peak = float(base[0].max_abs_u[0])
    assert u_peak > 2.0
    u_max = 1.0
    m, tr = runs = run(
        all_on_cfg("finite_time", "exact"),
        [neutral_batch(u_max=1.5 * u_peak)[0], neutral_batch(u_max=u_max)[0]],
    )
    # above the peak of the unsaturated run: bit for bit the run without any channel (euler:
    # the held input is what euler applies anyway)
    assert_runs_equal(runs, base, 0, 0, "u_max above max |u|")
    # saturating: |u_applied| <= u_max at every step, equal to clip(u_computed) and active
    assert np.all(np.abs(tr.u_applied[1]) <= u_max)
    np.testing.assert_array_equal(tr.u_applied[1], np.clip(tr.u_computed[1], -u_max, u_max))
    assert np.any(np.abs(tr.u_computed[1]) > u_max)
    assert np.any(tr.u_applied[1] == -u_max)
    assert float(m.max_abs_u[1]) <= u_max


# --------------------------------------------------------------------------------------------
# test 10: new values of every leaf reuse the compiled program


def test_new_values_of_every_axis_leaf_do_not_recompile():
    cfg = all_on_cfg("finite_time", "exact")
    neutral = run(cfg, neutral_batch())
    before = compiled_programs()
    g = gains(0.4, gain_scale=1.1)
    new = {
        "v_min": 1e-4,
        "noise_power": 0.0,  # the noise generator is off in this config (an old channel)
        "noise_hold_steps": 3,
        "delay_steps": 2,
        "sample_steps": 4,
        "sampling_jitter": 0.3,
        "input_disturbance": 1,  # Python ints where a user may write them
        "input_disturbance_slope": 0.05,
        "input_disturbance_amplitude": 0.2,
        "input_disturbance_frequency": 2,
        "input_disturbance_phase": 0.1,
        "input_disturbance_noise_power": 1e-6,
        "input_disturbance_noise_hold_steps": 2,
        "state_disturbance": -0.05,
        "state_disturbance_slope": 0.02,
        "state_disturbance_amplitude": 0.1,
        "state_disturbance_frequency": 0.5,
        "state_disturbance_phase": 1.0,
        "state_disturbance_noise_power": 1e-6,
        "state_disturbance_noise_hold_steps": 5,
        "state_disturbance_direction": [0.1, 0.2, 1.0],
        "noise_weights": 1.0,  # the noise's factor: its channel is off here, like noise_power
        "delta_A": 0.01 * np.arange(9.0).reshape(3, 3),
        "input_gain": 0.9,
        "u_max": 5,
        "quantization_y": 1e-3,
        "quantization_u": 1e-2,
        "actuator_lag": 0.01,
        "estimate_fraction": 0.5,  # an observer's leaf: unread under state feedback
    }
    assert set(new) == set(leaf_defaults(3)), set(leaf_defaults(3)) ^ set(new)
    perturbed = run(
        cfg,
        [
            make_scenario([0.5, 0.1, 0.0], g, seed=9, **new),
            make_scenario([0.3, 0.0, 0.2], g, seed=11, **{**new, "u_max": 2.5}),
        ],
    )
    assert compiled_programs() == before
    assert np.all(np.isfinite(perturbed[1].x))
    assert np.any(perturbed[1].x[0] != neutral[1].x[0])


# --------------------------------------------------------------------------------------------
# tests 5, 7, 8: a linear euler baseline and one config with the quantisers, the jitter and
# the uncertainty channel on (each test moves only its own leaves; the others stay neutral)

LIN_DT, LIN_STEPS = 1e-3, 5000
X0_LIN = [1.0, 0.0, 0.0]


def lin_euler_cfg(**kw):
    return RolloutConfig(
        n=3,
        controller="linear",
        dt=LIN_DT,
        steps=LIN_STEPS,
        integrator="euler",
        trace_every=1,
        tail_steps=10,
        **kw,
    )


LIN_BASE = lin_euler_cfg()
LIN_CHANNELS = lin_euler_cfg(
    channels=("quantization_u", "quantization_y", "sampling_jitter", "uncertainty")
)


def test_control_and_measurement_quantisers_are_on_the_lattice():
    g = gains()
    x0 = [0.7, -0.2, 0.1]
    qu, qy = 0.05, 0.02
    _, tr = run(
        LIN_CHANNELS,
        [
            make_scenario(x0, g, quantization_u=qu),
            make_scenario(x0, g, quantization_y=qy),
            make_scenario(x0, g, quantization_u=qu, quantization_y=qy),
            make_scenario(X0_LIN, g, quantization_u=2 * qu),
        ],
    )
    # control quantiser (delay 0): u_applied = q round(u_computed / q), on q Z, error <= q / 2
    for i, q in ((0, qu), (2, qu), (3, 2 * qu)):
        ua, uc = tr.u_applied[i], tr.u_computed[i]
        np.testing.assert_array_equal(ua, q * np.round(uc / q))
        lattice = ua / q
        np.testing.assert_allclose(lattice, np.round(lattice), rtol=0, atol=1e-9)
        assert np.all(np.abs(ua - uc) <= q / 2 * (1 + 1e-12))
        assert np.max(np.abs(ua - uc)) > 0.1 * q  # the quantiser acts
    # and the computed control is the unquantised linear law u = K x_k
    xk = states_at_step_start(tr, 0, x0)
    np.testing.assert_allclose(tr.u_computed[0], xk @ PAPER_K, rtol=1e-12, atol=1e-14)

    # measurement quantiser: u_computed = K (q round(x_k / q)); applied = computed
    for i in (1, 2):
        xk = states_at_step_start(tr, i, x0)
        yq = qy * np.round(xk / qy)
        np.testing.assert_allclose(tr.u_computed[i], yq @ PAPER_K, rtol=1e-12, atol=1e-14)
        assert np.max(np.abs(yq - xk)) <= qy / 2 * (1 + 1e-12)
        assert np.max(np.abs(tr.u_computed[i] - xk @ PAPER_K)) > 1e-3  # the quantiser acts
    np.testing.assert_array_equal(tr.u_applied[1], tr.u_computed[1])


def test_model_uncertainty_neutral_input_gain_and_exact_perturbed_plant():
    g = gains()
    input_gains = (0.6, 1.7)
    nominal = run(
        LIN_BASE,
        [make_scenario(X0_LIN, gains(gain_scale=s)) for s in (1.0, *input_gains, 1.0)],
    )
    perturbed = run(
        LIN_CHANNELS, [make_scenario(X0_LIN, g, input_gain=ig) for ig in (1.0, *input_gains, 1.0)]
    )
    # dA = 0, input_gain = 1 with the channel on: the run without it, bit for bit (euler)
    assert_runs_equal(perturbed, nominal, 0, 0, "neutral uncertainty")
    # input gain g: the plant sees B g (K x) = B (g K) x, the nominal loop with K scaled by g
    for i in (1, 2):
        np.testing.assert_allclose(perturbed[1].x[i], nominal[1].x[i], rtol=1e-12, atol=1e-14)
        assert np.max(np.abs(perturbed[1].x[i] - perturbed[1].x[0])) > 1e-3
        # the controller keeps the nominal design: u_computed = K x (not g K x)
        xk = states_at_step_start(perturbed[1], i, X0_LIN)
        np.testing.assert_allclose(perturbed[1].u_computed[i], xk @ PAPER_K, rtol=1e-12, atol=1e-14)

    # dA != 0 (and an input gain), exact integrator: the zoh recursion of the perturbed plant,
    # x_{k+1} = Phi x_k + Gamma K x_k with (Phi, Gamma) = expm([[A + dA, B g], [0, 0]] dt)
    rng = np.random.default_rng(7)
    dt, steps = 1e-2, 500
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator="exact",
        trace_every=1,
        tail_steps=1,
        channels=("uncertainty",),
    )
    cases = [
        (0.3 * rng.standard_normal((3, 3)), 1.0),
        (np.array([[-0.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.5, -1.0, 0.4]]), 0.8),
    ]
    x0 = np.array([0.4, -0.3, 0.2])
    _, tr = run(cfg, [make_scenario(x0, g, delta_A=dA, input_gain=ig) for dA, ig in cases])
    Phi_n, Gam_n = zoh(A3, B3, dt)
    nominal_end = np.linalg.matrix_power(Phi_n + Gam_n @ PAPER_K[None, :], steps) @ x0
    for i, (dA, ig) in enumerate(cases):
        Phi, Gam = zoh(A3 + dA, B3 * ig, dt)
        F = Phi + Gam @ PAPER_K[None, :]
        x, xs = x0.copy(), []
        for _ in range(steps):
            x = F @ x
            xs.append(x)
        np.testing.assert_allclose(tr.x[i], np.array(xs), rtol=1e-12, atol=1e-13)
        assert np.max(np.abs(tr.x[i, -1] - nominal_end)) > 1e-3  # not the nominal plant


def sample_instants(log_v):
    """Steps at which the held ln V changed (an update at k = 0 always)."""
    return np.concatenate([[0], np.nonzero(log_v[1:] != log_v[:-1])[0] + 1])


def test_sampling_jitter_intervals_statistics_and_determinism():
    """Linear control reports ln V = ln sqrt(x'Px) at each update, so the trace's held ln V
    changes exactly at the update instants (x moves at every step)."""
    g = gains()
    h, j = 10, 0.5
    off = run(LIN_BASE, [make_scenario(X0_LIN, g, sample_steps=h, seed=s) for s in (0, 3, 3, 4)])
    on = run(
        LIN_CHANNELS,
        [
            make_scenario(X0_LIN, g, sample_steps=h, sampling_jitter=jj, seed=s)
            for jj, s in ((0.0, 0), (j, 3), (j, 3), (j, 4))
        ],
    )
    # jitter 0 with the channel on: the periodic run, bit for bit
    assert_runs_equal(on, off, 0, 0, "jitter 0")
    lv = on[1].log_v
    np.testing.assert_array_equal(sample_instants(lv[0]), np.arange(0, LIN_STEPS, h))
    # jittered: every interval in [max(1, round(h (1 - j))), round(h (1 + j))]
    lo, hi = max(1, round(h * (1 - j))), round(h * (1 + j))
    inst = sample_instants(lv[1])
    iv = np.diff(inst)
    assert iv.size > 300
    assert iv.min() >= lo and iv.max() <= hi, (iv.min(), iv.max())
    # round(h (1 + j U)), U ~ U[-1, 1): the values lo..hi, the two ends with half weight
    values = np.arange(lo, hi + 1)
    p = np.full(values.size, 1.0 / (hi - lo))
    p[[0, -1]] /= 2
    mean, var = p @ values, p @ (values - p @ values) ** 2
    assert mean == pytest.approx(h)
    assert abs(iv.mean() - h) < 4 * np.sqrt(var / iv.size), (iv.mean(), var, iv.size)
    assert 0.7 * var < iv.var() < 1.3 * var, (iv.var(), var)  # really jittered
    # deterministic from the seed: same seed, same instants; another seed, others
    np.testing.assert_array_equal(sample_instants(lv[2]), inst)
    other = sample_instants(lv[3])
    assert other.size != inst.size or np.any(other != inst)
    # the linear law does not depend on V: the state is the same whatever the instants
    for i in (1, 2, 3):
        np.testing.assert_array_equal(on[1].x[i], on[1].x[0])


def test_jitter_intervals_keep_their_mean_where_one_step_would_clip():
    """h = 2 steps, j = 0.9: h (1 + j U) reaches 0.2, and clipping the rounded interval at one
    step gave a mean of 2.09; the jitter is capped at 1 - 0.5 / h (uniform 0.5 .. 3.5 here),
    so the intervals are 1, 2, 3 with mean h. The numpy reference draws the same law."""
    from hyperjax.analysis.reference import jittered_sample_mask
    from hyperjax.engine import channels as ch

    h, j, steps = 2, 0.9, 40000
    cfg = RolloutConfig(n=3, channels=("sampling_jitter",))
    sc = make_scenario([1.0, 0.0, 0.0], gains(), sample_steps=h, sampling_jitter=j, seed=5)
    ctx = ch.Context(1e-3, 3, (), jnp.result_type(float), cfg)
    sampling = ch.Sampling()

    def step(state, k):
        is_sample, state = sampling.apply(state, None, sc, ctx, k)
        return state, is_sample

    ks = jnp.arange(steps, dtype=jnp.int32)
    _, mask = jax.lax.scan(step, sampling.init(sc, ctx), ks)
    ref = jittered_sample_mask(np.random.default_rng(5), steps, h, j)
    for gaps in (np.diff(np.flatnonzero(np.asarray(mask))), np.diff(np.flatnonzero(ref))):
        assert set(gaps) == {1, 2, 3}
        # 1, 2, 3 with probability 1/3 each: variance 2/3
        assert abs(gaps.mean() - h) < 4 * np.sqrt(2.0 / 3.0 / gaps.size), gaps.mean()


# --------------------------------------------------------------------------------------------
# test 6: actuator lag


def test_actuator_lag_is_exact_over_the_step_and_first_order_in_tau():
    g = gains()
    dt, steps = 1e-4, 20000
    taus = [1e-3, 5e-4, 2.5e-4, 1.25e-4]
    x0 = [1.0, 0.0, 0.0]
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator="exact",
        trace_every=1,
        tail_steps=1000,
        channels=("actuator_lag",),
    )
    m, tr = run(cfg, [make_scenario(x0, g, actuator_lag=tau) for tau in [0.0, *taus]])
    # tau = 0: the command itself
    np.testing.assert_array_equal(tr.u_applied[0], tr.u_computed[0])
    # the lag's closed form over a step with the command held: u_a(0) = 0,
    # applied = u + (u_a - u) (tau / dt) (1 - e^{-dt/tau}), u_a <- u + (u_a - u) e^{-dt/tau}
    for i, tau in enumerate(taus, start=1):
        u, ua = tr.u_computed[i], 0.0
        mean = np.empty_like(u)
        for k in range(u.shape[0]):
            mean[k] = u[k] + (ua - u[k]) * (tau / dt) * (-np.expm1(-dt / tau))
            ua = u[k] + (ua - u[k]) * np.exp(-dt / tau)
        np.testing.assert_allclose(tr.u_applied[i], mean, rtol=1e-12, atol=1e-14)
    # convergence to the no-lag run, first order in tau
    for name in ("final_norm", "integral_norm2", "tail_rms_norm"):
        vals = np.asarray(getattr(m, name))
        err = np.abs(vals[1:] - vals[0])
        assert np.all(err > 0), name
        order = np.polyfit(np.log(taus), np.log(err), 1)[0]
        assert 0.8 <= order <= 1.2, (name, order, err)


def lag_cascade(A, B, tau, dt):
    """exp of plant plus lag ``[[A, B, 0], [0, -I/tau, I/tau], [0, 0, 0]] dt`` by scipy: the
    propagator of (x, u_a) [n + m, n + m] and of the held command u [n + m, m]."""
    n, m = B.shape
    M = np.zeros((n + 2 * m, n + 2 * m))
    M[:n, :n], M[:n, n : n + m] = A, B
    M[n : n + m, n : n + m] = -np.eye(m) / tau
    M[n : n + m, n + m :] = np.eye(m) / tau
    E = scipy.linalg.expm(M * dt)
    return E[: n + m, : n + m], E[: n + m, n + m :]


@pytest.mark.parametrize("integrator", ["exact", "rk4"])
def test_actuator_lag_plant_is_the_augmented_exponential(integrator):
    """Plant plus lag under a held command: x follows one exponential of the augmented block
    to 1e-12 (exact, and rk4, exact on the chain with a held input), where handing the plant
    the held step mean alone is second order in dt (3.1e-5 here at dt = 10 ms)."""
    g = gains()
    dt, steps, taus = 1e-2, 300, (0.02, 0.005)
    x0 = [1.0, 0.0, 0.0]
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator=integrator,
        trace_every=1,
        tail_steps=10,
        channels=("actuator_lag",),
    )
    _, tr = run(cfg, [make_scenario(x0, g, actuator_lag=tau) for tau in taus])
    for i, tau in enumerate(taus):
        E, Eu = lag_cascade(A3, B3, tau, dt)
        phi, gam = zoh(A3, B3, dt)
        z, x_mean, xs, means = np.append(x0, 0.0), np.asarray(x0), [], []
        for k in range(steps):
            z = E @ z + Eu[:, 0] * tr.u_computed[i, k]
            xs.append(z[:3])
            x_mean = phi @ x_mean + gam[:, 0] * tr.u_applied[i, k]
            means.append(x_mean)
        np.testing.assert_allclose(tr.x[i], np.array(xs), rtol=0, atol=1e-12)
        # the held mean alone is off by far more than the tolerance: the test sees the lag
        assert np.max(np.abs(np.array(means) - np.array(xs))) > 1e-5


def test_passage_weight_is_the_logistic_in_ln_x_without_log_or_exp():
    """time_above_eps adds dt r^4 / (1 + r^4), r = |x| / eps: the logistic of width 0.25 in
    ln |x| (the numpy reference's form) to 1e-14, finite with a finite derivative at |x| = 0
    and at |x| / eps = 1e300."""
    from hyperjax.engine.metrics import SMOOTH_PASSAGE_WIDTH, _above_eps

    eps = 1e-4
    norms = np.concatenate([[0.0, 1e-300], np.logspace(-9, 2, 221), [1e100, 1e300]])
    got = np.asarray(_above_eps(jnp.asarray(norms), eps))
    with np.errstate(divide="ignore", over="ignore"):
        logistic = 1.0 / (1.0 + np.exp(-np.log(norms / eps) / SMOOTH_PASSAGE_WIDTH))
    np.testing.assert_allclose(got, logistic, rtol=1e-14, atol=1e-300)
    assert got[0] == 0.0 and got[-1] == 1.0
    in_range = np.append(norms[norms < 1e30], 3e38)  # float32's range
    narrow = np.asarray(_above_eps(jnp.asarray(in_range, jnp.float32), np.float32(eps)))
    assert narrow.dtype == np.float32 and np.all(np.isfinite(narrow)) and narrow[-1] == 1.0
    slope = np.asarray(jax.vmap(jax.grad(lambda n: _above_eps(n, eps)))(jnp.asarray(norms)))
    assert np.all(np.isfinite(slope))
    # d/dn of the logistic at n = eps: 4 / (4 eps) = 1 / eps
    assert float(jax.grad(lambda n: _above_eps(n, eps))(eps)) == pytest.approx(1.0 / eps)


# --------------------------------------------------------------------------------------------
# the delay line at its largest delay, the uncertainty box's distribution, the input gain


def test_delay_line_holds_every_delay_up_to_its_largest():
    depth = 6  # max_delay_steps: the ring buffer has depth + 1 slots
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        dt=LIN_DT,
        steps=40,
        trace_every=1,
        tail_steps=1,
        max_delay_steps=depth,
    )
    delays = (0, 1, depth - 1, depth)
    _, tr = run(cfg, [make_scenario(X0_LIN, gains(), delay_steps=d) for d in delays])
    for i, d in enumerate(delays):
        applied, computed = np.asarray(tr.u_applied[i]), np.asarray(tr.u_computed[i])
        np.testing.assert_array_equal(applied[:d], 0.0)  # nothing applied before tau
        np.testing.assert_array_equal(applied[d:], computed[: applied.shape[0] - d])
        assert np.max(np.abs(computed[: d + 1])) > 0.0


def test_uncertainty_box_samples_are_symmetric_in_range_with_mean_zero():
    box = np.array([[0.0, 0.2, 0.0], [0.1, 0.0, 0.0], [0.3, 0.5, 0.4]])
    model = UncertaintyModel(box=tuple(map(tuple, box)))
    seeds = 4000
    draws = np.array([model.sample(3, 2.0, s) for s in range(seeds)])
    assert np.all(np.abs(draws) <= 2.0 * box)  # inside the scaled box
    np.testing.assert_array_equal(draws[:, box == 0], 0.0)
    live = box > 0
    u = draws[:, live] / (2.0 * box[live])  # U(-1, 1) per entry
    # mean 0 within 4 standard errors (sd of U(-1, 1) is 1 / sqrt(3)); both signs, whole range
    assert np.all(np.abs(u.mean(axis=0)) < 4.0 / math.sqrt(3.0 * seeds))
    assert np.all(np.abs((u < 0).mean(axis=0) - 0.5) < 0.04)
    assert np.all(u.min(axis=0) < -0.99) and np.all(u.max(axis=0) > 0.99)
    # the second moment of U(-1, 1) is 1/3
    np.testing.assert_allclose((u**2).mean(axis=0), 1.0 / 3.0, atol=0.03)
    # a fixed delta_A shifts the mean, scaled with the box; seeds are reproducible
    shifted = UncertaintyModel(delta_A=tuple(map(tuple, np.eye(3))), box=model.box)
    np.testing.assert_array_equal(shifted.sample(3, 2.0, 5), 2.0 * np.eye(3) + draws[5])


@pytest.mark.parametrize("levels, on", [([1.0], False), ([1.0, 0.8], True), ([1.2], True)])
def test_input_gain_levels_switch_the_uncertainty_channel_on(tmp_path, levels, on):
    from hyperjax.studies.config import load_config

    path = tmp_path / "s.yaml"
    path.write_text(
        "design: {preset: paper, mu: 0.5}\ncontrollers: [linear]\n"
        f"grid: {{seeds: 1, input_gain: {levels}}}\n"
    )
    assert ("uncertainty" in load_config(path).channels) == on
