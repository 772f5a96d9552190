"""The paper's printed gains (Example 1) and the Design record every gain design returns."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hyperjax.design.certify import Certificate, certify

RATE_KINDS = (
    "finite_time",
    "hyperexponential",
    "hyperexponential_fixed_time",
    "preset",
    "upgrade",
)


def _frozen(a: list) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    arr.flags.writeable = False  # module constants must not be edited in place
    return arr


# Example 1 (n = 3); the paper reuses them in Example 2 with mu = 0.2.
PAPER_P: np.ndarray = _frozen(
    [[3.3119, 3.2943, 0.8806], [3.2943, 5.2366, 1.4426], [0.8806, 1.4426, 0.9682]]
)
PAPER_K: np.ndarray = _frozen([-4.2618, -7.7818, -3.2635])


@dataclass(frozen=True, eq=False)
class Design:
    """A certified gain pair for the chain of integrators.

    Attributes:
        P: [n, n] Lyapunov matrix, P = X^-1.
        K: [n] feedback gain, K = Y X^-1.
        mu: homogeneity degree in (0, 1].
        rate: design rate (a for finite time, gamma for the hyperexponential kinds; for a
            preset or an upgrade, the certified finite-time rate).
        rate_kind: one of "finite_time", "hyperexponential", "hyperexponential_fixed_time",
            "preset", "upgrade" (``hyperjax.design.upgrade``).
        nu: Corollary 1's parameter, or None.
        solver_status: "<SOLVER>:<cvxpy status>" of the accepted solve, or "preset".
        certificate: the independent certificate of (P, K), see hyperjax.design.certify.
        name: short human-readable label.
        gain_bound: bound imposed on |K|_2, or None.
        cond_bound: bound imposed on cond(X), or None.
    """

    P: np.ndarray
    K: np.ndarray
    mu: float
    rate: float
    rate_kind: str
    nu: float | None
    solver_status: str
    certificate: Certificate
    name: str
    gain_bound: float | None = None
    cond_bound: float | None = None


def paper_design(mu: float = 0.5) -> Design:
    """Return the paper's Example 1 gains as a Design, certified for the given mu.

    Args:
        mu: homogeneity degree in (0, 1] (the paper uses 0.5 and 0.2).

    Returns:
        Design with P [3, 3], K [3], rate = certified finite-time rate, rate_kind "preset".

    Raises:
        CertificateError: if the preset fails the FT or HE inequalities for this mu.

    Example:
        >>> d = paper_design(0.2)
        >>> d.certificate.hyperexponential_rate > 0
        True
    """
    cert = certify(PAPER_P, PAPER_K, mu).require(("finite_time", "hyperexponential"))
    return Design(
        P=PAPER_P,
        K=PAPER_K,
        mu=cert.mu,
        rate=cert.finite_time_rate,
        rate_kind="preset",
        nu=None,
        solver_status="preset",
        certificate=cert,
        name=f"paper Example 1 (mu={cert.mu:g})",
    )
