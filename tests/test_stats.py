"""Sweep tables of hyperjax.studies.stats and the axes' baseline rules, on hand-made "
"result frames."""

import math

import numpy as np
import pandas as pd
import pytest

from hyperjax.engine.axes import axis_spec
from hyperjax.engine.metrics import DEGRADATION_METRICS
from hyperjax.studies.stats import degradation, summarize


def _results(values, diverged, noise_power):
    """A results frame of one controller: one row per trajectory, every metric = values."""
    k = len(values)
    return pd.DataFrame(
        {
            "controller": ["hyperexponential"] * k,
            "solver_spec": pd.array([0] * k, dtype="Int64"),
            "solver": ["exact"] * k,
            "iterations": pd.array([4] * k, dtype="Int64"),
            "steps_per_update": pd.array([None] * k, dtype="Int64"),
            "v_min": [np.nan] * k,
            "sampling": ["lyapunov"] * k,
            "integrator": ["euler"] * k,
            "noise_power": noise_power,
            "seed": list(range(k)),
            "x0_index": [0] * k,
            **{m: values for m in DEGRADATION_METRICS},
            "diverged": diverged,
        }
    )


def test_baselines_are_the_unperturbed_levels():
    """u_max = inf is no saturation (the largest level); a gain scale nearest 1 is the design."""
    assert axis_spec("u_max").baseline_of([0.5, 2.0, math.inf]) == math.inf
    assert axis_spec("u_max").baseline_of([0.5, 2.0]) == 2.0
    assert axis_spec("gain_scale").baseline_of([0.5, 0.9, 1.6, 3.0]) == 0.9
    assert axis_spec("noise_power").baseline_of([1e-5, 0.0, 1e-3]) == 0.0


def test_summary_p90_is_the_90th_percentile():
    """Ten trajectories 1..10 (shuffled): median 5.5, p90 9 (a sample value), max 10."""
    values = [7.0, 2.0, 10.0, 4.0, 1.0, 9.0, 3.0, 8.0, 6.0, 5.0]
    out = summarize(_results(values, [False] * 10, [0.0] * 10))
    row = out.iloc[0]
    assert row["tail_rms_norm_median"] == 5.5
    assert row["tail_rms_norm_p90"] == 9.0
    assert row["tail_rms_norm_max"] == 10.0


def test_degradation_reference_excludes_diverged():
    """A diverged trajectory at the baseline level must not enter the unperturbed median."""
    values = [1.0, 3.0, 1e6, 2.0, 6.0, 4.0]
    diverged = [False, False, True, False, False, False]
    noise = [0.0, 0.0, 0.0, 1e-5, 1e-5, 1e-5]
    out = degradation(_results(values, diverged, noise))
    rows = out[(out["metric"] == "tail_rms_norm") & (out["level"] == 1e-5)]
    assert len(rows) == 1
    row = rows.iloc[0]
    assert row["unperturbed_median"] == pytest.approx(np.median([1.0, 3.0]))  # 2, not 3
    assert row["median"] == 4.0 and row["relative"] == pytest.approx(2.0)
    base = out[(out["metric"] == "tail_rms_norm") & (out["level"] == 0.0)].iloc[0]
    assert base["n_diverged"] == 1


def _held_results(slope, mu=0.5, jitters=(0.0,)):
    """A hand-made results table: FT under zoh, tail max |x| = 0.01 (h / 0.1)^slope."""
    import pandas as pd

    rows = []
    for j in jitters:
        for h in (0.001, 0.01, 0.1):
            for seed in range(3):
                rows.append(
                    {
                        "controller": "finite_time",
                        "solver": "exact",
                        "steps_per_update": float("nan"),
                        "sampling": "zoh",
                        "mu": mu,
                        "noise_power": 0.0,
                        "delay": 0.0,
                        "sampling_period": h,
                        "sampling_jitter": j,
                        "diverged": False,
                        "tail_max_norm": 0.01 * (h / 0.1) ** slope * (1 + 1e-3 * seed),
                    }
                )
    return pd.DataFrame(rows)


def test_implementation_section_fits_the_slope_and_says_when_it_matches():
    from hyperjax.studies.report import _implementation_section

    text = "\n".join(_implementation_section(_held_results(2.0))[0])
    assert "| 2 [" in text and "2: matches" in text
    text = "\n".join(_implementation_section(_held_results(0.5))[0])
    assert "2: differs (not the residual set)" in text
    # with noise in the loop the noise-free prediction does not apply: no verdict, no cause
    noisy = _held_results(0.5).assign(noise_power=1e-8)
    text = "\n".join(_implementation_section(noisy)[0])
    assert "2: n/a (noise or delay in the loop)" in text and ": differs" not in text
    # a slope that happens to match under noise is no confirmation either
    text = "\n".join(_implementation_section(_held_results(2.0).assign(delay=0.005))[0])
    assert "2: n/a (noise or delay in the loop)" in text and "2: matches" not in text


def _chattering_results(tail_slope):
    """FT and HE under zoh at mu = 0.5 with the optional metrics: the chattering index flat in
    h (the prediction (1 - 2 mu)/mu = 0), tail |u| ~ h (1 - mu)/mu = 1), HE's index twice FT's."""
    df = _held_results(tail_slope)
    he = df.assign(controller="hyperexponential")
    df = pd.concat([df, he], ignore_index=True)
    h, he_factor = df["sampling_period"], np.where(df["controller"] == "finite_time", 1.0, 2.0)
    spread = 1 + 1e-3 * (np.arange(len(df)) % 3)  # the seeds within a level
    df["chattering_index"] = 3.0 * he_factor * spread
    df["tail_max_abs_u"] = 0.5 * (h / 0.1) * spread
    for i, p in enumerate((4.0, 3.0, 2.0)):
        df[f"tail_amplitude_x{i + 1}"] = 0.01 * (h / 0.1) ** p * spread
    df["zero_time"] = np.where(h == 0.001, 2.5, np.inf)
    return df


def test_chattering_table_fits_the_slopes_beside_the_predictions():
    from hyperjax.studies.report import _implementation_section

    text = "\n".join(_implementation_section(_chattering_results(2.0))[0])
    assert "### Chattering and the input against the sampling period" in text
    rows = [line for line in text.splitlines() if line.startswith("| FT | exact | zoh")]
    assert len(rows) == 2  # the tail |x| table's row and the chattering table's
    cells = [c.strip() for c in rows[1].split("|")[1:-1]]
    assert cells[6:8] == ["3", "3"] and cells[8].startswith("0 [") and cells[9] == "0: matches"
    assert cells[10:12] == ["0.005", "0.5"] and cells[12].startswith("1 [")
    assert cells[13] == "1: matches"
    assert cells[14] == "4, 3, 2" and cells[15] == "4, 3, 2"
    assert "chattering index from h = 0.001 s to 0.1 s FT 3 -> 3 (slope 0)" in text
    assert "HE 6.01 -> 6.01 (slope 0) 1/s (HE/FT 2 and 2)" in text
    assert "FT zoh 3/9, median 2.5 s; HE zoh 3/9, median 2.5 s" in text
    # a tail that is not the residual set gets no verdict on its input's scaling
    text = "\n".join(_implementation_section(_chattering_results(0.5))[0])
    assert "n/a: the tail is not the residual set" in text and "0: matches" not in text


def test_implementation_section_keeps_other_axes_apart():
    from hyperjax.studies.report import _implementation_section

    text = "\n".join(_implementation_section(_held_results(2.0, jitters=(0.0, 0.5)))[0])
    rows = [line for line in text.splitlines() if line.startswith("| FT")]
    assert len(rows) == 2  # one curve per jitter level, never pooled


def test_implementation_section_leaves_integral_action_rows_out():
    """The explicit scheme's prediction is the proportional law's: PI rows (here with slope 0,
    which would pool into a mixed verdict) are left out, and the section says so."""
    from hyperjax.studies.report import _implementation_section

    p_rows = _held_results(2.0).assign(integral=False)
    pi_rows = _held_results(0.0).assign(integral=True)
    both = pd.concat([p_rows, pi_rows], ignore_index=True)
    text = "\n".join(_implementation_section(both)[0])
    alone = "\n".join(_implementation_section(p_rows)[0])
    assert "Rows with integral action are left out" in text
    assert (
        "2: matches" in text
        and text.replace(
            " Rows with integral action are left out (the predictions are the proportional "
            "laws'; the integral section has them).",
            "",
        )
        == alone
    )


@pytest.mark.parametrize("v", [1.0, 1e-2, 1e-6])
def test_upgrade_gain_ratio_is_the_finite_time_closed_form(v):
    """FT: u = l^(mu - 1) K D(l) x with l = 1/V and D(l) = diag(l^(1 + (n - j) mu)), so the
    gain's entries are K_j l^((n - j + 1) mu): the report's ratio to |K| is that row's norm."""
    from hyperjax.core.ilf import make_gains
    from hyperjax.design.presets import PAPER_K, PAPER_P
    from hyperjax.studies.report import _upgrade_gain_ratio

    mu, K = 0.5, np.asarray(PAPER_K, dtype=float)
    expected = np.linalg.norm(K * (1 / v) ** (mu * np.array([3, 2, 1]))) / np.linalg.norm(K)
    got = _upgrade_gain_ratio("finite_time", make_gains(PAPER_P, PAPER_K, mu), v)
    assert got == pytest.approx(expected, rel=1e-12)


def test_implementation_figure_and_sampling_margins(tmp_path):
    """The log-log figure is written with its derivation and where each explicit component
    follows h^(r_i / mu) (the synthetic tails have exactly those slopes at mu = 0.5); the
    bisected margins become a table that names the margin's kind."""
    from hyperjax.studies.report import _implementation_section

    margins = pd.DataFrame(
        [
            {
                "controller": "finite_time",
                "solver": "exact",
                "sampling": "zoh",
                "design": "d",
                "mu": 0.5,
                "kind": "amplitude threshold",
                "threshold": 1e-4,
                "margin_s": 0.012,
                "bracket_low_s": 0.012,
                "bracket_high_s": 0.013,
                "status": "found",
                "rollouts": 22,
            }
        ]
    )
    lines, written = _implementation_section(_chattering_results(2.0), margins, tmp_path)
    text = "\n".join(lines)
    assert written == [tmp_path / "implementations.png"] and written[0].stat().st_size > 0
    assert "![implementations](plots/implementations.png)" in text
    assert "FT mu = 0.5 x_1: slope 4 [4, 4] against 4" in text
    assert "within 0.25 of it over h = 0.001 to 0.1 s" in text
    assert "amplitude-threshold margin" in text
    assert "| FT | exact | zoh | 0.5 | 0.012 | [0.012, 0.013] | found | 22 |" in text
