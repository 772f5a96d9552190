"""Decrease inequalities along simulated trajectories; a wrong gain is flagged."""

import numpy as np
import pytest
from scipy.optimize import brentq

from hyperjax.core.ilf import make_gains
from hyperjax.design.certify import certify
from hyperjax.design.lyapunov import decrease_margins, worst_margin
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig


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


# --- independent check of the margins: numpy + scipy brentq + finite differences ---------------

E1 = np.e - 1.0


def _np_root_log_l(x, P, w):
    """s = ln l with x' D_w(l) P D_w(l) x = 1, by scipy's brentq on ln F(e^s)."""

    def log_f(s):
        z = x * np.exp(w * s)
        return np.log(z @ P @ z)

    lo, hi = -1.0, 1.0
    while log_f(lo) > 0.0:
        lo *= 2.0
    while log_f(hi) < 0.0:
        hi *= 2.0
    return brentq(log_f, lo, hi, xtol=1e-15, rtol=4 * np.finfo(float).eps)


def _np_margins(family, x, P, K, mu, rate, c2):
    """C6 / C7 (or FT) relative margin at x from Theorem 5's formulas, V by brentq, dV/dt by
    implicit differentiation dV/dt = -(dQ/dx f) / (dQ/dV) with both partials by central
    differences."""
    n = len(x)
    q = 1.0 + (n - np.arange(1, n + 1)) * mu
    outer = family == "hyperexponential" and x @ P @ x >= 1.0
    if family == "finite_time":
        l_of = lambda lv: np.exp(-lv)  # noqa: E731  (l = 1/V)
        w = q
    elif outer:
        l_of = lambda lv: np.exp(-lv)  # noqa: E731  (Q2 = x'Px / V^2 - 1)
        w = np.ones(n)
    else:
        l_of = lambda lv: np.log1p(E1 * np.exp(-lv))  # noqa: E731  (rho(V))
        w = q
    s = _np_root_log_l(x, P, w)
    lv = -s if (family == "finite_time" or outer) else np.log(E1) - np.log(np.expm1(np.exp(s)))

    def Q(log_v, y):
        z = y * l_of(log_v) ** w
        return z @ P @ z - 1.0

    assert abs(Q(lv, x)) < 1e-12  # V solves the ILF equation
    l = l_of(lv)
    # closed loop: x' = A x + B u, u = rho^(mu-1) K D(rho) x inside, K x outside (hypcon);
    # u = l^(mu-1) K D(l) x for finite time (contrmimo)
    u = K @ x if outer else l ** (mu - 1.0) * K @ (x * l**w)
    f = np.append(x[1:], u)
    t = 1e-3 * np.linalg.norm(x) / np.linalg.norm(f)  # Q is quadratic in x: exact up to rounding
    dq_dx_f = (Q(lv, x + t * f) - Q(lv, x - t * f)) / (2 * t)
    h = 1e-4
    v_dq_dv = (Q(lv + h, x) - Q(lv - h, x)) / (2 * h)  # V dQ/dV = dQ/d ln V
    v = np.exp(lv)
    v_dot = -v * dq_dx_f / v_dq_dv
    if family == "finite_time":
        bound = rate * l**mu  # dQ/dx f <= -a l^mu
        return (-bound - dq_dx_f) / bound
    if outer:
        bound = c2 * v  # C7: dV/dt <= -c2 V
    else:
        bound = rate * v * (v + E1) / E1 * l ** (1.0 + mu)  # C6: dV/dt <= -gamma V (..) rho^(1+mu)
    return (-v_dot - bound) / bound


def _random_states(rng, P, levels):
    """One state per level of x'Px, in random directions."""
    d = rng.normal(size=(len(levels), P.shape[0]))
    return d * np.sqrt(np.asarray(levels) / np.einsum("ij,jk,ik->i", d, P, d))[:, None]


@pytest.mark.parametrize("mu", [0.2, 0.5])
def test_margins_match_theorem5_closed_forms(mu, rng):
    """C6 / C7 margins at random states equal an independent numpy evaluation of Theorem 5."""
    cert = certify(PAPER_P, PAPER_K, mu)
    gamma, c2 = cert.hyperexponential_rate, cert.finite_time_rate / 2
    levels = np.concatenate([10.0 ** rng.uniform(-6, -0.1, size=12), rng.uniform(1.1, 9.0, 4)])
    xs = _random_states(rng, PAPER_P, levels)
    g = make_gains(PAPER_P, PAPER_K, mu)
    got = decrease_margins("hyperexponential", xs, g, rate=gamma, c2=c2)
    ref = np.array(
        [_np_margins("hyperexponential", x, PAPER_P, PAPER_K, mu, gamma, c2) for x in xs]
    )
    # the proof's chain in closed form, at z = D(rho) x (inner) and x (outer):
    # margin = -1 - z'(P A_cl + A_cl'P) z / (gamma z'(HP + PH) z), resp. -1 - x'Lx / (2 c2 x'Px)
    A_cl = np.diag(np.ones(2), k=1)
    A_cl[2] += PAPER_K
    L = PAPER_P @ A_cl + A_cl.T @ PAPER_P
    H = np.diag(1.0 + np.array([2.0, 1.0, 0.0]) * mu)
    for x, m in zip(xs, ref, strict=True):
        if x @ PAPER_P @ x < 1.0:
            z = x * np.exp(_np_root_log_l(x, PAPER_P, np.diag(H)) * np.diag(H))
            closed = -1.0 - (z @ L @ z) / (gamma * z @ (H @ PAPER_P + PAPER_P @ H) @ z)
        else:
            closed = -1.0 - (x @ L @ x) / (2.0 * c2 * x @ PAPER_P @ x)
        assert m == pytest.approx(closed, abs=1e-7)
    print(f"mu={mu}: margins {np.round(ref, 4)}")
    assert np.all(ref >= -1e-9)  # Theorem 5: the certified rates satisfy C6 / C7
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)


def test_ft_margins_match_numpy(rng):
    cert = certify(PAPER_P, PAPER_K, 0.5)
    xs = _random_states(rng, PAPER_P, 10.0 ** rng.uniform(-3, 1, size=16))
    g = make_gains(PAPER_P, PAPER_K, 0.5)
    got = decrease_margins("finite_time", xs, g, rate=cert.finite_time_rate)
    ref = [
        _np_margins("finite_time", x, PAPER_P, PAPER_K, 0.5, cert.finite_time_rate, None)
        for x in xs
    ]
    np.testing.assert_allclose(got, ref, rtol=1e-6, atol=1e-6)


def test_non_finite_margin_is_nan_not_pass():
    """A margin that cannot be evaluated is NaN (a failure), never +inf; x = 0 is +inf."""
    cert = certify(PAPER_P, PAPER_K, 0.2)
    bad = make_gains(PAPER_P, PAPER_K * np.array([np.nan, 1.0, 1.0]), 0.2)
    xs = np.zeros((16, 3))  # 16 states: the shape the tests above compiled for
    xs[0], xs[1] = [0.3, -0.1, 0.05], [1.5, 0.0, 0.0]  # inside and outside x'Px < 1
    for family in ("hyperexponential", "finite_time"):
        m = decrease_margins(
            family, xs, bad, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
        )
        assert np.isnan(m[0]) and np.isnan(m[1]) and np.all(m[2:] == np.inf)
        worst, i = worst_margin(
            family, xs, bad, rate=cert.hyperexponential_rate, c2=cert.finite_time_rate / 2
        )
        assert np.isnan(worst) and i == 0
        assert not worst >= -1e-9  # the check every caller makes fails
