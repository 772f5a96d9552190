"""Calibration of hyperjax.analysis.rates.fit_rate: confusion matrix on labelled closed forms,
regressions.

The labelled set is :func:`hyperjax.analysis.rates.calibration_set` (52 curves, multiplicative
log-normal noise 1e-3, fixed seeds); a third of it is rerun at noise 1e-2. Acceptance:

* no wrong definite label: every case is classified correctly or 'indeterminate';
* 'indeterminate' only on the cases flagged ``truncated`` (windows that stop before the class
  shows, or curves no class fits exactly), and on at most ``MAX_INDETERMINATE = 20%`` of all
  cases. The set has 25 truncated windows of 52. Five are built to be undecidable or nearly
  so (an FT curve cut at 0.2 T, a quarter time constant of a hyperexponential, one period of
  a slow oscillation, a linear system caught in its cancellation, one time unit of
  (1 + t)^-2); eleven have an accelerating rate that must never be called exponential
  (finite-time and nested-exponential decays cut early, some after a transient growth that
  only the exponential models can follow, and e^{-t^2}), and where the transient growth or
  e^{-t^2} leaves no class identifiable the honest answer is a refusal. An honest classifier
  refuses about 17% (9 of 52 measured); since refusals are confined to truncated windows, no
  class can be given up on, and 20% leaves room for one or two more;
* the degree r of every untruncated nested exponential is recovered;
* the settling time T of FT curves is estimated to 1e-3 (relative) with the set's noise, to
  2% for truncated windows, and to round-off for clean curves.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd
import pytest

from hyperjax.analysis import rates
from hyperjax.analysis.rates import (
    CLASS_LABELS,
    OUTCOMES,
    classify_cases,
    comparison_solution,
    confusion_matrix,
    fit_rate,
)

MAX_INDETERMINATE = 0.20


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the whole labelled set runs without a warning
        return classify_cases()


def _ft(t, big_t, p):
    """(1 - t/T)^p before T, exactly 0 from T on."""
    return np.where(t < big_t, np.clip(1.0 - t / big_t, 0.0, None) ** p, 0.0)


def _linear_norm(a, x0, t):
    return rates.calibration._linear_norm(a, x0, t)


# ----------------------------------------------------------------------------- labelled set


def test_calibration_set_is_deterministic_and_covers_every_class():
    a, b = rates.calibration_set(), rates.calibration_set()
    assert [c.name for c in a] == [c.name for c in b] and len({c.name for c in a}) == len(a)
    for ca, cb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ca.norm, cb.norm)
        assert ca.t.shape == ca.norm.shape and np.all(ca.norm >= 0.0)
    assert {c.label for c in a} == set(CLASS_LABELS)
    other_seed = rates.calibration_set(seed=1)
    assert not np.array_equal(a[0].norm, other_seed[0].norm)
    clean = rates.calibration_set(noise=0.0)
    np.testing.assert_allclose(clean[0].norm, np.exp(-0.5 * clean[0].t))
    with pytest.raises(ValueError, match="noise"):
        rates.calibration_set(noise=-1.0)


def test_confusion_matrix_no_wrong_definite_label(table):
    matrix = confusion_matrix(table)
    print("\n" + matrix.to_string())  # shown with pytest -s: the measured calibration
    assert list(matrix.index) == list(CLASS_LABELS) and list(matrix.columns) == list(OUTCOMES)
    assert int(matrix.to_numpy().sum()) == len(table)
    for true in CLASS_LABELS:
        for predicted in OUTCOMES:
            if predicted not in (true, "indeterminate"):
                assert matrix.loc[true, predicted] == 0, (true, predicted)
    ok = (table.predicted == table.label) | (table.predicted == "indeterminate")
    assert ok.all(), table.loc[~ok, ["name", "label", "predicted", "summary"]].to_string()


def test_indeterminate_only_on_truncated_windows_and_bounded(table):
    refused = table.predicted == "indeterminate"
    assert (table.truncated | ~refused).all(), table.loc[refused & ~table.truncated, "name"]
    assert refused.mean() <= MAX_INDETERMINATE
    assert refused.sum() >= 3  # the undecidable windows are refused, not guessed
    assert (table.correct | refused).all()
    assert table.loc[~table.truncated, "correct"].all()


def test_degree_recovered_on_labelled_nested_exponentials(table):
    hyper = table[(table.label == "hyperexponential") & ~table.truncated]
    assert len(hyper) >= 7
    assert (hyper.predicted_degree == hyper.degree).all(), hyper[["name", "predicted_degree"]]


def test_settling_time_on_labelled_finite_time_curves(table):
    ft = table[(table.label == "finite_time") & (table.predicted == "finite_time")]
    rel = (ft.ft_T - ft.settling_time).abs() / ft.settling_time
    assert (rel[~ft.truncated] < 1e-3).all() and (~ft.truncated).sum() >= 6
    assert (rel[ft.truncated] < 2e-2).all() and ft.truncated.sum() >= 3


def test_no_wrong_definite_label_at_ten_times_the_noise():
    cases = rates.calibration_set(noise=1e-2, seed=1)[::3]  # 14 cases, one in three
    sub = classify_cases(cases)
    ok = sub.correct | ~sub.definite
    assert ok.all(), sub.loc[~ok, ["name", "label", "predicted", "summary"]].to_string()
    assert sub.correct.mean() >= 0.7


def test_confusion_matrix_from_cases_and_table_agree(table):
    cases = [c for c in rates.calibration_set() if c.name in ("poly_p3", "hyper1_1_1")]
    from_cases = confusion_matrix(cases)
    assert from_cases.loc["sub_exponential", "sub_exponential"] == 1
    assert from_cases.loc["hyperexponential", "hyperexponential"] == 1
    assert int(from_cases.to_numpy().sum()) == 2
    assert set(table.columns) >= {"name", "label", "predicted", "margin", "decades", "noise"}


# ----------------------------------------------------------------------------- regressions


@pytest.mark.parametrize(
    "a, x0, t_end",
    [
        (((-0.3, 2.0), (0.0, -0.9)), (0.0, 1.0), 30.0),  # transient growth: convex -ln|x|
        (((-0.3, 0.0), (0.0, -0.9)), (0.05, 1.0), 30.0),  # fast mode first: concave
        (((-0.3, 1.0), (0.0, -0.9)), (1.0, 1.0), 25.0),
        (((-0.3, 5.0), (0.0, -0.9)), (0.0, 1.0), 40.0),
    ],
)
def test_linear_systems_with_poles_03_09_are_exponential(a, x0, t_end):
    t = np.linspace(0.0, t_end, 300)
    x = _linear_norm(a, x0, t) * np.exp(1e-3 * np.random.default_rng(0).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "exponential", fit.summary()
    assert fit.rate == pytest.approx(0.3, rel=0.05)  # the slow pole sets the asymptotic rate


def test_repeated_poles_cubic_is_exponential_not_hyperexponential():
    t = np.linspace(0.0, 30.0, 400)
    x = np.exp(-t) * (1 + t + t**2 + t**3)
    for noisy in (x, x * np.exp(1e-3 * np.random.default_rng(1).standard_normal(t.size))):
        fit = fit_rate(t, noisy)
        assert fit.kind == "exponential", fit.summary()
        assert fit.rate == pytest.approx(1.0, rel=0.05)
    short = fit_rate(t[:100], x[:100])  # [0, 7.4]: the transient is still visible
    assert short.kind in ("exponential", "indeterminate")


@pytest.mark.parametrize("p", [0.5, 1.0, 3.0])
def test_polynomial_decay_is_sub_exponential(p):
    t = np.linspace(0.0, 50.0, 400)
    x = (1 + t) ** -p * np.exp(1e-3 * np.random.default_rng(2).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "sub_exponential", fit.summary()
    assert fit.models["sub"].params["p"] == pytest.approx(p, rel=0.02)
    assert "sub_exponential" in fit.summary()


@pytest.mark.parametrize("cut", [0.2, 0.5, 0.7, 0.9, 0.99])
@pytest.mark.parametrize("p", [0.5, 1.25, 3.0])
def test_finite_time_cut_before_settling_is_never_hyperexponential(cut, p):
    t = np.linspace(0.0, cut * 2.0, 250)
    x = _ft(t, 2.0, p) * np.exp(1e-3 * np.random.default_rng(3).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind in ("finite_time", "indeterminate"), fit.summary()
    assert not fit.zero_event and fit.hit_time is None
    if fit.kind == "finite_time":
        assert fit.ft_T == pytest.approx(2.0, rel=2e-2)


def test_oscillating_rate_complex_poles_is_exponential():
    t = np.linspace(0.0, 15.0, 400)
    x = np.exp(-t) * np.sqrt(1 + 0.5 * np.sin(2 * t))
    fit = fit_rate(t, x)
    assert fit.kind == "exponential" and fit.rule == "straight_line", fit.summary()
    assert fit.rate == pytest.approx(1.0, rel=0.02) and fit.rate_change < rates.RATE_TOL
    assert fit.n_eff < fit.n_used / 5  # the oscillation counts as few independent residuals


# ----------------------------------------------------------------------------- accelerating


def test_calibration_set_has_accelerating_cases_never_labelled_exponential(table):
    names = [
        "gauss_0_5",
        "gauss_0_2",
        "ft_p5_T10_cut0.45",
        "ft_p5_T10_cut0.65",
        "ft_p5_T10_growth_cut0.45",
        "ft_p5_T10_growth_cut0.65",
        "hyper1_0.3_5_cut0.25",
        "hyper2_0.5_2_0.3_cut0.4",
        "hyper1_growth_cut",
    ]
    sub = table.set_index("name").loc[names]
    assert sub.truncated.all()
    assert (sub.predicted != "exponential").all(), sub[["predicted", "summary"]].to_string()
    assert (sub.predicted.eq(sub.label) | sub.predicted.eq("indeterminate")).all()


@pytest.mark.parametrize("t_end", [2.0, 3.0, 5.0])
@pytest.mark.parametrize("noise", [1e-3, 1e-2])
def test_gaussian_decay_is_not_exponential(t_end, noise):
    # e^{-t^2}: the rate 2t rises without levelling off; an exponential transient with a
    # slow time constant (or a polynomial prefactor on a long time scale) used to fit it
    t = np.linspace(0.0, t_end, 400)
    x = np.exp(-(t**2)) * np.exp(noise * np.random.default_rng(11).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind in ("hyperexponential", "indeterminate"), fit.summary()
    lam_min = math.log(rates.SATURATION) / t_end  # the exponential models' shapes level off
    assert fit.models["exp_growth"].params["lam"] >= lam_min * (1 - 1e-9)
    assert fit.models["exp_growth"].params["b"] <= 0.0 <= fit.models["exp_transient"].params["b"]
    assert fit.models["exp_poly"].params["s"] <= t_end / (rates.SATURATION - 1) * (1 + 1e-9)


@pytest.mark.parametrize("cut", [0.3, 0.45, 0.65])
@pytest.mark.parametrize("growth", [False, True])
def test_finite_time_truncated_early_is_not_exponential(cut, growth):
    # (1 - t/10)^5 cut well before T = 10, alone or after the transient growth of a
    # non-normal linear system (the shape of the exact-V runs of the paper's Figs. 6-8,
    # which were called exponential on [0, 4.76] s and [0, 6.55] s)
    t = np.linspace(0.0, cut * 10.0, 400)
    x = rates.calibration._ft_curve(t, 10.0, 5.0) * (
        rates.calibration._growth(t) if growth else 1.0
    )
    x = x * np.exp(1e-3 * np.random.default_rng(12).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind in ("finite_time", "indeterminate"), fit.summary()
    if fit.kind == "finite_time":
        assert fit.ft_T == pytest.approx(10.0, rel=2e-2)
    if growth and fit.rule == "rate_unresolved":
        # only the exponential models follow the growth; their rate does not level off
        assert fit.kind == "indeterminate" and "exponential" in fit.candidates
        assert fit.late_rate_change > rates.RATE_TOL and fit.margin >= rates.DECISION_MARGIN
        assert "not shown to level off" in fit.summary()


@pytest.mark.parametrize(
    "alpha, r, t_end", [((0.3, 5.0), 1, 2.0), ((1.0, 1.0), 1, 0.5), ((0.5, 2.0, 0.3), 2, 1.2)]
)
def test_nested_exponential_cut_early_is_not_exponential(alpha, r, t_end):
    t = np.linspace(0.0, t_end, 300)
    x = comparison_solution(t, 1.0, r, alpha)
    for growth in (1.0, rates.calibration._growth(t)):
        noisy = x * growth * np.exp(1e-3 * np.random.default_rng(13).standard_normal(t.size))
        fit = fit_rate(t, noisy)
        assert fit.kind in ("hyperexponential", "indeterminate"), fit.summary()


def _expm_norm(a, x0, t):
    from scipy.linalg import expm

    a, x0 = np.asarray(a, dtype=float), np.asarray(x0, dtype=float)
    return np.array([np.linalg.norm(expm(a * s) @ x0) for s in t])


@pytest.mark.parametrize(
    "a, x0, t_end, slow",
    [
        (((-0.5, 3.0), (0.0, -2.0)), (1.0, 1.0), 20.0, 0.5),  # real poles, transient growth
        (((-0.2, 1.0, 0.0), (0.0, -0.5, 1.0), (0.0, 0.0, -1.0)), (0.0, 0.0, 1.0), 30.0, 0.2),
        (((-0.5, 1.0, 0.0), (0.0, -0.5, 1.0), (0.0, 0.0, -0.5)), (0.0, 0.0, 1.0), 40.0, 0.5),
        (((-0.3, 1.5), (-0.6, -0.3)), (0.0, 1.0), 40.0, 0.3),  # complex poles, non-normal
        (((-1.0, 2.0), (-2.0, -1.0)), (1.0, 0.0), 10.0, 1.0),  # complex poles, normal
    ],
)
@pytest.mark.parametrize("noise", [1e-3, 1e-2])
def test_linear_systems_stay_exponential(a, x0, t_end, slow, noise):
    # real, repeated (a 3-chain Jordan block: e^{-t/2} times a quadratic) and complex poles
    t = np.linspace(0.0, t_end, 400)
    x = _expm_norm(a, x0, t) * np.exp(noise * np.random.default_rng(14).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "exponential", fit.summary()
    assert fit.rate == pytest.approx(slow, rel=0.15)  # the Jordan block's t^2 costs ~13%
    if fit.rule == "class_margin":  # won by a transient shape: its rate levels off
        assert fit.late_rate_change <= rates.RATE_TOL


# ----------------------------------------------------------------------------- degrees, T


@pytest.mark.parametrize(
    "r, alpha, t_end, noise",
    [
        (1, (1.0, 1.0), 4.0, 0.0),
        (1, (0.3, 5.0), 8.0, 1e-2),
        (1, (2.0, 0.5), 1.5, 1e-3),
        (2, (1.0, 1.0, 1.0), 2.5, 0.0),
        (2, (0.5, 2.0, 0.3), 3.0, 1e-2),
        (2, (1.0, 0.5, 2.0), 1.8, 1e-3),
    ],
)
def test_degree_of_nested_exponentials(r, alpha, t_end, noise):
    t = np.linspace(0.0, t_end, 300)
    x = comparison_solution(t, 1.0, r, alpha)
    x = x * np.exp(noise * np.random.default_rng(4).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "hyperexponential" and fit.degree == r, fit.summary()
    np.testing.assert_allclose(fit.alpha, alpha, rtol=0.05 if noise else 1e-3)
    assert fit.degree_margin >= rates.DEGREE_MARGIN if r == 2 else fit.degree_margin < 10


@pytest.mark.parametrize("p", [0.5, 1.0, 1.25, 2.0, 3.0])
@pytest.mark.parametrize("big_t, t_end, n", [(1.25, 2.0, 401), (3.0, 5.0, 300), (0.7, 1.0, 150)])
def test_settling_time_of_clean_finite_time_curves(p, big_t, t_end, n):
    t = np.linspace(0.0, t_end, n)
    fit = fit_rate(t, _ft(t, big_t, p))
    assert fit.kind == "finite_time" and fit.zero_event
    assert fit.ft_T == pytest.approx(big_t, rel=1e-6)  # clean: T to round-off
    assert fit.ft_p == pytest.approx(p, rel=1e-6)
    assert t[fit.n_used - 1] < fit.ft_T <= fit.hit_time


def test_zero_event_is_evidence_but_hyperexponential_underflow_stays_hyperexponential():
    t = np.linspace(0.0, 3.0, 300)
    he = comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0))
    fit = fit_rate(t, he)
    assert fit.zero_event and fit.kind == "hyperexponential" and fit.degree == 2
    assert fit.models["hyper2"].censor == 0.0  # it reaches 1e-300 by itself
    # An exponential that suddenly reads exactly 0 did reach zero in finite time.
    t = np.linspace(0.0, 5.0, 200)
    x = np.exp(-t)
    x[150:] = 0.0
    jump = fit_rate(t, x)
    assert jump.zero_event and jump.kind == "finite_time"
    assert t[149] < jump.ft_T <= t[150] and jump.models["exp"].censor > 600
    # A negative entry ends the window but is no zero.
    x = np.exp(-t)
    x[150] = -1.0
    neg = fit_rate(t, x)
    assert not neg.zero_event and neg.hit_time == t[150] and neg.kind == "exponential"


def test_noise_floor_hit_is_censored_at_the_floor():
    t = np.linspace(0.0, 30.0, 400)
    rng = np.random.default_rng(5)
    x = np.exp(-t) * np.exp(1e-3 * rng.standard_normal(t.size)) + 1e-10 * rng.uniform(size=400)
    fit = fit_rate(t, x, floor=1e-7)
    assert fit.kind == "exponential" and not fit.zero_event
    assert fit.hit_time == t[int(np.argmax(x <= 1e-7))]
    assert fit.rate == pytest.approx(1.0, rel=0.01)
    unfloored = fit_rate(t, x)  # the floor undeclared: the curve levels off, no class
    assert unfloored.kind in ("not_decaying", "indeterminate")


# ----------------------------------------------------------------------------- refusals


def test_undecidable_window_is_indeterminate_with_candidates():
    t = np.linspace(0.0, 0.25, 300)  # a quarter time constant of e^-(e^t - 1)
    x = comparison_solution(t, 1.0, 1, (1.0, 1.0))
    x = x * np.exp(1e-3 * np.random.default_rng(6).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "indeterminate" and not fit.definite
    assert {"hyperexponential", "finite_time"} <= set(fit.candidates)
    assert fit.margin < rates.DECISION_MARGIN and fit.rule == "class_margin"
    assert "indeterminate between" in fit.summary()
    assert fit.decades < 0.2 and fit.n_used == 300


def test_margin_argument_trades_refusals_for_confidence():
    t = np.linspace(0.0, 1.0, 300)
    x = comparison_solution(t, 1.0, 1, (1.0, 1.0))
    x = x * np.exp(1e-3 * np.random.default_rng(7).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "hyperexponential" and fit.margin > rates.DECISION_MARGIN
    strict = fit_rate(t, x, margin=10.0 * fit.margin)
    assert strict.kind == "indeterminate" and strict.margin == pytest.approx(fit.margin)
    with pytest.raises(ValueError, match="margin"):
        fit_rate(t, x, margin=0.0)


def test_short_exponential_window_is_not_certified():
    t = np.linspace(0.0, 0.05, 50)  # 5% of a time constant, noise 1e-2: rate unresolved
    x = np.exp(-t) * np.exp(1e-2 * np.random.default_rng(8).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind in ("indeterminate", "not_decaying")
    assert fit.rate_change > rates.RATE_TOL or fit.kind == "not_decaying"
    long = fit_rate(np.linspace(0.0, 5.0, 50), np.exp(-np.linspace(0.0, 5.0, 50)))
    assert long.kind == "exponential" and long.rate_change < 1e-6


def test_not_decaying_curves():
    t = np.linspace(0.0, 4.0 * np.pi, 200)
    for x in (np.exp(0.3 * t), np.ones_like(t), 2.0 + np.cos(t)):
        fit = fit_rate(t, x)
        assert fit.kind == "not_decaying" and fit.degree is None and not fit.definite
        assert "not_decaying" in fit.summary()
    t = np.linspace(0.0, 30.0, 400)  # a decay into an undeclared additive noise floor
    x = np.exp(-t) + 1e-8 * np.abs(np.random.default_rng(0).standard_normal(t.size))
    plateau = fit_rate(t, x)
    assert plateau.kind == "not_decaying" and plateau.rule == "levels_off"
    assert plateau.rate < 1e-3 and "levels off" in plateau.summary()
    assert fit_rate(t, x, floor=1e-7).rate == pytest.approx(1.0, rel=0.01)
    assert not fit_rate(t[:300], np.exp(-t[:300] / 3) + 1e-3).definite  # a clean plateau


# ----------------------------------------------------------------------------- result fields


def test_resolution_and_decision_fields():
    t = np.linspace(1.0, 11.0, 250)
    x = (
        3.0
        * np.exp(-0.7 * (t - 1.0))
        * np.exp(1e-2 * np.random.default_rng(9).standard_normal(250))
    )
    fit = fit_rate(t, x)
    assert fit.kind == "exponential" and fit.definite and fit.rule == "straight_line"
    assert fit.n_used == 250 and (fit.t_start, fit.t_end) == (1.0, 11.0)
    assert fit.log_range == pytest.approx(7.0, abs=0.1) and fit.decades == pytest.approx(
        7.0 / math.log(10), abs=0.05
    )
    assert fit.noise == pytest.approx(1e-2, rel=0.2)  # the noise floor, in nats of ln|x|
    assert 0.0 < fit.margin <= rates.NULL_GAIN and fit.runner_up in CLASS_LABELS
    assert fit.candidates == ("exponential",) and fit.rate == pytest.approx(0.7, rel=0.01)
    assert set(fit.models) == {
        "exp",
        "exp_transient",
        "exp_growth",
        "exp_poly",
        "sub",
        "stretched",
        "finite_time",
        "hyper1",
        "hyper2",
    }
    assert min(m.score for m in fit.models.values()) == 0.0
    assert fit.models[fit.model].score == 0.0
    assert {m.label for m in fit.models.values()} == set(CLASS_LABELS)
    assert fit.hit_time is None and not fit.zero_event and fit.dispersion >= 1.0
    assert 0.0 < fit.late_rate_change < rates.RATE_TOL
    given = fit_rate(t, x, noise=0.05)
    assert given.noise == 0.05
    with pytest.raises(ValueError, match="noise"):
        fit_rate(t, x, noise=-1.0)
    assert "straight line unbeaten" in fit.summary() and "decades" in fit.summary()


def test_decide_rule():
    labels = {"exp": "exponential", "hyper1": "hyperexponential", "finite_time": "finite_time"}
    scores = {"exp": 100.0, "hyper1": 50.0, "finite_time": 45.0}
    kind, rule, margin, runner, cands = rates.fits._decide(
        scores, labels, {"hyper1": 60.0}, True, 10
    )
    assert (kind, rule, runner) == ("indeterminate", "class_margin", "hyperexponential")
    assert margin == 5.0 and cands == ("finite_time", "hyperexponential")
    scores["finite_time"] = 30.0
    assert rates.fits._decide(scores, labels, {"hyper1": 60.0}, True, 10)[:3] == (
        "finite_time",
        "class_margin",
        20.0,
    )
    # The straight line stands when nothing beats it by NULL_GAIN and the rate is resolved ...
    kind, rule, margin, runner, _ = rates.fits._decide(scores, labels, {"hyper1": 4.0}, True, 10)
    assert (kind, rule, margin, runner) == ("exponential", "straight_line", 5.0, "hyperexponential")
    # ... and not when the window leaves the rate unresolved.
    assert rates.fits._decide(scores, labels, {"hyper1": 4.0}, False, 10)[0] == "finite_time"
