"""Tests of hyperjax.studies.sweep: expansion, tables, atomic chunk files, resume and "
"determinism."""

import importlib.util
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from sweep_fixtures import CSVS, TINY

import hyperjax.studies.sweep as sweep  # noqa: I001
from hyperjax.engine.metrics import DEGRADATION_METRICS
from hyperjax.studies import io as hio
from hyperjax.studies import plan as hplan
from hyperjax.studies.config import load_config
from hyperjax.studies.io import write_atomic
from hyperjax.studies.plan import plan
from hyperjax.studies.stats import degradation, summarize
from hyperjax.studies.sweep import run_sweep

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def tiny(tmp_path):
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def quiet(_msg):
    pass


def run(cfg_path, out, **kw):
    cfg = load_config(cfg_path, kw.pop("overrides", ()))
    return run_sweep(cfg, out, progress=False, log=quiet, **kw)


def csv_bytes(out):
    return {name: (Path(out) / name).read_bytes() for name in CSVS}


# ---------------------------------------------------------------- plan


def test_plan_expands_static_combinations_and_grids(tiny):
    p = plan(load_config(tiny))
    labels = [c.label for c in p.combos]
    assert labels == [
        "linear / none / lyapunov / euler",
        "finite_time / exact / lyapunov / euler",
        "finite_time / paper (1 STEP) / lyapunov / euler",
        "hyperexponential / exact / lyapunov / euler",
        "hyperexponential / paper (1 STEP) / lyapunov / euler",
    ]
    sizes = [len(t) for t in p.tables]
    assert sizes == [32, 32, 64, 32, 64]  # Vmin is crossed in only for the paper solver
    assert p.trajectories == 224
    assert all(c.rollout.max_delay_steps == 10 and c.rollout.noise for c in p.combos)
    assert all(c.rollout.steps == 200 and c.rollout.tail_steps == 50 for c in p.combos)
    # chunks cover every row once, in order
    for c, table in enumerate(p.tables):
        spans = [(start, stop) for cc, _, start, stop in p.chunks if cc == c]
        assert spans[0][0] == 0 and spans[-1][1] == len(table)
        assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))
    t = p.tables[2]
    assert set(t["v_min"]) == {1e-6, 1e-9}
    assert set(t["delay"]) == {0.0, 0.01} and set(t["delay_steps"]) == {0, 10}
    assert set(t["sampling_period"]) == {0.001, 0.01} and set(t["sample_steps"]) == {1, 10}
    assert p.tables[0]["v_min"].isna().all() and (p.tables[0]["solver"] == "none").all()


def test_plan_without_noise_or_delay_is_static_minimal(tiny):
    cfg = load_config(
        tiny,
        [
            "grid.noise_power=[0]",
            "grid.delay=[0]",
            "controllers=[finite_time]",
            "simulation.sampling=[lyapunov, zoh]",
            "solvers.1.steps_per_update=[1, 3]",
        ],
    )
    p = plan(cfg)
    assert [c.rollout.noise for c in p.combos] == [False] * len(p.combos)
    assert [c.rollout.max_delay_steps for c in p.combos] == [0] * len(p.combos)
    assert len(p.combos) == (1 + 2) * 2  # (exact + paper x 2 STEP counts) x 2 sampling modes


def test_example_points():
    cfg = load_config(ROOT / "configs" / "default.yaml")
    points = sweep.example_points(cfg)
    assert points[0] == (
        "unperturbed",
        {
            "noise_power": 0.0,
            "noise_sample_time": 0.001,
            "delay": 0.0,
            "sampling_period": 0.001,
            "v_min": 1e-6,
        },
    )
    assert points[1][1]["noise_power"] == 1e-4 and points[2][1]["delay"] == 0.05
    assert len(points) == cfg.outputs.traces


# ---------------------------------------------------------------- tables (no simulation)


def synthetic_results():
    """Two controllers, a noise axis and a paper-solver Vmin axis; one diverged trajectory."""
    rows = []
    for ctrl, scale in (("finite_time", 2.0), ("hyperexponential", 1.0)):
        for solver, v_mins in (("exact", [np.nan]), ("paper", [1e-9, 1e-6])):
            for v_min in v_mins:
                for noise in (0.0, 1e-5):
                    for seed in range(3):
                        value = scale * (1 + 10 * noise / 1e-5) * (1 + (v_min == 1e-6)) * (1 + seed)
                        rows.append(
                            {
                                "controller": ctrl,
                                "solver_spec": 0 if solver == "exact" else 1,
                                "solver": solver,
                                "iterations": 4 if solver == "exact" else pd.NA,
                                "steps_per_update": 1 if solver == "paper" else pd.NA,
                                "v_min": v_min,
                                "sampling": "lyapunov",
                                "integrator": "euler",
                                "noise_power": noise,
                                "noise_sample_time": 0.001,
                                "noise_hold_steps": 1,
                                "delay": 0.0,
                                "delay_steps": 0,
                                "sampling_period": 0.001,
                                "sample_steps": 1,
                                "x0_index": 0,
                                "seed": seed,
                                **{m: value for m in DEGRADATION_METRICS},
                                "diverged": False,
                                "divergence_time": np.inf,
                            }
                        )
    df = pd.DataFrame(rows)
    for col in ("solver_spec", "iterations", "steps_per_update"):
        df[col] = df[col].astype("Int64")
    # one diverged FT trajectory with a huge value: must be counted, not used
    bad = (
        (df.controller == "finite_time")
        & (df.solver == "exact")
        & (df.noise_power > 0)
        & (df.seed == 2)
    )
    df.loc[bad, "diverged"] = True
    df.loc[bad, "tail_rms_norm"] = 1e30
    return df


def test_summary_excludes_diverged_from_statistics():
    s = summarize(synthetic_results())
    row = s[(s.controller == "finite_time") & (s.solver == "exact") & (s.noise_power > 0)].iloc[0]
    assert (row.n_trajectories, row.n_diverged) == (3, 1)
    assert row.tail_rms_norm_max == pytest.approx(2.0 * 11 * 2)  # seeds 0, 1 only
    assert row.tail_rms_norm_median == pytest.approx(2.0 * 11 * 1.5)
    assert len(s) == 2 * (2 + 4)


def test_degradation_relative_and_he_over_ft():
    d = degradation(synthetic_results())
    assert set(d.axis) == {"noise_power", "v_min"}
    m = d[(d.metric == "tail_rms_norm") & (d.axis == "noise_power") & (d.solver == "paper")]
    he = m[(m.controller == "hyperexponential") & (m.level > 0)].iloc[0]
    ft = m[(m.controller == "finite_time") & (m.level > 0)].iloc[0]
    assert he.v_min == 1e-9  # other axes at baseline: the smallest Vmin
    assert he.relative == pytest.approx(11.0) and ft.relative == pytest.approx(11.0)
    assert he.vs_finite_time == pytest.approx(0.5)
    # the diverged trajectory is excluded from the exact-solver FT median and counted
    ex = d[
        (d.metric == "tail_rms_norm")
        & (d.axis == "noise_power")
        & (d.solver == "exact")
        & (d.controller == "finite_time")
        & (d.level > 0)
    ].iloc[0]
    assert ex.n_diverged == 1 and ex["median"] == pytest.approx(2.0 * 11 * 1.5)
    # the Vmin axis exists only for the paper solver; baseline Vmin = 1e-9
    v = d[(d.axis == "v_min") & (d.metric == "max_abs_u") & (d.controller == "hyperexponential")]
    assert list(v.level) == [1e-9, 1e-6] and list(v.relative) == pytest.approx([1.0, 2.0])
    assert (v.solver == "paper").all()


def test_medians_both_at_numerical_zero_have_no_he_over_ft_ratio():
    """HE and FT tails both below 1e-30 (|x| at numerical zero) give no HE/FT ratio: 1e-80
    over 1e-83 is rounding, and the report's sentence says so instead of 0.001x; a state
    norm above the threshold, and metrics of u, keep their ratio."""
    from hyperjax.studies.report import _he_ft_sentence, he_ft_table

    df = synthetic_results()
    at_zero = df.noise_power > 0  # the perturbed level converges exactly for both controllers
    for m in ("tail_rms_norm", "tail_max_norm"):
        df.loc[at_zero, m] *= np.where(df.loc[at_zero, "controller"] == "finite_time", 1e-80, 1e-83)
    d = degradation(df)
    at = d[(d.axis == "noise_power") & (d.level > 0) & (d.controller == "hyperexponential")]
    for m in ("tail_rms_norm", "tail_max_norm"):
        assert at[at.metric == m].vs_finite_time.isna().all(), m
    assert at[at.metric == "max_abs_u"].vs_finite_time.notna().all()
    sentence = _he_ft_sentence(d, "noise_power", {})
    assert "both at numerical zero" in sentence and "0.001" not in sentence
    assert "n/a: both at 0" in he_ft_table(d)
    # one controller above the threshold: the ratio stands
    df.loc[at_zero & (df.controller == "finite_time"), "tail_rms_norm"] = 1e-3
    d = degradation(df)
    row = d[
        (d.axis == "noise_power")
        & (d.level > 0)
        & (d.controller == "hyperexponential")
        & (d.metric == "tail_rms_norm")
    ]
    assert row.vs_finite_time.notna().all()
    # HE at numerical zero at the level and unperturbed (1e-80 over 1e-83): no growth figure
    he = df.controller == "hyperexponential"
    df.loc[he & ~at_zero, "tail_rms_norm"] *= 1e-80
    d = degradation(df)
    at = d[(d.axis == "noise_power") & (d.metric == "tail_rms_norm") & (d.level > 0)]
    assert at[at.controller == "hyperexponential"].relative.isna().all()
    assert at[at.controller == "finite_time"].relative.notna().all()
    assert "HE at - (both at numerical zero)" in _he_ft_sentence(d, "noise_power", {})


def test_he_ft_sentence_says_why_a_growth_is_missing():
    """Every HE run at the worst level diverged: no median there, and the sentence says so
    (not that the unperturbed median is missing)."""
    from hyperjax.studies.report import _he_ft_sentence

    df = synthetic_results()
    df.loc[(df.controller == "hyperexponential") & (df.noise_power > 0), "diverged"] = True
    sentence = _he_ft_sentence(degradation(df), "noise_power", {})
    assert "HE at - (every run at this level diverged)" in sentence
    assert "FT at 11.0x its unperturbed value" in sentence


def test_steps_per_update_baseline_is_the_largest():
    df = synthetic_results()
    df = df[df.solver == "paper"].copy()
    more = df.copy()
    more["steps_per_update"] = pd.array([4] * len(more), dtype="Int64")
    more["tail_rms_norm"] = more["tail_rms_norm"] / 2
    d = degradation(pd.concat([df, more], ignore_index=True))
    s = d[
        (d.axis == "steps_per_update")
        & (d.metric == "tail_rms_norm")
        & (d.controller == "finite_time")
    ]
    assert list(s.level) == [4.0, 1.0]
    assert list(s.relative) == pytest.approx([1.0, 2.0])


# ---------------------------------------------------------------- files


def test_write_atomic_replaces_or_keeps(tmp_path, monkeypatch):
    path = tmp_path / "sub" / "f.csv"
    write_atomic(path, "old\n")
    assert path.read_text() == "old\n" and oct(path.stat().st_mode & 0o777) != "0o600"

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(hio.os, "replace", boom)
    with pytest.raises(OSError):
        write_atomic(path, "new\n")
    assert path.read_text() == "old\n"
    assert [p.name for p in path.parent.iterdir()] == ["f.csv"]  # no temporary left behind


def test_sweep_outputs_resume_and_determinism(tiny, tmp_path, monkeypatch):
    full = run(tiny, tmp_path / "full")
    assert full.computed_chunks == len(full.plan.chunks) and full.reused_chunks == 0
    # one row of compile and run seconds per combination, in chunks/environment.yaml too
    assert [(r["combination"], r["trajectories"]) for r in full.programs] == [
        (combo.label, len(table))
        for combo, table in zip(full.plan.combos, full.plan.tables, strict=True)
    ]
    env = yaml.safe_load((tmp_path / "full" / "chunks" / "environment.yaml").read_text())
    assert env["programs"] == full.programs
    assert set(env["example_traces"]) == {"seconds", "making_programs_s", "loaded_from_cache"}
    assert env["example_traces"]["seconds"] >= env["example_traces"]["making_programs_s"] >= 0
    assert all(r[k] >= 0 for r in full.programs for k in ("trace_s", "compile_s", "run_s"))
    res = pd.read_csv(tmp_path / "full" / "results.csv")
    assert len(res) == full.plan.trajectories
    for col in (
        "controller",
        "solver",
        "v_min",
        "steps_per_update",
        "sampling",
        "integrator",
        "noise_power",
        "noise_sample_time",
        "noise_hold_steps",
        "delay",
        "delay_steps",
        "sampling_period",
        "sample_steps",
        "x0_1",
        "seed",
        "tail_rms_norm",
        "max_abs_u",
        "first_hit_time_0.01",
        "diverged",
    ):
        assert col in res.columns, col
    header = (tmp_path / "full" / "chunks" / "c000-00000.csv").read_text().split("\n")[0]
    assert re.fullmatch(
        r"# hyperjax-chunk hash=[0-9a-f]{16} designs=[0-9a-f]{16} combo=0 chunk=0 rows=16 "
        r"sha256=[0-9a-f]{16}",
        header,
    )

    # interrupted run: simulate raises on its 4th call; the 3 finished chunks are kept
    calls = {"n": 0}
    real = hplan.simulate

    def flaky(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(hplan, "simulate", flaky)
    with pytest.raises(KeyboardInterrupt):
        run(tiny, tmp_path / "cut")
    kept = sorted(p.name for p in (tmp_path / "cut" / "chunks").glob("c*.csv"))
    assert kept == ["c000-00000.csv", "c000-00001.csv", "c001-00000.csv"]  # 2 chunks of 16 each
    assert not (tmp_path / "cut" / "results.csv").exists()
    assert not list((tmp_path / "cut" / "chunks").glob(".*tmp"))

    # resume: only the missing chunks run, and the files equal the uninterrupted ones
    calls["n"] = -1000
    resumed = run(tiny, tmp_path / "cut", resume=True)
    assert resumed.reused_chunks == 3
    assert resumed.computed_chunks == len(resumed.plan.chunks) - 3
    assert csv_bytes(tmp_path / "cut") == csv_bytes(tmp_path / "full")

    # a deleted chunk is recomputed alone
    (tmp_path / "cut" / "chunks" / "c002-00003.csv").unlink()
    again = run(tiny, tmp_path / "cut", resume=True)
    assert again.computed_chunks == 1
    assert [r["combination"] for r in again.programs] == [again.plan.combos[2].label]
    assert run(tiny, tmp_path / "cut", resume=True).programs == []  # nothing ran
    assert csv_bytes(tmp_path / "cut") == csv_bytes(tmp_path / "full")

    # determinism: a fresh run gives the same bytes
    fresh = run(tiny, tmp_path / "fresh")
    assert csv_bytes(tmp_path / "fresh") == csv_bytes(tmp_path / "full")
    assert fresh.computed_chunks == len(fresh.plan.chunks)

    # a changed config does not reuse stale chunks (hash mismatch)
    changed = run(tiny, tmp_path / "cut", resume=True, overrides=["grid.seeds=[0, 7]"])
    assert changed.reused_chunks == 0
    assert set(pd.read_csv(tmp_path / "cut" / "results.csv")["seed"]) == {0, 7}


def test_float32_precision_runs(tiny, tmp_path):
    out = run(
        tiny,
        tmp_path / "f32",
        overrides=[
            "simulation.precision=float32",
            "outputs.traces=0",
            "controllers=[hyperexponential]",
            "solvers=[{kind: exact}]",
        ],
    )
    r = out.results
    assert np.isfinite(r["tail_rms_norm"]).all()
    assert (r["final_norm"] > 0).all()


def test_run_all_combined_report(tiny, tmp_path):
    spec = importlib.util.spec_from_file_location("run_all", ROOT / "sweeps" / "run_all.py")
    run_all = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(run_all)
    other = tmp_path / "tiny_b.yaml"
    other.write_text(TINY.replace("name: tiny", "name: tiny_b"))
    root = tmp_path / "studies"
    # fewer axes and no traces (same compiled programs): a quicker report
    sets = ["outputs.traces=0", "grid.sampling_period=[0.001]", "grid.v_min=[1.0e-6]"]
    args = [str(tiny), str(other), "--out-root", str(root)] + [f"--set={s}" for s in sets]
    assert run_all.main(args) == 0
    report = (root / "combined" / "report.md").read_text()
    assert "## tiny" in report and "## tiny_b" in report
    for target in re.findall(r"\]\(([^)]+)\)", report):
        assert (root / "combined" / target).resolve().exists(), target
    combined = pd.read_csv(root / "combined" / "degradation.csv")
    assert set(combined["study"]) == {"tiny", "tiny_b"}
    assert (root / "combined" / "he_over_ft.png").stat().st_size > 0


@pytest.mark.parametrize("error", [KeyboardInterrupt, OSError])
def test_write_atomic_leaves_no_temporary_after_an_interrupted_write(tmp_path, monkeypatch, error):
    path = tmp_path / "f.csv"
    write_atomic(path, "old\n")

    def cut(fd):
        raise error("interrupted")  # Ctrl-C (or a failing disk) while the data is flushed

    monkeypatch.setattr(hio.os, "fsync", cut)
    with pytest.raises(error):
        write_atomic(path, "new\n")
    assert path.read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["f.csv"]


def test_sampling_margin_bisects_the_linear_loops_zoh_stability_limit():
    """The explicit linear loop's margin against the closed form: the spectral radius of the
    held-input discrete loop Ad + Bd K reaches 1 at h* (0.6416 s for the paper's K); over a
    100 s horizon the amplitude-threshold margin lies within 0.03 s below it."""
    from hyperjax.analysis.margins import linear_sampling_limit
    from hyperjax.core.canonical import block_chain
    from hyperjax.core.ilf import make_gains
    from hyperjax.design.presets import PAPER_K, PAPER_P
    from hyperjax.engine.rollout import RolloutConfig

    A, B = block_chain((3,))
    h_star = linear_sampling_limit(A, B, PAPER_K)
    dt = 0.01
    cfg = RolloutConfig(
        n=3,
        controller="linear",
        sampling="zoh",
        integrator="exact",
        dt=dt,
        steps=10000,
        tail_steps=1000,
    )
    gains = make_gains(PAPER_P, PAPER_K, 0.5)
    b = sweep.sampling_margin(cfg, gains, [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], 1, 150, rounds=5)
    assert b.status == "found" and b.bad - b.good == 1
    assert h_star - 0.03 <= b.margin * dt <= h_star, (b, h_star)


def test_sampling_margins_are_bisected_only_when_the_study_asks(tmp_path):
    """A held-sampling study with 3+ periods bisects its margins with metrics.sampling_margin
    on (one row per held combination and design) and not at all without it."""
    from hyperjax.studies.plan import plan

    path = tmp_path / "held.yaml"
    path.write_text(
        TINY.replace(
            "controllers: [linear, finite_time, hyperexponential]", "controllers: [linear]"
        )
        .replace(
            "simulation: {dt: 0.001, horizon: 0.2}",
            "simulation: {dt: 0.01, horizon: 0.5, sampling: zoh}",
        )
        .replace("sampling_period: [0.001, 0.01]", "sampling_period: [0.01, 0.02, 0.04]")
        .replace("  v_min: [1.0e-6, 1.0e-9]   # Remark 1's floor (paper solver rows only)\n", "")
        .replace("metrics: {tail_window: 0.05}", "metrics: {tail_window: 0.1}")
    )
    off = load_config(path)
    assert sweep.sampling_margins(plan(off), log=quiet).empty
    on = load_config(path, ["metrics.sampling_margin=true"])
    rows = sweep.sampling_margins(plan(on), log=quiet)
    assert list(rows["sampling"]) == ["zoh"] and list(rows["controller"]) == ["linear"]
    assert rows["rollouts"].iloc[0] > 0  # the bisection ran (its answer is another test's)


def test_upgrade_section_tabulates_the_unperturbed_rows(tmp_path):
    """The upgraded-law table's entries are medians over the rows with every perturbation axis
    at its baseline (here: no noise), per design and controller, read back from results.csv."""
    from hyperjax.studies.report import _upgrade_section

    path = tmp_path / "upgrade.yaml"
    path.write_text(
        TINY.replace(
            "design: {preset: paper, mu: 0.2}", "design: {upgrade: {K: [[-1, -3, -3]]}, mu: 0.5}"
        )
        .replace("  - {kind: paper, steps_per_update: 1}\n", "")
        .replace("  v_min: [1.0e-6, 1.0e-9]   # Remark 1's floor (paper solver rows only)\n", "")
        .replace("  delay: [0, 0.01]\n", "")
        .replace("  sampling_period: [0.001, 0.01]\n", "")
    )
    result = run(path, tmp_path / "out")
    text = "\n".join(_upgrade_section(result))
    res = pd.read_csv(tmp_path / "out" / "results.csv")
    base = res[res["noise_power"] == 0]
    for ctrl, short in (("linear", "linear"), ("hyperexponential", "HE, exact")):
        want = np.median(base[base["controller"] == ctrl]["max_abs_u"])
        row = next(line for line in text.splitlines() if f"| {short} |" in line)
        assert row.split("|")[-3].strip() == f"{want:.3g}", (row, want)
    # the gain table: the ILF law is u = K x on V = 1, so its ratio to |K| is 1 there
    gain_row = next(line for line in text.splitlines() if "| HE | 1 |" in line)
    assert len(gain_row.split("|")) == 2 + 2 + 5


def test_he_ft_table_names_its_context_column_for_what_it_holds():
    """The HE/FT table's third column is the solver alone where nothing else varies, and the
    context (design, solver, sampling mode) where the study varies more (the digital study)."""
    from pathlib import Path

    from hyperjax.studies.report import he_ft_table

    root = Path(__file__).resolve().parents[1] / "results"
    digital = he_ft_table(pd.read_csv(root / "digital" / "degradation.csv")).splitlines()
    assert digital[0].startswith("| axis | level | context |")
    assert "| paper mu=0.5, exact, consistent |" in "\n".join(digital)
    default = he_ft_table(pd.read_csv(root / "default" / "degradation.csv")).splitlines()
    assert default[0].startswith("| axis | level | solver |")
