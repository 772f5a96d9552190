"""The step is a composition of registered parts: every part of each kind is reachable from
the YAML schema and the numpy reference, and the step's source names none of them."""

import ast
import inspect

import numpy as np
import pytest

import hyperjax
from hyperjax.analysis.reference import HOLDING_CHANNELS, control, reference_rollout
from hyperjax.core.controllers import CONTROLLERS
from hyperjax.core.solvers import SOLVERS, make_solver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine import rollout as rollout_module
from hyperjax.engine.channels import CHANNELS, OPTIONAL_CHANNELS
from hyperjax.engine.implementations import IMPLEMENTATIONS
from hyperjax.engine.rollout import INTEGRATORS, RolloutConfig
from hyperjax.studies.config import CONTROLLERS as SCHEMA_CONTROLLERS
from hyperjax.studies.config import SimulationConfig, SweepConfig


def test_every_controller_is_in_the_schema_and_the_reference():
    assert SCHEMA_CONTROLLERS == tuple(CONTROLLERS)
    from hyperjax.analysis.reference import as_reference_gains

    g = as_reference_gains({"P": PAPER_P, "K": PAPER_K, "mu": 0.5})
    for name, law in CONTROLLERS.items():
        SweepConfig.model_validate(
            {"design": {"preset": "paper", "mu": 0.5}, "controllers": [name]}
        )
        u = control(law.family, -1.0, False, np.array([0.1, 0.0, 0.0]), g)
        assert np.isfinite(u)


def test_every_implementation_is_in_the_schema_and_the_reference():
    for name in IMPLEMENTATIONS:
        SimulationConfig.model_validate({"sampling": [name]})
        cfg = RolloutConfig(n=3, controller="finite_time", sampling=name, steps=20, tail_steps=5)
        gains = {"P": PAPER_P, "K": PAPER_K, "mu": 0.5}
        ref = reference_rollout(cfg, np.array([0.5, 0.0, 0.0]), gains)
        assert np.isfinite(ref["final_norm"])


def test_every_axis_is_in_the_schema_and_the_reference():
    from hyperjax.analysis.reference import _scenario_params
    from hyperjax.engine.axes import AXIS_LIST, leaf_defaults
    from hyperjax.studies.config import GridConfig

    leaves = set(leaf_defaults(3))
    cfg = RolloutConfig(n=3, controller="finite_time", steps=20, tail_steps=5, noise=True)
    for spec in AXIS_LIST:
        assert spec.name in GridConfig.model_fields, spec.name
        assert spec.leaf in leaves or spec.leaf == "gain_scale", spec.leaf
    assert set(_scenario_params(cfg, {})) == leaves
    # a vector leaf of the right shape goes through the reference; the wrong shape does not
    vectors = {"state_disturbance_direction": [0.0, 1.0, 0.0], "noise_weights": [1.0, 2.0, 0.5]}
    assert set(vectors) == {a.leaf for a in AXIS_LIST if a.is_vector}
    got = _scenario_params(cfg, vectors)
    for leaf, value in vectors.items():
        np.testing.assert_array_equal(got[leaf], value)
        with pytest.raises(ValueError, match=leaf):
            _scenario_params(cfg, {leaf: [1.0, 2.0]})


def test_every_solver_is_in_the_schema():
    for kind in SOLVERS:
        SweepConfig.model_validate(
            {"design": {"preset": "paper", "mu": 0.5}, "solvers": [{"kind": kind}]}
        )
        assert make_solver(kind).name == kind


def test_the_reference_reads_holds_input_from_the_channels():
    assert set(HOLDING_CHANNELS) == {
        c.name for c in CHANNELS if c.holds_input and c.name in OPTIONAL_CHANNELS
    }


def _names_in(source: str) -> tuple[set[str], set[str]]:
    """(string constants, variable and attribute names) of a source text."""
    strings, names = set(), set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            strings.add(node.value)
        elif isinstance(node, ast.Attribute):
            names.add(node.attr)
        elif isinstance(node, ast.Name):
            names.add(node.id)
    return strings, names


@pytest.mark.parametrize(
    "function",
    [
        rollout_module.rollout,
        rollout_module._controller_model,
        rollout_module._controller_coordinates,
    ],
)
def test_the_step_names_no_channel_family_or_solver(function):
    """No part is looked up by its name (string constants; the integrators' names, which are
    config values and not parts, excepted) and no part class or enum member is named."""
    strings, names = _names_in(inspect.getsource(function))
    part_names = (
        {c.name for c in CHANNELS} | set(CONTROLLERS) | set(SOLVERS) | set(IMPLEMENTATIONS)
    ) - set(INTEGRATORS)
    part_symbols = (
        {law.family.name for law in CONTROLLERS.values()}
        | {type(law).__name__ for law in CONTROLLERS.values()}
        | {cls.__name__ for cls in SOLVERS.values()}
        | {type(impl).__name__ for impl in IMPLEMENTATIONS.values()}
        | {type(c).__name__ for c in CHANNELS}
        | {"CHANNEL_BY_NAME", "Family"}
    )
    assert not strings & part_names, sorted(strings & part_names)
    assert not names & part_symbols, sorted(names & part_symbols)


def test_the_public_api_exports_what_a_user_calls():
    for name in (
        "simulate",
        "grid",
        "RolloutConfig",
        "make_scenario",
        "chain",
        "canonical_form",
        "make_gains",
        "certify",
        "design_hyperexponential",
        "program",
        "ConfigError",
    ):
        assert name in hyperjax.__all__
        assert getattr(hyperjax, name) is not None
    with pytest.raises(AttributeError):
        hyperjax.no_such_name  # noqa: B018
