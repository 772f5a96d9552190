"""Nested-exponential convergence rates (rhodef), the comparison equation (comlem), rate fits.

Plain numpy/scipy, no JAX (pandas only for the calibration tables). Three groups of tools:

* :func:`rho` is the nested exponential ``rho_{r,alpha}`` of (rhodef),
  ``rho_0(t) = alpha_0 t`` and ``rho_i(t) = alpha_i (exp(rho_{i-1}(t)) - exp(rho_{i-1}(0)))``.
  Since ``rho_i(0) = 0`` for every ``i`` this is ``alpha_i * expm1(rho_{i-1}(t))``.
* :func:`sigma`, :func:`comparison_rhs` and :func:`comparison_solution` are the right side of
  the comparison equation (comlem) ``y' = -alpha_0 y prod_i sigma_i(y / y0)`` and its exact
  solution ``y0 exp(-rho_{r,alpha}(t))``, so that an integrator can be checked against it.
* :func:`fit_rate` classifies a measured decay ``||x(t)||`` on its time window as exponential,
  hyperexponential of degree 1 or 2 (Definition 5), finite-time (``(T - t)^p``, Fig. 1),
  sub-exponential (``(1 + t/s)^-p``), or ``'indeterminate'`` when the window cannot tell these
  apart, by a penalised (BIC-type) comparison of model families fitted to ``-ln ||x||``.
  :func:`calibration_set`, :func:`classify_cases` and :func:`confusion_matrix` measure how
  often it is right on labelled closed forms.

Modules: ``nested`` (rho, sigma, the comparison equation), ``families`` (the model families and
their bounded least-squares fit), ``fits`` (:func:`fit_rate`, its results and decision rule),
``calibration`` (the labelled set and the confusion matrix).
"""

from hyperjax.analysis.rates.calibration import (
    CalibrationCase,
    calibration_set,
    classify_cases,
    confusion_matrix,
)

# With the tuning constants, reachable as hyperjax.analysis.rates.NAME (not in __all__).
from hyperjax.analysis.rates.families import SATURATION  # noqa: F401
from hyperjax.analysis.rates.fits import (  # noqa: F401
    CLASS_LABELS,
    DECISION_MARGIN,
    DEFAULT_FLOOR,
    DEGREE_MARGIN,
    LEVEL_OFF,
    LINE_TOL,
    MAX_DEGREE,
    MIN_POINTS,
    NULL_GAIN,
    OUTCOMES,
    PLATEAU_TOL,
    RATE_TOL,
    ModelFit,
    RateFit,
    fit_rate,
)
from hyperjax.analysis.rates.nested import comparison_rhs, comparison_solution, rho, sigma

__all__ = [
    "CLASS_LABELS",
    "CalibrationCase",
    "ModelFit",
    "OUTCOMES",
    "RateFit",
    "calibration_set",
    "classify_cases",
    "comparison_rhs",
    "comparison_solution",
    "confusion_matrix",
    "fit_rate",
    "rho",
    "sigma",
]
