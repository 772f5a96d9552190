"""gain_scale in every integrator and sampling mode, and the exact integrator against scipy.

1. gain_scale g multiplies K in the feedback law and nowhere else (the V solver sees P only):
   a run with (K, gain_scale g) equals the run with (g K, gain_scale 1), for the linear
   controller in every integrator (euler, rk4, exact) and both samplings (lyapunov, zoh), each
   with rows without and with noise (noise channel on, power 0 and 1e-4), and for the exact
   integrator also with the noise channel off; and for FT / HE on the exact integrator with
   noise (the frozen-loop closed form, whose noise forcing once ignored gain_scale).
2. The exact integrator is checked against recursions built here from scipy.linalg.expm only:
   FT / HE lyapunov-sampled with noise and g != 1 (the affine frozen loop per step), the
   linear controller under zoh sampling, and under an input delay (lyapunov and zoh).

Each static config is run with one batch size, so each compiles once.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg

from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain_matrices
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import simulate
from hyperjax.engine.metrics import METRIC_NAMES
from hyperjax.engine.rollout import RolloutConfig, make_scenario

MU = 0.2
G = 1.3  # the gain scale under test
DT = 1e-2
STEPS = 120
X0S = ([0.4, -0.2, 0.1], [-0.3, 0.25, 0.0])
NOISE = dict(noise_power=1e-4, noise_hold_steps=3)
A3, B3 = chain_matrices(3)
Q = 1.0 + (3 - np.arange(1, 4)) * MU  # the weights q_i = 1 + (n - i) mu


def gains(K=PAPER_K, gain_scale=1.0):
    return make_gains(PAPER_P, np.asarray(K, dtype=np.float64), MU, 1.0, gain_scale)


SCALED = gains(gain_scale=G)  # (K, g)
FOLDED = gains(K=G * PAPER_K)  # (g K, 1)
DESIGN = gains()  # (K, 1)


def stack(scenarios):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenarios)


def config(controller, integrator, sampling, noise, max_delay_steps=0):
    return RolloutConfig(
        n=3,
        controller=controller,
        dt=DT,
        steps=STEPS,
        integrator=integrator,
        sampling=sampling,
        noise=noise,
        max_delay_steps=max_delay_steps,
        trace_every=1,
        tail_steps=1,
    )


def assert_same_run(run, i, j, what, rtol=1e-12):
    """Trajectories i and j of one batch run agree in every metric and trace field."""
    (m, tr) = run
    for name in METRIC_NAMES:
        np.testing.assert_allclose(
            getattr(m, name)[i], getattr(m, name)[j], rtol=rtol, atol=0, err_msg=f"{what}: {name}"
        )
    for name in tr._fields:
        np.testing.assert_allclose(
            getattr(tr, name)[i],
            getattr(tr, name)[j],
            rtol=rtol,
            atol=1e-300,
            err_msg=f"{what}: {name}",
        )


def differs(run, i, j):
    _, tr = run
    return float(np.max(np.abs(tr.x[i] - tr.x[j])))


# ------------------------------------------------------------------ 1. gain_scale == scaled K

# every integrator and sampling with the noise channel on (rows with and without noise); the
# exact integrator also with the channel off (its frozen-loop closed form is where the noise
# forcing lives). Fewer static configs keep the file fast: each one compiles once.
LINEAR_CASES = [
    *itertools.product(("euler", "rk4", "exact"), ("lyapunov", "zoh"), (True,)),
    *itertools.product(("exact",), ("lyapunov", "zoh"), (False,)),
]


def linear_config(integrator, sampling, noise):
    # exact + zoh + noise carries a delay line (delay 0 here): the same program then serves
    # the zoh and zoh-delay recursions below
    delay = 20 if (integrator, sampling, noise) == ("exact", "zoh", True) else 0
    return config("linear", integrator, sampling, noise, delay)


@pytest.mark.parametrize(("integrator", "sampling", "noise"), LINEAR_CASES)
def test_linear_gain_scale_equals_scaled_K(integrator, sampling, noise):
    """(K, g) == (g K, 1) bit for bit (1e-12) in every trace field and metric; (K, 1) differs.

    Rows: for each x0, [(K, g), (g K, 1), (K, 1)]; with the noise channel on, the second x0
    has noise (power 1e-4, hold 3) and the first none. V is sampled every 4 steps, so that
    zoh really holds the control.
    """
    cfg = linear_config(integrator, sampling, noise)
    rows = []
    for x0, noisy in zip(X0S, (False, noise), strict=True):
        extra = NOISE if noisy else {}
        rows += [
            make_scenario(x0, g, seed=7, sample_steps=4, **extra) for g in (SCALED, FOLDED, DESIGN)
        ]
    run = simulate(cfg, stack(rows))
    for b in (0, 3):
        assert_same_run(run, b, b + 1, f"{integrator}/{sampling}/noise={noise} row {b}")
        assert differs(run, b, b + 2) > 1e-4  # gain_scale is not ignored
    if noise:
        assert np.any(run[1].noise[3] != 0) and np.all(run[1].noise[0] == 0)


FAMILIES = ("finite_time", "hyperexponential")


@pytest.fixture(scope="module", params=FAMILIES)
def frozen_noise_run(request):
    """FT / HE, exact integrator, lyapunov sampling (the frozen-loop closed form), with noise.

    Rows: [(K, g), (g K, 1), (K, 1)] for two initial states, one inside x'Px < 1 and (for HE)
    one outside; V updated every 5 steps; the same noise seed in every row.
    """
    family = request.param
    cfg = config(family, "exact", "lyapunov", True)
    x0s = ([0.2, -0.1, 0.05], [1.2, 0.0, 0.0])
    rows = [
        make_scenario(x0, g, seed=3, sample_steps=5, **NOISE)
        for x0 in x0s
        for g in (SCALED, FOLDED, DESIGN)
    ]
    return family, x0s, simulate(cfg, stack(rows))


def test_frozen_loop_with_noise_gain_scale_equals_scaled_K(frozen_noise_run):
    """(K, g) == (g K, 1) for FT / HE on the exact integrator with noise: the closed form's
    noise forcing uses g K as the loop does; (K, 1) differs."""
    family, _, run = frozen_noise_run
    for b in (0, 3):
        assert_same_run(run, b, b + 1, f"{family} exact+noise row {b}")
        assert differs(run, b, b + 2) > 1e-4


def log_rho(log_v):
    return np.log(np.log1p((np.e - 1.0) * np.exp(-log_v)))


def frozen_step(x, noise, log_v, K, family, outer):
    """One exact step of x' = A x + B l^(mu-1) K D(l) (x + n) with l, n held: scipy expm."""
    if family == "finite_time":
        s = -log_v
    else:
        s = 0.0 if outer else log_rho(log_v)
    l = np.exp(s)
    gain = l ** (MU - 1.0) * K * l**Q
    M = np.zeros((4, 4))
    M[:3, :3] = A3 + B3 @ gain[None, :]
    M[:3, 3] = B3[:, 0] * (gain @ noise)
    return (scipy.linalg.expm(M * DT) @ np.append(x, 1.0))[:3]


def test_frozen_loop_with_noise_and_gain_scale_matches_scipy_expm(frozen_noise_run):
    """Row (K, g): every step against scipy's expm of the affine frozen loop with gain g K
    (noise from the trace, ln V held between updates), propagated from x0 alone. The same
    recursion with gain K (gain_scale ignored in the noise forcing only) is far off."""
    family, x0s, run = frozen_noise_run
    _, tr = run
    P = np.asarray(PAPER_P)
    for row, x0 in ((0, x0s[0]), (3, x0s[1])):
        x = np.asarray(x0, dtype=np.float64)
        x_bad = x.copy()
        worst_bad = 0.0
        for k in range(STEPS):
            y = x + tr.noise[row, k]
            if k % 5 == 0:
                log_v = tr.log_v[row, k]
                outer = family == "hyperexponential" and float(y @ P @ y) >= 1.0
            x = frozen_step(x, tr.noise[row, k], log_v, G * PAPER_K, family, outer)
            # gain_scale ignored in the noise forcing only: loop matrix with g K, forcing
            # with K, i.e. the noise divided by g
            x_bad = frozen_step(x_bad, tr.noise[row, k] / G, log_v, G * PAPER_K, family, outer)
            np.testing.assert_allclose(
                tr.x[row, k], x, rtol=1e-9, atol=1e-13, err_msg=f"{family} row {row} step {k}"
            )
            worst_bad = max(worst_bad, float(np.max(np.abs(tr.x[row, k] - x_bad))))
        assert worst_bad > 1e-7, f"{family}: noise forcing too weak to tell g K from K"
    if family == "hyperexponential":
        y0 = np.asarray(x0s[1])
        assert y0 @ P @ y0 > 1.0  # the second row starts on the outer (linear) branch


# ------------------------------------------------------------------ 2. exact vs scipy expm


def held_propagator(A, B, dt):
    """(Phi, Gamma) of x' = A x + B u with u held over dt (scipy expm of the augmented block)."""
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = A, B
    E = scipy.linalg.expm(M * dt)
    return E[:3, :3], E[:3, 3]


PHI, GAMMA = held_propagator(A3, B3, DT)


def linear_recursion(x0, K, noise, sample_steps, delay_steps, zoh):
    """Discrete recursion x_{k+1} = Phi x_k + Gamma u_applied_k of the linear controller.

    u_k = K (x_k + n_k), computed every step (lyapunov: only V is sampled, and the linear law
    has no V) or at k = 0, h, 2h, ... and held (zoh); applied d steps later, 0 before.
    """
    x = np.asarray(x0, dtype=np.float64)
    xs, applied, computed = [], [], []
    held = 0.0
    for k in range(STEPS):
        u_now = float(K @ (x + noise[k]))
        if not zoh or k % sample_steps == 0:
            held = u_now
        computed.append(held if zoh else u_now)
        u = computed[k - delay_steps] if k >= delay_steps else 0.0
        applied.append(u)
        x = PHI @ x + GAMMA * u
        xs.append(x)
    return np.array(xs), np.array(applied)


def check_against_recursion(cfg, cases):
    rows = [
        make_scenario(
            c["x0"],
            gains(gain_scale=c["g"]),
            seed=c.get("seed", 0),
            sample_steps=c["h"],
            delay_steps=c.get("d", 0),
            noise_power=c.get("p", 0.0),
            noise_hold_steps=2,
        )
        for c in cases
    ]
    _, tr = simulate(cfg, stack(rows))
    for i, c in enumerate(cases):
        xs, applied = linear_recursion(
            c["x0"], c["g"] * PAPER_K, tr.noise[i], c["h"], c.get("d", 0), cfg.sampling == "zoh"
        )
        np.testing.assert_allclose(tr.u_applied[i], applied, rtol=1e-10, atol=1e-13, err_msg=str(c))
        np.testing.assert_allclose(tr.x[i], xs, rtol=1e-10, atol=1e-13, err_msg=str(c))
    return tr


def test_exact_zoh_matches_scipy_recursion():
    """Linear controller, exact integrator, zoh: six cases (hold period 1, 2, 3, 4, 7, 10; gain
    scale 1, 1.3, 0.8; with and without noise) against the scipy-expm recursion."""
    cases = [
        dict(x0=X0S[0], g=G, h=3, p=1e-4, seed=1),
        dict(x0=X0S[1], g=1.0, h=7),
        dict(x0=X0S[0], g=G, h=1),
        dict(x0=X0S[1], g=0.8, h=4, p=1e-4, seed=2),
        dict(x0=X0S[0], g=1.0, h=10, p=1e-4, seed=3),
        dict(x0=X0S[1], g=G, h=2),
    ]
    tr = check_against_recursion(linear_config("exact", "zoh", True), cases)
    # zoh really holds: the applied control is constant over each period of case 0
    u = tr.u_applied[0]
    assert np.all(u[1:3] == u[0]) and u[3] != u[2]


@pytest.mark.parametrize("sampling", ["lyapunov", "zoh"])
def test_exact_delay_matches_scipy_recursion(sampling):
    """Linear controller, exact integrator, input delay d (0 before d steps): six cases
    (d = 0, 1, 3, 7, 11, 20 steps; gain scale 1.3, 1, 0.8; with and without noise) against the
    scipy-expm recursion, with lyapunov and with zoh sampling (period 1 or 4)."""
    h = 1 if sampling == "lyapunov" else 4
    cases = [
        dict(x0=X0S[0], g=G, h=h, d=3, p=1e-4, seed=4),
        dict(x0=X0S[1], g=1.0, h=h, d=11),
        dict(x0=X0S[0], g=0.8, h=h, d=20, p=1e-4, seed=5),
        dict(x0=X0S[1], g=G, h=h, d=0),
        dict(x0=X0S[0], g=G, h=h, d=1),
        dict(x0=X0S[1], g=0.8, h=h, d=7, p=1e-4, seed=6),
    ]
    cfg = config("linear", "exact", "lyapunov", True, 20)
    tr = check_against_recursion(
        cfg if sampling == "lyapunov" else linear_config("exact", "zoh", True), cases
    )
    np.testing.assert_array_equal(tr.u_applied[1, :11], 0.0)  # nothing applied before d
    assert tr.u_applied[1, 11] != 0.0
