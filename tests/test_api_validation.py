"""The Python API refuses what the command line would refuse, before any work is done.

``hyperjax.engine.batch.simulate`` validates its batch (``_validate``) before compiling: every row
below must raise InvalidParameterError whose message names the field, and the compiled
program must never be called.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.plant import LinearPlant
from hyperjax.core.solvers import PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import batch
from hyperjax.engine.batch import simulate
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.errors import InvalidParameterError

X0 = np.array([0.5, -0.2, 0.1])
CFG = RolloutConfig(controller="hyperexponential", solver=PaperSolver(), steps=8, tail_steps=2)
F = jnp.result_type(float)


def stack(scenarios):
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *scenarios)


def raw_gains(P=PAPER_P, K=PAPER_K, mu=0.5, nu=0.5, gain_scale=1.0):
    """Gains built without make_gains' reshaping (so that any K shape reaches simulate)."""
    return Gains(
        P=jnp.asarray(P, F),
        K=jnp.asarray(K, F),
        mu=jnp.asarray(mu, F),
        nu=jnp.asarray(nu, F),
        gain_scale=jnp.asarray(gain_scale, F),
    )


def batch_of(gains=None, *, x0=X0, rows=2, **params):
    gains = make_gains(PAPER_P, PAPER_K, 0.5, 0.5) if gains is None else gains
    return stack([make_scenario(x0, gains, **params)] * rows)


NON_SYMMETRIC = np.array(PAPER_P, dtype=float)
NON_SYMMETRIC[0, 2] += 1e-3
INDEFINITE = np.diag([1.0, -0.5, 2.0])

# (id, scenario factory, message substrings)
BAD_ROWS = [
    ("P_nan", lambda: batch_of(make_gains(np.full((3, 3), np.nan), PAPER_K, 0.5)),
     ["gains.P", "finite"]),
    ("P_inf_entry", lambda: batch_of(make_gains(PAPER_P * np.array([1, 1, np.inf]), PAPER_K, 0.5)),
     ["gains.P", "finite"]),
    ("P_non_symmetric", lambda: batch_of(make_gains(NON_SYMMETRIC, PAPER_K, 0.5)),
     ["gains.P", "symmetric"]),
    ("P_indefinite", lambda: batch_of(make_gains(INDEFINITE, PAPER_K, 0.5)),
     ["gains.P", "positive definite", "-0.5"]),
    ("P_zero", lambda: batch_of(make_gains(np.zeros((3, 3)), PAPER_K, 0.5)),
     ["gains.P", "positive definite"]),
    ("P_wrong_shape", lambda: batch_of(make_gains(np.eye(2), PAPER_K, 0.5)),
     ["gains.P", "[3, 3]", "[2, 2]"]),
    ("K_wrong_length", lambda: batch_of(make_gains(PAPER_P, PAPER_K[:2], 0.5)),
     ["gains.K", "[3]", "[2]"]),
    ("K_too_long", lambda: batch_of(make_gains(PAPER_P, np.append(PAPER_K, 1.0), 0.5)),
     ["gains.K", "[4]"]),
    ("K_two_rows_one_input", lambda: batch_of(raw_gains(K=np.stack([PAPER_K, PAPER_K]))),
     ["gains.K", "m = 1", "[2, 3]"]),
    ("K_nan", lambda: batch_of(make_gains(PAPER_P, PAPER_K * np.array([np.nan, 1, 1]), 0.5)),
     ["gains.K", "finite"]),
    ("mu_zero", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.0)), ["gains.mu", "(0, 1]"]),
    ("mu_negative", lambda: batch_of(make_gains(PAPER_P, PAPER_K, -0.2)),
     ["gains.mu", "(0, 1]", "-0.2"]),
    ("mu_above_one", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 1.5)),
     ["gains.mu", "(0, 1]", "1.5"]),
    ("mu_nan", lambda: batch_of(make_gains(PAPER_P, PAPER_K, np.nan)), ["gains.mu", "finite"]),
    ("nu_zero", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.5, 0.0)), ["gains.nu", "> 0"]),
    ("nu_nan", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.5, np.nan)),
     ["gains.nu", "finite"]),
    ("gain_scale_zero", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.5, 0.5, 0.0)),
     ["gains.gain_scale", "> 0"]),
    ("gain_scale_negative", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.5, 0.5, -1.0)),
     ["gains.gain_scale", "> 0", "-1.0"]),
    ("gain_scale_inf", lambda: batch_of(make_gains(PAPER_P, PAPER_K, 0.5, 0.5, np.inf)),
     ["gains.gain_scale", "finite"]),
    ("x0_nan", lambda: batch_of(x0=[np.nan, 0.0, 0.0]), ["x0", "finite"]),
    ("x0_inf", lambda: batch_of(x0=[0.0, np.inf, 0.0]), ["x0", "finite"]),
    ("v_min_zero", lambda: batch_of(v_min=0.0), ["v_min", "> 0 and < 1"]),
    ("v_min_negative", lambda: batch_of(v_min=-1e-6), ["v_min", "> 0 and < 1"]),
    ("v_min_nan", lambda: batch_of(v_min=np.nan), ["v_min", "finite"]),
    ("v_min_above_one", lambda: batch_of(v_min=1.5), ["v_min", "1.5", "< 1"]),
]  # fmt: skip


@pytest.fixture
def no_compilation(monkeypatch):
    """Fail the test if simulate gets as far as the compiled program."""

    def refuse(*_, **__):
        raise AssertionError("simulate reached the compiled program: validation came too late")

    monkeypatch.setattr(batch, "_run_chunk", refuse)


SHAPE_ROWS = {"P_wrong_shape", "K_wrong_length", "K_too_long", "K_two_rows_one_input"}


@pytest.mark.parametrize("row", BAD_ROWS, ids=[r[0] for r in BAD_ROWS])
def test_bad_batch_is_refused_before_any_work(row, no_compilation):
    name, make, needles = row
    scenarios = make()
    with pytest.raises(InvalidParameterError) as info:
        simulate(CFG, scenarios)
    msg = str(info.value)
    for needle in needles:
        assert needle in msg, f"{needle!r} missing from: {msg}"
    if name not in SHAPE_ROWS:  # value errors name the first offending trajectory
        assert "trajectory 0" in msg, msg


def test_valid_batch_still_runs():
    metrics, trace = simulate(CFG, batch_of(rows=2))
    assert trace is None
    assert metrics.final_norm.shape == (2,)
    assert np.all(np.isfinite(metrics.final_norm)) and not np.any(metrics.diverged)


def test_validation_names_the_first_offending_trajectory(no_compilation):
    good = make_gains(PAPER_P, PAPER_K, 0.5, 0.5)
    rows = [make_scenario(X0, good)] * 5
    rows[3] = make_scenario(X0, make_gains(PAPER_P, PAPER_K, 1.5, 0.5))
    rows[4] = make_scenario(X0, make_gains(PAPER_P, PAPER_K, -1.0, 0.5))
    with pytest.raises(InvalidParameterError, match=r"trajectory 3 has mu = 1\.5 \(2 of 5"):
        simulate(CFG, stack(rows))


def test_positive_definiteness_is_checked_per_distinct_P(no_compilation):
    """Many rows, a few distinct designs: the first row with the indefinite P is named."""
    good = make_scenario(X0, make_gains(PAPER_P, PAPER_K, 0.5, 0.5))
    other = make_scenario(X0, make_gains(2.0 * PAPER_P, PAPER_K, 0.5, 0.5))
    bad = make_scenario(X0, make_gains(INDEFINITE, PAPER_K, 0.5, 0.5))
    index = np.array([0, 1] * 300 + [2] + [0, 2] * 50)  # 701 rows, 3 distinct P
    rows = jax.tree_util.tree_map(lambda a: a[index], stack([good, other, bad]))
    with pytest.raises(InvalidParameterError, match="trajectory 600 has P"):
        simulate(CFG, rows)


def test_nearly_symmetric_P_is_accepted(no_compilation):
    """Round-off asymmetry (below 1e-9 relative) is not an error; validation passes."""
    P = np.array(PAPER_P, dtype=float)
    P[0, 1] *= 1.0 + 1e-12
    with pytest.raises(AssertionError, match="compiled program"):  # got past validation
        simulate(CFG, batch_of(make_gains(P, PAPER_K, 0.5)))


def test_two_input_plant_needs_a_gain_matrix(no_compilation):
    """K [n] on a plant with m = 2 inputs would drive the first input only: refused."""
    A = np.eye(3, k=1)
    B = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]])
    cfg = RolloutConfig(controller="linear", steps=8, tail_steps=2, plant=LinearPlant.of(A, B))
    with pytest.raises(
        InvalidParameterError, match=r"gains\.K must have shape \[m, n\] = \[2, 3\]"
    ):
        simulate(cfg, batch_of(raw_gains(K=PAPER_K)))
    with pytest.raises(AssertionError, match="compiled program"):  # K [2, 3] passes
        simulate(cfg, batch_of(raw_gains(K=np.stack([PAPER_K, [-0.3, -0.5, 0.0]]))))


# The public API's boundary: shapes, dtypes, integrality and sizes refused with typed errors
# (before: str / None / complex x0 raised numpy's errors, 2**40 an OverflowError, a wrongly
# shaped direction a broadcasting error, 2.7 steps and seed 1.5 were truncated).
def _api_rows():
    from hyperjax.core.canonical import canonical_form
    from hyperjax.engine.batch import MAX_GRID_SIZE, grid

    g = make_gains(PAPER_P, PAPER_K, 0.5, 0.5)
    x = [0.5, 0.0, 0.0]
    cfg = dict(steps=8, tail_steps=2)
    return [
        ("x0_str", lambda: make_scenario("abc", g), ["x0", "text"]),
        ("x0_none", lambda: make_scenario(None, g), ["x0", "None"]),
        ("x0_complex", lambda: make_scenario([1j, 0, 0], g), ["x0", "complex"]),
        ("x0_empty", lambda: make_scenario([], g), ["x0", "[0]"]),
        ("x0_matrix", lambda: make_scenario(np.zeros((2, 3)), g), ["x0", "[2, 3]"]),
        ("seed_2_40", lambda: make_scenario(x, g, seed=2**40), ["seed", "2147483647"]),
        ("seed_fraction", lambda: make_scenario(x, g, seed=1.5), ["seed", "not truncated"]),
        ("seed_bool", lambda: make_scenario(x, g, seed=True), ["seed", "whole number"]),
        ("sample_steps_2_40", lambda: make_scenario(x, g, sample_steps=2**40),
         ["sample_steps", "2147483647"]),
        ("delay_steps_fraction", lambda: make_scenario(x, g, delay_steps=2.7),
         ["delay_steps", "not truncated"]),
        ("delta_A_shape", lambda: make_scenario(x, g, delta_A=np.zeros((2, 2))),
         ["delta_A", "[3, 3]", "[2, 2]"]),
        ("direction_shape", lambda: make_scenario(x, g, state_disturbance_direction=[1.0, 0]),
         ["state_disturbance_direction", "[3]"]),
        ("grid_direction_shape",
         lambda: grid(x0=[x], gains=g, state_disturbance_direction=[1.0, 0.0]),
         ["state_disturbance_direction", "n = 3 entries"]),
        ("grid_direction_rank",
         lambda: grid(x0=[x], gains=g, state_disturbance_direction=[[[1.0, 0.0, 0.0]]]),
         ["state_disturbance_direction", "vector axis", "[1, 1, 3]"]),
        ("noise_weights_matrix", lambda: make_scenario(x, g, noise_weights=np.ones((3, 3))),
         ["noise_weights", "[3, 3]"]),
        ("grid_seed_2_40", lambda: grid(x0=[x], gains=g, seeds=[2**40]), ["seeds"]),
        ("grid_seed_2_70", lambda: grid(x0=[x], gains=g, seeds=[2**70]), ["seeds"]),
        ("grid_delay_fraction", lambda: grid(x0=[x], gains=g, delay_steps=[2.7]),
         ["delay_steps", "not truncated"]),
        ("grid_ragged_x0", lambda: grid(x0=[x, [0.5, 0]], gains=g), ["x0", "rectangular"]),
        ("grid_ragged_levels", lambda: grid(x0=[x], gains=g, noise_power=[[0.0], [1.0, 2.0]]),
         ["noise_power", "rectangular"]),
        ("grid_nested_levels", lambda: grid(x0=[x], gains=g, noise_power=[[0.0, 1.0]]),
         ["noise_power", "flat list"]),
        ("grid_empty_seeds", lambda: grid(x0=[x], gains=g, seeds=[]), ["seeds", "empty"]),
        ("grid_too_large",
         lambda: grid(x0=[x], gains=g, seeds=range(10**4), noise_power=np.arange(10**4.0)),
         ["100,000,000 combinations", f"{MAX_GRID_SIZE:,}"]),
        ("channels_string", lambda: RolloutConfig(**cfg, channels="saturation"),
         ["channels", "('saturation',)"]),
        ("canonical_without_B", lambda: canonical_form(np.eye(3, k=1)), ["canonical_form(A, B)"]),
        ("complex_A", lambda: canonical_form(np.eye(3, k=1) + 1j * np.eye(3), np.eye(3)[:, [2]]),
         ["A must be real", "complex"]),
        ("dt_bool", lambda: RolloutConfig(dt=True, **cfg), ["dt", "True"]),
        ("steps_bool", lambda: RolloutConfig(steps=True, tail_steps=1), ["steps", "True"]),
        ("tail_steps_fraction", lambda: RolloutConfig(steps=100, tail_steps=50.5),
         ["tail_steps", "50.5"]),
        ("max_delay_fraction", lambda: RolloutConfig(**cfg, max_delay_steps=2.5),
         ["max_delay_steps"]),
    ]  # fmt: skip


API_ROWS = _api_rows()


@pytest.mark.parametrize("row", API_ROWS, ids=[r[0] for r in API_ROWS])
def test_bad_api_input_raises_a_typed_error(row):
    _, call, needles = row
    with pytest.raises(InvalidParameterError) as info:
        call()
    for needle in needles:
        assert needle in str(info.value), f"{needle!r} missing from: {info.value}"


def test_empty_batch_is_refused(no_compilation):
    empty = jax.tree_util.tree_map(lambda a: a[:0], batch_of(rows=2))
    with pytest.raises(InvalidParameterError, match="the batch is empty"):
        simulate(CFG, empty)


def test_whole_floats_and_numpy_integers_are_still_accepted():
    g = make_gains(PAPER_P, PAPER_K, 0.5, 0.5)
    sc = make_scenario(np.array([0.5, 0, 0]), g, seed=np.int64(3), delay_steps=4.0)
    assert int(sc.seed) == 3 and int(sc.delay_steps) == 4
    assert RolloutConfig(steps=np.int64(8), tail_steps=2).steps == 8
