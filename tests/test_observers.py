"""Observers (hyperjax.design.observers, hyperjax.engine.estimators): designs, the error
dynamics' homogeneity, the discrete updates against exact / high-accuracy solutions, the numpy
reference metric by metric, and the YAML observer axis."""

from dataclasses import replace
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from hyperjax.analysis.reference import reference_rollout
from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import LinearPlant, chain, chain_matrices
from hyperjax.design.observers import design_observer, error_matrix
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import channels as ch
from hyperjax.engine.batch import simulate
from hyperjax.engine.estimators import Observer
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.errors import InvalidParameterError

A3, B3 = chain_matrices(3)
C1 = np.array([[1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def designs():
    return {
        "luenberger": design_observer(A3, C1, "luenberger", rate=3.0),
        "homogeneous": design_observer(A3, C1, "homogeneous", nu=-0.2, rate=3.0),
        "fixed_time": design_observer(A3, C1, "fixed_time", nu=-0.2, nu_far=0.2, rate=3.0),
        "hyperexponential": design_observer(A3, C1, "hyperexponential", nu=-0.2, rate=3.0),
    }


def _field(design, A, C):
    """The error vector field eps' = A eps + S(C eps) C eps (numpy)."""

    def f(eps):
        e = C @ eps
        norm = float(np.linalg.norm(e))
        if norm == 0.0:
            return A @ eps
        return A @ eps + design.gain(norm) @ e

    return f


def test_luenberger_design_places_the_error_eigenvalues_left_of_minus_rate(designs):
    d = designs["luenberger"]
    eig = np.linalg.eigvals(error_matrix(d, A3, C1))
    assert np.max(eig.real) <= -3.0 * (1 - 1e-6)
    assert d.lmi_max_eig <= 1e-6


@pytest.mark.parametrize("kind", ["homogeneous", "fixed_time"])
def test_homogeneous_generator_identities(designs, kind):
    d = designs[kind]
    Gd = d.generator()
    A0 = A3 + d.L0 @ C1
    np.testing.assert_allclose(A0 @ Gd - Gd @ A0, d.nu * A0, atol=1e-12)
    np.testing.assert_allclose(C1 @ Gd, C1, atol=1e-12)
    # chain observed from x1: Gd = diag(1 + (i - 1) nu)
    np.testing.assert_allclose(np.diag(Gd), 1 + np.arange(3) * d.nu, atol=1e-12)


@pytest.mark.parametrize("kind", ["homogeneous", "fixed_time"])
def test_error_field_is_homogeneous_of_degree_nu(designs, kind, rng):
    """f(d(s) eps) = e^(nu s) d(s) f(eps): the identity every finite-time claim rests on
    (for the fixed-time observer on each side of |e| = 1 with its own degree)."""
    d = designs[kind]
    f = _field(d, A3, C1)
    for nu, scale in [(d.nu, 0.3)] + ([(d.nu_far, 5.0)] if d.nu_far else []):
        Gd = d.generator(nu)
        for _ in range(5):
            eps = rng.normal(size=3)
            eps *= scale / abs(eps[0])  # |C eps| = scale
            s = rng.uniform(-1.0, 1.0) * 0.5
            s = s if (scale * np.exp(s) <= 1) == (scale <= 1) else -s
            dil = scipy.linalg.expm(s * Gd)
            np.testing.assert_allclose(
                f(dil @ eps), np.exp(nu * s) * dil @ f(eps), rtol=1e-11, atol=1e-12
            )


def test_dual_design_is_the_transposed_controller_gain(designs):
    """Duality: L0 + L transposed is a stabilising gain of the dual pair (A', C') with the
    same decay, and the linear observer is the dual closed loop transposed."""
    d = designs["luenberger"]
    dual = A3.T + C1.T @ d.linear_gain().T
    np.testing.assert_allclose(
        np.sort_complex(np.linalg.eigvals(dual)),
        np.sort_complex(np.linalg.eigvals(error_matrix(d, A3, C1))),
        atol=1e-10,
    )


def test_design_refusals():
    with pytest.raises(InvalidParameterError, match="not observable"):
        design_observer(A3, np.array([[0.0, 0.0, 1.0]]), "luenberger")
    with pytest.raises(InvalidParameterError, match="degree nu in"):
        design_observer(A3, C1, "homogeneous", nu=-0.6)
    with pytest.raises(InvalidParameterError, match="nu_far"):
        design_observer(A3, C1, "fixed_time", nu=-0.2)
    with pytest.raises(InvalidParameterError, match="exact update"):
        Observer(design_observer(A3, C1, "homogeneous", nu=-0.2), "exact")


def _observer_run(obs: Observer, z0, x_of_t, steps: int, dt: float):
    """Run obs.advance alone with u = 0 on the free chain x(t): z after each step [steps, n]."""
    plant = chain(3).with_output(C1)
    cfg = RolloutConfig(n=3, dt=dt, steps=steps, tail_steps=1, plant=plant, estimator=obs)
    ctx = ch.Context(dt, 3, (), jnp.float64, cfg)
    ts = np.arange(steps) * dt
    ys = np.stack([C1 @ x_of_t(t) for t in ts])
    return np.asarray(_advance_all(obs, ctx, jnp.asarray(z0), jnp.asarray(ys)))


@partial(jax.jit, static_argnums=(0, 1))
def _advance_all(obs, ctx, z0, ys):
    """z after each obs.advance over the measurements ys [steps, p]; compiled once per (obs,
    ctx, shape), so runs of equal length share one program (a jit made per call compiles each)."""

    def body(z, y):
        z = obs.advance(z, y, jnp.zeros(()), None, ctx, 0)
        return z, z

    return jax.lax.scan(body, z0, ys)[1]


def _free_chain(x0):
    """x(t) = e^(A3 t) x0 of the free 3-chain, in closed form: A3^3 = 0, so the exponential is
    I + A3 t + A3^2 t^2 / 2 exactly (scipy's expm took about 9 ms a call on the loaded 2 cores,
    and the tests call it once per step: 24,000 times in the collapse test)."""
    x0 = np.asarray(x0, dtype=np.float64)
    a2 = A3 @ A3
    return lambda t: x0 + t * (A3 @ x0) + 0.5 * t * t * (a2 @ x0)


def test_exact_linear_update_is_the_closed_form_error(designs):
    """With u = 0 and the plant at rest (x = (1, 0, 0): y constant, so holding it over a step
    is exact) the linear error is eps(t) = e^((A + L C) t) eps0 to 1e-12 at every step."""
    d = designs["luenberger"]
    x0, z0 = np.array([1.0, 0.0, 0.0]), np.zeros(3)
    dt, steps = 0.01, 200
    z = _observer_run(Observer(d, "exact"), z0, _free_chain(x0), steps, dt)
    M = error_matrix(d, A3, C1)
    for k in (0, 49, 199):
        t = (k + 1) * dt
        eps = z[k] - _free_chain(x0)(t)
        np.testing.assert_allclose(eps, scipy.linalg.expm(M * t) @ (z0 - x0), atol=1e-12)


def _accurate_error(design, eps0, t_end):
    """eps(t_end) of the continuous error dynamics (Radau, rtol 1e-12)."""
    sol = scipy.integrate.solve_ivp(
        lambda t, e: _field(design, A3, C1)(e),
        (0.0, t_end),
        eps0,
        method="Radau",
        rtol=1e-12,
        atol=1e-14,
    )
    return sol.y[:, -1]


@pytest.mark.parametrize("update", ["explicit", "implicit"])
def test_sampled_homogeneous_observer_converges_at_first_order(designs, update):
    """Explicit and implicit updates against the continuous error at t = 0.2 s (before the
    error reaches its finite-time collapse): the error ratio per halving of h is about 2."""
    d = designs["homogeneous"]
    x0, z0 = np.array([1.0, -0.5, 0.25]), np.zeros(3)
    exact = _accurate_error(d, z0 - x0, 0.2)
    errors = []
    for dt in (1e-3, 5e-4, 2.5e-4):
        steps = int(round(0.2 / dt))
        z = _observer_run(Observer(d, update), z0, _free_chain(x0), steps, dt)
        eps = z[-1] - _free_chain(x0)(0.2)
        errors.append(np.linalg.norm(eps - exact))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(1.75 < r < 2.25 for r in ratios), (errors, ratios)


def test_implicit_homogeneous_observer_error_collapses(designs):
    """The implicit update collapses |eps| from 1 to a residual below 1e-5 and stays there
    (measured at h = 1 ms: 3e-9 from x0 = (1, 0, 0), chattering between 5e-11 and 1.5e-6 from
    (2, 0, 0), where the continuous observer reaches 0: the scheme freezes S at the current
    error); the time to |eps| < 1e-4 of the dilated start d(s) eps0 scales as e^(-nu s)
    within 5 % (the homogeneity of the continuous error). The plant rests at x0 = (c, 0, 0)
    (u = 0), so y is constant and the discrete error map is the observer's alone (a moving
    plant adds the held measurement's O(h) error)."""
    d = designs["homogeneous"]
    dt, steps = 1e-3, 6000
    x0 = np.array([1.0, 0.0, 0.0])

    def settle(x_start):
        z = _observer_run(Observer(d, "implicit"), np.zeros(3), _free_chain(x_start), steps, dt)
        ts = (np.arange(steps) + 1) * dt
        err = np.array([np.linalg.norm(z[k] - _free_chain(x_start)(ts[k])) for k in range(steps)])
        t_settle = ts[np.argmax(err < 1e-4)]
        assert err[0] > 0.5 and np.all(err[ts > t_settle + 1.0] < 1e-5)
        return t_settle

    s = np.log(2.0)
    t0 = settle(x0)
    t1 = settle(scipy.linalg.expm(s * d.generator()) @ x0)
    # homogeneity predicts t1 = e^(-nu s) t0 for the continuous error; the discrete update's
    # collapse is within a few steps of it
    assert abs(t1 - np.exp(-d.nu * s) * t0) < 0.05 * t1, (t0, t1)


def test_hyperexponential_observer_is_homogeneous_inside_and_linear_outside(designs):
    """Theorem 5 dualised: one LMI (degree nu), so the same L0, L as the homogeneous design;
    S(e) is the homogeneous gain for |e| < 1 and L0 + L (its value at |e| = 1) beyond; the
    linear branch's error matrix is Hurwitz with the design's margin."""
    he, hom = designs["hyperexponential"], designs["homogeneous"]
    assert (he.nu, he.nu_far) == (-0.2, 0.0)
    np.testing.assert_array_equal(he.L, hom.L)
    np.testing.assert_array_equal(he.L0, hom.L0)
    for e in (1e-9, 1e-3, 0.5, 1.0):
        np.testing.assert_array_equal(he.gain(e), hom.gain(e))
    for e in (1.0 + 1e-12, 2.0, 1e6):
        np.testing.assert_array_equal(he.gain(e), he.linear_gain())
        if e >= 2.0:  # the homogeneous gain goes on falling with |e|
            assert not np.allclose(hom.gain(e), he.linear_gain(), rtol=0.05)
    assert np.max(np.linalg.eigvals(error_matrix(he, A3, C1)).real) < -1.0
    with pytest.raises(InvalidParameterError, match="drop nu_far"):
        design_observer(A3, C1, "hyperexponential", nu=-0.2, nu_far=0.2)
    with pytest.raises(InvalidParameterError, match="nu = -mu"):
        design_observer(A3, C1, "hyperexponential", nu=0.1)


def test_hyperexponential_observer_error_collapses_from_both_branches(designs):
    """Implicit update, plant at rest (as above): from |e| = 3 (the linear branch first) and
    from |e| = 0.3 and 0.6 (the homogeneous branch), |eps| falls below 1e-4 and stays below
    1e-5; the two inner starts are d(ln 2) of one another and their settling times scale as
    e^(-nu s) within 5 %, as the homogeneous branch predicts."""
    d = designs["hyperexponential"]
    dt, steps = 1e-3, 8000

    def settle(x_start):
        z = _observer_run(Observer(d, "implicit"), np.zeros(3), _free_chain(x_start), steps, dt)
        ts = (np.arange(steps) + 1) * dt
        err = np.array([np.linalg.norm(z[k] - _free_chain(x_start)(ts[k])) for k in range(steps)])
        t_settle = ts[np.argmax(err < 1e-4)]
        assert np.any(err < 1e-4) and np.all(err[ts > t_settle + 1.0] < 1e-5), x_start
        return t_settle

    settle(np.array([3.0, 0.0, 0.0]))
    s = np.log(2.0)
    x_in = np.array([0.3, 0.0, 0.0])
    t0 = settle(x_in)
    t1 = settle(scipy.linalg.expm(s * d.generator()) @ x_in)
    assert abs(t1 - np.exp(-d.nu * s) * t0) < 0.05 * t1, (t0, t1)


@pytest.fixture(scope="module")
def loop_gains():
    return make_gains(PAPER_P, PAPER_K, 0.5, 0.5)


@pytest.mark.parametrize(
    "kind,update",
    [
        ("luenberger", "exact"),
        ("homogeneous", "explicit"),
        ("fixed_time", "implicit"),
        ("hyperexponential", "implicit"),
    ],
)
def test_observer_in_the_loop_matches_the_numpy_reference(designs, loop_gains, kind, update):
    cfg = RolloutConfig(
        n=3,
        controller="hyperexponential",
        steps=800,
        dt=1e-3,
        tail_steps=200,
        plant=chain(3).with_output(C1),
        estimator=Observer(designs[kind], update),
        sampling="zoh",
        integrator="exact",
    )
    x0 = [1.0, 0.0, 0.0]
    sc = make_scenario(x0, loop_gains, estimate_fraction=0.5)
    m, _ = simulate(cfg, jax.tree_util.tree_map(lambda a: a[None], sc))
    ref = reference_rollout(cfg, x0, loop_gains, estimate_fraction=0.5)
    for key in (
        "final_norm",
        "tail_max_norm",
        "integral_norm2",
        "max_abs_u",
        "estimation_tail_max",
        "estimation_tail_rms",
    ):
        np.testing.assert_allclose(np.asarray(getattr(m, key))[0], ref[key], rtol=1e-8, err_msg=key)
    assert np.all(np.asarray(m.estimation_tail_max)[0] > 0)


def test_full_state_fast_observer_recovers_state_feedback(loop_gains):
    """C = I with a fast linear observer (rate 200 /s, the estimate exact at t = 0): the loop's
    metrics within 1e-3 relative of state feedback's (the observer lags by about 1 / rate of
    the step's input change; measured 2e-4)."""
    eye = np.eye(3)
    obs = Observer(design_observer(A3, eye, "luenberger", rate=200.0), "exact")
    base = RolloutConfig(
        n=3, controller="hyperexponential", steps=3000, dt=1e-3, sampling="zoh", integrator="exact"
    )
    observed = replace(base, plant=chain(3).with_output(eye), estimator=obs)
    sc = jax.tree_util.tree_map(
        lambda a: a[None], make_scenario([1.0, 0, 0], loop_gains, estimate_fraction=1.0)
    )
    m_state, _ = simulate(base, sc)
    m_obs, _ = simulate(observed, sc)
    for key in ("final_norm", "integral_norm2", "max_abs_u"):
        np.testing.assert_allclose(
            np.asarray(getattr(m_obs, key)), np.asarray(getattr(m_state, key)), rtol=1e-3
        )
    assert not hasattr(m_state, "estimation_tail_max")


def test_state_feedback_refuses_a_partial_output():
    with pytest.raises(InvalidParameterError, match="use an observer"):
        RolloutConfig(n=3, plant=chain(3).with_output(C1))
    d = design_observer(A3, C1, "luenberger")
    with pytest.raises(InvalidParameterError, match="designed for n = 3, p = 1"):
        RolloutConfig(n=3, plant=chain(3).with_output(np.eye(3)), estimator=Observer(d))


def test_plant_output_matrix_validation():
    p = LinearPlant.of(A3, B3, [1.0, 0.0, 0.0])
    assert p.p == 1 and not p.measures_state and p.is_chain
    assert chain(3).measures_state and chain(3).p == 3
    with pytest.raises(InvalidParameterError, match="C must have shape"):
        LinearPlant.of(A3, B3, np.ones((1, 2)))


OBSERVER_SWEEP = """
name: observed
plant: {n: 3, C: [[1, 0, 0]]}
design: {preset: paper, mu: 0.5}
controllers: [hyperexponential]
observers:
  - {kind: state}
  - {kind: luenberger, rate: 3, update: exact}
  - {kind: homogeneous, nu: -0.2, rate: 3, update: implicit}
simulation: {dt: 0.001, horizon: 0.2, sampling: [zoh]}
grid: {estimate_fraction: [0, 0.5]}
metrics: {tail_window: 0.1}
"""


def test_yaml_takes_the_hyperexponential_observer(tmp_path):
    from hyperjax.studies.config import load_config

    path = tmp_path / "observed.yaml"
    path.write_text(OBSERVER_SWEEP.replace("kind: homogeneous", "kind: hyperexponential"))
    obs = load_config(path).observers[2]
    assert obs.label == "hyperexponential nu=-0.2 implicit"
    est = obs.estimator(load_config(path).plant_for(obs))
    assert (est.design.kind, est.design.nu_far) == ("hyperexponential", 0.0)


def test_yaml_observer_axis_plans_one_program_per_level(tmp_path):
    from hyperjax.studies.config import load_config, planned_size
    from hyperjax.studies.plan import plan

    path = tmp_path / "observed.yaml"
    path.write_text(OBSERVER_SWEEP)
    cfg = load_config(path)
    p = plan(cfg)
    assert [c.observer for c in p.combos] == [
        "state",
        "luenberger exact",
        "homogeneous nu=-0.2 implicit",
    ]
    assert p.combos[0].rollout.plant.measures_state  # state feedback ignores plant.C
    assert p.combos[2].rollout.plant.p == 1
    assert planned_size(cfg)[0] == sum(len(t) for t in p.tables) == 6
    assert all("observer" in t.columns for t in p.tables)


@pytest.mark.parametrize(
    "edit,message",
    [
        (("plant: {n: 3, C: [[1, 0, 0]]}", "plant: {n: 3}"), "give plant.C"),
        (("nu: -0.2, rate: 3", "rate: 3"), "needs its degree nu"),
        (("nu: -0.2, rate: 3", "nu: -0.9, rate: 3"), "degree nu in"),
        (("C: [[1, 0, 0]]", "C: [[0, 0, 1]]"), "not observable"),
        (("update: exact", "update: sideways"), "observers"),
        (("kind: homogeneous, nu: -0.2", "kind: hyperexponential"), "needs its degree nu"),
        (
            ("kind: homogeneous, nu: -0.2", "kind: hyperexponential, nu: -0.2, nu_far: 0.1"),
            "drop nu_far",
        ),
    ],
)
def test_yaml_observer_errors_name_the_key(tmp_path, edit, message):
    from hyperjax.errors import ConfigError
    from hyperjax.studies.config import load_config

    path = tmp_path / "observed.yaml"
    path.write_text(OBSERVER_SWEEP.replace(*edit))
    with pytest.raises(ConfigError, match=message):
        load_config(path)


def test_report_intervals_do_not_move_when_an_observer_level_is_added():
    """The bootstrap stream of each row of the estimate table is its own (seeded by the row's
    key): dropping the hyperexponential observer's rows from the committed results leaves every
    other row of the table as it was (a shared stream shifted them)."""
    from pathlib import Path

    import pandas as pd

    from hyperjax.studies.config import load_config
    from hyperjax.studies.report import _output_feedback_section

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "configs" / "output_feedback.yaml")
    results = pd.read_csv(root / "results" / "output_feedback" / "results.csv")
    he = "hyperexponential nu=-0.2 implicit"
    assert (results["observer"] == he).any()
    full = "\n".join(_output_feedback_section(results, cfg)).splitlines()
    fewer = "\n".join(_output_feedback_section(results[results["observer"] != he], cfg))
    fewer = fewer.splitlines()
    rows_full = [r for r in full if r.startswith("| ") and " | x" in r and he not in r]
    assert any(he in r for r in full)
    rows_fewer = [r for r in fewer if r.startswith("| ") and " | x" in r]
    assert len(rows_full) == len(rows_fewer) > 20
    assert rows_full == rows_fewer


def test_a_linear_observer_matches_the_exponent_both_regimes_predict():
    """A Luenberger observer (nu = 0) has one predicted noise exponent, 1, in both regimes:
    its rows say it matches 1, not that the verdict is indeterminate between two (equal)
    predictions. The committed output-feedback results: slopes 1.00 +- 0.06 for every
    controller and component."""
    from pathlib import Path

    import pandas as pd

    from hyperjax.studies.config import load_config
    from hyperjax.studies.report import _output_feedback_section

    root = Path(__file__).resolve().parents[1]
    cfg = load_config(root / "configs" / "output_feedback.yaml")
    results = pd.read_csv(root / "results" / "output_feedback" / "results.csv")
    text = "\n".join(_output_feedback_section(results, cfg)).splitlines()
    rows = [r for r in text if "| luenberger exact | x" in r]
    assert len(rows) == 9  # 3 controllers x 3 components
    for row in rows:
        assert row.endswith("| matches 1 (both regimes predict it) |"), row


def test_divergence_table_tells_the_estimators_apart():
    """The committed output-feedback servo study diverges under several estimators at the same
    grid point: the divergence table names the estimator, so no two of its rows read alike."""
    from pathlib import Path

    import pandas as pd

    from hyperjax.studies.report import _divergence_section

    root = Path(__file__).resolve().parents[1]
    summary = pd.read_csv(root / "results" / "output_feedback_servo" / "summary.csv")
    lines = _divergence_section(summary)
    table = [r for r in lines[4].splitlines() if r.startswith("| ")]
    assert "| estimator |" in table[0]
    body = table[1:]  # the separator row starts "|---"
    assert len(body) == 20 and len(set(body)) == len(body)
