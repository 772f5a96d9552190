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

It also turns on JAX's persistent compilation cache, so that a second run of a study loads
its programs instead of compiling them again: in ``HYPERJAX_CACHE_DIR`` (``off`` disables it),
else in ``JAX_COMPILATION_CACHE_DIR`` if set, else in ``$XDG_CACHE_HOME/hyperjax/xla``
(``~/.cache/hyperjax/xla``). JAX keys each entry by the program's HLO, the compile options,
the XLA flags (the device count included) and the JAX / jaxlib versions, so a changed program
never reuses a stale executable.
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


# programs that compile faster than this are not worth a disk entry (JAX's default is 1 s;
# a rollout program takes 1-3 s, a metrics-only reduction well under one)
CACHE_MIN_COMPILE_SECONDS = 0.5


def compilation_cache_dir() -> str | None:
    """The persistent compilation cache folder configure_process uses (None: no cache)."""
    chosen = os.environ.get("HYPERJAX_CACHE_DIR")
    if chosen is not None:
        return None if chosen.strip().lower() in ("", "0", "off", "none") else chosen
    if os.environ.get("JAX_COMPILATION_CACHE_DIR"):
        return os.environ["JAX_COMPILATION_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "hyperjax", "xla")


def enable_compilation_cache() -> str | None:
    """Point JAX's persistent compilation cache at ``compilation_cache_dir()``; return it.

    A folder that cannot be created (read-only home) leaves the cache off: compiling again is
    slower, never wrong.
    """
    import jax

    folder = compilation_cache_dir()
    if folder is None:
        return None
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", CACHE_MIN_COMPILE_SECONDS)
    return folder


def configure_process(cpu_devices: int | None = None, *, compilation_cache: bool = True) -> None:
    """Apply the process settings of the command line: float64, one CPU device per core, and
    the persistent compilation cache.

    Only effective before JAX's first computation (XLA reads its flags once).

    Args:
        cpu_devices: host devices to ask for (default: HYPERJAX_CPU_DEVICES or the cores).
        compilation_cache: turn on the persistent compilation cache (see the module).
    """
    if _DEVICE_FLAG not in os.environ.get("XLA_FLAGS", ""):
        count = cpu_device_count() if cpu_devices is None else int(cpu_devices)
        os.environ["XLA_FLAGS"] = (
            os.environ.get("XLA_FLAGS", "") + f" --{_DEVICE_FLAG}={count}"
        ).strip()
    enable_x64()
    if compilation_cache:
        enable_compilation_cache()


__all__ = [
    "compilation_cache_dir",
    "configure_process",
    "cpu_device_count",
    "enable_compilation_cache",
    "enable_x64",
    "request_x64",
    "x64_requested",
]
