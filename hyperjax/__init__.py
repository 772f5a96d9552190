"""hyperjax: robustness studies of finite-time and hyperexponential ILF control in JAX.

Importing hyperjax switches JAX to float64, because implicit Lyapunov functions span hundreds
of decades: before JAX is imported it sets ``JAX_ENABLE_X64=1`` for JAX to read (unless that
variable is set already), after it it sets ``jax_enable_x64``. Set ``HYPERJAX_X64=0`` before
the import to keep JAX's float32 default. Nothing else changes at import, and JAX itself is
imported only when it is used: the command line's process settings (a SIGINT handler, one
CPU device per core) are applied by ``hyperjax.cli.main`` and
``hyperjax.runtime.configure_process``, which a library user may call too.
"""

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
