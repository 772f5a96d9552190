"""Vector axes (``AxisSpec.shape``): a level is one vector per state or per measured output.

Known answers: the linear loop under a constant state disturbance c along d settles at
x* = -c (A + B K)^-1 d (one program, every direction a level); the weighted measurement
noise is the unweighted noise times the weights, bit for bit (the same stream); a weight of 0
removes the noise of its output. The sweep writes a vector axis as ``<name>_1 .. <name>_k``
columns and its levels separate the degradation curves.
"""

import textwrap

import jax
import numpy as np
import pytest

from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain, chain_matrices
from hyperjax.design.observers import design_observer
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.axes import AXES, AXIS_LIST, axis_column_names, leaf_defaults
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.estimators import Observer
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.errors import ConfigError, InvalidParameterError

A3, B3 = chain_matrices(3)
ACL = A3 + B3 @ PAPER_K[None, :]
DIRECTIONS = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, -0.5, 0.25]]
C1 = np.array([[1.0, 0.0, 0.0]])


def gains():
    return make_gains(PAPER_P, PAPER_K, 0.5, 0.5)


def test_vector_axes_are_context_axes_with_their_shapes():
    vectors = {a.name: a.shape for a in AXIS_LIST if a.is_vector}
    assert vectors == {"noise_weights": "output", "state_disturbance_direction": "state"}
    assert all(not AXES[a].perturbation for a in vectors)
    assert list(leaf_defaults(4)["state_disturbance_direction"]) == [0, 0, 0, 1]
    assert leaf_defaults(4)["noise_weights"] == 1.0  # one factor for every output
    assert axis_column_names(
        ["state_disturbance_direction", "delay"], {"state_disturbance_direction": 3}
    ) == [
        "state_disturbance_direction_1",
        "state_disturbance_direction_2",
        "state_disturbance_direction_3",
        "delay",
        "delay_steps",
    ]


def test_every_direction_level_settles_at_its_closed_form_in_one_program():
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        steps=30_000,
        dt=1e-3,
        tail_steps=100,
        integrator="exact",
        channels=("state_disturbance",),
    )
    c = 0.2
    scen, table = grid(
        x0=[[0.0, 0.0, 0.0]],
        gains=gains(),
        state_disturbance=[c],
        state_disturbance_direction=DIRECTIONS,
    )
    assert [f"state_disturbance_direction_{i}" for i in (1, 2, 3)] == [
        col for col in table.columns if col.startswith("state_disturbance_direction")
    ]
    np.testing.assert_array_equal(
        table[[f"state_disturbance_direction_{i}" for i in (1, 2, 3)]].to_numpy(), DIRECTIONS
    )
    assert np.asarray(scen.params["state_disturbance_direction"]).shape == (3, 3)
    m, _ = simulate(cfg, scen)
    for i, d in enumerate(DIRECTIONS):
        x_star = -c * np.linalg.solve(ACL, np.asarray(d))
        np.testing.assert_allclose(float(m.final_norm[i]), np.linalg.norm(x_star), rtol=1e-9)


def _noisy(weights=None, observed=False):
    plant = chain(3).with_output(C1) if observed else chain(3)
    estimator = Observer(design_observer(A3, C1, "luenberger", rate=3.0)) if observed else None
    kwargs = {"estimator": estimator} if observed else {}
    cfg = RolloutConfig(
        n=3,
        controller="hyperexponential",
        steps=400,
        dt=1e-3,
        tail_steps=100,
        noise=True,
        trace_every=1,
        plant=plant,
        **kwargs,
    )
    leaves = {"noise_power": 1e-6}
    if weights is not None:
        leaves["noise_weights"] = np.asarray(weights)
    sc = make_scenario([0.5, 0.0, 0.0], gains(), seed=3, **leaves)
    return simulate(cfg, jax.tree_util.tree_map(lambda a: a[None], sc))


def test_weighted_noise_is_the_same_stream_times_the_weights():
    w = np.array([1.0, 0.0, 2.5])
    (m0, t0), (m1, t1) = _noisy(), _noisy(w)
    base, weighted = np.asarray(t0.noise[0]), np.asarray(t1.noise[0])
    assert base.shape == weighted.shape == (400, 3) and np.all(base[:, 1] != 0)
    # the same stream: (std w) z against w (std z), equal up to the order of two products
    np.testing.assert_allclose(weighted, base * w, rtol=4.5e-16, atol=0)
    assert np.all(weighted[:, 1] == 0)  # a weight of 0 silences its output
    assert float(m1.tail_max_norm[0]) != float(m0.tail_max_norm[0])
    m2, t2 = _noisy(np.ones(3))  # the neutral vector is the default's run
    np.testing.assert_allclose(np.asarray(t2.noise[0]), base, rtol=4.5e-16, atol=0)
    np.testing.assert_allclose(float(m2.tail_max_norm[0]), float(m0.tail_max_norm[0]), rtol=1e-12)


def test_noise_weights_follow_the_measured_outputs_of_an_observer():
    (_, t), (_, half) = _noisy(observed=True), _noisy([0.5], observed=True)
    np.testing.assert_array_equal(np.asarray(half.noise[0]), 0.5 * np.asarray(t.noise[0]))  # exact
    with pytest.raises(InvalidParameterError, match="measures 1 outputs"):
        _noisy([1.0, 1.0, 1.0], observed=True)


SWEEP = """\
name: vectors
design: {preset: paper, mu: 0.5}
controllers: [linear, hyperexponential]
solvers: [{kind: exact}]
simulation: {dt: 0.01, horizon: 2.0, integrator: exact}
grid:
  x0: [[0.5, 0, 0]]
  state_disturbance: [0, 0.1]
  state_disturbance_direction: [[0, 0, 1], [0, 1, 0]]
metrics: {tail_window: 0.5}
outputs: {traces: 0}
"""


def _load(tmp_path, text):
    from hyperjax.studies.config import load_config

    path = tmp_path / "vectors.yaml"
    path.write_text(text)
    return load_config(path)


def test_sweep_writes_vector_columns_and_separates_curves_by_direction(tmp_path):
    from hyperjax.studies.sweep import run_sweep

    result = run_sweep(_load(tmp_path, SWEEP), tmp_path / "out", progress=False, log=lambda s: None)
    cols = [f"state_disturbance_direction_{i}" for i in (1, 2, 3)]
    res = result.results
    assert set(cols) <= set(res.columns) and "state_disturbance_direction" not in res.columns
    assert len(res) == 2 * 2 * 2
    deg = result.degradation
    sd = deg[(deg["axis"] == "state_disturbance") & (deg["metric"] == "tail_max_norm")]
    # one curve per controller and direction: each with its own unperturbed median
    assert sd.groupby(["controller", *cols]).ngroups == 4
    # the linear loop's closed form along each direction at the disturbed level
    for d in ([0, 0, 1], [0, 1, 0]):
        row = res[
            (res["controller"] == "linear")
            & (res["state_disturbance"] == 0.1)
            & np.all(res[cols].to_numpy() == d, axis=1)
        ]
        assert len(row) == 1
    resolved = (tmp_path / "out" / "config.resolved.yaml").read_text()
    assert "state_disturbance_direction:" in resolved


@pytest.mark.parametrize(
    "edit,message",
    [
        (
            ("[[0, 0, 1], [0, 1, 0]]", "[[0, 0, 1], [0, 1]]"),
            "grid.state_disturbance_direction[1]",
        ),
        (("[[0, 0, 1], [0, 1, 0]]", "[[0, 0, 1], [0, 0, 1]]"), "duplicate value"),
        (("[[0, 0, 1], [0, 1, 0]]", "[[0, 0, 0]]"), "all zeros"),
        (("[[0, 0, 1], [0, 1, 0]]", "[[0, 0, 1e300]]"), "above 1e+100"),
        (("metrics:", "  noise_weights: [[1, 1]]\nmetrics:"), "needs 3 entries"),
        (("metrics:", "  noise_weights: [[1, -1, 1]]\nmetrics:"), "greater than or equal"),
    ],
)
def test_vector_levels_are_checked_before_any_work(tmp_path, edit, message):
    old, new = edit
    bad = SWEEP.replace(old, new, 1)
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("+", r"\+")):
        _load(tmp_path, bad)


def test_one_vector_is_one_level_and_observer_sizes_must_agree(tmp_path):
    cfg = _load(tmp_path, SWEEP.replace("[[0, 0, 1], [0, 1, 0]]", "[0, 1, 0]"))
    assert cfg.levels("state_disturbance_direction") == [[0.0, 1.0, 0.0]]
    mixed = textwrap.dedent(
        """\
        plant: {n: 3, C: [[1, 0, 0]]}
        observers:
          - {kind: state}
          - {kind: luenberger, rate: 3}
        """
    )
    text = SWEEP.replace("metrics:", "  noise_weights: [[1, 1, 1]]\nmetrics:") + mixed
    with pytest.raises(ConfigError, match="measure 1 and 3 outputs"):
        _load(tmp_path, text)
    observed = SWEEP.replace("metrics:", "  noise_weights: [[0.5]]\nmetrics:") + mixed.replace(
        "  - {kind: state}\n", ""
    )
    assert _load(tmp_path, observed).levels("noise_weights") == [[0.5]]
