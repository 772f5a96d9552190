"""Plants: ``LinearPlant(A, B)`` (x' = A x + B u, u in R^m), the chain of integrators
(mimosys2) as one constructor, homogeneity weights and the dilation D(l).

Everything here is plain numpy (design time) or un-jitted pure JAX (run time).
Two identities drive every proof of the paper and are tested:
``D(l) A = l^mu A D(l)`` and ``D(l) B = l B``.

A plant owns its right-hand side, its exact held-input propagator (the matrix exponential of
the augmented block ``[[A, B], [0, 0]] dt``, computed once outside the scan) and its closed-loop
matrix. The simulated plant may differ from the design model (``hyperjax.engine.channels``: model
uncertainty perturbs A and B per trajectory).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import scipy.linalg

from hyperjax.errors import InvalidParameterError


def check_order(n: int) -> int:
    """Return n if it is a valid chain length (an int >= 2), else raise."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)):
        raise InvalidParameterError(f"n must be an integer >= 2 (chain length), got {n!r}")
    if n < 2:
        raise InvalidParameterError(
            f"n must be >= 2 (a chain of at least two integrators), got {n}"
        )
    return int(n)


def check_mu(mu: float) -> float:
    """Return mu as float if it lies in (0, 1], else raise."""
    try:
        value = float(mu)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"mu must be a real number in (0, 1], got {mu!r}") from None
    if not math.isfinite(value) or not 0.0 < value <= 1.0:
        raise InvalidParameterError(f"mu must lie in (0, 1] (homogeneity degree), got {mu!r}")
    return value


def check_nu(nu: float) -> float:
    """Return nu as float if it is finite and > 0 (Corollary 1's weights), else raise."""
    try:
        value = float(nu)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"nu must be a real number > 0, got {nu!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise InvalidParameterError(f"nu must be finite and > 0 (fixed-time weights), got {nu!r}")
    return value


def as_real_array(name: str, value) -> np.ndarray:
    """Return value as a float64 array; InvalidParameterError for None, text, complex numbers,
    booleans or ragged nested lists (which numpy would read as something else or not at all)."""
    if value is None:
        raise InvalidParameterError(f"{name} is required, got None")
    if isinstance(value, (str, bytes)):
        raise InvalidParameterError(f"{name} must be numbers, got the text {value!r}")
    try:
        arr = np.asarray(value)
    except ValueError:
        raise InvalidParameterError(
            f"{name} must be a rectangular array of numbers (every row of the same length)"
        ) from None
    if np.iscomplexobj(arr):
        raise InvalidParameterError(
            f"{name} must be real, got complex entries (the imaginary part would be dropped)"
        )
    if arr.dtype == bool or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        raise InvalidParameterError(
            f"{name} must be an array of real numbers, got dtype {arr.dtype} "
            "(ragged rows, text or booleans?)"
        )
    return arr.astype(np.float64)


def as_integer_array(name: str, value, low: int, high: int) -> np.ndarray:
    """Return value as an int64 array of whole numbers in [low, high]; InvalidParameterError for
    a fraction (never truncated), a boolean or a number out of range (no OverflowError)."""
    if isinstance(value, (bool, np.bool_)) or (
        isinstance(value, np.ndarray) and value.dtype == bool
    ):
        raise InvalidParameterError(f"{name} must be a whole number, got {value!r}")
    try:
        arr = np.asarray(value)
    except ValueError:
        raise InvalidParameterError(f"{name} must be a flat list of whole numbers") from None
    if arr.dtype == object:  # Python ints beyond int64 or mixed objects
        try:
            big = [int(v) for v in arr.ravel()]
        except (TypeError, ValueError):
            raise InvalidParameterError(f"{name} must be whole numbers, got {value!r}") from None
        if any(not low <= v <= high for v in big) or any(
            float(v) != float(x) for v, x in zip(big, arr.ravel(), strict=True)
        ):
            raise InvalidParameterError(f"{name} must lie in [{low}, {high}], got {value!r}")
        arr = np.array(big, dtype=np.int64).reshape(arr.shape)
    real = as_real_array(name, arr)
    if not np.all(np.isfinite(real)) or np.any(real != np.round(real)):
        raise InvalidParameterError(
            f"{name} must be whole numbers (a fraction is not truncated), got {value!r}"
        )
    if np.any(real < low) or np.any(real > high):
        raise InvalidParameterError(f"{name} must lie in [{low}, {high}], got {value!r}")
    return real.astype(np.int64)


def check_finite(name: str, value: np.ndarray) -> np.ndarray:
    """Return value as a float64 array if every entry is finite, else raise."""
    arr = as_real_array(name, value)
    if not np.all(np.isfinite(arr)):
        raise InvalidParameterError(f"{name} must contain only finite numbers, got {arr!r}")
    return arr


def chain_matrices(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Return (A, B) of the chain of n integrators: A the upper shift [n, n], B = e_n [n, 1].

    Example:
        >>> A, B = chain_matrices(3)
        >>> float(A[0, 1]), float(B[2, 0])
        (1.0, 1.0)
    """
    n = check_order(n)
    A = np.eye(n, k=1)
    B = np.zeros((n, 1))
    B[-1, 0] = 1.0
    return A, B


def check_blocks(blocks) -> tuple[int, ...]:
    """Return block lengths (n_1, ..., n_m) as a tuple of ints >= 1 summing to n >= 2, else raise.

    A weight structure is either the chain length n (an int, one block) or these lengths (the
    controllability indices of ``hyperjax.core.canonical``).
    """
    try:
        out = tuple(int(b) for b in blocks)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"blocks must be a sequence of integer block lengths >= 1, got {blocks!r}"
        ) from None
    if not out or any(b < 1 or b != v for b, v in zip(out, blocks, strict=True)) or sum(out) < 2:
        raise InvalidParameterError(
            f"blocks must be integer block lengths >= 1 with a sum n >= 2, got {blocks!r}"
        )
    return out


def _structure(structure) -> int | tuple[int, ...]:
    """An int chain length n, or a tuple of block lengths (one block: the chain's n)."""
    if isinstance(structure, (int, np.integer)) and not isinstance(structure, bool):
        return check_order(structure)
    if isinstance(structure, (tuple, list)):
        blocks = check_blocks(structure)
        return blocks[0] if len(blocks) == 1 else blocks
    return check_order(structure)  # raises with the chain-length message


def weights(n, mu: float) -> np.ndarray:
    """Return the homogeneity weights as a [n] array.

    Args:
        n: the chain length (q_i = 1 + (n - i) mu, i = 1..n) or block lengths (n_1..n_m):
            q_{j,i} = 1 + (n_j - i) mu in block j, every block's last weight 1.
        mu: homogeneity degree in (0, 1].
    """
    n = _structure(n)
    mu = check_mu(mu)
    if isinstance(n, tuple):
        return np.concatenate([1.0 + (nj - np.arange(1, nj + 1)) * mu for nj in n])
    return 1.0 + (n - np.arange(1, n + 1)) * mu


def fixed_time_weights(n, nu: float) -> np.ndarray:
    """Return Corollary 1's weights as a [n] array.

    Args:
        n: the chain length (p_i = 1 + (i - 1) nu) or block lengths (n_1..n_m):
            p_{j,i} = 1 + (N - n_j + i - 1) nu with N = max n_j, so that every block ends on
            the same weight 1 + (N - 1) nu (``Dbar(l) B_c = l^(1 + (N-1) nu) B_c``) and steps
            by nu inside a block (``Dbar(l) A_c = l^-nu A_c Dbar(l)``).
        nu: Corollary 1's weight increment > 0.
    """
    n = _structure(n)
    nu = check_nu(nu)
    if isinstance(n, tuple):
        top = max(n)
        return np.concatenate([1.0 + (top - nj + np.arange(nj)) * nu for nj in n])
    return 1.0 + np.arange(n) * nu


def weight_matrix(n, mu: float) -> np.ndarray:
    """Return H = diag(q) [n, n] for a chain length n or block lengths (see ``weights``)."""
    return np.diag(weights(n, mu))


def jnp_weights(n, mu: jnp.ndarray) -> jnp.ndarray:
    """Traceable q(mu) for a dynamic mu: [n] array (no validation, for use under jit).

    n: the chain length (int) or a tuple of block lengths (static).
    """
    if isinstance(n, tuple):
        if len(n) == 1:
            return jnp_weights(n[0], mu)
        return jnp.concatenate([1.0 + (nj - jnp.arange(1, nj + 1)) * mu for nj in n])
    return 1.0 + (n - jnp.arange(1, n + 1)) * mu


def jnp_fixed_time_weights(n, nu: jnp.ndarray) -> jnp.ndarray:
    """Traceable p(nu) for a dynamic nu: [n] array (no validation, for use under jit).

    n: the chain length (int) or a tuple of block lengths (static), as ``fixed_time_weights``.
    """
    if isinstance(n, tuple):
        if len(n) == 1:
            return jnp_fixed_time_weights(n[0], nu)
        top = max(n)
        return jnp.concatenate([1.0 + (top - nj + jnp.arange(nj)) * nu for nj in n])
    return 1.0 + jnp.arange(n) * nu


def dilation(log_l: jnp.ndarray, w: jnp.ndarray) -> jnp.ndarray:
    """Return D(l) = diag(l^w) [n, n] from s = ln l, computed as exp(w s) (log space).

    Args:
        log_l: [] natural log of the dilation parameter l > 0.
        w: [n] weights (q for the ILF dilation, p for Corollary 1's).
    """
    return jnp.diag(jnp.exp(w * log_l))


def closed_loop_matrix(K: np.ndarray) -> np.ndarray:
    """Return A + B K [n, n] of the chain for a gain row K [n]."""
    K = np.asarray(K, dtype=np.float64).reshape(-1)
    return chain(K.shape[0]).closed_loop(K)


def _frozen(a: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(v) for v in row) for row in np.atleast_2d(a))


@dataclass(frozen=True)
class LinearPlant:
    """x' = A x + B u, y = C x with A [n, n], B [n, m], C [p, n] (hashable: a static part of a
    rollout config).

    Build it with ``LinearPlant.of(A, B)`` (or ``LinearPlant.of(A, B, C)``) or ``chain(n)``;
    the matrices are stored as nested tuples so that the plant can key a compiled program.
    Without C the whole state is the output (C = I, ``C_rows`` None).

    Example:
        >>> p = chain(3)
        >>> p.n, p.m, p.is_chain
        (3, 1, True)
    """

    A_rows: tuple[tuple[float, ...], ...]
    B_rows: tuple[tuple[float, ...], ...]
    C_rows: tuple[tuple[float, ...], ...] | None = None

    @classmethod
    def of(cls, A, B, C=None) -> LinearPlant:
        """Return the plant of matrices A [n, n], B [n, m] (B [n] is read as one input) and the
        optional output matrix C [p, n] (C [n] is read as one output; None: y = x)."""
        A = check_finite("A", A)
        B = check_finite("B", B)
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
            raise InvalidParameterError(f"A must be a square matrix [n, n], got shape {A.shape}")
        if B.ndim == 1:
            B = B[:, None]
        if B.ndim != 2 or B.shape[0] != A.shape[0] or B.shape[1] < 1:
            raise InvalidParameterError(
                f"B must have shape [n={A.shape[0]}, m] with m >= 1, got {B.shape}"
            )
        if C is None:
            return cls(_frozen(A), _frozen(B))
        C = check_finite("C", C)
        if C.ndim == 1:
            C = C[None, :]
        if C.ndim != 2 or C.shape[1] != A.shape[0] or C.shape[0] < 1:
            raise InvalidParameterError(
                f"C must have shape [p, n={A.shape[0]}] with p >= 1, got {C.shape}"
            )
        return cls(_frozen(A), _frozen(B), _frozen(C))

    def with_output(self, C) -> LinearPlant:
        """Return this plant with output matrix C [p, n] (None: the whole state)."""
        return LinearPlant.of(self.A, self.B, C)

    @property
    def A(self) -> np.ndarray:
        return np.array(self.A_rows, dtype=np.float64)

    @property
    def B(self) -> np.ndarray:
        return np.array(self.B_rows, dtype=np.float64)

    @property
    def C(self) -> np.ndarray:
        """The output matrix [p, n] (the identity when the whole state is measured)."""
        if self.C_rows is None:
            return np.eye(self.n)
        return np.array(self.C_rows, dtype=np.float64)

    @property
    def n(self) -> int:
        return len(self.A_rows)

    @property
    def p(self) -> int:
        """Number of outputs."""
        return self.n if self.C_rows is None else len(self.C_rows)

    @property
    def measures_state(self) -> bool:
        """Whether the output is the whole state (no C given)."""
        return self.C_rows is None

    @property
    def m(self) -> int:
        return len(self.B_rows[0])

    @property
    def is_chain(self) -> bool:
        """Whether this is the chain of n integrators (A the upper shift, B = e_n)."""
        if self.m != 1 or self.n < 2:
            return False
        A, B = chain_matrices(self.n)
        return bool(np.array_equal(self.A, A) and np.array_equal(self.B, B))

    def rhs(self, x: jnp.ndarray, u: jnp.ndarray) -> jnp.ndarray:
        """Return A x + B u [n] for x [n] and u [] (m = 1) or [m], as fused elementwise sums.

        The chain is written as its shift (x_i' = x_{i+1}, x_n' = u): the same numbers as the
        general sum for finite x, fewer operations.
        """
        if self.is_chain:
            return jnp.concatenate([x[1:], jnp.reshape(u, (1,))])
        return matvec(jnp.asarray(self.A, dtype=x.dtype), x) + input_vector(
            jnp.asarray(self.B, dtype=x.dtype), u
        )

    def closed_loop(self, K) -> np.ndarray:
        """Return A + B K [n, n] for K [n] (m = 1) or [m, n]."""
        K = np.asarray(K, dtype=np.float64).reshape(self.m, self.n)
        return self.A + self.B @ K

    def held_input_propagator(self, dt: float, E=None) -> tuple[np.ndarray, ...]:
        """Return (Phi, Gamma[, Gamma_E]): x(t+dt) = Phi x + Gamma u (+ Gamma_E w), u, w held.

        Exact for any A: the exponential of the augmented block ``[[A, B, E], [0, 0, 0]] dt``.
        A nilpotent A (the chain) gives the finite series sum_k A^k dt^k / k! exactly, and
        that series is what is computed then (no Pade rounding).

        Args:
            dt: step [s].
            E: optional [n, r] matrix of an additive held forcing (state disturbance).
        Returns:
            Phi [n, n], Gamma [n, m] (and Gamma_E [n, r] if E is given).
        """
        return held_propagator(self.A, self.B if E is None else np.hstack([self.B, E]), dt, self.m)


def chain(n: int) -> LinearPlant:
    """Return the chain of n integrators x_i' = x_{i+1}, x_n' = u as a LinearPlant."""
    A, B = chain_matrices(n)
    return LinearPlant.of(A, B)


def held_propagator(A: np.ndarray, G: np.ndarray, dt: float, m: int | None = None):
    """Return (Phi, Gamma) of x' = A x + G v with v held over dt (numpy, exact for any A).

    With ``m`` given, Gamma is split into its first m columns and the rest.
    """
    A = np.asarray(A, dtype=np.float64)
    G = np.asarray(G, dtype=np.float64)
    n, r = A.shape[0], G.shape[1]
    if np.all(np.linalg.matrix_power(A, n) == 0.0):
        # nilpotent: the series stops at A^(n-1); summed in a fixed order, exactly as printed
        Phi = np.zeros((n, n))
        Gamma = np.zeros((n, r))
        Ak = np.eye(n)
        for k in range(n):
            Phi += Ak * dt**k / math.factorial(k)
            Gamma += Ak @ G * dt ** (k + 1) / math.factorial(k + 1)
            Ak = Ak @ A
    else:
        M = np.zeros((n + r, n + r))
        M[:n, :n] = A
        M[:n, n:] = G
        E = scipy.linalg.expm(M * dt)
        Phi, Gamma = E[:n, :n], E[:n, n:]
    if m is None or m == r:
        return Phi, Gamma
    return Phi, Gamma[:, :m], Gamma[:, m:]


def expm_jax(M: jnp.ndarray, max_squarings: int = 40) -> jnp.ndarray:
    """Matrix exponential [k, k] by scaling and squaring of a degree-18 Taylor series.

    Pure elementwise JAX (no LAPACK call), so it vmaps and shards freely; used once per
    trajectory outside the scan, for plants perturbed per trajectory. Relative accuracy about
    1e-15 once |M| / 2^s <= 1/2; squarings beyond what |M| needs are masked out.
    """
    norm = jnp.max(jnp.sum(jnp.abs(M), axis=1))
    s = jnp.clip(jnp.ceil(jnp.log2(jnp.maximum(norm, 1e-300) / 0.5)), 0, max_squarings)
    X = M * jnp.exp2(-s)
    k = M.shape[0]
    term = jnp.eye(k, dtype=M.dtype)
    total = term
    for j in range(1, 19):
        term = (term @ X) / j
        total = total + term

    def square(i, E):
        return jnp.where(i < s, E @ E, E)

    return jax.lax.fori_loop(0, max_squarings, square, total)


def held_propagator_jax(A: jnp.ndarray, G: jnp.ndarray, dt: float):
    """Return (Phi [n, n], Gamma [n, r]) of x' = A x + G v, v held over dt (traceable)."""
    n, r = A.shape[0], G.shape[1]
    M = jnp.zeros((n + r, n + r), dtype=A.dtype)
    M = M.at[:n, :n].set(A * dt).at[:n, n:].set(G * dt)
    E = expm_jax(M)
    return E[:n, :n], E[:n, n:]


def matvec(M: jnp.ndarray, x: jnp.ndarray) -> jnp.ndarray:
    """Return M x [k] for a small M [k, n] as a fused elementwise sum in a fixed order."""
    total = M[:, 0] * x[0]
    for i in range(1, x.shape[0]):
        total = total + M[:, i] * x[i]
    return total


def input_vector(B: jnp.ndarray, u: jnp.ndarray) -> jnp.ndarray:
    """Return B u [n] for B [n, m] and u [] (m = 1) or [m]."""
    if jnp.ndim(u) == 0:
        return B[:, 0] * u
    return matvec(B, u)
