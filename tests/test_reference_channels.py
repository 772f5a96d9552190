"""The numpy reference against the JAX rollout on every perturbation channel and other plants.

Same protocol and tolerances as tests/test_reference.py (``assert_agree``): the JAX run with
``trace_every=1``, then ``reference_rollout`` on each row with the row's scenario leaves and
the JAX run's random samples; metrics to 1e-9 relative, the paper solver's V sequence bit for
bit, the exact solver's ln V to 1e-12, the state and the applied control step by step.

The random streams JAX draws (measurement noise, the disturbances' noises, the jittered
update instants) cannot come from numpy: the measurement noise is read back from
``Trace.noise``; the others are regenerated here from the documented rule of
``hyperjax/engine/channels.py`` (``fold_in(PRNGKey(seed), salt)``, one draw per block ``k // hold``,
or per step for the jitter), and those regenerated streams are checked against what the
trace shows (measurement noise, update instants where ln V changes).

Each test compiles one program and runs several rows, one channel per row (the channel list of
the config holds the input in every row) plus a row with everything on at once.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_reference import assert_agree, scenario_row

from hyperjax.analysis.reference import jittered_sample_mask, reference_rollout
from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.plant import LinearPlant
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import channels as ch
from hyperjax.engine.batch import simulate
from hyperjax.engine.metrics import Metrics
from hyperjax.engine.rollout import RolloutConfig, make_scenario

INSIDE, OUTSIDE = [0.3, -0.2, 0.1], [1.0, 0.5, -0.5]  # x'Px < 1 and > 1
HOLDING = (
    "actuator_lag",
    "input_disturbance",
    "quantization_u",
    "quantization_y",
    "saturation",
    "state_disturbance",
    "uncertainty",
)  # the channels that hold the input over a step; sampling_jitter does not
DELTA_A = 0.3 * np.array([[0.1, -0.4, 0.2], [0.3, 0.0, -0.5], [-0.2, 0.6, 0.1]])


# ----------------------------------------------------------------------------- helpers


def stack(scenarios):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenarios)


def jax_block_stream(seed, salt, hold, steps, shape, power, dt):
    """The JAX disturbance noise: sqrt(power / (hold dt)) N(0, 1) per block k // hold.

    Regenerated from the documented stream (key fold_in(PRNGKey(seed), salt), block key
    fold_in(key, k // hold)); salt None is the measurement noise's key PRNGKey(seed).
    """
    key = jax.random.PRNGKey(seed)
    if salt is not None:
        key = jax.random.fold_in(key, jnp.uint32(salt))
    std = np.sqrt(power / (hold * dt))
    ks = jnp.arange(steps, dtype=jnp.int32)
    draws = jax.vmap(lambda k: jax.random.normal(jax.random.fold_in(key, k // hold), shape))(ks)
    return std * np.asarray(draws)


def jax_jitter_mask(seed, steps, sample_steps, jitter):
    """The JAX update instants: k = 0, then next = k + max(1, round(h (1 + j' U_k))),
    j' = min(j, 1 - 0.5 / h)."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), jnp.uint32(ch._SALT_JITTER))
    ks = jnp.arange(steps, dtype=jnp.int32)
    u = np.asarray(
        jax.vmap(lambda k: jax.random.uniform(jax.random.fold_in(key, k), (), minval=-1.0))(ks)
    )
    mask = np.zeros(steps, dtype=bool)
    k = 0
    while k < steps:
        mask[k] = True
        j = min(jitter, 1.0 - 0.5 / sample_steps)
        k += max(1, int(np.round(sample_steps * (1.0 + j * u[k]))))
    return mask


def streams(cfg: RolloutConfig, params: dict, seed: int) -> dict:
    """The random inputs of one row for the reference (zero-power streams are left out)."""
    out = {}
    for prefix, salt, shape_of in (
        ("input_disturbance", ch._SALT_INPUT_DISTURBANCE, "u"),
        ("state_disturbance", ch._SALT_STATE_DISTURBANCE, "w"),
    ):
        power = float(params[f"{prefix}_noise_power"])
        if power > 0:
            shape = cfg_u_shape(cfg) if shape_of == "u" else ()
            hold = int(params[f"{prefix}_noise_hold_steps"])
            out[f"{prefix}_noise"] = jax_block_stream(
                seed, salt, hold, cfg.steps, shape, power, cfg.dt
            )
    if "sampling_jitter" in cfg.channels and float(params["sampling_jitter"]) > 0:
        out["sample_mask"] = jax_jitter_mask(
            seed, cfg.steps, int(params["sample_steps"]), float(params["sampling_jitter"])
        )
    return out


def cfg_u_shape(cfg):
    return () if cfg.plant.m == 1 else (cfg.plant.m,)


def run_rows(cfg: RolloutConfig, rows: dict, *, paper: bool, v_ulps: int = 0) -> dict:
    """Run the rows {name: Scenario} in one JAX batch and each through the reference.

    Returns {name: reference dict} (with its trace) once every row agreed.
    """
    names = list(rows)
    sc = stack([rows[name] for name in names])
    metrics, trace = simulate(cfg, sc)
    refs = {}
    for i, name in enumerate(names):
        x, g, params = scenario_row(sc, i)
        seed = int(sc.seed[i])
        extra = streams(cfg, params, seed)
        if cfg.noise:  # the documented stream rule, checked where the trace shows it
            regenerated = jax_block_stream(
                seed,
                None,
                int(params["noise_hold_steps"]),
                cfg.steps,
                (cfg.n,),
                float(params["noise_power"]),
                cfg.dt,
            )
            np.testing.assert_allclose(regenerated, trace.noise[i], rtol=1e-15, atol=0)
        ref = reference_rollout(
            cfg, x, g, noise=np.asarray(trace.noise[i]), trace=True, **extra, **params
        )
        jm = {f: np.asarray(getattr(metrics, f)[i]) for f in Metrics._fields}
        jt = {f: np.asarray(getattr(trace, f)[i]) for f in trace._fields}
        if "sample_mask" in extra:
            exact = isinstance(cfg.solver, ExactSolver) and float(params["quantization_y"]) == 0
            check_mask_against_trace(extra["sample_mask"], jt["log_v"], name, every=exact)
        try:
            assert_agree([(jm, jt, ref)], paper=paper, v_ulps=v_ulps)
            np.testing.assert_allclose(
                ref["trace"]["u_computed"], jt["u_computed"], rtol=1e-9, atol=1e-13
            )
        except AssertionError as e:
            raise AssertionError(f"row {name!r}: {e}") from None
        refs[name] = ref
    return refs


def check_mask_against_trace(mask, log_v, name, every: bool):
    """ln V can only change at an update instant (and, with the exact solver on a moving
    unquantised measurement, changes at every one): the regenerated mask is the JAX one."""
    changes = np.flatnonzero(np.diff(np.concatenate([[0.0], log_v])) != 0)
    assert set(changes) <= set(np.flatnonzero(mask)), f"row {name!r}: update off the mask"
    if every:
        assert set(changes) == set(np.flatnonzero(mask)), f"row {name!r}: mask not in trace"


def gains_he(mu=0.5, nu=0.5, **kw):
    return make_gains(PAPER_P, PAPER_K, mu, nu, **kw)


def channel_rows(g, *, noise=False):
    """One row per channel (the others neutral) and one with all of them at once."""
    base = dict(sample_steps=2, seed=5)
    if noise:
        base.update(noise_power=1e-7, noise_hold_steps=3)
    sc = {
        "quantization_y": make_scenario(INSIDE, g, quantization_y=2e-3, **base),
        # y / q_y = (1.5, -0.5, 0.5) at k = 0: ties, rounded half to even (0.5, 0, 0)
        "quantization_y_ties": make_scenario(
            [0.375, -0.125, 0.125], g, quantization_y=0.25, **{**base, "noise_power": 0.0}
        ),
        "quantization_u": make_scenario(OUTSIDE, g, quantization_u=0.05, **base),
        "saturation": make_scenario(OUTSIDE, g, u_max=1.5, **base),
        "actuator_lag": make_scenario(OUTSIDE, g, actuator_lag=0.03, **base),
        "input_disturbance_constant": make_scenario(INSIDE, g, input_disturbance=0.3, **base),
        "input_disturbance_sinusoid": make_scenario(
            OUTSIDE,
            g,
            input_disturbance_amplitude=0.5,
            input_disturbance_frequency=3.0,
            input_disturbance_phase=0.7,
            **base,
        ),
        "input_disturbance_noise": make_scenario(
            INSIDE,
            g,
            input_disturbance=-0.1,
            input_disturbance_noise_power=1e-4,
            input_disturbance_noise_hold_steps=4,
            **base,
        ),
        "state_disturbance": make_scenario(
            INSIDE,
            g,
            state_disturbance=0.1,
            state_disturbance_amplitude=0.3,
            state_disturbance_frequency=2.0,
            state_disturbance_phase=-0.4,
            state_disturbance_direction=np.array([1.0, -0.5, 0.25]),
            **base,
        ),
        "state_disturbance_noise": make_scenario(
            OUTSIDE,
            g,
            state_disturbance_noise_power=1e-4,
            state_disturbance_noise_hold_steps=3,
            **base,
        ),
        "uncertainty_delta_A": make_scenario(OUTSIDE, g, delta_A=DELTA_A, **base),
        "uncertainty_input_gain": make_scenario(INSIDE, g, input_gain=0.6, **base),
        "delay": make_scenario(OUTSIDE, g, delay_steps=6, **base),
        "sampling_jitter": make_scenario(
            OUTSIDE, g, **{**base, "sample_steps": 4, "sampling_jitter": 0.7}
        ),
        "all": make_scenario(
            OUTSIDE,
            g,
            quantization_y=1e-3,
            quantization_u=0.03,
            u_max=1.99,  # off the q_u lattice: quantiser then saturation, in that order
            actuator_lag=0.01,
            input_disturbance=0.05,
            input_disturbance_amplitude=0.1,
            input_disturbance_frequency=5.0,
            input_disturbance_noise_power=1e-5,
            input_disturbance_noise_hold_steps=2,
            state_disturbance_amplitude=0.1,
            state_disturbance_frequency=1.5,
            state_disturbance_noise_power=1e-5,
            state_disturbance_noise_hold_steps=5,
            delta_A=0.5 * DELTA_A,
            input_gain=1.3,
            delay_steps=4,
            **{**base, "sample_steps": 3, "sampling_jitter": 0.5},
        ),
    }
    return sc


def base_cfg(**kw):
    return RolloutConfig(**{"trace_every": 1, "tail_steps": 50, **kw})


# ----------------------------------------------------------------------------- channels


@pytest.mark.parametrize(
    "family,integrator,sampling,solver",
    [
        ("hyperexponential", "euler", "lyapunov", "exact"),
        ("finite_time", "exact", "zoh", "paper"),
        ("hyperexponential_fixed_time", "rk4", "lyapunov", "exact"),
    ],
)
def test_each_channel_matches_jax(family, integrator, sampling, solver):
    """Every channel alone (its leaf away from neutral, the others neutral), then all
    together, under one compiled config per (family, integrator, sampling, solver): the
    holding channels, the delay line and the jitter (held here; unheld in
    test_sampling_jitter_matches_jax)."""
    paper = solver == "paper"
    cfg = base_cfg(
        controller=family,
        integrator=integrator,
        sampling=sampling,
        solver=PaperSolver(steps_per_update=2) if paper else ExactSolver(),
        steps=600,
        dt=2e-3,
        noise=integrator == "rk4",
        max_delay_steps=8,
        channels=(*HOLDING, "sampling_jitter"),
    )
    refs = run_rows(cfg, channel_rows(gains_he(), noise=cfg.noise), paper=paper)
    check_channels_acted(refs)


def check_channels_acted(refs):
    """Each row's channel really perturbed the loop (so that agreement means something)."""
    tr = {name: ref["trace"] for name, ref in refs.items()}
    y = tr["quantization_y"]["y"]
    assert np.all(np.abs(y / 2e-3 - np.round(y / 2e-3)) < 1e-9)  # on the lattice
    x_prev = np.vstack([INSIDE, tr["quantization_y"]["x"][:-1]])
    assert np.any(y != x_prev + tr["quantization_y"]["noise"])
    np.testing.assert_array_equal(tr["quantization_y_ties"]["y"][0], [0.5, 0.0, 0.0])
    u = tr["quantization_u"]["u_applied"]
    assert np.all(np.abs(u / 0.05 - np.round(u / 0.05)) < 1e-9)
    assert np.any(u != tr["quantization_u"]["u_computed"])
    assert refs["saturation"]["max_abs_u"] == 1.5
    assert np.any(np.abs(tr["saturation"]["u_computed"]) > 1.5)
    lag = tr["actuator_lag"]
    assert np.max(np.abs(lag["u_applied"] - lag["u_computed"])) > 0.1
    assert np.all(tr["input_disturbance_constant"]["d"] == 0.3)
    assert np.ptp(tr["input_disturbance_sinusoid"]["d"]) > 0.9
    assert np.std(tr["input_disturbance_noise"]["d"]) > 0.05
    assert np.ptp(tr["state_disturbance"]["w"]) > 0.5
    assert np.std(tr["state_disturbance_noise"]["w"]) > 0.05
    gaps = np.diff(np.flatnonzero(tr["sampling_jitter"]["sample"]))
    assert gaps.min() >= 1 and gaps.max() <= 7 and len(set(gaps)) > 3


# ----------------------------------------------------------------------------- sampling jitter


@pytest.mark.parametrize(
    "family,integrator,sampling,solver",
    [
        ("hyperexponential", "exact", "lyapunov", "exact"),  # frozen loop, not held
        ("finite_time", "rk4", "lyapunov", "paper"),  # the law at every rk4 stage
    ],
)
def test_sampling_jitter_matches_jax(family, integrator, sampling, solver):
    """Jitter alone leaves the input unheld: the frozen-loop exponential and per-stage rk4.

    The update instants are regenerated from the JAX stream and checked on ln V's trace.
    """
    paper = solver == "paper"
    cfg = base_cfg(
        controller=family,
        integrator=integrator,
        sampling=sampling,
        solver=PaperSolver() if paper else ExactSolver(),
        steps=500,
        dt=4e-3,
        noise=integrator == "rk4",
        channels=("sampling_jitter",),
    )
    g = gains_he()
    noise = dict(noise_power=1e-7, noise_hold_steps=2) if cfg.noise else {}
    rows = {
        "jitter_inside": make_scenario(
            INSIDE, g, sample_steps=5, sampling_jitter=0.6, seed=1, **noise
        ),
        "jitter_outside": make_scenario(
            OUTSIDE, g, sample_steps=4, sampling_jitter=0.9, seed=2, **noise
        ),
        "jitter_zero": make_scenario(OUTSIDE, g, sample_steps=3, seed=3, **noise),
    }
    refs = run_rows(cfg, rows, paper=paper)
    gaps = np.diff(np.flatnonzero(refs["jitter_inside"]["trace"]["sample"]))
    assert gaps.min() >= 2 and gaps.max() <= 8 and len(set(gaps)) > 3  # really jittered
    assert set(np.diff(np.flatnonzero(refs["jitter_zero"]["trace"]["sample"]))) == {3}


# ----------------------------------------------------------------------------- other plants


def open_loop_unstable_plant():
    """A real open-loop pole at +0.5 (and +-0.55i), B not e_n: not the chain."""
    A = np.eye(3, k=1)
    A[0, 0] = 0.5
    A[2, 1] = -0.3
    return LinearPlant.of(A, np.array([0.0, 0.2, 1.0]))


@pytest.mark.parametrize(
    "family,integrator,sampling,solver,channels",
    [
        ("hyperexponential", "euler", "lyapunov", "exact", ()),
        ("finite_time", "exact", "lyapunov", "paper", ("state_disturbance", "uncertainty")),
    ],
)
def test_non_chain_plant_matches_jax(family, integrator, sampling, solver, channels):
    """LinearPlant.of(A, B) with a real unstable pole: the input is held; exact = expm."""
    paper = solver == "paper"
    cfg = base_cfg(
        controller=family,
        integrator=integrator,
        sampling=sampling,
        solver=PaperSolver(steps_per_update=2) if paper else ExactSolver(),
        steps=800,
        dt=2.5e-3,
        plant=open_loop_unstable_plant(),
        channels=channels,
    )
    g = gains_he()
    rows = {
        "inside": make_scenario(INSIDE, g, sample_steps=2),
        "outside": make_scenario(OUTSIDE, g, sample_steps=2),
    }
    if channels:
        # a nominal row (nominal propagator with the disturbance column: scipy's expm) and a
        # perturbed one (the per-trajectory propagator of the uncertainty channel)
        rows["state_disturbance"] = make_scenario(
            INSIDE, g, sample_steps=2, state_disturbance=0.2, state_disturbance_amplitude=0.2
        )
        rows["uncertainty"] = make_scenario(
            OUTSIDE, g, sample_steps=2, delta_A=DELTA_A, input_gain=0.8, state_disturbance=0.1
        )
    run_rows(cfg, rows, paper=paper)


def two_input_plant():
    """x' = A x + B u, u in R^2: a chain with a feedback term, the second input into x_2."""
    A = np.eye(3, k=1)
    A[2, 0] = -0.2
    B = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    return LinearPlant.of(A, B)


def two_input_gains(mu=0.5):
    """K [2, 3]: the paper's row on the first input, a small row on the second."""
    K = np.stack([PAPER_K, [-0.3, -0.5, 0.0]])
    f = jnp.result_type(float)
    return Gains(
        P=jnp.asarray(PAPER_P, f),
        K=jnp.asarray(K, f),
        mu=jnp.asarray(mu, f),
        nu=jnp.asarray(0.5, f),
        gain_scale=jnp.asarray(1.0, f),
    )


TWO_INPUT_CASES = [
    ("hyperexponential", "euler", "lyapunov", "exact"),
    ("finite_time", "exact", "zoh", "paper"),
]


@pytest.mark.parametrize("family,integrator,sampling,solver", TWO_INPUT_CASES)
def test_two_input_plant_matches_jax(family, integrator, sampling, solver):
    """m = 2: u [2] through delay-free actuator channels and a per-component disturbance."""
    paper = solver == "paper"
    cfg = base_cfg(
        controller=family,
        integrator=integrator,
        sampling=sampling,
        solver=PaperSolver() if paper else ExactSolver(),
        steps=600,
        dt=2.5e-3,
        plant=two_input_plant(),
        channels=("actuator_lag", "input_disturbance", "quantization_u", "saturation"),
    )
    g = two_input_gains()
    rows = {
        "inside": make_scenario(INSIDE, g, sample_steps=2),
        "outside": make_scenario(OUTSIDE, g, sample_steps=2),
        "saturation": make_scenario(OUTSIDE, g, sample_steps=2, u_max=1.0),
        "disturbance_noise": make_scenario(
            INSIDE,
            g,
            sample_steps=2,
            seed=4,
            input_disturbance=0.1,
            input_disturbance_noise_power=1e-4,
            input_disturbance_noise_hold_steps=3,
        ),
        "lag_and_quantizer": make_scenario(
            OUTSIDE, g, sample_steps=2, actuator_lag=0.02, quantization_u=0.05
        ),
    }
    refs = run_rows(cfg, rows, paper=paper)
    assert refs["saturation"]["max_abs_u"] == 1.0
    u = refs["outside"]["trace"]["u_applied"]
    assert u.shape == (cfg.steps, 2) and np.max(np.abs(u[:, 1])) > 0.1  # both inputs act
    d = refs["disturbance_noise"]["trace"]["d"]
    assert d.shape == (cfg.steps, 2) and np.all(d[:, 0] != d[:, 1])  # one stream per input


# ----------------------------------------------------------------------------- y = 0 exactly


def test_paper_solver_while_the_quantised_measurement_is_zero():
    """A coarse q_y rounds y to 0 for hundreds of steps near the origin (FT, paper solver).

    Remark 1 at y = 0: x'DPDx = 0 < 1, so V is below a (a <- max(a/2, Vmin), b <- a); the
    engine once evaluated ln F = NaN there and took the bisection branch instead.
    """
    cfg = base_cfg(
        controller="finite_time",
        solver=PaperSolver(),
        steps=2000,
        dt=2e-3,
        channels=("quantization_y",),
    )
    # y is constant for long stretches, so the bracket collapses to adjacent floats: which end
    # a midpoint takes then depends on the sign of ln F within rounding of its root, and XLA
    # contracts the form's multiply-adds into FMAs where the reference rounds each product
    # (about a third of 3-term dot products differ in the last bit). A flipped comparison moves
    # the collapsed bracket by a few ulps, and the walk returns: at most 67 eps relative over
    # these 2000 steps (4 steps above 8 eps), bounded here by 128 eps (2.8e-14).
    refs = run_rows(
        cfg,
        {"quantization_y": make_scenario(INSIDE, gains_he(), quantization_y=0.05)},
        paper=True,
        v_ulps=128,
    )
    assert np.sum(np.all(refs["quantization_y"]["trace"]["y"] == 0.0, axis=1)) > 100


def test_reference_jitter_rule_has_the_jax_statistics():
    """jittered_sample_mask (numpy) draws intervals with the law of the JAX instants."""
    steps, h, j = 30000, 10, 0.5
    jax_gaps = np.diff(np.flatnonzero(jax_jitter_mask(11, steps, h, j)))
    ref_gaps = np.diff(np.flatnonzero(jittered_sample_mask(np.random.default_rng(11), steps, h, j)))
    values = np.arange(1, 2 * h + 1)
    freq_jax = np.array([np.mean(jax_gaps == v) for v in values])
    freq_ref = np.array([np.mean(ref_gaps == v) for v in values])
    assert set(jax_gaps) == set(ref_gaps) == set(range(5, 16))
    np.testing.assert_allclose(freq_ref, freq_jax, atol=0.025)
    assert ref_gaps.mean() == pytest.approx(jax_gaps.mean(), rel=0.02)
