"""Bad input and faults, as a careless or hostile user would try them.

Every row runs a subcommand in-process and asserts: exit status 2 (1 for an incomplete run,
130 for an interrupt), a message on stderr that names the problem, no Python traceback, and
that a finished result folder from an earlier run is byte-identical afterwards.
"""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from hyperjax import cli

ROOT = Path(__file__).resolve().parents[1]
# A very small sweep: 2 static combinations x 2 trajectories of 20 steps.
MINI = """\
name: mini
design: {preset: paper, mu: 0.2}
controllers: [hyperexponential]
solvers: [{kind: exact}]
simulation: {dt: 0.01, horizon: 0.2, sampling: [lyapunov, zoh]}
grid:
  x0: [[0.5, 0, 0]]
  seeds: 2
metrics: {tail_window: 0.05}
outputs: {chunk_size: 2, traces: 0}
"""


def snapshot(folder: Path) -> dict:
    """Every file under folder with its bytes (the lock file is the run's, not a result)."""
    return {
        p.relative_to(folder).as_posix(): p.read_bytes()
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != ".hyperjax.lock"
    }


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """A finished mini sweep: (its config path, its output folder, the folder's bytes)."""
    root = tmp_path_factory.mktemp("finished")
    config = root / "mini.yaml"
    config.write_text(MINI)
    out = root / "out"
    assert cli.main(["sweep", str(config), "--out", str(out), "--no-report"]) == 0
    return config, out, snapshot(out)


def write(tmp_path, text, name="cfg.yaml", mode="w"):
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(textwrap.dedent(text))
    return path


def replaced(key: str, value: str) -> str:
    """MINI with one section replaced by the YAML ``value`` (grid keys are merged in)."""
    import yaml

    data = yaml.safe_load(MINI)
    new = yaml.safe_load(value)
    if key == "grid":
        data["grid"].update(new)
    else:
        data[key] = new
    return yaml.safe_dump(data, sort_keys=False)


def run_cli(argv, capsys):
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.err + captured.out


# What the YAML reader refuses for every config kind: (id, text or bytes, expected substring)
READER_CASES = [
    ("NUL character", b"name: a\x00b\n", "the character '\\x00' (#x0000) is not allowed"),
    ("control character", b"name: a\x07b\n", ":1:8: the character '\\x07'"),
    ("deeply nested list", "a: " + "[" * 5000 + "]" * 5000 + "\n", "nested too deeply"),
    ("deeply nested map", "a: " + "{b: " * 3000 + "1" + "}" * 3000 + "\n", "nested too deeply"),
    ("oversized file", "# padding\n" * 120_000, "is too large for a config"),
]


def config_path(tmp_path: Path, text, marker: str | None = None) -> Path:
    """A config file holding ``text``, or the special file a marker names."""
    if marker == "--missing":
        return tmp_path / "missing.yaml"
    if marker == "--dir":
        return tmp_path
    if marker == "--fifo":
        os.mkfifo(tmp_path / "fifo.yaml")
        return tmp_path / "fifo.yaml"
    if marker == "--dev-zero":
        return Path("/dev/zero")
    return write(tmp_path, text)


SPECIAL = ("--missing", "--dir", "--fifo", "--dev-zero")


# (id, config text or bytes (None: the finished config), extra CLI args, expected substring)
SWEEP_CASES = [
    ("not utf-8", b"\xff\xfe\x00binary", [], "not a UTF-8 text file"),
    ("latin-1", "name: caf\xe9\n".encode("latin-1"), [], "not a UTF-8 text file"),
    ("yaml syntax", "grid: [1, 2\n", [], "YAML syntax error"),
    ("empty file", "", [], "got an empty file"),
    ("a list, not a mapping", "- 1\n- 2\n", [], "a config must be a YAML mapping"),
    ("duplicate key", MINI + "name: again\n", [], "duplicate key"),
    ("unknown section", MINI + "grids: {}\n", [], "grids (line"),
    ("unknown grid key", replaced("grid", "{u_maximum: [1]}"), [], "grid.u_maximum"),
    ("missing design", MINI.replace("design: {preset: paper, mu: 0.2}\n", ""), [], "design"),
    ("mu out of range", replaced("design", "{preset: paper, mu: 1.5}"), [], "design.mu"),
    ("paper preset for n=4", MINI + "plant: {n: 4}\n", [], "the paper's P, K are for n = 3"),
    ("unknown controller", replaced("controllers", "[super_twisting]"), [], "controllers[0]"),
    (
        "unknown integrator",
        replaced("simulation", "{dt: 0.01, horizon: 0.2, integrator: rk5}"),
        [],
        "simulation.integrator",
    ),
    ("negative dt", replaced("simulation", "{dt: -0.01, horizon: 0.2}"), [], "simulation.dt"),
    (
        "infinite horizon",
        replaced("simulation", "{dt: 0.01, horizon: .inf}"),
        [],
        "simulation.horizon",
    ),
    (
        "horizon not a multiple",
        replaced("simulation", "{dt: 0.01, horizon: 0.205}"),
        [],
        "not a multiple of simulation.dt",
    ),
    (
        "dt 1e-9: too many steps",
        replaced("simulation", "{dt: 1.0e-9, horizon: 10.0}"),
        [],
        "steps per trajectory",
    ),
    (
        "horizon 1e300",
        replaced("simulation", "{dt: 0.01, horizon: 1.0e300}"),
        [],
        "steps per trajectory",
    ),
    (
        "tail longer than horizon",
        replaced("metrics", "{tail_window: 1.0}"),
        [],
        "shorter than the tail window",
    ),
    ("negative delay", replaced("grid", "{delay: [-0.01]}"), [], "grid.delay[0]"),
    (
        "delay longer than horizon",
        replaced("grid", "{delay: [0.5]}"),
        [],
        "not shorter than the horizon",
    ),
    ("delay not a multiple", replaced("grid", "{delay: [0.015]}"), [], "not a multiple"),
    ("NaN noise power", replaced("grid", "{noise_power: [.nan]}"), [], "grid.noise_power[0]"),
    (
        "negative noise power",
        replaced("grid", "{noise_power: [-1.0e-5]}"),
        [],
        "grid.noise_power[0]",
    ),
    ("duplicate seeds", replaced("grid", "{seeds: [1, 1]}"), [], "duplicate value 1"),
    ("seed out of int32", replaced("grid", "{seeds: [2147483648]}"), [], "grid.seeds[0]"),
    ("seed count 2^31", replaced("grid", "{seeds: 2147483648}"), [], "a seed count of at most"),
    (
        "x0 of the wrong length",
        replaced("grid", "{x0: [[0.5, 0]]}"),
        [],
        "an initial state needs plant.n = 3 entries",
    ),
    ("NaN x0", replaced("grid", "{x0: [[.nan, 0, 0]]}"), [], "grid.x0[0][0]"),
    (
        "v_min in solvers",
        replaced("solvers", "[{kind: paper, v_min: [1.0e-6]}]"),
        [],
        "v_min is a grid axis now",
    ),
    ("v_min above 1", replaced("grid", "{v_min: [2.0]}"), [], "grid.v_min[0]"),
    ("v_min zero", replaced("grid", "{v_min: [0.0]}"), [], "grid.v_min[0]"),
    ("negative u_max", replaced("grid", "{u_max: [-1.0]}"), [], "grid.u_max[0]"),
    ("u_max zero", replaced("grid", "{u_max: [0.0]}"), [], "grid.u_max[0]"),
    ("NaN u_max", replaced("grid", "{u_max: [.nan]}"), [], "grid.u_max[0]"),
    ("negative q_y", replaced("grid", "{quantization_y: [-0.1]}"), [], "grid.quantization_y[0]"),
    ("negative q_u", replaced("grid", "{quantization_u: [-0.1]}"), [], "grid.quantization_u[0]"),
    ("negative tau_a", replaced("grid", "{actuator_lag: [-0.01]}"), [], "grid.actuator_lag[0]"),
    ("jitter 1", replaced("grid", "{sampling_jitter: [1.0]}"), [], "grid.sampling_jitter[0]"),
    (
        "negative jitter",
        replaced("grid", "{sampling_jitter: [-0.1]}"),
        [],
        "grid.sampling_jitter[0]",
    ),
    ("input gain 0", replaced("grid", "{input_gain: [0.0]}"), [], "grid.input_gain[0]"),
    ("gain scale negative", replaced("grid", "{gain_scale: [-1.0]}"), [], "grid.gain_scale[0]"),
    # levels no study can mean (they overflow the rollout's floats): refused with the reason
    *[
        (f"{axis} 1e300", replaced("grid", f"{{{axis}: [1.0e+300]}}"), [], expected)
        for axis, expected in [
            ("gain_scale", "1e+300 is above 1e+06, the largest gain scale a study can mean"),
            ("input_gain", "1e+300 is above 1e+06, the largest input gain"),
            ("noise_power", "1e+300 is above 1e+100, the largest noise power"),
            ("input_disturbance", "1e+300 is above 1e+100, the largest input disturbance const"),
            ("input_disturbance_slope", "above 1e+100, the largest input disturbance ramp slope"),
            ("state_disturbance_noise_power", "above 1e+100, the largest state disturbance noise"),
            ("uncertainty_scale", "1e+300 is above 1e+100, the largest model uncertainty scale"),
            ("quantization_y", "1e+300 is above 1e+100, the largest measurement quantum"),
            ("actuator_lag", "1e+300 is above 1e+100, the largest actuator time constant"),
        ]
    ],
    (
        "input disturbance -1e300",
        replaced("grid", "{input_disturbance: [-1.0e+300]}"),
        [],
        "-1e+300 is below -1e+100, the most negative input disturbance constant a study can mean",
    ),
    # a design given as P, K or read from a stored file is certified against the plant first
    (
        "given P of the wrong order",
        replaced("design", "{P: [[1.0, 0.0], [0.0, 1.0]], K: [-1.0, -2.0], mu: 0.2}"),
        [],
        "design.P (line 3): the given P, K are refused: P is [2, 2], but the plant needs [3, 3]",
    ),
    (
        "given K of the wrong length",
        replaced(
            "design",
            "{P: [[3.3119, 3.2943, 0.8806], [3.2943, 5.2366, 1.4426], "
            "[0.8806, 1.4426, 0.9682]], K: [-4.2618, -7.7818], mu: 0.2}",
        ),
        [],
        "K must have shape [3] or [1, 3] to match P [3, 3]",
    ),
    (
        "given K that does not stabilise",
        replaced(
            "design",
            "{P: [[3.3119, 3.2943, 0.8806], [3.2943, 5.2366, 1.4426], "
            "[0.8806, 1.4426, 0.9682]], K: [4.2618, 7.7818, 3.2635], mu: 0.2}",
        ),
        [],
        "the given P, K are refused: certificate fails: P A_cl + A_cl' P + a P <= 0 holds for no",
    ),
    (
        "given P without K",
        replaced("design", "{P: [[1.0, 0.0], [0.0, 1.0]], mu: 0.2}"),
        [],
        "a given design needs both 'P' and 'K'",
    ),
    (
        "given design without mu",
        replaced("design", "{P: [[1.0, 0.0], [0.0, 1.0]], K: [-1.0, -2.0]}"),
        [],
        "'mu' is missing",
    ),
    (
        "stored designs file missing",
        replaced("design", "{stored: /nonexistent/designs.yaml}"),
        [],
        "design (line 2): /nonexistent/designs.yaml: cannot read the stored designs",
    ),
    (
        "stored designs file is a config",
        replaced("design", f"{{stored: {ROOT / 'configs' / 'default.yaml'}}}"),
        [],
        "default.yaml: not a designs file",
    ),
    (
        "entry without stored",
        replaced("design", "{preset: paper, mu: 0.2, entry: x}"),
        [],
        "'entry' picks a design of a stored file",
    ),
    (
        "disturbance amplitude negative",
        replaced("grid", "{input_disturbance_amplitude: [-1]}"),
        [],
        "grid.input_disturbance_amplitude[0]",
    ),
    (
        "disturbance noise sample time 0",
        replaced("grid", "{state_disturbance_noise_sample_time: [0]}"),
        [],
        "grid.state_disturbance_noise_sample_time[0]",
    ),
    (
        "dA of the wrong shape",
        MINI + "plant: {uncertainty: {delta_A: [[0, 1], [0, 0]]}}\n",
        [],
        "plant.uncertainty.delta_A",
    ),
    (
        "dA box with NaN",
        MINI + "plant: {uncertainty: {box: [[0, 0, 0], [0, .nan, 0], [0, 0, 0]]}}\n",
        [],
        "plant.uncertainty.box[1][1]",
    ),
    (
        "uncertainty scale without a model",
        replaced("grid", "{uncertainty_scale: [0, 1]}"),
        [],
        "plant.uncertainty, which is empty",
    ),
    (
        "direction of the wrong length",
        MINI,
        ["--set", "grid.state_disturbance_direction=[[1, 0]]"],
        "grid.state_disturbance_direction[0]",
    ),
    (
        "uncontrollable plant",
        MINI + "plant: {A: [[1, 0, 0], [0, 2, 0], [0, 0, 3]], B: [[1], [1], [0]]}\n",
        [],
        "plant.B (line 11): (A, B) is uncontrollable: the smallest singular value",
    ),
    (
        "nearly uncontrollable plant",
        MINI + "plant: {A: [[1, 0, 0], [0, 2, 0], [0, 0, 3]], B: [[1], [1], [1.0e-13]]}\n",
        [],
        "plant.B (line 11): (A, B) is nearly uncontrollable",
    ),
    (
        "B of the wrong shape",
        MINI + "plant: {A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]], B: [[0], [1]]}\n",
        [],
        "plant.B (line 11): B must be a matrix [n, m] = [3, m]",
    ),
    (
        "A not square",
        MINI + "plant: {A: [[0, 1, 0], [0, 0, 1]], B: [[0], [1]]}\n",
        [],
        "plant.A (line 11): A must be a square matrix",
    ),
    (
        "NaN in A",
        MINI + "plant: {A: [[0, 1, 0], [0, 0, .nan], [0, 0, 0]], B: [[0], [0], [1]]}\n",
        [],
        "plant.A[1][2]",
    ),
    ("B without A", MINI + "plant: {B: [[0], [0], [1]]}\n", [], "plant.A (line 11): give both"),
    (
        "dependent inputs",
        MINI + "plant: {A: [[0, 1, 0], [0, 0, 1], [0, 0, 0]], B: [[0, 0], [0, 0], [1, 2]]}\n",
        [],
        "must have independent columns",
    ),
    (
        "unknown context axis",
        replaced("outputs", "{chunk_size: 2, traces: 0, context_axes: [foo]}"),
        [],
        "outputs.context_axes[0]",
    ),
    ("name ..", replaced("name", '".."'), [], "is not a folder name"),
    ("name with a slash", replaced("name", '"a/b"'), [], "name"),
    (
        "exact solver with STEPs",
        replaced("solvers", "[{kind: exact, steps_per_update: 2}]"),
        [],
        "steps_per_update applies only to kind: paper",
    ),
    (
        "grid too large",
        replaced("grid", "{x0: [[0.5, 0, 0]], seeds: 1000000, noise_power: [0, 1, 2]}"),
        [],
        "more than the limit of 2,000,000",
    ),
    (
        "trajectory-steps too many",
        replaced("simulation", "{dt: 1.0e-6, horizon: 9000.0}"),
        ["--max-steps", "10000000000", "--set", "grid.seeds=1000"],
        "trajectory-steps",
    ),
    (
        "yaml alias bomb",
        textwrap.dedent("""\
        a: &a [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]
        b: &b [*a, *a, *a, *a, *a, *a, *a, *a, *a, *a]
        c: &c [*b, *b, *b, *b, *b, *b, *b, *b, *b, *b]
        d: &d [*c, *c, *c, *c, *c, *c, *c, *c, *c, *c]
        e: &e [*d, *d, *d, *d, *d, *d, *d, *d, *d, *d]
        f: &f [*e, *e, *e, *e, *e, *e, *e, *e, *e, *e]
        g: [*f, *f, *f, *f, *f, *f, *f, *f, *f, *f]
        """),
        [],
        "expands to more than",
    ),
    (
        "figures config",
        (ROOT / "configs" / "paper.yaml").read_text(),
        [],
        "this is a figures config; run `hyperjax figures",
    ),
    (
        "tune config",
        (ROOT / "configs" / "tune_delay_noise.yaml").read_text(),
        [],
        "this is a tune config; run `hyperjax tune",
    ),
    (
        "solver iterations 1e8",
        replaced("solvers", "[{kind: exact, iterations: 100000000}]"),
        [],
        "is more than 256",
    ),
    (
        "divergence bound 1e-300",
        replaced("metrics", "{tail_window: 0.05, divergence_bound: 1.0e-300}"),
        [],
        "metrics.divergence_bound",
    ),
    (
        "rate above max_rate",
        replaced("design", "{lmi: hyperexponential, mu: 0.2, rate: 2.0, max_rate: 1.0}"),
        [],
        "above max_rate",
    ),
    (
        "negative uncertainty box",
        MINI + "plant: {uncertainty: {box: [[0, 0, 0], [0, -0.5, 0], [0, 0, 0]]}}\n",
        [],
        "plant.uncertainty.box[1][1]",
    ),
    (
        "all-zero state disturbance direction",
        MINI,
        ["--set", "grid.state_disturbance_direction=[[0, 0, 1], [0, 0, 0]]"],
        "is all zeros",
    ),
    (
        "disturbance of 1e300 Hz",
        replaced("grid", "{input_disturbance_frequency: [1.0e300]}"),
        [],
        "grid.input_disturbance_frequency[0]",
    ),
    (
        "--connect-timeout nan",
        MINI,
        ["--executor", "dask", "--connect-timeout", "nan"],
        "must be a finite number of seconds",
    ),
    ("bad --set path", MINI, ["--set", "grid..seeds=2"], "empty key in the path"),
    ("--set on a value", MINI, ["--set", "name.x=2"], "is a value, not a section"),
    ("--set list index", MINI, ["--set", "controllers[5]=linear"], "no such list index"),
    ("--chunk-size 0", MINI, ["--chunk-size", "0"], "must be >= 1"),
    ("--max-trajectories 0", MINI, ["--max-trajectories", "0"], "must be >= 1"),
    ("missing config", None, ["--missing"], "cannot read the config"),
    ("config is a directory", None, ["--dir"], "is a directory, not a config file"),
    *[(name, text, [], expected) for name, text, expected in READER_CASES],
    ("config is a FIFO", None, ["--fifo"], "is not a regular file"),
    ("config is /dev/zero", None, ["--dev-zero"], "is not a regular file"),
]


@pytest.mark.parametrize("name,text,extra,expected", SWEEP_CASES, ids=[c[0] for c in SWEEP_CASES])
def test_bad_sweep_input(name, text, extra, expected, tmp_path, capsys, finished):
    config, out, before = finished
    marker = next((e for e in extra if e in SPECIAL), None)
    path = config_path(tmp_path, text, marker)
    extra = [e for e in extra if e not in SPECIAL]
    for command in (["validate", path], ["sweep", path, "--out", out]):
        argv = command + list(extra)
        if command[0] == "validate" and ("--chunk-size" in extra or "--executor" in extra):
            continue  # a sweep option
        if command[0] == "validate" and name in ("figures config", "tune config"):
            continue  # validate takes every kind of config
        code, err = run_cli(argv, capsys)
        assert code == 2, (name, command[0], err)
        assert expected in err, (name, command[0], err)
        assert "Traceback" not in err
    assert snapshot(out) == before  # the earlier result folder is untouched


# Legal levels far outside a physically meaningful range (each axis's ``typical`` rule in
# hyperjax.engine.axes): accepted, with a warning. (id, grid levels, expected warning or None)
WARNING_CASES = [
    ("gain scale 1000", "{gain_scale: [1.0, 1000.0]}", "grid.gain_scale = 1000 is outside"),
    ("gain scale 1e-3", "{gain_scale: [0.001]}", "grid.gain_scale = 0.001 is outside the range"),
    (
        "input gain 500",
        "{input_gain: [500.0]}",
        "grid.input_gain = 500 is outside the range [0.01, 100]",
    ),
    (
        "noise above the state scale",
        "{noise_power: [0, 1.0]}",
        "grid.noise_power = 1 gives a noise standard deviation sqrt(P / t_c) = 10 above the "
        "state scale max |x0| = 0.5",
    ),
    (
        "delay into the tail window",
        "{delay: [0, 0.16]}",
        "grid.delay = 0.16 s reaches the tail window (it starts at 0.15 s)",
    ),
    (
        "sampling period beyond the tail",
        "{sampling_period: [0.01, 0.1]}",
        "grid.sampling_period = 0.1 s is longer than the tail window 0.05 s",
    ),
    (
        "actuator lag beyond the horizon",
        "{actuator_lag: [0.05]}",
        "grid.actuator_lag = 0.05 s does not settle within the horizon 0.2 s",
    ),
    ("quantum above the state", "{quantization_y: [1.0]}", "grid.quantization_y = 1 is above"),
    ("sensible levels", "{gain_scale: [0.5, 2.0], noise_power: [0, 1.0e-6]}", None),
    ("neutral delay in a tail-only run", "{delay: [0]}", None),
]


@pytest.mark.parametrize("name,grid,expected", WARNING_CASES, ids=[c[0] for c in WARNING_CASES])
def test_far_out_levels_warn(name, grid, expected, tmp_path, capsys):
    text = replaced("grid", grid)
    if name == "neutral delay in a tail-only run":
        text = text.replace("tail_window: 0.05", "tail_window: 0.2")
    code, err = run_cli(["validate", write(tmp_path, text)], capsys)
    assert code == 0, err
    if expected is None:
        assert "warning" not in err, err
    else:
        assert f"hyperjax: warning: {expected}" in err, err


def test_a_far_out_level_heads_the_report(tmp_path, capsys):
    config = write(tmp_path, replaced("grid", "{gain_scale: [1.0, 1000.0]}"))
    code, err = run_cli(["sweep", config, "--out", tmp_path / "out"], capsys)
    assert code == 0, err
    assert "warning: grid.gain_scale = 1000 is outside" in err
    report = (tmp_path / "out" / "report.md").read_text()
    title, _, rest = report.partition("## Setup")
    assert "**Warning: grid.gain_scale = 1000 is outside the range [0.01, 100]" in title


# ---------------------------------------------------------------- output folders


@pytest.mark.parametrize(
    "case,expected",
    [
        ("file", "is a file, not a folder"),
        ("under a file", "a parent of it is a file"),
        ("rerun without --resume", "already holds"),
        ("locked", "another hyperjax run is writing into this folder"),
    ],
)
def test_bad_output_folder(case, expected, tmp_path, capsys, finished):
    config, out, before = finished
    target = out
    if case == "file":
        target = tmp_path / "f.txt"
        target.write_text("keep me")
    elif case == "under a file":
        (tmp_path / "f.txt").write_text("keep me")
        target = tmp_path / "f.txt" / "sub"
    if case == "locked":
        from hyperjax.studies.io import FolderLock

        with FolderLock(out):
            code, err = run_cli(["sweep", config, "--out", out, "--no-report"], capsys)
    else:
        code, err = run_cli(["sweep", config, "--out", target, "--no-report"], capsys)
    assert code == 2 and expected in err and "Traceback" not in err, err
    assert snapshot(out) == before
    if case in ("file", "under a file"):
        assert (tmp_path / "f.txt").read_text() == "keep me"


def test_unwritable_folder_and_full_disk(tmp_path, capsys, finished, monkeypatch):
    """A writer that fails (no space, no permission) exits 2 before any chunk is computed."""
    import hyperjax.studies.io as hio

    config, _, _ = finished
    real_mkstemp = hio.tempfile.mkstemp

    def no_space(*args, **kwargs):
        if ".hyperjax-probe." in kwargs.get("prefix", ""):
            raise OSError(28, "No space left on device")
        return real_mkstemp(*args, **kwargs)

    monkeypatch.setattr(hio.tempfile, "mkstemp", no_space)
    code, err = run_cli(["sweep", config, "--out", tmp_path / "full", "--no-report"], capsys)
    assert code == 2 and "the disk is full" in err and "Traceback" not in err, err
    monkeypatch.undo()

    def denied(*args, **kwargs):
        if ".hyperjax-probe." in kwargs.get("prefix", ""):
            raise PermissionError(13, "Permission denied")
        return real_mkstemp(*args, **kwargs)

    monkeypatch.setattr(hio.tempfile, "mkstemp", denied)
    code, err = run_cli(["sweep", config, "--out", tmp_path / "ro", "--no-report"], capsys)
    assert code == 2 and "cannot write there (Permission denied)" in err, err


def test_disk_full_during_the_run_keeps_previous_results(tmp_path, capsys, finished, monkeypatch):
    """A chunk write that fails mid-run: exit 2, finished chunks kept, the old folder intact."""
    import hyperjax.studies.sweep as sweep

    config, out, before = finished
    copy = tmp_path / "copy"
    for rel, data in before.items():
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(data)
    calls = {"n": 0}
    real = sweep.write_atomic

    def failing(path, data):
        if Path(path).parent.name == "chunks" and Path(path).match("c*-*.csv"):
            calls["n"] += 1
            if calls["n"] == 2:
                raise OSError(28, "No space left on device")
        return real(path, data)

    monkeypatch.setattr(sweep, "write_atomic", failing)
    argv = ["sweep", config, "--out", copy, "--overwrite", "--no-report"]
    code, err = run_cli(argv, capsys)
    monkeypatch.undo()
    assert code == 2 and "No space left on device; free some space" in err, err
    assert "its 1 finished chunks are kept" in err and "Traceback" not in err, err
    assert snapshot(copy) == before
    # the next run resumes from the chunk that was written
    assert cli.main(["sweep", str(config), "--out", str(copy), "--resume", "--no-report"]) == 0
    assert (copy / "results.csv").read_bytes() == before["results.csv"]


def test_corrupt_chunk_is_recomputed_on_resume(tmp_path, capsys, finished):
    config, out, before = finished
    copy = tmp_path / "copy"
    for rel, data in before.items():
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(data)
    chunk = sorted((copy / "chunks").glob("c*.csv"))[0]
    chunk.write_text(chunk.read_text().replace("hyperexponential", "hyperexpanential", 1))
    assert cli.main(["sweep", str(config), "--out", str(copy), "--resume", "--no-report"]) == 0
    err = capsys.readouterr().err
    assert "1 chunk files" in err and "recomputed" in err, err
    assert (copy / "results.csv").read_bytes() == before["results.csv"]
    assert chunk.read_bytes() == before[f"chunks/{chunk.name}"]


def test_resume_after_a_config_change_says_nothing_is_reused(tmp_path, capsys, finished):
    config, out, before = finished
    copy = tmp_path / "copy"
    for rel, data in before.items():
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(data)
    argv = ["sweep", config, "--out", copy, "--resume", "--no-report", "--set", "grid.seeds=3"]
    code, err = run_cli(argv, capsys)
    assert code == 0, err
    assert "reusing 0 of" in err and "the config changed, so nothing can be reused" in err, err


def test_incomplete_assembly_fails_loudly(tmp_path, finished):
    """An executor that loses a chunk: IncompleteResultsError, the old results untouched."""
    from hyperjax.errors import IncompleteResultsError
    from hyperjax.studies.config import load_config
    from hyperjax.studies.executors import LocalExecutor
    from hyperjax.studies.sweep import run_sweep

    class Lossy(LocalExecutor):
        def map_chunks(self, p, chunks, log):
            yield from list(super().map_chunks(p, chunks, log))[:-1]

    config, out, before = finished
    copy = tmp_path / "copy"
    for rel, data in before.items():
        (copy / rel).parent.mkdir(parents=True, exist_ok=True)
        (copy / rel).write_bytes(data)
    with pytest.raises(IncompleteResultsError, match="1 of 2 planned chunks are missing"):
        run_sweep(load_config(config), copy, overwrite=True, executor=Lossy(), log=lambda m: None)
    for name in ("results.csv", "summary.csv", "config.resolved.yaml"):
        assert (copy / name).read_bytes() == before[name], name


def test_two_concurrent_runs_into_one_folder(tmp_path, capsys, finished):
    """While one run holds the folder, a second is refused with status 2 naming the holder."""
    from hyperjax.studies.io import FolderLock

    config, _, _ = finished
    target = tmp_path / "shared"
    target.mkdir()
    with FolderLock(target):
        code, err = run_cli(["sweep", config, "--out", target, "--no-report"], capsys)
        assert code == 2 and '"pid": ' in err and "another hyperjax run" in err, err
        assert not (target / "chunks").exists()
    assert cli.main(["sweep", str(config), "--out", str(target), "--no-report"]) == 0


def test_kill_9_releases_the_lock(tmp_path, finished):
    """flock dies with its process: a run killed while holding the folder leaves it usable."""
    config, _, _ = finished
    target = tmp_path / "killed"
    target.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from hyperjax.studies.io import FolderLock; "
            "l = FolderLock(sys.argv[1]).__enter__(); print('held', flush=True); time.sleep(60)",
            str(target),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert holder.stdout.readline().strip() == "held"
    holder.kill()
    holder.wait(timeout=30)
    assert cli.main(["sweep", str(config), "--out", str(target), "--no-report"]) == 0


# ---------------------------------------------------------------- one output guard, per subcommand

# the argv of each subcommand writing into TARGET; each is refused before any work is done
GUARDED = {
    "sweep": lambda cfg, target: ["sweep", cfg, "--out", target, "--no-report"],
    "worstcase": lambda cfg, target: [
        "worstcase",
        ROOT / "configs" / "worstcase.yaml",
        "--out",
        target,
    ],
    "tune": lambda cfg, target: [
        "tune",
        ROOT / "configs" / "tune_delay_noise.yaml",
        "--out",
        target,
    ],
    "figures": lambda cfg, target: ["figures", ROOT / "configs" / "paper.yaml", "--out", target],
    "bench": lambda cfg, target: ["bench", "--quick", "--cases", "he_paper", "--out", target],
}


def copy_of(before: dict, folder: Path, without: str | None = None) -> Path:
    """A copy of a snapshot's files in ``folder`` (less those below ``without``)."""
    for rel, data in before.items():
        if without and rel.startswith(without):
            continue
        (folder / rel).parent.mkdir(parents=True, exist_ok=True)
        (folder / rel).write_bytes(data)
    return folder


@pytest.mark.parametrize("command", sorted(GUARDED))
@pytest.mark.parametrize(
    "case,expected",
    [
        ("results without chunks", "already holds output"),
        ("a stray file", "already holds output"),
        ("out is a file", "is a file, not a folder"),
        ("under a file", "a parent of it is a file"),
        ("locked", "another hyperjax run is writing into this folder"),
        ("lock is a directory", "cannot open the lock"),
        ("full disk", "the disk is full"),
        ("read-only folder", "cannot write there (Read-only file system"),
    ],
)
def test_output_guard(command, case, expected, tmp_path, capsys, finished, monkeypatch):
    """Every subcommand refuses a used or unusable target with status 2 before any work, and
    leaves it byte for byte as it was."""
    import hyperjax.studies.io as hio
    from hyperjax.studies.io import FolderLock

    config, _, before = finished
    # a committed study's folder: finished results, no chunks/ (case 2 of issue 28)
    target = copy_of(before, tmp_path / "study", without="chunks/")
    kept = snapshot(target)
    if command == "bench":  # bench writes one file: the sweep's table is the target
        target = target / "results.csv"
        expected = {
            "out is a file": "is a folder",
            "under a file": "exists and is not a folder",
        }.get(case, expected)
    if case == "a stray file":
        target = tmp_path / "stray"
        target.mkdir()
        (target / "notes.txt").write_text("mine")
        kept = snapshot(target)
        if command == "bench":
            target = target / "notes.txt"
    elif case == "out is a file":
        target = tmp_path / "f.txt"
        if command == "bench":
            target = tmp_path / "folder"
            target.mkdir()
        else:
            target.write_text("keep me")
    elif case == "under a file":
        (tmp_path / "f.txt").write_text("keep me")
        target = tmp_path / "f.txt" / "sub"
    elif case == "locked" and command == "bench":
        target = tmp_path / "bench.csv"  # an existing file would be refused before the lock
    elif case == "lock is a directory":
        FolderLock(target).path.mkdir()
    elif case in ("full disk", "read-only folder"):
        target = tmp_path / "new"
        errno_, why = (28, "No space left on device") if case == "full disk" else (30, "Read-only")
        real = hio.tempfile.mkstemp

        def failing(*args, **kwargs):
            if ".hyperjax-probe." in kwargs.get("prefix", ""):
                raise OSError(errno_, why + (" file system" if errno_ == 30 else ""))
            return real(*args, **kwargs)

        monkeypatch.setattr(hio.tempfile, "mkstemp", failing)
    argv = GUARDED[command](config, target)
    if case == "locked":
        with FolderLock(target):
            code, err = run_cli(argv, capsys)
    else:
        code, err = run_cli(argv, capsys)
    assert code == 2 and expected in err and "Traceback" not in err, (command, case, err)
    if case in ("results without chunks", "a stray file"):
        assert "--overwrite" in err, err
    if case in ("results without chunks", "locked", "lock is a directory"):
        assert snapshot(tmp_path / "study") == kept
    if case == "a stray file":
        assert snapshot(tmp_path / "stray") == kept
    if case == "under a file" or (case == "out is a file" and command != "bench"):
        assert (tmp_path / "f.txt").read_text() == "keep me"
    if case in ("full disk", "read-only folder"):
        assert not target.exists()


def test_results_or_chunks_in_the_way(tmp_path, capsys, finished):
    """A results.csv that is a folder, a chunks/ that is a file, a chunk that is a folder:
    refused (exit 2, the path named) or replaced as asked, never a traceback."""
    config, _, before = finished
    odd = copy_of(before, tmp_path / "odd")
    (odd / "results.csv").unlink()
    (odd / "results.csv").mkdir()
    code, err = run_cli(["sweep", config, "--out", odd, "--no-report"], capsys)
    # the listing names the first 4 entries (designs.yaml now sorts before results.csv/)
    assert code == 2 and "already holds output" in err and "--overwrite" in err, err
    assert cli.main(["sweep", str(config), "--out", str(odd), "--overwrite", "--no-report"]) == 0
    assert (odd / "results.csv").read_bytes() == before["results.csv"]

    flat = copy_of(before, tmp_path / "flat", without="chunks/")
    (flat / "chunks").write_text("not a folder")
    code, err = run_cli(["sweep", config, "--out", flat, "--resume", "--no-report"], capsys)
    assert code == 2 and f"{flat / 'chunks'}: is a file" in err and "--overwrite" in err, err
    assert (flat / "chunks").read_text() == "not a folder"

    hollow = copy_of(before, tmp_path / "hollow")
    chunk = sorted((hollow / "chunks").glob("c*.csv"))[0]
    chunk.unlink()
    chunk.mkdir()
    code, err = run_cli(["sweep", config, "--out", hollow, "--resume", "--no-report"], capsys)
    assert code == 0, err  # the folder is not a chunk: recomputed
    assert chunk.read_bytes() == before[f"chunks/{chunk.name}"]
    assert (hollow / "results.csv").read_bytes() == before["results.csv"]


def test_a_failure_while_writing_the_report_keeps_the_previous_folder(
    tmp_path, capsys, finished, monkeypatch
):
    """Case 1 of issue 28: a run stopped after its tables are written (Ctrl-C, kill, full
    disk) used to leave new tables, the old report and no plots. Now the previous folder is
    byte-identical, the message says so, and --resume finishes the run."""
    import hyperjax.studies.report as report

    config, _, before = finished
    out = tmp_path / "out"
    assert cli.main(["sweep", str(config), "--out", str(out)]) == 0  # with plots and report
    previous = snapshot(out)
    real = report.write_atomic
    for failure in (KeyboardInterrupt(), OSError(28, "No space left on device", "report.md")):

        def failing(path, data, failure=failure):
            if Path(path).name == "report.md":
                raise failure
            return real(path, data)

        monkeypatch.setattr(report, "write_atomic", failing)
        argv = ["sweep", config, "--out", out, "--overwrite", "--set", "grid.seeds=3"]
        code, err = run_cli(argv, capsys)
        monkeypatch.undo()
        assert code == (130 if isinstance(failure, KeyboardInterrupt) else 2), err
        assert f"{out} is as it was before this run" in err and "Traceback" not in err, err
        assert "--resume to continue" in err, err
        assert snapshot(out) == previous
    code, err = run_cli(["sweep", config, "--out", out, "--set", "grid.seeds=3"], capsys)
    assert code == 2 and "already holds output" in err, err
    assert "an interrupted run also left its 4 finished chunks in" in err, err
    argv = ["sweep", config, "--out", out, "--resume", "--set", "grid.seeds=3"]
    code, err = run_cli(argv, capsys)
    assert code == 0 and "reusing 4 of 4 planned chunks" in err, err
    assert "seed" in (out / "results.csv").read_text() and (out / "report.md").exists()
    assert not list(tmp_path.glob(".out.hyperjax-*"))  # nothing left beside it


def test_a_swap_cut_off_by_kill_9_is_put_right(tmp_path, finished):
    """Between the swap's two renames the folder is missing: the next run restores it."""
    from hyperjax.studies.outputs import sibling

    config, _, before = finished
    old = copy_of(before, sibling(tmp_path / "out", ".hyperjax-old"))
    assert cli.main(["sweep", str(config), "--out", str(tmp_path / "out"), "--no-report"]) == 2
    assert not old.exists() and snapshot(tmp_path / "out") == before


def test_interrupted_figures_tune_and_bench_leave_the_previous_output(
    tmp_path, capsys, monkeypatch
):
    """Case 5 of issue 28: figures interrupted after fig1 used to replace some PNGs and keep
    the old REPORT.md, then suggest --resume, which figures does not have."""
    import hyperjax.studies.bench.cli as bench_cli
    import hyperjax.studies.figures.study as figures_study
    import hyperjax.studies.tune as tune

    def fig1_then_stop(out, horizon):
        (out / "fig1_rates.png").write_bytes(b"new")
        raise KeyboardInterrupt

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(figures_study, "figure1", fig1_then_stop)
    monkeypatch.setattr(tune, "tune", stop)
    monkeypatch.setattr(bench_cli, "_standard_rows", stop)
    runs = {
        "figures": (["figures", ROOT / "configs" / "paper.yaml"], ["fig1_rates.png", "REPORT.md"]),
        "tune": (["tune", ROOT / "configs" / "tune_delay_noise.yaml"], ["report.md"]),
    }
    for name, (argv, files) in runs.items():
        out = tmp_path / name
        out.mkdir()
        for f in files:
            (out / f).write_text(f"old {f}")
        previous = snapshot(out)
        code, err = run_cli([*argv, "--out", out, "--overwrite"], capsys)
        assert code == 130 and f"{out} is as it was before this run" in err, err
        assert "nothing of this run was kept" in err and "--resume" not in err, err
        assert snapshot(out) == previous and not list(tmp_path.glob(".*.hyperjax-*"))
    table = tmp_path / "bench.csv"
    table.write_text("case,batch\nold,1\n")
    argv = ["bench", "--quick", "--cases", "he_paper", "--out", table, "--overwrite"]
    code, err = run_cli(argv, capsys)
    assert code == 130 and f"{table} is as it was" in err, err
    assert table.read_text() == "case,batch\nold,1\n"


@pytest.mark.parametrize("command", ["worstcase", "tune", "figures"])
@pytest.mark.parametrize(
    "name,text,marker,expected",
    [(n, t, None, e) for n, t, e in READER_CASES]
    + [
        ("config is a FIFO", None, "--fifo", "is not a regular file"),
        ("config is /dev/zero", None, "--dev-zero", "is not a regular file"),
    ],
)
def test_unreadable_configs_in_every_subcommand(
    command, name, text, marker, expected, tmp_path, capsys
):
    """The one config reader of every subcommand: exit 2 with the path, never a hang."""
    path = config_path(tmp_path, text, marker)
    code, err = run_cli([command, path, "--out", tmp_path / "out"], capsys)
    assert code == 2 and expected in err and str(path) in err and "Traceback" not in err, err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- interrupts


def _sweep_process(config, out, *extra):
    env = {**os.environ, "HYPERJAX_CPU_DEVICES": "1"}
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hyperjax.cli",
            "sweep",
            str(config),
            "--out",
            str(out),
            "--no-report",
            *extra,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )


# Many small chunks of one cheap program pair, so that a signal lands between chunks.
INTERRUPTED = (
    MINI.replace("seeds: 2", "seeds: 12")
    .replace("outputs: {chunk_size: 2, traces: 0}", "outputs: {chunk_size: 1, traces: 0}")
    .replace("horizon: 0.2", "horizon: 2.0")
)


@pytest.fixture(scope="module")
def tiny_reference(tmp_path_factory):
    """A sweep of 24 one-trajectory chunks, uninterrupted: its config and results.csv bytes."""
    root = tmp_path_factory.mktemp("interrupted")
    config = root / "interrupted.yaml"
    config.write_text(INTERRUPTED)
    out = root / "out"
    assert cli.main(["sweep", str(config), "--out", str(out), "--no-report"]) == 0
    return config, (out / "results.csv").read_bytes()


def _wait_for_chunks(out: Path, count: int, proc, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if len(list((out / "chunks").glob("c*.csv"))) >= count or proc.poll() is not None:
            return
        time.sleep(0.05)


def _wait_for_numpy_import(proc, timeout=120.0):
    """Return once the process has mapped numpy's core extension, i.e. main has started and is
    importing numpy (through JAX): the start-up moment, found by an event, not a sleep."""
    maps = Path(f"/proc/{proc.pid}/maps")
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and proc.poll() is None:
        try:
            if "_multiarray_umath" in maps.read_text():
                return
        except OSError:  # the process is gone
            return
        time.sleep(0.005)


# SIGKILL mid-run, and SIGINT during start-up (where JAX's gc callback used to swallow it);
# a KeyboardInterrupt between chunks is tested in-process in tests/test_sweep.py
def test_interrupt_while_an_import_runs_exits_130_not_with_the_import_error(monkeypatch, capsys):
    """A Ctrl-C while numpy or JAX is imported reaches main as that import's error (numpy
    re-raises the KeyboardInterrupt as ImportError: seen for a SIGINT 0.1 s after start-up).
    It is reported as the interrupt it was; the same error without a Ctrl-C is not hidden."""
    import hyperjax.runtime
    from hyperjax.studies import interrupts

    def import_interrupted():
        try:
            interrupts._handler(signal.SIGINT, None)  # what the installed handler does
        except KeyboardInterrupt as exc:
            raise ImportError("numpy._core.multiarray failed to import") from exc

    monkeypatch.setattr(hyperjax.runtime, "configure_process", import_interrupted)
    try:
        assert cli.main(["validate", str(ROOT / "configs" / "default.yaml")]) == 130
    finally:
        interrupts.reset()
    err = capsys.readouterr().err
    assert "no output was being written: rerun the same command" in err, err
    assert "Traceback" not in err

    def import_broken():
        raise ImportError("numpy._core.multiarray failed to import")

    monkeypatch.setattr(hyperjax.runtime, "configure_process", import_broken)
    with pytest.raises(ImportError, match="multiarray"):
        cli.main(["validate", str(ROOT / "configs" / "default.yaml")])


def test_a_sigint_inside_an_import_is_recorded_not_raised(tmp_path, monkeypatch):
    """Raised in the middle of an import, a KeyboardInterrupt breaks the module being imported
    (JAX still imports modules at its first compilation): the handler records it there, and
    the next safe point raises it."""
    from hyperjax.studies import interrupts

    (tmp_path / "hj_sigint_mid_import.py").write_text(
        "import signal, sys\n"
        "from hyperjax.studies import interrupts\n"
        "interrupts._handler(signal.SIGINT, sys._getframe())\n"
        "IMPORTED = True\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    interrupts.reset()
    try:
        import hj_sigint_mid_import  # noqa: F401  (would fail with KeyboardInterrupt)

        assert hj_sigint_mid_import.IMPORTED and interrupts.requested()
        with pytest.raises(KeyboardInterrupt):
            interrupts.raise_if_interrupted()
        with pytest.raises(KeyboardInterrupt):  # outside an import it is raised at once
            interrupts._handler(signal.SIGINT, sys._getframe())
    finally:
        interrupts.reset()
        sys.modules.pop("hj_sigint_mid_import", None)


@pytest.mark.skipif(not hasattr(signal, "pthread_sigmask"), reason="no pthread_sigmask")
def test_hold_keeps_a_sigint_pending_until_release_raises_it():
    import threading

    from hyperjax.studies import interrupts

    previous = signal.getsignal(signal.SIGINT)
    interrupts.install()
    interrupts.reset()
    try:
        held = interrupts.hold()
        assert signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, set())
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)  # to this thread: stays pending
        assert not interrupts.requested()
        with pytest.raises(KeyboardInterrupt):
            interrupts.release(held)
        assert interrupts.requested()
        assert signal.SIGINT not in signal.pthread_sigmask(signal.SIG_BLOCK, set())
        interrupts.reset()
        interrupts.release(interrupts.hold())  # nothing pending: nothing raised
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # a SIGINT left pending is dropped
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
        signal.signal(signal.SIGINT, previous)
        interrupts.reset()


@pytest.mark.parametrize("sig,after_chunks", [(signal.SIGKILL, 2), (signal.SIGINT, 0)])
def test_kill_and_interrupt_then_resume_is_byte_identical(
    sig, after_chunks, tmp_path, tiny_reference
):
    """SIGKILL after two chunks; SIGINT during start-up, while numpy and JAX are imported
    (where a Ctrl-C used to print numpy's traceback, exit 1 or crash). Either way the resumed
    run's results.csv is byte-identical to an uninterrupted one."""
    if not after_chunks and not Path("/proc/self/maps").exists():
        pytest.skip("needs /proc/PID/maps to find the start-up moment")
    config, reference = tiny_reference
    out = tmp_path / "run"
    proc = _sweep_process(config, out)
    if after_chunks:  # chunks are staged beside the output folder until the run is done
        _wait_for_chunks(out.parent / f".{out.name}.hyperjax-partial", after_chunks, proc)
    else:
        _wait_for_numpy_import(proc)  # during start-up, before JAX has compiled anything
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    if sig == signal.SIGINT:
        assert proc.returncode == 130, err  # held until start-up is done, never finished
        assert "no output was being written" in err and "Traceback" not in err, err
    assert not (out / "results.csv").exists() or proc.returncode == 0
    assert cli.main(["sweep", str(config), "--out", str(out), "--resume", "--no-report"]) == 0
    assert (out / "results.csv").read_bytes() == reference


# ---------------------------------------------------------------- tune and figures

TUNE = (ROOT / "configs" / "tune_delay_noise.yaml").read_text()


def tune_with(section: str, key: str, value: str) -> str:
    import yaml

    data = yaml.safe_load(TUNE)
    target = data if section == "" else data[section]
    target[key] = yaml.safe_load(value)
    return yaml.safe_dump(data, sort_keys=False)


TUNE_CASES = [
    ("infinite step", tune_with("optimizer", "step", ".inf"), "optimizer.step"),
    ("noise power 1e300", tune_with("scenarios", "noise_power", "[1.0e300]"), "every rollout"),
    ("iterations 1e8", tune_with("optimizer", "iterations", "100000000"), "optimizer.iterations"),
    ("iterations true", tune_with("optimizer", "iterations", "true"), "valid integer"),
    ("step as text", tune_with("optimizer", "step", '"0.1"'), "optimizer.step"),
    ("unknown controller", tune_with("", "controller", "sliding"), "controller"),
    ("unknown integrator", tune_with("scenarios", "integrator", "rk5"), "scenarios.integrator"),
    ("unknown reduce", tune_with("objective", "reduce", "median"), "objective.reduce"),
    ("kinked metric", tune_with("objective", "metric", "max_abs_u"), "smooth metric"),
    ("negative delay", tune_with("scenarios", "delay", "[-0.05]"), "scenarios.delay[0]"),
    ("infinite horizon", tune_with("scenarios", "horizon", ".inf"), "scenarios.horizon"),
    ("x0 of the wrong length", tune_with("scenarios", "x0", "[[0.5, 0]]"), "n = 3 entries"),
    (
        "tail longer than horizon",
        tune_with("scenarios", "tail_window", "9.0"),
        "longer than the horizon",
    ),
    (
        "NaN noise power",
        tune_with("scenarios", "noise_power", "[.nan]"),
        "scenarios.noise_power[0]",
    ),
    (
        "delay longer than horizon",
        tune_with("scenarios", "delay", "[6.0]"),
        "not shorter than the horizon",
    ),
    ("duplicate seeds", tune_with("scenarios", "seeds", "[1, 1]"), "duplicate value 1"),
    ("name ..", tune_with("", "name", '".."'), "is not a folder name"),
    ("unknown parameter", tune_with("", "parameters", "[gamma]"), "parameters"),
    (
        "a sweep config",
        (ROOT / "configs" / "default.yaml").read_text(),
        "this is a sweep config; run `hyperjax sweep",
    ),
    ("not utf-8", b"\xff\xfe\x00", "not a UTF-8 text file"),
]


@pytest.mark.parametrize("name,text,expected", TUNE_CASES, ids=[c[0] for c in TUNE_CASES])
def test_bad_tune_input(name, text, expected, tmp_path, capsys):
    path = write(tmp_path, text, "tune.yaml")
    out = tmp_path / "out"
    commands = [["tune", path, "--out", out]]
    if name != "a sweep config":  # validate takes every kind of config
        commands.append(["validate", path])
    for argv in commands:
        code, err = run_cli(argv, capsys)
        assert code == 2, (name, argv[0], err)
        assert expected in err and "Traceback" not in err, (name, argv[0], err)
    assert not out.exists()


def test_tune_set_is_validated_like_the_file(tmp_path, capsys):
    path = write(tmp_path, TUNE, "tune.yaml")
    argv = ["tune", path, "--out", tmp_path / "out", "--set", "scenarios.horizon=.nan"]
    code, err = run_cli(argv, capsys)
    assert code == 2 and "scenarios.horizon (from --set)" in err, err


WORSTCASE = (ROOT / "configs" / "worstcase.yaml").read_text()


def worstcase_with(section: str, key: str, value: str) -> str:
    import yaml

    data = yaml.safe_load(WORSTCASE)
    data[section][key] = yaml.safe_load(value)
    return yaml.safe_dump(data, sort_keys=False)


# (id, config text, expected substring): refused by worstcase and validate before any work
WORSTCASE_CASES = [
    ("exponent delay past the horizon", worstcase_with("exponents", "delay", "[0.004, 30.0]"),
     "exponents.delay.1"),
    ("sampling period past the horizon",
     worstcase_with("exponents", "sampling_period", "[0.004, 30.0]"), "not shorter than"),
    ("trace_every beyond the run", worstcase_with("exponents", "trace_every", "1000000"),
     "exponents.trace_every"),
    ("v_min 5", worstcase_with("loop", "v_min", "5.0"), "loop.v_min"),
    ("restarts true", worstcase_with("search", "restarts", "true"), "search.restarts"),
    ("iterations as text", worstcase_with("search", "iterations", '"20"'), "search.iterations"),
    ("divergence bound 1e-300", worstcase_with("loop", "divergence_bound", "1.0e-300"),
     "loop.divergence_bound"),
    ("solver iterations 1e8",
     worstcase_with("loop", "solvers", "[{kind: exact, iterations: 100000000}]"),
     "is more than 256"),
]  # fmt: skip


@pytest.mark.parametrize("name,text,expected", WORSTCASE_CASES, ids=[c[0] for c in WORSTCASE_CASES])
def test_bad_worstcase_input(name, text, expected, tmp_path, capsys):
    path = write(tmp_path, text, "wc.yaml")
    out = tmp_path / "out"
    for argv in (["worstcase", path, "--out", out], ["validate", path]):
        code, err = run_cli(argv, capsys)
        assert code == 2, (name, argv[0], err)
        assert expected in err and "Traceback" not in err, (name, argv[0], err)
    assert not out.exists()


PAPER = (ROOT / "configs" / "paper.yaml").read_text()


def paper_with(section: str, key: str, value: str) -> str:
    import yaml

    data = yaml.safe_load(PAPER)
    data[section][key] = yaml.safe_load(value)
    return yaml.safe_dump(data, sort_keys=False)


# (id, config text, expected substring): refused by figures and validate before fig1 is drawn
FIGURES_CASES = [
    ("fig8 delay past the horizon", paper_with("fig8", "delay", "20.0"), "not shorter than"),
    ("horizon 0", paper_with("fig6", "horizon", "0.0"), "fig6.horizon"),
    ("horizon NaN", paper_with("fig6", "horizon", ".nan"), "fig6.horizon"),
    ("horizon negative", paper_with("fig6", "horizon", "-1.0"), "fig6.horizon"),
    ("x0 of 2 entries", paper_with("fig7", "x0", "[0.5, 0.0]"), "fig7.x0"),
    ("integrator rk45", paper_with("fig7", "integrator", "rk45"), "fig7.integrator"),
    ("NaN x0", paper_with("fig7", "x0", "[.nan, 0, 0]"), "fig7.x0[0]"),
    ("dt inf", paper_with("fig7", "dt", ".inf"), "fig7.dt"),
    ("empty seeds", paper_with("fig7", "seeds", "[]"), "fig7.seeds"),
    ("negative noise", paper_with("fig7", "noise_power", "-1.0"), "fig7.noise_power"),
]


@pytest.mark.parametrize("name,text,expected", FIGURES_CASES, ids=[c[0] for c in FIGURES_CASES])
def test_bad_figures_config(name, text, expected, tmp_path, capsys):
    path = write(tmp_path, text, "paper.yaml")
    out = tmp_path / "out"
    for argv in (["figures", path, "--out", out], ["validate", path]):
        code, err = run_cli(argv, capsys)
        assert code == 2, (name, argv[0], err)
        assert expected in err and "Traceback" not in err, (name, argv[0], err)
    assert not out.exists()


@pytest.mark.parametrize(
    "config", ["worstcase.yaml", "tune_delay_noise.yaml", "paper.yaml", "default.yaml"]
)
def test_validate_accepts_every_kind_of_config(config, capsys):
    code, err = run_cli(["validate", ROOT / "configs" / config], capsys)
    assert code == 0 and "valid" in err, err


def test_figures_scale_nan_is_refused(tmp_path, capsys):
    code, err = run_cli(["figures", "--scale", "nan", "--out", tmp_path / "o"], capsys)
    assert code == 2 and "--scale must lie in (0, 1]" in err, err


@pytest.mark.parametrize(
    "target,expected",
    [
        ("dir", "is a directory, not a config file"),
        ("sweep", "this is a sweep config; run `hyperjax sweep"),
        ("missing", "cannot read the config"),
    ],
)
def test_bad_figures_input(target, expected, tmp_path, capsys):
    path = {
        "dir": tmp_path,
        "sweep": ROOT / "configs" / "default.yaml",
        "missing": tmp_path / "nope.yaml",
    }[target]
    code, err = run_cli(["figures", path, "--out", tmp_path / "fig"], capsys)
    assert code == 2 and expected in err and "Traceback" not in err, err


def test_damaged_caches_are_recomputed_not_raised(tmp_path, capsys, finished):
    """A traces cache that is garbage or cut short, a worst-case part holding valid JSON that is
    not a part: recomputed, never a traceback, never reused."""
    from hyperjax.studies.worstcase.study import _Parts

    config, _, _ = finished
    out = tmp_path / "traced"
    argv = ["sweep", config, "--out", out, "--no-report", "--set", "outputs.traces=1"]
    assert run_cli(argv, capsys)[0] == 0
    cache = out / "chunks" / "traces.csv"
    good = cache.read_bytes()
    for damaged in (b"\x00garbage\n\xff", good[: len(good) // 2]):
        cache.write_bytes(damaged)
        code, err = run_cli([*argv, "--resume"], capsys)
        assert code == 0 and "tracing 1 example points" in err, err
        assert cache.read_bytes() == good

    parts = _Parts(tmp_path / "wc", resume=True, overwrite=False)
    for text in (b"[]", b'{"hash": "x"}', b"\xff"):
        (parts.dir / "search-x.json").write_bytes(text)
        assert parts.get("search-x", "x") is None
