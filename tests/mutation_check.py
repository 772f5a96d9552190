#!/usr/bin/env python
"""Mutation check: plant realistic one-line bugs, one at a time, and see which tests catch them.

A script, not a test module (pytest collects test_*.py only, and nothing here is named test_*):

    python tests/mutation_check.py                 # every mutant; prints a table and the score
    python tests/mutation_check.py --list          # the mutants, their files and test selections
    python tests/mutation_check.py --check         # only whether each mutant still applies
                                                   # (and is valid Python once applied)
    python tests/mutation_check.py --only NAME     # one mutant (repeat, or a glob: 'noise_*')
    python tests/mutation_check.py --all-failures  # run each selection in full (no -x) and list
                                                   # every failing test (the planted-bug matrix)
    python tests/mutation_check.py --only NAME --tests tests/test_x.py  # another selection

The repository's ``hyperjax/``, ``tests/``, ``configs/`` and ``pyproject.toml`` (and, for
the tests that read them, ``README.md``, ``docs/``, ``sweeps/``) are copied once into a
temporary folder (without __pycache__; bytecode is not written there, so a mutated
source is never shadowed by a stale .pyc). Each mutant is one (file, old, new) replacement:
``old`` must occur exactly once in the pristine file, otherwise the mutant is reported as
'not applicable' (stale: the code moved on) instead of silently passing. The mutated copy is
tested with ``python -m pytest -x -q -p no:xdist -o addopts= SELECTION`` run inside the copy
with PYTHONPATH set to it, so the copy's hyperjax is the one imported (checked before the
run). Before the mutants, the union of all selections runs once on the unmutated copy: tests
that already fail there are deselected for every mutant (and listed), so a failure that is not
the mutant's never counts as a catch.

Statuses: caught (a selected test failed), survived (all selected tests passed), timeout
(counted as caught: a hang is detected), error (pytest could not run the selection: counted
as caught, flagged), not applicable (old text not found exactly once; excluded from the score).
Score = caught / (caught + survived).
"""

from __future__ import annotations

import argparse
import dataclasses
import fnmatch
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COPIED = ("hyperjax", "tests", "configs", "pyproject.toml")
# also copied when present: small files some tests read (the README's examples, run_all.py)
EXTRA = ("README.md", "docs", "sweeps")


@dataclass(frozen=True)
class Mutant:
    """One planted bug: replace ``old`` (exactly once in ``file``) by ``new``."""

    name: str
    file: str
    old: str
    new: str
    tests: tuple[str, ...]
    what: str


# ------------------------------------------------------------------ test selections

NS = "tests/test_noise_streams.py"
GS = "tests/test_integrators_gain_scale.py"
CH = "tests/test_channels.py"
RO = "tests/test_rollout.py"
SO = "tests/test_solvers.py"
CT = "tests/test_controllers.py"
LY = "tests/test_lyapunov.py"
PL = "tests/test_plant.py"
PO = "tests/test_plant_object.py"
CE = "tests/test_certify.py"
CF = "tests/test_config.py"
SW = "tests/test_sweep.py"
RF = "tests/test_reference.py"
IA = "tests/test_integral.py"
IA_BRANCHES = f"{IA}::test_integrand_agrees_with_the_reference_on_every_branch"
IA_REFERENCE = f"{IA}::test_reference_agrees_with_integral_action"
IA_REJECTS = f"{IA}::test_integral_action_rejects_a_constant_matched_disturbance"
OB = "tests/test_observers.py"
OB_REFERENCE = f"{OB}::test_observer_in_the_loop_matches_the_numpy_reference"


def ref_matrix(*ids: str) -> tuple[str, ...]:
    return tuple(f"{RF}::test_matrix_matches_jax[{i}]" for i in ids)


REF_METRICS = ref_matrix(
    "hyperexponential-euler-lyapunov-exact",
    "finite_time-euler-zoh-paper",
    "linear-rk4-lyapunov-exact",
)
SWEEP_TABLES = (
    f"{SW}::test_summary_excludes_diverged_from_statistics",
    f"{SW}::test_degradation_relative_and_he_over_ft",
    f"{SW}::test_steps_per_update_baseline_is_the_largest",
    "tests/test_stats.py",  # hand-made frames: baselines, p90, diverged excluded (4 s)
)
CHANNEL_FILE = (CH,)

C = "hyperjax/engine/channels.py"
R = "hyperjax/engine/rollout.py"
IG = "hyperjax/engine/integrators.py"
IM = "hyperjax/engine/implementations.py"
TI = "tests/test_implementations.py"
ME = "hyperjax/engine/metrics.py"
ES = "hyperjax/engine/estimators.py"
OD = "hyperjax/design/observers.py"
S = "hyperjax/core/solvers.py"
I = "hyperjax/core/ilf.py"  # noqa: E741
CO = "hyperjax/core/controllers.py"
P = "hyperjax/core/plant.py"
A = "hyperjax/engine/axes.py"
ST = "hyperjax/studies/stats.py"
CG = "hyperjax/studies/config.py"
CR = "hyperjax/design/certify.py"
LV = "hyperjax/design/lyapunov.py"
B = "hyperjax/engine/batch.py"
PI = "hyperjax/core/integral.py"
WS = "hyperjax/studies/worstcase/search.py"
WST = "hyperjax/studies/worstcase/study.py"
MG = "hyperjax/analysis/margins.py"
LM = "hyperjax/design/lmi.py"
KA = "tests/test_known_answers.py"
WC = "tests/test_worstcase.py"
LT = "tests/test_lmi.py"
CN = "hyperjax/core/canonical.py"
RA = "hyperjax/analysis/rates/fits.py"
SWP = "hyperjax/studies/sweep.py"
KA2 = "tests/test_known_answers_core.py"

# ------------------------------------------------------------------ the mutants

MUTANTS: tuple[Mutant, ...] = (
    # ---- the five named by the audit
    Mutant(
        "noise_seed_half",
        C,
        "return (jax.random.PRNGKey(sc.seed), std)",
        "return (jax.random.PRNGKey(sc.seed // 2), std)",
        (NS,),
        "measurement noise keyed by PRNGKey(seed // 2): seeds 2m and 2m+1 share a stream",
    ),
    Mutant(
        "noise_seed_shifted_copies",
        C,
        'key, k, sc.params["noise_hold_steps"], shape, ctx.dtype',
        "jax.random.PRNGKey(0), k + sc.seed * "
        'sc.params["noise_hold_steps"], sc.params["noise_hold_steps"], shape, ctx.dtype',
        (NS,),
        "every seed's noise is one stream shifted by seed blocks",
    ),
    Mutant(
        "noise_components_identical",
        C,
        "draw = jax.random.normal(block_key, shape, dtype=jnp.result_type(float))",
        "draw = jnp.broadcast_to(jax.random.normal(block_key, (), dtype=jnp.result_type(float)),"
        " shape)",
        (NS,),
        "one draw broadcast to all n noise components",
    ),
    Mutant(
        "exact_noise_ignores_gain_scale",
        IG,
        "c = fold_sum(bk * dilate(noise, level.s, level.w)[None, :])",
        "c = fold_sum(bk / gains.gain_scale * dilate(noise, level.s, level.w)[None, :])",
        (GS,),
        "exact frozen-loop step: the noise forcing uses K, not gain_scale K",
    ),
    Mutant(
        "lyapunov_c6_rho_power_mu",
        LV,
        "rho ** (1.0 + gains.mu)",
        "rho**gains.mu",
        (LY,),
        "C6's right-hand side with rho^mu instead of rho^(1 + mu)",
    ),
    # ---- channels.py: the noise model (the planted bugs of test_noise_streams.py)
    Mutant(
        "noise_block_not_folded",
        C,
        "jax.random.fold_in(key, k // hold)",
        "jax.random.fold_in(key, 0)",
        (NS,),
        "block index not folded in: one draw for the whole horizon",
    ),
    Mutant(
        "noise_block_shifted_by_seed",
        C,
        'key, k, sc.params["noise_hold_steps"], shape, ctx.dtype',
        "key, k + sc.seed * sc.params["
        '"noise_hold_steps"], sc.params["noise_hold_steps"], shape, ctx.dtype',
        (NS,),
        "block index k // hold + seed (keys still per seed)",
    ),
    Mutant(
        "noise_variance_p",
        C,
        'std = jnp.sqrt(sc.params["noise_power"] / (sc.params["noise_hold_steps"] * ctx.dt))',
        'std = jnp.sqrt(sc.params["noise_power"])',
        (NS,),
        "variance p instead of p / t_c",
    ),
    Mutant(
        "noise_variance_ignores_hold",
        C,
        'std = jnp.sqrt(sc.params["noise_power"] / (sc.params["noise_hold_steps"] * ctx.dt))',
        'std = jnp.sqrt(sc.params["noise_power"] / ctx.dt)',
        (NS,),
        "variance p / dt: t_c taken as dt whatever the hold",
    ),
    Mutant(
        "noise_hold_plus_one",
        C,
        "jax.random.fold_in(key, k // hold)",
        "jax.random.fold_in(key, k // (hold + 1))",
        (NS,),
        "held one step too long",
    ),
    Mutant(
        "noise_hold_phase",
        C,
        "jax.random.fold_in(key, k // hold)",
        "jax.random.fold_in(key, (k + 1) // hold)",
        (NS,),
        "block boundaries one step early (first block hold - 1 steps)",
    ),
    Mutant(
        "disturbance_key_unsalted",
        C,
        "key = jax.random.fold_in(jax.random.PRNGKey(sc.seed), jnp.uint32(self.salt))",
        "key = jax.random.PRNGKey(sc.seed)",
        (NS,),
        "disturbance noise drawn from the measurement noise's key",
    ),
    Mutant(
        "disturbance_salts_equal",
        C,
        "_SALT_STATE_DISTURBANCE = 0xFFFFFFFD",
        "_SALT_STATE_DISTURBANCE = 0xFFFFFFFE",
        (NS,),
        "input and state disturbances share one noise stream",
    ),
    Mutant(
        "disturbance_variance_ignores_hold",
        C,
        'std = jnp.sqrt(p[f"{name}_noise_power"] / (p[f"{name}_noise_hold_steps"] * ctx.dt))',
        'std = jnp.sqrt(p[f"{name}_noise_power"] / ctx.dt)',
        (NS,),
        "disturbance noise variance p / dt whatever its hold",
    ),
    # ---- channels.py: the other channels
    Mutant(
        "disturbance_at_step_start",
        C,
        "t = (k + 0.5) * ctx.dt",
        "t = k * ctx.dt",
        (f"{CH}::test_sinusoidal_disturbance_steady_state_amplitude",),
        "the sinusoid evaluated at the start of the step, not its middle",
    ),
    Mutant(
        "input_disturbance_sign",
        C,
        "return signal._replace(d=signal.d + d), state",
        "return signal._replace(d=signal.d - d), state",
        (f"{CH}::test_constant_matched_disturbance_settles_at_closed_form",),
        "matched disturbance subtracted",
    ),
    Mutant(
        "state_disturbance_direction_ignored",
        C,
        'signal._replace(w=signal.w + sc.params["state_disturbance_direction"] * w)',
        "signal._replace(w=signal.w + w)",
        (f"{CH}::test_state_disturbance_with_direction_settles_at_closed_form",),
        "state disturbance pushed along every axis",
    ),
    Mutant(
        "noise_weights_ignored",
        C,
        "noise = (std * weights) * block_normal(",
        "noise = std * block_normal(",
        ("tests/test_vector_axes.py::test_weighted_noise_is_the_same_stream_times_the_weights",),
        "per-output noise weights dropped",
    ),
    Mutant(
        "vector_levels_first_only",
        B,
        "params[leaf] = as_leaf(leaf, np.array(table[leaf].tolist(), dtype=np.float64))",
        "params[leaf] = as_leaf(leaf, np.array([table[leaf][0]] * m, dtype=np.float64))",
        (
            "tests/test_vector_axes.py::"
            "test_every_direction_level_settles_at_its_closed_form_in_one_program",
        ),
        "every trajectory given the first level of a vector axis",
    ),
    Mutant(
        "quantizer_floor",
        C,
        "return jnp.where(q > 0, safe * jnp.round(v / safe), v)",
        "return jnp.where(q > 0, safe * jnp.floor(v / safe), v)",
        (f"{CH}::test_control_and_measurement_quantisers_are_on_the_lattice",),
        "quantiser truncates instead of rounding (error up to q)",
    ),
    Mutant(
        "saturation_one_sided",
        C,
        "return jnp.clip(signal, -u_max, u_max), state",
        "return jnp.minimum(signal, u_max), state",
        (f"{CH}::test_saturation_bounds_applied_control_and_is_neutral_above_max",),
        "saturation clips the upper side only",
    ),
    Mutant(
        "delay_off_by_one",
        C,
        "return jnp.where(k >= d, buffer[(k - d) % depth], 0.0), buffer",
        "return jnp.where(k > d, buffer[(k - d) % depth], 0.0), buffer",
        (GS, f"{RO}::test_delay_shifts_applied_control"),
        "the delayed control starts one step late",
    ),
    Mutant(
        "actuator_lag_mean_is_end_value",
        C,
        "mean = signal + transient * (-jnp.expm1(-ratio) / ratio)",
        "mean = signal + transient * decay",
        (f"{CH}::test_actuator_lag_is_exact_over_the_step_and_first_order_in_tau",),
        "the plant gets the lag's end value instead of its mean over the step",
    ),
    Mutant(
        "actuator_lag_transient_dropped",
        C,
        "jnp.where(lagged, end, signal), jnp.where(lagged, transient, zero)",
        "jnp.where(lagged, end, signal), zero",
        (f"{CH}::test_actuator_lag_plant_is_the_augmented_exponential",),
        "the plant gets the lag's step mean held (second order) instead of plant plus lag exact",
    ),
    Mutant(
        "jitter_sample_late",
        C,
        "is_sample = k >= next_k",
        "is_sample = k > next_k",
        (f"{CH}::test_sampling_jitter_intervals_statistics_and_determinism",),
        "jittered update instants one step late (intervals one step longer)",
    ),
    Mutant(
        "periodic_sampling_phase",
        C,
        "return (k % h) == 0, state",
        "return ((k + 1) % h) == 0, state",
        (GS, f"{RO}::test_delay_shifts_applied_control"),
        "periodic updates at the end of each period (no update at k = 0)",
    ),
    Mutant(
        "uncertainty_input_gain_ignored",
        C,
        'return (A + sc.params["delta_A"], B * sc.params["input_gain"]), state',
        'return (A + sc.params["delta_A"], B), state',
        (f"{CH}::test_model_uncertainty_neutral_input_gain_and_exact_perturbed_plant",),
        "input-gain uncertainty not applied",
    ),
    # ---- implementations.py (written before looking at the tests' coverage)
    Mutant(
        "resolvent_sign",
        IM,
        "mat = jnp.where(big, scale * eye - M, eye - scale * M)",
        "mat = jnp.where(big, scale * eye - M, eye + scale * M)",
        (f"{TI}::test_linear_law_equals_the_closed_form",),
        "(I + tau M)^-1 instead of (I - tau M)^-1 for tau <= 1",
    ),
    Mutant(
        "resolvent_large_tau_scale",
        IM,
        "return solve_small(mat, v), jnp.where(big, sigma, 0.0)",
        "return solve_small(mat, v), jnp.where(big, 0.0, 0.0)",
        (f"{TI}::test_implicit_level_equation_holds_over_30_decades",),
        "the 1 / tau factor of a large tau dropped",
    ),
    Mutant(
        "solve_without_pivoting",
        IM,
        "p = jnp.argmax(jnp.where(idx >= j, jnp.abs(a[:, j]), -1.0))",
        "p = jnp.asarray(j)",
        (f"{TI}::test_solve_small_matches_numpy_with_pivoting",),
        "Gaussian elimination without row exchanges",
    ),
    Mutant(
        "semi_implicit_time_scale",
        IM,
        "r, c = _resolvent(model.M, model.log_h + level.delta * level.s, y)",
        "r, c = _resolvent(model.M, model.log_h + level.s, y)",
        (f"{TI}::test_semi_implicit_equals_the_plain_coordinate_formula",),
        "tau = h l instead of h l^delta",
    ),
    Mutant(
        "implicit_no_implicit_derivative",
        IM,
        "    s = s - _log_form(s, log_abs, sign, P, model.M, w, delta, model.log_h)[0]"
        " / stop(slope)\n",
        "",
        (f"{TI}::test_gradient_through_the_implicit_scheme_matches_central_differences",),
        "the root's derivative lost (s only through stop_gradient)",
    ),
    Mutant(
        "implicit_branch_at_current_state",
        IM,
        "outer = outer_region(law.family, linear, gains)",
        "outer = outer_region(law.family, z_safe, gains)",
        (
            f"{TI}::test_numpy_reference_agrees_metric_by_metric",
            f"{TI}::test_implicit_branch_is_decided_at_the_prediction_across_the_level_set",
        ),
        "HE branch decided at x_k instead of the prediction x+",
    ),
    Mutant(
        "implicit_model_period_is_dt",
        R,
        'log_h = jnp.log(sc.params["sample_steps"].astype(f) * config.dt)',
        "log_h = jnp.log(jnp.asarray(config.dt, f))",
        (f"{TI}::test_numpy_reference_agrees_metric_by_metric",),
        "the implicit schemes' h taken as dt, not the sampling period",
    ),
    Mutant(
        "implicit_level_not_held",
        R,
        "            level = hold(is_sample, impl_level, carry.level)\n",
        "            pass\n",
        (f"{TI}::test_numpy_reference_agrees_metric_by_metric",),
        "the implicit scheme's level at x+ not held (the explicit one is)",
    ),
    # ---- rollout.py
    Mutant(
        "frozen_loop_time_scale",
        IG,
        "E = _expm_tau(loop.M, loop.norm, jnp.exp(level.delta * level.s) * dt)",
        "E = _expm_tau(loop.M, loop.norm, jnp.exp(level.s) * dt)",
        (f"{RO}::test_exact_frozen_loop_matches_scipy_expm_with_noise", GS),
        "frozen loop's time scale l instead of l^delta",
    ),
    Mutant(
        "exact_closed_loop_ignores_gain_scale",
        IG,
        ".at[:n, :n].set(A + B @ bk)",
        ".at[:n, :n].set(A + B @ (bk / gains.gain_scale))",
        (GS,),
        "A + B K of the frozen loop without gain_scale",
    ),
    Mutant(
        "rk4_stages_ignore_noise",
        R,
        "lambda xx: config.plant.rhs(xx, apply_level(level, xx + noise, gains)), x, dt",
        "lambda xx: config.plant.rhs(xx, apply_level(level, xx, gains)), x, dt",
        ref_matrix("hyperexponential-rk4-lyapunov-exact"),
        "rk4 stages evaluate the law without the held noise",
    ),
    Mutant(
        "zoh_not_held",
        R,
        "u_computed = u_held if impl.holds_input else u_now",
        "u_computed = u_now",
        (GS,),
        "zoh sampling computes the control every step (lyapunov in disguise)",
    ),
    Mutant(
        "nan_not_flagged",
        R,
        "bad = ~jnp.all(jnp.isfinite(x_next)) | (norm_next > config.divergence_bound)",
        "bad = norm_next > config.divergence_bound",
        (
            f"{RO}::test_no_nan_for_zero_huge_and_unstable_cases",
            f"{RF}::test_divergence_flag_and_freeze_match_jax",
            f"{RO}::test_non_finite_state_is_flagged_even_below_the_bound",
        ),
        "a non-finite state is not flagged as diverged",
    ),
    Mutant(
        "trace_time_step_start",
        R,
        "t_next = (k + 1) * dt",
        "t_next = k * dt",
        (f"{CH}::test_sinusoidal_disturbance_steady_state_amplitude", *REF_METRICS[:1]),
        "time stamps (and first-passage times) at the step's start",
    ),
    # ---- metrics.py: each metric's update
    Mutant(
        "tail_max_whole_horizon",
        ME,
        "lambda m, v: jnp.where(_live_tail(v), jnp.maximum(m, v.norm_next), m)",
        "lambda m, v: jnp.where(v.live, jnp.maximum(m, v.norm_next), m)",
        REF_METRICS,
        "tail max over the whole horizon",
    ),
    Mutant(
        "tail_rms_normalisation",
        ME,
        "m + v.norm_next**2, m),\n        finalize=lambda m, f: jnp.sqrt(m / f.tail_steps)",
        "m + v.norm_next**2, m),\n        finalize=lambda m, f: jnp.sqrt(m) / f.tail_steps",
        REF_METRICS,
        "tail RMS divided outside the square root",
    ),
    Mutant(
        "first_hit_is_last_hit",
        ME,
        "jnp.where(v.live & (v.norm_next <= v.eps) & jnp.isinf(m), v.t_next, m)",
        "jnp.where(v.live & (v.norm_next <= v.eps), v.t_next, m)",
        (*REF_METRICS, f"{RO}::test_example1_sampled_ft_decreases_v_and_converges_exactly"),
        "first-passage time overwritten at every later passage",
    ),
    Mutant(
        "integral_rectangle_rule",
        ME,
        "m + 0.5 * v.dt * (v.norm_prev**2 + v.norm_next**2)",
        "m + v.dt * v.norm_next**2",
        REF_METRICS,
        "integral of |x|^2 by the right rectangle rule instead of trapezoids",
    ),
    Mutant(
        "max_abs_u_signed",
        ME,
        "return jnp.max(jnp.abs(u))",
        "return jnp.max(u)",
        REF_METRICS,
        "max |u| takes the signed maximum",
    ),
    Mutant(
        "total_variation_counts_first_jump",
        ME,
        "jnp.where(v.live & (v.k > 0), m + _u_abs_sum(v.u - v.u_prev), m)",
        "jnp.where(v.live, m + _u_abs_sum(v.u - v.u_prev), m)",
        REF_METRICS,
        "total variation counts the jump from 0 to u_0",
    ),
    Mutant(
        "final_log_v_unsampled",
        ME,
        "lambda m, v: jnp.where(v.live & v.is_sample, v.log_v, m)",
        "lambda m, v: jnp.where(v.live, v.log_v, m)",
        (
            *REF_METRICS,
            *ref_matrix("hyperexponential-euler-zoh-exact", "finite_time-rk4-zoh-exact"),
        ),
        "final ln V taken at non-update steps too",
    ),
    Mutant(
        "min_log_v_is_max",
        ME,
        "jnp.minimum(m, jnp.where(v.live & v.is_sample, v.log_v, m))",
        "jnp.maximum(m, jnp.where(v.live & v.is_sample, v.log_v, m))",
        REF_METRICS,
        "min ln V keeps the maximum",
    ),
    Mutant(
        "divergence_time_last",
        ME,
        "lambda m, v: jnp.where(v.newly, v.t_next, m)",
        "lambda m, v: jnp.where(v.diverged, v.t_next, m)",
        (
            f"{RO}::test_no_nan_for_zero_huge_and_unstable_cases",
            f"{RF}::test_divergence_flag_and_freeze_match_jax",
        ),
        "divergence time overwritten after the divergence",
    ),
    Mutant(
        "soft_tail_max_unnormalised",
        ME,
        "finalize=lambda m, f: jnp.exp((m - jnp.log(float(f.tail_steps))) / SOFT_MAX_POWER)",
        "finalize=lambda m, f: jnp.exp(m / SOFT_MAX_POWER)",
        REF_METRICS,
        "soft tail max is a power sum, not a power mean",
    ),
    Mutant(
        "time_above_eps_inverted",
        ME,
        "r_p = jnp.minimum(norm / eps, _PASSAGE_RATIO_CAP)",
        "r_p = jnp.minimum(eps / norm, _PASSAGE_RATIO_CAP)",
        REF_METRICS,
        "smooth time above eps counts the time below",
    ),
    # ---- solvers.py
    Mutant(
        "bisection_direction",
        S,
        "below = _log_form(mid, x, P, w)[0] < 0.0",
        "below = _log_form(mid, x, P, w)[0] > 0.0",
        (f"{SO}::test_exact_root_matches_50_digit_reference",),
        "bisection keeps the wrong half",
    ),
    Mutant(
        "newton_bracket_update",
        S,
        "hi = jnp.where(below, hi, s)",
        "hi = jnp.where(below, s, hi)",
        (
            f"{SO}::test_newton_matches_bisection_to_1e12_over_all_scales",
            f"{SO}::test_exact_root_matches_50_digit_reference",
        ),
        "safeguarded Newton shrinks the bracket from the wrong end",
    ),
    Mutant(
        "paper_solver_no_vmin_floor",
        S,
        "a = jnp.maximum(state.a, v_min)",
        "a = state.a",
        (
            f"{SO}::test_paper_solver_caps_gain_by_vmin",
            f"{SO}::test_paper_solver_combined_recursion_hand_traced",
        ),
        "Remark 1's floor Vmin not applied to a",
    ),
    Mutant(
        "paper_solver_geometric_midpoint",
        S,
        "c = 0.5 * (a + b)",
        "c = jnp.sqrt(a * b)",
        (f"{SO}::test_paper_solver_combined_recursion_hand_traced",),
        "Remark 1's midpoint taken geometric",
    ),
    Mutant(
        "implicit_derivative_sign",
        S,
        "ds = jnp.where(is_zero, 0.0, -dF / jnp.where(is_zero, 1.0, dF_ds))",
        "ds = jnp.where(is_zero, 0.0, dF / jnp.where(is_zero, 1.0, dF_ds))",
        (f"{SO}::test_log_v_derivatives_match_central_differences",),
        "implicit-function derivative of s with the wrong sign",
    ),
    # ---- ilf.py
    Mutant(
        "log_rho_missing_e_minus_1",
        I,
        "return jnp.log(jax.nn.softplus(LOG_E_MINUS_1 - log_v))",
        "return jnp.log(jax.nn.softplus(-log_v))",
        (
            f"{SO}::test_exact_root_matches_50_digit_reference",
            f"{CT}::test_control_continuous_across_boundary",
        ),
        "rho(V) = ln(1 + 1/V) instead of ln(1 + (e - 1)/V)",
    ),
    Mutant(
        "dilate_drops_sign",
        I,
        "return jnp.where(x == 0.0, 0.0, jnp.sign(x) * jnp.exp(log_abs + w * s))",
        "return jnp.where(x == 0.0, 0.0, jnp.exp(log_abs + w * s))",
        (f"{CT}::test_linear_feedback_is_kx", f"{PL}::test_dilation_identities"),
        "dilation loses the sign of x",
    ),
    Mutant(
        "he_outer_branch_weights",
        I,
        "return jnp.where(outer, jnp.ones_like(q), q)",
        "return q",
        (
            *ref_matrix("hyperexponential-euler-lyapunov-exact"),
            f"{SO}::test_log_v_continuous_across_unit_ellipsoid",
        ),
        "HE outer ILF Q2 dilated with q instead of unit weights",
    ),
    # ---- controllers.py
    Mutant(
        "ft_level_sign",
        CO,
        "s = -_finite(log_v) if log_l is None else log_l",
        "s = _finite(log_v) if log_l is None else log_l",
        (
            f"{CT}::test_ft_and_he_feedbacks_coincide_inside_ellipsoid",
            f"{CT}::test_finite_time_decrease",
        ),
        "finite-time gain level l = V instead of 1 / V",
    ),
    Mutant(
        "law_exponent_assumes_unit_last_weight",
        CO,
        "jnp.exp((level.delta - level.w[-1]) * level.s)",
        "jnp.exp((level.delta - 1.0) * level.s)",
        (f"{CT}::test_corollary1_outer_branch_commutes_and_decreases",),
        "l^(delta - 1) instead of l^(delta - w_n): wrong on Corollary 1's outer branch",
    ),
    Mutant(
        "fixed_time_outer_delta_sign",
        CO,
        "jnp.where(outer, -gains.nu, gains.mu),\n            log_v,",
        "jnp.where(outer, gains.nu, gains.mu),\n            log_v,",
        (f"{CT}::test_corollary1_outer_branch_commutes_and_decreases",),
        "Corollary 1's outer time-scale exponent +nu instead of -nu",
    ),
    # ---- plant.py
    Mutant(
        "chain_propagator_factorial",
        P,
        "Gamma += Ak @ G * dt ** (k + 1) / math.factorial(k + 1)",
        "Gamma += Ak @ G * dt ** (k + 1) / math.factorial(k)",
        (f"{PO}::test_held_input_propagator_of_the_chain_is_the_exact_series", GS),
        "held-input Gamma of the chain with k! instead of (k + 1)!",
    ),
    Mutant(
        "jnp_weights_off_by_one",
        P,
        "return 1.0 + (n - jnp.arange(1, n + 1)) * mu",
        "return 1.0 + (n - jnp.arange(n)) * mu",
        (f"{PL}::test_dilation_identities", f"{CT}::test_finite_time_decrease"),
        "traceable weights q_i = 1 + (n - i + 1) mu",
    ),
    Mutant(
        "expm_jax_no_factorials",
        P,
        "term = (term @ X) / j",
        "term = term @ X",
        (f"{PO}::test_expm_jax_against_scipy_and_40_digit_reference",),
        "Taylor terms of expm_jax without 1 / j!",
    ),
    Mutant(
        "fixed_time_weights_shift",
        P,
        "return 1.0 + np.arange(n) * nu",
        "return 1.0 + np.arange(1, n + 1) * nu",
        (f"{PL}::test_fixed_time_weights_commutation", f"{CE}::test_fixed_time_requirement"),
        "Corollary 1's weights p_i = 1 + i nu",
    ),
    # ---- axes.py: neutral values and baseline rules
    Mutant(
        "u_max_baseline_min",
        A,
        'baseline="max",\n        channel="saturation",',
        'baseline="min",\n        channel="saturation",',
        SWEEP_TABLES,
        "saturation's unperturbed level taken as the smallest u_max",
    ),
    Mutant(
        "neutral_baseline_farthest",
        A,
        "return min(vals, key=lambda v: (abs(v - ref), v))",
        "return max(vals, key=lambda v: (abs(v - ref), v))",
        SWEEP_TABLES,
        "baseline 'neutral' picks the level farthest from neutral",
    ),
    Mutant(
        "v_min_neutral",
        A,
        "neutral=1e-6,",
        "neutral=1e-9,",
        (
            f"{SW}::test_example_points",
            f"{CF}::test_valid_config_fills_defaults",
            f"{RF}::test_reference_defaults_follow_leaf_defaults",
        ),
        "default Vmin 1e-9 instead of Remark 1's 1e-6",
    ),
    Mutant(
        "default_disturbance_direction",
        A,
        "vector_neutral=lambda n: np.eye(n)[-1],",
        "vector_neutral=lambda n: np.eye(n)[0],",
        (
            f"{CH}::test_state_disturbance_with_direction_settles_at_closed_form",
            f"{RF}::test_reference_defaults_follow_leaf_defaults",
        ),
        "default state disturbance direction e_1 instead of e_n",
    ),
    Mutant(
        "time_neutral_leaf_zero",
        A,
        "return 1 if self.neutral is None else int(round(self.neutral / dt))",
        "return 0 if self.neutral is None else int(round(self.neutral / dt))",
        (f"{RO}::test_single_scenario_helper_and_validation", GS),
        "neutral sample time / hold of 0 steps instead of one",
    ),
    # ---- stats.py
    Mutant(
        "summary_includes_diverged",
        ST,
        'ok = g[~g["diverged"].astype(bool)]',
        "ok = g",
        (f"{SW}::test_summary_excludes_diverged_from_statistics",),
        "summary statistics over diverged trajectories too",
    ),
    Mutant(
        "degradation_reference_includes_diverged",
        ST,
        'ref = sl[(sl[axis] == base[axis]) & ~sl["diverged"].astype(bool)]',
        "ref = sl[sl[axis] == base[axis]]",
        SWEEP_TABLES,
        "unperturbed median over diverged trajectories too",
    ),
    Mutant(
        "degradation_relative_inverted",
        ST,
        '"relative": med / ref_med if ref_med != 0 else float("nan"),',
        '"relative": ref_med / med if med != 0 else float("nan"),',
        SWEEP_TABLES,
        "relative degradation inverted",
    ),
    Mutant(
        "degradation_nan_not_baseline",
        ST,
        "at_base = {a: g[a].isna() | (g[a] == base[a]) for a in axes}",
        "at_base = {a: g[a] == base[a] for a in axes}",
        SWEEP_TABLES,
        "a not-applicable (NaN) axis does not count as at its baseline",
    ),
    Mutant(
        "summary_p90_is_p10",
        ST,
        'row[f"{m}_p90"] = _quantile(v, 0.9)',
        'row[f"{m}_p90"] = _quantile(v, 0.1)',
        SWEEP_TABLES,
        "p90 column holds the 10th percentile",
    ),
    Mutant(
        "vs_finite_time_inverted",
        ST,
        'np.where(out["_ft"] != 0, out["median"] / out["_ft"], np.nan)',
        'np.where(out["median"] != 0, out["_ft"] / out["median"], np.nan)',
        SWEEP_TABLES,
        "HE / FT ratio inverted",
    ),
    # ---- config.py: bounds
    Mutant(
        "config_plant_order_bound",
        CG,
        'n: int = Field(3, ge=2, description="chain length (plant order) >= 2; with A: len(A)")',
        'n: int = Field(3, ge=1, description="chain length (plant order) >= 2; with A: len(A)")',
        (f"{CF}::test_rejections_name_key_path_and_line",),
        "plant.n = 1 accepted",
    ),
    Mutant(
        "config_mu_bound",
        CG,
        "mu: _levels(Annotated[float, Field(gt=0, le=1, allow_inf_nan=False)])",
        "mu: _levels(Annotated[float, Field(gt=0, le=2, allow_inf_nan=False)])",
        (f"{CF}::test_mu_out_of_range",),
        "mu = 1.5 accepted",
    ),
    Mutant(
        "config_delay_equal_horizon",
        CG,
        "if d >= sim.horizon:",
        "if d > sim.horizon:",
        (f"{CF}::test_rejections_name_key_path_and_line",),
        "a delay equal to the horizon accepted",
    ),
    Mutant(
        "config_chunk_size_zero",
        CG,
        'chunk_size: int = Field(512, ge=1, description="trajectories per chunk',
        'chunk_size: int = Field(512, ge=0, description="trajectories per chunk',
        (CF,),
        "outputs.chunk_size = 0 accepted (the plan's chunk loop then fails)",
    ),
    # ---- certify.py
    Mutant(
        "certify_unsymmetrised_lyapunov_sum",
        CR,
        "S = -_sym(P @ A_cl + A_cl.T @ P)",
        "S = -_sym(P @ A_cl)",
        (
            f"{CE}::test_paper_gains_certified",
            f"{CE}::test_rates_match_scipy_generalized_eigenvalues",
        ),
        "Lyapunov sum P A_cl + A_cl' P halved",
    ),
    Mutant(
        "certify_largest_generalized_eig",
        CR,
        "return float(np.linalg.eigvalsh(_sym(C))[0])",
        "return float(np.linalg.eigvalsh(_sym(C))[-1])",
        (CE,),
        "rate from the largest generalized eigenvalue instead of the smallest",
    ),
    Mutant(
        "certify_floor_unscaled",
        CR,
        "return self.tol * max(1.0, self.P_max_eig)",
        "return self.tol",
        (CE,),
        "eigenvalue floor not scaled by lambda_max(P)",
    ),
    # ---- batch.py: seeds per trajectory (the sweep's chunks)
    Mutant(
        "grid_seed_from_x0_index",
        B,
        'seed=jnp.asarray(table["seed"].to_numpy(), dtype=jnp.int32)',
        'seed=jnp.asarray(table["x0_index"].to_numpy(), dtype=jnp.int32)',
        (NS,),
        "every trajectory of a grid point gets the same seed",
    ),
    # ---- integral.py: the PI law (written before reading which lines its tests cover)
    Mutant(
        "integral_no_denominator",
        PI,
        "inner = scale * matvec(ki, zd) / den",
        "inner = scale * matvec(ki, zd)",
        (
            f"{IA}::test_ft_pi_is_hcs_hpic",
            IA_BRANCHES,
        ),
        "the integrand without 1 / z'PWz (e_hpic.m's form): the cross term no longer cancels",
    ),
    Mutant(
        "integral_law_exponent",
        PI,
        "scale = jnp.exp((2.0 * level.delta - level.w[-1]) * level.s)",
        "scale = jnp.exp((level.delta - level.w[-1]) * level.s)",
        (
            f"{IA}::test_ft_pi_is_hcs_hpic",
            IA_BRANCHES,
        ),
        "the integrand scaled by the proportional law's l^(delta - w_n), not l^(2 delta - w_n)",
    ),
    Mutant(
        "integral_gain_sign",
        PI,
        "ki = -gains.P[jnp.asarray(rows)]",
        "ki = gains.P[jnp.asarray(rows)]",
        (f"{IA}::test_integral_gain_is_minus_b_transpose_p", f"{IA}::test_linear_pi_closed_form"),
        "Ki = +B'P: the integrator winds the disturbance up instead of cancelling it",
    ),
    Mutant(
        "integral_dilated_on_linear_branch",
        PI,
        "u_i = jnp.where(dilated, inner, matvec(ki, z))",
        "u_i = inner",
        (
            IA_BRANCHES,
            f"{IA}::test_linear_pi_closed_form",
        ),
        "the dilated integrand (with 1 / x'PHx) on the linear and HE-outer branches",
    ),
    Mutant(
        "antiwindup_inverted",
        PI,
        "(push * u_computed > 0.0)",
        "(push * u_computed < 0.0)",
        (
            f"{IA}::test_conditional_integration_rule",
            IA_REFERENCE,
        ),
        "conditional integration freezes when integrating would leave saturation",
    ),
    Mutant(
        "integral_held_in_rollout_skipped",
        R,
        "            v = v + carry.integral.v\n",
        "            v = v + 0.0 * carry.integral.v\n",
        (
            IA_REJECTS,
            f"{IA}::test_linear_pi_closed_form",
        ),
        "the integrator state is carried but never added to the control",
    ),
    # observers (hyperjax.engine.estimators, hyperjax.design.observers), written before
    # reading tests/test_observers.py's coverage
    Mutant(
        "observer_injection_sign",
        ES,
        "return z + h * (drift + matvec(S, e))",
        "return z + h * (drift - matvec(S, e))",
        (f"{OB}::test_sampled_homogeneous_observer_converges_at_first_order", OB_REFERENCE),
        "the explicit update injects +S e with the wrong sign (the error grows)",
    ),
    Mutant(
        "observer_woodbury_correction_dropped",
        ES,
        "return w + matvec(ns, q)",
        "return w",
        (f"{OB}::test_implicit_homogeneous_observer_error_collapses", OB_REFERENCE),
        "the implicit update keeps only (I - h A)^-1 r: no output injection at all",
    ),
    Mutant(
        "observer_gain_power_off_by_one",
        ES,
        "near = d.nu - 1.0 + d.weights(d.nu)",
        "near = d.nu + d.weights(d.nu)",
        (f"{OB}::test_sampled_homogeneous_observer_converges_at_first_order", OB_REFERENCE),
        "S(e) scaled by |e|^(nu + q) instead of |e|^(nu - 1 + q)",
    ),
    Mutant(
        "observer_fixed_time_switch_inverted",
        ES,
        "jnp.where(safe <= 1.0, jnp.asarray(near, f), jnp.asarray(far, f))",
        "jnp.where(safe >= 1.0, jnp.asarray(near, f), jnp.asarray(far, f))",
        (OB_REFERENCE,),
        "the fixed-time observer takes its far degree near the origin and the near one far out",
    ),
    Mutant(
        "observer_dual_weights_shifted",
        OD,
        "return np.concatenate([1.0 + nu * (nj - 1 - np.arange(nj)) for nj in indices])",
        "return np.concatenate([1.0 + nu * (nj - np.arange(nj)) for nj in indices])",
        (
            f"{OB}::test_homogeneous_generator_identities",
            f"{OB}::test_error_field_is_homogeneous_of_degree_nu",
        ),
        "the dual's weights lose their last weight 1 (C Gd = C fails)",
    ),
    Mutant(
        "estimation_metric_signed",
        ME,
        "jnp.maximum(m, jnp.abs(v.estimate_error))",
        "jnp.maximum(m, v.estimate_error)",
        (OB_REFERENCE,),
        "the estimation tail max of the signed error, not of its magnitude",
    ),
    Mutant(
        "observer_fed_the_previous_input",
        R,
        "estimator.advance(estimator_state, y, u_computed, scenario, ctx, k)",
        "estimator.advance(estimator_state, y, carry.u_prev, scenario, ctx, k)",
        (OB_REFERENCE,),
        "the observer's model advanced with the previous step's input",
    ),
    # ---- issue 25: worst-case search, margins, channels, designs, solver (written before
    # reading which lines the tests cover)
    Mutant(
        "wc_random_overspends",
        WS,
        "take = min(batch, budget - c * batch)",
        "take = batch",
        (KA,),
        "random search keeps the whole last batch: more evaluations than its budget",
    ),
    Mutant(
        "wc_ball_projection_to_surface",
        WS,
        "return u * jnp.minimum(1.0, 1.0 / safe)",
        "return u / safe",
        (KA,),
        "the ball projection pushes interior points to the surface",
    ),
    Mutant(
        "wc_gradient_cost_ignored",
        WS,
        "spent_each = gradient_cost",
        "spent_each = 1.0",
        (KA,),
        "a gradient evaluation counted as one forward rollout whatever its measured cost",
    ),
    Mutant(
        "wc_restart_best_axis",
        WS,
        "np.max(np.where(np.isnan(per), -np.inf, per), axis=0),",
        "np.max(np.where(np.isnan(per), -np.inf, per), axis=1),",
        (KA,),
        "best per restart taken over the restarts of each iteration instead",
    ),
    Mutant(
        "wc_cma_minimises",
        WS,
        "es.tell(list(xs), list(-np.minimum(np.nan_to_num(v, nan=-1e300), 1e300)))",
        "es.tell(list(xs), list(np.minimum(np.nan_to_num(v, nan=-1e300), 1e300)))",
        (KA,),
        "CMA-ES told the values, not their negatives: it searches for the best case",
    ),
    Mutant(
        "wc_resume_hash_without_loop",
        WST,
        'keep = {"loop": data["loop"]}',
        "keep = {}",
        (f"{WC}::test_resume_recomputes_exactly_the_units_a_changed_value_affects",),
        "a unit's hash leaves out the loop section: --resume keeps parts of another loop",
    ),
    Mutant(
        "margins_good_end_not_advanced",
        MG,
        "good = float(levels[-1])",
        "good = float(levels[0])",
        (KA,),
        "a round where every level passes advances the good end to the first level only",
    ),
    Mutant(
        "margins_beyond_reports_good",
        MG,
        'return Bracket(bad, bad, "beyond", evaluations)',
        'return Bracket(good, bad, "beyond", evaluations)',
        (KA,),
        "a range whose bad end passes reports the good end as the margin",
    ),
    Mutant(
        "margins_bootstrap_one_sided",
        MG,
        "alpha = (1.0 - confidence) / 2.0",
        "alpha = 1.0 - confidence",
        (KA,),
        "the bootstrap interval cuts 1 - confidence from each side (a 90% interval for 95%)",
    ),
    Mutant(
        "delay_line_one_short",
        C,
        "depth = ctx.config.max_delay_steps + 1",
        "depth = ctx.config.max_delay_steps",
        (f"{CH}::test_delay_line_holds_every_delay_up_to_its_largest",),
        "the ring buffer indexed one slot short: no delay at the largest delay",
    ),
    Mutant(
        "uncertainty_box_one_sided",
        A,
        "rng.uniform(-1.0, 1.0, (n, n))",
        "rng.uniform(0.0, 1.0, (n, n))",
        (f"{CH}::test_uncertainty_box_samples_are_symmetric_in_range_with_mean_zero",),
        "the uncertainty box sampled on its positive side only",
    ),
    Mutant(
        "input_gain_no_channel",
        A,
        'baseline="neutral",\n        channel="uncertainty",',
        'baseline="neutral",',
        (f"{CH}::test_input_gain_levels_switch_the_uncertainty_channel_on",),
        "input-gain levels do not switch the uncertainty channel on",
    ),
    # lmi_block_hbar_chain_weights survives (issue 25 run): not equivalent in the LMI, but
    # equivalent in what it returns on every case tried: blocks (3, 1), (2, 2), (2, 1, 1) at nu
    # = 1, 3, 6 (gain bound 20), the chain-weight designs pass the independent certificate's
    # block Hbar P + P Hbar > 0 (the constraint is slack where the rate objective puts X); a
    # test needs a design whose rate the block constraint limits, none found
    Mutant(
        "lmi_block_hbar_chain_weights",
        LM,
        "Hbar = np.diag(fixed_time_weights(spec.structure, spec.nu))",
        "Hbar = np.diag(fixed_time_weights(spec.n, spec.nu))",
        (f"{LT}::test_block_fixed_time_design_meets_the_block_weights", LT),
        "the block form's Corollary 1 constraint uses the chain's fixed-time weights",
    ),
    Mutant(
        "certify_ft_drops_hp",
        CR,
        '("finite_time" in what or "hyperexponential" in what) and not self.HP_min_eig > floor',
        '"hyperexponential" in what and not self.HP_min_eig > floor',
        (CE,),
        "the finite-time requirement no longer checks HP + PH > 0",
    ),
    Mutant(
        "newton_warm_guard_dropped",
        S,
        "jnp.isfinite(warm) & (warm > lo) & (warm < hi)",
        "jnp.isfinite(warm)",
        (
            f"{SO}::test_newton_ignores_a_warm_start_outside_the_bracket_bit_for_bit",
            f"{SO}::test_newton_warm_start_and_derivative",
        ),
        "a warm start outside the bracket is used as Newton's start",
    ),
    Mutant(
        "atomic_write_keeps_tmp_on_ctrl_c",
        "hyperjax/studies/io.py",
        "    except BaseException:\n        Path(tmp).unlink(missing_ok=True)",
        "    except Exception:\n        Path(tmp).unlink(missing_ok=True)",
        (f"{SW}::test_write_atomic_leaves_no_temporary_after_an_interrupted_write",),
        "Ctrl-C during write_atomic leaves its temporary file behind",
    ),
    # ---- issue 25, second part: canonical form, rate classifier, traces cache, V solver
    # (written before the known-answer tests of tests/test_known_answers_core.py)
    # canon_one_gram_schmidt_pass survives, equivalent on every pair the form accepts: on
    # 4500 pairs built as x = T0 z (blocks (3, 1), (2, 2), (4,), (2, 1, 1), (3, 2), Krylov
    # spreads 1e-3 .. 1e-9.9, with and without feedback) one pass and two gave the same
    # indices or the same refusal; one pass would matter only below the refusal's rtol
    Mutant(
        "canon_one_gram_schmidt_pass",
        CN,
        "for _ in range(2):  # two passes",
        "for _ in range(1):  # two passes",
        (KA2,),
        "one Gram-Schmidt pass: nearly dependent Krylov columns lose orthogonality",
    ),
    Mutant(
        "canon_independence_absolute",
        CN,
        "if r_norm > _INDEPENDENCE_RTOL * np.linalg.norm(v) and r_norm > noise:",
        "if r_norm > _INDEPENDENCE_RTOL and r_norm > noise:",
        (KA2,),
        "a Krylov column's independence judged by an absolute residual (scale-dependent)",
    ),
    Mutant(
        "canon_refusal_absolute_sigma",
        CN,
        "    if not ratio > rtol:",
        "    if not sigma_n > rtol:",
        (KA2,),
        "the refusal compares sigma_n itself, not sigma_n / sigma_1, with rtol",
    ),
    Mutant(
        "canon_order_largest_cond",
        CN,
        "if best is None or cf.cond_T < best.cond_T:",
        "if best is None or cf.cond_T > best.cond_T:",
        (KA2,),
        "the input order with the largest cond(T) is kept",
    ),
    Mutant(
        "rates_degree_two_on_a_tie",
        RA,
        'degree_margin >= DEGREE_MARGIN else "hyper1"',
        'degree_margin >= -DEGREE_MARGIN else "hyper1"',
        (KA2,),
        "degree 2 reported whenever it does not lose by the margin (it nests degree 1)",
    ),
    Mutant(
        "rates_plateau_kept",
        RA,
        "        if run >= 2 and decayed:",
        "        if run >= 2 and not decayed:",
        (KA2,),
        "a trailing plateau after a decay is kept in the window instead of censored",
    ),
    Mutant(
        "rates_min_points_off_by_one",
        RA,
        "if idx.size < MIN_POINTS or ref_idx is None:",
        "if idx.size <= MIN_POINTS or ref_idx is None:",
        (KA2,),
        "exactly MIN_POINTS usable samples refused as insufficient data",
    ),
    Mutant(
        "rates_window_past_first_hit",
        RA,
        "end = int(hits[0]) if hits.size else xx.size",
        "end = int(hits[-1]) if hits.size else xx.size",
        (KA2,),
        "the window ends at the last floor hit: samples after the first hit are used",
    ),
    Mutant(
        "traces_key_without_hash",
        SWP,
        'f"{_CHUNK_TAG} hash={p.hash} traces={p.config.outputs.traces} "',
        'f"{_CHUNK_TAG} traces={p.config.outputs.traces} "',
        (KA2,),
        "the traces cache key leaves out the config hash: a changed config reuses old traces",
    ),
    Mutant(
        "traces_digest_unchecked",
        SWP,
        'if stem + "\\n" == header and digest == checksum(body):',
        'if stem + "\\n" == header:',
        (KA2,),
        "a damaged traces.csv whose header still matches is reused",
    ),
    Mutant(
        "traces_stale_top_level_kept",
        SWP,
        '(out / "traces.csv").unlink(missing_ok=True)  # not left over from an earlier run',
        "pass  # not left over from an earlier run",
        (KA2,),
        "a sweep without traces keeps the traces.csv of an earlier run",
    ),
    Mutant(
        "rollout_padded_step_runs_past_the_horizon",
        R,
        "inside = k < config.steps",
        "inside = k <= config.steps",
        ("tests/test_rollout.py",),
        "a padded last segment takes one step past the horizon",
    ),
    Mutant(
        "compile_times_counts_no_executables",
        "hyperjax/engine/simulator.py",
        "times.executables += event == _COMPILE_EVENT",
        "times.executables += 0",
        ("tests/test_runtime.py",),
        "compile_times adds up seconds but never counts an executable",
    ),
    Mutant(
        "solver_cold_start_uses_warm_count",
        S,
        's = log_dilation_root(x, gains.P, w, COLD_NEWTON_ITERATIONS, "newton", state.a)',
        's = log_dilation_root(x, gains.P, w, self.iterations, "newton", state.a)',
        (KA2,),
        "the cold start primes the warm start with the per-update count (4), not 12",
    ),
    Mutant(
        "solver_warm_start_not_primed",
        S,
        "return state._replace(a=jax.lax.stop_gradient(s))",
        "return state",
        (KA2,),
        "warm_start computes the cold solve but does not keep it",
    ),
    # solver_newton_unguarded_step survives: with HP + PH > 0 (certified) ln F increases with
    # a slope bounded below and is asymptotically linear, so plain Newton converges from any
    # start; on 56 random certified (P, w) and 300 states each (entries 1e-6 .. 1e6), 12 steps
    # gave the same largest error (2.9e-15) guarded and unguarded. Not shown to matter
    Mutant(
        "solver_newton_unguarded_step",
        S,
        "return jnp.where(inside, newton, fallback), lo, hi, clipped | ~inside",
        "return newton, lo, hi, clipped | ~inside",
        (KA2,),
        "safeguarded Newton keeps a step that leaves the bracket",
    ),
    Mutant(  # written with the fix it tests, so known to be caught
        "solver_fallback_midpoint_only",
        S,
        "fallback = jnp.where(clipped, 0.5 * (lo + hi), jnp.clip(newton, lo, hi))",
        "fallback = 0.5 * (lo + hi)",
        (KA2,),
        "a Newton step past the bracket end next to the root always bisects (the old fallback)",
    ),
)


# ------------------------------------------------------------------ machinery


def select(names: list[str] | None) -> list[Mutant]:
    if not names:
        return list(MUTANTS)
    picked = []
    for pattern in names:
        hits = [m for m in MUTANTS if fnmatch.fnmatchcase(m.name, pattern)]
        if not hits:
            sys.exit(f"no mutant matches {pattern!r}; see --list")
        picked += [m for m in hits if m not in picked]
    return picked


def make_copy(dest: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".pytest_cache")
    for name in COPIED + EXTRA:
        src = ROOT / name
        if name in EXTRA and not src.exists():
            continue
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=ignore)
        else:
            shutil.copy2(src, dest / name)


def environment(copy: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(copy) + (
        os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else ""
    )
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env.pop("PYTEST_ADDOPTS", None)
    return env


def check_import(copy: Path, env: dict) -> None:
    out = subprocess.run(
        [sys.executable, "-c", "import hyperjax; print(hyperjax.__file__)"],
        cwd=copy,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    if not Path(out).resolve().is_relative_to(copy.resolve()):
        sys.exit(f"the copy's hyperjax is not the one imported: {out}")


FAILED_RE = re.compile(r"^(FAILED|ERROR) (\S+)")


def pytest(copy: Path, env: dict, tests, *, stop_first: bool, deselect=(), timeout=900):
    """Return (rc, seconds, failing node ids, tail of the output); rc None on timeout."""
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:xdist", "-o", "addopts=", "-rfE"]
    cmd += ["-p", "no:cacheprovider"]
    if stop_first:
        cmd.append("-x")
    for node in deselect:
        cmd += ["--deselect", node]
    cmd += list(tests)
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(
            cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - t0, [], "timeout"
    text = proc.stdout + proc.stderr
    failing = [m.group(2) for line in text.splitlines() if (m := FAILED_RE.match(line))]
    return proc.returncode, time.perf_counter() - t0, failing, text[-3000:]


def collect(copy: Path, env: dict, selections) -> set[str]:
    """Node ids that pytest collects from the files the selections name."""
    files = sorted({sel.split("::")[0] for sel in selections})
    cmd = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:xdist"]
    cmd += ["-o", "addopts=", "-p", "no:cacheprovider", *files]
    out = subprocess.run(cmd, cwd=copy, env=env, capture_output=True, text=True).stdout
    return {line.strip() for line in out.splitlines() if "::" in line}


def resolve(selection: str, collected: set[str]) -> bool:
    """Whether a selection (file, test, or parametrized node id) still names a test."""
    return any(covers(selection, node) for node in collected)


def covers(selection: str, node: str) -> bool:
    """Whether a selected path or node id includes a node id."""
    return (
        node == selection or node.startswith(selection + "::") or node.startswith(selection + "[")
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", action="append", help="mutant name or glob (repeatable)")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--check", action="store_true", help="only check that each mutant applies")
    ap.add_argument("--all-failures", action="store_true", help="no -x: list every failing test")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    ap.add_argument("--keep", action="store_true", help="keep the temporary copy")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per pytest run")
    ap.add_argument(
        "--tests", nargs="+", help="run these test paths / node ids for every selected mutant"
    )
    args = ap.parse_args(argv)
    mutants = select(args.only)
    if args.tests:
        mutants = [dataclasses.replace(m, tests=tuple(args.tests)) for m in mutants]

    if args.list:
        for m in mutants:
            print(f"{m.name}\n    {m.file}: {m.what}\n    tests: {' '.join(m.tests)}")
        print(f"{len(mutants)} mutants")
        return 0

    tmp = Path(tempfile.mkdtemp(prefix="hyperjax-mutants-"))
    copy = tmp / "repo"
    copy.mkdir()
    make_copy(copy)
    env = environment(copy)
    pristine = {m.file: (copy / m.file).read_text() for m in mutants}
    applicable = {m.name: pristine[m.file].count(m.old) for m in mutants}
    if args.check:
        collected = collect(copy, env, {t for m in mutants for t in m.tests})
        bad = 0
        for m in mutants:
            count = applicable[m.name]
            lost = [t for t in m.tests if not resolve(t, collected)]
            invalid = ""
            if count == 1:  # a replacement that is not Python would only show in the full run
                try:
                    compile(pristine[m.file].replace(m.old, m.new, 1), m.file, "exec")
                except SyntaxError as exc:
                    invalid = f"syntax error: {exc}"
            bad += count != 1 or bool(lost) or bool(invalid)
            ok = "ok  " if count == 1 and not lost and not invalid else "N/A "
            print(f"{ok} {m.name:45s} {m.file} (old text x{count})")
            for t in lost:
                print(f"       stale selection: {t}")
            if invalid:
                print(f"       invalid mutant: {invalid}")
        shutil.rmtree(tmp, ignore_errors=True)
        return 1 if bad else 0

    check_import(copy, env)
    print(f"copy: {copy}", flush=True)
    # selections whose tests were renamed or removed upstream are dropped (and listed); a
    # mutant left with none is 'not applicable'
    collected = collect(copy, env, {t for m in mutants for t in m.tests})
    stale = sorted({t for m in mutants for t in m.tests if not resolve(t, collected)})
    for sel in stale:
        print(f"  stale selection (no such test now), dropped: {sel}")
    mutants = [
        dataclasses.replace(m, tests=tuple(t for t in m.tests if t not in stale)) for m in mutants
    ]
    deselect: list[str] = []
    if not args.no_baseline:
        union = list(dict.fromkeys(t for m in mutants if applicable[m.name] == 1 for t in m.tests))
        rc, secs, failing, tail = pytest(
            copy, env, union, stop_first=False, timeout=4 * args.timeout
        )
        print(f"baseline (unmutated, {len(union)} selections): rc={rc} in {secs:.0f} s", flush=True)
        if rc not in (0, 1):
            print(tail)
            sys.exit("the unmutated baseline could not run; fix the selections first")
        deselect = failing
        for node in failing:
            print(f"  baseline failure, deselected for every mutant: {node}")

    rows = []
    for m in mutants:
        target = copy / m.file
        if applicable[m.name] != 1 or not m.tests:
            why = f"old text found {applicable[m.name]}x" if m.tests else "no selected test left"
            rows.append((m, "not applicable", 0.0, why))
            print(f"{m.name:45s} not applicable ({why})", flush=True)
            continue
        mutated = pristine[m.file].replace(m.old, m.new, 1)
        try:
            compile(mutated, m.file, "exec")
        except SyntaxError as exc:
            rows.append((m, "invalid", 0.0, f"syntax error: {exc}"))
            continue
        target.write_text(mutated)
        try:
            drop = [d for d in deselect if any(covers(t, d) for t in m.tests)]
            rc, secs, failing, tail = pytest(
                copy,
                env,
                m.tests,
                stop_first=not args.all_failures,
                deselect=drop,
                timeout=args.timeout,
            )
        finally:
            target.write_text(pristine[m.file])
        if rc is None:
            status, detail = "timeout", "pytest timed out"
        elif rc == 0:
            status, detail = "survived", ""
        elif rc == 1:
            status, detail = (
                "caught",
                ", ".join(failing) if args.all_failures else (failing or [""])[0],
            )
        else:
            status, detail = (
                "error",
                f"pytest rc={rc}: " + " | ".join(tail.strip().splitlines()[-3:]),
            )
        rows.append((m, status, secs, detail))
        print(f"{m.name:45s} {status:9s} {secs:6.1f} s  {detail[:150]}", flush=True)
        if args.all_failures:
            for node in failing:
                print(f"    fails: {node}", flush=True)

    if not args.keep:
        shutil.rmtree(tmp, ignore_errors=True)
    print_table(rows)
    return 0


def print_table(rows) -> None:
    print()
    print(f"{'mutant':45s} {'file':24s} {'status':15s} {'time':>7s}  detail")
    print("-" * 120)
    for m, status, secs, detail in rows:
        print(f"{m.name:45s} {m.file:24s} {status:15s} {secs:6.1f}s  {detail[:200]}")
    counted = [r for r in rows if r[1] not in ("not applicable", "invalid")]
    caught = sum(r[1] in ("caught", "timeout", "error") for r in counted)
    survived = [r[0].name for r in counted if r[1] == "survived"]
    na = [r[0].name for r in rows if r[1] in ("not applicable", "invalid")]
    print("-" * 120)
    total = len(counted)
    score = caught / total if total else float("nan")
    print(f"score: {caught}/{total} caught = {score:.1%}; not applicable: {len(na)}")
    if survived:
        print("survived: " + ", ".join(survived))
    if na:
        print("not applicable: " + ", ".join(na))


if __name__ == "__main__":
    sys.exit(main())
