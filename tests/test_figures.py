"""The paper's figures at a reduced horizon and batch: files, report sections, measurements."""

import re

import pandas as pd
import pytest
import yaml

from hyperjax.errors import ConfigError
from hyperjax.figures import load_paper_config, run_figures


def small_config(tmp_path):
    data = yaml.safe_load(open("configs/paper.yaml"))
    data["claims"].update(noise_power=[1e-5], delay=[0.02], sampling_period=[0.05])
    data["solvers"] = data["solvers"][:2]  # exact and one paper setting
    for key in ("fig7", "claims"):
        section = data[key] if key != "claims" else data[key]["base"]
        section["seeds"] = [0, 1]
    path = tmp_path / "paper.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_figures_end_to_end(tmp_path):
    out = tmp_path / "out"
    m = run_figures(small_config(tmp_path), out, scale=0.05, log=lambda *_: None)
    for name in ("fig1_rates", "fig2_3", "fig4_5", "fig6", "fig7", "fig8"):
        png = out / f"{name}.png"
        assert png.exists() and png.stat().st_size > 5000
    report = (out / "REPORT.md").read_text()
    for heading in (
        "Fig. 1",
        "Figs. 2-3",
        "Figs. 4-5",
        "Fig. 6",
        "Fig. 7",
        "Fig. 8",
        "Beyond the paper",
    ):
        assert f"## {heading}" in report
    for link in re.findall(r"\]\(([^)]+\.png)\)", report):
        assert (out / link).exists()
    meas = pd.read_csv(out / "measurements.csv")
    assert set(meas.controller) == {"hyperexponential", "finite_time"}
    assert meas.solver.nunique() == 2 and not meas.diverged.any()
    claims = pd.read_csv(out / "claims.csv")
    assert set(claims.axis) == {"noise_power", "delay", "sampling_period"}
    assert (
        m["fig1_fit_degrees"][2] == ("hyperexponential", 2) and m["fig1_ft_kind"] == "finite_time"
    )
    assert m["fig2_3_v_decreases_at_every_sample"]
    assert m["fig4_5_worst_lyapunov_margin"] >= -1e-9


def test_bad_figures_config(tmp_path):
    bad = tmp_path / "bad.yaml"
    data = yaml.safe_load(open("configs/paper.yaml"))
    data["fig7"]["noise_powr"] = 1.0
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"fig7\.noise_powr"):
        load_paper_config(bad)
