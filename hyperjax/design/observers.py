"""Observer designs by duality: the state of x' = A x + B u from y = C x (cvxpy; design time).

Every observer hyperjax simulates has the output-injection form of the HCS Toolbox's
homogeneous observer (``ho_design`` / ``e_ho``)::

    z' = A z + B u + S(e) e,   e = C z - y,   S(e) = L0 + |e|^(nu - 1) d(ln |e|) L,

with d(s) = exp(s Gd) a dilation whose generator satisfies A0 Gd - Gd A0 = nu A0 and C Gd = C
for the linear part A0 = A + L0 C. Then the error eps = z - x obeys
eps' = A eps + S(C eps) C eps, a vector field homogeneous of degree nu for d: finite-time
convergence for nu < 0, linear (Luenberger, S = L0 + L constant) for nu = 0, and with two
degrees nu_1 < 0 for |e| <= 1 and nu_2 > 0 for |e| >= 1 (one L0, L for both) nearly fixed
time (the HCS Toolbox's ``fho_design``).

Design by duality (the HCS Toolbox calls its controller design on (A', C') with degree -nu and
transposes). Written out here in this project's terms:

1. The dual pair (A', C') is controllable when (A, C) is observable; its canonical form
   (``hyperjax.core.canonical``) is w = T zeta, u~ = F zeta + G v with zeta' = A_c zeta + B_c v,
   block chains of lengths n_j (the observability indices of (A, C)).
2. In zeta the dual dilation is D_c(s) = diag(exp(s q)), q_(j, i) = 1 + nu (n_j - i): the
   weights of ``hyperjax.core.plant.weights`` with mu = nu (any sign here; every q > 0 needs
   nu > -1 / (max n_j - 1)); with H_c = diag(q): A_c H_c - H_c A_c = -nu A_c and
   H_c B_c = B_c, whose transposes are the observer's identities above.
3. The HCS decay LMI in X = X' > 0, Y (rate rho > 0)::

       A_c X + X A_c' + B_c Y + Y' B_c' + rho (H_c X + X H_c) <= 0,   H_c X + X H_c > 0,

   (for nu = 0: decay rate rho of the linear loop A_c + B_c Y X^-1), K_c = Y X^-1. For the
   fixed-time observer both H_c(nu_1) and H_c(nu_2) with the same X, Y.
4. Back to the dual's coordinates: K0 = F T^-1, K = G K_c T^-1, Gd~ = T H_c T^-1; the observer
   is the transpose: L0 = K0', L = K', Gd = Gd~' (so d(s) = T^-T D_c(s) T'), P = X^-1 (in zeta)
   the Lyapunov matrix of the dual design.

Chain of n integrators observed from y = x_1 (A the upper shift, C = e_1'): Gd = diag(1 + (i - 1)
nu) and the i-th error equation reads eps_i' = eps_(i+1) + S_i |e_1|^(i nu) e_1: for
nu in (-1/n, 0) Levant's continuous homogeneous differentiator, with noise accuracy
|eps_i| ~ eta^(1 + (i - 1) nu) for output noise of size eta.

Hyperexponential observer (experimental): the dual of Theorem 5. Theorem 5's law is
``rho^(mu-1) K D(rho) x`` inside x'Px < 1 and ``K x`` outside, designed by LMIHypC, which is
the decay LMI of step 3 with gamma = rho and one degree. Dualised as above, with the output
error in the role of V's argument (``l = 1 / |e|``, as the HCS observers do): S(e) is the
homogeneous observer's gain of degree nu = -mu for |e| < 1 and the constant L0 + L (its value
at |e| = 1, degree 0) for |e| >= 1; one LMI, for nu. As a vector field it is therefore the
homogeneous observer near the origin and the linear one far from it: "hyperexponential" names
the Lyapunov function the controller's theorem attaches (V = (e - 1) / (e^l - 1)), as MATH.md
point 1 says for the controllers. What is proven: the linear branch's error matrix
A + (L0 + L) C is Hurwitz (the LMI; checked by its eigenvalues) and the inner branch is the
homogeneous observer of the HCS theorem. Not proven: the switched combination; the dual ILF
built from the design's P or X is no Lyapunov function of the output-injection error (it rises
on about a quarter of the sampled instants of test trajectories), so convergence is checked
numerically (tests/test_observers.py).

Certificates (checked here, independently of the solver): the LMIs at the returned X, Y with
their eigenvalues; for nu = 0 the eigenvalues of A + (L0 + L) C. What is proven for nu != 0 is
the HCS Toolbox's theorem for its design (homogeneous observer, finite / nearly fixed time);
the tests check the error's convergence and its settling-time scaling numerically.
"""

from __future__ import annotations

from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from hyperjax.core.canonical import block_chain, canonical_form
from hyperjax.design.lmi import solve_with_fallback
from hyperjax.errors import InvalidParameterError, LMIInfeasibleError

OBSERVER_KINDS = ("luenberger", "homogeneous", "fixed_time", "hyperexponential")
DEFAULT_OBSERVER_RATE = 2.0
# margin of the strict inequalities (H X + X H >= margin I, X >= I)
_MARGIN = 1e-6
# relative tolerance of the independent LMI check
_CHECK_RTOL = 1e-6


def _frozen(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(a))


@dataclass(frozen=True)
class ObserverDesign:
    """Gains of z' = A z + B u + S(e) e, S(e) = L0 + |e|^(nu - 1) d(ln |e|) L (hashable).

    Attributes:
        kind: 'luenberger' (nu = 0), 'homogeneous' (one degree nu), 'fixed_time' (nu for
            |e| <= 1, nu_far for |e| >= 1) or 'hyperexponential' (nu for |e| <= 1, 0 beyond).
        nu, nu_far: homogeneity degrees (nu_far None but for 'fixed_time' and
            'hyperexponential', whose nu_far is 0).
        rate: the design's decay parameter rho.
        L0_rows, L_rows: L0, L [n, p].
        T_rows, T_inv_rows: the dual canonical form's T (d(s) = T^-T D_c(s) T').
        indices: observability indices (the dual's block lengths).
        P_rows: the dual design's Lyapunov matrix X^-1 (canonical coordinates).
        lmi_max_eig: the largest eigenvalue of the decay LMI(s) at the solution, relative to
            |X| (<= 0 certifies the decay).
    """

    kind: str
    nu: float
    nu_far: float | None
    rate: float
    L0_rows: tuple
    L_rows: tuple
    T_rows: tuple
    T_inv_rows: tuple
    indices: tuple[int, ...]
    P_rows: tuple
    lmi_max_eig: float

    @property
    def L0(self) -> np.ndarray:
        return np.array(self.L0_rows)

    @property
    def L(self) -> np.ndarray:
        return np.array(self.L_rows)

    @property
    def T(self) -> np.ndarray:
        return np.array(self.T_rows)

    @property
    def T_inv(self) -> np.ndarray:
        return np.array(self.T_inv_rows)

    @property
    def P(self) -> np.ndarray:
        return np.array(self.P_rows)

    @property
    def n(self) -> int:
        return len(self.L_rows)

    @property
    def p(self) -> int:
        return len(self.L_rows[0])

    def weights(self, nu: float | None = None) -> np.ndarray:
        """Return the dual's canonical weights q [n] for degree nu (default the near one)."""
        return _weights(self.indices, self.nu if nu is None else nu)

    def generator(self, nu: float | None = None) -> np.ndarray:
        """Return Gd [n, n] in the plant's coordinates: A0 Gd - Gd A0 = nu A0 (A0 = A + L0 C),
        C Gd = C."""
        return self.T_inv.T @ np.diag(self.weights(nu)) @ self.T.T

    def gain(self, e_norm: float) -> np.ndarray:
        """Return S(e) [n, p] for an output error of norm |e| > 0 (numpy; the reference's)."""
        if self.kind == "luenberger":
            return self.L0 + self.L
        nu = self.nu if (self.nu_far is None or e_norm <= 1.0) else self.nu_far
        scale = e_norm ** (nu - 1.0 + self.weights(nu))
        return self.L0 + self.T_inv.T @ (scale[:, None] * (self.T.T @ self.L))

    def linear_gain(self) -> np.ndarray:
        """Return L0 + L: S(e) on |e| = 1 (the linear observer's gain for nu = 0)."""
        return self.L0 + self.L


def _weights(indices, nu: float) -> np.ndarray:
    return np.concatenate([1.0 + nu * (nj - 1 - np.arange(nj)) for nj in indices])


def _check_pair(A, C) -> tuple[np.ndarray, np.ndarray]:
    A = np.asarray(A, dtype=np.float64)
    C = np.atleast_2d(np.asarray(C, dtype=np.float64))
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise InvalidParameterError(f"A must be square [n, n], got shape {A.shape}")
    if C.shape[1] != A.shape[0]:
        raise InvalidParameterError(f"C must be [p, n={A.shape[0]}], got shape {C.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(C))):
        raise InvalidParameterError("A and C must contain only finite numbers")
    return A, C


def design_observer(
    A,
    C,
    kind: str = "luenberger",
    *,
    nu: float = 0.0,
    nu_far: float | None = None,
    rate: float = DEFAULT_OBSERVER_RATE,
    solver: str = "CLARABEL",
) -> ObserverDesign:
    """Design L0, L of the observer of (A, C) by the dual LMI (module docstring).

    Args:
        A: [n, n] the model's state matrix; C: [p, n] its output matrix ((A, C) observable).
        kind: 'luenberger' (nu is 0), 'homogeneous' (degree nu < 0: finite time),
            'fixed_time' (nu < 0 near the origin, nu_far > 0 far from it) or
            'hyperexponential' (experimental: degree nu = -mu for |e| < 1, linear beyond).
        rate: decay parameter rho > 0 (for 'luenberger': every eigenvalue of A + L C has real
            part <= -rho).
    Raises:
        InvalidParameterError: an unobservable pair, degrees outside their ranges.
        LMIInfeasibleError: no X, Y at this rate.
    """
    A, C = _check_pair(A, C)
    if kind not in OBSERVER_KINDS:
        raise InvalidParameterError(f"observer kind must be one of {OBSERVER_KINDS}, got {kind!r}")
    if not (np.isfinite(rate) and rate > 0):
        raise InvalidParameterError(f"the observer rate must be finite and > 0, got {rate!r}")
    try:
        cf = canonical_form(A.T, C.T)
    except InvalidParameterError as exc:
        raise InvalidParameterError(
            f"(A, C) is not observable (the dual pair (A', C') is not controllable): {exc}"
        ) from exc
    longest = max(cf.indices)
    lower = -1.0 / max(longest - 1, 1)
    if kind == "luenberger":
        nu, nu_far = 0.0, None
    elif kind == "homogeneous":
        nu_far = None
        if not (lower < nu < 0.0):
            raise InvalidParameterError(
                f"a finite-time homogeneous observer needs a degree nu in ({lower:g}, 0) for "
                f"observability indices {cf.indices}, got {nu!r}"
            )
    elif kind == "hyperexponential":
        if nu_far is not None:
            raise InvalidParameterError(
                "the hyperexponential observer is linear for |e| >= 1 (Theorem 5's outer "
                "branch): drop nu_far"
            )
        if not (lower < nu < 0.0):
            raise InvalidParameterError(
                f"the hyperexponential observer needs a degree nu = -mu in ({lower:g}, 0) for "
                f"observability indices {cf.indices}, got {nu!r}"
            )
    else:
        if not (lower < nu < 0.0):
            raise InvalidParameterError(
                f"the fixed-time observer's near degree nu must lie in ({lower:g}, 0), got {nu!r}"
            )
        if nu_far is None or not (0.0 < nu_far < 1.0 / max(longest - 1, 1)):
            raise InvalidParameterError(
                f"the fixed-time observer's far degree nu_far must lie in (0, "
                f"{1.0 / max(longest - 1, 1):g}), got {nu_far!r}"
            )
    degrees = [nu] if nu_far is None else [nu, nu_far]
    if kind == "hyperexponential":
        nu_far = 0.0  # S(e) = L0 + L for |e| >= 1: the gain frozen at |e| = 1 (degree 0)
    n, p = A.shape[0], C.shape[0]
    A_c, B_c = block_chain(cf.indices)
    X = cp.Variable((n, n), symmetric=True)
    Y = cp.Variable((p, n))
    kappa = cp.Variable()
    eye = np.eye(n)
    lie = A_c @ X + X @ A_c.T + B_c @ Y + Y.T @ B_c.T
    cons = [X >> eye, cp.bmat([[kappa * np.eye(p), Y], [Y.T, X]]) >> 0]
    for d in degrees:
        H = np.diag(_weights(cf.indices, d))
        HX = H @ X + X @ H
        cons += [
            0.5 * (lie + lie.T) + rate * 0.5 * (HX + HX.T) << 0,
            0.5 * (HX + HX.T) >> _MARGIN * eye,
        ]
    problem = cp.Problem(cp.Minimize(kappa), cons)
    solve_with_fallback(
        problem,
        solver,
        options={"SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000}},
        usable=lambda: problem.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.INFEASIBLE),
        what=f"the {kind} observer LMI at rate={rate:g}",
    )
    if problem.status == cp.INFEASIBLE:
        raise LMIInfeasibleError(
            f"the {kind} observer LMI is infeasible at rate={rate:g} (nu={nu:g}); lower the rate"
        )
    Xv = 0.5 * (X.value + X.value.T)
    Yv = np.asarray(Y.value).reshape(p, n)
    K_c = np.linalg.solve(Xv, Yv.T).T
    worst = _lmi_max_eig(A_c, B_c, Xv, Yv, cf.indices, degrees, rate)
    if worst > _CHECK_RTOL:
        raise LMIInfeasibleError(
            f"the solver's {kind} observer solution fails the independent check (largest "
            f"eigenvalue of the decay LMI {worst:.3g} relative to |X|); lower the rate"
        )
    T, T_inv, F, G = cf.T, cf.T_inv, cf.F, cf.G
    K0 = F @ T_inv  # [p, n]: the dual's linear pre-feedback in its coordinates
    K = G @ K_c @ T_inv
    return ObserverDesign(
        kind=kind,
        nu=float(nu),
        nu_far=None if nu_far is None else float(nu_far),
        rate=float(rate),
        L0_rows=_frozen(K0.T),
        L_rows=_frozen(K.T),
        T_rows=_frozen(T),
        T_inv_rows=_frozen(T_inv),
        indices=tuple(cf.indices),
        P_rows=_frozen(np.linalg.inv(Xv)),
        lmi_max_eig=float(worst),
    )


def _lmi_max_eig(A_c, B_c, X, Y, indices, degrees, rate) -> float:
    """Return max over degrees of the decay LMI's top eigenvalue / |X|_2, and fail on H X."""
    scale = np.linalg.norm(X, 2)
    worst = -np.inf
    for d in degrees:
        H = np.diag(_weights(indices, d))
        M = A_c @ X + X @ A_c.T + B_c @ Y + Y.T @ B_c.T + rate * (H @ X + X @ H)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(0.5 * (M + M.T)))) / scale)
        if np.min(np.linalg.eigvalsh(H @ X + X @ H)) <= 0:
            return np.inf
    return worst


def error_matrix(design: ObserverDesign, A, C) -> np.ndarray:
    """Return A + (L0 + L) C [n, n]: the linear observer's error matrix (Hurwitz)."""
    A, C = _check_pair(A, C)
    return A + design.linear_gain() @ C


__all__ = [
    "DEFAULT_OBSERVER_RATE",
    "OBSERVER_KINDS",
    "ObserverDesign",
    "design_observer",
    "error_matrix",
]
