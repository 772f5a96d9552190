"""hyperjax: robustness studies of finite-time and hyperexponential ILF control in JAX.

The public API is what this module exports (``hyperjax.simulate``, ``hyperjax.RolloutConfig``,
...); the layer packages below it are the implementation:

``core`` (plant, canonical form, ILF, V solvers, controller families) <- ``design`` (LMIs,
certificates, presets) <- ``engine`` (channels, axes, metrics, implementations, estimators,
rollout, the compiled entry point, batches) <- ``analysis`` (rates, gradients, margins, the
numpy reference) <- ``studies`` (configs, sweeps, reports, figures, tune, worst case, bench).

Importing hyperjax switches JAX to float64, because implicit Lyapunov functions span hundreds
of decades: before JAX is imported it sets ``JAX_ENABLE_X64=1`` for JAX to read (unless that
variable is set already), after it it sets ``jax_enable_x64``. Set ``HYPERJAX_X64=0`` before
the import to keep JAX's float32 default. Nothing else changes at import, and JAX itself is
imported only when a name that needs it is first used: the command line's process settings
(a SIGINT handler, one CPU device per core) are applied by ``hyperjax.cli.main`` and
``hyperjax.configure_process``, which a library user may call too.

Example:
    >>> import hyperjax
    >>> sorted(hyperjax.CONTROLLERS)[:2]
    ['finite_time', 'hyperexponential']
"""

from importlib import import_module

from hyperjax.runtime import request_x64

request_x64()

from hyperjax.errors import (  # noqa: E402
    CertificateError,
    ConfigError,
    HyperjaxError,
    InvalidParameterError,
    LMIInfeasibleError,
    LMISolverError,
    NotDifferentiableError,
)

__version__ = "0.1.0"

# public name -> the module that defines it (imported on first use: no JAX at import)
_EXPORTS = {
    # running rollouts
    "simulate": "hyperjax.engine.batch",
    "grid": "hyperjax.engine.batch",
    "metrics_frame": "hyperjax.engine.batch",
    "RolloutConfig": "hyperjax.engine.rollout",
    "Scenario": "hyperjax.engine.rollout",
    "make_scenario": "hyperjax.engine.rollout",
    "rollout": "hyperjax.engine.rollout",
    "program": "hyperjax.engine.simulator",
    "Metrics": "hyperjax.engine.metrics",
    "METRICS": "hyperjax.engine.metrics",
    "CHANNELS": "hyperjax.engine.channels",
    "AXES": "hyperjax.engine.axes",
    "IMPLEMENTATIONS": "hyperjax.engine.implementations",
    "ESTIMATORS": "hyperjax.engine.estimators",
    # plants, designs, laws, solvers
    "LinearPlant": "hyperjax.core.plant",
    "chain": "hyperjax.core.plant",
    "canonical_form": "hyperjax.core.canonical",
    "from_state_space": "hyperjax.core.canonical",
    "Family": "hyperjax.core.ilf",
    "Gains": "hyperjax.core.ilf",
    "make_gains": "hyperjax.core.ilf",
    "CONTROLLERS": "hyperjax.core.controllers",
    "feedback": "hyperjax.core.controllers",
    "SOLVERS": "hyperjax.core.solvers",
    "ExactSolver": "hyperjax.core.solvers",
    "PaperSolver": "hyperjax.core.solvers",
    "make_solver": "hyperjax.core.solvers",
    "exact_log_v": "hyperjax.core.solvers",
    "design_finite_time": "hyperjax.design.lmi",
    "design_hyperexponential": "hyperjax.design.lmi",
    "design_hyperexponential_fixed_time": "hyperjax.design.lmi",
    "certify": "hyperjax.design.certify",
    "PAPER_P": "hyperjax.design.presets",
    "PAPER_K": "hyperjax.design.presets",
    # analysis
    "value_and_grad": "hyperjax.analysis.gradients",
    "robustness_objective": "hyperjax.analysis.gradients",
    "fit_rate": "hyperjax.analysis.rates",
    "reference_rollout": "hyperjax.analysis.reference",
    # studies
    "load_config": "hyperjax.studies.config",
    "run_sweep": "hyperjax.studies.sweep",
    # process settings
    "configure_process": "hyperjax.runtime",
}


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'hyperjax' has no attribute {name!r}")
    value = getattr(import_module(module), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__():
    return sorted(set(globals()) | set(_EXPORTS))


__all__ = [
    "CertificateError",
    "ConfigError",
    "HyperjaxError",
    "InvalidParameterError",
    "LMIInfeasibleError",
    "LMISolverError",
    "NotDifferentiableError",
    "__version__",
    *_EXPORTS,
]
