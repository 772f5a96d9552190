"""The benchmark harness at CI size: it runs, writes the CSV it promises, exits 0 (no timings)."""

import csv
import math
import os

import pytest

from hyperjax import bench, cli


def test_quick_benchmark_writes_csv(tmp_path, capsys):
    out = tmp_path / "bench.csv"
    assert bench.main(["--quick", "--out", str(out)]) == 0
    with out.open() as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames[:11]) == (
            "case",
            "batch",
            "steps",
            "compile_s",
            "run_s_median",
            "traj_steps_per_s",
            "speedup_vs_naive_jax",
            "speedup_vs_numpy",
            "peak_rss_mb",
            "device",
            "jax_version",
        )
        rows = list(reader)
    cases = {r["case"] for r in rows}
    assert {"he_exact", "he_paper", "ft_sampled", "he_noise_delay"} <= cases
    assert any(c.startswith("naive_jax:") for c in cases)
    assert any(c.startswith("numpy_reference:") for c in cases)
    assert {int(r["batch"]) for r in rows if r["case"] == "he_exact"} == set(bench.QUICK_SWEEP)
    for r in rows:
        assert int(r["batch"]) <= 16 and int(r["steps"]) <= 50
        tps = float(r["traj_steps_per_s"])
        assert math.isfinite(tps) and tps > 0
        assert float(r["peak_rss_mb"]) > 0
        if not r["case"].startswith(("naive_jax:", "numpy_reference:")):
            assert float(r["speedup_vs_naive_jax"]) > 0 and float(r["speedup_vs_numpy"]) > 0
    assert "traj-steps/s" in capsys.readouterr().out


def test_case_subset_and_bad_case(tmp_path, capsys):
    out = tmp_path / "b.csv"
    assert bench.main(["--quick", "--cases", "he_paper", "--out", str(out)]) == 0
    with out.open() as fh:
        cases = [r["case"] for r in csv.DictReader(fh)]
    assert cases[0] == "he_paper" and "he_exact" not in cases
    assert bench.main(["--quick", "--cases", "nope", "--out", str(out)]) == 2
    assert "unknown benchmark case" in capsys.readouterr().err


def test_parser_is_reusable_by_the_cli():
    import argparse

    parser = argparse.ArgumentParser()
    bench.configure_parser(parser)
    args = parser.parse_args(["--quick", "--repeats", "2", "--cases", "he_exact,batch_sweep"])
    assert args.quick and args.repeats == 2 and args.cases == "he_exact,batch_sweep"


# ------------------------------------------------- bad arguments: exit 2 before any timing

MEASURING = ("measure_case", "measure_naive", "measure_numpy", "_measure_isolated", "_time_calls")


@pytest.fixture
def nothing_timed(monkeypatch, tmp_path):
    """Run in an empty tmp cwd; any measuring function called fails the test."""
    monkeypatch.chdir(tmp_path)
    for name in MEASURING:

        def refuse(*_, _name=name, **__):
            raise AssertionError(f"bench.{_name} was called: the arguments were not checked first")

        monkeypatch.setattr(bench, name, refuse)
    return tmp_path


def csv_files(root):
    return sorted(p.relative_to(root) for p in root.rglob("*.csv"))


BAD_NUMBERS = [
    (["--max-case-seconds", "0"], "--max-case-seconds", "> 0"),
    (["--max-case-seconds", "-5"], "--max-case-seconds", "> 0"),
    (["--max-case-seconds", "nan"], "--max-case-seconds", "finite"),
    (["--max-case-seconds", "inf"], "--max-case-seconds", "finite"),
    (["--max-case-seconds", "soon"], "--max-case-seconds", "number of seconds"),
    (["--repeats", "0"], "--repeats", ">= 1"),
    (["--repeats", "-2"], "--repeats", ">= 1"),
    (["--repeats", "1.5"], "--repeats", "integer >= 1"),
    (["--naive-batch", "0"], "--naive-batch", ">= 1"),
    (["--numpy-trajectories", "0"], "--numpy-trajectories", ">= 1"),
]


@pytest.mark.parametrize("quick", [True, False], ids=["quick", "full"])
@pytest.mark.parametrize("argv,flag,needle", BAD_NUMBERS, ids=[" ".join(r[0]) for r in BAD_NUMBERS])
def test_bad_numbers_exit_2_before_timing(argv, flag, needle, quick, nothing_timed, capsys):
    out = nothing_timed / "b.csv"
    extra = ["--quick"] if quick else []
    assert bench.main([*extra, *argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "usage:" in err and f"argument {flag}" in err and needle in err, err
    assert csv_files(nothing_timed) == []


@pytest.mark.parametrize(
    "argv,flag,needle", BAD_NUMBERS[::3], ids=[r[0][0] for r in BAD_NUMBERS[::3]]
)
def test_bad_numbers_through_the_cli(argv, flag, needle, nothing_timed, capsys):
    assert cli.main(["bench", "--quick", *argv]) == 2
    err = capsys.readouterr().err
    assert f"argument {flag}" in err and needle in err, err
    assert csv_files(nothing_timed) == []


def test_out_that_is_a_folder_is_refused(nothing_timed, capsys):
    folder = nothing_timed / "results"
    folder.mkdir()
    assert bench.main(["--quick", "--out", str(folder)]) == 2
    err = capsys.readouterr().err
    assert str(folder) in err and "is a folder" in err, err
    assert csv_files(nothing_timed) == []


def test_out_below_a_file_is_refused(nothing_timed, capsys):
    blocker = nothing_timed / "results"
    blocker.write_text("not a folder\n")
    out = blocker / "sub" / "bench.csv"
    assert bench.main(["--quick", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(out) in err and f"{blocker} exists and is not a folder" in err, err
    assert blocker.read_text() == "not a folder\n" and csv_files(nothing_timed) == []


def test_full_run_default_out_is_checked_before_timing(nothing_timed, capsys):
    """A full run writes results/bench.csv by default; an unusable default is refused first."""
    (nothing_timed / "results").write_text("")
    assert cli.main(["bench", "--cases", "he_exact"]) == 2
    err = capsys.readouterr().err
    assert "results/bench.csv" in err and "not a folder" in err, err


@pytest.mark.skipif(os.geteuid() == 0, reason="root can write into a read-only folder")
def test_out_in_a_read_only_folder_is_refused(nothing_timed, capsys):
    folder = nothing_timed / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert bench.main(["--quick", "--out", str(folder / "b.csv")]) == 2
    finally:
        folder.chmod(0o755)
    err = capsys.readouterr().err
    assert str(folder / "b.csv") in err and "not writable" in err, err


def test_check_out_path_accepts_new_nested_and_existing_files(tmp_path):
    assert bench.check_out_path(tmp_path / "a" / "b" / "bench.csv") is None
    assert not (tmp_path / "a").exists()  # nothing is created by the check
    existing = tmp_path / "bench.csv"
    existing.write_text("x")
    assert bench.check_out_path(existing) is None and existing.read_text() == "x"


# ---------------------------------------------------- --quick never overwrites the full CSV


def fake_row(case, batch, steps):
    return {
        "case": case,
        "batch": batch,
        "steps": steps,
        "compile_s": 0.1,
        "run_s_median": 0.01,
        "traj_steps_per_s": batch * steps / 0.01,
        "peak_rss_mb": 100.0,
        "device": "fake",
        "jax_version": "0",
        "repeats": 1,
        "notes": "fake",
    }


@pytest.fixture
def fake_measurements(monkeypatch, tmp_path):
    """Measuring functions that return rows at once (the CSV logic is under test, not JAX)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(
        bench, "measure_case", lambda case, b, steps, *_: fake_row(case.name, b, steps)
    )
    monkeypatch.setattr(
        bench, "measure_naive", lambda fam, b, steps, *_: fake_row(f"naive_jax:{fam}", b, steps)
    )
    monkeypatch.setattr(
        bench,
        "measure_numpy",
        lambda case, m, steps: fake_row(f"numpy_reference:{case.name}", m, steps),
    )
    return tmp_path


def test_quick_without_out_leaves_the_committed_csv_alone(fake_measurements, capsys):
    committed = fake_measurements / "results" / "bench.csv"
    committed.parent.mkdir()
    content = b"case,batch\r\nhe_exact,4096\r\n# the full run's numbers\n"
    committed.write_bytes(content)
    assert bench.main(["--quick", "--cases", "he_paper"]) == 0
    assert committed.read_bytes() == content
    assert csv_files(fake_measurements) == [committed.relative_to(fake_measurements)]
    out = capsys.readouterr().out
    assert "traj-steps/s" in out and "no CSV written" in out  # the table is still printed


def test_quick_with_out_and_full_default_write_the_csv(fake_measurements):
    mine = fake_measurements / "quick.csv"
    assert bench.main(["--quick", "--cases", "he_paper", "--out", str(mine)]) == 0
    with mine.open() as fh:
        assert [r["case"] for r in csv.DictReader(fh)][0] == "he_paper"
    # a full run (isolation off: no worker processes) still writes results/bench.csv
    assert bench.main(["--cases", "he_paper", "--no-isolate", "--repeats", "1"]) == 0
    with (fake_measurements / bench.DEFAULT_OUT).open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["case"] == "he_paper" and int(rows[0]["steps"]) == bench.STEPS


def test_help_says_quick_writes_nothing(capsys):
    assert bench.main(["--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "writes no CSV unless --out is given" in text
    assert "results/bench.csv for a full run" in text
