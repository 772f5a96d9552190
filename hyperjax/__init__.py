"""hyperjax: robustness studies of finite-time and hyperexponential ILF control in JAX.

Importing hyperjax switches JAX to float64 (``jax_enable_x64``), because implicit Lyapunov
functions span hundreds of decades; set ``HYPERJAX_X64=0`` before the import to keep JAX's
float32 default. Nothing else changes at import: the command line's process settings (one CPU
device per core) are applied by ``hyperjax.runtime.configure_process``, which a library user
may call too before JAX's first computation.
"""

from hyperjax.runtime import enable_x64

enable_x64()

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

__all__ = [
    "CertificateError",
    "ConfigError",
    "HyperjaxError",
    "InvalidParameterError",
    "LMIInfeasibleError",
    "LMISolverError",
    "NotDifferentiableError",
    "__version__",
]
