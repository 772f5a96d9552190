"""Tests of hyperjax.studies.config: schema, YAML lines, --set overrides, cross-field "
"rules, steps."""

import textwrap

import pytest

from hyperjax.errors import ConfigError
from hyperjax.studies.config import (
    SweepConfig,
    apply_overrides,
    config_hash,
    dump_yaml,
    load_config,
    parse_yaml,
    resolved_dict,
    validate,
)

BASE = """\
name: tiny
design: {preset: paper, mu: 0.2}
controllers: [finite_time, hyperexponential]
solvers:
  - {kind: exact}
  - {kind: paper, steps_per_update: 2}
simulation: {dt: 0.001, horizon: 0.2}
grid:
  v_min: [1e-6, 1.0e-9]
  x0: [[0.5, 0, 0]]
  seeds: 2
  noise_power: [0, 1e-5]
  delay: [0, 0.01]
  sampling_period: [0.001, 0.01]
metrics: {tail_window: 0.05}
"""


def write(tmp_path, text, name="cfg.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def load_text(tmp_path, text, overrides=()):
    return load_config(write(tmp_path, text), overrides)


def rejection(tmp_path, text, overrides=()) -> str:
    with pytest.raises(ConfigError) as info:
        load_text(tmp_path, text, overrides)
    return str(info.value)


def test_valid_config_fills_defaults(tmp_path):
    cfg = load_text(tmp_path, BASE)
    assert isinstance(cfg, SweepConfig)
    assert cfg.name == "tiny"
    assert cfg.grid.seeds == [0, 1]  # a count means 0 .. N-1
    assert cfg.grid.noise_power == [0.0, 1e-5]  # 1e-5 without a dot is a float
    assert cfg.grid.noise_sample_time == [0.001]  # default: dt
    assert cfg.solvers[0].method == "newton" and cfg.solvers[0].iterations == 4
    assert cfg.grid.v_min == [1e-6, 1e-9]
    assert cfg.grid.u_max == [float("inf")] and cfg.grid.gain_scale == [1.0]  # neutral levels
    assert cfg.channels == ()  # no optional channel is on at neutral levels
    assert cfg.solvers[1].steps_per_update == [2]  # scalar accepted as a one-level list
    assert cfg.simulation.integrator == ["euler"]
    assert (cfg.steps, cfg.tail_steps, cfg.max_delay_steps) == (200, 50, 10)
    assert cfg.has_noise
    assert cfg.outputs.chunk_size == 512


def test_name_defaults_to_file_stem_and_x0_to_e1(tmp_path):
    cfg = load_config(write(tmp_path, "design: {preset: paper, mu: 0.5}\n", "my_study.yaml"))
    assert cfg.name == "my_study"
    assert cfg.grid.x0 == [[1.0, 0.0, 0.0]]
    assert cfg.grid.sampling_period == [cfg.simulation.dt]
    assert not cfg.has_noise


def test_multiples_of_dt_within_relative_tolerance(tmp_path):
    # 0.3 / 0.1 is 2.9999999999999996 in floating point: still a multiple
    cfg = load_text(
        tmp_path,
        BASE,
        [
            "simulation.dt=0.1",
            "simulation.horizon=0.6",
            "metrics.tail_window=0.1",
            "grid.delay=[0, 0.3]",
            "grid.sampling_period=0.2",
            "grid.noise_sample_time=0.1",
        ],
    )
    assert (cfg.steps, cfg.max_delay_steps, cfg.steps_of(0.2)) == (6, 3, 2)


def test_overrides_scalars_lists_and_indices(tmp_path):
    cfg = load_text(
        tmp_path,
        BASE,
        [
            "grid.seeds=[3, 5]",
            "grid.v_min=1e-3",
            "solvers[1].steps_per_update=[1, 4]",
            "simulation.sampling=[lyapunov, zoh]",
            "outputs.traces=0",
        ],
    )
    assert cfg.grid.seeds == [3, 5]
    assert cfg.grid.v_min == [1e-3]
    assert cfg.solvers[1].steps_per_update == [1, 4]
    assert cfg.simulation.sampling == ["lyapunov", "zoh"]
    assert cfg.outputs.traces == 0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (["grid.dealy=[0]"], "grid.dealy (from --set): unknown key"),
        (["solvers.5.kind=exact"], "no such list index"),
        (["grid.seeds"], "expected key.path=value"),
        (["design.mu=[unclosed"], "cannot read"),
        (["design.mu.x=1"], "is a value, not a section"),
    ],
)
def test_override_errors(tmp_path, overrides, message):
    assert message in rejection(tmp_path, BASE, overrides)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        # unknown keys, with key path and line
        ("grid:\n  x0: [[0.5, 0, 0]]\n  delays: [0]\n", "grid.delays (line 4): unknown key"),
        ("extra_section: 1\n", "extra_section (line 2): unknown key"),
        # wrong types
        ("simulation: {dt: fast}\n", "simulation.dt (line 2): Input should be a valid number"),
        ("plant: {n: 3.5}\n", "plant.n (line 2): Input should be a valid integer"),
        ("grid: {seeds: true}\n", "grid.seeds (line 2): Input should be a valid integer"),
        ("controllers: [finite_time, sliding]\n", "controllers[1] (line 2): Input should be"),
        # impossible values
        (
            "grid: {delay: [0, -0.01]}\n",
            "grid.delay[1] (line 2): Input should be greater than or equal to 0",
        ),
        (
            "grid: {delay: [0, 0.0105]}\n",
            "grid.delay[1] (line 2): 0.0105 s is not a multiple of simulation.dt",
        ),
        (
            "grid: {sampling_period: [0.0025]}\n",
            "grid.sampling_period[0] (line 2): 0.0025 s is not a multiple",
        ),
        (
            "grid: {noise_sample_time: 0.0015}\n",
            "grid.noise_sample_time[0] (line 2): 0.0015 s is not a multiple",
        ),
        (
            "simulation: {horizon: 0.2}\nmetrics: {tail_window: 0.5}\n",
            "simulation.horizon (line 2): the horizon 0.2 s is shorter than the tail window",
        ),
        (
            "simulation: {horizon: 0.2005}\n",
            "simulation.horizon (line 2): 0.2005 s is not a multiple",
        ),
        ("grid: {delay: [0, 20.0]}\n", "is not shorter than the horizon"),
        (
            "grid: {noise_power: [0, -1.0e-5]}\n",
            "grid.noise_power[1] (line 2): Input should be greater",
        ),
        ("grid: {seeds: [1, 1]}\n", "grid.seeds (line 2): duplicate value 1"),
        (
            "grid: {x0: [[0.5, 0]]}\n",
            "grid.x0[0] (line 2): an initial state needs plant.n = 3 entries",
        ),
        ("plant: {n: 1}\n", "plant.n (line 2): Input should be greater than or equal to 2"),
        (
            "solvers: [{kind: paper, v_min: [1e-6]}]\n",
            "solvers[0] (line 2): v_min is a grid axis now: move it to grid.v_min",
        ),
        (
            "solvers: [{kind: exact, steps_per_update: 2}]\n",
            "solvers[0] (line 2): steps_per_update applies only to kind: paper",
        ),
        (
            "simulation: {horizon: 0.2}\ngrid: {delay: [0, 0.2]}\n",
            "grid.delay[1] (line 3): delay 0.2 s is not shorter than the horizon 0.2 s",
        ),
        (
            "outputs: {chunk_size: 0}\n",
            "outputs.chunk_size (line 2): Input should be greater than or equal to 1",
        ),
        (
            "solvers: [{kind: exact, recursion: printed}]\n",
            "solvers[0] (line 2): recursion applies only to kind: paper",
        ),
        (
            "solvers: [{kind: paper, recursion: as_printed}]\n",
            "solvers[0].recursion (line 2): Input should be 'combined' or 'printed'",
        ),
        ("grid: {v_min: [2.0]}\n", "grid.v_min[0] (line 2): Input should be less than 1"),
        ("grid: {u_max: [-1.0]}\n", "grid.u_max[0] (line 2): Input should be greater than 0"),
        ("grid: {u_max: [.nan]}\n", "grid.u_max[0] (line 2): Input should be greater than 0"),
        (
            "grid: {quantization_y: [0, -0.1]}\n",
            "grid.quantization_y[1] (line 2): Input should be greater than or equal to 0",
        ),
        ("grid: {u_maximum: [1.0]}\n", "grid.u_maximum (line 2): unknown key"),
        (
            "grid: {actuator_lag: [-0.01]}\n",
            "grid.actuator_lag[0] (line 2): Input should be greater than or equal to 0",
        ),
        (
            "grid: {sampling_jitter: [0, 1.0]}\n",
            "grid.sampling_jitter[1] (line 2): Input should be less than 1",
        ),
        (
            "grid: {input_gain: [0]}\n",
            "grid.input_gain[0] (line 2): Input should be greater than 0",
        ),
        (
            "grid: {uncertainty_scale: [0, 1]}\n",
            "grid.uncertainty_scale (line 2): scales plant.uncertainty, which is empty",
        ),
        (
            "plant: {uncertainty: {delta_A: [[0, 1], [0, 0]]}}\n",
            "plant.uncertainty.delta_A (line 2): needs an [n, n] = [3, 3] matrix",
        ),
        (
            "plant: {uncertainty: {box: [[0, 0.1, 0], [0, 0, .nan], [0, 0, 0]]}}\n",
            "plant.uncertainty.box[1][2] (line 2): Input should be a finite number",
        ),
        (
            "grid: {state_disturbance_direction: [[0, 1]]}\n",
            "grid.state_disturbance_direction[0] (line 2): needs 3 entries (plant.n), got 2",
        ),
        (
            "plant: {state_disturbance_direction: [0, 1, 0]}\n",
            "plant.state_disturbance_direction (line 2): plant.state_disturbance_"
            "direction is now a grid axis: write grid.state_disturbance_direction",
        ),
        (
            "grid: {input_disturbance_noise_sample_time: [0.0015]}\n",
            "grid.input_disturbance_noise_sample_time[0] (line 2): 0.0015 s is not a multiple",
        ),
        (
            "solvers: [{kind: paper, steps_per_update: 0}]\n",
            "Input should be greater than or equal to 1",
        ),
        ("solvers: [{kind: exact}, {kind: exact}]\n", "solvers[1] (line 2): duplicates solvers[0]"),
        ("metrics: {eps: []}\n", "metrics.eps (line 2): Value should have at least 1 item"),
        (
            "simulation: {integrator: leapfrog}\n",
            "simulation.integrator (line 2): Input should be 'euler', 'rk4' or 'exact'",
        ),
    ],
)
def test_rejections_name_key_path_and_line(tmp_path, change, message):
    text = "design: {preset: paper, mu: 0.2}\n" + change
    msg = rejection(tmp_path, text).replace("(line 2)", "(line 2)").replace("(line 3)", "(line 3)")
    assert message in msg, msg


@pytest.mark.parametrize("mu", ["0", "1.5", "-0.2"])
def test_mu_out_of_range(tmp_path, mu):
    msg = rejection(tmp_path, f"design: {{preset: paper, mu: {mu}}}\n")
    assert "design.mu (line 1)" in msg
    assert "Input should be" in msg


@pytest.mark.parametrize(
    ("design", "message"),
    [
        (
            "{mu: 0.2}",
            "design (line 1): give exactly one of 'preset: paper', 'lmi: <kind>', 'upgrade: ",
        ),
        ("{preset: paper, lmi: finite_time, mu: 0.2}", "give exactly one of"),
        ("{preset: paper, mu: 0.2, rate: 1.0}", "rate applies only to an LMI design"),
        ("{lmi: hyperexponential, mu: 0.2}", "needs 'rate', or 'gain_bound'"),
        ("{lmi: hyperexponential_fixed_time, mu: 0.2, rate: 0.1}", "needs 'nu'"),
        ("{lmi: quadratic, mu: 0.2, rate: 0.1}", "design.lmi (line 1): Input should be"),
    ],
)
def test_design_rules(tmp_path, design, message):
    assert message in rejection(tmp_path, f"design: {design}\n")


def test_preset_needs_n3(tmp_path):
    msg = rejection(tmp_path, "plant: {n: 4}\ndesign: {preset: paper, mu: 0.2}\n")
    assert "design.preset (line 2): the paper's P, K are for n = 3" in msg


def test_missing_design_and_several_problems_at_once(tmp_path):
    msg = rejection(tmp_path, "grid: {delay: [-1], bogus: 2}\n")
    assert "3 invalid settings" in msg
    assert "design: required key is missing" in msg
    assert "grid.bogus (line 1): unknown key" in msg
    assert "grid.delay[0] (line 1)" in msg


def test_yaml_syntax_error_gives_line(tmp_path):
    msg = rejection(tmp_path, "design: {preset: paper, mu: 0.2}\ngrid:\n  delay: [0, 0.01\n")
    assert "cfg.yaml:4:1: YAML syntax error" in msg or "cfg.yaml:3:" in msg, msg
    msg = rejection(tmp_path, "design: {preset: paper\n  mu: 0.2}\nx: [\n")
    assert "YAML syntax error" in msg and ":2:" in msg


def test_duplicate_keys_and_non_mappings(tmp_path):
    msg = rejection(tmp_path, "design: {preset: paper, mu: 0.2}\ngrid: {}\ngrid: {seeds: 2}\n")
    assert "cfg.yaml:3: duplicate key 'grid' (first defined on line 2)" in msg
    assert "got an empty file" in rejection(tmp_path, "")
    assert "got list" in rejection(tmp_path, "- 1\n- 2\n")
    assert "cannot read the config" in str(
        pytest.raises(ConfigError, load_config, tmp_path / "nope.yaml").value
    )


def test_parse_yaml_lines():
    data, lines = parse_yaml("a:\n  b: [1, 2]\n  c:\n    - {d: 1e-3}\n")
    assert data == {"a": {"b": [1, 2], "c": [{"d": 0.001}]}}
    assert lines[("a", "b")] == 2
    assert lines[("a", "c", 0, "d")] == 4


def test_apply_overrides_marks_paths():
    data, lines = parse_yaml("grid: {delay: [0]}\n")
    apply_overrides(data, ["grid.delay=[0, 0.1]", "new.key=x"], lines)
    assert data == {"grid": {"delay": [0, 0.1]}, "new": {"key": "x"}}
    assert lines[("grid", "delay")] == -1


def test_resolved_config_round_trips_and_hash(tmp_path):
    cfg = load_text(tmp_path, BASE)
    text = dump_yaml({**resolved_dict(cfg), "provenance": {"date": "today"}})
    data, lines = parse_yaml(text)
    again = validate(data, lines=lines)
    assert resolved_dict(again) == resolved_dict(cfg)
    assert config_hash(again) == config_hash(cfg)
    renamed = load_text(tmp_path, BASE, ["name=other", "outputs.traces=5"])
    assert config_hash(renamed) == config_hash(cfg)  # names and traces do not change chunks
    assert config_hash(load_text(tmp_path, BASE, ["grid.seeds=3"])) != config_hash(cfg)
    assert config_hash(load_text(tmp_path, BASE, ["outputs.chunk_size=7"])) != config_hash(cfg)


def test_float32_precision_accepted(tmp_path):
    cfg = load_text(tmp_path, BASE, ["simulation.precision=float32"])
    assert cfg.simulation.precision == "float32"
    assert "precision" in rejection(tmp_path, BASE, ["simulation.precision=float16"])


def test_optional_metrics_list(tmp_path):
    """metrics.optional: absent is today's set and hash; names in any order are one set;
    every change of the set changes the hash; bad names name the valid ones."""
    cfg = load_text(tmp_path, BASE)
    assert cfg.metrics.optional == [] and "optional" not in resolved_dict(cfg)["metrics"]
    empty = load_text(tmp_path, BASE, ["metrics.optional=[]"])
    assert config_hash(empty) == config_hash(cfg)
    one = load_text(tmp_path, BASE, ["metrics.optional=zero_time"])
    two = load_text(tmp_path, BASE, ["metrics.optional=[zero_time, chattering_index]"])
    owt = load_text(tmp_path, BASE, ["metrics.optional=[chattering_index, zero_time]"])
    assert len({config_hash(c) for c in (cfg, one, two)}) == 3
    assert config_hash(two) == config_hash(owt)
    assert resolved_dict(two)["metrics"]["optional"] == ["chattering_index", "zero_time"]
    again = validate(parse_yaml(dump_yaml(resolved_dict(two)))[0])
    assert config_hash(again) == config_hash(two)
    valid = "the optional metrics are: chattering_index, tail_amplitude, tail_max_abs_u, zero_time"
    msg = rejection(tmp_path, BASE, ["metrics.optional=[zero_time, chatter, final_norm]"])
    assert f"metrics.optional[1] (from --set): unknown metric 'chatter'; {valid}" in msg, msg
    assert "metrics.optional[2] (from --set): 'final_norm' is a default metric" in msg, msg
    dup = rejection(tmp_path, BASE, ["metrics.optional=[zero_time, zero_time]"])
    assert "duplicate value 'zero_time'" in dup
    line = rejection(tmp_path, BASE.replace("{tail_window: 0.05}", "{optional: [foo]}"))
    assert "metrics.optional[0] (line 15): unknown metric 'foo'" in line, line


def test_keys_at_their_neutral_values_leave_the_hash_of_configs_without_them(tmp_path):
    """observers: the state, simulation.integral: false and metrics.sampling_margin: false are
    what a config without those keys runs, so writing them out changes neither the resolved
    file nor the hash; another value does (the hash of a study written before the keys
    existed stays valid for --resume)."""
    cfg = load_text(tmp_path, BASE)
    neutral = load_text(
        tmp_path,
        BASE,
        ["simulation.integral=false", "observers=[{kind: state}]", "metrics.sampling_margin=false"],
    )
    assert resolved_dict(neutral) == resolved_dict(cfg)
    assert (
        "observers" not in resolved_dict(cfg) and "integral" not in resolved_dict(cfg)["simulation"]
    )
    assert config_hash(neutral) == config_hash(cfg)
    both = load_text(tmp_path, BASE, ["simulation.integral=[false, true]"])
    assert config_hash(both) != config_hash(cfg)
    margins = load_text(tmp_path, BASE, ["metrics.sampling_margin=true"])
    assert config_hash(margins) != config_hash(cfg)


def test_committed_results_carry_the_hash_of_their_config_today():
    """Every committed sweep's config.resolved.yaml has the hash today's code computes from the
    config it names: a schema change that moves the hash of a shipped study must regenerate it."""
    from pathlib import Path

    import yaml

    from hyperjax.studies.config import load_config

    root = Path(__file__).resolve().parents[1]
    checked = 0
    for resolved in sorted(root.glob("results/*/config.resolved.yaml")):
        provenance = yaml.safe_load(resolved.read_text()).get("provenance", {})
        if "config_hash" not in provenance:  # not a sweep (the worst-case study)
            continue
        cfg = load_config(root / provenance["source"])
        assert config_hash(cfg) == provenance["config_hash"], resolved
        checked += 1
    assert checked >= 15


def test_consistent_scheme_is_refused_off_the_chain_and_for_hefxt(tmp_path):
    """The consistent scheme takes the chain and the linear / FT / HE laws: anything else is
    a config error (exit 2) naming the setting, not a traceback from the rollout."""
    servo = """
        name: servo_consistent
        plant:
          A: [[0, 1, 0], [0, -10, 1], [0, -0.02, -2]]
          B: [[0], [0], [2]]
        design: {preset: paper, mu: 0.5}
        controllers: [finite_time]
        simulation: {dt: 0.001, horizon: 1.0, integrator: exact, sampling: [consistent]}
    """
    assert "chain of integrators only" in rejection(tmp_path, servo)
    chain = """
        name: chain_consistent
        plant: {n: 3}
        design: {preset: paper, mu: 0.5}
        controllers: [finite_time, hyperexponential_fixed_time]
        simulation: {dt: 0.001, horizon: 1.0, integrator: exact, sampling: [consistent]}
    """
    msg = rejection(tmp_path, chain)
    assert "takes the controllers linear, finite_time, hyperexponential" in msg
    assert "not hyperexponential_fixed_time" in msg
