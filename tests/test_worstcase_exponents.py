"""Accuracy exponents of the worst-case study: each prediction against a simulation in its own
regime (white, slow, floored), the regime decision on known cases, and the local slopes."""

from __future__ import annotations

import numpy as np
import pytest

from hyperjax.analysis import margins as mg
from hyperjax.core.plant import chain_matrices
from hyperjax.studies.config import DesignConfig
from hyperjax.studies.plan import design_of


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


def test_local_slopes_widen_the_interval():
    # slope 1 then 2: the least-squares fit sits between, the interval reaches both
    levels = np.array([1.0, 10.0, 100.0])
    fit = mg.fit_power_law(levels, np.array([1.0, 10.0, 1000.0]), bootstrap=50)
    np.testing.assert_allclose(fit.local, [1.0, 2.0])
    assert fit.spread_low <= 1.0 and fit.spread_high >= 2.0
    np.testing.assert_allclose(mg.predicted_exponents("held_input", 3, 0.2), [7.0, 6.0, 5.0])
    np.testing.assert_allclose(mg.predicted_exponents("linear", 3, 0.2), [1.0, 1.0, 1.0])
