"""Accuracy exponents of the worst-case study: each prediction against a simulation in its own
regime (white, slow, floored), the regime decision on known cases, and the local slopes."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest

from hyperjax.analysis import margins as mg
from hyperjax.core.plant import chain_matrices
from hyperjax.studies.config import DesignConfig, SolverSpec
from hyperjax.studies.designs import design_of
from hyperjax.studies.worstcase import study

# the paper's design at mu = 0.2 from near the origin: the transient from x0 is over in about
# a second, so short runs reach the stationary residual (the study itself starts from 0.5)
CONFIG = """
name: exponents
kind: worstcase
loop:
  design: {{preset: paper, mu: 0.2}}
  controllers: [finite_time]
  dt: 0.004
  horizon: {horizon}
  tail_window: {tail}
  integrator: rk4
  x0: [{x0}, 0.0, 0.0]
search:
  studies:
    - name: x0
      x0: {{radius: 0.5}}
exponents:
  noise: {levels}
  noise_sample_time: {hold}
  seeds: {seeds}
  bootstrap: 50
"""


def _exponents(tmp_path, solver=None, **fields):
    path = tmp_path / "wc.yaml"
    path.write_text(textwrap.dedent(CONFIG.format(**fields)))
    cfg = study.load_worstcase_config(path)
    spec = solver or SolverSpec(kind="exact")
    controller = fields.get("controller", "finite_time")
    rows = study.run_exponents(study._Loop(cfg, controller, spec), log=lambda *_: None)["rows"]
    fits = {(r["fit"], r["component"]): r for r in rows if "_raw" not in r}
    (regime,) = [r["regime"] for r in rows if "_raw" in r]
    return fits, regime


def test_white_noise_exponents_are_2_r_i_over_2_r_1_plus_mu(tmp_path):
    """Held for one 4 ms step, the noise is white against the loop at every level: the tail
    RMS exponents are 2 r_i / (2 r_1 + mu) = (0.933, 0.800, 0.667), not r_i / r_1."""
    fits, regime = _exponents(
        tmp_path,
        horizon=6.0,
        tail=4.0,
        x0=1e-6,
        levels="[1.0e-7, 1.0e-6, 1.0e-5, 1.0e-4]",
        hold=0.004,
        seeds=8,
    )
    assert regime["regime"] == "white"
    want = mg.predicted_exponents("white_noise", 3, 0.2)
    np.testing.assert_allclose(want, [2.8 / 3.0, 2.4 / 3.0, 2.0 / 3.0])
    for i, w in enumerate(want):
        row = fits[("tail rms vs eps", f"x{i + 1}")]
        assert row["predicted"] == pytest.approx(w) and row["inside"] == "yes"
        assert row["p"] == pytest.approx(w, abs=0.03)
        # the bounded-noise exponent r_i / r_1 is not what this noise gives (x2, x3)
        assert i == 0 or abs(row["p"] - mg.predicted_exponents("noise", 3, 0.2)[i]) > 0.03
        # the prediction sits on the statistic it is exact for, not on the tail max
        assert np.isnan(fits[("tail max vs eps", f"x{i + 1}")]["predicted"])


def test_slow_noise_exponents_are_r_i_over_r_1(tmp_path):
    """Held for 1 s, more than 5x the loop's slowest time constant at these small residuals:
    each switch is a settled step response and the tail max exponents are r_i / r_1."""
    fits, regime = _exponents(
        tmp_path,
        horizon=26.0,
        tail=24.0,
        x0=1e-9,
        levels="[1.0e-11, 1.0e-10, 1.0e-9, 1.0e-8]",
        hold=1.0,
        seeds=4,
    )
    assert regime["regime"] == "slow"
    for i, w in enumerate(mg.predicted_exponents("slow_noise", 3, 0.2)):
        row = fits[("tail max vs eps", f"x{i + 1}")]
        assert row["predicted"] == pytest.approx(w)
        assert row["p"] == pytest.approx(w, abs=0.03)


def test_a_floored_loop_is_linear_under_noise(tmp_path):
    """HE with Remark 1's floor (rho(1e-6) = 14.4) at residuals that need a higher level: the
    loop there is linear, every exponent is 1 (here to the last digits: same seeds, scaled)."""
    fits, regime = _exponents(
        tmp_path,
        solver=SolverSpec(kind="paper", steps_per_update=[1]),
        controller="hyperexponential",
        horizon=8.0,
        tail=2.0,
        x0=1e-9,
        levels="[1.0e-7, 1.0e-6, 1.0e-5]",
        hold=0.004,
        seeds=2,
    )
    assert regime["regime"] == "floored: linear"
    for i in range(3):
        row = fits[("tail max vs eps", f"x{i + 1}")]
        assert row["predicted"] == 1.0 and row["p"] == pytest.approx(1.0, abs=1e-3)


def test_regime_decision_on_known_cases():
    # at a point of the unit level set (l = 1) the time constants are the nominal loop's
    design = design_of(DesignConfig(preset="paper", mu=[0.2]), 3)
    P, K = np.asarray(design.P), np.asarray(design.K).reshape(1, -1)
    A, B = chain_matrices(3)
    a_cl = A + B @ K
    x = np.array([1.0, 0.0, 0.0]) / np.sqrt(P[0, 0])
    times = mg.loop_times(P, a_cl, [1.4, 1.2, 1.0], 0.2, x[None])
    eig = np.linalg.eigvals(a_cl)
    assert times.level[0] == pytest.approx(1.0)
    assert times.fast[0] == pytest.approx(1.0 / np.abs(eig).max())
    assert times.slow[0] == pytest.approx(1.0 / np.abs(eig.real).min())
    # 1e4 times smaller along the same ray: l^mu (A + BK), l = 1e4^(1/1.4) ... by bisection
    small = mg.loop_times(P, a_cl, [1.4, 1.2, 1.0], 0.2, (x * 1e-4)[None])
    assert small.fast[0] == pytest.approx(times.fast[0] * small.level[0] ** -0.2)
    assert mg.noise_regime(0.2 * small.fast[0], small) == "white"
    assert mg.noise_regime(5.0 * small.slow[0], small) == "slow"
    assert mg.noise_regime(small.fast[0], small) == "indeterminate"
    # the floor caps the level, so the time constants stop shrinking there
    floored = mg.loop_times(P, a_cl, [1.4, 1.2, 1.0], 0.2, (x * 1e-4)[None], floor=2.0)
    assert floored.level[0] == 2.0


def test_sampling_v_only_has_no_prediction_delay_and_zoh_have_r_i_over_mu(tmp_path):
    text = CONFIG.format(
        horizon=24.0, tail=2.0, x0=0.5, levels="[1.0e-4, 1.0e-3]", hold=0.004, seeds=1
    )
    text += "  delay: [0.008, 0.016, 0.032]\n  sampling_period: [0.008, 0.016, 0.032]\n"
    text += "  sampling_modes: [lyapunov, zoh]\n"
    path = tmp_path / "wc.yaml"
    path.write_text(textwrap.dedent(text))
    cfg = study.load_worstcase_config(path)
    rows = study.run_exponents(
        study._Loop(cfg, "finite_time", SolverSpec(kind="exact")), log=lambda *_: None
    )["rows"]
    regimes = {r["regime"]["axis"]: r["regime"] for r in rows if "_raw" in r}
    assert regimes["sampling_period"]["regime"] == "not applicable"
    assert "Corollary 2" in regimes["sampling_period"]["why"]
    fits = [r for r in rows if "_raw" not in r]
    assert all(np.isnan(r["predicted"]) for r in fits if r["axis"] == "sampling_period")
    lag = [r for r in fits if r["fit"] == "tail max vs tau + dt/2"]
    np.testing.assert_allclose([r["predicted"] for r in lag], [7.0, 6.0, 5.0])
    np.testing.assert_allclose([r["p"] for r in lag], [7.0, 6.0, 5.0], atol=0.05)
    # the control held over h (zoh): the same r_i / mu, on h itself
    zoh = [r for r in fits if r["axis"] == "sampling_period_zoh"]
    assert regimes["sampling_period_zoh"]["regime"] == "homogeneous"
    np.testing.assert_allclose([r["predicted"] for r in zoh], [7.0, 6.0, 5.0])
    np.testing.assert_allclose([r["p"] for r in zoh], [7.0, 6.0, 5.0], atol=1e-3)


def test_local_slopes_widen_the_interval():
    # slope 1 then 2: the least-squares fit sits between, the interval reaches both
    levels = np.array([1.0, 10.0, 100.0])
    fit = mg.fit_power_law(levels, np.array([1.0, 10.0, 1000.0]), bootstrap=50)
    np.testing.assert_allclose(fit.local, [1.0, 2.0])
    assert fit.spread_low <= 1.0 and fit.spread_high >= 2.0
    np.testing.assert_allclose(mg.predicted_exponents("held_input", 3, 0.2), [7.0, 6.0, 5.0])
    np.testing.assert_allclose(mg.predicted_exponents("linear", 3, 0.2), [1.0, 1.0, 1.0])


def test_integral_action_has_no_homogeneity_prediction(tmp_path):
    """loop.integral: the noise exponents of a PI loop are fitted but compared with nothing
    (the predictions are the proportional law's); the regime says why."""
    text = CONFIG.format(
        horizon=1.0, tail=0.4, x0=0.01, levels="[1.0e-8, 1.0e-6]", hold=0.004, seeds=1
    )
    path = tmp_path / "wc.yaml"
    path.write_text(textwrap.dedent(text).replace("  x0: [", "  integral: true\n  x0: ["))
    cfg = study.load_worstcase_config(path)
    assert cfg.loop.integral
    rows = study.run_exponents(
        study._Loop(cfg, "finite_time", SolverSpec(kind="exact")), log=lambda *_: None
    )["rows"]
    (regime,) = [r["regime"] for r in rows if "_raw" in r]
    assert regime["regime"] == "not applicable" and "integral action" in regime["why"]
    fits = [r for r in rows if "_raw" not in r]
    assert fits and all(np.isnan(r["predicted"]) for r in fits)


# the zoh periods of configs/worstcase.yaml, and the local slopes of its x2 curve
ZOH_H = np.array([0.004, 0.008, 0.012, 0.016, 0.024, 0.032, 0.048, 0.064])
X2_SLOPES = [50.6, 5.71, 6.41, 6.0, 6.0, 6.0, 6.0]


def _with_slopes(h, slopes, scale=1.0):
    """A curve over h whose slopes between neighbouring levels in log-log are ``slopes``."""
    return scale * np.exp(
        np.concatenate([[0.0], np.cumsum(np.multiply(slopes, np.diff(np.log(h))))])
    )


def test_verdict_on_exact_and_drifting_power_laws():
    """Known answers: an exact power law h^p is 'yes' at p and 'no' elsewhere; a curve whose
    local slopes drift (50.6 then 5.7-6.4, then 6: the committed zoh x2 curve) is
    'indeterminate' although its widened interval [5.71, 50.6] holds the prediction 6."""
    from hyperjax.analysis.margins import SLOPE_SPREAD

    h = ZOH_H
    exact = mg.fit_power_law(np.repeat(h, 2), np.repeat(3.0 * h**6, 2), bootstrap=50)
    np.testing.assert_allclose(exact.local, 6.0, rtol=1e-9)
    assert exact.slope_spread < 1e-9 and exact.p == pytest.approx(6.0)
    assert exact.verdict(6.0, SLOPE_SPREAD) == "yes"
    assert exact.verdict(7.0, SLOPE_SPREAD) == exact.verdict(5.0, SLOPE_SPREAD) == "no"
    assert exact.verdict(float("nan"), SLOPE_SPREAD) == ""
    drift = mg.fit_power_law(h, _with_slopes(h, X2_SLOPES, 1e-80), bootstrap=50)
    np.testing.assert_allclose(drift.local, X2_SLOPES, rtol=1e-9)
    assert drift.p == pytest.approx(13.8, abs=0.05)  # the committed fit: p = 13.8
    assert drift.spread_low <= 6.0 <= drift.spread_high  # the widening alone holds it
    assert drift.slope_spread == pytest.approx(50.6 - 5.71) and SLOPE_SPREAD == 0.5
    assert drift.verdict(6.0, SLOPE_SPREAD) == "indeterminate"
    # slopes within the tolerance (a spread of 0.4 around 6): one regime, judged
    mild = mg.fit_power_law(h, _with_slopes(h, np.linspace(5.8, 6.2, 7)), bootstrap=50)
    assert 0 < mild.slope_spread <= SLOPE_SPREAD and mild.verdict(6.0, SLOPE_SPREAD) == "yes"


def test_zoh_fit_rows_judge_drifting_slopes_indeterminate(tmp_path):
    """The study's own rows (study._fit_rows) on synthetic zoh tails: x1 ~ h^7 and x3 ~ h^4.5
    are exact power laws ('yes' for 7, 'no' for 5), x2 drifts like the committed x2 curve
    (p = 13.8 in [5.71, 50.6] around the prediction 6): 'indeterminate', not 'yes'."""
    text = CONFIG.format(
        horizon=6.0, tail=2.0, x0=0.5, levels="[1.0e-4, 1.0e-3]", hold=0.004, seeds=1
    )
    path = tmp_path / "wc.yaml"
    path.write_text(textwrap.dedent(text))
    cfg = study.load_worstcase_config(path)
    loop = study._Loop(cfg, "finite_time", SolverSpec(kind="exact"))
    h = ZOH_H
    tails = np.stack([1e3 * h**7, _with_slopes(h, X2_SLOPES, 1e-80), 1e2 * h**4.5], axis=1)
    obs = study._Observed(
        study.SAMPLING_AXES["zoh"], h, {"max": tails}, np.ones(h.size, bool), None, np.zeros(3)
    )
    rows, regime = study._fit_rows(loop, obs, np.zeros(3))
    assert regime["regime"] == "homogeneous"
    got = {r["component"]: r for r in rows if r["fit"] == "tail max vs h"}
    np.testing.assert_allclose([got[c]["predicted"] for c in ("x1", "x2", "x3")], [7, 6, 5])
    assert got["x2"]["p_low"] <= 6.0 <= got["x2"]["p_high"]
    assert [got[c]["inside"] for c in ("x1", "x2", "x3")] == ["yes", "indeterminate", "no"]
