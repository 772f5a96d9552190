"""Executors: where a sweep's chunks are computed (this process, or the workers of a Dask cluster).

``run_sweep`` decides which chunks to compute (every chunk, or with ``--resume`` those whose
file is missing or has another config hash), hands them to an executor, and writes each chunk
file atomically as the executor yields its rows. The executor only computes: chunk files,
resume semantics, results.csv and the other tables are the same whichever one ran, byte for
byte.

* ``LocalExecutor`` (``--executor local``, the default): the chunks one after the other in this
  process, each batch sharded over the local JAX devices (one per CPU core, or every GPU).
* ``DaskExecutor`` (``--executor dask``): the chunks as tasks on Dask distributed, the client
  writing the files as they come back. Without ``--scheduler`` it starts a
  ``distributed.LocalCluster`` of ``--workers`` processes (default 2) with one JAX CPU device
  each (``HYPERJAX_CPU_DEVICES=1``: the processes, not the devices, share the cores). With
  ``--scheduler tcp://HOST:8786`` it connects to a running cluster, e.g. one started with
  dask-jobqueue on SLURM, and waits for workers to join.

A task carries the resolved config dict, the gain design and (combination, start, stop); a
worker rebuilds the plan from them once per process (cached by config hash and run) and checks
that the hash matches the client's, so a worker with another hyperjax version fails loudly
instead of writing different rows. Workers write nothing and need no shared file system; they
need the same hyperjax and JAX versions as the client. See docs/cluster.md for SLURM and GPUs.

Example:
    >>> with DaskExecutor(workers=2) as ex:                                  # doctest: +SKIP
    ...     run_sweep(load_config("configs/default.yaml"), "results/default", executor=ex)
"""

from __future__ import annotations

import functools
import logging
import os
import re
import signal
import uuid
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import pandas as pd

from hyperjax import __version__
from hyperjax.errors import ConfigError, HyperjaxError
from hyperjax.studies.config import resolved_dict, validate
from hyperjax.studies.plan import Plan, plan, run_chunk

EXECUTORS = ("local", "dask")
DEFAULT_WORKERS = 2
CONNECT_TIMEOUT_S = 10.0
# (combination, chunk, start, stop), as in Plan.chunks
Chunk = tuple[int, int, int, int]
ChunkRows = tuple[Chunk, pd.DataFrame]
Log = Callable[[str], None]
_DEVICE_FLAG = re.compile(r"--xla_force_host_platform_device_count=\S*")


class Executor:
    """Computes chunks of a plan; a context manager holding its resources (a cluster) open."""

    name = "executor"

    def map_chunks(self, p: Plan, chunks: Sequence[Chunk], log: Log) -> Iterator[ChunkRows]:
        """Compute the given chunks; yield ``(chunk, rows)`` as each one finishes, in any order.

        Args:
            p: the sweep's plan.
            chunks: the chunks to compute, entries of ``p.chunks``.
            log: where status lines go.
        Returns:
            iterator of (chunk, DataFrame of the chunk's table rows with metrics).
        """
        raise NotImplementedError

    def open(self) -> None:
        """Acquire resources ahead of the run (a no-op unless the executor needs a cluster)."""

    def close(self) -> None:
        """Release what ``open`` acquired."""

    def __enter__(self) -> Executor:
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class LocalExecutor(Executor):
    """The chunks one after the other in this process (batches sharded over local devices)."""

    name = "local"

    def map_chunks(self, p: Plan, chunks: Sequence[Chunk], log: Log) -> Iterator[ChunkRows]:
        for chunk in chunks:
            c, _, start, stop = chunk
            yield chunk, run_chunk(p, c, start, stop)


# ---------------------------------------------------------------- dask


@dataclass(frozen=True, eq=False)
class _SweepSpec:
    """What a worker needs to rebuild a plan; equal (and cached) by ``token`` alone."""

    token: str  # config hash + a per-run suffix (a design passed to run_sweep is not hashed)
    hash: str
    config: dict
    design: list  # the plan's Designs, one per level of the design axis

    def __hash__(self) -> int:
        return hash(self.token)

    def __eq__(self, other) -> bool:
        return isinstance(other, _SweepSpec) and other.token == self.token


def _hold(spec: _SweepSpec) -> _SweepSpec:
    """Identity task: the spec travels to the cluster once, chunks depend on it."""
    return spec


@functools.lru_cache(maxsize=2)
def _worker_plan(spec: _SweepSpec) -> Plan:
    """Rebuild the client's plan on a worker (once per worker process and run)."""
    p = plan(validate(spec.config, source="<sweep config from the Dask client>"), spec.design)
    if p.hash != spec.hash:
        raise HyperjaxError(
            f"this worker (hyperjax {__version__}) gives config hash {p.hash}, the client "
            f"{spec.hash}: install the same hyperjax version on the client and the workers"
        )
    return p


def _compute_chunk(spec: _SweepSpec, c: int, start: int, stop: int) -> pd.DataFrame:
    """Worker task: rows [start, stop) of combination c with their metrics."""
    return run_chunk(_worker_plan(spec), c, start, stop)


def _worker_info() -> dict:
    """What a worker runs on (run on every worker before the chunks are sent)."""
    import jax

    return {
        "hyperjax": __version__,
        "jax": jax.__version__,
        "x64": bool(jax.config.jax_enable_x64),
        "platform": jax.devices()[0].platform,
        "devices": jax.device_count(),
    }


def _ignore_interrupts() -> None:
    """Let only the client see Ctrl-C (run on LocalCluster workers, in their main thread).

    The terminal sends SIGINT to the whole process group; the client then cancels the rest and
    shuts the cluster down, so the workers need not print their own KeyboardInterrupt.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def worker_env() -> dict[str, str]:
    """Environment for LocalCluster workers: one JAX CPU device per worker process.

    The client's XLA_FLAGS (which hyperjax set to one device per core, and which spawned
    processes inherit) is passed on with the device count replaced by 1.
    """
    flags = _DEVICE_FLAG.sub("", os.environ.get("XLA_FLAGS", "")).split()
    flags.append("--xla_force_host_platform_device_count=1")
    return {"HYPERJAX_CPU_DEVICES": "1", "XLA_FLAGS": " ".join(flags)}


def local_cluster(workers: int = DEFAULT_WORKERS):
    """Start a ``distributed.LocalCluster`` of ``workers`` single-threaded processes.

    Each worker gets one JAX CPU device (``worker_env``); no dashboard (no port to collide).
    """
    from distributed import LocalCluster

    return LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        env=worker_env(),
        silence_logs=logging.ERROR,
    )


class DaskExecutor(Executor):
    """Chunks as tasks on a Dask cluster; results come back to this process, which writes them.

    Args:
        scheduler: address of a running scheduler (``tcp://host:8786``); None starts a
            LocalCluster.
        workers: worker processes of that LocalCluster (not allowed with ``scheduler``).
        connect_timeout: seconds to wait for the scheduler before giving up (ConfigError).

    Example:
        >>> with DaskExecutor("tcp://10.0.0.5:8786") as ex:                   # doctest: +SKIP
        ...     run_sweep(cfg, "results/paper", executor=ex)
    """

    name = "dask"

    def __init__(
        self,
        scheduler: str | None = None,
        workers: int | None = None,
        connect_timeout: float = CONNECT_TIMEOUT_S,
    ):
        if scheduler is not None and workers is not None:
            raise ConfigError(
                "--workers sizes the LocalCluster started without --scheduler; a running "
                "cluster brings its own workers"
            )
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers must be >= 1, got {workers}")
        if connect_timeout <= 0:
            raise ConfigError(f"--connect-timeout must be > 0 seconds, got {connect_timeout}")
        self.scheduler = scheduler
        self.workers = DEFAULT_WORKERS if workers is None else workers
        self.connect_timeout = connect_timeout
        self.client = None
        self._cluster = None

    def open(self) -> None:
        """Connect to the scheduler, or start the LocalCluster; idempotent."""
        if self.client is not None:
            return
        try:
            from distributed import Client
        except ImportError:
            raise ConfigError(
                "--executor dask needs Dask distributed: pip install 'hyperjax[dask]'"
            ) from None
        if self.scheduler is None:
            self._cluster = local_cluster(self.workers)
            try:
                self.client = Client(self._cluster, set_as_default=False)
                self.client.run(_ignore_interrupts)
            except BaseException:
                self.close()
                raise
            return
        from distributed.comm import resolve_address

        addr = self.scheduler
        try:  # syntax and host name first: a Client failing on them leaves noise at exit
            resolve_address(addr)
        except ValueError as exc:
            raise ConfigError(
                f"invalid Dask scheduler address {addr!r}: {exc} (expected tcp://HOST:PORT)"
            ) from None
        except OSError as exc:
            raise ConfigError(f"cannot resolve the Dask scheduler {addr!r}: {exc}") from None
        try:
            self.client = Client(addr, timeout=self.connect_timeout, set_as_default=False)
        except OSError as exc:  # refused, unreachable or timed out
            raise ConfigError(
                f"cannot reach the Dask scheduler at {addr!r} ({exc}); is it running? "
                "(--connect-timeout sets the wait)"
            ) from None

    def close(self) -> None:
        """Disconnect; shut the LocalCluster down if this executor started it."""
        client, cluster, self.client, self._cluster = self.client, self._cluster, None, None
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()

    def _check_workers(self, log: Log) -> None:
        """Log the workers; refuse ones whose numbers could differ from this process's."""
        import jax

        info = self.client.run(_worker_info)
        where = self.client.scheduler.address
        if not info:
            log(f"dask: no workers at {where} yet; chunks start as workers join")
            return
        mine = {"hyperjax": __version__, "jax": jax.__version__, "x64": jax.config.jax_enable_x64}
        for addr, theirs in info.items():
            diff = [f"{k} {theirs[k]} (here {v})" for k, v in mine.items() if theirs[k] != v]
            if diff:
                raise ConfigError(
                    f"dask worker {addr} differs from this process: {', '.join(diff)}"
                )
        kinds = sorted({(w["devices"], w["platform"]) for w in info.values()})
        devices = ", ".join(f"{n} {plat}" for n, plat in kinds)
        log(f"dask: {len(info)} workers at {where}, JAX devices per worker: {devices}")
        if any(n > 1 and plat == "cpu" for n, plat in kinds):
            log(
                "dask: workers with several CPU devices compete for cores; start them with "
                "HYPERJAX_CPU_DEVICES=1 (see docs/cluster.md)"
            )

    def map_chunks(self, p: Plan, chunks: Sequence[Chunk], log: Log) -> Iterator[ChunkRows]:
        from distributed import as_completed

        opened_here = self.client is None
        self.open()
        pending = {}
        try:
            if not chunks:
                return
            self._check_workers(log)
            token = f"{p.hash}-{uuid.uuid4().hex[:8]}"
            spec = _SweepSpec(token, p.hash, resolved_dict(p.config), p.design_objects)
            spec_ref = self.client.submit(_hold, spec, key=f"hyperjax-spec-{token}")
            for chunk in chunks:
                c, k, start, stop = chunk
                key = f"hyperjax-chunk-{token}-c{c:03d}-{k:05d}"
                pending[key] = (
                    chunk,
                    self.client.submit(_compute_chunk, spec_ref, c, start, stop, key=key),
                )
            futures = [f for _, f in pending.values()]
            for future in as_completed(futures, loop=self.client.loop):
                chunk, _ = pending.pop(future.key)
                rows = future.result()  # re-raises a worker's exception here
                future.release()
                yield chunk, rows
        finally:
            # interrupted or failed: drop the rest, the chunks written so far stay
            if pending and self.client is not None:
                self.client.cancel([f for _, f in pending.values()])
            if opened_here:
                self.close()


def make_executor(
    name: str = "local",
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    connect_timeout: float = CONNECT_TIMEOUT_S,
) -> Executor:
    """Return the executor named on the command line (``--executor``), options checked.

    Raises:
        ConfigError: an unknown name, or Dask options with the local executor.
    """
    if name == "local":
        if scheduler is not None or workers is not None:
            raise ConfigError("--scheduler and --workers need --executor dask")
        return LocalExecutor()
    if name == "dask":
        return DaskExecutor(scheduler, workers, connect_timeout)
    raise ConfigError(f"unknown executor {name!r}; choose from {', '.join(EXECUTORS)}")


__all__ = [
    "EXECUTORS",
    "DaskExecutor",
    "Executor",
    "LocalExecutor",
    "local_cluster",
    "make_executor",
    "worker_env",
]
