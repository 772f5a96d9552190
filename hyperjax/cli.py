"""The ``hyperjax`` command line: ``sweep``, ``validate``, ``figures``, ``tune`` and ``bench``.

Subcommands are registered with ``add_subcommand(name, help, configure, run)``: ``configure``
adds the arguments to its argparse sub-parser, ``run(args) -> int`` does the work and returns
the exit status. To add one, write those two functions in your module and register them at the
bottom of this file, importing your module inside them (as figures, tune and bench do) so
that ``hyperjax --help`` stays fast::

    def _configure_mine(p):
        from hyperjax.mine import configure_parser

        configure_parser(p)

    def _run_mine(args):
        from hyperjax.mine import run

        return run(args)

    add_subcommand("mine", "one line of help", _configure_mine, _run_mine)

Exit status: 0 success, 2 invalid config or arguments, an output folder that is in use or
holds output, or a file system error (message on stderr, no traceback), 130 interrupted (the
output folder as it was; a sweep's or worst-case search's finished units kept beside it for
--resume).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hyperjax import __version__
from hyperjax.errors import ConfigError, IncompleteResultsError, OutputInterrupted
from hyperjax.studies import interrupts
from hyperjax.studies.arguments import add_override_argument, positive_int, positive_seconds

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class Subcommand:
    """A registered subcommand: its name, one-line help, argument setup and action."""

    name: str
    help: str
    configure: Callable[[argparse.ArgumentParser], None]
    run: Callable[[argparse.Namespace], int]
    description: str | None = None


_SUBCOMMANDS: dict[str, Subcommand] = {}


def add_subcommand(
    name: str,
    help: str,
    configure: Callable[[argparse.ArgumentParser], None],
    run: Callable[[argparse.Namespace], int],
    description: str | None = None,
) -> None:
    """Register a subcommand (replacing one of the same name).

    Args:
        name: the word after ``hyperjax``.
        help: one line shown by ``hyperjax --help``.
        configure: adds arguments to the sub-parser.
        run: returns the exit status; raise ConfigError for bad input (exit 2).
        description: longer text for ``hyperjax NAME --help`` (default: help).
    """
    _SUBCOMMANDS[name] = Subcommand(name, help, configure, run, description)


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="hyperjax",
        description="Robustness studies of finite-time and hyperexponential ILF control.",
        epilog="Run 'hyperjax COMMAND --help' for a command's options.",
    )
    parser.add_argument("--version", action="version", version=f"hyperjax {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for cmd in _SUBCOMMANDS.values():
        p = sub.add_parser(
            cmd.name,
            help=cmd.help,
            description=cmd.description or cmd.help,
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        cmd.configure(p)
        p.set_defaults(_run=cmd.run)
    return parser


def _error(msg: str) -> None:
    print(f"hyperjax: error: {msg}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status (never raises for bad input).

    Example:
        >>> main(["validate", "configs/default.yaml"])                       # doctest: +SKIP
        0
    """
    held = None
    try:
        # SIGINT waits until start-up is done: raised inside numpy's or JAX's import it would
        # break that import (a traceback, an ImportError, or a crash), not stop the command
        held = interrupts.hold()
        try:
            interrupts.install()  # before JAX starts: never swallowed by its callbacks
            interrupts.reset()  # no interrupt pending at the start (in-process callers)
            from hyperjax.runtime import configure_process

            configure_process()  # before JAX's first computation: float64, one device per core
            parser = build_parser()  # imports every subcommand's module
            try:
                args = parser.parse_args(argv)
            except SystemExit as exc:  # --help, --version and argparse's own usage errors
                return int(exc.code) if isinstance(exc.code, int) else EXIT_USAGE
        finally:
            interrupts.release(held)  # a Ctrl-C held meanwhile is raised here
        return int(args._run(args))
    except ConfigError as exc:
        _error(str(exc))
        return EXIT_USAGE
    except IncompleteResultsError as exc:
        _error(str(exc))
        return EXIT_FAILED
    except OSError as exc:  # outside a guarded write (there it is an OutputFolderError)
        where = f"{exc.filename}: " if exc.filename else ""
        _error(f"{where}{exc.strerror or exc}")
        return EXIT_USAGE
    except KeyboardInterrupt as exc:
        return _interrupted(exc)
    except Exception:
        # a Ctrl-C that still reached an import (numpy re-raises it as an ImportError) is
        # reported as what the user asked for: an interrupt
        if interrupts.requested():
            return _interrupted()
        raise


def _interrupted(exc: BaseException | None = None) -> int:
    # a guarded run (hyperjax.studies.outputs) says what became of its output; any other
    # interrupt came before an output was staged or after it was swapped in
    said = str(exc) if isinstance(exc, OutputInterrupted) else ""
    _error(f"interrupted; {said or 'no output was being written: rerun the same command'}")
    return EXIT_INTERRUPTED


# ---------------------------------------------------------------- sweep / validate

_CONFIG_HELP = (
    "YAML sweep config (see configs/default.yaml and hyperjax.studies.config for the schema)"
)
_SET_HELP = (
    "override a config key, e.g. --set grid.seeds=5 --set 'grid.delay=[0, 0.05]' "
    "--set solvers.1.v_min=1e-9; the value is read as YAML (repeatable)"
)


def _configure_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG", help=_CONFIG_HELP)
    p.add_argument(
        "--out", metavar="DIR", default=None, help="output folder (default: results/<config name>/)"
    )
    add_override_argument(
        p,
        _SET_HELP,
    )
    again = p.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its finished chunks (kept beside DIR), or "
        "reuse the chunk files in DIR/chunks/ of the same resolved config (matching hash); "
        "compute only the missing ones",
    )
    again.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what DIR holds once the run has finished (without --resume or "
        "--overwrite a folder holding anything is refused and left untouched)",
    )
    p.add_argument(
        "--chunk-size",
        metavar="N",
        type=positive_int,
        default=None,
        help="trajectories per chunk and result file (overrides outputs.chunk_size)",
    )
    p.add_argument(
        "--no-report", action="store_true", help="write the CSV files only (no plots, no report.md)"
    )
    _add_limits(p)
    ex = p.add_argument_group(
        "executor", "where the chunks are computed; the files are the same (docs/cluster.md)"
    )
    ex.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="local: in this process, each batch sharded over its devices (default); "
        "dask: chunks sent to Dask distributed workers, written here as they come back",
    )
    ex.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="Dask scheduler to use, e.g. tcp://10.0.0.5:8786 (default: start a LocalCluster)",
    )
    ex.add_argument(
        "--workers",
        metavar="N",
        type=positive_int,
        default=None,
        help="worker processes of that LocalCluster, one JAX CPU device each (default 2)",
    )
    ex.add_argument(
        "--connect-timeout",
        metavar="S",
        type=positive_seconds,
        default=10.0,
        help="seconds to wait for --scheduler before exiting with status 2 (%(default)s)",
    )


def _add_limits(p: argparse.ArgumentParser) -> None:
    from hyperjax.studies.config import MAX_STEPS, MAX_TRAJECTORIES

    p.add_argument(
        "--max-trajectories",
        metavar="N",
        type=positive_int,
        default=MAX_TRAJECTORIES,
        help="refuse a config that plans more trajectories than this (%(default)s)",
    )
    p.add_argument(
        "--max-steps",
        metavar="N",
        type=positive_int,
        default=MAX_STEPS,
        help="refuse a config with more steps per trajectory than this (%(default)s)",
    )


def _load(args: argparse.Namespace):
    from hyperjax.studies.config import Limits, load_config

    overrides = list(args.overrides)
    if getattr(args, "chunk_size", None) is not None:
        overrides.append(f"outputs.chunk_size={args.chunk_size}")
    limits = Limits(max_trajectories=args.max_trajectories, max_steps=args.max_steps)
    return load_config(args.config, overrides, limits)


def _run_sweep(args: argparse.Namespace) -> int:
    from hyperjax.studies.executors import make_executor
    from hyperjax.studies.outputs import staged_output
    from hyperjax.studies.report import write_report
    from hyperjax.studies.sweep import CHUNKS, run_sweep

    executor = make_executor(
        args.executor,
        scheduler=args.scheduler,
        workers=args.workers,
        connect_timeout=args.connect_timeout,
    )
    cfg = _load(args)
    with executor:  # connects (or starts the cluster) before any file is touched
        out = Path(args.out) if args.out else Path("results") / cfg.name
        # everything is written into a staging folder, swapped in once the report is written
        with staged_output(
            out, overwrite=args.overwrite, resume=args.resume, units=CHUNKS
        ) as stage:
            result = run_sweep(
                cfg,
                stage,
                resume=args.resume,
                overwrite=args.overwrite,
                locked=True,
                source=str(args.config),
                executor=executor,
            )
            if not args.no_report:
                write_report(result, overrides=args.overrides)
    print(f"{out / 'report.md' if not args.no_report else out / 'results.csv'}")
    return EXIT_OK


def _configure_validate(p: argparse.ArgumentParser) -> None:
    p.add_argument("config", metavar="CONFIG", help=_CONFIG_HELP)
    add_override_argument(
        p,
        _SET_HELP,
    )
    _add_limits(p)


def _run_validate(args: argparse.Namespace) -> int:
    from hyperjax.studies.config import config_kind, read_config

    kind = config_kind(read_config(args.config)[0])
    if kind in ("worstcase", "tune", "figures"):
        return _validate_other(kind, args)
    from hyperjax.studies.config import level_warnings
    from hyperjax.studies.sweep import plan

    cfg = _load(args)
    p = plan(cfg)
    for w in level_warnings(cfg):
        print(f"hyperjax: warning: {w}", file=sys.stderr)
    steps = p.trajectories * cfg.steps
    print(
        f"{args.config}: valid. {cfg.name}: {len(p.combos)} static combinations, "
        f"{p.trajectories} trajectories x {cfg.steps} steps = {steps:.3g} steps, "
        f"{len(p.chunks)} chunks; design {', '.join(label for label, _ in p.designs)}."
    )
    return EXIT_OK


def _validate_other(kind: str, args: argparse.Namespace) -> int:
    """validate a worst-case, tune or figures config with its own subcommand's loader."""
    if kind == "worstcase":
        from hyperjax.studies.worstcase.study import load_worstcase_config

        cfg = load_worstcase_config(args.config, args.overrides)
        what = (
            f"{len(cfg.loop.controllers)} controllers x {len(cfg.loop.solvers)} V solvers, "
            f"{len(cfg.search.studies)} search studies"
        )
    elif kind == "tune":
        from hyperjax.studies.tune import load_tune_config

        cfg = load_tune_config(args.config, args.overrides)
        s = cfg.scenarios
        count = len(s.x0) * len(s.seeds) * len(s.noise_power) * len(s.delay)
        what = f"{cfg.controller}, {count} scenarios, {cfg.optimizer.iterations} iterations"
    else:
        from hyperjax.studies.figures import load_paper_config

        cfg = load_paper_config(args.config, args.overrides)
        what = f"{len(cfg.solvers)} V solvers"
    print(f"{args.config}: valid {kind} config. {cfg.name}: {what}; run `hyperjax {kind}`.")
    return EXIT_OK


add_subcommand(
    "sweep",
    "run a YAML-configured sweep and write CSV tables, plots and report.md",
    _configure_sweep,
    _run_sweep,
    description=(
        "Run every static combination of CONFIG (controller x V solver x sampling mode x\n"
        "integrator) over its grid of dynamic axes, in chunks written to DIR/chunks/.\n"
        "Writes DIR/config.resolved.yaml, results.csv (one row per trajectory), summary.csv\n"
        "(per grid point), degradation.csv (per perturbation axis and level), traces.csv,\n"
        "plots/*.png and report.md. An invalid config exits with status 2 before anything\n"
        "runs. A progress bar is shown on a terminal, log lines otherwise."
    ),
)
add_subcommand(
    "validate",
    "check a config of any kind (sweep, worstcase, tune, figures) without simulating",
    _configure_validate,
    _run_validate,
    description=(
        "Validate CONFIG as the subcommand of its kind would (sweep, worstcase, tune or\n"
        "figures: YAML syntax, schema, multiples of dt, levels within the horizon, caps,\n"
        "design), print its size, and exit 0; exit 2 with the key paths and YAML lines of\n"
        "every problem otherwise."
    ),
)


def _configure_figures(p: argparse.ArgumentParser) -> None:
    from hyperjax.studies.figures import configure_cli

    configure_cli(p)


def _run_figures(args: argparse.Namespace) -> int:
    from hyperjax.studies.figures import run_cli

    return run_cli(args)


def _configure_tune(p: argparse.ArgumentParser) -> None:
    from hyperjax.studies.tune import configure_cli

    configure_cli(p)


def _run_tune(args: argparse.Namespace) -> int:
    from hyperjax.studies.tune import run_cli

    return run_cli(args)


def _configure_bench(p: argparse.ArgumentParser) -> None:
    from hyperjax.studies.bench import configure_parser

    configure_parser(p)


def _run_bench(args: argparse.Namespace) -> int:
    from hyperjax.studies.bench import run

    return run(args)


def _configure_worstcase(p: argparse.ArgumentParser) -> None:
    from hyperjax.studies.worstcase.study import configure_cli

    configure_cli(p)


def _run_worstcase(args: argparse.Namespace) -> int:
    from hyperjax.studies.worstcase.study import run_cli

    return run_cli(args)


add_subcommand(
    "figures",
    "reproduce the paper's Figs. 1-8 and write REPORT.md with measured verdicts",
    _configure_figures,
    _run_figures,
    description=(
        "Run the paper's experiments with the settings in CONFIG (default configs/paper.yaml:\n"
        "every setting the paper leaves unstated is a key there), with both V solvers for\n"
        "Figs. 6-8. Writes one PNG per figure, measurements.csv, claims.csv and REPORT.md\n"
        "(the paper's claim, the measured numbers and the verdict, per figure) into --out."
    ),
)
add_subcommand(
    "tune",
    "tune a certified design for a robustness objective by gradient steps",
    _configure_tune,
    _run_tune,
    description=(
        "Minimise a smooth robustness metric over CONFIG's scenario set with respect to\n"
        "gain_scale, mu and/or K, by backtracking gradient steps through the rollouts. A step\n"
        "is accepted only if it lowers the objective, nothing diverges and "
        "hyperjax.design.certify\n"
        "passes. Writes history.csv, tune.png, before_after.csv and report.md into --out."
    ),
)
add_subcommand(
    "worstcase",
    "search the perturbation that hurts most, margins and accuracy exponents",
    _configure_worstcase,
    _run_worstcase,
    description=(
        "For each controller and V solver of CONFIG: the worst x0, noise, disturbance or\n"
        "model uncertainty within a budget (projected gradient ascent against random search\n"
        "at equal cost; random search and CMA-ES for Remark 1's solver), delay / saturation /\n"
        "uncertainty margins by batched bisection, and accuracy exponents with bootstrap\n"
        "intervals. Writes search.csv, curves.csv, margins.csv, exponents.csv, plots/*.png,\n"
        "report.md and config.resolved.yaml into --out (resumable: --resume, --overwrite)."
    ),
)
add_subcommand(
    "bench",
    "time the standard rollout cases against numpy and naive-JAX baselines",
    _configure_bench,
    _run_bench,
    description=(
        "Measure throughput (trajectory-steps per second), compile time and peak memory of\n"
        "standard rollout cases, each as a ratio to a per-trajectory numpy reference and a\n"
        "straightforward jitted baseline timed in the same run (see "
        "hyperjax.studies.bench). Prints\n"
        "a table and writes --out; --quick runs every case at CI size."
    ),
)


if __name__ == "__main__":
    sys.exit(main())
