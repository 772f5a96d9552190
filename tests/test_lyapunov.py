"""Decrease inequalities along simulated trajectories; a wrong gain is flagged."""

import numpy as np
import pytest

from hyperjax.batch import grid, simulate
from hyperjax.certify import certify
from hyperjax.ilf import make_gains
from hyperjax.lyapunov import decrease_margins, worst_margin
from hyperjax.presets import PAPER_K, PAPER_P
from hyperjax.rollout import RolloutConfig


def trajectory_states(controller, gains, x0=(1.5, 0.0, 0.0)):
    cfg = RolloutConfig(
        controller=controller, dt=5e-3, steps=1200, integrator="exact", trace_every=4, tail_steps=10
    )
    sc, _ = grid(x0=[list(x0)], gains=gains)
    _, tr = simulate(cfg, sc)
    return tr.x[0]


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_he_decrease_holds_along_trajectory(mu):
    g = make_gains(PAPER_P, PAPER_K, mu)
    cert = certify(PAPER_P, PAPER_K, mu)
    xs = trajectory_states("hyperexponential", g)
    assert np.any(np.einsum("ij,jk,ik->i", xs, PAPER_P, xs) > 1)  # visits both branches
    worst, _ = worst_margin(
        "hyperexponential", xs, g, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
    )
    assert worst >= -1e-9


def test_ft_decrease_holds_along_trajectory():
    g = make_gains(PAPER_P, PAPER_K, 0.5)
    cert = certify(PAPER_P, PAPER_K, 0.5)
    xs = trajectory_states("finite_time", g)
    assert worst_margin("finite_time", xs, g, rate=cert.finite_time_rate)[0] >= -1e-9


def test_wrong_gain_is_flagged():
    """A gain that the certificate does not cover breaks the inequality somewhere."""
    cert = certify(PAPER_P, PAPER_K, 0.2)
    wrong = make_gains(PAPER_P, PAPER_K * np.array([1.0, 0.2, 1.0]), 0.2)
    xs = trajectory_states("hyperexponential", make_gains(PAPER_P, PAPER_K, 0.2))
    margins = decrease_margins(
        "hyperexponential", xs, wrong, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
    )
    assert margins.min() < -1e-3
    ft = decrease_margins("finite_time", xs, wrong, rate=cert.finite_time_rate)
    assert ft.min() < -1e-3
