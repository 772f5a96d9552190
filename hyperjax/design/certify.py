"""Independent certificate of a gain pair (P, K): plain numpy, no conic solver.

The LMIs of MATH.md are stated in X = P^-1, Y = K X. A congruence with P turns them into
inequalities in (P, K) that can be checked by eigenvalues alone:

- ``AX + XA' + BY + Y'B' + a X <= 0``          <=>  ``P A_cl + A_cl' P + a P <= 0``,
- ``... + gamma (XH + HX) <= 0``               <=>  ``P A_cl + A_cl' P + gamma (HP + PH) <= 0``,
- ``XH + HX > 0``                              <=>  ``HP + PH > 0``,
- ``X Hbar + Hbar X > 0``                      <=>  ``Hbar P + P Hbar > 0``,

with ``A_cl = A + B K``. The largest admissible a (gamma) is the smallest generalized
eigenvalue of ``S = -(P A_cl + A_cl' P)`` relative to P (to ``HP + PH``).

For a general controllable plant the inequalities are those of its canonical form
(``hyperjax.core.canonical``): (A, B) = (A_c, B_c), m chains of lengths ``blocks``, K [m, n], and
H, Hbar the block weights of ``hyperjax.core.plant.weights`` / ``fixed_time_weights``. With
``blocks`` None (or one block) it is the chain of n integrators.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from hyperjax.core.canonical import block_chain
from hyperjax.core.plant import (
    check_blocks,
    check_finite,
    check_mu,
    check_nu,
    closed_loop_matrix,
    fixed_time_weights,
    weight_matrix,
)
from hyperjax.errors import CertificateError, InvalidParameterError

# Relative asymmetry tolerated in P before it is rejected (then symmetrised).
SYMMETRY_RTOL = 1e-9

REQUIREMENTS = ("finite_time", "hyperexponential", "fixed_time")


@dataclass(frozen=True)
class Certificate:
    """Eigenvalue certificate of a pair (P, K) for the chain of integrators or a block chain.

    Attributes:
        P_min_eig: lambda_min(P).
        P_max_eig: lambda_max(P); sets the scale of the eigenvalue tolerances.
        HP_min_eig: lambda_min(HP + PH), H = diag(q(mu)).
        finite_time_rate: largest a with P A_cl + A_cl' P + a P <= 0 (nan if P is not > 0).
        hyperexponential_rate: largest gamma with P A_cl + A_cl' P + gamma (HP + PH) <= 0
            (nan unless HP + PH > 0).
        fixed_time_min_eig: lambda_min(Hbar P + P Hbar), Hbar = diag(p(nu)); None if nu is None.
        mu: homogeneity degree used for H.
        nu: Corollary 1's parameter used for Hbar, or None.
        tol: eigenvalues must exceed tol * max(1, P_max_eig), rates must exceed tol.
        blocks: block lengths of the canonical form certified, or None for the chain.
    """

    P_min_eig: float
    P_max_eig: float
    HP_min_eig: float
    finite_time_rate: float
    hyperexponential_rate: float
    fixed_time_min_eig: float | None
    mu: float
    nu: float | None
    tol: float
    blocks: tuple[int, ...] | None = None

    @property
    def _eig_floor(self) -> float:
        return self.tol * max(1.0, self.P_max_eig)

    def failures(self, what: Iterable[str] = ("finite_time", "hyperexponential")) -> list[str]:
        """Return one message per failing inequality among the requested ones (empty if none).

        Args:
            what: any of "finite_time" (P > 0, HP + PH > 0, a > 0), "hyperexponential"
                (P > 0, HP + PH > 0, gamma > 0) and "fixed_time" (Hbar P + P Hbar > 0).
        """
        what = _check_what(what)
        floor = self._eig_floor
        out: list[str] = []
        if not self.P_min_eig > floor:
            out.append(f"P > 0 fails: lambda_min(P) = {self.P_min_eig:.6g} (needs > {floor:.3g})")
        if ("finite_time" in what or "hyperexponential" in what) and not self.HP_min_eig > floor:
            out.append(
                f"HP + PH > 0 fails (mu={self.mu:g}): lambda_min(HP + PH) = "
                f"{self.HP_min_eig:.6g} (needs > {floor:.3g})"
            )
        if "finite_time" in what and not self.finite_time_rate > self.tol:
            out.append(
                "P A_cl + A_cl' P + a P <= 0 holds for no a > 0: largest a = "
                f"{self.finite_time_rate:.6g}"
            )
        if "hyperexponential" in what and not self.hyperexponential_rate > self.tol:
            out.append(
                f"P A_cl + A_cl' P + gamma (HP + PH) <= 0 (mu={self.mu:g}) holds for no "
                f"gamma > 0: largest gamma = {self.hyperexponential_rate:.6g}"
            )
        if "fixed_time" in what:
            if self.fixed_time_min_eig is None:
                out.append("Hbar P + P Hbar > 0 was not checked: certify() was called with nu=None")
            elif not self.fixed_time_min_eig > floor:
                out.append(
                    f"Hbar P + P Hbar > 0 fails (nu={self.nu:g}): lambda_min = "
                    f"{self.fixed_time_min_eig:.6g} (needs > {floor:.3g})"
                )
        return out

    @property
    def valid(self) -> bool:
        """True if every inequality holds: FT and HE, plus the Hbar one when nu was given."""
        what = ["finite_time", "hyperexponential"]
        if self.nu is not None:
            what.append("fixed_time")
        return not self.failures(what)

    def require(self, what: Iterable[str] = ("finite_time", "hyperexponential")) -> Certificate:
        """Return self if the requested inequalities hold, else raise CertificateError.

        Args:
            what: names among "finite_time", "hyperexponential", "fixed_time".

        Returns:
            self, for chaining.

        Example:
            >>> from hyperjax.design.presets import PAPER_P, PAPER_K
            >>> certify(PAPER_P, PAPER_K, 0.5).require().valid
            True
        """
        failed = self.failures(what)
        if failed:
            raise CertificateError("certificate fails: " + "; ".join(failed))
        return self


def _check_what(what: Iterable[str]) -> tuple[str, ...]:
    if isinstance(what, str):
        what = (what,)
    names = tuple(what)
    bad = [w for w in names if w not in REQUIREMENTS]
    if bad:
        raise InvalidParameterError(
            f"unknown certificate requirement(s) {bad!r}; allowed: {REQUIREMENTS!r}"
        )
    return names


def check_gain_pair(P: np.ndarray, K: np.ndarray, m: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Validate and return (P symmetrised [n, n], K [n] or [m, n]) as float64 arrays.

    Args:
        P: [n, n] symmetric matrix (relative asymmetry <= 1e-9), n >= 2, finite.
        K: [n] or [1, n] gain row (m = 1), or [m, n] gain matrix (m inputs), finite.
        m: number of inputs.

    Returns:
        (P, K) with P = (P + P') / 2 and K flattened to [n] (m = 1) or [m, n].
    """
    P = check_finite("P", P)
    if P.ndim != 2 or P.shape[0] != P.shape[1] or P.shape[0] < 2:
        raise InvalidParameterError(
            f"P must be a square [n, n] matrix with n >= 2, got shape {P.shape}"
        )
    n = P.shape[0]
    scale = max(1.0, float(np.max(np.abs(P))))
    asym = float(np.max(np.abs(P - P.T)))
    if asym > SYMMETRY_RTOL * scale:
        raise InvalidParameterError(
            f"P must be symmetric to relative 1e-9, got max |P - P'| = {asym:.3g} "
            f"(scale {scale:.3g})"
        )
    K = check_finite("K", K)
    if m > 1:
        if K.shape != (m, n):
            raise InvalidParameterError(
                f"K must have shape [m, n] = [{m}, {n}] (one row per input) to match P "
                f"[{n}, {n}], got shape {K.shape}"
            )
        return 0.5 * (P + P.T), K
    if K.shape not in ((n,), (1, n)):
        raise InvalidParameterError(
            f"K must have shape [{n}] or [1, {n}] to match P [{n}, {n}], got shape {K.shape}"
        )
    return 0.5 * (P + P.T), K.reshape(n)


def _sym(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


def _min_generalized_eig(S: np.ndarray, N: np.ndarray) -> float:
    """Smallest lambda with S - lambda N singular, for N > 0 (Cholesky N = L L')."""
    try:
        L = np.linalg.cholesky(N)
    except np.linalg.LinAlgError:  # N > 0 only to round-off: no meaningful rate
        return math.nan
    W = np.linalg.solve(L, S)  # L^-1 S
    C = np.linalg.solve(L, W.T)  # L^-1 S L^-T (S symmetric)
    return float(np.linalg.eigvalsh(_sym(C))[0])


def certify(
    P: np.ndarray,
    K: np.ndarray,
    mu: float,
    nu: float | None = None,
    tol: float = 1e-9,
    *,
    blocks=None,
) -> Certificate:
    """Certify (P, K) against the FT, HE and (optionally) Corollary 1 inequalities.

    Args:
        P: [n, n] symmetric Lyapunov matrix (P = X^-1).
        K: [n] or [1, n] feedback gain (K = Y X^-1), A_cl = A + B K; [m, n] with m blocks.
        mu: homogeneity degree in (0, 1], H = diag(1 + (n - i) mu) (per block with blocks).
        nu: Corollary 1's parameter > 0, Hbar = diag(1 + (i - 1) nu), or None to skip.
        tol: >= 0; eigenvalues must exceed tol * max(1, lambda_max(P)), rates must exceed tol.
        blocks: block lengths (n_1..n_m) of the canonical form (A_c, B_c) certified
            (``hyperjax.core.canonical``); None: the chain of n integrators.

    Returns:
        Certificate with the minimum eigenvalues and the two largest admissible rates.

    Example:
        >>> from hyperjax.design.presets import PAPER_P, PAPER_K
        >>> c = certify(PAPER_P, PAPER_K, mu=0.5)
        >>> c.valid, round(c.finite_time_rate, 4)
        (True, 1.2762)
    """
    blocks = None if blocks is None else check_blocks(blocks)
    if blocks is not None and len(blocks) == 1:
        blocks = None  # one block is the chain
    P, K = check_gain_pair(P, K, 1 if blocks is None else len(blocks))
    if blocks is not None and sum(blocks) != P.shape[0]:
        raise InvalidParameterError(
            f"blocks {blocks} sum to {sum(blocks)}, but P is [{P.shape[0]}, {P.shape[0]}]"
        )
    mu = check_mu(mu)
    nu = None if nu is None else check_nu(nu)
    try:
        tol = float(tol)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"tol must be a finite number >= 0, got {tol!r}") from None
    if not math.isfinite(tol) or tol < 0.0:
        raise InvalidParameterError(f"tol must be a finite number >= 0, got {tol!r}")
    n = P.shape[0]

    structure = n if blocks is None else blocks
    eig_P = np.linalg.eigvalsh(P)
    H = weight_matrix(structure, mu)
    N = _sym(H @ P + P @ H)
    hp_min = float(np.linalg.eigvalsh(N)[0])
    if blocks is None:
        A_cl = closed_loop_matrix(K)
    else:
        A_c, B_c = block_chain(blocks)
        A_cl = A_c + B_c @ K
    S = -_sym(P @ A_cl + A_cl.T @ P)

    # Generalized eigenvalues need a positive definite "denominator"; otherwise no rate exists.
    ft_rate = _min_generalized_eig(S, P) if eig_P[0] > 0.0 else math.nan
    he_rate = _min_generalized_eig(S, N) if hp_min > 0.0 else math.nan

    ft_min: float | None = None
    if nu is not None:
        Hbar = np.diag(fixed_time_weights(structure, nu))
        ft_min = float(np.linalg.eigvalsh(_sym(Hbar @ P + P @ Hbar))[0])

    return Certificate(
        P_min_eig=float(eig_P[0]),
        P_max_eig=float(eig_P[-1]),
        HP_min_eig=hp_min,
        finite_time_rate=ft_rate,
        hyperexponential_rate=he_rate,
        fixed_time_min_eig=ft_min,
        mu=mu,
        nu=nu,
        tol=tol,
        blocks=blocks,
    )
