"""Tests of the LMI gain designs: certified output, bounds, bisection, errors."""

from __future__ import annotations

import numpy as np
import pytest

import hyperjax.design.lmi as lmi
from hyperjax.design.certify import certify
from hyperjax.design.lmi import (
    design_finite_time,
    design_hyperexponential,
    design_hyperexponential_fixed_time,
)
from hyperjax.design.presets import Design
from hyperjax.errors import InvalidParameterError, LMIInfeasibleError


def _certified_rate(d: Design) -> float:
    c = d.certificate
    return c.finite_time_rate if d.rate_kind == "finite_time" else c.hyperexponential_rate


DESIGNS = [
    ("finite_time", lambda n, **kw: design_finite_time(n, 0.5, **kw)),
    ("hyperexponential", lambda n, **kw: design_hyperexponential(n, 0.5, **kw)),
    (
        "hyperexponential_fixed_time",
        lambda n, **kw: design_hyperexponential_fixed_time(n, 0.5, 0.5, **kw),
    ),
]


@pytest.mark.parametrize(("kind", "design"), DESIGNS, ids=[k for k, _ in DESIGNS])
@pytest.mark.parametrize("n", [3, 4])
def test_fixed_rate_design_is_certified(kind, design, n: int) -> None:
    d = design(n, rate=0.3)
    assert isinstance(d, Design) and d.rate_kind == kind and d.rate == 0.3
    assert d.P.shape == (n, n) and d.K.shape == (n,)
    assert d.certificate.valid
    assert _certified_rate(d) >= 0.3 * (1 - 1e-6)
    # Second formula, in the LMIs' own coordinates: X = P^-1, Y = K X (no certify, no plant).
    assert d.mu == 0.5
    X = np.linalg.inv(d.P)
    X = 0.5 * (X + X.T)
    Y = d.K.reshape(1, n) @ X
    A = np.diag(np.ones(n - 1), k=1)
    B = np.eye(n)[:, -1:]
    H = np.diag([1.0 + (n - i) * 0.5 for i in range(1, n + 1)])
    XH = X @ H + H @ X
    lie = A @ X + X @ A.T + B @ Y + Y.T @ B.T
    decay = lie + 0.3 * (X if kind == "finite_time" else XH)
    tol = 1e-8 * (np.linalg.norm(lie, 2) + np.linalg.norm(XH, 2))
    assert np.linalg.eigvalsh(0.5 * (decay + decay.T))[-1] <= tol
    assert np.linalg.eigvalsh(X)[0] > 0 and np.linalg.eigvalsh(XH)[0] > tol
    if kind == "hyperexponential_fixed_time":
        Hbar = np.diag([1.0 + (i - 1) * 0.5 for i in range(1, n + 1)])
        assert d.nu == 0.5 and np.linalg.eigvalsh(X @ Hbar + Hbar @ X)[0] > tol
    # and the attached certificate belongs to the returned (P, K), not to another iterate
    assert d.certificate == certify(d.P, d.K, d.mu, nu=d.nu)
    assert d.solver_status.startswith("CLARABEL:")


@pytest.mark.parametrize(("kind", "design"), DESIGNS, ids=[k for k, _ in DESIGNS])
def test_maximised_rate_with_gain_bound(kind, design) -> None:
    d = design(3, gain_bound=10.0)
    print(f"{kind}: maximal rate with |K| <= 10: {d.rate:.6g} (|K| = {np.linalg.norm(d.K):.4g})")
    assert d.certificate.valid and d.gain_bound == 10.0
    assert np.linalg.norm(d.K) <= 10.0 * (1 + 1e-6)
    assert _certified_rate(d) >= d.rate * (1 - 1e-6)
    with pytest.raises(LMIInfeasibleError, match=r"gain_bound=10"):
        design(3, rate=d.rate * (1 + 1e-3), gain_bound=10.0)


def test_maximised_rate_with_cond_bound_and_n4() -> None:
    d = design_finite_time(4, 0.5, cond_bound=20.0)
    c = d.certificate
    assert c.valid and c.P_max_eig / c.P_min_eig <= 20.0 * (1 + 1e-6)
    assert c.finite_time_rate >= d.rate * (1 - 1e-6)


def test_max_rate_caps_the_bisection() -> None:
    d = design_hyperexponential(3, 0.5, gain_bound=10.0, max_rate=0.1)
    assert d.rate == 0.1 and "capped" in d.name


@pytest.mark.parametrize(("kind", "design"), DESIGNS, ids=[k for k, _ in DESIGNS])
def test_unbounded_maximisation_is_refused(kind, design) -> None:
    with pytest.raises(InvalidParameterError, match="gain_bound.*cond_bound"):
        design(3)


def test_infeasible_hbar_constraint_is_named() -> None:
    # With cond(X) <= 10, LMIHypC at gamma=0.3 is feasible but X Hbar + Hbar X > 0 is not
    # for nu=100: decay forces X_12 <~ -gamma q_1 X_11, Hbar forces |X_12| small.
    design_hyperexponential(3, 0.5, rate=0.3, cond_bound=10.0)
    with pytest.raises(LMIInfeasibleError, match=r"X Hbar \+ Hbar X .*nu=100"):
        design_hyperexponential_fixed_time(3, 0.5, 100.0, rate=0.3, cond_bound=10.0)


def test_too_large_rate_names_the_decay_inequality() -> None:
    with pytest.raises(LMIInfeasibleError, match=r"decay inequality at rate a=50.*gain_bound=2"):
        design_finite_time(3, 0.5, rate=50.0, gain_bound=2.0)


def test_no_positive_rate_under_a_tight_cond_bound() -> None:
    # X close to I cannot make the chain's (1, 1) decay entry 2 X_12 + a X_11 negative enough.
    with pytest.raises(LMIInfeasibleError, match="every rate.*cond_bound=1.1"):
        design_finite_time(3, 0.5, cond_bound=1.1)


def test_falls_back_to_scs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(lmi.cp, "installed_solvers", lambda: ["SCS"])
    d = design_hyperexponential(3, 0.2, rate=0.3)
    assert d.solver_status.startswith("SCS:") and d.certificate.valid
    assert d.certificate.hyperexponential_rate >= 0.3 * (1 - 1e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"n": 1, "mu": 0.5, "rate": 1.0}, "n must be >= 2"),
        ({"n": 3.0, "mu": 0.5, "rate": 1.0}, "integer"),
        ({"n": 3, "mu": 0.0, "rate": 1.0}, r"\(0, 1\]"),
        ({"n": 3, "mu": 1.5, "rate": 1.0}, r"\(0, 1\]"),
        ({"n": 3, "mu": 0.5, "rate": -1.0}, "rate must be a finite number > 0"),
        ({"n": 3, "mu": 0.5, "rate": float("nan")}, "rate must be a finite number"),
        ({"n": 3, "mu": 0.5, "gain_bound": float("inf")}, "gain_bound"),
        ({"n": 3, "mu": 0.5, "cond_bound": 1.0}, "cond_bound must be a finite number > 1"),
        ({"n": 3, "mu": 0.5, "rate": 1.0, "margin": 0.0}, "margin"),
        ({"n": 3, "mu": 0.5, "gain_bound": 5.0, "max_rate": -1.0}, "max_rate"),
        ({"n": 3, "mu": 0.5, "rate": 1.0, "solver": "OSQP"}, "SDP-capable"),
    ],
)
def test_input_errors(kwargs: dict, match: str) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        design_finite_time(**kwargs)


def test_fixed_time_nu_is_validated() -> None:
    with pytest.raises(InvalidParameterError, match="nu"):
        design_hyperexponential_fixed_time(3, 0.5, 0.0, rate=0.3)


def test_block_fixed_time_design_meets_the_block_weights() -> None:
    # blocks (3, 1): Hbar = diag(1, 1 + nu, 1 + 2 nu, 1), the last weight 1 in every block
    nu = 1.0
    d = design_hyperexponential_fixed_time(4, 0.5, nu, gain_bound=20.0, blocks=(3, 1))
    Hbar = np.diag([1.0, 1.0 + nu, 1.0 + 2 * nu, 1.0])
    assert np.linalg.eigvalsh(Hbar @ d.P + d.P @ Hbar)[0] > 0
    assert d.certificate.valid and d.K.shape == (2, 4)
    assert np.linalg.norm(d.K, 2) <= 20.0 * (1 + 1e-6)
