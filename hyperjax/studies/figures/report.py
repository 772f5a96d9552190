"""REPORT.md: per figure, the paper's claim, the measured numbers and the verdict."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from hyperjax.analysis.rates import confusion_matrix
from hyperjax.design.certify import certify
from hyperjax.design.presets import PAPER_K, PAPER_P
from hyperjax.studies.figures.claims import (
    TIE,
    floor_table,
    he_over_ft,
    outer_region_rows,
    ratio_table,
    verdict,
)
from hyperjax.studies.figures.config import PaperConfig, Run
from hyperjax.studies.figures.measurements import rate_verdict
from hyperjax.studies.io import write_atomic
from hyperjax.studies.report import markdown_table


def _when(t: float) -> str:
    return f"at t = {t:.4g} s" if np.isfinite(t) else "not within the horizon"


def frame_markdown(df: pd.DataFrame, floatfmt: str = ".3g") -> str:
    """Return a DataFrame as a Markdown table (floats formatted with ``floatfmt``)."""
    rows = [
        [format(v, floatfmt) if isinstance(v, float) else str(v) for v in row]
        for row in df.itertuples(index=False)
    ]
    return markdown_table(list(map(str, df.columns)), rows)


def _figure_head(tag: str, title: str, run: Run, claim: str) -> list[str]:
    """Report lines shared by every figure section: heading, settings, image, the claim."""
    return [
        f"## {title}",
        "",
        f"Settings: {_run_line(run)}.",
        "",
        f"![{tag}]({tag}.png)",
        "",
        f"Paper: {claim}",
        "",
    ]


def _run_line(run: Run) -> str:
    parts = [
        f"mu = {run.mu}",
        f"x0 = {tuple(run.x0)}",
        f"dt = {run.dt}",
        f"horizon {run.horizon} s",
        f"integrator {run.integrator}",
    ]
    if run.sampling_period:
        parts.append(f"V sampled every {run.sampling_period} s (x continuous)")
    if run.noise_power:
        parts.append(
            f"noise power {run.noise_power:g}, sample time {run.noise_sample_time or run.dt} s,"
            f" seeds {run.seeds}"
        )
    if run.delay:
        parts.append(f"delay {run.delay} s (zero control before it elapses)")
    parts.append(f"tail window {run.tail_window} s")
    return "; ".join(parts)


def _interval_view(iv: pd.DataFrame) -> pd.DataFrame:
    """The per-interval table of Figs. 2-3 as printed: each empty cell says why it is empty.

    measured_rate is NaN where the interval's second half holds fewer than two finite |x| > 0
    (|x| = 0 there once it has underflowed), loop_rate where the held ln V_i is not finite,
    zero_at where |x| has no exact zero in the interval (measurements.interval_rates).
    """
    view = iv.astype(object)
    for i, row in iv.iterrows():
        if np.isnan(row.measured_rate):
            view.at[i, "measured_rate"] = (
                "n/a: |x| = 0" if np.isfinite(row.zero_at) else "n/a: < 2 finite |x| > 0"
            )
        if np.isnan(row.loop_rate):
            view.at[i, "loop_rate"] = "n/a: ln V_i not finite"
        if np.isnan(row.zero_at):
            view.at[i, "zero_at"] = "none (no exact 0)"
    return view


def _interval_sentence(iv: pd.DataFrame, dt: float, smallest: float) -> str:
    """What the per-interval rates of Figs. 2-3 show, in measured numbers."""
    finite = np.isfinite(iv.measured_rate.to_numpy())
    r = iv.measured_rate.to_numpy()[finite]
    t = iv.t_i.to_numpy()[finite]
    if r.size < 2:
        return "Too few intervals with a measurable rate to compare them."
    grows = bool(np.all(np.diff(r[r.size // 2 :]) > 0))
    # every fall between neighbouring intervals is named: "grow" must not hide one
    falls = np.flatnonzero(np.diff(r) <= 0)
    if falls.size == 0:
        trend = "they grow at every sample"
    else:
        named = ", ".join(
            f"{r[i]:.3g} -> {r[i + 1]:.3g} from t = {t[i]:g} to {t[i + 1]:g} s" for i in falls[:3]
        )
        more = f" and {falls.size - 3} more" if falls.size > 3 else ""
        since = int(falls[-1]) + 1
        trend = f"they do not grow at every sample (they fall {named}{more})"
        if since < r.size - 1:
            trend += f"; they grow at every sample from t = {t[since]:g} s on"
    text = f"Measured rates from {r[0]:.3g} to {r[-1]:.3g} per s; {trend}" + (
        " (over the second half of the intervals faster than any fixed exponential, never "
        "0 in exact arithmetic: the hyperexponential, not finite-time, decay of "
        "Proposition 1)."
        if grows
        else "."
    )
    zero = iv[iv.zero_at.notna()]
    if len(zero):
        row = zero.iloc[0]
        decades = row.loop_rate * dt / math.log(10)
        text += (
            f" |x| is exactly 0 from t = {row.zero_at:.4g} s, inside the interval from "
            f"{row.t_i:g} s whose held gain gives the linear loop the rate {row.loop_rate:.3g} "
            f"per s: over one step of {dt:g} s a factor 10^{-decades:.3g}"
            + (
                f", which takes |x| = {smallest:.3g} below the smallest float64 (4.9e-324): "
                "the exponential underflows to 0; it is not a finite-time settling."
                if math.log10(smallest) - decades < -323.3
                else "; the step maps x to 0 although the factor is representable: "
                "look at the integrator before reading this zero as finite time."
            )
        )
    return text


def _theorem5_lines(m: dict) -> list[str]:
    """The Theorem 5 section: its conditions for the shipped designs, and the measured decay."""
    L = [
        "## Theorem 5: its conditions, evaluated",
        "",
        "For the paper's P, K at each mu the figures use (the shipped designs): the LMI rate "
        "gamma and lambda_min(HP + PH) (hyperjax.design.certify); the largest alpha_1 with "
        "rho^mu(V) >= ln((-ln V + ln(e-1))/ln(e-1)) + alpha_1 on V in (0, 1] (the proof needs "
        "alpha_1 > 0 for its rate alpha = (gamma, alpha_1, ln(e-1))); the smallest ratio of "
        "rho(V) to (-ln V + 1)/(2.2 ln(e-1)) (>= 1: the chain behind (strus) holds); k = "
        "sqrt(lambda_min(P))/2.2 of (strus).",
        "",
    ]
    rows = []
    for mu in (0.5, 0.2):
        c = m[f"theorem5_mu{mu}"]
        rows.append(
            [
                f"{mu:g}",
                f"{c['gamma']:.4g}",
                f"{c['hp_min_eig']:.4g}",
                f"{c['alpha1']:.3g} (at ln V = {c['alpha1_at_log_v']:.3g})",
                f"{c['chain_ratio_min']:.4g}",
                f"{c['k_strus']:.4g}",
            ]
        )
    L += [
        markdown_table(
            ["mu", "gamma", "lambda_min(HP+PH)", "largest alpha_1", "rho chain ratio", "k"], rows
        ),
        "",
    ]
    for mu in (0.5, 0.2):
        a1 = m[f"theorem5_mu{mu}"]["alpha1"]
        L.append(
            f"- mu = {mu:g}: "
            + (
                f"alpha_1 = {a1:.3g} > 0 exists (barely): the rate (gamma, alpha_1, ln(e-1)) is "
                "available."
                if a1 > 0
                else f"no alpha_1 > 0 exists (the best is {a1:.3g}): the step of the proof that "
                "turns the decrease inequality into the nested-exponential rate alpha does not "
                "hold for this mu; the decrease inequality itself is checked below."
            )
        )
    t5 = m["theorem5_along"]
    if t5 is None:
        return [*L, "", "The Figs. 4-5 run never enters x'Px < 1: no trajectory check.", ""]
    L += [
        "",
        f"Along the exact-V trajectory of Figs. 4-5 (mu = 0.2), at the states inside x'Px < 1 "
        f"(from t = {t5['t_inside']:.4g} s, ln V = {t5['log_v_inside']:.3g}): smallest ln-slack "
        f"of (normus) {t5['normus_lower_slack']:.3g} (lower bound) and "
        f"{t5['normus_upper_slack']:.3g} (upper bound), of (strus) {t5['strus_slack']:.3g} "
        "(>= 0: holds). The proof's decrease inequality d ln V/dt <= -gamma (1 + V/(e-1)) "
        "rho(V)^(1+mu) bounds the time to reach each level of ln V; the bound stays finite "
        "as ln V -> -inf, so the inequality itself guarantees convergence in finite time, "
        f"by t = {t5['guaranteed_collapse']:.4g} s (measured: |x| = 0 exactly at "
        f"{m['fig4_5_time_to_0']:.4g} s):",
        "",
        frame_markdown(t5["levels"]),
        "",
        "Measured times at or below the guaranteed ones: "
        f"{bool(np.all(t5['levels'].measured_time <= t5['levels'].guaranteed_time))}. The "
        "relative decrease margin along the same trajectory is in the Figs. 4-5 section.",
        "",
    ]
    return L


def _classifier_lines() -> list[str]:
    """The rate classifier's confusion matrix on its labelled calibration set, as Markdown."""
    cm = confusion_matrix()
    cases = int(cm.to_numpy().sum())
    undecided = int(cm["indeterminate"].sum()) if "indeterminate" in cm else 0
    right = sum(int(cm.loc[t, t]) for t in cm.index if t in cm.columns)
    wrong = cases - right - undecided  # any other answer, not_decaying included
    rows = [[t, *(str(int(v)) for v in cm.loc[t])] for t in cm.index]
    return [
        "The classifier was calibrated on a labelled set of closed forms with noise "
        "(hyperjax.analysis.rates.calibration_set: exponentials of linear systems with "
        "real, repeated "
        "and complex poles, nested exponentials of degrees 1 and 2, (T - t)^p, (1 + t)^-p, "
        "truncated windows, and accelerating rates that must not be called exponential: "
        "e^(-t^2), (T - t)^p and nested exponentials cut early, alone and after the transient "
        "growth of a non-normal linear system, the shape of the exact-V runs below). On its "
        f"{cases} curves it gives {wrong} wrong definite labels and "
        f"answers 'indeterminate' {undecided} times (rows: true class, columns: answer):",
        "",
        markdown_table(["true \\ answer", *cm.columns], rows),
        "",
    ]


def write_report(
    out: Path,
    cfg: PaperConfig,
    m: dict,
    comp: pd.DataFrame,
    claims: pd.DataFrame,
    *,
    command: str = "hyperjax figures configs/paper.yaml --out results/paper",
    scale: float = 1.0,
) -> None:
    """REPORT.md: per figure, the claim, the measured numbers, the verdict.

    One step per section: the introduction, each figure, the claims study, Theorem 5 along a
    trajectory, and what decides the verdict.

    ``command`` is the command line that made the run; with ``scale`` < 1 the report says at
    its top and at every verdict that the horizons were shortened (a verdict may differ there).
    """
    # every verdict of a shortened run says so where it is read
    reduced = f" (at reduced scale --scale {scale:g}, not the full runs)" if scale < 1 else ""
    sections = (
        _intro_lines(cfg, m, command, scale),
        _fig1_lines(m),
        _fig2_3_lines(cfg.example1, m, reduced),
        _fig4_5_lines(cfg.example2, m, reduced),
        *(_comparison_lines(*spec, getattr(cfg, spec[0]), comp, reduced) for spec in _COMPARISONS),
        _claims_lines(cfg, claims),
        _theorem5_lines(m),
        _what_decides_lines(),
    )
    write_atomic(out / "REPORT.md", "\n".join(line for lines in sections for line in lines))


def _intro_lines(cfg: PaperConfig, m: dict, command: str, scale: float) -> list[str]:
    """The title, the run's provenance, the certificate, the integrator and the classifier."""
    cert5, cert2 = certify(PAPER_P, PAPER_K, 0.5), certify(PAPER_P, PAPER_K, 0.2)
    icheck = m["integrator_check"]
    return [
        f"# {cfg.name}: the paper's experiments, measured",
        "",
        *_reduced_scale_lines(scale),
        f"Generated by `{command}`; every number "
        "below comes from that run. P and K are the paper's (Example 1). Their independent "
        "certificate "
        f"(hyperjax.design.certify): finite-time rate a = {cert5.finite_time_rate:.4g}; "
        "hyperexponential "
        f"rate gamma = {cert5.hyperexponential_rate:.4g} (mu = 0.5) and "
        f"{cert2.hyperexponential_rate:.4g} (mu = 0.2). All experiments use the exact "
        "integrator: the closed form of the linear loop frozen over each step (V, and so the "
        "gain, held for the step of dt), or of the held input under delay. Freezing V is an "
        "error of its own; against a continuous-V solution (scipy DOP853, rtol 1e-12, V solved "
        "at every evaluation) from the Figs. 4-5 start (HE, exact V, dt = "
        f"{m['fig4_5_dt']:g}) the relative difference of x is "
        + ", ".join(f"{r.relative_difference:.2g} at t = {r.t:g} s" for r in icheck.itertuples())
        + ".",
        "",
        "The paper-V rows use Remark 1's bisection with the recursion "
        + ", ".join(
            sorted({f"'{s.recursion}'" for s in cfg.solvers if s.kind == "paper"}) or ["(none)"]
        )
        + " ('combined': each comparison evaluates the family's combined ILF, Q1 for V <= 1 and "
        "Q2 for V > 1; 'printed': x' D(rho(V)) P D(rho(V)) x for every V, as printed; the two "
        "differ only for HE and only while the bracket lies above V = 1, as it does from the "
        "start x0 = (1, 0, 0) outside x'Px < 1 of Fig. 6 and of the claims study).",
        "",
        "Verdicts on a rate (Figs. 2-5) come from hyperjax.analysis.rates.fit_rate's class "
        "of |x(t)|: "
        "only 'hyperexponential' counts as the claim reproduced. 'finite_time' does not: a "
        "decay that reaches 0 satisfies every hyperexponential bound trivially but cannot show "
        "the paper's point, a hyperexponential decay that is not finite-time.",
        "",
        *_classifier_lines(),
    ]


def _fig1_lines(m: dict) -> list[str]:
    """Fig. 1: the rate estimator on the plotted closed forms."""
    return [
        "## Fig. 1: rates of convergence",
        "",
        "![fig1](fig1_rates.png)",
        "",
        "The rate estimator (hyperjax.analysis.rates.fit_rate) applied to the plotted "
        "curves returns "
        + ", ".join(f"r = {r}: {k} degree {d}" for r, (k, d) in m["fig1_fit_degrees"].items())
        + f", and '{m['fig1_ft_kind']}' for (1 - 0.8t)^1.25.",
        "",
    ]


def _fig2_3_lines(run: Run, m: dict, reduced: str) -> list[str]:
    """Figs. 2-3: Example 1, FT control with V sampled; per-interval rates, the verdict."""
    tag = "fig2_3"
    L = _figure_head(
        tag,
        "Figs. 2-3: Example 1, FT control, V sampled",
        run,
        "sampled-time FT control (contrmimo) converges hyperexponentially (Proposition 1).",
    )
    iv = m[f"{tag}_intervals"]
    L += [
        f"Measured over the whole horizon: |x(t)| fitted as {m[f'{tag}_fit']}; |x| <= 1e-12 "
        f"{_when(m[f'{tag}_time_to_1e-12'])}, |x| = 0 exactly {_when(m[f'{tag}_time_to_0'])} "
        f"(smallest positive |x| before it {m[f'{tag}_smallest_positive_norm']:.3g}); worst "
        "relative Lyapunov decrease margin along the trajectory "
        f"{m[f'{tag}_worst_lyapunov_margin']:.3g} (>= 0: the decrease inequality holds at every "
        f"simulated state). V_i decreases at every sample: "
        f"{m[f'{tag}_v_decreases_at_every_sample']}.",
        "",
        "Between two samples V_i is held, the loop is linear (y' = l_i^mu (A + BK) y, y = "
        "D(l_i) x, l_i = 1/V_i) and |x| decays exponentially: x(t) is never 0 in exact "
        "arithmetic. Per interval, the held ln V_i, the decay rate of |x| measured over the "
        "interval's second half and the linear loop's rate l_i^mu * (-max Re eig(A + BK)):",
        "",
        frame_markdown(_interval_view(iv)),
        "",
        _interval_sentence(iv, run.dt, m[f"{tag}_smallest_positive_norm"]),
        "",
        f"Fitted before that interval (t <= {m[f'{tag}_pre_end']:.4g} s, no zero in the window):"
        f" {m[f'{tag}_pre_fit']}.",
        "",
    ]
    text, _ = rate_verdict(
        m[f"{tag}_pre_kind"], m[f"{tag}_pre_degree"], diverged=m[f"{tag}_diverged"]
    )
    text_all, _ = rate_verdict(m[f"{tag}_kind"], m[f"{tag}_degree"], diverged=m[f"{tag}_diverged"])
    L += [
        f"Verdict{reduced} (window before the underflow): {text} "
        f"(fitted kind '{m[f'{tag}_pre_kind']}'). "
        f"Whole horizon: {text_all} (fitted kind '{m[f'{tag}_kind']}'; the zero there is the "
        "underflow).",
        "",
    ]
    return L


def _fig4_5_lines(run: Run, m: dict, reduced: str) -> list[str]:
    """Figs. 4-5: Example 2, HE control; collapse times and the verdict."""
    tag = "fig4_5"
    L = _figure_head(
        tag,
        "Figs. 4-5: Example 2, HE control",
        run,
        "the HE control (hypcon) is hyperexponentially stable of degree 1 (Theorem 5).",
    )
    text, _ = rate_verdict(m[f"{tag}_kind"], m[f"{tag}_degree"], diverged=m[f"{tag}_diverged"])
    L += [
        f"Measured: |x(t)| fitted as {m[f'{tag}_fit']}; smallest log10 V = "
        f"{m[f'{tag}_min_log10_v']:.4g}; worst relative Lyapunov decrease margin along the "
        f"trajectory {m[f'{tag}_worst_lyapunov_margin']:.3g} (>= 0: the decrease inequality "
        "holds at every simulated state).",
        "",
        (
            "With V computed exactly the HE law converges in finite time"
            if np.isfinite(m[f"{tag}_time_to_0"])
            else "With V computed exactly the HE law does not reach 0 within the horizon"
        )
        + "; inside x'Px < 1 it is the FT law (MATH.md point 1). Collapse times from x0, "
        f"same settings, exact V: HE reaches |x| <= 1e-12 {_when(m[f'{tag}_time_to_1e-12'])} "
        f"and |x| = 0 exactly {_when(m[f'{tag}_time_to_0'])}; FT "
        f"{_when(m[f'{tag}_other_time_to_1e-12'])} and {_when(m[f'{tag}_other_time_to_0'])}.",
        "",
        f"Verdict{reduced}: {text} (fitted kind '{m[f'{tag}_kind']}'). The HE law with exact V is "
        "hyperexponential only in the trivial sense of a finite-time law; a hyperexponential "
        "decay that is not finite-time appears with V sampled (Figs. 2-3); the paper solver's "
        "runs are classified in Fig. 6, before and after their floor time.",
        "",
    ]
    return L


# Figs. 6-8: (tag, which is also the config section; title; metric; the paper's claim)
_COMPARISONS = (
    (
        "fig6",
        "Fig. 6: HE vs FT, no perturbation",
        "time_to_1e-6",
        "HE (red) and FT (blue) both converge; the figure compares their transients.",
    ),
    (
        "fig7",
        "Fig. 7: measurement noise",
        "tail_max_norm",
        "HE is less sensitive to measurement noise than FT (smaller residual |x|).",
    ),
    (
        "fig8",
        "Fig. 8: delay in the control channel",
        "tail_max_norm",
        "HE does better than FT with a delay in the control channel.",
    ),
)


def _comparison_lines(
    tag: str, title: str, metric: str, claim: str, run: Run, comp: pd.DataFrame, reduced: str
) -> list[str]:
    """One of Figs. 6-8: the HE/FT ratio table, per-solver verdicts, floors, rate fits."""
    part = comp[comp.figure == tag]
    table = ratio_table(part, metric)
    paired = (
        "paired by noise seed"
        if len(run.seeds) > 1 and run.noise_power
        else ("one deterministic run per controller")
    )
    L = _figure_head(tag, title, run, claim)
    L += [f"Measured HE/FT ratio of {metric} ({paired}):", "", frame_markdown(table), ""]
    for _, row in table.iterrows():
        sub = part[part.solver == row.solver]
        he = sub[sub.controller == "hyperexponential"].set_index("seed")[metric]
        ft = sub[sub.controller == "finite_time"].set_index("seed")[metric]
        if tag == "fig6":
            L.append(
                f"- {row.solver}: HE reaches |x| <= 1e-6 {_when(row.he_median)}, FT "
                f"{_when(row.ft_median)}."
            )
        else:
            spread = (
                f"median ratio {row.ratio_median:.3g}, range {row.ratio_min:.3g}-"
                f"{row.ratio_max:.3g}"
                if row.seeds > 1
                else f"ratio {row.ratio_median:.3g}"
            )
            L.append(
                f"- {row.solver}: {verdict(he_over_ft(he, ft.loc[he.index]))} ({spread}){reduced}."
            )
    floors = floor_table(part)
    if not floors.empty:
        L += [
            "",
            "The paper solver's floor (from the simulated traces; medians over seeds): the "
            "time V_i first equals Vmin, the gain l(Vmin) left (HE: rho(Vmin) = "
            "ln(1 + (e-1)/Vmin); FT: 1/Vmin), the decay rate l^mu * (-max Re eig(A + BK)) "
            "of the linear loop it leaves, and the fraction of the run at the floor:",
            "",
            frame_markdown(floors),
        ]
    if tag == "fig6" and "fit_before_floor" in part:
        ph = part[part.fit_before_floor.fillna("") != ""]
        L += ["", "Rate of |x| before and after the floor time (paper solver):", ""]
        L += [
            f"- {r.solver}, {r.controller}: before {r.t_floor:.4g} s: {r.fit_before_floor}; "
            f"after: {r.fit_after_floor} (the floored loop's rate: {r.floor_rate:.3g})."
            for r in ph.itertuples()
        ]
    L += [
        "",
        "Rate fits per run:",
        "",
        frame_markdown(part[["solver", "controller", "seed", "rate_fit"]].drop_duplicates()),
        "",
    ]
    return L


def _claims_lines(cfg: PaperConfig, claims: pd.DataFrame) -> list[str]:
    """The claims study: HE/FT as each perturbation grows, from both starts."""
    L = [
        "## Beyond the paper: HE/FT as the perturbation grows",
        "",
        f"Base settings: {_run_line(cfg.claims.base)}. One axis is varied at a time; the "
        "metric is the RMS of |x| over the tail window, ratio HE/FT of the two at the same "
        "level, paired by seed (< 1: HE's tail is the smaller one at that level; the ratio "
        "compares the controllers at one level, it does not measure how either degrades as "
        "the level grows). A level without noise is deterministic: its seeds repeat one run. "
        f"Each level runs from x0 = {tuple(cfg.claims.base.x0)} and from "
        f"{tuple(cfg.claims.inside_x0)} inside x'Px < 1, where HE and FT are one feedback "
        "with exact V.",
        "",
        frame_markdown(claims),
        "",
    ]
    base = cfg.claims.base
    for (start, solver), part in claims.groupby(["start", "solver"], sort=False):
        for axis, sub in part.groupby("axis", sort=False):
            words = [_every_seed(base, axis, v) for v in sub.level]
            sides = []
            for every in dict.fromkeys(words):
                rows = sub[[w == every for w in words]]
                better = rows[rows.ratio_max < 1 - TIE]["level"].tolist()
                worse = rows[rows.ratio_min > 1 + TIE]["level"].tolist()
                sides.append(
                    f"HE better by more than {TIE:.0%} {every} for {better or 'no level'}; FT "
                    f"better for {worse or 'no level'}"
                )
            L.append(f"- {start.split(' (')[0]}, {solver}, {axis}: " + "; ".join(sides) + ".")
    outer = outer_region_rows(claims)
    L += [
        "",
        "Where the outside start changes the answer (the outer region x'Px >= 1 decides):",
        "",
    ]
    L += [frame_markdown(outer) if not outer.empty else "no level: both starts agree.", ""]
    return L


def _every_seed(base: Run, axis: str, level: float) -> str:
    """How many runs a claims level's verdict rests on, in words: with no noise at that level
    (the noise_power axis sets it, the others keep the base run's) its seeds repeat one run."""
    noise = level if axis == "noise_power" else base.noise_power
    if noise == 0:
        return "in the single (deterministic) run"
    return "in the single run (one seed)" if len(base.seeds) == 1 else "at every seed"


def _what_decides_lines() -> list[str]:
    """What decides the verdict: exact V makes FT and HE one feedback inside x'Px < 1."""
    return [
        "## What decides the verdict",
        "",
        "With V computed exactly, FT and HE are the same feedback inside x'Px < 1 (MATH.md point "
        "1; tested in tests/test_controllers.py): any difference in Figs. 6-8 inside the "
        "ellipsoid comes from how V is computed in real time. The paper solver's floor Vmin "
        "caps the HE gain at rho(Vmin) ~ ln(1/Vmin) and the FT gain at 1/Vmin; the floor "
        "tables above give when each controller reaches it and for how much of the run it "
        "stays there. Where neither reaches it (t_floor = inf in a figure's floor table), a "
        "difference between the two under Remark 1's solver comes from the bisection itself "
        "(V_i = b after a fixed number of STEPs per update), not from the floor.",
        "",
    ]


def _reduced_scale_lines(scale: float) -> list[str]:
    if scale >= 1.0:
        return []
    return [
        f"**Reduced scale: --scale {scale:g}.** Every horizon was multiplied by {scale:g} (the "
        "tail windows and sample periods shortened with it, at most two seeds): the numbers "
        "and verdicts below are of these shortened runs, not of the paper's experiments, and a "
        "verdict may differ from the full run's. Run without --scale for the verdicts of record.",
        "",
    ]
