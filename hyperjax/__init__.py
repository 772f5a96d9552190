"""hyperjax: robustness studies of finite-time and hyperexponential ILF control in JAX.

Importing hyperjax switches JAX to float64 (``jax_enable_x64``), because implicit Lyapunov
functions span hundreds of decades. Set the environment variable ``HYPERJAX_X64=0`` before
the import to keep JAX's float32 default (simulations then run in float32).
"""

import os

import jax

if os.environ.get("HYPERJAX_X64", "1") != "0":
    jax.config.update("jax_enable_x64", True)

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
