"""Remark 1's Vmin floor as metrics: the time V reaches Vmin, the gain left, the time spent there.

At the floor the paper solver reports V = Vmin exactly (its bracket's lower end is clamped
there), so the gain each family is left with has a closed form: l = rho(Vmin) =
ln(1 + (e - 1) / Vmin) for the hyperexponential law, l = 1 / Vmin for the finite-time one.
The metrics are checked against those closed forms, against the held ln V of a full trace, and
against the numpy reference; exact V has no floor.
"""

import math

import jax
import numpy as np
import pytest
from test_reference import scenario_row

from hyperjax.analysis.reference import reference_rollout
from hyperjax.core.ilf import make_gains
from hyperjax.core.solvers import make_solver
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.engine.batch import grid, simulate
from hyperjax.engine.rollout import RolloutConfig

# floors the paper gains (mu = 0.2) reach within the run from x0 = (0.5, 0, 0)
V_MIN = {"hyperexponential": 0.05, "finite_time": 0.25}
DT = 1e-3
STEPS = 2500


def _run(controller: str, solver: str):
    cfg = RolloutConfig(
        n=3,
        controller=controller,
        solver=make_solver(solver),
        dt=DT,
        steps=STEPS,
        tail_steps=100,
        trace_every=1,
    )
    gains = make_gains(PAPER_P, PAPER_K, 0.2)
    scen, _ = grid(x0=[[0.5, 0.0, 0.0]], gains=gains, v_min=[V_MIN[controller]])
    metrics, trace = simulate(cfg, scen)
    return cfg, scen, jax.tree_util.tree_map(lambda a: np.asarray(a)[0], (metrics, trace))


@pytest.fixture(scope="module")
def runs():
    return {
        (c, s): _run(c, s) for c in ("finite_time", "hyperexponential") for s in ("paper", "exact")
    }


@pytest.mark.parametrize(
    ("controller", "gain"),
    [
        ("hyperexponential", math.log(1.0 + (math.e - 1.0) / V_MIN["hyperexponential"])),
        ("finite_time", 1.0 / V_MIN["finite_time"]),
    ],
)
def test_floor_metrics_match_the_held_trace_and_the_closed_form_gain(runs, controller, gain):
    _, _, (m, tr) = runs[(controller, "paper")]
    at_floor = tr.log_v <= math.log(V_MIN[controller])
    assert at_floor.any(), "the run must reach the floor for this test to mean anything"
    first = int(np.argmax(at_floor))
    assert float(m.floor_time) == pytest.approx(float(tr.t[first]), rel=0, abs=1e-12)
    # XLA may divide as a product with 1 / steps: equal to the last ulp
    assert float(m.floor_fraction) == pytest.approx(at_floor.sum() / STEPS, rel=1e-15)
    assert float(m.floor_gain) == pytest.approx(gain, rel=1e-12)
    # once at the floor the held V stays there while the state keeps shrinking
    assert np.all(at_floor[first:])


def test_exact_v_has_no_floor(runs):
    for controller in ("finite_time", "hyperexponential"):
        _, _, (m, tr) = runs[(controller, "exact")]
        assert np.min(tr.log_v) < math.log(V_MIN[controller])  # exact V goes below Vmin ...
        assert math.isinf(float(m.floor_time))  # ... and no floor is reported
        assert math.isnan(float(m.floor_gain))
        assert float(m.floor_fraction) == 0.0


def test_floor_metrics_agree_with_the_reference(runs):
    for controller in ("finite_time", "hyperexponential"):
        cfg, scen, (m, _) = runs[(controller, "paper")]
        x, g, params = scenario_row(scen, 0)
        ref = reference_rollout(cfg, x, g, noise=np.zeros((STEPS, 3)), **params)
        for name in ("floor_time", "floor_gain", "floor_fraction"):
            np.testing.assert_allclose(
                float(ref[name]), float(getattr(m, name)), rtol=1e-12, err_msg=name
            )


def test_report_floor_section_counts_and_medians():
    """The sweep report's floor table: how many reach Vmin, median time, gain and fraction."""
    import pandas as pd

    from hyperjax.studies.report import _floor_section

    rows = pd.DataFrame(
        {
            "controller": ["hyperexponential"] * 4 + ["finite_time"] * 2 + ["linear"],
            "solver": ["paper"] * 6 + ["none"],
            "design": ["d"] * 7,
            "v_min": [1e-6] * 6 + [np.nan],
            "steps_per_update": pd.array([1] * 6 + [pd.NA], dtype="Int64"),
            "diverged": [False, False, True, False, False, False, False],
            "floor_time": [2.0, 4.0, 1.0, np.inf, np.inf, np.inf, np.inf],
            "floor_gain": [14.0, 16.0, 1.0, np.nan, np.nan, np.nan, np.nan],
            "floor_fraction": [0.5, 0.3, 0.9, 0.0, 0.0, 0.0, 0.0],
        }
    )
    text = "\n".join(_floor_section(rows))
    # time, gain and fraction over the 2 of 3 that reach it (over all 3 the fraction's median
    # would be 0.3, the run that never reaches it pulling it down beside their time and gain)
    assert "| HE | 1e-06 | paper (1 STEP) | 2/3 | 3 | 15 | 0.4 |" in text
    assert "| FT | 1e-06 | paper (1 STEP) | 0/2 | - | - | - |" in text
    assert "linear" not in text.split("|---|")[-1]  # no row for a controller without V
    assert _floor_section(rows[rows["solver"] == "none"]) == []
