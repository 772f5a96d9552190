"""Shared fixtures: float64, strict rank promotion, the paper's design.

The suite compiles the same small programs in many tests, in both xdist workers and in the
subprocesses of the CLI tests: one XLA compilation cache for the whole session (a fresh
temporary folder, inherited by workers and subprocesses through the environment) compiles each
of them once. The cache returns the executable XLA built, so results are unchanged.
"""

import os
import tempfile

if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    os.environ["JAX_COMPILATION_CACHE_DIR"] = tempfile.mkdtemp(prefix="hyperjax-tests-xla-")
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")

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
