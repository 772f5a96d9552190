"""The optional metrics of hyperjax.engine.metrics (chattering index, tail amplitude per
component, tail max |u|, time to numerical zero): closed forms, the numpy reference metric by
metric, and the default set left as it was when none is asked for."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
import scipy.linalg
from test_reference import assert_agree, run_both

from hyperjax.core.ilf import make_gains
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import metrics as mt
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig
from hyperjax.errors import InvalidParameterError
from hyperjax.studies.stats import metric_columns as table_metric_columns

OPTIONAL = mt.OPTIONAL_METRIC_NAMES
# today's CSV metric columns for eps = (1e-2, 1e-4, 1e-6), state feedback (results/*.csv)
DEFAULT_COLUMNS = [
    "final_norm",
    "tail_max_norm",
    "tail_rms_norm",
    "first_hit_time_0.01",
    "first_hit_time_0.0001",
    "first_hit_time_1e-06",
    "integral_norm2",
    "max_abs_u",
    "total_variation_u",
    "final_log_v",
    "min_log_v",
    "diverged",
    "divergence_time",
    "soft_tail_max_norm",
    "time_above_eps_0.01",
    "time_above_eps_0.0001",
    "time_above_eps_1e-06",
    "floor_time",
    "floor_gain",
    "floor_fraction",
]
EPS = (1e-2, 1e-4, 1e-6)


@pytest.fixture(scope="module")
def gains():
    return make_gains(PAPER_P, PAPER_K, 0.5)


def test_chattering_index_of_a_sampled_sinusoid_is_4_a_f():
    """u_k = a sin(2 pi f t_k) over whole periods, sampled at its extremes: the total variation
    is 4 a per period, so the index (variation per second) is 4 a f; the steps before the tail
    window do not count, and tail max |u| is a."""
    a, f, dt, steps, tail = 0.7, 2.0, 0.005, 700, 400  # the tail: 2 s, 4 periods
    t = dt * np.arange(steps)
    u = a * np.sin(2 * np.pi * f * t)
    u[: steps - tail - 1] = 50.0 * np.cos(t[: steps - tail - 1])  # large, outside the window
    specs = mt.specs_for(False, ("chattering_index", "tail_max_abs_u"))
    zero = jnp.zeros(())
    m0 = mt.initial(mt.InitView(jnp.ones(()), jnp.asarray(EPS), zero, jnp.ones(3)), specs)

    def step(m, k):
        view = mt.StepView(
            k=k,
            t_next=(k + 1) * dt,
            dt=dt,
            live=jnp.ones((), bool),
            newly=jnp.zeros((), bool),
            diverged=jnp.zeros((), bool),
            in_tail=k >= steps - tail,
            norm_prev=jnp.ones(()),
            norm_next=jnp.ones(()),
            u=jnp.asarray(u)[k],
            u_prev=jnp.asarray(u)[jnp.maximum(k - 1, 0)],
            is_sample=jnp.ones((), bool),
            log_v=zero,
            eps=jnp.asarray(EPS),
            at_floor=jnp.zeros((), bool),
            log_gain=zero,
            x_next=jnp.ones(3),
        )
        return mt.update(m, view), None

    m, _ = jax.lax.scan(step, m0, jnp.arange(steps))
    m = mt.finalize(m, mt.FinalView(tail, steps, dt))
    # the first tail step's jump comes from u_{k-1} = a sin(...) too: the window is whole periods
    assert float(m.chattering_index) == pytest.approx(4 * a * f, rel=1e-12)
    assert float(m.tail_max_abs_u) == pytest.approx(a, rel=1e-12)


def test_linear_loop_tail_metrics_equal_the_matrix_exponential(gains):
    """The linear law u = K x on the chain, exact integrator: x_k = expm(A_cl k dt) x0, so the
    tail amplitude per component, the tail max |u| and the chattering index are closed forms."""
    dt, steps, tail = 0.01, 300, 80
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        integrator="exact",
        dt=dt,
        steps=steps,
        tail_steps=tail,
        metrics=OPTIONAL,
    )
    x0 = np.array([0.5, -0.2, 0.1])
    sc, _ = grid(x0=[x0.tolist()], gains=gains)
    m = jax.tree_util.tree_map(lambda a: np.asarray(a)[0], simulate(cfg, sc)[0])
    K = np.asarray(PAPER_K, dtype=float).reshape(-1)
    A = np.diag([1.0, 1.0], 1)
    phi = scipy.linalg.expm((A + np.outer([0, 0, 1.0], K)) * dt)
    xs = [x0]
    for _ in range(steps):
        xs.append(phi @ xs[-1])
    xs = np.array(xs)
    u = xs[:-1] @ K  # u_k from x_k, applied over step k
    start = steps - tail
    np.testing.assert_allclose(m.tail_amplitude, np.abs(xs[start + 1 :]).max(0), rtol=1e-12)
    assert float(m.tail_max_abs_u) == pytest.approx(np.abs(u[start:]).max(), rel=1e-12)
    tv = np.abs(np.diff(u[start - 1 :])).sum()
    assert float(m.chattering_index) == pytest.approx(tv / (tail * dt), rel=1e-10)
    assert math.isinf(float(m.zero_time))  # an exponential decay never reaches 1e-30 here


def test_zero_time_marks_the_collapse_to_exact_zero(gains):
    """FT with exact V, V sampled only, the exact frozen loop: the state collapses to exact 0
    (XLA flushes the subnormal tail) at a step the trace shows, and stays there; from x0 = 0
    the time is 0 (measured: 5.595 s from (0.5, 0, 0) at mu = 0.5)."""
    steps = 6000
    cfg = RolloutConfig(
        n=3,
        controller="finite_time",
        integrator="exact",
        dt=1e-3,
        steps=steps,
        trace_every=1,
        metrics=("zero_time",),
    )
    sc, _ = grid(x0=[[0.5, 0.0, 0.0], [0.0, 0.0, 0.0]], gains=gains)
    m, tr = simulate(cfg, sc)
    norms = np.linalg.norm(np.asarray(tr.x[0]), axis=1)
    hit = np.flatnonzero(norms <= mt.ZERO_THRESHOLD)
    assert hit.size, "the run must reach numerical zero for the test to mean anything"
    assert float(m.zero_time[0]) == pytest.approx(float(tr.t[0, hit[0]]), abs=1e-12)
    assert np.all(np.asarray(tr.x[0, hit[0] :]) == 0.0)  # exact zero, not merely tiny
    assert float(m.zero_time[0]) == pytest.approx(5.595, abs=1e-9)
    assert float(m.zero_time[1]) == 0.0


@pytest.mark.parametrize(
    ("controller", "sampling", "noise_power"),
    [
        ("finite_time", "zoh", 1e-8),
        ("hyperexponential", "semi_implicit", 0.0),
        ("finite_time", "implicit", 1e-8),
        ("finite_time", "lyapunov", 0.0),
    ],
)
def test_numpy_reference_agrees_on_the_optional_metrics(gains, controller, sampling, noise_power):
    """Every metric, optional ones included, within the reference's tolerance (test_reference);
    the lyapunov case reaches numerical zero within its tail (zero_time finite in both)."""
    kwargs = dict(
        n=3,
        controller=controller,
        sampling=sampling,
        integrator="exact",
        dt=1e-3,
        steps=300 if sampling != "lyapunov" else 6000,
        tail_steps=100 if sampling != "lyapunov" else 1000,
        noise=noise_power > 0,
        metrics=OPTIONAL,
    )
    axes = {"sample_steps": 10} if sampling != "lyapunov" else {}
    if noise_power:
        axes["noise_power"] = noise_power
    results = run_both(kwargs, gains, x0=[[0.5, 0.0, 0.0]], **axes)
    for jm, _, ref in results:
        assert set(OPTIONAL) <= set(jm) <= set(ref)
        assert jm["chattering_index"] > 0 and np.all(jm["tail_amplitude"] > 0)
        if sampling == "lyapunov":
            assert math.isfinite(float(jm["zero_time"]))
    # ln V of the last steps before the collapse (ln V ~ -40) agrees to 2e-11 relative there
    assert_agree(results, paper=False, log_v_rtol=1e-12 if sampling != "lyapunov" else 1e-10)


def test_default_set_unchanged_when_none_is_asked_for(gains):
    """No optional metric in the carry nor in the columns; asking for them changes no default
    metric's value (bit for bit)."""
    assert mt.metric_columns(EPS) == DEFAULT_COLUMNS
    assert mt.metric_columns(EPS, 3, observes=False) == DEFAULT_COLUMNS
    header = pd.read_csv("results/default/results.csv", nrows=0)
    assert table_metric_columns(header) == DEFAULT_COLUMNS
    assert mt.metric_columns(EPS, 3, optional=OPTIONAL, observes=False) == [
        *DEFAULT_COLUMNS,
        "chattering_index",
        "tail_amplitude_x1",
        "tail_amplitude_x2",
        "tail_amplitude_x3",
        "tail_max_abs_u",
        "zero_time",
    ]
    base = dict(n=3, controller="finite_time", sampling="zoh", integrator="exact", steps=400)
    sc, _ = grid(x0=[[0.5, 0.0, 0.0]], gains=gains, sample_steps=[10])
    plain, _ = simulate(RolloutConfig(**base), sc)
    every, _ = simulate(RolloutConfig(**base, metrics=OPTIONAL[::-1]), sc)
    assert type(plain) is mt.Metrics and plain._fields == mt.METRIC_NAMES
    assert every._fields == (*mt.METRIC_NAMES, *OPTIONAL)  # registry order, whatever was asked
    for name in mt.METRIC_NAMES:
        np.testing.assert_array_equal(getattr(every, name), getattr(plain, name), err_msg=name)
    frame = mt.metrics_frame(every, EPS)
    assert list(frame.columns) == mt.metric_columns(EPS, 3, optional=OPTIONAL, observes=False)


def test_unknown_optional_metrics_are_refused_with_the_valid_names():
    with pytest.raises(InvalidParameterError, match="chattering_index, tail_amplitude"):
        RolloutConfig(metrics=("chatter",))
    with pytest.raises(InvalidParameterError, match="string"):
        RolloutConfig(metrics="zero_time")
    with pytest.raises(InvalidParameterError, match="unknown optional metrics \\['final_norm'\\]"):
        mt.specs_for(False, ("final_norm",))
