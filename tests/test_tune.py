"""Tuning on a tiny problem: the objective goes down and every design stays certified."""

import numpy as np
import pandas as pd
import pytest
import yaml

from hyperjax.design.certify import certify
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.errors import ConfigError
from hyperjax.studies.tune import load_tune_config, run_tune


def tiny(tmp_path, **overrides):
    data = {
        "name": "tiny",
        "controller": "hyperexponential",
        "design": {"preset": "paper", "mu": 0.2},
        "parameters": ["gain_scale", "mu"],
        "scenarios": {
            "x0": [[0.5, 0.0, 0.0]],
            "seeds": [0, 1],
            "noise_power": [1e-5],
            "delay": [0.02],
            "noise_sample_time": 0.005,
            "dt": 0.005,
            "horizon": 0.5,
            "tail_window": 0.2,
        },
        "objective": {"metric": "integral_norm2", "reduce": "mean"},
        "optimizer": {"iterations": 3, "step": 0.1},
    }
    data.update(overrides)
    path = tmp_path / "tune.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_tuning_lowers_objective_and_keeps_certificate(tmp_path):
    out = tmp_path / "out"
    history = run_tune(tiny(tmp_path), out, log=lambda *_: None)
    assert len(history) >= 2
    assert history.objective.iloc[-1] < history.objective.iloc[0]
    assert history.objective.is_monotonic_decreasing
    for _, row in history.iterrows():
        K = [row.K1, row.K2, row.K3]
        assert certify(PAPER_P, K, row.mu).valid
    assert (history.finite_time_rate > 0).all() and (history.hyperexponential_rate > 0).all()
    for name in ("history.csv", "before_after.csv", "tune.png", "report.md"):
        assert (out / name).stat().st_size > 0
    table = pd.read_csv(out / "before_after.csv")
    assert set(table.tuned) == {"before", "after"}
    assert history.K1.iloc[0] == pytest.approx(PAPER_K[0])


def test_tune_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="smooth metric"):
        load_tune_config(tiny(tmp_path, objective={"metric": "max_abs_u"}))
    with pytest.raises(ConfigError, match="parameters"):
        load_tune_config(tiny(tmp_path, parameters=["gamma"]))
    with pytest.raises(ConfigError, match="cannot read the config"):
        load_tune_config(tmp_path / "missing.yaml")


def test_interrupted_tune_resumes_to_the_same_history(tmp_path, capsys, monkeypatch):
    """A Ctrl-C after the first accepted step: the folder is left as it was, the step is kept
    beside it, and --resume gives the history of an uninterrupted run, byte for byte."""
    import hyperjax.studies.tune as tune
    from hyperjax.cli import main

    config = str(tiny(tmp_path))
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert main(["tune", config, "--out", str(whole)]) == 0
    real = tune.write_atomic

    def stop_after_a_step(path, data):
        real(path, data)
        if path.name == "0001.json":
            raise KeyboardInterrupt

    monkeypatch.setattr(tune, "write_atomic", stop_after_a_step)
    assert main(["tune", config, "--out", str(cut)]) == 130
    monkeypatch.undo()
    err = capsys.readouterr().err
    assert f"{cut} is as it was before this run" in err and "its 1 finished steps" in err, err
    assert not cut.exists()
    assert main(["tune", config, "--out", str(cut)]) == 2  # the kept step: refused without a flag
    assert main(["tune", config, "--out", str(cut), "--resume"]) == 0
    assert "resume: continuing after iteration 1" in capsys.readouterr().out
    for name in ("history.csv", "before_after.csv"):
        assert (cut / name).read_bytes() == (whole / name).read_bytes(), name


def test_tune_with_integral_action_rejects_the_constant_disturbance_it_is_given(tmp_path):
    """integral: true and scenarios.input_disturbance reach the rollouts: under a constant
    d = 0.3 the PI loop's tail is the proportional loop's offset divided by more than 100 (the
    proportional loop settles where u_P = -d; the PI loop at the origin), and the tuner's
    gradient through the integrator state gives a certified, lower objective."""
    from hyperjax.engine.batch import simulate
    from hyperjax.studies.tune import build_problem

    scenarios = {
        "x0": [[0.5, 0.0, 0.0]],
        "seeds": [0],
        "noise_power": [0.0],
        "delay": [0.0],
        "input_disturbance": [0.3],
        "dt": 0.01,
        "horizon": 20.0,
        "tail_window": 2.0,
    }
    tails = {}
    for on in (False, True):
        cfg = load_tune_config(tiny(tmp_path, integral=on, scenarios=scenarios))
        rc, sc, table = build_problem(cfg)
        assert rc.integral is on and "input_disturbance" in rc.channels
        assert list(table.input_disturbance) == [0.3]
        tails[on] = float(simulate(rc, sc)[0].tail_max_norm[0])
    assert tails[True] < tails[False] / 100, tails
    short = {**scenarios, "horizon": 2.0, "tail_window": 0.5}
    path = tiny(tmp_path, integral=True, scenarios=short, optimizer={"iterations": 1, "step": 0.1})
    history = run_tune(path, tmp_path / "out", log=lambda *_: None)
    assert history.objective.iloc[-1] < history.objective.iloc[0]
    report = (tmp_path / "out" / "report.md").read_text()
    assert "with integral action" in report and "constant input disturbance [0.3]" in report


def test_tune_and_worstcase_start_from_the_upgrade_of_a_users_linear_gain(tmp_path):
    """design: {upgrade: {K: ...}} in tune and worstcase: the chain's upgraded ILF law keeps
    the user's K (u = K x on the unit level set) with the upgrade's certified P, in both."""
    from hyperjax.studies.tune import _design, build_problem
    from hyperjax.studies.worstcase.study import _Loop, load_worstcase_config

    K = [[-1.0, -3.0, -3.0]]  # the chain's poles at -1 (triple)
    design = {"upgrade": {"K": K}, "mu": 0.5}
    cfg = load_tune_config(tiny(tmp_path, design=design))
    _, sc, _ = build_problem(cfg)
    assert _design(cfg).name.startswith("upgrade")
    assert list(map(float, sc.gains.K[0])) == K[0]
    assert certify(_design(cfg).P, K[0], 0.5).valid
    wc = tmp_path / "wc.yaml"
    wc.write_text(
        yaml.safe_dump(
            {
                "kind": "worstcase",
                "loop": {"design": design, "controllers": ["hyperexponential"], "x0": [0.5, 0, 0]},
                "search": {"restarts": 1, "iterations": 1, "studies": [{"name": "x0", "x0": {}}]},
            }
        )
    )
    wcfg = load_worstcase_config(wc, ["search.studies.0.x0.radius=0.5"])
    loop = _Loop(wcfg, "hyperexponential", wcfg.loop.solvers[0])
    assert list(map(float, loop.gains.K)) == K[0]
    np.testing.assert_array_equal(np.asarray(loop.gains.P), _design(cfg).P)


def test_tune_feeds_the_controller_an_observer_of_the_output(tmp_path):
    """observer + output: the tuned loop is fed a Luenberger observer of y = x1 (exact update):
    its rollouts are those of a direct RolloutConfig with that estimator, the estimate starts at
    0 so the loop differs from state feedback, a tuning step lowers the objective, and an
    observer without C is refused."""
    from hyperjax.engine.batch import simulate
    from hyperjax.studies.tune import build_problem

    observer = {"kind": "luenberger", "rate": 3.0, "update": "exact"}
    scenarios = {
        "x0": [[0.5, 0.0, 0.0]],
        "seeds": [0],
        "noise_power": [1e-8],
        "noise_sample_time": 0.01,
        "delay": [0.0],
        "dt": 0.01,
        "horizon": 2.0,
        "tail_window": 0.5,
    }
    path = tiny(tmp_path, observer=observer, output=[[1.0, 0.0, 0.0]], scenarios=scenarios)
    cfg = load_tune_config(path)
    rc, sc, _ = build_problem(cfg)
    assert rc.estimator.observes and rc.plant.p == 1
    observed = simulate(rc, sc)[0]
    (tmp_path / "state").mkdir()
    state = load_tune_config(tiny(tmp_path / "state", scenarios=scenarios))
    fed_state = simulate(*build_problem(state)[:2])[0]
    assert float(observed.integral_norm2[0]) != float(fed_state.integral_norm2[0])
    history = run_tune(path, tmp_path / "out", log=lambda *_: None)
    assert history.objective.iloc[-1] < history.objective.iloc[0]
    assert "luenberger exact observer of y = C x" in (tmp_path / "out" / "report.md").read_text()
    with pytest.raises(ConfigError, match="give output"):
        load_tune_config(tiny(tmp_path, observer=observer))
