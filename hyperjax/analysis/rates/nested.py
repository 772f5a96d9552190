"""Nested exponentials ``rho_{r,alpha}`` (rhodef), ``sigma_i``, the comparison equation (comlem)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hyperjax.errors import InvalidParameterError


def _check_degree(r: int) -> int:
    if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 0:
        raise InvalidParameterError(f"r must be an integer >= 0 (degree), got {r!r}")
    return int(r)


def _check_alpha(alpha: ArrayLike, need: int) -> NDArray[np.float64]:
    try:
        a = np.asarray(alpha, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidParameterError(f"alpha must be a sequence of reals, got {alpha!r}") from None
    if a.size < need:
        raise InvalidParameterError(
            f"alpha must have at least {need} entries (alpha_0..alpha_{need - 1}), got {a.size}"
        )
    if not np.all(np.isfinite(a)) or np.any(a <= 0.0):
        raise InvalidParameterError(f"alpha entries must be finite and > 0, got {a.tolist()}")
    return a


def _rho_levels(t: NDArray[np.float64], a: Sequence[float], r: int) -> list[NDArray[np.float64]]:
    """Return [rho_0(t), ..., rho_r(t)] (no validation, warnings suppressed by the caller)."""
    levels = [a[0] * t]
    for i in range(1, r + 1):
        levels.append(a[i] * np.expm1(levels[-1]))
    return levels


def rho(t: ArrayLike, r: int, alpha: ArrayLike) -> NDArray[np.float64]:
    """Evaluate the nested exponential rho_{r,alpha}(t) of (rhodef), elementwise in t.

    ``rho_0(t) = alpha_0 t`` and ``rho_i(t) = alpha_i (exp(rho_{i-1}(t)) - 1)`` for
    ``i = 1..r`` (``exp(rho_{i-1}(0)) = 1``). Values that overflow are returned as ``+inf``
    without a floating-point warning.

    Args:
        t: times, any shape.
        r: degree ``r >= 0``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, all > 0, shape ``(>= r + 1,)``; only the
            first ``r + 1`` entries are used, so one vector serves every ``rho_i``, ``i <= r``.

    Returns:
        float64 array of ``t``'s shape (0-d for a scalar ``t``).

    Raises:
        InvalidParameterError: (a ValueError) for a bad ``r`` or ``alpha``.

    Example:
        >>> round(float(rho(1.0, 1, (1.0, 1.0))), 12)  # e - 1
        1.718281828459
    """
    r = _check_degree(r)
    a = _check_alpha(alpha, r + 1)
    tt = np.asarray(t, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return _rho_levels(tt, a, r)[-1]


def comparison_solution(
    t: ArrayLike, y0: ArrayLike, r: int, alpha: ArrayLike
) -> NDArray[np.float64]:
    """Return the exact solution y0 exp(-rho_{r,alpha}(t)) of the comparison equation (comlem).

    Args:
        t: times, any shape.
        y0: initial value(s) ``> 0``, broadcast against ``t``.
        r: degree ``r >= 0``.
        alpha: rates, shape ``(>= r + 1,)``, all > 0.

    Returns:
        float64 array of the broadcast shape of ``t`` and ``y0``; ``0`` where ``rho`` overflows.

    Raises:
        InvalidParameterError: (a ValueError) for bad ``y0``, ``r`` or ``alpha``.

    Example:
        >>> round(float(comparison_solution(2.0, 3.0, 0, (0.5,))), 12)  # 3 e^{-1}
        1.103638323514
    """
    y0a = np.asarray(y0, dtype=np.float64)
    if not np.all(np.isfinite(y0a)) or np.any(y0a <= 0.0):
        raise InvalidParameterError(f"y0 must be finite and > 0, got {y0!r}")
    return y0a * np.exp(-rho(t, r, alpha))


def sigma(s: ArrayLike, i: int, alpha: ArrayLike) -> NDArray[np.float64]:
    """Evaluate sigma_i^alpha(s) of the ILF method (Theorem 4), elementwise in s.

    With ``r = len(alpha) - 1``: ``sigma_1(s) = -ln s + alpha_r`` and
    ``sigma_i(s) = ln(sigma_{i-1}(s) / alpha_{r-i+2}) + alpha_{r-i+1}`` for ``i = 2..r``.
    Along the comparison solution ``sigma_i(exp(-rho_r)) = rho_{r-i+1} + alpha_{r-i+1}``.
    The paper's domain is ``s in (0, 1]`` where ``sigma_i > 0``; ``s = 0`` gives ``+inf``; outside
    the domain the formula is evaluated as is (it can be ``nan``) without warnings.

    Args:
        s: arguments, any shape (normally in ``(0, 1]``).
        i: index ``1 <= i <= r``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, shape ``(r + 1,)``, ``r >= 1``, all > 0.

    Returns:
        float64 array of ``s``'s shape.

    Raises:
        InvalidParameterError: (a ValueError) for a bad ``i`` or ``alpha``.

    Example:
        >>> float(sigma(1.0, 1, (1.0, 2.0)))  # sigma_i(1) = alpha_{r-i+1}
        2.0
    """
    a = _check_alpha(alpha, 2)
    r = a.size - 1
    if isinstance(i, bool) or not isinstance(i, (int, np.integer)) or not 1 <= i <= r:
        raise InvalidParameterError(f"i must be an integer in [1, r] = [1, {r}], got {i!r}")
    ss = np.asarray(s, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        out = -np.log(ss) + a[r]
        for k in range(2, int(i) + 1):
            out = np.log(out / a[r - k + 2]) + a[r - k + 1]
    return out


def comparison_rhs(y: ArrayLike, y0: ArrayLike, alpha: ArrayLike) -> NDArray[np.float64]:
    """Return the right side -alpha_0 y prod_{i=1}^r sigma_i^alpha(y / y0) of (comlem).

    The degree is ``r = len(alpha) - 1``; ``r = 0`` gives ``-alpha_0 y``. At ``y = 0`` the
    value is its limit ``0``.

    Args:
        y: states, any shape (normally ``0 <= y <= y0``).
        y0: initial value(s) ``> 0``, broadcast against ``y``.
        alpha: rates ``(alpha_0, ..., alpha_r)``, shape ``(r + 1,)``, all > 0.

    Returns:
        float64 array of the broadcast shape of ``y`` and ``y0``.

    Raises:
        InvalidParameterError: (a ValueError) for bad ``y0`` or ``alpha``.

    Example:
        >>> float(comparison_rhs(1.0, 1.0, (2.0, 1.0)))  # -alpha_0 * 1 * sigma_1(1)
        -2.0
    """
    a = _check_alpha(alpha, 1)
    r = a.size - 1
    yy = np.asarray(y, dtype=np.float64)
    y0a = np.asarray(y0, dtype=np.float64)
    if not np.all(np.isfinite(y0a)) or np.any(y0a <= 0.0):
        raise InvalidParameterError(f"y0 must be finite and > 0, got {y0!r}")
    s = yy / y0a
    prod = np.ones_like(s)
    for i in range(1, r + 1):
        prod = prod * sigma(s, i, a)
    with np.errstate(invalid="ignore"):
        out = -a[0] * yy * prod
    return np.where(yy == 0.0, 0.0, out)
