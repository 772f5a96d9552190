"""Tests of hyperjax.studies.executors: the Dask executor writes the local executor's files, byte
for byte.

One 2-worker LocalCluster serves the module (plus the one ``--workers 2`` starts in the CLI
test); the sweep is tiny (0.1 s horizon, 2 programs, 16 trajectories and 3 chunks each, the
last one padded) so that compilation, not simulation, is most of the time.
"""

import contextlib
import shutil
import time
from pathlib import Path

import pytest
from sweep_fixtures import CSVS

from hyperjax import cli
from hyperjax.errors import ConfigError, HyperjaxError
from hyperjax.studies.config import load_config, resolved_dict
from hyperjax.studies.executors import (
    DaskExecutor,
    Executor,
    LocalExecutor,
    _SweepSpec,
    _worker_plan,
    make_executor,
    worker_env,
)
from hyperjax.studies.sweep import plan, run_sweep

pytest.importorskip("distributed")

TINY = """\
name: tiny_dask
design: {preset: paper, mu: 0.2}
controllers: [linear, hyperexponential]
solvers: [{kind: exact}]
simulation: {dt: 0.001, horizon: 0.1}
grid:
  x0: [[0.5, 0, 0], [1.0, 0, 0]]
  seeds: 2
  noise_power: [0, 1.0e-5]
  delay: [0, 0.01]
metrics: {tail_window: 0.05}
outputs: {chunk_size: 6, traces: 1, trace_points: 20}
"""


def quiet(_msg):
    pass


def files(out) -> dict[str, bytes]:
    """Every CSV a sweep leaves, chunk files included."""
    out = Path(out)
    paths = [out / name for name in CSVS] + sorted((out / "chunks").glob("*.csv"))
    return {str(p.relative_to(out)): p.read_bytes() for p in paths}


@pytest.fixture(scope="module")
def config_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "tiny_dask.yaml"
    path.write_text(TINY)
    return path


@pytest.fixture(scope="module")
def local_out(config_path, tmp_path_factory):
    """The reference: the same sweep with the local executor."""
    out = tmp_path_factory.mktemp("local")
    result = run_sweep(load_config(config_path), out, progress=False, log=quiet)
    assert result.computed_chunks == 6
    return out


@pytest.fixture(scope="module")
def scheduler():
    """Address of a 2-worker LocalCluster set up as the executor sets up its own."""
    from hyperjax.studies.executors import local_cluster

    with local_cluster(2) as cluster:
        yield cluster.scheduler_address


def test_cli_dask_local_cluster_matches_local(config_path, local_out, tmp_path, capsys):
    out = tmp_path / "dask"
    args = ["sweep", str(config_path), "--executor", "dask", "--workers", "2"]
    assert cli.main([*args, "--out", str(out), "--no-report"]) == 0
    err = capsys.readouterr().err
    assert "dask: 2 workers at tcp://" in err and "JAX devices per worker: 1 cpu" in err
    assert "chunk 6/6 done" in err
    assert files(out) == files(local_out)


def test_resume_recomputes_only_the_deleted_chunk(config_path, local_out, scheduler, tmp_path):
    out = tmp_path / "resumed"
    shutil.copytree(local_out, out)
    (out / "chunks" / "c001-00001.csv").unlink()
    others = {p.name: p.stat().st_mtime_ns for p in (out / "chunks").glob("c*.csv")}
    result = run_sweep(
        load_config(config_path),
        out,
        resume=True,
        progress=False,
        log=quiet,
        executor=DaskExecutor(scheduler),
    )
    assert (result.computed_chunks, result.reused_chunks) == (1, 5)
    assert {p: (out / "chunks" / p).stat().st_mtime_ns for p in others} == others
    assert files(out) == files(local_out)


class _InterruptAfter(Executor):
    """Wraps an executor; Ctrl-C after ``n`` chunks have come back."""

    def __init__(self, inner: Executor, n: int):
        self.inner, self.n = inner, n

    def map_chunks(self, p, chunks, log):
        with contextlib.closing(self.inner.map_chunks(p, chunks, log)) as it:
            for i, item in enumerate(it):
                if i == self.n:
                    raise KeyboardInterrupt
                yield item


def test_interrupted_dask_run_keeps_finished_chunks(config_path, local_out, scheduler, tmp_path):
    cfg, out = load_config(config_path), tmp_path / "cut"
    with DaskExecutor(scheduler) as ex:
        with pytest.raises(KeyboardInterrupt):
            run_sweep(cfg, out, progress=False, log=quiet, executor=_InterruptAfter(ex, 2))
        kept = sorted((out / "chunks").glob("c*.csv"))
        assert len(kept) == 2 and not (out / "results.csv").exists()
        assert not list((out / "chunks").glob(".*tmp"))
        reference = files(local_out)
        assert all(p.read_bytes() == reference[f"chunks/{p.name}"] for p in kept)
        again = run_sweep(cfg, out, resume=True, progress=False, log=quiet, executor=ex)
        assert (again.computed_chunks, again.reused_chunks) == (4, 2)
        assert not ex.client.futures  # nothing left running or held on the cluster
    assert files(out) == reference


@pytest.mark.parametrize(
    "address, message",
    [
        ("tcp://127.0.0.1:1", "cannot reach the Dask scheduler at 'tcp://127.0.0.1:1'"),
        ("nonsense", "invalid Dask scheduler address 'nonsense'"),
    ],
)
def test_bad_scheduler_exits_2_quickly(config_path, tmp_path, capsys, address, message):
    out = tmp_path / "never"
    t0 = time.perf_counter()
    args = ["sweep", str(config_path), "--executor", "dask", "--scheduler", address]
    assert cli.main([*args, "--connect-timeout", "0.5", "--out", str(out)]) == 2
    assert time.perf_counter() - t0 < 10
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not out.exists()  # nothing was touched


@pytest.mark.parametrize(
    "options, message",
    [
        (["--scheduler", "tcp://h:1"], "need --executor dask"),
        (["--executor", "dask", "--workers", "0"], "--workers: must be >= 1"),
        (["--executor", "dask", "--workers", "2", "--scheduler", "tcp://h:1"], "brings its own"),
    ],
)
def test_inconsistent_executor_options_exit_2(config_path, tmp_path, capsys, options, message):
    assert cli.main(["sweep", str(config_path), *options, "--out", str(tmp_path / "o")]) == 2
    assert message in capsys.readouterr().err


def test_make_executor_and_worker_env(monkeypatch):
    assert isinstance(make_executor("local"), LocalExecutor)
    assert isinstance(make_executor("dask", workers=3), DaskExecutor)
    with pytest.raises(ConfigError, match="unknown executor"):
        make_executor("ray")
    monkeypatch.setenv("XLA_FLAGS", "--xla_cpu_foo=1 --xla_force_host_platform_device_count=2")
    env = worker_env()
    assert env["HYPERJAX_CPU_DEVICES"] == "1"
    assert env["XLA_FLAGS"].split() == [
        "--xla_cpu_foo=1",
        "--xla_force_host_platform_device_count=1",
    ]


def test_worker_plan_is_cached_and_checks_the_hash(config_path):
    p = plan(load_config(config_path))
    spec = _SweepSpec("run-a", p.hash, resolved_dict(p.config), p.design_objects)
    rebuilt = _worker_plan(spec)
    assert rebuilt.hash == p.hash and rebuilt.chunks == p.chunks
    assert _worker_plan(_SweepSpec("run-a", p.hash, {}, None)) is rebuilt  # cached by token
    with pytest.raises(HyperjaxError, match="same hyperjax version"):
        _worker_plan(_SweepSpec("run-b", "0" * 16, resolved_dict(p.config), p.design_objects))
