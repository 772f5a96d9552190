"""Tests of hyperjax.analysis.rates: rho (rhodef), sigma and the comparison equation (comlem),
fit_rate.

The classifier's calibration (confusion matrix, regressions, refusals) is in
tests/test_rate_classifier.py; here: the fits, floors, inputs and result format.
"""

from __future__ import annotations

import dataclasses
import doctest
import warnings

import numpy as np
import pytest

from hyperjax.analysis import rates
from hyperjax.analysis.rates import (
    RateFit,
    comparison_rhs,
    comparison_solution,
    fit_rate,
    rho,
    sigma,
)

ALPHA3 = (0.7, 1.3, 0.4, 2.0)

# (r, alpha, t_end): synthetic curves y0 exp(-rho_{r,alpha}(t)) on [0, t_end]
CASES = [
    (0, (1.0,), 20.0),
    (0, (0.05,), 300.0),
    (0, (10.0,), 5.0),
    (1, (1.0, 1.0), 4.0),
    (1, (0.3, 5.0), 8.0),
    (1, (3.0, 0.2), 2.0),
    (2, (1.0, 1.0, 1.0), 2.5),
    (2, (0.5, 2.0, 0.3), 3.0),
    (2, (2.0, 0.5, 3.0), 1.5),
]


def _curve(r: int, alpha: tuple[float, ...], t_end: float, n: int = 400, y0: float = 2.0):
    t = np.linspace(0.0, t_end, n)
    return t, comparison_solution(t, y0, r, alpha)


# ----------------------------------------------------------------------------- rho


def test_rho_zero_is_linear():
    t = np.linspace(-2.0, 5.0, 50)
    np.testing.assert_allclose(rho(t, 0, (1.7,)), 1.7 * t, rtol=1e-15)


@pytest.mark.parametrize("i", [0, 1, 2, 3])
def test_rho_vanishes_at_zero(i):
    assert rho(0.0, i, ALPHA3) == 0.0


def test_rho_recursion_matches_definition():
    t = np.linspace(0.0, 1.5, 30)
    r0 = ALPHA3[0] * t
    r1 = ALPHA3[1] * (np.exp(r0) - np.exp(0.0))
    r2 = ALPHA3[2] * (np.exp(r1) - np.exp(0.0))
    np.testing.assert_allclose(rho(t, 1, ALPHA3), r1, rtol=1e-13)
    np.testing.assert_allclose(rho(t, 2, ALPHA3), r2, rtol=1e-13)


@pytest.mark.parametrize("i", [1, 2, 3])
def test_rho_derivative_identity(i):
    """d rho_i / dt = (rho_i + alpha_i) d rho_{i-1} / dt, by central differences."""
    t = np.linspace(0.05, 1.2, 25)
    h = 1e-6
    d_i = (rho(t + h, i, ALPHA3) - rho(t - h, i, ALPHA3)) / (2 * h)
    d_im1 = (rho(t + h, i - 1, ALPHA3) - rho(t - h, i - 1, ALPHA3)) / (2 * h)
    np.testing.assert_allclose(d_i, (rho(t, i, ALPHA3) + ALPHA3[i]) * d_im1, rtol=1e-7)


def test_rho_overflow_is_inf_without_warnings():
    t = np.array([0.0, 1.0, 50.0, 1e3, np.inf])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = rho(t, 2, (1.0, 1.0, 1.0))
        y = comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0))
    assert np.isfinite(out[:2]).all() and np.isposinf(out[2:]).all()
    assert np.all(y[2:] == 0.0)
    assert rho(np.ones((2, 3)), 1, (1.0, 1.0)).shape == (2, 3)


@pytest.mark.parametrize(
    "r, alpha", [(-1, (1.0,)), (1.5, (1.0, 1.0)), (2, (1.0, 1.0)), (1, (1.0, 0.0)), (0, (np.nan,))]
)
def test_rho_rejects_bad_parameters(r, alpha):
    with pytest.raises(ValueError):
        rho(1.0, r, alpha)


# ----------------------------------------------------------------------------- sigma, comlem


def test_sigma_at_one_and_recursion():
    alpha = (0.7, 1.3, 0.4)  # r = 2
    assert sigma(1.0, 1, alpha) == pytest.approx(alpha[2])
    assert sigma(1.0, 2, alpha) == pytest.approx(alpha[1])
    s = np.array([1e-8, 0.1, 0.5])
    np.testing.assert_allclose(sigma(s, 1, alpha), -np.log(s) + 0.4)
    np.testing.assert_allclose(sigma(s, 2, alpha), np.log((-np.log(s) + 0.4) / 0.4) + 1.3)
    assert np.all(sigma(s, 2, alpha) > 0) and np.isposinf(sigma(0.0, 2, alpha))
    with pytest.raises(ValueError):
        sigma(0.5, 3, alpha)
    with pytest.raises(ValueError):
        sigma(0.5, 0, alpha)


def test_sigma_along_solution_is_rho_plus_alpha():
    alpha = (0.7, 1.3, 0.4)
    t = np.linspace(0.0, 2.0, 20)
    s = np.exp(-rho(t, 2, alpha))
    np.testing.assert_allclose(sigma(s, 1, alpha), rho(t, 2, alpha) + alpha[2], rtol=1e-12)
    np.testing.assert_allclose(sigma(s, 2, alpha), rho(t, 1, alpha) + alpha[1], rtol=1e-10)


@pytest.mark.parametrize("alpha", [(1.0, 1.0), (0.5, 3.0), (1.0, 1.0, 1.0), (0.7, 1.3, 0.4)])
def test_comparison_solution_solves_comlem(alpha):
    r = len(alpha) - 1
    y0 = 3.0
    t = np.linspace(0.02, 1.5, 40)
    h = 1e-6
    dy = (comparison_solution(t + h, y0, r, alpha) - comparison_solution(t - h, y0, r, alpha)) / (
        2 * h
    )
    rhs = comparison_rhs(comparison_solution(t, y0, r, alpha), y0, alpha)
    np.testing.assert_allclose(dy, rhs, rtol=1e-6)


def test_comparison_rhs_edge_values():
    assert comparison_rhs(0.0, 1.0, (1.0, 1.0, 1.0)) == 0.0
    assert comparison_rhs(2.0, 4.0, (3.0,)) == pytest.approx(-6.0)
    assert comparison_rhs(1.0, 1.0, (2.0, 5.0)) == pytest.approx(-10.0)
    with pytest.raises(ValueError):
        comparison_rhs(1.0, 0.0, (1.0, 1.0))
    with pytest.raises(ValueError):
        comparison_solution(1.0, -1.0, 0, (1.0,))


# ----------------------------------------------------------------------------- fit_rate


@pytest.mark.parametrize("r, alpha, t_end", CASES)
def test_fit_recovers_noise_free(r, alpha, t_end):
    t, x = _curve(r, alpha, t_end)
    fit = fit_rate(t, x)
    assert fit.degree == r
    assert fit.kind == ("exponential" if r == 0 else "hyperexponential")
    np.testing.assert_allclose(fit.alpha, alpha, rtol=1e-3)
    assert abs(fit.offset) < 1e-6
    assert fit.rmse < 1e-8 and fit.r2 > 1 - 1e-12
    assert set(fit.per_degree) == {0, 1, 2}


@pytest.mark.parametrize("r, alpha, t_end", CASES)
def test_fit_degree_with_lognormal_noise(r, alpha, t_end):
    t, x = _curve(r, alpha, t_end)
    rng = np.random.default_rng(1234 + r)
    noisy = x * np.exp(0.01 * rng.standard_normal(t.size))
    fit = fit_rate(t, noisy)
    assert fit.degree == r
    assert fit.rmse < 0.02
    np.testing.assert_allclose(fit.alpha, alpha, rtol=0.05)


@pytest.mark.parametrize("r, alpha, t_end", [(0, (1.0,), 40.0), CASES[3], CASES[6], CASES[8]])
def test_floor_plateau_is_ignored(r, alpha, t_end):
    t, x = _curve(r, alpha, t_end, y0=1.0)
    clipped = np.maximum(x, 1e-12)
    assert np.sum(clipped == 1e-12) > 20  # a real plateau
    fit = fit_rate(t, clipped)
    assert fit.degree == r and fit.kind != "finite_time"
    np.testing.assert_allclose(fit.alpha, alpha, rtol=1e-3)
    assert fit.n_used == np.sum(x > 1e-12)


def test_noise_floor_truncates_at_first_hit():
    t, x = _curve(1, (1.0, 1.0), 4.0, y0=1.0)
    rng = np.random.default_rng(7)
    floor = 1e-8
    measured = np.where(x > floor, x, floor * rng.uniform(0.0, 1.0, t.size))
    fit = fit_rate(t, measured, floor=floor)
    first_hit = int(np.argmax(measured <= floor))
    assert fit.n_used == first_hit
    assert fit.degree == 1
    np.testing.assert_allclose(fit.alpha, (1.0, 1.0), rtol=1e-3)


def test_finite_time_curve():
    t = np.linspace(0.0, 2.0, 401)
    x = np.clip(1.0 - 0.8 * t, 0.0, None) ** 1.25
    fit = fit_rate(t, x)
    assert fit.kind == "finite_time"
    assert fit.ft_T == pytest.approx(1.25, rel=1e-3)
    assert fit.ft_p == pytest.approx(1.25, rel=1e-3)
    assert fit.ft_rmse < 1e-6 < fit.rmse
    assert fit.settling_time == pytest.approx(1.25, abs=0.006)
    assert "finite_time" in fit.summary()


def test_finite_time_curve_with_noise_and_time_offset():
    t = np.linspace(1.0, 3.0, 401)
    x = np.clip(1.0 - 0.8 * (t - 1.0), 0.0, None) ** 1.25
    x = x * np.exp(0.01 * np.random.default_rng(3).standard_normal(t.size))
    fit = fit_rate(t, x)
    assert fit.kind == "finite_time"
    assert fit.ft_T == pytest.approx(2.25, rel=1e-2)
    assert fit.ft_p == pytest.approx(1.25, rel=5e-2)


def test_hyperexponential_hitting_zero_is_not_finite_time():
    t = np.linspace(0.0, 3.0, 300)  # rho_2 overflows, the samples underflow to exactly 0
    x = comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0))
    assert np.any(x == 0.0)
    fit = fit_rate(t, x)
    assert fit.kind == "hyperexponential" and fit.degree == 2


def test_nan_and_inf_entries_are_skipped():
    t, x = _curve(1, (0.3, 5.0), 8.0)
    x = x.copy()
    x[::9] = np.nan
    x[5] = np.inf
    x[0] = np.nan
    fit = fit_rate(t, x)
    assert fit.degree == 1
    np.testing.assert_allclose(fit.alpha, (0.3, 5.0), rtol=1e-3)
    assert fit.n_used == np.sum(np.isfinite(x) & (x > 1e-300))


def test_selected_degree_subset_and_time_offset():
    t, x = _curve(1, (1.0, 2.0), 2.0)
    fit = fit_rate(t + 10.0, x, degrees=(1, 2))
    assert set(fit.per_degree) == {1, 2} and fit.degree == 1
    np.testing.assert_allclose(fit.alpha, (1.0, 2.0), rtol=1e-3)


def test_noisy_exponential_is_not_promoted_to_a_higher_degree():
    t, x = _curve(0, (1.0,), 10.0)
    x = x * np.exp(0.01 * np.random.default_rng(0).standard_normal(t.size))
    fit = fit_rate(t, x)
    rmses = {d: v[2] for d, v in fit.per_degree.items()}
    assert rmses[1] <= rmses[0] * 1.01  # degree 1 nests degree 0: no worse, barely better
    assert fit.degree == 0 and fit.kind == "exponential" and fit.rule == "straight_line"


@pytest.mark.parametrize(
    "t, x",
    [
        (np.linspace(0, 1, 4), np.exp(-np.linspace(0, 1, 4))),
        (np.linspace(0, 1, 10), np.full(10, np.nan)),
        (np.linspace(0, 1, 10), np.r_[1.0, 0.5, 0.2, 0.0, np.ones(6)]),
        (np.array([]), np.array([])),
    ],
)
def test_insufficient_data(t, x):
    fit = fit_rate(t, x)
    assert fit.kind == "insufficient_data"
    assert fit.degree is None and fit.alpha == () and np.isnan(fit.rmse)
    assert "insufficient data" in fit.summary()


def test_settling_time():
    t = np.linspace(0.0, 30.0, 3001)
    fit = fit_rate(t, 5.0 * np.exp(-t))
    assert fit.settling_time == pytest.approx(10 * np.log(10), abs=0.011)
    assert fit_rate(t[:100], 5.0 * np.exp(-t[:100])).settling_time is None


@pytest.mark.parametrize(
    "t, x, kwargs, match",
    [
        (np.zeros(3), np.zeros(4), {}, "same shape"),
        (np.array([0.0, 1.0, 1.0, 2.0, 3.0]), np.ones(5), {}, "strictly increasing"),
        (np.array([0.0, 2.0, 1.0, 3.0, 4.0]), np.ones(5), {}, "strictly increasing"),
        (np.ones((2, 3)), np.ones((2, 3)), {}, "one-dimensional"),
        (np.array([0.0, np.nan, 2.0]), np.ones(3), {}, "finite"),
        (np.arange(6.0), np.ones(6), {"degrees": (3,)}, "degrees"),
        (np.arange(6.0), np.ones(6), {"degrees": (-1, 0)}, "degrees"),
        (np.arange(6.0), np.ones(6), {"degrees": ()}, "degrees"),
        (np.arange(6.0), np.ones(6), {"floor": -1.0}, "floor"),
        (np.arange(6.0), np.ones(6), {"settle_eps": 0.0}, "settle_eps"),
    ],
)
def test_invalid_inputs_raise(t, x, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fit_rate(t, x, **kwargs)


def test_ratefit_is_frozen_and_summary_format():
    t, x = _curve(1, (1.0, 1.0), 4.0)
    fit = fit_rate(t, x)
    assert isinstance(fit, RateFit)
    with pytest.raises(dataclasses.FrozenInstanceError):
        fit.degree = 2  # type: ignore[misc]
    assert fit.summary().startswith("hyperexponential of degree 1, alpha = (1, 1), rmse ")


def test_no_warnings_on_messy_data():
    t = np.linspace(0.0, 5.0, 200)
    x = np.exp(-t) * np.exp(0.3 * np.random.default_rng(5).standard_normal(t.size))
    x[10:15] = [np.nan, np.inf, 0.5, np.nan, -1.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        messy = fit_rate(t, x)  # noisy, non-monotone; the -1 entry ends the window
        assert messy.n_used == 11 and messy.hit_time == t[14] and not messy.zero_event
        assert messy.kind in rates.OUTCOMES and not messy.definite  # 11 points, noise 0.3
        assert fit_rate(t, np.exp(t)).kind == "not_decaying"  # growing curve
        assert fit_rate(t, np.ones_like(t)).kind == "not_decaying"  # flat curve
        fit_rate(np.linspace(0.0, 1.0, 50), np.r_[np.exp(-np.linspace(0, 1, 25)), [np.nan] * 25])


def test_docstring_examples():
    for module in (rates.nested, rates.fits, rates.calibration):  # the modules with examples
        result = doctest.testmod(module, optionflags=doctest.ELLIPSIS)
        assert result.failed == 0 and result.attempted > 0, module.__name__
