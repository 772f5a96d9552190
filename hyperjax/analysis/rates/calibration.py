"""Calibration of :func:`~hyperjax.analysis.rates.fit_rate` on labelled closed forms."""

from __future__ import annotations

import functools
import zlib
from collections.abc import Callable, Iterable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hyperjax.analysis.rates.fits import CLASS_LABELS, OUTCOMES, _check_positive, fit_rate
from hyperjax.analysis.rates.nested import comparison_solution

if TYPE_CHECKING:  # pandas is imported lazily: only the calibration tables need it
    import pandas as pd


class CalibrationCase(NamedTuple):
    """A labelled decay curve for calibrating :func:`fit_rate`.

    Attributes:
        name: short identifier, e.g. ``'lin_poles_0.3_0.9_nonnormal'``.
        t: sample times, shape ``(n,)``.
        norm: ``|x(t)|`` with multiplicative noise, shape ``(n,)`` (exact zeros stay zero).
        label: the true class, one of :data:`CLASS_LABELS`.
        degree: true degree ``r`` for a nested exponential, else ``None``.
        settling_time: true settling time ``T`` for a finite-time curve, else ``None``.
        truncated: ``True`` if the window stops before the class shows (an FT curve cut
            before ``T``, a transient that has not died out) or the curve is of no class
            exactly (``e^{-t^2}``, an accelerating rate labelled hyperexponential, the nearest
            class); ``'indeterminate'`` is then an honest answer and the degree or ``T`` is
            not checked.
    """

    name: str
    t: NDArray[np.float64]
    norm: NDArray[np.float64]
    label: str
    degree: int | None = None
    settling_time: float | None = None
    truncated: bool = False


def _linear_norm(a: Sequence[Sequence[float]], x0: Sequence[float], t) -> NDArray[np.float64]:
    """|e^{A t} x0| for each t, by the eigendecomposition of a diagonalizable A."""
    lam, vec = np.linalg.eig(np.asarray(a, dtype=np.float64))
    coef = np.linalg.solve(vec, np.asarray(x0, dtype=np.float64))
    x = (vec[None, :, :] * (np.exp(np.outer(t, lam)) * coef)[:, None, :]).sum(axis=2)
    return np.linalg.norm(x.real, axis=1)


def _ft_curve(t, big_t: float, p: float, t0: float = 0.0):
    """((T - t)/(T - t0))^p before T and exactly 0 from T on."""
    gap = np.clip((big_t - t) / (big_t - t0), 0.0, None)
    return np.where(gap > 0.0, gap**p, 0.0)


def _growth(t) -> NDArray[np.float64]:
    """Transient growth without a rate of its own: |e^{A t} (0, 1)| e^{0.3 t}, A = (-0.3, 2;
    0, -0.9): from 1 it dips to 0.96 (t = 0.14), grows to 3.3 and levels off (the rate of
    -ln of it is 0.6 at t = 0, -0.74 at t = 0.57, then goes to 0)."""
    return _linear_norm(((-0.3, 2.0), (0.0, -0.9)), (0.0, 1.0), t) * np.exp(0.3 * np.asarray(t))


def calibration_set(noise: float = 1e-3, seed: int = 0) -> list[CalibrationCase]:
    """Return the labelled closed forms :func:`fit_rate` is calibrated on (deterministic).

    Exponential: pure ``e^{-a t}``; norms of 2-D linear systems with poles -0.3 and -0.9
    (non-normal with transient growth, fast mode first, mixed); repeated poles
    ``e^{-t}(1 + t + t^2 + t^3)`` and ``e^{-t/2}(1 + 2t)``; complex poles
    ``e^{-t} sqrt(1 + 0.5 sin 2t)`` and ``e^{-0.4 t} sqrt(1 + 0.3 cos 1.5t)`` (positive), a
    non-normal 2-D system with poles ``-0.3 +- 0.95i``; a 3-D chain with poles -0.2, -0.5, -1.
    Hyperexponential: ``exp(-rho_{r,alpha}(t))`` for r = 1, 2, one underflowing to exact zeros.
    Finite time: ``(1 - t/T)^p`` for p in 0.5..3 with T inside the window (exact zeros after T),
    one with a time offset. Sub-exponential: ``(1 + t/s)^-p`` and ``e^{-sqrt t}``. Truncated
    windows (``truncated=True``): FT curves cut at 0.2-0.9 T, short windows of the transients,
    of the nested exponentials and of a polynomial decay, one period of a slow oscillation.
    Accelerating rates, none of which may be called exponential (all ``truncated``):
    ``(1 - t/10)^5`` cut at 0.45 T and 0.65 T, alone and times the transient growth of a
    non-normal linear system (:func:`_growth`, the shape of the exact-V runs of the paper's
    Figs. 6-8); nested exponentials cut early (``rho_{1,(0.3, 5)}`` on [0, 2],
    ``rho_{2,(0.5, 2, 0.3)}`` on [0, 1.2], ``rho_{1,(0.3, 2)}`` times that transient growth
    on [0, 5]); ``e^{-t^2}`` on [0, 5] and [0, 2], labelled hyperexponential (its rate grows
    without bound, slower than any nested exponential's: no class fits it exactly).
    Each curve gets multiplicative log-normal noise ``exp(noise N(0, 1))`` (``10 noise`` for
    the cases named ``*_noisy``) from a generator seeded by ``seed`` and the case name.

    Args:
        noise: standard deviation of ``ln|x|``, >= 0.
        seed: base seed of the noise.

    Returns:
        A list of :class:`CalibrationCase`.

    Raises:
        ValueError: for a negative or non-finite ``noise``.

    Example:
        >>> cases = calibration_set()
        >>> sorted({c.label for c in cases}) == sorted(CLASS_LABELS)
        True
    """
    sigma_ = _check_positive(noise, "noise", allow_zero=True)
    lin = np.linspace
    nonnormal = ((-0.3, 2.0), (0.0, -0.9))
    table: list[tuple] = [  # name, t, label, degree, T, truncated
        ("exp_rate0.5", lin(0, 20, 400), "exponential", None, None, False),
        ("exp_rate2_noisy", lin(0, 5, 300), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_nonnormal", lin(0, 30, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_fastfirst", lin(0, 30, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_mixed", lin(0, 25, 400), "exponential", None, None, False),
        ("lin_poles_0.3_0.9_trunc", lin(0, 8, 300), "exponential", None, None, True),
        ("lin_poles_0.3_0.9_cancel", lin(0, 4, 300), "exponential", None, None, True),
        ("repeated_poles_cubic", lin(0, 30, 400), "exponential", None, None, False),
        ("repeated_poles_cubic_trunc", lin(0, 10, 300), "exponential", None, None, True),
        ("repeated_poles_linear", lin(0, 40, 400), "exponential", None, None, False),
        ("complex_poles", lin(0, 15, 400), "exponential", None, None, False),
        ("complex_poles_slow", lin(0, 25, 400), "exponential", None, None, False),
        ("complex_poles_one_period", lin(0, 15, 400), "exponential", None, None, True),
        ("complex_poles_nonnormal", lin(0, 40, 400), "exponential", None, None, False),
        ("lin_poles_three_modes", lin(0, 30, 400), "exponential", None, None, False),
        ("hyper1_1_1", lin(0, 4, 400), "hyperexponential", 1, None, False),
        ("hyper1_0.3_5", lin(0, 8, 400), "hyperexponential", 1, None, False),
        ("hyper1_3_0.2", lin(0, 2, 400), "hyperexponential", 1, None, False),
        ("hyper1_1_1_noisy", lin(0, 4, 400), "hyperexponential", 1, None, False),
        ("hyper1_1_1_trunc", lin(0, 1, 300), "hyperexponential", 1, None, True),
        ("hyper1_1_1_cut0.25", lin(0, 0.25, 300), "hyperexponential", 1, None, True),
        ("hyper2_1_1_1", lin(0, 2.5, 400), "hyperexponential", 2, None, False),
        ("hyper2_0.5_2_0.3", lin(0, 3, 400), "hyperexponential", 2, None, False),
        ("hyper2_underflow", lin(0, 3, 300), "hyperexponential", 2, None, False),
        ("hyper2_1_1_1_trunc", lin(0, 1.2, 300), "hyperexponential", 2, None, True),
        ("hyper1_0.3_5_cut0.25", lin(0, 2, 300), "hyperexponential", 1, None, True),
        ("hyper2_0.5_2_0.3_cut0.4", lin(0, 1.2, 300), "hyperexponential", 2, None, True),
        ("hyper1_growth_cut", lin(0, 5, 400), "hyperexponential", 1, None, True),
        ("gauss_0_5", lin(0, 5, 400), "hyperexponential", None, None, True),
        ("gauss_0_2", lin(0, 2, 300), "hyperexponential", None, None, True),
        ("ft_p1.25_T1.25", lin(0, 2, 401), "finite_time", None, 1.25, False),
        ("ft_p0.5_T3", lin(0, 5, 400), "finite_time", None, 3.0, False),
        ("ft_p1_T2", lin(0, 4, 400), "finite_time", None, 2.0, False),
        ("ft_p2_T1.5", lin(0, 2, 400), "finite_time", None, 1.5, False),
        ("ft_p3_T5_offset", lin(1, 7, 400), "finite_time", None, 5.0, False),
        ("ft_p1.25_T1.25_noisy", lin(0, 2, 401), "finite_time", None, 1.25, False),
        ("ft_p1.25_cut0.9", lin(0, 0.9 * 1.25, 300), "finite_time", None, 1.25, True),
        ("ft_p1.25_cut0.7", lin(0, 0.7 * 1.25, 300), "finite_time", None, 1.25, True),
        ("ft_p2_cut0.5", lin(0, 0.5 * 2.0, 300), "finite_time", None, 2.0, True),
        ("ft_p0.5_cut0.8", lin(0, 0.8 * 3.0, 300), "finite_time", None, 3.0, True),
        ("ft_p1.25_cut0.2", lin(0, 0.2 * 2.0, 300), "finite_time", None, 2.0, True),
        ("ft_p5_T10_cut0.45", lin(0, 4.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_cut0.65", lin(0, 6.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_growth_cut0.45", lin(0, 4.5, 400), "finite_time", None, 10.0, True),
        ("ft_p5_T10_growth_cut0.65", lin(0, 6.5, 400), "finite_time", None, 10.0, True),
        ("poly_p3", lin(0, 50, 400), "sub_exponential", None, None, False),
        ("poly_p1", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("poly_p0.5_s5", lin(0, 200, 400), "sub_exponential", None, None, False),
        ("poly_p2_noisy", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("stretched_sqrt", lin(0, 100, 400), "sub_exponential", None, None, False),
        ("poly_p3_trunc", lin(0, 3, 300), "sub_exponential", None, None, True),
        ("poly_p2_short", lin(0, 1, 300), "sub_exponential", None, None, True),
    ]
    curves: dict[str, Callable] = {
        "exp_rate0.5": lambda t: np.exp(-0.5 * t),
        "exp_rate2_noisy": lambda t: 3.0 * np.exp(-2.0 * t),
        "lin_poles_0.3_0.9_nonnormal": lambda t: _linear_norm(nonnormal, (0.0, 1.0), t),
        "lin_poles_0.3_0.9_fastfirst": lambda t: _linear_norm(
            ((-0.3, 0.0), (0.0, -0.9)), (0.05, 1.0), t
        ),
        "lin_poles_0.3_0.9_mixed": lambda t: _linear_norm(
            ((-0.3, 1.0), (0.0, -0.9)), (1.0, 1.0), t
        ),
        "lin_poles_0.3_0.9_trunc": lambda t: _linear_norm(nonnormal, (0.0, 1.0), t),
        "lin_poles_0.3_0.9_cancel": lambda t: _linear_norm(nonnormal, (1.0, -1.0), t),
        "repeated_poles_cubic": lambda t: np.exp(-t) * (1 + t + t**2 + t**3),
        "repeated_poles_cubic_trunc": lambda t: np.exp(-t) * (1 + t + t**2 + t**3),
        "repeated_poles_linear": lambda t: np.exp(-0.5 * t) * (1 + 2 * t),
        "complex_poles": lambda t: np.exp(-t) * np.sqrt(1 + 0.5 * np.sin(2 * t)),
        "complex_poles_slow": lambda t: np.exp(-0.4 * t) * np.sqrt(1 + 0.3 * np.cos(1.5 * t)),
        "complex_poles_one_period": lambda t: np.exp(-t) * np.sqrt(1 + 0.5 * np.sin(0.5 * t)),
        "complex_poles_nonnormal": lambda t: _linear_norm(((-0.3, 1.5), (-0.6, -0.3)), (0, 1), t),
        "lin_poles_three_modes": lambda t: _linear_norm(
            ((-0.2, 1.0, 0.0), (0.0, -0.5, 1.0), (0.0, 0.0, -1.0)), (0.0, 0.0, 1.0), t
        ),
        "hyper1_1_1": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_0.3_5": lambda t: comparison_solution(t, 1.0, 1, (0.3, 5.0)),
        "hyper1_3_0.2": lambda t: comparison_solution(t, 1.0, 1, (3.0, 0.2)),
        "hyper1_1_1_noisy": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_1_1_trunc": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper1_1_1_cut0.25": lambda t: comparison_solution(t, 1.0, 1, (1.0, 1.0)),
        "hyper2_1_1_1": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper2_0.5_2_0.3": lambda t: comparison_solution(t, 1.0, 2, (0.5, 2.0, 0.3)),
        "hyper2_underflow": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper2_1_1_1_trunc": lambda t: comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)),
        "hyper1_0.3_5_cut0.25": lambda t: comparison_solution(t, 1.0, 1, (0.3, 5.0)),
        "hyper2_0.5_2_0.3_cut0.4": lambda t: comparison_solution(t, 1.0, 2, (0.5, 2.0, 0.3)),
        "hyper1_growth_cut": lambda t: _growth(t) * comparison_solution(t, 1.0, 1, (0.3, 2.0)),
        "gauss_0_5": lambda t: np.exp(-(t**2)),
        "gauss_0_2": lambda t: np.exp(-(t**2)),
        "ft_p1.25_T1.25": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p0.5_T3": lambda t: _ft_curve(t, 3.0, 0.5),
        "ft_p1_T2": lambda t: _ft_curve(t, 2.0, 1.0),
        "ft_p2_T1.5": lambda t: _ft_curve(t, 1.5, 2.0),
        "ft_p3_T5_offset": lambda t: _ft_curve(t, 5.0, 3.0, t0=1.0),
        "ft_p1.25_T1.25_noisy": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p1.25_cut0.9": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p1.25_cut0.7": lambda t: _ft_curve(t, 1.25, 1.25),
        "ft_p2_cut0.5": lambda t: _ft_curve(t, 2.0, 2.0),
        "ft_p0.5_cut0.8": lambda t: _ft_curve(t, 3.0, 0.5),
        "ft_p1.25_cut0.2": lambda t: _ft_curve(t, 2.0, 1.25),
        "ft_p5_T10_cut0.45": lambda t: _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_cut0.65": lambda t: _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_growth_cut0.45": lambda t: _growth(t) * _ft_curve(t, 10.0, 5.0),
        "ft_p5_T10_growth_cut0.65": lambda t: _growth(t) * _ft_curve(t, 10.0, 5.0),
        "poly_p3": lambda t: (1 + t) ** -3.0,
        "poly_p1": lambda t: (1 + t) ** -1.0,
        "poly_p0.5_s5": lambda t: (1 + t / 5.0) ** -0.5,
        "poly_p2_noisy": lambda t: (1 + t) ** -2.0,
        "stretched_sqrt": lambda t: np.exp(-np.sqrt(t)),
        "poly_p3_trunc": lambda t: (1 + t) ** -3.0,
        "poly_p2_short": lambda t: (1 + t) ** -2.0,
    }
    cases = []
    for name, t, label, degree, big_t, truncated in table:
        x = np.asarray(curves[name](t), dtype=np.float64)
        level = 10.0 * sigma_ if name.endswith("_noisy") else sigma_
        rng = np.random.default_rng([seed, zlib.crc32(name.encode())])
        noisy = x * np.exp(level * rng.standard_normal(t.size))
        cases.append(CalibrationCase(name, t, noisy, label, degree, big_t, truncated))
    return cases


def classify_cases(cases: Iterable[CalibrationCase] | None = None, **fit_kwargs) -> pd.DataFrame:
    """Run :func:`fit_rate` on labelled cases; one row per case.

    Args:
        cases: the cases; ``None`` means :func:`calibration_set` ``()``.
        **fit_kwargs: passed to :func:`fit_rate`.

    Returns:
        DataFrame with columns ``name, label, predicted, correct, definite, truncated, degree,
        predicted_degree, settling_time, ft_T, margin, runner_up, candidates, model, n_used,
        decades, noise, summary`` (``correct``: predicted == label; ``definite``: predicted is a
        class, not a refusal).
    """
    import pandas as pd

    rows = []
    for case in calibration_set() if cases is None else cases:
        fit = fit_rate(case.t, case.norm, **fit_kwargs)
        rows.append(
            {
                "name": case.name,
                "label": case.label,
                "predicted": fit.kind,
                "correct": fit.kind == case.label,
                "definite": fit.definite,
                "truncated": case.truncated,
                "degree": case.degree,
                "predicted_degree": fit.degree if fit.kind == "hyperexponential" else None,
                "settling_time": case.settling_time,
                "ft_T": fit.ft_T,
                "margin": fit.margin,
                "runner_up": fit.runner_up,
                "candidates": ",".join(fit.candidates),
                "model": fit.model,
                "n_used": fit.n_used,
                "decades": fit.decades,
                "noise": fit.noise,
                "summary": fit.summary(),
            }
        )
    return pd.DataFrame(rows)


@functools.cache
def _default_confusion_matrix() -> pd.DataFrame:
    """The matrix of the default calibration set (seeded, so a constant of the code): computed
    once per process, as the paper report and its tests each ask for it."""
    return confusion_matrix(classify_cases())


def confusion_matrix(
    table: pd.DataFrame | Iterable[CalibrationCase] | None = None, **fit_kwargs
) -> pd.DataFrame:
    """Return the confusion matrix of :func:`fit_rate`: true label x predicted label.

    Args:
        table: a :func:`classify_cases` table, or cases to classify, or ``None`` for
            :func:`calibration_set` ``()``.
        **fit_kwargs: passed to :func:`fit_rate` when cases are classified here.

    Returns:
        DataFrame of counts, index ``true`` (the :data:`CLASS_LABELS`), columns ``predicted``
        (:data:`OUTCOMES`, the refusals last); off-diagonal entries in the class columns are
        wrong definite labels.

    Example:
        >>> m = confusion_matrix(calibration_set()[:2])
        >>> int(m.loc["exponential", "exponential"])
        2
    """
    import pandas as pd

    if table is None and not fit_kwargs:
        return _default_confusion_matrix().copy()
    if table is None or not isinstance(table, pd.DataFrame):
        table = classify_cases(table, **fit_kwargs)
    counts = pd.crosstab(table["label"], table["predicted"])
    counts = counts.reindex(index=list(CLASS_LABELS), columns=list(OUTCOMES), fill_value=0)
    counts.index.name, counts.columns.name = "true", "predicted"
    return counts.astype(int)
