"""Gradient-based tuning of a certified design for a robustness objective.

``hyperjax tune configs/tune_delay_noise.yaml --out results/tune_delay_noise`` minimises the
mean (over a scenario set: initial states x noise seeds x delays) of a smooth streaming metric
with respect to the chosen parameters (``gain_scale``, ``mu``, ``K``), by gradient steps with a
backtracking line search. A step is accepted only if it lowers the objective, no trajectory
diverges and the new design passes ``hyperjax.design.certify`` (P > 0, HP + PH > 0, positive
finite-time and hyperexponential rates); so every design it reports is certified. Writes
``history.csv``, ``tune.png``, ``before_after.csv`` and ``report.md``.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Literal

import jax.numpy as jnp
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from pydantic import (  # noqa: E402
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
    model_validator,
)

from hyperjax.analysis.gradients import (  # noqa: E402
    SMOOTH_METRICS,
    objective_value,
    value_and_grad,
    with_parameters,
)
from hyperjax.core.ilf import make_gains  # noqa: E402
from hyperjax.design.certify import certify  # noqa: E402
from hyperjax.engine.batch import grid, metrics_frame, simulate  # noqa: E402
from hyperjax.engine.rollout import RolloutConfig  # noqa: E402
from hyperjax.errors import ConfigError  # noqa: E402
from hyperjax.studies.arguments import add_override_argument  # noqa: E402
from hyperjax.studies.config import (  # noqa: E402
    MAX_SEED,
    MAX_STEPS,
    MAX_TRAJECTORIES,
    DesignConfig,
    Finite,
    Matrix,
    NonNegative,
    ObserverSection,
    Positive,
    _plain_name,
    _unique,
    command_line,
    is_close_multiple,
    read_config,
    steps_of,
    validate_model,
)
from hyperjax.studies.designs import (  # noqa: E402
    DESIGNS_FILE,
    design_of,  # noqa: E402
    designs_text,
    gains_digest,
    reused_designs,
)
from hyperjax.studies.figures import frame_markdown  # noqa: E402
from hyperjax.studies.io import write_atomic  # noqa: E402
from hyperjax.studies.outputs import Units, staged_output  # noqa: E402
from hyperjax.studies.report import subplots  # noqa: E402

TUNABLE = ("gain_scale", "mu", "K")


# caps on the counts a config sets: each iteration is a gradient through every rollout, and a
# step halved 60 times is below float64 resolution of any parameter
MAX_ITERATIONS = 1000
MAX_BACKTRACKS = 60
# |x| above this flags a rollout diverged (RolloutConfig's default, which tune uses)
DIVERGENCE_BOUND = 1e6


class _Model(BaseModel):
    # strict as the sweep schema: `iterations: true` or `step: "0.1"` is refused, not coerced
    model_config = ConfigDict(extra="forbid", strict=True)


class ScenarioSet(_Model):
    """The perturbations the design must withstand (all combinations are simulated)."""

    x0: Annotated[list[Annotated[list[Finite], Field(min_length=1)]], Field(min_length=1)] = [
        [0.5, 0.0, 0.0]
    ]
    seeds: Annotated[
        list[Annotated[int, Field(ge=0, le=MAX_SEED)]],
        Field(min_length=1),
        AfterValidator(_unique),
    ] = [0, 1, 2, 3]
    noise_power: Annotated[list[NonNegative], Field(min_length=1)] = [1e-5]
    noise_sample_time: Positive | None = None  # default: dt
    delay: Annotated[list[NonNegative], Field(min_length=1)] = [0.05]
    # constant matched input disturbances d (u + d enters the plant): what integral action is for
    input_disturbance: Annotated[list[Finite], Field(min_length=1)] = [0.0]
    dt: Positive = 2e-3
    horizon: Positive = 4.0
    tail_window: Positive = 1.0
    integrator: Literal["euler", "rk4", "exact"] = "exact"
    checkpoint_every: int = Field(0, ge=0)

    @model_validator(mode="after")
    def _consistent(self):
        problems = []
        n = len(self.x0[0])
        if any(len(x) != n for x in self.x0):
            problems.append(f"every initial state needs the same length (the first has {n})")
        if n != 3:
            problems.append(f"initial states need n = 3 entries for the chain designs, got {n}")
        if self.horizon / self.dt > MAX_STEPS:
            problems.append(f"horizon / dt = {self.horizon / self.dt:.3g} steps is too many")
        for name in ("horizon", "tail_window", "noise_sample_time"):
            value = getattr(self, name) or self.dt
            if not is_close_multiple(value, self.dt):
                problems.append(f"{name} = {value!r} s is not a multiple of dt = {self.dt!r} s")
        for d in self.delay:
            if not is_close_multiple(d, self.dt):
                problems.append(f"delay {d!r} s is not a multiple of dt = {self.dt!r} s")
            if d >= self.horizon:
                problems.append(f"delay {d!r} s is not shorter than the horizon {self.horizon!r} s")
        if self.tail_window > self.horizon:
            problems.append(
                f"the tail window {self.tail_window!r} s is longer than the horizon "
                f"{self.horizon!r} s"
            )
        hold = self.noise_sample_time or self.dt
        for p in self.noise_power:
            rms = math.sqrt(p / hold)
            if rms >= DIVERGENCE_BOUND:
                problems.append(
                    f"noise_power {p!r} gives a noise of rms {rms:.3g} per sample (power / "
                    f"sample time), above the divergence bound {DIVERGENCE_BOUND:g}: every "
                    "rollout would diverge at once; give a power of at most "
                    f"{DIVERGENCE_BOUND**2 * hold / 100:.3g}"
                )
        count = (
            len(self.x0)
            * len(self.seeds)
            * len(self.noise_power)
            * len(self.delay)
            * len(self.input_disturbance)
        )
        if count > MAX_TRAJECTORIES:
            problems.append(
                f"the scenario set has {count:,} rollouts, more than {MAX_TRAJECTORIES:,}; use "
                "fewer initial states, seeds or levels"
            )
        if self.checkpoint_every > self.horizon / self.dt:
            problems.append(
                f"checkpoint_every = {self.checkpoint_every} steps is longer than the run "
                f"({steps_of(self.horizon, self.dt)} steps)"
            )
        if problems:
            raise ValueError("; ".join(problems))
        return self


class Objective(_Model):
    metric: str = "tail_rms_norm"
    reduce: Literal["mean", "max", "log_mean"] = "log_mean"

    @field_validator("metric")
    @classmethod
    def _smooth(cls, v):
        if v not in SMOOTH_METRICS:
            raise ValueError(f"tuning needs a smooth metric, one of {', '.join(SMOOTH_METRICS)}")
        return v


class Optimizer(_Model):
    iterations: int = Field(25, ge=1, le=MAX_ITERATIONS)
    # initial step, relative to each parameter's scale: above 1 a step could flip a gain's sign
    step: float = Field(0.1, gt=0, le=1, allow_inf_nan=False)
    backtracks: int = Field(6, ge=0, le=MAX_BACKTRACKS)


class TuneConfig(_Model):
    name: Annotated[str, Field(pattern=r"^[A-Za-z0-9_.-]{1,100}$"), AfterValidator(_plain_name)] = (
        "tune"
    )
    kind: Literal["tune"] | None = None
    controller: Literal["finite_time", "hyperexponential", "hyperexponential_fixed_time"] = (
        "hyperexponential"
    )
    design: DesignConfig = Field(default_factory=lambda: DesignConfig(preset="paper", mu=0.2))
    # integral action (hyperjax.core.integral: u = u_P + v, v' = u_i, Ki = -B'P) in every rollout
    integral: bool = False
    # what the controller is fed: the state, or an observer of y = C x (C: ``output``)
    observer: ObserverSection = ObserverSection()
    output: Matrix | None = Field(
        None, description="the output matrix C of y = C x (rows of n entries), for an observer"
    )
    parameters: list[str] = ["gain_scale", "mu"]
    scenarios: ScenarioSet = ScenarioSet()
    objective: Objective = Objective()
    optimizer: Optimizer = Optimizer()

    @model_validator(mode="after")
    def _observed(self):
        problems = self.observer.output_problems(self.output, len(self.scenarios.x0[0]), "output")
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def plant(self):
        """The simulated chain, with its output C when an observer is fed."""
        return self.observer.observed_chain(len(self.scenarios.x0[0]), self.output)

    @field_validator("design")
    @classmethod
    def _one_design(cls, v: DesignConfig) -> DesignConfig:
        if len(v.mu) != 1:
            raise ValueError(f"tune starts from one design: give one mu, got {v.mu}")
        return v

    @field_validator("parameters")
    @classmethod
    def _tunable(cls, v):
        bad = [p for p in v if p not in TUNABLE]
        if bad or not v:
            raise ValueError(f"parameters must be a non-empty subset of {TUNABLE}, got {v}")
        return v


def load_tune_config(path: str | Path, overrides=()) -> TuneConfig:
    """Read and validate a tuning config (``key=value`` overrides applied first); ConfigError
    with the key path and line on bad input."""
    data, lines = read_config(path, overrides)
    return validate_model(TuneConfig, data, source=str(path), lines=lines, kind="tune")


def _steps(seconds: float, dt: float, what: str) -> int:
    if not is_close_multiple(seconds, dt):
        raise ConfigError(f"scenarios.{what} = {seconds} must be a multiple of dt = {dt}")
    return steps_of(seconds, dt)


def build_problem(cfg: TuneConfig):
    """Return (RolloutConfig, Scenario batch, table of scenario axes) for the config."""
    s = cfg.scenarios
    delays = [_steps(d, s.dt, "delay") for d in s.delay]
    plant = cfg.plant()
    rc = RolloutConfig(
        n=len(s.x0[0]),
        controller=cfg.controller,
        dt=s.dt,
        steps=_steps(s.horizon, s.dt, "horizon"),
        integrator=s.integrator,
        max_delay_steps=max(delays),
        noise=any(p > 0 for p in s.noise_power),
        tail_steps=_steps(s.tail_window, s.dt, "tail_window"),
        checkpoint_every=s.checkpoint_every,
        channels=("input_disturbance",) if any(d != 0 for d in s.input_disturbance) else (),
        integral=cfg.integral,
        plant=plant,
        estimator=cfg.observer.estimator(plant),
    )
    d = _design(cfg)
    gains = make_gains(d.P, d.K, d.mu, nu=cfg.design.nu or d.nu or 1.0)
    sc, table = grid(
        x0=s.x0,
        gains=gains,
        seeds=s.seeds,
        noise_power=s.noise_power,
        noise_hold_steps=[_steps(s.noise_sample_time or s.dt, s.dt, "noise_sample_time")],
        delay_steps=delays,
        input_disturbance=s.input_disturbance,
    )
    return rc, sc, table


@functools.cache
def _design_cached(design_json: str, n: int):
    return design_of(DesignConfig.model_validate_json(design_json), n)


def _design(cfg: TuneConfig):
    """The starting design (any certified one: the paper's preset or an LMI design)."""
    return _design_cached(cfg.design.model_dump_json(), len(cfg.scenarios.x0[0]))


def _design_of(params: dict, cfg: TuneConfig) -> tuple[np.ndarray, float]:
    d = _design(cfg)
    K = np.asarray(params.get("K", d.K), dtype=float) * float(params.get("gain_scale", 1.0))
    return K, float(params.get("mu", d.mu))


def _certified(params: dict, cfg: TuneConfig):
    K, mu = _design_of(params, cfg)
    if not 0 < mu <= 1:
        return None
    cert = certify(_design(cfg).P, K, mu)
    return cert if cert.valid else None


STEPS = Units("steps", "*.json")  # one checkpoint per accepted step, for --resume


def _checkpoint_key(cfg: TuneConfig) -> str:
    return hashlib.sha256(cfg.model_dump_json().encode()).hexdigest()[:16]


def _last_checkpoint(folder: Path | None, key: str):
    """The latest checkpoint of this very config and design in ``folder/steps`` (None: start
    afresh)."""
    if folder is None or not (folder / STEPS.folder).is_dir():
        return None
    for path in sorted((folder / STEPS.folder).glob(STEPS.pattern), reverse=True):
        try:
            data = json.loads(path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue  # a damaged checkpoint: an earlier one is used
        if isinstance(data, dict) and data.get("hash") == key:
            return data
    return None


def tune(
    cfg: TuneConfig, log=print, checkpoints: Path | None = None, key: str | None = None
) -> tuple[pd.DataFrame, dict, dict]:
    """Run the optimisation; return (history, initial params, final params), all certified.

    With ``checkpoints`` (a folder), the state after each accepted step is written to
    ``checkpoints/steps/NNNN.json``, and a run given the same folder continues from the last
    one of the same ``key`` (default: the config's hash; ``run_tune`` adds the design's
    digest): the history is the same as that of an uninterrupted run.
    """
    key = _checkpoint_key(cfg) if key is None else key
    rc, sc, _ = build_problem(cfg)
    d = _design(cfg)
    params = {"gain_scale": jnp.asarray(1.0), "mu": jnp.asarray(d.mu), "K": jnp.asarray(d.K)}
    params = {k: v for k, v in params.items() if k in cfg.parameters}
    initial = dict(params)
    if _certified(params, cfg) is None:
        raise ConfigError(
            "the initial design does not pass hyperjax.design.certify; nothing to tune"
        )
    metric, reduce = cfg.objective.metric, cfg.objective.reduce
    value, grads, n_div = value_and_grad(rc, sc, params, metric, reduce=reduce)
    step = cfg.optimizer.step
    rows = []

    def record(it, value, params, accepted, step):
        cert = _certified(params, cfg)
        K, mu = _design_of(params, cfg)
        rows.append(
            {
                "iteration": it,
                "objective": value,
                "accepted": accepted,
                "step": step,
                "mu": mu,
                "gain_norm": float(np.linalg.norm(K)),
                **{f"K{i + 1}": float(k) for i, k in enumerate(K)},
                "finite_time_rate": cert.finite_time_rate,
                "hyperexponential_rate": cert.hyperexponential_rate,
            }
        )

    record(0, value, params, True, step)
    first = 1
    state = _last_checkpoint(checkpoints, key)
    if state is not None:
        params = {k: jnp.asarray(v) for k, v in state["params"].items()}
        rows[:], step, first = state["rows"], state["step"], state["iteration"] + 1
        value, grads, n_div = value_and_grad(rc, sc, params, metric, reduce=reduce)
        log(f"resume: continuing after iteration {state['iteration']}")
    for it in range(first, cfg.optimizer.iterations + 1):
        accepted = False
        for _ in range(cfg.optimizer.backtracks + 1):
            # relative step: each parameter moves by at most `step` of its own magnitude
            trial = {}
            for k, v in params.items():
                g = np.asarray(grads[k])
                scale = np.maximum(np.abs(np.asarray(v)), 1e-3)
                trial[k] = jnp.asarray(
                    np.asarray(v) - step * scale * g / (np.max(np.abs(g)) + 1e-300)
                )
            if _certified(trial, cfg) is not None:
                t_value, t_div = objective_value(rc, sc, trial, metric, reduce=reduce)
                if t_div == 0 and t_value < value:
                    accepted = True
                    break
            step /= 2.0
        if not accepted:
            log(f"iteration {it}: no certified descent step found; stopping")
            break
        params = trial
        value, grads, n_div = value_and_grad(rc, sc, params, metric, reduce=reduce)
        record(it, value, params, True, step)
        log(f"iteration {it}: objective {value:.6g} (step {step:.3g})")
        step = min(step * 1.5, cfg.optimizer.step)
        if checkpoints is not None:
            state = {
                "hash": key,
                "iteration": it,
                "step": step,
                "params": {k: np.asarray(v).tolist() for k, v in params.items()},
                "rows": rows,
            }
            write_atomic(checkpoints / STEPS.folder / f"{it:04d}.json", json.dumps(state))
    return pd.DataFrame(rows), initial, params


def _before_after(cfg: TuneConfig, initial: dict, final: dict) -> pd.DataFrame:
    rc, sc, table = build_problem(cfg)
    frames = []
    for label, params in (("before", initial), ("after", final)):
        metrics, _ = simulate(rc, with_parameters(sc, params))
        df = pd.concat([table.reset_index(drop=True), metrics_frame(metrics, rc.eps)], axis=1)
        df.insert(0, "tuned", label)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def _stored_design(cfg: TuneConfig, out: Path, log) -> tuple[TuneConfig, str, str]:
    """The starting design: the one stored in ``out/steps`` by the run being resumed (certified
    again: its checkpoints were computed with it), else designed here and stored there.

    Returns (the config, with a stored design given as its P and K; the designs file; the
    checkpoint key: the config's hash and the design's digest, so that no checkpoint of other
    gains is continued).
    """
    original, n = _checkpoint_key(cfg), len(cfg.scenarios.x0[0])
    path = out / STEPS.folder / DESIGNS_FILE
    stored = reused_designs(
        path, original, ["design"], blocks=None, n=n, nus=[cfg.design.nu], log=log
    )
    if stored is None:
        d = _design(cfg)
        text = designs_text([("design", d)], blocks=None, config_hash=original)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, text)
    else:
        (d,), text = stored
        given = DesignConfig(
            P=np.asarray(d.P).tolist(), K=[np.asarray(d.K).tolist()], mu=[d.mu], nu=cfg.design.nu
        )
        cfg = cfg.model_copy(update={"design": given})
    return cfg, text, f"{original}-{gains_digest([('design', d.P, d.K, d.mu, d.nu or 0.0)])}"


def run_tune(
    config_path: str | Path, out: str | Path, log=print, *, overrides: Sequence[str] = ()
) -> pd.DataFrame:
    """Tune, then write history.csv, tune.png, before_after.csv and report.md into ``out``.

    ``out/steps/`` holds a checkpoint per accepted step; a run into a folder holding them
    continues from the last one of the same config. ``overrides`` (``key=value``, as ``--set``)
    are applied to the config and listed in report.md.
    """
    cfg = load_tune_config(config_path, overrides)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg, designs_file, key = _stored_design(cfg, out, log)
    history, initial, final = tune(cfg, log=log, checkpoints=out, key=key)
    write_atomic(out / DESIGNS_FILE, designs_file)
    write_atomic(out / "history.csv", history.to_csv(index=False, float_format="%.8g"))
    table = _before_after(cfg, initial, final)
    write_atomic(out / "before_after.csv", table.to_csv(index=False, float_format="%.6g"))
    fig, (a1, a2) = subplots(1, 2, figsize=(9, 3.2))
    a1.plot(history.iteration, history.objective, "o-")
    a1.set_xlabel("iteration")
    a1.set_ylabel(f"{cfg.objective.reduce}({cfg.objective.metric})")
    a1.grid(alpha=0.3)
    a2.plot(history.iteration, history.mu, "o-", label="mu")
    a2.plot(
        history.iteration, history.gain_norm / history.gain_norm.iloc[0], "s-", label="|K| / |K0|"
    )
    a2.set_xlabel("iteration")
    a2.legend()
    a2.grid(alpha=0.3)
    fig.savefig(out / "tune.png", dpi=110, bbox_inches="tight")
    summary = table.groupby("tuned", sort=False)[
        ["tail_rms_norm", "tail_max_norm", "max_abs_u", "total_variation_u", "integral_norm2"]
    ].median()
    first, last = history.iloc[0], history.iloc[-1]
    s = cfg.scenarios
    text = [
        f"# Tuning: {cfg.name}",
        "",
        f"Generated by `{command_line('tune', config_path, overrides)}`.",
        "",
        f"Controller {cfg.controller}{' with integral action' if cfg.integral else ''}"
        + (
            f", fed by the {cfg.observer.label} observer of y = C x, C = {cfg.output}"
            if cfg.observer.kind != "state"
            else ""
        )
        + ", "
        f"design {_design(cfg).name}; parameters tuned: {', '.join(cfg.parameters)}. "
        f"Scenario set: x0 {s.x0}, noise power {s.noise_power} (sample time "
        f"{s.noise_sample_time or s.dt} s), delay {s.delay} s, "
        + (
            f"constant input disturbance {s.input_disturbance}, "
            if any(d != 0 for d in s.input_disturbance)
            else ""
        )
        + f"seeds {s.seeds}; dt {s.dt}, horizon "
        f"{s.horizon} s, tail window {s.tail_window} s, integrator {s.integrator}. Objective: "
        f"{cfg.objective.reduce} over the set of {cfg.objective.metric}.",
        "",
        "![tune](tune.png)",
        "",
        f"Objective {first.objective:.6g} -> {last.objective:.6g} in "
        f"{int(last.iteration)} accepted steps. mu {first.mu:.4g} -> {last.mu:.4g}; "
        f"|K| {first.gain_norm:.4g} -> "
        f"{last.gain_norm:.4g}. Certificate of the final design: finite-time rate "
        f"{last.finite_time_rate:.4g}, hyperexponential rate {last.hyperexponential_rate:.4g} "
        "(every accepted step was certified).",
        "",
        "Medians over the scenario set, before and after:",
        "",
        frame_markdown(summary.reset_index(), ".4g"),
        "",
        "Files: history.csv (one row per accepted step), before_after.csv (one row per "
        "scenario and design); steps/ holds a checkpoint per accepted step (for --resume).",
        "",
    ]
    write_atomic(out / "report.md", "\n".join(text))
    return history


def configure_cli(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``hyperjax tune``."""
    parser.add_argument("config", help="tuning config (e.g. configs/tune_delay_noise.yaml)")
    parser.add_argument("--out", default=None, help="output folder (default: results/<name>)")
    add_override_argument(
        parser,
        "override a config key, e.g. --set optimizer.iterations=5 (value read as YAML; "
        "repeatable; listed in report.md)",
    )
    again = parser.add_mutually_exclusive_group()
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue an interrupted run from its last accepted step (kept beside DIR), or "
        "from the last step in DIR/steps/ of the same config",
    )
    again.add_argument(
        "--overwrite",
        action="store_true",
        help="replace what DIR holds once the run has finished (without --resume or "
        "--overwrite a folder holding anything is refused and left untouched)",
    )


def run_cli(args: argparse.Namespace) -> int:
    """Run ``hyperjax tune``; exit 0, or 2 on a bad config or a used --out (ConfigError)."""
    cfg = load_tune_config(args.config, args.overrides)
    out = Path(args.out or f"results/{cfg.name}")
    # written into a staging folder, swapped in whole once the report is written
    with staged_output(out, overwrite=args.overwrite, resume=args.resume, units=STEPS) as stage:
        run_tune(args.config, stage, overrides=args.overrides)
    print(f"wrote {out}/report.md")
    return 0
