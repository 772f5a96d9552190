"""Shared fixtures: float64, strict rank promotion, the paper's design."""

import jax
import numpy as np
import pytest

import hyperjax.runtime

hyperjax.runtime.configure_process()  # as the command line does: float64, a device per core
from hyperjax.ilf import make_gains  # noqa: E402
from hyperjax.presets import PAPER_K, PAPER_P  # noqa: E402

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
