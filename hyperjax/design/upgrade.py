"""Upgrade of a user's linear feedback u = K x to the finite-time and hyperexponential ILF laws
(the HCS Toolbox's ``lpc2hpc``, in this package's notation; MATH.md point 12).

HCS writes the upgraded law ``u = K0 x + n^(1 + mu_H) (K - K0) d(-ln n) x`` with n the canonical
homogeneous norm of shape P and ``d(s) = expm(s Gd)``. For a chain in canonical coordinates
(K0 = 0, Gd = H = diag(q), ``q_i = 1 + (n - i) mu``, mu_H = -mu, n = 1 / l) that is the ILF law
``v = l^(mu - 1) K D(l) z`` of the FT and HE controllers, with l the root of
``z' D(l) P D(l) z = 1``. On the level set z'Pz = 1 the root is l = 1, so the upgraded law *is*
v = K z there, for any P: what the upgrade has to find is a P that certifies the homogeneous
law built on the user's K, i.e. (``hyperjax.design.certify``)

- ``P A_cl + A_cl' P < 0`` with ``A_cl = A_c + B_c K`` (P is a Lyapunov matrix of the user's
  linear loop), which gives the finite-time rate a > 0, and
- ``H P + P H > 0``, which with the first gives the hyperexponential rate gamma > 0.

A general controllable plant works in its canonical form (``hyperjax.core.canonical``,
MATH.md point 9): z = T^-1 x, u = F z + G v. The user's u = K x is u = K T z = F z + G v with
``v = G^-1 (K T - F) z``, so the canonical gain is ``K_c = G^-1 (K T - F)``
(``CanonicalForm.plant_gain(K_c) = K``) and ``A_c + B_c K_c = T^-1 (A + B K) T``.

**The admissible degrees.** ``H P + P H = 2 P + mu (E P + P E)`` with ``E = H(1) - I`` is affine
in mu and equals 2P > 0 at mu = 0, so a P that works at some mu works at every smaller mu: the
degrees for which a P exists form an interval (0, mu*) (or (0, 1]), never empty for a Hurwitz
A_cl. ``admissible_mu`` finds mu* by bisection on the feasibility of the LMI (cvxpy) and returns
``(0.0, mu_hi)``: every mu with 0 < mu <= mu_hi is certified (the P found at mu_hi certifies
all of them), mu_hi is within ``mu_tol`` of mu* and rounded down to 4 significant digits.

Each feasibility test solves, for ``A_n = Dg^-1 A_cl Dg / |Dg^-1 A_cl Dg|_2`` (Dg diagonal from
``scipy.linalg.matrix_balance``: a diagonal similarity commutes with H and rescaling time leaves
both inequalities unchanged, so feasibility is the same, with far better conditioned data),

    maximise t  s.t.  P >= t I,  H P + P H >= t I,  -(P A_n + A_n' P) >= t I,  trace(P) = 1,

and counts mu as admissible when t > ``MARGIN_FLOOR`` and the numpy certificate of
``P = Dg^-1 P_n Dg^-1`` passes. The design at a given mu uses the same maximal-margin P.

**The level set.** The inequalities are homogeneous in P, so its scale is free; it fixes where
the upgraded law meets the linear one (the ellipsoid z'Pz = 1; HE is linear outside it). P is
scaled so that the largest ball ``|x| <= radius`` in the plant's coordinates fits in that
ellipsoid: ``lambda_max(T^-T P T^-1) = 1 / radius^2``.

Example:
    >>> import numpy as np
    >>> A, B = np.eye(3, k=1), np.eye(3)[:, [2]]
    >>> K = np.array([[-1.0, -3.0, -3.0]])            # poles -1, -1, -1
    >>> admissible_mu(A, B, K)
    (0.0, 1.0)
    >>> d = upgrade_linear(A, B, K, 0.5)
    >>> d.certificate.valid
    True
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
import scipy.linalg

from hyperjax.core.canonical import CanonicalForm, block_chain, canonical_form
from hyperjax.core.plant import LinearPlant, check_finite, weight_matrix
from hyperjax.design.certify import Certificate, certify
from hyperjax.design.lmi import SDP_SOLVERS, solve_with_fallback
from hyperjax.design.presets import Design
from hyperjax.errors import InvalidParameterError, LMIInfeasibleError, LMISolverError

# A degree is admissible when the maximal margin t of the normalised problem exceeds this.
MARGIN_FLOOR = 1e-7
# The bisection on mu stops when the bracket is this narrow (mu lies in (0, 1]).
DEFAULT_MU_TOL = 1e-4
# The bracket search gives up below this degree.
MIN_MU = 1e-6
# The reported upper end is rounded down to this many significant digits.
MU_DIGITS = 4
DEFAULT_RADIUS = 1.0
# A + B K must have every eigenvalue's real part below -this * max(1, |eig|_max).
HURWITZ_RTOL = 1e-9

_SOLVER_OPTIONS: dict[str, dict] = {
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000},
}
_USABLE = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)


@dataclass(frozen=True, eq=False)
class UpgradeDesign(Design):
    """A certified upgrade of a linear gain: a ``Design`` (P, K in canonical coordinates, usable
    by ``make_gains``) plus what it was made from.

    Attributes (besides ``Design``'s; ``rate`` is the certified finite-time rate a,
    ``rate_kind`` is "upgrade"):
        K_linear: the user's gain [m, n] in the plant's coordinates (u = K_linear x).
        mu_range: (0.0, mu_hi), the admissible degrees 0 < mu <= mu_hi for this K.
        radius: the ball |x| <= radius fits in the level set z'Pz = 1 where u = K_linear x.
        canonical: the plant's canonical form (x = T z, u = F z + G v).
    """

    K_linear: np.ndarray | None = None
    mu_range: tuple[float, float] = (0.0, 1.0)
    radius: float = DEFAULT_RADIUS
    canonical: CanonicalForm | None = None


@dataclass(frozen=True)
class _Loop:
    """The user's loop in canonical coordinates."""

    cf: CanonicalForm
    K_linear: np.ndarray  # [m, n], plant coordinates
    K_c: np.ndarray  # [n] (one input) or [m, n]
    A_cl: np.ndarray  # A_c + B_c K_c
    blocks: tuple[int, ...] | None  # None: one chain

    @property
    def structure(self) -> int | tuple[int, ...]:
        return self.cf.n if self.blocks is None else self.blocks


def _rows(M: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(M))


def _loop(A, B, K) -> _Loop:
    """Validate (A, B, K) and express the user's loop in canonical coordinates."""
    if isinstance(A, LinearPlant):
        A, B = A.A, A.B
    cf = canonical_form(A, B)
    plant = LinearPlant.of(A, B)
    n, m = plant.n, plant.m
    K = check_finite("K", K)
    if K.ndim == 1 and m == 1:
        K = K[None, :]
    if K.shape != (m, n):
        raise InvalidParameterError(
            f"K must be the linear gain [m, n] = [{m}, {n}] of u = K x (one row per input), got "
            f"shape {K.shape}"
        )
    eig = np.linalg.eigvals(plant.A + plant.B @ K)
    worst = float(np.max(eig.real))
    if not worst < -HURWITZ_RTOL * max(1.0, float(np.max(np.abs(eig)))):
        raise InvalidParameterError(
            f"K does not stabilise the plant: A + B K has an eigenvalue with real part "
            f"{worst:.6g} (eigenvalues {np.array2string(eig, precision=4)}); only a stabilising "
            "linear gain can be upgraded"
        )
    K_c = np.linalg.solve(cf.G, K @ cf.T - cf.F)
    A_c, B_c = block_chain(cf.indices)
    blocks = None if cf.m == 1 else cf.indices
    return _Loop(cf, K, K_c.reshape(-1) if blocks is None else K_c, A_c + B_c @ K_c, blocks)


class _Margin:
    """The maximal-margin problem of one loop, with mu as its only parameter (DPP)."""

    def __init__(self, loop: _Loop, solver: str) -> None:
        if not isinstance(solver, str) or solver.upper() not in SDP_SOLVERS:
            raise InvalidParameterError(
                f"solver must be one of {SDP_SOLVERS!r} (an SDP-capable cvxpy solver), got "
                f"{solver!r}"
            )
        self.loop, self.solver = loop, solver.upper()
        n = loop.cf.n
        balanced, scale = scipy.linalg.matrix_balance(loop.A_cl, permute=False, separate=True)
        self.scale = np.asarray(scale[0], dtype=np.float64)  # A_b = Dg^-1 A_cl Dg
        A_n = balanced / np.linalg.norm(balanced, 2)
        E = weight_matrix(loop.structure, 1.0) - np.eye(n)
        eye = np.eye(n)
        self.mu = cp.Parameter(nonneg=True)
        self.P = cp.Variable((n, n), symmetric=True)
        self.t = cp.Variable()
        P, t = self.P, self.t
        cons = [
            P >> t * eye,
            _sym(2.0 * P + self.mu * (E @ P + P @ E)) >> t * eye,
            -_sym(P @ A_n + A_n.T @ P) >> t * eye,
            cp.trace(P) == 1.0,
        ]
        self.problem = cp.Problem(cp.Maximize(t), cons)

    def solve(self, mu: float) -> tuple[float, np.ndarray, str]:
        """Return (t, P in canonical coordinates, 'SOLVER:status') at this mu."""
        self.mu.value = mu
        name = solve_with_fallback(
            self.problem,
            self.solver,
            options=_SOLVER_OPTIONS,
            usable=lambda: self.problem.status in _USABLE and self.P.value is not None,
            what=f"the upgrade margin problem at mu={mu:g}",
        )
        P_n = _sym(np.asarray(self.P.value, dtype=np.float64))
        inv = 1.0 / self.scale
        P = _sym(inv[:, None] * P_n * inv[None, :])  # Dg^-1 P_n Dg^-1
        return float(self.t.value), P, f"{name}:{self.problem.status}"

    def certified(self, mu: float) -> tuple[np.ndarray, Certificate, str] | None:
        """Return (P, its certificate at mu, status) if mu is admissible, else None."""
        t, P, status = self.solve(mu)
        if not t > MARGIN_FLOOR:
            return None
        cert = certify(P, self.loop.K_c, mu, blocks=self.loop.blocks)
        if cert.failures(("finite_time", "hyperexponential")):
            return None
        return P, cert, status


def _sym(M):
    return 0.5 * (M + M.T)


@functools.lru_cache(maxsize=32)
def _range(A, B, K, solver: str, mu_tol: float) -> tuple[float, np.ndarray]:
    """Return (mu_hi, the P certified at mu_hi) for the loop (A, B, K) given as row tuples."""
    loop = _loop(np.array(A), np.array(B), np.array(K))
    margin = _Margin(loop, solver)
    top = margin.certified(1.0)
    if top is not None:
        return 1.0, top[0]
    hi, mu, found = 1.0, 0.5, None
    while mu >= MIN_MU:
        found = margin.certified(mu)
        if found is not None:
            break
        hi, mu = mu, mu / 4.0
    if found is None:
        raise LMIInfeasibleError(
            f"no P with P A_cl + A_cl' P < 0 and H P + P H > 0 was certified for any mu down to "
            f"{MIN_MU:g} (A_cl = T^-1 (A + B K) T, eigenvalues "
            f"{np.array2string(np.linalg.eigvals(loop.A_cl), precision=4)}): the linear loop is "
            "too close to instability or too badly conditioned to upgrade"
        )
    lo, best = mu, found[0]
    while hi - lo > mu_tol:
        mid = 0.5 * (lo + hi)
        found = margin.certified(mid)
        if found is None:
            hi = mid
        else:
            lo, best = mid, found[0]
    return _round_down(lo), best


def _round_down(mu: float) -> float:
    """mu rounded down to MU_DIGITS significant digits (P at mu certifies every smaller mu)."""
    step = 10.0 ** (math.floor(math.log10(mu)) - MU_DIGITS + 1)
    return round(math.floor(mu / step) * step, MU_DIGITS - math.floor(math.log10(step)) + 1)


def _check_tol(mu_tol) -> float:
    try:
        tol = float(mu_tol)
    except (TypeError, ValueError):
        tol = math.nan
    if not (math.isfinite(tol) and 0.0 < tol <= 0.1):
        raise InvalidParameterError(f"mu_tol must be a number in (0, 0.1], got {mu_tol!r}")
    return tol


def _cached_range(A, B, K, solver: str, mu_tol) -> tuple[_Loop, float, np.ndarray]:
    loop = _loop(A, B, K)  # validates before the cache sees the data
    plant = LinearPlant.of(A.A, A.B) if isinstance(A, LinearPlant) else LinearPlant.of(A, B)
    key = (_rows(plant.A), _rows(plant.B), _rows(loop.K_linear))
    if not isinstance(solver, str) or solver.upper() not in SDP_SOLVERS:
        raise InvalidParameterError(
            f"solver must be one of {SDP_SOLVERS!r} (an SDP-capable cvxpy solver), got {solver!r}"
        )
    mu_hi, P = _range(*key, solver.upper(), _check_tol(mu_tol))
    return loop, mu_hi, P


def admissible_mu(
    A, B, K, *, solver: str = "CLARABEL", mu_tol: float = DEFAULT_MU_TOL
) -> tuple[float, float]:
    """Return (mu_lo, mu_hi) = (0.0, mu_hi): the degrees 0 < mu <= mu_hi for which a Lyapunov
    matrix P of the user's loop A + B K also has H P + P H > 0 (so the FT and HE laws built on
    (P, K) are certified).

    Args:
        A: [n, n] state matrix, or a ``LinearPlant`` (then B is None).
        B: [n, m] input matrix (controllable pair).
        K: [m, n] (or [n] for one input) stabilising linear gain of u = K x.
        solver: SDP solver tried first; SCS is the fallback.
        mu_tol: width in mu at which the bisection stops, in (0, 0.1].

    Returns:
        (0.0, mu_hi): the open lower end 0 (every small enough mu is admissible) and the
        largest certified degree, within mu_tol of the supremum, rounded down to 4 significant
        digits; 1.0 when the whole range (0, 1] is admissible.

    Raises:
        InvalidParameterError: K of the wrong shape or not stabilising; an uncontrollable pair.
        LMIInfeasibleError: no degree down to 1e-6 could be certified.

    Example:
        >>> A, B = np.eye(2, k=1), np.eye(2)[:, [1]]
        >>> admissible_mu(A, B, [[-1.0, -2.0]])
        (0.0, 1.0)
    """
    _, mu_hi, _ = _cached_range(A, B, K, solver, mu_tol)
    return 0.0, mu_hi


def _range_text(mu_hi: float) -> str:
    return f"(0, {mu_hi:g}]"


def upgrade_linear(
    A,
    B,
    K,
    mu: float,
    *,
    radius: float = DEFAULT_RADIUS,
    solver: str = "CLARABEL",
    mu_tol: float = DEFAULT_MU_TOL,
) -> UpgradeDesign:
    """Upgrade the linear gain K to the FT / HE ILF laws of degree mu (certified).

    The returned design's P, K are in the canonical coordinates of (A, B), like every design
    ``make_gains`` takes for that plant: ``v = l^(mu - 1) K D(l) z``, ``u = F z + G v``, which
    equals the user's u = K x on the level set z'Pz = 1.

    Args:
        A: [n, n] state matrix, or a ``LinearPlant`` (then B is None).
        B: [n, m] input matrix (controllable pair).
        K: [m, n] (or [n] for one input) stabilising linear gain of u = K x.
        mu: homogeneity degree; must lie in ``admissible_mu(A, B, K)``'s range.
        radius: > 0; P is scaled so that the ball |x| <= radius fits in the ellipsoid x' T^-T P
            T^-1 x <= 1 (touching it), where the upgraded law leaves the linear one.
        solver: SDP solver tried first; SCS is the fallback.
        mu_tol: as ``admissible_mu``.

    Returns:
        UpgradeDesign: P [n, n], K [n] (one input) or [m, n], rate = certified FT rate a,
        rate_kind "upgrade", certificate (a > 0, gamma > 0, HP + PH > 0), mu_range.

    Raises:
        InvalidParameterError: mu outside the admissible range (the message gives it), a bad
            radius, or what ``admissible_mu`` raises.

    Example:
        >>> A, B = np.eye(2, k=1), np.eye(2)[:, [1]]
        >>> d = upgrade_linear(A, B, [[-1.0, -2.0]], 0.5)
        >>> d.mu_range, d.certificate.hyperexponential_rate > 0
        ((0.0, 1.0), True)
    """
    try:
        mu_value = float(mu)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"mu must be a real number, got {mu!r}") from None
    try:
        r = float(radius)
    except (TypeError, ValueError):
        r = math.nan
    if not (math.isfinite(r) and r > 0.0):
        raise InvalidParameterError(f"radius must be a finite number > 0, got {radius!r}")
    loop, mu_hi, P_hi = _cached_range(A, B, K, solver, mu_tol)
    if not (math.isfinite(mu_value) and 0.0 < mu_value <= mu_hi):
        why = (
            "the homogeneity degree lies in (0, 1]"
            if mu_hi == 1.0 or not mu_value > 0.0
            else f"above {mu_hi:g} no Lyapunov matrix P of A + B K was certified with HP + PH > 0"
        )
        raise InvalidParameterError(
            f"mu = {mu!r} is outside the admissible range {_range_text(mu_hi)} of the upgrade of "
            f"this K ({why})"
        )
    margin = _Margin(loop, solver)
    found = margin.certified(mu_value)
    if found is None:  # the P certified at mu_hi certifies every smaller mu
        cert = certify(P_hi, loop.K_c, mu_value, blocks=loop.blocks)
        if cert.failures(("finite_time", "hyperexponential")):
            raise LMISolverError(
                f"the upgrade at mu={mu_value:g} (inside {_range_text(mu_hi)}) could not be "
                "certified: " + "; ".join(cert.failures(("finite_time", "hyperexponential")))
            )
        P, status = P_hi, f"{margin.solver}:from mu_hi"
    else:
        P, _, status = found
    T_inv = loop.cf.T_inv
    top = float(np.linalg.eigvalsh(_sym(T_inv.T @ P @ T_inv))[-1])
    P = _sym(P / (r * r * top))
    cert = certify(P, loop.K_c, mu_value, blocks=loop.blocks).require(
        ("finite_time", "hyperexponential")
    )
    return UpgradeDesign(
        P=P,
        K=loop.K_c,
        mu=cert.mu,
        rate=cert.finite_time_rate,
        rate_kind="upgrade",
        nu=None,
        solver_status=status,
        certificate=cert,
        name=f"upgrade of a linear K (mu in {_range_text(mu_hi)}), mu={cert.mu:g}",
        K_linear=loop.K_linear,
        mu_range=(0.0, mu_hi),
        radius=r,
        canonical=loop.cf,
    )


__all__ = ["DEFAULT_MU_TOL", "UpgradeDesign", "admissible_mu", "upgrade_linear"]
