"""Canonical form of a controllable pair: x = T z and u = F z + G v turn x' = A x + B u into
m chains of integrators z' = A_c z + B_c v of lengths n_1..n_m (Brunovsky form).

The construction is Luenberger's (crate order): the columns b_1..b_m, A b_1..A b_m, A^2 b_1, ...
are scanned and each kept if it is independent of the kept ones (a relative residual after two
passes of Gram-Schmidt); n_j counts the kept A^k b_j. With M = [b_1 .. A^(n_1-1) b_1 | ...]
and q_j the row n_1 + .. + n_j of M^-1, the rows q_j, q_j A, .., q_j A^(n_j - 1) of
S = T^-1 give z_{j,i} = q_j A^(i-1) x. Then S B vanishes outside the last row of each block
and its last rows form Gamma (unit upper triangular); G = Gamma^-1 and
F = -Gamma^-1 (S A T)[last rows]. Every power of A is one product with the previous vector
(A^(n_j) at most, besides the controllability matrix [B, .., A^(n-1) B] whose singular
values decide the refusal); the residuals of ``S (A T + B F) = A_c`` and ``S B G = B_c`` are
measured and reported with cond(T).

The chain is the case m = 1, T = I, F = 0, G = 1. With the block weights
q_{j,i} = 1 + (n_j - i) mu (``hyperjax.core.plant.weights(blocks, mu)``), D(l) = diag(l^q) and
H = diag(q), ``D(l) A_c D(l)^-1 = l^mu A_c`` and ``D(l) B_c = l B_c`` hold for every block:
the identities the ILF proofs use (MATH.md point 9), checked by ``homogeneity_residuals``.

Example:
    >>> A = np.array([[0.0, 1.0], [-2.0, -3.0]]); B = np.array([[0.0], [2.0]])
    >>> cf = canonical_form(A, B)
    >>> cf.indices, cf.residual < 1e-12
    ((2,), True)
"""

from __future__ import annotations

import itertools
import math
import warnings
from dataclasses import dataclass, replace

import numpy as np

from hyperjax.core.plant import (
    LinearPlant,
    check_blocks,
    check_mu,
    check_nu,
    fixed_time_weights,
    weights,
)
from hyperjax.errors import InvalidParameterError

# A pair whose controllability matrix has sigma_n / sigma_1 below this is refused: with
# float64 data its canonical form would be dominated by round-off.
DEFAULT_CONTROLLABILITY_RTOL = 1e-10
# A Krylov column is independent of the kept ones if its residual exceeds this times its norm.
_INDEPENDENCE_RTOL = 1e-8
# ... and if its residual exceeds this times |A| |previous vector| (the round-off of A @ it).
_ROUNDOFF_RTOL = 1e-13
# S B must vanish outside the blocks' last rows; a larger relative residual is a failure.
_RESIDUAL_RTOL = 1e-8
# Every input order is tried up to this many inputs (5! = 120 constructions of n x n algebra).
ORDER_SEARCH_MAX_M = 5
# cond(T) above this warns: z = T^-1 x then loses about 6 of float64's 16 digits (the 3.1e7
# pair of the canonical tests left a 4e-5 trajectory mismatch).
COND_T_WARNING = 1e6


class IllConditionedCanonicalFormWarning(UserWarning):
    """The best canonical form found still has cond(T) above COND_T_WARNING."""


def _frozen(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(a))


def block_chain(blocks) -> tuple[np.ndarray, np.ndarray]:
    """Return (A_c [n, n], B_c [n, m]): m chains of integrators of lengths ``blocks``.

    Block j occupies rows o_j .. o_j + n_j - 1 (o_j = n_1 + .. + n_(j-1)); A_c shifts inside
    each block and B_c[o_j + n_j - 1, j] = 1.

    Example:
        >>> A_c, B_c = block_chain((2, 1))
        >>> A_c.tolist(), B_c.tolist()
        ([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    """
    blocks = check_blocks(blocks)
    n, m = sum(blocks), len(blocks)
    A_c = np.zeros((n, n))
    B_c = np.zeros((n, m))
    o = 0
    for j, nj in enumerate(blocks):
        A_c[o : o + nj, o : o + nj] = np.eye(nj, k=1)
        B_c[o + nj - 1, j] = 1.0
        o += nj
    return A_c, B_c


def last_rows(blocks) -> list[int]:
    """Return the index of each block's last row (where B_c has its ones)."""
    return list(np.cumsum(check_blocks(blocks)) - 1)


def block_dilation(blocks, mu: float, l: float) -> np.ndarray:
    """Return D(l) = diag(l^q) [n, n] with the block weights q of ``blocks`` and ``mu``."""
    if not (math.isfinite(l) and l > 0.0):
        raise InvalidParameterError(f"the dilation parameter l must be finite and > 0, got {l!r}")
    return np.diag(float(l) ** weights(tuple(check_blocks(blocks)), mu))


def homogeneity_residuals(blocks, mu: float, nu: float | None = None, lambdas=None) -> dict:
    """Return the largest relative residual of each homogeneity identity of the block form.

    Checked for every l in ``lambdas`` (default 1e-3 .. 1e3):
    ``D(l) A_c D(l)^-1 = l^mu A_c``, ``D(l) B_c = l B_c`` (weights q), and with nu given
    ``Dbar(l) A_c Dbar(l)^-1 = l^-nu A_c``, ``Dbar(l) B_c = l^(1 + (N-1) nu) B_c`` (weights p
    of ``hyperjax.core.plant.fixed_time_weights``, N the longest block).

    Returns:
        {"A": float, "B": float} (and "A_bar", "B_bar" with nu), each
        max_l |lhs - rhs|_max / max(1, |rhs|_max).

    Example:
        >>> r = homogeneity_residuals((3, 1), 0.5, nu=0.5)
        >>> max(r.values()) < 1e-14
        True
    """
    blocks = check_blocks(blocks)
    mu = check_mu(mu)
    A_c, B_c = block_chain(blocks)
    lambdas = np.geomspace(1e-3, 1e3, 13) if lambdas is None else np.asarray(lambdas, float)
    structure = blocks if len(blocks) > 1 else blocks[0]
    sets = [("A", "B", weights(structure, mu), mu, 1.0)]
    if nu is not None:
        nu = check_nu(nu)
        p = fixed_time_weights(structure, nu)
        sets.append(("A_bar", "B_bar", p, -nu, float(p[-1])))
    out = {}
    for name_a, name_b, w, a_exp, b_exp in sets:
        ra = rb = 0.0
        for l in lambdas:
            d = l**w
            lhs_a = (d[:, None] * A_c) / d[None, :]
            rhs_a = l**a_exp * A_c
            lhs_b = d[:, None] * B_c
            rhs_b = l**b_exp * B_c
            ra = max(ra, _rel(lhs_a, rhs_a))
            rb = max(rb, _rel(lhs_b, rhs_b))
        out[name_a], out[name_b] = ra, rb
    return out


def _rel(lhs: np.ndarray, rhs: np.ndarray) -> float:
    return float(np.max(np.abs(lhs - rhs)) / max(1.0, float(np.max(np.abs(rhs)))))


def controllability_matrix(A, B) -> np.ndarray:
    """Return [B, A B, .., A^(n-1) B] [n, n m], each block from the previous one (A @ block)."""
    A, B = _pair(A, B)
    blocks = [B]
    for _ in range(A.shape[0] - 1):
        blocks.append(A @ blocks[-1])
    return np.hstack(blocks)


def controllability_margin(A, B) -> tuple[float, float]:
    """Return (sigma_n, sigma_n / sigma_1) of the controllability matrix [n, n m].

    sigma_n is its n-th (smallest relevant) singular value: 0 iff (A, B) is uncontrollable.
    """
    C = controllability_matrix(A, B)
    n = C.shape[0]
    sv = np.linalg.svd(C, compute_uv=False)
    sigma_n = float(sv[n - 1]) if sv.shape[0] >= n else 0.0
    return sigma_n, (sigma_n / float(sv[0]) if sv[0] > 0.0 else 0.0)


def _pair(A, B) -> tuple[np.ndarray, np.ndarray]:
    plant = A if isinstance(A, LinearPlant) else LinearPlant.of(A, B)
    return plant.A, plant.B


def check_controllable(A, B, rtol: float = DEFAULT_CONTROLLABILITY_RTOL) -> None:
    """Raise InvalidParameterError if (A, B) is (nearly) uncontrollable or B lacks full rank.

    Args:
        A: [n, n]; B: [n, m].
        rtol: the smallest accepted sigma_n / sigma_1 of the controllability matrix.
    """
    A, B = _pair(A, B)
    n, m = B.shape
    sigma_n, ratio = controllability_margin(A, B)
    if not ratio > rtol:
        raise InvalidParameterError(
            f"(A, B) is {'un' if sigma_n == 0.0 else 'nearly un'}controllable: the smallest "
            f"singular value of the controllability matrix [B, AB, .., A^{n - 1}B] is "
            f"sigma_{n} = {sigma_n:.3g} ({ratio:.3g} of the largest; at least {rtol:g} is "
            f"needed); a controller cannot move every state, so no canonical form exists"
        )
    sb = np.linalg.svd(B, compute_uv=False)
    if m > 1 and not sb[-1] > _INDEPENDENCE_RTOL * sb[0]:
        raise InvalidParameterError(
            f"B [{n}, {m}] must have independent columns (full column rank {m}), but its "
            f"smallest singular value is {sb[-1]:.3g} ({sb[-1] / sb[0]:.3g} of the largest): "
            f"drop or merge the dependent inputs"
        )


def controllability_indices(A, B, rtol: float = DEFAULT_CONTROLLABILITY_RTOL) -> tuple[int, ...]:
    """Return the controllability indices (n_1, .., n_m) of (A, B) in Luenberger's crate order.

    Example:
        >>> controllability_indices(*block_chain((3, 1)))
        (3, 1)
        >>> controllability_indices(np.eye(3, k=1), np.eye(3)[:, [2, 0]])  # e_1 kept before A^2 b_1
        (2, 1)
    """
    return _selection(*_checked(A, B, rtol))[0]


def _checked(A, B, rtol):
    A, B = _pair(A, B)
    check_controllable(A, B, rtol)
    return A, B


def _selection(A: np.ndarray, B: np.ndarray) -> tuple[tuple[int, ...], list[np.ndarray]]:
    """Crate-order scan of b_j, A b_j, ..: (indices, the kept vectors per input)."""
    n, m = B.shape
    basis = np.zeros((n, 0))
    kept: list[list[np.ndarray]] = [[] for _ in range(m)]
    alive = [True] * m
    last = [B[:, j].copy() for j in range(m)]
    norm_A = float(np.linalg.norm(A, 2))
    for k in range(n):
        for j in range(m):
            if not alive[j] or basis.shape[1] == n:
                continue
            v = last[j] if k == 0 else A @ last[j]
            # A @ last carries round-off ~ eps |A| |last|: a residual at that level is zero
            # (A b = 0 for a block of length 1), however it compares with the product's norm
            noise = _ROUNDOFF_RTOL * norm_A * np.linalg.norm(last[j]) if k > 0 else 0.0
            r = v.copy()
            for _ in range(2):  # two passes: classical Gram-Schmidt loses orthogonality once
                r = r - basis @ (basis.T @ r)
            r_norm = np.linalg.norm(r)
            if r_norm > _INDEPENDENCE_RTOL * np.linalg.norm(v) and r_norm > noise:
                basis = np.column_stack([basis, r / np.linalg.norm(r)])
                kept[j].append(v)
                last[j] = v
            else:  # once dependent, every higher power of A on b_j is dependent too
                alive[j] = False
    indices = tuple(len(kj) for kj in kept)
    if sum(indices) != n or min(indices) < 1:
        raise InvalidParameterError(
            f"the Krylov scan of (A, B) found indices {indices} (sum {sum(indices)} != n = {n}, "
            "or an input that moves nothing): the pair is numerically uncontrollable"
        )
    return indices, [np.column_stack(kj) for kj in kept]


@dataclass(frozen=True)
class CanonicalForm:
    """x = T z, u = F z + G v: x' = A x + B u becomes z' = A_c z + B_c v (hashable, static).

    Attributes:
        indices: controllability indices (n_1, .., n_m), the block lengths.
        T_rows, T_inv_rows, F_rows, G_rows: T [n, n], T^-1 [n, n], F [m, n], G [m, m].
        cond_T: 2-norm condition number of T.
        residual: max relative residual of S (A T + B F) = A_c and S B G = B_c (S = T^-1).
        sigma_min: smallest singular value of the controllability matrix.
        input_order: the order in which the inputs were scanned (block j is driven through
            input input_order[j] first; F, G act on the plant's inputs in their own order).
    """

    indices: tuple[int, ...]
    T_rows: tuple[tuple[float, ...], ...]
    T_inv_rows: tuple[tuple[float, ...], ...]
    F_rows: tuple[tuple[float, ...], ...]
    G_rows: tuple[tuple[float, ...], ...]
    cond_T: float
    residual: float
    sigma_min: float
    input_order: tuple[int, ...] = ()

    @property
    def T(self) -> np.ndarray:
        return np.array(self.T_rows, dtype=np.float64)

    @property
    def T_inv(self) -> np.ndarray:
        return np.array(self.T_inv_rows, dtype=np.float64)

    @property
    def F(self) -> np.ndarray:
        return np.array(self.F_rows, dtype=np.float64)

    @property
    def G(self) -> np.ndarray:
        return np.array(self.G_rows, dtype=np.float64)

    @property
    def n(self) -> int:
        return sum(self.indices)

    @property
    def m(self) -> int:
        return len(self.indices)

    @property
    def is_identity(self) -> bool:
        """Whether T = I, F = 0, G = I exactly (a plant that already is the block chain)."""
        return bool(
            np.array_equal(self.T, np.eye(self.n))
            and not np.any(self.F)
            and np.array_equal(self.G, np.eye(self.m))
        )

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (A_c, B_c) of the block chain."""
        return block_chain(self.indices)

    def residuals(self, A, B) -> float:
        """Return the max relative residual of S (A T + B F) = A_c and S B G = B_c for (A, B)."""
        A, B = _pair(A, B)
        A_c, B_c = self.matrices()
        S, T, F, G = self.T_inv, self.T, self.F, self.G
        return max(_rel(S @ (A @ T + B @ F), A_c), _rel(S @ B @ G, B_c))

    def to_canonical(self, x: np.ndarray) -> np.ndarray:
        """Return z = T^-1 x for x [..., n]."""
        return np.asarray(x, dtype=np.float64) @ self.T_inv.T

    def from_canonical(self, z: np.ndarray) -> np.ndarray:
        """Return x = T z for z [..., n]."""
        return np.asarray(z, dtype=np.float64) @ self.T.T

    def plant_gain(self, K) -> np.ndarray:
        """Return the gain in x of the linear law v = K z: u = (F + G K) T^-1 x, [m, n]."""
        K = np.asarray(K, dtype=np.float64).reshape(self.m, self.n)
        return (self.F + self.G @ K) @ self.T_inv


def canonical_form(A, B=None, *, rtol: float = DEFAULT_CONTROLLABILITY_RTOL) -> CanonicalForm:
    """Return the Brunovsky form (indices, T, F, G) of a controllable pair (A, B).

    The crate-order construction depends on the order of the inputs, and so does cond(T):
    one (3, 1) pair with sigma_n / sigma_1 = 0.0117 gives cond(T) = 3.1e7 in one order and 53
    in the other. Every input order is tried (m! constructions, for m <= ORDER_SEARCH_MAX_M;
    above that the given order only) and the one with the smallest cond(T) kept (ties: the
    earlier order, the given one first); ``CanonicalForm.input_order`` records it, and F, G
    act on the plant's own inputs whatever the order. A cond(T) above
    ``COND_T_WARNING`` still warns (``IllConditionedCanonicalFormWarning``).

    Args:
        A: [n, n] state matrix, or a ``LinearPlant`` (then B is None).
        B: [n, m] input matrix with independent columns ([n]: one input).
        rtol: refuse pairs whose controllability matrix has sigma_n / sigma_1 <= rtol.
    Returns:
        CanonicalForm with x = T z, u = F z + G v giving z' = A_c z + B_c v.
    Raises:
        InvalidParameterError: (nearly) uncontrollable pair (the message names sigma_n),
            dependent inputs, bad shapes or non-finite entries.

    Example:
        >>> cf = canonical_form(np.eye(3, k=1), np.eye(3)[:, [2]])   # the chain itself
        >>> cf.is_identity
        True
    """
    if isinstance(A, LinearPlant):
        A, B = A.A, A.B
    elif B is None:
        raise InvalidParameterError(
            "canonical_form needs the input matrix: canonical_form(A, B) with B [n, m], or "
            "canonical_form(plant) with a LinearPlant"
        )
    A, B = _checked(A, B, rtol)
    m = B.shape[1]
    orders = (
        list(itertools.permutations(range(m))) if m <= ORDER_SEARCH_MAX_M else [tuple(range(m))]
    )
    best, first_error = None, None
    for order in orders:
        try:
            cf = _construct(A, B, order)
        except InvalidParameterError as exc:  # round-off in this order: try the others
            first_error = first_error or exc
            continue
        if best is None or cf.cond_T < best.cond_T:
            best = cf
    if best is None:
        raise first_error
    if best.cond_T > COND_T_WARNING:
        warnings.warn(
            f"the canonical form of (A, B) has cond(T) = {best.cond_T:.3g} (above "
            f"{COND_T_WARNING:g}) in its best input order {best.input_order}: z = T^-1 x "
            "loses about log10(cond(T)) digits; rescale the states or inputs",
            IllConditionedCanonicalFormWarning,
            stacklevel=2,
        )
    return best


def _construct(A: np.ndarray, B: np.ndarray, order: tuple[int, ...]) -> CanonicalForm:
    """The crate-order canonical form of (A, B) with the inputs taken in ``order``.

    With B' = B[:, order] and u' = F' z + G' v its form, u = P u' (u[order[j]] = u'[j]), so
    F = P F' and G = P G' act on the plant's own inputs.
    """
    n, m = B.shape
    order = tuple(order)
    B_p = B[:, list(order)]
    indices, kept = _selection(A, B_p)
    M = np.hstack(kept)  # [b_1 .. A^(n_1-1) b_1 | b_2 .. | ..]
    rows = last_rows(indices)
    # q_j = row sigma_j of M^-1, i.e. M' q_j = e_sigma_j (one solve, no explicit inverse)
    Q = np.linalg.solve(M.T, np.eye(n)[:, rows]).T  # [m, n]
    S_rows = []
    for j, nj in enumerate(indices):
        r = Q[j]
        for _ in range(nj):
            S_rows.append(r)
            r = r @ A
    S = np.vstack(S_rows)  # T^-1
    T = np.linalg.solve(S, np.eye(n))
    A_z, B_z = S @ A @ T, S @ B_p
    gamma = B_z[rows]  # [m, m], unit upper triangular in exact arithmetic
    G = np.linalg.solve(gamma, np.eye(m))
    F = -G @ A_z[rows]
    others = np.setdiff1d(np.arange(n), rows)
    scale = max(1.0, float(np.max(np.abs(B_z))))
    if others.size and float(np.max(np.abs(B_z[others]))) > _RESIDUAL_RTOL * scale:
        raise InvalidParameterError(
            "the canonical transformation of (A, B) is dominated by round-off "
            f"(|S B| off the block ends = {float(np.max(np.abs(B_z[others]))):.3g}, "
            f"cond(T) = {np.linalg.cond(T):.3g}); rescale the states or inputs"
        )
    sigma_n, _ = controllability_margin(A, B)
    F_u, G_u = np.zeros((m, n)), np.zeros((m, m))
    F_u[list(order)], G_u[list(order)] = F, G
    cf = CanonicalForm(
        indices=indices,
        T_rows=_frozen(T),
        T_inv_rows=_frozen(S),
        F_rows=_frozen(F_u + 0.0),  # + 0.0: no negative zeros from -G A_z
        G_rows=_frozen(G_u),
        cond_T=float(np.linalg.cond(T)),
        residual=0.0,
        sigma_min=sigma_n,
        input_order=order,
    )
    return replace(cf, residual=cf.residuals(A, B))


def from_state_space(sys, *, rtol: float = DEFAULT_CONTROLLABILITY_RTOL):
    """Return (LinearPlant, CanonicalForm, C) of a python-control ``StateSpace`` (continuous).

    Args:
        sys: ``control.StateSpace`` with A [n, n], B [n, m], C [p, n]; D is ignored (the
            controller uses the measured state).
        rtol: as ``canonical_form``.
    Returns:
        (plant x' = A x + B u, its canonical form, C [p, n] as a numpy array).

    Example:
        >>> import control                                                  # doctest: +SKIP
        >>> plant, cf, C = from_state_space(control.ss([[0, 1], [0, 0]], [[0], [1]],
        ...                                             [[1, 0]], 0))       # doctest: +SKIP
    """
    for name in ("A", "B", "C"):
        if not hasattr(sys, name):
            raise InvalidParameterError(
                f"from_state_space needs a python-control StateSpace (with A, B, C), got "
                f"{type(sys).__name__}"
            )
    dt = getattr(sys, "dt", 0)
    if dt not in (0, None):  # python-control: 0 continuous, None unspecified, else discrete
        raise InvalidParameterError(
            f"from_state_space needs a continuous-time system (dt = 0), got dt = {dt!r}"
        )
    plant = LinearPlant.of(np.asarray(sys.A, dtype=np.float64), np.asarray(sys.B, np.float64))
    C = np.asarray(sys.C, dtype=np.float64)
    if C.ndim != 2 or C.shape[1] != plant.n or not np.all(np.isfinite(C)):
        raise InvalidParameterError(f"C must be a finite [p, n={plant.n}] matrix, got {C.shape}")
    return plant, canonical_form(plant, rtol=rtol), C


__all__ = [
    "DEFAULT_CONTROLLABILITY_RTOL",
    "COND_T_WARNING",
    "CanonicalForm",
    "IllConditionedCanonicalFormWarning",
    "ORDER_SEARCH_MAX_M",
    "block_chain",
    "block_dilation",
    "canonical_form",
    "check_controllable",
    "controllability_indices",
    "controllability_margin",
    "controllability_matrix",
    "from_state_space",
    "homogeneity_residuals",
    "last_rows",
]
