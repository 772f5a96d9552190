"""The paper's figures at a reduced horizon and batch: files, report sections, measurements."""

import math
import re

import numpy as np
import pandas as pd
import pytest
import yaml

from hyperjax.analysis.rates import fit_rate, rho
from hyperjax.design.presets import PAPER_K
from hyperjax.errors import ConfigError
from hyperjax.studies.figures import (
    collapse_times,
    floor_stats,
    guaranteed_time,
    interval_rates,
    load_paper_config,
    outer_region_rows,
    rate_verdict,
    run_figures,
    theorem5_conditions,
    verdict,
)


def small_config(tmp_path):
    data = yaml.safe_load(open("configs/paper.yaml"))
    # Fig. 8 covers the delay line; the claims study's own delay programs would add 4 compiles
    data["claims"].update(noise_power=[1e-5], delay=[], sampling_period=[0.05])
    # the claims runs at Fig. 6-7's horizon and batch share their compiled programs (same
    # steps, tail window and batch shape after scaling): 15 programs instead of 23
    data["claims"]["base"]["horizon"] = data["fig6"]["horizon"]
    data["solvers"] = data["solvers"][:2]  # exact and one paper setting
    for key in ("fig7", "claims"):
        section = data[key] if key != "claims" else data[key]["base"]
        section["seeds"] = [0]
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
        "Theorem 5",
    ):
        assert f"## {heading}" in report
    # a shortened run says so at its top and at every verdict, with its --scale
    assert "**Reduced scale: --scale 0.05.**" in report and "--scale 0.05`;" in report
    assert report.count("(at reduced scale --scale 0.05, not the full runs)") >= 4
    assert "Verdict: " not in report
    for link in re.findall(r"\]\(([^)]+\.png)\)", report):
        assert (out / link).exists()
    meas = pd.read_csv(out / "measurements.csv")
    assert set(meas.controller) == {"hyperexponential", "finite_time"}
    assert meas.solver.nunique() == 2 and not meas.diverged.any()
    paper = meas[meas.solver.str.startswith("paper")]
    assert (
        paper.floor_gain.notna().all() and meas[~meas.index.isin(paper.index)].t_floor.isna().all()
    )
    assert ((paper.floor_fraction >= 0) & (paper.floor_fraction <= 1)).all()
    claims = pd.read_csv(out / "claims.csv")
    assert set(claims.axis) == {"noise_power", "sampling_period"}
    assert claims.start.str.split(" ").str[0].tolist().count("inside") == len(claims) // 2
    # freezing V over a step is a small but real error against the continuous-V solution
    assert (0 < m["integrator_check"].relative_difference).all()
    assert (m["integrator_check"].relative_difference < 1e-3).all()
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


# ---------------------------------------------------------------- verdicts, floors, checks


def test_rate_verdict_does_not_count_finite_time_as_holds():
    t = np.linspace(0.0, 2.0, 400)
    he = fit_rate(t, np.exp(-rho(t, 1, (1.0, 1.0))), floor=1e-300)
    ft_curve = np.where(t < 1.25, np.clip(1 - 0.8 * t, 0, None) ** 1.25, 0.0)
    ft = fit_rate(t, ft_curve, floor=1e-300)
    ex = fit_rate(t, np.exp(-2.0 * t), floor=1e-300)
    assert (he.kind, ft.kind, ex.kind) == ("hyperexponential", "finite_time", "exponential")
    assert rate_verdict(he.kind, he.degree) == (
        "holds: hyperexponential of degree 1, not finite-time",
        True,
    )
    text, holds = rate_verdict(ft.kind, ft.degree)
    assert not holds and text.startswith("not shown: the decay is finite-time")
    assert rate_verdict(ex.kind, ex.degree)[1] is False
    assert rate_verdict("sub_exponential", None)[0].startswith("fails")
    assert rate_verdict("indeterminate", 1)[0].startswith("undecided")
    assert rate_verdict("hyperexponential", 1, diverged=True) == (
        "not reproduced: the run diverged",
        False,
    )


def test_verdict_wording_single_run_and_seeds():
    assert verdict([0.5]) == "holds (HE smaller in the single (deterministic) run)"
    assert verdict([0.5, 0.6]) == "holds (HE smaller for every seed)"
    assert verdict([1.2, 1.3, 0.5]) == "fails (FT smaller on the median)"
    assert verdict([1.0, 1.005]).startswith("no difference")


def test_floor_stats_on_a_synthetic_trace():
    # ln V falls at 2 per second to the floor ln 1e-6: reached at t = ln(1e6)/2 = 6.9078 s
    t = np.arange(1, 1001) * 0.01
    log_v = np.maximum(-2.0 * t, math.log(1e-6))
    he = floor_stats(t, log_v, 1e-6, "hyperexponential", 0.2)
    ft = floor_stats(t, log_v, 1e-6, "finite_time", 0.2)
    assert he["t_floor"] == pytest.approx(6.91) and ft["t_floor"] == pytest.approx(6.91)
    assert he["floor_fraction"] == pytest.approx(0.31) and ft["floor_fraction"] == 0.31
    assert he["floor_gain"] == pytest.approx(math.log1p((math.e - 1) / 1e-6), rel=1e-12)
    assert ft["floor_gain"] == pytest.approx(1e6, rel=1e-12)
    # -max Re eig(A + BK) of the paper's K, from the characteristic polynomial s^3 - K3 s^2 - ...
    K = np.asarray(PAPER_K)
    abscissa = -np.max(np.roots([1.0, -K[2], -K[1], -K[0]]).real)
    assert he["floor_rate"] == pytest.approx(he["floor_gain"] ** 0.2 * abscissa, rel=1e-10)
    never = floor_stats(t, -t, 1e-6, "finite_time", 0.2)
    assert never["t_floor"] == math.inf and never["floor_fraction"] == 0.0


def test_collapse_times_and_interval_rates():
    t = np.arange(1, 401) * 0.01  # 4 intervals of 1 s, rates 1, 2, 4, 8; zero from t = 3.5
    rates = 2.0 ** np.floor(t - 1e-9)
    log_norm = -np.cumsum(rates * 0.01)
    norm = np.where(t < 3.5 - 1e-9, np.exp(log_norm), 0.0)
    hit, zero = collapse_times(t, norm, eps=math.exp(-3.0))
    assert hit == pytest.approx(t[np.argmax(log_norm <= -3.0)]) and zero == pytest.approx(3.5)
    log_v = np.log(2.0 ** -np.floor(t - 1e-9))  # held V_i = 2^-i
    iv = interval_rates(t, norm, log_v, 1.0, 1.0)
    assert iv.measured_rate.to_numpy()[:3] == pytest.approx([1.0, 2.0, 4.0], rel=1e-9)
    assert np.isnan(iv.measured_rate.iloc[3]) and iv.zero_at.iloc[3] == pytest.approx(3.5)
    assert iv.loop_rate.to_numpy() / iv.loop_rate.iloc[0] == pytest.approx([1, 2, 4, 8])


def test_outer_region_rows_names_the_levels_that_differ():
    base = dict(axis="delay", solver="exact V", seeds=2)
    claims = pd.DataFrame(
        [
            {
                **base,
                "start": "outside (x)",
                "level": 0.1,
                "ratio_median": 0.5,
                "ratio_min": 0.4,
                "ratio_max": 0.6,
            },
            {
                **base,
                "start": "outside (x)",
                "level": 0.2,
                "ratio_median": 1.5,
                "ratio_min": 1.4,
                "ratio_max": 1.6,
            },
            {
                **base,
                "start": "inside (y)",
                "level": 0.1,
                "ratio_median": 1.0,
                "ratio_min": 1.0,
                "ratio_max": 1.0,
            },
            {
                **base,
                "start": "inside (y)",
                "level": 0.2,
                "ratio_median": 1.5,
                "ratio_min": 1.3,
                "ratio_max": 1.7,
            },
        ]
    )
    rows = outer_region_rows(claims)
    assert rows[["level", "outside", "inside"]].values.tolist() == [[0.1, "HE", "tie"]]


def test_theorem5_conditions_and_guaranteed_time():
    from scipy.integrate import solve_ivp
    from scipy.optimize import minimize_scalar

    c = math.log(math.e - 1)
    for mu in (0.5, 0.2):
        cond = theorem5_conditions(mu)

        def gap(w, mu=mu):  # w = ln(-ln V)
            s = math.exp(w)
            return np.logaddexp(0.0, c + s) ** mu - math.log((s + c) / c)

        best = min(
            (
                minimize_scalar(gap, bounds=(lo, lo + 3), method="bounded")
                for lo in range(-6, 15, 3)
            ),
            key=lambda r: r.fun,
        )
        assert cond["alpha1"] == pytest.approx(best.fun, abs=1e-5)
    assert theorem5_conditions(0.5)["alpha1"] > 0 > theorem5_conditions(0.2)["alpha1"]
    gamma, mu = 0.45, 0.2
    t01 = guaranteed_time(-0.5, -20.0, gamma, mu)
    assert t01 == pytest.approx(
        guaranteed_time(-0.5, -3.0, gamma, mu) + guaranteed_time(-3.0, -20.0, gamma, mu)
    )
    assert np.isfinite(guaranteed_time(-0.5, -math.inf, gamma, mu))

    def rate(_, y):  # d ln V/dt = -gamma (1 + V/(e-1)) rho(V)^(1+mu)
        return -gamma * (1 + math.exp(y[0]) / (math.e - 1)) * np.logaddexp(0, c - y[0]) ** (1 + mu)

    sol = solve_ivp(rate, (0.0, t01), [-0.5], method="DOP853", rtol=1e-11, atol=1e-12)
    assert sol.y[0, -1] == pytest.approx(-20.0, rel=1e-6)


def test_claims_inside_x0_must_lie_inside(tmp_path):
    bad = tmp_path / "bad.yaml"
    data = yaml.safe_load(open("configs/paper.yaml"))
    data["claims"]["inside_x0"] = [1.0, 0.0, 0.0]
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=r"claims.*x'Px = 3\.312 >= 1"):
        load_paper_config(bad)


def test_report_states_the_classifier_confusion_matrix():
    """The paper report prints the calibration confusion matrix it rests on, with its counts."""
    from hyperjax.analysis.rates import confusion_matrix
    from hyperjax.studies.figures.report import _classifier_lines

    cm = confusion_matrix()
    text = "\n".join(_classifier_lines())
    assert f"On its {int(cm.to_numpy().sum())} curves" in text
    for true in cm.index:
        row = "| " + " | ".join([true, *(str(int(v)) for v in cm.loc[true])]) + " |"
        assert row in text, row
    wrong = int(cm.to_numpy().sum()) - sum(int(cm.loc[t, t]) for t in cm.index)
    wrong -= int(cm["indeterminate"].sum())
    assert f"gives {wrong} wrong definite labels" in text


def test_interval_sentence_names_every_fall_of_the_rates():
    """Example 1's table goes 0.904 -> 0.599 between t = 2 and 3 s: the sentence must not say
    the rates grow at every sample (it said so, judging the second half only)."""
    from hyperjax.studies.figures.report import _interval_sentence

    rates = [0.386, 0.485, 0.904, 0.599, 0.985, 2.17, 3.77, 7.16, 36.3]
    iv = pd.DataFrame({"t_i": np.arange(9.0), "measured_rate": rates, "zero_at": np.nan})
    text = _interval_sentence(iv, 0.01, 1e-20)
    assert "do not grow at every sample (they fall 0.904 -> 0.599 from t = 2 to 3 s)" in text
    assert "grow at every sample from t = 3 s on" in text and "Proposition 1" in text
    up = _interval_sentence(iv.assign(measured_rate=np.arange(1.0, 10.0)), 0.01, 1e-20)
    assert "they grow at every sample (over the second half" in up


def _claims_rows(rows):
    """A claims table (start outside, exact V) from (axis, level, ratio_min, ratio_max)."""
    return pd.DataFrame(
        [
            {
                "start": "outside (x0 = (1.0, 0.0, 0.0), x0'Px0 = 3.31)",
                "axis": axis,
                "level": level,
                "solver": "exact V",
                "ratio_median": (lo + hi) / 2,
                "ratio_min": lo,
                "ratio_max": hi,
                "seeds": 5,
            }
            for axis, level, lo, hi in rows
        ]
    )


def test_claims_bullets_say_single_run_where_a_level_has_no_noise():
    """The claims bullets: a level without noise (delay or sampling with a noiseless base run,
    noise_power 0) is one deterministic run repeated per seed, so its bullet says "in the
    single (deterministic) run", not "at every seed"; the ratio is read as which tail is the
    smaller at that level, not as a degradation (it said "HE degrades less")."""
    from hyperjax.studies.figures.report import _claims_lines

    cfg = load_paper_config("configs/paper.yaml")
    assert cfg.claims.base.noise_power == 0 and len(cfg.claims.base.seeds) == 5
    claims = _claims_rows(
        [
            ("noise_power", 0.0, 0.5, 0.6),
            ("noise_power", 1e-5, 0.5, 0.6),
            ("delay", 0.02, 0.5, 0.5),
            ("sampling_period", 0.1, 1.5, 1.5),
        ]
    )
    text = "\n".join(_claims_lines(cfg, claims))
    assert "degrades less" not in text
    assert "< 1: HE's tail is the smaller one at that level" in text
    one, every = "in the single (deterministic) run", "at every seed"
    assert (
        f"- outside, exact V, noise_power: HE better by more than 1% {one} for [0.0]; FT better "
        f"for no level; HE better by more than 1% {every} for [1e-05]; FT better for no level."
    ) in text
    assert f"- outside, exact V, delay: HE better by more than 1% {one} for [0.02]; FT " in text
    assert (
        f"sampling_period: HE better by more than 1% {one} for no level; FT better for [0.1]."
        in (text)
    )
    # the base run with noise: every axis but noise_power = 0 draws a run per seed
    noisy = cfg.model_copy(
        update={
            "claims": cfg.claims.model_copy(
                update={"base": cfg.claims.base.model_copy(update={"noise_power": 1e-6})}
            )
        }
    )
    text = "\n".join(_claims_lines(noisy, claims))
    assert f"- outside, exact V, delay: HE better by more than 1% {every} for [0.02]; FT " in text
    assert f"noise_power: HE better by more than 1% {one} for [0.0]" in text
    assert f"{every} for [1e-05]" in text


def test_fig2_3_interval_table_says_why_a_cell_is_empty():
    """The per-interval table of Figs. 2-3 printed "nan" where |x| had reached 0 (no rate to
    measure) and where an interval has no exact zero: each cell now says why."""
    from hyperjax.studies.figures.report import _fig2_3_lines

    t = np.arange(1, 401) * 0.01  # 4 intervals of 1 s, rates 1, 2, 4, 8; zero from t = 3.5
    rates = 2.0 ** np.floor(t - 1e-9)
    norm = np.where(t < 3.5 - 1e-9, np.exp(-np.cumsum(rates * 0.01)), 0.0)
    iv = interval_rates(t, norm, np.log(2.0 ** -np.floor(t - 1e-9)), 1.0, 1.0)
    assert np.isnan(iv.measured_rate.iloc[3]) and iv.zero_at.isna().sum() == 3
    tag = "fig2_3"
    m = {
        f"{tag}_intervals": iv,
        f"{tag}_fit": "a fit",
        f"{tag}_pre_fit": "a fit",
        f"{tag}_time_to_1e-12": 3.0,
        f"{tag}_time_to_0": 3.5,
        f"{tag}_smallest_positive_norm": 1e-20,
        f"{tag}_worst_lyapunov_margin": 0.01,
        f"{tag}_v_decreases_at_every_sample": True,
        f"{tag}_pre_end": 3.0,
        f"{tag}_pre_kind": "hyperexponential",
        f"{tag}_pre_degree": 1,
        f"{tag}_kind": "finite_time",
        f"{tag}_degree": None,
        f"{tag}_diverged": False,
    }
    cfg = load_paper_config("configs/paper.yaml")
    lines = "\n".join(_fig2_3_lines(cfg.example1, m, "")).splitlines()
    table = [line for line in lines if line.startswith("| ")]
    assert table[0] == "| t_i | ln_v_i | measured_rate | loop_rate | zero_at |"
    assert not any("nan" in line for line in lines)
    assert table[-1] == "| 3 | -2.08 | n/a: \\|x\\| = 0 | 5.72 | 3.5 |", table[-1]
    assert all(line.endswith("| none (no exact 0) |") for line in table[1:-1])
