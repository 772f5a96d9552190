"""Upgrade of a user's linear gain to the FT / HE ILF laws (hyperjax.design.upgrade).

Checked against computations that do not use the module: the law on the level set x'Px = 1
(where it must equal the user's u = K x), the certified rates by scipy generalised eigenvalues
of a closed loop built from the user's K in the plant's coordinates, and the admissible range
of mu by a scan that solves the LMI in X = P^-1 (not P), in time-scaled (not balanced)
coordinates, with SCS (not Clarabel), and checks P = X^-1 with scipy.linalg.eigh; for two
integrators, by the Shorten-Narendra criterion for a common quadratic Lyapunov function.
"""

from pathlib import Path

import cvxpy as cp
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import yaml

from hyperjax import cli
from hyperjax.core.canonical import canonical_form
from hyperjax.core.controllers import apply_level, feedback, gain_level
from hyperjax.core.ilf import Family, make_gains, with_blocks
from hyperjax.core.solvers import ExactSolver
from hyperjax.design.upgrade import UpgradeDesign, admissible_mu, upgrade_linear
from hyperjax.errors import ConfigError, InvalidParameterError
from hyperjax.studies.config import load_config
from hyperjax.studies.plan import build_designs, plan

ROOT = Path(__file__).resolve().parents[1]
CARTPOLE = yaml.safe_load((ROOT / "configs" / "cartpole.yaml").read_text())["plant"]
A_CP = np.array(CARTPOLE["A"], dtype=float)
B_CP = np.array(CARTPOLE["B"], dtype=float)
MIMO = yaml.safe_load((ROOT / "configs" / "mimo.yaml").read_text())["plant"]
A_MIMO = np.array(MIMO["A"], dtype=float)
B_MIMO = np.array(MIMO["B"], dtype=float)
FAMILIES = (Family.FINITE_TIME, Family.HYPEREXPONENTIAL)


def lqr(A, B, Q, R):
    """The LQR gain of u = K x (K = -R^-1 B' X, X from the continuous Riccati equation)."""
    X = scipy.linalg.solve_continuous_are(A, B, Q, R)
    return -np.linalg.solve(R, B.T @ X)


K_LQR = lqr(A_CP, B_CP, np.diag([1.0, 1.0, 10.0, 1.0]), np.eye(1))
K_MIMO = lqr(A_MIMO, B_MIMO, np.eye(4), np.eye(2))


def placed(poles, scale=1.0):
    """A cart-pole gain u = K x placing A + B K's poles at ``scale * poles`` (via the chain)."""
    cf = canonical_form(A_CP, B_CP)
    c = np.real(np.poly(np.asarray(poles) * scale))
    return cf.plant_gain(-c[1:][::-1])


# lightly damped poles: a K whose admissible range is a proper part of (0, 1]
OSCILLATORY = [-0.01 + 1j, -0.01 - 1j, -0.02 + 0.8j, -0.02 - 0.8j]
K_OSC = placed(OSCILLATORY)


def canonical_loop(A, B, K):
    """(A_cl of the canonical form, computed from T^-1 (A + B K) T, and the blocks)."""
    cf = canonical_form(A, B)
    return cf.T_inv @ (A + B @ K) @ cf.T, cf.indices


def weights_of(blocks, mu):
    return np.concatenate([1.0 + (nj - np.arange(1, nj + 1)) * mu for nj in blocks])


def independent_feasible(A_cl, blocks, mu):
    """Whether X > 0 with A X + X A' < 0 and X H + H X > 0 exists (so P = X^-1 has
    P A + A'P < 0 and HP + PH > 0): SCS on time-scaled chain coordinates, scipy eigen-checks."""
    n = A_cl.shape[0]
    lam = np.prod(np.abs(np.linalg.eigvals(A_cl))) ** (1.0 / n)
    s = np.concatenate([lam ** np.arange(nj) for nj in blocks])  # diagonal, commutes with H
    A_s = (A_cl * s[None, :] / s[:, None]) / lam  # S^-1 A_cl S / lam, S = diag(s)
    H = np.diag(weights_of(blocks, mu))
    X, t = cp.Variable((n, n), symmetric=True), cp.Variable()
    eye = np.eye(n)
    cons = [
        X >> t * eye,
        0.5 * (X @ H + H @ X) >> t * eye,
        -0.5 * (A_s @ X + X @ A_s.T) >> t * eye,
        cp.trace(X) == 1.0,
    ]
    cp.Problem(cp.Maximize(t), cons).solve(
        solver="SCS", eps_abs=1e-9, eps_rel=1e-9, max_iters=100_000
    )
    if t.value is None or not t.value > 0:
        return False
    P = np.linalg.inv(0.5 * (X.value + X.value.T))
    P = 0.5 * (P + P.T)
    e_P = scipy.linalg.eigh(P, eigvals_only=True)
    e_L = scipy.linalg.eigh(-(P @ A_s + A_s.T @ P), eigvals_only=True)
    e_H = scipy.linalg.eigh(H @ P + P @ H, eigvals_only=True)
    return bool(min(e_P[0], e_L[0], e_H[0]) > 1e-9 * e_P[-1])


def scipy_rates(P, A_cl, blocks, mu):
    S = -(P @ A_cl + A_cl.T @ P)
    H = np.diag(weights_of(blocks, mu))
    a = scipy.linalg.eigh(S, P, eigvals_only=True)[0]
    gamma = scipy.linalg.eigh(S, H @ P + P @ H, eigvals_only=True)[0]
    return a, gamma


# ---------------------------------------------------------------- the admissible range


def test_cartpole_lqr_gain_admits_every_degree():
    """The LQR gain's range is all of (0, 1]; the independent scan agrees at every grid mu."""
    assert admissible_mu(A_CP, B_CP, K_LQR) == (0.0, 1.0)
    A_cl, blocks = canonical_loop(A_CP, B_CP, K_LQR)
    for mu in (0.05, 0.2, 0.35, 0.5, 0.65, 0.8, 1.0):
        assert independent_feasible(A_cl, blocks, mu), mu


def test_lightly_damped_gain_range_matches_an_independent_scan():
    """A proper range (0, mu_hi]: the scan is feasible on an interval whose end is within one
    grid step (0.005) of mu_hi."""
    lo, hi = admissible_mu(A_CP, B_CP, K_OSC)
    assert lo == 0.0 and 0.3 < hi < 0.4
    A_cl, blocks = canonical_loop(A_CP, B_CP, K_OSC)
    grid = np.round(np.concatenate([[0.05, 0.15, 0.25], np.arange(0.3, 0.4, 0.005), [0.6, 1.0]]), 4)
    feasible = [independent_feasible(A_cl, blocks, mu) for mu in grid]
    n_ok = feasible.index(False)
    assert all(feasible[:n_ok]) and not any(feasible[n_ok:]), list(zip(grid, feasible, strict=True))
    last_ok, first_bad = grid[n_ok - 1], grid[n_ok]
    assert last_ok - 0.005 <= hi <= first_bad, (last_ok, hi, first_bad)


def test_badly_scaled_coordinates_give_a_conservative_range():
    """Feasibility is invariant under time scaling, so the poles of K_OSC times 10 have the same
    exact range; their canonical coordinates are scaled 10^3 apart, and the certificate's
    relative floor (1e-9 of lambda_max(P)) then certifies less of it, never more."""
    _, hi = admissible_mu(A_CP, B_CP, K_OSC)
    _, hi_fast = admissible_mu(A_CP, B_CP, placed(OSCILLATORY, 10.0))
    assert 0.25 < hi_fast <= hi
    _, hi_slow = admissible_mu(A_CP, B_CP, placed(OSCILLATORY, 0.1))
    assert abs(hi_slow - hi) <= 1e-3  # well-scaled coordinates: the same range


def test_two_integrators_admit_every_degree(rng):
    """Shorten-Narendra: two Hurwitz 2x2 matrices A1, A2 have a common quadratic Lyapunov
    function iff A1 A2 and A1 A2^-1 have no negative real eigenvalue; with A1 = A_cl and
    A2 = -H that holds for every stabilising K of the double integrator and every mu."""
    A, B = np.eye(2, k=1), np.eye(2)[:, [1]]
    for _ in range(4):
        K = -np.exp(rng.uniform(-2.0, 2.0, size=(1, 2)))  # K1, K2 < 0: Hurwitz
        A_cl = A + B @ K
        for mu in (0.1, 0.5, 1.0):
            H = np.diag([1.0 + mu, 1.0])
            for M in (A_cl @ -H, A_cl @ np.linalg.inv(-H)):
                ev = np.linalg.eigvals(M)
                assert not np.any((np.abs(ev.imag) < 1e-12) & (ev.real < 0))
        assert admissible_mu(A, B, K) == (0.0, 1.0)


# ---------------------------------------------------------------- the upgraded laws


@pytest.fixture(scope="module")
def upgrades():
    """Upgrades of the cart-pole LQR and the two-input LQR gains at two degrees."""
    out = {}
    for name, (A, B, K) in {
        "cartpole": (A_CP, B_CP, K_LQR),
        "mimo": (A_MIMO, B_MIMO, K_MIMO),
    }.items():
        for mu in (0.2, 0.5):
            out[name, mu] = (A, B, K, upgrade_linear(A, B, K, mu, radius=0.5))
    return out


@pytest.mark.parametrize("family", FAMILIES)
@pytest.mark.parametrize("case", [("cartpole", 0.2), ("cartpole", 0.5), ("mimo", 0.2)])
def test_upgraded_law_is_the_linear_law_on_the_level_set(upgrades, rng, case, family):
    """On z'Pz = 1: the law with V = 1 (gain_level / apply_level), and with V from the exact
    solver (feedback), gives v = K_c z, so u = F z + G v = K x (the user's), to 1e-12."""
    A, B, K, d = upgrades[case]
    cf = d.canonical
    blocks = None if cf.m == 1 else cf.indices
    g = with_blocks(make_gains(d.P, d.K, d.mu), blocks)
    solver = ExactSolver()
    K_c = np.atleast_2d(d.K)
    for _ in range(12):
        w = rng.standard_normal(cf.n)
        z = w / np.sqrt(w @ d.P @ w)
        x = cf.from_canonical(z)
        want = K @ x
        lin = K_c @ z
        scale = np.abs(K_c).sum() * np.abs(z).max()
        lv = gain_level(family, jnp.asarray(0.0), jnp.asarray(False), g)
        v0 = np.atleast_1d(np.asarray(apply_level(lv, jnp.asarray(z), g)))
        np.testing.assert_allclose(v0, lin, rtol=0, atol=1e-12 * scale)
        _, log_v, outer = solver.update(solver.init(), family, jnp.asarray(z), g, 0.0)
        assert abs(float(log_v)) < 1e-12
        v = np.atleast_1d(np.asarray(feedback(family, log_v, outer, jnp.asarray(z), g)))
        np.testing.assert_allclose(v, lin, rtol=0, atol=1e-12 * scale)
        u = cf.F @ z + cf.G @ v
        u_scale = np.abs(K).sum() * np.abs(x).max()
        np.testing.assert_allclose(u, want, rtol=0, atol=1e-12 * u_scale)


@pytest.mark.parametrize("case", [("cartpole", 0.2), ("cartpole", 0.5), ("mimo", 0.2)])
def test_upgraded_closed_loop_is_certified(upgrades, case):
    """The certificate holds, and scipy's rates from T^-1 (A + B K) T (the user's K in x)
    agree with it; P's level set touches the ball |x| <= radius."""
    A, B, K, d = upgrades[case]
    assert isinstance(d, UpgradeDesign) and d.rate_kind == "upgrade"
    assert d.certificate.valid and d.mu_range == (0.0, 1.0)
    A_cl, blocks = canonical_loop(A, B, K)
    a, gamma = scipy_rates(d.P, A_cl, blocks, d.mu)
    assert a > 0 and gamma > 0
    np.testing.assert_allclose(
        [a, gamma],
        [d.certificate.finite_time_rate, d.certificate.hyperexponential_rate],
        rtol=1e-7,
    )
    H = np.diag(weights_of(blocks, d.mu))
    assert scipy.linalg.eigh(H @ d.P + d.P @ H, eigvals_only=True)[0] > 0
    assert d.rate == d.certificate.finite_time_rate
    P_x = d.canonical.T_inv.T @ d.P @ d.canonical.T_inv
    assert np.linalg.eigvalsh(P_x)[-1] == pytest.approx(1.0 / d.radius**2, rel=1e-12)
    np.testing.assert_allclose(d.canonical.plant_gain(d.K), K, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(d.K_linear, K)


def test_chain_gain_is_used_as_given():
    """On the chain itself the canonical form is the identity and K_c = K."""
    A, B = np.eye(3, k=1), np.eye(3)[:, [2]]
    K = np.array([[-1.0, -3.0, -3.0]])
    d = upgrade_linear(A, B, K, 0.5)
    np.testing.assert_array_equal(d.K, K[0])
    assert d.certificate.valid and d.canonical.is_identity


# ---------------------------------------------------------------- refusals


def test_mu_outside_the_range_is_refused_with_the_range():
    _, hi = admissible_mu(A_CP, B_CP, K_OSC)
    rng_text = f"(0, {hi:g}]"
    for mu in (hi + 0.01, 0.9):
        with pytest.raises(InvalidParameterError, match="outside the admissible range") as exc:
            upgrade_linear(A_CP, B_CP, K_OSC, mu)
        assert rng_text in str(exc.value)
    assert upgrade_linear(A_CP, B_CP, K_OSC, hi).certificate.valid  # the end itself is in
    for mu in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(InvalidParameterError, match=r"admissible range \(0, 1\]"):
            upgrade_linear(A_CP, B_CP, K_LQR, mu)


def test_bad_gains_are_refused():
    with pytest.raises(InvalidParameterError, match="does not stabilise"):
        admissible_mu(A_CP, B_CP, np.zeros((1, 4)))
    with pytest.raises(InvalidParameterError, match=r"\[m, n\] = \[1, 4\]"):
        admissible_mu(A_CP, B_CP, np.ones((2, 4)))
    with pytest.raises(InvalidParameterError, match="radius"):
        upgrade_linear(A_CP, B_CP, K_LQR, 0.5, radius=0.0)


# ---------------------------------------------------------------- YAML


def _upgrade_yaml(K, mu, extra=""):
    rows = ", ".join(repr(float(v)) for v in np.ravel(K))
    return (
        "name: up\n"
        f"plant:\n  A: {A_CP.tolist()}\n  B: {B_CP.tolist()}\n"
        f"design:\n  upgrade: {{K: [[{rows}]]{extra}}}\n  mu: {mu}\n"
        "controllers: [linear, finite_time, hyperexponential]\n"
        "simulation: {dt: 0.001, horizon: 0.1}\n"
        "grid: {x0: [[0.0, 0.0, 0.1, 0.0]], seeds: 1}\n"
        "metrics: {tail_window: 0.05}\n"
        "outputs: {chunk_size: 4, traces: 0}\n"
    )


def test_yaml_mu_outside_the_range_exits_2(tmp_path, capsys):
    _, hi = admissible_mu(A_CP, B_CP, K_OSC)
    path = tmp_path / "bad.yaml"
    path.write_text(_upgrade_yaml(K_OSC, "[0.2, 0.5]"))
    out = tmp_path / "out"
    assert cli.main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "design.mu[1] (line 7): mu = 0.5 is outside the admissible range" in err, err
    assert f"(0, {hi:g}]" in err and "Traceback" not in err
    assert cli.main(["sweep", str(path), "--out", str(out)]) == 2
    assert "outside the admissible range" in capsys.readouterr().err
    assert not out.exists()  # refused before anything runs
    path.write_text(_upgrade_yaml(np.zeros(4), "0.2"))
    assert cli.main(["validate", str(path)]) == 2
    assert "design.upgrade.K (line 6): K does not stabilise" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("design", "message"),
    [
        ("{upgrade: {K: [[1, 2, 3, 4]]}, preset: paper, mu: 0.2}", "give exactly one of"),
        ("{upgrade: {K: [[1, 2, 3, 4]]}, mu: 0.2, rate: 1.0}", "rate applies only to an LMI"),
        ("{upgrade: {K: [[1, 2]]}, mu: 0.2}", "design.upgrade.K (line 4): K must be a matrix"),
        ("{upgrade: {K: [[1, 2, 3, 4]], radius: 0}, mu: 0.2}", "design.upgrade.radius"),
    ],
)
def test_yaml_upgrade_schema(tmp_path, design, message):
    path = tmp_path / "cfg.yaml"
    path.write_text(f"plant:\n  A: {A_CP.tolist()}\n  B: {B_CP.tolist()}\ndesign: {design}\n")
    with pytest.raises(ConfigError) as err:
        load_config(path)
    assert message in str(err.value), str(err.value)


def test_shipped_upgrade_config_plans_the_upgrades(tmp_path):
    """configs/upgrade.yaml: the design axis holds the upgrades at mu = 0.2 and 0.5 of its K
    (a flat K row is read as [[...]]), and the linear controller runs the user's K itself."""
    cfg = load_config(ROOT / "configs" / "upgrade.yaml")
    section = cfg.design[0]
    K = np.array(section.upgrade.K)
    designs = build_designs(cfg)
    assert [label for label, _ in designs] == ["upgrade mu=0.2", "upgrade mu=0.5"]
    for (_, d), mu in zip(designs, (0.2, 0.5), strict=True):
        want = upgrade_linear(A_CP, B_CP, K, mu, radius=section.upgrade.radius)
        np.testing.assert_array_equal(d.P, want.P)
        np.testing.assert_array_equal(d.K, want.K)
        np.testing.assert_allclose(cfg.plant.canonical().plant_gain(d.K), K, atol=1e-12)
        assert d.certificate.valid
    np.testing.assert_allclose(K, K_LQR, rtol=1e-12)  # the file's K is the LQR gain
    p = plan(cfg)
    assert {c.controller for c in p.combos} == {"linear", "finite_time", "hyperexponential"}
    flat = tmp_path / "flat.yaml"
    flat.write_text(_upgrade_yaml(K_LQR, "0.5").replace("K: [[", "K: [").replace("]]}", "]}"))
    assert np.array(load_config(flat).design[0].upgrade.K).shape == (1, 4)
