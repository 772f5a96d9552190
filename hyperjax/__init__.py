"""hyperjax: robustness studies of finite-time and hyperexponential ILF control in JAX.

Importing hyperjax switches JAX to float64 (``jax_enable_x64``), because implicit Lyapunov
functions span hundreds of decades. Set the environment variable ``HYPERJAX_X64=0`` before
the import to keep JAX's float32 default (simulations then run in float32).

It also asks XLA for one CPU host device per core (``HYPERJAX_CPU_DEVICES`` overrides the
count), so that hyperjax.batch.simulate can shard a batch over every core.
"""

import os

# XLA runs one CPU computation on one core: ask for one host device per core, so that batches
# sharded over jax.devices() use them all. Only effective before JAX's first computation;
# HYPERJAX_CPU_DEVICES=1 keeps a single device, and an explicit XLA_FLAGS setting is respected.
if "xla_force_host_platform_device_count" not in os.environ.get("XLA_FLAGS", ""):
    _devices = os.environ.get("HYPERJAX_CPU_DEVICES", str(os.cpu_count() or 1))
    os.environ["XLA_FLAGS"] = (
        os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={int(_devices)}"
    ).strip()

import jax  # noqa: E402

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
