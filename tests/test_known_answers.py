"""Known answers for the worst-case searches and the margin bisection.

Every search (gradient, random, CMA-ES) runs on problems whose worst case is known in closed
form: the Gramian of a linear loop for x0 on the unit sphere, and a box of disturbance blocks
whose maximiser is a vertex (the objective is a convex quadratic in the blocks). The
evaluators are wrapped to count and inspect every point evaluated, so the tests check the
answer, that every evaluated point lies in its set, that no search records more than its
budget, and that the recorded costs are the evaluations made. The bisection runs on monotone
toy verdicts with a known threshold, checking its invariants round by round.
"""

from __future__ import annotations

import itertools
import math

import jax
import numpy as np
import pytest
import scipy.linalg as sla

from hyperjax.analysis.margins import bisect, fit_power_law
from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain
from hyperjax.engine.rollout import RolloutConfig, make_scenario
from hyperjax.studies.worstcase import search as srch

K = np.array([-1.5, -2.5])  # s^2 + 2.5 s + 1.5 = (s + 1)(s + 1.5)
GAINS = make_gains(np.eye(2), K, 1.0)
BATCH = 2  # one batch shape for every search (test_worstcase.py's): one compiled program each


class Counted:
    """Evaluators of one problem that record every point evaluated (u leaves [b, ...])."""

    def __init__(self, problem):
        self.inner = srch.evaluators(problem)
        self.forward_points, self.gradient_points, self.points = 0, 0, []

    def _record(self, u):
        self.points.append({k: np.asarray(v) for k, v in u.items()})
        return int(next(iter(u.values())).shape[0])

    def forward(self, base, u):
        self.forward_points += self._record(u)
        return self.inner.forward(base, u)

    def gradient(self, base, u):
        self.gradient_points += self._record(u)
        return self.inner.gradient(base, u)

    def evaluators(self):
        return srch.Evaluators(self.forward, self.gradient, self.inner.metrics)

    def worst_violation(self, problem) -> float:
        return max(
            s.violation(p[s.name][i])
            for p in self.points
            for s in problem.spaces
            for i in range(p[s.name].shape[0])
        )


def run_counted(problem, search, *args, **kw):
    """Run one search with counting evaluators; return (result, counter)."""
    counter = Counted(problem)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(srch, "evaluators", lambda p: counter.evaluators())
        res = search(problem, *args, **kw)
    return res, counter


def check_record(res, counter, problem, budget=None, call=BATCH):
    """The invariants every SearchResult must satisfy (call: points per evaluation round)."""
    assert counter.worst_violation(problem) < 1e-12  # every evaluated point inside its set
    n = res.values.size
    assert res.costs.shape == res.restart.shape == (n,)
    assert np.all(np.diff(res.costs) > 0)
    if budget is not None:
        assert n == budget and res.costs[-1] == budget
        # the evaluations made: whole rounds, the last one's tail beyond the budget discarded
        assert budget <= counter.forward_points < budget + call
    # the best value is the largest recorded one, and best_u is a point of the set
    assert res.best_value == pytest.approx(np.max(res.values), rel=0, abs=0)
    for s in problem.spaces:
        assert s.violation(np.asarray(res.best_u[s.name])) < 1e-12
    for r, best in zip(np.unique(res.restart), res.restart_best, strict=True):
        assert best == np.max(res.values[res.restart == r])
    assert res.restart_best.size == np.unique(res.restart).size


# ---------------------------------------------------------------- x0 on the sphere: the Gramian


@pytest.fixture(scope="module")
def gramian():
    """The worst x0 on the unit sphere for int |x|^2 dt: W's top eigenpair."""
    cfg = RolloutConfig(n=2, controller="linear", dt=5e-3, steps=2400, integrator="rk4")
    space = srch.initial_state_space([1.0, 1.0])
    problem = srch.Problem(cfg, (space,), "integral_norm2")
    base = srch.base_scenario(make_scenario([1.0, 0.0], GAINS), problem)
    a_cl = chain(2).A + np.outer(chain(2).B[:, 0], K)
    W = sla.solve_continuous_lyapunov(a_cl.T, -np.eye(2))  # A_cl' W + W A_cl = -I
    lam, vecs = np.linalg.eigh(W)
    return problem, base, W, lam, vecs[:, -1]


def test_gradient_search_on_the_gramian_counts_what_it_evaluates(gramian):
    problem, base, W, lam, top = gramian
    res, counter = run_counted(
        problem,
        srch.gradient_search,
        base,
        restarts=BATCH,
        iterations=12,
        seed=1,
        gradient_cost=3.0,
    )
    check_record(res, counter, problem)
    assert counter.gradient_points == BATCH * 12 and counter.forward_points == BATCH
    assert res.values.size == counter.gradient_points + counter.forward_points
    # a gradient costs gradient_cost forward rollouts, the closing forward call one each
    assert res.costs[-1] == 3.0 * counter.gradient_points + counter.forward_points
    np.testing.assert_array_equal(res.restart, np.tile(np.arange(BATCH), 13))
    assert res.best_value <= lam[-1] * (1 + 1e-6)
    assert res.best_value == pytest.approx(lam[-1], rel=1e-3)
    assert abs(np.dot(np.asarray(res.best_u["x0"]), top)) == pytest.approx(1.0, abs=1e-2)


@pytest.mark.parametrize("budget", [24, 23])  # a multiple of the batch, and one that is not
def test_random_search_on_the_gramian_keeps_to_its_budget(gramian, budget):
    problem, base, W, lam, _ = gramian
    res, counter = run_counted(problem, srch.random_search, base, budget=budget, batch=BATCH)
    check_record(res, counter, problem, budget)
    assert counter.forward_points == BATCH * math.ceil(budget / BATCH)
    # every recorded value is x0' W x0 of the point evaluated in that place (trapezoid, dt^2)
    x0 = np.concatenate([p["x0"] for p in counter.points])[:budget]
    np.testing.assert_allclose(res.values, np.einsum("bi,ij,bj->b", x0, W, x0), rtol=1e-4)
    assert lam[-1] * 0.9 < res.best_value <= lam[-1] * (1 + 1e-6)


def test_cma_search_on_the_gramian_finds_the_top_eigenvalue(gramian):
    problem, base, W, lam, top = gramian
    res, counter = run_counted(problem, srch.cma_search, base, budget=60, batch=BATCH)
    check_record(res, counter, problem, 60, call=6)
    assert res.best_value <= lam[-1] * (1 + 1e-6)
    assert res.best_value == pytest.approx(lam[-1], rel=1e-3)
    assert abs(np.dot(np.asarray(res.best_u["x0"]), top)) == pytest.approx(1.0, abs=3e-2)
    # later generations are better than the first: the strategy climbs, not descends
    assert res.restart_best[-1] > res.restart_best[0]


# ---------------------------------------------------------------- a box whose maximiser is a vertex

DT, STEPS, HOLD, LEVEL = 0.01, 30, 10, 0.5


def _block_operator():
    """op [blocks, blocks]: int |x|^2 dt (trapezoid) = d' op d for x0 = 0, d the block values.

    Independent of the rollout: the exact discretisation of the loop from scipy's expm.
    """
    A, B = chain(2).A, chain(2).B[:, 0]
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A, B
    E = sla.expm(M * DT)
    phi, gam = E[:2, :2], E[:2, 2]
    loop = phi + np.outer(gam, K)
    blocks = STEPS // HOLD
    G = np.zeros((STEPS + 1, 2, blocks))
    for k in range(STEPS):
        G[k + 1] = loop @ G[k]
        G[k + 1][:, k // HOLD] += gam
    w = np.full(STEPS + 1, DT)
    w[[0, -1]] = DT / 2
    G = G.reshape(-1, blocks)
    return G.T @ (np.repeat(w, 2)[:, None] * G)


@pytest.fixture(scope="module")
def box():
    cfg = RolloutConfig(
        n=2,
        controller="linear",
        dt=DT,
        steps=STEPS,
        integrator="exact",
        tail_steps=10,
        channels=("input_disturbance",),
    )
    space = srch.disturbance_space("linf", LEVEL, STEPS // HOLD, HOLD * DT)
    problem = srch.Problem(cfg, (space,), "integral_norm2")
    sc = make_scenario([0.0, 0.0], GAINS, input_disturbance_noise_hold_steps=HOLD)
    op = _block_operator()
    vertices = np.array(list(itertools.product([-1.0, 1.0], repeat=STEPS // HOLD)))
    values = LEVEL**2 * np.einsum("vi,ij,vj->v", vertices, op, vertices)
    best = vertices[np.argmax(values)]
    return problem, sc, float(values.max()), best, op


def _at_vertex(res, best):
    u = np.asarray(res.best_u["disturbance"])
    return np.array_equal(u, best) or np.array_equal(u, -best)  # d and -d give the same value


@pytest.mark.parametrize("method", ["gradient", "random", "cma"])
def test_every_search_finds_the_box_vertex(box, method):
    problem, sc, top, best, op = box
    base = srch.base_scenario(sc, problem)
    if method == "gradient":
        res, counter = run_counted(
            problem, srch.gradient_search, base, restarts=BATCH, iterations=3, gradient_cost=2.0
        )
        check_record(res, counter, problem)
        assert res.costs[-1] == 2.0 * counter.gradient_points + counter.forward_points
    elif method == "random":
        res, counter = run_counted(problem, srch.random_search, base, budget=16, batch=BATCH)
        check_record(res, counter, problem, 16)
    else:
        # sigma0 = 1: the strategy's steps span the box (from a vertex it is a local search)
        res, counter = run_counted(
            problem, srch.cma_search, base, budget=48, batch=BATCH, sigma0=1.0
        )
        check_record(res, counter, problem, 48, call=8)
    assert res.best_value == pytest.approx(top, rel=1e-9)
    assert _at_vertex(res, best)
    # every recorded value is LEVEL^2 d' op d of the point evaluated in that place
    d = np.concatenate([p["disturbance"] for p in counter.points])[: res.values.size]
    if method != "gradient":
        expected = LEVEL**2 * np.einsum("bi,ij,bj->b", d, op, d)
        np.testing.assert_allclose(res.values, expected, rtol=1e-9)
    assert np.all(res.values <= top * (1 + 1e-9))  # nothing inside the box beats the vertex


def test_signal_scale_multiplies_the_disturbance_bound(box):
    problem, sc, top, best, op = box
    forward = srch.evaluators(problem).forward
    u = {"disturbance": np.tile(best, (BATCH, 1))}
    one = np.asarray(forward(srch.base_scenario(sc, problem), u))
    two = np.asarray(forward(srch.base_scenario(sc, problem, signal_scale=2.0), u))
    np.testing.assert_allclose(one, top, rtol=1e-9)
    np.testing.assert_allclose(two, 4.0 * top, rtol=1e-9)  # quadratic in the signal


# ---------------------------------------------------------------- the sets and the spaces


@pytest.mark.parametrize("kind", ["sphere", "ball", "box"])
def test_projections_are_the_euclidean_ones(kind):
    space = srch.Space("s", (3,), kind)
    inside = np.array([0.3, -0.2, 0.1])
    outside = np.array([3.0, -4.0, 1.0])
    p_in = np.asarray(space.project(inside))
    p_out = np.asarray(space.project(outside))
    if kind == "sphere":
        np.testing.assert_allclose(p_in, inside / np.linalg.norm(inside), rtol=1e-15)
        assert np.asarray(space.project(np.zeros(3))).tolist() == [1.0, 0.0, 0.0]
    else:
        np.testing.assert_array_equal(p_in, inside)  # interior points stay where they are
    if kind == "box":
        np.testing.assert_array_equal(p_out, [1.0, -1.0, 1.0])
    else:
        np.testing.assert_allclose(p_out, outside / np.linalg.norm(outside), rtol=1e-15)
    assert space.violation(p_out) < 1e-15
    # sampled extreme points: sphere and ball surface, box vertices
    pts = [np.asarray(space.sample(k)) for k in jax.random.split(jax.random.PRNGKey(0), 16)]
    if kind == "box":
        assert all(set(np.abs(p).tolist()) == {1.0} for p in pts)
    else:
        np.testing.assert_allclose([np.linalg.norm(p) for p in pts], 1.0, rtol=1e-14)


def test_uncertainty_space_applies_its_scale_to_the_box_and_the_input_gain():
    space = srch.uncertainty_space([[0.0, 0.1], [0.2, 0.3]], input_gain=(0.5, 1.5))
    sc = make_scenario([1.0, 0.0], GAINS)
    cfg = RolloutConfig(n=2, controller="linear", steps=4, tail_steps=2, channels=("uncertainty",))
    problem = srch.Problem(cfg, (space,))
    base = srch.base_scenario(sc, problem, uncertainty_scale=0.5)
    u = np.array([1.0, -1.0, 0.5, 1.0, -1.0])
    out = problem.scenario(base, {"uncertainty": u})
    np.testing.assert_allclose(out.params["delta_A"], 0.5 * np.array([[0.0, -0.1], [0.1, 0.3]]))
    # gain mid + s half u = 1 + 0.5 * 0.5 * (-1)
    assert float(out.params["input_gain"]) == pytest.approx(0.75)


# ---------------------------------------------------------------- margins: bisection invariants


class Recorded:
    """A monotone verdict level < threshold (or > threshold) that records every call."""

    def __init__(self, threshold, upward=True):
        self.threshold, self.upward, self.calls = threshold, upward, []

    def passes(self, level) -> bool:
        return level < self.threshold if self.upward else level > self.threshold

    def __call__(self, levels):
        levels = np.asarray(levels, dtype=float)
        ok = np.array([self.passes(v) for v in levels], dtype=bool)
        self.calls.append((levels, ok))
        return ok


def _check_rounds(rec, good, bad):
    """Replay the calls: every round's levels lie strictly inside the current bracket, the
    bracket after it has a passing good end and a failing bad end, and it shrinks."""
    width = abs(bad - good)
    for levels, ok in rec.calls[1:]:
        lo, hi = min(good, bad), max(good, bad)
        assert np.all((levels > lo) & (levels < hi))
        fail = np.flatnonzero(~ok)
        if fail.size == 0:
            good = levels[-1]
        else:
            bad = levels[fail[0]]
            good = levels[fail[0] - 1] if fail[0] > 0 else good
        assert rec.passes(good) and not rec.passes(bad)
        assert abs(bad - good) < width
        width = abs(bad - good)
    return good, bad


@pytest.mark.parametrize("threshold", [0.05, 0.37, 0.99])
def test_bisection_upwards_brackets_a_known_threshold(threshold):
    rec = Recorded(threshold)
    b = bisect(rec, 0.0, 1.0, points=3, rounds=4)
    assert b.status == "found"
    assert b.good < threshold <= b.bad
    assert b.bad - b.good == pytest.approx(1.0 / 4**4, rel=1e-9)  # shrinks by points + 1
    assert b.margin == b.good
    assert b.evaluations == sum(c[0].size for c in rec.calls) == 2 + 4 * 3
    np.testing.assert_array_equal(rec.calls[0][0], [0.0, 1.0])  # the ends first, good first
    good, bad = _check_rounds(rec, 0.0, 1.0)
    assert (good, bad) == (b.good, b.bad)


def test_bisection_downwards_in_log_scale():
    # a saturation-like margin: passes above u* = 0.3, searched from the good end 10 down
    rec = Recorded(0.3, upward=False)
    b = bisect(rec, 10.0, 0.01, points=3, rounds=5, log=True)
    assert b.status == "found" and b.bad < 0.3 < b.good
    assert b.good / b.bad == pytest.approx(1000.0 ** (1 / 4**5), rel=1e-9)
    good, bad = _check_rounds(rec, 10.0, 0.01)
    assert (good, bad) == (b.good, b.bad)


def test_bisection_integer_levels_end_adjacent():
    rec = Recorded(37.5)
    b = bisect(rec, 0, 300, points=7, rounds=10, integer=True)
    assert (b.good, b.bad, b.status) == (37.0, 38.0, "found")
    assert all(np.all(lv == np.round(lv)) for lv, _ in rec.calls)
    _check_rounds(rec, 0, 300)


def test_bisection_ends_that_do_not_bracket():
    # the bad end passes: the margin is at least the range's end, reported as that end
    b = bisect(Recorded(5.0), 0.0, 1.0, points=3, rounds=3)
    assert (b.status, b.margin, b.evaluations) == ("beyond", 1.0, 2)
    down = bisect(Recorded(0.001, upward=False), 10.0, 0.01, points=3, rounds=3, log=True)
    assert (down.status, down.margin) == ("beyond", 0.01)
    # the good end fails: no margin in the range
    none = bisect(Recorded(-1.0), 0.0, 1.0, points=3, rounds=3)
    assert none.status == "none" and math.isnan(none.margin) and none.evaluations == 2


def test_bootstrap_interval_is_the_two_sided_percentile_interval():
    rng = np.random.default_rng(1)
    eps = np.repeat([1e-4, 1e-3, 1e-2], 4)
    values = 3.0 * eps**0.5 * np.exp(rng.normal(0.0, 0.2, eps.size))
    fit = fit_power_law(eps, values, bootstrap=400, confidence=0.9, seed=7)
    # the same resampling, written out: quantiles 5% and 95% of the bootstrap slopes
    lx, ly = np.log(eps), np.log(values)
    draw = np.random.default_rng(7)
    slopes = []
    for _ in range(400):
        idx = draw.integers(0, lx.size, lx.size)
        if np.unique(lx[idx]).size >= 2:
            slopes.append(np.polyfit(lx[idx], ly[idx], 1)[0])
    low, high = np.quantile(slopes, [0.05, 0.95])
    assert (fit.low, fit.high) == pytest.approx((low, high), rel=1e-12)
    assert fit.low < fit.p < fit.high
    assert fit.p == pytest.approx(np.polyfit(lx, ly, 1)[0], rel=1e-12)
