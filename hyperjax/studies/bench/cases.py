"""The benchmark's cases: the CSV columns, the standard sizes, the rollout cases and their
scenarios."""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from hyperjax.core.canonical import block_chain, canonical_form
from hyperjax.core.ilf import Gains, make_gains
from hyperjax.core.plant import LinearPlant
from hyperjax.core.solvers import ExactSolver, PaperSolver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.rollout import RolloutConfig, Scenario, make_scenario

COLUMNS = (
    "section",
    "case",
    "batch",
    "steps",
    "dtype",
    "trace_s",  # the programs section: tracing and lowering apart from compile_s
    "lower_s",
    "compile_s",
    "hlo_ops",
    "run_s_median",
    "traj_steps_per_s",
    "ns_per_step_core",
    "floor_ns",
    "speedup_vs_honest_jax",
    "speedup_vs_naive_jax",
    "speedup_vs_numpy",
    "peak_rss_mb",
    "device",
    "jax_version",
    "repeats",
    "date",
    "machine",
    "notes",
)

N = 3
DT = 1e-3
STEPS = 2000
BATCH = 4096
SWEEP = (1, 64, 1024, 4096, 16384)
MU = 0.5  # Example 1
NAIVE_ITERATIONS = 60
QUICK_STEPS = 50
QUICK_BATCH = 16
QUICK_SWEEP = (1, 16)
_RESULT_TAG = "HYPERJAX_BENCH_RESULT "
DEFAULT_OUT = "results/bench.csv"  # the full run's CSV (committed); --quick writes none by default


@dataclass(frozen=True)
class Case:
    """A standard benchmark case: static controller / solver plus its dynamic settings."""

    name: str
    controller: str
    solver: str  # 'exact' or 'paper'
    description: str
    sample_steps: int = 1
    noise_power: float = 0.0
    noise_hold_steps: int = 1
    delay_steps: int = 0
    n: int = N
    dtype: str = "float64"
    # m > 1 inputs: the plant is m chains of these lengths (sum = n), controlled through its
    # canonical form like any general plant (None: the chain of n, the standard path)
    blocks: tuple[int, ...] | None = None

    def __post_init__(self):
        # a worker rebuilds its Case from JSON, where the tuple arrives as a list
        if self.blocks is not None:
            object.__setattr__(self, "blocks", tuple(int(b) for b in self.blocks))

    def config(self, steps: int) -> RolloutConfig:
        general = {}
        if self.blocks is not None:
            A, B = block_chain(self.blocks)
            general = {"plant": LinearPlant.of(A, B), "canonical": canonical_form(A, B)}
        return RolloutConfig(
            n=self.n,
            controller=self.controller,
            solver=PaperSolver() if self.solver == "paper" else ExactSolver(),
            dt=DT,
            steps=steps,
            integrator="euler",
            sampling="lyapunov",
            max_delay_steps=self.delay_steps,
            noise=self.noise_power > 0,
            tail_steps=min(100, steps),
            **general,
        )


CASES = {
    c.name: c
    for c in (
        Case("he_exact", "hyperexponential", "exact", "HE control, exact V (standard case)"),
        Case("he_paper", "hyperexponential", "paper", "HE control, Remark 1's solver"),
        Case(
            "ft_sampled",
            "finite_time",
            "exact",
            "FT control, exact V sampled every 0.01 s",
            sample_steps=10,
        ),
        Case(
            "he_noise_delay",
            "hyperexponential",
            "exact",
            "HE, noise power 1e-5 (t_c = 0.01 s), delay 0.05 s",
            noise_power=1e-5,
            noise_hold_steps=10,
            delay_steps=50,
        ),
    )
}
CASE_CHOICES = (*CASES, "batch_sweep")


DTYPES = ("float64", "float32")


def chain_design(n: int, blocks: tuple[int, ...] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Return (P, K) for the chain of order n: the paper's for n = 3, else an HE LMI design.

    Other orders use LMIHypC (Theorem 5) at rate gamma = 0.05, which is feasible for n = 2..8;
    ``blocks`` (several chains, one input each) gives the LMI design of that block form.
    """
    if n == N and blocks is None:
        return PAPER_P, PAPER_K
    from hyperjax.design.lmi import design_hyperexponential

    # a modest rate keeps |K| moderate up to n = 8 (|K| ~ 80 there, ~ 2 at n = 2)
    d = design_hyperexponential(n, MU, 0.05, blocks=blocks)
    return d.P, d.K


def _gains(n: int = N, blocks: tuple[int, ...] | None = None) -> Gains:
    P, K = chain_design(n, blocks)
    return make_gains(P, K, MU, 0.5)


def initial_states(batch: int, n: int = N) -> np.ndarray:
    """[batch, n] initial states, N(0, 0.5^2) per component (inside and outside x'Px < 1)."""
    return 0.5 * np.random.default_rng(0).standard_normal((batch, n))


def _cast(tree, dtype: str):
    """Cast every floating leaf of a pytree to ``dtype`` (as a float32 study does)."""
    return jax.tree_util.tree_map(
        lambda a: a.astype(dtype) if jnp.issubdtype(a.dtype, jnp.floating) else a, tree
    )


def scenarios(case: Case, batch: int) -> Scenario:
    """Batched Scenario of ``case`` in its dtype: distinct x0 and noise seed per trajectory."""
    n = case.n
    one = make_scenario(
        np.zeros(n),
        _gains(n, case.blocks),
        noise_power=case.noise_power,
        noise_hold_steps=case.noise_hold_steps,
        delay_steps=case.delay_steps,
        sample_steps=case.sample_steps,
        v_min=1e-12,
    )
    batched = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch, *a.shape)), one)
    batched = batched._replace(
        x0=jnp.asarray(initial_states(batch, n), dtype=jnp.float64),
        seed=jnp.arange(batch, dtype=jnp.int32),
    )
    return batched if case.dtype == "float64" else _cast(batched, case.dtype)
