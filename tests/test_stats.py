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

    text = "\n".join(_implementation_section(_held_results(2.0)))
    assert "| 2 [" in text and "2: matches" in text
    text = "\n".join(_implementation_section(_held_results(0.5)))
    assert "2: differs" in text


def test_implementation_section_keeps_other_axes_apart():
    from hyperjax.studies.report import _implementation_section

    text = "\n".join(_implementation_section(_held_results(2.0, jitters=(0.0, 0.5))))
    rows = [line for line in text.splitlines() if line.startswith("| FT")]
    assert len(rows) == 2  # one curve per jitter level, never pooled
