"""Plots and report.md of ``hyperjax worstcase`` (tables come from "
"``hyperjax.studies.worstcase.study``)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from hyperjax.analysis import margins as mg
from hyperjax.studies.figures import frame_markdown
from hyperjax.studies.io import write_atomic
from hyperjax.studies.report import _save, subplots

_STYLE = {"gradient": "C0-", "random": "C1--", "cma": "C2-.", "typical": "C7:"}


def _plot_budget(out: Path, study: str, curves: pd.DataFrame) -> str:
    groups = list(curves.groupby(["controller", "solver"], sort=False))
    fig, axes = subplots(
        1, len(groups), figsize=(4.2 * len(groups), 3.2), squeeze=False, layout="constrained"
    )
    for ax, ((controller, solver), df) in zip(axes[0], groups, strict=True):
        for method, d in df.groupby("search", sort=False):
            ax.plot(d.rollouts, d.worst_so_far, _STYLE.get(method, "-"), label=method)
        ax.set_xscale("log")
        ax.set_title(f"{controller}, {solver}", fontsize=9)
        ax.set_xlabel("cost [forward rollouts]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0][0].set_ylabel("worst objective so far")
    name = f"plots/budget_{study}.png"
    _save(fig, out / name)
    return name


def _plot_trajectories(out: Path, study: str, trajectories: dict) -> str:
    items = [(k, v) for k, v in trajectories.items() if k[0] == study]
    fig, axes = subplots(
        1, len(items), figsize=(4.2 * len(items), 3.2), squeeze=False, layout="constrained"
    )
    for ax, ((_, controller, solver), tr) in zip(axes[0], items, strict=True):
        t = np.asarray(tr["t"])
        for label, y in tr.items():
            if label == "t":
                continue
            lab = "typical (random draw)" if label == "typical" else f"worst ({label})"
            ax.semilogy(t, np.maximum(np.asarray(y), 1e-300), _STYLE.get(label, "-"), label=lab)
        ax.set_title(f"{controller}, {solver}", fontsize=9)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel("|x(t)|")
    name = f"plots/trajectories_{study}.png"
    _save(fig, out / name)
    return name


def _plot_margins(out: Path, margins: pd.DataFrame) -> str:
    kinds = list(margins.margin.unique())
    fig, axes = subplots(
        1, len(kinds), figsize=(4.0 * len(kinds), 3.0), squeeze=False, layout="constrained"
    )
    for ax, kind in zip(axes[0], kinds, strict=True):
        d = margins[margins.margin == kind]
        labels = [f"{c}\n{s}" for c, s in zip(d.controller, d.solver, strict=True)]
        vals = d.value.to_numpy(dtype=float)
        err = np.vstack([vals - d.bracket_low, d.bracket_high - vals])
        ax.bar(range(len(d)), np.nan_to_num(vals), yerr=np.nan_to_num(np.abs(err)), color="C0")
        ax.set_xticks(range(len(d)), labels, fontsize=6)
        ax.set_title(kind, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    name = "plots/margins.png"
    _save(fig, out / name)
    return name


def _plot_exponents(out: Path, raw: list[dict]) -> str:
    """One row per controller x solver, one column per axis: tail max |x_i| against level."""
    loops = list(dict.fromkeys((r["controller"], r["solver"]) for r in raw))
    # "worst_noise (random search)" shares the column of "worst_noise"
    axes_names = list(dict.fromkeys(r["_raw"].split(" ")[0] for r in raw))
    fig, axes = subplots(
        len(loops),
        len(axes_names),
        figsize=(3.2 * len(axes_names), 2.6 * len(loops)),
        squeeze=False,
        layout="constrained",
    )
    for r in raw:
        row, col = (
            loops.index((r["controller"], r["solver"])),
            axes_names.index(r["_raw"].split(" ")[0]),
        )
        ax = axes[row][col]
        lv = np.asarray(r["levels"])
        tm = np.asarray(r["tail_max"])
        for i in range(tm.shape[1]):
            ax.loglog(lv, np.maximum(tm[:, i], 1e-300), "o", ms=3, label=f"x{i + 1}")
        ax.set_title(f"{r['controller']}, {r['solver']}: {r['_raw']}", fontsize=7)
        ax.grid(alpha=0.3)
    for j, name in enumerate(axes_names):
        axes[-1][j].set_xlabel(name)
    for i in range(len(loops)):
        axes[i][0].set_ylabel("tail max |x_i|")
    axes[0][0].legend(fontsize=7)
    name = "plots/exponents.png"
    _save(fig, out / name)
    return name


def _exponents_section(cfg, exps: pd.DataFrame, raw: list[dict]) -> list[str]:
    """The accuracy-exponent text: how the fits are made, what each regime predicts (the
    derivations are in hyperjax.analysis.margins), the table and why each axis is in its
    regime."""
    e, dt = cfg.exponents, cfg.loop.dt
    hold = e.noise_sample_time or dt
    view = exps.drop(columns=["levels", "log_c"])
    # no number where no prediction applies (the regime column says why)
    view["predicted"] = ["" if math.isnan(v) else f"{v:.3g}" for v in view.predicted]
    for col in ("p", "p_low", "p_high"):  # NaN: fewer than two levels with |x_i| > 0
        view[col] = ["n/a: no fit" if math.isnan(v) else v for v in view[col]]
    lines = [
        "## Accuracy exponents",
        "",
        "Fit of ln s_i = ln c + p_i ln(level) by least squares over every level and seed, "
        "s_i a tail statistic of |x_i| over the last "
        f"{cfg.loop.tail_window:g} s (`fit`: which statistic, against which level). "
        "`p_low`, `p_high`: the 95% pairs-bootstrap interval widened to the smallest and "
        "largest of `local_slopes`, the slopes between neighbouring levels (smallest levels "
        "first) of the mean ln s_i over seeds: where the local slopes drift, the fit is not "
        "in its asymptotic regime, the interval holds the drift and no prediction is judged "
        "against it (`inside`, below). "
        + (
            f"Noise: Gaussian measurement noise in every component, standard deviation eps "
            f"(the level), held for t_c = {hold:g} s, {e.seeds} seeds per level. "
            if e.noise is not None
            else ""
        )
        + "Delay and sampling period: no random input, one run per level"
        + (
            "; sampling "
            + " and ".join(
                {
                    "lyapunov": "`lyapunov` (V only, axis `sampling_period`)",
                    "zoh": "`zoh` (control held, axis `sampling_period_zoh`)",
                }[m]
                for m in e.sampling_modes
            )
            if e.sampling_period is not None
            else ""
        )
        + ". "
        + (
            f"Runs of {e.horizon:g} s for these axes (the search's are {cfg.loop.horizon:g} s). "
            if e.horizon
            else ""
        )
        + (
            "`worst_noise`: the worst noise bounded by eps in L-inf, piecewise constant on "
            f"{e.worst_noise.sample_time:g} s, found at each level by the search of this "
            "loop's solver (gradient for exact V, random search for Remark 1's); it is a "
            "lower bound on the worst case of that class, not the homogeneity worst case "
            "(its hold does not follow the dilation). "
            if e.worst_noise is not None
            else ""
        ),
        "",
        "What homogeneity predicts depends on the class of the perturbation (MATH.md point "
        "11; derivations in `hyperjax.analysis.margins`). The FT loop is homogeneous of "
        "degree -mu with weights r_i = 1 + (n - i) mu, its time scale at amplitude l^-r_i is "
        "l^-mu that of the unit level; with exact V the HE feedback is the same function "
        "inside x'Px < 1 (MATH.md point 1), so the same predictions apply to it there:",
        "",
        "- bounded noise that may vary on the loop's time scale (A. Levant, Automatica 41(5), "
        "2005; E. Bernuau, D. Efimov, W. Perruquetti, A. Polyakov, J. Franklin Inst. 351(4), "
        "2014), and slow noise (held for more than "
        f"{mg.SLOW_ABOVE:g}x the loop's slowest time constant: a sequence of settled step "
        "responses): "
        "p_i = r_i / r_1, on the tail max;",
        f"- white noise (held for less than {mg.WHITE_BELOW:g}x the loop's fastest time "
        "constant), intensity "
        "eps^2 t_c: time-scaling a white noise by l^mu multiplies its intensity by l^-mu, the "
        "weight becomes r_i + mu / 2 and p_i = 2 r_i / (2 r_1 + mu), exact in law for the "
        "tail RMS (the tail max also sees the number of loop time constants in its fixed "
        "window change with eps);",
        "- a delay tau, or a control held over h (zoh): p_i = r_i / mu; the delay is fitted "
        "against the lag tau + dt / 2 as well (the applied input is also held over each "
        "integration step);",
        "- V sampled only (`lyapunov`, Proposition 1 / Corollary 2): the loop converges, no "
        "residual set to scale, no prediction; Remark 1's floor caps the gain at a level l_f: "
        "where the residuals need more, the loop there is linear (noise: p_i = 1; a delay "
        "below its margin converges).",
        "",
        "The regime is decided from the simulation: the loop's time constants at the "
        "measured residual of each level (tail max, seeds averaged in log; l^mu (A + BK) "
        "with l the ILF level there, capped at the floor), against t_c. `predicted` is "
        "printed only on the fit it is about and only where its regime holds at every level; "
        "a component whose tail at the smallest level is within "
        f"{mg.ABOVE_UNPERTURBED:g}x of the unperturbed loop's is `not applicable (unperturbed "
        "tail)`. `inside`: `yes` where the prediction lies in [`p_low`, `p_high`], `no` where "
        "it does not, `indeterminate` where the local slopes spread (largest minus smallest) "
        f"by more than {mg.SLOPE_SPREAD:g}: the fit is not in one asymptotic regime, p is no "
        "estimate of the asymptotic exponent, and an interval widened to drifting slopes "
        "neither confirms nor refutes the prediction (and where there is no fit at all).",
        "",
        frame_markdown(view, ".3g"),
        "",
        *_indeterminate_notes(exps),
        "Regimes (unperturbed tail max |x_i| of each loop in brackets):",
        "",
    ]
    for r in raw:
        reg = r.get("regime")
        if reg is None:
            continue
        tails = ", ".join(f"{v:.2g}" for v in reg["unperturbed"])
        lines.append(
            f"- {reg['controller']} / {reg['solver']} / {reg['axis']} ({tails}): "
            f"**{reg['regime']}**: {reg['why']}."
        )
    lines.append("")
    return lines


def _margin_gap(row, col: str) -> str:
    """Why a cell of the margins table is empty (study._delay_meaning and _THRESHOLD_TEST)."""
    if col in ("value", "bracket_low", "bracket_high"):
        return "n/a: none passes" if row.status == "none" else "n/a"
    if row.margin != "delay":
        return "n/a: delay only"  # a threshold test has no level, floor or closed form
    if row.controller == "linear":
        return "n/a: linear law"
    if row.solver == "exact":
        return "n/a: exact V, no floor"
    if col == "linear_check_s" and row.level_at_threshold <= row.floor_level:
        return "n/a: floor not reached"
    return "n/a"


def _margins_view(margins: pd.DataFrame) -> pd.DataFrame:
    """The margins table as printed: each empty cell says why it is empty."""
    view = margins.astype(object)
    for i, row in margins.iterrows():
        for col in margins.columns:
            v = row[col]
            if isinstance(v, float) and math.isnan(v):
                view.at[i, col] = _margin_gap(row, col)
    return view


def _indeterminate_notes(exps: pd.DataFrame) -> list[str]:
    """One line per 'indeterminate' verdict of the exponents table: the printed local slopes
    whose spread decides it."""
    lines = []
    for r in exps[exps.inside == "indeterminate"].itertuples():
        local = [float(v) for v in r.local_slopes.split()]
        why = (
            f"local slopes from {min(local):.3g} to {max(local):.3g} (a spread above "
            f"{mg.SLOPE_SPREAD:g}): not asymptotic, so p = "
            f"{r.p:.3g} is not compared with the prediction {r.predicted:.3g}"
            if not math.isnan(r.p)
            else "no fit (fewer than two levels with |x_i| > 0)"
        )
        lines.append(
            f"- {r.controller} / {r.solver} / {r.axis} / {r.fit} / {r.component}: "
            f"**indeterminate**: {why}."
        )
    return [*lines, ""] if lines else []


def _fmt_cost(v) -> str:
    return "never" if v is None or (isinstance(v, float) and math.isinf(v)) else f"{v:.0f}"


def _summary_table(search: pd.DataFrame) -> pd.DataFrame:
    """Per study, controller and solver: each search's worst value, and the cost ratio.

    cost_ratio: rollouts the second search needed to reach its own worst value over the
    rollouts the first needed to reach that same value (> 1: the first got there cheaper); in
    words where the first never reached it within its budget (no ratio exists).
    """
    rows = []
    for (study, controller, solver), d in search.groupby(
        ["study", "controller", "solver"], sort=False
    ):
        first, second = d.iloc[0], d.iloc[1]
        reach = first.rollouts_to_other_worst
        ratio = (
            second.rollouts_to_worst / reach
            if math.isfinite(reach)
            else f"n/a: {first.search} never reached {second.search}'s worst"
        )
        rows.append(
            {
                "study": study,
                "controller": controller,
                "solver": solver,
                "searches": f"{first.search} / {second.search}",
                "worst_first": first.worst_value,
                "worst_second": second.worst_value,
                "gain_first_over_second": first.worst_value / second.worst_value,
                "cost_ratio": ratio,
            }
        )
    return pd.DataFrame(rows)


def write_outputs(
    cfg,
    out: Path,
    tables: dict,
    trajectories: dict,
    raw: list[dict],
    *,
    warnings: list[str] = (),
    overrides: list[str] = (),
) -> None:
    """Write plots/*.png and report.md from the tables of a worst-case run.

    ``warnings`` (results not to be trusted) head the report; ``overrides`` (``--set``) are
    listed under it.
    """
    s = cfg.search
    text = [
        f"# Worst-case robustness: {cfg.name}",
        "",
        *[f"**Warning: {w}.**\n" for w in warnings],
        cfg.description.strip(),
        "",
        *(
            [f"Config overrides (--set): {', '.join(f'`{o}`' for o in overrides)}.", ""]
            if overrides
            else []
        ),
        f"Loop: design {cfg.loop.design.source} mu = "
        f"{cfg.loop.design.mu[0]:g}; controllers {', '.join(cfg.loop.controllers)}"
        f"{' with integral action' if cfg.loop.integral else ''}"
        + (
            f", fed by the {cfg.loop.observer.label} observer of y = C x, C = {cfg.loop.output} "
            "(the measurement noise acts on y)"
            if cfg.loop.observer.kind != "state"
            else ""
        )
        + f"; dt "
        f"{cfg.loop.dt:g} s, horizon {cfg.loop.horizon:g} s, tail window "
        f"{cfg.loop.tail_window:g} s, integrator {cfg.loop.integrator}, x0 {cfg.loop.x0}, "
        f"Vmin {cfg.loop.v_min:g} (paper solver).",
        "",
        f"Objective: {s.objective}"
        + (f" (eps {s.eps:g})" if s.objective == "time_above_eps" else "")
        + f"; {s.restarts} restarts x {s.iterations} iterations, optimizer {s.optimizer} "
        f"(optax, learning rate {s.learning_rate:g} with cosine decay), seed {s.seed}.",
        "",
        "## Worst case found, per search at equal cost",
        "",
        "Cost is counted in forward rollouts; a gradient evaluation counts as "
        + (
            "its measured cost (`gradient_cost`, the time of a batched value-and-gradient call "
            "over a forward call, rounded up for the budget)"
            if s.gradient_cost == "measured"
            else f"{s.gradient_cost:g} forward rollouts (`search.gradient_cost` in the config)"
        )
        + ". With the exact V solver the searches are projected "
        "gradient ascent (`gradient`) and random search (`random`, uniform on the extreme "
        "points of the budget set); Remark 1's solver has no derivative, so there the searches "
        "are `random` and CMA-ES (`cma`, the `cma` package), at the budget of the exact "
        "solver's gradient search. `rollouts_to_worst`: cost at which a search reached its own "
        f"worst value (within {1e-3:g} relative); `rollouts_to_other_worst`: cost at which it "
        "reached the other search's worst value (`never`: not within its budget).",
        "",
    ]
    search = tables["search"]
    if not search.empty:
        text += ["### Summary", "", frame_markdown(_summary_table(search), ".4g"), ""]
        for study, d in search.groupby("study", sort=False):
            view = d[
                [
                    "controller",
                    "solver",
                    "search",
                    "worst_value",
                    "tail_max_norm_at_worst",
                    "typical_value",
                    "budget_rollouts",
                    "rollouts_to_worst",
                    "rollouts_to_other_worst",
                    "restart_median",
                    "restart_min",
                    "gradient_cost",
                ]
            ].copy()
            for col in ("budget_rollouts", "rollouts_to_worst", "rollouts_to_other_worst"):
                view[col] = [_fmt_cost(v) for v in view[col]]
            # only a gradient search has a gradient evaluation to cost
            view["gradient_cost"] = [
                "n/a: no gradient" if math.isnan(v) else v for v in view.gradient_cost
            ]
            text += [f"### Study `{study}`", "", frame_markdown(view, ".4g"), ""]
            curves = tables["curves"]
            text.append(f"![budget]({_plot_budget(out, study, curves[curves.study == study])})")
            text.append("")
            text.append(f"![trajectories]({_plot_trajectories(out, study, trajectories)})")
            text.append("")
    margins = tables["margins"]
    if not margins.empty:
        m = cfg.margins
        text += [
            "## Margins (batched bisection)",
            "",
            f"Converged means tail max |x| <= {m.threshold:g} and no divergence, from x0 = "
            f"{cfg.loop.x0}. Delay: largest input delay; saturation: smallest u_max; "
            "uncertainty: largest scale of the box whose worst case found (the search named "
            "in the table, per level) still converges. `bracket_*`: the last passing and first "
            "failing levels; status `none`: even the low end fails, `beyond`: the high end "
            "still passes.",
            "",
            "The same test measures different things (`kind`). With exact V the loop is "
            "homogeneous and no delay destabilises it: the residual set grows like "
            "tau^(r_i / mu), and the delay margin is the delay at which it reaches the "
            f"threshold {m.threshold:g}, an **amplitude-threshold margin** (it moves with the "
            "threshold, about as threshold^(mu / r_n): x_n, of the smallest weight, is the "
            "largest component of a small residual set), not a stability margin. With "
            "Remark 1's "
            "floor, when the gain level the loop needs at the threshold amplitude along x0 "
            "(`level_at_threshold`, the root l of x' D(l) P D(l) x = 1) exceeds the floor's "
            "(`floor_level`: rho(Vmin) for HE, 1/Vmin for FT), the loop there is the linear "
            "loop u = l_f^(mu-1) K D(l_f) x, the nominal loop A + BK time-scaled by l_f^mu: "
            "its delay margin is a **stability margin**, and `linear_check_s` prints its "
            "closed form tau = phi / (w_c l_f^mu) from the nominal loop's phase margin phi at "
            "crossover w_c (MATH.md point 10) beside the bisected value (which also carries "
            "the dt / 2 of the held input). Saturation and uncertainty margins are the "
            "threshold test itself (`threshold test`: loss of stability, a limit cycle above "
            "the threshold or a slow transient are not told apart).",
            "",
            frame_markdown(_margins_view(margins), ".4g"),
            "",
            f"![margins]({_plot_margins(out, margins)})",
            "",
        ]
    exps = tables["exponents"]
    if not exps.empty:
        text += _exponents_section(cfg, exps, raw)
        text += [f"![exponents]({_plot_exponents(out, raw)})", ""]
    text += [
        "Files: search.csv, curves.csv (worst value so far against cost), margins.csv, "
        "exponents.csv, config.resolved.yaml; parts/ holds one file per unit of work "
        "(resume with --resume).",
        "",
    ]
    write_atomic(out / "report.md", "\n".join(text))
