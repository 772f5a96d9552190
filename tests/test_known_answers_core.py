"""Known answers for the canonical form, the rate classifier's degree and censoring rules, the
sweep's traces cache and the exact V solver's cold and warm starts (issue 25, second part).

Every expected value comes from the construction of the input, not from the code's output:
a pair built as x = T0 z from a block chain has T = T0; a curve exp(-rho) has its degree;
a window cut at a floor has as many usable samples as there are before it; a state on the
level set x = D(l)^-1 e, e'Pe = 1, has the root s = ln l.
"""

import warnings
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
from scipy.stats import ortho_group

import hyperjax.studies.sweep as sweep
from hyperjax.analysis.rates import DEGREE_MARGIN, MIN_POINTS, comparison_solution, fit_rate
from hyperjax.core.canonical import (
    IllConditionedCanonicalFormWarning,
    _construct,
    block_chain,
    canonical_form,
    controllability_indices,
    controllability_margin,
)
from hyperjax.errors import InvalidParameterError
from hyperjax.studies.config import load_config

EPS = np.finfo(np.float64).eps

# ---------------------------------------------------------------- canonical form


def chain_pair(blocks, T0, F0=None):
    """(A, B) with x = T0 z, u = F0 z + v turning it into the block chain: T = T0, F = F0."""
    A_c, B_c = block_chain(blocks)
    F0 = np.zeros((len(blocks), sum(blocks))) if F0 is None else F0
    T0_inv = np.linalg.inv(T0)
    return T0 @ (A_c - B_c @ F0) @ T0_inv, T0 @ B_c


def spread(n, low, seed):
    """U diag(1 .. low) V' [n, n]: singular values log-spaced from 1 down to ``low``."""
    U, V = ortho_group.rvs(n, size=2, random_state=seed)
    return U @ np.diag(np.geomspace(1.0, low, n)) @ V.T


def canonical_quietly(A, B, **kw):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IllConditionedCanonicalFormWarning)
        return canonical_form(A, B, **kw)


def test_single_input_pair_with_krylov_spread_1e6_comes_back_to_its_chain():
    """Krylov singular values 1 .. 1e-6 (M = T0 J): T = T0, F = F0, G = 1, to cond(T) eps."""
    T0 = np.diag([1.0, 1e-3, 1e-6])  # a time-rescaled chain: |A| = 1e3
    F0 = np.array([[2.0, -1.0, 0.5]])
    # without feedback the Krylov matrix is T0 J (J the exchange matrix): sigma = 1 .. 1e-6
    assert controllability_margin(*chain_pair((3,), T0))[1] == pytest.approx(1e-6, rel=1e-6)
    A, B = chain_pair((3,), T0, F0)
    cf = canonical_quietly(A, B)
    assert cf.indices == (3,)
    assert cf.cond_T == pytest.approx(1e6, rel=1e-6)
    tol = 1e3 * cf.cond_T * EPS  # 2e-7: z = T^-1 x loses log10 cond(T) digits
    assert np.max(np.abs(cf.T - T0)) <= tol * np.max(np.abs(T0))
    np.testing.assert_allclose(cf.F @ cf.T_inv @ T0, F0, atol=tol * 10)
    np.testing.assert_allclose(cf.G, [[1.0]], atol=tol)
    A_c, B_c = block_chain((3,))
    S = cf.T_inv
    np.testing.assert_allclose(S @ (A @ cf.T + B @ cf.F), A_c, atol=tol)
    np.testing.assert_allclose(S @ B @ cf.G, B_c, atol=tol)


@pytest.mark.parametrize("blocks", [(3, 1), (2, 2, 1)])
def test_multi_input_pair_built_from_its_chain_comes_back_to_it(blocks):
    """T0 with singular values 1 .. 1e-3: the indices as built, T = T0 up to the input order."""
    n, m = sum(blocks), len(blocks)
    T0 = spread(n, 1e-3, seed=n)
    A, B = chain_pair(blocks, T0)
    cf = canonical_quietly(A, B)
    # scanning the inputs in the order input_order gives the blocks in that order
    assert cf.indices == tuple(blocks[j] for j in cf.input_order)
    starts = np.cumsum((0,) + blocks)[:-1]
    columns = np.concatenate([np.arange(blocks[j]) + starts[j] for j in cf.input_order])
    tol = 1e3 * cf.cond_T * EPS
    assert np.max(np.abs(cf.T - T0[:, columns])) <= tol
    assert cf.cond_T == pytest.approx(np.linalg.cond(T0), rel=1e-6)
    assert cf.residual <= tol
    np.testing.assert_allclose(cf.F, np.zeros((m, n)), atol=tol)


def test_indices_and_refusal_do_not_depend_on_the_scale_of_b():
    """(A, c B) has the same indices and sigma_n / sigma_1 for any c > 0: 1e-12 and 1e12."""
    A, B = chain_pair((3, 1), spread(4, 1e-3, seed=4))
    ratio = controllability_margin(A, B)[1]
    for c in (1e-12, 1.0, 1e12):
        assert controllability_indices(A, c * B) == (3, 1)
        assert controllability_margin(A, c * B)[1] == pytest.approx(ratio, rel=1e-9)
        assert canonical_quietly(A, c * B).residual < 1e-8


@pytest.mark.parametrize(
    "low, match",
    [(1e-12, r"nearly uncontrollable.*sigma_3"), (0.0, r"\(A, B\) is uncontrollable")],
)
def test_nearly_and_exactly_uncontrollable_pairs_are_refused(low, match):
    """Krylov singular values 1, 1e-6, low: 1e-12 is below rtol 1e-10 (nearly), 0 exactly."""
    U = ortho_group.rvs(3, random_state=3)
    if low == 0.0:  # a mode that B cannot reach: the chain of 2 plus a decoupled pole
        A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
        B = np.array([[0.0], [1.0], [0.0]])
    else:
        A, B = chain_pair((3,), U @ np.diag([1.0, 1e-6, low]) @ U.T)
    with pytest.raises(InvalidParameterError, match=match):
        canonical_form(A, B)
    # the same construction with low = 1e-4 (sigma_n / sigma_1 = 1e-4 > rtol) is accepted
    A, B = chain_pair((3,), U @ np.diag([1.0, 1e-2, 1e-4]) @ U.T)
    assert canonical_quietly(A, B).indices == (3,)


def test_the_kept_input_order_has_the_smallest_cond_t_of_all_orders():
    A, B = chain_pair((2, 1, 1), spread(4, 1e-2, seed=7), F0=np.arange(12.0).reshape(3, 4))
    # the first input barely drives the long chain: crate order from it is ill-conditioned
    B = B @ np.array([[0.01, 1.0, 0.0], [1.0, 0.5, 0.0], [0.0, 0.3, 1.0]])
    conds = {o: _construct(A, B, o).cond_T for o in [(0, 1, 2), (1, 2, 0), (2, 0, 1)]}
    conds |= {o: _construct(A, B, o).cond_T for o in [(0, 2, 1), (1, 0, 2), (2, 1, 0)]}
    cf = canonical_quietly(A, B)
    assert cf.cond_T == min(conds.values())
    assert max(conds.values()) > 1.5 * cf.cond_T  # the orders really differ


# ---------------------------------------------------------------- rate classifier


def test_nested_exponential_of_degree_one_is_not_promoted_to_degree_two():
    """exp(-rho_{1,(1, 2)}) on [0, 2]: degree 1 with alpha (1, 2); degree 2 nests it."""
    t = np.linspace(0.0, 2.0, 300)
    fit = fit_rate(t, comparison_solution(t, 1.0, 1, (1.0, 2.0)))
    assert (fit.kind, fit.degree) == ("hyperexponential", 1)
    np.testing.assert_allclose(fit.alpha, (1.0, 2.0), rtol=1e-4)
    fit2 = fit_rate(t, comparison_solution(t, 1.0, 2, (1.0, 1.0, 1.0)))
    assert (fit2.kind, fit2.degree) == ("hyperexponential", 2)
    # with noise 1e-3 degree 2 fits as well as degree 1 (it nests it) and loses only its
    # parameter's penalty, ln 300 = 5.7 < DEGREE_MARGIN: still degree 1
    noisy = comparison_solution(t, 1.0, 1, (1.0, 2.0))
    noisy = noisy * np.exp(1e-3 * np.random.default_rng(1).standard_normal(t.size))
    fit3 = fit_rate(t, noisy)
    assert (fit3.kind, fit3.degree) == ("hyperexponential", 1)
    assert -DEGREE_MARGIN < fit3.degree_margin < 0.0


def test_exponential_clipped_at_a_floor_is_censored_at_the_first_clipped_sample():
    """e^{-2t} clipped at 1e-12 from t = ln(1e12) / 2 = 13.8 on: the plateau is not data."""
    t = np.linspace(0.0, 20.0, 401)
    x = np.maximum(np.exp(-2.0 * t), 1e-12)
    first = int(np.argmax(x == 1e-12))
    fit = fit_rate(t, x)
    assert fit.hit_time == t[first] and not fit.zero_event
    assert fit.n_used == first
    assert (fit.kind, fit.degree) == ("exponential", 0)
    assert fit.alpha[0] == pytest.approx(2.0, rel=1e-6)


def test_min_points_usable_samples_fit_and_one_fewer_is_insufficient():
    t = np.linspace(0.0, 1.0, 10)
    x = np.exp(-3.0 * t)
    x[MIN_POINTS:] = 0.0  # the state hits zero after MIN_POINTS samples
    assert fit_rate(t, x).n_used == MIN_POINTS
    assert fit_rate(t, x).kind != "insufficient_data"
    x[MIN_POINTS - 1] = 0.0
    fit = fit_rate(t, x)
    assert (fit.kind, fit.n_used, fit.hit_time) == ("insufficient_data", MIN_POINTS - 1, t[4])


def test_finite_time_window_ends_at_the_first_zero_whatever_follows():
    """(1 - t/1.5)^2: exact zeros from T = 1.5 on, then junk (1e-3) and a zero again: the
    samples after the first zero are not used; finite time with T = 1.5."""
    t = np.linspace(0.0, 3.0, 301)
    x = np.clip(1.0 - t / 1.5, 0.0, None) ** 2
    first = int(np.argmax(x == 0.0))
    x[first + 20 : -1] = 1e-3
    fit = fit_rate(t, x)
    assert fit.hit_time == t[first] and fit.zero_event
    assert fit.n_used == first
    assert fit.kind == "finite_time"
    assert fit.ft_T == pytest.approx(1.5, rel=1e-3)
    assert fit.ft_p == pytest.approx(2.0, rel=1e-2)


@pytest.mark.parametrize("cut", [0.5, 0.8])
def test_finite_time_cut_before_t_is_not_exponential(cut):
    """(1 - t/2)^3 seen on [0, cut T] only: the rate 3 / (2 - t) keeps rising; no class
    but finite_time, or an honest 'indeterminate'."""
    t = np.linspace(0.0, cut * 2.0, 300)
    fit = fit_rate(t, (1.0 - t / 2.0) ** 3)
    assert fit.kind in ("finite_time", "indeterminate")
    if fit.kind == "indeterminate":
        assert "finite_time" in fit.candidates


# ---------------------------------------------------------------- sweep traces cache


def fake_plan(hash_, traces=2, points=40):
    outputs = SimpleNamespace(traces=traces, trace_points=points)
    return SimpleNamespace(hash=hash_, config=SimpleNamespace(outputs=outputs))


@pytest.fixture
def traced(monkeypatch):
    """_traces with the tracing itself replaced by a frame naming the plan's hash."""
    calls = []

    def frame(p):
        calls.append(p.hash)
        return pd.DataFrame({"example": [0, 0], "t": [0.0, 0.1], "hash": [p.hash] * 2})

    monkeypatch.setattr(sweep, "_trace_frame", frame)
    monkeypatch.setattr(sweep, "example_points", lambda cfg: [None] * cfg.outputs.traces)
    return calls


def test_traces_are_reused_only_under_the_same_hash_count_and_points(traced, tmp_path):
    (tmp_path / "chunks").mkdir()
    first = sweep._traces(fake_plan("a" * 16), tmp_path, True, print)
    assert traced == ["a" * 16] and set(first["hash"]) == {"a" * 16}
    assert sweep._traces(fake_plan("a" * 16), tmp_path, True, print).equals(first)
    assert len(traced) == 1  # reused
    for changed in (fake_plan("b" * 16), fake_plan("b" * 16, traces=3), fake_plan("b" * 16, 3, 9)):
        out = sweep._traces(changed, tmp_path, True, print)
        assert traced[-1] == changed.hash and set(out["hash"]) == {changed.hash}
    assert len(traced) == 4  # every changed key traced again
    assert (
        (tmp_path / "chunks" / "traces.csv")
        .read_text()
        .startswith(f"# hyperjax-chunk hash={'b' * 16} traces=3 points=9 sha256=")
    )


def test_a_damaged_traces_cache_is_traced_again(traced, tmp_path):
    (tmp_path / "chunks").mkdir()
    sweep._traces(fake_plan("a" * 16), tmp_path, True, print)
    path = tmp_path / "chunks" / "traces.csv"
    path.write_text(path.read_text().replace("0.1", "0.2"))  # header intact, body changed
    out = sweep._traces(fake_plan("a" * 16), tmp_path, True, print)
    assert len(traced) == 2 and list(out["t"]) == [0.0, 0.1]


def test_a_sweep_without_traces_removes_an_earlier_traces_csv(tmp_path):
    cfg_path = tmp_path / "one.yaml"
    cfg_path.write_text(
        "name: one\ndesign: {preset: paper, mu: 0.2}\ncontrollers: [linear]\n"
        "solvers: [{kind: exact}]\nsimulation: {dt: 0.001, horizon: 0.005}\n"
        "grid: {x0: [[0.5, 0, 0]], seeds: 1}\nmetrics: {tail_window: 0.002}\n"
        "outputs: {chunk_size: 1, traces: 0}\n"
    )
    (tmp_path / "out").mkdir()
    stale = tmp_path / "out" / "traces.csv"
    stale.write_text("example,t\n0,0.0\n")
    cfg = load_config(cfg_path)
    result = sweep.run_sweep(cfg, tmp_path / "out", progress=False, log=lambda _m: None)
    assert result.traces.empty and len(result.results) == 1
    assert not stale.exists()


# ---------------------------------------------------------------- exact V solver


def level_set_states(family, gains, s_values):
    """x = D_w(e^-s) e with e'Pe = 1 on the branch x'Px < 1 or > 1 of s: the root is s."""
    from hyperjax.core.ilf import branch_weights, dilate

    L = np.linalg.cholesky(np.asarray(gains.P))
    e = jnp.asarray(np.linalg.solve(L.T, np.array([0.6, -0.64, 0.48])))  # e'Pe = 1
    xs = []
    for s in s_values:
        w = branch_weights(family, jnp.asarray(s < 0.0), gains)
        xs.append(dilate(e, -jnp.asarray(s), w))
    return jnp.stack(xs)


@pytest.fixture(scope="module")
def he_gains():
    from hyperjax.core.ilf import make_gains
    from hyperjax.design.presets import PAPER_K, PAPER_P

    return make_gains(PAPER_P, PAPER_K, 0.5, 0.5)


def test_first_update_after_warm_start_is_the_level_set_root(he_gains):
    """warm_start (12 cold Newton steps) then one 4-step update at x0 on a level set gives
    s = ln l to 1e-12 from s = -60 to 60 (|x0| from 1e52 down to 1e-26)."""
    from hyperjax.core.ilf import Family
    from hyperjax.core.solvers import make_solver

    solver = make_solver("exact", method="newton")
    s_true = np.array([-60.0, -20.0, -3.0, 0.5, 7.0, 25.0, 60.0])
    fam = Family.HYPEREXPONENTIAL
    X = level_set_states(fam, he_gains, s_true)

    def first(x):
        state = solver.warm_start(solver.init(), fam, x, he_gains)
        return state.a, solver.solve(state, fam, x, he_gains, 0.0)[3]

    primed, s = jax.jit(jax.vmap(first))(X)
    np.testing.assert_allclose(primed, s_true, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(s, s_true, rtol=1e-12, atol=1e-12)


def test_a_jump_far_from_the_warm_start_still_reaches_the_root(he_gains):
    """Updates at a state 1e6 times smaller or larger than the one the warm start came from,
    and warm starts at the far ends of the bracket, give the level-set root to 1e-12: the
    guard drops the stale start and the safeguarded steps reach the root."""
    from hyperjax.core.ilf import Family
    from hyperjax.core.solvers import SolverState, make_solver

    solver = make_solver("exact", method="newton")
    fam = Family.HYPEREXPONENTIAL
    s_true = np.array([-8.0, -2.0, 1.0, 6.0])
    X = level_set_states(fam, he_gains, s_true)
    warms = jnp.asarray([s_true[0] - 40.0, s_true[-1] + 40.0, jnp.nan, 1e300])

    def update(x, warm):
        state = SolverState(warm, jnp.ones(()))
        return solver.solve(state, fam, x, he_gains, 0.0)[3]

    s = jax.jit(jax.vmap(jax.vmap(update, (0, None)), (None, 0)))(X, warms)
    np.testing.assert_allclose(s, np.broadcast_to(s_true, s.shape), rtol=1e-12, atol=1e-12)


@pytest.mark.xfail(
    strict=True,
    reason="known: a warm start the guard rejects (outside the bracket) is a cold start from "
    "the bracket's midpoint with the per-update count of 4 Newton steps, not the 12 of a cold "
    "solve: 3.0e-10 relative error in l here (5 steps: 0)",
)
def test_a_jump_across_the_bracket_reaches_the_root_to_1e12(he_gains):
    """HE update at s = 10 (|x| = 2.9e-5) after one at s = -60 (|x| = 1e52): the warm start
    is outside the bracket, so the guard's fallback (midpoint, 4 steps) must find s = 10."""
    from hyperjax.core.ilf import Family
    from hyperjax.core.solvers import SolverState, make_solver

    solver = make_solver("exact", method="newton")
    fam = Family.HYPEREXPONENTIAL
    x = level_set_states(fam, he_gains, [10.0])[0]
    s = solver.solve(SolverState(jnp.asarray(-60.0), jnp.ones(())), fam, x, he_gains, 0.0)[3]
    assert abs(float(s) - 10.0) <= 1e-12 * 10.0


def test_cold_newton_on_wide_brackets_reaches_the_level_set_root_in_six_steps():
    """Level-set states at s = +-150, +-290 (|x| down to 1e-250, up to 1e250): their (normus)
    brackets are ~150 wide, and far from the root Newton lands just past the bracket end next
    to the root. Trying that end once (not the midpoint) gives s to 1e-12 in 6 cold steps."""
    from hyperjax.core.ilf import dilate
    from hyperjax.core.plant import weights
    from hyperjax.core.solvers import log_dilation_root
    from hyperjax.design.presets import PAPER_P

    P, w = jnp.asarray(PAPER_P), jnp.asarray(weights(3, 0.5))
    L = np.linalg.cholesky(PAPER_P)
    rng = np.random.default_rng(5)
    d = rng.normal(size=(8, 3))
    E = jnp.asarray(np.linalg.solve(L.T, (d / np.linalg.norm(d, axis=1, keepdims=True)).T).T)
    s_true = jnp.asarray([-290.0, -150.0, 150.0, 290.0] * 2)
    X = jax.vmap(lambda e, s: dilate(e, -s, w))(E, s_true)
    s = jax.jit(jax.vmap(lambda x: log_dilation_root(x, P, w, 6, "newton")))(X)
    np.testing.assert_allclose(s, s_true, rtol=1e-12)
