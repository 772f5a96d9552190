"""Process-wide settings, applied in one visible place: float64 and one CPU device per core.

``import hyperjax`` switches JAX to float64 (``request_x64``), because implicit Lyapunov
functions span hundreds of decades (ln V reaches -3e5 under HE control) and float32 is an
explicit choice (``simulation.precision: float32``, or ``HYPERJAX_X64=0`` before the import).
Nothing else is changed at import. ``configure_process`` is what the command line calls first;
a library user who wants every CPU core calls it before JAX's first computation:

    >>> import hyperjax.runtime
    >>> hyperjax.runtime.configure_process()        # doctest: +SKIP

XLA runs one CPU computation on one core, so ``configure_process`` asks XLA for one host
device per core (``HYPERJAX_CPU_DEVICES`` overrides the count; an explicit
``--xla_force_host_platform_device_count`` in ``XLA_FLAGS`` is respected), and
``hyperjax.engine.batch.simulate`` shards every chunk over ``jax.devices()``.
"""

from __future__ import annotations

import os
import sys

_DEVICE_FLAG = "xla_force_host_platform_device_count"


def x64_requested() -> bool:
    """Whether float64 is wanted (HYPERJAX_X64 unset or not '0')."""
    return os.environ.get("HYPERJAX_X64", "1") != "0"


def request_x64() -> None:
    """Ask for float64 unless HYPERJAX_X64=0, without importing JAX (``import hyperjax``).

    Before JAX is imported, ``JAX_ENABLE_X64=1`` is set for JAX to read at its import (an
    explicit setting of that variable is kept); once JAX is imported, its config is updated.
    """
    if not x64_requested():
        return
    if "jax" in sys.modules:
        sys.modules["jax"].config.update("jax_enable_x64", True)
    else:
        os.environ.setdefault("JAX_ENABLE_X64", "1")


def enable_x64() -> None:
    """Switch JAX to float64 now unless HYPERJAX_X64=0 (imports JAX)."""
    import jax

    if x64_requested():
        jax.config.update("jax_enable_x64", True)


def cpu_device_count() -> int:
    """The number of CPU host devices configure_process asks for."""
    return int(os.environ.get("HYPERJAX_CPU_DEVICES", str(os.cpu_count() or 1)))


def configure_process(cpu_devices: int | None = None) -> None:
    """Apply the process settings of the command line: float64, one CPU device per core.

    Only effective before JAX's first computation (XLA reads its flags once).

    Args:
        cpu_devices: host devices to ask for (default: HYPERJAX_CPU_DEVICES or the cores).
    """
    if _DEVICE_FLAG not in os.environ.get("XLA_FLAGS", ""):
        count = cpu_device_count() if cpu_devices is None else int(cpu_devices)
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --{_DEVICE_FLAG}={count}"
        ).strip()
    enable_x64()


__all__ = ["configure_process", "cpu_device_count", "enable_x64", "request_x64", "x64_requested"]
