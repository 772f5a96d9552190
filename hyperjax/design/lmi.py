"""LMI gain designs for the chain of integrators and for the block chains of the canonical
form of any controllable plant (cvxpy; design time, never under jit).

All three designs solve, in X = X' [n, n] and Y [m, n] (m = 1 for the chain),

- decay:          ``sym(A X + X A' + B Y + Y' B') + rate * W(X) <= -margin I``, with
  ``W(X) = X`` (finite time) or ``W(X) = X H + H X`` (hyperexponential, Theorem 5, LMIHypC);
- homogeneity:    ``X H + H X >= margin I``;
- normalisation:  ``X >= I`` (the LMIs are homogeneous in (X, Y); this fixes the scale);
- optional bounds ``[[X, Y'], [Y, k^2]] >= margin I`` (so |K|_2^2 <= Y X^-1 Y' <= k^2, since
  X >= I; conservative, the attained |K| is often well below k) and ``X <= kappa I`` (so
  cond(P) <= kappa);
- Corollary 1 only: ``X Hbar + Hbar X >= margin I``, ``Hbar = diag(1 + (i - 1) nu)``.

With ``blocks = (n_1, .., n_m)`` (the controllability indices of ``hyperjax.core.canonical``),
(A, B) is the block chain (A_c, B_c), H and Hbar carry the block weights
(``hyperjax.core.plant.weights`` / ``fixed_time_weights``), the gain bound reads
``[[X, Y'], [Y, k^2 I_m]] >= margin I`` (so the spectral norm |K|_2 <= k) and K = Y X^-1 is
[m, n]: the gain of the law v = K(V) z in canonical coordinates.

The paper's decay inequality is non-strict; it is imposed with the same margin so that solver
round-off cannot cost the certified rate. P = X^-1 and K = Y X^-1 are returned only after
hyperjax.design.certify confirms them at the design rate (and within the bounds). With rate=None the
rate is maximised by bisection (feasibility is monotone in the rate); a solution the
certificate rejects counts as an upper end there, so the returned rate is certified.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace

import cvxpy as cp
import numpy as np

from hyperjax.core.canonical import block_chain
from hyperjax.core.plant import (
    chain_matrices,
    check_blocks,
    check_mu,
    check_nu,
    check_order,
    fixed_time_weights,
    weight_matrix,
)
from hyperjax.design.certify import Certificate, certify
from hyperjax.design.presets import Design
from hyperjax.errors import InvalidParameterError, LMIInfeasibleError, LMISolverError

SDP_SOLVERS = ("CLARABEL", "SCS", "MOSEK", "CVXOPT", "COPT", "SDPA")
FALLBACK_SOLVER = "SCS"
DEFAULT_MAX_RATE = 1e3
MAX_BISECTIONS = 40
BISECTION_RTOL = 1e-4
# The bracket search gives up below this fraction of max_rate.
MIN_RATE_FRACTION = 1e-9
# Relative slack allowed when the certificate re-checks the rate and the bounds.
CHECK_RTOL = 1e-6

_SOLVER_OPTIONS: dict[str, dict] = {
    "SCS": {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 50_000},
}
_USABLE = (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)
_INFEASIBLE = (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE)


@dataclass(frozen=True)
class _Spec:
    """Everything that defines one LMI problem except the rate."""

    n: int
    mu: float
    kind: str  # "finite_time" | "hyperexponential" | "hyperexponential_fixed_time"
    nu: float | None
    gain_bound: float | None
    cond_bound: float | None
    margin: float
    with_hbar: bool = True
    blocks: tuple[int, ...] | None = None  # None: the chain of n integrators

    @property
    def structure(self) -> int | tuple[int, ...]:
        return self.n if self.blocks is None else self.blocks

    @property
    def m(self) -> int:
        return 1 if self.blocks is None else len(self.blocks)

    def plant_name(self) -> str:
        return f"n={self.n}" if self.blocks is None else f"blocks={self.blocks}"

    def describe(self) -> str:
        parts = ["X >= I"]
        if self.gain_bound is not None:
            parts.append(f"gain_bound={self.gain_bound:g}")
        if self.cond_bound is not None:
            parts.append(f"cond_bound={self.cond_bound:g}")
        return ", ".join(parts)


@dataclass(frozen=True)
class _Outcome:
    """Result of one solve at one rate: feasible (with design data) or not."""

    feasible: bool
    status: str
    solver: str
    P: np.ndarray | None = None
    K: np.ndarray | None = None
    certificate: Certificate | None = None
    rejected: str | None = None  # why the certificate rejected a solver-reported solution

    def solver_error(self, kind: str, rate: float) -> LMISolverError:
        return LMISolverError(
            f"{self.solver} returned status {self.status!r} for the {kind} LMI at rate={rate:g}, "
            f"but the independent certificate rejects the solution: {self.rejected}"
        )


def solve_with_fallback(problem, solver: str, *, options: dict, usable, what: str) -> str:
    """Solve a cvxpy problem with ``solver``, then SCS; return the solver whose result is usable.

    ``usable()`` judges the solved problem (its status, and whatever else the caller needs);
    an inaccurate status is the caller's to certify or reject, so its warning is silenced.
    Raises LMISolverError naming ``what`` and every solver's outcome when none is usable.
    """
    notes = []
    for name in dict.fromkeys((solver, FALLBACK_SOLVER)):
        if name not in cp.installed_solvers():
            notes.append(f"{name}: not installed")
            continue
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                problem.solve(solver=name, **options.get(name, {}))
        except cp.error.SolverError as exc:
            notes.append(f"{name}: {exc}")
            continue
        if usable():
            return name
        notes.append(f"{name}: status {problem.status}")
    raise LMISolverError(f"no solver returned a usable status for {what}: " + "; ".join(notes))


class _Problem:
    """A DPP-parametrised cvxpy problem in (X, Y) whose only parameter is the rate."""

    def __init__(self, spec: _Spec) -> None:
        self.spec = spec
        n, m, margin = spec.n, spec.m, spec.margin
        A, B = chain_matrices(n) if spec.blocks is None else block_chain(spec.blocks)
        H = weight_matrix(spec.structure, spec.mu)
        eye = np.eye(n)
        self.rate = cp.Parameter(nonneg=True)
        self.X = cp.Variable((n, n), symmetric=True)
        self.Y = cp.Variable((m, n))
        X, Y = self.X, self.Y
        XH = _sym(X @ H + H @ X)
        weight = X if spec.kind == "finite_time" else XH
        lie = _sym(A @ X + X @ A.T + B @ Y + Y.T @ B.T)
        cons = [
            lie + self.rate * weight << -margin * eye,
            XH >> margin * eye,
            X >> eye,
        ]
        if spec.gain_bound is not None:
            block = cp.bmat([[X, Y.T], [Y, spec.gain_bound**2 * np.eye(m)]])
            cons.append(_sym(block) >> margin * np.eye(n + m))
        if spec.cond_bound is not None:
            cons.append(X << spec.cond_bound * eye)
        if spec.kind == "hyperexponential_fixed_time" and spec.with_hbar:
            Hbar = np.diag(fixed_time_weights(spec.structure, spec.nu))
            cons.append(_sym(X @ Hbar + Hbar @ X) >> margin * eye)
        self.problem = cp.Problem(cp.Minimize(0), cons)

    def solve(self, rate: float, solver: str) -> tuple[str, str]:
        """Solve at this rate; return (solver used, cvxpy status), falling back to SCS."""
        self.rate.value = rate
        used = solve_with_fallback(
            self.problem,
            solver,
            options=_SOLVER_OPTIONS,
            usable=lambda: self.problem.status in _USABLE,
            what=f"the {self.spec.kind} LMI at rate={rate:g}",
        )
        return used, self.problem.status

    def attempt(self, rate: float, solver: str) -> _Outcome:
        """Solve at this rate and certify the solution; a rejected solution is not feasible."""
        used, status = self.solve(rate, solver)
        if status in _INFEASIBLE:
            return _Outcome(False, status, used)
        X = _sym(np.asarray(self.X.value, dtype=np.float64))
        spec = self.spec
        Y = np.asarray(self.Y.value, dtype=np.float64).reshape(spec.m, -1)
        P = _sym(np.linalg.inv(X))
        K = np.linalg.solve(X, Y.T).T  # K = Y X^-1 with X symmetric
        K = K.reshape(-1) if spec.blocks is None else K
        nu = spec.nu if spec.kind == "hyperexponential_fixed_time" and spec.with_hbar else None
        cert = certify(P, K, spec.mu, nu=nu, blocks=spec.blocks)
        problems = _check(cert, K, spec, rate)
        if problems:
            return _Outcome(False, status, used, rejected="; ".join(problems))
        return _Outcome(True, status, used, P, K, cert)


def _sym(M: np.ndarray | cp.Expression) -> np.ndarray | cp.Expression:
    return 0.5 * (M + M.T)


def _check(cert: Certificate, K: np.ndarray, spec: _Spec, rate: float) -> list[str]:
    """List what the certificate contradicts: validity, the design rate, the bounds."""
    what = ["finite_time", "hyperexponential"] + (["fixed_time"] if cert.nu is not None else [])
    problems = cert.failures(what)
    attained = cert.finite_time_rate if spec.kind == "finite_time" else cert.hyperexponential_rate
    if not attained >= rate * (1.0 - CHECK_RTOL):
        problems.append(f"certified rate {attained:.6g} < design rate {rate:.6g}")
    gain = float(np.linalg.norm(K, 2 if K.ndim == 2 else None))
    if spec.gain_bound is not None and gain > spec.gain_bound * (1.0 + CHECK_RTOL):
        problems.append(f"|K|_2 = {gain:.6g} exceeds gain_bound={spec.gain_bound:g}")
    if spec.cond_bound is not None and cert.P_min_eig > 0:
        cond = cert.P_max_eig / cert.P_min_eig
        if cond > spec.cond_bound * (1.0 + CHECK_RTOL):
            problems.append(f"cond(P) = {cond:.6g} exceeds cond_bound={spec.cond_bound:g}")
    return problems


def _positive(name: str, value: float | None, *, allow_none: bool, above: float = 0.0):
    if value is None:
        if allow_none:
            return None
        raise InvalidParameterError(f"{name} is required (a finite number > {above:g})")
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidParameterError(
            f"{name} must be a finite number > {above:g}, got {value!r}"
        ) from None
    if not math.isfinite(v) or v <= above:
        raise InvalidParameterError(f"{name} must be a finite number > {above:g}, got {value!r}")
    return v


def _validate(
    n: int,
    mu: float,
    kind: str,
    nu: float | None,
    rate: float | None,
    max_rate: float | None,
    gain_bound: float | None,
    cond_bound: float | None,
    solver: str,
    margin: float,
    blocks=None,
) -> tuple[_Spec, float | None, float, str]:
    n = check_order(n)
    if blocks is not None:
        blocks = check_blocks(blocks)
        if sum(blocks) != n:
            raise InvalidParameterError(
                f"blocks {blocks} must sum to n = {n} (the block lengths of the canonical form)"
            )
        blocks = None if len(blocks) == 1 else blocks  # one block is the chain
    mu = check_mu(mu)
    nu = check_nu(nu) if kind == "hyperexponential_fixed_time" else None
    rate = _positive("rate", rate, allow_none=True)
    max_rate = _positive("max_rate", max_rate, allow_none=True)
    gain_bound = _positive("gain_bound", gain_bound, allow_none=True)
    cond_bound = _positive("cond_bound", cond_bound, allow_none=True, above=1.0)
    margin = _positive("margin", margin, allow_none=False)
    if not isinstance(solver, str) or solver.upper() not in SDP_SOLVERS:
        raise InvalidParameterError(
            f"solver must be one of {SDP_SOLVERS!r} (an SDP-capable cvxpy solver), got {solver!r}"
        )
    if rate is None and gain_bound is None and cond_bound is None:
        raise InvalidParameterError(
            "maximising the rate of an unbounded LMI is not a design (the rate grows without "
            "limit with the gain): give gain_bound (|K|_2 <= gain_bound) or cond_bound "
            "(cond(X) <= cond_bound), or fix rate"
        )
    spec = _Spec(n, mu, kind, nu, gain_bound, cond_bound, margin, blocks=blocks)
    return spec, rate, DEFAULT_MAX_RATE if max_rate is None else max_rate, solver.upper()


def _is_feasible(spec: _Spec, rate: float, solver: str) -> bool:
    return _Problem(spec).solve(rate, solver)[1] not in _INFEASIBLE


def _diagnose(spec: _Spec, rate: float, solver: str, status: str) -> str:
    """Name the constraint set that makes the problem infeasible at this rate."""
    sym = "a" if spec.kind == "finite_time" else "gamma"
    bounded = spec.gain_bound is not None or spec.cond_bound is not None
    head = f"{spec.kind} LMI ({spec.plant_name()}, mu={spec.mu:g}) is infeasible ({status}): "
    if spec.kind == "hyperexponential_fixed_time":
        without = replace(spec, with_hbar=False)
        if _is_feasible(without, rate, solver):
            p = fixed_time_weights(spec.structure, spec.nu)
            return head + (
                f"LMIHypC alone is feasible at gamma={rate:g} with {spec.describe()}, so the "
                f"Corollary 1 set X Hbar + Hbar X >= {spec.margin:g} I (nu={spec.nu:g}, "
                f"Hbar=diag({', '.join(f'{v:g}' for v in p)})) made it infeasible"
            )
    if bounded:
        free = replace(spec, gain_bound=None, cond_bound=None, with_hbar=False)
        if _is_feasible(free, rate, solver):
            return head + (
                f"the decay inequality at rate {sym}={rate:g} is infeasible together with the "
                f"normalisation and bound(s) {spec.describe()}; lower the rate or relax the bound"
            )
    return head + (
        f"the decay inequality at rate {sym}={rate:g} is infeasible with XH + HX >= "
        f"{spec.margin:g} I and the normalisation X >= I"
    )


def _design(spec: _Spec, rate: float | None, max_rate: float, solver: str) -> Design:
    prob = _Problem(spec)
    if rate is not None:
        out = prob.attempt(rate, solver)
        if out.rejected is not None:
            raise out.solver_error(spec.kind, rate)
        if not out.feasible:
            raise LMIInfeasibleError(_diagnose(spec, rate, solver, out.status))
        return _record(spec, rate, out, f"{spec.kind} at rate {rate:g}")

    # Feasibility is monotone in the rate (W(X) > 0), so bisection finds the supremum; a
    # solution the certificate rejects counts as an upper end, so the result stays certified.
    best = prob.attempt(max_rate, solver)
    if best.feasible:
        return _record(spec, max_rate, best, f"{spec.kind} at max_rate {max_rate:g} (capped)")
    hi, lo, r = max_rate, None, min(1.0, 0.5 * max_rate)
    rejected: tuple[_Outcome, float] | None = None
    while r >= max_rate * MIN_RATE_FRACTION:
        out = prob.attempt(r, solver)
        if out.feasible:
            lo, best = r, out
            break
        if out.rejected is not None:
            rejected = (out, r)
        hi, r = r, r / 10.0
    if lo is None and rejected is not None:
        raise rejected[0].solver_error(spec.kind, rejected[1])
    if lo is None:
        raise LMIInfeasibleError(
            f"{spec.kind} LMI ({spec.plant_name()}, mu={spec.mu:g}) is infeasible for every "
            f"rate down to {r * 10.0:g} with {spec.describe()}; relax the bound"
        )
    for _ in range(MAX_BISECTIONS):
        if hi - lo <= BISECTION_RTOL * hi:
            break
        mid = math.sqrt(lo * hi) if hi > 4.0 * lo else 0.5 * (lo + hi)
        out = prob.attempt(mid, solver)
        if out.feasible:
            lo, best = mid, out
        else:
            hi = mid
    return _record(spec, lo, best, f"{spec.kind} maximal rate ({spec.describe()})")


def _record(spec: _Spec, rate: float, out: _Outcome, name: str) -> Design:
    return Design(
        P=out.P,
        K=out.K,
        mu=spec.mu,
        rate=rate,
        rate_kind=spec.kind,
        nu=spec.nu,
        solver_status=f"{out.solver}:{out.status}",
        certificate=out.certificate,
        name=f"{name}, {spec.plant_name()}, mu={spec.mu:g}",
        gain_bound=spec.gain_bound,
        cond_bound=spec.cond_bound,
    )


def design_finite_time(
    n: int,
    mu: float,
    rate: float | None = None,
    *,
    max_rate: float | None = None,
    gain_bound: float | None = None,
    cond_bound: float | None = None,
    solver: str = "CLARABEL",
    margin: float = 1e-6,
    blocks=None,
) -> Design:
    """Design (P, K) from the finite-time LMI ``A X + X A' + B Y + Y' B' + a X <= 0``.

    Args:
        n: chain length >= 2.
        mu: homogeneity degree in (0, 1].
        rate: the rate a > 0 to meet; None maximises a by bisection (needs a bound).
        max_rate: upper end of the bisection (default 1e3); ignored when rate is given.
        gain_bound: k > 0 imposing |K|_2 <= k.
        cond_bound: kappa > 1 imposing I <= X <= kappa I.
        solver: SDP solver tried first; SCS is the fallback.
        margin: > 0, the explicit margin of every strict inequality.
        blocks: block lengths (n_1..n_m) of a canonical form (``hyperjax.core.canonical``),
            summing to n; None: the chain. K is then [m, n] (the law v = K(V) z).

    Returns:
        Design with P [n, n], K [n] (or [m, n]), rate = a, rate_kind "finite_time", certified.

    Example:
        >>> d = design_finite_time(3, 0.5, gain_bound=10.0)
        >>> d.certificate.finite_time_rate >= d.rate
        True
    """
    spec, rate, max_rate, solver = _validate(
        n, mu, "finite_time", None, rate, max_rate, gain_bound, cond_bound, solver, margin, blocks
    )
    return _design(spec, rate, max_rate, solver)


def design_hyperexponential(
    n: int,
    mu: float,
    rate: float | None = None,
    *,
    max_rate: float | None = None,
    gain_bound: float | None = None,
    cond_bound: float | None = None,
    solver: str = "CLARABEL",
    margin: float = 1e-6,
    blocks=None,
) -> Design:
    """Design (P, K) from LMIHypC (Theorem 5): ``... + gamma (X H + H X) <= 0``.

    Args:
        n: chain length >= 2.
        mu: homogeneity degree in (0, 1].
        rate: the rate gamma > 0 to meet; None maximises gamma by bisection (needs a bound).
        max_rate: upper end of the bisection (default 1e3); ignored when rate is given.
        gain_bound: k > 0 imposing |K|_2 <= k.
        cond_bound: kappa > 1 imposing I <= X <= kappa I.
        solver: SDP solver tried first; SCS is the fallback.
        margin: > 0, the explicit margin of every strict inequality.
        blocks: block lengths (n_1..n_m) of a canonical form (``hyperjax.core.canonical``),
            summing to n; None: the chain. K is then [m, n] (the law v = K(V) z).

    Returns:
        Design with P [n, n], K [n] (or [m, n]), rate = gamma, rate_kind "hyperexponential",
        certified.

    Example:
        >>> d = design_hyperexponential(3, 0.2, rate=0.3)
        >>> d.certificate.hyperexponential_rate >= 0.3
        True
    """
    spec, rate, max_rate, solver = _validate(
        n,
        mu,
        "hyperexponential",
        None,
        rate,
        max_rate,
        gain_bound,
        cond_bound,
        solver,
        margin,
        blocks,
    )
    return _design(spec, rate, max_rate, solver)


def design_hyperexponential_fixed_time(
    n: int,
    mu: float,
    nu: float,
    rate: float | None = None,
    *,
    max_rate: float | None = None,
    gain_bound: float | None = None,
    cond_bound: float | None = None,
    solver: str = "CLARABEL",
    margin: float = 1e-6,
    blocks=None,
) -> Design:
    """Design (P, K) from Corollary 1: LMIHypC plus ``X Hbar + Hbar X > 0``.

    Hbar = diag(p), p_i = 1 + (i - 1) nu (hyperjax.core.plant.fixed_time_weights).

    Args:
        n: chain length >= 2.
        mu: homogeneity degree in (0, 1].
        nu: fixed-time parameter > 0.
        rate: the rate gamma > 0 to meet; None maximises gamma by bisection (needs a bound).
        max_rate: upper end of the bisection (default 1e3); ignored when rate is given.
        gain_bound: k > 0 imposing |K|_2 <= k.
        cond_bound: kappa > 1 imposing I <= X <= kappa I.
        solver: SDP solver tried first; SCS is the fallback.
        margin: > 0, the explicit margin of every strict inequality.
        blocks: block lengths (n_1..n_m) of a canonical form (``hyperjax.core.canonical``),
            summing to n; None: the chain. K is then [m, n] (the law v = K(V) z).

    Returns:
        Design with P [n, n], K [n] (or [m, n]), rate = gamma, nu, rate_kind
        "hyperexponential_fixed_time", certified including Hbar P + P Hbar > 0.

    Example:
        >>> d = design_hyperexponential_fixed_time(3, 0.5, 0.5, rate=0.2)
        >>> d.certificate.fixed_time_min_eig > 0
        True
    """
    spec, rate, max_rate, solver = _validate(
        n,
        mu,
        "hyperexponential_fixed_time",
        nu,
        rate,
        max_rate,
        gain_bound,
        cond_bound,
        solver,
        margin,
        blocks,
    )
    return _design(spec, rate, max_rate, solver)
