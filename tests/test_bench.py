"""The benchmark harness at CI size: it runs, writes the CSV it promises, exits 0 (no timings)."""

import csv
import math

from hyperjax import bench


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
