"""The benchmark harness at CI size: it runs, writes the CSV it promises, exits 0 (no timings)."""

import csv
import inspect
import json
import math
import os
from dataclasses import asdict

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from hyperjax import cli
from hyperjax.engine.batch import simulate
from hyperjax.studies import bench


def test_quick_benchmark_writes_csv(tmp_path, capsys):
    out = tmp_path / "bench.csv"
    assert bench.main(["--quick", "--out", str(out)]) == 0
    with out.open() as fh:
        reader = csv.DictReader(fh)
        assert tuple(reader.fieldnames) == bench.COLUMNS
        rows = list(reader)
    cases = {r["case"] for r in rows}
    assert {"he_exact", "he_paper", "ft_sampled", "he_noise_delay"} <= cases
    assert {"honest_jax:hyperexponential", "naive_jax:hyperexponential"} <= cases
    assert any(c.startswith("numpy_reference:") for c in cases)
    assert {int(r["batch"]) for r in rows if r["case"] == "he_exact"} == set(bench.QUICK_SWEEP)
    for r in rows:
        assert int(r["batch"]) <= 16 and int(r["steps"]) <= 50
        tps = float(r["traj_steps_per_s"])
        assert math.isfinite(tps) and tps > 0 and float(r["ns_per_step_core"]) > 0
        assert float(r["peak_rss_mb"]) > 0 and r["date"] and "cores" in r["machine"]
        if r["section"] == "case":
            for col in ("speedup_vs_honest_jax", "speedup_vs_naive_jax", "speedup_vs_numpy"):
                assert float(r[col]) > 0
        else:
            assert r["section"] == "baseline"
    # the floor is printed and written for the standard case at its largest batch
    floors = {int(r["batch"]): r["floor_ns"] for r in rows if r["case"] == "he_exact"}
    assert float(floors[max(floors)]) > 0 and floors[min(floors)] == ""
    text = capsys.readouterr().out
    assert "traj-steps/s" in text and "arithmetic floor" in text and "per Newton it" in text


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

MEASURING = (
    "measure_case",
    "measure_naive",
    "measure_honest",
    "measure_numpy",
    "_measure_isolated",
    "_time_calls",
    "precision_study",
    "device_check",
    "scaling_rows",
)


def patch_everywhere(monkeypatch, name: str, value) -> None:
    """Replace ``name`` in every bench module holding it: each calls the name it imported."""
    modules = [m for m in vars(bench).values() if inspect.ismodule(m)]
    for module in (bench, *(m for m in modules if m.__name__.startswith(bench.__name__))):
        if hasattr(module, name):
            monkeypatch.setattr(module, name, value)


@pytest.fixture
def nothing_timed(monkeypatch, tmp_path):
    """Run in an empty tmp cwd; any measuring function called fails the test."""
    monkeypatch.chdir(tmp_path)
    for name in MEASURING:

        def refuse(*_, _name=name, **__):
            raise AssertionError(f"bench.{_name} was called: the arguments were not checked first")

        patch_everywhere(monkeypatch, name, refuse)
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
    (["--device-batch", "0"], "--device-batch", ">= 1"),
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
    patch_everywhere(
        monkeypatch, "measure_case", lambda case, b, steps, *_: fake_row(case.name, b, steps)
    )
    patch_everywhere(
        monkeypatch,
        "measure_naive",
        lambda fam, b, steps, *_: fake_row(f"naive_jax:{fam}", b, steps),
    )
    patch_everywhere(
        monkeypatch,
        "measure_honest",
        lambda fam, b, steps, *_: fake_row(f"honest_jax:{fam}", b, steps),
    )
    patch_everywhere(
        monkeypatch,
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


# ------------------------------------------------------------------ the cost model's counts


def compiled_text(fn, *args):
    return jax.jit(fn).lower(*args).compile().as_text()


def test_hlo_counts_of_a_known_function():
    """5 loop iterations of exp/log over [8, 3], a divide by a traced array, a row max."""

    def f(x, y):
        x = jax.lax.fori_loop(0, 5, lambda i, v: jnp.exp(v) * 0.5 + jnp.log(v), x)
        return x / y, jnp.max(x, axis=1)

    x, y = jnp.full((8, 3), 0.5), jnp.full((8, 3), 2.0)
    counts = bench.hlo_loop_counts(compiled_text(f, x, y), batch=8)
    assert counts.steps == 5 and counts.inner is None
    step, total = counts.step.ops, counts.total.ops
    assert step["exponential"] == 3 and step["log"] == 3 and step["multiply"] == 3
    assert total["exponential"] == 15 and total["log"] == 15
    assert total["divide"] == 3  # per trajectory: 3 elements of the [8, 3] quotient
    assert total["maximum"] == 2  # the reducer runs 3 - 1 times per row
    assert counts.total.by_class()["exp"] == 15 and counts.step.kernels >= 1


def test_hlo_counts_multiply_nested_trip_counts():
    def f(x):
        def outer(i, v):
            v = jax.lax.fori_loop(0, 3, lambda j, w: jnp.exp(-w), v)
            return jnp.log1p(v)

        return jax.lax.fori_loop(0, 7, outer, x)

    counts = bench.hlo_loop_counts(compiled_text(f, jnp.full((4, 2), 0.5)), batch=4)
    assert (counts.steps, counts.inner_trips) == (7, 3)
    assert counts.inner.ops["exponential"] == 2
    assert counts.step.ops["exponential"] == 6 and counts.step.ops["log-plus-one"] == 2
    assert counts.total.ops["exponential"] == 42
    costs = {"exp": 2.0, "log1p": 5.0}
    assert bench.floor_ns(counts.step, costs) == pytest.approx(6 * 2.0 + 2 * 5.0)


def test_op_costs_are_measured_for_every_priced_class():
    costs = bench.measure_op_costs(size=256, iterations=4, repeats=1)
    assert set(costs) == set(bench.SHOWN_CLASSES)
    assert all(math.isfinite(v) and v >= 0 for v in costs.values())


# ------------------------------------------- the honest baseline against the engine


@pytest.fixture(scope="module")
def tiny_standard_case():
    """The standard case at 8 trajectories and 20 steps (the device check's tiny size)."""
    case = bench.CASES["he_exact"]
    metrics, _ = simulate(case.config(20), bench.scenarios(case, 8))
    return metrics


def test_honest_baseline_agrees_with_the_engine(tiny_standard_case):
    """Written differently (matmuls, bisection on ln l): same trajectories to ~1e-12."""
    g = bench.cases._gains()
    out = bench.honest_batch(
        jnp.asarray(bench.initial_states(8)), g.P, g.K, g.mu, family="hyperexponential", steps=20
    )
    norm, integral, u_max, tail_max = out
    m = tiny_standard_case
    np.testing.assert_allclose(norm, m.final_norm, rtol=1e-10)
    np.testing.assert_allclose(integral, m.integral_norm2, rtol=1e-10)
    np.testing.assert_allclose(u_max, m.max_abs_u, rtol=1e-10)
    np.testing.assert_allclose(tail_max, m.tail_max_norm, rtol=1e-10)
    # inside and outside x'Px < 1 both occur (both branches of the HE law are compared)
    x0 = bench.initial_states(8)
    inside = np.einsum("bi,ij,bj->b", x0, np.asarray(g.P), x0) < 1.0
    assert inside.any() and not inside.all()


def test_device_check_on_cpu_at_a_tiny_size(tiny_standard_case, tmp_path, capsys):
    out = tmp_path / "dev.csv"
    argv = ["--device-check", "--device-batch", "8", "--device-steps", "20", "--repeats", "1"]
    assert bench.main([*argv, "--out", str(out)]) == 0
    with out.open() as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["section"] == "device_check" and int(row["batch"]) == 8
    assert float(row["traj_steps_per_s"]) > 0 and float(row["compile_s"]) >= 0
    # CPU devices report no memory stats: the process's peak RSS, said so
    assert "process peak RSS" in row["notes"]
    assert "peak memory" in capsys.readouterr().out


# ------------------------------------------------------------------ float32 study


def test_precision_study_compares_float32_with_float64():
    overrides = [
        "controllers=[hyperexponential]",
        "solvers=[{kind: exact}]",
        "simulation.horizon=0.02",
        "metrics.tail_window=0.01",
        "grid={x0: [[1.0, 0, 0], [0.5, 0, 0]], seeds: 1}",
        "outputs.chunk_size=2",
    ]
    rows, seconds = bench.precision_study(bench.PRECISION_CONFIG, overrides)
    by = {r["metric"]: r for r in rows}
    assert set(seconds) == {"float64", "float32", bench.PERTURBED}
    for metric in ("final_norm", "tail_max_norm", "integral_norm2"):
        # float32 really ran (rounding shows) and stays within its precision over 20 steps
        assert 0 < by[metric]["max_rel_err"] < 1e-4, (metric, by[metric])
        assert by[metric]["trajectories"] == 2 and by[metric]["mismatch"] == 0
        # the conditioning run moved x0 by 2^-24: a well-conditioned metric moves about as much
        assert 1e-9 < by[metric]["perturbed_max_rel_err"] < 1e-6, (metric, by[metric])
        assert by[metric]["perturbed_mismatch"] == 0
    assert any(m.startswith("first_hit_time") for m in by)


# ------------------------------------------------- CSV sections and the scaling rows


def test_csv_keeps_the_sections_a_run_did_not_produce(tmp_path):
    out = tmp_path / "bench.csv"
    bench.write_csv([{"section": "case", "case": "a"}, {"section": "baseline", "case": "b"}], out)
    bench.write_csv([{"section": "order", "case": "order:n=2"}], out)
    bench.write_csv([{"section": "case", "case": "a2"}], out)
    with out.open() as fh:
        assert [(r["section"], r["case"]) for r in csv.DictReader(fh)] == [
            ("baseline", "b"),
            ("order", "order:n=2"),
            ("case", "a2"),
        ]
    out.write_text("case,batch\nold,1\n")  # the format before sections: replaced
    bench.write_csv([{"section": "case", "case": "new"}], out)
    with out.open() as fh:
        assert [r["case"] for r in csv.DictReader(fh)] == ["new"]


def test_scaling_rows_cover_order_horizon_batch_and_dask(monkeypatch):
    seen = []

    def fake_case(case, b, steps, *_):
        seen.append((case.n, b, steps))
        return fake_row(case.name, b, steps)

    patch_everywhere(monkeypatch, "measure_case", fake_case)
    patch_everywhere(
        monkeypatch,
        "dask_chunk_overhead",
        lambda chunks, steps: fake_row("dask_chunk_overhead", 2, 10),
    )
    rows = bench.scaling_rows(quick=True, repeats=1, budget_s=1.0, isolate=False)
    sections = [r["section"] for r in rows]
    assert sections.count("order") == len(bench.QUICK_ORDERS)
    assert sections.count("horizon") == len(bench.QUICK_HORIZONS)
    assert sections.count("batch") == len(bench.QUICK_BATCHES) and sections[-1] == "dask"
    assert {n for n, _, _ in seen[: len(bench.QUICK_ORDERS)]} == set(bench.QUICK_ORDERS)
    assert [r["case"] for r in rows if r["section"] == "horizon"] == [
        f"horizon:steps={k}" for k in bench.QUICK_HORIZONS
    ]
    # the inputs axis: the chain path once, then each block form through the general path
    assert [r["case"] for r in rows if r["section"] == "inputs"] == [
        "inputs:m=1 chain n=2",
        "inputs:m=1 blocks=2",
        "inputs:m=2 blocks=1+1",
    ]


def test_block_cases_run_m_inputs_through_the_canonical_form():
    """A block case's config is the block chain with its canonical form and K [m, n]."""
    case = bench.Case("b", "hyperexponential", "exact", "blocks", n=6, blocks=(2, 2, 2))
    cfg = case.config(20)
    assert cfg.plant.m == 3 and cfg.canonical.indices == (2, 2, 2)
    sc = bench.scenarios(case, 4)
    assert sc.gains.K.shape == (4, 3, 6)
    # the worker rebuilds a Case from JSON (blocks as a list): the same config
    again = bench.Case(**json.loads(json.dumps(asdict(case))))
    assert again.config(20) == cfg


def test_chain_designs_exist_for_every_order_of_the_scaling_axis():
    for n in (8,):  # the largest order (LMIHypC is feasible for the smaller ones too)
        P, K = bench.chain_design(n)
        assert P.shape == (n, n) and K.shape == (n,)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        # the closed loop A + BK of the chain is Hurwitz
        A = np.eye(n, k=1)
        A[-1] += K
        assert np.max(np.linalg.eigvals(A).real) < 0


# ------------------------------------------------------------------ programs per study

ONE_PROGRAM = """\
name: one_program
design: {preset: paper, mu: 0.2}
controllers: [linear]
simulation: {dt: 0.001, horizon: 0.01}
grid: {x0: [[0.5, 0, 0], [1.0, 0, 0]], seeds: 1}
metrics: {tail_window: 0.005}
outputs: {chunk_size: 4, traces: 0}
"""


def test_hlo_ops_counts_the_operations_of_a_lowered_module():
    x = jnp.ones(3)
    one = jax.jit(lambda v: jnp.sin(v)).lower(x).as_text()
    three = jax.jit(lambda v: jnp.sin(jnp.cos(jnp.tanh(v)))).lower(x).as_text()
    assert bench.hlo_ops(three) - bench.hlo_ops(one) == 2
    assert bench.hlo_ops("module {\n}\n") == 0


def test_programs_section_times_each_static_combination(tmp_path, capsys):
    cfg = tmp_path / "one.yaml"
    cfg.write_text(ONE_PROGRAM)
    out = tmp_path / "programs.csv"
    assert bench.main(["--programs", str(cfg), "--quick", "--out", str(out)]) == 0
    with out.open() as fh:
        *parts, row = list(csv.DictReader(fh))
    # the standard case, then one part changed at a time: the linear law is the smallest
    labels = [label for label, _ in bench.STANDARD_PARTS]
    assert [r["case"] for r in parts] == [f"standard case: {label}" for label in labels]
    standard, ft, linear, noisy = (int(r["hlo_ops"]) for r in parts)
    assert linear < ft < standard < noisy
    assert all(r["section"] == "programs" and float(r["compile_s"]) > 0 for r in parts)
    assert (
        row["section"] == "programs"
        and row["case"] == "one_program: linear / none / lyapunov / euler"
    )
    assert int(row["steps"]) == 10 and int(row["batch"]) % jax.device_count() == 0
    assert float(row["trace_s"]) > 0 and float(row["lower_s"]) > 0 and float(row["compile_s"]) > 0
    assert int(row["hlo_ops"]) > 100 and "1 programs in one.yaml" in row["notes"]
    assert "one_program: 1 programs" in capsys.readouterr().out
    assert jax.config.jax_enable_compilation_cache  # the cache is on again afterwards


def test_programs_section_refuses_missing_configs_before_any_work(tmp_path, monkeypatch, capsys):
    assert (
        bench.main(["--programs", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "a.csv")])
        == 2
    )
    assert "no such config file" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text(ONE_PROGRAM.replace("controllers: [linear]", "controllers: [linearr]"))
    assert bench.main(["--programs", str(bad), "--out", str(tmp_path / "c.csv")]) == 2
    assert "linearr" in capsys.readouterr().err  # refused before anything compiles
    monkeypatch.chdir(tmp_path)  # no configs/ here
    assert bench.main(["--programs", "--out", str(tmp_path / "b.csv")]) == 2
    assert "no sweep config in ./configs" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.csv"))


def test_persistent_cache_off_really_compiles_after_the_cache_was_used():
    """A program the persistent cache holds is loaded outside the block and compiled inside
    it, and loaded again after it. Each call jits a new lambda: the same module, so the same
    cache entry, and no in-memory reuse. (Whether the toggle alone would do depends on how
    the process first met the cache: in a command-line process that had compiled before,
    the default study's program was loaded with the toggle alone and compiled only after
    ``reset_cache``.)"""
    from hyperjax.engine.simulator import compile_times
    from hyperjax.studies.bench.programs import persistent_cache_off

    def unrolled(x):
        for i in range(400):
            x = jnp.sin(x) * (1.0 + 1e-3 * i) + jnp.cos(x * x)
        return x

    x = jnp.arange(5.0)

    def make():
        with compile_times() as times:
            jax.jit(lambda v: unrolled(v)).lower(x).compile()
        return times

    # every executable is written, however fast this machine compiles it
    min_time = jax.config.jax_persistent_cache_min_compile_time_secs
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    try:
        make()  # compiled and written to the session's persistent cache (or loaded from it)
        outside = make()
        with persistent_cache_off():
            inside = make()
        after = make()
    finally:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", min_time)
    assert (outside.loaded, inside.loaded, after.loaded) == (1, 0, 1)
    assert inside.executables == 1 and jax.config.jax_enable_compilation_cache
