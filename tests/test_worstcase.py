"""Worst-case search, margins and the worstcase subcommand on linear loops with closed forms."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd
import pytest
import scipy.linalg as sla

from hyperjax.analysis.margins import bisect, fit_power_law, predicted_exponents
from hyperjax.cli import main
from hyperjax.core.ilf import make_gains
from hyperjax.core.plant import chain
from hyperjax.core.solvers import PaperSolver
from hyperjax.engine.rollout import RolloutConfig, make_scenario, rollout
from hyperjax.errors import NotDifferentiableError
from hyperjax.studies.worstcase import search as srch

K = np.array([-1.5, -2.5])  # s^2 + 2.5 s + 1.5 = (s + 1)(s + 1.5)
GAINS = make_gains(np.eye(2), K, 1.0)


def _inside(space, iterates):
    return max(space.violation(np.asarray(u[space.name][r])) for u in iterates for r in range(2))


@pytest.fixture(scope="module")
def gramian_search():
    """Worst x0 on the unit sphere for int |x|^2 dt, two restarts, iterates recorded."""
    cfg = RolloutConfig(n=2, controller="linear", dt=5e-3, steps=2400, integrator="rk4")
    space = srch.initial_state_space([1.0, 1.0])
    problem = srch.Problem(cfg, (space,), "integral_norm2")
    base = srch.base_scenario(make_scenario([1.0, 0.0], GAINS), problem)
    iterates = []
    res = srch.gradient_search(
        problem, base, restarts=2, iterations=25, seed=3, on_iterate=iterates.append
    )
    return problem, base, space, res, iterates


def test_worst_x0_is_the_top_eigenvector_of_the_gramian(gramian_search):
    _, _, _, res, _ = gramian_search
    a_cl = chain(2).A + np.outer(chain(2).B[:, 0], K)
    W = sla.solve_continuous_lyapunov(a_cl.T, -np.eye(2))  # A_cl' W + W A_cl = -I
    lam, vecs = np.linalg.eigh(W)
    assert res.best_value == pytest.approx(lam[-1], rel=1e-4)
    assert abs(np.dot(np.asarray(res.best_u["x0"]), vecs[:, -1])) == pytest.approx(1.0, abs=1e-4)


def test_iterates_stay_on_the_sphere_and_restarts_are_deterministic(gramian_search):
    problem, base, space, res, iterates = gramian_search
    assert len(iterates) == 25 and _inside(space, iterates) < 1e-12
    again = srch.gradient_search(problem, base, restarts=2, iterations=25, seed=3)
    np.testing.assert_array_equal(again.values, res.values)
    other = srch.gradient_search(problem, base, restarts=2, iterations=1, seed=4)
    assert not np.array_equal(other.values[:2], res.values[:2])


def _l2_gain_squared(dt, steps, hold):
    """Largest sup int |x|^2 dt / int d^2 dt of the discretised loop, by power iteration.

    Independent of the rollout: a dense operator from block values of d to x at every step,
    built from scipy's matrix exponential, with the trapezoid weights of the metric.
    """
    A, B = chain(2).A, chain(2).B[:, 0]
    M = np.zeros((3, 3))
    M[:2, :2], M[:2, 2] = A, B
    E = sla.expm(M * dt)
    phi, gam = E[:2, :2], E[:2, 2]
    loop = phi + np.outer(gam, K)
    blocks = steps // hold
    G = np.zeros((steps + 1, 2, blocks))
    for k in range(steps):
        G[k + 1] = loop @ G[k]
        G[k + 1][:, k // hold] += gam
    w = np.full(steps + 1, dt)
    w[[0, -1]] = dt / 2
    G = G.reshape(-1, blocks)
    op = G.T @ (np.repeat(w, 2)[:, None] * G)
    v = np.ones(blocks)
    for _ in range(500):
        v = op @ v
        v /= np.linalg.norm(v)
    return float(v @ op @ v) / (hold * dt)


def test_worst_l2_disturbance_reaches_the_finite_horizon_gain():
    dt, steps, hold, energy = 0.01, 200, 10, 0.5
    cfg = RolloutConfig(
        n=2,
        controller="linear",
        dt=dt,
        steps=steps,
        integrator="exact",
        channels=("input_disturbance",),
    )
    space = srch.disturbance_space("l2", energy, steps // hold, hold * dt)
    problem = srch.Problem(cfg, (space,), "integral_norm2")
    base = srch.base_scenario(
        make_scenario([0.0, 0.0], GAINS, input_disturbance_noise_hold_steps=hold), problem
    )
    iterates = []
    res = srch.gradient_search(
        problem, base, restarts=2, iterations=30, seed=0, on_iterate=iterates.append
    )
    expected = _l2_gain_squared(dt, steps, hold) * energy**2
    assert res.best_value == pytest.approx(expected, rel=1e-2)
    assert _inside(space, iterates) < 1e-12
    # the random search at the same cost stays below (a sanity check of the comparison)
    rnd = srch.random_search(problem, base, budget=int(res.costs[-1]), batch=2, seed=0)
    assert rnd.best_value <= expected * (1 + 1e-9)
    assert rnd.costs[-1] == res.costs[-1]


def test_box_projection_keeps_noise_iterates_inside():
    space = srch.noise_space("linf", 1e-3, 5, 3)
    u = jax.random.normal(jax.random.PRNGKey(0), space.shape) * 3.0
    p = space.project(u)
    assert space.violation(p) == 0.0 and np.max(np.abs(np.asarray(p))) == 1.0
    ball = srch.noise_space("power", 1e-4, 5, 3)
    assert ball.violation(ball.project(u)) < 1e-12
    assert ball.scale == pytest.approx(math.sqrt(1e-4 * 5))


def test_delay_margin_of_a_linear_loop_matches_phase_margin_over_crossover():
    k1, k2 = 1.0, 1.0  # L(s) = (k2 s + k1) / s^2: one gain crossover
    w_c = math.sqrt((k2**2 + math.sqrt(k2**4 + 4 * k1**2)) / 2)  # |L(j w_c)| = 1
    pm = math.atan2(k2 * w_c, k1)  # pi + arg L(j w_c)
    tau = pm / w_c
    s = 1j * w_c  # the characteristic root on the axis at tau
    assert abs(s**2 + (k1 + k2 * s) * np.exp(-s * tau)) < 1e-12
    dt, horizon = 5e-3, 200.0
    cfg = RolloutConfig(
        n=2,
        controller="linear",
        dt=dt,
        steps=int(horizon / dt),
        integrator="exact",
        max_delay_steps=300,
        tail_steps=2000,
    )
    gains = make_gains(np.eye(2), [-k1, -k2], 1.0)
    sim = jax.jit(jax.vmap(lambda sc: rollout(cfg, sc)[0]))

    def decays(levels):
        scs = [make_scenario([1.0, 0.0], gains, delay_steps=int(v)) for v in levels]
        batch = jax.tree_util.tree_map(lambda *a: jnp.stack(a), *scs)
        pad = jax.tree_util.tree_map(lambda a: jnp.resize(a, (8, *a.shape[1:])), batch)
        m = sim(pad)  # one batch of 8: one compiled program for every round
        ok = (np.asarray(m.tail_max_norm) <= 0.5) & ~np.asarray(m.diverged)
        return ok[: len(levels)]

    b = bisect(decays, 0, 300, points=7, rounds=4, integer=True)
    assert b.status == "found" and b.bad - b.good == 1
    assert b.good * dt == pytest.approx(tau, rel=0.02)


def test_power_law_fit_and_homogeneity_prediction():
    eps = np.repeat([1e-6, 1e-5, 1e-4, 1e-3], 3)
    noise = np.random.default_rng(0).normal(0, 0.05, eps.size)
    fit = fit_power_law(eps, 2.0 * eps**0.75 * np.exp(noise), bootstrap=200)
    assert fit.p == pytest.approx(0.75, abs=0.03) and fit.low < 0.75 < fit.high
    np.testing.assert_allclose(predicted_exponents("noise", 3, 0.2), [1.0, 1.2 / 1.4, 1.0 / 1.4])
    np.testing.assert_allclose(predicted_exponents("delay", 3, 0.2), [7.0, 6.0, 5.0])


def test_paper_solver_refuses_gradient_search():
    cfg = RolloutConfig(n=2, controller="finite_time", solver=PaperSolver(), steps=10, tail_steps=5)
    problem = srch.Problem(cfg, (srch.initial_state_space([1.0, 1.0]),))
    base = srch.base_scenario(make_scenario([1.0, 0.0], GAINS), problem)
    with pytest.raises(NotDifferentiableError, match="random_search or cma_search"):
        srch.gradient_search(problem, base, restarts=1, iterations=1)


CONFIG = """
name: tiny
kind: worstcase
loop:
  design: {preset: paper, mu: 0.5}
  controllers: [linear]
  solvers: [{kind: paper, steps_per_update: 1}]
  dt: 0.01
  horizon: 0.2
  tail_window: 0.1
  integrator: rk4
  x0: [0.5, 0.0, 0.0]
search:
  objective: integral_norm2
  restarts: 2
  iterations: 2
  gradient_cost: 3
  studies:
    - name: x0
      x0: {radius: 0.5}
margins:
  threshold: 0.3
  delay: [0.0, 0.1]
  u_max: [0.01, 10.0]
  points: 3
  rounds: 1
exponents:
  noise: [1.0e-4, 1.0e-3]
  seeds: 1
  bootstrap: 20
"""


def _write(tmp_path, text, name="wc.yaml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_cli_runs_in_process_refuses_a_used_folder_and_resumes(tmp_path, capsys):
    cfg, out = _write(tmp_path, CONFIG), str(tmp_path / "out")
    assert main(["worstcase", cfg, "--out", out]) == 0
    table = (tmp_path / "out" / "search.csv").read_text().splitlines()
    # Remark 1's solver: the derivative-free searches only, each named in its row
    assert table[0].startswith("study,controller,solver,search") and len(table) == 3
    assert [r.split(",")[3] for r in table[1:]] == ["random", "cma"]
    for name in ("report.md", "config.resolved.yaml", "curves.csv", "plots/budget_x0.png"):
        assert (tmp_path / "out" / name).exists()
    margins = (tmp_path / "out" / "margins.csv").read_text().splitlines()
    assert [r.split(",")[2] for r in margins[1:]] == ["delay", "saturation u_max"]
    assert "x3" in (tmp_path / "out" / "exponents.csv").read_text()
    assert main(["worstcase", cfg, "--out", out]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["worstcase", cfg, "--out", out, "--resume"]) == 0
    assert "kept from the earlier run" in capsys.readouterr().out
    assert (tmp_path / "out" / "search.csv").read_text().splitlines() == table


@pytest.mark.parametrize(
    "change, key",
    [
        ("search.restarts=0", "search.restarts"),
        ("search.studies.0.x0.radius=-1", "search.studies[0].x0.radius"),
        ("search.objective=max_abs_u", "search.objective"),
        ("loop.controllers=[sliding]", "loop.controllers[0]"),
    ],
)
def test_bad_config_exits_2_naming_the_key(tmp_path, capsys, change, key):
    assert main(["worstcase", _write(tmp_path, CONFIG), "--set", change]) == 2
    assert key in capsys.readouterr().err


def test_cross_field_errors_name_the_key(tmp_path, capsys):
    bad = CONFIG.replace(
        "x0: {radius: 0.5}", "noise: {bound: linf, level: 1.0e-3, sample_time: 0.015}"
    )
    assert main(["worstcase", _write(tmp_path, bad)]) == 2
    err = capsys.readouterr().err
    assert "search.studies.0.noise.sample_time" in err and "multiple of loop.dt" in err
    sweep = "grid: {seeds: 2}\ncontrollers: [linear]\n"
    assert main(["worstcase", _write(tmp_path, sweep, "s.yaml")]) == 2
    assert "this is a sweep config" in capsys.readouterr().err


@pytest.mark.parametrize(
    "change, changed",
    [
        ("loop.dt=0.005", {"x0", "y0", "margins", "exponents"}),
        ("loop.v_min=1.0e-5", {"x0", "y0", "margins", "exponents"}),
        ("search.restarts=3", {"x0", "y0"}),
        ("search.objective=time_above_eps", {"x0", "y0"}),
        ("search.studies.1.x0.radius=0.25", {"y0"}),
        ("margins.threshold=0.2", {"margins"}),
        ("exponents.seeds=2", {"exponents"}),
        ("loop.integral=true", {"x0", "y0", "margins", "exponents"}),
        ("loop.integral=false", set()),  # the default: a config without the key keeps its parts
        ("name=renamed", set()),
    ],
)
def test_resume_recomputes_exactly_the_units_a_changed_value_affects(tmp_path, change, changed):
    from hyperjax.studies.worstcase.study import config_hash, load_worstcase_config

    two = CONFIG.replace(
        "      x0: {radius: 0.5}\n",
        "      x0: {radius: 0.5}\n    - name: y0\n      x0: {radius: 1.0}\n",
    )
    path = _write(tmp_path, two)
    units = {"x0": ("study", "x0"), "y0": ("study", "y0"), "margins": ("margins",)}
    units["exponents"] = ("exponents",)
    before = load_worstcase_config(path)
    after = load_worstcase_config(path, [change])
    moved = {k for k, u in units.items() if config_hash(before, u) != config_hash(after, u)}
    assert moved == changed


def test_a_loop_that_never_converges_is_said_not_to_be_trusted(tmp_path):
    """Shrunk to 8 steps, the unperturbed loop misses the threshold: a warning names it (and the
    report carries it); at the full horizon with a loose threshold there is none."""
    from hyperjax.studies.worstcase.study import (
        _Loop,
        load_worstcase_config,
        unperturbed_warnings,
    )

    path = _write(tmp_path, CONFIG)
    shrunk = ["loop.horizon=0.08", "loop.tail_window=0.04", "margins.delay=[0.0, 0.05]"]
    short = load_worstcase_config(path, [*shrunk, "exponents.trace_every=2"])
    loop = _Loop(short, "linear", short.loop.solvers[0])
    (warning,) = unperturbed_warnings(loop)
    assert "does not reach the convergence threshold 0.3" in warning and "linear" in warning
    loose = load_worstcase_config(path, ["margins.threshold=10.0"])
    assert unperturbed_warnings(_Loop(loose, "linear", loose.loop.solvers[0])) == []


def test_uncertainty_scale_zero_is_the_nominal_input_gain_for_any_range():
    """The input-gain range [1.2, 1.6] is not symmetric about 1: scale 0 gives the nominal
    gain 1 (it gave the middle, 1.4), scale 1 spans the range, scale 0.5 half-way to it."""
    from hyperjax.design.presets import PAPER_K, PAPER_P

    g = make_gains(PAPER_P, PAPER_K, 0.5)
    space = srch.uncertainty_space(np.full((3, 3), 0.1), (1.2, 1.6))
    base = make_scenario([1.0, 0.0, 0.0], g)
    for scale, lo, hi in ((0.0, 1.0, 1.0), (1.0, 1.2, 1.6), (0.5, 1.1, 1.3)):
        sc = base._replace(params={**base.params, srch.UNCERTAINTY_SCALE: jnp.asarray(scale)})
        gains_at = [
            float(space.apply(sc, jnp.full(10, u)).params["input_gain"]) for u in (-1.0, 1.0)
        ]
        np.testing.assert_allclose(gains_at, [lo, hi], rtol=1e-15)


def test_margins_say_what_they_measure_with_the_linear_check_beside():
    """The committed worst-case loops: exact V gives amplitude-threshold delay margins; HE with
    Remark 1's floor needs l = 17.5 at |x| = 0.01 along x0 above rho(1e-6) = 14.36, so its
    delay margin is the floored linear loop's stability margin, whose closed form is the
    nominal phase margin 53.97 deg at 3.637 rad/s (0.259 s) over rho^mu = 1.704: 0.152 s; FT's
    floor 1/Vmin = 1e6 is not reached above the threshold."""
    from hyperjax.analysis.margins import floor_level, level_at, linear_delay_margin
    from hyperjax.core.plant import chain_matrices
    from hyperjax.design.presets import PAPER_K
    from hyperjax.studies.worstcase import study as wc

    A, B = chain_matrices(3)
    nominal = linear_delay_margin(A, B, PAPER_K)
    assert math.degrees(nominal.phase_margin) == pytest.approx(53.968, abs=1e-3)
    assert nominal.crossover == pytest.approx(3.6372, abs=1e-4)
    assert nominal.tau == pytest.approx(0.25897, abs=1e-5)
    # the closed form against the characteristic equation det(sI - A - B K e^(-s tau)) = 0
    s = 1j * nominal.crossover
    char = s * np.eye(3) - A - np.outer(B, PAPER_K) * np.exp(-s * nominal.tau)
    assert abs(np.linalg.det(char)) < 1e-9
    assert floor_level("hyperexponential", 1e-6) == pytest.approx(14.3568, abs=1e-4)
    assert floor_level("finite_time", 1e-6) == 1e6
    cfg = wc.load_worstcase_config(Path(__file__).resolve().parents[1] / "configs/worstcase.yaml")
    rows = {}
    for controller in cfg.loop.controllers:
        for spec in cfg.loop.solvers:
            loop = wc._Loop(cfg, controller, spec)
            rows[(controller, spec.kind)] = wc._delay_meaning(loop)
    he = rows[("hyperexponential", "paper")]
    assert he["kind"] == "stability (floored linear loop)"
    assert he["level_at_threshold"] == pytest.approx(17.49, abs=0.01)
    assert he["linear_check_s"] == pytest.approx(0.15200, abs=1e-4)
    assert level_at(np.asarray(loop.gains.P), [1.4, 1.2, 1.0], [0.01, 0, 0]) == pytest.approx(
        he["level_at_threshold"]
    )
    for key in (("finite_time", "exact"), ("finite_time", "paper"), ("hyperexponential", "exact")):
        assert rows[key]["kind"] == "amplitude threshold" and math.isnan(
            rows[key]["linear_check_s"]
        )


def test_integral_action_reaches_every_worst_case_loop(tmp_path):
    """loop.integral: true gives every study, margin and exponent program the PI law: the
    loop's rollouts equal a direct PI rollout of the same settings bit for bit and differ from
    the proportional ones."""
    from hyperjax.engine.batch import simulate
    from hyperjax.studies.worstcase.study import _Loop, _robust_config, load_worstcase_config

    path = _write(tmp_path, CONFIG.replace("controllers: [linear]", "controllers: [finite_time]"))
    loops = {}
    for on in (False, True):
        cfg = load_worstcase_config(path, [f"loop.integral={str(on).lower()}"])
        loops[on] = _Loop(cfg, "finite_time", cfg.loop.solvers[0])
    rc = _robust_config(loops[True], max_delay=1)
    assert rc.integral and not _robust_config(loops[False], max_delay=1).integral
    batch = jax.tree_util.tree_map(lambda a: a[None], loops[True].scenario(input_disturbance=0.2))
    direct = RolloutConfig(
        n=3,
        controller="finite_time",
        solver=loops[True].solver,
        dt=0.01,
        steps=20,
        integrator="rk4",
        eps=rc.eps,
        tail_steps=10,
        integral=True,
        channels=("input_disturbance",),
    )
    via_loop = loops[True].rollout_config(channels=("input_disturbance",))
    a, b = simulate(direct, batch)[0], simulate(via_loop, batch)[0]
    assert float(a.integral_norm2[0]) == float(b.integral_norm2[0])
    p_loop = loops[False].rollout_config(channels=("input_disturbance",))
    assert float(simulate(p_loop, batch)[0].integral_norm2[0]) != float(a.integral_norm2[0])


OBSERVED = (
    CONFIG.replace("controllers: [linear]", "controllers: [finite_time]")
    .replace("solvers: [{kind: paper, steps_per_update: 1}]", "solvers: [{kind: exact}]")
    .replace(
        "  x0: [0.5, 0.0, 0.0]\n",
        "  x0: [0.5, 0.0, 0.0]\n  observer: {kind: luenberger, rate: 3, update: exact}\n"
        "  output: [[1, 0, 0]]\n",
    )
    .replace(
        "    - name: x0\n      x0: {radius: 0.5}\n",
        "    - name: noise\n      noise: {bound: linf, level: 1.0e-3, sample_time: 0.02}\n",
    )
)


def test_an_observer_reaches_every_worst_case_loop(tmp_path):
    """loop.observer feeds the controller the estimate from y = C x in every program: the
    worst-noise space has one component per measured output (p = 1 here), the loop's rollout
    equals a direct output-feedback rollout bit for bit, and the exponents are 'not
    applicable' (the predictions are state feedback's) but for the linear law with a Luenberger
    observer (a linear loop); an observer without C is refused."""
    from hyperjax.design.observers import design_observer
    from hyperjax.engine.batch import simulate
    from hyperjax.engine.estimators import Observer
    from hyperjax.studies.worstcase.study import (
        _Loop,
        _Observed,
        _regime,
        load_worstcase_config,
        study_problem,
    )

    path = _write(tmp_path, OBSERVED)
    cfg = load_worstcase_config(path)
    loop = _Loop(cfg, "finite_time", cfg.loop.solvers[0])
    problem, _ = study_problem(loop, cfg.search.studies[0])
    assert [s.shape for s in problem.spaces] == [(10, 1)]
    C = np.array([[1.0, 0.0, 0.0]])
    direct = RolloutConfig(
        n=3,
        controller="finite_time",
        solver=loop.solver,
        dt=0.01,
        steps=20,
        integrator="rk4",
        eps=(cfg.search.eps,),
        tail_steps=10,
        plant=chain(3).with_output(C),
        estimator=Observer(design_observer(chain(3).A, C, "luenberger", rate=3.0), "exact"),
    )
    batch = jax.tree_util.tree_map(lambda a: a[None], loop.scenario())
    a, b = simulate(direct, batch)[0], simulate(loop.rollout_config(), batch)[0]
    assert float(a.integral_norm2[0]) == float(b.integral_norm2[0])
    state_cfg = load_worstcase_config(_write(tmp_path, CONFIG, "s.yaml"))
    state = _Loop(state_cfg, "finite_time", cfg.loop.solvers[0])
    assert float(simulate(state.rollout_config(), batch)[0].integral_norm2[0]) != float(
        a.integral_norm2[0]
    )
    # the exponents' regime: no prediction with an observer, the linear one for a linear loop
    noisy = _Observed(
        "noise",
        np.array([1e-4, 1e-3]),
        {"max": np.full((2, 3), 1e-3), "rms": np.full((2, 3), 1e-3)},
        np.array([True, True]),
        hold=0.02,
    )
    regime = _regime(loop, noisy)
    assert regime.kind is None and regime.label == "not applicable"
    assert "output feedback (luenberger exact observer)" in regime.why
    assert _regime(_Loop(cfg, "linear", cfg.loop.solvers[0]), noisy).kind == "linear"
    no_c = OBSERVED.replace("  output: [[1, 0, 0]]\n", "")
    assert main(["worstcase", _write(tmp_path, no_c, "noc.yaml")]) == 2


def _search_row(study, controller, solver, search, worst, to_worst, to_other, grad_cost):
    return {
        "study": study,
        "controller": controller,
        "solver": solver,
        "search": search,
        "gradient_cost": grad_cost,
        "worst_value": worst,
        "tail_max_norm_at_worst": worst,
        "typical_value": worst / 2,
        "budget_rollouts": 976.0,
        "rollouts_to_worst": to_worst,
        "rollouts_to_other_worst": to_other,
        "restart_median": worst,
        "restart_min": worst,
    }


def _margin_row(controller, solver, margin, value, status, kind, at, floor, check):
    return {
        "controller": controller,
        "solver": solver,
        "margin": margin,
        "unit": "s" if margin == "delay" else "",
        "value": value,
        "bracket_low": value,
        "bracket_high": value,
        "status": status,
        "rollouts": 17,
        "search": "rollouts at each delay",
        "kind": kind,
        "level_at_threshold": at,
        "floor_level": floor,
        "linear_check_s": check,
    }


def test_worstcase_report_says_why_a_number_is_missing(tmp_path):
    """report.md printed "nan" for the cost ratio of the paper-solver searches (random never
    reached CMA-ES's worst, so no ratio exists), for the gradient cost of searches without a
    gradient and for the margins columns a row has no use for; and "yes" for a prediction
    that only the widening to drifting local slopes held. Each now says why."""
    from hyperjax.studies.worstcase import study as wc
    from hyperjax.studies.worstcase.report import write_outputs

    nan = math.nan
    cfg = wc.load_worstcase_config(Path(__file__).resolve().parents[1] / "configs/worstcase.yaml")
    search = pd.DataFrame(
        [
            _search_row("noise", "finite_time", "exact", "gradient", 0.019, 168, 99, 3.0),
            _search_row("noise", "finite_time", "exact", "random", 0.017, 512, math.inf, nan),
            _search_row(
                "noise", "finite_time", "paper(steps=1)", "random", 0.017, 512, math.inf, nan
            ),
            _search_row("noise", "finite_time", "paper(steps=1)", "cma", 0.018, 918, 385, nan),
        ]
    )
    curves = pd.DataFrame(
        [
            {
                "study": "noise",
                "controller": "finite_time",
                "solver": s,
                "search": m,
                "rollouts": c,
                "worst_so_far": 0.01 + c * 1e-5,
            }
            for s, ms in (("exact", ("gradient", "random")), ("paper(steps=1)", ("random", "cma")))
            for m in ms
            for c in (16.0, 976.0)
        ]
    )
    t = [0.0, 1.0, 2.0]
    trajectories = {
        ("noise", "finite_time", s): {"t": t, **{m: [0.5, 0.1, 0.01] for m in (*ms, "typical")}}
        for s, ms in (("exact", ("gradient", "random")), ("paper(steps=1)", ("random", "cma")))
    }
    margins = pd.DataFrame(
        [
            _margin_row(
                "finite_time",
                "exact",
                "delay",
                0.092,
                "found",
                "amplitude threshold",
                17.5,
                nan,
                nan,
            ),
            _margin_row(
                "finite_time",
                "paper(steps=1)",
                "delay",
                0.092,
                "found",
                "amplitude threshold",
                17.5,
                1e6,
                nan,
            ),
            _margin_row(
                "hyperexponential",
                "paper(steps=1)",
                "delay",
                0.144,
                "found",
                "stability (floored linear loop)",
                17.5,
                14.4,
                0.152,
            ),
            _margin_row(
                "finite_time",
                "exact",
                "saturation u_max",
                0.365,
                "found",
                "threshold test",
                nan,
                nan,
                nan,
            ),
            _margin_row(
                "finite_time",
                "exact",
                "uncertainty box scale",
                nan,
                "none",
                "threshold test",
                nan,
                nan,
                nan,
            ),
        ]
    )
    exps = pd.DataFrame(
        [
            {
                "controller": "finite_time",
                "solver": "exact",
                "axis": "sampling_period_zoh",
                "fit": "tail max vs h",
                "component": f"x{i + 1}",
                "p": p,
                "p_low": lo,
                "p_high": hi,
                "local_slopes": slopes,
                "log_c": 0.0,
                "points": 8,
                "regime": "homogeneous",
                "predicted": pred,
                "inside": inside,
                "levels": "0.004;0.064",
            }
            for i, (p, lo, hi, slopes, pred, inside) in enumerate(
                [
                    (7.0, 7.0, 7.0, "7 7 7 7 7 7 7", 7.0, "yes"),
                    (13.8, 5.71, 50.6, "50.6 5.71 6.41 6 6 6 6", 6.0, "indeterminate"),
                    (nan, nan, nan, "", 5.0, "indeterminate"),
                ]
            )
        ]
    )
    raw = [
        {
            "controller": "finite_time",
            "solver": "exact",
            "_raw": "sampling_period_zoh",
            "levels": [0.004, 0.064],
            "tail_max": [[1e-17, 1e-16, 1e-15], [1e-9, 1e-8, 1e-7]],
        }
    ]
    tables = {"search": search, "curves": curves, "margins": margins, "exponents": exps}
    write_outputs(cfg, tmp_path, tables, trajectories, raw)
    text = (tmp_path / "report.md").read_text()
    assert not re.search(r"\bnan\b", text), re.search(r".*\bnan\b.*", text).group(0)
    summary = [line for line in text.splitlines() if line.startswith("| noise | finite_time")]
    assert summary[0].endswith("| 1.118 | 5.172 |")  # 512 / 99: the ratio where one exists
    assert summary[1].endswith("| n/a: random never reached cma's worst |")
    rows = text.splitlines()
    assert sum(line.endswith("| n/a: no gradient |") for line in rows) == 3
    margin_rows = [line for line in rows if "| found |" in line or "| none |" in line]
    assert margin_rows[0].endswith("| 17.5 | n/a: exact V, no floor | n/a: exact V, no floor |")
    assert margin_rows[1].endswith("| 17.5 | 1e+06 | n/a: floor not reached |")
    assert margin_rows[2].endswith("| 17.5 | 14.4 | 0.152 |")
    assert margin_rows[3].endswith("| n/a: delay only | n/a: delay only | n/a: delay only |")
    assert "| n/a: none passes | n/a: none passes | n/a: none passes | none |" in margin_rows[4]
    assert "| 6 | indeterminate |" in text and "| 7 | yes |" in text
    assert (
        "- finite_time / exact / sampling_period_zoh / tail max vs h / x2: **indeterminate**: "
        "local slopes from 5.71 to 50.6 (a spread above 0.5): not asymptotic, so p = 13.8 is "
        "not compared with the prediction 6."
    ) in text
    assert "x3: **indeterminate**: no fit" in text and "| n/a: no fit |" in text
