"""``hyperjax bench``: its arguments, the runs of each mode, the table and the CSV."""

from __future__ import annotations

import argparse
import csv
import datetime
import io
import json
import math
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import jax

from hyperjax.errors import ConfigError, OutputFolderError
from hyperjax.studies.arguments import positive_int, positive_seconds
from hyperjax.studies.bench.cases import (
    _RESULT_TAG,
    BATCH,
    CASE_CHOICES,
    CASES,
    COLUMNS,
    DEFAULT_OUT,
    DTYPES,
    QUICK_BATCH,
    QUICK_STEPS,
    QUICK_SWEEP,
    STEPS,
    SWEEP,
    Case,
)
from hyperjax.studies.bench.cost_model import cost_model, format_cost_model
from hyperjax.studies.bench.device import device_check
from hyperjax.studies.bench.measure import (
    _device,
    _measure_isolated,
    _rss_mb,
    measure_case,
    measure_honest,
    measure_naive,
    measure_numpy,
)
from hyperjax.studies.bench.precision import PRECISION_CONFIG, format_precision, precision_study
from hyperjax.studies.bench.programs import (
    format_programs,
    program_rows,
    shipped_studies,
    standard_case_rows,
)
from hyperjax.studies.bench.scaling import BATCHES, INPUT_BLOCKS, ORDERS, scaling_rows
from hyperjax.studies.config import load_config
from hyperjax.studies.io import write_atomic
from hyperjax.studies.outputs import staged_output


def check_out_path(path: Path) -> str | None:
    """Return why the CSV cannot be written to ``path`` (None if it can), creating nothing.

    Refused: a folder; a path below an existing file; a file or nearest existing parent
    folder that this process cannot write.
    """
    if path.is_dir():
        return f"--out {path} is a folder; give a file path such as {path / 'bench.csv'}"
    if path.exists():
        if not os.access(path, os.W_OK):
            return f"--out {path} exists and is not writable"
        return None
    parent = path.parent
    while not parent.exists():  # the folders write_csv would create
        if parent == parent.parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create the folder of --out {path}: {parent} exists and is not a folder"
    try:
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as exc:
        return f"cannot write --out {path}: folder {parent} is not writable ({exc.strerror})"
    return None


def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Add the benchmark's options to ``parser`` (for ``hyperjax bench`` and ``main``)."""
    parser.add_argument(
        "--quick",
        action="store_true",
        help=f"CI size: batch {QUICK_BATCH}, {QUICK_STEPS} steps, sweep {QUICK_SWEEP}, 1 repeat; "
        "prints the table only and writes no CSV unless --out is given",
    )
    parser.add_argument(
        "--out",
        metavar="PATH",
        default=None,
        help=f"CSV output (default: {DEFAULT_OUT} for a full run, nothing with --quick)",
    )
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace an existing --out file (the sections this run measures; its other "
        "sections are kept); without it an existing file is refused and left untouched",
    )
    parser.add_argument(
        "--repeats",
        metavar="K",
        type=positive_int,
        default=3,
        help="steady calls per case, median quoted (>= 1; %(default)s)",
    )
    parser.add_argument(
        "--cases",
        metavar="NAME,...",
        default=",".join(CASE_CHOICES),
        help=f"comma-separated subset of {', '.join(CASE_CHOICES)} (default: all)",
    )
    parser.add_argument(
        "--naive-batch",
        metavar="B",
        type=positive_int,
        default=256,
        help="time the naive JAX baseline on at most B trajectories (%(default)s)",
    )
    parser.add_argument(
        "--numpy-trajectories",
        metavar="M",
        type=positive_int,
        default=2,
        help="trajectories the numpy reference is timed on (%(default)s)",
    )
    parser.add_argument(
        "--max-case-seconds",
        metavar="S",
        type=positive_seconds,
        default=60.0,
        help="stop repeating a case once it has used S seconds (> 0; %(default)s)",
    )
    parser.add_argument(
        "--dtype",
        choices=DTYPES,
        default="float64",
        help="precision of the hyperjax cases (%(default)s; the baselines stay float64)",
    )
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument(
        "--device-check",
        action="store_true",
        help="only the standard case at an accelerator-filling --device-batch: throughput, "
        "compile time, peak device memory (process RSS where the device reports none)",
    )
    mode.add_argument(
        "--precision-study",
        metavar="CONFIG",
        nargs="?",
        const=PRECISION_CONFIG,
        default=None,
        help="only float32 against float64: the standard case's speed and a study grid's "
        f"metrics (default grid {PRECISION_CONFIG})",
    )
    mode.add_argument(
        "--scaling",
        action="store_true",
        help=f"only cost against the work: plant order n = {ORDERS[0]}..{ORDERS[-1]}, "
        f"1 to {len(INPUT_BLOCKS[-1])} inputs at n = {sum(INPUT_BLOCKS[0])}, horizon, "
        f"batch up to {BATCHES[-1]:.0e}, Dask's overhead per chunk",
    )
    mode.add_argument(
        "--programs",
        metavar="CONFIG",
        nargs="*",
        type=Path,
        default=None,
        help="only the compiled programs: the standard case with one part changed at a time, "
        "then per sweep study and static combination the seconds to trace, lower and "
        "compile its program (persistent cache off) and its "
        "StableHLO op count (default: every sweep study in configs/, from the repository root)",
    )
    parser.add_argument(
        "--device-batch",
        metavar="B",
        type=positive_int,
        default=2**18,
        help="trajectories of --device-check (%(default)s; 1e5 to 1e6 fill a GPU)",
    )
    parser.add_argument(
        "--device-steps",
        metavar="K",
        type=positive_int,
        default=STEPS,
        help="steps of --device-check (%(default)s)",
    )
    parser.add_argument(
        "--set",
        metavar="KEY=VALUE",
        action="append",
        default=[],
        help="config override for --precision-study (repeatable)",
    )
    iso = parser.add_mutually_exclusive_group()
    iso.add_argument(
        "--isolate",
        dest="isolate",
        action="store_true",
        default=None,
        help="run every hyperjax case in a fresh process (clean peak RSS; default unless --quick)",
    )
    iso.add_argument("--no-isolate", dest="isolate", action="store_false")
    parser.add_argument("--worker", metavar="JSON", default=None, help=argparse.SUPPRESS)


def _parse_cases(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    unknown = [c for c in names if c not in CASE_CHOICES]
    if unknown or not names:
        raise ValueError(
            f"unknown benchmark case(s) {unknown or text!r}; choose from {', '.join(CASE_CHOICES)}"
        )
    return names


def _fmt(value, width: int, spec: str) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return f"{'-':>{width}}"
    return f"{value:>{width}{spec}}"


def format_table(rows: list[dict]) -> str:
    """Return the result rows as a fixed-width text table."""
    head = (
        f"{'case':<34}{'batch':>8}{'steps':>6}{'dtype':>8}{'compile_s':>10}{'run_s':>9}"
        f"{'traj-steps/s':>13}{'ns/step/core':>13}{'floor':>6}{'x honest':>9}{'x naive':>8}"
        f"{'x numpy':>8}{'rss_MB':>7}{'k':>3}"
    )
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['case']:<34}{r.get('batch', ''):>8}{r.get('steps', ''):>6}"
            f"{r.get('dtype') or '':>8}{_fmt(r.get('compile_s'), 10, '.2f')}"
            f"{_fmt(r.get('run_s_median'), 9, '.3f')}"
            f"{_fmt(r.get('traj_steps_per_s'), 13, '.3g')}"
            f"{_fmt(r.get('ns_per_step_core'), 13, '.0f')}{_fmt(r.get('floor_ns'), 6, '.0f')}"
            f"{_fmt(r.get('speedup_vs_honest_jax'), 9, '.2f')}"
            f"{_fmt(r.get('speedup_vs_naive_jax'), 8, '.1f')}"
            f"{_fmt(r.get('speedup_vs_numpy'), 8, '.0f')}"
            f"{_fmt(r.get('peak_rss_mb'), 7, '.0f')}{r.get('repeats', ''):>3}"
        )
    return "\n".join(lines)


def write_csv(rows: list[dict], path: Path) -> None:
    """Write rows with COLUMNS (missing values empty), keeping the file's other sections.

    Rows of ``path`` whose ``section`` this run did not produce stay (a --scaling run keeps
    the standard run's rows and the other way round); a file without a section column (the
    format before it) is replaced.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    mine = {r.get("section") for r in rows}
    kept: list[dict] = []
    if path.is_file():
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            if reader.fieldnames and "section" in reader.fieldnames:
                kept = [r for r in reader if r.get("section") not in mine]
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=COLUMNS, extrasaction="ignore")
    writer.writeheader()
    for r in [*kept, *rows]:
        writer.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in COLUMNS})
    write_atomic(path, text.getvalue())


def _worker(job_text: str) -> int:
    job = json.loads(job_text)
    rss0 = _rss_mb()
    row = measure_case(
        Case(**job["case"]), job["batch"], job["steps"], job["repeats"], job["budget"], rss0
    )
    print(_RESULT_TAG + json.dumps(row), flush=True)
    return 0


def _usage_error(msg: str) -> int:
    print(f"hyperjax bench: error: {msg}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Run the benchmark described by parsed ``args``; print the table, write the CSV.

    Every argument is checked before anything is timed (exit status 2 and a message). The CSV
    goes to ``args.out``; without it, a full run writes DEFAULT_OUT and a quick run none.
    """
    if args.worker is not None:
        return _worker(args.worker)
    try:
        names = _parse_cases(args.cases)
    except ValueError as exc:
        return _usage_error(str(exc))
    # also for a Namespace built without this module's parser (argparse types check these)
    for flag, value in (
        ("--repeats", args.repeats),
        ("--naive-batch", args.naive_batch),
        ("--numpy-trajectories", args.numpy_trajectories),
    ):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            return _usage_error(f"{flag} must be an integer >= 1, got {value!r}")
    budget = args.max_case_seconds
    if not (isinstance(budget, (int, float)) and math.isfinite(budget) and budget > 0):
        return _usage_error(f"--max-case-seconds must be a finite number > 0, got {budget!r}")
    if getattr(args, "programs", None) is not None:
        configs = [Path(c) for c in args.programs] or shipped_studies()
        if not configs:
            return _usage_error(
                "--programs found no sweep config in ./configs; run it from the repository "
                "root or name the configs (hyperjax bench --programs configs/default.yaml)"
            )
        missing = [str(c) for c in configs if not c.is_file()]
        if missing:
            return _usage_error(f"--programs: no such config file: {', '.join(missing)}")
        try:  # every config, loaded once: a bad one is refused before anything compiles
            args.programs = [(c, load_config(c)) for c in configs]
        except ConfigError as exc:
            return _usage_error(f"--programs: {exc}")
    quick = args.quick
    out = Path(args.out) if args.out is not None else (None if quick else Path(DEFAULT_OUT))
    if out is not None:
        problem = check_out_path(out)
        if problem is not None:
            return _usage_error(problem)
    if out is None:
        return _measure(args, names, None, None)
    try:
        # the CSV is written beside --out and renamed over it at the end: an interrupted run
        # leaves the old file as it was; an existing file only with --overwrite
        with staged_output(out, overwrite=getattr(args, "overwrite", False), is_file=True) as stage:
            return _measure(args, names, out, stage)
    except OutputFolderError as exc:
        return _usage_error(str(exc))


def _measure(args: argparse.Namespace, names, out: Path | None, stage: Path | None) -> int:
    """Time the cases, print the table, write the CSV to ``stage`` (for ``out``)."""
    quick, budget = args.quick, args.max_case_seconds
    programs = getattr(args, "programs", None)
    steps = QUICK_STEPS if quick else STEPS
    batch = QUICK_BATCH if quick else BATCH
    sweep = QUICK_SWEEP if quick else SWEEP
    repeats = 1 if quick else args.repeats
    isolate = (not quick) if args.isolate is None else args.isolate
    rss0 = _rss_mb()
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    print(
        f"hyperjax bench: {'quick' if quick else 'full'} run, {_device()}, jax {jax.__version__}, "
        f"load average {load0[0]:.2f}",
        flush=True,
    )

    if args.device_check:
        rows = [device_check(args.device_batch, args.device_steps, repeats, budget)]
        for r in rows:
            r["section"] = "device_check"
        print(f"  {rows[0]['notes']}", flush=True)
    elif args.precision_study is not None:
        rows = _precision_rows(args, quick, batch, steps, repeats, budget)
    elif args.scaling:
        rows = scaling_rows(quick, repeats, budget, isolate)
    elif programs is not None:
        rows = standard_case_rows(QUICK_BATCH if quick else BATCH, steps)
        rows += program_rows(programs, log=lambda m: print(m, flush=True))
    else:
        rows = _standard_rows(args, names, quick, batch, steps, sweep, repeats, isolate, rss0)

    print(format_programs(rows) if programs is not None else format_table(rows))
    date = datetime.date.today().isoformat()
    machine = f"{os.cpu_count()} cores, load {load0[0]:.2f}"
    for r in rows:
        r.setdefault("date", date)
        r.setdefault("machine", machine)
    if out is not None:
        write_csv(rows, stage)
        wrote = f"wrote {out}"
    else:
        wrote = "no CSV written (--quick without --out)"
    failed = [f"{r['case']}@{r['batch']}" for r in rows if r.get("failed")]
    total = time.perf_counter() - t_start
    load1 = os.getloadavg()
    print(
        f"{wrote}; total {total:.1f} s; load average {load0[0]:.2f} -> {load1[0]:.2f} "
        f"(other processes share these cores)",
        flush=True,
    )
    if failed:
        print(f"hyperjax bench: error: cases failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


def _standard_rows(args, names, quick, batch, steps, sweep, repeats, isolate, rss0):
    """The standard run: every case, its two JAX baselines and numpy, the cost model."""
    numpy_traj = 1 if quick else args.numpy_trajectories
    jobs: list[tuple[Case, int]] = []
    for name in names:
        base = CASES["he_exact"] if name == "batch_sweep" else CASES[name]
        case = base if args.dtype == "float64" else replace(base, dtype=args.dtype)
        if name == "batch_sweep":
            jobs += [(case, b) for b in sweep]
        else:
            jobs.append((case, batch))
    jobs = list(dict.fromkeys(jobs))  # the sweep's standard batch is the standard case

    rows: list[dict] = []
    for case, b in jobs:
        if isolate:
            row = _measure_isolated(case, b, steps, repeats, args.max_case_seconds)
        else:
            row = measure_case(case, b, steps, repeats, args.max_case_seconds, rss0)
        row["section"] = "case"
        rows.append(row)
        print(
            f"  {row['case']:<16} batch {b:>6}: {row['traj_steps_per_s']:.3g} traj-steps/s "
            f"(compile {row['compile_s']:.2f} s, run {row['run_s_median']:.3f} s)",
            flush=True,
        )

    baselines: dict[tuple[str, str, int], dict] = {}
    for case, b in jobs:
        key = (case.controller, min(b, args.naive_batch))
        for kind, measure in (("honest", measure_honest), ("naive", measure_naive)):
            if (kind, *key) not in baselines:
                row = measure(key[0], key[1], steps, repeats, args.max_case_seconds)
                row["section"] = "baseline"
                baselines[(kind, *key)] = row
                print(f"  {row['case']} batch {key[1]}: done", flush=True)
    numpy_rows: dict[str, dict] = {}
    for case, _ in jobs:
        if case.name not in numpy_rows:
            numpy_rows[case.name] = measure_numpy(case, numpy_traj, steps)
            numpy_rows[case.name]["section"] = "baseline"

    for row, (case, b) in zip(rows, jobs, strict=True):
        key = (case.controller, min(b, args.naive_batch))
        tps = row["traj_steps_per_s"]
        row["speedup_vs_honest_jax"] = tps / baselines[("honest", *key)]["traj_steps_per_s"]
        row["speedup_vs_naive_jax"] = tps / baselines[("naive", *key)]["traj_steps_per_s"]
        row["speedup_vs_numpy"] = tps / numpy_rows[case.name]["traj_steps_per_s"]

    standard = [(r, c) for r, (c, b) in zip(rows, jobs, strict=True) if c.name == "he_exact"]
    if standard:
        row, case = max(standard, key=lambda rc: rc[0]["batch"])
        model = cost_model(case, row["batch"], steps, quick=quick)
        row["floor_ns"] = model["floor_ns"]
        print(format_cost_model(model, row["ns_per_step_core"]), flush=True)
    return rows + list(baselines.values()) + list(numpy_rows.values())


def _precision_rows(args, quick, batch, steps, repeats, budget) -> list[dict]:
    """float32 against float64: the standard case's speed in one run, a study's accuracy."""
    rows = []
    for dtype in DTYPES:
        case = replace(CASES["he_exact"], dtype=dtype)
        row = measure_case(case, batch, steps, repeats, budget, _rss_mb())
        row["section"], row["case"] = "float32", f"precision:he_exact:{dtype}"
        rows.append(row)
    speedup = rows[1]["traj_steps_per_s"] / rows[0]["traj_steps_per_s"]
    rows[1]["notes"] = f"float32 / float64 throughput x{speedup:.2f} in this run"
    errors, seconds = precision_study(args.precision_study, args.set)
    print(format_precision(errors, seconds), flush=True)
    for e in errors:
        rows.append(
            {
                "section": "float32",
                "case": f"float32_error:{e['metric']}",
                "batch": e["trajectories"],
                "dtype": "float32",
                "run_s_median": seconds["float32"],
                "notes": f"{args.precision_study}: max rel err {e['max_rel_err']:.3g}, median "
                f"{e['median_rel_err']:.3g}, finite in one precision only {e['mismatch']}; "
                f"float64 with x0 moved by 2^-24: max rel err {e['perturbed_max_rel_err']:.3g}, "
                f"finite in one run only {e['perturbed_mismatch']}; "
                f"grid float64 {seconds['float64']:.1f} s, float32 {seconds['float32']:.1f} s",
            }
        )
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point (``python -m hyperjax.studies.bench``); return the exit status."""
    from hyperjax.runtime import configure_process
    from hyperjax.studies import bench  # the package: its docstring is the description

    configure_process()
    parser = argparse.ArgumentParser(
        prog="hyperjax bench",
        description=bench.__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    configure_parser(parser)
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    return run(args)


# names used by hyperjax/cli.py's registration example
configure_cli = configure_parser
run_cli = run
