"""Stored designs (hyperjax.studies.designs): written exactly, read back bit for bit, reused by
--resume instead of a new solve, named by a config, and certified again before any use."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import yaml

from hyperjax import cli
from hyperjax.design import lmi
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.studies.config import dump_yaml, load_config, parse_yaml
from hyperjax.studies.designs import (
    certified_design,
    design_record,
    designs_text,
    read_designs,
    stored_design,
)
from hyperjax.studies.sweep import run_sweep

# An LMI-designed sweep: 1 static combination x 2 trajectories of 20 steps, one per chunk.
LMI = """\
name: lmi
design: {lmi: hyperexponential, mu: 0.5, rate: 0.3}
controllers: [hyperexponential]
simulation: {dt: 0.01, horizon: 0.2}
grid: {x0: [[0.5, 0, 0]], seeds: 1, delay: [0, 0.02]}
metrics: {tail_window: 0.05}
outputs: {chunk_size: 1, traces: 0}
"""


# A small worst-case study and a small tune, both of an LMI design.
WORSTCASE = """\
name: wc
kind: worstcase
loop:
  design: {lmi: hyperexponential, mu: 0.5, rate: 0.3}
  controllers: [linear]
  solvers: [{kind: exact}]
  dt: 0.01
  horizon: 0.2
  tail_window: 0.1
  x0: [0.5, 0.0, 0.0]
search:
  objective: integral_norm2
  restarts: 2
  iterations: 2
  studies: [{name: x0, x0: {radius: 0.5}}]
"""
TUNE = """\
name: tiny
controller: hyperexponential
design: {lmi: hyperexponential, mu: 0.5, rate: 0.3}
parameters: [gain_scale, mu]
scenarios: {x0: [[0.5, 0.0, 0.0]], seeds: [0], noise_power: [1.0e-5], delay: [0.02],
            noise_sample_time: 0.005, dt: 0.005, horizon: 0.5, tail_window: 0.2}
objective: {metric: integral_norm2, reduce: mean}
optimizer: {iterations: 2, step: 0.1}
"""


def bits(a) -> bytes:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float64)).tobytes()


def sweep(argv, capsys) -> tuple[int, str]:
    code = cli.main([str(a) for a in argv])
    captured = capsys.readouterr()
    return code, captured.err + captured.out


def edit_P(path: Path, change) -> None:
    """Rewrite the first design's P of a designs file through ``change(P) -> P``."""
    head = "".join(line for line in path.read_text().splitlines(True) if line.startswith("#"))
    data = yaml.safe_load(path.read_text())
    data["designs"][0]["P"] = change(np.asarray(data["designs"][0]["P"])).tolist()
    path.write_text(head + dump_yaml(data))


@pytest.fixture(scope="module")
def lmi_run(tmp_path_factory):
    """A finished LMI sweep: (config path, output folder, results.csv bytes, designs bytes)."""
    root = tmp_path_factory.mktemp("lmi")
    config = root / "lmi.yaml"
    config.write_text(LMI)
    out = root / "out"
    assert cli.main(["sweep", str(config), "--out", str(out), "--no-report"]) == 0
    return config, out, (out / "results.csv").read_bytes(), (out / "designs.yaml").read_bytes()


def test_floats_read_back_bit_for_bit(tmp_path):
    nasty = [1 / 3, 2 / 3 * 1e-300, 1.7976931348623157e308, 5e-324, -0.0, 0.1 + 0.2, 1e22, -7e-8]
    text = dump_yaml({"kind": "designs", "P": [nasty, nasty[::-1]]})
    back, _ = parse_yaml(text)
    assert bits(back["P"]) == bits([nasty, nasty[::-1]])


def test_an_lmi_design_round_trips_exactly(tmp_path):
    d = lmi.design_hyperexponential(3, 0.5, 0.3)
    path = tmp_path / "designs.yaml"
    path.write_text(designs_text([("he", d)], blocks=None, config_hash="abc"))
    stored = read_designs(path)
    (e,) = stored.entries
    assert (e.label, e.kind, e.mu, e.rate, stored.config_hash) == (
        "he",
        d.rate_kind,
        0.5,
        0.3,
        "abc",
    )
    assert bits(e.P) == bits(d.P) and bits(e.K) == bits(d.K)
    again = stored_design(e, blocks=None, n=3, source=str(path))
    assert bits(again.P) == bits(d.P) and bits(again.K) == bits(d.K)
    # the certificate's margins are recorded, and recomputed the same from the same bits
    rec = yaml.safe_load(path.read_text())["designs"][0]["certificate"]
    assert rec["hyperexponential_rate"] == again.certificate.hyperexponential_rate
    assert rec["P_min_eig"] == again.certificate.P_min_eig


def test_a_block_design_needs_its_plant(tmp_path):
    """K [m, n] of a plant of m inputs: certified with its blocks, refused for one chain."""
    d = lmi.design_hyperexponential(4, 0.5, 0.1, blocks=(2, 2))
    e = read_designs(
        _written(tmp_path, designs_text([("mimo", d)], blocks=(2, 2), config_hash="x"))
    ).entries[0]
    assert bits(stored_design(e, blocks=(2, 2), n=4, source="f").K) == bits(d.K)
    with pytest.raises(Exception, match="one input: K must be"):
        stored_design(e, blocks=None, n=4, source="f")
    with pytest.raises(Exception, match="the plant needs \\[3, 3\\]"):
        stored_design(e, blocks=(2, 1), n=3, source="f")


def _written(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "designs.yaml"
    path.write_text(text)
    return path


def test_a_sweep_writes_the_designs_it_used(lmi_run):
    _, out, _, stored = lmi_run
    assert (out / "chunks" / "designs.yaml").read_bytes() == stored  # what --resume reads
    header = (out / "chunks" / "c000-00000.csv").read_text().splitlines()[0]
    assert " designs=" in header  # every chunk names the gains it was computed with
    (e,) = read_designs(out / "designs.yaml").entries
    assert e.label == "hyperexponential mu=0.5" and e.kind == "hyperexponential"


def test_a_config_naming_the_stored_file_gives_the_same_results(lmi_run, tmp_path, capsys):
    _, out, results, _ = lmi_run
    for design in (
        f"{{stored: {out / 'designs.yaml'}}}",
        f"{{stored: {out / 'designs.yaml'}, entry: 'hyperexponential mu=0.5'}}",
    ):
        config = tmp_path / "again.yaml"
        config.write_text(LMI.replace("{lmi: hyperexponential, mu: 0.5, rate: 0.3}", design))
        again = tmp_path / "again"
        code, err = sweep(["sweep", config, "--out", again, "--no-report", "--overwrite"], capsys)
        assert code == 0, err
        assert (again / "results.csv").read_bytes() == results
        P = read_designs(out / "designs.yaml").entries[0].P
        assert bits(read_designs(again / "designs.yaml").entries[0].P) == bits(P)
        resolved = (again / "config.resolved.yaml").read_text()
        assert "stored" not in resolved and "P:" in resolved  # self-contained: no path to it


def test_a_given_design_equals_the_preset_bit_for_bit(tmp_path, capsys):
    base = LMI.replace("{lmi: hyperexponential, mu: 0.5, rate: 0.3}", "{preset: paper, mu: 0.2}")
    given = LMI.replace(
        "{lmi: hyperexponential, mu: 0.5, rate: 0.3}",
        f"{{name: paper mu=0.2, P: {PAPER_P.tolist()}, K: {PAPER_K.tolist()}, mu: 0.2}}",
    )
    tables = []
    for i, text in enumerate((base, given)):
        config = tmp_path / f"c{i}.yaml"
        config.write_text(text)
        code, err = sweep(["sweep", config, "--out", tmp_path / f"o{i}", "--no-report"], capsys)
        assert code == 0, err
        tables.append((tmp_path / f"o{i}" / "results.csv").read_bytes())
    assert tables[0] == tables[1]
    # each run's stored design is a design source in turn (a given design's rate is its FT rate)
    for i in (0, 1):
        stored = tmp_path / f"o{i}" / "designs.yaml"
        again = tmp_path / f"s{i}.yaml"
        again.write_text(base.replace("{preset: paper, mu: 0.2}", f"{{stored: {stored}}}"))
        code, err = sweep(["sweep", again, "--out", tmp_path / f"r{i}", "--no-report"], capsys)
        assert code == 0, err
        assert (tmp_path / f"r{i}" / "results.csv").read_bytes() == tables[0]


def _resume_copy(lmi_run, tmp_path) -> Path:
    """A copy of the finished LMI run with one chunk file missing (as if interrupted)."""
    import shutil

    _, out, _, _ = lmi_run
    copy = tmp_path / "out"
    shutil.copytree(out, copy)
    (copy / "chunks" / "c000-00001.csv").unlink()
    return copy


def test_resume_reuses_the_stored_design_not_a_new_solve(lmi_run, tmp_path, capsys, monkeypatch):
    """The solver now returns a P 1e-7 away (another machine): --resume keeps the stored one."""
    config, _, results, stored = lmi_run
    solve = lmi.design_hyperexponential

    def other_machine(*args, **kwargs):
        d = solve(*args, **kwargs)
        return dataclasses.replace(d, P=d.P * (1 + 1e-7))

    monkeypatch.setattr(lmi, "design_hyperexponential", other_machine)
    out = _resume_copy(lmi_run, tmp_path)
    code, err = sweep(["sweep", config, "--out", out, "--no-report", "--resume"], capsys)
    assert code == 0, err
    assert "reusing the 1 stored designs" in err and "1 chunks computed, 1 reused" in err
    assert (out / "results.csv").read_bytes() == results
    assert (out / "designs.yaml").read_bytes() == stored
    # without --resume the new solve is what runs: the stub above did take effect
    code, err = sweep(["sweep", config, "--out", out, "--no-report", "--overwrite"], capsys)
    assert code == 0, err
    assert (out / "designs.yaml").read_bytes() != stored
    assert (out / "results.csv").read_bytes() != results


def test_resume_uses_the_stored_P_after_an_edit_within_its_certificate(lmi_run, tmp_path, capsys):
    """A stored P changed in its last digits (still certified) is what a resumed run uses;
    the chunks of the old P are not reused with it (their design digest differs)."""
    config, _, results, _ = lmi_run
    out = _resume_copy(lmi_run, tmp_path)
    edit_P(out / "chunks" / "designs.yaml", lambda P: P * (1 + 2**-40))
    edited = (out / "chunks" / "designs.yaml").read_bytes()
    code, err = sweep(["sweep", config, "--out", out, "--no-report", "--resume"], capsys)
    assert code == 0, err
    assert "2 chunks computed, 0 reused" in err  # no chunk of the old P mixed in
    assert (out / "designs.yaml").read_bytes() == edited
    e = read_designs(out / "chunks" / "designs.yaml").entries[0]
    run_sweep(
        load_config(config),
        tmp_path / "direct",
        design=[stored_design(e, blocks=None, n=3, source="edited")],
        log=lambda _: None,
    )
    assert (out / "results.csv").read_bytes() == (tmp_path / "direct" / "results.csv").read_bytes()
    assert (out / "results.csv").read_bytes() != results  # the edit is visible in the metrics


@pytest.mark.parametrize(
    "tamper,expected",
    [
        (lambda P: -P, "P > 0 fails"),
        (lambda P: P * np.array([[1, 1, 1], [1, 1, 1], [1, 1, 50]]), "certificate fails"),
        (lambda P: P[:2, :2], "P is [2, 2], but the plant needs [3, 3]"),
    ],
    ids=["negated", "no longer a Lyapunov matrix", "wrong order"],
)
def test_a_tampered_stored_design_is_refused(lmi_run, tmp_path, capsys, tamper, expected):
    config, _, _, _ = lmi_run
    out = _resume_copy(lmi_run, tmp_path)
    edit_P(out / "chunks" / "designs.yaml", tamper)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    code, err = sweep(["sweep", config, "--out", out, "--no-report", "--resume"], capsys)
    assert code == 2, err
    assert "the stored design 'hyperexponential mu=0.5' is refused" in err and expected in err
    assert "Rerun with --overwrite" in err and "Traceback" not in err
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # the same file named by a config is refused too, before anything runs
    named = tmp_path / "named.yaml"
    named.write_text(
        LMI.replace(
            "{lmi: hyperexponential, mu: 0.5, rate: 0.3}",
            f"{{stored: {out / 'chunks' / 'designs.yaml'}}}",
        )
    )
    code, err = sweep(["validate", named], capsys)
    assert code == 2 and "design.stored (line 2)" in err and expected in err, err


def test_a_stored_design_must_still_meet_its_rate(lmi_run, tmp_path, capsys):
    _, out, _, _ = lmi_run
    path = tmp_path / "designs.yaml"
    path.write_text((out / "designs.yaml").read_text().replace("rate: 0.3\n", "rate: 3.0\n"))
    named = tmp_path / "named.yaml"
    named.write_text(
        LMI.replace("{lmi: hyperexponential, mu: 0.5, rate: 0.3}", f"{{stored: {path}}}")
    )
    code, err = sweep(["validate", named], capsys)
    assert code == 2 and "the design claims rate 3.0, its certified rate is 0.37" in err, err


def test_stored_entry_and_mu_are_checked(lmi_run, tmp_path, capsys):
    _, out, _, _ = lmi_run
    cases = [
        ("{stored: %s, entry: nope}", "no design labelled 'nope'; it holds 'hyperexponential"),
        ("{stored: %s, mu: 0.2}", "mu = [0.2] but the stored designs have mu = [0.5]"),
        ("{stored: %s, rate: 0.3}", "rate applies only to an LMI design, not to a stored design"),
    ]
    for design, expected in cases:
        named = tmp_path / "named.yaml"
        text = design % (out / "designs.yaml")
        named.write_text(LMI.replace("{lmi: hyperexponential, mu: 0.5, rate: 0.3}", text))
        code, err = sweep(["validate", named], capsys)
        assert code == 2 and expected in err, (design, err)


def test_certified_design_checks_the_fixed_time_inequality_when_nu_is_given():
    d = certified_design(PAPER_P, PAPER_K, 0.2)
    assert d.certificate.valid and bits(d.P) == bits(PAPER_P)
    assert d.certificate.fixed_time_min_eig is None
    with_nu = certified_design(PAPER_P, PAPER_K, 0.2, nu=0.5)
    assert with_nu.certificate.fixed_time_min_eig > 0 and with_nu.nu == 0.5


def test_design_record_is_plain_data():
    d = lmi.design_hyperexponential(3, 0.5, 0.3)
    rec = design_record("x", d)
    assert yaml.safe_load(dump_yaml(rec))["P"] == rec["P"]


def _other_machine(monkeypatch):
    """From now on the HE LMI returns a P 1e-7 away, as on another machine."""
    solve = lmi.design_hyperexponential

    def other(*args, **kwargs):
        d = solve(*args, **kwargs)
        return dataclasses.replace(d, P=d.P * (1 + 1e-7))

    monkeypatch.setattr(lmi, "design_hyperexponential", other)


def test_worstcase_stores_its_design_and_resumes_with_it(tmp_path, capsys, monkeypatch):
    config, out = tmp_path / "wc.yaml", tmp_path / "out"
    config.write_text(WORSTCASE)
    code, err = sweep(["worstcase", config, "--out", out], capsys)
    assert code == 0, err
    stored = (out / "designs.yaml").read_bytes()
    assert (out / "parts" / "designs.yaml").read_bytes() == stored
    search = (out / "search.csv").read_bytes()
    _other_machine(monkeypatch)
    code, err = sweep(["worstcase", config, "--out", out, "--resume"], capsys)
    assert code == 0, err
    assert "reusing the 1 stored designs" in err and "kept from the earlier run" in err
    assert (out / "designs.yaml").read_bytes() == stored
    assert (out / "search.csv").read_bytes() == search
    # a change outside the loop section keeps the stored design too
    argv = ["worstcase", config, "--out", out, "--resume", "--set", "search.restarts=3"]
    code, err = sweep(argv, capsys)
    assert code == 0 and "reusing the 1 stored designs" in err, err
    assert (out / "designs.yaml").read_bytes() == stored


def test_tune_stores_its_design_and_resumes_with_it(tmp_path, capsys, monkeypatch):
    import hyperjax.studies.tune as tune

    config = tmp_path / "tune.yaml"
    config.write_text(TUNE)
    out = tmp_path / "out"
    tune._design_cached.cache_clear()
    code, err = sweep(["tune", config, "--out", out], capsys)
    assert code == 0, err
    stored = (out / "designs.yaml").read_bytes()
    assert (out / "steps" / "designs.yaml").read_bytes() == stored
    history = (out / "history.csv").read_bytes()
    _other_machine(monkeypatch)
    tune._design_cached.cache_clear()  # the next solve is the other machine's
    code, err = sweep(["tune", config, "--out", out, "--resume"], capsys)
    assert code == 0, err
    assert "reusing the 1 stored designs" in err and "continuing after iteration" in err
    assert (out / "designs.yaml").read_bytes() == stored
    assert (out / "history.csv").read_bytes() == history
    tune._design_cached.cache_clear()


def test_a_resumed_run_names_its_designs_as_the_uninterrupted_run_did(lmi_run, tmp_path):
    """--resume reuses the stored designs under the names they were made with, so the resumed
    report reads as the uninterrupted one (not as a design read from a staging folder)."""
    from hyperjax.studies.config import config_hash
    from hyperjax.studies.designs import read_designs, reused_designs

    config, out, _, _ = lmi_run
    stored = read_designs(out / "designs.yaml")
    cfg = load_config(config)
    labels = [e.label for e in stored.entries]
    reused, _ = reused_designs(
        out / "designs.yaml",
        config_hash(cfg),
        labels,
        blocks=None,
        n=cfg.plant.n,
        nus=[None] * len(labels),
        log=lambda *_: None,
    )
    assert [d.name for d in reused] == [e.name for e in stored.entries]
    assert all(not d.name.startswith("stored") for d in reused)
