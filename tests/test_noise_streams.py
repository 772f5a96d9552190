"""Statistical checks of every property the band-limited noise model claims.

The model (``hyperjax.engine.channels``): the measurement noise is, per component, N(0, p / t_c)
with
t_c = noise_hold_steps * dt, held for exactly noise_hold_steps steps and drawn from
``fold_in(PRNGKey(seed), k // hold)``; the input and state disturbances have band-limited
noises of their own, from keys salted away from the measurement noise's.

Everything is checked from the outside with numpy / scipy.stats, on fixed seeds (so each test
is deterministic). Each test function is one hypothesis test at the family-wise significance
level ALPHA = 1e-3: where a function makes several comparisons (many seed pairs, lags, or the
three statistics), the per-comparison level is Bonferroni's ALPHA / (number of comparisons),
so the chance that a correct implementation fails any one test function is at most 1e-3.

The streams are observed in a rollout: the measurement noise in ``Trace.noise``; the
disturbances, which the trace does not record, are read back from the state. The plant is the
chain with K = 0 (so u = 0 exactly whatever the measurement), integrated by euler:
x3' = u + d gives d_k = (x3_{k+1} - x3_k) / dt, and with the state disturbance's direction
e_1, x1' = x2 + w gives w_k = (x1_{k+1} - x1_k) / dt - x2_k (to ~1e-13, rounding only).

One RolloutConfig, one batch size: every run here (the two stream groups and the two chunks
of a sweep) shares a single compiled program.
"""

from dataclasses import replace

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

import hyperjax.studies.plan as hplan
from hyperjax.core.ilf import make_gains
from hyperjax.design.presets import PAPER_P
from hyperjax.engine.batch import simulate
from hyperjax.engine.rollout import make_scenario
from hyperjax.studies.config import validate
from hyperjax.studies.plan import plan, run_chunk

ALPHA = 1e-3  # family-wise significance level of every test function in this file
DT = 1e-3
STEPS = 3000
N = 3
SEEDS = 20  # trajectories per batch (= the sweep's chunk size: one compiled program)
LAGS = (-1, 0, 1)  # block lags at which two streams are compared (shifted copies show at +-1)

# a sweep whose grid is 2 * SEEDS seeds of one noisy point, cut into two chunks of SEEDS rows;
# its combination's RolloutConfig (with trace_every=1) is the one config of this file
SWEEP = {
    "name": "noise_streams",
    "design": {"preset": "paper", "mu": 0.2},
    "controllers": ["linear"],
    "simulation": {"dt": DT, "horizon": STEPS * DT},
    "grid": {
        "seeds": 2 * SEEDS,
        "state_disturbance_direction": [[1.0, 0.0, 0.0]],
        "noise_power": [2e-3],
        "noise_sample_time": [DT],
        "input_disturbance_noise_power": [3e-3],
        "input_disturbance_noise_sample_time": [3 * DT],
        "state_disturbance_noise_power": [1.2e-2],
        "state_disturbance_noise_sample_time": [6 * DT],
    },
    "metrics": {"tail_window": 0.1},
    "outputs": {"chunk_size": SEEDS, "traces": 0},
}

# two groups of SEEDS seeds: (power, hold steps) of the measurement noise, the input
# disturbance's noise and the state disturbance's noise; each channel is seen with hold 1 and
# with a hold > 1, at different variances p / (hold dt)
GROUPS = {
    "A": {
        "seeds": list(range(SEEDS)),
        "measurement": (2e-3, 1),  # variance 2
        "input_disturbance": (3e-3, 3),  # variance 1
        "state_disturbance": (1.2e-2, 6),  # variance 2
    },
    "B": {
        "seeds": list(range(1000, 1000 + SEEDS)),
        "measurement": (2e-3, 4),  # variance 0.5
        "input_disturbance": (5e-4, 1),  # variance 0.5
        "state_disturbance": (1e-3, 1),  # variance 1
    },
}
STREAMS = ("measurement", "input_disturbance", "state_disturbance")
CASES = [(g, s) for g in GROUPS for s in STREAMS]


@pytest.fixture(scope="module")
def sweep_plan():
    return plan(validate(SWEEP, source="noise_streams"))


@pytest.fixture(scope="module")
def config(sweep_plan):
    cfg = replace(sweep_plan.combos[0].rollout, trace_every=1)
    assert cfg.controller == "linear" and cfg.integrator == "euler" and cfg.noise
    assert set(cfg.channels) == {"input_disturbance", "state_disturbance"}
    return cfg


def recovered_streams(tr, x0):
    """Per trajectory: measurement noise [b, steps, n], d [b, steps], w [b, steps]."""
    x = np.asarray(tr.x)
    prev = np.concatenate([np.broadcast_to(x0, (x.shape[0], 1, N)), x[:, :-1]], axis=1)
    d = (x[..., 2] - prev[..., 2]) / DT
    w = (x[..., 0] - prev[..., 0]) / DT - prev[..., 1]
    return {"measurement": np.asarray(tr.noise), "input_disturbance": d, "state_disturbance": w}


@pytest.fixture(scope="module")
def groups(config):
    """{group: {stream: [SEEDS, steps(, n)]}} from one rollout batch per group."""
    zero_k = make_gains(PAPER_P, np.zeros(N), 0.2)
    x0 = np.zeros(N)
    out = {}
    for name, g in GROUPS.items():
        (pm, hm), (pi, hi), (ps, hs) = (g[s] for s in STREAMS)
        scenarios = [
            make_scenario(
                x0,
                zero_k,
                seed=seed,
                noise_power=pm,
                noise_hold_steps=hm,
                input_disturbance_noise_power=pi,
                input_disturbance_noise_hold_steps=hi,
                state_disturbance_noise_power=ps,
                state_disturbance_noise_hold_steps=hs,
                state_disturbance_direction=np.eye(N)[0],
            )
            for seed in g["seeds"]
        ]
        batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scenarios)
        metrics, tr = simulate(config, batch)
        assert not np.any(metrics.diverged)
        np.testing.assert_array_equal(tr.u_applied, 0.0)  # K = 0: the plant sees d and w only
        out[name] = recovered_streams(tr, x0)
    return out


def blocks(stream, hold):
    """One value per hold block (its first step): [b, blocks(, n)] from [b, steps(, n)]."""
    return stream[:, ::hold]


def std_of(power, hold):
    return np.sqrt(power / (hold * DT))


# ------------------------------------------------------------------ correlation helpers


def lagged(a, b, lag):
    """Align two block sequences [blocks, ...] at a block lag: a[j + lag] against b[j]."""
    if lag >= 0:
        return a[lag:], b[: len(b) - lag]
    return a[: len(a) + lag], b[-lag:]


def correlation_p(a, b):
    """Two-sided p-value of Pearson's r between two flattened sequences (NaN -> p = 0)."""
    a, b = np.ravel(a), np.ravel(b)
    if np.std(a) == 0 or np.std(b) == 0:
        return 0.0, 1.0  # a constant stream is perfectly dependent on anything
    r, p = scipy.stats.pearsonr(a, b)
    return (0.0 if np.isnan(p) else p), r


def assert_independent(pairs, what):
    """pairs: list of (label, a, b); every Pearson test passes at ALPHA / len(pairs)."""
    level = ALPHA / len(pairs)
    worst = min(((*correlation_p(a, b), label) for label, a, b in pairs), key=lambda t: t[0])
    p, r, label = worst
    assert p > level, f"{what}: {label} correlated (r = {r:.4f}, p = {p:.3g} <= {level:.3g})"


# ------------------------------------------------------------------ distribution


@pytest.mark.parametrize(("group", "stream"), CASES)
def test_block_values_are_standard_normal_after_scaling(groups, group, stream):
    """Block values / sqrt(p / t_c) are iid N(0, 1): a z-test of the mean, a two-sided
    chi-square test of sum z^2 (the variance p / t_c), and a KS test against N(0, 1), each at
    ALPHA / 3 (so the test function is at ALPHA)."""
    power, hold = GROUPS[group][stream]
    z = blocks(groups[group][stream], hold).ravel() / std_of(power, hold)
    m = z.size
    level = ALPHA / 3
    assert m >= 10_000  # enough samples: a variance off by 5% shows at this level
    mean_z = z.mean() * np.sqrt(m)
    assert abs(mean_z) < scipy.stats.norm.isf(level / 2), f"mean: z = {mean_z:.3f}"
    s = float(np.sum(z * z))
    cdf = scipy.stats.chi2.cdf(s, m)
    assert level / 2 < cdf < 1 - level / 2, f"variance: ratio {s / m:.4f} (chi2 cdf {cdf:.3g})"
    ks = scipy.stats.kstest(z, "norm")
    assert ks.pvalue > level, f"KS: D = {ks.statistic:.4f}, p = {ks.pvalue:.3g}"


def test_measurement_noise_is_the_documented_draw(groups):
    """Bit for bit (1e-14), the measurement noise is sqrt(p / (hold dt)) times
    normal(fold_in(PRNGKey(seed), k // hold), (n,)) (the documented stream rule)."""
    for name, g in GROUPS.items():
        power, hold = g["measurement"]
        ks = jnp.arange(STEPS) // hold
        for i, seed in enumerate(g["seeds"][:4]):
            key = jax.random.PRNGKey(seed)
            draws = jax.vmap(lambda b, key=key: jax.random.normal(jax.random.fold_in(key, b), (N,)))
            expected = std_of(power, hold) * np.asarray(draws(ks))
            np.testing.assert_allclose(
                groups[name]["measurement"][i], expected, rtol=1e-14, atol=0, err_msg=name
            )


# ------------------------------------------------------------------ hold


@pytest.mark.parametrize(("group", "stream"), CASES)
def test_hold_is_exactly_noise_hold_steps(groups, group, stream):
    """Constant within every block of exactly `hold` steps, starting at k = 0, and changed at
    every block boundary (in every component). Deterministic; the disturbances are read back
    from the state, so to 1e-9 of their standard deviation (rounding is ~1e-13)."""
    power, hold = GROUPS[group][stream]
    s = groups[group][stream]
    tol = 0.0 if stream == "measurement" else 1e-9 * std_of(power, hold)
    k = np.arange(STEPS)
    start = s[:, (k // hold) * hold]  # the value at each step's block start
    within = np.max(np.abs(s - start))
    assert within <= tol, f"not held over its block: max deviation {within:.3g}"
    boundary = k[(k % hold == 0) & (k > 0)]
    jump = np.abs(s[:, boundary] - s[:, boundary - 1])
    assert jump.size > 0 and np.min(jump) > max(1e3 * tol, 0.0), (
        f"not redrawn at a block boundary: min jump {np.min(jump):.3g}"
    )


# ------------------------------------------------------------------ independence


@pytest.mark.parametrize(("group", "stream"), CASES)
def test_streams_of_different_seeds_are_independent(groups, group, stream):
    """Pearson tests of every pair of the SEEDS seeds' whole block sequences, at block lags
    -1, 0, +1 (a shifted copy of one stream shows at +-1), at ALPHA / (pairs * 3)."""
    _, hold = GROUPS[group][stream]
    b = blocks(groups[group][stream], hold)
    seeds = GROUPS[group]["seeds"]
    pairs = [
        (f"seeds {seeds[i]}, {seeds[j]} at lag {lag}", *lagged(b[i], b[j], lag))
        for i in range(len(seeds))
        for j in range(i + 1, len(seeds))
        for lag in LAGS
    ]
    assert_independent(pairs, f"group {group} {stream}")


@pytest.mark.parametrize(("group", "stream"), CASES)
def test_successive_blocks_are_independent(groups, group, stream):
    """Each seed's block sequence against itself at block lags 1 and 2 (white: a new draw per
    block), at ALPHA / (seeds * 2)."""
    _, hold = GROUPS[group][stream]
    b = blocks(groups[group][stream], hold)
    pairs = [
        (f"seed {GROUPS[group]['seeds'][i]} at lag {lag}", *lagged(b[i], b[i], lag))
        for i in range(b.shape[0])
        for lag in (1, 2)
    ]
    assert_independent(pairs, f"group {group} {stream}")


@pytest.mark.parametrize("group", GROUPS)
def test_measurement_noise_components_are_independent(groups, group):
    """Per seed, every pair of the n components at block lags -1, 0, +1 (one draw broadcast
    to all components gives r = 1), at ALPHA / (seeds * pairs * 3)."""
    _, hold = GROUPS[group]["measurement"]
    b = blocks(groups[group]["measurement"], hold)
    pairs = [
        (f"seed {s}, components {c1}, {c2} at lag {lag}", *lagged(b[i, :, c1], b[i, :, c2], lag))
        for i, s in enumerate(GROUPS[group]["seeds"])
        for c1 in range(N)
        for c2 in range(c1 + 1, N)
        for lag in LAGS
    ]
    assert_independent(pairs, f"group {group}")


@pytest.mark.parametrize("group", GROUPS)
def test_disturbance_noises_are_independent_of_the_measurement_noise(groups, group):
    """Same seed: the measurement noise (each component), the input and the state disturbance
    noises, compared by block index (block j of each stream, whatever the holds) at block lags
    -1, 0, +1, at ALPHA / (comparisons)."""
    g = GROUPS[group]
    seqs = {s: blocks(groups[group][s], g[s][1]) for s in STREAMS}
    named = [(f"measurement[{c}]", seqs["measurement"][..., c]) for c in range(N)]
    named += [(s, seqs[s]) for s in STREAMS[1:]]
    pairs = []
    for i, seed in enumerate(g["seeds"]):
        for a in range(len(named)):
            for b in range(a + 1, len(named)):
                (na, sa), (nb, sb) = named[a], named[b]
                if na.startswith("measurement") and nb.startswith("measurement"):
                    continue  # components: test_measurement_noise_components_are_independent
                m = min(sa.shape[1], sb.shape[1])
                for lag in LAGS:
                    pairs.append(
                        (
                            f"seed {seed}: {na} vs {nb} at lag {lag}",
                            *lagged(sa[i, :m], sb[i, :m], lag),
                        )
                    )
    assert_independent(pairs, f"group {group}")


# ------------------------------------------------------------------ chunks of a sweep


@pytest.fixture(scope="module")
def chunk_traces(sweep_plan, config):
    """The measurement noise of each chunk, as the sweep's own run_chunk computes it (the
    chunk's simulate call is wrapped to record a trace)."""
    captured = []

    def tracing(cfg, part, **kw):
        metrics, tr = simulate(replace(cfg, trace_every=1), part, **kw)
        captured.append((np.asarray(part.seed), np.asarray(tr.noise)))
        return metrics, tr

    out = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(hplan, "simulate", tracing)
        for c, k, start, stop in sweep_plan.chunks:
            captured.clear()
            rows = run_chunk(sweep_plan, c, start, stop)
            ((seeds, noise),) = captured
            out.append((k, rows, seeds[: stop - start], noise[: stop - start]))
    return out


def test_chunks_of_a_sweep_give_unrelated_streams(sweep_plan, chunk_traces):
    """Two chunks of the same grid: every trajectory has its own seed, and the 2 * SEEDS
    streams (both chunks together) are pairwise independent at block lags -1, 0, +1, at
    ALPHA / (pairs * 3); each chunk's stream is its table seed's documented draw."""
    assert len(chunk_traces) == 2 and [c[0] for c in chunk_traces] == [0, 1]
    seeds = np.concatenate([c[2] for c in chunk_traces])
    table_seeds = np.concatenate([c[1]["seed"].to_numpy() for c in chunk_traces])
    np.testing.assert_array_equal(seeds, table_seeds)
    assert len(set(seeds.tolist())) == 2 * SEEDS, "seeds repeat across the grid"
    noise = np.concatenate([c[3] for c in chunk_traces])  # [2 SEEDS, steps, n], hold 1
    pairs = [
        (
            f"rows {i}, {j} (seeds {seeds[i]}, {seeds[j]}) at lag {lag}",
            *lagged(noise[i], noise[j], lag),
        )
        for i in range(len(seeds))
        for j in range(i + 1, len(seeds))
        for lag in LAGS
    ]
    assert_independent(pairs, "sweep chunks")
    # the same row of the two chunks in particular (a chunk-local seed would repeat them)
    assert not np.any(np.all(noise[:SEEDS] == noise[SEEDS:], axis=(1, 2)))
    power = SWEEP["grid"]["noise_power"][0]
    for i in (0, SEEDS - 1, SEEDS, 2 * SEEDS - 1):
        key = jax.random.PRNGKey(int(seeds[i]))
        expected = std_of(power, 1) * np.asarray(
            jax.vmap(lambda b, key=key: jax.random.normal(jax.random.fold_in(key, b), (N,)))(
                jnp.arange(STEPS)
            )
        )
        np.testing.assert_allclose(noise[i], expected, rtol=1e-14, atol=0, err_msg=f"row {i}")


def test_float32_runs_draw_the_float64_realisation_rounded():
    """Noise blocks and sampling jitter are drawn at float64 and rounded, so a float32 run and a
    float64 run of one config see the same signal (a precision study compares arithmetic)."""
    from hyperjax.engine.channels import block_normal

    key = jax.random.PRNGKey(11)
    for k in (0, 7, 12345):
        wide = np.asarray(block_normal(key, k, 3, (5,), jnp.float64))
        narrow = np.asarray(block_normal(key, k, 3, (5,), jnp.float32))
        assert narrow.dtype == np.float32
        np.testing.assert_array_equal(narrow, wide.astype(np.float32))
