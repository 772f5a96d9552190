"""``hyperjax figures``: every experiment run, measured and reported; its command line."""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd

from hyperjax.errors import ConfigError
from hyperjax.studies.arguments import add_override_argument
from hyperjax.studies.config import (
    command_line,
)
from hyperjax.studies.figures.checks import continuous_v_check, theorem5_along, theorem5_conditions
from hyperjax.studies.figures.claims import claims_study
from hyperjax.studies.figures.config import _scaled, load_paper_config
from hyperjax.studies.figures.plots import compare_figure, example_figures, figure1
from hyperjax.studies.figures.report import write_report
from hyperjax.studies.io import write_atomic
from hyperjax.studies.outputs import staged_output


def run_figures(
    config_path: str | Path,
    out: str | Path,
    *,
    scale: float = 1.0,
    log=print,
    command: str | None = None,
    overrides=(),
) -> dict:
    """Run every figure of the config into ``out``; return the measurements dict.

    ``command`` is the command line restated in REPORT.md (default: this config into ``out``,
    with ``--scale`` when it is not 1).
    """
    if command is None:
        extra = ("--out", str(out), *(("--scale", f"{scale:g}") if scale != 1.0 else ()))
        command = command_line("figures", config_path, overrides, *extra)
    cfg = load_paper_config(config_path, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    m = figure1(out, cfg.fig1_horizon)
    log("fig1 done")
    ex1, ex2 = _scaled(cfg.example1, scale), _scaled(cfg.example2, scale)
    m.update(example_figures(out, ex1, "finite_time", "fig2_3", "Example 1 (FT, V sampled)")[0])
    log("figs 2-3 done")
    res, data = example_figures(out, ex2, "hyperexponential", "fig4_5", "Example 2 (HE)")
    m.update(res)
    m["fig4_5_dt"] = ex2.dt
    checkpoints = [c for c in (2.0, 4.0, 6.0) if c <= 0.6 * ex2.horizon] or [
        round(0.5 * ex2.horizon / ex2.dt) * ex2.dt
    ]
    m["integrator_check"] = continuous_v_check(
        "hyperexponential", ex2.mu, ex2.x0, data["t"], data["x"], checkpoints
    )
    for mu in (0.5, 0.2):
        m[f"theorem5_mu{mu}"] = theorem5_conditions(mu)
    m["theorem5_along"] = theorem5_along(data["t"], data["x"], data["log_v"], ex2.mu)
    log("figs 4-5 and checks done")
    comps = []
    for tag, run, title in (
        ("fig6", cfg.fig6, "Fig. 6: x0 = (1, 0, 0)"),
        ("fig7", cfg.fig7, "Fig. 7: noise"),
        ("fig8", cfg.fig8, "Fig. 8: delay"),
    ):
        comps.append(
            compare_figure(out, _scaled(run, scale), tag, title, cfg.solvers, phases=tag == "fig6")
        )
        log(f"{tag} done")
    comp = pd.concat(comps, ignore_index=True)
    claims = claims_study(_scaled(cfg.claims.base, scale), cfg.claims, cfg.solvers)
    log("claims study done")
    write_atomic(out / "measurements.csv", comp.to_csv(index=False, float_format="%.6g"))
    write_atomic(out / "claims.csv", claims.to_csv(index=False, float_format="%.6g"))
    write_report(
        out,
        cfg.model_copy(
            update={
                "example1": ex1,
                "example2": ex2,
                "fig6": _scaled(cfg.fig6, scale),
                "fig7": _scaled(cfg.fig7, scale),
                "fig8": _scaled(cfg.fig8, scale),
                "claims": cfg.claims.model_copy(update={"base": _scaled(cfg.claims.base, scale)}),
            }
        ),
        m,
        comp,
        claims,
        command=command,
        scale=scale,
    )
    return m


def configure_cli(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``hyperjax figures``."""
    parser.add_argument(
        "config",
        nargs="?",
        default="configs/paper.yaml",
        help="figures config (default: configs/paper.yaml)",
    )
    parser.add_argument(
        "--out", default="results/paper", help="output folder (default: results/paper)"
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what --out holds once every figure is done (without it a folder "
        "holding anything is refused and left untouched)",
    )
    parser.add_argument(
        "--scale",
        type=float,
        default=1.0,
        help="horizon scale in (0, 1] for a quick look (default 1: the full runs); REPORT.md "
        "says so at every verdict",
    )
    add_override_argument(
        parser,
        "override a config key, e.g. --set fig8.delay=0.02 (value read as YAML; "
        "repeatable; restated in REPORT.md)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``hyperjax figures``; exit status 0, or 2 on a bad config (raised as ConfigError)."""
    if not 0 < args.scale <= 1:  # NaN fails this too
        raise ConfigError(f"--scale must lie in (0, 1], got {args.scale}; give e.g. --scale 0.1")
    # a bad config exits 2 before the output is touched
    load_paper_config(args.config, args.overrides)
    # written into a staging folder, swapped in whole once REPORT.md is written
    extra = ("--out", str(args.out), *(("--scale", f"{args.scale:g}") if args.scale != 1 else ()))
    command = command_line("figures", args.config, args.overrides, *extra)
    with staged_output(args.out, overwrite=args.overwrite) as stage:
        run_figures(args.config, stage, scale=args.scale, command=command, overrides=args.overrides)
    print(f"wrote {args.out}/REPORT.md")
    return 0
