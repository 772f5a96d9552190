"""Tests of the independent (P, K) certificate and of the paper's preset gains."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from hyperjax.core.plant import closed_loop_matrix, fixed_time_weights, weight_matrix
from hyperjax.design.certify import Certificate, certify
from hyperjax.design.presets import PAPER_K, PAPER_P, Design, paper_design
from hyperjax.errors import CertificateError, InvalidParameterError


def _lie(P: np.ndarray, K: np.ndarray) -> np.ndarray:
    A_cl = closed_loop_matrix(K)
    return P @ A_cl + A_cl.T @ P


def _chain(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the chain of n integrators, written out here (not hyperjax.core.plant's)."""
    A = np.zeros((n, n))
    for i in range(n - 1):
        A[i, i + 1] = 1.0
    B = np.zeros((n, 1))
    B[n - 1, 0] = 1.0
    return A, B


def independent_rates(P, K, mu: float) -> tuple[float, float]:
    """(largest a, largest gamma) of the FT and HE LMIs in P coordinates, by scipy alone.

    P A_cl + A_cl' P + a P <= 0 and P A_cl + A_cl' P + gamma (HP + PH) <= 0 hold exactly up to
    the smallest generalised eigenvalue of S = -(P A_cl + A_cl' P) relative to P (to HP + PH),
    H = diag(1 + (n - i) mu), i = 1..n.
    """
    P = np.asarray(P, dtype=float)
    n = P.shape[0]
    A, B = _chain(n)
    A_cl = A + B @ np.asarray(K, dtype=float).reshape(1, n)
    S = -(P @ A_cl + A_cl.T @ P)
    H = np.diag([1.0 + (n - i) * mu for i in range(1, n + 1)])
    a = scipy.linalg.eigh(S, P, eigvals_only=True)[0]
    gamma = scipy.linalg.eigh(S, H @ P + P @ H, eigvals_only=True)[0]
    return float(a), float(gamma)


@pytest.mark.parametrize("mu", [0.5, 0.2])
def test_paper_gains_certified(mu: float) -> None:
    """Example 1's P, K satisfy both LMIs (the paper's claim); the rates are scipy's."""
    cert = certify(PAPER_P, PAPER_K, mu)
    a, gamma = independent_rates(PAPER_P, PAPER_K, mu)
    print(
        f"mu={mu}: scipy a={a:.6g} gamma={gamma:.6g}; certify {cert.finite_time_rate:.6g} "
        f"{cert.hyperexponential_rate:.6g}"
    )
    assert a > 0 and gamma > 0  # the paper: P, K satisfy both LMIs for mu = 0.5 and 0.2
    assert cert.finite_time_rate == pytest.approx(a, rel=1e-10)
    assert cert.hyperexponential_rate == pytest.approx(gamma, rel=1e-10)
    H = np.diag([1.0 + (3 - i) * mu for i in range(1, 4)])
    assert cert.P_min_eig == pytest.approx(scipy.linalg.eigh(PAPER_P, eigvals_only=True)[0])
    assert cert.P_max_eig == pytest.approx(scipy.linalg.eigh(PAPER_P, eigvals_only=True)[-1])
    assert cert.HP_min_eig == pytest.approx(
        scipy.linalg.eigh(H @ PAPER_P + PAPER_P @ H, eigvals_only=True)[0]
    )
    assert cert.mu == mu and cert.nu is None and cert.fixed_time_min_eig is None
    assert cert.valid and cert.require() is cert


def test_paper_design_preset() -> None:
    d = paper_design(0.2)
    assert isinstance(d, Design)
    assert d.rate_kind == "preset" and d.nu is None
    assert d.certificate.valid and d.rate == d.certificate.finite_time_rate
    assert d.P.shape == (3, 3) and d.K.shape == (3,)
    with pytest.raises(ValueError):
        PAPER_P[0, 0] = 1.0  # the preset is read-only


def test_destabilising_gain_is_invalid() -> None:
    cert = certify(PAPER_P, -PAPER_K, 0.5)
    assert not cert.valid
    assert cert.finite_time_rate < 0 and cert.hyperexponential_rate < 0
    with pytest.raises(CertificateError, match=r"P A_cl \+ A_cl' P \+ a P <= 0.*largest a = -"):
        cert.require()
    with pytest.raises(CertificateError, match="gamma"):
        cert.require("hyperexponential")


def test_non_positive_P_reports_nan_rate() -> None:
    P = np.diag([1.0, -1.0, 1.0])
    cert = certify(P, PAPER_K, 0.5)
    assert np.isnan(cert.finite_time_rate) and np.isnan(cert.hyperexponential_rate)
    with pytest.raises(CertificateError, match=r"P > 0 fails"):
        cert.require()


@pytest.mark.parametrize("mu", [0.5, 0.2])
def test_rates_are_tight(mu: float) -> None:
    cert = certify(PAPER_P, PAPER_K, mu)
    L = _lie(PAPER_P, PAPER_K)
    scale = np.linalg.norm(L, 2) + np.linalg.norm(PAPER_P, 2)
    a = cert.finite_time_rate
    assert abs(np.linalg.eigvalsh(L + a * PAPER_P)[-1]) < 1e-9 * scale
    assert np.linalg.eigvalsh(L + a * (1 + 1e-6) * PAPER_P)[-1] > 0
    H = weight_matrix(3, mu)
    N = H @ PAPER_P + PAPER_P @ H
    g = cert.hyperexponential_rate
    assert abs(np.linalg.eigvalsh(L + g * N)[-1]) < 1e-9 * (scale + np.linalg.norm(N, 2))
    assert np.linalg.eigvalsh(L + g * (1 + 1e-6) * N)[-1] > 0


def test_rates_match_scipy_generalized_eigenvalues() -> None:
    rng = np.random.default_rng(0)
    for _ in range(5):
        M = rng.normal(size=(4, 4))
        P = M @ M.T + 0.5 * np.eye(4)
        K = rng.normal(size=4)
        mu = float(rng.uniform(0.1, 1.0))
        cert = certify(P, K, mu, nu=0.3)
        S = -_lie(P, K)
        assert cert.finite_time_rate == pytest.approx(
            scipy.linalg.eigh(S, P, eigvals_only=True)[0], rel=1e-9, abs=1e-12
        )
        H = weight_matrix(4, mu)
        N = H @ P + P @ H
        if cert.HP_min_eig > 0:
            assert cert.hyperexponential_rate == pytest.approx(
                scipy.linalg.eigh(S, N, eigvals_only=True)[0], rel=1e-9, abs=1e-12
            )
        else:
            assert np.isnan(cert.hyperexponential_rate)
        Hbar = np.diag(fixed_time_weights(4, 0.3))
        assert cert.fixed_time_min_eig == pytest.approx(
            np.linalg.eigvalsh(Hbar @ P + P @ Hbar)[0], rel=1e-12
        )
        assert cert.HP_min_eig == pytest.approx(np.linalg.eigvalsh(N)[0], rel=1e-12)


def test_fixed_time_requirement() -> None:
    cert = certify(PAPER_P, PAPER_K, 0.5, nu=0.5)
    assert cert.fixed_time_min_eig is not None
    assert cert.valid == (cert.fixed_time_min_eig > 0)
    with pytest.raises(CertificateError, match="nu=None"):
        certify(PAPER_P, PAPER_K, 0.5).require("fixed_time")


def test_accepts_row_gain_and_tiny_asymmetry() -> None:
    P = PAPER_P.copy()
    P[0, 1] += 1e-12
    cert = certify(P, PAPER_K.reshape(1, 3), 0.5)
    assert isinstance(cert, Certificate) and cert.valid


@pytest.mark.parametrize(
    ("P", "K", "mu", "nu", "match"),
    [
        (np.eye(3)[:2], PAPER_K, 0.5, None, r"square \[n, n\]"),
        (np.ones((1, 1)), [1.0], 0.5, None, "n >= 2"),
        (PAPER_P + np.triu(np.ones((3, 3)), 1) * 1e-3, PAPER_K, 0.5, None, "symmetric"),
        (PAPER_P, PAPER_K[:2], 0.5, None, r"shape \[3\] or \[1, 3\]"),
        (PAPER_P, np.ones((3, 1)), 0.5, None, r"shape \[3\] or \[1, 3\]"),
        (np.full((3, 3), np.nan), PAPER_K, 0.5, None, "finite"),
        (PAPER_P, [np.inf, 0.0, 0.0], 0.5, None, "finite"),
        (PAPER_P, PAPER_K, 1.5, None, r"\(0, 1\]"),
        (PAPER_P, PAPER_K, 0.0, None, r"\(0, 1\]"),
        (PAPER_P, PAPER_K, 0.5, -1.0, "nu"),
    ],
)
def test_input_errors(P, K, mu, nu, match) -> None:
    with pytest.raises(InvalidParameterError, match=match):
        certify(P, K, mu, nu=nu)


def test_bad_tol_and_requirement_names() -> None:
    with pytest.raises(InvalidParameterError, match="tol"):
        certify(PAPER_P, PAPER_K, 0.5, tol=-1.0)
    with pytest.raises(InvalidParameterError, match="allowed"):
        certify(PAPER_P, PAPER_K, 0.5).require("exponential")


def test_eigenvalue_floor_scales_with_the_largest_eigenvalue_of_p():
    """The eigenvalue floor is tol * max(1, lambda_max(P)), not tol.

    lambda_min(P) = 1e-7 next to lambda_max(P) = 1e4 is below the floor 1e-9 * 1e4 = 1e-5 (an
    unscaled floor of 1e-9 would accept it); with lambda_max(P) = 1 the floor is 1e-9 and
    lambda_min(P) = 1e-8 passes.
    """
    cert = certify(np.diag([1e4, 1.0, 1e-7]), PAPER_K, 0.5)
    assert cert.P_min_eig == pytest.approx(1e-7, rel=1e-9)
    messages = cert.failures()
    assert any("P > 0 fails" in m and "1e-05" in m for m in messages), messages
    unit = certify(np.diag([1.0, 1e-4, 1e-8]), PAPER_K, 0.5)
    assert not any("P > 0 fails" in m for m in unit.failures())


@pytest.mark.parametrize("requirement", ["finite_time", "hyperexponential"])
def test_hp_requirement_is_checked_for_each_rate(requirement) -> None:
    # P > 0 and a > 0 hold, but H P + P H (H = diag(2, 1), mu = 1) is indefinite
    P = np.array([[1.0, 0.99], [0.99, 1.0]])
    cert = certify(P, np.array([-2.0, -3.0]), 1.0)
    assert cert.P_min_eig > 0 and cert.finite_time_rate > 0 and cert.HP_min_eig < 0
    with pytest.raises(CertificateError, match=r"HP \+ PH > 0 fails"):
        cert.require(requirement)
    assert not cert.valid
