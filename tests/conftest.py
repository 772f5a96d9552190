"""Shared fixtures: float64, strict rank promotion, the paper's design.

The suite compiles the same small programs in many tests, in both xdist workers and in the
subprocesses of the CLI tests: one XLA compilation cache for the whole session (a fresh
temporary folder, inherited by workers and subprocesses through the environment) compiles each
of them once. The cache returns the executable XLA built, so results are unchanged.

Most of the suite's time is XLA compiling rollout programs that then run for a fraction of a
second. The suite compiles with XLA's CPU loop emitters instead of its newer fusion emitters
(``--xla_cpu_use_fusion_emitters=false``, set here before JAX is imported, inherited by
workers and subprocesses): on 2 cores on 2026-12-25 the whole suite took 596 s instead of
918-985 s (XLA compile 1116 s of the 1785 s the tests took with the default emitters), and a
standard-case program compiled in 1.1-1.3 s instead of 1.6-2.1 s. The two emitters round
differently in some programs (those with a noise channel), and a chattering loop carries such
a difference along like any rounding: ``test_runtime.py::
test_the_suites_emitters_agree_with_the_default_ones`` bounds it, on programs of every family,
V solver and implementation, by the default program's own response to a one-ulp move of x0.
The command line and the library keep XLA's defaults.
"""

import os
import tempfile

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="hyperjax-tests-xla-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
SUITE_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"
if SUITE_XLA_FLAG.split("=")[0] not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {SUITE_XLA_FLAG}".strip()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import hyperjax.runtime  # noqa: E402

hyperjax.runtime.configure_process()  # as the command line does: float64, a device per core
from hyperjax.core.ilf import make_gains  # noqa: E402
from hyperjax.design.presets import PAPER_K, PAPER_P  # noqa: E402

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")


@pytest.fixture
def paper_gains():
    """Gains of Example 1 / 2 for a chosen mu (default 0.5)."""

    def make(mu=0.5, nu=0.5):
        return make_gains(PAPER_P, PAPER_K, mu, nu)

    return make


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def pytest_sessionfinish(session, exitstatus):
    """Remove the session's compilation cache (the controller made it; workers leave it)."""
    import shutil

    if hasattr(session.config, "workerinput"):
        return
    folder = os.environ.get("JAX_COMPILATION_CACHE_DIR", "")
    if os.path.basename(folder).startswith("hyperjax-tests-xla-"):
        shutil.rmtree(folder, ignore_errors=True)
