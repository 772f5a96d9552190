"""Tests of the hyperjax command line: help, validate, rejections (exit 2), sweep end to end."""

import re
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from sweep_fixtures import TINY

from hyperjax import cli

AXIS_COLUMNS = [
    "controller",
    "solver_spec",
    "solver",
    "iterations",
    "steps_per_update",
    "sampling",
    "integrator",
    "design",
    "mu",
    "noise_power",
    "noise_sample_time",
    "noise_hold_steps",
    "delay",
    "delay_steps",
    "sampling_period",
    "sample_steps",
    "v_min",
    "x0_index",
    "x0_1",
    "x0_2",
    "x0_3",
    "seed",
]
METRIC_COLUMNS = [
    "final_norm",
    "tail_max_norm",
    "tail_rms_norm",
    "first_hit_time_0.01",
    "first_hit_time_0.0001",
    "first_hit_time_1e-06",
    "integral_norm2",
    "max_abs_u",
    "floor_time",
    "floor_gain",
    "floor_fraction",
    "total_variation_u",
    "final_log_v",
    "min_log_v",
    "diverged",
    "divergence_time",
]


def _run_all_studies() -> tuple[str, ...]:
    """The study list of sweeps/run_all.py (one list of the committed studies)."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "sweeps" / "run_all.py"
    spec = importlib.util.spec_from_file_location("run_all", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.STUDIES


STUDIES = _run_all_studies()


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def test_help_lists_commands_and_options(capsys):
    assert cli.main(["--help"]) == 0
    out = capsys.readouterr().out
    assert "sweep" in out and "validate" in out
    assert cli.main(["sweep", "--help"]) == 0
    out = capsys.readouterr().out
    for option in ("CONFIG", "--out DIR", "--set KEY=VALUE", "--resume", "--chunk-size N"):
        assert option in out
    assert cli.main(["validate", "--help"]) == 0
    assert "exit 2" in capsys.readouterr().out


@pytest.mark.parametrize(
    "command,flags",
    [
        ("sweep", ("--overwrite", "--resume")),
        ("worstcase", ("--overwrite", "--resume")),
        ("tune", ("--overwrite", "--resume")),
        ("figures", ("--overwrite",)),
        ("bench", ("--overwrite",)),
    ],
)
def test_every_writing_subcommand_has_the_output_guard_flags(command, flags, capsys):
    """One output guard (hyperjax.studies.outputs): a used --out needs one of these flags;
    --resume only where a run has resumable units, and never both at once."""
    assert cli.main([command, "--help"]) == 0
    out = capsys.readouterr().out
    for flag in flags:
        assert flag in out, (command, flag)
    if "--resume" not in flags:
        assert "--resume" not in out
    else:
        assert cli.main([command, "x.yaml", "--resume", "--overwrite"]) == 2
        assert "not allowed with argument" in capsys.readouterr().err


def test_usage_errors_exit_2(capsys):
    assert cli.main([]) == 2
    assert cli.main(["sweep"]) == 2
    assert cli.main(["frobnicate"]) == 2
    assert cli.main(["sweep", "x.yaml", "--chunk-size", "many"]) == 2


def test_validate_ok(tiny, capsys):
    assert cli.main(["validate", str(tiny)]) == 0
    out = capsys.readouterr().out
    assert "valid" in out and "5 static combinations, 224 trajectories" in out


BAD = [
    ("grid:\n  delays: [0]\n", "grid.delays (line 3): unknown key"),
    ("simulation: {dt: fast}\n", "simulation.dt (line 2): Input should be a valid number"),
    (
        "grid: {delay: [0, -0.05]}\n",
        "grid.delay[1] (line 2): Input should be greater than or equal to 0",
    ),
    (
        "grid: {delay: [0.0105]}\n",
        "grid.delay[0] (line 2): 0.0105 s is not a multiple of simulation.dt",
    ),
    (
        "grid: {sampling_period: [0.0015]}\n",
        "grid.sampling_period[0] (line 2): 0.0015 s is not a multiple",
    ),
    (
        "simulation: {horizon: 0.5}\nmetrics: {tail_window: 1.0}\n",
        "simulation.horizon (line 2): the horizon 0.5 s is shorter than the tail window",
    ),
    ("grid: [\n", "YAML syntax error"),
    (
        "metrics: {optional: [chattering_index, chatter]}\n",
        "metrics.optional[1] (line 2): unknown metric 'chatter'; the optional metrics are: "
        "chattering_index, tail_amplitude, tail_max_abs_u, zero_time",
    ),
]


@pytest.mark.parametrize(("change", "message"), BAD)
@pytest.mark.parametrize("command", ["validate", "sweep"])
def test_rejections_exit_2_with_message(tmp_path, capsys, command, change, message):
    path = tmp_path / "bad.yaml"
    path.write_text("design: {preset: paper, mu: 0.2}\n" + change)
    out = tmp_path / "out"
    argv = [command, str(path)] + (["--out", str(out)] if command == "sweep" else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err
    assert not out.exists()  # rejected before anything runs


@pytest.mark.parametrize("mu", ["0", "1.2"])
def test_mu_out_of_range_exit_2(tiny, capsys, mu):
    assert cli.main(["validate", str(tiny), "--set", f"design.mu={mu}"]) == 2
    assert "design.mu (from --set): Input should be" in capsys.readouterr().err


def test_missing_file_and_bad_set_exit_2(tiny, tmp_path, capsys):
    assert cli.main(["validate", str(tmp_path / "missing.yaml")]) == 2
    assert "cannot read the config" in capsys.readouterr().err
    assert cli.main(["sweep", str(tiny), "--set", "grid.seeds"]) == 2
    assert "expected key.path=value" in capsys.readouterr().err
    assert cli.main(["sweep", str(tiny), "--chunk-size", "0", "--out", str(tmp_path / "o")]) == 2
    assert "argument --chunk-size: must be >= 1" in capsys.readouterr().err


def test_installed_entry_point_rejects_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("design: {preset: paper, mu: 0.2}\ngrid: {delay: [-1]}\n")
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from hyperjax.cli import main; sys.exit(main())",
            "validate",
            str(bad),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "grid.delay[0] (line 2)" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_add_subcommand_registers_and_runs(capsys):
    seen = {}

    def configure(p):
        p.add_argument("--n", type=int, default=1)

    def run(args):
        seen["n"] = args.n
        return 7

    cli.add_subcommand("dummy", "a test command", configure, run)
    try:
        assert cli.main(["dummy", "--n", "3"]) == 7
        assert seen == {"n": 3}
        cli.main(["--help"])
        assert "a test command" in capsys.readouterr().out
    finally:
        cli._SUBCOMMANDS.pop("dummy")


def test_sweep_end_to_end(tiny, tmp_path, capsys):
    out = tmp_path / "run"
    assert cli.main(["sweep", str(tiny), "--out", str(out), "--set", "grid.seeds=2"]) == 0
    captured = capsys.readouterr()
    assert str(out / "report.md") in captured.out
    assert "chunk 1/" in captured.err and "trajectories" in captured.err  # log lines, no TTY

    results = pd.read_csv(out / "results.csv")
    assert list(results.columns[: len(AXIS_COLUMNS)]) == AXIS_COLUMNS
    assert set(METRIC_COLUMNS) <= set(results.columns[len(AXIS_COLUMNS) :])
    assert len(results) == 224
    summary = pd.read_csv(out / "summary.csv")
    for col in (
        "controller",
        "solver",
        "noise_power",
        "delay",
        "sampling_period",
        "v_min",
        "n_trajectories",
        "n_diverged",
        "tail_rms_norm_median",
        "tail_rms_norm_p90",
        "tail_rms_norm_max",
        "max_abs_u_median",
    ):
        assert col in summary.columns, col
    assert summary["n_trajectories"].sum() == 224
    degr = pd.read_csv(out / "degradation.csv")
    assert list(degr.columns) == [
        "axis",
        "level",
        "solver_spec",
        "solver",
        "iterations",
        "sampling",
        "integrator",
        "design",
        "mu",
        "noise_sample_time",
        "steps_per_update",
        "v_min",
        "controller",
        "metric",
        "n_trajectories",
        "n_diverged",
        "median",
        "unperturbed_median",
        "relative",
        "vs_finite_time",
    ]
    assert set(degr["axis"]) == {"noise_power", "delay", "sampling_period", "v_min"}
    he = degr[(degr.controller == "hyperexponential") & degr.vs_finite_time.notna()]
    assert len(he) > 0
    traces = pd.read_csv(out / "traces.csv")
    assert {"t", "norm_x", "log_v", "u_applied", "example_label"} <= set(traces.columns)

    pngs = sorted((out / "plots").glob("*.png"))
    names = {p.name for p in pngs}
    assert {
        "he_over_ft.png",
        "axis_noise_power.png",
        "axis_delay.png",
        "axis_sampling_period.png",
        "axis_v_min.png",
        "trace_0.png",
        "trace_1.png",
    } <= names
    for png in pngs:
        data = png.read_bytes()
        assert len(data) > 1000 and data[:8] == b"\x89PNG\r\n\x1a\n"

    report = (out / "report.md").read_text()
    links = re.findall(r"\]\(([^)]+)\)", report)
    assert "results.csv" in links and "plots/axis_delay.png" in links
    for target in links:
        assert (out / target).exists(), target
    assert "Traceback" not in report
    # the trace captions describe what the right panel draws: -ln V on a log scale where V < 1
    assert (
        "-ln V(t) as held by each controller's V solver (right, log scale, drawn where V < 1)"
    ) in report
    assert "symmetric log" not in report

    resolved = yaml.safe_load((out / "config.resolved.yaml").read_text())
    prov = resolved["provenance"]
    assert {"hyperjax_version", "jax_version", "device", "config_hash"} <= set(prov)
    assert "date" not in prov  # the run's date goes to chunks/environment.yaml (not committed)
    assert resolved["grid"]["seeds"] == [0, 1] and resolved["solvers"][0]["iterations"] == 4
    # the resolved config is itself a valid config and reproduces the same CSV bytes
    again = tmp_path / "again"
    resolved_path = str(out / "config.resolved.yaml")
    assert cli.main(["sweep", resolved_path, "--out", str(again), "--no-report"]) == 0
    for name in ("results.csv", "summary.csv", "degradation.csv", "traces.csv"):
        assert (again / name).read_bytes() == (out / name).read_bytes(), name


def test_study_configs_are_valid(capsys):
    root = Path(__file__).resolve().parents[1]
    for name in STUDIES:
        assert cli.main(["validate", str(root / "configs" / f"{name}.yaml")]) == 0, name
    assert "default: 5 static combinations, 1800 trajectories" in capsys.readouterr().out
