"""The design axis: several ``design:`` sections (or a list of mu) swept in one program.

Each design level must give, row for row, the metrics a sweep of that design alone gives
(stacking designs into one batch changes nothing but the batch), the tables must carry the
``design`` and ``mu`` columns, and the degradation tables must compare HE with FT within a
design, never across designs.
"""

from pathlib import Path

import numpy as np
import pytest

from hyperjax.engine.metrics import DEGRADATION_METRICS
from hyperjax.errors import ConfigError
from hyperjax.studies.config import load_config
from hyperjax.studies.plan import plan
from hyperjax.studies.stats import degradation, summarize
from hyperjax.studies.sweep import run_sweep

BODY = """\
controllers: [finite_time, hyperexponential]
solvers: [{kind: paper}]  # its Vmin floor is where designs differ most; exact V is tested elsewhere
simulation: {dt: 0.001, horizon: 0.3}
grid:
  x0: [[0.8, 0, 0]]
  seeds: 2
  noise_power: [0, 1.0e-5]
metrics: {tail_window: 0.1}
outputs: {chunk_size: 64, traces: 0}
"""
TWO = "name: two\ndesign: {preset: paper, mu: [0.2, 0.5]}\n" + BODY


def _quiet(_msg):
    pass


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(text)
    return path


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The two-level sweep and each of its designs alone, run once for the module."""
    tmp = tmp_path_factory.mktemp("design_axis")
    out = {}
    for name, design in [
        ("two", "{preset: paper, mu: [0.2, 0.5]}"),
        ("only02", "{preset: paper, mu: 0.2}"),
        ("only05", "{preset: paper, mu: 0.5}"),
    ]:
        cfg = load_config(_write(tmp, name, f"name: {name}\ndesign: {design}\n" + BODY))
        out[name] = run_sweep(cfg, tmp / name, progress=False, log=_quiet).results
    return out


def test_mu_list_expands_into_labelled_levels(tmp_path):
    cfg = load_config(_write(tmp_path, "two", TWO))
    assert [c.label for c in cfg.designs()] == ["paper mu=0.2", "paper mu=0.5"]
    p = plan(cfg)
    assert [label for label, _ in p.designs] == ["paper mu=0.2", "paper mu=0.5"]
    assert [float(d.mu) for _, d in p.designs] == [0.2, 0.5]
    # one compiled program per static combination, whatever the number of designs
    single = plan(load_config(_write(tmp_path, "one", TWO.replace("[0.2, 0.5]", "0.2"))))
    assert len(p.combos) == len(single.combos)
    assert p.trajectories == 2 * single.trajectories


def test_named_sections_form_the_axis_and_duplicate_labels_are_refused(tmp_path):
    text = BODY + (
        "design:\n"
        "  - {name: paper-design, preset: paper, mu: 0.2}\n"
        "  - {name: lmi-design, lmi: hyperexponential, mu: 0.3, rate: 0.2}\n"
    )
    cfg = load_config(_write(tmp_path, "named", "name: named\n" + text))
    assert [c.label for c in cfg.designs()] == ["paper-design", "lmi-design"]
    dup = BODY + (
        "design:\n"
        "  - {name: same, preset: paper, mu: 0.2}\n"
        "  - {name: same, preset: paper, mu: 0.4}\n"
    )
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, "dup", "name: dup\n" + dup))
    assert "design[1].name" in str(err.value) or "design.1.name" in str(err.value)
    assert "distinct 'name'" in str(err.value)


def test_bad_mu_level_names_its_key(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_config(_write(tmp_path, "bad", TWO.replace("[0.2, 0.5]", "[0.2, 1.5]")))
    assert "mu" in str(err.value) and "1" in str(err.value)


def test_each_design_level_equals_its_own_sweep(swept):
    both = swept["two"]
    assert set(both["design"]) == {"paper mu=0.2", "paper mu=0.5"}
    assert np.array_equal(np.unique(both["mu"]), [0.2, 0.5])
    metrics = ["final_norm", "tail_max_norm", "first_hit_time_0.01"]
    keys = ["controller", "solver", "noise_power", "seed", "v_min"]
    for label, alone in [("paper mu=0.2", swept["only02"]), ("paper mu=0.5", swept["only05"])]:
        part = both[both["design"] == label].sort_values(keys).reset_index(drop=True)
        ref = alone.sort_values(keys).reset_index(drop=True)
        assert len(part) == len(ref) > 0
        for m in metrics:
            np.testing.assert_array_equal(part[m].to_numpy(), ref[m].to_numpy(), err_msg=m)
    # the two designs really differ (the axis is not a copy of one design)
    a = both[both["design"] == "paper mu=0.2"]["final_norm"].to_numpy()
    b = both[both["design"] == "paper mu=0.5"]["final_norm"].to_numpy()
    assert not np.allclose(np.sort(a), np.sort(b))


def test_summaries_and_degradation_stay_within_a_design(swept):
    both = swept["two"]
    summary = summarize(both)
    assert {"design", "mu"} <= set(summary.columns)
    assert len(summary) == 2 * len(summarize(swept["only02"]))
    degr = degradation(both)
    assert set(degr["design"]) == {"paper mu=0.2", "paper mu=0.5"}
    for label, alone in [("paper mu=0.2", swept["only02"]), ("paper mu=0.5", swept["only05"])]:
        part = degr[degr["design"] == label].reset_index(drop=True)
        ref = degradation(alone).reset_index(drop=True)
        for col in ("median", "relative", "vs_finite_time"):
            np.testing.assert_array_equal(part[col].to_numpy(), ref[col].to_numpy(), err_msg=col)
    he = degr[(degr["controller"] == "hyperexponential") & degr["metric"].isin(DEGRADATION_METRICS)]
    assert he["vs_finite_time"].notna().any()


def test_tune_starts_from_one_design():
    from hyperjax.studies.tune import TuneConfig

    with pytest.raises(ValueError, match="one mu"):
        TuneConfig.model_validate({"design": {"preset": "paper", "mu": [0.2, 0.4]}})


def test_report_sentence_compares_each_design_with_its_own_ft(swept):
    from hyperjax.studies.report import _he_ft_sentence, _multi, _ratio

    degr = degradation(swept["two"])
    text = _he_ft_sentence(degr, "noise_power", _multi(degr))
    d = degr[(degr["axis"] == "noise_power") & (degr["metric"] == "tail_rms_norm")]
    worst = d["level"].max()
    for label in ("paper mu=0.2", "paper mu=0.5"):
        for solver in ("paper",):
            sel = d[(d["design"] == label) & (d["solver"] == solver) & (d["level"] == worst)]
            ft = sel[sel["controller"] == "finite_time"]["relative"].iloc[0]
            he = sel[sel["controller"] == "hyperexponential"]["relative"].iloc[0]
            assert f"(FT at {_ratio(ft)} its unperturbed value, HE at {_ratio(he)})" in text
    assert "paper mu=0.5" in text and "paper mu=0.2" in text
